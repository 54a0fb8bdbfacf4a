//! `patchgraph features INPUT -o lines.ply|lines.obj`: crease lines, corners
//! and border lines of one point file processed as a single in-memory tile
//! (`pipeline::local::build_graph`: the patch graph and its features as
//! `reconstruct` builds them, refined σ included). Lines are written in the input's
//! coordinates, tagged by kind (PLY `kind` property; OBJ groups `crease` /
//! `border`); corners are PLY vertices of kind 2 or OBJ points.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use patchgraph::geom::LineKind;
use patchgraph::io::{open_points, MeshWriteOptions, PointChunk, ReadOptions};
use patchgraph::progress::Silent;

use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Point file (LAS, LAZ, PLY, XYZ/TXT/PTS).
    pub input: PathBuf,
    /// Output feature file: .ply or .obj.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Write crease lines and corners only (what the judge's --features
    /// expects); borders are still detected unless border.enabled=false.
    #[arg(long)]
    pub creases_only: bool,
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    let _made =
        crate::cmd::prepare_outputs(&[args.input.as_path()], &[args.output.as_path()], &[])?;
    global.init_threads()?;
    let t0 = Instant::now();
    let opts = ReadOptions {
        classes: cfg.input.classes.clone(),
    };
    let mut src = open_points(&args.input, &opts)?;
    let info = src.info().clone();
    let mut chunk = PointChunk::default();
    let mut world: Vec<[f64; 3]> = Vec::new();
    while src.read_chunk(&mut chunk, cfg.input.chunk_points.max(1))? {
        world.extend_from_slice(&chunk.xyz);
    }
    // Geometry runs in a local frame: survey coordinates (x ≈ 5e5,
    // y ≈ 5.4e6) would cost digits in every squared distance. The frame is
    // reconstruct's, so the lines are the ones it meshes against (the fits
    // round differently in another frame, and on the judge's room a foot
    // crease traced in one frame was missing in the other).
    if world.is_empty() {
        anyhow::bail!("{}: no points", args.input.display());
    }
    let origin = patchgraph::pipeline::local::local_origin(&world);
    let local: Vec<[f64; 3]> = world
        .iter()
        .map(|p| [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]])
        .collect();
    drop(world);
    // As `reconstruct` does, so both see the same graph.
    let (local, _) = patchgraph::patch::outliers::drop_isolated(local, &cfg, None);
    let t_read = t0.elapsed().as_secs_f64();
    let t = Instant::now();
    // The graph `reconstruct` builds, refined σ included, so the lines are
    // the ones its mesh follows.
    let b = patchgraph::pipeline::local::build_graph(&local, origin, &cfg, &Silent)
        .with_context(|| format!("{}: patch graph", args.input.display()))?;
    let (stats, mut fs) = (b.stats, b.features);
    let t_feat = b.features_seconds;
    let t_graph = t.elapsed().as_secs_f64() - t_feat;
    let n_border = fs
        .lines
        .iter()
        .filter(|l| l.kind == LineKind::Border)
        .count();
    if args.creases_only {
        fs.lines.retain(|l| l.kind == LineKind::Crease);
    }
    let shift = |p: &mut [f64; 3]| {
        for i in 0..3 {
            p[i] += origin[i];
        }
    };
    for l in fs.lines.iter_mut() {
        l.points.iter_mut().for_each(shift);
    }
    fs.corners.iter_mut().for_each(shift);
    let wopts = MeshWriteOptions {
        crs_wkt: info.crs.as_ref().and_then(|c| c.wkt.clone()),
        comments: vec![format!(
            "patchgraph features of {} (sigma {})",
            args.input.display(),
            stats.sigma
        )],
        ..MeshWriteOptions::default()
    };
    patchgraph::io::write_features(&args.output, &fs, &wopts)?;
    if !global.quiet {
        let creases = fs
            .lines
            .iter()
            .filter(|l| l.kind == LineKind::Crease)
            .count();
        eprintln!(
            "{}: {} points, sigma {:.4}, {} patches; {} crease lines, {} corners, {} border lines ({} closed){}; read {:.2} s, patch graph {:.2} s, features {:.2} s",
            args.input.display(),
            local.len(),
            stats.sigma,
            stats.patches,
            creases,
            fs.corners.len(),
            n_border,
            fs.lines.iter().filter(|l| l.kind == LineKind::Border && l.closed).count(),
            if args.creases_only { " (not written)" } else { "" },
            t_read,
            t_graph,
            t_feat
        );
    }
    Ok(())
}
