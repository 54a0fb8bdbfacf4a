//! `patchgraph config`: print the effective configuration.

use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args, global: &Global) -> anyhow::Result<()> {
    let cfg = global.load_config()?;
    print!("{}", toml::to_string_pretty(&cfg)?);
    Ok(())
}
