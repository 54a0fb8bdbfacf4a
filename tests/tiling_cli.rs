//! `patchgraph scan / plan / bucket` on a real UTM LAZ file (tests/data,
//! EPSG:25832): the binary's output, the work directory it leaves, and an
//! exact round trip of the LAS integers through the spill files.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use patchgraph::io::{open_points, PointChunk, ReadOptions};
use patchgraph::tiling;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_patchgraph"))
        .arg("-q")
        .args(args)
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn scan_plan_bucket_round_trip_a_laz_file() {
    let laz = data("32-1-472-150-76.laz");
    let laz_s = laz.to_str().unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let work = tmp.path().join("work");
    let work_s = work.to_str().unwrap();

    let v: serde_json::Value =
        serde_json::from_str(&stdout(&run(&["scan", laz_s, "--json"]))).unwrap();
    assert_eq!(v["total_points"], 5658);
    assert_eq!(
        v["grid"]["nonempty_cells"].as_u64().map(|n| n > 100),
        Some(true)
    );

    let sig = ["--set", "patch.sigma=0.5"];
    let dry = stdout(&run(&[
        &[
            "plan",
            laz_s,
            "--work",
            work_s,
            "--tiles",
            "2x2",
            "--dry-run",
        ][..],
        &sig,
    ]
    .concat()));
    assert!(dry.contains("tiles        4 (regular 2x2)"), "{dry}");
    assert!(dry.contains("dry run: nothing written"), "{dry}");
    assert!(!work.exists());

    let budget = [
        "--set",
        "tiling.max_tile_points=1500",
        "--set",
        "patch.sigma=0.5",
    ];
    let out = stdout(&run(
        &[&["plan", laz_s, "--work", work_s][..], &budget].concat()
    ));
    assert!(out.contains("(kd)") && out.contains("(lossless)"), "{out}");
    let out = stdout(&run(&["bucket", "--work", work_s]));
    assert!(out.contains("5658 read"), "{out}");
    let again = stdout(&run(&["bucket", "--work", work_s]));
    assert!(again.contains("already done"), "{again}");

    // Every LAS integer comes back exactly, once as a core point.
    let (m, _) = tiling::Manifest::load(&work).unwrap();
    assert!(m.tiles.len() >= 4, "{} tiles", m.tiles.len());
    assert_eq!(m.crs, m.inputs[0].crs);
    assert!(m.crs.is_some());
    let q = m.inputs[0].quantization.unwrap();
    let mut src = open_points(&laz, &ReadOptions::default()).unwrap();
    let mut want = Vec::new();
    let mut c = PointChunk::default();
    while src.read_chunk(&mut c, 1000).unwrap() {
        for p in &c.xyz {
            want.push([0, 1, 2].map(|a| ((p[a] - q.offset[a]) / q.scale[a]).round() as i64));
        }
    }
    let mut got = Vec::new();
    for t in &m.tiles {
        let tp = tiling::read_tile(&work, t.id).unwrap();
        for i in 0..tp.len() {
            if tp.is_core[i] {
                got.push(tp.quantized(i));
            }
        }
    }
    want.sort_unstable();
    got.sort_unstable();
    assert_eq!(got.len(), 5658);
    assert_eq!(got, want);
    let distinct: BTreeSet<_> = want.iter().collect();
    assert!(distinct.len() > 5000);

    // Bad options fail early with the reason.
    let o = run(&[
        &["plan", laz_s, "--work", work_s, "--tiles", "500x1"][..],
        &sig,
    ]
    .concat());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("halo width") && err.contains("half the tile size"),
        "{err}"
    );
    let o = run(&["plan", laz_s, "--work", work_s, "--tiles", "0x2"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("0x2"));
    let o = run(&[
        "bucket",
        "--work",
        tmp.path().join("none").to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("run `patchgraph plan"),
        "{o:?}"
    );
}
