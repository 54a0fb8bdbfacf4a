//! The `patchgraph` command line: parse arguments, load the configuration and
//! call the library. Every real job lives in the library.
//!
//! Exit codes: 0 success; 1 a run error (bad input file, failed stage);
//! 2 bad command-line usage or configuration.

mod cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "patchgraph",
    version,
    about = "Feature-preserving surface reconstruction from laser scans"
)]
struct Cli {
    #[command(flatten)]
    global: cmd::Global,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print format, counts, bounds, scale/offset and CRS of point files.
    Info(cmd::info::Args),
    /// Print the effective configuration as TOML.
    Config(cmd::config::Args),
    /// Write a synthetic ground-truth scene (mesh, sharp edges, points).
    Gen(cmd::gen::Args),
    /// Crease lines, corners and borders of a point file (PLY or OBJ lines).
    Features(cmd::features::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info(a) => cmd::info::run(a, &cli.global),
        Command::Config(a) => cmd::config::run(a, &cli.global),
        Command::Gen(a) => cmd::gen::run(a, &cli.global),
        Command::Features(a) => cmd::features::run(a, &cli.global),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("patchgraph: error: {}", cmd::one_line(&e));
            ExitCode::from(cmd::exit_code(&e))
        }
    }
}
