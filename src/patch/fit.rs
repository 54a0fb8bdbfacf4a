//! Per-patch geometry: the PCA frame of a point set and the least-squares fit
//! of a quadratic local surface function (LSF) in that frame (§3.1).
//!
//! Owns the 6×6 normal equations and their fallbacks. Knows nothing of the
//! graph; callers pass the points of one patch.

use nalgebra::{SMatrix, SVector, SymmetricEigen, Vector3};

use super::{Frame, Lsf};

/// Smallest accepted ratio of the smallest to the largest eigenvalue of the
/// (scaled) normal matrix before the fit drops to fewer basis functions.
/// The basis is evaluated at (u/σ, v/σ), so a well-spread patch has ratios
/// around 1e-3..1e-2; 1e-9 only rejects truly degenerate layouts (collinear
/// or near-coincident points) where the quadratic terms are unobservable.
const MIN_EIGEN_RATIO: f64 = 1e-9;

/// Result of fitting an LSF to the points of one patch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LsfFit {
    pub lsf: Lsf,
    /// Basis functions actually fitted: 6 (quadratic), 3 (plane) or 1
    /// (constant offset) for ill-conditioned or tiny patches.
    pub params: usize,
    /// Number of points fitted.
    pub count: usize,
    /// Sum of squared residuals along the frame normal.
    pub ssr: f64,
    /// Kurtosis of those residuals, m₄/m₂² (weighted where the fit is):
    /// 3 for one layer of Gaussian noise, less for points spread over two
    /// layers (see [`crate::patch::Patch::kurtosis`]).
    pub kurtosis: f64,
}

impl LsfFit {
    /// Degrees of freedom left for the noise estimate.
    pub fn dof(&self) -> usize {
        self.count.saturating_sub(self.params)
    }

    /// Unbiased noise estimate sqrt(SSR / (n − p)): the quadratic absorbs p
    /// degrees of freedom, so the plain RMS would read low by sqrt((n−p)/n).
    /// Falls back to the plain RMS (0 for no points) when n ≤ p.
    pub fn sigma(&self) -> f64 {
        if self.dof() > 0 {
            (self.ssr / self.dof() as f64).sqrt()
        } else if self.count > 0 {
            (self.ssr / self.count as f64).sqrt()
        } else {
            0.0
        }
    }
}

/// A right-handed frame at `origin` with normal `n` (need not be unit) and
/// first tangent as close as possible to `hint`.
pub fn frame_from_normal(origin: [f64; 3], n: [f64; 3], hint: [f64; 3]) -> Frame {
    let nv = Vector3::from(n);
    let nv = if nv.norm() > 0.0 {
        nv.normalize()
    } else {
        Vector3::z()
    };
    let mut u = Vector3::from(hint) - nv * nv.dot(&Vector3::from(hint));
    if u.norm() < 1e-6 {
        // Any axis not parallel to n.
        let a = if nv.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        u = a - nv * nv.dot(&a);
    }
    let u = u.normalize();
    let v = nv.cross(&u);
    Frame {
        origin,
        u: u.into(),
        v: v.into(),
        n: nv.into(),
    }
}

/// PCA frame of a point set: origin at the centroid, n along the smallest
/// principal axis, u along the largest, v = n × u (right-handed). The sign
/// of n is arbitrary here; the graph orients frames afterwards. `None` when
/// the points do not span a plane (fewer than 3, or collinear).
pub fn pca_frame(pts: &[[f64; 3]]) -> Option<Frame> {
    let (c, vals, vecs) = crate::spatial::pca(pts)?;
    if vals[1].is_nan() || vals[1] <= 0.0 || vals[1] <= 1e-12 * vals[2] {
        return None;
    }
    let n = vecs.column(0).into_owned();
    let u = vecs.column(2).into_owned();
    Some(frame_from_normal(c, n.into(), u.into()))
}

/// Flips a frame to the opposite normal, keeping it right-handed:
/// (u, v, n) → (v, u, −n). Returns the LSF re-expressed in the new frame
/// (f'(u', v') = −f(v', u')).
pub fn flip_frame(frame: &Frame, lsf: &Lsf) -> (Frame, Lsf) {
    let f = Frame {
        origin: frame.origin,
        u: frame.v,
        v: frame.u,
        n: [-frame.n[0], -frame.n[1], -frame.n[2]],
    };
    let c = lsf.c;
    let l = Lsf {
        c: [-c[0], -c[2], -c[1], -c[3], -c[5], -c[4]],
    };
    (f, l)
}

/// Converts coefficients fitted in the scaled basis (u/s, v/s) back to the
/// unscaled basis.
pub fn unscale(cs: [f64; 6], s: f64) -> [f64; 6] {
    [
        cs[0],
        cs[1] / s,
        cs[2] / s,
        cs[3] / (s * s),
        cs[4] / (s * s),
        cs[5] / (s * s),
    ]
}

/// Normal-equation accumulators of one patch in the scaled basis
/// b(u/s, v/s): A = Σ b bᵀ, r = Σ b n, q = Σ n², count. The optimiser reuses
/// them: the data term of a patch is (cᵀAc − 2cᵀr + q) / count.
#[derive(Clone, Copy, Debug)]
pub struct Moments {
    pub a: SMatrix<f64, 6, 6>,
    pub r: SVector<f64, 6>,
    pub q: f64,
    pub count: usize,
}

impl Moments {
    /// Accumulates the points `idx` of `points` in `frame`, scaled by `s`.
    pub fn new(frame: &Frame, points: &[[f64; 3]], idx: &[u32], s: f64) -> Moments {
        Moments::weighted(frame, points, idx, None, s)
    }

    /// [`Moments::new`] with a weight per point (`weights[j]` for
    /// `idx[j]`; `None` = all 1): A = Σ w b bᵀ, r = Σ w b n, q = Σ w n².
    /// `count` stays the number of points.
    pub fn weighted(
        frame: &Frame,
        points: &[[f64; 3]],
        idx: &[u32],
        weights: Option<&[f64]>,
        s: f64,
    ) -> Moments {
        // Plain arrays in the loop: generic nalgebra arithmetic is not
        // optimised in debug builds and this runs once per point.
        let mut a = [[0.0f64; 6]; 6];
        let mut r = [0.0f64; 6];
        let mut q = 0.0;
        for (j, &i) in idx.iter().enumerate() {
            let w = weights.map_or(1.0, |w| w[j]);
            let l = frame.to_local(points[i as usize]);
            let b = Lsf::basis(l[0] / s, l[1] / s);
            for x in 0..6 {
                for y in x..6 {
                    a[x][y] += w * b[x] * b[y];
                }
                r[x] += w * b[x] * l[2];
            }
            q += w * l[2] * l[2];
        }
        let mut am = SMatrix::<f64, 6, 6>::zeros();
        for x in 0..6 {
            for y in x..6 {
                am[(x, y)] = a[x][y];
                am[(y, x)] = a[x][y];
            }
        }
        Moments {
            a: am,
            r: SVector::<f64, 6>::from(r),
            q,
            count: idx.len(),
        }
    }
}

/// Least-squares LSF of the points `idx` in `frame`. `scale` (σ) only
/// conditions the normal equations; the result is in the frame's units.
///
/// Fallbacks, in order: all six basis functions when the normal matrix is
/// well conditioned and there are at least 6 points; otherwise the plane
/// 1, u, v (at least 3 points, well conditioned); otherwise the mean offset.
pub fn fit_lsf(frame: &Frame, points: &[[f64; 3]], idx: &[u32], scale: f64) -> LsfFit {
    fit_lsf_weighted(frame, points, idx, None, scale)
}

/// Weighted least-squares LSF: [`fit_lsf`] with a weight per point
/// (`weights[j]` for `idx[j]`, non-negative; `None` = all 1). `ssr` is the
/// weighted sum of squared residuals; `count` the number of points.
pub fn fit_lsf_weighted(
    frame: &Frame,
    points: &[[f64; 3]],
    idx: &[u32],
    weights: Option<&[f64]>,
    scale: f64,
) -> LsfFit {
    let s = if scale > 0.0 && scale.is_finite() {
        scale
    } else {
        1.0
    };
    let m = Moments::weighted(frame, points, idx, weights, s);
    let (cs, params) = solve_moments(&m);
    let lsf = Lsf { c: unscale(cs, s) };
    // Residuals by a second pass: cᵀAc − 2cᵀr + q cancels catastrophically
    // for near-exact fits, and the exact-fit tests need 1e-9.
    let (mut ssr, mut ss4, mut sw) = (0.0, 0.0, 0.0);
    for (j, &i) in idx.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[j]);
        let l = frame.to_local(points[i as usize]);
        let d = lsf.eval(l[0], l[1]) - l[2];
        ssr += w * d * d;
        ss4 += w * d * d * d * d;
        sw += w;
    }
    LsfFit {
        lsf,
        params,
        count: idx.len(),
        ssr,
        kurtosis: kurtosis(sw, ssr, ss4),
    }
}

/// m₄/m₂² from Σw, Σw·d² and Σw·d⁴; 3 (one Gaussian layer, the value
/// that claims nothing) where it is undefined.
pub fn kurtosis(sw: f64, ssr: f64, ss4: f64) -> f64 {
    let k = sw * ss4 / (ssr * ssr);
    if k.is_finite() && ssr > 0.0 {
        k
    } else {
        3.0
    }
}

/// Solves the scaled normal equations with the fallbacks of [`fit_lsf`]:
/// (scaled coefficients, basis functions used).
pub fn solve_moments(m: &Moments) -> ([f64; 6], usize) {
    let n = m.count;
    if n == 0 {
        return ([0.0; 6], 1);
    }
    if n >= 6 && well_conditioned(&m.a) {
        if let Some(ch) = m.a.cholesky() {
            let c = ch.solve(&m.r);
            if c.iter().all(|x| x.is_finite()) {
                return ([c[0], c[1], c[2], c[3], c[4], c[5]], 6);
            }
        }
    }
    if n >= 3 {
        let a3 = m.a.fixed_view::<3, 3>(0, 0).into_owned();
        let r3 = m.r.fixed_rows::<3>(0).into_owned();
        if well_conditioned(&a3) {
            if let Some(ch) = a3.cholesky() {
                let c = ch.solve(&r3);
                if c.iter().all(|x| x.is_finite()) {
                    return ([c[0], c[1], c[2], 0.0, 0.0, 0.0], 3);
                }
            }
        }
    }
    // Σ w n / Σ w: the plain mean for unit weights.
    let w = m.a[(0, 0)];
    let c0 = if w > 0.0 { m.r[0] / w } else { 0.0 };
    ([c0, 0.0, 0.0, 0.0, 0.0, 0.0], 1)
}

fn well_conditioned<const D: usize>(a: &SMatrix<f64, D, D>) -> bool {
    // Dynamic size: nalgebra's static eigen-solver needs type-level sizes
    // that a const generic cannot name; the copy is 36 numbers.
    let eig = SymmetricEigen::new(nalgebra::DMatrix::from_column_slice(D, D, a.as_slice()));
    let max = eig.eigenvalues.iter().cloned().fold(0.0f64, f64::max);
    let min = eig
        .eigenvalues
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    max > 0.0 && min > MIN_EIGEN_RATIO * max
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plane patch (z = 0 in its own frame) of n points, each offset by
    /// ±`h` (alternately) plus Gaussian noise `s`: its fit's kurtosis.
    fn layers_kurtosis(n: usize, h: f64, s: f64) -> f64 {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let noise = Normal::new(0.0, s).expect("normal");
        let frame = frame_from_normal([0.0; 3], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
        let side = (n as f64).sqrt() as usize;
        let mut pts = Vec::new();
        for k in 0..side * side {
            let (u, v) = (
                (k % side) as f64 / side as f64,
                (k / side) as f64 / side as f64,
            );
            let layer = if k % 2 == 0 { h } else { -h };
            pts.push([u, v, layer + noise.sample(&mut rng)]);
        }
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        fit_lsf(&frame, &pts, &idx, 1.0).kurtosis
    }

    #[test]
    fn kurtosis_tells_two_layers_from_one_noisier_layer() {
        // One layer: 3 (the sampling spread at 2 500 points is ±0.1).
        let one = layers_kurtosis(2500, 0.0, 0.02);
        assert!((one - 3.0).abs() < 0.25, "one layer: {one}");
        // Twice the noise, one layer: still 3, though its residual reads
        // like two layers ±1.7 s.
        let noisy = layers_kurtosis(2500, 0.0, 0.04);
        assert!((noisy - 3.0).abs() < 0.25, "noisier layer: {noisy}");
        // Two layers ±1.1 s: (3 + 6·1.21 + 1.46)/2.21² = 2.40.
        let two = layers_kurtosis(2500, 0.022, 0.02);
        assert!((two - 2.40).abs() < 0.2, "two layers: {two}");
        // Two noise-free layers: every residual is ±h, m₄/m₂² = 1 (the
        // quadratic takes up a little of the alternation).
        let exact = layers_kurtosis(2500, 0.01, 0.0);
        assert!((exact - 1.0).abs() < 0.01, "exact layers: {exact}");
    }

    #[test]
    fn exact_quadratic_is_recovered() {
        let frame = frame_from_normal([0.5, -0.2, 0.1], [0.1, 0.2, 1.0], [1.0, 0.0, 0.0]);
        let truth = Lsf {
            c: [0.01, 0.2, -0.1, 0.3, 0.5, -0.4],
        };
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                let (u, v) = (i as f64 * 0.02 - 0.09, j as f64 * 0.02 - 0.09);
                pts.push(frame.to_world([u, v, truth.eval(u, v)]));
            }
        }
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let fit = fit_lsf(&frame, &pts, &idx, 0.1);
        assert_eq!(fit.params, 6);
        for i in 0..6 {
            assert!(
                (fit.lsf.c[i] - truth.c[i]).abs() < 1e-9,
                "{i}: {:?}",
                fit.lsf
            );
        }
        assert!(fit.sigma() < 1e-12);
    }

    #[test]
    fn weights_select_and_scale() {
        // An exact quadratic plus far-off points of weight 0: the weighted
        // fit recovers the quadratic; uniform weights of any size give the
        // unweighted fit.
        let frame = frame_from_normal([0.0; 3], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
        let truth = Lsf {
            c: [0.02, -0.1, 0.3, 0.5, -0.2, 0.4],
        };
        let mut pts = Vec::new();
        let mut w = Vec::new();
        for i in 0..8 {
            for j in 0..8 {
                let (u, v) = (i as f64 * 0.03 - 0.1, j as f64 * 0.03 - 0.1);
                pts.push([u, v, truth.eval(u, v)]);
                w.push(0.5 + 0.01 * (i * j) as f64);
                pts.push([u, v, 1.0 + u]);
                w.push(0.0);
            }
        }
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let fit = fit_lsf_weighted(&frame, &pts, &idx, Some(&w), 0.1);
        assert_eq!((fit.params, fit.count), (6, 128));
        for i in 0..6 {
            assert!(
                (fit.lsf.c[i] - truth.c[i]).abs() < 1e-9,
                "{i}: {:?}",
                fit.lsf
            );
        }
        assert!(fit.ssr < 1e-18, "{}", fit.ssr);
        let plain = fit_lsf(&frame, &pts, &idx, 0.1);
        let three = fit_lsf_weighted(&frame, &pts, &idx, Some(&vec![3.0; pts.len()]), 0.1);
        for i in 0..6 {
            assert!((plain.lsf.c[i] - three.lsf.c[i]).abs() < 1e-9);
        }
        assert!((three.ssr - 3.0 * plain.ssr).abs() < 1e-9 * plain.ssr);
        // The constant fallback is the weighted mean.
        let one = fit_lsf_weighted(&frame, &pts, &[0, 1], Some(&[3.0, 1.0]), 0.1);
        assert_eq!(one.params, 1);
        let mean = (3.0 * pts[0][2] + pts[1][2]) / 4.0;
        assert!((one.lsf.c[0] - mean).abs() < 1e-12);
    }

    #[test]
    fn collinear_points_fall_back() {
        let frame = frame_from_normal([0.0; 3], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
        let pts: Vec<[f64; 3]> = (0..10).map(|i| [i as f64 * 0.1, 0.0, 0.3]).collect();
        let idx: Vec<u32> = (0..10).collect();
        let fit = fit_lsf(&frame, &pts, &idx, 1.0);
        assert!(fit.params < 6);
        assert!((fit.lsf.eval(0.5, 0.0) - 0.3).abs() < 1e-12);
        let one = fit_lsf(&frame, &pts, &[3], 1.0);
        assert_eq!(one.params, 1);
        assert!((one.lsf.c[0] - 0.3).abs() < 1e-12);
    }

    #[test]
    fn flipping_keeps_the_surface() {
        let frame = frame_from_normal([0.0; 3], [0.3, 0.1, 1.0], [1.0, 0.0, 0.0]);
        let lsf = Lsf {
            c: [0.01, 0.2, -0.1, 0.3, 0.5, -0.4],
        };
        let (f2, l2) = flip_frame(&frame, &lsf);
        let p = frame.to_world([0.05, -0.03, lsf.eval(0.05, -0.03)]);
        let l = f2.to_local(p);
        assert!((l2.eval(l[0], l[1]) - l[2]).abs() < 1e-12);
        let nu = Vector3::from(f2.u).cross(&Vector3::from(f2.v));
        assert!((nu - Vector3::from(f2.n)).norm() < 1e-12);
    }
}
