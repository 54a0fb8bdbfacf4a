//! `patchgraph gen` end to end: a scene directory the `info` of which
//! matches, and usage errors (exit code 2) that name the bad value.

use std::process::Command;

fn gen(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_patchgraph"))
        .arg("gen")
        .args(args)
        .arg("--quiet")
        .output()
        .unwrap()
}

#[test]
fn gen_writes_a_scene_directory_and_a_json_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stairs");
    let o = gen(&[
        "stairs",
        "--mode",
        "tls",
        "--n",
        "5e3",
        "--noise-abs",
        "0.001",
        "--seed",
        "4",
        "--stations",
        "1",
        "--offset",
        "0,0,0",
        "--formats",
        "laz,xyz",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // --quiet: nothing on stderr; one JSON line on stdout
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rep["scene"], "stairs");
    let n = rep["n_points"].as_u64().unwrap();
    assert!((4000..6000).contains(&n), "{n}");
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("scene.json")).unwrap()).unwrap();
    assert_eq!(j["tls"]["scanners"].as_array().unwrap().len(), 1);
    let (az, el) = (
        j["tls"]["az_step_deg"].as_f64().unwrap(),
        j["tls"]["el_step_deg"].as_f64().unwrap(),
    );
    assert!((az / el - 4.0).abs() < 1e-12, "pan step = 4 x tilt step");
    assert_eq!(j["noise_sigma"].as_f64(), Some(0.001));
    let xyz = std::fs::read_to_string(out.join("points.xyz")).unwrap();
    assert_eq!(xyz.lines().count() as u64, n);
    assert!(!out.join("points.las").exists() && !out.join("points.ply").exists());
    let r = las::Reader::from_path(out.join("points.laz")).unwrap();
    assert_eq!(r.header().number_of_points(), n);
}

#[test]
fn gen_refuses_bad_arguments_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap().to_string();
    for (args, needle) in [
        (vec!["pyramid", "--out", &out], "pyramid"),
        (vec!["cube", "--n", "0", "--out", &out], "--n 0"),
        (
            vec!["cube", "--offset", "1,2", "--out", &out],
            "--offset 1,2",
        ),
        (vec!["cube", "--formats", "las,e57", "--out", &out], "e57"),
        (vec!["cube", "--sharp-deg", "200", "--out", &out], "200"),
        (vec!["cube", "--noise=-1", "--out", &out], "--noise -1"),
        (vec!["cube", "--noise", "nan", "--out", &out], "--noise NaN"),
        (
            vec!["cube", "--noise-abs=-0.5", "--out", &out],
            "--noise-abs -0.5",
        ),
    ] {
        let o = gen(&args);
        // Usage errors, as the README's exit codes say.
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// `kill -9` while gen writes its point files leaves no temporary behind
/// and no partial point file: LAS, LAZ and PLY are written to unnamed
/// files (`O_TMPFILE`) that get their names only when complete (the LAS
/// and LAZ sinks had named `.points.las.PID.tmp` files, left by a kill).
#[cfg(target_os = "linux")]
#[test]
fn a_killed_gen_leaves_no_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scene");
    let mut child = Command::new(env!("CARGO_BIN_EXE_patchgraph"))
        .args([
            "-q",
            "gen",
            "cube",
            "--n",
            "3000000",
            "--formats",
            "las,laz,ply",
        ])
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The ground-truth files come first; the point files take seconds
    // more (three million points into three formats).
    let t0 = std::time::Instant::now();
    while !out.join("scene.json").exists() && !out.join("gt_mesh.ply").exists() {
        assert!(t0.elapsed().as_secs() < 120, "gen never started");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(!status.success(), "gen finished before the kill");
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        !out.join("scene.json").exists(),
        "gen finished before the kill: {names:?}"
    );
    assert!(
        names
            .iter()
            .all(|n| !n.starts_with('.') && !n.starts_with("points.")),
        "left behind: {names:?}"
    );
}
