//! The projection operator over hand-built patch graphs (a plane, a sphere,
//! a thin plate) and the mesher driven by it.

use nalgebra::{Matrix6, Vector6};
use patchgraph::geom::FeatureSet;
use patchgraph::mesh::seam::{trace_seams, Seam, SeamSet};
use patchgraph::mesh::topology::check;
use patchgraph::mesh::{seeds_from_patch_graph, triangulate, MeshOptions, PatchSurface, Surface};
use patchgraph::patch::{Frame, Lsf, Patch, PatchGraph};
use patchgraph::progress::Silent;
use patchgraph::spatial::KdIndex;

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn unit(a: [f64; 3]) -> [f64; 3] {
    let l = norm(a);
    [a[0] / l, a[1] / l, a[2] / l]
}

/// Fibonacci points on the unit sphere.
fn fibonacci(n: usize) -> Vec<[f64; 3]> {
    let g = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let t = g * i as f64;
            [r * t.cos(), r * t.sin(), z]
        })
        .collect()
}

/// Least-squares quadratic LSF of `pts` in `frame`; (lsf, rms residual).
fn fit(frame: &Frame, pts: &[[f64; 3]]) -> (Lsf, f64) {
    let mut a = Matrix6::<f64>::zeros();
    let mut b = Vector6::<f64>::zeros();
    for &p in pts {
        let l = frame.to_local(p);
        let bs = Vector6::from(Lsf::basis(l[0], l[1]));
        a += bs * bs.transpose();
        b += bs * l[2];
    }
    let c = a.lu().solve(&b).expect("well-posed fit");
    let lsf = Lsf { c: c.into() };
    let rms = (pts
        .iter()
        .map(|&p| {
            let l = frame.to_local(p);
            (lsf.eval(l[0], l[1]) - l[2]).powi(2)
        })
        .sum::<f64>()
        / pts.len() as f64)
        .sqrt();
    (lsf, rms)
}

/// A patch graph over `centers` with unit normals `normals`, each LSF
/// fitted to the samples within σ, topology = centres within 2σ (and
/// `same_sheet` agreeing).
fn graph(
    centers: &[[f64; 3]],
    normals: &[[f64; 3]],
    samples: &[[f64; 3]],
    sigma: f64,
    same_sheet: impl Fn(usize, usize) -> bool,
) -> PatchGraph {
    let sidx = KdIndex::new(samples);
    let cidx = KdIndex::new(centers);
    let mut patches = Vec::new();
    for (i, (&c, &n)) in centers.iter().zip(normals).enumerate() {
        let t = if n[0].abs() < 0.6 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u = unit(cross(t, n));
        let v = cross(n, u);
        let frame = Frame { origin: c, u, v, n };
        let pts: Vec<[f64; 3]> = sidx
            .within(&c, sigma)
            .into_iter()
            .map(|(j, _)| samples[j])
            .filter(|&p| dot([p[0] - c[0], p[1] - c[1], p[2] - c[2]], n).abs() < 0.5 * sigma)
            .collect();
        assert!(pts.len() >= 12, "patch {i} has {} samples", pts.len());
        let (lsf, residual) = fit(&frame, &pts);
        patches.push(Patch {
            center: c,
            frame,
            lsf,
            points: Vec::new(),
            residual,
            kurtosis: 3.0,
            origin_patch: i as u32,
            primitive: None,
        });
    }
    let adjacency = centers
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut a: Vec<u32> = cidx
                .within(c, 2.0 * sigma)
                .into_iter()
                .map(|(j, _)| j)
                .filter(|&j| j != i && same_sheet(i, j))
                .map(|j| j as u32)
                .collect();
            a.sort_unstable();
            a
        })
        .collect();
    PatchGraph {
        sigma,
        noise: 0.0,
        patches,
        adjacency,
        point_normals: Vec::new(),
        frame_origin: [0.0; 3],
    }
}

fn sphere_graph() -> PatchGraph {
    let centers = fibonacci(400);
    // Flip every other frame: LSF frames are unoriented in the real graph.
    let normals: Vec<[f64; 3]> = centers
        .iter()
        .enumerate()
        .map(|(i, &c)| if i % 2 == 0 { c } else { [-c[0], -c[1], -c[2]] })
        .collect();
    let sigma = (4.0 * std::f64::consts::PI / 400.0).sqrt();
    graph(&centers, &normals, &fibonacci(40_000), sigma, |_, _| true)
}

/// A 12 x 12 grid of patches σ apart on the plane z = 0.3, sampled every
/// 0.01 from just outside one corner.
fn plane_grid_graph(sigma: f64) -> PatchGraph {
    let mut centers = Vec::new();
    let mut samples = Vec::new();
    for i in 0..12 {
        for j in 0..12 {
            centers.push([i as f64 * sigma, j as f64 * sigma, 0.3]);
        }
    }
    for i in 0..120 {
        for j in 0..120 {
            samples.push([i as f64 * 0.01 - 0.05, j as f64 * 0.01 - 0.05, 0.3]);
        }
    }
    let normals = vec![[0.0, 0.0, 1.0]; centers.len()];
    graph(&centers, &normals, &samples, sigma, |_, _| true)
}

#[test]
fn projection_onto_a_plane_graph_is_exact() {
    let sigma = 0.1;
    let g = plane_grid_graph(sigma);
    let s = PatchSurface::new(&g);
    for k in 0..200 {
        let p = [
            0.05 + 1.0 * ((k * 37) % 101) as f64 / 101.0,
            0.05 + 1.0 * ((k * 53) % 97) as f64 / 97.0,
            0.3 + 0.05 * (((k * 29) % 11) as f64 / 11.0 - 0.5),
        ];
        let (q, n, _) = s.project(p, None).expect("near the plane");
        assert!((q[2] - 0.3).abs() < 1e-12, "{q:?}");
        assert!((q[0] - p[0]).abs() < 1e-12 && (q[1] - p[1]).abs() < 1e-12);
        assert!((n[2].abs() - 1.0).abs() < 1e-12);
    }
    assert!(
        s.project([0.5, 0.5, 5.0], None).is_none(),
        "far points do not project"
    );
}

#[test]
fn projection_onto_a_sphere_graph_lands_on_the_sphere() {
    let g = sphere_graph();
    let s = PatchSurface::new(&g);
    let mut worst = 0.0f64;
    let mut worst_n = 0.0f64;
    let dirs = fibonacci(997);
    for (k, d) in dirs.iter().enumerate() {
        let r = 1.0 + 0.04 * (((k * 7) % 13) as f64 / 13.0 - 0.5);
        let p = [d[0] * r, d[1] * r, d[2] * r];
        let hint = (k % 3 == 0).then_some((k % 400) as u32);
        let (q, n, _) = s.project(p, hint).expect("near the sphere");
        worst = worst.max((norm(q) - 1.0).abs());
        worst_n = worst_n.max(dot(n, unit(q)).abs().clamp(-1.0, 1.0).acos().to_degrees());
    }
    eprintln!("sphere projection: max |r − 1| = {worst:.2e}, max normal error {worst_n:.3}°");
    assert!(worst < 1e-4, "max radial error {worst}");
    assert!(worst_n < 0.1, "max normal error {worst_n}°");
}

#[test]
fn hint_keeps_projection_on_its_own_sheet() {
    // Two parallel sheets 0.6 σ apart, not connected to each other.
    let sigma = 0.1;
    let mut centers = Vec::new();
    let mut samples = Vec::new();
    for (z, off) in [(0.0, 0.0), (0.06, 0.05)] {
        for i in 0..10 {
            for j in 0..10 {
                centers.push([i as f64 * sigma + off, j as f64 * sigma + off, z]);
            }
        }
        for i in 0..110 {
            for j in 0..110 {
                samples.push([i as f64 * 0.01 - 0.05, j as f64 * 0.01 - 0.05, z]);
            }
        }
    }
    let normals = vec![[0.0, 0.0, 1.0]; centers.len()];
    let g = graph(&centers, &normals, &samples, sigma, |i, j| {
        (i < 100) == (j < 100)
    });
    let s = PatchSurface::new(&g);
    // Nearer the upper sheet, but hinted on the lower: stays lower.
    let p = [0.52, 0.47, 0.045];
    let (q, _, piece) = s.project(p, Some(0)).expect("projects");
    assert!(q[2].abs() < 1e-12 && piece < 100, "{q:?} on patch {piece}");
    let (q, _, piece) = s.project(p, None).expect("projects");
    assert!(
        (q[2] - 0.06).abs() < 1e-12 && piece >= 100,
        "{q:?} on patch {piece}"
    );
}

/// The front's orientation guards read the patch frames' orientation
/// (`Surface::oriented`). The graph orients its frames along a spanning
/// tree, and one tree edge of the wrong sign leaves a patch turned against
/// every neighbour it has; the surface reads such a frame turned back.
#[test]
fn a_frame_turned_against_all_its_neighbours_is_read_turned_back() {
    let centers = fibonacci(400);
    let turned = |i: usize| i % 37 == 5;
    let normals: Vec<[f64; 3]> = centers
        .iter()
        .enumerate()
        .map(|(i, &c)| if turned(i) { [-c[0], -c[1], -c[2]] } else { c })
        .collect();
    let sigma = (4.0 * std::f64::consts::PI / 400.0).sqrt();
    let g = graph(&centers, &normals, &fibonacci(40_000), sigma, |_, _| true);
    assert_eq!((0..400).filter(|&i| turned(i)).count(), 11);
    let s = PatchSurface::new(&g);
    for (i, &c) in centers.iter().enumerate() {
        let (comp, n) = s.oriented(i as u32).expect("a patch graph is oriented");
        assert_eq!(comp, 0);
        assert!(
            dot(n, c) > 0.99,
            "patch {i} (turned: {}) reads {n:?}",
            turned(i)
        );
    }
}

#[test]
fn mesher_on_the_sphere_patch_graph() {
    let g = sphere_graph();
    let s = PatchSurface::new(&g);
    let f = FeatureSet::default();
    let seeds = seeds_from_patch_graph(&g, &f, 0.08);
    assert_eq!(seeds.len(), 400);
    let r = triangulate(&s, &f, &seeds, &MeshOptions::new(0.08), &Silent).expect("mesh");
    let t = check(&r.mesh);
    eprintln!("{t:?} {:?}", r.stats);
    assert!(t.is_clean() && t.watertight, "{t:?}");
    assert_eq!((t.euler, t.components, r.stats.seeds), (2, 1, 1));
    let worst = r
        .mesh
        .vertices
        .iter()
        .map(|&p| (norm(p) - 1.0).abs())
        .fold(0.0, f64::max);
    assert!(worst < 2e-4, "max radial error {worst}");
}

#[test]
fn a_strip_between_two_lines_gets_a_seed() {
    // A plane with two crease lines 2 σ apart running across it: every
    // centre between them is nearer a line than 2ρ, so no good seed lies
    // there, and the front cannot cross onto the strip (the far side of
    // each line is the same plane, not another sheet). Only the seeds
    // after the good ones reach it.
    let sigma = 0.1;
    let rho = 0.04;
    let g = plane_grid_graph(sigma);
    let line = |x: f64| patchgraph::geom::Polyline {
        kind: patchgraph::geom::LineKind::Crease,
        points: (0..=32).map(|k| [x, -0.2 + 0.05 * k as f64, 0.3]).collect(),
        closed: false,
    };
    let f = FeatureSet {
        lines: vec![line(0.45), line(0.65)],
        corners: Vec::new(),
    };
    let seeds = seeds_from_patch_graph(&g, &f, rho);
    // Every centre once; those nearer a line than 2ρ after the others.
    assert_eq!(seeds.len(), g.patches.len());
    let near = |p: &[f64; 3]| (p[0] - 0.45).abs().min((p[0] - 0.65).abs()) < 2.0 * rho;
    let first_near = seeds.iter().position(near).expect("near centres offered");
    assert!(seeds[first_near..].iter().all(near), "near centres last");
    let s = PatchSurface::new(&g);
    let r = triangulate(&s, &f, &seeds, &MeshOptions::new(rho), &Silent).expect("mesh");
    let t = check(&r.mesh);
    assert!(t.is_clean(), "{t:?}");
    // The strip is meshed: its area is about that of the plane between the lines.
    let strip_area: f64 = r
        .mesh
        .faces
        .iter()
        .map(|f| f.map(|v| r.mesh.vertices[v as usize]))
        .filter(|p| {
            let cx = (p[0][0] + p[1][0] + p[2][0]) / 3.0;
            cx > 0.45 && cx < 0.65
        })
        .map(|p| {
            let a = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
            let b = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
            0.5 * norm(cross(a, b))
        })
        .sum();
    assert!(r.stats.seeds >= 2, "{:?}", r.stats);
    assert!(
        strip_area > 0.8 * 0.2 * 1.2,
        "strip area {strip_area} of about {}",
        0.2 * 1.2
    );
}

#[test]
fn crossing_a_concave_crease_stays_on_the_far_sheets_data() {
    // Both mirror images: which side an apex lands on first must not decide.
    // A guard, not a reproduction: on this clean L the floor's LSF passes
    // q equally well on both sides, and the rule before the data side was
    // told apart (the apex nearest q) passes too; the judge's room and
    // stairs (fewer loops) are what it was measured on.
    for flip in [false, true] {
        crossing_a_concave_crease(flip);
    }
}

#[test]
fn the_data_side_of_a_floor_at_a_wall_foot_is_where_its_centres_are() {
    // A floor (z = 0, x < 0.5) at the foot of a wall (x = 0.5, z > 0); the
    // floor's last row of centres 1 cm past the foot, as noise puts a
    // downsampled point. By that centre alone (the nearer-centre rule) a
    // point under the wall is on the floor's data; its neighbours say the
    // floor's data lies at x < 0.5 (a pillar's footprint meshed in the
    // judge's room, tiled, by the crossing that used the one centre).
    let sigma = 0.1;
    let (mut centers, mut normals, mut samples) = (Vec::new(), Vec::new(), Vec::new());
    for x in [0.05, 0.15, 0.25, 0.35, 0.51] {
        for j in 0..11 {
            centers.push([x, j as f64 * sigma, 0.0]);
            normals.push([0.0, 0.0, 1.0]);
        }
    }
    let floor = centers.len();
    for k in 0..6 {
        for j in 0..11 {
            centers.push([0.5, j as f64 * sigma, 0.05 + k as f64 * sigma]);
            normals.push([1.0, 0.0, 0.0]);
        }
    }
    for i in 0..=57 {
        for j in 0..=110 {
            samples.push([-0.05 + i as f64 * 0.01, j as f64 * 0.01 - 0.05, 0.0]);
        }
    }
    for k in 1..=65 {
        for j in 0..=110 {
            samples.push([0.5, j as f64 * 0.01 - 0.05, k as f64 * 0.01]);
        }
    }
    let g = graph(&centers, &normals, &samples, sigma, |i, j| {
        (i < floor) == (j < floor)
    });
    let s = PatchSurface::new(&g);
    let foot = [0.5, 0.5, 0.0];
    let past = 4 * 11 + 5; // the centre at (0.51, 0.5)
    assert!(
        s.data_distance([0.535, 0.5, 0.0], past as u32)
            < s.data_distance([0.465, 0.5, 0.0], past as u32)
    );
    let side = s
        .data_side(past as u32, foot, [1.0, 0.0, 0.0])
        .expect("centres near the foot");
    assert!(side < -0.2 * sigma, "floor data side {side}");
    let wall = s
        .data_side(floor as u32 + 5, foot, [0.0, 0.0, 1.0])
        .expect("wall centres");
    assert!(wall > 0.2 * sigma, "wall data side {wall}");
    // Far from every centre of the piece's sheet: no answer.
    assert_eq!(
        s.data_side(past as u32, [5.0, 5.0, 0.0], [1.0, 0.0, 0.0]),
        None
    );
}

/// A floor ending at the foot of a wall (an L, as a floor at a pillar's
/// foot), with the crease line along the foot. The floor's LSFs run on past
/// the foot, under the wall's other side, where the floor has no data. The
/// wall is meshed first (the larger component); crossing the foot's chain
/// must start the floor on its data side. `flip` mirrors the scene in x.
fn crossing_a_concave_crease(flip: bool) {
    let sigma = 0.1;
    let rho = 0.04;
    let z0 = 0.3;
    let fx = |x: f64| if flip { 1.0 - x } else { x };
    let mut centers = Vec::new();
    let mut normals = Vec::new();
    let mut samples = Vec::new();
    // Floor x in [0, 0.5], the last row of centres at the foot.
    for x in [0.05, 0.15, 0.25, 0.35, 0.49] {
        for j in 0..11 {
            centers.push([fx(x), j as f64 * sigma, z0]);
            normals.push([0.0, 0.0, 1.0]);
        }
    }
    let floor = centers.len();
    // Wall x = 0.5, from the floor up by 1.0.
    for k in 0..10 {
        for j in 0..11 {
            centers.push([0.5, j as f64 * sigma, z0 + 0.05 + k as f64 * sigma]);
            normals.push([1.0, 0.0, 0.0]);
        }
    }
    for i in 0..=55 {
        for j in 0..=110 {
            samples.push([fx(-0.05 + i as f64 * 0.01), j as f64 * 0.01 - 0.05, z0]);
        }
    }
    for k in 1..=105 {
        for j in 0..=110 {
            samples.push([0.5, j as f64 * 0.01 - 0.05, z0 + k as f64 * 0.01]);
        }
    }
    let g = graph(&centers, &normals, &samples, sigma, |i, j| {
        (i < floor) == (j < floor)
    });
    let f = FeatureSet {
        lines: vec![patchgraph::geom::Polyline {
            kind: patchgraph::geom::LineKind::Crease,
            points: (0..=32)
                .map(|k| [0.5, -0.3 + 0.05 * k as f64, z0])
                .collect(),
            closed: false,
        }],
        corners: Vec::new(),
    };
    let s = PatchSurface::new(&g);
    // The wall's seeds first, so the floor is reached by crossing.
    let mut seeds = seeds_from_patch_graph(&g, &f, rho);
    seeds.sort_by_key(|p| p[2] < z0 + 0.01);
    let r = triangulate(&s, &f, &seeds, &MeshOptions::new(rho), &Silent).expect("mesh");
    let t = check(&r.mesh);
    assert!(t.is_clean(), "flip {flip}: {t:?}");
    assert!(r.stats.crease_crossings >= 1, "flip {flip}: {:?}", r.stats);
    let (mut data_side, mut behind) = (0, 0);
    for face in &r.mesh.faces {
        let p = face.map(|v| r.mesh.vertices[v as usize]);
        let c = [0, 1, 2].map(|a| (p[0][a] + p[1][a] + p[2][a]) / 3.0);
        let n = cross(
            [0, 1, 2].map(|a| p[1][a] - p[0][a]),
            [0, 1, 2].map(|a| p[2][a] - p[0][a]),
        );
        // Floor faces only (the wall's lowest row reaches down to the foot).
        if c[2] < z0 + 0.25 * rho && n[2].abs() > 0.9 * norm(n) {
            if fx(c[0]) > 0.5 {
                behind += 1;
            } else {
                data_side += 1;
            }
        }
    }
    assert!(
        behind == 0 && data_side > 100,
        "flip {flip}: floor faces behind the wall {behind}, on the floor's data {data_side}"
    );
}

/// Issue #6 item 2: patch centres thin out along a tile border (each tile
/// owns the patches whose centres lie in its core), and a seam point in
/// that strip lies farther than the projection's support (0.75 σ) from
/// every centre. Here a plane graph with a strip 1.8 σ wide free of
/// centres along x = `at`, its two sides topologically adjacent.
fn plane_with_a_strip_graph(sigma: f64) -> (PatchGraph, f64, f64) {
    let left = 6;
    let strip = 1.8 * sigma;
    let x_of = |i: usize| {
        if i < left {
            i as f64 * sigma
        } else {
            (i - 1) as f64 * sigma + strip
        }
    };
    let mut centers = Vec::new();
    for i in 0..2 * left {
        for j in 0..13 {
            centers.push([x_of(i), j as f64 * sigma, 0.3]);
        }
    }
    let mut samples = Vec::new();
    for i in 0..150 {
        for j in 0..140 {
            samples.push([i as f64 * 0.01 - 0.05, j as f64 * 0.01 - 0.05, 0.3]);
        }
    }
    let normals = vec![[0.0, 0.0, 1.0]; centers.len()];
    let g = graph(&centers, &normals, &samples, sigma, |_, _| true);
    let at = x_of(left - 1) + 0.5 * strip;
    (g, at, x_of(2 * left - 1))
}

#[test]
fn a_seam_point_between_centres_on_both_sides_projects_and_one_beyond_them_does_not() {
    let sigma = 0.1;
    let (g, at, last) = plane_with_a_strip_graph(sigma);
    let s = PatchSurface::new(&g);
    let p = [at, 0.55, 0.32];
    assert!(s.project(p, None).is_none(), "0.9 σ from every centre");
    let (q, n, _) = s
        .project_across(p, None, 0, at)
        .expect("centres on both sides");
    assert!(
        (q[2] - 0.3).abs() < 1e-9 && (n[2].abs() - 1.0).abs() < 1e-9,
        "{q:?} {n:?}"
    );
    // As far beyond the last column: data on one side only.
    let x = last + 0.9 * sigma;
    assert!(s.project_across([x, 0.55, 0.3], None, 0, x).is_none());
    // On the plane but 0.8 σ past the last row (a border the plane
    // crosses): centres on both sides lie within 1.25 σ, yet the point is
    // beside them, not between them, and farther than the usual 0.75 σ
    // support from the chord joining them.
    assert!(s
        .project_across([at, 1.2 + 0.8 * sigma, 0.3], None, 0, at)
        .is_none());
}

#[test]
fn a_seam_curve_is_traced_through_a_strip_free_of_patch_centres() {
    let sigma = 0.1;
    let rho = 0.05;
    let (g, at, _) = plane_with_a_strip_graph(sigma);
    let (lo, hi) = (0.1, 1.0);
    let set = trace_one(&g, at, (lo, hi), rho);
    // One curve over the whole range at ≈ ρ (it used to be none at all:
    // no point of the strip projected, so the tiles met at no vertex).
    assert_one_curve_over(&set, at, (lo, hi), 1e-6, rho);
}

/// The seam curves of `g` on the plane x = `at` between tiles 0 and 1,
/// over `lo..hi` in y.
fn trace_one(g: &PatchGraph, at: f64, (lo, hi): (f64, f64), rho: f64) -> SeamSet {
    let seam = Seam {
        axis: 0,
        at,
        lo,
        hi,
        tiles: [0, 1],
    };
    trace_seams(g, &[seam], &[], &[], rho)
}

/// `set` is one seam curve on the plane x = `at`, within `tol` of z = 0.3,
/// stepping 0.4–1.5 ρ and covering `lo..hi` in y to within ρ.
fn assert_one_curve_over(set: &SeamSet, at: f64, (lo, hi): (f64, f64), tol: f64, rho: f64) {
    assert_eq!(set.curves.len(), 1, "{:?}", set.stats);
    let pts = &set.curves[0].points;
    for p in pts {
        assert_eq!(p[0].to_bits(), at.to_bits());
        assert!((p[2] - 0.3).abs() < tol, "{p:?}");
    }
    for w in pts.windows(2) {
        let d = ((w[1][1] - w[0][1]).powi(2) + (w[1][2] - w[0][2]).powi(2)).sqrt();
        assert!(d > 0.4 * rho && d < 1.5 * rho, "step {d}");
    }
    let (y0, y1) = (
        pts[0][1].min(pts[pts.len() - 1][1]),
        pts[0][1].max(pts[pts.len() - 1][1]),
    );
    assert!(y0 < lo + rho && y1 > hi - rho, "covers {y0}..{y1}");
}

/// The blend projects along each patch's own normal, and where the
/// patches' surfaces disagree it moves a point along the surface on
/// every call. Here a plane whose patches tilt their frames ±30° across
/// the seam's direction and lie ±0.2 ρ off the plane along their normals
/// (as noisy fits on a tight cylinder do): every blend step moves a point
/// by ~0.1 ρ along +y, the seam's direction. The seam-point solver
/// iterated that drift 32 times and refused the point (no convergence) or
/// landed it far from its step (judge's block, 4×4, seed 1: an 8.5 ρ gap
/// in the curve on the drilled hole's wall); correcting only across the
/// curve it traces the whole seam.
#[test]
fn a_seam_curve_is_traced_where_the_projection_drifts_along_it() {
    let sigma = 0.1;
    let rho = 0.05;
    let mut centers = Vec::new();
    let mut normals = Vec::new();
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    for i in 0..12 {
        for j in 0..14 {
            centers.push([i as f64 * sigma, j as f64 * sigma, 0.3]);
            let sign = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
            normals.push([0.0, sign * s, c]);
        }
    }
    let mut samples = Vec::new();
    for i in 0..130 {
        for j in 0..150 {
            samples.push([i as f64 * 0.01 - 0.05, j as f64 * 0.01 - 0.05, 0.3]);
        }
    }
    let mut g = graph(&centers, &normals, &samples, sigma, |_, _| true);
    for p in &mut g.patches {
        p.lsf.c[0] += 0.2 * rho * p.frame.n[1].signum();
    }
    // The drift itself: one projection of a point of the plane moves it
    // along +y.
    let surf = PatchSurface::new(&g);
    let x = [0.55, 0.55, 0.3];
    let (y, _, _) = surf.project(x, None).expect("inside the grid");
    assert!(y[1] - x[1] > 0.1 * rho, "drift {}", (y[1] - x[1]) / rho);
    let at = 0.55;
    let (lo, hi) = (0.1, 1.2);
    let set = trace_one(&g, at, (lo, hi), rho);
    assert_one_curve_over(&set, at, (lo, hi), 0.2 * rho, rho);
}

/// An acute wedge whose tip no feature line marks (its crease went
/// unseen): sheets A (z = x·tan 10°) and B (z = −x·tan 10°) for x ≥ 0,
/// frames oriented outward, and near the tip, where the sheets are closer
/// than σ, topology edges between them (as the two faces of a wall
/// thinner than σ get). The mesher's view of the graph must not join the
/// sheets (their frames face apart), must keep every edge within a sheet,
/// and every face off the tip must face out of the wedge. Faces nearer
/// the mid-plane than either sheet are not counted: there the patches fit
/// both sheets' samples and no sheet can be told (without the cut and the
/// refusal such a band, facing like A below the mid-plane, is most of
/// the inward area, 6 % of the wedge).
#[test]
fn the_front_does_not_step_onto_the_opposite_sheet_of_an_acute_wedge() {
    let sigma = 0.1;
    let t = 10f64.to_radians().tan();
    let na = unit([-t, 0.0, 1.0]);
    let nb = unit([-t, 0.0, -1.0]);
    let (mut centers, mut normals, mut samples) = (Vec::new(), Vec::new(), Vec::new());
    for (sgn, n) in [(1.0, na), (-1.0, nb)] {
        for i in 0..10 {
            for j in 0..10 {
                let x = (i as f64 + 0.5) * sigma;
                centers.push([x, j as f64 * sigma, sgn * x * t]);
                normals.push(n);
            }
        }
        for i in 0..=100 {
            for j in 0..100 {
                let x = i as f64 * 0.01;
                samples.push([x, j as f64 * 0.01 - 0.05, sgn * x * t]);
            }
        }
    }
    let g = graph(&centers, &normals, &samples, sigma, |_, _| true);
    let s = PatchSurface::new(&g);
    // Near the tip the graph joins the sheets; the mesher's view does not.
    let across = (0..100u32)
        .flat_map(|a| (100..200u32).map(move |b| (a, b)))
        .filter(|&(a, b)| g.connected(a, b))
        .count();
    assert!(across > 0, "the wedge's graph joins its sheets");
    for a in 0..200u32 {
        for b in 0..200u32 {
            let same = (a < 100) == (b < 100);
            assert!(same || !s.connected(a, b), "{a} and {b} on opposite sheets");
            if same && g.connected(a, b) {
                assert!(s.connected(a, b), "{a} and {b} on one sheet");
            }
        }
    }
    let f = FeatureSet::default();
    let seeds = seeds_from_patch_graph(&g, &f, 0.04);
    let r = triangulate(&s, &f, &seeds, &MeshOptions::new(0.04), &Silent).expect("mesh");
    let m = &r.mesh;
    let (mut inward, mut total) = (0.0, 0.0);
    for face in &m.faces {
        let [a, b, c] = face.map(|v| m.vertices[v as usize]);
        let nf = cross(
            [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
            [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
        );
        let z = (a[2] + b[2] + c[2]) / 3.0;
        let x = (a[0] + b[0] + c[0]) / 3.0;
        let area = 0.5 * norm(nf);
        total += area;
        // Nearer the mid-plane than either sheet: the tip, where patches
        // fit both sheets' points and no sheet can be told.
        if z.abs() < 0.5 * x * t {
            continue;
        }
        if dot(nf, if z > 0.0 { na } else { nb }) < 0.0 {
            inward += area;
        }
    }
    eprintln!("{:?} inward {inward:.4} of {total:.4}", r.stats);
    // Each sheet is 1.02 × 1.0; the front leaves a band at the tip.
    assert!(total > 1.2, "both sheets meshed: area {total}");
    assert!(inward < 0.01 * total, "inward area {inward} of {total}");
}

#[test]
fn own_fit_distance_is_the_distance_to_the_pieces_own_lsf() {
    let sigma = 0.1;
    let g = plane_grid_graph(sigma);
    let s = PatchSurface::new(&g);
    // The plane z = 0.3: a point 0.15 above it is 0.15 from every piece's
    // fit, a point on it 0, whichever piece is asked.
    for piece in [0u32, 17, 143] {
        assert!((s.own_fit_distance([0.42, 0.37, 0.45], piece) - 0.15).abs() < 1e-9);
        assert!(s.own_fit_distance([0.42, 0.37, 0.3], piece) < 1e-9);
    }
}
