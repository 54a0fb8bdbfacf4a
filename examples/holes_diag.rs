//! Where the mesher leaves holes on the project's own generated scenes
//! (`synth`, the sampling `tests/mesh_scenes.rs` uses): meshes one scene
//! through the in-memory pipeline and lists every boundary loop with its
//! edge count, length, vertex kinds, and the ground-truth sharp edges
//! beside it (convex or concave, by the ground-truth faces). Writes
//! `OUT/mesh.ply`, `OUT/lines.ply` and `OUT/points.ply` (local frame).
//!
//! `cargo run --release --example holes_diag -- SCENE NOISE_PCT SEED OUT [--no-repair] [--n N]`

use std::collections::BTreeMap;
use std::path::PathBuf;

use patchgraph::config::{Config, Length};
use patchgraph::io::mesh_io::{write_features, write_mesh, MeshWriteOptions};
use patchgraph::mesh::topology::{boundary_edge_groups, check};
use patchgraph::mesh::{seeds_from_patch_graph, triangulate, MeshOptions, PatchSurface};
use patchgraph::progress::Silent;
use patchgraph::synth::{sample_uniform, Scene, SceneKind, SceneParams};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        anyhow::bail!("usage: SCENE NOISE_PCT SEED OUT [--no-repair] [--n N]");
    }
    let kind = SceneKind::ALL
        .iter()
        .copied()
        .find(|k| k.name() == args[0])
        .ok_or_else(|| anyhow::anyhow!("unknown scene {}", args[0]))?;
    let noise: f64 = args[1].parse()?;
    let seed: u64 = args[2].parse()?;
    let out = PathBuf::from(&args[3]);
    let no_repair = args[4..].iter().any(|a| a == "--no-repair");
    let n: usize = args[4..]
        .iter()
        .position(|a| a == "--n")
        .and_then(|i| args.get(4 + i + 1))
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(200_000);
    std::fs::create_dir_all(&out)?;

    let scene = Scene::build(kind, &SceneParams::default())?;
    let points = sample_uniform(&scene, n, noise / 100.0 * scene.diag, seed);
    let cfg = Config::default();
    let (graph, _) = patchgraph::patch::build(&points, [0.0; 3], &cfg, cfg.patch.seed, &Silent)?;
    let features = patchgraph::feature::extract(&graph, &points, &cfg.feature, &cfg.border);
    let rho = match cfg.mesh.edge_length {
        Length::Value(v) => v,
        Length::Auto => cfg.mesh.edge_factor * graph.sigma,
    };
    let surface = PatchSurface::new(&graph);
    let seeds = seeds_from_patch_graph(&graph, &features, rho);
    let mut opts = MeshOptions::new(rho);
    opts.repair = !no_repair;
    let r = triangulate(&surface, &features, &seeds, &opts, &Silent)?;
    let topo = check(&r.mesh);
    println!(
        "{} points, sigma {:.5}, rho {rho:.5}, {} patches, {} lines, {} corners",
        points.len(),
        graph.sigma,
        graph.patches.len(),
        features.lines.len(),
        features.corners.len()
    );
    println!("{topo:?}");
    println!("{:?}", r.stats);

    // Ground-truth sharp edges with their convexity.
    let gt = gt_sharp(&scene);
    // GT crease length followed by a feature line (within ρ), by convexity.
    let mut cover = [[0.0f64; 2]; 2];
    for (seg, convex) in &gt {
        let l = dist(seg[0], seg[1]);
        let steps = ((l / (0.25 * rho)).ceil() as usize).max(1);
        for k in 0..steps {
            let t = (k as f64 + 0.5) / steps as f64;
            let p = [
                seg[0][0] + t * (seg[1][0] - seg[0][0]),
                seg[0][1] + t * (seg[1][1] - seg[0][1]),
                seg[0][2] + t * (seg[1][2] - seg[0][2]),
            ];
            let d = features
                .lines
                .iter()
                .flat_map(|l| {
                    l.points
                        .windows(2)
                        .map(|w| patchgraph::geom::point_segment_distance(p, w[0], w[1]))
                })
                .fold(f64::INFINITY, f64::min);
            let i = usize::from(*convex);
            cover[i][0] += l / steps as f64;
            if d < rho {
                cover[i][1] += l / steps as f64;
            }
        }
    }
    println!(
        "GT creases followed by a feature line within rho: convex {:.2} of {:.2} m, concave {:.2} of {:.2} m",
        cover[1][1], cover[1][0], cover[0][1], cover[0][0]
    );

    let loops = boundary_edge_groups(&r.mesh);
    let crop: Option<usize> = args[4..]
        .iter()
        .position(|a| a == "--loop")
        .and_then(|i| args.get(4 + i + 1))
        .map(|s| s.parse())
        .transpose()?;
    let gt_normals = scene.face_normals();
    for (i, es) in loops.iter().enumerate() {
        if crop == Some(i) {
            dump_loop(
                &r,
                es,
                &scene,
                &gt_normals,
                &features,
                rho,
                &out.join(format!("loop{i}.ply")),
            )?;
        }
        let mut c = [0.0; 3];
        let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
        let mut vs: Vec<u32> = es.iter().flat_map(|&(a, b)| [a, b]).collect();
        vs.sort_unstable();
        vs.dedup();
        // Per loop vertex: the nearest GT sharp edge within 2ρ, by convexity.
        let mut near: BTreeMap<&str, usize> = BTreeMap::new();
        let mut maxd: f64 = 0.0;
        for &v in &vs {
            let p = r.mesh.vertices[v as usize];
            for k in 0..3 {
                c[k] += p[k] / vs.len() as f64;
            }
            *kinds
                .entry(format!("{:?}", r.kinds[v as usize]))
                .or_insert(0) += 1;
            let best = gt
                .iter()
                .map(|(s, convex)| {
                    (
                        patchgraph::geom::point_segment_distance(p, s[0], s[1]),
                        *convex,
                    )
                })
                .min_by(|x, y| x.0.total_cmp(&y.0));
            let label = match best {
                Some((d, true)) if d < 2.0 * rho => "convex",
                Some((d, false)) if d < 2.0 * rho => "concave",
                _ => "far",
            };
            if let Some((d, _)) = best {
                maxd = maxd.max(d);
            }
            *near.entry(label).or_insert(0) += 1;
        }
        let len: f64 = es
            .iter()
            .map(|&(a, b)| dist(r.mesh.vertices[a as usize], r.mesh.vertices[b as usize]))
            .sum();
        let mut segs = String::new();
        for (seg, convex) in &gt {
            let near = vs.iter().any(|&v| {
                patchgraph::geom::point_segment_distance(
                    r.mesh.vertices[v as usize],
                    seg[0],
                    seg[1],
                ) < 2.0 * rho
            });
            if !near {
                continue;
            }
            let l = dist(seg[0], seg[1]);
            let steps = ((l / (0.25 * rho)).ceil() as usize).max(1);
            let mut cov = 0;
            for k in 0..steps {
                let t = (k as f64 + 0.5) / steps as f64;
                let p = [
                    seg[0][0] + t * (seg[1][0] - seg[0][0]),
                    seg[0][1] + t * (seg[1][1] - seg[0][1]),
                    seg[0][2] + t * (seg[1][2] - seg[0][2]),
                ];
                let d = features
                    .lines
                    .iter()
                    .flat_map(|l| {
                        l.points
                            .windows(2)
                            .map(|w| patchgraph::geom::point_segment_distance(p, w[0], w[1]))
                    })
                    .fold(f64::INFINITY, f64::min);
                cov += usize::from(d < rho);
            }
            segs += &format!(
                " [{} {:.1} rho, lined {:.2}]",
                if *convex { "convex" } else { "concave" },
                l / rho,
                cov as f64 / steps as f64
            );
        }
        println!("  GT sharp edges near loop {i}:{segs}");
        println!(
            "loop {i}: {} edges, length {:.2} rho, centre [{:.3}, {:.3}, {:.3}], kinds {kinds:?}, beside GT creases {near:?}, farthest vertex from a GT crease {:.2} rho",
            es.len(),
            len / rho,
            c[0],
            c[1],
            c[2],
            maxd / rho
        );
    }
    let opts = MeshWriteOptions::default();
    write_mesh(&out.join("mesh.ply"), &r.mesh, &opts)?;
    write_features(&out.join("lines.ply"), &features, &opts)?;
    Ok(())
}

/// Prints loop `es` vertex by vertex in order (kind, distance to the
/// nearest feature line and to the nearest GT face, that face's normal),
/// and writes the faces within 6ρ of it to `path`.
fn dump_loop(
    r: &patchgraph::mesh::MeshResult,
    es: &[(u32, u32)],
    scene: &Scene,
    gtn: &[[f64; 3]],
    features: &patchgraph::geom::FeatureSet,
    rho: f64,
    path: &std::path::Path,
) -> anyhow::Result<()> {
    // Order the loop: follow the face half-edges' reverse.
    let bset: std::collections::BTreeSet<(u32, u32)> = es.iter().copied().collect();
    let mut next: BTreeMap<u32, u32> = BTreeMap::new();
    for f in &r.mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if bset.contains(&(a.min(b), a.max(b))) {
                next.insert(b, a);
            }
        }
    }
    let start = es[0].0;
    let mut v = start;
    let mut order = vec![];
    loop {
        order.push(v);
        match next.get(&v) {
            Some(&n) if n != start && order.len() <= es.len() => v = n,
            _ => break,
        }
    }
    let vp = |v: u32| r.mesh.vertices[v as usize];
    for (k, &v) in order.iter().enumerate() {
        let p = vp(v);
        let dl = features
            .lines
            .iter()
            .flat_map(|l| {
                l.points
                    .windows(2)
                    .map(|w| patchgraph::geom::point_segment_distance(p, w[0], w[1]))
            })
            .fold(f64::INFINITY, f64::min);
        let (df, fi) = scene
            .mesh
            .faces
            .iter()
            .enumerate()
            .map(|(fi, f)| {
                let q = f.map(|x| scene.mesh.vertices[x as usize]);
                let n = gtn[fi];
                let h = (p[0] - q[0][0]) * n[0] + (p[1] - q[0][1]) * n[1] + (p[2] - q[0][2]) * n[2];
                (tri_dist(p, q), fi, h)
            })
            .min_by(|x, y| x.0.total_cmp(&y.0))
            .map(|(d, fi, h)| (d.copysign(h), fi))
            .unwrap_or((f64::NAN, 0));
        let nxt = order[(k + 1) % order.len()];
        println!(
            "  {v:6} {:?} p [{:.3} {:.3} {:.3}] next edge {:.2} rho, line {:.2} rho, GT face {fi} n [{:.2} {:.2} {:.2}] signed dist {:.2} rho",
            r.kinds[v as usize],
            p[0], p[1], p[2],
            dist(p, vp(nxt)) / rho,
            dl / rho,
            gtn[fi][0], gtn[fi][1], gtn[fi][2],
            df / rho
        );
    }
    let c = order.iter().fold([0.0; 3], |acc, &v| {
        let p = vp(v);
        [
            acc[0] + p[0] / order.len() as f64,
            acc[1] + p[1] / order.len() as f64,
            acc[2] + p[2] / order.len() as f64,
        ]
    });
    let rad = order.iter().map(|&v| dist(vp(v), c)).fold(0.0, f64::max) + 4.0 * rho;
    let faces: Vec<[u32; 3]> = r
        .mesh
        .faces
        .iter()
        .filter(|f| f.iter().any(|&v| dist(vp(v), c) < rad))
        .copied()
        .collect();
    let m = patchgraph::geom::TriMesh {
        vertices: r.mesh.vertices.clone(),
        faces,
    };
    write_mesh(path, &m, &MeshWriteOptions::default())?;
    Ok(())
}

fn tri_dist(p: [f64; 3], t: [[f64; 3]; 3]) -> f64 {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let n = cross(sub(t[1], t[0]), sub(t[2], t[0]));
    let l = dot(n, n).sqrt();
    if l > 0.0 {
        let n = [n[0] / l, n[1] / l, n[2] / l];
        let h = dot(sub(p, t[0]), n);
        let q = [p[0] - h * n[0], p[1] - h * n[1], p[2] - h * n[2]];
        if (0..3).all(|k| dot(cross(sub(t[(k + 1) % 3], t[k]), sub(q, t[k])), n) >= 0.0) {
            return h.abs();
        }
    }
    (0..3)
        .map(|k| patchgraph::geom::point_segment_distance(p, t[k], t[(k + 1) % 3]))
        .fold(f64::INFINITY, f64::min)
}

/// GT sharp segments and whether each is convex (the solid's inside angle
/// below 180°), from the two GT faces at the edge.
fn gt_sharp(scene: &Scene) -> Vec<([[f64; 3]; 2], bool)> {
    let m = &scene.mesh;
    let mut by_edge: BTreeMap<(u32, u32), Vec<usize>> = BTreeMap::new();
    for (fi, f) in m.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(fi);
        }
    }
    let normals = scene.face_normals();
    scene
        .sharp_edges
        .iter()
        .map(|e| {
            let (a, b) = (e.v[0].min(e.v[1]), e.v[0].max(e.v[1]));
            let convex = match by_edge.get(&(a, b)).map(|v| &v[..]) {
                Some([f, g]) => {
                    // The third vertex of g below f's plane: convex.
                    let gv = m.faces[*g];
                    let third = gv.iter().copied().find(|&v| v != a && v != b).unwrap_or(a);
                    let p = m.vertices[third as usize];
                    let q = m.vertices[a as usize];
                    let n = normals[*f];
                    (p[0] - q[0]) * n[0] + (p[1] - q[1]) * n[1] + (p[2] - q[2]) * n[2] < 0.0
                }
                _ => true,
            };
            (e.seg, convex)
        })
        .collect()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}
