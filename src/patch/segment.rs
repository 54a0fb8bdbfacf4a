//! Segmentation (§3.2): patches whose residual says they straddle a crease
//! are split by RANSAC into plane, cylinder and sphere sub-patches, and the
//! topology graph loses the edges that cross creases.
//!
//! Split criterion. The paper splits when σ_noise,patch > 2·σ_noise. A
//! quadratic absorbs much of a crease, though: across a 90° edge the best
//! quadratic leaves an RMS of only ~0.07 × the patch radius, which at 0.2 %
//! noise and a useful σ is below the noise itself. So a patch is also a
//! candidate when its residual is *statistically* too large: under pure
//! Gaussian noise SSR/σ_noise² ~ χ²(ν), and a z-score
//! (SSR/σ_noise² − ν)/√(2ν) above `segment.split_z` is very unlikely. The
//! same z-test is also applied to a quadratic over the patch and its
//! neighbours in the patch's frame: at 10σ_noise patch spacing a 45° crease
//! bends a single patch's best quadratic by only ~0.2σ_noise, but the
//! three-times wider union by ~0.5σ_noise, over ~7 times the points. A
//! candidate is split only if RANSAC finds at least two primitives that
//! each own a meaningful share of its points and together explain them
//! better than the LSF did (truncated squared loss), so false candidates on smooth surfaces stay
//! whole, and so do surfaces that fit no primitive.
//!
//! Edges. Sub-patches of one split are never connected. An edge from a
//! sub-patch to a neighbour is kept only if the sub-patch's primitive
//! explains at least half of the neighbour's points (and, for two split
//! patches, vice versa): the union of a patch and its neighbours was
//! segmented together, so its primitives say which neighbours lie on which
//! side of the crease. Finally every edge whose LSF normals at the
//! consistency points (the midpoint of the centres projected onto the one
//! LSF, then onto the other) have |n_a·n_b| < `segment.normal_dot` is
//! removed, unless the two frame normals agree to that level (a patch with
//! few points can extrapolate its quadratic wildly to the consistency point;
//! its PCA or primitive frame cannot). |dot| is used so the test does not
//! depend on frame orientation.

use rand::rngs::StdRng;
use rand::SeedableRng;
use rayon::prelude::*;

use super::fit::{fit_lsf, frame_from_normal, LsfFit};
use super::init::{centroid, NOISE_FLOOR};
use super::ransac::{detect, msac_loss, RansacParams, Shape};
use super::{dot, Patch, PatchGraph};
use crate::config::Config;
use crate::progress::Progress;

/// A sub-patch needs at least this many of the parent's points.
pub const MIN_SUB_POINTS: usize = 6;

/// A patch whose own z-score exceeds this fraction of `split_z` (0: any
/// residual above the noise level) but not `split_z` itself becomes a
/// candidate if the quadratic over it and its neighbours has z > `split_z`.
/// On the 500 k-point block this raised the split share of 45° crease
/// patches from 5/17 to 9/17 and of 90° ones from 81/95 to 90/95, with no
/// patch farther than 1.5σ from a crease split.
pub const UNION_OWN_Z: f64 = 0.0;

/// Fewest points a patch needs to be tested at all.
pub const MIN_CANDIDATE_POINTS: usize = 12;

/// Cylinders and spheres must have radii in this range (multiples of σ):
/// thinner than a quarter patch is noise, and above 1000σ the primitive is
/// a plane at patch scale.
pub const RADIUS_RANGE: (f64, f64) = (0.25, 1000.0);

/// Most primitives per candidate.
pub const MAX_SHAPES: usize = 4;

/// An edge from a sub-patch survives if its primitive explains at least
/// this fraction of the neighbour's points.
pub const EXPLAIN_FRACTION: f64 = 0.5;

/// RANSAC refits use inliers whose point normals are within 30° of the primitive's.
pub const MIN_NORMAL_DOT: f64 = 0.866;

/// Cylinder and sphere inliers need point normals within 20° of the
/// primitive's (see [`RansacParams::curved_normal_dot`]).
pub const CURVED_NORMAL_DOT: f64 = 0.94;

/// What segmentation did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SegmentStats {
    pub candidates: usize,
    /// Indices (in the input graph) of the patches RANSAC tried to split.
    pub candidate_ids: Vec<u32>,
    pub split_patches: usize,
    pub sub_patches: usize,
    pub edges_removed_split: usize,
    pub edges_removed_normal: usize,
}

/// The RNG of one patch: a pure function of (seed, patch id), so results do
/// not depend on which thread handles which patch.
pub fn patch_rng(seed: u64, patch: u32) -> StdRng {
    StdRng::seed_from_u64(splitmix(
        splitmix(seed) ^ (patch as u64).wrapping_add(0x5851_f42d_4c95_7f2d),
    ))
}

fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// True when a patch's own fit says it likely straddles a crease (see the
/// module doc): residual ratio above `split_ratio`, or χ² z-score above
/// `split_z`.
pub fn is_candidate(fit: &LsfFit, noise: f64, cfg: &Config) -> bool {
    if fit.count < MIN_CANDIDATE_POINTS || fit.dof() == 0 || noise <= 0.0 {
        return false;
    }
    fit.sigma() / noise > cfg.segment.split_ratio || z_score(fit, noise) > cfg.segment.split_z
}

/// χ² z-score of a fit's residual against the noise level:
/// (SSR/σ_noise² − ν)/√(2ν); ~N(0, 1) for a smooth surface with Gaussian
/// noise. −∞ when there is nothing to test.
pub fn z_score(fit: &LsfFit, noise: f64) -> f64 {
    if fit.count < MIN_CANDIDATE_POINTS || fit.dof() == 0 || noise <= 0.0 {
        return f64::NEG_INFINITY;
    }
    let nu = fit.dof() as f64;
    (fit.ssr / (noise * noise) - nu) / (2.0 * nu).sqrt()
}

/// The patch's points and its topological neighbours' points, sorted.
fn union_points(graph: &PatchGraph, k: usize) -> Vec<u32> {
    let mut u: Vec<u32> = graph.patches[k].points.clone();
    for &j in &graph.adjacency[k] {
        u.extend_from_slice(&graph.patches[j as usize].points);
    }
    u.sort_unstable();
    u.dedup();
    u
}

/// One split: the primitives with the parent's points each owns.
struct Split {
    parts: Vec<(Shape, Vec<u32>)>,
}

/// Splits one candidate patch, or `None` to keep it whole.
fn split_patch(
    graph: &PatchGraph,
    points: &[[f64; 3]],
    k: usize,
    params: &RansacParams,
    cfg: &Config,
    seed: u64,
) -> Option<Split> {
    let own = &graph.patches[k].points;
    let cand = union_points(graph, k);
    let mut rng = patch_rng(seed, graph.patches[k].origin_patch);
    let params = RansacParams {
        min_points: params
            .min_points
            .max((cfg.segment.min_support * cand.len() as f64).ceil() as usize),
        ..*params
    };
    let mut shapes: Vec<Shape> = detect(points, &graph.point_normals, &cand, &params, &mut rng)
        .into_iter()
        .map(|(s, _)| s)
        .collect();
    // Greedy extraction prefers one shape covering everything: at a shallow
    // crease a cylinder of radius ~3σ rounds the edge off within the inlier
    // threshold and beats either face's plane. When the first primitive is
    // curved, also try planes only and keep the explanation with the lower
    // truncated loss over the candidate points (plus a BIC-like 6·ln(n)·σ²
    // per primitive), which the exact planes of a crease win and a real
    // cylinder keeps.
    if shapes
        .first()
        .is_some_and(|s| !matches!(s, Shape::Plane { .. }))
    {
        let planes: Vec<Shape> = detect(
            points,
            &graph.point_normals,
            &cand,
            &RansacParams {
                planes_only: true,
                ..params
            },
            &mut rng,
        )
        .into_iter()
        .map(|(s, _)| s)
        .collect();
        let pen =
            6.0 * (cand.len() as f64).ln() * (params.threshold / cfg.segment.inlier_factor).powi(2);
        let cost =
            |sh: &[Shape]| msac_loss(points, &cand, sh, params.threshold) + pen * sh.len() as f64;
        if planes.len() >= 2 && cost(&planes) < cost(&shapes) {
            shapes = planes;
        }
    }
    if shapes.len() < 2 {
        return None;
    }
    // Own points to their nearest primitive; drop primitives that own too
    // little and reassign until stable.
    let min_own = MIN_SUB_POINTS.max((cfg.segment.min_support * own.len() as f64).ceil() as usize);
    let mut alive: Vec<bool> = vec![true; shapes.len()];
    loop {
        let mut owned: Vec<Vec<u32>> = vec![Vec::new(); shapes.len()];
        let mut ss = 0.0;
        for &i in own {
            let p = points[i as usize];
            let (s, d) = shapes
                .iter()
                .enumerate()
                .filter(|(s, _)| alive[*s])
                .map(|(s, sh)| (s, sh.distance(p)))
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            owned[s].push(i);
            ss += (d * d).min(params.threshold * params.threshold);
        }
        let weakest = (0..shapes.len())
            .filter(|&s| alive[s])
            .min_by_key(|&s| (owned[s].len(), s))?;
        if owned[weakest].len() < min_own {
            alive[weakest] = false;
            if alive.iter().filter(|&&a| a).count() < 2 {
                return None;
            }
            continue;
        }
        // The primitives must explain the patch better than its LSF, both
        // scored with the truncated (MSAC) loss min(d², thr²) so points no
        // primitive claims, like a corner's sliver of a third face, count
        // as outliers instead of swamping the comparison.
        let thr2 = params.threshold * params.threshold;
        let patch = &graph.patches[k];
        let lsf_loss: f64 = own
            .iter()
            .map(|&i| {
                let l = patch.frame.to_local(points[i as usize]);
                (patch.lsf.eval(l[0], l[1]) - l[2]).powi(2).min(thr2)
            })
            .sum();
        if ss >= lsf_loss {
            return None;
        }
        let parts = shapes
            .into_iter()
            .zip(owned)
            .zip(alive)
            .filter(|((_, o), a)| *a && !o.is_empty())
            .map(|((s, o), _)| (s, o))
            .collect();
        return Some(Split { parts });
    }
}

/// Segments the graph in place (§3.2). `seed` is combined with each
/// patch's original id for its RANSAC.
pub fn segment(
    graph: &mut PatchGraph,
    points: &[[f64; 3]],
    cfg: &Config,
    seed: u64,
    progress: &dyn Progress,
) -> SegmentStats {
    let n = graph.patches.len();
    progress.start("patch segment", Some(n as u64));
    let sigma = graph.sigma;
    let noise = graph.noise.max(NOISE_FLOOR * sigma);
    let thr = cfg.segment.inlier_factor * noise;
    let params = RansacParams {
        threshold: thr,
        iterations: cfg.segment.ransac_iterations,
        min_points: MIN_SUB_POINTS,
        min_radius: RADIUS_RANGE.0 * sigma,
        max_radius: RADIUS_RANGE.1 * sigma,
        max_shapes: MAX_SHAPES,
        min_normal_dot: MIN_NORMAL_DOT,
        curved_normal_dot: CURVED_NORMAL_DOT,
        planes_only: false,
    };
    let g: &PatchGraph = graph;
    let flags: Vec<bool> = (0..n)
        .into_par_iter()
        .map(|k| {
            let p = &g.patches[k];
            let own = fit_lsf(&p.frame, points, &p.points, sigma);
            if is_candidate(&own, noise, cfg) {
                return true;
            }
            // Weaker own evidence is confirmed at the neighbourhood scale: a
            // crease that one patch's quadratic mostly absorbs still bends
            // the quadratic of the union. (The union test alone also fires
            // on every patch merely next to a crease.)
            if z_score(&own, noise) <= UNION_OWN_Z * cfg.segment.split_z {
                return false;
            }
            let union = union_points(g, k);
            let wide = fit_lsf(&p.frame, points, &union, sigma);
            z_score(&wide, noise) > cfg.segment.split_z
        })
        .collect();
    let candidates: Vec<usize> = (0..n).filter(|&k| flags[k]).collect();
    let splits: Vec<Option<Split>> = candidates
        .par_iter()
        .map(|&k| {
            let r = split_patch(g, points, k, &params, cfg, seed);
            progress.advance(1);
            r
        })
        .collect();
    let mut split_of: Vec<Option<Split>> = (0..n).map(|_| None).collect();
    for (&k, s) in candidates.iter().zip(splits) {
        split_of[k] = s;
    }

    // New patch list: each old patch in order becomes itself or its parts.
    let mut new_ids: Vec<Vec<u32>> = Vec::with_capacity(n);
    let mut shape_of: Vec<Option<Shape>> = Vec::new();
    let mut patches: Vec<Patch> = Vec::with_capacity(n);
    let mut stats = SegmentStats {
        candidates: candidates.len(),
        candidate_ids: candidates.iter().map(|&k| k as u32).collect(),
        ..SegmentStats::default()
    };
    let old = std::mem::take(&mut graph.patches);
    let built: Vec<Vec<(Patch, Option<Shape>)>> = old
        .into_par_iter()
        .zip(split_of.into_par_iter())
        .map(|(p, s)| match s {
            None => vec![(p, None)],
            Some(split) => split
                .parts
                .into_iter()
                .map(|(shape, pts)| (sub_patch(&p, shape, pts, points, sigma), Some(shape)))
                .collect(),
        })
        .collect();
    for parts in built {
        if parts.len() > 1 {
            stats.split_patches += 1;
            stats.sub_patches += parts.len();
        }
        let mut ids = Vec::with_capacity(parts.len());
        for (p, s) in parts {
            ids.push(patches.len() as u32);
            patches.push(p);
            shape_of.push(s);
        }
        new_ids.push(ids);
    }

    // Inherit edges, filtered by primitive consistency.
    let explains = |s: usize, t: usize| -> bool {
        match &shape_of[s] {
            None => true,
            Some(sh) => {
                let pts = &patches[t].points;
                let inl = pts
                    .iter()
                    .filter(|&&i| sh.distance(points[i as usize]) <= thr)
                    .count();
                inl as f64 >= EXPLAIN_FRACTION * pts.len() as f64
            }
        }
    };
    let old_edges: Vec<(u32, u32)> = graph
        .adjacency
        .iter()
        .enumerate()
        .flat_map(|(a, l)| {
            l.iter()
                .filter(move |&&b| b as usize > a)
                .map(move |&b| (a as u32, b))
        })
        .collect();
    let inherited: Vec<Vec<(u32, u32)>> = old_edges
        .par_iter()
        .map(|&(a, b)| {
            let mut v = Vec::new();
            for &sa in &new_ids[a as usize] {
                for &sb in &new_ids[b as usize] {
                    if explains(sa as usize, sb as usize) && explains(sb as usize, sa as usize) {
                        v.push((sa, sb));
                    }
                }
            }
            v
        })
        .collect();
    let mut possible = 0usize;
    for (&(a, b), _) in old_edges.iter().zip(&inherited) {
        possible += new_ids[a as usize].len() * new_ids[b as usize].len();
    }
    // Pairs inside one split count as removed split edges too.
    for ids in &new_ids {
        possible += ids.len() * (ids.len() - 1) / 2;
    }
    let edges: Vec<(u32, u32)> = inherited.into_iter().flatten().collect();
    stats.edges_removed_split = possible - edges.len();

    // Normal test at the consistency points.
    let keep: Vec<bool> = edges
        .par_iter()
        .map(|&(a, b)| {
            let (pa, pb) = (&patches[a as usize], &patches[b as usize]);
            let t = cfg.segment.normal_dot;
            let lsf_ok = consistency_dot(pa, pb).abs() >= t && consistency_dot(pb, pa).abs() >= t;
            // A patch with few points can extrapolate its quadratic wildly
            // out to the consistency point; the frames (PCA or primitive)
            // are robust, so an edge whose frames agree is kept.
            lsf_ok || dot(pa.frame.n, pb.frame.n).abs() >= t
        })
        .collect();
    let mut adjacency: Vec<Vec<u32>> = vec![Vec::new(); patches.len()];
    for (&(a, b), &k) in edges.iter().zip(&keep) {
        if k {
            adjacency[a as usize].push(b);
            adjacency[b as usize].push(a);
        } else {
            stats.edges_removed_normal += 1;
        }
    }
    for l in &mut adjacency {
        l.sort_unstable();
        l.dedup();
    }
    graph.patches = patches;
    graph.adjacency = adjacency;
    progress.finish("patch segment");
    stats
}

/// n_a·n_b at the consistency points of the edge (a, b): the midpoint of
/// the centres projected onto LSF_a gives p_a and n_a; p_a projected onto
/// LSF_b gives n_b.
pub fn consistency_dot(a: &Patch, b: &Patch) -> f64 {
    let m = [
        0.5 * (a.center[0] + b.center[0]),
        0.5 * (a.center[1] + b.center[1]),
        0.5 * (a.center[2] + b.center[2]),
    ];
    let (pa, na) = a.project(m);
    let (_, nb) = b.project(pa);
    dot(na, nb)
}

/// A sub-patch of `parent` for one primitive: centre at the centroid of
/// its points, frame normal from the primitive there (oriented like the
/// parent's), LSF fitted to its points.
fn sub_patch(
    parent: &Patch,
    shape: Shape,
    pts: Vec<u32>,
    points: &[[f64; 3]],
    sigma: f64,
) -> Patch {
    let own: Vec<[f64; 3]> = pts.iter().map(|&i| points[i as usize]).collect();
    let c = centroid(&own).unwrap_or(parent.center);
    let mut n = shape.normal_at(c);
    if dot(n, parent.frame.n) < 0.0 {
        n = [-n[0], -n[1], -n[2]];
    }
    let frame = frame_from_normal(c, n, parent.frame.u);
    let fit = fit_lsf(&frame, points, &pts, sigma);
    Patch {
        center: c,
        frame,
        lsf: fit.lsf,
        points: pts,
        residual: fit.sigma(),
        kurtosis: fit.kurtosis,
        origin_patch: parent.origin_patch,
        primitive: Some(shape.primitive()),
    }
}
