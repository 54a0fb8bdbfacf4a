//! `patchgraph info FILE...`: describe point files (format, counts, bounds,
//! scale/offset, CRS, classification histogram). The work is
//! `patchgraph::io::describe`; this file only prints.
//!
//! A file that cannot be read is reported on one line and the others are
//! still described; the exit status is non-zero if any failed.

use std::path::PathBuf;

use crate::cmd::Global;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Point files (LAS, LAZ, PLY, PCD, XYZ/TXT/PTS).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Print JSON (an array, one object per readable file) instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args, _global: &Global) -> anyhow::Result<()> {
    let mut reports = Vec::new();
    let mut errors = Vec::new();
    for f in &args.files {
        match patchgraph::io::describe(f) {
            Ok(r) => {
                if !args.json {
                    print!("{}", r.to_text());
                }
                reports.push(r);
            }
            Err(e) => errors.push(e),
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
    }
    match errors.len() {
        0 => Ok(()),
        1 if args.files.len() == 1 => Err(errors.remove(0).into()),
        n => {
            for e in &errors {
                eprintln!("patchgraph: error: {}", e.to_string().replace('\n', " "));
            }
            anyhow::bail!("{n} of {} files could not be read", args.files.len())
        }
    }
}
