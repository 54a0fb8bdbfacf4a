//! Every LAS version × point format the spec allows, as LAS and LAZ, written
//! with the `las` crate: `open_points` must stream the same coordinates
//! (bit for bit) and classifications as the crate's own `Point` decoder,
//! with and without a class filter.

use std::path::Path;

use las::point::{Classification, Format};
use patchgraph::io::{open_points, PointChunk, ReadOptions};

const N: u64 = 3000;

fn write(path: &Path, minor: u8, pf: u8) {
    let mut b = las::Builder::from((1, minor));
    b.point_format = Format::new(pf).unwrap();
    b.transforms = las::Vector {
        x: las::Transform {
            scale: 0.001,
            offset: 500_000.0,
        },
        y: las::Transform {
            scale: 0.002,
            offset: 5_400_000.0,
        },
        z: las::Transform {
            scale: 0.0005,
            offset: -12.5,
        },
    };
    let f = b.point_format;
    let mut w = las::Writer::from_path(path, b.into_header().unwrap()).unwrap();
    let classes = [1u8, 2, 3, 6, 9];
    for i in 0..N {
        let t = i as f64;
        w.write_point(las::Point {
            x: 500_000.0 + 0.01 * t + (t * 0.37).sin(),
            y: 5_400_000.0 - 0.02 * t,
            z: 100.0 + (t * 0.01).cos() * 5.0,
            return_number: 1,
            number_of_returns: 1,
            classification: Classification::new(classes[(i % 5) as usize]).unwrap(),
            gps_time: f.has_gps_time.then_some(t),
            color: f.has_color.then_some(las::Color::new(1, 2, 3)),
            nir: f.has_nir.then_some(7),
            waveform: f.has_waveform.then(Default::default),
            ..Default::default()
        })
        .unwrap();
    }
    w.close().unwrap();
}

fn ours(path: &Path, classes: Vec<u8>) -> Vec<([u64; 3], u8)> {
    let mut src = open_points(path, &ReadOptions { classes }).unwrap();
    let mut chunk = PointChunk::default();
    let mut v = Vec::new();
    while src.read_chunk(&mut chunk, 777).unwrap() {
        for (p, c) in chunk.xyz.iter().zip(&chunk.classification) {
            v.push((p.map(f64::to_bits), *c));
        }
    }
    v
}

fn theirs(path: &Path) -> Vec<([u64; 3], u8)> {
    let mut r = las::Reader::from_path(path).unwrap();
    r.read_all()
        .unwrap()
        .points()
        .map(|p| {
            let p = p.unwrap();
            (
                [p.x, p.y, p.z].map(f64::to_bits),
                u8::from(p.classification),
            )
        })
        .collect()
}

#[test]
fn every_version_and_point_format_as_las_and_laz() {
    let dir = tempfile::tempdir().unwrap();
    let combos: &[(u8, &[u8])] = &[
        (0, &[0, 1]),
        (1, &[0, 1]),
        (2, &[0, 1, 2, 3]),
        (3, &[0, 1, 2, 3, 4, 5]),
        (4, &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]),
    ];
    let mut done = 0;
    for &(minor, pfs) in combos {
        for &pf in pfs {
            for ext in ["las", "laz"] {
                let p = dir.path().join(format!("v1{minor}_pf{pf}.{ext}"));
                write(&p, minor, pf);
                let src = open_points(&p, &ReadOptions::default()).unwrap();
                assert_eq!(src.info().point_format, Some(pf));
                assert_eq!(src.info().count, Some(N));
                assert_eq!(src.info().format, ext.to_uppercase());
                drop(src);
                let want = theirs(&p);
                assert_eq!(want.len() as u64, N);
                assert_eq!(ours(&p, Vec::new()), want, "{}", p.display());
                let kept: Vec<_> = want.iter().copied().filter(|(_, c)| *c == 6).collect();
                assert_eq!(kept.len() as u64, N / 5);
                assert_eq!(ours(&p, vec![6]), kept, "{}", p.display());
                done += 1;
            }
        }
    }
    assert_eq!(done, 2 * (2 + 2 + 4 + 6 + 11));
}
