//! `patchgraph reconstruct INPUT... -o MESH [--features LINES] [--report JSON]`:
//! the whole chain on one machine. Reading and writing happen here; the
//! geometry is `patchgraph::pipeline::reconstruct_points`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use patchgraph::io::{self, MeshWriteOptions, PointChunk, ReadOptions};
use patchgraph::progress::{Progress, Silent};

use crate::cmd::bar::Bars;
use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Point files (LAS, LAZ, PLY, XYZ); all are reconstructed together.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output mesh (.ply or .obj).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write crease and border lines and corners (.ply or .obj).
    #[arg(long, value_name = "LINES")]
    pub features: Option<PathBuf>,
    /// Write a JSON report of counts and per-stage times.
    #[arg(long, value_name = "JSON")]
    pub report: Option<PathBuf>,
    /// LAS classes to keep, e.g. 2,6 (overrides input.classes).
    #[arg(long, value_delimiter = ',')]
    pub classes: Option<Vec<u8>>,
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let mut cfg = global.load_config()?;
    if let Some(c) = &args.classes {
        cfg.input.classes = c.clone();
    }
    global.init_threads()?;
    let bars = Bars::new(global.quiet);
    let progress: &dyn Progress = if global.quiet { &Silent } else { &bars };

    let t = Instant::now();
    let opts = ReadOptions {
        classes: cfg.input.classes.clone(),
    };
    let mut points: Vec<[f64; 3]> = Vec::new();
    let mut crs_wkt: Option<String> = None;
    let mut chunk = PointChunk::default();
    for path in &args.inputs {
        let mut src = io::open_points(path, &opts)?;
        if crs_wkt.is_none() {
            crs_wkt = src
                .info()
                .crs
                .as_ref()
                .and_then(|c| c.wkt.clone())
                .filter(|w| !w.trim().is_empty());
        }
        progress.start("read", src.info().count);
        while src.read_chunk(&mut chunk, cfg.input.chunk_points)? {
            points.extend_from_slice(&chunk.xyz);
            progress.advance(chunk.len() as u64);
        }
        progress.finish("read");
    }
    if points.is_empty() {
        anyhow::bail!(
            "{}: no points to reconstruct (after the class filter {:?})",
            args.inputs[0].display(),
            cfg.input.classes
        );
    }
    let read_s = t.elapsed().as_secs_f64();

    let mut rec = patchgraph::pipeline::reconstruct_points(&points, &cfg, progress)
        .with_context(|| format!("reconstructing {}", args.inputs[0].display()))?;
    drop(points);

    let t = Instant::now();
    let wopts = MeshWriteOptions {
        float_origin: if cfg.mesh.double_precision {
            None
        } else {
            Some(rec.report.origin)
        },
        crs_wkt,
        comments: vec![format!(
            "patchgraph {} sigma {} edge_length {}",
            env!("CARGO_PKG_VERSION"),
            rec.report.sigma,
            rec.report.edge_length
        )],
    };
    io::write_mesh(&args.output, &rec.mesh, &wopts)?;
    if let Some(f) = &args.features {
        io::write_features(f, &rec.features, &wopts)?;
    }
    rec.report.seconds.read = read_s;
    rec.report.seconds.write = t.elapsed().as_secs_f64();
    if let Some(r) = &args.report {
        let json = serde_json::to_vec_pretty(&rec.report)?;
        io::atomic::write_atomic(r, &json)?;
    }
    if !global.quiet {
        let r = &rec.report;
        eprintln!(
            "{} points -> {} patches ({} split), {} crease lines, {} border lines, {} corners -> {} vertices, {} faces in {:.1} s",
            r.input_points, r.patches, r.patches_split, r.crease_lines, r.border_lines, r.corners, r.vertices, r.faces,
            r.seconds.total + read_s + r.seconds.write
        );
    }
    Ok(())
}
