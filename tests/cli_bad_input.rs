//! Bad input through the real binary: each case exits with status 1 and a
//! single stderr line that names the file and says what is wrong; nothing
//! panics.

use std::path::{Path, PathBuf};
use std::process::Command;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// Runs `patchgraph info <path>` and checks the failure; returns stderr.
fn fails(path: &Path, want: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_patchgraph"))
        .arg("info")
        .arg(path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "stderr: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err:?}");
    assert!(err.starts_with("patchgraph: error: "), "{err}");
    assert!(
        err.contains(&path.display().to_string()),
        "names the file: {err}"
    );
    for w in want {
        assert!(err.contains(w), "wanted {w:?} in {err}");
    }
    assert!(out.stdout.is_empty());
    err
}

/// `patchgraph -q ARGS` run in `dir`.
fn run_in(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_patchgraph"))
        .arg("-q")
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// The judge-style cube scene of `n` points in `formats` under `dir/out`.
fn gen_cube(dir: &Path, n: u32, formats: &str, out: &str) {
    let o = run_in(
        dir,
        &[
            "gen",
            "cube",
            "--n",
            &n.to_string(),
            "--formats",
            formats,
            "--out",
            out,
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Runs each `(args, exit code, message part)` in `dir` (args split at
/// spaces) and checks it fails with that code and says that.
fn expect_failures(dir: &Path, cases: &[(&str, i32, &str)]) {
    for &(args, code, want) in cases {
        let args: Vec<&str> = args.split(' ').collect();
        let o = run_in(dir, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

fn truncated_copy(dir: &Path, name: &str, keep: usize) -> PathBuf {
    let bytes = std::fs::read(data(name)).unwrap();
    let p = dir.join(format!("cut-{name}"));
    std::fs::write(&p, &bytes[..keep]).unwrap();
    p
}

#[test]
fn empty_file() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["empty.las", "empty.laz", "empty.ply", "empty.xyz"] {
        let p = dir.path().join(name);
        std::fs::write(&p, b"").unwrap();
        fails(&p, &["file is empty"]);
    }
}

#[test]
fn truncated_las_reports_promised_and_held_counts() {
    let dir = tempfile::tempdir().unwrap();
    // autzen-utm.las: 1065 PF3 records of 34 bytes after 1,207 header bytes.
    let p = truncated_copy(dir.path(), "autzen-utm.las", 20_000);
    let held = (20_000 - 1_207) / 34;
    fails(
        &p,
        &[&format!(
            "truncated: header says 1065 points, file holds {held}"
        )],
    );
    // Cut inside the header itself.
    let p = truncated_copy(dir.path(), "1.2_3.las", 100);
    fails(&p, &["too short for a LAS header"]);
}

#[test]
fn truncated_laz_reports_the_failing_point() {
    let dir = tempfile::tempdir().unwrap();
    let p = truncated_copy(dir.path(), "simple.laz", 9_000);
    let err = fails(&p, &["LAZ data is corrupt or truncated", "(of 1065)"]);
    // The index of the first point that could not be decoded.
    let at: u64 = err
        .split("decoding point ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no point index in {err}"));
    assert!(at > 0 && at < 1065, "{at}");
}

#[test]
fn non_finite_coordinates_in_ply_and_xyz() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("nan.ply");
    std::fs::write(
        &p,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 1 1\n2 inf 2\n",
    )
    .unwrap();
    fails(&p, &["non-finite coordinate", "vertex 2", "line 10"]);
    let p = dir.path().join("nan.xyz");
    std::fs::write(&p, "1 2 3\n4 5 6\n7 nan 9\n").unwrap();
    fails(&p, &["non-finite coordinate at line 3"]);
}

#[test]
fn malformed_ply_header() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.ply");
    std::fs::write(
        &p,
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float\nend_header\n1\n",
    )
    .unwrap();
    fails(&p, &["bad header", "line 5", "malformed property"]);
}

#[test]
fn unknown_extension() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("scan.e57");
    std::fs::write(&p, b"whatever").unwrap();
    fails(&p, &["unknown file extension \"e57\""]);
}

#[test]
fn missing_or_unreadable_path() {
    let dir = tempfile::tempdir().unwrap();
    fails(&dir.path().join("nope.las"), &["No such file or directory"]);
    // Running as root, permissions do not stop reads: a directory where a
    // file is expected is the unreadable case.
    let d = dir.path().join("folder.laz");
    std::fs::create_dir(&d).unwrap();
    fails(&d, &["is a directory, not a file"]);
}

#[test]
fn not_a_las_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("fake.las");
    std::fs::write(&p, vec![b'x'; 400]).unwrap();
    fails(&p, &["not a LAS file"]);
}

#[test]
fn corrupt_laz_that_trips_an_assertion_inside_laz() {
    // Flipping this byte of simple.laz makes laz 0.13 hit an internal
    // `debug_assert!` (out-of-range symbol) in a debug build; it must
    // surface as a read error, not a panic. A release build of laz skips
    // the assertion and runs out of input instead: the same error kind,
    // another cause, so the cause is checked only where the assertion is.
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(data("simple.laz")).unwrap();
    bytes[2194] ^= 0xFF;
    let p = dir.path().join("corrupt.laz");
    std::fs::write(&p, &bytes).unwrap();
    let cause = if cfg!(debug_assertions) {
        "decoder rejected the data"
    } else {
        "failed to fill whole buffer"
    };
    fails(
        &p,
        &["LAZ data is corrupt or truncated", "(of 1065)", cause],
    );
}

/// Output folders that do not exist yet are created (the README's first
/// command writes into `out/` of a fresh clone); a folder that cannot be
/// created is an error naming it, before any work.
#[test]
fn missing_output_folders_are_created_and_impossible_ones_named() {
    let d = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| run_in(d.path(), args);
    gen_cube(d.path(), 3000, "xyz", "scene");
    let o = run(&[
        "reconstruct",
        "scene/points.xyz",
        "-o",
        "out/a/mesh.ply",
        "--features",
        "out/b/lines.ply",
        "--report",
        "out/c/run.json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["out/a/mesh.ply", "out/b/lines.ply", "out/c/run.json"] {
        assert!(d.path().join(f).is_file(), "{f}");
    }
    // A plain file where a folder must go.
    std::fs::write(d.path().join("blocker"), b"x").unwrap();
    let o = run(&["reconstruct", "scene/points.xyz", "-o", "blocker/mesh.ply"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("blocker: cannot create the output folder"),
        "{err}"
    );
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}

/// Output paths are checked before the input is read, and refused with
/// exit code 2 when they cannot be right: a mesh output without a mesh
/// extension, an output that names the input (through another spelling
/// or a link too) or another output, a directory; an input given twice
/// (reconstruct, plan) likewise. Output folders a failed run made are
/// removed again. A folder that takes no
/// files is a run error (1), also before any work. Nothing is written.
/// Where the input does not matter the cases name one that does not
/// exist: an error about the output, not the input, shows the order.
#[test]
fn impossible_outputs_are_refused_before_the_run() {
    let d = tempfile::tempdir().unwrap();
    gen_cube(d.path(), 3000, "ply", "scene");
    let input = d.path().join("scene/points.ply");
    let before = std::fs::read(&input).unwrap();
    std::fs::create_dir(d.path().join("adir.ply")).unwrap();
    let mut cases = vec![
        (
            "reconstruct absent.ply -o mesh.stl",
            2,
            "mesh.stl: unknown output extension",
        ),
        (
            "reconstruct absent.ply -o m.ply --features l.txt",
            2,
            "l.txt: unknown output extension",
        ),
        (
            "reconstruct scene/points.ply -o scene/points.ply",
            2,
            "as an input",
        ),
        (
            "reconstruct scene/points.ply -o scene/../scene/points.ply",
            2,
            "as an input",
        ),
        (
            "reconstruct absent.ply -o m.ply --features m.ply",
            2,
            "as another output",
        ),
        (
            "reconstruct absent.ply -o m.ply --report m.ply",
            2,
            "as another output",
        ),
        (
            "reconstruct absent.ply -o adir.ply",
            2,
            "adir.ply: is a directory",
        ),
        (
            "features scene/points.ply -o scene/points.ply",
            2,
            "as an input",
        ),
        // Its folders are made before the input is read, and removed again
        // when the run fails (the check of files left below).
        (
            "reconstruct absent.ply -o new/deep/m.ply --report new/other/r.json",
            1,
            "absent.ply",
        ),
        (
            "reconstruct scene/points.ply ./scene/points.ply -o m.ply",
            2,
            "given twice as an input",
        ),
        (
            "plan scene/points.ply scene/../scene/points.ply --work w --dry-run",
            2,
            "given twice as an input",
        ),
        (
            "reconstruct absent.ply -o /proc/m.ply",
            1,
            "/proc: cannot write into the output folder",
        ),
        (
            "reconstruct absent.ply -o m.ply --report /proc/r.json",
            1,
            "/proc: cannot write into",
        ),
    ];
    let mut expect_left = vec!["adir.ply", "scene"];
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink("scene/points.ply", d.path().join("link.ply")).unwrap();
        cases.push(("reconstruct scene/points.ply -o link.ply", 2, "as an input"));
        expect_left.insert(1, "link.ply");
    }
    expect_failures(d.path(), &cases);
    assert!(
        std::fs::read(&input).unwrap() == before,
        "the input was touched"
    );
    let mut left: Vec<String> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, expect_left, "files left behind");
}

/// `--threads` takes 0 (one per core) to 1024; more is refused at once
/// (5 000 threads made a 60 k-point run take minutes).
#[test]
fn thread_counts_past_the_limit_are_refused() {
    for (n, code) in [("5000", 2), ("1025", 2), ("many", 2)] {
        let o = Command::new(env!("CARGO_BIN_EXE_patchgraph"))
            .args(["-q", "--threads", n, "reconstruct", "absent.ply", "-o"])
            .arg(std::env::temp_dir().join("never-written.ply"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{n}: {err}");
        assert!(err.contains("--threads"), "{n}: {err}");
    }
}

/// `render` draws meshes into PNG files: a point cloud (no faces), a point
/// format, an output that is not .png and a camera or size it cannot use
/// are refused with what is wrong, and nothing is written.
#[test]
fn render_refuses_what_it_cannot_draw() {
    let d = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| run_in(d.path(), args);
    gen_cube(d.path(), 2000, "ply,las", "s");
    let cases = [
        (
            "render s/points.ply -o a.png",
            1,
            "holds no faces (2000 vertices)",
        ),
        (
            "render s/points.las -o a.png",
            1,
            "unknown mesh file extension \"las\" (expected .ply or .obj)",
        ),
        (
            "render s/gt_mesh.ply -o a.jpg",
            2,
            "render writes PNG images",
        ),
        (
            "render s/gt_mesh.ply -o a.png --azimuth nan",
            2,
            "expected a finite number",
        ),
        ("render s/gt_mesh.ply -o a.png --width 0", 2, "16..=8192"),
    ];
    expect_failures(d.path(), &cases);
    assert!(!d.path().join("a.png").exists() && !d.path().join("a.jpg").exists());
    let o = run(&[
        "render",
        "s/gt_mesh.ply",
        "-o",
        "a.png",
        "--width",
        "64",
        "--height",
        "48",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = std::fs::read(d.path().join("a.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}
