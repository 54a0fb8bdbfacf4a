//! `patchgraph patches INPUT -o patches.ply`: build the patch graph of a
//! point file held in memory as one tile (§3.1–3.3) and write a picture of
//! it: every patch's LSF over a small disc, coloured per patch, split
//! sub-patches in saturated colours. The work is `patchgraph::patch`; this
//! file reads, shifts to a local frame and back, and prints the statistics.

use std::path::PathBuf;

use anyhow::Context;
use patchgraph::io::{open_points, PointChunk, ReadOptions};
use patchgraph::patch::{build, render};

use crate::cmd::bar::Bars;
use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Point file (LAS, LAZ, PLY, XYZ/TXT/PTS), processed as one tile.
    pub input: PathBuf,
    /// Output PLY (binary, per-vertex colour, input coordinates).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print the statistics as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    let _made =
        crate::cmd::prepare_outputs(&[args.input.as_path()], &[], &[args.output.as_path()])?;
    global.init_threads()?;
    let mut src = open_points(
        &args.input,
        &ReadOptions {
            classes: cfg.input.classes.clone(),
        },
    )?;
    let mut pts: Vec<[f64; 3]> = Vec::new();
    let mut chunk = PointChunk::default();
    while src.read_chunk(&mut chunk, cfg.input.chunk_points)? {
        pts.extend_from_slice(&chunk.xyz);
    }
    // Local frame: reconstruct's (so UTM-sized coordinates keep their
    // precision, and the graph is the one reconstruct builds).
    let origin = patchgraph::pipeline::local::local_origin(&pts);
    for p in &mut pts {
        for i in 0..3 {
            p[i] -= origin[i];
        }
    }
    // As `reconstruct` does, so both see the same graph.
    let (pts, iso) = patchgraph::patch::outliers::drop_isolated(pts, &cfg, None);
    let bars = Bars::new(global.quiet);
    let (graph, stats) = build(&pts, origin, &cfg, cfg.patch.seed, &bars)
        .with_context(|| format!("{}: patch graph", args.input.display()))?;
    let (mesh, colors) = render::render_patches(&graph);
    render::write_colored_ply(&args.output, &mesh, &colors, origin)?;
    if args.json {
        let energy: Vec<f64> = stats.energy.clone();
        let v = serde_json::json!({
            "points": stats.points,
            "isolated_points": iso.removed,
            "sigma": stats.sigma,
            "median_spacing": stats.median_spacing,
            "noise": stats.noise,
            "initial_patches": stats.initial_patches,
            "patches": stats.patches,
            "initial_edges": stats.initial_edges,
            "edges": stats.edges,
            "split_candidates": stats.split_candidates,
            "split_patches": stats.split_patches,
            "sub_patches": stats.sub_patches,
            "edges_removed_split": stats.edges_removed_split,
            "edges_removed_normal": stats.edges_removed_normal,
            "init_seconds": stats.init_seconds,
            "segment_seconds": stats.segment_seconds,
            "optimize_seconds": stats.optimize_seconds,
            "iterations": stats.iterations,
            "energy": energy,
            "gap_before": stats.gap_before,
            "gap_after": stats.gap_after,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else if !global.quiet {
        eprintln!(
            "{}: {} points, sigma {:.6}, noise {:.6}; {} patches ({} split into {}), {} edges \
             ({} removed at splits, {} by the normal test); optimisation {} iterations, energy {:.4} -> {:.4}; \
             {:.2} + {:.2} + {:.2} s",
            args.input.display(),
            stats.points,
            stats.sigma,
            stats.noise,
            stats.patches,
            stats.split_patches,
            stats.sub_patches,
            stats.edges,
            stats.edges_removed_split,
            stats.edges_removed_normal,
            stats.iterations,
            stats.energy.first().copied().unwrap_or(0.0),
            stats.energy.last().copied().unwrap_or(0.0),
            stats.init_seconds,
            stats.segment_seconds,
            stats.optimize_seconds
        );
        eprintln!("wrote {}", args.output.display());
    }
    Ok(())
}
