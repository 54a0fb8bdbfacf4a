//! Feature lines as vertex chains: every crease and border polyline is
//! resampled at spacing ≈ ρ into mesh vertices before any front grows, so the
//! crease comes out as a chain of mesh edges by construction. Corners,
//! sharp turns and line ends are kept exactly; ends of different lines that
//! meet (within 0.3 ρ) share one vertex.

use crate::geom::{FeatureSet, LineKind};

use super::grid::Grid;
use super::vec3::{dist, dot, normalize, sub, V3};

/// What a pre-placed feature vertex is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct FeatVertex {
    pub p: V3,
    pub crease: bool,
    pub border: bool,
    pub corner: bool,
}

/// The resampled feature network.
pub(crate) struct Chains {
    pub verts: Vec<FeatVertex>,
    /// Constraint edges (i, j, kind) into `verts`, i ≠ j, each pair once.
    pub edges: Vec<(u32, u32, LineKind)>,
    /// Breakpoints and corners (the only vertices later lines may share).
    breaks: Grid,
}

/// Turning angle above which a polyline vertex is kept as a breakpoint.
const SHARP_TURN_COS: f64 = 0.866; // 30°

pub(crate) fn build(features: &FeatureSet, rho: f64) -> Chains {
    let snap = 0.3 * rho;
    let mut c = Chains {
        verts: Vec::new(),
        edges: Vec::new(),
        breaks: Grid::new(rho),
    };
    let mut seen_edges = std::collections::HashSet::new();

    for &q in &features.corners {
        if q.iter().all(|x| x.is_finite()) {
            vertex_at(&mut c, q, snap, true);
        }
    }

    for line in &features.lines {
        let pts: Vec<V3> = dedup(&line.points, 1e-9 * rho.max(1e-300));
        let closed = line.closed && pts.len() >= 3;
        if pts.len() < 2 {
            continue;
        }
        // Breakpoints: ends, sharp turns, polyline vertices at a corner.
        let n = pts.len();
        let mut is_break = vec![false; n];
        if !closed {
            is_break[0] = true;
            is_break[n - 1] = true;
        }
        for i in 0..n {
            let (prev, next) = if closed {
                ((i + n - 1) % n, (i + 1) % n)
            } else if i == 0 || i == n - 1 {
                continue;
            } else {
                (i - 1, i + 1)
            };
            let d1 = normalize(sub(pts[i], pts[prev]));
            let d2 = normalize(sub(pts[next], pts[i]));
            if let (Some(d1), Some(d2)) = (d1, d2) {
                if dot(d1, d2) < SHARP_TURN_COS {
                    is_break[i] = true;
                }
            }
            let mut near_corner = false;
            c.breaks.for_each(pts[i], snap, |j| {
                let v = &c.verts[j as usize];
                near_corner |= v.corner && dist(v.p, pts[i]) < snap;
            });
            if near_corner {
                is_break[i] = true;
            }
        }
        // Walk the polyline (closed: starting at a breakpoint if any),
        // splitting it into runs between breakpoints.
        let start = if closed {
            is_break.iter().position(|&b| b).unwrap_or(0)
        } else {
            0
        };
        let order: Vec<usize> = if closed {
            (0..=n).map(|k| (start + k) % n).collect()
        } else {
            (0..n).collect()
        };
        let any_break = is_break.iter().any(|&b| b);
        let mut chain: Vec<u32> = Vec::new();
        let mut run: Vec<V3> = vec![pts[order[0]]];
        for k in 1..order.len() {
            let i = order[k];
            run.push(pts[i]);
            let last = k == order.len() - 1;
            if is_break[i] || last {
                let min_segments = if closed && !any_break && last { 3 } else { 1 };
                resample_run(&mut c, &run, rho, snap, min_segments, &mut chain);
                run = vec![pts[i]];
            }
        }
        chain.dedup();
        for w in chain.windows(2) {
            let (a, b) = (w[0], w[1]);
            if a == b {
                continue;
            }
            if seen_edges.insert((a.min(b), a.max(b))) {
                c.edges.push((a, b, line.kind));
            }
            for &v in &[a, b] {
                let fv = &mut c.verts[v as usize];
                match line.kind {
                    LineKind::Crease => fv.crease = true,
                    LineKind::Border => fv.border = true,
                }
            }
        }
    }
    // A vertex where lines of both kinds meet, or where three or more
    // constraint edges meet, is a corner of the mesh.
    let mut degree = vec![0u32; c.verts.len()];
    for &(a, b, _) in &c.edges {
        degree[a as usize] += 1;
        degree[b as usize] += 1;
    }
    for (v, d) in c.verts.iter_mut().zip(degree) {
        if d >= 3 || (v.crease && v.border) {
            v.corner = true;
        }
    }
    c
}

fn dedup(points: &[V3], eps: f64) -> Vec<V3> {
    let mut out: Vec<V3> = Vec::with_capacity(points.len());
    for &p in points {
        if !p.iter().all(|x| x.is_finite()) {
            continue;
        }
        if out.last().is_none_or(|&q| dist(p, q) > eps) {
            out.push(p);
        }
    }
    out
}

/// Appends the vertices of one run (breakpoint to breakpoint) to `chain`,
/// resampled uniformly by arc length into max(min_segments, round(L/ρ))
/// segments.
fn resample_run(
    c: &mut Chains,
    run: &[V3],
    rho: f64,
    snap: f64,
    min_segments: usize,
    chain: &mut Vec<u32>,
) {
    let mut cum = vec![0.0];
    for w in run.windows(2) {
        let l = cum[cum.len() - 1] + dist(w[0], w[1]);
        cum.push(l);
    }
    let len = cum[cum.len() - 1];
    let segs = ((len / rho).round() as usize).max(min_segments).max(1);
    let first = vertex_at(c, run[0], snap, false);
    if chain.last() != Some(&first) {
        chain.push(first);
    }
    let mut j = 0;
    for s in 1..segs {
        let t = len * s as f64 / segs as f64;
        while j + 1 < cum.len() - 1 && cum[j + 1] < t {
            j += 1;
        }
        let seg = cum[j + 1] - cum[j];
        let f = if seg > 0.0 { (t - cum[j]) / seg } else { 0.0 };
        let a = run[j];
        let b = run[j + 1];
        let p = [
            a[0] + f * (b[0] - a[0]),
            a[1] + f * (b[1] - a[1]),
            a[2] + f * (b[2] - a[2]),
        ];
        // Interior samples are new vertices: merging them would tie a line
        // to itself where it passes close by.
        c.verts.push(FeatVertex {
            p,
            crease: false,
            border: false,
            corner: false,
        });
        chain.push(c.verts.len() as u32 - 1);
    }
    let last = vertex_at(c, run[run.len() - 1], snap, false);
    chain.push(last);
}

/// The feature vertex at `p`: an existing breakpoint or corner within
/// `snap`, or a new breakpoint.
fn vertex_at(c: &mut Chains, p: V3, snap: f64, corner: bool) -> u32 {
    let mut found: Option<u32> = None;
    c.breaks.for_each(p, snap, |i| {
        let d = dist(c.verts[i as usize].p, p);
        if d < snap && found.is_none_or(|j| d < dist(c.verts[j as usize].p, p)) {
            found = Some(i);
        }
    });
    if let Some(i) = found {
        if corner {
            c.verts[i as usize].corner = true;
        }
        return i;
    }
    c.verts.push(FeatVertex {
        p,
        crease: false,
        border: false,
        corner,
    });
    let id = c.verts.len() as u32 - 1;
    c.breaks.insert(id, p);
    id
}
