//! Scan: one streaming pass over every input giving counts, bounds, the
//! inputs' quantization and CRS, and a 2-D density grid of point counts.
//!
//! Streams: memory is the density grid (at most
//! [`GRID_MAX_CELLS`]² counters) plus one
//! chunk, whatever the input size.
//!
//! The grid is adaptive: cells are squares of side `cell` on a lattice
//! anchored at `origin`; when the data outgrow `GRID_MAX_CELLS` cells along
//! an axis the cell side doubles and 2×2 blocks of counts merge. Because the
//! side only ever doubles and indices are `floor((x - origin) / cell)`, a
//! point's cell after a merge is exactly `div_euclid(old, 2)` (division by a
//! power of two is exact), so the grid does not depend on how the input is
//! chunked. The initial side comes from the header bounds when every source
//! has them (extent / cells), otherwise it is 2^-20 anchored at the first
//! point and doubles until everything fits.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::consts::GRID_MAX_CELLS;
use super::{Opener, TilingError};
use crate::geom::Bounds3;
use crate::io::{Crs, PointChunk, PointSource, Quantization, ReadOptions, SourceInfo};
use crate::progress::Progress;

/// Size and modification time of an input file, to detect changes between
/// stages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileStamp {
    pub size: u64,
    /// Nanoseconds since the Unix epoch.
    pub mtime_ns: u64,
}

impl FileStamp {
    /// The stamp of `path`, or `None` if it is not a file on disk (in-memory
    /// sources have made-up names).
    pub fn of(path: &Path) -> Option<FileStamp> {
        let m = std::fs::metadata(path).ok()?;
        if !m.is_file() {
            return None;
        }
        let mtime_ns = m
            .modified()
            .ok()?
            .duration_since(std::time::UNIX_EPOCH)
            .ok()?
            .as_nanos()
            .try_into()
            .ok()?;
        Some(FileStamp {
            size: m.len(),
            mtime_ns,
        })
    }
}

/// What the scan learnt about one input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputScan {
    pub path: PathBuf,
    /// `None` for sources that are not files.
    pub file: Option<FileStamp>,
    pub format: String,
    pub version: Option<String>,
    pub point_format: Option<u8>,
    /// The count the header promises, if any.
    pub header_count: Option<u64>,
    /// Points actually delivered (after the reader's class filter).
    pub count: u64,
    /// Records the file holds past its header's count, left unread (see
    /// [`crate::io::SourceInfo::uncounted`]).
    #[serde(default)]
    pub uncounted: u64,
    /// Observed bounds; `None` if the input delivered no point.
    pub bounds: Option<Bounds3>,
    pub quantization: Option<Quantization>,
    pub crs: Option<Crs>,
    /// Whether any chunk carried normals / classifications.
    pub has_normals: bool,
    pub has_classification: bool,
}

/// A 2-D grid of point counts over XY. Cell `(i, j)` (0-based, row-major
/// `counts[j * nx + i]`) covers
/// `[origin.x + (i0 + i)·cell, origin.x + (i0 + i + 1)·cell) ×` the same in y.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DensityGrid {
    pub origin: [f64; 2],
    pub cell: f64,
    pub i0: i64,
    pub j0: i64,
    pub nx: usize,
    pub ny: usize,
    pub counts: Vec<u64>,
}

impl DensityGrid {
    /// Lower corner of cell column `i` / row `j` (0-based).
    pub fn cell_min(&self, axis: usize, k: usize) -> f64 {
        let base = if axis == 0 { self.i0 } else { self.j0 };
        self.origin[axis] + (base + k as i64) as f64 * self.cell
    }

    pub fn len(&self, axis: usize) -> usize {
        if axis == 0 {
            self.nx
        } else {
            self.ny
        }
    }

    pub fn count(&self, i: usize, j: usize) -> u64 {
        self.counts[j * self.nx + i]
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Fraction of cell `k` along `axis` inside the closed interval
    /// `[lo, hi]`, points assumed uniform within the cell. A degenerate
    /// interval (lo == hi) takes the whole cell that holds it, so data with
    /// no extent along an axis still count.
    pub fn fraction(&self, axis: usize, k: usize, lo: f64, hi: f64) -> f64 {
        let a = self.cell_min(axis, k);
        let b = a + self.cell;
        if hi <= lo {
            return if lo >= a && lo < b { 1.0 } else { 0.0 };
        }
        let f = (hi.min(b) - lo.max(a)) / self.cell;
        f.clamp(0.0, 1.0)
    }

    /// Range of cell indices along `axis` that overlap `[lo, hi]`.
    pub fn cell_range(&self, axis: usize, lo: f64, hi: f64) -> std::ops::Range<usize> {
        let n = self.len(axis) as i64;
        let base = if axis == 0 { self.i0 } else { self.j0 };
        let k0 = ((lo - self.origin[axis]) / self.cell).floor() as i64 - base;
        let k1 = ((hi - self.origin[axis]) / self.cell).floor() as i64 - base + 1;
        (k0.clamp(0, n) as usize)..(k1.clamp(0, n) as usize)
    }

    /// Estimated points in the rectangle `[x0, x1] × [y0, y1]`, points
    /// assumed uniform within each cell.
    pub fn estimate(&self, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
        let ri = self.cell_range(0, x0, x1);
        let rj = self.cell_range(1, y0, y1);
        let fx: Vec<f64> = ri.clone().map(|i| self.fraction(0, i, x0, x1)).collect();
        let mut sum = 0.0;
        for j in rj {
            let fy = self.fraction(1, j, y0, y1);
            if fy == 0.0 {
                continue;
            }
            let row = &self.counts[j * self.nx..(j + 1) * self.nx];
            let mut rs = 0.0;
            for (i, f) in ri.clone().zip(&fx) {
                rs += row[i] as f64 * f;
            }
            sum += rs * fy;
        }
        sum
    }
}

/// The scan of all inputs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScanResult {
    /// `"patchgraph-scan"`.
    pub format: String,
    pub version: u32,
    pub inputs: Vec<InputScan>,
    pub total_points: u64,
    /// Union of the observed bounds; `None` if there is no point at all.
    pub bounds: Option<Bounds3>,
    pub grid: DensityGrid,
}

/// Format name and version written into `scan.json`.
pub const SCAN_FORMAT: &str = "patchgraph-scan";
pub const SCAN_VERSION: u32 = 1;

impl ScanResult {
    /// Summary numbers of the grid: (non-empty cells, median count of a
    /// non-empty cell, max count).
    pub fn grid_stats(&self) -> (usize, u64, u64) {
        let mut v: Vec<u64> = self
            .grid
            .counts
            .iter()
            .copied()
            .filter(|&c| c > 0)
            .collect();
        v.sort_unstable();
        let med = if v.is_empty() { 0 } else { v[v.len() / 2] };
        (v.len(), med, v.last().copied().unwrap_or(0))
    }
}

/// Initial cell side without header bounds (2^-20, about a micrometre if the
/// unit is metres).
const INITIAL_CELL: f64 = 1.0 / 1_048_576.0;

/// Accumulates the adaptive grid.
struct GridBuilder {
    origin: [f64; 2],
    cell: f64,
    i0: i64,
    j0: i64,
    nx: i64,
    ny: i64,
    counts: Vec<u64>,
    started: bool,
}

impl GridBuilder {
    fn new(hint: Option<Bounds3>) -> GridBuilder {
        let mut g = GridBuilder {
            origin: [0.0; 2],
            cell: 1.0,
            i0: 0,
            j0: 0,
            nx: 0,
            ny: 0,
            counts: Vec::new(),
            started: false,
        };
        if let Some(b) = hint.filter(|b| !b.is_empty()) {
            let ext = (b.max[0] - b.min[0]).max(b.max[1] - b.min[1]);
            // Slightly above ext / GRID_MAX_CELLS so the max edge stays inside.
            let cell = ext / GRID_MAX_CELLS as f64 * (1.0 + 1e-9);
            if cell.is_finite() && cell > 0.0 {
                g.start([b.min[0], b.min[1]], cell);
            }
        }
        g
    }

    fn start(&mut self, origin: [f64; 2], cell: f64) {
        self.origin = origin;
        self.cell = cell;
        self.started = true;
    }

    fn index(&self, x: f64, y: f64) -> (i64, i64) {
        (
            ((x - self.origin[0]) / self.cell).floor() as i64,
            ((y - self.origin[1]) / self.cell).floor() as i64,
        )
    }

    /// Makes the grid cover the box, merging cells as needed.
    fn cover(&mut self, x0: f64, x1: f64, y0: f64, y1: f64) {
        loop {
            let (a0, b0) = self.index(x0, y0);
            let (a1, b1) = self.index(x1, y1);
            let (ni0, nj0) = if self.nx == 0 {
                (a0, b0)
            } else {
                (a0.min(self.i0), b0.min(self.j0))
            };
            let (ni1, nj1) = if self.nx == 0 {
                (a1, b1)
            } else {
                (a1.max(self.i0 + self.nx - 1), b1.max(self.j0 + self.ny - 1))
            };
            let (w, h) = (ni1 - ni0 + 1, nj1 - nj0 + 1);
            if w > GRID_MAX_CELLS || h > GRID_MAX_CELLS {
                self.coarsen();
                continue;
            }
            if ni0 == self.i0 && nj0 == self.j0 && w == self.nx && h == self.ny {
                return;
            }
            let mut counts = vec![0u64; (w * h) as usize];
            for j in 0..self.ny {
                for i in 0..self.nx {
                    let c = self.counts[(j * self.nx + i) as usize];
                    let (ii, jj) = (self.i0 + i - ni0, self.j0 + j - nj0);
                    counts[(jj * w + ii) as usize] = c;
                }
            }
            self.i0 = ni0;
            self.j0 = nj0;
            self.nx = w;
            self.ny = h;
            self.counts = counts;
            return;
        }
    }

    /// Doubles the cell side, merging 2×2 blocks.
    fn coarsen(&mut self) {
        self.cell *= 2.0;
        if self.nx == 0 {
            return;
        }
        let ni0 = self.i0.div_euclid(2);
        let nj0 = self.j0.div_euclid(2);
        let w = (self.i0 + self.nx - 1).div_euclid(2) - ni0 + 1;
        let h = (self.j0 + self.ny - 1).div_euclid(2) - nj0 + 1;
        let mut counts = vec![0u64; (w * h) as usize];
        for j in 0..self.ny {
            for i in 0..self.nx {
                let c = self.counts[(j * self.nx + i) as usize];
                let ii = (self.i0 + i).div_euclid(2) - ni0;
                let jj = (self.j0 + j).div_euclid(2) - nj0;
                counts[(jj * w + ii) as usize] += c;
            }
        }
        self.i0 = ni0;
        self.j0 = nj0;
        self.nx = w;
        self.ny = h;
        self.counts = counts;
    }

    fn add_chunk(&mut self, xyz: &[[f64; 3]], b: &Bounds3) {
        let Some(first) = xyz.first() else {
            return;
        };
        if !self.started {
            // No header bounds: anchor at the first point with a tiny
            // power-of-two side; merging doubles it to fit. The result is the
            // smallest such side that fits all points, whatever the chunking.
            self.start([first[0], first[1]], INITIAL_CELL);
        }
        self.cover(b.min[0], b.max[0], b.min[1], b.max[1]);
        for p in xyz {
            let (i, j) = self.index(p[0], p[1]);
            let k = (j - self.j0) * self.nx + (i - self.i0);
            self.counts[k as usize] += 1;
        }
    }

    fn finish(self) -> DensityGrid {
        DensityGrid {
            origin: self.origin,
            cell: self.cell,
            i0: self.i0,
            j0: self.j0,
            nx: self.nx as usize,
            ny: self.ny as usize,
            counts: self.counts,
        }
    }
}

/// Scans every source once, in order. `chunk_points` is the chunk size asked
/// of each source. Progress units are points.
pub fn scan(
    sources: &mut [Box<dyn PointSource>],
    chunk_points: usize,
    progress: &dyn Progress,
) -> Result<ScanResult, TilingError> {
    let infos: Vec<&SourceInfo> = sources.iter().map(|s| s.info()).collect();
    let mut sc = Scanner::new(&infos, progress);
    for src in sources.iter_mut() {
        sc.add(src.as_mut(), chunk_points)?;
    }
    Ok(sc.finish())
}

/// Scans the inputs by path, holding one open at a time (thousands of input
/// files need no raised fd limit): a first round opens each for its header
/// only (count and bounds seed the grid and the progress total), the second
/// reads them in order.
pub fn scan_paths(
    paths: &[PathBuf],
    open: Opener,
    opts: &ReadOptions,
    chunk_points: usize,
    progress: &dyn Progress,
) -> Result<ScanResult, TilingError> {
    let mut infos = Vec::with_capacity(paths.len());
    for p in paths {
        infos.push(open(p, opts)?.info().clone());
    }
    let refs: Vec<&SourceInfo> = infos.iter().collect();
    let mut sc = Scanner::new(&refs, progress);
    for p in paths {
        let mut src = open(p, opts)?;
        sc.add(src.as_mut(), chunk_points)?;
    }
    Ok(sc.finish())
}

/// The state of one scan pass.
struct Scanner<'p> {
    grid: GridBuilder,
    inputs: Vec<InputScan>,
    all: Bounds3,
    total: u64,
    chunk: PointChunk,
    progress: &'p dyn Progress,
}

impl<'p> Scanner<'p> {
    fn new(infos: &[&SourceInfo], progress: &'p dyn Progress) -> Scanner<'p> {
        // Header bounds seed the grid's cell size when every source has them.
        let hint = infos
            .iter()
            .map(|i| i.bounds.filter(|b| !b.is_empty()))
            .try_fold(Bounds3::empty(), |acc, b| b.map(|b| acc.union(&b)));
        let total_hint = infos
            .iter()
            .map(|i| i.count)
            .try_fold(0u64, |acc, c| c.map(|c| acc + c));
        progress.start("scan", total_hint);
        Scanner {
            grid: GridBuilder::new(hint),
            inputs: Vec::with_capacity(infos.len()),
            all: Bounds3::empty(),
            total: 0,
            chunk: PointChunk::default(),
            progress,
        }
    }

    fn add(&mut self, src: &mut dyn PointSource, chunk_points: usize) -> Result<(), TilingError> {
        let info = src.info().clone();
        let mut rec = InputScan {
            file: FileStamp::of(&info.path),
            path: info.path.clone(),
            format: info.format.clone(),
            version: info.version.clone(),
            point_format: info.point_format,
            header_count: info.count,
            count: 0,
            uncounted: info.uncounted,
            bounds: None,
            quantization: info.quantization,
            crs: info.crs.clone(),
            has_normals: false,
            has_classification: false,
        };
        let mut b = Bounds3::empty();
        let chunk = &mut self.chunk;
        while src.read_chunk(chunk, chunk_points.max(1))? {
            let mut cb = Bounds3::empty();
            for (k, p) in chunk.xyz.iter().enumerate() {
                if !p.iter().all(|v| v.is_finite()) {
                    return Err(TilingError::PointOutOfRange {
                        path: info.path.clone(),
                        x: p[0],
                        y: p[1],
                        z: p[2],
                        reason: format!("(point {}) is not finite", rec.count + k as u64),
                    });
                }
                cb.extend(*p);
            }
            self.grid.add_chunk(&chunk.xyz, &cb);
            b = b.union(&cb);
            rec.count += chunk.len() as u64;
            rec.has_normals |= !chunk.normals.is_empty();
            rec.has_classification |= !chunk.classification.is_empty();
            self.progress.advance(chunk.len() as u64);
        }
        if rec.count > 0 {
            rec.bounds = Some(b);
            self.all = self.all.union(&b);
        }
        self.total += rec.count;
        self.inputs.push(rec);
        Ok(())
    }

    fn finish(self) -> ScanResult {
        self.progress.finish("scan");
        ScanResult {
            format: SCAN_FORMAT.into(),
            version: SCAN_VERSION,
            inputs: self.inputs,
            total_points: self.total,
            bounds: (self.total > 0).then_some(self.all),
            grid: self.grid.finish(),
        }
    }
}

/// Count and bounds from the headers alone, without reading points; `None`
/// if any source lacks a count or bounds in its header. No density grid.
pub fn scan_headers(infos: &[SourceInfo]) -> Option<(u64, Bounds3)> {
    let mut total = 0u64;
    let mut b = Bounds3::empty();
    for i in infos {
        total += i.count?;
        b = b.union(&i.bounds?);
    }
    Some((total, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_of(points: &[[f64; 3]], hint: Option<Bounds3>, chunk: usize) -> DensityGrid {
        let mut g = GridBuilder::new(hint);
        for c in points.chunks(chunk) {
            let mut b = Bounds3::empty();
            for p in c {
                b.extend(*p);
            }
            g.add_chunk(c, &b);
        }
        g.finish()
    }

    #[test]
    fn grid_does_not_depend_on_chunking() {
        // A sweep that starts small and grows forces several merges.
        let pts: Vec<[f64; 3]> = (0..20_000)
            .map(|k| {
                let t = k as f64;
                [t * 0.37 % 1000.0 * (t / 20_000.0), (t * 0.11) % 700.0, 0.0]
            })
            .collect();
        let a = grid_of(&pts, None, 100);
        let b = grid_of(&pts, None, 7);
        let c = grid_of(&pts, None, 20_000);
        assert_eq!(a.total(), 20_000);
        assert!(a.nx as i64 <= GRID_MAX_CELLS && a.ny as i64 <= GRID_MAX_CELLS);
        // Same lattice and same counts after aligning the ranges.
        assert_eq!(a.cell, b.cell);
        assert_eq!(a, b);
        assert_eq!(a, c);
        // With header bounds the side is extent / cells.
        let mut hb = Bounds3::empty();
        for p in &pts {
            hb.extend(*p);
        }
        let d = grid_of(&pts, Some(hb), 100);
        assert_eq!(d.total(), 20_000);
        assert!(d.cell <= a.cell);
        for g in [&a, &d] {
            for p in &pts {
                let i = ((p[0] - g.origin[0]) / g.cell).floor() as i64 - g.i0;
                let j = ((p[1] - g.origin[1]) / g.cell).floor() as i64 - g.j0;
                assert!(i >= 0 && (i as usize) < g.nx && j >= 0 && (j as usize) < g.ny);
            }
        }
    }

    #[test]
    fn estimate_of_whole_grid_is_total() {
        let pts: Vec<[f64; 3]> = (0..1000)
            .map(|k| [(k % 37) as f64, (k / 37) as f64, 0.0])
            .collect();
        let g = grid_of(&pts, None, 1000);
        let e = g.estimate(-1.0, 100.0, -1.0, 100.0);
        assert!((e - 1000.0).abs() < 1e-9, "{e}");
        // Half the x range holds about half the points (uniform columns).
        let h = g.estimate(0.0, 18.0, -1.0, 100.0);
        assert!((h - 1000.0 * 18.5 / 37.0).abs() < 40.0, "{h}");
    }
}
