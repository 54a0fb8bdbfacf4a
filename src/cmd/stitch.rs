//! `patchgraph stitch --work DIR`: tile results → one global patch graph.
//! The work is `patchgraph::stitch`.

use std::path::PathBuf;

use patchgraph::progress::{Progress, Silent};
use patchgraph::tiling::WorkLock;

use crate::cmd::bar::Bars;
use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Work directory (after `patchgraph tile --all`).
    #[arg(long)]
    pub work: PathBuf,
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    let _lock = WorkLock::exclusive(&args.work)?;
    global.init_threads()?;
    let bars = Bars::new(global.quiet);
    let progress: &dyn Progress = if global.quiet { &Silent } else { &bars };
    let r = patchgraph::stitch::stitch(&args.work, &cfg, progress)?;
    if !global.quiet {
        eprintln!(
            "{} tiles -> {} patches, {} cross-tile edges ({} halo edges unmatched, {} failed the normal test, {} tiles turned over to agree with their neighbours), {} lines joined into {}, {} corner estimates merged into another tile's, {} cut line ends run on to a corner",
            r.tiles, r.patches, r.cross_edges, r.unmatched, r.rejected_normal, r.tiles_flipped, r.lines_in, r.lines_out, r.corners_merged, r.cut_ends_to_corners
        );
    }
    Ok(())
}
