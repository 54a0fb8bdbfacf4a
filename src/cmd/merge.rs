//! `patchgraph merge --work DIR -o MESH [--features LINES] [--report JSON]`:
//! welds the tile meshes (after `patchgraph mesh`; tiles still unmeshed are
//! meshed first) and writes the mesh, lines and report in the input's
//! coordinates with its CRS. The work is `pipeline::weld` (streamed: the
//! mesh is written tile by tile, never held whole).

use std::path::{Path, PathBuf};

use patchgraph::geom::FeatureSet;
use patchgraph::io::atomic::AtomicFile;
use patchgraph::io::{self, MeshWriteOptions};
use patchgraph::pipeline::RunReport;
use patchgraph::progress::{Progress, Silent};
use patchgraph::tiling::{Manifest, WorkLock};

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

/// Writes a tiled run's other outputs (feature lines with the same write
/// options, and the JSON report) and commits them with the mesh, which is
/// complete but unnamed: the mesh is renamed into place last, so a mesh
/// under its final name means the lines and report beside it are complete.
pub fn write_outputs(
    work: &Path,
    mesh: AtomicFile,
    features: &FeatureSet,
    report: &RunReport,
    wopts: &MeshWriteOptions,
    features_path: Option<&Path>,
    report_path: Option<&Path>,
) -> anyhow::Result<()> {
    let mut files = Vec::with_capacity(3);
    if let Some(f) = features_path {
        files.push(io::features_file(f, features, wopts)?);
    }
    if let Some(r) = report_path {
        let (m, _) = Manifest::load(work)?;
        let stitch = patchgraph::stitch::load_summary(work)?.report;
        let json = serde_json::to_vec_pretty(&serde_json::json!({
            "tiles": m.tiles.len(),
            "stitch": stitch,
            "run": report,
        }))?;
        let mut f = AtomicFile::create_hidden(r)?;
        std::io::Write::write_all(&mut f, &json).map_err(|e| f.err(e))?;
        files.push(f);
    }
    files.push(mesh);
    AtomicFile::commit_together(files)?;
    Ok(())
}

pub fn run(args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    let _lock = WorkLock::exclusive(&args.work)?;
    let meshes: Vec<&Path> = std::iter::once(args.output.as_path())
        .chain(args.features.as_deref())
        .collect();
    let others: Vec<&Path> = args.report.as_deref().into_iter().collect();
    let _made = crate::cmd::prepare_outputs(&[], &meshes, &others)?;
    global.init_threads()?;
    let bars = Bars::new(global.quiet);
    let progress: &dyn Progress = if global.quiet { &Silent } else { &bars };
    // Per tile (meshing tiles without a finished mesh first, so `stitch`
    // then `merge` works on its own; the weld streams into the output) or
    // in one process, as tiling.mesh says.
    let wopts = patchgraph::pipeline::weld::write_options(&args.work, &cfg)?;
    let (features, report, mesh) = patchgraph::pipeline::tiled::mesh_and_merge_to(
        &args.work,
        &cfg,
        patchgraph::pipeline::tiled::TileOrder::LargestFirst,
        &args.output,
        &wopts,
        progress,
    )?;
    write_outputs(
        &args.work,
        mesh,
        &features,
        &report,
        &wopts,
        args.features.as_deref(),
        args.report.as_deref(),
    )?;
    if !global.quiet {
        let r = &report;
        eprintln!(
            "{} patches, {} crease lines, {} border lines -> {} vertices, {} faces ({} non-manifold edges, {} boundary loops)",
            r.patches, r.crease_lines, r.border_lines, r.vertices, r.faces, r.non_manifold_edges, r.boundary_loops
        );
    }
    Ok(())
}
