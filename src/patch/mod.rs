//! The patch graph of one in-memory tile (paper §3.1–§3.3).
//!
//! Owns: patches (centre, local frame, quadratic local surface function),
//! their topology graph, the noise estimate, segmentation and the global
//! optimisation. Input is a slice of points in a tile-local frame; this
//! module knows nothing of files, tiles or threads beyond rayon.
//!
//! The types below are the contract the feature and mesh stages build on.
//!
//! Stages, each a pub function so it can be tested and timed alone:
//! [`init::init`] (§3.1), [`segment::segment`] (§3.2) and
//! [`optimize::optimize`] (§3.3); [`build`] runs all three.
//! [`render::render_patches`] turns a graph into a picture.

pub mod fit;
mod grid;
pub use grid::world_phase;
pub mod init;
pub mod optimize;
pub mod outliers;
pub mod ransac;
pub mod render;
pub mod segment;

use std::time::Instant;

use crate::config::Config;
use crate::progress::Progress;

/// Errors building a patch graph. Variants carry the offending values.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PatchError {
    #[error("too few points for a patch graph: {got} (need at least {need})")]
    TooFewPoints { got: usize, need: usize },
    #[error("too many points for one tile: {got} (at most 4294967295)")]
    TooManyPoints { got: usize },
    #[error("point {index} is not finite: {point:?}")]
    NonFinite { index: usize, point: [f64; 3] },
    #[error(
        "cannot derive sigma: all {samples} sampled points coincide with their neighbours; \
         set patch.sigma"
    )]
    DegenerateSpacing { samples: usize },
    #[error("patch.sigma = {sigma} is unusable for these coordinates (must be positive and not vanishingly small against the extent)")]
    BadSigma { sigma: f64 },
}

/// What [`build`] did, for reports and benchmarks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PatchStats {
    pub points: usize,
    /// Patch spacing σ used.
    pub sigma: f64,
    /// Median nearest-neighbour spacing when σ was `auto`.
    pub median_spacing: Option<f64>,
    /// Global noise level σ_noise.
    pub noise: f64,
    /// Patches after initialisation.
    pub initial_patches: usize,
    /// Patches in the final graph.
    pub patches: usize,
    /// Topology edges after initialisation.
    pub initial_edges: usize,
    /// Facing pairs at initialisation (the two faces of walls thinner
    /// than σ) and their median distance; see [`init::thin_walls`].
    pub facing_pairs: usize,
    pub facing_gap: Option<f64>,
    /// Topology edges in the final graph.
    pub edges: usize,
    /// Patches that segmentation split.
    pub split_patches: usize,
    /// Sub-patches created by those splits.
    pub sub_patches: usize,
    /// Patches tested by RANSAC (residual criterion met).
    pub split_candidates: usize,
    /// Edges removed between sub-patches of one split, and edges from a
    /// sub-patch to neighbours its primitive does not explain.
    pub edges_removed_split: usize,
    /// Edges removed by the normal test at the consistency points.
    pub edges_removed_normal: usize,
    pub init_seconds: f64,
    pub segment_seconds: f64,
    pub optimize_seconds: f64,
    /// Energy before the first and after every optimisation iteration
    /// (`energy[0]` is the start); never increasing.
    pub energy: Vec<f64>,
    /// Optimisation iterations run.
    pub iterations: usize,
    /// RMS consistency gap |p_j − p_k| over the edges before and after the
    /// optimisation.
    pub gap_before: f64,
    pub gap_after: f64,
}

/// Builds the patch graph of one tile: [`init::init`] (§3.1), then
/// segmentation (§3.2) and optimisation (§3.3). `points` are in a
/// tile-local frame whose origin sits at `frame_origin` in the world (see
/// [`PatchGraph::frame_origin`]; `[0.0; 3]` for points that are not part of
/// a larger whole); `seed` seeds every random choice together with the patch
/// id. The result depends only on (points, frame_origin, cfg, seed), not on
/// the thread count.
pub fn build(
    points: &[[f64; 3]],
    frame_origin: [f64; 3],
    cfg: &Config,
    seed: u64,
    progress: &dyn Progress,
) -> Result<(PatchGraph, PatchStats), PatchError> {
    let t = Instant::now();
    let (mut graph, init) = init::init(points, frame_origin, cfg, progress)?;
    let init_seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let seg = segment::segment(&mut graph, points, cfg, seed, progress);
    let segment_seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let opt = optimize::optimize(&mut graph, points, cfg, progress);
    let optimize_seconds = t.elapsed().as_secs_f64();
    let stats = PatchStats {
        points: points.len(),
        sigma: init.sigma,
        median_spacing: init.median_spacing,
        noise: init.noise,
        initial_patches: init.patches,
        patches: graph.patches.len(),
        initial_edges: init.edges,
        facing_pairs: init.facing_pairs,
        facing_gap: init.facing_gap,
        edges: graph.adjacency.iter().map(|l| l.len()).sum::<usize>() / 2,
        split_candidates: seg.candidates,
        split_patches: seg.split_patches,
        sub_patches: seg.sub_patches,
        edges_removed_split: seg.edges_removed_split,
        edges_removed_normal: seg.edges_removed_normal,
        init_seconds,
        segment_seconds,
        optimize_seconds,
        energy: opt.energy,
        iterations: opt.iterations,
        gap_before: opt.gap_before,
        gap_after: opt.gap_after,
    };
    Ok((graph, stats))
}

/// Orthonormal right-handed local frame of a patch (u × v = n); frame
/// normals are oriented consistently across the topology graph: T(x) = ((x−o)·u, (x−o)·v, (x−o)·n).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub origin: [f64; 3],
    pub u: [f64; 3],
    pub v: [f64; 3],
    pub n: [f64; 3],
}

impl Frame {
    /// World (tile-local) point to (u, v, n).
    pub fn to_local(&self, p: [f64; 3]) -> [f64; 3] {
        let d = [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ];
        [dot(d, self.u), dot(d, self.v), dot(d, self.n)]
    }

    /// (u, v, n) back to world.
    pub fn to_world(&self, l: [f64; 3]) -> [f64; 3] {
        let mut p = self.origin;
        for i in 0..3 {
            p[i] += l[0] * self.u[i] + l[1] * self.v[i] + l[2] * self.n[i];
        }
        p
    }

    /// A frame-local direction back to world.
    pub fn dir_to_world(&self, l: [f64; 3]) -> [f64; 3] {
        let mut p = [0.0; 3];
        for i in 0..3 {
            p[i] = l[0] * self.u[i] + l[1] * self.v[i] + l[2] * self.n[i];
        }
        p
    }
}

/// Quadratic local surface function n = f(u, v) = Σ c_i b_i(u, v) over the
/// basis 1, u, v, uv, u², v².
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Lsf {
    pub c: [f64; 6],
}

impl Lsf {
    /// The six basis values at (u, v).
    #[inline]
    pub fn basis(u: f64, v: f64) -> [f64; 6] {
        [1.0, u, v, u * v, u * u, v * v]
    }

    #[inline]
    pub fn eval(&self, u: f64, v: f64) -> f64 {
        let b = Lsf::basis(u, v);
        (0..6).map(|i| self.c[i] * b[i]).sum()
    }

    /// (f_u, f_v).
    #[inline]
    pub fn gradient(&self, u: f64, v: f64) -> [f64; 2] {
        let c = &self.c;
        [
            c[1] + c[3] * v + 2.0 * c[4] * u,
            c[2] + c[3] * u + 2.0 * c[5] * v,
        ]
    }

    /// Unit normal in frame coordinates: (−f_u, −f_v, 1)/|…|.
    #[inline]
    pub fn normal_local(&self, u: f64, v: f64) -> [f64; 3] {
        let [fu, fv] = self.gradient(u, v);
        let l = (fu * fu + fv * fv + 1.0).sqrt();
        [-fu / l, -fv / l, 1.0 / l]
    }
}

/// Which primitive a sub-patch came from, if it was split by RANSAC.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Primitive {
    Plane,
    Cylinder { radius: f64 },
    Sphere { radius: f64 },
}

/// One node of the patch graph.
#[derive(Clone, Debug)]
pub struct Patch {
    /// Centre in tile-local coordinates (the downsampled point, or for a
    /// sub-patch the centroid of its points).
    pub center: [f64; 3],
    pub frame: Frame,
    pub lsf: Lsf,
    /// Indices of the points assigned to this patch.
    pub points: Vec<u32>,
    /// Residual deviation of the LSF over its points, σ_noise,patch =
    /// sqrt(SSR / (n − p)) with p the fitted basis functions (the unbiased
    /// estimate; the plain RMS when n ≤ p).
    pub residual: f64,
    /// Kurtosis m₄/m₂² of the same residuals: about 3 for one layer of
    /// Gaussian noise, lower for points spread over two layers (two layers
    /// ±h with noise s: (3s⁴ + 6s²h² + h⁴)/(s² + h²)², 2.4 at h = 1.1 s),
    /// which a residual alone cannot tell from a noisier layer. 3 where
    /// unknown.
    pub kurtosis: f64,
    /// Index in the initial graph (after [`init::init`]) of the patch this
    /// one comes from: its own initial index if it was not split, the
    /// parent's for a sub-patch. Segmentation renumbers patches, so this is
    /// the stable id (it also seeds the patch's RANSAC).
    pub origin_patch: u32,
    /// Set when the patch is a RANSAC sub-patch.
    pub primitive: Option<Primitive>,
}

impl Patch {
    /// Projects `p` onto the LSF along the frame normal: (surface point,
    /// unit normal), both in tile-local coordinates.
    pub fn project(&self, p: [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let l = self.frame.to_local(p);
        let h = self.lsf.eval(l[0], l[1]);
        let q = self.frame.to_world([l[0], l[1], h]);
        let n = self.frame.dir_to_world(self.lsf.normal_local(l[0], l[1]));
        (q, n)
    }
}

/// The patch graph of one tile.
#[derive(Clone, Debug)]
pub struct PatchGraph {
    /// Patch spacing σ used to build the graph.
    pub sigma: f64,
    /// Global noise level σ_noise.
    pub noise: f64,
    pub patches: Vec<Patch>,
    /// Sorted neighbour lists (topology graph), symmetric.
    pub adjacency: Vec<Vec<u32>>,
    /// PCA normal per input point, oriented to agree with the frame normal
    /// of the patch the point was first assigned to.
    pub point_normals: Vec<[f64; 3]>,
    /// World position of the local frame's origin. The grids that decide
    /// something (point normals here, the border test's subsample in
    /// [`crate::feature`]) put their cells at world multiples of their size
    /// ([`world_phase`]), so a tile and the untiled run see the same cells.
    pub frame_origin: [f64; 3],
}

impl PatchGraph {
    /// True if patches a and b share a topology edge.
    pub fn connected(&self, a: u32, b: u32) -> bool {
        self.adjacency[a as usize].binary_search(&b).is_ok()
    }
}

#[inline]
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
