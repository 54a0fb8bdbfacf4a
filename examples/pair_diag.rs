//! Which patch pairs trace a crease line: runs the in-memory pipeline's
//! patch graph and feature stages on one point file and writes, in the
//! world frame, every crease feature point with the pair it comes from, the
//! patches, their topology and the extracted lines, for a script to match
//! a false line to the pairs behind it.
//!
//! `cargo run --release --example pair_diag -- POINTS OUT [--set key=value]...`
//!
//! Writes `OUT/pairs.txt` (x y z tx ty tz a b linked, then the
//! angle in degrees between the pair's quadratic LSF normals at the centres'
//! midpoint and at the point), `OUT/patches.txt`
//! (id cx cy cz nx ny nz points residual clean primitive radius origin),
//! `OUT/adjacency.txt` (one line per patch: its neighbours),
//! `OUT/lines.ply` (the feature lines, world frame) and `OUT/info.txt`
//! (sigma noise origin).

mod common;

use std::io::Write;

use patchgraph::io::atomic::AtomicFile;
use patchgraph::io::mesh_io::{write_features, MeshWriteOptions};
use patchgraph::patch::Primitive;

fn main() -> anyhow::Result<()> {
    let (input, out, cfg, _) = common::parse_args(&[])?;
    let (local, origin) = common::read_local(&input)?;
    // The graph and lines `reconstruct` meshes.
    let (b, local) = common::build_as_reconstruct(local, origin, &cfg)?;
    let (graph, cfg) = (b.graph, b.cfg);
    let shift = |p: [f64; 3]| [p[0] + origin[0], p[1] + origin[1], p[2] + origin[2]];

    let pairs = patchgraph::feature::crease_pair_points(&graph, &local, &cfg.feature);
    let mut f = AtomicFile::create(&out.join("pairs.txt"))?;
    for p in &pairs {
        let q = shift(p.point.pos);
        let t = p.point.tangent;
        // The angle between the two quadratic LSFs' normals at the centres'
        // midpoint and at the feature point: what curvature leaves of the
        // normal break.
        let (pa, pb) = (&graph.patches[p.a as usize], &graph.patches[p.b as usize]);
        let mid = [
            0.5 * (pa.center[0] + pb.center[0]),
            0.5 * (pa.center[1] + pb.center[1]),
            0.5 * (pa.center[2] + pb.center[2]),
        ];
        let angle = |x: [f64; 3]| {
            let (_, na) = pa.project(x);
            let (_, nb) = pb.project(x);
            let c = (na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2])
                .abs()
                .min(1.0);
            c.acos().to_degrees()
        };
        writeln!(
            f,
            "{:.6} {:.6} {:.6} {:.5} {:.5} {:.5} {} {} {} {:.2} {:.2}",
            q[0],
            q[1],
            q[2],
            t[0],
            t[1],
            t[2],
            p.a,
            p.b,
            p.linked as u8,
            angle(mid),
            angle(p.point.pos)
        )?;
    }
    f.commit()?;

    let max_residual = (patchgraph::feature::crease::RESIDUAL_RATIO * graph.noise)
        .max(patchgraph::feature::crease::RESIDUAL_FLOOR * graph.sigma);
    let mut f = AtomicFile::create(&out.join("patches.txt"))?;
    for (i, p) in graph.patches.iter().enumerate() {
        let c = shift(p.center);
        let (_, n) = patchgraph::feature::crease::frame_plane(p);
        let (kind, radius) = match p.primitive {
            None => ("none", 0.0),
            Some(Primitive::Plane) => ("plane", 0.0),
            Some(Primitive::Cylinder { radius }) => ("cylinder", radius),
            Some(Primitive::Sphere { radius }) => ("sphere", radius),
        };
        writeln!(
            f,
            "{i} {:.6} {:.6} {:.6} {:.5} {:.5} {:.5} {} {:.6} {} {kind} {radius:.5} {}",
            c[0],
            c[1],
            c[2],
            n[0],
            n[1],
            n[2],
            p.points.len(),
            p.residual,
            (p.residual <= max_residual) as u8,
            p.origin_patch
        )?;
    }
    f.commit()?;

    let mut f = AtomicFile::create(&out.join("adjacency.txt"))?;
    for adj in &graph.adjacency {
        let s: Vec<String> = adj.iter().map(|j| j.to_string()).collect();
        writeln!(f, "{}", s.join(" "))?;
    }
    f.commit()?;

    let mut fs = b.features;
    for l in &mut fs.lines {
        for p in &mut l.points {
            *p = shift(*p);
        }
    }
    for q in &mut fs.corners {
        *q = shift(*q);
    }
    write_features(&out.join("lines.ply"), &fs, &MeshWriteOptions::default())?;

    let mut f = AtomicFile::create(&out.join("info.txt"))?;
    writeln!(
        f,
        "{} {} {} {} {}",
        graph.sigma, graph.noise, origin[0], origin[1], origin[2]
    )?;
    f.commit()?;
    println!(
        "sigma {:.5} patches {} pair points {} lines {} corners {}",
        graph.sigma,
        graph.patches.len(),
        pairs.len(),
        fs.lines.len(),
        fs.corners.len()
    );
    Ok(())
}
