//! Line ends: joining broken lines and merging ends into corners (§3.4).
//!
//! Ends closer than `corner_merge`·σ form a cluster. Two ends pointing at each
//! other (collinear within the tangent angle) are one line broken by a gap
//! and are joined; any other cluster of two or more ends is a corner, placed at
//! the point nearest (least squares) to the lines through the ends along their
//! end directions: for three creases of a box that is the box corner, and it
//! is well posed because the directions are independent. A small pull toward
//! the ends' centroid keeps it defined when they are not (two nearly
//! collinear lines at an obtuse corner). Every end of a corner is then trimmed
//! of points past the corner and snapped to it, so the lines share the exact
//! corner coordinates. (Intersecting the LSFs of the patches near a corner
//! was tried and placed cube corners worse at 0.4 % noise than these line
//! fits over the last 8 line points: the small sub-patches at a corner have
//! the poorest fits.)

use super::lines::Traced;
use super::vec::{add, dist, dot, normalize, scale, sub};

/// Weight of the pull toward the ends' centroid relative to one line.
const CENTROID_PULL: f64 = 0.05;

/// Collinear ends join across gaps up to this many corner radii.
const JOIN_REACH: f64 = 5.0;

/// Points used to estimate an end's direction.
const END_FIT_POINTS: usize = 8;

#[derive(Clone, Copy, Debug)]
struct End {
    line: usize,
    at_start: bool,
    pos: [f64; 3],
    /// Unit direction pointing out of the line at this end.
    dir: [f64; 3],
    /// A point of the line fitted to the end's last points.
    anchor: [f64; 3],
}

/// Line fit (centroid, unit direction pointing from `pts[last]` outward) to
/// the end points `pts`, ordered from the interior to the end.
fn fit_end(pts: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let n = pts.len();
    let outward = normalize(sub(pts[n - 1], pts[0])).unwrap_or([1.0, 0.0, 0.0]);
    match crate::spatial::pca(pts) {
        Some((c, _, vecs)) => {
            let d = [vecs[(0, 2)], vecs[(1, 2)], vecs[(2, 2)]];
            let d = if dot(d, outward) < 0.0 {
                scale(d, -1.0)
            } else {
                d
            };
            (c, normalize(d).unwrap_or(outward))
        }
        None => (pts[n - 1], outward),
    }
}

fn ends(lines: &[Traced]) -> Vec<End> {
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        if l.closed || l.points.len() < 2 {
            continue;
        }
        let n = l.points.len();
        let k = END_FIT_POINTS.min(n);
        let mut head: Vec<[f64; 3]> = l.points[..k].to_vec();
        head.reverse();
        let (sa, ds) = fit_end(&head);
        let (ea, de) = fit_end(&l.points[n - k..]);
        out.push(End {
            line: i,
            at_start: true,
            pos: l.points[0],
            dir: ds,
            anchor: sa,
        });
        out.push(End {
            line: i,
            at_start: false,
            pos: l.points[n - 1],
            dir: de,
            anchor: ea,
        });
    }
    out
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Clusters of end indices, each sorted, in order of their first member.
fn clusters(ends: &[End], radius: f64) -> Vec<Vec<usize>> {
    let mut parent: Vec<usize> = (0..ends.len()).collect();
    for i in 0..ends.len() {
        for j in i + 1..ends.len() {
            if dist(ends[i].pos, ends[j].pos) <= radius {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut slot = vec![usize::MAX; ends.len()];
    for i in 0..ends.len() {
        let r = find(&mut parent, i);
        if slot[r] == usize::MAX {
            slot[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[slot[r]].push(i);
    }
    groups
}

/// Joins lines broken by gaps: two ends facing each other (outward
/// directions opposite within the tangent angle), closer than `reach`, each
/// lying near the other's line. Closest pair first; repeats until nothing
/// joins.
fn join_broken(lines: &mut Vec<Traced>, reach: f64, lateral: f64, cos_max: f64) {
    join_closest(lines, |a, b| {
        let g = sub(b.pos, a.pos);
        let d = dist(a.pos, b.pos);
        if d > reach || dot(a.dir, b.dir) > -cos_max {
            return None;
        }
        // Each end must lie near the other's line, on its forward side.
        for (x, s) in [(a, 1.0), (b, -1.0)] {
            let gg = scale(g, s);
            let along = dot(gg, x.dir);
            let across = dist(gg, scale(x.dir, along));
            if along < -lateral || across > lateral {
                return None;
            }
        }
        Some(d)
    });
}

/// Joins border lines: the closest pair of ends within `reach` is joined (or
/// closes its line into a loop when both ends belong to one line of more
/// than 6 points), repeatedly. Borders turn freely at the corners of a
/// window, where the tracer stops, so unlike creases no direction test
/// applies.
pub(crate) fn join_any(lines: &mut Vec<Traced>, reach: f64) {
    join_closest(lines, |a, b| {
        let d = dist(a.pos, b.pos);
        (d <= reach).then_some(d)
    });
}

/// A line must have more than this many points to be closed into a loop by
/// joining its own two ends.
const MIN_LOOP_POINTS: usize = 6;

/// Repeatedly joins the pair of ends with the smallest `cost` (`None`: the
/// pair may not join): two lines become one, or both ends of one line of
/// more than [`MIN_LOOP_POINTS`] points close it into a loop. Ties go to the
/// first pair in end order, so the result is deterministic.
fn join_closest(lines: &mut Vec<Traced>, cost: impl Fn(&End, &End) -> Option<f64>) {
    loop {
        let e = ends(lines);
        let mut best: Option<(f64, usize, usize)> = None;
        for i in 0..e.len() {
            for j in i + 1..e.len() {
                if e[i].line == e[j].line && lines[e[i].line].points.len() <= MIN_LOOP_POINTS {
                    continue;
                }
                if let Some(d) = cost(&e[i], &e[j]) {
                    if best.is_none_or(|b| d < b.0) {
                        best = Some((d, i, j));
                    }
                }
            }
        }
        let Some((_, i, j)) = best else { return };
        let (a, b) = (e[i], e[j]);
        if a.line == b.line {
            lines[a.line].closed = true;
            continue;
        }
        let mut la = std::mem::take(&mut lines[a.line].points);
        let mut lb = std::mem::take(&mut lines[b.line].points);
        // Make la end at `a` and lb start at `b`.
        if a.at_start {
            la.reverse();
        }
        if !b.at_start {
            lb.reverse();
        }
        la.extend(lb);
        let (lo, hi) = (a.line.min(b.line), a.line.max(b.line));
        lines[lo] = Traced {
            points: la,
            closed: false,
        };
        lines.remove(hi);
    }
}

fn length(p: &[[f64; 3]]) -> f64 {
    p.windows(2).map(|w| dist(w[0], w[1])).sum()
}

/// Least-squares point nearest to the end lines.
fn corner_point(es: &[End]) -> [f64; 3] {
    let mut centroid = [0.0; 3];
    for e in es {
        centroid = add(centroid, e.pos);
    }
    centroid = scale(centroid, 1.0 / es.len() as f64);
    let mut m = [[0.0f64; 3]; 3];
    let mut rhs = [0.0f64; 3];
    let w = CENTROID_PULL * es.len() as f64;
    for i in 0..3 {
        m[i][i] += w;
        rhs[i] += w * centroid[i];
    }
    for e in es {
        let d = e.dir;
        for i in 0..3 {
            for j in 0..3 {
                let p = if i == j { 1.0 } else { 0.0 } - d[i] * d[j];
                m[i][j] += p;
                rhs[i] += p * e.anchor[j];
            }
        }
    }
    let a = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
    let b = nalgebra::Vector3::from(rhs);
    match a.lu().solve(&b) {
        Some(x) if x.iter().all(|c| c.is_finite()) => [x[0], x[1], x[2]],
        _ => centroid,
    }
}

/// Trims points past the corner off one end and snaps the end to it.
fn snap(line: &mut Traced, at_start: bool, corner: [f64; 3], dir: [f64; 3], step: f64) {
    if at_start {
        line.points.reverse();
    }
    while line.points.len() > 2 {
        let p = line.points[line.points.len() - 1];
        let past = dot(sub(p, corner), dir) > -0.5 * step;
        if past {
            line.points.pop();
        } else {
            break;
        }
    }
    line.points.push(corner);
    if at_start {
        line.points.reverse();
    }
}

/// Joins broken lines, prunes open lines not longer than `min_length`, then
/// merges end clusters into corners; returns the corners. Lines are modified in place.
pub(crate) fn merge_corners(
    lines: &mut Vec<Traced>,
    radius: f64,
    cos_max: f64,
    step: f64,
    min_length: f64,
) -> Vec<[f64; 3]> {
    join_broken(lines, JOIN_REACH * radius, 0.5 * radius, cos_max);
    // Prune after joining, so fragments of one crease count together.
    lines.retain(|l| l.closed || length(&l.points) > min_length);
    let e = ends(lines);
    let mut corners = Vec::new();
    for g in clusters(&e, radius) {
        if g.len() < 2 {
            continue;
        }
        let es: Vec<End> = g.iter().map(|&i| e[i]).collect();
        // Both ends of one short line and nothing else: not a corner.
        if es.len() == 2 && es[0].line == es[1].line {
            continue;
        }
        let c = corner_point(&es);
        // A corner far from its ends means the fit was degenerate.
        let c = if es.iter().any(|x| dist(x.pos, c) > 2.0 * radius) {
            let mut s = [0.0; 3];
            for x in &es {
                s = add(s, x.pos);
            }
            scale(s, 1.0 / es.len() as f64)
        } else {
            c
        };
        for x in &es {
            snap(&mut lines[x.line], x.at_start, c, x.dir, step);
        }
        corners.push(c);
    }
    corners
}
