//! Where the mesh's false sharp edges come from: runs the in-memory
//! pipeline's stages on one point file (world coordinates, as
//! `reconstruct` does) and writes, next to the mesh and lines the judge
//! scores, what `tools/crease_fp.py` needs to classify every sharp edge:
//! each vertex's kind (on a crease chain, a border chain, a corner, or
//! smooth) and which faces the repair stage added.
//!
//! `cargo run --release --example crease_diag -- POINTS OUT [--set key=value]...`
//!
//! Writes `OUT/mesh.ply`, `OUT/lines.ply` (world frame), `OUT/kinds.txt`
//! (one letter per mesh vertex: s, c, b, k = smooth, crease, border,
//! corner) and `OUT/fills.txt` (the index of the first repair fill face:
//! the repair appends its fills after the kept faces, and nothing later
//! reorders them).

mod common;

use std::io::Write;

use patchgraph::config::Length;
use patchgraph::geom::FeatureSet;
use patchgraph::geom::TriMesh;
use patchgraph::io::atomic::AtomicFile;
use patchgraph::io::mesh_io::{write_features, write_mesh, MeshWriteOptions};
use patchgraph::mesh::{
    seeds_from_patch_graph, triangulate, MeshOptions, PatchSurface, VertexKind,
};
use patchgraph::progress::Silent;

fn main() -> anyhow::Result<()> {
    let (input, out, cfg, _) = common::parse_args(&[])?;

    let (local, origin) = common::read_local(&input)?;

    // The graph and features the mesh of `reconstruct` comes from.
    let (b, _) = common::build_as_reconstruct(local, origin, &cfg)?;
    let (graph, features, cfg) = (b.graph, b.features, b.cfg);
    let rho = match cfg.mesh.edge_length {
        Length::Value(v) => v,
        Length::Auto => cfg.mesh.edge_factor * graph.sigma,
    };
    let surface = PatchSurface::new(&graph);
    let seeds = seeds_from_patch_graph(&graph, &features, rho);
    let r = triangulate(&surface, &features, &seeds, &MeshOptions::new(rho), &Silent)?;
    println!(
        "sigma {:.5} rho {rho:.5} faces {} fills {} relaxed {}",
        graph.sigma,
        r.mesh.faces.len(),
        r.stats.repair_added_faces,
        r.stats.relaxed_vertices
    );

    let shift = |p: [f64; 3]| [p[0] + origin[0], p[1] + origin[1], p[2] + origin[2]];
    let mesh = TriMesh {
        vertices: r.mesh.vertices.iter().map(|&p| shift(p)).collect(),
        faces: r.mesh.faces.clone(),
    };
    let mut fw: FeatureSet = features.clone();
    for l in &mut fw.lines {
        for p in &mut l.points {
            *p = shift(*p);
        }
    }
    for q in &mut fw.corners {
        *q = shift(*q);
    }
    let opts = MeshWriteOptions::default();
    write_mesh(&out.join("mesh.ply"), &mesh, &opts)?;
    write_features(&out.join("lines.ply"), &fw, &opts)?;

    let mut f = AtomicFile::create(&out.join("kinds.txt"))?;
    let letters: String = r
        .kinds
        .iter()
        .map(|k| match k {
            VertexKind::Smooth => 's',
            VertexKind::Crease => 'c',
            VertexKind::Border => 'b',
            VertexKind::Corner => 'k',
        })
        .collect();
    writeln!(f, "{letters}")?;
    f.commit()?;
    let mut f = AtomicFile::create(&out.join("fills.txt"))?;
    writeln!(
        f,
        "{} {} {}",
        r.mesh.faces.len() - r.stats.repair_added_faces,
        graph.sigma,
        rho
    )?;
    f.commit()?;
    Ok(())
}
