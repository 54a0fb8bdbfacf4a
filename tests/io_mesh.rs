//! Mesh and feature-line files: round trips through PLY (double exact,
//! float + origin within f32 resolution) and OBJ (exact), reading other
//! tools' PLY/OBJ, and atomic writes.

use std::path::Path;

use patchgraph::geom::{FeatureSet, LineKind, Polyline, TriMesh};
use patchgraph::io::{
    read_features, read_mesh, write_features, write_mesh, MeshWriteOptions, WriteError,
};

/// A UTM-placed grid mesh with coordinates that are not short decimals.
fn utm_mesh() -> TriMesh {
    let (nx, ny) = (20u32, 15u32);
    let mut vertices = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let (x, y) = (i as f64 * 0.1 + 1.0 / 3.0, j as f64 * 0.1 + 1.0 / 7.0);
            vertices.push([500_000.0 + x, 5_400_000.0 + y, 250.0 + (x * y).sin() * 1e-3]);
        }
    }
    let mut faces = Vec::new();
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let a = j * nx + i;
            faces.push([a, a + 1, a + nx]);
            faces.push([a + 1, a + nx + 1, a + nx]);
        }
    }
    TriMesh { vertices, faces }
}

fn features() -> FeatureSet {
    let m = utm_mesh();
    FeatureSet {
        lines: vec![
            Polyline {
                kind: LineKind::Crease,
                points: m.vertices[0..5].to_vec(),
                closed: false,
            },
            Polyline {
                kind: LineKind::Border,
                points: m.vertices[20..24].to_vec(),
                closed: true,
            },
            Polyline {
                kind: LineKind::Crease,
                points: m.vertices[40..42].to_vec(),
                closed: false,
            },
        ],
        corners: vec![m.vertices[100], m.vertices[101]],
    }
}

fn bits(v: &[[f64; 3]]) -> Vec<[u64; 3]> {
    v.iter().map(|p| p.map(f64::to_bits)).collect()
}

#[test]
fn double_ply_and_obj_round_trip_bit_exact_at_utm() {
    let dir = tempfile::tempdir().unwrap();
    let m = utm_mesh();
    for name in ["m.ply", "m.obj", "M.OBJ"] {
        let p = dir.path().join(name);
        write_mesh(&p, &m, &MeshWriteOptions::default()).unwrap();
        let r = read_mesh(&p).unwrap();
        assert_eq!(bits(&r.vertices), bits(&m.vertices), "{name}");
        assert_eq!(r.faces, m.faces, "{name}");
    }
}

#[test]
fn float_ply_with_origin_within_f32_resolution() {
    let dir = tempfile::tempdir().unwrap();
    let m = utm_mesh();
    let o = [500_000.0, 5_400_000.0, 250.0];
    let p = dir.path().join("f.ply");
    let opts = MeshWriteOptions {
        float_origin: Some(o),
        crs_wkt: Some("PROJCS[\"ETRS89 / UTM zone 32N\"]".into()),
        comments: vec!["tile 3".into()],
    };
    write_mesh(&p, &m, &opts).unwrap();
    let head = std::fs::read(&p).unwrap();
    let head = String::from_utf8_lossy(&head[..400]);
    assert!(head.contains("property float x"), "{head}");
    assert!(head.contains("comment origin 500000 5400000 250"), "{head}");
    assert!(head.contains("comment crs_wkt PROJCS"), "{head}");
    let r = read_mesh(&p).unwrap();
    assert_eq!(r.faces, m.faces);
    let mut worst = 0.0f64;
    for (a, b) in r.vertices.iter().zip(&m.vertices) {
        for i in 0..3 {
            let local = b[i] - o[i];
            // Half an f32 ulp of the offset-removed value (plus the f64
            // rounding of adding the origin back).
            let ulp = f64::from(f32::EPSILON) * local.abs();
            let err = ((a[i] - o[i]) - local).abs();
            assert!(err <= 0.5 * ulp + 1e-9, "{err} vs {ulp}");
            worst = worst.max(err);
        }
    }
    // Metres at UTM: sub-micrometre after removing the origin, where plain
    // f32 world coordinates would be off by centimetres.
    assert!(worst < 1e-6, "{worst}");
    assert!(worst > 0.0, "float coordinates really were written");
}

#[test]
fn features_round_trip_through_ply_and_obj() {
    let dir = tempfile::tempdir().unwrap();
    let fs = features();
    for name in ["f.ply", "f.obj"] {
        let p = dir.path().join(name);
        write_features(&p, &fs, &MeshWriteOptions::default()).unwrap();
        let r = read_features(&p).unwrap();
        assert_eq!(r, fs, "{name}");
    }
    let text = std::fs::read_to_string(dir.path().join("f.obj")).unwrap();
    assert!(text.contains("g crease\n") && text.contains("g border\n"));
    assert!(
        text.contains("g corner\n") && text.contains("\np 12\n"),
        "{text}"
    );
    assert!(
        text.contains("\nl 6 7 8 9 6\n"),
        "closed line repeats its start: {text}"
    );
}

#[test]
fn reads_other_tools_obj_and_ascii_ply() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("quad.obj");
    std::fs::write(
        &p,
        "mtllib x.mtl\no quad\nv 0 0 0\nv 1 0 0 1.0\nv 1 1 0 0.5 0.5 0.5\nv 0 1 0\nvt 0 0\nvn 0 0 1\n\
         usemtl m\ns off\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4//1 -2//1 -1//1\n",
    )
    .unwrap();
    let m = read_mesh(&p).unwrap();
    assert_eq!(m.vertices.len(), 4);
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [0, 2, 3]]);
    let p = dir.path().join("tri.ply");
    std::fs::write(
        &p,
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         element face 1\nproperty list uchar uint vertex_index\nend_header\n\
         0 0 0 1 2 3\n1 0 0 1 2 3\n1 1 0 1 2 3\n0 1 0 1 2 3\n4 0 1 2 3\n",
    )
    .unwrap();
    let m = read_mesh(&p).unwrap();
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    // Out-of-range face index: an error naming the face, not a panic.
    std::fs::write(
        &p,
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
         element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n3 0 0 5\n",
    )
    .unwrap();
    let e = read_mesh(&p).unwrap_err().to_string();
    assert!(
        e.contains("tri.ply") && e.contains("face 0") && e.contains("5"),
        "{e}"
    );
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn failed_writes_leave_no_file_and_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let mut bad = utm_mesh();
    // The failure comes after thousands of vertices were already written.
    let last = bad.vertices.len() - 1;
    bad.vertices[last][1] = f64::NAN;
    for name in ["m.ply", "m.obj"] {
        let p = dir.path().join(name);
        let e = write_mesh(&p, &bad, &MeshWriteOptions::default()).unwrap_err();
        assert!(matches!(e, WriteError::Invalid { .. }), "{e}");
        assert!(e.to_string().contains(name) && e.to_string().contains(&format!("vertex {last}")));
    }
    assert!(entries(dir.path()).is_empty(), "{:?}", entries(dir.path()));
    // A face index past the vertices fails after the vertices are out.
    let mut bad = utm_mesh();
    bad.faces.push([0, 1, 10_000]);
    let p = dir.path().join("m.obj");
    std::fs::write(&p, b"old contents").unwrap();
    let e = write_mesh(&p, &bad, &MeshWriteOptions::default()).unwrap_err();
    assert!(e.to_string().contains("10000"), "{e}");
    // The old file is untouched, and no temporary is left beside it.
    assert_eq!(std::fs::read(&p).unwrap(), b"old contents");
    assert_eq!(entries(dir.path()), vec!["m.obj".to_string()]);
    let mut fs = features();
    fs.corners.push([f64::INFINITY, 0.0, 0.0]);
    let e = write_features(&dir.path().join("f.ply"), &fs, &MeshWriteOptions::default());
    assert!(e.is_err());
    assert_eq!(entries(dir.path()), vec!["m.obj".to_string()]);
    // Unknown extension: refused before anything is created.
    let e = write_mesh(
        &dir.path().join("m.stl"),
        &utm_mesh(),
        &MeshWriteOptions::default(),
    );
    assert!(matches!(e, Err(WriteError::UnknownFormat { .. })));
    assert_eq!(entries(dir.path()), vec!["m.obj".to_string()]);
}
