//! Plan: tiles from the scan's density grid, the halo width, the spill
//! quantization and the manifest.
//!
//! In memory only (the density grid); no pass over the points unless the
//! work directory has no fresh scan, in which case [`plan_work_dir`] scans.
//!
//! Rules, all deterministic (pure f64 arithmetic in a fixed order):
//!
//! - **Tiles.** Start from the XY rectangle of the bounds. While a tile's
//!   estimated count of core plus halo points exceeds
//!   `tiling.max_tile_points`, split it in two along its longer side (the
//!   other side if the longer cannot be split) at the estimated median of
//!   its core points, clamped so neither part is narrower than twice the
//!   halo. Estimates assume points uniform within a density-grid cell. A
//!   tile that cannot be split further is an error naming the tile. With
//!   `--tiles NxM` the rectangle is cut into N columns and M rows instead,
//!   and a tile side of at most twice the halo is refused.
//! - **σ and halo.** σ = `patch.sigma` if it is a value; otherwise
//!   [`plan_work_dir`] measures it with the in-memory rule on a window of
//!   full-density points ([`super::probe`]), so `plan`, `reconstruct
//!   --tiles` and the untiled `reconstruct` fit patches of one size. Only
//!   if that window holds too few points (or for [`plan`] called without a
//!   probe) σ = `patch.sigma_factor` / √ρ, where ρ is the median over
//!   non-empty grid cells of points per unit XY area: `sigma_factor` times
//!   the lattice spacing of a surface seen from above with that density
//!   (it reads walls as denser ground, so it is smaller than the probe on
//!   buildings).
//!   Halo width = `tiling.halo_factor` · σ.
//! - **Quantization.** If every input has a scale/offset, the spill scale is
//!   the finest scale per axis and the global origin the first input's
//!   offset; it is lossless when every input's scale is an integer multiple
//!   of it and every offset lies on its lattice. Otherwise the scale is
//!   `min(1e-4, 10^⌊log10(extent·1e-7)⌋)`, the origin the bounds' minimum,
//!   and the manifest records `lossless = false`, error ≤ scale / 2.
//! - **Memory per tile** = expected points (core + halo) ·
//!   [`TILE_BYTES_PER_POINT`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::consts::{BLOCK_POINTS, FALLBACK_SCALE, MAX_TILES, TILE_BYTES_PER_POINT};
use super::manifest::{
    split_config_hash, BucketRecord, Columns, Manifest, SpillQuantization, TileRecord,
    MANIFEST_FORMAT, MANIFEST_VERSION,
};
use super::scan::{scan_paths, FileStamp, ScanResult, SCAN_FORMAT, SCAN_VERSION};
use super::{layout, Opener, TilingError};
use crate::config::{Config, Length};
use crate::geom::Bounds3;
use crate::io::atomic::write_atomic;
use crate::io::ReadOptions;
use crate::progress::Progress;

/// Options of the plan stage that are not configuration.
#[derive(Clone, Debug, Default)]
pub struct PlanOptions {
    /// Force a regular grid of (columns, rows).
    pub tiles: Option<(u32, u32)>,
    /// Compute and report, write nothing.
    pub dry_run: bool,
    /// σ measured by [`super::probe`] for `patch.sigma = "auto"`;
    /// [`plan_work_dir`] fills it in, [`plan`] falls back to the density
    /// rule without it.
    pub sigma_probe: Option<f64>,
    /// The median nearest-neighbour spacing the probe measured, kept in
    /// the manifest with a probed σ so every tile drops isolated points by
    /// one radius ([`crate::patch::outliers`]).
    pub spacing_probe: Option<f64>,
    /// The noise level the probe measured, kept in the manifest for every
    /// tile to test against (`patch.noise`).
    pub noise_probe: Option<f64>,
    /// The probe refined σ for creases shorter than the prune length: the
    /// tiles keep the short lines that are clear breaks
    /// ([`crate::feature::ShortLines::KeepStrong`]), as the in-memory run
    /// does at that σ.
    pub short_creases_probe: bool,
}

/// What plan reports before any heavy work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanSummary {
    pub tiles: usize,
    pub layout: String,
    pub total_points: u64,
    /// Expected points per tile, core plus halo.
    pub points_min: u64,
    pub points_median: u64,
    pub points_max: u64,
    pub max_tile_points: u64,
    /// Tiles whose estimate exceeds the budget (only with `--tiles`).
    pub over_budget: usize,
    /// Halo copies as a percentage of the points.
    pub halo_overhead_pct: f64,
    pub sigma: f64,
    pub sigma_source: String,
    pub halo: f64,
    pub bytes_per_point: u64,
    /// Estimated memory of the largest tile in the tile stage.
    pub memory_per_tile_max: u64,
    pub quantization: SpillQuantization,
    pub warnings: Vec<String>,
    /// (path, what) of the work directory entries.
    pub layout_entries: Vec<(String, String)>,
}

/// Result of [`plan_work_dir`].
#[derive(Clone, Debug)]
pub struct PlanReport {
    pub manifest: Manifest,
    pub summary: PlanSummary,
    /// True if `scan.json` was fresh and no pass over the points was made.
    pub reused_scan: bool,
    /// True if `manifest.json` was (re)written; false for a dry run or an
    /// identical existing plan.
    pub wrote_manifest: bool,
}

/// An XY rectangle [x0, x1] × [y0, y1].
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rect {
    lo: [f64; 2],
    hi: [f64; 2],
}

impl Rect {
    fn side(&self, a: usize) -> f64 {
        self.hi[a] - self.lo[a]
    }
    fn grown(&self, h: f64) -> Rect {
        Rect {
            lo: [self.lo[0] - h, self.lo[1] - h],
            hi: [self.hi[0] + h, self.hi[1] + h],
        }
    }
}

fn estimate(scan: &ScanResult, r: &Rect) -> f64 {
    scan.grid.estimate(r.lo[0], r.hi[0], r.lo[1], r.hi[1])
}

/// The spill quantization for these inputs (see the module doc).
pub fn choose_quantization(
    scan: &ScanResult,
    bounds: &Bounds3,
) -> (SpillQuantization, Vec<String>) {
    let mut warnings = Vec::new();
    let qs: Vec<_> = scan
        .inputs
        .iter()
        .filter(|i| i.count > 0)
        .map(|i| {
            i.quantization
                .filter(|q| q.scale.iter().all(|s| s.is_finite() && *s > 0.0))
        })
        .collect();
    if !qs.is_empty() && qs.iter().all(|q| q.is_some()) {
        let qs: Vec<_> = qs.into_iter().flatten().collect();
        let mut scale = qs[0].scale;
        for q in &qs {
            for a in 0..3 {
                scale[a] = scale[a].min(q.scale[a]);
            }
        }
        let origin = qs[0].offset;
        let integral = |v: f64| (v - v.round()).abs() <= 1e-6 * v.abs().max(1.0);
        let lossless = qs.iter().all(|q| {
            (0..3).all(|a| {
                integral(q.scale[a] / scale[a]) && integral((q.offset[a] - origin[a]) / scale[a])
            })
        });
        if !lossless {
            warnings.push(format!(
                "inputs have scales/offsets that do not share one lattice; spill quantum {:?} (error <= half of it)",
                scale
            ));
        }
        let max_error = if lossless {
            [0.0; 3]
        } else {
            scale.map(|s| s / 2.0)
        };
        return (
            SpillQuantization {
                scale,
                origin,
                lossless,
                max_error,
            },
            warnings,
        );
    }
    let e = bounds.extent();
    let ext = e[0].max(e[1]).max(e[2]);
    let s = if ext > 0.0 && ext.is_finite() {
        FALLBACK_SCALE.min(10f64.powf((ext * 1e-7).log10().floor()))
    } else {
        FALLBACK_SCALE
    };
    warnings.push(format!(
        "some inputs have no scale/offset; spill quantum {s:e} (error <= {:e})",
        s / 2.0
    ));
    (
        SpillQuantization {
            scale: [s; 3],
            origin: bounds.min,
            lossless: false,
            max_error: [s / 2.0; 3],
        },
        warnings,
    )
}

/// σ for the halo: the configured value, or estimated from the density grid
/// (see the module doc). Returns (σ, source).
pub fn choose_sigma(scan: &ScanResult, cfg: &Config, probe: Option<f64>) -> (f64, &'static str) {
    if let Length::Value(s) = cfg.patch.sigma {
        return (s, "config");
    }
    if let Some(s) = probe.filter(|s| s.is_finite() && *s > 0.0) {
        return (s, "probe");
    }
    let area = scan.grid.cell * scan.grid.cell;
    let mut dens: Vec<f64> = scan
        .grid
        .counts
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| c as f64 / area)
        .collect();
    dens.sort_by(f64::total_cmp);
    let rho = dens.get(dens.len() / 2).copied().unwrap_or(0.0);
    if rho > 0.0 && rho.is_finite() {
        (cfg.patch.sigma_factor / rho.sqrt(), "density")
    } else {
        // One cell or degenerate extent: fall back to the cell side.
        (scan.grid.cell * cfg.patch.sigma_factor / 8.0, "density")
    }
}

/// The position along `axis` that halves the estimated points of `r`.
fn median_split(scan: &ScanResult, r: &Rect, axis: usize) -> f64 {
    let g = &scan.grid;
    let other = 1 - axis;
    let ra = g.cell_range(axis, r.lo[axis], r.hi[axis]);
    let ro = g.cell_range(other, r.lo[other], r.hi[other]);
    let fo: Vec<f64> = ro
        .clone()
        .map(|k| g.fraction(other, k, r.lo[other], r.hi[other]))
        .collect();
    let mut marg = Vec::with_capacity(ra.len());
    for k in ra.clone() {
        let fa = g.fraction(axis, k, r.lo[axis], r.hi[axis]);
        let mut w = 0.0;
        if fa > 0.0 {
            for (m, f) in ro.clone().zip(&fo) {
                let c = if axis == 0 {
                    g.count(k, m)
                } else {
                    g.count(m, k)
                };
                w += c as f64 * f;
            }
        }
        marg.push(w * fa);
    }
    let total: f64 = marg.iter().sum();
    let mid = 0.5 * (r.lo[axis] + r.hi[axis]);
    if total <= 0.0 {
        return mid;
    }
    let mut acc = 0.0;
    for (k, w) in ra.zip(&marg) {
        if acc + w >= 0.5 * total && *w > 0.0 {
            let a = g.cell_min(axis, k).max(r.lo[axis]);
            let b = (g.cell_min(axis, k) + g.cell).min(r.hi[axis]);
            return a + (b - a) * ((0.5 * total - acc) / w).clamp(0.0, 1.0);
        }
        acc += w;
    }
    mid
}

/// kd refinement of `root` until every tile's core + halo estimate fits.
fn refine(scan: &ScanResult, root: Rect, halo: f64, budget: u64) -> Result<Vec<Rect>, TilingError> {
    // A part must be wider than twice the halo (the same rule as --tiles).
    let min_side = 2.0 * halo * (1.0 + 1e-6);
    let mut out = Vec::new();
    let mut stack = vec![root];
    while let Some(r) = stack.pop() {
        let est = estimate(scan, &r.grown(halo));
        if est <= budget as f64 {
            out.push(r);
            if out.len() > MAX_TILES {
                return Err(TilingError::TooManyTiles {
                    tiles: out.len() + stack.len(),
                    max: MAX_TILES,
                });
            }
            continue;
        }
        let longer = if r.side(0) >= r.side(1) { 0 } else { 1 };
        let axis = [longer, 1 - longer]
            .into_iter()
            .find(|&a| r.side(a) > 2.0 * min_side);
        let Some(axis) = axis else {
            return Err(TilingError::CannotMeetBudget {
                x0: r.lo[0],
                x1: r.hi[0],
                y0: r.lo[1],
                y1: r.hi[1],
                estimate: est.round() as u64,
                budget,
                halo,
            });
        };
        let s = median_split(scan, &r, axis).clamp(r.lo[axis] + min_side, r.hi[axis] - min_side);
        let (mut a, mut b) = (r, r);
        a.hi[axis] = s;
        b.lo[axis] = s;
        // Right part first on the stack so the left is refined first.
        stack.push(b);
        stack.push(a);
    }
    Ok(out)
}

/// A regular grid of `n` columns and `m` rows over `root`.
fn regular(root: Rect, n: u32, m: u32, halo: f64) -> Result<Vec<Rect>, TilingError> {
    for (a, k) in [(0usize, n), (1, m)] {
        let side = root.side(a) / k as f64;
        if k > 1 && side <= 2.0 * halo {
            return Err(TilingError::HaloTooWide {
                halo,
                tile_side: side,
                hint: format!(
                    " ({} tiles along {}); use fewer tiles or lower tiling.halo_factor / patch.sigma",
                    k,
                    if a == 0 { "x" } else { "y" }
                ),
            });
        }
    }
    if (n as usize) * (m as usize) > MAX_TILES {
        return Err(TilingError::TooManyTiles {
            tiles: n as usize * m as usize,
            max: MAX_TILES,
        });
    }
    let cut = |a: usize, k: u32, i: u32| {
        if i == k {
            root.hi[a]
        } else {
            root.lo[a] + root.side(a) * (i as f64 / k as f64)
        }
    };
    let mut out = Vec::new();
    for j in 0..m {
        for i in 0..n {
            out.push(Rect {
                lo: [cut(0, n, i), cut(1, m, j)],
                hi: [cut(0, n, i + 1), cut(1, m, j + 1)],
            });
        }
    }
    Ok(out)
}

/// Makes the plan from a scan. Writes nothing.
pub fn plan(
    scan: &ScanResult,
    cfg: &Config,
    opts: &PlanOptions,
) -> Result<(Manifest, PlanSummary), TilingError> {
    if let Some((n, m)) = opts.tiles {
        if n == 0 || m == 0 {
            return Err(TilingError::BadOption {
                option: "--tiles".into(),
                value: format!("{n}x{m}"),
                reason: "needs at least one column and one row".into(),
            });
        }
    }
    if !(-7..=22).contains(&cfg.tiling.zstd_level) {
        return Err(TilingError::BadOption {
            option: "tiling.zstd_level".into(),
            value: cfg.tiling.zstd_level.to_string(),
            reason: "zstd levels run from -7 (fastest) to 22".into(),
        });
    }
    let Some(bounds) = scan.bounds.filter(|_| scan.total_points > 0) else {
        return Err(TilingError::NoPoints {
            filtered: !cfg.input.classes.is_empty(),
        });
    };
    let (sigma, sigma_source) = choose_sigma(scan, cfg, opts.sigma_probe);
    let halo = cfg.tiling.halo_factor * sigma;
    if !(halo.is_finite() && halo > 0.0) {
        return Err(TilingError::BadOption {
            option: "halo".into(),
            value: halo.to_string(),
            reason: "halo width (tiling.halo_factor x sigma) must be positive".into(),
        });
    }
    let root = Rect {
        lo: [bounds.min[0], bounds.min[1]],
        hi: [bounds.max[0], bounds.max[1]],
    };
    let budget = cfg.tiling.max_tile_points;
    let (mut rects, layout_name) = match opts.tiles {
        Some((n, m)) => (regular(root, n, m, halo)?, format!("regular {n}x{m}")),
        None => (refine(scan, root, halo, budget)?, "kd".to_string()),
    };
    rects.sort_by(|a, b| {
        a.lo[1]
            .total_cmp(&b.lo[1])
            .then(a.lo[0].total_cmp(&b.lo[0]))
    });

    let (quant, mut warnings) = choose_quantization(scan, &bounds);
    let crs = scan.inputs.iter().find_map(|i| i.crs.clone());
    if scan.inputs.iter().any(|i| i.crs.is_some() && i.crs != crs) {
        warnings.push("inputs carry different CRSs; the first one is kept".into());
    }
    warnings.extend(
        scan.inputs
            .iter()
            .filter(|i| i.uncounted > 0)
            .map(|i| crate::io::uncounted_warning(&i.path, i.header_count, i.uncounted)),
    );
    let columns = Columns {
        normals: scan.inputs.iter().any(|i| i.has_normals),
        classification: scan.inputs.iter().any(|i| i.has_classification),
    };
    let zq = |a: usize, v: f64| ((v - quant.origin[a]) / quant.scale[a]).floor() as i64;
    let tiles: Vec<TileRecord> = rects
        .iter()
        .enumerate()
        .map(|(id, r)| {
            let core_est = estimate(scan, r);
            let all_est = estimate(scan, &r.grown(halo));
            let core = Bounds3 {
                min: [r.lo[0], r.lo[1], bounds.min[2]],
                max: [r.hi[0], r.hi[1], bounds.max[2]],
            };
            let g = r.grown(halo);
            let halo_box = Bounds3 {
                min: [g.lo[0], g.lo[1], bounds.min[2]],
                max: [g.hi[0], g.hi[1], bounds.max[2]],
            };
            let q_origin = [zq(0, r.lo[0]), zq(1, r.lo[1]), zq(2, bounds.min[2])];
            // Widest local integer any stored point can have, plus slack.
            let reach = (0..3)
                .map(|a| {
                    let lo =
                        (halo_box.min[a] - quant.origin[a]) / quant.scale[a] - q_origin[a] as f64;
                    let hi =
                        (halo_box.max[a] - quant.origin[a]) / quant.scale[a] - q_origin[a] as f64;
                    lo.abs().max(hi.abs())
                })
                .fold(0.0f64, f64::max);
            TileRecord {
                id: id as u32,
                core,
                halo: halo_box,
                expected_core: core_est.round() as u64,
                expected_halo: (all_est - core_est).max(0.0).round() as u64,
                q_origin,
                coord_bytes: if reach + 16.0 < i32::MAX as f64 { 4 } else { 8 },
            }
        })
        .collect();

    let manifest = Manifest {
        format: MANIFEST_FORMAT.into(),
        version: MANIFEST_VERSION,
        created_by: format!("patchgraph {}", env!("CARGO_PKG_VERSION")),
        config_hash: split_config_hash(cfg),
        classes: cfg.input.classes.clone(),
        inputs: scan.inputs.clone(),
        total_points: scan.total_points,
        bounds,
        quantization: quant,
        crs,
        sigma,
        sigma_source: sigma_source.into(),
        spacing: if sigma_source == "probe" {
            opts.spacing_probe
        } else {
            None
        },
        noise: match cfg.patch.noise {
            Length::Value(v) => Some(v),
            Length::Auto => opts.noise_probe,
        },
        keep_strong_short_lines: sigma_source == "probe" && opts.short_creases_probe,
        halo,
        max_tile_points: budget,
        layout: layout_name.clone(),
        columns,
        zstd_level: cfg.tiling.zstd_level,
        block_points: BLOCK_POINTS,
        tiles,
    };
    let summary = summarize(&manifest, warnings);
    Ok((manifest, summary))
}

/// The numbers plan prints.
pub fn summarize(m: &Manifest, warnings: Vec<String>) -> PlanSummary {
    let mut per: Vec<u64> = m
        .tiles
        .iter()
        .map(|t| t.expected_core + t.expected_halo)
        .collect();
    per.sort_unstable();
    let core: u64 = m.tiles.iter().map(|t| t.expected_core).sum();
    let halo: u64 = m.tiles.iter().map(|t| t.expected_halo).sum();
    let max = per.last().copied().unwrap_or(0);
    PlanSummary {
        tiles: m.tiles.len(),
        layout: m.layout.clone(),
        total_points: m.total_points,
        points_min: per.first().copied().unwrap_or(0),
        points_median: per.get(per.len() / 2).copied().unwrap_or(0),
        points_max: max,
        max_tile_points: m.max_tile_points,
        over_budget: per.iter().filter(|&&p| p > m.max_tile_points).count(),
        halo_overhead_pct: if core > 0 {
            100.0 * halo as f64 / core as f64
        } else {
            0.0
        },
        sigma: m.sigma,
        sigma_source: m.sigma_source.clone(),
        halo: m.halo,
        bytes_per_point: TILE_BYTES_PER_POINT,
        memory_per_tile_max: max * TILE_BYTES_PER_POINT,
        quantization: m.quantization,
        warnings,
        layout_entries: vec![
            (layout::SCAN.into(), "scan result and density grid".into()),
            (layout::MANIFEST.into(), "tile plan (this)".into()),
            (
                format!("{}/{}", layout::SPILL_DIR, layout::spill_name(0)),
                format!(
                    "spill files, one per tile (bucket), {} files",
                    m.tiles.len()
                ),
            ),
            (layout::BUCKET_DONE.into(), "bucket done marker".into()),
        ],
    }
}

/// An input path as recorded: absolute if it names a file on disk, as given
/// otherwise (in-memory sources).
fn record_path(p: &Path) -> PathBuf {
    if p.exists() {
        std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
    } else {
        p.to_path_buf()
    }
}

/// The scan cache in the work directory: the scan plus the class filter it
/// was made under.
#[derive(Serialize, Deserialize)]
struct ScanFile {
    classes: Vec<u8>,
    #[serde(flatten)]
    scan: ScanResult,
}

/// `scan.json` if it exists and matches these inputs (same paths, every one
/// a file with the same size and mtime) and class filter.
fn fresh_scan(work: &Path, inputs: &[PathBuf], classes: &[u8]) -> Option<ScanResult> {
    let bytes = std::fs::read(work.join(layout::SCAN)).ok()?;
    let f: ScanFile = serde_json::from_slice(&bytes).ok()?;
    if f.scan.format != SCAN_FORMAT || f.scan.version != SCAN_VERSION || f.classes != classes {
        return None;
    }
    if f.scan.inputs.len() != inputs.len() {
        return None;
    }
    for (rec, p) in f.scan.inputs.iter().zip(inputs) {
        if rec.path != *p || rec.file.is_none() || rec.file != FileStamp::of(p) {
            return None;
        }
    }
    Some(f.scan)
}

/// Scans (unless `work/scan.json` is fresh) and plans; unless a dry run,
/// writes `scan.json` and `manifest.json` into `work` (creating it). A new
/// plan that differs from the existing one removes `bucket.json` first, so
/// later stages never pair old spill files with a new plan.
pub fn plan_work_dir(
    work: &Path,
    inputs: &[PathBuf],
    open: Opener,
    cfg: &Config,
    opts: &PlanOptions,
    progress: &dyn Progress,
) -> Result<PlanReport, TilingError> {
    if inputs.is_empty() {
        return Err(TilingError::BadOption {
            option: "INPUT".into(),
            value: String::new(),
            reason: "at least one input is needed".into(),
        });
    }
    if let Some((n, m)) = opts.tiles {
        if n == 0 || m == 0 {
            return Err(TilingError::BadOption {
                option: "--tiles".into(),
                value: format!("{n}x{m}"),
                reason: "needs at least one column and one row".into(),
            });
        }
    }
    if work.exists() && !work.is_dir() {
        return Err(TilingError::Stage {
            work: work.to_path_buf(),
            message: "exists and is not a directory".into(),
        });
    }
    let paths: Vec<PathBuf> = inputs.iter().map(|p| record_path(p)).collect();
    let (scan_result, reused) = match fresh_scan(work, &paths, &cfg.input.classes) {
        Some(s) => (s, true),
        None => {
            let ropts = ReadOptions {
                classes: cfg.input.classes.clone(),
            };
            let mut s = scan_paths(&paths, open, &ropts, cfg.input.chunk_points, progress)?;
            for (rec, p) in s.inputs.iter_mut().zip(&paths) {
                rec.path = p.clone();
            }
            (s, false)
        }
    };
    let mut opts = opts.clone();
    if cfg.patch.sigma == Length::Auto && opts.sigma_probe.is_none() {
        let ropts = ReadOptions {
            classes: cfg.input.classes.clone(),
        };
        let probe =
            super::probe::probe_sigma(&paths, open, &ropts, &scan_result.grid, cfg, progress)?;
        // Each reading says whether it set the tiles' σ (at most one did).
        if let Some(p) = probe.as_ref() {
            let chose = |wanted: f64| p.sigma_refined_from.is_some() && p.sigma == wanted;
            if let Some(w) = &p.thin_walls {
                if chose(w.sigma_wanted) {
                    tracing::info!("{w}: the tiles take sigma {:.4}", p.sigma);
                } else {
                    tracing::warn!("{w}");
                }
            }
            if let Some(c) = &p.short_creases {
                if chose(c.sigma_wanted) {
                    opts.short_creases_probe = true;
                    tracing::info!("{c}: the tiles take sigma {:.4}", p.sigma);
                } else if c.cure() {
                    tracing::warn!("{c}");
                } else {
                    tracing::info!("{c}");
                }
            }
        }
        opts.sigma_probe = probe.as_ref().map(|p| p.sigma);
        opts.spacing_probe = probe.as_ref().and_then(|p| p.spacing);
        opts.noise_probe = probe.as_ref().and_then(|p| p.noise);
    }
    let opts = &opts;
    let (manifest, summary) = plan(&scan_result, cfg, opts)?;
    let mut wrote = false;
    if !opts.dry_run {
        super::create_dir(work)?;
        if !reused {
            let f = ScanFile {
                classes: cfg.input.classes.clone(),
                scan: scan_result,
            };
            let mut bytes = serde_json::to_vec(&f).unwrap_or_default();
            bytes.push(b'\n');
            write_atomic(&work.join(layout::SCAN), &bytes)?;
        }
        let new_bytes = manifest.to_bytes();
        let old = std::fs::read(Manifest::path(work)).ok();
        if old.as_deref() != Some(&new_bytes[..]) {
            super::remove_any(&BucketRecord::path(work))?;
            manifest.save(work)?;
            wrote = true;
        }
    }
    Ok(PlanReport {
        manifest,
        summary,
        reused_scan: reused,
        wrote_manifest: wrote,
    })
}
