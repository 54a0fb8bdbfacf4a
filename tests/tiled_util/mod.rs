//! Test scaffolding for the tiled-pipeline tests: a generated roof, the
//! per-tile configuration, and a tiled run over points held in memory.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use patchgraph::config::{Length, MeshMode};
use patchgraph::geom::TriMesh;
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

/// An opener that serves `points` for any path, as the tiled stages open
/// their inputs.
pub fn mem_opener(
    points: &[[f64; 3]],
) -> impl Fn(&Path, &ReadOptions) -> Result<Box<dyn PointSource>, ReadError> {
    let pts = points.to_vec();
    move |p: &Path, _: &ReadOptions| -> Result<Box<dyn PointSource>, ReadError> {
        Ok(Box::new(MemorySource::new(
            &p.display().to_string(),
            pts.clone(),
        )))
    }
}

/// Every stage over `points` with a forced `tiles` layout, in `work`.
pub fn run_tiled(
    points: &[[f64; 3]],
    work: &Path,
    c: &Config,
    tiles: (u32, u32),
) -> Reconstruction {
    let open = mem_opener(points);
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

/// Edges with one face, as end points, sorted by the first end.
pub fn boundary_edges(m: &TriMesh) -> Vec<([f64; 3], [f64; 3])> {
    let mut count: std::collections::HashMap<(u32, u32), usize> = Default::default();
    for f in &m.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut out: Vec<_> = count
        .into_iter()
        .filter(|&(_, n)| n == 1)
        .map(|((a, b), _)| (m.vertices[a as usize], m.vertices[b as usize]))
        .collect();
    out.sort_by(|x, y| x.0[0].total_cmp(&y.0[0]).then(x.0[1].total_cmp(&y.0[1])));
    out
}

/// Area of the faces whose centroid passes `keep`.
pub fn area_where(m: &TriMesh, keep: impl Fn([f64; 3]) -> bool) -> f64 {
    m.faces
        .iter()
        .filter(|f| {
            let [a, b, c] = f.map(|i| m.vertices[i as usize]);
            keep([0, 1, 2].map(|k| (a[k] + b[k] + c[k]) / 3.0))
        })
        .map(|f| {
            let [a, b, c] = f.map(|i| m.vertices[i as usize]);
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let x = [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ];
            0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
        })
        .sum()
}

/// The whole mesh's area.
pub fn area(m: &TriMesh) -> f64 {
    area_where(m, |_| true)
}
