//! `patchgraph info FILE...`: describe point files.

use std::path::PathBuf;

use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Point files (LAS, LAZ, PLY, XYZ/TXT).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_args: Args, _global: &Global) -> anyhow::Result<()> {
    anyhow::bail!("info is not implemented yet")
}
