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
    /// Reconstruct a mesh with creases, corners and borders from point files.
    Reconstruct(cmd::reconstruct::Args),
    /// Draw a shaded view of a mesh and its feature lines as PNG.
    Render(cmd::render::Args),
    /// Crease lines, corners and borders of a point file (PLY or OBJ lines).
    Features(cmd::features::Args),
    /// Build the patch graph of a point file (one tile) and write it as a coloured PLY.
    Patches(cmd::patches::Args),
    /// Print format, counts, bounds, scale/offset and CRS of point files.
    Info(cmd::info::Args),
    /// Write a synthetic ground-truth scene (mesh, sharp edges, points).
    Gen(cmd::gen::Args),
    /// Print the effective configuration as TOML.
    Config(cmd::config::Args),
    /// One pass over point files: counts, bounds, quantization, CRS, density.
    Scan(cmd::scan::Args),
    /// Plan tiles into a work directory (manifest.json).
    Plan(cmd::plan::Args),
    /// Split the inputs into per-tile spill files in a planned work directory.
    Bucket(cmd::bucket::Args),
    /// Tile stage of the tiled pipeline: patch graph and features per tile.
    Tile(cmd::tile::Args),
    /// Join the tile results into one global patch graph.
    Stitch(cmd::stitch::Args),
    /// Mesh each tile's core up to the seam curves shared with its neighbours.
    Mesh(cmd::mesh::Args),
    /// Weld the tile meshes and write mesh, lines and report.
    Merge(cmd::merge::Args),
    /// Write (and submit) SLURM job arrays over the stage commands.
    Slurm(cmd::slurm::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Library warnings (tracing) go to stderr as one line each: the
    // work-directory lock warns there when a file system has no locks.
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(tracing::Level::WARN)
        .with_target(false)
        .without_time()
        .init();
    // Corrupt LAZ can trip asserts inside the decoder; the reader turns those
    // into errors naming the file, so their panic messages are noise.
    patchgraph::io::las::quiet_decoder_panics();
    let result = match cli.command {
        Command::Reconstruct(a) => cmd::reconstruct::run(a, &cli.global),
        Command::Render(a) => cmd::render::run(a, &cli.global),
        Command::Info(a) => cmd::info::run(a, &cli.global),
        Command::Config(a) => cmd::config::run(a, &cli.global),
        Command::Gen(a) => cmd::gen::run(a, &cli.global),
        Command::Scan(a) => cmd::scan::run(a, &cli.global),
        Command::Plan(a) => cmd::plan::run(a, &cli.global),
        Command::Bucket(a) => cmd::bucket::run(a, &cli.global),
        Command::Patches(a) => cmd::patches::run(a, &cli.global),
        Command::Tile(a) => cmd::tile::run(a, &cli.global),
        Command::Stitch(a) => cmd::stitch::run(a, &cli.global),
        Command::Mesh(a) => cmd::mesh::run(a, &cli.global),
        Command::Merge(a) => cmd::merge::run(a, &cli.global),
        Command::Slurm(a) => cmd::slurm::run(a, &cli.global),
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
