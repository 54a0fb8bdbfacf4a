//! `patchgraph info`: text and JSON output on real files.

use std::path::{Path, PathBuf};
use std::process::Command;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn info(args: &[&Path], json: bool) -> (i32, String, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_patchgraph"));
    c.arg("info").args(args);
    if json {
        c.arg("--json");
    }
    let out = c.output().unwrap();
    (
        out.status.code().unwrap(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn text_report_for_a_las_file() {
    let p = data("autzen-utm.las");
    let (code, out, err) = info(&[&p], false);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("format       LAS 1.2, point format 3"),
        "{out}"
    );
    assert!(out.contains("points       1065 (header: 1065)"), "{out}");
    assert!(out.contains("min 493994.87 4877429.62 123.93"), "{out}");
    assert!(out.contains("scale        0.01 0.01 0.01"), "{out}");
    assert!(
        out.contains("crs          EPSG:26910 [GeoTIFF keys]"),
        "{out}"
    );
    assert!(out.contains("1 unclassified: 789; 2 ground: 276"), "{out}");
}

#[test]
fn json_is_an_array_with_one_object_per_file() {
    let a = data("simple.laz");
    let b = data("autzen.copc.laz");
    let (code, out, err) = info(&[&a, &b], true);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let arr = v.as_array().unwrap();
    assert_eq!(arr.len(), 2);
    assert_eq!(arr[0]["format"], "LAZ");
    assert_eq!(arr[0]["count"], 1065);
    assert_eq!(arr[0]["header_count"], 1065);
    assert_eq!(arr[0]["version"], "1.2");
    assert_eq!(arr[0]["point_format"], 3);
    assert_eq!(arr[0]["scale"][0], 0.01);
    assert!(arr[0]["crs"].is_null());
    let classes = arr[0]["classes"].as_array().unwrap();
    assert_eq!(classes.len(), 2);
    assert_eq!(classes[1]["class"], 2);
    assert_eq!(classes[1]["name"], "ground");
    assert_eq!(classes[1]["count"], 276);
    assert_eq!(arr[1]["count"], 107);
    assert_eq!(arr[1]["points_bounds"]["min"][0], 635729.26);
    assert!(arr[1]["crs"].as_str().unwrap().contains("NAVD88"));
}

#[test]
fn one_bad_file_among_good_ones_is_reported_and_the_rest_described() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.xyz");
    std::fs::write(&bad, "1 2 3\n1 2 nan\n").unwrap();
    let good = data("point10.laz");
    let (code, out, err) = info(&[&good, &bad], true);
    assert_eq!(code, 1);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 1);
    assert!(
        err.contains("bad.xyz: non-finite coordinate at line 2"),
        "{err}"
    );
    assert!(err.contains("1 of 2 files could not be read"), "{err}");
}

#[test]
fn ply_and_xyz_reports_count_by_reading() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.xyz");
    std::fs::write(&p, "0 0 0 0 0 1\n2 4 8 1 0 0\n").unwrap();
    let (code, out, err) = info(&[&p], true);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v[0]["format"], "XYZ");
    assert_eq!(v[0]["count"], 2);
    assert!(v[0]["header_count"].is_null());
    assert_eq!(v[0]["normals"], true);
    assert_eq!(
        v[0]["points_bounds"]["max"],
        serde_json::json!([2.0, 4.0, 8.0])
    );
    assert!(v[0]["classes"].is_null());
}
