//! `patchgraph tile --work DIR (--id N | --all)`: the tile stage (patch
//! graph and features per tile). The work is `pipeline::tiled`.

use std::path::PathBuf;

use patchgraph::pipeline::tiled::{self, TileOrder};
use patchgraph::progress::{Progress, Silent};
use patchgraph::tiling::WorkLock;

use crate::cmd::bar::Bars;
use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Work directory (after `patchgraph bucket`).
    #[arg(long)]
    pub work: PathBuf,
    /// Run one tile (a cluster job array's task id).
    #[arg(long, conflicts_with = "all", required_unless_present = "all")]
    pub id: Option<u32>,
    /// Run every tile without a finished result, in parallel under the
    /// memory budget (tiling.memory_mib).
    #[arg(long)]
    pub all: bool,
    /// Start order for --all (results never depend on it): largest, reverse.
    #[arg(long, hide = true, default_value = "largest")]
    pub order: String,
}

/// Parses the hidden `--order` value.
pub fn parse_order(s: &str) -> anyhow::Result<TileOrder> {
    match s {
        "largest" => Ok(TileOrder::LargestFirst),
        "reverse" => Ok(TileOrder::Reverse),
        _ => anyhow::bail!("--order {s}: expected largest or reverse"),
    }
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    // Shared: the tasks of a job array run side by side; each tile's own
    // lock is taken by the stage as it computes the tile.
    let _lock = WorkLock::shared(&args.work)?;
    global.init_threads()?;
    let bars = Bars::new(global.quiet);
    let progress: &dyn Progress = if global.quiet { &Silent } else { &bars };
    if let Some(id) = args.id {
        let t = std::time::Instant::now();
        let r = tiled::run_tile(&args.work, id, &cfg, progress)?;
        if !global.quiet {
            eprintln!(
                "tile {id}: {} points -> {} owned patches, {} edges, {} halo edges, {} lines, {} optimiser iterations{} in {:.1} s",
                r.stats.points,
                r.patches.len(),
                r.edges.len(),
                r.halo_edges.len(),
                r.lines.len(),
                r.stats.optimize_iterations,
                if r.stats.optimize_converged { "" } else { " (stopped at the cap)" },
                t.elapsed().as_secs_f64()
            );
        }
    } else {
        let order = parse_order(&args.order)?;
        let r = tiled::run_all_tiles(&args.work, &cfg, order, progress)?;
        if !global.quiet {
            eprintln!(
                "{} tiles: {} computed, {} already done, budget {} MiB, {:.1} s",
                r.tiles,
                r.computed.len(),
                r.skipped,
                r.budget_bytes >> 20,
                r.seconds
            );
            if !r.at_iteration_cap.is_empty() {
                eprintln!(
                    "{} of them stopped at optimize.max_iterations = {} before converging (tiles {:?}); \
                     a larger cap fits them closer at more CPU (README, configuration)",
                    r.at_iteration_cap.len(),
                    cfg.optimize.max_iterations,
                    r.at_iteration_cap
                );
            }
        }
    }
    Ok(())
}
