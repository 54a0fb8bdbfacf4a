//! Feature-line recall and precision, defined exactly as the independent
//! judge (`eval/score.py`, `feature_metrics`) defines them, so the project's
//! tests measure what the judge measures without needing Python.
//!
//! Both segment sets are sampled at `spacing` (the judge uses 0.05 % of the
//! bbox diagonal): a segment of length L gets n = max(1, ⌈L/spacing⌉) samples
//! at the centres of n equal pieces, each weighted L/n. Recall is the
//! length-weighted fraction of ground-truth samples within τ of an output
//! segment; precision the same from the output side. Distances are exact
//! point-to-segment distances to the segments of the 6 nearest samples, as in
//! the judge.

use crate::geom::Polyline;
use crate::spatial::KdIndex;

use super::vec::{add, dist, point_segment_dist, positive, scale, sub};

/// A line segment.
pub type Segment = [[f64; 3]; 2];

/// Recall and precision at one τ, plus the lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureScore {
    /// `None` when the ground truth has no length.
    pub recall: Option<f64>,
    /// `None` when the output has no length.
    pub precision: Option<f64>,
    pub gt_length: f64,
    pub out_length: f64,
}

/// The segments of polylines (closing segment included for closed ones).
pub fn polyline_segments<'a>(lines: impl IntoIterator<Item = &'a Polyline>) -> Vec<Segment> {
    let mut out = Vec::new();
    for l in lines {
        for w in l.points.windows(2) {
            out.push([w[0], w[1]]);
        }
        if l.closed && l.points.len() > 2 {
            out.push([l.points[l.points.len() - 1], l.points[0]]);
        }
    }
    out
}

/// Samples (point, weight, segment) of a segment set.
fn sample(segs: &[Segment], spacing: f64) -> Vec<([f64; 3], f64, usize)> {
    let mut out = Vec::new();
    for (k, s) in segs.iter().enumerate() {
        let l = dist(s[0], s[1]);
        let n = ((l / spacing).ceil() as usize).max(1);
        let d = sub(s[1], s[0]);
        for j in 0..n {
            let t = (j as f64 + 0.5) / n as f64;
            out.push((add(s[0], scale(d, t)), l / n as f64, k));
        }
    }
    out
}

/// Nearest-segment distance queries through sampled segment points.
struct SegmentDistance<'a> {
    segs: &'a [Segment],
    seg_of: Vec<usize>,
    index: KdIndex,
}

impl<'a> SegmentDistance<'a> {
    fn new(segs: &'a [Segment], spacing: f64) -> Self {
        let s = sample(segs, spacing);
        let pts: Vec<[f64; 3]> = s.iter().map(|x| x.0).collect();
        SegmentDistance {
            segs,
            seg_of: s.iter().map(|x| x.2).collect(),
            index: KdIndex::new(&pts),
        }
    }

    fn query(&self, q: [f64; 3]) -> f64 {
        self.index
            .nearest_k(&q, 6)
            .into_iter()
            .map(|(i, _)| {
                let s = self.segs[self.seg_of[i]];
                point_segment_dist(q, s[0], s[1])
            })
            .fold(f64::INFINITY, f64::min)
    }
}

/// Length-weighted feature recall and precision at threshold `tau`.
pub fn feature_score(gt: &[Segment], out: &[Segment], tau: f64, spacing: f64) -> FeatureScore {
    let len = |s: &[Segment]| s.iter().map(|x| dist(x[0], x[1])).sum::<f64>();
    let frac = |from: &[Segment], to: &[Segment]| -> Option<f64> {
        let samples = sample(from, spacing);
        let total: f64 = samples.iter().map(|x| x.1).sum();
        if samples.is_empty() || !positive(total) {
            return None;
        }
        if to.is_empty() {
            return Some(0.0);
        }
        let sd = SegmentDistance::new(to, spacing);
        let hit: f64 = samples
            .iter()
            .filter(|x| sd.query(x.0) <= tau)
            .map(|x| x.1)
            .sum();
        Some(hit / total)
    };
    FeatureScore {
        recall: frac(gt, out),
        precision: frac(out, gt),
        gt_length: len(gt),
        out_length: len(out),
    }
}

/// Largest distance from any point of `line` to the segment `a`–`b`.
pub fn hausdorff_to_segment(line: &[[f64; 3]], a: [f64; 3], b: [f64; 3]) -> f64 {
    line.iter()
        .map(|&p| point_segment_dist(p, a, b))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_copy_scores_by_threshold() {
        let gt = vec![[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]];
        let out = vec![[[0.0, 0.01, 0.0], [0.5, 0.01, 0.0]]];
        let s = feature_score(&gt, &out, 0.02, 0.001);
        // GT points up to x = 0.5 + √(0.02² − 0.01²) are within τ.
        let expect = 0.5 + (0.02f64.powi(2) - 0.01f64.powi(2)).sqrt();
        assert!((s.recall.unwrap() - expect).abs() < 2e-3);
        assert_eq!(s.precision, Some(1.0));
        let s = feature_score(&gt, &out, 0.005, 0.001);
        assert_eq!(s.recall, Some(0.0));
        assert_eq!(s.precision, Some(0.0));
        assert_eq!(feature_score(&gt, &[], 0.1, 0.001).precision, None);
    }
}
