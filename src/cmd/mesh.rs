//! `patchgraph mesh --work DIR (--id N | --all | --prepare)`: the mesh
//! stage (each tile's core meshed up to the shared seam curves; `--prepare`
//! only computes the seams and tile inputs, once, for a cluster's array
//! tasks). The work is `pipeline::tiled_mesh`.

use std::path::PathBuf;

use patchgraph::pipeline::tiled_mesh;
use patchgraph::progress::{Progress, Silent};
use patchgraph::tiling::WorkLock;

use crate::cmd::bar::Bars;
use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Work directory (after `patchgraph stitch`).
    #[arg(long)]
    pub work: PathBuf,
    /// Mesh one tile (a cluster job array's task id).
    #[arg(long, conflicts_with_all = ["all", "prepare"], required_unless_present_any = ["all", "prepare"])]
    pub id: Option<u32>,
    /// Mesh every tile without a finished mesh, in parallel.
    #[arg(long, conflicts_with = "prepare")]
    pub all: bool,
    /// Only compute the seam curves and the per-tile inputs (run once
    /// before an array of `--id` tasks; they do it themselves if missing).
    #[arg(long)]
    pub prepare: bool,
    /// Start order for --all (results never depend on it): largest, reverse.
    #[arg(long, hide = true, default_value = "largest")]
    pub order: String,
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    // `--prepare` writes the seams every tile reads: alone. The per-tile
    // forms share the directory (a job array); seams they prepare
    // themselves are written identically by every racing task.
    let _lock = if args.prepare {
        WorkLock::exclusive(&args.work)?
    } else {
        WorkLock::shared(&args.work)?
    };
    global.init_threads()?;
    let bars = Bars::new(global.quiet);
    let progress: &dyn Progress = if global.quiet { &Silent } else { &bars };
    if args.prepare {
        let (seams, _) = tiled_mesh::prepare_seams(&args.work, &cfg)?;
        if !global.quiet {
            let st = &seams.set.stats;
            eprintln!(
                "{} seams: {} curves, {} vertices, {} junctions, {} feature crossings",
                st.seams, st.curves, st.vertices, st.junctions, st.crossings
            );
        }
    } else if let Some(id) = args.id {
        let t = std::time::Instant::now();
        let r = tiled_mesh::run_tile_mesh(&args.work, id, &cfg, progress)?;
        if !global.quiet {
            eprintln!(
                "tile {id}: {} patches, {} seam vertices -> {} vertices, {} faces ({} open front edges) in {:.1} s",
                r.stats.patches,
                r.stats.seam_vertices_given,
                r.vertices.len(),
                r.faces.len(),
                r.stats.open_edges,
                t.elapsed().as_secs_f64()
            );
        }
    } else {
        let order = crate::cmd::tile::parse_order(&args.order)?;
        let r = tiled_mesh::run_all_meshes(&args.work, &cfg, order, progress)?;
        if !global.quiet {
            eprintln!(
                "{} tiles: {} meshed, {} already done, {:.1} s",
                r.tiles,
                r.computed.len(),
                r.skipped,
                r.seconds
            );
        }
    }
    Ok(())
}
