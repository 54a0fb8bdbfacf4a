//! Bucket: one streaming pass that sends every point to its tile's core and
//! to every other tile whose halo holds it, into per-tile spill files.
//!
//! Streams. Threads: one reader (opens the inputs in manifest order and
//! reads chunks) → bounded channel → `workers` routing threads (quantize,
//! look up tiles) → bounded channel → the calling thread, which puts the
//! routed chunks back in read order and appends to per-tile buffers. Because
//! buffering, block boundaries and flushes are decided on that one thread in
//! read order, the spill bytes do not depend on the worker count.
//!
//! Memory budget M = `tiling.memory_mib` (or
//! [`DEFAULT_BUCKET_MIB`] when 0), split
//! in quarters:
//!
//! - per-tile buffers hold at most M/4 of point data (Vec growth slack can
//!   double that: M/2 in allocations). When they would exceed it the largest
//!   buffers are flushed first (ties: lowest tile id) until a quarter of that
//!   share is free. A buffer is also flushed whenever it reaches
//!   [`BLOCK_POINTS`](super::consts::BLOCK_POINTS).
//! - chunks in flight between the threads (at most `6 + 3·workers` of them)
//!   take M/4: the chunk size is M/4 / ((6 + 3·workers) ·
//!   [`CHUNK_BYTES_PER_POINT`]),
//!   clamped to 4 096 ..
//!   [`BUCKET_CHUNK_POINTS`].
//! - the last quarter is for zstd contexts, the manifest and the binary.
//!
//! Neither the chunk size nor the worker count changes the output: every
//! buffering decision is made per point, in read order. Open files: one at a
//! time (a flush opens its tile's file for
//! append and closes it), so thousands of tiles need no raised fd limit.
//!
//! Bucket follows the manifest alone (inputs, class filter, tiles, zstd
//! level); of the configuration it only takes `tiling.memory_mib`.
//!
//! Restart rules: everything is written under `.bucket.staging/`; at the end
//! every file gets its trailer and is fsynced, the folder is renamed to
//! `spill/`, and `bucket.json` is written atomically last. A run that finds
//! `bucket.json` for the current manifest with all its files does nothing;
//! any other run first deletes `bucket.json`, `spill/` and the staging
//! folder and starts clean. One bucket per work directory at a time.

use std::collections::BTreeMap;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crossbeam::channel::{bounded, Receiver, Sender};

use super::consts::{BUCKET_CHUNK_POINTS, CHUNK_BYTES_PER_POINT, DEFAULT_BUCKET_MIB, READ_QUEUE};
use super::index::TileIndex;
use super::manifest::{BucketRecord, BucketTile, Manifest, BUCKET_FORMAT, BUCKET_VERSION};
use super::scan::FileStamp;
use super::spill::{compressor, encode_block, trailer, SpillBlock, SpillHeader};
use super::{layout, Opener, TilingError};
use crate::config::Config;
use crate::io::{PointChunk, ReadOptions};
use crate::progress::Progress;

/// Floor of the per-tile buffer budget, so tiny budgets do not degrade
/// into one flush per point.
const MIN_BUFFER_BYTES: u64 = 4 << 20;

/// Options of the bucket stage that are not configuration.
#[derive(Clone, Debug)]
pub struct BucketOptions {
    /// Routing threads (at least 1). Does not change the output.
    pub workers: usize,
}

impl Default for BucketOptions {
    fn default() -> Self {
        BucketOptions { workers: 1 }
    }
}

/// What bucket did.
#[derive(Clone, Debug, PartialEq)]
pub struct BucketReport {
    /// True if a finished bucket pass for this manifest was found and kept.
    pub skipped: bool,
    pub points_read: u64,
    /// Core plus halo copies written.
    pub points_written: u64,
    pub spill_bytes: u64,
    pub tiles: usize,
    /// Tiles whose actual core + halo count exceeds `max_tile_points`.
    pub over_budget: Vec<(u32, u64)>,
    /// Budget for per-tile buffers (point data bytes) and the peak reached.
    pub buffer_budget: u64,
    pub buffer_peak: u64,
    pub seconds: f64,
}

/// A chunk read from input `input`, number `seq` in read order.
struct Job {
    seq: u64,
    input: usize,
    chunk: PointChunk,
}

/// A routed chunk: global quantized points and, per point, its targets
/// (`targets[offsets[i]..offsets[i + 1]]`, the core tile first).
struct Routed {
    seq: u64,
    input: usize,
    chunk: PointChunk,
    q: Vec<[i64; 3]>,
    offsets: Vec<u32>,
    targets: Vec<u32>,
}

/// Runs bucket on a planned work directory.
pub fn bucket(
    work: &Path,
    cfg: &Config,
    open: Opener,
    opts: &BucketOptions,
    progress: &dyn Progress,
) -> Result<BucketReport, TilingError> {
    let t0 = Instant::now();
    let (m, mhash) = Manifest::load(work)?;
    let spill_dir = work.join(layout::SPILL_DIR);
    let staging = work.join(layout::BUCKET_STAGING);
    if let Some(rec) = BucketRecord::load(work)? {
        if rec.manifest_hash == mhash && finished_files_ok(&spill_dir, &rec) {
            return Ok(report_of(&m, &rec, true, 0, 0, t0));
        }
    }
    // Not finished for this plan: start clean.
    super::remove_any(&BucketRecord::path(work))?;
    super::remove_any(&spill_dir)?;
    super::remove_any(&staging)?;
    for input in &m.inputs {
        if let Some(stamp) = input.file {
            if FileStamp::of(&input.path) != Some(stamp) {
                return Err(TilingError::InputChanged {
                    path: input.path.clone(),
                    what: "size or modification time".into(),
                });
            }
        }
    }
    let index = TileIndex::new(&m.tiles)?;
    super::create_dir(&staging)?;
    let result = run(&m, &index, &staging, cfg, open, opts, progress);
    let (rec, peak, budget) = match result {
        Ok(v) => v,
        Err(e) => {
            let _ = super::remove_any(&staging);
            return Err(e);
        }
    };
    let rec = BucketRecord {
        manifest_hash: mhash,
        ..rec
    };
    std::fs::rename(&staging, &spill_dir).map_err(|e| TilingError::fs(&spill_dir, e))?;
    super::sync_dir(work)?;
    rec.save(work)?;
    Ok(report_of(&m, &rec, false, peak, budget, t0))
}

fn finished_files_ok(dir: &Path, rec: &BucketRecord) -> bool {
    rec.tiles.iter().all(|t| {
        std::fs::metadata(dir.join(&t.file))
            .map(|md| md.len() == t.bytes)
            .unwrap_or(false)
    })
}

fn report_of(
    m: &Manifest,
    rec: &BucketRecord,
    skipped: bool,
    peak: u64,
    budget: u64,
    t0: Instant,
) -> BucketReport {
    BucketReport {
        skipped,
        points_read: rec.points_read,
        points_written: rec
            .tiles
            .iter()
            .map(|t| t.core_points + t.halo_points)
            .sum(),
        spill_bytes: rec.tiles.iter().map(|t| t.bytes).sum(),
        tiles: rec.tiles.len(),
        over_budget: rec
            .tiles
            .iter()
            .map(|t| (t.id, t.core_points + t.halo_points))
            .filter(|&(_, n)| n > m.max_tile_points)
            .collect(),
        buffer_budget: budget,
        buffer_peak: peak,
        seconds: t0.elapsed().as_secs_f64(),
    }
}

/// The three-stage pipeline; returns the record (without manifest hash),
/// the peak buffered bytes and the buffer budget.
fn run(
    m: &Manifest,
    index: &TileIndex,
    staging: &Path,
    cfg: &Config,
    open: Opener,
    opts: &BucketOptions,
    progress: &dyn Progress,
) -> Result<(BucketRecord, u64, u64), TilingError> {
    let workers = opts.workers.max(1);
    let mib = if cfg.tiling.memory_mib > 0 {
        cfg.tiling.memory_mib
    } else {
        DEFAULT_BUCKET_MIB
    };
    let budget = ((mib << 20) / 4).max(MIN_BUFFER_BYTES);
    let in_flight = (6 + 3 * workers) as u64;
    let chunk_points = ((mib << 20) / 4 / (in_flight * CHUNK_BYTES_PER_POINT))
        .clamp(4096, BUCKET_CHUNK_POINTS as u64) as usize;
    progress.start("bucket", Some(m.total_points));
    let (tx_job, rx_job) = bounded::<Result<Job, TilingError>>(READ_QUEUE);
    let (tx_out, rx_out) = bounded::<Result<Routed, TilingError>>(workers + 2);
    let out = std::thread::scope(|s| {
        s.spawn(move || read_all(m, open, chunk_points, tx_job));
        for _ in 0..workers {
            let (rx, tx) = (rx_job.clone(), tx_out.clone());
            s.spawn(move || route_all(m, index, rx, tx));
        }
        drop(rx_job);
        drop(tx_out);
        let mut w = Writer::new(m, staging, budget)?;
        w.consume(rx_out, progress)?;
        w.finish()
    });
    progress.finish("bucket");
    out.map(|(rec, peak)| (rec, peak, budget))
}

fn read_all(m: &Manifest, open: Opener, chunk_points: usize, tx: Sender<Result<Job, TilingError>>) {
    let mut seq = 0u64;
    let ropts = ReadOptions {
        classes: m.classes.clone(),
    };
    for (i, input) in m.inputs.iter().enumerate() {
        let r = (|| -> Result<(), TilingError> {
            let mut src = open(&input.path, &ropts)?;
            let mut n = 0u64;
            loop {
                let mut chunk = PointChunk::default();
                if !src.read_chunk(&mut chunk, chunk_points)? {
                    break;
                }
                n += chunk.len() as u64;
                if n > input.count {
                    break;
                }
                let job = Job {
                    seq,
                    input: i,
                    chunk,
                };
                seq += 1;
                if tx.send(Ok(job)).is_err() {
                    return Ok(()); // the writer stopped; it reports why
                }
            }
            if n != input.count {
                return Err(TilingError::InputChanged {
                    path: input.path.clone(),
                    what: format!(
                        "point count (plan saw {}, now {}{})",
                        input.count,
                        n,
                        if n > input.count { "+" } else { "" }
                    ),
                });
            }
            Ok(())
        })();
        if let Err(e) = r {
            let _ = tx.send(Err(e));
            return;
        }
    }
}

fn route_all(
    m: &Manifest,
    index: &TileIndex,
    rx: Receiver<Result<Job, TilingError>>,
    tx: Sender<Result<Routed, TilingError>>,
) {
    for job in rx {
        let r = job.and_then(|j| route(m, index, j));
        let stop = r.is_err();
        if tx.send(r).is_err() || stop {
            return;
        }
    }
}

fn route(m: &Manifest, index: &TileIndex, job: Job) -> Result<Routed, TilingError> {
    let q = &m.quantization;
    let b = &m.bounds;
    let n = job.chunk.len();
    let mut r = Routed {
        seq: job.seq,
        input: job.input,
        q: Vec::with_capacity(n),
        offsets: Vec::with_capacity(n + 1),
        targets: Vec::with_capacity(n + n / 4),
        chunk: PointChunk::default(),
    };
    r.offsets.push(0);
    for p in &job.chunk.xyz {
        if !b.contains(*p) {
            return Err(TilingError::PointOutOfRange {
                path: m.inputs[job.input].path.clone(),
                x: p[0],
                y: p[1],
                z: p[2],
                reason: "lies outside the bounds the plan scanned (input changed?); rerun `patchgraph plan`".into(),
            });
        }
        r.q.push([
            q.quantize(0, p[0]),
            q.quantize(1, p[1]),
            q.quantize(2, p[2]),
        ]);
        let core = index.core_tile(p[0], p[1]);
        r.targets.push(core);
        index.halo_tiles(p[0], p[1], core, &mut r.targets);
        r.offsets.push(r.targets.len() as u32);
    }
    r.chunk = job.chunk;
    Ok(r)
}

/// Per-tile state on the writer thread.
struct TileBuf {
    header: SpillHeader,
    block: SpillBlock,
    path: PathBuf,
    created: bool,
    core: u64,
    total: u64,
    bytes: u64,
    blocks: u64,
}

struct Writer<'a> {
    m: &'a Manifest,
    staging: PathBuf,
    tiles: Vec<TileBuf>,
    zstd: zstd::bulk::Compressor<'static>,
    raw: Vec<u8>,
    out: Vec<u8>,
    point_bytes: u64,
    buffered: u64,
    budget: u64,
    peak: u64,
    points_read: u64,
}

impl<'a> Writer<'a> {
    fn new(m: &'a Manifest, staging: &Path, budget: u64) -> Result<Writer<'a>, TilingError> {
        let tiles = m
            .tiles
            .iter()
            .map(|t| TileBuf {
                header: SpillHeader {
                    tile: t.id,
                    coord_bytes: t.coord_bytes,
                    classification: m.columns.classification,
                    normals: m.columns.normals,
                    origin: m.quantization.origin,
                    scale: m.quantization.scale,
                    q_origin: t.q_origin,
                },
                block: SpillBlock::default(),
                path: staging.join(layout::spill_name(t.id)),
                created: false,
                core: 0,
                total: 0,
                bytes: 0,
                blocks: 0,
            })
            .collect();
        let zstd = compressor(m.zstd_level).map_err(|e| TilingError::fs(staging, e))?;
        let point_bytes =
            24 + 1 + u64::from(m.columns.classification) + if m.columns.normals { 12 } else { 0 };
        Ok(Writer {
            m,
            staging: staging.to_path_buf(),
            tiles,
            zstd,
            raw: Vec::new(),
            out: Vec::new(),
            point_bytes,
            buffered: 0,
            budget,
            peak: 0,
            points_read: 0,
        })
    }

    fn consume(
        &mut self,
        rx: Receiver<Result<Routed, TilingError>>,
        progress: &dyn Progress,
    ) -> Result<(), TilingError> {
        let mut next = 0u64;
        let mut pending: BTreeMap<u64, Routed> = BTreeMap::new();
        for r in rx {
            let r = r?;
            pending.insert(r.seq, r);
            while let Some(r) = pending.remove(&next) {
                self.append(&r)?;
                progress.advance(r.chunk.len() as u64);
                next += 1;
            }
        }
        if !pending.is_empty() {
            // Only possible if a routing thread died without reporting.
            return Err(TilingError::Stage {
                work: self.staging.clone(),
                message: format!("bucket lost chunk {next} in flight"),
            });
        }
        Ok(())
    }

    fn append(&mut self, r: &Routed) -> Result<(), TilingError> {
        let block_points = self.m.block_points.max(1);
        for (i, g) in r.q.iter().enumerate() {
            let ts = &r.targets[r.offsets[i] as usize..r.offsets[i + 1] as usize];
            for (k, &t) in ts.iter().enumerate() {
                let tb = &mut self.tiles[t as usize];
                let o = tb.header.q_origin;
                let local = [g[0] - o[0], g[1] - o[1], g[2] - o[2]];
                if tb.header.coord_bytes == 4 && local.iter().any(|&v| i32::try_from(v).is_err()) {
                    let p = r.chunk.xyz[i];
                    return Err(TilingError::PointOutOfRange {
                        path: self.m.inputs[r.input].path.clone(),
                        x: p[0],
                        y: p[1],
                        z: p[2],
                        reason: format!("does not fit tile {t}'s 32-bit local frame"),
                    });
                }
                tb.block.local.push(local);
                tb.block.is_core.push(k == 0);
                if tb.header.classification {
                    tb.block
                        .classification
                        .push(r.chunk.classification.get(i).copied().unwrap_or(0));
                }
                if tb.header.normals {
                    tb.block
                        .normals
                        .push(r.chunk.normals.get(i).copied().unwrap_or([0.0; 3]));
                }
                self.buffered += self.point_bytes;
                if tb.block.len() >= block_points {
                    self.flush(t as usize)?;
                }
            }
            self.peak = self.peak.max(self.buffered);
            if self.buffered > self.budget {
                self.relieve()?;
            }
        }
        self.points_read += r.q.len() as u64;
        Ok(())
    }

    /// Flushes the largest buffers until a quarter of the budget is free.
    fn relieve(&mut self) -> Result<(), TilingError> {
        while self.buffered > self.budget / 4 * 3 {
            let mut best = 0usize;
            for (t, tb) in self.tiles.iter().enumerate() {
                if tb.block.len() > self.tiles[best].block.len() {
                    best = t;
                }
            }
            if self.tiles[best].block.is_empty() {
                break;
            }
            self.flush(best)?;
        }
        Ok(())
    }

    fn flush(&mut self, t: usize) -> Result<(), TilingError> {
        let tb = &mut self.tiles[t];
        if tb.block.is_empty() {
            return Ok(());
        }
        self.out.clear();
        if !tb.created {
            self.out.extend_from_slice(&tb.header.to_bytes());
        }
        encode_block(
            &tb.header,
            &tb.block,
            &mut self.zstd,
            &mut self.raw,
            &mut self.out,
        )
        .map_err(|e| TilingError::fs(&tb.path, e))?;
        append_bytes(&tb.path, !tb.created, &self.out)?;
        tb.created = true;
        let n = tb.block.len() as u64;
        tb.total += n;
        tb.core += tb.block.is_core.iter().filter(|&&c| c).count() as u64;
        tb.bytes += self.out.len() as u64;
        tb.blocks += 1;
        self.buffered -= n * self.point_bytes;
        // Drop the allocation: thousands of idle full-size buffers would
        // otherwise hold memory the budget does not see.
        tb.block = SpillBlock::default();
        Ok(())
    }

    /// Flushes everything, closes every file with its trailer and fsyncs.
    fn finish(mut self) -> Result<(BucketRecord, u64), TilingError> {
        for t in 0..self.tiles.len() {
            self.flush(t)?;
            let tb = &mut self.tiles[t];
            let mut bytes = Vec::with_capacity(128);
            if !tb.created {
                bytes.extend_from_slice(&tb.header.to_bytes());
            }
            bytes.extend_from_slice(&trailer(tb.total, tb.core));
            append_bytes(&tb.path, !tb.created, &bytes)?;
            tb.created = true;
            tb.bytes += bytes.len() as u64;
            let f = std::fs::File::open(&tb.path).map_err(|e| TilingError::fs(&tb.path, e))?;
            f.sync_all().map_err(|e| TilingError::fs(&tb.path, e))?;
        }
        let tiles = self
            .tiles
            .iter()
            .map(|tb| BucketTile {
                id: tb.header.tile,
                file: layout::spill_name(tb.header.tile),
                core_points: tb.core,
                halo_points: tb.total - tb.core,
                bytes: tb.bytes,
                blocks: tb.blocks,
            })
            .collect();
        Ok((
            BucketRecord {
                format: BUCKET_FORMAT.into(),
                version: BUCKET_VERSION,
                manifest_hash: String::new(),
                points_read: self.points_read,
                tiles,
            },
            self.peak,
        ))
    }
}

fn append_bytes(path: &Path, create: bool, bytes: &[u8]) -> Result<(), TilingError> {
    let mut f = OpenOptions::new()
        .append(true)
        .create(create)
        .truncate(false)
        .open(path)
        .map_err(|e| TilingError::fs(path, e))?;
    f.write_all(bytes).map_err(|e| TilingError::fs(path, e))
}
