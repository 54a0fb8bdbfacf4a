//! Spill files: one per tile, holding the tile's core and halo points as
//! tile-local integers, in byte-shuffled zstd blocks; and their reader.
//!
//! Format version 1, all integers little-endian:
//!
//! ```text
//! header (88 bytes)
//!   0  [u8; 8]   magic  b"PGSPILL\0"
//!   8  u16       version = 1
//!  10  u8        coord_bytes: 4 (i32) or 8 (i64) per axis
//!  11  u8        columns: bit 0 classification, bit 1 normals
//!  12  u32       tile id
//!  16  [f64; 3]  global origin (world)
//!  40  [f64; 3]  scale (world units per quantum)
//!  64  [i64; 3]  q_origin: tile origin in quanta from the global origin
//! blocks, each
//!   u32 n (> 0) points, u32 raw_len, u32 compressed_len, then one zstd frame
//!   (with checksum) of raw_len bytes:
//!     x, y, z      n × coord_bytes each: per axis the local integer
//!                  l = q − q_origin, delta-coded in block order
//!                  (d_i = l_i − l_(i−1), l_(−1) = 0, wrapping in the
//!                  coord_bytes width), zigzagged ((d << 1) ^ (d >> bits−1)),
//!                  little-endian, byte-shuffled (all first bytes, then all
//!                  second bytes, ...)
//!     flags        n × u8: bit 0 = core point (else halo); other bits 0
//!     class        n × u8, if columns bit 0
//!     nx, ny, nz   n × f32 each, byte-shuffled, if columns bit 1
//! trailer
//!   u32 0, u64 total points, u64 core points
//! ```
//!
//! World coordinate of a point: `origin + scale · (q_origin + local)`; the
//! tile-local frame is `scale · local` (exact integer difference, one
//! rounding), so UTM-sized inputs lose nothing. A reader checks magic,
//! version, block checksums and the trailer counts, so a torn or foreign
//! file is an error, never silently short.

use std::fs::File;
use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};

use super::manifest::{BucketRecord, Manifest};
use super::{layout, TilingError};
use crate::geom::Bounds3;

pub const SPILL_MAGIC: &[u8; 8] = b"PGSPILL\0";
pub const SPILL_VERSION: u16 = 1;
pub const HEADER_LEN: usize = 88;
/// Largest block a reader accepts (writers use at most the manifest's
/// `block_points`, 65 536 by default).
pub const MAX_BLOCK_POINTS: usize = 1 << 22;
const COL_CLASS: u8 = 1;
const COL_NORMALS: u8 = 2;

/// The fixed header of a spill file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpillHeader {
    pub tile: u32,
    pub coord_bytes: u8,
    pub classification: bool,
    pub normals: bool,
    pub origin: [f64; 3],
    pub scale: [f64; 3],
    pub q_origin: [i64; 3],
}

impl SpillHeader {
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..8].copy_from_slice(SPILL_MAGIC);
        b[8..10].copy_from_slice(&SPILL_VERSION.to_le_bytes());
        b[10] = self.coord_bytes;
        b[11] = (if self.classification { COL_CLASS } else { 0 })
            | (if self.normals { COL_NORMALS } else { 0 });
        b[12..16].copy_from_slice(&self.tile.to_le_bytes());
        for a in 0..3 {
            b[16 + 8 * a..24 + 8 * a].copy_from_slice(&self.origin[a].to_le_bytes());
            b[40 + 8 * a..48 + 8 * a].copy_from_slice(&self.scale[a].to_le_bytes());
            b[64 + 8 * a..72 + 8 * a].copy_from_slice(&self.q_origin[a].to_le_bytes());
        }
        b
    }

    fn parse(b: &[u8; HEADER_LEN]) -> Result<SpillHeader, String> {
        if &b[0..8] != SPILL_MAGIC {
            return Err("not a patchgraph spill file (bad magic)".into());
        }
        let version = u16::from_le_bytes([b[8], b[9]]);
        if version != SPILL_VERSION {
            return Err(format!(
                "spill format version {version}; this build reads version {SPILL_VERSION}"
            ));
        }
        let coord_bytes = b[10];
        if coord_bytes != 4 && coord_bytes != 8 {
            return Err(format!("coord_bytes = {coord_bytes}, expected 4 or 8"));
        }
        if b[11] & !(COL_CLASS | COL_NORMALS) != 0 {
            return Err(format!("unknown column bits {:#04x}", b[11]));
        }
        let f = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().unwrap_or([0; 8]));
        let i = |o: usize| i64::from_le_bytes(b[o..o + 8].try_into().unwrap_or([0; 8]));
        Ok(SpillHeader {
            tile: u32::from_le_bytes([b[12], b[13], b[14], b[15]]),
            coord_bytes,
            classification: b[11] & COL_CLASS != 0,
            normals: b[11] & COL_NORMALS != 0,
            origin: [f(16), f(24), f(32)],
            scale: [f(40), f(48), f(56)],
            q_origin: [i(64), i(72), i(80)],
        })
    }

    /// Raw (uncompressed) bytes of a block of `n` points.
    pub fn raw_len(&self, n: usize) -> usize {
        n * (3 * self.coord_bytes as usize
            + 1
            + usize::from(self.classification)
            + if self.normals { 12 } else { 0 })
    }
}

/// Columns of a block of points in a tile's local integer frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SpillBlock {
    /// q − q_origin per axis.
    pub local: Vec<[i64; 3]>,
    pub is_core: Vec<bool>,
    /// Empty unless the file carries classifications.
    pub classification: Vec<u8>,
    /// Empty unless the file carries normals.
    pub normals: Vec<[f32; 3]>,
}

impl SpillBlock {
    pub fn len(&self) -> usize {
        self.local.len()
    }
    pub fn is_empty(&self) -> bool {
        self.local.is_empty()
    }
    pub fn clear(&mut self) {
        self.local.clear();
        self.is_core.clear();
        self.classification.clear();
        self.normals.clear();
    }
}

// Zigzag maps small signed deltas to small unsigned words (0, -1, 1, -2 →
// 0, 1, 2, 3), so the shuffled high-byte planes are mostly zeros.
fn zigzag32(d: i32) -> u32 {
    ((d << 1) ^ (d >> 31)) as u32
}
fn unzigzag32(z: u32) -> i32 {
    ((z >> 1) as i32) ^ -((z & 1) as i32)
}
fn zigzag64(d: i64) -> u64 {
    ((d << 1) ^ (d >> 63)) as u64
}
fn unzigzag64(z: u64) -> i64 {
    ((z >> 1) as i64) ^ -((z & 1) as i64)
}

/// Appends `vals` as byte-shuffled little-endian words of `W` bytes.
fn shuffle_into<const W: usize>(out: &mut Vec<u8>, vals: impl Iterator<Item = [u8; W]> + Clone) {
    for k in 0..W {
        out.extend(vals.clone().map(|v| v[k]));
    }
}

/// Reads `n` byte-shuffled words of `W` bytes from the front of `raw`.
fn unshuffle<const W: usize>(raw: &[u8], n: usize) -> impl Iterator<Item = [u8; W]> + '_ {
    (0..n).map(move |i| {
        let mut w = [0u8; W];
        for (k, b) in w.iter_mut().enumerate() {
            *b = raw[k * n + i];
        }
        w
    })
}

/// Encodes and compresses one block; appends the block record (header and
/// zstd frame) to `out`. Local coordinates must fit `coord_bytes`.
pub fn encode_block(
    h: &SpillHeader,
    block: &SpillBlock,
    zstd: &mut zstd::bulk::Compressor<'static>,
    raw: &mut Vec<u8>,
    out: &mut Vec<u8>,
) -> std::io::Result<()> {
    let n = block.len();
    raw.clear();
    for a in 0..3 {
        if h.coord_bytes == 4 {
            let col = block.local.iter().scan(0i32, move |prev, p| {
                let v = p[a] as i32;
                let d = v.wrapping_sub(*prev);
                *prev = v;
                Some(zigzag32(d).to_le_bytes())
            });
            shuffle_into(raw, col);
        } else {
            let col = block.local.iter().scan(0i64, move |prev, p| {
                let d = p[a].wrapping_sub(*prev);
                *prev = p[a];
                Some(zigzag64(d).to_le_bytes())
            });
            shuffle_into(raw, col);
        }
    }
    raw.extend(block.is_core.iter().map(|&c| u8::from(c)));
    if h.classification {
        raw.extend_from_slice(&block.classification);
    }
    if h.normals {
        for a in 0..3 {
            shuffle_into(raw, block.normals.iter().map(move |v| v[a].to_le_bytes()));
        }
    }
    debug_assert_eq!(raw.len(), h.raw_len(n));
    let comp = zstd.compress(raw)?;
    out.extend_from_slice(&(n as u32).to_le_bytes());
    out.extend_from_slice(&(raw.len() as u32).to_le_bytes());
    out.extend_from_slice(&(comp.len() as u32).to_le_bytes());
    out.extend_from_slice(&comp);
    Ok(())
}

/// The trailer closing a spill file.
pub fn trailer(total: u64, core: u64) -> [u8; 20] {
    let mut b = [0u8; 20];
    b[4..12].copy_from_slice(&total.to_le_bytes());
    b[12..20].copy_from_slice(&core.to_le_bytes());
    b
}

/// A zstd compressor set up the way spill files want (checksummed frames).
pub fn compressor(level: i32) -> std::io::Result<zstd::bulk::Compressor<'static>> {
    let mut c = zstd::bulk::Compressor::new(level)?;
    c.set_parameter(zstd::zstd_safe::CParameter::ChecksumFlag(true))?;
    Ok(c)
}

/// Streaming reader of one spill file, a block at a time.
pub struct SpillReader {
    path: PathBuf,
    file: BufReader<File>,
    header: SpillHeader,
    zstd: zstd::bulk::Decompressor<'static>,
    comp: Vec<u8>,
    raw: Vec<u8>,
    total: u64,
    core: u64,
    done: bool,
}

impl SpillReader {
    pub fn open(path: &Path) -> Result<SpillReader, TilingError> {
        let f = File::open(path).map_err(|e| TilingError::fs(path, e))?;
        let mut file = BufReader::with_capacity(1 << 20, f);
        let mut hb = [0u8; HEADER_LEN];
        file.read_exact(&mut hb).map_err(|e| TilingError::Spill {
            path: path.to_path_buf(),
            message: format!("cannot read header: {e}"),
        })?;
        let header = SpillHeader::parse(&hb).map_err(|message| TilingError::Spill {
            path: path.to_path_buf(),
            message,
        })?;
        let zstd = zstd::bulk::Decompressor::new().map_err(|e| TilingError::fs(path, e))?;
        Ok(SpillReader {
            path: path.to_path_buf(),
            file,
            header,
            zstd,
            comp: Vec::new(),
            raw: Vec::new(),
            total: 0,
            core: 0,
            done: false,
        })
    }

    pub fn header(&self) -> &SpillHeader {
        &self.header
    }

    fn corrupt(&self, message: String) -> TilingError {
        TilingError::Spill {
            path: self.path.clone(),
            message,
        }
    }

    fn read_u32(&mut self) -> Result<u32, TilingError> {
        let mut b = [0u8; 4];
        self.file
            .read_exact(&mut b)
            .map_err(|e| self.corrupt(format!("truncated after {} points: {e}", self.total)))?;
        Ok(u32::from_le_bytes(b))
    }

    /// Clears `block` and fills it with the next block. `Ok(false)` at the
    /// end of the file, after the trailer has been checked.
    pub fn read_block(&mut self, block: &mut SpillBlock) -> Result<bool, TilingError> {
        block.clear();
        if self.done {
            return Ok(false);
        }
        let n = self.read_u32()? as usize;
        if n == 0 {
            let mut b = [0u8; 16];
            self.file
                .read_exact(&mut b)
                .map_err(|e| self.corrupt(format!("truncated trailer: {e}")))?;
            let total = u64::from_le_bytes(b[0..8].try_into().unwrap_or([0; 8]));
            let core = u64::from_le_bytes(b[8..16].try_into().unwrap_or([0; 8]));
            if total != self.total || core != self.core {
                return Err(self.corrupt(format!(
                    "trailer says {total} points ({core} core), blocks hold {} ({})",
                    self.total, self.core
                )));
            }
            let mut extra = [0u8; 1];
            if self
                .file
                .read(&mut extra)
                .map_err(|e| TilingError::fs(&self.path, e))?
                != 0
            {
                return Err(self.corrupt("bytes after the trailer".into()));
            }
            self.done = true;
            return Ok(false);
        }
        if n > MAX_BLOCK_POINTS {
            return Err(self.corrupt(format!("block of {n} points (at most {MAX_BLOCK_POINTS})")));
        }
        let raw_len = self.read_u32()? as usize;
        let comp_len = self.read_u32()? as usize;
        // zstd never expands by more than a small fraction; a larger length
        // is corruption, and refusing it avoids a huge allocation.
        if comp_len > raw_len + raw_len / 64 + 1024 {
            return Err(self.corrupt(format!(
                "block of {raw_len} bytes claims {comp_len} compressed"
            )));
        }
        if raw_len != self.header.raw_len(n) {
            return Err(self.corrupt(format!(
                "block of {n} points has raw_len {raw_len}, expected {}",
                self.header.raw_len(n)
            )));
        }
        self.comp.resize(comp_len, 0);
        let mut comp = std::mem::take(&mut self.comp);
        let r = self.file.read_exact(&mut comp);
        self.comp = comp;
        r.map_err(|e| self.corrupt(format!("truncated block after {} points: {e}", self.total)))?;
        self.raw.clear();
        self.raw.reserve(raw_len);
        let got = self
            .zstd
            .decompress_to_buffer(&self.comp[..], &mut self.raw)
            .map_err(|e| TilingError::Spill {
                path: self.path.clone(),
                message: format!("block after {} points: {e}", self.total),
            })?;
        if got != raw_len {
            return Err(self.corrupt(format!(
                "block decompressed to {got} bytes, expected {raw_len}"
            )));
        }
        let h = self.header;
        let raw = &self.raw[..];
        let cb = h.coord_bytes as usize;
        block.local.resize(n, [0; 3]);
        for a in 0..3 {
            let col = &raw[a * n * cb..(a + 1) * n * cb];
            if cb == 4 {
                let mut prev = 0i32;
                for (p, w) in block.local.iter_mut().zip(unshuffle::<4>(col, n)) {
                    prev = prev.wrapping_add(unzigzag32(u32::from_le_bytes(w)));
                    p[a] = i64::from(prev);
                }
            } else {
                let mut prev = 0i64;
                for (p, w) in block.local.iter_mut().zip(unshuffle::<8>(col, n)) {
                    prev = prev.wrapping_add(unzigzag64(u64::from_le_bytes(w)));
                    p[a] = prev;
                }
            }
        }
        let mut o = 3 * n * cb;
        block
            .is_core
            .extend(raw[o..o + n].iter().map(|&f| f & 1 != 0));
        o += n;
        if h.classification {
            block.classification.extend_from_slice(&raw[o..o + n]);
            o += n;
        }
        if h.normals {
            block.normals.resize(n, [0.0; 3]);
            for a in 0..3 {
                let col = &raw[o + a * n * 4..o + (a + 1) * n * 4];
                for (v, w) in block.normals.iter_mut().zip(unshuffle::<4>(col, n)) {
                    v[a] = f32::from_le_bytes(w);
                }
            }
        }
        self.total += n as u64;
        self.core += block.is_core.iter().filter(|&&c| c).count() as u64;
        Ok(true)
    }
}

/// One tile's points, ready for the tile stage.
#[derive(Clone, Debug, PartialEq)]
pub struct TilePoints {
    pub tile: u32,
    /// World coordinates of the tile-local frame's origin.
    pub origin: [f64; 3],
    /// The quantum per axis: local coordinates are exact multiples of it.
    pub scale: [f64; 3],
    /// Tile origin in quanta from the manifest's global origin.
    pub q_origin: [i64; 3],
    /// Core and halo boxes in world coordinates (from the manifest).
    pub core: Bounds3,
    pub halo: Bounds3,
    /// Positions in the tile-local frame (world − origin).
    pub points_local: Vec<[f64; 3]>,
    pub is_core: Vec<bool>,
    /// Empty unless the inputs had classifications.
    pub classification: Vec<u8>,
    /// Empty unless the inputs had normals.
    pub normals: Vec<[f32; 3]>,
}

impl TilePoints {
    pub fn len(&self) -> usize {
        self.points_local.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points_local.is_empty()
    }

    /// Keeps the points `keep` marks, with their attributes, in order.
    pub fn retain(&mut self, keep: &[bool]) {
        fn sieve<T: Copy>(v: &mut Vec<T>, keep: &[bool]) {
            if v.len() == keep.len() {
                let mut k = keep.iter();
                v.retain(|_| k.next().copied().unwrap_or(true));
            }
        }
        sieve(&mut self.points_local, keep);
        sieve(&mut self.is_core, keep);
        sieve(&mut self.classification, keep);
        sieve(&mut self.normals, keep);
    }

    /// Point `i` as integers from the global origin (the exact stored value).
    pub fn quantized(&self, i: usize) -> [i64; 3] {
        let p = self.points_local[i];
        // local = k · scale with |k| < 2^53, so round(local / scale) is k.
        [0, 1, 2].map(|a| self.q_origin[a] + (p[a] / self.scale[a]).round() as i64)
    }

    /// Point `i` in world coordinates.
    pub fn world(&self, i: usize) -> [f64; 3] {
        let p = self.points_local[i];
        [0, 1, 2].map(|a| self.origin[a] + p[a])
    }

    /// Appends a decoded block.
    pub fn push_block(&mut self, b: &SpillBlock) {
        let s = self.scale;
        self.points_local.extend(
            b.local
                .iter()
                .map(|q| [q[0] as f64 * s[0], q[1] as f64 * s[1], q[2] as f64 * s[2]]),
        );
        self.is_core.extend_from_slice(&b.is_core);
        self.classification.extend_from_slice(&b.classification);
        self.normals.extend_from_slice(&b.normals);
    }
}

/// Path of a tile's spill file, after checking that bucket has finished for
/// the current manifest.
pub fn tile_path(work: &Path, tile: u32) -> Result<(Manifest, PathBuf), TilingError> {
    let (m, _, p) = finished_tile(work, tile)?;
    Ok((m, p))
}

/// The manifest, the bucket record and the spill path of a tile of a
/// finished bucket pass.
fn finished_tile(work: &Path, tile: u32) -> Result<(Manifest, BucketRecord, PathBuf), TilingError> {
    let (m, hash) = Manifest::load(work)?;
    m.tile(tile)?;
    let rec = match BucketRecord::load(work)? {
        Some(r) if r.manifest_hash == hash => r,
        Some(_) => {
            return Err(TilingError::Stage {
                work: work.to_path_buf(),
                message: "bucket.json belongs to another plan: rerun `patchgraph bucket`".into(),
            })
        }
        None => {
            return Err(TilingError::Stage {
                work: work.to_path_buf(),
                message: "bucket has not finished: run `patchgraph bucket --work DIR`".into(),
            })
        }
    };
    let p = work.join(layout::SPILL_DIR).join(layout::spill_name(tile));
    Ok((m, rec, p))
}

/// Reads one tile of a finished bucket pass into memory, block by block.
pub fn read_tile(work: &Path, tile: u32) -> Result<TilePoints, TilingError> {
    let (m, done, path) = finished_tile(work, tile)?;
    let rec = m.tile(tile)?;
    // Reserve from the recorded count (capped, in case the record lies).
    let n = done
        .tiles
        .get(tile as usize)
        .map_or(0, |t| t.core_points + t.halo_points)
        .min(1 << 28) as usize;
    let mut r = SpillReader::open(&path)?;
    let h = *r.header();
    if h.tile != tile || h.q_origin != rec.q_origin || h.scale != m.quantization.scale {
        return Err(TilingError::Spill {
            path,
            message: format!(
                "header (tile {}) does not match the manifest's tile {tile}",
                h.tile
            ),
        });
    }
    let mut out = TilePoints {
        tile,
        origin: m.tile_origin(rec),
        scale: h.scale,
        q_origin: h.q_origin,
        core: rec.core,
        halo: rec.halo,
        points_local: Vec::with_capacity(n),
        is_core: Vec::with_capacity(n),
        classification: Vec::with_capacity(if h.classification { n } else { 0 }),
        normals: Vec::with_capacity(if h.normals { n } else { 0 }),
    };
    let mut block = SpillBlock::default();
    while r.read_block(&mut block)? {
        out.push_block(&block);
    }
    Ok(out)
}

/// Writes a whole spill file (header, blocks of at most `block_points`,
/// trailer) to `w`; used by tests and small tools. Returns bytes written.
pub fn write_spill<W: Write>(
    w: &mut W,
    h: &SpillHeader,
    points: &SpillBlock,
    block_points: usize,
    level: i32,
) -> std::io::Result<u64> {
    let mut z = compressor(level)?;
    let mut bytes = h.to_bytes().to_vec();
    let (mut raw, mut b) = (Vec::new(), SpillBlock::default());
    let n = points.len();
    let mut s = 0;
    while s < n {
        let e = (s + block_points.max(1)).min(n);
        b.clear();
        b.local.extend_from_slice(&points.local[s..e]);
        b.is_core.extend_from_slice(&points.is_core[s..e]);
        if h.classification {
            b.classification
                .extend_from_slice(&points.classification[s..e]);
        }
        if h.normals {
            b.normals.extend_from_slice(&points.normals[s..e]);
        }
        encode_block(h, &b, &mut z, &mut raw, &mut bytes)?;
        s = e;
    }
    let core = points.is_core.iter().filter(|&&c| c).count() as u64;
    bytes.extend_from_slice(&trailer(n as u64, core));
    w.write_all(&bytes)?;
    Ok(bytes.len() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(cb: u8, class: bool, normals: bool) -> SpillHeader {
        SpillHeader {
            tile: 7,
            coord_bytes: cb,
            classification: class,
            normals,
            origin: [500_000.0, 5_400_000.0, 100.0],
            scale: [0.001; 3],
            q_origin: [12, -5, 3],
        }
    }

    fn sample(n: usize, big: bool, class: bool, normals: bool) -> SpillBlock {
        let mut b = SpillBlock::default();
        for i in 0..n as i64 {
            let m = if big { 1i64 << 40 } else { 1 };
            b.local
                .push([i * 37 * m - 5, -i * 11, (i * i) % 1001 - 500]);
            b.is_core.push(i % 3 != 0);
            if class {
                b.classification.push((i % 7) as u8);
            }
            if normals {
                b.normals.push([i as f32 * 0.5, -1.0, 0.25]);
            }
        }
        b
    }

    #[test]
    fn spill_round_trips_every_layout() {
        let dir = tempfile::tempdir().unwrap();
        for (cb, big, class, normals) in [
            (4, false, false, false),
            (8, true, true, true),
            (4, false, true, false),
        ] {
            let h = header(cb, class, normals);
            let pts = sample(1000, big, class, normals);
            let path = dir.path().join(format!("t{cb}{class}{normals}.pgspill"));
            let mut f = File::create(&path).unwrap();
            write_spill(&mut f, &h, &pts, 300, 3).unwrap();
            drop(f);
            let mut r = SpillReader::open(&path).unwrap();
            assert_eq!(*r.header(), h);
            let (mut all, mut b, mut blocks) = (SpillBlock::default(), SpillBlock::default(), 0);
            while r.read_block(&mut b).unwrap() {
                blocks += 1;
                all.local.extend_from_slice(&b.local);
                all.is_core.extend_from_slice(&b.is_core);
                all.classification.extend_from_slice(&b.classification);
                all.normals.extend_from_slice(&b.normals);
            }
            assert_eq!(blocks, 4);
            assert_eq!(all, pts);
        }
    }

    #[test]
    fn delta_coding_wraps_at_the_extremes() {
        let dir = tempfile::tempdir().unwrap();
        for cb in [4u8, 8] {
            let (lo, hi) = if cb == 4 {
                (i64::from(i32::MIN), i64::from(i32::MAX))
            } else {
                (i64::MIN, i64::MAX)
            };
            let mut b = SpillBlock::default();
            for v in [lo, hi, lo, 0, -1, hi, hi, lo + 1, 1] {
                b.local.push([v, -v.max(lo + 1), 0]);
                b.is_core.push(v > 0);
            }
            let h = header(cb, false, false);
            let path = dir.path().join(format!("w{cb}.pgspill"));
            let mut f = File::create(&path).unwrap();
            write_spill(&mut f, &h, &b, 4, 3).unwrap();
            drop(f);
            let mut r = SpillReader::open(&path).unwrap();
            let (mut all, mut blk) = (Vec::new(), SpillBlock::default());
            while r.read_block(&mut blk).unwrap() {
                all.extend_from_slice(&blk.local);
            }
            assert_eq!(all, b.local, "coord_bytes {cb}");
        }
    }

    #[test]
    fn torn_and_foreign_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let h = header(4, false, false);
        let mut bytes = Vec::new();
        write_spill(&mut bytes, &h, &sample(500, false, false, false), 200, 1).unwrap();
        let read_all = |b: &[u8]| -> Result<u64, TilingError> {
            let p = dir.path().join("x.pgspill");
            std::fs::write(&p, b).unwrap();
            let mut r = SpillReader::open(&p)?;
            let (mut n, mut blk) = (0, SpillBlock::default());
            while r.read_block(&mut blk)? {
                n += blk.len() as u64;
            }
            Ok(n)
        };
        assert_eq!(read_all(&bytes).unwrap(), 500);
        // Cut anywhere: never a silent short read.
        for cut in [10, HEADER_LEN + 5, bytes.len() / 2, bytes.len() - 1] {
            let e = read_all(&bytes[..cut]).unwrap_err();
            assert!(e.to_string().contains("x.pgspill"), "{e}");
        }
        // A flipped payload byte fails the zstd checksum or the decoder.
        let mut bad = bytes.clone();
        bad[HEADER_LEN + 12 + 20] ^= 0x55;
        assert!(read_all(&bad).is_err());
        let mut foreign = bytes.clone();
        foreign[0] = b'X';
        assert!(read_all(&foreign)
            .unwrap_err()
            .to_string()
            .contains("magic"));
    }
}
