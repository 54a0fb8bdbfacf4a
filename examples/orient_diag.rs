//! Patch-graph orientation against ground truth: builds the patch graph of
//! one point file as `reconstruct` does (world coordinates shifted to the
//! local origin, σ refined where it refines) and its initialisation at that
//! σ, and writes, per stage, every patch's frame origin and normal (world
//! frame) and the topology edges, so a script can compare the normals with
//! the true outward ones.
//!
//! `cargo run --release --example orient_diag -- POINTS OUT [--set key=value]...`
//!
//! Writes `OUT/init_patches.txt`, `OUT/final_patches.txt` (one patch a line:
//! ox oy oz nx ny nz points) and `OUT/init_edges.txt`, `OUT/final_edges.txt`
//! (one edge a line: a b).

mod common;

use std::io::Write;
use std::path::Path;

use patchgraph::io::atomic::AtomicFile;
use patchgraph::patch::PatchGraph;
use patchgraph::progress::Silent;

fn dump(out: &Path, stage: &str, g: &PatchGraph, origin: [f64; 3]) -> anyhow::Result<()> {
    let mut f = AtomicFile::create(&out.join(format!("{stage}_patches.txt")))?;
    for p in &g.patches {
        let o = p.frame.origin;
        let n = p.frame.n;
        writeln!(
            f,
            "{} {} {} {} {} {} {}",
            o[0] + origin[0],
            o[1] + origin[1],
            o[2] + origin[2],
            n[0],
            n[1],
            n[2],
            p.points.len()
        )?;
    }
    f.commit()?;
    let mut f = AtomicFile::create(&out.join(format!("{stage}_edges.txt")))?;
    for (a, l) in g.adjacency.iter().enumerate() {
        for &b in l {
            if (a as u32) < b {
                writeln!(f, "{a} {b}")?;
            }
        }
    }
    f.commit()?;
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let (input, out, cfg, _) = common::parse_args(&[])?;

    let (local, origin) = common::read_local(&input)?;

    // The graph `reconstruct` meshes, and the initialisation at its σ.
    let (b, local) = common::build_as_reconstruct(local, origin, &cfg)?;
    let (graph, cfg) = (b.graph, b.cfg);
    let (init, init_stats) = patchgraph::patch::init::init(&local, origin, &cfg, &Silent)?;
    dump(&out, "init", &init, origin)?;
    dump(&out, "final", &graph, origin)?;
    println!(
        "sigma {:.5} noise {:.5} stacked edges removed {} patches {} -> {}",
        graph.sigma,
        graph.noise,
        init_stats.edges_removed_stacked,
        init.patches.len(),
        graph.patches.len()
    );
    Ok(())
}
