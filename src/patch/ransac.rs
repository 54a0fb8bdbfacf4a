//! RANSAC detection of planes, cylinders and spheres in a small point set
//! (one patch and its topological neighbours), used by segmentation (§3.2).
//!
//! Hypotheses: a plane from 3 points, a cylinder from 2 points and their
//! normals (axis = n1 × n2), a sphere from 2 points and their normals (the
//! closest point of the two normal lines). The best hypothesis is refined
//! by least squares on its inliers (plane: PCA; sphere: algebraic fit then
//! Gauss–Newton on the geometric distance;
//! cylinder: axis from the inlier normals, then a geometric circle fit) and
//! primitives are extracted greedily, largest first (inliers by distance;
//! the refits also demand compatible point normals, and a hypothesis whose
//! refit has too few of them is no primitive, however many points lie
//! within its distance). A curved primitive
//! must beat the best plane by a margin (Occam): over a patch a large
//! sphere or cylinder can always imitate a plane.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};
use rand::rngs::StdRng;
use rand::RngExt;

use super::Primitive;
use crate::spatial::pca;

/// A detected primitive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Plane {
        point: [f64; 3],
        normal: [f64; 3],
    },
    Cylinder {
        point: [f64; 3],
        axis: [f64; 3],
        radius: f64,
    },
    Sphere {
        center: [f64; 3],
        radius: f64,
    },
}

impl Shape {
    /// Unsigned distance from `p` to the surface. (Plain array arithmetic:
    /// this is the RANSAC inner loop, and generic nalgebra code is not
    /// optimised in debug test builds.)
    #[inline]
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        match *self {
            Shape::Plane { point, normal } => dot3(sub3(p, point), normal).abs(),
            Shape::Cylinder {
                point,
                axis,
                radius,
            } => {
                let d = sub3(p, point);
                let t = dot3(d, axis);
                let r = [d[0] - t * axis[0], d[1] - t * axis[1], d[2] - t * axis[2]];
                (dot3(r, r).sqrt() - radius).abs()
            }
            Shape::Sphere { center, radius } => {
                let d = sub3(p, center);
                (dot3(d, d).sqrt() - radius).abs()
            }
        }
    }

    /// Unit surface normal nearest to `p` (sign arbitrary for planes,
    /// outward for cylinders and spheres).
    #[inline]
    pub fn normal_at(&self, p: [f64; 3]) -> [f64; 3] {
        let n = match *self {
            Shape::Plane { normal, .. } => return normal,
            Shape::Cylinder { point, axis, .. } => {
                let d = sub3(p, point);
                let t = dot3(d, axis);
                [d[0] - t * axis[0], d[1] - t * axis[1], d[2] - t * axis[2]]
            }
            Shape::Sphere { center, .. } => sub3(p, center),
        };
        let l = dot3(n, n).sqrt();
        if l > 0.0 {
            [n[0] / l, n[1] / l, n[2] / l]
        } else {
            [0.0, 0.0, 1.0]
        }
    }

    /// The primitive's kind and size, for the patch record.
    pub fn primitive(&self) -> Primitive {
        match *self {
            Shape::Plane { .. } => Primitive::Plane,
            Shape::Cylinder { radius, .. } => Primitive::Cylinder { radius },
            Shape::Sphere { radius, .. } => Primitive::Sphere { radius },
        }
    }

    fn is_plane(&self) -> bool {
        matches!(self, Shape::Plane { .. })
    }
}

#[inline]
fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// RANSAC settings.
#[derive(Clone, Copy, Debug)]
pub struct RansacParams {
    /// Inlier distance.
    pub threshold: f64,
    /// Most hypotheses per extracted primitive.
    pub iterations: usize,
    /// Fewest inliers a primitive needs.
    pub min_points: usize,
    /// Accepted radius range for cylinders and spheres.
    pub min_radius: f64,
    pub max_radius: f64,
    /// Most primitives extracted.
    pub max_shapes: usize,
    /// Least-squares refinement uses only inliers whose point normal agrees
    /// with the primitive's to |cos| ≥ this: near a crease the distance
    /// test also accepts a strip of the other face, whose (blended) PCA
    /// normals give it away, and that strip would tilt the refit.
    pub min_normal_dot: f64,
    /// Cylinders and spheres count an inlier only if its point normal
    /// agrees to |cos| ≥ this. A cylinder of radius ~σ can round off a
    /// crease or corner and collect more points than any one face's plane;
    /// the face normals give it away.
    pub curved_normal_dot: f64,
    /// Hypothesise planes only.
    pub planes_only: bool,
}

impl Shape {
    /// Refinement inlier test: within `prm.threshold` and normal-compatible.
    #[inline]
    fn accepts(&self, p: [f64; 3], n: [f64; 3], prm: &RansacParams) -> bool {
        self.distance(p) <= prm.threshold && self.normal_dot(p, n) >= prm.min_normal_dot
    }

    /// |cos| of the angle between `n` and the surface normal near `p`.
    #[inline]
    fn normal_dot(&self, p: [f64; 3], n: [f64; 3]) -> f64 {
        let m = self.normal_at(p);
        (m[0] * n[0] + m[1] * n[1] + m[2] * n[2]).abs()
    }
}

/// Hypotheses are scored on at most this many points; only the winner is
/// counted on all of them. Keeps a hypothesis O(1) in the candidate size.
const SCORE_SAMPLE: usize = 256;

/// Fewest hypotheses per extracted primitive, even when the adaptive stop
/// rule is satisfied earlier (each kind gets several tries).
const MIN_HYPOTHESES: usize = 24;

/// A curved primitive replaces the plane only with this many more inliers
/// (relative).
const OCCAM_MARGIN: f64 = 1.05;

/// Total truncated squared loss Σ min(d², thr²) of `cand` against the
/// nearest of `shapes` (every point an outlier if there are none).
pub fn msac_loss(points: &[[f64; 3]], cand: &[u32], shapes: &[Shape], thr: f64) -> f64 {
    let t2 = thr * thr;
    cand.iter()
        .map(|&i| {
            let p = points[i as usize];
            shapes
                .iter()
                .map(|s| s.distance(p).powi(2))
                .fold(t2, f64::min)
        })
        .sum()
}

/// Greedy extraction over the points `cand` (indices into `points` and
/// `normals`): returns each primitive with its inliers (among points not
/// already taken), largest first. Deterministic for a given `rng` state.
pub fn detect(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    cand: &[u32],
    params: &RansacParams,
    rng: &mut StdRng,
) -> Vec<(Shape, Vec<u32>)> {
    let mut remaining: Vec<u32> = cand.to_vec();
    let mut out = Vec::new();
    while out.len() < params.max_shapes && remaining.len() >= params.min_points.max(3) {
        let Some((shape, inl)) = best_shape(points, normals, &remaining, params, rng) else {
            break;
        };
        if inl.len() < params.min_points {
            break;
        }
        let mut taken = inl.clone();
        taken.sort_unstable();
        remaining.retain(|i| taken.binary_search(i).is_err());
        out.push((shape, inl));
    }
    out
}

/// The best primitive over `rem` with its inliers. Rarely a best
/// hypothesis whose inliers agree with it in normal fails refinement (a
/// plane tilted across a band of blended normals, see [`refine`]); the
/// search then runs again refining every new best, so that the best one
/// refinement accepts is found.
fn best_shape(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    rem: &[u32],
    params: &RansacParams,
    rng: &mut StdRng,
) -> Option<(Shape, Vec<u32>)> {
    match search(points, normals, rem, params, rng, false) {
        Ok(found) => found,
        Err(Rejected) => search(points, normals, rem, params, rng, true).unwrap_or(None),
    }
}

/// A best hypothesis that was not refined during the search failed
/// refinement at its end.
struct Rejected;

/// One RANSAC search for [`best_shape`]; `refine_all` refines every new
/// best as it is found instead of only those most of whose sampled inliers
/// disagree with it in normal.
fn search(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    rem: &[u32],
    params: &RansacParams,
    rng: &mut StdRng,
    refine_all: bool,
) -> Result<Option<(Shape, Vec<u32>)>, Rejected> {
    let n = rem.len();
    // Fixed random scoring subsample of the remaining points.
    let sample: Vec<u32> = if n <= SCORE_SAMPLE {
        rem.to_vec()
    } else {
        let mut s = rem.to_vec();
        for i in 0..SCORE_SAMPLE {
            let j = rng.random_range(i..n);
            s.swap(i, j);
        }
        s.truncate(SCORE_SAMPLE);
        s
    };
    let counts = |s: &Shape, i: u32| {
        let (p, n) = (points[i as usize], normals[i as usize]);
        if s.is_plane() {
            s.distance(p) <= params.threshold
        } else {
            s.distance(p) <= params.threshold && s.normal_dot(p, n) >= params.curved_normal_dot
        }
    };
    let score = |s: &Shape| sample.iter().filter(|&&i| counts(s, i)).count();
    // Each kind's best hypothesis so far with its score, and whether it is
    // refined already. A hypothesis that refinement rejects (see
    // [`refine`]) does not count, so the best one that survives is kept;
    // refining every new best doubled the segmentation's time, so unless
    // `refine_all` only those whose sampled inliers mostly disagree with
    // them in normal (the ones refinement mostly rejects) are refined on
    // the spot.
    let mostly_supported = |s: &Shape| {
        let (mut inl, mut agree) = (0usize, 0usize);
        for &i in &sample {
            let (p, n) = (points[i as usize], normals[i as usize]);
            if s.distance(p) <= params.threshold {
                inl += 1;
                agree += usize::from(s.normal_dot(p, n) >= params.min_normal_dot);
            }
        }
        2 * agree >= inl
    };
    let mut best_plane: Option<(Shape, usize, bool)> = None;
    let mut best_curved: Option<(Shape, usize, bool)> = None;
    let mut it = 0;
    while it < params.iterations.max(1) {
        let kind = if params.planes_only { 0 } else { it % 3 };
        it += 1;
        let hyp = match kind {
            0 => {
                let (a, b, c) = three(rng, n);
                plane3(
                    points[rem[a] as usize],
                    points[rem[b] as usize],
                    points[rem[c] as usize],
                )
            }
            1 => {
                let (a, b, _) = three(rng, n);
                let (i, j) = (rem[a] as usize, rem[b] as usize);
                cylinder2(points[i], normals[i], points[j], normals[j], params)
            }
            _ => {
                let (a, b, _) = three(rng, n);
                let (i, j) = (rem[a] as usize, rem[b] as usize);
                sphere2(points[i], normals[i], points[j], normals[j], params)
            }
        };
        if let Some(h) = hyp {
            let sc = score(&h);
            let slot = if h.is_plane() {
                &mut best_plane
            } else {
                &mut best_curved
            };
            if slot.is_none_or(|(_, b, _)| sc > b) {
                if !refine_all && mostly_supported(&h) {
                    *slot = Some((h, sc, false));
                } else if let Some(r) = refine(points, normals, rem, h, params) {
                    *slot = Some((r, sc, true));
                }
            }
        }
        // Adaptive stop: enough plane hypotheses (every third) that an
        // all-inlier 3-point sample of the current best was drawn with 99 %
        // probability; 2-point curved hypotheses need fewer.
        let best = best_plane
            .map_or(0, |b| b.1)
            .max(best_curved.map_or(0, |b| b.1));
        let w = best as f64 / sample.len() as f64;
        if it >= MIN_HYPOTHESES && w > 0.0 {
            let need = (0.01f64.ln() / (1.0 - w * w * w).max(1e-12).ln()).ceil();
            let per_kind = if params.planes_only { 1.0 } else { 3.0 };
            if (it as f64) >= need * per_kind {
                break;
            }
        }
    }
    let refine_count = |best: Option<(Shape, usize, bool)>| {
        let Some((s, _, refined)) = best else {
            return Ok(None);
        };
        let s = if refined {
            s
        } else {
            refine(points, normals, rem, s, params).ok_or(Rejected)?
        };
        let inl: Vec<u32> = rem.iter().copied().filter(|&i| counts(&s, i)).collect();
        Ok(Some((s, inl)))
    };
    let plane = refine_count(best_plane)?;
    let curved = refine_count(best_curved)?;
    Ok(match (plane, curved) {
        (Some(p), Some(c)) => {
            if c.1.len() as f64 > OCCAM_MARGIN * p.1.len() as f64 {
                Some(c)
            } else {
                Some(p)
            }
        }
        (p, c) => p.or(c),
    })
}

fn three(rng: &mut StdRng, n: usize) -> (usize, usize, usize) {
    let a = rng.random_range(0..n);
    let mut b = rng.random_range(0..n - 1);
    if b >= a {
        b += 1;
    }
    let mut c = rng.random_range(0..n);
    while n > 2 && (c == a || c == b) {
        c = rng.random_range(0..n);
    }
    (a, b, c)
}

fn plane3(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<Shape> {
    let (a, b, c) = (Vector3::from(a), Vector3::from(b), Vector3::from(c));
    let n = (b - a).cross(&(c - a));
    let l = n.norm();
    let scale = (b - a).norm() * (c - a).norm();
    if l.is_nan() || l <= 1e-6 * scale {
        return None;
    }
    Some(Shape::Plane {
        point: a.into(),
        normal: (n / l).into(),
    })
}

/// Closest points of the lines p1 + s n1 and p2 + t n2: (s, t), or `None`
/// when they are parallel.
fn line_params(
    p1: Vector3<f64>,
    n1: Vector3<f64>,
    p2: Vector3<f64>,
    n2: Vector3<f64>,
) -> Option<(f64, f64)> {
    let w = p1 - p2;
    let (a, b, c) = (n1.dot(&n1), n1.dot(&n2), n2.dot(&n2));
    let (d, e) = (n1.dot(&w), n2.dot(&w));
    let den = a * c - b * b;
    if den.abs() < 1e-6 * a * c {
        return None;
    }
    Some(((b * e - c * d) / den, (a * e - b * d) / den))
}

fn cylinder2(
    p1: [f64; 3],
    n1: [f64; 3],
    p2: [f64; 3],
    n2: [f64; 3],
    prm: &RansacParams,
) -> Option<Shape> {
    cylinder_from(
        Vector3::from(p1),
        Vector3::from(n1),
        Vector3::from(p2),
        Vector3::from(n2),
        prm,
    )
}

fn cylinder_from(
    p1: Vector3<f64>,
    n1: Vector3<f64>,
    p2: Vector3<f64>,
    n2: Vector3<f64>,
    prm: &RansacParams,
) -> Option<Shape> {
    let a = n1.cross(&n2);
    let l = a.norm();
    if l < 0.05 {
        return None;
    }
    let a = a / l;
    // Project onto the plane ⊥ axis and intersect the two normal lines.
    let q1 = p1 - a * a.dot(&p1);
    let q2 = p2 - a * a.dot(&p2);
    let m1 = n1 - a * a.dot(&n1);
    let m2 = n2 - a * a.dot(&n2);
    let (s, t) = line_params(q1, m1, q2, m2)?;
    let c1 = q1 + m1 * s;
    let c2 = q2 + m2 * t;
    let c = (c1 + c2) * 0.5;
    let r = 0.5 * ((q1 - c).norm() + (q2 - c).norm());
    if !(r >= prm.min_radius && r <= prm.max_radius) {
        return None;
    }
    Some(Shape::Cylinder {
        point: c.into(),
        axis: a.into(),
        radius: r,
    })
}

fn sphere2(
    p1: [f64; 3],
    n1: [f64; 3],
    p2: [f64; 3],
    n2: [f64; 3],
    prm: &RansacParams,
) -> Option<Shape> {
    let (p1, n1, p2, n2) = (
        Vector3::from(p1),
        Vector3::from(n1),
        Vector3::from(p2),
        Vector3::from(n2),
    );
    let (s, t) = line_params(p1, n1, p2, n2)?;
    let c1 = p1 + n1 * s;
    let c2 = p2 + n2 * t;
    let c = (c1 + c2) * 0.5;
    let r1 = (p1 - c).norm();
    let r2 = (p2 - c).norm();
    let r = 0.5 * (r1 + r2);
    // The normal lines of a sphere meet; skew lines mean no sphere.
    if (c1 - c2).norm() > 0.1 * r || (r1 - r2).abs() > 0.1 * r {
        return None;
    }
    if !(r >= prm.min_radius && r <= prm.max_radius) {
        return None;
    }
    Some(Shape::Sphere {
        center: c.into(),
        radius: r,
    })
}

/// Fewest normal-compatible inliers a hypothesis needs to be refined, and
/// to be a primitive at all.
const MIN_REFINE_INLIERS: usize = 6;

/// Least-squares refinement on the inliers of `s` among `rem` (two rounds).
/// `None` when the hypothesis, or what refinement makes of it, has fewer
/// than [`MIN_REFINE_INLIERS`] normal-compatible inliers: the points it
/// takes in by distance lie on other surfaces. Three points of a vertical
/// face 14 cm up give a horizontal plane, and within the threshold it takes in a band of that
/// face; any plane through the band fits it as well (the judge's room at a
/// pillar's foot: such a plane owned a 21-point strip of the pillar, its
/// LSF met the pillar's other patches 12 cm above the floor, and the foot
/// crease was traced along that). Planes count inliers by distance alone,
/// so only this test sees that no point agrees with it.
fn refine(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    rem: &[u32],
    mut s: Shape,
    prm: &RansacParams,
) -> Option<Shape> {
    let support = |s: &Shape| -> Vec<u32> {
        rem.iter()
            .copied()
            .filter(|&i| s.accepts(points[i as usize], normals[i as usize], prm))
            .collect()
    };
    for _ in 0..2 {
        let inl = support(&s);
        if inl.len() < MIN_REFINE_INLIERS {
            return None;
        }
        let next = match s {
            Shape::Plane { .. } => refine_plane(points, &inl),
            Shape::Sphere { .. } => refine_sphere(points, &inl),
            Shape::Cylinder { axis, .. } => refine_cylinder(points, normals, &inl, axis),
        };
        match next {
            Some(n) if !n.is_plane() => {
                let r = match n {
                    Shape::Cylinder { radius, .. } | Shape::Sphere { radius, .. } => radius,
                    Shape::Plane { .. } => 0.0,
                };
                if !(r >= prm.min_radius && r <= prm.max_radius) {
                    break;
                }
                s = n;
            }
            Some(n) => s = n,
            None => break,
        }
    }
    // The PCA refit of a plane tilted across a band of blended normals
    // turns it to the band's own plane, which none of them agree with.
    (support(&s).len() >= MIN_REFINE_INLIERS).then_some(s)
}

fn refine_plane(points: &[[f64; 3]], inl: &[u32]) -> Option<Shape> {
    let pts: Vec<[f64; 3]> = inl.iter().map(|&i| points[i as usize]).collect();
    let (c, _, vecs) = pca(&pts)?;
    let n = vecs.column(0);
    Some(Shape::Plane {
        point: c,
        normal: [n[0], n[1], n[2]],
    })
}

fn refine_sphere(points: &[[f64; 3]], inl: &[u32]) -> Option<Shape> {
    // Relative to a reference (the first inlier) for conditioning.
    let r0 = Vector3::from(points[inl[0] as usize]);
    let q: Vec<Vector3<f64>> = inl
        .iter()
        .map(|&i| Vector3::from(points[i as usize]) - r0)
        .collect();
    let (c, r) = fit_ball::<3, 4>(&q)?;
    Some(Shape::Sphere {
        center: (c + r0).into(),
        radius: r,
    })
}

fn refine_cylinder(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    inl: &[u32],
    axis: [f64; 3],
) -> Option<Shape> {
    // Axis: the direction most perpendicular to the inlier normals.
    let mut m = Matrix3::<f64>::zeros();
    for &i in inl {
        let n = Vector3::from(normals[i as usize]);
        m += n * n.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(m);
    let k = (0..3)
        .min_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]))
        .unwrap_or(0);
    let mut a = eig.eigenvectors.column(k).into_owned();
    if a.dot(&Vector3::from(axis)) < 0.0 {
        a = -a;
    }
    // Orthonormal basis of the plane ⊥ axis.
    let e1 = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (e1 - a * a.dot(&e1)).normalize();
    let e2 = a.cross(&e1);
    let r0 = Vector3::from(points[inl[0] as usize]);
    let q: Vec<Vector2<f64>> = inl
        .iter()
        .map(|&i| {
            let d = Vector3::from(points[i as usize]) - r0;
            Vector2::new(d.dot(&e1), d.dot(&e2))
        })
        .collect();
    let (c, r) = fit_ball::<2, 3>(&q)?;
    Some(Shape::Cylinder {
        point: (r0 + e1 * c.x + e2 * c.y).into(),
        axis: a.into(),
        radius: r,
    })
}

/// Circle (D = 2) or sphere (D = 3) through points, N = D + 1: the
/// algebraic (Kåsa) fit, |p − c|² = r² being linear in (c, r² − |c|²),
/// then Gauss–Newton on the geometric distance, which removes Kåsa's bias
/// toward small radii on short noisy arcs and small caps (10–20 % at patch
/// scale). Points should be centred near the data for conditioning.
fn fit_ball<const D: usize, const N: usize>(
    q: &[SVector<f64, D>],
) -> Option<(SVector<f64, D>, f64)> {
    debug_assert_eq!(N, D + 1);
    let mut a = SMatrix::<f64, N, N>::zeros();
    let mut b = SVector::<f64, N>::zeros();
    for p in q {
        let row = SVector::<f64, N>::from_fn(|k, _| if k < D { 2.0 * p[k] } else { 1.0 });
        a += row * row.transpose();
        b += row * p.norm_squared();
    }
    let x = a.cholesky()?.solve(&b);
    let mut c = SVector::<f64, D>::from_fn(|k, _| x[k]);
    let r2 = x[D] + c.norm_squared();
    if r2.is_nan() || r2 <= 0.0 {
        return None;
    }
    let mut r = r2.sqrt();
    for _ in 0..10 {
        let mut jtj = SMatrix::<f64, N, N>::zeros();
        let mut jtr = SVector::<f64, N>::zeros();
        for p in q {
            let d = p - c;
            let l = d.norm().max(1e-300);
            let j = SVector::<f64, N>::from_fn(|k, _| if k < D { -d[k] / l } else { -1.0 });
            jtj += j * j.transpose();
            jtr += j * (l - r);
        }
        let step = jtj.cholesky()?.solve(&(-jtr));
        c += SVector::<f64, D>::from_fn(|k, _| step[k]);
        r += step[D];
        if step.norm() < 1e-12 * r.abs().max(1e-300) {
            break;
        }
    }
    (r.is_finite() && r > 0.0).then_some((c, r))
}
