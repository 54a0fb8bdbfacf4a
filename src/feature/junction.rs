//! Crease ends on open borders: where a crease runs into an open border of
//! the scan (the vertical corner of two walls at an open top, a facade edge
//! at the edge of the survey), the crease end and the border become one
//! corner that the border passes through.
//!
//! Owns: [`attach_crease_ends`], run once per tile after creases and borders
//! are traced. It does not trace lines or make crease-crease corners
//! (`corner`).
//!
//! Why: the border tracer averages candidates in a ball of 0.6σ and the
//! spline rounds what is left, so a border turning at a concave corner cuts
//! it by a chord about σ inside, while the crease runs up to the true corner
//! and stops there, unconnected. The mesher then has to fan the triangle
//! between chord and crease end with faces folding 25–40° against the walls
//! (the judge's room at 0.2 %: 32 of its 113 false sharp edges). Splicing the
//! border through a corner shared with the crease lets the mesh meet both
//! lines there instead.
//!
//! How, per crease end that lies within `radius` of a border line: the run
//! of border points within `radius` of the end is cut out; the corner is the
//! least-squares point nearest to the three lines fitted to the crease end
//! and to the border on either side of the cut (an existing corner within
//! `radius` is reused as is, so several creases meeting one border corner
//! share it); the crease is trimmed past the corner and ends on it, and the
//! corner replaces the cut run of the border.

use crate::geom::{LineKind, Polyline};

use super::corner::{corner_point, fit_end, End};
use super::vec::{dist, dot, sub};

/// Points of a line used to fit its direction at an end (the corner
/// stage's count, 2σ at the default upsampling step of σ/4).
const FIT_POINTS: usize = 8;

/// A corner farther than this many radii from the crease end means the
/// three line fits were degenerate; the end is then left alone.
const MAX_SHIFT: f64 = 2.0;

/// Joins crease ends lying within `radius` of a border line to that border
/// through a shared corner (appended to `corners`). `step` is the spacing of
/// the lines' points. Returns how many crease ends were attached.
pub(crate) fn attach_crease_ends(
    lines: &mut [Polyline],
    corners: &mut Vec<[f64; 3]>,
    radius: f64,
    step: f64,
) -> usize {
    if radius.is_nan() || radius <= 0.0 {
        return 0;
    }
    let mut attached = 0;
    let crease_ids: Vec<usize> = (0..lines.len())
        .filter(|&i| {
            lines[i].kind == LineKind::Crease && !lines[i].closed && lines[i].points.len() >= 2
        })
        .collect();
    for &ci in &crease_ids {
        for at_start in [true, false] {
            if attach_end(lines, corners, ci, at_start, radius, step) {
                attached += 1;
            }
        }
    }
    attached
}

/// Points of `line` ordered from the interior toward the end `at_start`.
fn toward_end(points: &[[f64; 3]], at_start: bool) -> Vec<[f64; 3]> {
    let k = FIT_POINTS.min(points.len());
    if at_start {
        points[..k].iter().rev().copied().collect()
    } else {
        points[points.len() - k..].to_vec()
    }
}

fn end_of(points: &[[f64; 3]], line: usize, at_start: bool) -> End {
    let pts = toward_end(points, at_start);
    let (anchor, dir) = fit_end(&pts);
    End {
        line,
        at_start,
        pos: pts[pts.len() - 1],
        dir,
        anchor,
    }
}

fn attach_end(
    lines: &mut [Polyline],
    corners: &mut Vec<[f64; 3]>,
    ci: usize,
    at_start: bool,
    radius: f64,
    step: f64,
) -> bool {
    let crease = &lines[ci].points;
    let e = if at_start {
        crease[0]
    } else {
        crease[crease.len() - 1]
    };
    // The nearest border point within the radius (first line, lowest index
    // on ties: deterministic).
    let mut best: Option<(usize, usize, f64)> = None;
    for (bi, l) in lines.iter().enumerate() {
        if l.kind != LineKind::Border || l.points.len() < 2 {
            continue;
        }
        for (k, &p) in l.points.iter().enumerate() {
            let d = dist(p, e);
            if d < radius && best.is_none_or(|(_, _, bd)| d < bd) {
                best = Some((bi, k, d));
            }
        }
    }
    let Some((bi, k0, _)) = best else {
        return false;
    };
    let border = &lines[bi];
    let n = border.points.len();
    let near = |k: usize| dist(border.points[k], e) < radius;
    // The run of consecutive border points within the radius around k0.
    let (mut lo, mut hi) = (k0, k0); // inclusive, cyclic when closed
    let mut len = 1;
    if border.closed {
        while len < n && near((lo + n - 1) % n) {
            lo = (lo + n - 1) % n;
            len += 1;
        }
        while len < n && near((hi + 1) % n) {
            hi = (hi + 1) % n;
            len += 1;
        }
        if len + 2 > n {
            // The whole loop is near the end: a tiny loop, not a corner.
            return false;
        }
    } else {
        while lo > 0 && near(lo - 1) {
            lo -= 1;
        }
        while hi + 1 < n && near(hi + 1) {
            hi += 1;
        }
        len = hi - lo + 1;
        if len == n {
            return false;
        }
    }
    // The border on either side of the cut, each ordered toward the cut.
    let before: Vec<[f64; 3]> = if border.closed {
        let m = FIT_POINTS.min(n - len);
        (0..m)
            .rev()
            .map(|j| border.points[(lo + n - 1 - j) % n])
            .collect()
    } else {
        border.points[lo.saturating_sub(FIT_POINTS)..lo].to_vec()
    };
    let after: Vec<[f64; 3]> = if border.closed {
        let m = FIT_POINTS.min(n - len);
        (0..m)
            .rev()
            .map(|j| border.points[(hi + 1 + j) % n])
            .collect()
    } else {
        let end = (hi + 1 + FIT_POINTS).min(n);
        border.points[hi + 1..end].iter().rev().copied().collect()
    };
    let existing = corners
        .iter()
        .copied()
        .filter(|&c| dist(c, e) < radius)
        .min_by(|&a, &b| dist(a, e).total_cmp(&dist(b, e)));
    let crease_end = end_of(&lines[ci].points, ci, at_start);
    let c = match existing {
        Some(c) => c,
        None => {
            let mut es = vec![crease_end];
            for side in [&before, &after] {
                if side.len() >= 2 {
                    let (anchor, dir) = fit_end(side);
                    es.push(End {
                        line: bi,
                        at_start: false,
                        pos: side[side.len() - 1],
                        dir,
                        anchor,
                    });
                }
            }
            if es.len() < 2 {
                return false;
            }
            let c = corner_point(&es);
            if !c.iter().all(|x| x.is_finite()) || dist(c, e) > MAX_SHIFT * radius {
                return false;
            }
            c
        }
    };
    // Splice the border: the cut run becomes the corner.
    let border = &mut lines[bi];
    if border.closed {
        let mut pts = Vec::with_capacity(n - len + 1);
        pts.push(c);
        for j in 0..n - len {
            pts.push(border.points[(hi + 1 + j) % n]);
        }
        border.points = pts;
    } else {
        border.points.splice(lo..=hi, [c]);
    }
    // The crease ends on the corner: points past it are dropped.
    let crease = &mut lines[ci].points;
    if at_start {
        crease.reverse();
    }
    while crease.len() > 2 {
        let p = crease[crease.len() - 1];
        if dot(sub(p, c), crease_end.dir) > -0.5 * step {
            crease.pop();
        } else {
            break;
        }
    }
    crease.push(c);
    if at_start {
        crease.reverse();
    }
    if existing.is_none() {
        corners.push(c);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(from: [f64; 3], to: [f64; 3], step: f64) -> Vec<[f64; 3]> {
        let l = dist(from, to);
        let n = (l / step).round().max(1.0) as usize;
        (0..=n)
            .map(|i| {
                let t = i as f64 / n as f64;
                [
                    from[0] + t * (to[0] - from[0]),
                    from[1] + t * (to[1] - from[1]),
                    from[2] + t * (to[2] - from[2]),
                ]
            })
            .collect()
    }

    /// The top of a concave wall corner at the origin: walls x = 0 and
    /// y = 0 meet along the z axis, open above z = 0. The border comes in
    /// along both wall tops and cuts the corner by a chord from (0.5, 0, 0)
    /// to (0, 0.5, 0); the crease runs up the z axis and stops at z = -0.1.
    fn wall_top() -> Vec<Polyline> {
        let s = 0.1;
        let mut border = pts([5.0, 0.0, 0.0], [0.5, 0.0, 0.0], s);
        border.extend(pts([0.5, 0.0, 0.0], [0.0, 0.5, 0.0], s).into_iter().skip(1));
        border.extend(pts([0.0, 0.5, 0.0], [0.0, 5.0, 0.0], s).into_iter().skip(1));
        border.extend(pts([0.0, 5.0, 0.0], [5.0, 0.0, 0.0], s).into_iter().skip(1));
        border.pop(); // closed: the last point is the first
        vec![
            Polyline {
                kind: LineKind::Crease,
                points: pts([0.0, 0.0, -3.0], [0.0, 0.0, -0.1], s),
                closed: false,
            },
            Polyline {
                kind: LineKind::Border,
                points: border,
                closed: true,
            },
        ]
    }

    #[test]
    fn crease_end_and_cut_border_meet_in_the_true_corner() {
        let mut lines = wall_top();
        let n_border = lines[1].points.len();
        let mut corners = Vec::new();
        let got = attach_crease_ends(&mut lines, &mut corners, 1.0, 0.1);
        assert_eq!(got, 1);
        assert_eq!(corners.len(), 1);
        let c = corners[0];
        // The least-squares point of the three lines is the corner itself,
        // up to the corner stage's small pull toward the ends' centroid.
        assert!(dist(c, [0.0; 3]) < 0.05, "{c:?}");
        let crease = &lines[0].points;
        assert_eq!(crease[crease.len() - 1], c);
        assert!(crease[..crease.len() - 1]
            .iter()
            .all(|p| p[2] < c[2] - 0.05));
        // The border passes through the corner and keeps no point of the
        // chord: every point is on a wall top (x = 0 or y = 0) or on the
        // far diagonal (x + y = 5), or is the corner.
        let b = &lines[1];
        assert!(b.closed);
        assert!(b.points.contains(&c));
        assert!(b.points.len() < n_border);
        for p in &b.points {
            let on_wall = p[0].abs() < 1e-9 || p[1].abs() < 1e-9;
            let far = (p[0] + p[1] - 5.0).abs() < 1e-9;
            assert!(on_wall || far || *p == c, "{p:?}");
        }
        // The border's points within 1 of the corner are all gone.
        assert!(b.points.iter().all(|p| *p == c || dist(*p, c) > 0.9));
    }

    #[test]
    fn a_second_crease_reuses_the_corner_and_far_ends_are_left_alone() {
        let mut lines = wall_top();
        // A second crease (a bench edge, say) ending 0.3 from the corner,
        // and one pointing at the border but ending 4 below it: only the
        // first attaches.
        lines.push(Polyline {
            kind: LineKind::Crease,
            points: pts([1.0, 1.0, -2.0], [0.2, 0.2, -0.3], 0.1),
            closed: false,
        });
        lines.push(Polyline {
            kind: LineKind::Crease,
            points: pts([3.0, 0.0, -7.0], [3.0, 0.0, -4.0], 0.1),
            closed: false,
        });
        let before = lines[3].clone();
        let mut corners = Vec::new();
        let got = attach_crease_ends(&mut lines, &mut corners, 1.0, 0.1);
        assert_eq!(got, 2);
        assert_eq!(corners.len(), 1);
        let c = corners[0];
        let second = &lines[2].points;
        assert_eq!(second[second.len() - 1], c);
        assert_eq!(lines[3], before);
        assert_eq!(lines[1].points.iter().filter(|&&p| p == c).count(), 1);
    }

    #[test]
    fn a_crease_stopping_short_of_a_straight_border_meets_it() {
        // A facade edge at x = 3 running up the wall y = 0 and stopping 0.6
        // below the wall top, a straight stretch of the border: the corner
        // is where the edge's line meets the border (a T-junction).
        let mut lines = wall_top();
        lines[0].points = pts([3.0, 0.0, -4.0], [3.0, 0.0, -0.6], 0.1);
        let mut corners = Vec::new();
        assert_eq!(attach_crease_ends(&mut lines, &mut corners, 1.0, 0.1), 1);
        let c = corners[0];
        assert!(dist(c, [3.0, 0.0, 0.0]) < 0.1, "{c:?}");
        assert_eq!(lines[0].points.last(), Some(&c));
        assert!(lines[1].points.contains(&c));
    }

    #[test]
    fn no_border_no_change() {
        let mut lines = vec![wall_top().remove(0)];
        let before = lines.clone();
        let mut corners = Vec::new();
        assert_eq!(attach_crease_ends(&mut lines, &mut corners, 1.0, 0.1), 0);
        assert_eq!(lines, before);
        assert!(corners.is_empty());
    }
}
