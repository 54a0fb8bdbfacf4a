//! Creases, corners and borders from the patch graph (paper §3.4, §3.5).
//!
//! Owns: crease feature points from unconnected patch pairs ([`crease`]),
//! border candidates from the cone test ([`border`]), growing feature points
//! into polylines (`lines`), merging line ends into corners (`corner`),
//! crease ends that run into an open border made corners on it
//! (`junction`), the
//! Hermite-spline representation and upsampling ([`spline`]), and the judge's
//! feature recall/precision metric ([`metric`]) used by the tests and reports.
//!
//! Does not own: the patch graph itself (`patch`), file formats (`io`), or
//! snapping mesh vertices to the lines (`mesh`). Works on one in-memory tile
//! in tile-local coordinates; parallel parts use rayon and collect in order,
//! so the output does not depend on the thread count.

pub mod border;
mod corner;
pub mod crease;
mod junction;
mod lines;
pub mod metric;
pub mod spline;
mod vec;

pub use border::{border_candidates, borders, borders_in_graph, BorderCandidate};
pub use crease::crease_points;
pub use lines::FeaturePoint;
pub use metric::{feature_score, polyline_segments, FeatureScore, Segment};
pub use spline::hermite_upsample;

use crate::config::{BorderConfig, FeatureConfig};
use crate::geom::{FeatureSet, LineKind, Polyline};
use crate::patch::PatchGraph;

use lines::{trace, TraceParams, Traced};
use vec::point_segment_dist;

/// Line points are placed this many σ apart before upsampling.
pub const TRACE_STEP: f64 = 0.5;

/// Radius (in σ) of the ball in which the tracer averages and consumes
/// feature points; parallel duplicates closer than this merge into one line.
pub const TRACE_RADIUS: f64 = 0.6;

/// Traced lines of at most this many points (4σ at the default step) are
/// dropped when they run beside a longer line within the pair distance.
const SHORT_LINE_POINTS: usize = 8;

/// Taubin smoothing passes over traced crease points.
pub const SMOOTH_PASSES: usize = 10;

/// Radius (in σ) of the ball whose feature points place a line point.
pub const FIT_RADIUS: f64 = 1.0;

/// A traced line is a duplicate when this fraction of its points lies within
/// the trace radius of a longer line.
const COVERED_FRACTION: f64 = 0.8;

/// Crease lines and corners of a patch graph. `points` are the tile points the
/// graph was built from (patch point indices refer to them).
pub fn creases(graph: &PatchGraph, points: &[[f64; 3]], cfg: &FeatureConfig) -> FeatureSet {
    let sigma = graph.sigma;
    let fp = crease_points(graph, points, cfg);
    let cos_max = cfg.max_tangent_angle.to_radians().cos();
    let params = TraceParams {
        step: TRACE_STEP * sigma,
        radius: TRACE_RADIUS * sigma,
        fit_radius: FIT_RADIUS * sigma,
        cos_max,
        follow_positions: false,
        min_points: cfg.min_line_points,
    };
    let mut traced = trace(&fp, &params);
    drop_covered(&mut traced, params.radius, usize::MAX);
    // Short stubs beside a longer line come from pairs with poor fits; no
    // real crease closer than the pair distance can be resolved anyway.
    drop_covered(&mut traced, cfg.pair_distance * sigma, SHORT_LINE_POINTS);
    for t in traced.iter_mut() {
        lines::smooth(&mut t.points, t.closed, SMOOTH_PASSES);
    }
    // The paper prunes lines of ≤ min_line_points feature points; its points
    // come one per patch pair, about σ apart, while traced points are
    // TRACE_STEP·σ apart, so the rule is applied as a length.
    let corners = corner::merge_corners(
        &mut traced,
        cfg.corner_merge * sigma,
        cos_max,
        params.step,
        cfg.min_line_points as f64 * sigma,
    );
    let lines = traced
        .into_iter()
        .map(|t| Polyline {
            kind: LineKind::Crease,
            points: hermite_upsample(&t.points, t.closed, cfg.upsample_step * sigma),
            closed: t.closed,
        })
        .collect();
    FeatureSet { lines, corners }
}

/// Creases, corners and (if enabled) borders of one tile. Border points are
/// moved onto the LSF of their nearest patch.
pub fn extract(
    graph: &PatchGraph,
    points: &[[f64; 3]],
    fcfg: &FeatureConfig,
    bcfg: &BorderConfig,
) -> FeatureSet {
    let mut fs = creases(graph, points, fcfg);
    fs.lines
        .extend(border::borders_in_graph(graph, points, bcfg, fcfg));
    junction::attach_crease_ends(
        &mut fs.lines,
        &mut fs.corners,
        fcfg.corner_merge * graph.sigma,
        fcfg.upsample_step * graph.sigma,
    );
    fs
}

/// Removes lines that mostly run inside the tube of a longer line (parallel
/// duplicates the tracer's consumption did not catch, e.g. a seed that lay
/// just outside the tube).
/// Only lines of at most `max_points` points are candidates for removal.
fn drop_covered(lines: &mut Vec<Traced>, radius: f64, max_points: usize) {
    let mut order: Vec<usize> = (0..lines.len()).collect();
    order.sort_by(|&a, &b| {
        lines[b]
            .points
            .len()
            .cmp(&lines[a].points.len())
            .then(a.cmp(&b))
    });
    let mut keep = vec![true; lines.len()];
    for (rank, &i) in order.iter().enumerate() {
        if lines[i].points.len() > max_points {
            continue;
        }
        let longer: Vec<usize> = order[..rank].iter().copied().filter(|&j| keep[j]).collect();
        let near = lines[i]
            .points
            .iter()
            .filter(|&&p| {
                longer.iter().any(|&j| {
                    lines[j]
                        .points
                        .windows(2)
                        .any(|w| point_segment_dist(p, w[0], w[1]) < radius)
                })
            })
            .count();
        if near as f64 >= COVERED_FRACTION * lines[i].points.len() as f64 {
            keep[i] = false;
        }
    }
    let mut k = keep.into_iter();
    lines.retain(|_| k.next().unwrap_or(true));
}
