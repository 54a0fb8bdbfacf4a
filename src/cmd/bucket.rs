//! `patchgraph bucket --work DIR`: one streaming pass writing per-tile spill
//! files. The work is `patchgraph::tiling::bucket`; this file only prints.

use std::path::PathBuf;

use anyhow::Context;
use patchgraph::io::open_points;
use patchgraph::tiling::{self, BucketOptions, WorkLock};

use crate::cmd::scan::progress;
use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Work directory made by `patchgraph plan`.
    #[arg(long, value_name = "DIR")]
    pub work: PathBuf,
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    let _lock = WorkLock::exclusive(&args.work)?;
    let workers = global
        .threads
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
        .max(1);
    let prog = progress(global);
    let r = tiling::bucket(
        &args.work,
        &cfg,
        &open_points,
        &BucketOptions { workers },
        prog.as_ref(),
    )
    .with_context(|| format!("bucket {}", args.work.display()))?;
    if r.skipped {
        println!("bucket       already done for this plan; nothing to do");
    }
    println!(
        "points       {} read, {} stored (core + halo) in {} tiles",
        r.points_read, r.points_written, r.tiles
    );
    println!(
        "spill        {} bytes ({:.2} B per stored point)",
        r.spill_bytes,
        r.spill_bytes as f64 / r.points_written.max(1) as f64
    );
    if !r.skipped {
        println!(
            "time         {:.2} s ({:.2} Mpts/s), buffers peaked at {:.1} of {:.1} MiB",
            r.seconds,
            r.points_read as f64 / r.seconds.max(1e-9) / 1e6,
            r.buffer_peak as f64 / 1048576.0,
            r.buffer_budget as f64 / 1048576.0
        );
    }
    for (id, n) in &r.over_budget {
        println!("warning      tile {id} holds {n} points, over tiling.max_tile_points");
    }
    Ok(())
}
