//! A full disk and a read-only work directory during `tile --all`: a clear
//! error naming the file, no temporary left behind, no finished tile lost,
//! and after space returns the same command finishes with the same bytes
//! as an undisturbed run (issue #6, faults).
//!
//! Needs root and `unshare -m` (a private mount namespace holding a small
//! tmpfs, so nothing leaks into the machine's mounts). CI runs as root; where
//! either is missing the test says so loudly and passes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SIGMA: [&str; 2] = ["--set", "patch.sigma=0.1"];

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_patchgraph"))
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

fn tile_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .map(|r| {
            r.filter_map(|e| e.ok())
                .map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    (name, std::fs::read(e.path()).unwrap_or_default())
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

fn namespaces_available() -> bool {
    Command::new("unshare")
        .args(["-m", "sh", "-c", "mount -t tmpfs -o size=1m tmpfs /mnt"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Runs `script` in a private mount namespace with `PG` (the binary), `SRC`
/// (a planned and bucketed work dir) and `OUT` (a directory on the real
/// disk) in its environment.
fn in_namespace(script: &str, src: &Path, out: &Path) -> Output {
    Command::new("unshare")
        .args(["-m", "bash", "-c", script])
        .env("PG", env!("CARGO_BIN_EXE_patchgraph"))
        .env("SRC", src)
        .env("OUT", out)
        .output()
        .expect("spawn unshare")
}

#[test]
#[ignore]
fn full_disk_and_read_only_work_dir_lose_no_finished_tile() {
    if !namespaces_available() {
        eprintln!(
            "\n!!! SKIPPED full_disk_and_read_only_work_dir_lose_no_finished_tile: needs root and \
             `unshare -m` to mount a small tmpfs\n"
        );
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let scene = d.path().join("scene");
    ok(bin()
        .args([
            "-q",
            "gen",
            "block",
            "--n",
            "30000",
            "--formats",
            "las",
            "--out",
        ])
        .arg(&scene));
    let las: PathBuf = scene.join("points.las");
    // The undisturbed reference: every tile result of a 3x3 plan.
    let reference = d.path().join("ref");
    ok(bin()
        .arg("-q")
        .args(SIGMA)
        .arg("plan")
        .arg(&las)
        .args(["--tiles", "3x3", "--work"])
        .arg(&reference));
    ok(bin()
        .arg("-q")
        .args(SIGMA)
        .args(["bucket", "--work"])
        .arg(&reference));
    // A copy of the planned and bucketed state, before any tile ran.
    let planned = d.path().join("planned");
    std::fs::create_dir(&planned).unwrap();
    for f in ["scan.json", "manifest.json", "bucket.json"] {
        std::fs::copy(reference.join(f), planned.join(f)).unwrap();
    }
    std::fs::create_dir(planned.join("spill")).unwrap();
    for e in std::fs::read_dir(reference.join("spill")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), planned.join("spill").join(e.file_name())).unwrap();
    }
    ok(bin()
        .args(["-q", "--threads", "1"])
        .args(SIGMA)
        .args(["tile", "--all", "--work"])
        .arg(&reference));
    let want = tile_files(&reference.join("tiles"));
    assert_eq!(want.len(), 9);

    // Tile 1 finishes, then the disk fills up (a tmpfs shrunk to what is
    // used plus 40 KiB, less than the remaining results need), then the
    // file system turns read-only. The work dir is copied out after each
    // failure so the test can look at it.
    let out = d.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let script = r#"
set -u
M=$(mktemp -d)
mount -t tmpfs -o size=8m tmpfs "$M" || exit 90
cp -a "$SRC" "$M/w"
"$PG" -q --set patch.sigma=0.1 tile --id 1 --work "$M/w" || exit 91
used=$(df -k --output=used "$M" | tail -1)
mount -o remount,size=$((used + 40))k "$M" || exit 92
"$PG" -q --threads 1 --set patch.sigma=0.1 tile --all --work "$M/w" 2> "$OUT/full.err"
echo $? > "$OUT/full.code"
cp -a "$M/w/tiles" "$OUT/full.tiles"
mount -o remount,ro "$M" || exit 93
"$PG" -q --threads 1 --set patch.sigma=0.1 tile --all --work "$M/w" 2> "$OUT/ro.err"
echo $? > "$OUT/ro.code"
cp -a "$M/w/tiles" "$OUT/ro.tiles"
umount "$M"
"#;
    let o = in_namespace(script, &planned, &out);
    assert!(
        o.status.success(),
        "namespace script failed ({:?}): {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap();
    for (case, message) in [
        ("full", "No space left on device"),
        ("ro", "Read-only file system"),
    ] {
        assert_eq!(
            read(&format!("{case}.code")).trim(),
            "1",
            "{case}: exit code"
        );
        let err = read(&format!("{case}.err"));
        assert_eq!(err.lines().count(), 1, "{case}: one line: {err}");
        assert!(
            err.contains(message) && err.contains("/tiles/t0000") && err.contains(".pgtile"),
            "{case}: {err}"
        );
        let got = tile_files(&out.join(format!("{case}.tiles")));
        assert!(
            got.iter().all(|(n, _)| !n.ends_with(".tmp")),
            "{case}: temporaries left: {:?}",
            got.iter().map(|g| &g.0).collect::<Vec<_>>()
        );
        // Whatever finished is byte-identical to the reference, tile 1 included.
        assert!(
            got.iter().any(|(n, _)| n == "t000001.pgtile"),
            "{case}: tile 1 lost"
        );
        for (name, bytes) in &got {
            let r = want.iter().find(|(n, _)| n == name).expect("a known tile");
            assert!(&r.1 == bytes, "{case}: {name} differs from the reference");
        }
        assert!(got.len() < 9, "{case}: the disk was never full");
    }

    // Space is back (the work dir on the real disk): the same command
    // finishes the rest, and every result equals the reference.
    let resumed = d.path().join("resumed");
    std::fs::create_dir(&resumed).unwrap();
    for f in ["scan.json", "manifest.json", "bucket.json"] {
        std::fs::copy(planned.join(f), resumed.join(f)).unwrap();
    }
    std::fs::rename(planned.join("spill"), resumed.join("spill")).unwrap();
    std::fs::rename(out.join("full.tiles"), resumed.join("tiles")).unwrap();
    ok(bin()
        .args(["-q", "--threads", "2"])
        .args(SIGMA)
        .args(["tile", "--all", "--work"])
        .arg(&resumed));
    assert!(tile_files(&resumed.join("tiles")) == want);
}
