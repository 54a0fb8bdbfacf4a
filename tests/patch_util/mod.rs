//! Samplers of analytic surfaces for the patch-graph tests: uniform points
//! on planes, cylinders, spheres, sheets and cube faces, with seeded
//! Gaussian noise along the true normal.
#![allow(dead_code)]

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

pub fn gauss(r: &mut StdRng) -> f64 {
    r.sample::<f64, _>(StandardNormal)
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

/// Uniform on a sphere of radius `r` centred at `c`; noise along the radius.
pub fn sphere(n: usize, c: [f64; 3], r: f64, noise: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut g = rng(seed);
    (0..n)
        .map(|_| {
            let d = unit([gauss(&mut g), gauss(&mut g), gauss(&mut g)]);
            let rr = r + noise * gauss(&mut g);
            [c[0] + rr * d[0], c[1] + rr * d[1], c[2] + rr * d[2]]
        })
        .collect()
}

/// Uniform on the cap z ≥ z0 of the sphere of radius `r` at the origin
/// (uniform z is uniform area, by Archimedes); noise along the radius.
pub fn sphere_cap(n: usize, r: f64, z0: f64, noise: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut g = rng(seed);
    (0..n)
        .map(|_| {
            let z = z0 + g.random::<f64>() * (r - z0);
            let t = g.random::<f64>() * std::f64::consts::TAU;
            let rho = (r * r - z * z).max(0.0).sqrt();
            let d = [rho * t.cos() / r, rho * t.sin() / r, z / r];
            let rr = r + noise * gauss(&mut g);
            [rr * d[0], rr * d[1], rr * d[2]]
        })
        .collect()
}

/// Uniform on the lateral surface of a cylinder with axis z through the
/// origin, radius `r`, z in [0, h]; noise along the radius.
pub fn cylinder(n: usize, r: f64, h: f64, noise: f64, seed: u64) -> Vec<[f64; 3]> {
    cylinder_arc(n, r, h, std::f64::consts::TAU, noise, seed)
}

/// As [`cylinder`], over the angles [0, arc).
pub fn cylinder_arc(n: usize, r: f64, h: f64, arc: f64, noise: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut g = rng(seed);
    (0..n)
        .map(|_| {
            let t = g.random::<f64>() * arc;
            let z = g.random::<f64>() * h;
            let rr = r + noise * gauss(&mut g);
            [rr * t.cos(), rr * t.sin(), z]
        })
        .collect()
}

/// Uniform on the square [-s/2, s/2]² of the plane through `o` spanned by
/// the unit vectors `a`, `b`; noise along a × b.
pub fn plane(
    n: usize,
    o: [f64; 3],
    a: [f64; 3],
    b: [f64; 3],
    s: f64,
    noise: f64,
    seed: u64,
) -> Vec<[f64; 3]> {
    let nn = unit([
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]);
    let mut g = rng(seed);
    (0..n)
        .map(|_| {
            let x = (g.random::<f64>() - 0.5) * s;
            let y = (g.random::<f64>() - 0.5) * s;
            let e = noise * gauss(&mut g);
            [
                o[0] + x * a[0] + y * b[0] + e * nn[0],
                o[1] + x * a[1] + y * b[1] + e * nn[1],
                o[2] + x * a[2] + y * b[2] + e * nn[2],
            ]
        })
        .collect()
}

/// Points of a gently curved sheet z = k (x² − y²/2) + 0.1 x over
/// [-s/2, s/2]², approximately uniform, noise along the true normal.
pub fn sheet(n: usize, s: f64, k: f64, noise: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut g = rng(seed);
    (0..n)
        .map(|_| {
            let x = (g.random::<f64>() - 0.5) * s;
            let y = (g.random::<f64>() - 0.5) * s;
            let z = k * (x * x - 0.5 * y * y) + 0.1 * x;
            let nrm = unit([-(2.0 * k * x + 0.1), k * y, 1.0]);
            let e = noise * gauss(&mut g);
            [x + e * nrm[0], y + e * nrm[1], z + e * nrm[2]]
        })
        .collect()
}

/// Uniform on the surface of the axis-aligned cube [-s/2, s/2]³: points
/// and the face (0..6) each came from; noise along the face normal.
pub fn cube(n: usize, s: f64, noise: f64, seed: u64) -> (Vec<[f64; 3]>, Vec<u8>) {
    let mut g = rng(seed);
    let mut pts = Vec::with_capacity(n);
    let mut face = Vec::with_capacity(n);
    for _ in 0..n {
        let f = g.random_range(0..6u8);
        let x = (g.random::<f64>() - 0.5) * s;
        let y = (g.random::<f64>() - 0.5) * s;
        let axis = (f / 2) as usize;
        let sign = if f % 2 == 0 { -1.0 } else { 1.0 };
        let mut p = [0.0; 3];
        p[axis] = sign * (0.5 * s + noise * gauss(&mut g));
        p[(axis + 1) % 3] = x;
        p[(axis + 2) % 3] = y;
        pts.push(p);
        face.push(f);
    }
    (pts, face)
}

/// Length of the bounding-box diagonal.
pub fn diagonal(pts: &[[f64; 3]]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in pts {
        for i in 0..3 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    ((0..3).map(|i| (hi[i] - lo[i]).powi(2)).sum::<f64>()).sqrt()
}

/// Uniform points on the closed box [0, sx] × [0, sy] × [0, sz] with noise
/// along the normal, and each point's outward normal.
pub fn box_points(n: usize, s: [f64; 3], noise: f64, seed: u64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut g = rng(seed);
    let areas = [s[1] * s[2], s[0] * s[2], s[0] * s[1]];
    let total = 2.0 * (areas[0] + areas[1] + areas[2]);
    let mut pts = Vec::with_capacity(n);
    let mut nrm = Vec::with_capacity(n);
    for _ in 0..n {
        let mut t = g.random::<f64>() * total;
        let mut axis = 0;
        while axis < 2 && t >= 2.0 * areas[axis] {
            t -= 2.0 * areas[axis];
            axis += 1;
        }
        let high = t >= areas[axis];
        let mut p = [0.0; 3];
        let mut nn = [0.0; 3];
        for (i, pi) in p.iter_mut().enumerate() {
            *pi = g.random::<f64>() * s[i];
        }
        let e: f64 = g.sample(rand_distr::StandardNormal);
        p[axis] = if high { s[axis] } else { 0.0 } + noise * e;
        nn[axis] = if high { 1.0 } else { -1.0 };
        pts.push(p);
        nrm.push(nn);
    }
    (pts, nrm)
}
