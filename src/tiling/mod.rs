//! The out-of-core split: scan, plan, bucket, spill files and the manifest.
//!
//! Owns: turning one or more point sources far larger than RAM into a work
//! directory of per-tile spill files that the tile stage loads one at a time.
//! Does not own: reading files (that is [`crate::io`]; this module only sees
//! [`PointSource`]s handed out by an [`Opener`]), and nothing here knows any
//! geometry beyond boxes.
//!
//! The stages, each restartable and each reading and writing the work
//! directory:
//!
//! | stage | streams? | module | writes |
//! |---|---|---|---|
//! | scan | one streaming pass | [`mod@scan`] | `scan.json` (via plan) |
//! | plan | in memory (density grid only) | [`mod@plan`] | `manifest.json` |
//! | bucket | one streaming pass | [`mod@bucket`] | `spill/*.pgspill`, `bucket.json` |
//!
//! Work directory layout (version 1; later stages add their own folders):
//!
//! ```text
//! DIR/scan.json           scan result with the density grid (plan's cache)
//! DIR/manifest.json       the tile plan: inputs, quantization, tiles
//! DIR/spill/tNNNNNN.pgspill  one spill file per tile (format: spill module)
//! DIR/bucket.json         bucket's done marker: per-tile counts and sizes
//! DIR/.bucket.staging/    bucket's scratch while it runs; discarded on rerun
//! DIR/.lock, DIR/locks/   the work-directory and tile locks ([`lock`])
//! ```
//!
//! Every file is written under a temporary name and renamed, and the spill
//! folder is renamed into place as a whole before `bucket.json` appears, so a
//! killed run leaves either nothing that looks finished or a finished stage.

pub mod bucket;
pub mod index;
pub mod lock;
pub mod manifest;
pub mod plan;
pub mod probe;
pub mod scan;
pub mod spill;

use std::path::{Path, PathBuf};

use crate::io::{PointSource, ReadError, ReadOptions, WriteError};

pub use bucket::{bucket, BucketOptions, BucketReport};
pub use index::TileIndex;
pub use lock::WorkLock;
pub use manifest::{BucketRecord, Manifest, TileRecord};
pub use plan::{plan, plan_work_dir, PlanOptions, PlanReport, PlanSummary};
pub use scan::{scan, DensityGrid, ScanResult};
pub use spill::{read_tile, SpillReader, TilePoints};

/// Opens one input by path with read options (the class filter). The binary
/// passes [`crate::io::open_points`]; tests pass closures over in-memory
/// sources. Bucket opens the inputs with the class filter recorded in the
/// manifest, so both passes see the same points.
pub type Opener<'a> =
    &'a (dyn Fn(&Path, &ReadOptions) -> Result<Box<dyn PointSource>, ReadError> + Sync);

/// Tunables of the split, in one place.
pub mod consts {
    /// Density-grid cells along the longer axis at most; the grid coarsens
    /// by doubling its cell size when the data outgrow it. 512² u64 = 2 MiB.
    pub const GRID_MAX_CELLS: i64 = 512;
    /// Points per spill block (a block is the unit of compression and of
    /// streaming reads).
    pub const BLOCK_POINTS: usize = 65_536;
    /// Most points per chunk that bucket asks its sources for; small so that
    /// the chunks in flight between threads stay a few MiB (bucket shrinks
    /// it further for small memory budgets).
    pub const BUCKET_CHUNK_POINTS: usize = 65_536;
    /// Bytes a point costs while in flight in bucket: world xyz 24, normal
    /// 12, class 1, quantized xyz 24, tile targets and offsets about 11.
    pub const CHUNK_BYTES_PER_POINT: u64 = 72;
    /// Chunks queued between the reader and the routing workers.
    pub const READ_QUEUE: usize = 2;
    /// Memory budget of bucket when `tiling.memory_mib = 0`. Fixed rather
    /// than a share of the machine's RAM so that spill bytes do not depend on
    /// the machine.
    pub const DEFAULT_BUCKET_MIB: u64 = 1024;
    /// Estimated bytes the tile stage holds per point (core and halo): f64
    /// position 24, f64 normal 24, k-d tree copy of the position plus its
    /// u32 item 28, patch assignment and flags 8, neighbour lists and
    /// scratch 44. Used for the plan's memory estimate only.
    pub const TILE_BYTES_PER_POINT: u64 = 128;
    /// More tiles than this is refused (raise `tiling.max_tile_points`).
    pub const MAX_TILES: usize = 65_536;
    /// Fallback quantum for inputs without scale/offset (PLY, XYZ, memory):
    /// 0.1 mm if the unit is metres, finer for small extents (see
    /// `plan::choose_quantization`).
    pub const FALLBACK_SCALE: f64 = 1e-4;
}

/// File names inside a work directory.
pub mod layout {
    pub const SCAN: &str = "scan.json";
    pub const MANIFEST: &str = "manifest.json";
    pub const SPILL_DIR: &str = "spill";
    pub const BUCKET_DONE: &str = "bucket.json";
    pub const BUCKET_STAGING: &str = ".bucket.staging";

    /// Spill file name of a tile.
    pub fn spill_name(tile: u32) -> String {
        format!("t{tile:06}.pgspill")
    }
}

/// Errors of the tiling stages. Variants carry the offending values and name
/// the file where there is one.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TilingError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("{path}: {source}")]
    Fs {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the inputs hold no points{}", if *.filtered { " (after the class filter)" } else { "" })]
    NoPoints { filtered: bool },
    #[error("{option} = {value}: {reason}")]
    BadOption {
        option: String,
        value: String,
        reason: String,
    },
    #[error("halo width {halo:.4} is at least half the tile size {tile_side:.4}{hint}")]
    HaloTooWide {
        halo: f64,
        tile_side: f64,
        hint: String,
    },
    #[error("cannot split tile [{x0:.3}, {x1:.3}] x [{y0:.3}, {y1:.3}] (about {estimate} points with halo) below tiling.max_tile_points = {budget}: a smaller tile would be under twice the halo width {halo:.4}; raise tiling.max_tile_points or lower tiling.halo_factor / patch.sigma")]
    CannotMeetBudget {
        x0: f64,
        x1: f64,
        y0: f64,
        y1: f64,
        estimate: u64,
        budget: u64,
        halo: f64,
    },
    #[error("the plan needs {tiles} tiles, more than {max}; raise tiling.max_tile_points")]
    TooManyTiles { tiles: usize, max: usize },
    #[error("{path}: {what} changed since plan; rerun `patchgraph plan`")]
    InputChanged { path: PathBuf, what: String },
    #[error("{path}: {message}")]
    Manifest { path: PathBuf, message: String },
    #[error("{work}: {message}")]
    Stage { work: PathBuf, message: String },
    #[error("tile {tile} does not exist (the plan has {tiles} tiles)")]
    NoSuchTile { tile: u32, tiles: usize },
    #[error("{path}: corrupt spill file: {message}")]
    Spill { path: PathBuf, message: String },
    #[error("{path}: point ({x}, {y}, {z}) {reason}")]
    PointOutOfRange {
        path: PathBuf,
        x: f64,
        y: f64,
        z: f64,
        reason: String,
    },
    /// Another process holds the work directory (or the tile) in a way
    /// this stage cannot share ([`lock`]); nothing was changed.
    #[error("{}: {what} is in use by {holder}; refused before changing anything (lock file {})", work.display(), lock.display())]
    Busy {
        work: PathBuf,
        /// "the work directory" or "tile N".
        what: String,
        /// Who holds it: the holder's line ("pid P on host H since T UTC: COMMAND").
        holder: String,
        lock: PathBuf,
    },
}

impl TilingError {
    pub(crate) fn fs(path: &Path, source: std::io::Error) -> TilingError {
        TilingError::Fs {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// FNV-1a, 64 bit: a stable hash for change detection (config, manifest).
/// Not cryptographic; stable across Rust versions, unlike `DefaultHasher`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Creates a directory (and parents), naming it in the error.
pub(crate) fn create_dir(path: &Path) -> Result<(), TilingError> {
    std::fs::create_dir_all(path).map_err(|e| TilingError::fs(path, e))
}

/// Removes a file or directory tree if it exists.
pub(crate) fn remove_any(path: &Path) -> Result<(), TilingError> {
    let r = match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => Err(e),
        Ok(m) if m.is_dir() => std::fs::remove_dir_all(path),
        Ok(_) => std::fs::remove_file(path),
    };
    r.map_err(|e| TilingError::fs(path, e))
}

/// fsyncs a directory so a rename inside it is durable.
pub(crate) fn sync_dir(path: &Path) -> Result<(), TilingError> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(|e| TilingError::fs(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_matches_reference_vectors() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
