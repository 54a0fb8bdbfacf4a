//! The work directory's JSON records: `manifest.json` (the plan) and
//! `bucket.json` (bucket's done marker). Both are versioned; readers refuse
//! a format name or version they do not know rather than guess.
//!
//! `manifest.json`, version 1 (all lengths in input units, boxes in world
//! coordinates):
//!
//! - `format` = `"patchgraph-manifest"`, `version` = 1, `created_by`.
//! - `config_hash`: FNV-1a 64 of the fields that shape the split (see
//!   [`split_config_hash`]), so later stages can tell a stale plan.
//! - `classes`: the class filter both passes read with.
//! - `inputs`: each input's path, size and mtime, format, header and
//!   observed counts and bounds, quantization, CRS, optional columns.
//! - `total_points`, `bounds`: over all inputs.
//! - `quantization`: the spill quantum (`scale`) and the global `origin`:
//!   a point is stored as `q = round((p - origin) / scale)`; `lossless`
//!   says whether every input's own integers map exactly onto that lattice,
//!   else `max_error` (= scale / 2) bounds the error per axis.
//! - `crs`: the first input's CRS (inputs that disagree give a plan warning).
//! - `sigma`, `sigma_source` (`"config"`, `"probe"` or `"density"`), `halo`
//!   (width); `spacing` and `noise` the probe measured;
//!   `keep_strong_short_lines` (present only when true) when the probe
//!   refined σ for short creases and the tiles keep the short lines that
//!   are clear breaks.
//! - `columns`: whether spill files carry normals / classifications.
//! - `zstd_level`, `block_points`: spill encoding parameters.
//! - `tiles`: `id` (0-based, row-major by core min corner), `core` and
//!   `halo` boxes, `expected_core` / `expected_halo` (plan estimates from
//!   the density grid), `q_origin` (tile origin in quanta from the global
//!   origin) and `coord_bytes` (4 or 8: width of the tile-local integers).
//!
//! Core boxes partition the bounds' XY rectangle: a point belongs to the
//! core of exactly one tile (half-open `[min, max)` boxes, closed at the
//! global maximum edge; see [`super::TileIndex`]), and to the halo of every
//! other tile whose closed halo box holds its XY. Z is not split.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::scan::InputScan;
use super::{layout, TilingError};
use crate::config::{Config, Length};
use crate::geom::Bounds3;
use crate::io::atomic::write_atomic;
use crate::io::Crs;

pub const MANIFEST_FORMAT: &str = "patchgraph-manifest";
pub const MANIFEST_VERSION: u32 = 1;
pub const BUCKET_FORMAT: &str = "patchgraph-bucket";
pub const BUCKET_VERSION: u32 = 1;

/// The spill quantization shared by all tiles.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpillQuantization {
    pub scale: [f64; 3],
    pub origin: [f64; 3],
    pub lossless: bool,
    pub max_error: [f64; 3],
}

impl SpillQuantization {
    /// The integer of world coordinate `v` on axis `a`.
    pub fn quantize(&self, a: usize, v: f64) -> i64 {
        ((v - self.origin[a]) / self.scale[a]).round() as i64
    }
}

/// Which optional per-point columns spill files carry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Columns {
    pub normals: bool,
    pub classification: bool,
}

/// One tile of the plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TileRecord {
    pub id: u32,
    pub core: Bounds3,
    pub halo: Bounds3,
    pub expected_core: u64,
    pub expected_halo: u64,
    pub q_origin: [i64; 3],
    pub coord_bytes: u8,
}

/// The plan, as written to `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub created_by: String,
    pub config_hash: String,
    /// The class filter both passes read with (empty: all points).
    pub classes: Vec<u8>,
    pub inputs: Vec<InputScan>,
    pub total_points: u64,
    pub bounds: Bounds3,
    pub quantization: SpillQuantization,
    pub crs: Option<Crs>,
    pub sigma: f64,
    pub sigma_source: String,
    /// The median nearest-neighbour spacing measured with a probed σ; the
    /// tiles scale the isolated-point rule by it
    /// ([`crate::patch::outliers`]). Absent otherwise: each tile measures
    /// its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spacing: Option<f64>,
    /// The noise level every tile tests against (`patch.noise`, or the
    /// probe's measurement). Absent when neither gave one: each tile then
    /// measures its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<f64>,
    /// σ was refined for creases shorter than the prune length: every tile
    /// keeps the short lines that are clear breaks
    /// ([`crate::feature::ShortLines::KeepStrong`]). Absent when false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_strong_short_lines: bool,
    pub halo: f64,
    pub max_tile_points: u64,
    /// `"kd"` (refined from the density grid) or `"regular NxM"`.
    pub layout: String,
    pub columns: Columns,
    pub zstd_level: i32,
    pub block_points: usize,
    pub tiles: Vec<TileRecord>,
}

/// Per-tile result of bucket.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BucketTile {
    pub id: u32,
    /// File name inside `spill/`.
    pub file: String,
    pub core_points: u64,
    pub halo_points: u64,
    pub bytes: u64,
    pub blocks: u64,
}

/// `bucket.json`: written last, so its presence means bucket finished.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BucketRecord {
    pub format: String,
    pub version: u32,
    /// FNV-1a 64 of the `manifest.json` bytes this bucket pass followed.
    pub manifest_hash: String,
    pub points_read: u64,
    pub tiles: Vec<BucketTile>,
}

/// Hash of the configuration fields that shape the split: the class
/// filter, σ and its factor, the tile budget, the halo factor and the zstd
/// level. Other sections can change without invalidating a work directory.
pub fn split_config_hash(cfg: &Config) -> String {
    let sigma = match cfg.patch.sigma {
        Length::Auto => "auto".to_string(),
        Length::Value(v) => format!("{v:e}"),
    };
    let text = format!(
        "classes={:?};sigma={sigma};sigma_factor={:e};max_tile_points={};halo_factor={:e};zstd_level={}",
        cfg.input.classes,
        cfg.patch.sigma_factor,
        cfg.tiling.max_tile_points,
        cfg.tiling.halo_factor,
        cfg.tiling.zstd_level
    );
    format!("fnv1a64:{:016x}", super::fnv1a64(text.as_bytes()))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<(T, Vec<u8>), TilingError> {
    let bytes = std::fs::read(path).map_err(|e| TilingError::fs(path, e))?;
    let v = serde_json::from_slice(&bytes).map_err(|e| TilingError::Manifest {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok((v, bytes))
}

fn check_format(
    path: &Path,
    format: &str,
    version: u32,
    want: &str,
    want_v: u32,
) -> Result<(), TilingError> {
    if format != want || version != want_v {
        return Err(TilingError::Manifest {
            path: path.to_path_buf(),
            message: format!(
                "is {format} version {version}; this build reads {want} version {want_v}"
            ),
        });
    }
    Ok(())
}

impl Manifest {
    pub fn path(work: &Path) -> PathBuf {
        work.join(layout::MANIFEST)
    }

    /// Loads `work/manifest.json` and the hash of its bytes.
    pub fn load(work: &Path) -> Result<(Manifest, String), TilingError> {
        let path = Manifest::path(work);
        if !path.exists() {
            return Err(TilingError::Stage {
                work: work.to_path_buf(),
                message: "no manifest.json: run `patchgraph plan INPUT... --work DIR` first".into(),
            });
        }
        let (m, bytes): (Manifest, _) = read_json(&path)?;
        check_format(
            &path,
            &m.format,
            m.version,
            MANIFEST_FORMAT,
            MANIFEST_VERSION,
        )?;
        Ok((m, format!("fnv1a64:{:016x}", super::fnv1a64(&bytes))))
    }

    /// The JSON bytes written for this manifest.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = serde_json::to_vec_pretty(self).unwrap_or_default();
        v.push(b'\n');
        v
    }

    /// Writes `work/manifest.json` atomically; returns the hash of its bytes.
    pub fn save(&self, work: &Path) -> Result<String, TilingError> {
        let bytes = self.to_bytes();
        write_atomic(&Manifest::path(work), &bytes)?;
        Ok(format!("fnv1a64:{:016x}", super::fnv1a64(&bytes)))
    }

    pub fn tile(&self, id: u32) -> Result<&TileRecord, TilingError> {
        self.tiles
            .get(id as usize)
            .filter(|t| t.id == id)
            .ok_or(TilingError::NoSuchTile {
                tile: id,
                tiles: self.tiles.len(),
            })
    }

    /// The point-to-tile lookup for this plan.
    pub fn index(&self) -> Result<super::TileIndex, TilingError> {
        super::TileIndex::new(&self.tiles)
    }

    /// World coordinates of a tile's origin.
    pub fn tile_origin(&self, t: &TileRecord) -> [f64; 3] {
        let q = &self.quantization;
        [0, 1, 2].map(|a| q.origin[a] + q.scale[a] * t.q_origin[a] as f64)
    }
}

impl BucketRecord {
    pub fn path(work: &Path) -> PathBuf {
        work.join(layout::BUCKET_DONE)
    }

    /// Loads `work/bucket.json` if it exists.
    pub fn load(work: &Path) -> Result<Option<BucketRecord>, TilingError> {
        let path = BucketRecord::path(work);
        if !path.exists() {
            return Ok(None);
        }
        let (r, _): (BucketRecord, _) = read_json(&path)?;
        check_format(&path, &r.format, r.version, BUCKET_FORMAT, BUCKET_VERSION)?;
        Ok(Some(r))
    }

    /// Tile ids by actual size (core + halo), largest first (ties: lower id
    /// first), so a scheduler does not start the big tile last.
    pub fn largest_first(&self) -> Vec<u32> {
        let mut v: Vec<(u64, u32)> = self
            .tiles
            .iter()
            .map(|t| (t.core_points + t.halo_points, t.id))
            .collect();
        v.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
        v.into_iter().map(|(_, id)| id).collect()
    }

    pub fn save(&self, work: &Path) -> Result<(), TilingError> {
        let mut bytes = serde_json::to_vec_pretty(self).unwrap_or_default();
        bytes.push(b'\n');
        write_atomic(&BucketRecord::path(work), &bytes)?;
        Ok(())
    }
}
