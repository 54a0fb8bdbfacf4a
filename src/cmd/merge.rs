//! `patchgraph merge --work DIR -o MESH [--features LINES] [--report JSON]`:
//! welds the tile meshes (after `patchgraph mesh`; tiles still unmeshed are
//! meshed first) and writes the mesh, lines and report in the input's
//! coordinates with its CRS. The work is `pipeline::tiled_mesh`.

use std::path::{Path, PathBuf};

use patchgraph::io::{self, MeshWriteOptions};
use patchgraph::pipeline::Reconstruction;
use patchgraph::progress::{Progress, Silent};
use patchgraph::tiling::Manifest;
use patchgraph::Config;

use crate::cmd::bar::Bars;
use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Work directory (after `patchgraph mesh --all`).
    #[arg(long)]
    pub work: PathBuf,
    /// Output mesh (.ply or .obj).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write crease and border lines and corners (.ply or .obj).
    #[arg(long, value_name = "LINES")]
    pub features: Option<PathBuf>,
    /// Write a JSON report of counts and times.
    #[arg(long, value_name = "JSON")]
    pub report: Option<PathBuf>,
}

/// Writes a tiled reconstruction's outputs with the manifest's CRS.
pub fn write_outputs(
    work: &Path,
    cfg: &Config,
    rec: &Reconstruction,
    output: &Path,
    features: Option<&Path>,
    report: Option<&Path>,
) -> anyhow::Result<()> {
    let (m, _) = Manifest::load(work)?;
    let wopts = MeshWriteOptions {
        float_origin: if cfg.mesh.double_precision {
            None
        } else {
            Some(rec.report.origin)
        },
        crs_wkt: m
            .crs
            .as_ref()
            .and_then(|c| c.wkt.clone())
            .filter(|w| !w.trim().is_empty()),
        comments: vec![format!(
            "patchgraph {} tiled ({} tiles) sigma {} edge_length {}",
            env!("CARGO_PKG_VERSION"),
            m.tiles.len(),
            rec.report.sigma,
            rec.report.edge_length
        )],
    };
    io::write_mesh(output, &rec.mesh, &wopts)?;
    if let Some(f) = features {
        io::write_features(f, &rec.features, &wopts)?;
    }
    if let Some(r) = report {
        let stitch = patchgraph::stitch::load(work)?.report;
        let json = serde_json::to_vec_pretty(&serde_json::json!({
            "tiles": m.tiles.len(),
            "stitch": stitch,
            "run": rec.report,
        }))?;
        io::atomic::write_atomic(r, &json)?;
    }
    Ok(())
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    crate::cmd::create_output_dirs(
        std::iter::once(args.output.as_path())
            .chain(args.features.as_deref())
            .chain(args.report.as_deref()),
    )?;
    global.init_threads()?;
    let bars = Bars::new(global.quiet);
    let progress: &dyn Progress = if global.quiet { &Silent } else { &bars };
    // Per tile (meshing tiles without a finished mesh first, so `stitch`
    // then `merge` works on its own) or in one process, as tiling.mesh says.
    let rec = patchgraph::pipeline::tiled::mesh_and_merge(
        &args.work,
        &cfg,
        patchgraph::pipeline::tiled::TileOrder::LargestFirst,
        progress,
    )?;
    write_outputs(
        &args.work,
        &cfg,
        &rec,
        &args.output,
        args.features.as_deref(),
        args.report.as_deref(),
    )?;
    if !global.quiet {
        let r = &rec.report;
        eprintln!(
            "{} patches, {} crease lines, {} border lines -> {} vertices, {} faces ({} non-manifold edges, {} boundary loops)",
            r.patches, r.crease_lines, r.border_lines, r.vertices, r.faces, r.non_manifold_edges, r.boundary_loops
        );
    }
    Ok(())
}
