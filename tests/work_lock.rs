//! The work-directory lock seen from the binary (issue #6 item 5, #7): a
//! stage that rewrites the directory is refused while another process holds
//! it, naming that process, before it changes any file; the per-tile
//! commands of a job array share the directory and refuse only their own
//! tile. The test process holds the locks ([`WorkLock`]) as the running
//! process would.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::SystemTime;

use patchgraph::tiling::WorkLock;

const SIGMA: [&str; 2] = ["--set", "patch.sigma=0.5"];

fn laz() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/32-1-472-150-76.laz")
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_patchgraph"));
    c.arg("-q").args(SIGMA);
    c
}

fn ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("spawn patchgraph");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A planned (2x2) and bucketed work directory.
fn bucketed(root: &Path) -> PathBuf {
    let work = root.join("work");
    ok(bin()
        .arg("plan")
        .arg(laz())
        .args(["--tiles", "2x2", "--work"])
        .arg(&work));
    ok(bin().args(["bucket", "--work"]).arg(&work));
    work
}

/// Every file under `dir` with its bytes and modification time.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, (Vec<u8>, SystemTime)> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let e = e.unwrap();
            let meta = e.metadata().unwrap();
            if meta.is_dir() {
                stack.push(e.path());
                out.insert(e.path(), (Vec::new(), meta.modified().unwrap()));
            } else {
                let bytes = std::fs::read(e.path()).unwrap();
                out.insert(e.path(), (bytes, meta.modified().unwrap()));
            }
        }
    }
    out
}

/// Asserts `out` is the one-line refusal of `work` by this process.
fn assert_refused(out: &Output, work: &Path, what: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "exit code; stderr: {err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    let pid = format!("pid {} on host ", std::process::id());
    assert!(
        err.contains(&work.display().to_string())
            && err.contains(&format!("{what} is in use by"))
            && err.contains(&pid)
            && err.contains("refused before changing anything"),
        "{err}"
    );
}

#[test]
fn a_held_work_dir_refuses_bucket_stitch_plan_and_reconstruct_and_changes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let work = bucketed(d.path());
    ok(bin().args(["tile", "--all", "--work"]).arg(&work));
    // Bucket done, tiles done: every command below would rewrite something
    // (bucket after the plan changes, stitch, a new plan, a reconstruct).
    std::fs::remove_file(work.join("bucket.json")).unwrap();
    let held = WorkLock::exclusive(&work).unwrap();
    assert!(held.is_held());
    let before = snapshot(&work);
    let out = d.path().join("out.ply");
    for args in [
        vec!["bucket", "--work"],
        vec!["stitch", "--work"],
        vec!["mesh", "--prepare", "--work"],
        vec!["mesh", "--id", "0", "--work"],
        vec!["tile", "--id", "1", "--work"],
    ] {
        let o = bin().args(&args).arg(&work).output().unwrap();
        assert_refused(&o, &work, "the work directory");
        assert!(snapshot(&work) == before, "{args:?} changed the work dir");
    }
    let o = bin()
        .arg("plan")
        .arg(laz())
        .args(["--tiles", "3x3", "--work"])
        .arg(&work)
        .output()
        .unwrap();
    assert_refused(&o, &work, "the work directory");
    let o = bin()
        .arg("reconstruct")
        .arg(laz())
        .arg("-o")
        .arg(&out)
        .args(["--tiles", "2x2", "--work"])
        .arg(&work)
        .output()
        .unwrap();
    assert_refused(&o, &work, "the work directory");
    assert!(snapshot(&work) == before, "plan or reconstruct changed it");
    assert!(!out.exists());
    // A dry run and the read-only commands take no lock.
    ok(bin()
        .arg("plan")
        .arg(laz())
        .args(["--tiles", "3x3", "--dry-run", "--work"])
        .arg(&work));
    assert!(snapshot(&work) == before);
    // Let go: the same bucket runs (the kernel would do this for a killed
    // holder too).
    drop(held);
    ok(bin().args(["bucket", "--work"]).arg(&work));
    assert!(work.join("bucket.json").exists());
}

#[test]
fn tile_tasks_share_the_work_dir_and_refuse_only_their_own_tile() {
    let d = tempfile::tempdir().unwrap();
    let work = bucketed(d.path());
    // Another array task holds the directory shared and is computing tile 2.
    let shared = WorkLock::shared(&work).unwrap();
    let tile2 = WorkLock::tile(&work, 2).unwrap();
    assert!(shared.is_held() && tile2.is_held());
    // Two more tasks on tiles 0 and 1, at the same time.
    let spawn = |id: &str| {
        bin()
            .args(["tile", "--id", id, "--work"])
            .arg(&work)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn("0"), spawn("1"));
    for (id, child) in [(0, a), (1, b)] {
        let o = child.wait_with_output().unwrap();
        assert!(
            o.status.success(),
            "tile {id}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(patchgraph::pipeline::tiled::tile_result_path(&work, id).exists());
    }
    // Tile 2 is refused to a second task, naming the holder, and `--all`
    // computes the others but fails on it.
    let tile2_result = patchgraph::pipeline::tiled::tile_result_path(&work, 2);
    let o = bin()
        .args(["tile", "--id", "2", "--work"])
        .arg(&work)
        .output()
        .unwrap();
    assert_refused(&o, &work, "tile 2");
    let o = bin()
        .args(["tile", "--all", "--work"])
        .arg(&work)
        .output()
        .unwrap();
    assert_refused(&o, &work, "tile 2");
    assert!(patchgraph::pipeline::tiled::tile_result_path(&work, 3).exists());
    assert!(!tile2_result.exists());
    // A stage that needs the directory alone names the task on tile 2.
    let o = bin()
        .args(["stitch", "--work"])
        .arg(&work)
        .output()
        .unwrap();
    assert_refused(&o, &work, "the work directory");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("per-tile jobs holding it shared (tile 2: pid"),
        "{err}"
    );
    drop(tile2);
    ok(bin().args(["tile", "--id", "2", "--work"]).arg(&work));
    // Shared holders left: stitch still refused, without a tile to name.
    let o = bin()
        .args(["stitch", "--work"])
        .arg(&work)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("in use by per-tile jobs"), "{err}");
    drop(shared);
    ok(bin().args(["stitch", "--work"]).arg(&work));
}

/// A plan or tiled reconstruct that fails on its input before writing
/// anything leaves no work directory behind if it made it (only the lock
/// file would be in it); a directory that was there stays.
#[test]
fn a_failed_plan_removes_the_work_directory_it_made() {
    let root = tempfile::tempdir().unwrap();
    let missing = root.path().join("missing.laz");
    for (name, args) in [
        ("plan", vec!["plan".to_string()]),
        (
            "reconstruct",
            ["reconstruct", "-o", "m.ply", "--tiles", "2x2"]
                .map(String::from)
                .to_vec(),
        ),
    ] {
        let work = root.path().join(format!("w_{name}"));
        let out = bin()
            .current_dir(root.path())
            .args(&args)
            .arg(&missing)
            .arg("--work")
            .arg(&work)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{name}");
        assert!(!work.exists(), "{name} left {}", work.display());
    }
    let kept = root.path().join("kept");
    std::fs::create_dir(&kept).unwrap();
    let out = bin()
        .arg("plan")
        .arg(&missing)
        .arg("--work")
        .arg(&kept)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(kept.is_dir());
}
