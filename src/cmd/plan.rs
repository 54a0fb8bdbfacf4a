//! `patchgraph plan INPUT... --work DIR [--tiles NxM] [--dry-run]`: scan (or
//! reuse a fresh scan) and write the tile plan into a work directory. The
//! work is `patchgraph::tiling::plan_work_dir`; this file only prints.

use std::path::PathBuf;

use anyhow::Context;
use patchgraph::io::open_points;
use patchgraph::tiling::{self, PlanOptions};

use crate::cmd::scan::progress;
use crate::cmd::{Global, LockedWork};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Point files (LAS, LAZ, PLY, XYZ/TXT/PTS).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Work directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub work: PathBuf,
    /// Force a regular grid of N columns (x) by M rows (y), e.g. 4x2.
    #[arg(long, value_name = "NxM", value_parser = parse_tiles)]
    pub tiles: Option<(u32, u32)>,
    /// Print the plan, write nothing.
    #[arg(long)]
    pub dry_run: bool,
}

fn parse_tiles(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{s}: expected NxM, e.g. 4x2"))?;
    let n = a.trim().parse::<u32>().map_err(|e| format!("{s}: {e}"))?;
    let m = b.trim().parse::<u32>().map_err(|e| format!("{s}: {e}"))?;
    if n == 0 || m == 0 {
        return Err(format!("{s}: needs at least one column and one row"));
    }
    Ok((n, m))
}

fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / 1048576.0)
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    let inputs: Vec<&std::path::Path> = args.inputs.iter().map(|p| p.as_path()).collect();
    crate::cmd::check_distinct_inputs(&inputs)?;
    // A plan that writes rewrites the directory: alone. A dry run writes
    // nothing and takes no lock (nor creates the directory). A path that
    // is a file is left to the plan's own message.
    let _lock = if args.dry_run || args.work.is_file() {
        None
    } else {
        Some(LockedWork::exclusive(&args.work)?)
    };
    let opts = PlanOptions {
        tiles: args.tiles,
        dry_run: args.dry_run,
        ..PlanOptions::default()
    };
    let prog = progress(global);
    let rep = tiling::plan_work_dir(
        &args.work,
        &args.inputs,
        &open_points,
        &cfg,
        &opts,
        prog.as_ref(),
    )
    .with_context(|| format!("plan {}", args.work.display()))?;
    let s = &rep.summary;
    println!(
        "points       {}{}",
        s.total_points,
        if rep.reused_scan {
            " (scan.json reused)"
        } else {
            ""
        }
    );
    println!("tiles        {} ({})", s.tiles, s.layout);
    println!(
        "per tile     min {} / median {} / max {} points (core + halo, estimated; budget {})",
        s.points_min, s.points_median, s.points_max, s.max_tile_points
    );
    if s.over_budget > 0 {
        println!("             {} tiles over the budget", s.over_budget);
    }
    println!(
        "halo         {:.4} = halo_factor x sigma {:.4} ({})",
        s.halo, s.sigma, s.sigma_source
    );
    println!("halo copies  {:.2} % of the points", s.halo_overhead_pct);
    println!(
        "memory       {} for the largest tile ({} B per point)",
        mib(s.memory_per_tile_max),
        s.bytes_per_point
    );
    let q = &s.quantization;
    println!(
        "quantum      {:?} from origin {:?}{}",
        q.scale,
        q.origin,
        if q.lossless {
            " (lossless)"
        } else {
            " (lossy: error <= half a quantum)"
        }
    );
    for w in &s.warnings {
        println!("warning      {w}");
    }
    let state = if args.dry_run {
        "dry run: nothing written"
    } else if rep.wrote_manifest {
        "written"
    } else {
        "unchanged"
    };
    println!("work dir     {} ({state})", args.work.display());
    for (p, what) in &s.layout_entries {
        println!("  {p:<24} {what}");
    }
    Ok(())
}
