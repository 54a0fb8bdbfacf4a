//! Tells whether a hole a tiled run has and the in-memory run lacks comes
//! from the stitched patch graph, from its feature lines, or from the two
//! together (issue #6): meshes the in-memory graph of INPUT and the stitched
//! graph of the work directory WORK, each with its own lines and with the
//! other's, with and without the mesher's repair, and counts the boundary
//! edges inside a box (world coordinates, half-widths 0.35, 0.35, 0.15
//! unless given). Both graphs are meshed whole, so seams play no part.
//!
//! `cargo run --release --example stitch_swap -- INPUT WORK PATCH_SEED X Y Z [HX HY HZ]`
//!
//! WORK must hold a finished `stitch` stage of INPUT with the same
//! configuration (`reconstruct INPUT --tiles NxM --work WORK`, patch seed
//! PATCH_SEED). Prints one line per case: boundary edges in the box, and in
//! the whole mesh.

use std::collections::HashMap;
use std::path::Path;

use anyhow::Context;
use patchgraph::geom::FeatureSet;
use patchgraph::io::{self, PointChunk, ReadOptions};
use patchgraph::mesh::{self, MeshOptions, PatchSurface};
use patchgraph::patch::PatchGraph;
use patchgraph::progress::Silent;
use patchgraph::Config;

/// `f` moved by `d` (from one graph's frame into the other's).
fn shifted(f: &FeatureSet, d: [f64; 3]) -> FeatureSet {
    let mv = |p: &mut [f64; 3]| (0..3).for_each(|k| p[k] += d[k]);
    let mut f = f.clone();
    f.lines
        .iter_mut()
        .for_each(|l| l.points.iter_mut().for_each(mv));
    f.corners.iter_mut().for_each(mv);
    f
}

/// Boundary edges of the mesh of `g` with `f` (frame origin `origin`):
/// (inside the box, all).
fn boundary_edges(
    g: &PatchGraph,
    f: &FeatureSet,
    origin: [f64; 3],
    cfg: &Config,
    (centre, half): ([f64; 3], [f64; 3]),
    repair: bool,
) -> anyhow::Result<(usize, usize)> {
    let rho = cfg.mesh.edge_factor * g.sigma;
    let surface = PatchSurface::new(g);
    let seeds = mesh::seeds_from_patch_graph(g, f, rho);
    let mut opts = MeshOptions::new(rho);
    opts.repair = repair;
    let r = mesh::triangulate(&surface, f, &seeds, &opts, &Silent)?;
    let mut faces_of: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &r.mesh.faces {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *faces_of.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let inside = |v: u32| {
        let p = r.mesh.vertices[v as usize];
        (0..3).all(|k| (p[k] + origin[k] - centre[k]).abs() <= half[k])
    };
    let open: Vec<(u32, u32)> = faces_of
        .iter()
        .filter(|&(_, &n)| n == 1)
        .map(|(&e, _)| e)
        .collect();
    let in_box = open
        .iter()
        .filter(|&&(a, b)| inside(a) && inside(b))
        .count();
    Ok((in_box, open.len()))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 6 && args.len() != 9 {
        anyhow::bail!("usage: INPUT WORK PATCH_SEED X Y Z [HX HY HZ]");
    }
    let input = Path::new(&args[0]);
    let work = Path::new(&args[1]);
    let num = |i: usize| -> anyhow::Result<f64> {
        args[i]
            .parse()
            .with_context(|| format!("argument {}: {:?}", i + 1, args[i]))
    };
    let centre = [num(3)?, num(4)?, num(5)?];
    let half = if args.len() == 9 {
        [num(6)?, num(7)?, num(8)?]
    } else {
        [0.35, 0.35, 0.15]
    };
    let mut cfg = Config::default();
    cfg.patch.seed = args[2].parse().context("PATCH_SEED")?;

    let mut src = io::open_points(
        input,
        &ReadOptions {
            classes: Vec::new(),
        },
    )?;
    let (mut points, mut chunk) = (Vec::new(), PointChunk::default());
    while src.read_chunk(&mut chunk, cfg.input.chunk_points)? {
        points.extend_from_slice(&chunk.xyz);
    }
    let ou = patchgraph::pipeline::local::local_origin(&points);
    let local: Vec<[f64; 3]> = points
        .iter()
        .map(|p| [p[0] - ou[0], p[1] - ou[1], p[2] - ou[2]])
        .collect();
    let (local, _) = patchgraph::patch::outliers::drop_isolated(local, &cfg, None);
    let u = patchgraph::pipeline::local::build_graph(&local, ou, &cfg, &Silent)?;
    let st = patchgraph::stitch::load(work)?;
    let (gs, fs, os) = (st.to_patch_graph(), st.features(), st.frame_origin);
    let to_u = [os[0] - ou[0], os[1] - ou[1], os[2] - ou[2]];
    let to_s = to_u.map(|c| -c);
    println!("sigma: in memory {}, stitched {}", u.graph.sigma, gs.sigma);
    let bx = (centre, half);
    for repair in [false, true] {
        let cases: [(&str, &PatchGraph, FeatureSet, [f64; 3]); 4] = [
            (
                "in-memory graph, its lines",
                &u.graph,
                u.features.clone(),
                ou,
            ),
            (
                "in-memory graph, stitched lines",
                &u.graph,
                shifted(&fs, to_u),
                ou,
            ),
            ("stitched graph, its lines", &gs, fs.clone(), os),
            (
                "stitched graph, in-memory lines",
                &gs,
                shifted(&u.features, to_s),
                os,
            ),
        ];
        for (name, g, f, o) in cases {
            let (n, all) = boundary_edges(g, &f, o, &u.cfg, bx, repair)?;
            println!("repair {repair:5}: {name:32} {n:5} boundary edges in the box, {all} in all");
        }
    }
    Ok(())
}
