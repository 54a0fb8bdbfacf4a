//! `patchgraph slurm` end to end.
//!
//! Without a cluster: the command on a planned and bucketed work directory
//! writes scripts that bash accepts, a `submit.sh`, and prints the plan.
//!
//! With a real SLURM (`PATCHGRAPH_SLURM_TEST=1`, set by
//! `tools/slurm-test.sh` after it has started a single-node cluster): the
//! chain runs under sbatch with a stand-in for the per-tile stage commands
//! (a bash script honouring the stage contract: idempotent, done markers,
//! atomic renames), one tile task is cancelled mid-run, and
//! `--resubmit-failed --submit` must finish the chain with the same bytes
//! as a clean run, running no finished tile again. The work directory path
//! has spaces in it. Unset, the cluster test says so and returns.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use patchgraph::io::{MemorySource, PointSource, ReadError, ReadOptions};
use patchgraph::pipeline::slurm::JobsFile;
use patchgraph::progress::Silent;
use patchgraph::tiling::{self, BucketOptions, PlanOptions};
use patchgraph::Config;

const EXE: &str = env!("CARGO_BIN_EXE_patchgraph");

fn points() -> Vec<[f64; 3]> {
    let mut v = Vec::new();
    for i in 0..80 {
        for j in 0..60 {
            let (x, y) = (i as f64 * 0.25, j as f64 * 0.25);
            v.push([500_000.0 + x, 5_400_000.0 + y, (x * 0.3).sin()]);
        }
    }
    v
}

/// plan (2x2) + bucket of a fixed cloud into `work`, through the library.
fn planned_work_dir(work: &Path) -> tiling::Manifest {
    let cfg = Config::default()
        .with_overrides(&["patch.sigma=0.5", "tiling.zstd_level=1"])
        .unwrap();
    let open = |p: &Path, _: &ReadOptions| -> Result<Box<dyn PointSource>, ReadError> {
        Ok(Box::new(MemorySource::new(&p.to_string_lossy(), points())))
    };
    let opts = PlanOptions {
        tiles: Some((2, 2)),
        dry_run: false,
        ..PlanOptions::default()
    };
    let rep = tiling::plan_work_dir(work, &[PathBuf::from("cloud")], &open, &cfg, &opts, &Silent)
        .unwrap();
    tiling::bucket(work, &cfg, &open, &BucketOptions { workers: 1 }, &Silent).unwrap();
    rep.manifest
}

fn patchgraph(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(EXE).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn scripts_without_a_cluster() {
    let tmp = tempfile::tempdir().unwrap();
    let work = tmp.path().join("work dir");
    let m = planned_work_dir(&work);
    assert_eq!(m.tiles.len(), 4);
    let w = work.to_str().unwrap();
    let (ok, out, err) = patchgraph(&[
        "slurm",
        "--work",
        w,
        "--set",
        "tiling.zstd_level=1",
        "--set",
        "tiling.mesh=tiles",
    ]);
    assert!(ok, "{err}");
    let dir = work.join("slurm");
    // bucket is done: no bucket script; the arrays cover the 4 tiles.
    assert!(!dir.join("1-bucket.sbatch").exists());
    // Per-tile meshing: a mesh array, its seams prepared once by stitch.
    assert!(dir.join("4-mesh.sbatch").exists());
    let stitch = std::fs::read_to_string(dir.join("3-stitch.sbatch")).unwrap();
    assert!(
        stitch.contains(&format!("mesh --work '{w}' --prepare")),
        "{stitch}"
    );
    let stages = vec!["2-tile", "3-stitch", "4-mesh", "5-merge"];
    for s in stages {
        let p = dir.join(format!("{s}.sbatch"));
        let text = std::fs::read_to_string(&p).unwrap();
        let st = Command::new("bash").arg("-n").arg(&p).status().unwrap();
        assert!(st.success(), "{s}: bash -n failed");
        assert!(text.contains("--set tiling.zstd_level=1"), "{text}");
        assert!(text.contains(&format!("--work '{w}'")), "{text}");
    }
    let tile = std::fs::read_to_string(dir.join("2-tile.sbatch")).unwrap();
    assert!(tile.contains("#SBATCH --array=0-3\n"));
    assert!(tile.contains("#SBATCH --mem=512M\n"), "{tile}");
    assert!(out.contains("bash ") && out.contains("submit.sh"), "{out}");
    assert!(
        out.contains("J0=$(sbatch --parsable 2-tile.sbatch)"),
        "{out}"
    );
    let sh = dir.join("submit.sh");
    assert!(Command::new("bash")
        .arg("-n")
        .arg(&sh)
        .status()
        .unwrap()
        .success());
    assert!(!dir.join("jobs.json").exists(), "nothing was submitted");
    // Bad values are usage errors (exit 2) naming the option.
    let out = Command::new(EXE)
        .args(["slurm", "--work", w, "--mem", "8 G"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--mem"));
    // No plan: a clear error, exit 1.
    let (ok, _, err) = patchgraph(&["slurm", "--work", tmp.path().to_str().unwrap()]);
    assert!(!ok && err.contains("run `patchgraph plan"), "{err}");
}

/// A stand-in for the stage commands with their contract: skip finished
/// work, write results under a temporary name and rename, fail when an
/// input is missing. Outputs depend on the inputs (spill checksums), so a
/// wrong chain order or a lost tile changes the merged bytes.
const FAKE: &str = r#"#!/bin/bash
set -euo pipefail
while [ $# -gt 0 ]; do case "$1" in --config|--set|--threads) shift 2;; *) break;; esac; done
stage=$1; shift
if [ "${1:-}" = "--help" ]; then exit 0; fi
work=""; id=0; out=""; prepare=0
while [ $# -gt 0 ]; do
  case "$1" in --work) work=$2; shift 2;; --id) id=$2; shift 2;; -o) out=$2; shift 2;;
    --prepare) prepare=1; shift;;
    *) echo "unexpected argument $1" >&2; exit 2;; esac
done
T=$(ls "$work/spill" | wc -l)
t=$(printf 't%06d' "$id")
put() { mkdir -p "$(dirname "$1")"; printf '%s\n' "$2" > "$1.tmp.$$"; mv "$1.tmp.$$" "$1"; }
note() { echo "$1" >> "$work/fake-runs.log"; }
case $stage in
  tile)
    f="$work/tiles/$t.pgtile"
    if [ -f "$f" ]; then note "skip tile $id"; exit 0; fi
    note "run tile $id"
    if [ "${FAKE_SLOW_TILE:-x}" = "$id" ]; then sleep 60; fi
    sleep 0.2
    put "$f" "tile $id $(cksum < "$work/spill/$t.pgspill")" ;;
  stitch)
    note "run stitch"
    s=""; for i in $(seq 0 $((T-1))); do s="$s$(cat "$work/tiles/$(printf 't%06d' "$i").pgtile")/"; done
    put "$work/stitch/graph.pgstitch" "$s" ;;
  mesh)
    if [ "$prepare" = 1 ]; then note "run mesh prepare"; exit 0; fi
    f="$work/mesh/$t.pgmesh"
    if [ -f "$f" ]; then note "skip mesh $id"; exit 0; fi
    note "run mesh $id"
    put "$f" "mesh $id of $(cat "$work/tiles/$t.pgtile") after $(cksum < "$work/stitch/graph.pgstitch")" ;;
  merge)
    note "run merge"
    m=""; for i in $(seq 0 $((T-1))); do m="$m$(cat "$work/mesh/$(printf 't%06d' "$i").pgmesh");"; done
    put "$out" "$m" ;;
  *) echo "unknown stage $stage" >&2; exit 2 ;;
esac
"#;

fn sh(cmd: &str) -> String {
    let out = Command::new("bash").arg("-c").arg(cmd).output().unwrap();
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Polls squeue until none of `ids` is queued. A failing squeue (a busy
/// slurmctld times out) is not an empty queue: only a clean empty answer,
/// or "Invalid job id" for purged jobs, counts as gone.
fn wait_gone(ids: &[String], limit: Duration) {
    let t0 = Instant::now();
    loop {
        let out = Command::new("squeue")
            .args(["-h", "-j", &ids.join(",")])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        if (out.status.success() && stdout.trim().is_empty())
            || (!out.status.success() && stderr.contains("Invalid job id"))
        {
            return;
        }
        assert!(
            t0.elapsed() < limit,
            "jobs still queued after {limit:?}:\n{stdout}{stderr}"
        );
        std::thread::sleep(Duration::from_millis(300));
    }
}

fn job_ids(work: &Path) -> Vec<(String, String)> {
    JobsFile::load(work)
        .unwrap()
        .unwrap()
        .jobs
        .iter()
        .map(|j| (j.stage.name().to_string(), j.job_id.clone()))
        .collect()
}

fn id_of(jobs: &[(String, String)], stage: &str) -> String {
    jobs.iter().find(|(s, _)| s == stage).unwrap().1.clone()
}

fn runs(work: &Path, what: &str) -> usize {
    std::fs::read_to_string(work.join("fake-runs.log"))
        .unwrap_or_default()
        .lines()
        .filter(|l| *l == what)
        .count()
}

#[test]
fn chain_cancel_and_resubmit_on_real_slurm() {
    if std::env::var("PATCHGRAPH_SLURM_TEST").as_deref() != Ok("1") {
        eprintln!(
            "SKIPPED chain_cancel_and_resubmit_on_real_slurm: needs a running SLURM; \
             tools/slurm-test.sh sets PATCHGRAPH_SLURM_TEST=1 after starting one"
        );
        return;
    }
    let t_all = Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    // Spaces in the directory, none in the file name: proctrack/linuxproc
    // (SLURM 22.05) parses /proc/PID/stat naively and does not find, so
    // cannot cancel, a process whose command name has a space in it.
    let bin = tmp.path().join("stage bin");
    std::fs::create_dir_all(&bin).unwrap();
    let fake = bin.join("fake-stage.sh");
    std::fs::write(&fake, FAKE).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let fake = fake.to_str().unwrap().to_string();
    let limit = Duration::from_secs(120);

    // Clean run.
    let w1 = tmp.path().join("run one");
    planned_work_dir(&w1);
    let (ok, out, err) = patchgraph(&[
        "slurm",
        "--work",
        w1.to_str().unwrap(),
        "--exe",
        &fake,
        "--set",
        "tiling.mesh=tiles",
        "--submit",
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("submitted tile job"), "{out}");
    let j1 = job_ids(&w1);
    assert_eq!(
        j1.iter().map(|(s, _)| s.as_str()).collect::<Vec<_>>(),
        ["tile", "stitch", "mesh", "merge"]
    );
    let ids: Vec<String> = j1.iter().map(|(_, id)| id.clone()).collect();
    wait_gone(&ids, limit);
    let clean = std::fs::read(w1.join("mesh.ply")).unwrap_or_else(|e| {
        panic!(
            "no merged output ({e}); logs in {}",
            w1.join("slurm/logs").display()
        )
    });
    assert_eq!(String::from_utf8_lossy(&clean).matches("mesh ").count(), 4);
    for i in 0..4 {
        assert_eq!(runs(&w1, &format!("run tile {i}")), 1);
        assert_eq!(runs(&w1, &format!("run mesh {i}")), 1);
    }
    let t_clean = t_all.elapsed();

    // Tile 2 is slow and gets cancelled while running.
    let w2 = tmp.path().join("run two");
    planned_work_dir(&w2);
    let out = Command::new(EXE)
        .args([
            "slurm",
            "--work",
            w2.to_str().unwrap(),
            "--exe",
            &fake,
            "--set",
            "tiling.mesh=tiles",
            "--submit",
        ])
        .env("FAKE_SLOW_TILE", "2")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j2 = job_ids(&w2);
    let tile = id_of(&j2, "tile");
    let t0 = Instant::now();
    // Cancel once the task's process runs (RUNNING in squeue comes a moment
    // before slurmd has started and tracks the script; a kill in between
    // is lost with proctrack/linuxproc).
    while runs(&w2, "run tile 2") == 0 {
        assert!(t0.elapsed() < limit, "tile task 2 never ran");
        std::thread::sleep(Duration::from_millis(200));
    }
    sh(&format!("scancel {tile}_2"));
    wait_gone(std::slice::from_ref(&tile), limit);
    // The chain is stuck behind the cancelled task.
    let stitch = id_of(&j2, "stitch");
    let t0 = Instant::now();
    while !sh(&format!("squeue -h -j {stitch} -o %T")).contains("PENDING") {
        assert!(t0.elapsed() < limit, "stitch should wait forever");
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(!w2.join("tiles/t000002.pgtile").exists());

    let (ok, out, err) = patchgraph(&[
        "slurm",
        "--work",
        w2.to_str().unwrap(),
        "--exe",
        &fake,
        "--set",
        "tiling.mesh=tiles",
        "--resubmit-failed",
        "--submit",
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("--array=2"), "{out}");
    assert!(
        out.contains(&format!("re-pointed stitch job {stitch}")),
        "{out}"
    );
    let all: Vec<String> = job_ids(&w2).into_iter().map(|(_, id)| id).collect();
    assert_eq!(all.len(), 5, "one new tile job recorded: {all:?}");
    wait_gone(&all, limit);
    let resumed = std::fs::read(w2.join("mesh.ply")).unwrap();
    assert_eq!(resumed, clean, "resumed chain must give the same bytes");
    // Finished tiles were not run again; the cancelled one twice.
    for i in [0, 1, 3] {
        assert_eq!(runs(&w2, &format!("run tile {i}")), 1, "tile {i}");
    }
    assert_eq!(runs(&w2, "run tile 2"), 2);
    assert_eq!(runs(&w2, "run stitch"), 1);
    assert_eq!(runs(&w2, "run merge"), 1);
    // Nothing left: a further resubmit has nothing to do.
    let (ok, out, _) = patchgraph(&[
        "slurm",
        "--work",
        w2.to_str().unwrap(),
        "--exe",
        &fake,
        "--set",
        "tiling.mesh=tiles",
        "--resubmit-failed",
    ]);
    assert!(ok && out.contains("nothing to submit"), "{out}");
    eprintln!(
        "slurm chain test: clean chain {:.1} s, whole test {:.1} s",
        t_clean.as_secs_f64(),
        t_all.elapsed().as_secs_f64()
    );
}
