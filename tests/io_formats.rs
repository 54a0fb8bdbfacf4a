//! PLY and XYZ point input on files made here: every encoding, property
//! types and orders, skipped properties/elements, normals, chunking, and the
//! errors a bad file gets.

use std::path::{Path, PathBuf};

use patchgraph::io::{open_points, PointChunk, ReadError, ReadOptions};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn read_all(path: &Path, max: usize) -> Result<PointChunk, ReadError> {
    let mut src = open_points(path, &ReadOptions::default())?;
    let mut all = PointChunk::default();
    let mut chunk = PointChunk::default();
    while src.read_chunk(&mut chunk, max)? {
        assert!(chunk.len() <= max);
        all.xyz.extend_from_slice(&chunk.xyz);
        all.normals.extend_from_slice(&chunk.normals);
    }
    Ok(all)
}

/// UTM-sized points whose coordinates are exact in f64.
fn points(n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|i| {
            let t = i as f64;
            [
                500_000.0 + 0.125 * t,
                5_400_000.0 - 0.0625 * t,
                100.0 + t.sin(),
            ]
        })
        .collect()
}

/// A binary PLY: `uchar flags` and `list uchar int junk` inside the vertex
/// element, `float nx ny nz`, `double z, y, x` in reverse order, colour, and
/// a face element after the vertices plus a `meta` element before them.
fn binary_ply(pts: &[[f64; 3]], big: bool) -> Vec<u8> {
    let enc = if big {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let mut b = format!(
        "ply\nformat {enc} 1.0\ncomment made by a test\nelement meta 2\nproperty short m\n\
         element vertex {}\nproperty uchar flags\nproperty double z\nproperty double y\n\
         property list uchar int junk\nproperty double x\nproperty float nx\nproperty float ny\n\
         property float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
         element face 1\nproperty list uchar int vertex_indices\nend_header\n",
        pts.len()
    )
    .into_bytes();
    macro_rules! put {
        ($v:expr) => {
            if big {
                b.extend_from_slice(&$v.to_be_bytes())
            } else {
                b.extend_from_slice(&$v.to_le_bytes())
            }
        };
    }
    put!(7i16);
    put!(-7i16);
    for (i, p) in pts.iter().enumerate() {
        b.push(i as u8);
        put!(p[2]);
        put!(p[1]);
        let k = (i % 3) as u8;
        b.push(k);
        for j in 0..k {
            put!(j as i32);
        }
        put!(p[0]);
        put!(0.0f32);
        put!(0.6f32);
        put!(0.8f32);
        b.extend_from_slice(&[1, 2, 3]);
    }
    b.push(3);
    for j in 0..3i32 {
        put!(j);
    }
    b
}

#[test]
fn binary_ply_both_endians_any_order_lists_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let pts = points(1000);
    for big in [false, true] {
        let p = write(dir.path(), &format!("b{big}.ply"), &binary_ply(&pts, big));
        let src = open_points(&p, &ReadOptions::default()).unwrap();
        assert_eq!(src.info().count, Some(1000));
        assert_eq!(src.info().format, "PLY");
        drop(src);
        let got = read_all(&p, 33).unwrap();
        assert_eq!(got.xyz, pts, "exact doubles, big={big}");
        assert_eq!(got.normals.len(), 1000);
        assert_eq!(got.normals[999], [0.0, 0.6, 0.8]);
    }
}

#[test]
fn float_ply_with_origin_comment_adds_the_origin_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = b"ply\nformat binary_little_endian 1.0\ncomment origin 500000 5400000 0\n\
        element vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
        .to_vec();
    for v in [1.5f32, -2.25, 3.0, 0.0, 0.0, 0.0] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let p = write(dir.path(), "o.ply", &b);
    let got = read_all(&p, 10).unwrap();
    assert_eq!(
        got.xyz,
        vec![
            [500_001.5, 5_399_997.75, 3.0],
            [500_000.0, 5_400_000.0, 0.0]
        ]
    );
    assert!(got.normals.is_empty());
}

#[test]
fn ascii_ply_with_list_in_vertex_and_faces_after() {
    let dir = tempfile::tempdir().unwrap();
    let text = "ply\r\nformat ascii 1.0\r\nelement vertex 3\r\nproperty int id\r\n\
        property list uchar float extra\r\nproperty float x\r\nproperty float y\r\nproperty double z\r\n\
        element face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n\
        0 2 9 9 1.5 2 3\r\n1 0 -1 -2 -3\r\n\r\n2 1 5 500000.25 5400000.5 7\r\n3 0 1 2\r\n";
    let p = write(dir.path(), "a.ply", text.as_bytes());
    let got = read_all(&p, 2).unwrap();
    assert_eq!(
        got.xyz,
        vec![
            [1.5, 2.0, 3.0],
            [-1.0, -2.0, -3.0],
            [500000.25, 5400000.5, 7.0]
        ]
    );
}

#[test]
fn ply_errors_name_file_and_place() {
    let dir = tempfile::tempdir().unwrap();
    let hdr = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    let cases: Vec<(&str, String, &str)> = vec![
        ("nan.ply", format!("{hdr}1 2 3\n1 nan 3\n"), "vertex 1 (line 9)"),
        ("inf.ply", format!("{hdr}1 2 3\ninf 2 3\n"), "non-finite"),
        ("short.ply", format!("{hdr}1 2 3\n"), "header says 2 points, file holds 1"),
        ("word.ply", format!("{hdr}1 2 3\n1 x 3\n"), "line 9"),
        ("magic.ply", "plx\nformat ascii 1.0\n".into(), "'ply' magic"),
        (
            "type.ply",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty flot x\nend_header\n".into(),
            "line 4: unknown property type \"flot\"",
        ),
        (
            "noz.ply",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n"
                .into(),
            "no z property",
        ),
        ("noend.ply", "ply\nformat ascii 1.0\nelement vertex 1\n".into(), "end_header"),
        (
            "enc.ply",
            "ply\nformat binary_middle_endian 1.0\nend_header\n".into(),
            "unknown format",
        ),
    ];
    for (name, body, want) in cases {
        let p = write(dir.path(), name, body.as_bytes());
        let e = read_all(&p, 100).unwrap_err().to_string();
        assert!(e.contains(name), "{e}");
        assert!(e.contains(want), "{name}: {e}");
        assert!(!e.contains('\n'));
    }
    // Binary: a NaN vertex by index; a body shorter than promised, at open.
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nend_header\n".to_vec();
    for v in [1.0f64, 2.0, 3.0, 4.0, f64::NAN, 6.0] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let p = write(dir.path(), "trunc.ply", &b);
    let e = read_all(&p, 100).unwrap_err();
    assert!(
        matches!(
            e,
            ReadError::Truncated {
                promised: 3,
                found: 2,
                ..
            }
        ),
        "{e}"
    );
    b.extend_from_slice(&[0u8; 24]);
    let p = write(dir.path(), "nanb.ply", &b);
    let e = read_all(&p, 100).unwrap_err().to_string();
    assert!(e.contains("vertex 1"), "{e}");
}

#[test]
fn xyz_separators_comments_normals_and_headers() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "a.XYZ",
        b"# comment\n// another\nx,y,z\n500000.5, 5400000.25, 10\n\n1\t2\t3\n4 5,6\n",
    );
    let got = read_all(&p, 2).unwrap();
    assert_eq!(
        got.xyz,
        vec![
            [500000.5, 5400000.25, 10.0],
            [1.0, 2.0, 3.0],
            [4.0, 5.0, 6.0]
        ]
    );
    assert!(got.normals.is_empty());
    // Six columns with unit normals.
    let p = write(dir.path(), "n.txt", b"0 0 0 0 0 1\n1 1 1 0.6 0.8 0\n");
    let got = read_all(&p, 10).unwrap();
    assert_eq!(got.normals, vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0]]);
    // PTS: count line, then x y z intensity r g b: no normals.
    let p = write(
        dir.path(),
        "s.pts",
        b"2\n1 2 3 -1200 255 0 0\n4 5 6 300 0 255 0\n",
    );
    let got = read_all(&p, 10).unwrap();
    assert_eq!(got.xyz, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    assert!(got.normals.is_empty());
}

#[test]
fn xyz_errors_name_the_line() {
    let dir = tempfile::tempdir().unwrap();
    for (name, body, want) in [
        ("nan.xyz", "1 2 3\n# c\n1 NaN 3\n", "line 3"),
        (
            "inf.xyz",
            "1 2 3\n-inf 2 3\n",
            "non-finite coordinate at line 2",
        ),
        ("two.xyz", "1 2 3\n1 2\n", "line 2: 2 values"),
        (
            "word.xyz",
            "1 2 3\n1 2 zz\n",
            "line 2: \"zz\" is not a number",
        ),
    ] {
        let p = write(dir.path(), name, body.as_bytes());
        let e = read_all(&p, 100).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(want), "{e}");
    }
}

#[test]
fn class_filter_on_formats_without_classes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "a.xyz", b"1 2 3\n");
    let opts = ReadOptions { classes: vec![2] };
    let e = open_points(&p, &opts).err().unwrap();
    assert!(matches!(e, ReadError::NoClassification { .. }));
    assert!(e.to_string().contains("a.xyz"), "{e}");
}

#[test]
fn chunks_are_bounded_and_reused() {
    let dir = tempfile::tempdir().unwrap();
    let pts = points(10_000);
    let p = write(dir.path(), "big.ply", &binary_ply(&pts, false));
    let mut src = open_points(&p, &ReadOptions::default()).unwrap();
    let mut chunk = PointChunk::default();
    let mut sizes = Vec::new();
    while src.read_chunk(&mut chunk, 4096).unwrap() {
        sizes.push(chunk.len());
    }
    assert_eq!(sizes, vec![4096, 4096, 1808]);
    assert!(chunk.xyz.capacity() <= 8192, "chunk memory stays bounded");
}

#[test]
fn unknown_extension_missing_file_directory_and_empty_file() {
    let dir = tempfile::tempdir().unwrap();
    let o = ReadOptions::default();
    let e = open_points(&write(dir.path(), "a.las.bak", b"x"), &o)
        .err()
        .unwrap();
    assert!(matches!(e, ReadError::UnknownFormat { ref extension, .. } if extension == "bak"));
    let e = open_points(&dir.path().join("missing.las"), &o)
        .err()
        .unwrap();
    assert!(matches!(e, ReadError::Io { .. }), "{e}");
    let d = dir.path().join("dir.las");
    std::fs::create_dir(&d).unwrap();
    let e = open_points(&d, &o).err().unwrap();
    assert!(matches!(e, ReadError::NotAFile { .. }), "{e}");
    for name in ["e.las", "e.laz", "e.ply", "e.xyz"] {
        let e = open_points(&write(dir.path(), name, b""), &o)
            .err()
            .unwrap();
        assert!(matches!(e, ReadError::Empty { .. }), "{e}");
    }
}

/// A text file written with decimal commas is refused on its first data
/// line, naming it; comma-separated files with '.' decimals, or with a
/// space after each comma, still read.
#[test]
fn xyz_with_decimal_commas_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "euro.xyz",
        b"# x y z\n499999,949014 5400000,551537 0,823455\n499999,5 5400000,5 -1,25\n",
    );
    let Err(e) = read_all(&p, 100) else {
        panic!("decimal commas were read");
    };
    let msg = e.to_string();
    assert!(
        msg.contains("line 2") && msg.contains("decimal commas"),
        "{msg}"
    );
    for (name, text, first) in [
        (
            "csv.xyz",
            &b"499999.949,5400000.551,0.823\n1.5,2.5,3.5\n"[..],
            [499999.949, 5400000.551, 0.823],
        ),
        ("spaced.xyz", b"1, 2, 3\n4, 5, 6\n", [1.0, 2.0, 3.0]),
        ("semi.xyz", b"1.5;2.5;3.5\n", [1.5, 2.5, 3.5]),
    ] {
        let c = read_all(&write(dir.path(), name, text), 100).unwrap();
        assert_eq!(c.xyz[0], first, "{name}");
    }
}

/// A LAS 1.2 file whose header counts 10 points fewer than it holds (a
/// writer that did not update the count): the reader reads what the
/// header promises, as PDAL and LAStools do, and reports the 10 it left.
#[test]
fn las_with_records_past_its_header_count_reports_them() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/autzen-utm.las");
    let mut b = std::fs::read(src).unwrap();
    assert_eq!((b[24], b[25]), (1, 2), "a LAS 1.2 file: one count field");
    let n = u32::from_le_bytes(b[107..111].try_into().unwrap());
    b[107..111].copy_from_slice(&(n - 10).to_le_bytes());
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "undercount.las", &b);
    let src = open_points(&p, &ReadOptions::default()).unwrap();
    assert_eq!(src.info().count, Some(u64::from(n - 10)));
    assert_eq!(src.info().uncounted, 10);
    assert_eq!(read_all(&p, 100).unwrap().xyz.len(), (n - 10) as usize);
    let w = patchgraph::io::uncounted_warning(&p, src.info().count, src.info().uncounted);
    assert!(
        w.contains("undercount.las") && w.contains("10 more records"),
        "{w}"
    );
    // The files as written: nothing left over, also where an internal
    // waveform packet (LAS 1.3, 160 bytes) or EVLRs (1.4) follow the points.
    for name in ["autzen-utm.las", "simple1_3.las", "1_4_w_evlr.las"] {
        let whole = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(name);
        let src = open_points(&whole, &ReadOptions::default()).unwrap();
        assert_eq!(src.info().uncounted, 0, "{name}");
    }
}
