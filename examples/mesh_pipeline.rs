//! Patch graph → features → mesh on a judge scene directory (points.xyz in
//! a local frame, i.e. generated with `--offset 0,0,0`). Writes
//! `DIR/mesh.ply` and `DIR/lines.ply`; prints timings, topology and mesher
//! stats. `cargo run --release --example mesh_pipeline -- DIR [edge_length]`

use std::path::PathBuf;
use std::time::Instant;

use patchgraph::config::{Config, Length};
use patchgraph::io::mesh_io::{write_features, write_mesh, MeshWriteOptions};
use patchgraph::mesh::topology::check;
use patchgraph::mesh::{seeds_from_patch_graph, triangulate, MeshOptions, PatchSurface};
use patchgraph::progress::Silent;

fn main() -> anyhow::Result<()> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or_else(|| anyhow::anyhow!("usage: DIR [rho]"))?,
    );
    let text = std::fs::read_to_string(dir.join("points.xyz"))?;
    let points: Vec<[f64; 3]> = text
        .lines()
        .filter_map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect();
            (v.len() >= 3).then(|| [v[0], v[1], v[2]])
        })
        .collect();
    let cfg = Config::default();
    let t = Instant::now();
    let (graph, stats) = patchgraph::patch::build(&points, [0.0; 3], &cfg, 1, &Silent)?;
    let t_patch = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let features = patchgraph::feature::extract(&graph, &points, &cfg.feature, &cfg.border);
    let t_feat = t.elapsed().as_secs_f64();
    let rho = match std::env::args().nth(2).and_then(|s| s.parse::<f64>().ok()) {
        Some(r) => r,
        None => match cfg.mesh.edge_length {
            Length::Value(v) => v,
            Length::Auto => cfg.mesh.edge_factor * graph.sigma,
        },
    };
    let t = Instant::now();
    let surface = PatchSurface::new(&graph);
    let seeds = seeds_from_patch_graph(&graph, &features, rho);
    let r = triangulate(&surface, &features, &seeds, &MeshOptions::new(rho), &Silent)?;
    let t_mesh = t.elapsed().as_secs_f64();
    let topo = check(&r.mesh);
    println!(
        "{} points, sigma {:.4}, {} patches, {} feature lines, {} corners, rho {rho:.4}",
        points.len(),
        graph.sigma,
        stats.patches,
        features.lines.len(),
        features.corners.len()
    );
    println!("time: patch {t_patch:.2} s, features {t_feat:.2} s, mesh {t_mesh:.2} s");
    println!("{topo:?}");
    println!("{:?}", r.stats);
    write_mesh(&dir.join("mesh.ply"), &r.mesh, &MeshWriteOptions::default())?;
    write_features(
        &dir.join("lines.obj"),
        &features,
        &MeshWriteOptions::default(),
    )?;
    Ok(())
}
