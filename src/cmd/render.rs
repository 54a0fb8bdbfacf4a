//! `patchgraph render MESH -o view.png [--features LINES]`: a shaded picture
//! of a mesh with creases (red), borders (blue) and corners (green).

use std::path::PathBuf;

use patchgraph::render::{render, RenderOptions};

use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Mesh to draw (.ply or .obj).
    pub mesh: PathBuf,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Feature lines to draw on top (.ply or .obj, as written by reconstruct).
    #[arg(long)]
    pub features: Option<PathBuf>,
    #[arg(long, default_value_t = 1200)]
    pub width: u32,
    #[arg(long, default_value_t = 900)]
    pub height: u32,
    /// Camera azimuth in degrees around the vertical axis.
    #[arg(long, default_value_t = -35.0, allow_hyphen_values = true)]
    pub azimuth: f64,
    /// Camera elevation in degrees above the horizon.
    #[arg(long, default_value_t = 30.0, allow_hyphen_values = true)]
    pub elevation: f64,
}

pub fn run(args: Args, _global: &Global) -> anyhow::Result<()> {
    let inputs: Vec<&std::path::Path> = std::iter::once(args.mesh.as_path())
        .chain(args.features.as_deref())
        .collect();
    crate::cmd::prepare_outputs(&inputs, &[], &[args.output.as_path()])?;
    let mesh = patchgraph::io::read_mesh(&args.mesh)?;
    let features = match &args.features {
        Some(f) => Some(patchgraph::io::read_features(f)?),
        None => None,
    };
    let opts = RenderOptions {
        width: args.width.clamp(16, 8192),
        height: args.height.clamp(16, 8192),
        azimuth_deg: args.azimuth,
        elevation_deg: args.elevation,
        ..RenderOptions::default()
    };
    let img = render(&mesh, features.as_ref(), &opts);
    img.write_png(&args.output)?;
    Ok(())
}
