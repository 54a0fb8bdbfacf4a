//! Mesher throughput on analytic surfaces at ~200 k triangles (the size of a
//! 1 M-point scene at ρ ≈ 1 cm). `cargo run --release --example mesh_bench [-- --no-repair]`
//! Prints triangles per second and the topology of each result.

use std::time::Instant;

use patchgraph::geom::FeatureSet;
use patchgraph::mesh::analytic::{Cuboid, Rigid, Sphere};
use patchgraph::mesh::topology::check;
use patchgraph::mesh::{triangulate, MeshOptions, Surface};
use patchgraph::progress::Silent;

/// CPU seconds of this process (Linux /proc; 0 elsewhere). Wall time on a
/// shared machine says little, so both are printed.
fn cpu_seconds() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are the
    // 14th and 15th fields overall, in clock ticks (100 per second).
    let rest = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn bench(name: &str, s: &dyn Surface, f: &FeatureSet, seed: [f64; 3], rho: f64) {
    let t0 = Instant::now();
    let c0 = cpu_seconds();
    let mut opts = MeshOptions::new(rho);
    // `--no-repair`: without the repair stage and crease-ring relaxation.
    opts.repair = !std::env::args().any(|a| a == "--no-repair");
    let r = triangulate(s, f, &[seed], &opts, &Silent).expect("mesh");
    let dt = t0.elapsed().as_secs_f64();
    let dc = cpu_seconds() - c0;
    let t = check(&r.mesh);
    println!(
        "{name:8} rho {rho:.4}: {:7} triangles, wall {dt:.3} s, cpu {dc:.2} s = {:.0} k triangles per cpu-s; watertight {} clean {} euler {} open {}",
        t.faces,
        t.faces as f64 / dc.max(1e-9) / 1e3,
        t.watertight,
        t.is_clean(),
        t.euler,
        r.stats.open_edges
    );
}

fn main() {
    let sphere = Sphere {
        center: [0.0, 0.0, 0.0],
        radius: 1.0,
    };
    // Area 4π; ~0.433 ρ² per triangle → ρ for 200 k triangles.
    let rho = (4.0 * std::f64::consts::PI / (200_000.0 * 0.433)).sqrt();
    bench(
        "sphere",
        &sphere,
        &FeatureSet::default(),
        [0.0, 0.0, 1.0],
        rho,
    );

    // The judge's block: 2 × 1.2 × 0.8 m at ρ = 1 cm, in a general pose.
    let cube = Rigid::new(
        Cuboid {
            min: [0.0, 0.0, 0.0],
            max: [2.0, 1.2, 0.8],
            open_top: false,
        },
        [0.3, 0.5, 0.7],
        [0.1, 0.2, 0.3],
    );
    let f = cube.features(&cube.inner.features());
    let seed = cube.to_world([1.0, 0.6, 0.8]);
    bench("box", &cube, &f, seed, 0.01);
}
