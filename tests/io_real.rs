//! Real LAS/LAZ files: every point is streamed, and the count, bounds,
//! classification histogram and CRS summary match what the file says
//! (expected values cross-checked with laspy 2.7 + lazrs). The files in
//! tests/data are copied unchanged from BSD/MIT/Apache-licensed repositories
//! (see tests/data/SOURCES.md).

mod real_data;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use patchgraph::geom::Bounds3;
use patchgraph::io::{describe, open_points, PointChunk, ReadOptions};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

struct Expect {
    file: &'static str,
    format: &'static str,
    version: &'static str,
    point_format: u8,
    count: u64,
    min: [f64; 3],
    max: [f64; 3],
    classes: &'static [(u8, u64)],
    crs: Option<&'static str>,
}

const EXPECT: &[Expect] = &[
    Expect {
        file: "1.0_0.las",
        format: "LAS",
        version: "1.0",
        point_format: 0,
        count: 1,
        min: [470692.44, 4602888.9, 16.0],
        max: [470692.44, 4602888.9, 16.0],
        classes: &[(2, 1)],
        crs: Some("EPSG:26915 [GeoTIFF keys]"),
    },
    Expect {
        file: "1.2_3.las",
        format: "LAS",
        version: "1.2",
        point_format: 3,
        count: 1,
        min: [470692.44, 4602888.9, 16.0],
        max: [470692.44, 4602888.9, 16.0],
        classes: &[(2, 1)],
        crs: Some("EPSG:26915 [GeoTIFF keys]"),
    },
    Expect {
        file: "1_4_w_evlr.las",
        format: "LAS",
        version: "1.4",
        point_format: 6,
        count: 1000,
        min: [1694038.4456374517, 1816492.7062700584, 5592.7499174683535],
        max: [1694539.677014474, 1816497.9762624602, 5599.069686751426],
        classes: &[(2, 1000)],
        crs: Some("EPSG:2903 (NAD83(HARN) / New Mexico Central (ftUS)) [WKT PROJCS]"),
    },
    Expect {
        file: "1_4_w_evlr.laz",
        format: "LAZ",
        version: "1.4",
        point_format: 6,
        count: 1000,
        min: [1694038.4456374517, 1816492.7062700584, 5592.7499174683535],
        max: [1694539.677014474, 1816497.9762624602, 5599.069686751426],
        classes: &[(2, 1000)],
        crs: Some("EPSG:2903 (NAD83(HARN) / New Mexico Central (ftUS)) [WKT PROJCS]"),
    },
    Expect {
        file: "32-1-472-150-76.laz",
        format: "LAZ",
        version: "1.1",
        point_format: 1,
        count: 5658,
        min: [326400.01, 6724172.52, -0.37],
        max: [327199.99, 6724199.99, 202.74],
        classes: &[(1, 3648), (2, 1461), (7, 30), (9, 519)],
        crs: Some("EPSG:25832 + EPSG:5941 [GeoTIFF keys]"),
    },
    Expect {
        file: "autzen-bmx-2023.las",
        format: "LAS",
        version: "1.4",
        point_format: 7,
        count: 687,
        min: [194472.8, 259222.74, 423.62],
        max: [194507.61, 259264.6, 439.11],
        classes: &[(2, 687)],
        crs: Some("NAD83 / Oregon LCC (m) + NAVD88 height (ftUS) [WKT COMPD_CS]"),
    },
    Expect {
        file: "autzen-utm.las",
        format: "LAS",
        version: "1.2",
        point_format: 3,
        count: 1065,
        min: [493994.87, 4877429.62, 123.93],
        max: [494993.68, 4878817.02, 178.73],
        classes: &[(1, 789), (2, 276)],
        crs: Some("EPSG:26910 [GeoTIFF keys]"),
    },
    Expect {
        file: "autzen.copc.laz",
        format: "LAZ",
        version: "1.4",
        point_format: 7,
        count: 107,
        min: [635729.26, 848971.33, 408.14],
        max: [638864.3, 853480.01, 505.74],
        classes: &[(0, 5), (2, 73), (5, 23), (6, 2), (9, 4)],
        crs: Some("NAD83 / Oregon GIC Lambert (ft) + NAVD88 height (ftUS) [WKT COMPD_CS]"),
    },
    Expect {
        file: "fullwave.laz",
        format: "LAZ",
        version: "1.4",
        point_format: 10,
        count: 10750,
        min: [194267.419, 8249096.014, 989.944],
        max: [194318.295, 8249137.34, 1003.704],
        classes: &[(0, 10750)],
        crs: Some("EPSG:32723 (WGS 84 / UTM zone 23S) [WKT PROJCRS]"),
    },
    Expect {
        file: "point10.laz",
        format: "LAZ",
        version: "1.2",
        point_format: 0,
        count: 1065,
        min: [493994.87, 4877429.62, 123.93],
        max: [494993.68, 4878817.02, 178.73],
        classes: &[(1, 789), (2, 276)],
        crs: None,
    },
    Expect {
        file: "simple.laz",
        format: "LAZ",
        version: "1.2",
        point_format: 3,
        count: 1065,
        min: [635619.85, 848899.70, 406.59],
        max: [638982.55, 853535.43, 586.38],
        classes: &[(1, 789), (2, 276)],
        crs: None,
    },
    Expect {
        // Its header bounds are stored unscaled (a writer bug), so only the
        // streamed bounds are pinned.
        file: "simple1_3.las",
        format: "LAS",
        version: "1.3",
        point_format: 4,
        count: 999,
        min: [-235434.519, 5800843.145, 265.094],
        max: [-234935.841, 5800946.249, 273.811],
        classes: &[(1, 999)],
        crs: Some("user-defined projected CRS + EPSG:5030 [GeoTIFF keys]"),
    },
    Expect {
        // An empty WKT VLR: no CRS, and no crash.
        file: "warsaw_small.las",
        format: "LAS",
        version: "1.2",
        point_format: 3,
        count: 3000,
        min: [639913.26, 485143.14, 84.7],
        max: [639946.75, 485175.91, 104.55],
        classes: &[(0, 433), (2, 1381), (3, 257), (4, 27), (5, 902)],
        crs: None,
    },
];

fn close(a: [f64; 3], b: [f64; 3], tol: [f64; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= tol[i])
}

/// Streams `path` in chunks of `max` and returns count, bounds, histogram.
fn stream(path: &Path, opts: &ReadOptions, max: usize) -> (u64, Bounds3, BTreeMap<u8, u64>) {
    let mut src = open_points(path, opts).unwrap();
    let mut chunk = PointChunk::default();
    let (mut n, mut b, mut h) = (0u64, Bounds3::empty(), BTreeMap::new());
    while src.read_chunk(&mut chunk, max).unwrap() {
        assert!(chunk.len() <= max);
        assert_eq!(chunk.classification.len(), chunk.len());
        n += chunk.len() as u64;
        for p in &chunk.xyz {
            b.extend(*p);
        }
        for &c in &chunk.classification {
            *h.entry(c).or_insert(0) += 1;
        }
    }
    assert!(chunk.is_empty(), "the end is an empty chunk");
    assert!(
        !src.read_chunk(&mut chunk, max).unwrap(),
        "stays at the end"
    );
    (n, b, h)
}

#[test]
fn pinned_real_files_stream_their_header_count_and_bounds() {
    assert!(EXPECT.len() >= 10);
    for e in EXPECT {
        let path = data(e.file);
        let src = open_points(&path, &ReadOptions::default()).unwrap();
        let info = src.info().clone();
        drop(src);
        assert_eq!(info.format, e.format, "{}", e.file);
        assert_eq!(info.version.as_deref(), Some(e.version), "{}", e.file);
        assert_eq!(info.point_format, Some(e.point_format), "{}", e.file);
        assert_eq!(info.count, Some(e.count), "{}", e.file);
        let q = info.quantization.unwrap();
        let half = q.scale.map(|s| 0.5 * s);
        // Odd chunk size, so chunks straddle LAZ chunk boundaries.
        let (n, b, h) = stream(&path, &ReadOptions::default(), 97);
        assert_eq!(n, e.count, "{}", e.file);
        assert!(close(b.min, e.min, half), "{}: min {:?}", e.file, b.min);
        assert!(close(b.max, e.max, half), "{}: max {:?}", e.file, b.max);
        if e.file != "simple1_3.las" {
            let hb = info.bounds.unwrap();
            assert!(
                close(b.min, hb.min, half) && close(b.max, hb.max, half),
                "{}",
                e.file
            );
        }
        let want: BTreeMap<u8, u64> = e.classes.iter().copied().collect();
        assert_eq!(h, want, "{}", e.file);
        let r = describe(&path).unwrap();
        assert_eq!(r.crs.as_deref(), e.crs, "{}", e.file);
        assert_eq!(r.count, e.count);
    }
}

#[test]
fn las_and_laz_of_the_same_points_decode_identically() {
    let all = |p: &str| {
        let mut src = open_points(&data(p), &ReadOptions::default()).unwrap();
        let mut chunk = PointChunk::default();
        let mut v = Vec::new();
        while src.read_chunk(&mut chunk, 4096).unwrap() {
            v.extend(
                chunk
                    .xyz
                    .iter()
                    .zip(&chunk.classification)
                    .map(|(p, c)| (*p, *c)),
            );
        }
        v
    };
    let a = all("1_4_w_evlr.las");
    let b = all("1_4_w_evlr.laz");
    assert_eq!(a.len(), 1000);
    assert_eq!(a, b);
    // Same 1065 Autzen points, LAS PF3 (UTM) vs LAZ PF0.
    assert_eq!(all("autzen-utm.las"), all("point10.laz"));
}

#[test]
fn class_filter_applies_while_reading() {
    let path = data("32-1-472-150-76.laz");
    for (classes, want) in [(vec![2u8], 1461u64), (vec![1, 9], 3648 + 519), (vec![3], 0)] {
        let opts = ReadOptions {
            classes: classes.clone(),
        };
        let (n, _, h) = stream(&path, &opts, 500);
        assert_eq!(n, want, "{classes:?}");
        assert!(h.keys().all(|c| classes.contains(c)));
    }
    let (n, _, _) = stream(
        &data("warsaw_small.las"),
        &ReadOptions { classes: vec![5] },
        64,
    );
    assert_eq!(n, 902);
}

/// Every LAS/LAZ file under the shared real-data folder (set
/// PATCHGRAPH_REAL_DATA, or it is looked for beside the repository).
#[test]
#[ignore = "reads ~30 MB of shared real data; run with --ignored in release"]
fn every_shared_real_file_streams_its_header_count_and_bounds() {
    let Some(root) = real_data::shared_root("las") else {
        return;
    };
    let mut files = Vec::new();
    for sub in ["las", "laz"] {
        for d in std::fs::read_dir(root.join(sub)).unwrap() {
            for f in std::fs::read_dir(d.unwrap().path()).unwrap() {
                files.push(f.unwrap().path());
            }
        }
    }
    files.sort();
    assert!(files.len() >= 50, "{} files", files.len());
    // Header bounds known not to be tight (laspy sees the same): they
    // must still enclose the points. simple1_3.las stores them unscaled.
    let loose = [
        "certainty3d-color-utm-feet-navd88.las",
        "lone-star.laz",
        "fwf.laz",
    ];
    let bad_header_bounds = ["simple1_3.las"];
    for path in &files {
        let info = open_points(path, &ReadOptions::default())
            .unwrap_or_else(|e| panic!("{e}"))
            .info()
            .clone();
        let (n, b, _) = stream(path, &ReadOptions::default(), 1 << 16);
        assert_eq!(Some(n), info.count, "{}", path.display());
        let name = path.file_name().unwrap().to_str().unwrap();
        let half = info.quantization.unwrap().scale.map(|s| 0.5 * s + 1e-9);
        let hb = info.bounds.unwrap();
        if loose.contains(&name) {
            assert!(
                (0..3).all(|i| hb.min[i] <= b.min[i] + half[i] && b.max[i] <= hb.max[i] + half[i]),
                "{}",
                path.display()
            );
        } else if !bad_header_bounds.contains(&name) {
            assert!(
                close(b.min, hb.min, half) && close(b.max, hb.max, half),
                "{}: streamed {:?} header {:?}",
                path.display(),
                b,
                hb
            );
        }
    }
}

/// Real PLY/OBJ meshes from the shared folder read with the face counts
/// trimesh reports for them (SOURCES.md).
#[test]
#[ignore = "reads shared real data; run with --ignored in release"]
fn shared_real_meshes_read_with_their_face_counts() {
    let Some(root) = real_data::shared_root("cad") else {
        return;
    };
    for (file, faces) in [
        ("cad/trimesh/featuretype.ply", 3476),
        ("cad/trimesh/octagonal_pocket.ply", 3262),
        ("cad/trimesh/cycloidal.ply", 43368),
        ("cad/libigl/cylinder.obj", 436),
        ("cad/common-3d-test-models/fandisk.obj", 12946),
        ("cad/easy3d/room.obj", 2204),
    ] {
        let m = patchgraph::io::read_mesh(&root.join(file)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.faces.len(), faces, "{file}");
        let n = m.vertices.len() as u32;
        assert!(m.faces.iter().flatten().all(|&i| i < n));
    }
}
