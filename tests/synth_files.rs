//! Scene directories: LAS/LAZ round-trip through the `las` reader, PLY/XYZ
//! agree with it, GT files carry the scene, scene.json has what the judge
//! reads, and the same arguments give the same bytes on any thread count.

use std::path::Path;

use patchgraph::progress::Silent;
use patchgraph::synth::write::Mode;
use patchgraph::synth::{
    generate, GenOptions, PointFormat, Scene, SceneKind, SceneParams, TlsParams,
};

fn scene(kind: SceneKind) -> Scene {
    Scene::build(kind, &SceneParams::default()).unwrap()
}

/// Parses a binary little-endian PLY header: element counts and where the
/// body starts.
fn ply_header(bytes: &[u8]) -> (Vec<(String, usize)>, usize) {
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("end_header")
        + 11;
    let text = std::str::from_utf8(&bytes[..end]).unwrap();
    assert!(text.starts_with("ply\nformat binary_little_endian 1.0\n"));
    let elems = text
        .lines()
        .filter_map(|l| l.strip_prefix("element "))
        .map(|l| {
            let mut it = l.split_whitespace();
            (
                it.next().unwrap().to_string(),
                it.next().unwrap().parse().unwrap(),
            )
        })
        .collect();
    (elems, end)
}

fn ply_points(path: &Path) -> Vec<[f64; 3]> {
    let bytes = std::fs::read(path).unwrap();
    let (elems, start) = ply_header(&bytes);
    assert_eq!(elems.len(), 1);
    let n = elems[0].1;
    assert_eq!(bytes.len() - start, n * 24);
    bytes[start..]
        .chunks_exact(24)
        .map(|c| {
            let f = |k: usize| f64::from_le_bytes(c[8 * k..8 * k + 8].try_into().unwrap());
            [f(0), f(1), f(2)]
        })
        .collect()
}

fn las_points(path: &Path) -> (las::Header, Vec<las::Point>) {
    let mut r = las::Reader::from_path(path).unwrap();
    let h = r.header().clone();
    let pts: Vec<las::Point> = r.read_all().unwrap().points().map(|p| p.unwrap()).collect();
    (h, pts)
}

#[test]
fn las_laz_ply_xyz_agree_and_round_trip() {
    let s = scene(SceneKind::Cube);
    let dir = tempfile::tempdir().unwrap();
    let opts = GenOptions {
        n: 5000,
        noise_pct: 0.1,
        chunk: 1500,
        ..GenOptions::default()
    };
    let rep = generate(&s, &opts, dir.path(), &Silent).unwrap();
    assert_eq!(rep.n_points, 5000);
    let off = opts.offset;

    let ply = ply_points(&dir.path().join("points.ply"));
    assert_eq!(ply.len(), 5000);
    let sigma = 0.001 * s.diag;
    for p in &ply {
        for k in 0..3 {
            assert!(p[k] >= s.bounds.min[k] + off[k] - 6.0 * sigma);
            assert!(p[k] <= s.bounds.max[k] + off[k] + 6.0 * sigma);
        }
    }

    let (h, pts) = las_points(&dir.path().join("points.las"));
    assert_eq!(h.number_of_points(), 5000);
    assert_eq!(pts.len(), 5000);
    assert_eq!(h.version(), las::Version::new(1, 4));
    assert_eq!(h.point_format().to_u8().unwrap(), 6);
    let wkt = String::from_utf8_lossy(h.get_wkt_crs_bytes().expect("WKT VLR")).into_owned();
    assert!(wkt.contains("\"EPSG\",\"25832\""), "{wkt}");
    let t = h.transforms();
    for (k, tr) in [t.x, t.y, t.z].iter().enumerate() {
        assert_eq!(tr.scale, 0.001);
        assert_eq!(tr.offset, (s.bounds.min[k] + off[k] - 10.0).floor());
    }
    // 1 mm quantisation: within half a unit of the double-precision PLY
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (p, q) in pts.iter().zip(&ply) {
        for (k, c) in [p.x, p.y, p.z].into_iter().enumerate() {
            assert!((c - q[k]).abs() <= 0.0005 + 1e-9, "{c} vs {}", q[k]);
            lo[k] = lo[k].min(c);
            hi[k] = hi[k].max(c);
        }
        assert_eq!(p.point_source_id, 0);
        assert_eq!(p.return_number, 1);
        assert_eq!(p.number_of_returns, 1);
        assert!(p.gps_time.is_some());
    }
    let b = h.bounds();
    assert_eq!([b.min.x, b.min.y, b.min.z], lo);
    assert_eq!([b.max.x, b.max.y, b.max.z], hi);

    let (hz, zpts) = las_points(&dir.path().join("points.laz"));
    assert!(hz.point_format().is_compressed);
    assert_eq!(zpts.len(), 5000);
    for (a, b) in pts.iter().zip(&zpts) {
        assert_eq!((a.x, a.y, a.z, a.gps_time), (b.x, b.y, b.z, b.gps_time));
    }

    let xyz = std::fs::read_to_string(dir.path().join("points.xyz")).unwrap();
    let lines: Vec<&str> = xyz.lines().collect();
    assert_eq!(lines.len(), 5000);
    for (l, q) in lines.iter().zip(&ply) {
        assert_eq!(*l, format!("{:.6} {:.6} {:.6}", q[0], q[1], q[2]));
    }
    // nothing half-written is left behind
    for e in std::fs::read_dir(dir.path()).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with('.') && !name.ends_with(".tmp"), "{name}");
    }
}

#[test]
fn ground_truth_files_and_scene_json() {
    let s = scene(SceneKind::Room);
    let dir = tempfile::tempdir().unwrap();
    let opts = GenOptions {
        n: 1000,
        formats: vec![PointFormat::Ply],
        offset: [0.0, 0.0, 0.0],
        ..GenOptions::default()
    };
    generate(&s, &opts, dir.path(), &Silent).unwrap();
    let p = dir.path();
    let mesh = std::fs::read(p.join("gt_mesh.ply")).unwrap();
    let (elems, _) = ply_header(&mesh);
    assert_eq!(elems[0], ("vertex".to_string(), s.mesh.vertices.len()));
    assert_eq!(elems[1], ("face".to_string(), s.mesh.faces.len()));
    let edges = std::fs::read(p.join("gt_sharp_edges.ply")).unwrap();
    let (elems, start) = ply_header(&edges);
    assert_eq!(elems[1], ("edge".to_string(), s.sharp_edges.len()));
    assert_eq!(edges.len() - start, elems[0].1 * 24 + elems[1].1 * 12);
    let txt = std::fs::read_to_string(p.join("gt_sharp_edges.txt")).unwrap();
    assert_eq!(
        txt.lines().filter(|l| !l.starts_with('#')).count(),
        s.sharp_edges.len()
    );
    let bnd = std::fs::read_to_string(p.join("gt_boundary_edges.txt")).unwrap();
    let bl: Vec<&str> = bnd.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(bl.len(), s.border_edges.len());
    assert_eq!(bl[0].split_whitespace().count(), 7);
    let obj = std::fs::read_to_string(p.join("gt_sharp_polylines.obj")).unwrap();
    let segs: usize = obj
        .lines()
        .filter_map(|l| l.strip_prefix("l "))
        .map(|l| l.split_whitespace().count() - 1)
        .sum();
    assert_eq!(segs, s.sharp_edges.len());

    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p.join("scene.json")).unwrap()).unwrap();
    assert_eq!(j["scene"], "room");
    assert_eq!(j["kind"], "surface");
    assert_eq!(j["mode"], "uniform");
    assert_eq!(j["diag"].as_f64().unwrap(), s.diag);
    assert_eq!(j["offset"], serde_json::json!([0.0, 0.0, 0.0]));
    assert_eq!(j["bbox_local"][0][2].as_f64().unwrap(), 0.0);
    assert_eq!(j["gt"]["mesh"], "gt_mesh.ply");
    assert_eq!(j["gt"]["sharp_edges_ply"], "gt_sharp_edges.ply");
    assert_eq!(j["gt"]["topology"]["boundary_loops"], 2);
    assert_eq!(j["points"]["ply"], "points.ply");
    assert!(j["points"].get("las").is_none());
    assert_eq!(j["n_points"], 1000);
}

fn all_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap() != "scene.json")
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn same_arguments_same_bytes_on_any_thread_count() {
    for (kind, mode) in [
        (SceneKind::Block, Mode::Uniform),
        (SceneKind::Room, Mode::Tls),
    ] {
        let s = scene(kind);
        let opts = GenOptions {
            mode,
            n: 6000,
            noise_pct: 0.05,
            chunk: 1000,
            tls: TlsParams {
                pilot_rays: 10_000,
                ..TlsParams::default()
            },
            ..GenOptions::default()
        };
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        generate(&s, &opts, a.path(), &Silent).unwrap();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        one.install(|| generate(&s, &opts, b.path(), &Silent))
            .unwrap();
        let (fa, fb) = (all_files(a.path()), all_files(b.path()));
        assert_eq!(
            fa.len(),
            9,
            "{:?}",
            fa.iter().map(|f| &f.0).collect::<Vec<_>>()
        );
        for (x, y) in fa.iter().zip(&fb) {
            assert_eq!(x.0, y.0);
            assert!(x.1 == y.1, "{kind} {mode:?}: {} differs", x.0);
        }
        if mode == Mode::Tls {
            let (_, pts) = las_points(&a.path().join("points.las"));
            // point_source_id = station, two stations inside the room
            assert!(pts
                .iter()
                .all(|p| p.point_source_id == 1 || p.point_source_id == 2));
            assert!(pts.iter().any(|p| p.point_source_id == 2));
            let (elems, _) = ply_header(&std::fs::read(a.path().join("points.ply")).unwrap());
            assert_eq!(elems[0].1, pts.len());
        }
    }
}

#[test]
fn bad_arguments_are_refused_with_their_values() {
    let s = scene(SceneKind::Cube);
    let dir = tempfile::tempdir().unwrap();
    let e = generate(
        &s,
        &GenOptions {
            noise_abs: Some(-1.0),
            ..GenOptions::default()
        },
        dir.path(),
        &Silent,
    )
    .unwrap_err();
    assert!(e.to_string().contains("-1"), "{e}");
    assert!("cone"
        .parse::<SceneKind>()
        .unwrap_err()
        .to_string()
        .contains("cone"));
}

#[test]
fn outliers_are_appended_inside_the_grown_bbox() {
    let s = Scene::build(
        SceneKind::Cube,
        &SceneParams {
            rotate: false,
            ..SceneParams::default()
        },
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let opts = GenOptions {
        n: 2000,
        outliers: 0.2,
        chunk: 700,
        formats: vec![PointFormat::Ply],
        offset: [0.0; 3],
        ..GenOptions::default()
    };
    let rep = generate(&s, &opts, dir.path(), &Silent).unwrap();
    assert_eq!(rep.n_points, 2400);
    let pts = ply_points(&dir.path().join("points.ply"));
    assert_eq!(pts.len(), 2400);
    let half = 0.5 * s.dims["side"].as_f64().unwrap();
    // distance to the surface of the axis-aligned cube centred at z = half
    let dist = |p: &[f64; 3]| {
        let q = [
            p[0].abs() - half,
            p[1].abs() - half,
            (p[2] - half).abs() - half,
        ];
        let outside = q.iter().map(|x| x.max(0.0).powi(2)).sum::<f64>().sqrt();
        outside + q[0].max(q[1]).max(q[2]).min(0.0).abs()
    };
    assert!(pts[..2000].iter().all(|p| dist(p) < 1e-12));
    let far = pts[2000..].iter().filter(|p| dist(p) > 0.01).count();
    assert!(far > 350, "{far}");
    for p in &pts[2000..] {
        for (k, c) in p.iter().enumerate() {
            let pad = 0.05 * (s.bounds.max[k] - s.bounds.min[k]);
            assert!(*c >= s.bounds.min[k] - pad && *c <= s.bounds.max[k] + pad);
        }
    }
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("scene.json")).unwrap()).unwrap();
    assert_eq!(
        (j["n_surface_points"].as_u64(), j["n_outliers"].as_u64()),
        (Some(2000), Some(400))
    );
}

/// Heavy: 3 M points streamed to every format (release CI).
#[test]
#[ignore]
fn three_million_points_stream_to_every_format() {
    let s = scene(SceneKind::Terrain);
    let dir = tempfile::tempdir().unwrap();
    let opts = GenOptions {
        n: 3_000_000,
        noise_pct: 0.01,
        ..GenOptions::default()
    };
    generate(&s, &opts, dir.path(), &Silent).unwrap();
    for ext in ["las", "laz"] {
        let r = las::Reader::from_path(dir.path().join(format!("points.{ext}"))).unwrap();
        assert_eq!(r.header().number_of_points(), 3_000_000);
    }
    let bytes = std::fs::metadata(dir.path().join("points.ply"))
        .unwrap()
        .len();
    let (_, start) = ply_header(&std::fs::read(dir.path().join("points.ply")).unwrap()[..400]);
    assert_eq!(bytes, start as u64 + 3_000_000 * 24);
}
