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
    /// Image width in pixels, 16 to 8192.
    #[arg(long, default_value_t = 1200, value_parser = clap::value_parser!(u32).range(16..=8192))]
    pub width: u32,
    /// Image height in pixels, 16 to 8192.
    #[arg(long, default_value_t = 900, value_parser = clap::value_parser!(u32).range(16..=8192))]
    pub height: u32,
    /// Camera azimuth in degrees around the vertical axis.
    #[arg(long, default_value_t = -35.0, allow_hyphen_values = true, value_parser = finite)]
    pub azimuth: f64,
    /// Camera elevation in degrees above the horizon.
    #[arg(long, default_value_t = 30.0, allow_hyphen_values = true, value_parser = finite)]
    pub elevation: f64,
}

fn finite(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{s}: expected a finite number of degrees")),
    }
}

pub fn run(args: Args, _global: &Global) -> anyhow::Result<()> {
    let inputs: Vec<&std::path::Path> = std::iter::once(args.mesh.as_path())
        .chain(args.features.as_deref())
        .collect();
    let png = args
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !png {
        return Err(crate::cmd::UsageError::Output(format!(
            "{}: render writes PNG images: name the output .png",
            args.output.display()
        ))
        .into());
    }
    let _made = crate::cmd::prepare_outputs(&inputs, &[], &[args.output.as_path()])?;
    let mesh = patchgraph::io::read_mesh(&args.mesh)?;
    if mesh.faces.is_empty() {
        anyhow::bail!(
            "{}: holds no faces ({} vertices): render draws meshes; a point cloud needs `patchgraph reconstruct` first",
            args.mesh.display(),
            mesh.vertices.len()
        );
    }
    let features = match &args.features {
        Some(f) => Some(patchgraph::io::read_features(f)?),
        None => None,
    };
    let opts = RenderOptions {
        width: args.width,
        height: args.height,
        azimuth_deg: args.azimuth,
        elevation_deg: args.elevation,
        ..RenderOptions::default()
    };
    let img = render(&mesh, features.as_ref(), &opts);
    img.write_png(&args.output)?;
    Ok(())
}
