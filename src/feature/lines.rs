//! Growing polylines through clouds of feature points (shared by creases and
//! borders).
//!
//! Several patch pairs along one crease, or a band of border candidates, give
//! many near-duplicate points. Rather than chaining raw points (which zig-zags
//! between parallel duplicates), the tracer walks along the cloud like a
//! mean-shift curve follower: from the current line point it predicts one
//! step ahead, averages the unused compatible points in a ball around the
//! prediction (only the component across the line moves the point), and
//! consumes every compatible point within the ball. Duplicates are thereby
//! averaged into one line, and a second parallel line cannot start inside the
//! consumed tube.

use crate::spatial::KdIndex;

use super::vec::{add, dist, dot, normalize, scale, sub};

/// A feature point: a position and a unit tangent (sign-ambiguous), and
/// for a crease point how the two surfaces break there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeaturePoint {
    pub pos: [f64; 3],
    pub tangent: [f64; 3],
    /// Angle between the two surfaces' normals at `pos`, in degrees, either
    /// way round (0–90); 0 for a border point.
    pub break_angle: f64,
    /// True if the pair's patches are connected in the topology graph (the
    /// crease was found by the normal-break test alone, not by the
    /// segmentation); false for a border point.
    pub linked: bool,
}

/// How the tracer follows a cloud.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TraceParams {
    /// Distance between consecutive line points.
    pub step: f64,
    /// Radius of the gathering / consuming ball.
    pub radius: f64,
    /// Radius of the ball whose points (used or not) place a line point.
    pub fit_radius: f64,
    /// Cosine of the largest tangent difference between a line and the points
    /// it takes in (creases). Ignored when `follow_positions` is set.
    pub cos_max: f64,
    /// Borders: steer by the positions of the gathered points (they turn
    /// corners), not by their tangents, and accept any tangent.
    pub follow_positions: bool,
    /// Lines with this many points or fewer are dropped.
    pub min_points: usize,
}

/// A traced line before corner merging and splines.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Traced {
    pub points: Vec<[f64; 3]>,
    pub closed: bool,
}

/// Sign-aligned mean of the tangents of `ids`, oriented along `d`.
fn mean_tangent(fp: &[FeaturePoint], ids: &[usize], d: [f64; 3]) -> Option<[f64; 3]> {
    let mut s = [0.0; 3];
    for &i in ids {
        let t = fp[i].tangent;
        s = add(s, if dot(t, d) < 0.0 { scale(t, -1.0) } else { t });
    }
    normalize(s)
}

fn mean_pos(fp: &[FeaturePoint], ids: &[usize]) -> Option<[f64; 3]> {
    if ids.is_empty() {
        return None;
    }
    let mut s = [0.0; 3];
    for &i in ids {
        s = add(s, fp[i].pos);
    }
    Some(scale(s, 1.0 / ids.len() as f64))
}

/// A line whose ends come closer than this many steps is a loop (the
/// consumed ball around the start stops the walk about one radius short).
const LOOP_GAP: f64 = 2.5;

/// Step multiples tried in turn when the cloud ahead is empty: the last
/// reaches 1.5 + radius/step steps past a gap.
const GAP_STEPS: [f64; 3] = [1.0, 2.0, 3.0];

/// The tracer's state: the cloud, its index and which points are consumed.
struct Tracer<'a> {
    fp: &'a [FeaturePoint],
    p: &'a TraceParams,
    index: KdIndex,
    used: Vec<bool>,
}

impl Tracer<'_> {
    fn compatible(&self, a: [f64; 3], b: [f64; 3]) -> bool {
        self.p.follow_positions || dot(a, b).abs() >= self.p.cos_max
    }

    /// Compatible points within `r` of `c`; only unused ones if `unused`.
    fn near(&self, c: [f64; 3], d: [f64; 3], r: f64, unused: bool) -> Vec<usize> {
        self.index
            .within(&c, r)
            .into_iter()
            .map(|(j, _)| j)
            .filter(|&j| (!unused || !self.used[j]) && self.compatible(d, self.fp[j].tangent))
            .collect()
    }

    fn consume(&mut self, ids: &[usize]) {
        for &j in ids {
            self.used[j] = true;
        }
    }

    /// Walks from `start` along `d0` until the cloud ends; returns the new
    /// points. `init` are the points consumed around `start`.
    fn walk(&mut self, start: [f64; 3], d0: [f64; 3], init: &[usize]) -> Vec<[f64; 3]> {
        let (fp, p) = (self.fp, self.p);
        let mut out: Vec<[f64; 3]> = Vec::new();
        let mut c = start;
        let mut d = d0;
        let mut last_batch: Vec<usize> = init.to_vec();
        // Bounded: every step consumes at least one point.
        for _ in 0..fp.len() {
            // Try one step, then longer ones to bridge a gap in the cloud.
            let mut found = None;
            for mult in GAP_STEPS {
                let pred = add(c, scale(d, mult * p.step));
                let g = self.near(pred, d, p.radius, true);
                if !g.is_empty() {
                    found = Some((pred, g));
                    break;
                }
            }
            let Some((pred, g)) = found else { break };
            // Only the across-line part of the offset moves the point, so the
            // spacing along the line stays `step` however the points are
            // spread. It is estimated from every compatible point near the
            // prediction, used or not (more points, a steadier median), and
            // its component-wise median ignores a stray pair's point.
            let all = self.near(pred, d, p.fit_radius, false);
            let off = median_across(fp, if all.is_empty() { &g } else { &all }, pred, d);
            let next = add(pred, off);
            let Some(moved) = normalize(sub(next, c)) else {
                break;
            };
            let nd = if p.follow_positions {
                match mean_tangent(fp, &g, moved) {
                    Some(t) => normalize(add(moved, t)).unwrap_or(moved),
                    None => moved,
                }
            } else {
                match mean_tangent(fp, &all, d) {
                    Some(t) => t,
                    None => break,
                }
            };
            if !self.compatible(nd, d) {
                break;
            }
            // Reaching back to the line's own start closes a loop.
            let closing = out.len() > 4 && dist(next, start) < p.step;
            last_batch.clear();
            last_batch.extend_from_slice(&g);
            last_batch.extend(self.near(next, nd, p.radius, true));
            let batch = std::mem::take(&mut last_batch);
            self.consume(&batch);
            last_batch = batch;
            if closing {
                last_batch.clear();
                break;
            }
            out.push(next);
            c = next;
            d = nd;
        }
        // The ball around the last point consumed points up to one radius
        // ahead of it: end the line at the farthest of them, not a radius
        // short.
        let ahead = last_batch
            .iter()
            .map(|&j| dot(sub(fp[j].pos, c), d))
            .fold(0.0, f64::max);
        if ahead > 0.2 * p.step {
            out.push(add(c, scale(d, ahead)));
        }
        out
    }
}

/// Traces all lines through `fp`. Deterministic: seeds are taken in order of
/// decreasing local support, ties by index.
pub(crate) fn trace(fp: &[FeaturePoint], p: &TraceParams) -> Vec<Traced> {
    if fp.is_empty() {
        return Vec::new();
    }
    let pos: Vec<[f64; 3]> = fp.iter().map(|f| f.pos).collect();
    let mut t = Tracer {
        fp,
        p,
        index: KdIndex::new(&pos),
        used: vec![false; fp.len()],
    };
    // Seeds where the cloud is densest first: lines then start mid-crease,
    // not at a stray point near a corner.
    let support: Vec<usize> = fp
        .iter()
        .map(|f| t.near(f.pos, f.tangent, p.radius, false).len())
        .collect();
    let mut order: Vec<usize> = (0..fp.len()).collect();
    order.sort_by(|&a, &b| support[b].cmp(&support[a]).then(a.cmp(&b)));

    let mut lines = Vec::new();
    for &s in &order {
        if t.used[s] {
            continue;
        }
        let t0 = fp[s].tangent;
        let g0 = t.near(fp[s].pos, t0, p.radius, true);
        let start = mean_pos(fp, &g0).unwrap_or(fp[s].pos);
        let d0 = if p.follow_positions {
            t0
        } else {
            mean_tangent(fp, &g0, t0).unwrap_or(t0)
        };
        t.consume(&g0);
        t.used[s] = true;

        let fwd = t.walk(start, d0, &g0);
        let mut pts: Vec<[f64; 3]> = Vec::new();
        let looped = |a: [f64; 3], b: [f64; 3], n: usize| n > 6 && dist(a, b) < LOOP_GAP * p.step;
        let mut closed = looped(start, *fwd.last().unwrap_or(&start), fwd.len() + 1);
        if !closed {
            let back = t.walk(start, scale(d0, -1.0), &g0);
            pts.extend(back.iter().rev());
            pts.push(start);
            pts.extend(fwd.iter());
            // A loop may also be found from both sides meeting.
            closed = looped(pts[0], pts[pts.len() - 1], pts.len());
        } else {
            pts.push(start);
            pts.extend(fwd.iter());
        }
        if pts.len() > p.min_points {
            lines.push(Traced {
                points: pts,
                closed,
            });
        }
    }
    lines
}

/// Component-wise median of the offsets of `ids` from `c`, across `d`.
fn median_across(fp: &[FeaturePoint], ids: &[usize], c: [f64; 3], d: [f64; 3]) -> [f64; 3] {
    let mut cols: [Vec<f64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for &i in ids {
        let o = sub(fp[i].pos, c);
        let o = sub(o, scale(d, dot(o, d)));
        for k in 0..3 {
            cols[k].push(o[k]);
        }
    }
    let mut out = [0.0; 3];
    for k in 0..3 {
        let v = &mut cols[k];
        if v.is_empty() {
            continue;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        out[k] = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
    }
    // The median of components may leave a small along-line part.
    sub(out, scale(d, dot(out, d)))
}

/// Taubin λ|μ smoothing of a line's interior points (ends fixed unless
/// closed): removes the jitter of averaged feature points without the
/// shrinking plain Laplacian smoothing causes on curved lines.
pub(crate) fn smooth(points: &mut [[f64; 3]], closed: bool, passes: usize) {
    let n = points.len();
    if n < 3 {
        return;
    }
    for _ in 0..passes {
        for w in [0.5, -0.53] {
            let old = points.to_vec();
            for i in 0..n {
                let (a, b) = if closed {
                    (old[(i + n - 1) % n], old[(i + 1) % n])
                } else if i == 0 || i == n - 1 {
                    continue;
                } else {
                    (old[i - 1], old[i + 1])
                };
                let lap = sub(scale(add(a, b), 0.5), old[i]);
                points[i] = add(old[i], scale(lap, w));
            }
        }
    }
}
