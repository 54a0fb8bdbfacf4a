//! Tiny 3-vector helpers for the feature stage (plain arrays, no allocation).

#[inline]
pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub(crate) fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[inline]
pub(crate) fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm(sub(a, b))
}

/// `a / |a|`, or `None` for a (near-)zero vector.
#[inline]
pub(crate) fn normalize(a: [f64; 3]) -> Option<[f64; 3]> {
    let l = norm(a);
    if l > 1e-300 && l.is_finite() {
        Some(scale(a, 1.0 / l))
    } else {
        None
    }
}

/// Any unit vector orthogonal to the unit vector `n`.
pub(crate) fn orthogonal(n: [f64; 3]) -> [f64; 3] {
    let a = if n[0].abs() < 0.6 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    normalize(cross(n, a)).unwrap_or([0.0, 0.0, 1.0])
}

/// Distance from `p` to the segment `a`–`b`.
pub(crate) fn point_segment_dist(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let t = if l2 > 0.0 {
        (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, add(a, scale(ab, t)))
}

/// Solves the 3×3 system whose rows are `rows` with right-hand side `rhs`
/// (Cramer's rule; `None` when the rows are nearly dependent).
pub(crate) fn solve3(rows: [[f64; 3]; 3], rhs: [f64; 3]) -> Option<[f64; 3]> {
    let [r0, r1, r2] = rows;
    let det = dot(r0, cross(r1, r2));
    let s = norm(r0) * norm(r1) * norm(r2);
    if !positive(det.abs() - 1e-12 * s) {
        return None;
    }
    // x = (rhs0 (r1×r2) + rhs1 (r2×r0) + rhs2 (r0×r1)) / det
    let x = add(
        add(scale(cross(r1, r2), rhs[0]), scale(cross(r2, r0), rhs[1])),
        scale(cross(r0, r1), rhs[2]),
    );
    Some(scale(x, 1.0 / det))
}

/// True for a finite number above zero (false for NaN).
#[inline]
pub(crate) fn positive(x: f64) -> bool {
    x > 0.0 && x.is_finite()
}
