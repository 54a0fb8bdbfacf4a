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
    if points.is_empty() || normals.len() != points.len() || !positive(sigma) || cfg.cones < 3 {
        return Vec::new();
    }
    let reps = grid_subsample(points, cfg.test_spacing * sigma);
    let rp: Vec<[f64; 3]> = reps.iter().map(|&i| points[i as usize]).collect();
    let index = KdIndex::new(&rp);
    let cones = cfg.cones;
    let width = std::f64::consts::TAU / cones as f64;
    let cand: Vec<Option<BorderCandidate>> = reps
        .par_iter()
        .enumerate()
        .map(|(k, &i)| {
            let p = rp[k];
            let n = normalize(normals[i as usize])?;
            let u = orthogonal(n);
            let v = cross(n, u);
            let mut filled = 0u64;
            let mut centroid = [0.0; 3];
            let nb = index.within(&p, sigma);
            for &(j, _) in &nb {
                centroid = add(centroid, rp[j]);
                if j == k {
                    continue;
                }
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
/// upsampled as Hermite splines.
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
    trace(&fp, &params)
        .into_iter()
        .map(|t| Polyline {
            kind: LineKind::Border,
            points: hermite_upsample(&t.points, t.closed, fcfg.upsample_step * sigma),
            closed: t.closed,
        })
        .collect()
}
