//! PCD input: real PCL/PDAL files (counts from their SOURCES.md, bounds
//! cross-checked with numpy and with the LAS twin of the PDAL file) and
//! generated organised clouds with NaN holes in all three encodings.

mod real_data;

use std::path::{Path, PathBuf};

use patchgraph::geom::Bounds3;
use patchgraph::io::pcd::PcdSource;
use patchgraph::io::{describe, open_points, PointChunk, PointSource, ReadError, ReadOptions};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn read_all(src: &mut dyn PointSource, max: usize) -> Result<PointChunk, ReadError> {
    let mut all = PointChunk::default();
    let mut chunk = PointChunk::default();
    while src.read_chunk(&mut chunk, max)? {
        assert!(chunk.len() <= max);
        all.xyz.extend_from_slice(&chunk.xyz);
        all.normals.extend_from_slice(&chunk.normals);
        all.classification.extend_from_slice(&chunk.classification);
    }
    Ok(all)
}

fn bounds(p: &[[f64; 3]]) -> Bounds3 {
    let mut b = Bounds3::empty();
    for q in p {
        b.extend(*q);
    }
    b
}

#[test]
fn real_pcd_files_ascii_compressed_and_binary() {
    let o = ReadOptions::default();
    // ASCII (bounds as numpy.loadtxt computes them).
    let mut s = open_points(&data("min_cut_segmentation_tutorial.pcd"), &o).unwrap();
    assert_eq!(s.info().format, "PCD");
    assert_eq!(s.info().count, Some(9311));
    let a = read_all(s.as_mut(), 1000).unwrap();
    assert_eq!(a.len(), 9311);
    let b = bounds(&a.xyz);
    assert_eq!(b.min, [64.799, -22.189, -0.1]);
    assert_eq!(b.max, [72.799, -14.929, 1.68]);
    // binary_compressed (LZF, column-major), float32 UTM coordinates.
    let mut s = open_points(&data("samp11-utm.pcd"), &o).unwrap();
    let a = read_all(s.as_mut(), 4096).unwrap();
    assert_eq!(a.len(), 38010);
    let b = bounds(&a.xyz);
    assert_eq!(b.min, [512700.875, 5403547.5, 295.25]);
    assert_eq!(b.max[0..2], [512834.75, 5403850.0]);
    assert!((b.max[2] - 404.08).abs() < 1e-4);
    // Every value is an f32 (the file's precision), so no decoding noise.
    assert!(a.xyz.iter().flatten().all(|&v| v as f32 as f64 == v));
    // binary, PDAL's: double X Y Z + Classification, same points as the LAS.
    let mut s = open_points(&data("autzen-utm.pcd"), &o).unwrap();
    let pcd = read_all(s.as_mut(), 100).unwrap();
    let mut s = open_points(&data("autzen-utm.las"), &o).unwrap();
    let las = read_all(s.as_mut(), 100).unwrap();
    assert_eq!(pcd.len(), 1065);
    assert_eq!(pcd.classification, las.classification);
    for (p, q) in pcd.xyz.iter().zip(&las.xyz) {
        assert!((0..3).all(|i| (p[i] - q[i]).abs() < 1e-6), "{p:?} {q:?}");
    }
    // Its classification field makes the class filter work.
    let mut s = open_points(&data("autzen-utm.pcd"), &ReadOptions { classes: vec![2] }).unwrap();
    assert_eq!(read_all(s.as_mut(), 100).unwrap().len(), 276);
    // Without one, a filter is refused, naming the file.
    let e = open_points(&data("samp11-utm.pcd"), &ReadOptions { classes: vec![2] })
        .err()
        .unwrap();
    assert!(matches!(e, ReadError::NoClassification { .. }) && e.to_string().contains("samp11"));
}

/// A 3 × 2 organised cloud: two NaN holes; fields x y z, a 3-byte `hist`
/// (COUNT 3), normals, and a double `curvature`.
/// One point of the organised cloud: xyz, hist, normal, curvature.
type Row = ([f32; 3], [u8; 3], [f32; 3], f64);

fn organised() -> Vec<Row> {
    let nan = f32::NAN;
    vec![
        ([1.0, 2.0, 3.0], [1, 2, 3], [0.0, 0.0, 1.0], 0.5),
        ([nan, nan, nan], [0, 0, 0], [nan, nan, nan], 0.0),
        ([4.5, -2.0, 0.25], [4, 5, 6], [1.0, 0.0, 0.0], 1.5),
        ([7.0, 8.0, 9.0], [7, 8, 9], [0.0, 1.0, 0.0], 2.5),
        ([nan, nan, nan], [0, 0, 0], [nan, nan, nan], 0.0),
        ([-1.0, -1.0, -1.0], [1, 1, 1], [0.6, 0.8, 0.0], 3.5),
    ]
}

const HEADER: &str = "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n\
    FIELDS x y z hist normal_x normal_y normal_z curvature\nSIZE 4 4 4 1 4 4 4 8\n\
    TYPE F F F U F F F F\nCOUNT 1 1 1 3 1 1 1 1\nWIDTH 3\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\n";

fn pcd_bytes(data: &str) -> Vec<u8> {
    let pts = organised();
    let mut b = format!("{HEADER}DATA {data}\n").into_bytes();
    match data {
        "ascii" => {
            for (p, h, n, c) in &pts {
                b.extend_from_slice(
                    format!(
                        "{} {} {} {} {} {} {} {} {} {}\n",
                        p[0], p[1], p[2], h[0], h[1], h[2], n[0], n[1], n[2], c
                    )
                    .as_bytes(),
                );
            }
        }
        "binary" => {
            for (p, h, n, c) in &pts {
                p.iter().for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
                b.extend_from_slice(h);
                n.iter().for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        _ => {
            // Column-major: all x, all y, all z, all hist, ..., all curvature.
            let mut raw = Vec::new();
            for k in 0..3 {
                pts.iter()
                    .for_each(|t| raw.extend_from_slice(&t.0[k].to_le_bytes()));
            }
            pts.iter().for_each(|t| raw.extend_from_slice(&t.1));
            for k in 0..3 {
                pts.iter()
                    .for_each(|t| raw.extend_from_slice(&t.2[k].to_le_bytes()));
            }
            pts.iter()
                .for_each(|t| raw.extend_from_slice(&t.3.to_le_bytes()));
            // An LZF stream of literal runs only (at most 32 bytes each).
            let mut lzf = Vec::new();
            for run in raw.chunks(32) {
                lzf.push((run.len() - 1) as u8);
                lzf.extend_from_slice(run);
            }
            b.extend_from_slice(&(lzf.len() as u32).to_le_bytes());
            b.extend_from_slice(&(raw.len() as u32).to_le_bytes());
            b.extend_from_slice(&lzf);
        }
    }
    b
}

#[test]
fn organised_cloud_nan_holes_are_skipped_in_every_encoding() {
    let dir = tempfile::tempdir().unwrap();
    let want: Vec<[f64; 3]> = organised()
        .iter()
        .filter(|t| !t.0[0].is_nan())
        .map(|t| t.0.map(f64::from))
        .collect();
    for data in ["ascii", "binary", "binary_compressed"] {
        let p = dir.path().join(format!("{data}.pcd"));
        std::fs::write(&p, pcd_bytes(data)).unwrap();
        let mut s = PcdSource::open(&p, &ReadOptions::default()).unwrap();
        let got = read_all(&mut s, 3).unwrap();
        assert_eq!(got.xyz, want, "{data}");
        assert_eq!(got.normals[1], [1.0, 0.0, 0.0], "{data}");
        assert_eq!(got.normals[3], [0.6, 0.8, 0.0], "{data}");
        assert!(got.classification.is_empty());
        assert_eq!(s.skipped_invalid(), 2, "{data}");
        let r = describe(&p).unwrap();
        assert_eq!(
            (r.count, r.header_count, r.skipped_invalid),
            (4, Some(6), Some(2))
        );
        assert!(r.normals);
    }
}

#[test]
fn bad_pcd_files_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let o = ReadOptions::default();
    let check = |name: &str, bytes: Vec<u8>, want: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        let e = match open_points(&p, &o) {
            Err(e) => e,
            Ok(mut s) => read_all(s.as_mut(), 100).unwrap_err(),
        }
        .to_string();
        assert!(e.contains(name) && e.contains(want), "{name}: {e}");
        assert!(!e.contains('\n'));
    };
    let mut b = pcd_bytes("binary");
    b.truncate(b.len() - 10);
    check("cut.pcd", b, "header says 6 points, file holds 5");
    let mut b = pcd_bytes("binary_compressed");
    // The first LZF control byte (after the two u32 sizes) becomes a back
    // reference before the start of the output.
    let at = format!("{HEADER}DATA binary_compressed\n").len() + 8;
    b[at] = 0x20;
    check("lzf.pcd", b, "LZF data is corrupt");
    let b = pcd_bytes("ascii")
        .split(|&c| c == b'\n')
        .enumerate()
        .map(|(i, l)| {
            if i == 13 {
                b"1 inf 3 0 0 0 0 0 1 0".to_vec()
            } else {
                l.to_vec()
            }
        })
        .collect::<Vec<_>>()
        .join(&b'\n');
    check("inf.pcd", b, "non-finite coordinate at point 2 (line 14)");
    check(
        "noz.pcd",
        b"FIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2\n".to_vec(),
        "no z field",
    );
    check(
        "type.pcd",
        b"FIELDS x y z\nSIZE 4 4 3\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3\n".to_vec(),
        "unsupported TYPE F SIZE 3",
    );
}

#[test]
#[ignore = "reads shared real data; run with --ignored in release"]
fn every_shared_pcd_streams_its_source_count() {
    let Some(root) = real_data::shared_root("scans") else {
        return;
    };
    for (file, n) in [
        ("scans/pcl/room_scan1.pcd", 112586),
        ("scans/pcl/room_scan2.pcd", 112624),
        ("scans/pcl/samp11-utm.pcd", 38010),
        ("scans/pcl/min_cut_segmentation_tutorial.pcd", 9311),
        ("scans/pdal/autzen-utm.pcd", 1065),
    ] {
        let r = describe(&root.join(file)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.count, n, "{file}");
    }
}
