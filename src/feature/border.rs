//! Border candidates and border lines (paper §3.5).
//!
//! A point whose σ-neighbours, sorted into `cones` angular sectors around its
//! normal in the tangent plane, leave at least `empty_cones` sectors empty
//! lies on an open border of the scan. Candidates with no other candidate
//! within σ are outliers and are dropped; the rest feed the same line tracer
//! as creases, steered by positions so border lines turn at window corners.
//!
//! Speed: the test runs on a subsample, one point per grid cell of
//! `test_spacing`·σ, and neighbours are counted among that subsample. A cone
//! of a σ-ball then still holds several samples inside the surface (about
//! π/(7·test_spacing²) ≈ 7 at the default 0.25), so interior points keep
//! every cone filled, while the cost no longer grows with the raw density.
//!
//! Anisotropic scans (TLS scan lines): along a line the samples are dense,
//! across lines they are sparse. The test stays robust as long as σ is at
//! least about twice the largest gap between scan lines: a sector aligned
//! with the scan lines always contains the point's own line, and a sector
//! across them crosses several lines within the σ-ball. With σ = 8× the
//! median spacing (the default) that allows lines up to 4× sparser than the
//! spacing along them. A σ of only a few spacings on scan-line data would
//! mark whole surfaces as border; the isolated-candidate pruning does not
//! save that case, so σ must not be set that small.
//!
//! Candidates are moved onto the surface: onto the plane of their
//! σ-neighbourhood here, and onto the nearest patch's LSF by
//! [`crate::feature::extract`] when a patch graph is at hand.

use std::collections::HashMap;

use rayon::prelude::*;

use crate::config::{BorderConfig, FeatureConfig};
use crate::geom::{LineKind, Polyline};
use crate::patch::PatchGraph;
use crate::spatial::KdIndex;

use super::lines::{trace, FeaturePoint, TraceParams};
use super::spline::hermite_upsample;
use super::vec::{add, cross, dot, normalize, orthogonal, positive, scale, sub};

/// One representative point per grid cell of `cell`: the lowest index in the
/// cell, returned in increasing index order (deterministic).
pub fn grid_subsample(points: &[[f64; 3]], cell: f64) -> Vec<u32> {
    if points.is_empty() || !positive(cell) {
        return Vec::new();
    }
    let inv = 1.0 / cell;
    let mut first: HashMap<[i64; 3], u32> = HashMap::with_capacity(points.len() / 8 + 16);
    for (i, p) in points.iter().enumerate() {
        if !p.iter().all(|c| c.is_finite()) {
            continue;
        }
        let key = [
            (p[0] * inv).floor() as i64,
            (p[1] * inv).floor() as i64,
            (p[2] * inv).floor() as i64,
        ];
        first.entry(key).or_insert(i as u32);
    }
    let mut reps: Vec<u32> = first.into_values().collect();
    reps.sort_unstable();
    reps
}

/// A border candidate: position on the local plane, tangent along the
/// border, and the unit outward direction (toward the empty cones).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BorderCandidate {
    pub pos: [f64; 3],
    pub tangent: [f64; 3],
    pub outward: [f64; 3],
}

/// Border candidates among a grid subsample of the points, isolated ones
/// removed. `normals` are per point (unoriented).
pub fn border_candidates(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    sigma: f64,
    cfg: &BorderConfig,
) -> Vec<BorderCandidate> {
    let all: Vec<u32> = (0..points.len() as u32).collect();
    border_candidates_among(points, normals, sigma, cfg, &all, &all)
}

/// Border candidates among `test` (point ids), counting neighbours among
/// `context` (point ids; must include the test points' σ-neighbourhoods).
/// Both are grid-subsampled at `test_spacing`·σ first.
pub fn border_candidates_among(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    sigma: f64,
    cfg: &BorderConfig,
    test: &[u32],
    context: &[u32],
) -> Vec<BorderCandidate> {
    if points.is_empty() || normals.len() != points.len() || !positive(sigma) || cfg.cones < 3 {
        return Vec::new();
    }
    let cell = cfg.test_spacing * sigma;
    let thin = |ids: &[u32]| -> Vec<u32> {
        let pts: Vec<[f64; 3]> = ids.iter().map(|&i| points[i as usize]).collect();
        grid_subsample(&pts, cell)
            .into_iter()
            .map(|k| ids[k as usize])
            .collect()
    };
    let ctx = thin(context);
    let rp: Vec<[f64; 3]> = ctx.iter().map(|&i| points[i as usize]).collect();
    let index = KdIndex::new(&rp);
    let tested: Vec<u32> = if std::ptr::eq(test, context) || test.len() == context.len() {
        ctx.clone()
    } else {
        thin(test)
    };
    let cones = cfg.cones;
    let width = std::f64::consts::TAU / cones as f64;
    let cand: Vec<Option<BorderCandidate>> = tested
        .par_iter()
        .map(|&i| {
            let p = points[i as usize];
            let n = normalize(normals[i as usize])?;
            let u = orthogonal(n);
            let v = cross(n, u);
            let mut filled = 0u64;
            let mut centroid = [0.0; 3];
            let nb = index.within(&p, sigma);
            for &(j, _) in &nb {
                centroid = add(centroid, rp[j]);
                let d = sub(rp[j], p);
                let (x, y) = (dot(d, u), dot(d, v));
                if x == 0.0 && y == 0.0 {
                    continue;
                }
                let a = y.atan2(x) + std::f64::consts::PI;
                let s = ((a / width) as usize).min(cones - 1);
                filled |= 1 << s;
            }
            let empty = cones - filled.count_ones() as usize;
            if empty < cfg.empty_cones {
                return None;
            }
            // Outward: the sum of the empty sectors' bisectors.
            let mut o = [0.0; 3];
            for s in 0..cones {
                if filled & (1 << s) == 0 {
                    let a = (s as f64 + 0.5) * width - std::f64::consts::PI;
                    o = add(o, add(scale(u, a.cos()), scale(v, a.sin())));
                }
            }
            let outward = normalize(o).unwrap_or(u);
            let tangent = normalize(cross(n, outward)).unwrap_or(v);
            // Onto the local plane: removes the noise across the surface.
            let c = scale(centroid, 1.0 / nb.len().max(1) as f64);
            let pos = sub(p, scale(n, dot(sub(p, c), n)));
            Some(BorderCandidate {
                pos,
                tangent,
                outward,
            })
        })
        .collect();
    let cand: Vec<BorderCandidate> = cand.into_iter().flatten().collect();
    // Drop isolated candidates: no other candidate within σ.
    let cp: Vec<[f64; 3]> = cand.iter().map(|c| c.pos).collect();
    let cidx = KdIndex::new(&cp);
    let keep: Vec<bool> = cp
        .par_iter()
        .map(|p| cidx.within(p, sigma).len() >= 2)
        .collect();
    cand.into_iter()
        .zip(keep)
        .filter_map(|(c, k)| k.then_some(c))
        .collect()
}

/// Border polylines (kind [`LineKind::Border`]; loops marked `closed`),
/// upsampled as Hermite splines, from points and normals alone: every point
/// (on the test grid) is tested.
pub fn borders(
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    sigma: f64,
    cfg: &BorderConfig,
    fcfg: &FeatureConfig,
) -> Vec<Polyline> {
    if !cfg.enabled {
        return Vec::new();
    }
    let cand = border_candidates(points, normals, sigma, cfg);
    lines_from_candidates(&cand, sigma, fcfg, &|p| p)
}

/// Border line ends closer than this many σ are joined (the tracer stops at
/// sharp turns such as window corners, and at small gaps in the candidates).
pub const BORDER_JOIN: f64 = 3.0;

/// A patch is a border suspect when the directions to its topological
/// neighbours, seen in its tangent plane, leave a gap wider than this
/// (degrees). Interior patches of a σ-spaced graph connected within 2σ have
/// neighbours all around (gaps near 60°); a border or a cut crease leaves
/// about 180°.
pub const SUSPECT_GAP_DEG: f64 = 120.0;

/// Patches whose neighbours leave a wide angular gap (see
/// [`SUSPECT_GAP_DEG`]) or that have fewer than 3 neighbours.
pub fn suspect_patches(graph: &PatchGraph) -> Vec<bool> {
    let max_gap = SUSPECT_GAP_DEG.to_radians();
    (0..graph.patches.len())
        .into_par_iter()
        .map(|k| {
            let p = &graph.patches[k];
            let nb = graph.adjacency.get(k).map_or(&[][..], |v| &v[..]);
            if nb.len() < 3 {
                return true;
            }
            let f = &p.frame;
            let mut ang: Vec<f64> = nb
                .iter()
                .filter_map(|&j| {
                    let d = sub(graph.patches.get(j as usize)?.center, p.center);
                    let (x, y) = (dot(d, f.u), dot(d, f.v));
                    (x != 0.0 || y != 0.0).then(|| y.atan2(x))
                })
                .collect();
            if ang.len() < 3 {
                return true;
            }
            ang.sort_by(f64::total_cmp);
            let wrap = ang[0] + std::f64::consts::TAU - ang[ang.len() - 1];
            let gap = ang.windows(2).map(|w| w[1] - w[0]).fold(wrap, f64::max);
            gap > max_gap
        })
        .collect()
}

/// Border polylines of a tile with its patch graph: only points of suspect
/// patches (see [`suspect_patches`]) are tested, with neighbours from the
/// patches around them, and border points are moved onto the LSF of their
/// nearest patch. Much faster than [`borders`] on large tiles: interior
/// patches, the vast majority, are skipped.
pub fn borders_in_graph(
    graph: &PatchGraph,
    points: &[[f64; 3]],
    cfg: &BorderConfig,
    fcfg: &FeatureConfig,
) -> Vec<Polyline> {
    let sigma = graph.sigma;
    if !cfg.enabled || graph.patches.is_empty() || graph.point_normals.len() != points.len() {
        return Vec::new();
    }
    let suspect = suspect_patches(graph);
    let centres: Vec<[f64; 3]> = graph.patches.iter().map(|p| p.center).collect();
    let index = KdIndex::new(&centres);
    let mut in_context = vec![false; graph.patches.len()];
    let mut test: Vec<u32> = Vec::new();
    for (k, p) in graph.patches.iter().enumerate() {
        if suspect[k] {
            test.extend_from_slice(&p.points);
            // Neighbours of the test points lie within σ; patch points lie
            // within about σ of their centre.
            for (j, _) in index.within(&p.center, 3.0 * sigma) {
                in_context[j] = true;
            }
        }
    }
    let mut context: Vec<u32> = Vec::new();
    for (k, p) in graph.patches.iter().enumerate() {
        if in_context[k] {
            context.extend_from_slice(&p.points);
        }
    }
    test.sort_unstable();
    context.sort_unstable();
    let cand = border_candidates_among(points, &graph.point_normals, sigma, cfg, &test, &context);
    let onto_lsf = |p: [f64; 3]| -> [f64; 3] {
        match index.nearest(&p) {
            Some((k, _)) => {
                let (q, _) = graph.patches[k].project(p);
                // A far projection means the LSF is extrapolated beyond the
                // border; keep the plane-projected point then.
                if super::vec::dist(q, p) < 0.5 * sigma {
                    q
                } else {
                    p
                }
            }
            None => p,
        }
    };
    lines_from_candidates(&cand, sigma, fcfg, &onto_lsf)
}

/// Traces candidates into border lines; `onto` moves line points onto the
/// surface before the spline.
fn lines_from_candidates(
    cand: &[BorderCandidate],
    sigma: f64,
    fcfg: &FeatureConfig,
    onto: &(dyn Fn([f64; 3]) -> [f64; 3] + Sync),
) -> Vec<Polyline> {
    let fp: Vec<FeaturePoint> = cand
        .iter()
        .map(|c| FeaturePoint {
            pos: c.pos,
            tangent: c.tangent,
        })
        .collect();
    let params = TraceParams {
        step: super::TRACE_STEP * sigma,
        radius: super::TRACE_RADIUS * sigma,
        fit_radius: super::FIT_RADIUS * sigma,
        cos_max: 0.0,
        follow_positions: true,
        min_points: fcfg.min_line_points,
    };
    let mut traced = trace(&fp, &params);
    super::corner::join_any(&mut traced, BORDER_JOIN * sigma);
    traced
        .into_iter()
        .map(|t| {
            let knots: Vec<[f64; 3]> = t.points.iter().map(|&p| onto(p)).collect();
            Polyline {
                kind: LineKind::Border,
                points: hermite_upsample(&knots, t.closed, fcfg.upsample_step * sigma),
                closed: t.closed,
            }
        })
        .collect()
}
