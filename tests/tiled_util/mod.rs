//! Test scaffolding for the tiled-pipeline tests: a generated roof, the
//! per-tile configuration, and a tiled run over points held in memory.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use patchgraph::config::{Length, MeshMode};
use patchgraph::io::{MemorySource, PointSource, ReadError, ReadOptions};
use patchgraph::pipeline::tiled::{self, TileOrder, TiledOptions};
use patchgraph::pipeline::Reconstruction;
use patchgraph::progress::Silent;
use patchgraph::Config;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// A roof: two planes z = 1 − |y| meeting in a 90° ridge along x, sampled
/// on a jittered grid over [0, 4] × [−1, 1].
pub fn roof(spacing: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = StdRng::seed_from_u64(seed);
    let (nx, ny) = ((4.0 / spacing) as i64, (2.0 / spacing) as i64);
    let mut out = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            let x = (i as f64 + rng.random_range(0.1..0.9)) * spacing;
            let y = -1.0 + (j as f64 + rng.random_range(0.1..0.9)) * spacing;
            out.push([x, y, 1.0 - y.abs()]);
        }
    }
    out
}

/// σ fixed, fast spill compression, and the per-tile mesh path (`auto`
/// meshes inputs this small whole).
pub fn cfg(sigma: f64) -> Config {
    let mut c = Config::default();
    c.patch.sigma = Length::Value(sigma);
    c.tiling.zstd_level = 1;
    c.tiling.mesh = MeshMode::Tiles;
    c
}

/// Every stage over `points` with a forced `tiles` layout, in `work`.
pub fn run_tiled(
    points: &[[f64; 3]],
    work: &Path,
    c: &Config,
    tiles: (u32, u32),
) -> Reconstruction {
    let pts = points.to_vec();
    let open = move |p: &Path, _: &ReadOptions| -> Result<Box<dyn PointSource>, ReadError> {
        Ok(Box::new(MemorySource::new(
            &p.display().to_string(),
            pts.clone(),
        )))
    };
    let inputs = [PathBuf::from("scene.mem")];
    let opts = TiledOptions {
        tiles: Some(tiles),
        order: TileOrder::LargestFirst,
    };
    tiled::reconstruct_tiled(&inputs, work, &open, c, &opts, &Silent).unwrap()
}

/// The `patchgraph` binary of this build.
pub fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_patchgraph"))
}

/// Runs `cmd`, failing the test with its stderr unless it succeeds.
pub fn ok(cmd: &mut std::process::Command) {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}
