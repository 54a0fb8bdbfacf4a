//! σ for `patch.sigma = "auto"` in the tiled path, by the in-memory rule.
//!
//! Owns: the choice of a probe window from the scan's density grid, the
//! streaming read that keeps the points inside it, and σ from those points
//! by [`crate::patch::init::choose_sigma_unordered`] (the rule the untiled
//! path uses, on the points in Morton order whatever order the files give:
//! `sigma_factor` × median nearest-neighbour spacing, raised by the noise
//! rule), and the noise level the tiles share, by the untiled path's
//! estimate (the initial patch fits at that σ), and with them the walls
//! thinner than σ and the creases shorter than the prune length, which may
//! make it choose a finer σ as the untiled path does
//! ([`crate::patch::init::thin_walls`],
//! [`crate::feature::scale::short_creases`]). Does not own any of the
//! rules.
//!
//! Why a window of full-density points and not the density grid alone: the
//! grid counts points per unit of XY area, so walls and overhangs read as
//! denser ground and a grid-based σ comes out about half the in-memory one
//! on a building scene; tiled and untiled runs of one input should fit
//! patches of the same size, and the standalone `plan` (as a cluster run
//! uses it) must agree with `reconstruct`. The window is a square around
//! the centre of the cell of median density, sized by the grid's estimate
//! to hold about [`PROBE_POINTS`] points: a spatially coherent sample, as
//! nearest-neighbour spacing needs. Cost: one more streaming pass over the
//! inputs that decodes but keeps at most [`PROBE_MAX_POINTS`] points.

use std::path::PathBuf;

use super::scan::DensityGrid;
use super::{Opener, TilingError};
use crate::config::{Config, Length};
use crate::io::{PointChunk, ReadOptions};
use crate::progress::Progress;

/// Points the probe window is sized for.
pub const PROBE_POINTS: f64 = 200_000.0;
/// Points kept at most (the grid's estimate assumes points uniform within
/// a cell, so the window may hold more than planned).
pub const PROBE_MAX_POINTS: usize = 800_000;
/// Fewer points than this and the probe gives up (σ from the grid).
const PROBE_MIN_POINTS: usize = 64;

/// The probe window `[x0, x1] × [y0, y1]`, or `None` for an empty grid.
pub fn probe_window(grid: &DensityGrid) -> Option<[f64; 4]> {
    // Among cells of equal count the one nearest the grid's centre, so a
    // uniform input is probed away from its edges.
    let centre2 = |k: usize| {
        let (i, j) = ((k % grid.nx) as i64, (k / grid.nx) as i64);
        let (di, dj) = (2 * i - grid.nx as i64 + 1, 2 * j - grid.ny as i64 + 1);
        di * di + dj * dj
    };
    let mut counts: Vec<u64> = grid.counts.iter().copied().filter(|&c| c > 0).collect();
    if counts.is_empty() {
        return None;
    }
    let mid = counts.len() / 2;
    let median = *counts.select_nth_unstable(mid).1;
    let k = (0..grid.counts.len())
        .filter(|&k| grid.counts[k] == median)
        .min_by_key(|&k| (centre2(k), k))?;
    let (i, j) = (k % grid.nx, k / grid.nx);
    let cx = grid.cell_min(0, i) + 0.5 * grid.cell;
    let cy = grid.cell_min(1, j) + 0.5 * grid.cell;
    let window = |h: f64| [cx - h, cx + h, cy - h, cy + h];
    let est = |h: f64| {
        let w = window(h);
        grid.estimate(w[0], w[1], w[2], w[3])
    };
    // Grow the half side by doubling until the estimate is reached or the
    // window covers the whole grid, then bisect down to the target.
    let span = grid.cell * grid.nx.max(grid.ny) as f64;
    let mut hi = 0.5 * grid.cell;
    while est(hi) < PROBE_POINTS && hi < span {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    if est(hi) > PROBE_POINTS {
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if est(mid) < PROBE_POINTS {
                lo = mid;
            } else {
                hi = mid;
            }
        }
    }
    Some(window(hi))
}

/// σ by the in-memory rule over the points of `paths` inside the probe
/// window of `grid`; `None` when the window holds too few points or the
/// rule finds no spacing (then the caller falls back to the grid rule).
pub fn probe_sigma(
    paths: &[PathBuf],
    open: Opener,
    opts: &ReadOptions,
    grid: &DensityGrid,
    cfg: &Config,
    progress: &dyn Progress,
) -> Result<Option<Probe>, TilingError> {
    let Some(w) = probe_window(grid) else {
        return Ok(None);
    };
    // Points go into a frame centred on the window so UTM-sized
    // coordinates keep their precision in the spacing.
    let (ox, oy) = (0.5 * (w[0] + w[1]), 0.5 * (w[2] + w[3]));
    let mut oz: Option<f64> = None;
    let mut kept: Vec<[f64; 3]> = Vec::new();
    let mut chunk = PointChunk::default();
    let chunk_points = cfg.input.chunk_points.max(1);
    progress.start("probe sigma", None);
    'files: for p in paths {
        let mut src = open(p, opts)?;
        while src.read_chunk(&mut chunk, chunk_points)? {
            for q in &chunk.xyz {
                if q[0] < w[0] || q[0] > w[1] || q[1] < w[2] || q[1] > w[3] {
                    continue;
                }
                let z0 = *oz.get_or_insert(q[2]);
                kept.push([q[0] - ox, q[1] - oy, q[2] - z0]);
                if kept.len() >= PROBE_MAX_POINTS {
                    break 'files;
                }
            }
            progress.advance(chunk.len() as u64);
        }
    }
    progress.finish("probe sigma");
    if kept.len() < PROBE_MIN_POINTS {
        return Ok(None);
    }
    // Whether the window holds every point the scan counted: then the
    // probe reads what the in-memory run reads, to the last line.
    let whole_input = kept.len() as u64 >= grid.counts.iter().sum::<u64>();
    // The in-memory rule drops isolated points before σ: so does the probe,
    // and it keeps the spacing it scaled by for the tiles to share.
    let (kept, iso) = crate::patch::outliers::drop_isolated(kept, cfg, None);
    let Ok((sigma, m)) = crate::patch::init::choose_sigma_unordered(&kept, cfg) else {
        return Ok(None);
    };
    // The noise level as the untiled run measures it (the initial patch
    // fits at this σ), for every tile to test against; with the whole
    // input inside the window it is the untiled run's own. Each tile's own
    // estimate differed from it by up to 1.3 % (room 2×2: 0.01924–0.01945
    // against 0.01920), and with it every split test, RANSAC band and
    // optimisation weight, differently on the two sides of a seam.
    let z0 = oz.unwrap_or(0.0);
    let initial = |sigma: f64| {
        let mut at = cfg.clone();
        at.patch.sigma = Length::Value(sigma);
        crate::patch::init::init(&kept, [ox, oy, z0], &at, progress)
            .ok()
            .map(|(_, st)| st)
    };
    let read_noise = |st: &Option<crate::patch::init::InitStats>| match cfg.patch.noise {
        Length::Value(v) => Some(v),
        Length::Auto => st
            .as_ref()
            .map(|st| st.noise)
            .filter(|n| n.is_finite() && *n > 0.0),
    };
    let needs_fits = cfg.patch.noise == Length::Auto || cfg.patch.refine_thin_walls;
    let st = if needs_fits { initial(sigma) } else { None };
    let mut noise = read_noise(&st);
    // The noise at a refined σ, as the tiles will test against it.
    let noise_at = |sigma: f64| {
        let st = (cfg.patch.noise == Length::Auto)
            .then(|| initial(sigma))
            .flatten();
        read_noise(&st)
    };
    // Walls thinner than σ, read and acted on as the in-memory run does
    // (`pipeline::local::reconstruct_points`): with the whole input inside
    // the window, both choose the same σ.
    let mut sigma = sigma;
    let mut thin = None;
    let mut sigma_refined_from = None;
    if let Some(first) = &st {
        let w = crate::patch::init::thin_walls(
            kept.len(),
            first.patches,
            first.facing_pairs,
            first.facing_gap,
            first.sigma,
            first.noise,
        );
        if let Some(w) = &w {
            if let Some(finer) = w.refined_sigma(&cfg.patch) {
                sigma_refined_from = Some(sigma);
                sigma = finer;
                noise = noise_at(sigma);
            }
        }
        thin = w;
    }
    // Creases shorter than the prune length, read and acted on as the
    // in-memory run does: a whole graph and its creases over the window
    // (2 s for the 200 k points it is sized for, on the 2-core dev
    // machine; it may hold up to 800 k, about 400 MB while it lasts, before
    // any tile runs). Read only where it may act, as the in-memory run
    // acts: σ automatic, `patch.refine_short_creases` on, no thin-wall
    // refinement.
    let mut short = None;
    if cfg.patch.refine_short_creases && sigma_refined_from.is_none() {
        let mut at = cfg.clone();
        at.patch.sigma = Length::Value(sigma);
        if let Ok((graph, ps)) =
            crate::patch::build(&kept, [ox, oy, z0], &at, at.patch.seed, progress)
        {
            let (_, mut lengths) =
                crate::feature::extract_measured(&graph, &kept, &at.feature, &at.border);
            if !whole_input {
                // A crease the window's edge cuts is a short line here and
                // a long one in the survey: only lines with both ends a σ
                // inside the window count.
                let inside = |p: [f64; 3]| {
                    p[0] - (w[0] - ox) >= sigma
                        && (w[1] - ox) - p[0] >= sigma
                        && p[1] - (w[2] - oy) >= sigma
                        && (w[3] - oy) - p[1] >= sigma
                };
                lengths
                    .pruned
                    .retain(|l| inside(l.ends[0]) && inside(l.ends[1]));
            }
            short = crate::feature::scale::short_creases(
                &lengths,
                kept.len(),
                ps.initial_patches,
                graph.sigma,
                graph.noise,
                ps.median_spacing.map(|m| m * at.patch.sigma_factor),
                at.feature.min_line_points,
            );
            if let Some(finer) = short.as_ref().and_then(|s| s.refined_sigma(&cfg.patch)) {
                sigma_refined_from = Some(sigma);
                sigma = finer;
                noise = noise_at(sigma);
            }
        }
    }
    Ok(Some(Probe {
        sigma,
        spacing: (iso.spacing > 0.0).then_some(iso.spacing).or(m),
        noise,
        thin_walls: thin,
        short_creases: short,
        sigma_refined_from,
    }))
}

/// What the probe measured.
#[derive(Clone, Debug, PartialEq)]
pub struct Probe {
    /// σ by the in-memory rule.
    pub sigma: f64,
    /// The median nearest-neighbour spacing the isolated-point rule
    /// scaled by (`None` when it could not be measured).
    pub spacing: Option<f64>,
    /// The noise level of the initial patch fits at σ
    /// ([`crate::patch::init::estimate_noise`]), or `patch.noise` when it is
    /// set; `None` when the fit failed (each tile then measures its own).
    pub noise: Option<f64>,
    /// Walls thinner than σ the window's initial patches found
    /// ([`crate::patch::init::thin_walls`]).
    pub thin_walls: Option<crate::patch::init::ThinWalls>,
    /// Creases shorter than the prune length that the window's graph
    /// traced ([`crate::feature::scale::short_creases`]); read only when
    /// `patch.refine_short_creases` is on and the walls did not refine σ.
    pub short_creases: Option<crate::feature::scale::ShortCreases>,
    /// σ by the rule, when those walls or creases made the probe choose a
    /// finer one (`patch.refine_thin_walls`, `patch.refine_short_creases`).
    pub sigma_refined_from: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(nx: usize, ny: usize, cell: f64, count: impl Fn(usize, usize) -> u64) -> DensityGrid {
        let mut counts = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                counts.push(count(i, j));
            }
        }
        DensityGrid {
            origin: [1000.0, 2000.0],
            cell,
            i0: 0,
            j0: 0,
            nx,
            ny,
            counts,
        }
    }

    #[test]
    fn window_holds_the_target_around_the_median_cell() {
        // Uniform 10 000 points per cell: the window is a square of
        // √(200 000 / 10 000) ≈ 4.47 cells a side around a middle cell.
        let g = grid(40, 30, 2.0, |_, _| 10_000);
        let w = probe_window(&g).unwrap();
        let est = g.estimate(w[0], w[1], w[2], w[3]);
        assert!((est - PROBE_POINTS).abs() < 1.0, "{est}");
        let side = w[1] - w[0];
        assert!((side - 2.0 * 20f64.sqrt()).abs() < 1e-6, "{side}");
        assert!((w[3] - w[2] - side).abs() < 1e-9);
    }

    #[test]
    fn window_of_a_small_input_covers_it() {
        // 5 000 points in all: the window grows past the data.
        let g = grid(10, 10, 1.0, |i, j| if (i + j) % 2 == 0 { 100 } else { 0 });
        let w = probe_window(&g).unwrap();
        assert!(w[0] <= 1000.0 && w[1] >= 1010.0 && w[2] <= 2000.0 && w[3] >= 2010.0);
        assert!(probe_window(&grid(3, 3, 1.0, |_, _| 0)).is_none());
    }

    #[test]
    fn dense_and_sparse_cells_pick_the_median_density() {
        // One very dense column (a wall seen from above) does not move the
        // window: the median cell is an ordinary one.
        let g = grid(21, 21, 1.0, |i, _| if i == 20 { 1_000_000 } else { 1_000 });
        let w = probe_window(&g).unwrap();
        assert!(w[1] < 1020.0, "{w:?}");
    }
}
