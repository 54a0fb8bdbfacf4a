//! Cubic Hermite (Catmull–Rom) representation of feature lines and their
//! upsampling (§3.4): the traced points are the spline's knots, tangents are
//! central differences, and the curve is evaluated every `step` of arc length.

use super::vec::{add, dist, positive, scale, sub};

/// Upsamples the polyline through `knots` as a Catmull–Rom spline with about
/// `step` between output points. Knots are kept exactly (corners stay put).
pub fn hermite_upsample(knots: &[[f64; 3]], closed: bool, step: f64) -> Vec<[f64; 3]> {
    let n = knots.len();
    if n < 2 || !positive(step) {
        return knots.to_vec();
    }
    let at = |i: isize| -> [f64; 3] {
        if closed {
            knots[i.rem_euclid(n as isize) as usize]
        } else {
            knots[i.clamp(0, n as isize - 1) as usize]
        }
    };
    let tangent = |i: isize| -> [f64; 3] {
        if !closed && i == 0 {
            sub(at(1), at(0))
        } else if !closed && i == n as isize - 1 {
            sub(at(i), at(i - 1))
        } else {
            scale(sub(at(i + 1), at(i - 1)), 0.5)
        }
    };
    let segs = if closed { n } else { n - 1 };
    let mut out = Vec::with_capacity(segs * 4 + 1);
    for s in 0..segs as isize {
        let (p0, p1) = (at(s), at(s + 1));
        let (m0, m1) = (tangent(s), tangent(s + 1));
        let k = ((dist(p0, p1) / step).ceil() as usize).clamp(1, 1 << 16);
        for j in 0..k {
            out.push(hermite(p0, m0, p1, m1, j as f64 / k as f64));
        }
    }
    if !closed {
        out.push(knots[n - 1]);
    }
    out
}

/// [`hermite_upsample`] with a kink at every knot flagged in `kinks` (same
/// length as `knots`): the spline is cut there and each piece upsampled as an
/// open line, so its tangents are one-sided and the turn stays sharp (a
/// central-difference tangent would round a corner off).
pub fn hermite_upsample_kinked(
    knots: &[[f64; 3]],
    closed: bool,
    kinks: &[bool],
    step: f64,
) -> Vec<[f64; 3]> {
    let n = knots.len();
    let first = kinks.iter().take(n).position(|&k| k);
    let Some(first) = first.filter(|_| n >= 2 && positive(step)) else {
        return hermite_upsample(knots, closed, step);
    };
    let order: Vec<usize> = if closed {
        (0..=n).map(|k| (first + k) % n).collect()
    } else {
        (0..n).collect()
    };
    let mut out: Vec<[f64; 3]> = Vec::with_capacity(n * 4);
    let mut piece = vec![knots[order[0]]];
    for (pos, &i) in order.iter().enumerate().skip(1) {
        piece.push(knots[i]);
        if kinks.get(i).copied().unwrap_or(false) || pos + 1 == order.len() {
            // Pieces share their end knots.
            out.pop();
            out.extend(hermite_upsample(&piece, false, step));
            piece = vec![knots[i]];
        }
    }
    if closed {
        // The loop came back to its first kink.
        out.pop();
    }
    out
}

/// The cubic Hermite segment from `p0` (tangent `m0`) to `p1` (tangent
/// `m1`) at parameter `t` in [0, 1].
pub fn hermite(p0: [f64; 3], m0: [f64; 3], p1: [f64; 3], m1: [f64; 3], t: f64) -> [f64; 3] {
    let (t2, t3) = (t * t, t * t * t);
    let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
    let h10 = t3 - 2.0 * t2 + t;
    let h01 = -2.0 * t3 + 3.0 * t2;
    let h11 = t3 - t2;
    add(
        add(scale(p0, h00), scale(m0, h10)),
        add(scale(p1, h01), scale(m1, h11)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_stays_straight_and_dense() {
        let k = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
        ];
        let out = hermite_upsample(&k, false, 0.25);
        assert_eq!(out.len(), 13);
        assert!(out.iter().all(|p| p[1] == 0.0 && p[2] == 0.0));
        assert_eq!(out[0], k[0]);
        assert_eq!(out[12], k[3]);
        assert!(out
            .windows(2)
            .all(|w| (dist(w[0], w[1]) - 0.25).abs() < 1e-12));
    }

    #[test]
    fn closed_circle_stays_near_circle() {
        let n = 24;
        let k: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                [a.cos(), a.sin(), 0.0]
            })
            .collect();
        let out = hermite_upsample(&k, true, 0.05);
        assert!(out.len() >= 120);
        let worst = out
            .iter()
            .map(|p| ((p[0] * p[0] + p[1] * p[1]).sqrt() - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-3, "{worst}");
    }
}
