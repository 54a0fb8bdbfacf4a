//! The mesher on analytic surfaces: topology, geometry and feature chains
//! asserted numerically.

use patchgraph::geom::{FeatureSet, TriMesh};
use patchgraph::mesh::analytic::{Cuboid, Cylinder, Sheet, Sphere};
use patchgraph::mesh::topology::check;
use patchgraph::mesh::{triangulate, MeshOptions, MeshResult, Surface};
use patchgraph::progress::Silent;

fn run(s: &dyn Surface, f: &FeatureSet, seeds: &[[f64; 3]], rho: f64) -> MeshResult {
    triangulate(s, f, seeds, &MeshOptions::new(rho), &Silent).expect("mesh")
}

fn edge_lengths(m: &TriMesh) -> Vec<f64> {
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    for f in &m.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if seen.insert((a.min(b), a.max(b))) {
                let (p, q) = (m.vertices[a as usize], m.vertices[b as usize]);
                out.push(
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt(),
                );
            }
        }
    }
    out
}

fn frac_in(v: &[f64], lo: f64, hi: f64) -> f64 {
    v.iter().filter(|&&x| x >= lo && x <= hi).count() as f64 / v.len() as f64
}

#[test]
fn sphere_is_a_watertight_genus_0_mesh_on_the_sphere() {
    let s = Sphere {
        center: [0.3, -0.2, 0.1],
        radius: 1.0,
    };
    let rho = 0.1;
    let r = run(&s, &FeatureSet::default(), &[[0.3, -0.2, 1.1]], rho);
    let t = check(&r.mesh);
    eprintln!("{t:?} {:?}", r.stats);
    assert!(t.is_clean(), "{t:?}");
    assert!(t.watertight, "{t:?}");
    assert_eq!((t.euler, t.components), (2, 1));
    for p in &r.mesh.vertices {
        let d = ((p[0] - 0.3).powi(2) + (p[1] + 0.2).powi(2) + (p[2] - 0.1).powi(2)).sqrt();
        assert!((d - 1.0).abs() < 1e-9);
    }
    let l = edge_lengths(&r.mesh);
    let f = frac_in(&l, 0.5 * rho, 2.0 * rho);
    eprintln!("edges in [0.5, 2]ρ: {f}");
    assert!(f >= 0.95);
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn unit(a: [f64; 3]) -> [f64; 3] {
    let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    [a[0] / l, a[1] / l, a[2] / l]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// (edge, dihedral in degrees) for every two-face edge.
fn dihedrals(m: &TriMesh) -> Vec<((u32, u32), f64)> {
    let mut map: std::collections::HashMap<(u32, u32), Vec<[f64; 3]>> = Default::default();
    for f in &m.faces {
        let p = f.map(|i| m.vertices[i as usize]);
        let n = unit(cross(sub(p[1], p[0]), sub(p[2], p[0])));
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            map.entry((a.min(b), a.max(b))).or_default().push(n);
        }
    }
    let mut v: Vec<_> = map
        .into_iter()
        .filter(|(_, ns)| ns.len() == 2)
        .map(|(e, ns)| (e, dot(ns[0], ns[1]).clamp(-1.0, 1.0).acos().to_degrees()))
        .collect();
    v.sort_by_key(|x| x.0);
    v
}

fn point_seg(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let t = (dot(sub(p, a), ab) / dot(ab, ab)).clamp(0.0, 1.0);
    let q = [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]];
    let d = sub(p, q);
    dot(d, d).sqrt()
}

/// Index of the feature segment holding both ends of the edge, if any.
fn on_line(f: &FeatureSet, p: [f64; 3], q: [f64; 3]) -> Option<usize> {
    f.lines.iter().position(|l| {
        let k = l.points.len();
        let segs = if l.closed { k } else { k - 1 };
        (0..segs).any(|s| {
            let (a, b) = (l.points[s], l.points[(s + 1) % k]);
            point_seg(p, a, b) < 1e-9 && point_seg(q, a, b) < 1e-9
        })
    })
}

/// Sharp edges lie on feature lines, creases are fully covered by mesh
/// edges, and the dihedral there is `expect_deg`. Returns the number of
/// sharp edges.
fn assert_creases(m: &TriMesh, f: &FeatureSet, expect_deg: f64) -> usize {
    let mut sharp = 0;
    let mut covered = vec![0.0; f.lines.len()];
    for ((a, b), deg) in dihedrals(m) {
        let (p, q) = (m.vertices[a as usize], m.vertices[b as usize]);
        let line = on_line(f, p, q);
        if deg > 25.0 {
            sharp += 1;
            assert!(
                line.is_some(),
                "sharp edge {p:?}-{q:?} ({deg}°) off every crease"
            );
        }
        if let Some(i) = line {
            assert!((deg - expect_deg).abs() < 1e-6, "crease edge at {deg}°");
            covered[i] += dot(sub(p, q), sub(p, q)).sqrt();
        }
    }
    for (l, c) in f.lines.iter().zip(&covered) {
        let len: f64 = l
            .points
            .windows(2)
            .map(|w| dot(sub(w[0], w[1]), sub(w[0], w[1])).sqrt())
            .sum();
        if l.kind == patchgraph::geom::LineKind::Crease {
            assert!((c - len).abs() < 1e-9, "crease covered {c} of {len}");
        }
    }
    sharp
}

#[test]
fn cube_creases_are_mesh_edge_chains() {
    let b = Cuboid {
        min: [-0.5, 0.0, 0.2],
        max: [0.5, 0.8, 0.8],
        open_top: false,
    };
    let f = b.features();
    let rho = 0.08;
    let r = run(&b, &f, &[[0.0, 0.4, 0.8]], rho);
    let t = check(&r.mesh);
    eprintln!("{t:?} {:?}", r.stats);
    assert!(t.is_clean() && t.watertight, "{t:?}");
    assert_eq!((t.euler, t.components), (2, 1));
    assert_eq!(
        r.stats.crease_crossings, 5,
        "one seed, five faces reached across creases"
    );
    for p in &r.mesh.vertices {
        let inside = (0..3).all(|i| p[i] >= b.min[i] - 1e-12 && p[i] <= b.max[i] + 1e-12);
        let on_face =
            (0..3).any(|i| (p[i] - b.min[i]).abs() < 1e-12 || (p[i] - b.max[i]).abs() < 1e-12);
        assert!(inside && on_face, "{p:?} off the box");
    }
    let sharp = assert_creases(&r.mesh, &f, 90.0);
    assert!(sharp >= 12 * 4);
    let l = edge_lengths(&r.mesh);
    assert!(frac_in(&l, 0.5 * rho, 2.0 * rho) >= 0.95);
    // Outward orientation: positive volume.
    let vol: f64 = r
        .mesh
        .faces
        .iter()
        .map(|f| {
            let p = f.map(|i| r.mesh.vertices[i as usize]);
            dot(p[0], cross(p[1], p[2])) / 6.0
        })
        .sum();
    assert!((vol - 1.0 * 0.8 * 0.6).abs() < 1e-9, "volume {vol}");
}

#[test]
fn open_sheet_has_one_border_loop_and_nothing_beyond() {
    let s = Sheet {
        min: [0.0, 0.0],
        max: [1.0, 0.7],
        z: 0.25,
        margin: 0.3,
    };
    let f = s.features();
    let rho = 0.05;
    let r = run(&s, &f, &[[0.5, 0.35, 0.25]], rho);
    let t = check(&r.mesh);
    eprintln!("{t:?} {:?}", r.stats);
    assert!(t.is_clean(), "{t:?}");
    assert_eq!((t.boundary_loops, t.components, t.euler), (1, 1, 1));
    assert_eq!(r.stats.open_edges, 0);
    // Border = the rim: 2·(20 + 14) edges of length ρ.
    assert_eq!(t.boundary_edges, 68);
    for p in &r.mesh.vertices {
        assert!(p[0] >= -1e-12 && p[0] <= 1.0 + 1e-12 && p[1] >= -1e-12 && p[1] <= 0.7 + 1e-12);
        assert_eq!(p[2], 0.25);
    }
    let area: f64 = r
        .mesh
        .faces
        .iter()
        .map(|f| {
            let p = f.map(|i| r.mesh.vertices[i as usize]);
            0.5 * dot(
                cross(sub(p[1], p[0]), sub(p[2], p[0])),
                cross(sub(p[1], p[0]), sub(p[2], p[0])),
            )
            .sqrt()
        })
        .sum();
    assert!((area - 0.7).abs() < 1e-9, "area {area}");
}

#[test]
fn box_without_top_keeps_its_rim_open() {
    let b = Cuboid {
        min: [0.0, 0.0, 0.0],
        max: [1.2, 0.9, 0.6],
        open_top: true,
    };
    let f = b.features();
    let rho = 0.1;
    let r = run(&b, &f, &[[0.6, 0.45, 0.0]], rho);
    let t = check(&r.mesh);
    eprintln!("{t:?} {:?}", r.stats);
    assert!(t.is_clean(), "{t:?}");
    assert_eq!((t.boundary_loops, t.components, t.euler), (1, 1, 1));
    assert_eq!(t.boundary_edges, 42, "rim 2·(12 + 9) edges");
    assert!(r.mesh.vertices.iter().all(|p| p[2] <= 0.6 + 1e-12));
    assert_creases(&r.mesh, &f, 90.0);
}

#[test]
fn open_cylinder_is_an_annulus() {
    let c = Cylinder {
        center: [0.1, 0.2],
        radius: 0.5,
        z0: -0.4,
        z1: 0.6,
    };
    let f = c.features(512);
    let rho = 0.06;
    let r = run(&c, &f, &[[0.6, 0.2, 0.1]], rho);
    let t = check(&r.mesh);
    eprintln!("{t:?} {:?}", r.stats);
    assert!(t.is_clean(), "{t:?}");
    assert_eq!((t.boundary_loops, t.components, t.euler), (2, 1, 0));
    assert_eq!(r.stats.open_edges, 0);
    for p in &r.mesh.vertices {
        let d = ((p[0] - 0.1).powi(2) + (p[1] - 0.2).powi(2)).sqrt();
        // Rim vertices sit on 512-gon chords: within r(1 − cos(π/512)).
        assert!((d - 0.5).abs() < 1e-5, "{d}");
        assert!(p[2] >= -0.4 - 1e-12 && p[2] <= 0.6 + 1e-12);
    }
    let l = edge_lengths(&r.mesh);
    assert!(frac_in(&l, 0.5 * rho, 2.0 * rho) >= 0.95);
}

#[test]
fn same_input_gives_the_identical_mesh() {
    let b = Cuboid {
        min: [0.0, 0.0, 0.0],
        max: [0.7, 0.5, 0.4],
        open_top: false,
    };
    let f = b.features();
    let a = run(&b, &f, &[[0.35, 0.25, 0.4]], 0.07);
    let c = run(&b, &f, &[[0.35, 0.25, 0.4]], 0.07);
    assert_eq!(a.mesh, c.mesh);
    assert_eq!(a.kinds, c.kinds);
    assert!(!a.mesh.faces.is_empty());
}

/// A box with its edges and corners rounded by radius `r` (the Minkowski
/// sum of a smaller box and a ball), as a patch surface rounds a crease
/// where the fits of both sides blend; its feature lines are the sharp
/// box's edges, outside the rounding by up to 0.41 r, as crease lines
/// fitted to the data lie. Pieces are the six faces, by the normal's
/// dominant axis; each piece is connected to itself only.
#[derive(Clone, Copy, Debug)]
struct RoundedBox {
    min: [f64; 3],
    max: [f64; 3],
    r: f64,
}

impl Surface for RoundedBox {
    fn project(&self, p: [f64; 3], _hint: Option<u32>) -> Option<([f64; 3], [f64; 3], u32)> {
        let c: [f64; 3] =
            std::array::from_fn(|i| p[i].clamp(self.min[i] + self.r, self.max[i] - self.r));
        let d = sub(p, c);
        let l = dot(d, d).sqrt();
        let n = if l > 1e-12 {
            [d[0] / l, d[1] / l, d[2] / l]
        } else {
            // Inside the inner box: toward the nearest face.
            let mut best = (f64::INFINITY, 0, 1.0);
            for (i, &x) in p.iter().enumerate() {
                for (s, b) in [(-1.0, self.min[i]), (1.0, self.max[i])] {
                    let g = (x - b).abs();
                    if g < best.0 {
                        best = (g, i, s);
                    }
                }
            }
            let mut n = [0.0; 3];
            n[best.1] = best.2;
            n
        };
        let axis = (0..3)
            .max_by(|&i, &j| n[i].abs().total_cmp(&n[j].abs()))
            .unwrap_or(0);
        let piece = 2 * axis as u32 + u32::from(n[axis] > 0.0);
        let q = [
            c[0] + self.r * n[0],
            c[1] + self.r * n[1],
            c[2] + self.r * n[2],
        ];
        Some((q, n, piece))
    }
    fn connected(&self, a: u32, b: u32) -> bool {
        a == b
    }
    fn bounds(&self) -> patchgraph::geom::Bounds3 {
        patchgraph::geom::Bounds3 {
            min: self.min,
            max: self.max,
        }
    }
}

/// The orientation slit on a rounded crease (the judge's noise-free cube
/// and its fandisk at 0.4 % folded this way, a third of their faces inside
/// out). Where the patch surface rounds a crease, the crease line floats
/// outside it (here 0.6 ρ); triangles between the chain and the rounded
/// surface stand across it, and at the relaxed levels the front's edge
/// normal drifts through a fan of them until a new triangle, still within
/// the orientation bound of the front edge, faces against the surface
/// normal of its own smooth vertices: from there the far face grows inside
/// out, and the fronts meeting it along the chains can only repeat existing
/// half-edges. Every smooth vertex of a new triangle, the new one
/// included, must now agree with the triangle's normal. Before: 104
/// boundary edges in 2 loops, 283 faces facing inward; now watertight.
#[test]
fn rounded_crease_under_its_line_does_not_fold_the_mesh_inside_out() {
    use patchgraph::mesh::analytic::Rigid;
    let rho = 0.05;
    let b = RoundedBox {
        min: [0.0, 0.0, 0.0],
        max: [0.7, 0.6, 0.5],
        r: 2.5 * rho,
    };
    // The crease lines: the sharp box's edges moved 0.3 ρ inward on each
    // axis, 0.6 ρ outside the rounding.
    let o = 0.3 * rho;
    let lines = Cuboid {
        min: [o, o, o],
        max: [0.7 - o, 0.6 - o, 0.5 - o],
        open_top: false,
    };
    let s = Rigid::new(b, [1.7, 2.7, 0.94], [0.1, 0.2, 0.3]);
    let f = s.features(&lines.features());
    let r = run(&s, &f, &[s.to_world([0.35, 0.3, 0.5])], rho);
    let t = check(&r.mesh);
    let inward = r
        .mesh
        .faces
        .iter()
        .filter(|fc| {
            let p = fc.map(|i| s.to_local(r.mesh.vertices[i as usize]));
            let g = std::array::from_fn(|i| (p[0][i] + p[1][i] + p[2][i]) / 3.0);
            let (_, gn, _) = b.project(g, None).expect("projects");
            dot(cross(sub(p[1], p[0]), sub(p[2], p[0])), gn) < 0.0
        })
        .count();
    eprintln!("{t:?} {:?}; {inward} faces inward", r.stats);
    assert!(t.is_clean(), "{t:?}");
    assert_eq!(t.self_intersecting_edges, 0, "{t:?}");
    assert!(t.watertight, "{t:?}");
    // The faces left inward stand across the rounding (measured: 4 of 1742).
    assert!(
        inward * 200 < t.faces,
        "{inward} of {} faces inward",
        t.faces
    );
}
