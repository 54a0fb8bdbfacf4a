//! Benchmark driver for `merge`: the streamed weld against the whole-mesh
//! weld on a work directory whose tile meshes are finished (after
//! `reconstruct --tiles NxM --set tiling.mesh=tiles --work DIR`).
//!
//! ```text
//! cargo run --release --example bench_merge -- WORK stream|whole OUT.ply
//! ```
//!
//! `stream` is what `patchgraph merge` runs ([`weld::merge_to_file`]);
//! `whole` is the merge as it was before it streamed: the stitched graph
//! loaded whole, every tile appended to one mesh, welded and checked in
//! memory ([`weld::merge_whole`]), then written. Run each mode in its own
//! process: it prints wall time, faces per second and peak RSS (VmHWM from
//! /proc/self/status), which is per process, the CPU time of each thread,
//! and for `stream` the time of each pass.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use patchgraph::pipeline::weld;
use patchgraph::progress::{Progress, Silent};
use patchgraph::Config;

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// Records when the merge's passes are through their tiles: it advances
/// once per tile in each pass, so pass 1 ends after `tiles` units and pass
/// 2's tiles after twice that (then the seam counts and the file finish).
struct PassClock {
    t0: Instant,
    tiles: AtomicU64,
    done: AtomicU64,
    /// Pass 1 done, pass 2's last tile written.
    marks: Mutex<[f64; 2]>,
}

impl Progress for PassClock {
    fn start(&self, _stage: &str, total: Option<u64>) {
        self.tiles.store(total.unwrap_or(0) / 2, Ordering::Relaxed);
    }
    fn advance(&self, n: u64) {
        let done = self.done.fetch_add(n, Ordering::Relaxed) + n;
        let tiles = self.tiles.load(Ordering::Relaxed);
        for (k, at) in [tiles, 2 * tiles].into_iter().enumerate() {
            if done == at {
                if let Ok(mut m) = self.marks.lock() {
                    m[k] = self.t0.elapsed().as_secs_f64();
                }
            }
        }
    }
}

/// CPU seconds (user + system) of each thread of this process, largest
/// first, from /proc/self/task/*/stat (clock ticks at the usual 100 Hz).
/// On a shared machine the wall time says little about parallel work; the
/// largest thread's CPU time is what two free cores would wait for.
fn thread_cpu_seconds() -> Vec<f64> {
    let mut out = Vec::new();
    if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
        for e in dir.flatten() {
            let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
                continue;
            };
            // Fields after the parenthesised name: state is field 3, utime 14, stime 15.
            let Some(rest) = stat.rsplit_once(')').map(|x| x.1) else {
                continue;
            };
            let f: Vec<&str> = rest.split_whitespace().collect();
            let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
            out.push((tick(11) + tick(12)) / 100.0);
        }
    }
    out.sort_by(|a, b| b.total_cmp(a));
    out
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [work, mode, out] = args.as_slice() else {
        anyhow::bail!("usage: bench_merge WORK stream|whole OUT.ply");
    };
    let (work, out) = (PathBuf::from(work), PathBuf::from(out));
    let mut cfg = Config::default();
    cfg.tiling.mesh = patchgraph::config::MeshMode::Tiles;
    let opts = weld::write_options(&work, &cfg)?;
    let t = Instant::now();
    let (faces, largest) = match mode.as_str() {
        "stream" => {
            let clock = PassClock {
                t0: t,
                tiles: AtomicU64::new(0),
                done: AtomicU64::new(0),
                marks: Mutex::new([f64::NAN; 2]),
            };
            let m = weld::merge_to_file(&work, &cfg, &out, &opts, &clock)?;
            println!("{:?}\n{:?}", m.weld, m.topology);
            let [p1, p2] = clock.marks.lock().map(|m| *m).unwrap_or([f64::NAN; 2]);
            println!(
                "pass 1 {p1:.2} s, pass 2 tiles {:.2} s, seams and finish {:.2} s",
                p2 - p1,
                t.elapsed().as_secs_f64() - p2
            );
            (m.report.faces, m.weld.largest_tile_faces)
        }
        "whole" => {
            let st = patchgraph::stitch::load(&work)?;
            let (rec, w) = weld::merge_whole(&work, &cfg, &Silent)?;
            println!("{w:?}");
            patchgraph::io::write_mesh(&out, &rec.mesh, &opts)?;
            drop(st);
            (rec.report.faces, 0)
        }
        m => anyhow::bail!("unknown mode {m}: stream or whole"),
    };
    let s = t.elapsed().as_secs_f64();
    println!(
        "{mode}: {faces} faces (largest tile {largest}) in {s:.2} s, {:.0} k faces/s, peak RSS {:.0} MiB",
        faces as f64 / s / 1e3,
        peak_rss_mib()
    );
    let cpu: Vec<String> = thread_cpu_seconds()
        .iter()
        .filter(|&&c| c > 0.0)
        .map(|c| format!("{c:.2}"))
        .collect();
    println!("CPU seconds per thread: {}", cpu.join(" "));
    Ok(())
}
