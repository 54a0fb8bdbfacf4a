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
//! /proc/self/status), which is per process.

use std::path::PathBuf;
use std::time::Instant;

use patchgraph::pipeline::weld;
use patchgraph::progress::Silent;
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
            let m = weld::merge_to_file(&work, &cfg, &out, &opts, &Silent)?;
            println!("{:?}\n{:?}", m.weld, m.topology);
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
    Ok(())
}
