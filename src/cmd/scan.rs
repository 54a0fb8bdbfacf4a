//! `patchgraph scan INPUT... [--json] [--header-only]`: one streaming pass
//! over the inputs (counts, bounds, quantization, CRS, density grid). The
//! work is `patchgraph::tiling::scan`; this file opens the inputs and prints.

use std::path::PathBuf;

use patchgraph::io::{open_points, ReadOptions};
use patchgraph::progress::Progress;
use patchgraph::tiling;

use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Point files (LAS, LAZ, PLY, XYZ/TXT/PTS).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Print JSON instead of text (the density grid as its statistics).
    #[arg(long)]
    pub json: bool,
    /// Count and bounds from the headers only; no pass, no density grid.
    #[arg(long)]
    pub header_only: bool,
}

/// The progress observer (nothing with --quiet).
pub fn progress(global: &Global) -> Box<dyn Progress> {
    Box::new(crate::cmd::bar::Bars::new(global.quiet))
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    let opts = ReadOptions {
        classes: cfg.input.classes.clone(),
    };
    if args.header_only {
        let mut infos = Vec::with_capacity(args.inputs.len());
        for p in &args.inputs {
            infos.push(open_points(p, &opts)?.info().clone());
        }
        let Some((n, b)) = tiling::scan::scan_headers(&infos) else {
            anyhow::bail!("some inputs give no count or bounds in their header; run scan without --header-only");
        };
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(
                    &serde_json::json!({ "total_points": n, "bounds": b })
                )?
            );
        } else {
            println!("points  {n} (headers)");
            println!("bounds  {:?} .. {:?}", b.min, b.max);
        }
        return Ok(());
    }
    let prog = progress(global);
    let s = tiling::scan::scan_paths(
        &args.inputs,
        &open_points,
        &opts,
        cfg.input.chunk_points,
        prog.as_ref(),
    )?;
    let (cells, median, max) = s.grid_stats();
    if args.json {
        let mut v = serde_json::to_value(&s)?;
        if let Some(g) = v.get_mut("grid").and_then(|g| g.as_object_mut()) {
            g.remove("counts");
            g.insert("nonempty_cells".into(), cells.into());
            g.insert("median_cell_count".into(), median.into());
            g.insert("max_cell_count".into(), max.into());
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    for i in &s.inputs {
        println!("{}", i.path.display());
        println!(
            "  format  {}{}",
            i.format,
            i.version
                .as_deref()
                .map(|v| format!(" {v}"))
                .unwrap_or_default()
        );
        let header = i
            .header_count
            .map(|h| format!(" (header {h})"))
            .unwrap_or_default();
        println!("  points  {}{header}", i.count);
        if let Some(b) = i.bounds {
            println!("  bounds  {:?} .. {:?}", b.min, b.max);
        }
        if let Some(q) = i.quantization {
            println!("  scale   {:?}  offset {:?}", q.scale, q.offset);
        }
        let crs = i
            .crs
            .as_ref()
            .and_then(|c| c.summary())
            .unwrap_or_else(|| "none".into());
        println!("  crs     {crs}");
    }
    println!("total   {} points", s.total_points);
    if let Some(b) = s.bounds {
        println!("bounds  {:?} .. {:?}", b.min, b.max);
    }
    let g = &s.grid;
    println!(
        "grid    {} x {} cells of {:.4}, {cells} non-empty, points per non-empty cell median {median}, max {max}",
        g.nx, g.ny, g.cell
    );
    Ok(())
}
