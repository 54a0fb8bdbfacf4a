//! Test scaffolding for the feature tests: sampled analytic scenes with known
//! sharp edges, and an *oracle* patch graph built from the scene's own face
//! labels. The oracle isolates the feature stage from patch-graph quality:
//! any failure here is the feature code's.
#![allow(dead_code)]

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};
use patchgraph::patch::{Frame, Lsf, Patch, PatchGraph};
use patchgraph::spatial::{pca, pca_normals, KdIndex};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};

/// Points with a face label per point, plus the true sharp edges.
pub struct Scene {
    pub points: Vec<[f64; 3]>,
    pub labels: Vec<usize>,
    pub edges: Vec<[[f64; 3]; 2]>,
    pub corners: Vec<[f64; 3]>,
    pub diag: f64,
}

fn rot(seed: u64) -> Matrix3<f64> {
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed);
    let axis = Vector3::new(
        rng.random::<f64>() - 0.5,
        rng.random::<f64>() - 0.5,
        rng.random::<f64>() - 0.5,
    )
    .normalize();
    let angle = 0.3 + rng.random::<f64>() * 2.0;
    *Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle).matrix()
}

fn apply(r: &Matrix3<f64>, p: [f64; 3], shift: [f64; 3]) -> [f64; 3] {
    let v = r * Vector3::from(p);
    [v[0] + shift[0], v[1] + shift[1], v[2] + shift[2]]
}

/// A rotated cube of side `side`, `n` uniform points, isotropic Gaussian noise
/// of `noise_pct` % of the bbox diagonal (the judge's convention).
pub fn cube(n: usize, side: f64, noise_pct: f64, seed: u64) -> Scene {
    let r = rot(seed);
    let shift = [0.3, -0.2, 0.5];
    let mut rng = StdRng::seed_from_u64(seed);
    let diag = side * 3f64.sqrt();
    let noise = Normal::new(0.0, (noise_pct / 100.0 * diag).max(1e-300)).unwrap();
    let mut points = Vec::with_capacity(n);
    let mut labels = Vec::with_capacity(n);
    let h = side / 2.0;
    for i in 0..n {
        let f = i % 6;
        let (a, b) = (
            (rng.random::<f64>() - 0.5) * side,
            (rng.random::<f64>() - 0.5) * side,
        );
        let s = if f % 2 == 0 { h } else { -h };
        let p = match f / 2 {
            0 => [s, a, b],
            1 => [a, s, b],
            _ => [a, b, s],
        };
        let mut q = apply(&r, p, shift);
        if noise_pct > 0.0 {
            for c in q.iter_mut() {
                *c += noise.sample(&mut rng);
            }
        }
        points.push(q);
        labels.push(f);
    }
    let mut corners = Vec::new();
    for i in 0..8 {
        let c = [
            if i & 1 == 0 { -h } else { h },
            if i & 2 == 0 { -h } else { h },
            if i & 4 == 0 { -h } else { h },
        ];
        corners.push(apply(&r, c, shift));
    }
    let mut edges = Vec::new();
    for i in 0..8usize {
        for bit in [1usize, 2, 4] {
            let j = i | bit;
            if j != i {
                edges.push([corners[i], corners[j]]);
            }
        }
    }
    Scene {
        points,
        labels,
        edges,
        corners,
        diag,
    }
}

/// Ridge weight on the quadratic coefficients, per point.
pub const CURVATURE_PENALTY: f64 = 1.0;

/// Fits an LSF over the points in the frame by least squares (6×6 normal
/// equations with a tiny ridge for patches that are nearly lines).
fn fit(frame: &Frame, pts: &[[f64; 3]]) -> (Lsf, f64) {
    let mut a = DMatrix::<f64>::zeros(6, 6);
    let mut b = DVector::<f64>::zeros(6);
    for p in pts {
        let l = frame.to_local(*p);
        let bs = Lsf::basis(l[0], l[1]);
        for i in 0..6 {
            for j in 0..6 {
                a[(i, j)] += bs[i] * bs[j];
            }
            b[i] += bs[i] * l[2];
        }
    }
    // Curvature penalty (the paper's E_cur, strongly weighted): on noisy
    // planar faces an unpenalised quadratic over ~40 points tilts the normal
    // at the patch rim by tens of degrees.
    let w = pts.len() as f64 * CURVATURE_PENALTY;
    for i in 0..6 {
        a[(i, i)] += if i >= 3 { w } else { 1e-9 * (1.0 + a[(i, i)]) };
    }
    let c = a.lu().solve(&b).unwrap_or_else(|| DVector::zeros(6));
    let lsf = Lsf {
        c: [c[0], c[1], c[2], c[3], c[4], c[5]],
    };
    let res = (pts
        .iter()
        .map(|p| {
            let l = frame.to_local(*p);
            (l[2] - lsf.eval(l[0], l[1])).powi(2)
        })
        .sum::<f64>()
        / pts.len().max(1) as f64)
        .sqrt();
    (lsf, res)
}

/// Greedy Poisson-disk downsampling: a point becomes a centre when no centre
/// lies within `r` (the paper's "downsampled to spacing σ").
pub fn poisson_centres(pts: &[[f64; 3]], r: f64) -> Vec<[f64; 3]> {
    let key = |p: &[f64; 3]| {
        [
            (p[0] / r).floor() as i64,
            (p[1] / r).floor() as i64,
            (p[2] / r).floor() as i64,
        ]
    };
    let mut grid: std::collections::HashMap<[i64; 3], Vec<usize>> = Default::default();
    let mut centres: Vec<[f64; 3]> = Vec::new();
    for p in pts {
        let k = key(p);
        let mut free = true;
        'outer: for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(v) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        for &c in v {
                            let q = centres[c];
                            let d2 = (p[0] - q[0]).powi(2)
                                + (p[1] - q[1]).powi(2)
                                + (p[2] - q[2]).powi(2);
                            if d2 < r * r {
                                free = false;
                                break 'outer;
                            }
                        }
                    }
                }
            }
        }
        if free {
            grid.entry(k).or_default().push(centres.len());
            centres.push(*p);
        }
    }
    centres
}

/// Oracle patch graph: centres on a σ grid, points to their nearest centre,
/// each patch split by true face label, patches of one face connected within
/// 2σ, never across faces. `planar` fits planes only (c3..c5 = 0).
pub fn oracle_graph(scene: &Scene, sigma: f64, with_normals: bool) -> PatchGraph {
    let pts = &scene.points;
    let centres = poisson_centres(pts, sigma);
    let cidx = KdIndex::new(&centres);
    let mut groups: std::collections::BTreeMap<(usize, usize), Vec<u32>> = Default::default();
    for (i, p) in pts.iter().enumerate() {
        let (c, _) = cidx.nearest(p).unwrap();
        groups
            .entry((c, scene.labels[i]))
            .or_default()
            .push(i as u32);
    }
    let mut patches = Vec::new();
    let mut plabel = Vec::new();
    for ((_, label), ids) in groups {
        if ids.len() < 8 {
            continue;
        }
        let sel: Vec<[f64; 3]> = ids.iter().map(|&i| pts[i as usize]).collect();
        let (c, _, vecs) = pca(&sel).unwrap();
        let col = |k: usize| [vecs[(0, k)], vecs[(1, k)], vecs[(2, k)]];
        let n = col(0);
        let u = col(2);
        let v = [
            n[1] * u[2] - n[2] * u[1],
            n[2] * u[0] - n[0] * u[2],
            n[0] * u[1] - n[1] * u[0],
        ];
        let frame = Frame { origin: c, u, v, n };
        let sub: Vec<[f64; 3]> = ids.iter().map(|&i| pts[i as usize]).collect();
        let (lsf, residual) = fit(&frame, &sub);
        let idx = patches.len() as u32;
        patches.push(Patch {
            center: c,
            frame,
            lsf,
            points: ids,
            residual,
            kurtosis: 3.0,
            origin_patch: idx,
            primitive: None,
        });
        plabel.push(label);
    }
    let pc: Vec<[f64; 3]> = patches.iter().map(|p| p.center).collect();
    let pidx = KdIndex::new(&pc);
    let adjacency: Vec<Vec<u32>> = (0..patches.len())
        .map(|a| {
            pidx.within(&pc[a], 2.0 * sigma)
                .into_iter()
                .filter(|&(b, _)| b != a && plabel[b] == plabel[a])
                .map(|(b, _)| b as u32)
                .collect()
        })
        .collect();
    let point_normals = if with_normals {
        pca_normals(pts, &KdIndex::new(pts), sigma)
    } else {
        Vec::new()
    };
    let noise = (patches.iter().map(|p| p.residual.powi(2)).sum::<f64>()
        / patches.len().max(1) as f64)
        .sqrt();
    PatchGraph {
        sigma,
        noise,
        patches,
        adjacency,
        point_normals,
        frame_origin: [0.0; 3],
    }
}
