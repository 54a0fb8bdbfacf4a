//! Where the mesher leaves holes and self-intersections: runs the in-memory
//! pipeline's stages on one point file (any format `reconstruct` reads,
//! world coordinates), then lists every boundary loop (edge count, world
//! centre, what its vertices are) and the mesher's counters. Writes
//! `OUT/mesh.ply` and `OUT/lines.ply` (world frame) for the judge.
//!
//! `cargo run --release --example mesh_holes -- POINTS OUT [--no-repair] [--rims] [--set key=value]...`
//!
//! `--rims` also lists, for every loop of fewer than 100 edges, its
//! vertices in loop order (local position, kind, and whether the edge to
//! the next one is a feature chain edge), to tell where a hole's rim runs
//! along a crease or border line and where not.

mod common;

use std::collections::BTreeMap;
use std::time::Instant;

use patchgraph::config::Length;
use patchgraph::geom::{FeatureSet, TriMesh};
use patchgraph::io::mesh_io::{write_features, write_mesh, MeshWriteOptions};
use patchgraph::mesh::topology::{boundary_edge_groups, check};
use patchgraph::mesh::{seeds_from_patch_graph, triangulate, MeshOptions, PatchSurface};
use patchgraph::progress::Silent;

fn main() -> anyhow::Result<()> {
    // `--no-repair` meshes without the repair stage, to see what it does.
    let (input, out, cfg, flags) = common::parse_args(&["--no-repair", "--rims"])?;
    let no_repair = flags[0];
    let rims = flags[1];

    let (local, origin) = common::read_local(&input)?;

    let t = Instant::now();
    let (b, local) = common::build_as_reconstruct(local, origin, &cfg)?;
    let (graph, features, cfg) = (b.graph, b.features, b.cfg);
    let t_graph = t.elapsed().as_secs_f64();
    let rho = match cfg.mesh.edge_length {
        Length::Value(v) => v,
        Length::Auto => cfg.mesh.edge_factor * graph.sigma,
    };
    let t = Instant::now();
    let surface = PatchSurface::new(&graph);
    let seeds = seeds_from_patch_graph(&graph, &features, rho);
    let mut opts = MeshOptions::new(rho);
    opts.repair = !no_repair;
    let r = triangulate(&surface, &features, &seeds, &opts, &Silent)?;
    let t_mesh = t.elapsed().as_secs_f64();
    let topo = check(&r.mesh);
    println!(
        "{} points, sigma {:.5}, rho {rho:.5}, {} patches, {} lines, {} corners; graph+features {t_graph:.2} s, mesh {t_mesh:.2} s",
        local.len(),
        graph.sigma,
        graph.patches.len(),
        features.lines.len(),
        features.corners.len()
    );
    println!("{topo:?}");
    println!("{:?}", r.stats);

    // Boundary loops.
    let loops = boundary_edge_groups(&r.mesh);
    for (i, es) in loops.iter().enumerate() {
        let mut c = [0.0; 3];
        let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
        let mut vs: Vec<u32> = es.iter().flat_map(|&(a, b)| [a, b]).collect();
        vs.sort_unstable();
        vs.dedup();
        for &v in &vs {
            let p = r.mesh.vertices[v as usize];
            for k in 0..3 {
                c[k] += p[k] / vs.len() as f64;
            }
            *kinds
                .entry(format!("{:?}", r.kinds[v as usize]))
                .or_insert(0) += 1;
        }
        let len: f64 = es
            .iter()
            .map(|&(a, b)| dist(r.mesh.vertices[a as usize], r.mesh.vertices[b as usize]))
            .sum();
        let near_corner = features
            .corners
            .iter()
            .map(|&q| dist(q, c))
            .fold(f64::INFINITY, f64::min);
        if es.len() <= 6 {
            for &(a, b) in es {
                let (pa, pb) = (r.mesh.vertices[a as usize], r.mesh.vertices[b as usize]);
                println!(
                    "    {a}({:?}) - {b}({:?}) len {:.2} rho",
                    r.kinds[a as usize],
                    r.kinds[b as usize],
                    dist(pa, pb) / rho
                );
            }
        }
        if rims && es.len() < 100 {
            print_rim(&r.mesh, &r.kinds, &features, es, rho);
        }
        println!(
            "loop {i}: {} edges, length {:.2} rho, local centre [{:.3}, {:.3}, {:.3}], nearest corner {:.2} rho, kinds {kinds:?}",
            es.len(),
            len / rho,
            c[0],
            c[1],
            c[2],
            near_corner / rho
        );
    }

    let si = patchgraph::mesh::topology::self_intersecting_edges(&r.mesh);
    let mut by_kind: BTreeMap<String, usize> = BTreeMap::new();
    for &(a, b) in &si {
        let mut k = [
            format!("{:?}", r.kinds[a as usize]),
            format!("{:?}", r.kinds[b as usize]),
        ];
        k.sort();
        let p = r.mesh.vertices[a as usize];
        let dc = features
            .corners
            .iter()
            .map(|&q| dist(q, p))
            .fold(f64::INFINITY, f64::min);
        let near = if dc < 4.0 * rho {
            "near corner"
        } else {
            "away"
        };
        *by_kind
            .entry(format!("{}-{} {near}", k[0], k[1]))
            .or_insert(0) += 1;
    }
    println!("self-intersecting edges {}: {by_kind:?}", si.len());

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
    Ok(())
}

/// The loop's vertices in order (walked along the loop's edges `es`), each
/// with its kind, and the feature line nearest the midpoint of the edge to
/// the next vertex (kind and distance in ρ).
fn print_rim(
    mesh: &TriMesh,
    kinds: &[patchgraph::mesh::VertexKind],
    features: &FeatureSet,
    es: &[(u32, u32)],
    rho: f64,
) {
    let mut adj: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    for &(a, b) in es {
        adj.entry(a).or_default().push(b);
        adj.entry(b).or_default().push(a);
    }
    let Some(&(start, _)) = es.first() else {
        return;
    };
    let nearest = |m: [f64; 3]| -> (String, f64) {
        let mut best = ("-".to_string(), f64::INFINITY);
        for l in &features.lines {
            for w in l.points.windows(2) {
                let d = patchgraph::geom::point_segment_distance(m, w[0], w[1]);
                if d < best.1 {
                    best = (format!("{:?}", l.kind), d);
                }
            }
        }
        best
    };
    let (mut prev, mut v) = (u32::MAX, start);
    for _ in 0..es.len() {
        // A pinched loop visits a vertex twice; any unused way on will do.
        let Some(&w) = adj
            .get(&v)
            .and_then(|ns| ns.iter().find(|&&n| n != prev).or(ns.first()))
        else {
            break;
        };
        let (p, q) = (mesh.vertices[v as usize], mesh.vertices[w as usize]);
        let m = [
            (p[0] + q[0]) / 2.0,
            (p[1] + q[1]) / 2.0,
            (p[2] + q[2]) / 2.0,
        ];
        let (kind, d) = nearest(m);
        println!(
            "    {v} [{:.3}, {:.3}, {:.3}] {:?}, edge on: {kind} at {:.2} rho",
            p[0],
            p[1],
            p[2],
            kinds[v as usize],
            d / rho
        );
        (prev, v) = (v, w);
        if v == start {
            break;
        }
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}
