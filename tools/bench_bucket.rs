//! Benchmark driver for the out-of-core split: plan (one scan pass) and
//! bucket over generated airborne-like points, produced chunk by chunk so
//! the generator holds no point cloud in memory.
//!
//! ```text
//! cargo run --release --example bench_bucket -- [--points N] [--workers W]
//!     [--max-tile-points P] [--level L] [--memory-mib M] [--work DIR]
//! ```
//!
//! Prints points/s of each stage, spill bytes per stored point and per input
//! point, halo overhead and peak RSS (VmHWM from /proc/self/status).
//!
//! The scene: a 2 km × 2 km terrain in UTM coordinates (x ≈ 500 000,
//! y ≈ 5 400 000, scale 1 mm), swept in strips of scan lines as an airborne
//! scanner would, with a ten times denser block (a "city") in one corner.

use std::path::{Path, PathBuf};
use std::time::Instant;

use patchgraph::geom::Bounds3;
use patchgraph::io::{PointChunk, PointSource, Quantization, ReadError, ReadOptions, SourceInfo};
use patchgraph::progress::Silent;
use patchgraph::tiling::{self, BucketOptions, PlanOptions};
use patchgraph::Config;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

const EXTENT_MM: i64 = 2_000_000;
const OFFSET: [f64; 3] = [500_000.0, 5_400_000.0, 0.0];

/// Generates `total` points deterministically, one chunk at a time.
struct Terrain {
    info: SourceInfo,
    total: u64,
    done: u64,
    rng: StdRng,
}

impl Terrain {
    fn new(path: &Path, total: u64) -> Terrain {
        Terrain {
            info: SourceInfo {
                path: path.to_path_buf(),
                format: "generated".into(),
                version: None,
                point_format: None,
                count: Some(total),
                bounds: None,
                quantization: Some(Quantization {
                    scale: [0.001; 3],
                    offset: OFFSET,
                }),
                uncounted: 0,
                crs: None,
            },
            total,
            done: 0,
            rng: StdRng::seed_from_u64(42),
        }
    }

    /// Point `k` of the sweep, as LAS integers.
    fn point(&mut self, k: u64) -> [i64; 3] {
        // 90 % of the points sweep the whole area in 200 strips of scan
        // lines; 10 % fall in the 200 m × 200 m corner block.
        let dense = k % 10 == 9;
        let (w, t) = if dense {
            (
                EXTENT_MM / 10,
                (k / 10) as f64 / (self.total / 10 + 1) as f64,
            )
        } else {
            (EXTENT_MM, k as f64 / self.total as f64)
        };
        let strips = 200.0;
        let strip = (t * strips).floor();
        let along = (t * strips - strip) * w as f64;
        let x = (along + self.rng.random_range(-500.0..500.0)).clamp(0.0, w as f64 - 1.0) as i64;
        let y = ((strip + self.rng.random_range(0.0..1.0)) / strips * w as f64) as i64;
        let (fx, fy) = (x as f64 * 1e-5, y as f64 * 1e-5);
        let z = 100_000.0 + 20_000.0 * (fx.sin() * fy.cos()) + self.rng.random_range(-20.0..20.0);
        [x, y, z as i64]
    }
}

impl PointSource for Terrain {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        chunk.clear();
        let end = (self.done + max.max(1) as u64).min(self.total);
        for k in self.done..end {
            let n = self.point(k);
            chunk
                .xyz
                .push([0, 1, 2].map(|a| 0.001 * n[a] as f64 + OFFSET[a]));
        }
        self.done = end;
        Ok(!chunk.is_empty())
    }
}

/// CPU seconds (user + system, all threads) of this process so far, from
/// /proc/self/stat in USER_HZ ticks (100 per second on Linux). On a shared,
/// loaded machine this says more than wall time.
fn cpu_seconds() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are the
    // 14th and 15th fields overall.
    let rest = s.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn vm_hwm_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let points: u64 = arg(&args, "--points", 10_000_000);
    let workers: usize = arg(&args, "--workers", 2);
    let budget: u64 = arg(&args, "--max-tile-points", 1_000_000);
    let level: i32 = arg(&args, "--level", 3);
    let memory: u64 = arg(&args, "--memory-mib", 0);
    let tmp = tempfile::tempdir()?;
    let work: PathBuf = arg(&args, "--work", tmp.path().join("work"));

    let cfg = Config::default().with_overrides(&[
        format!("tiling.max_tile_points={budget}"),
        format!("tiling.zstd_level={level}"),
        format!("tiling.memory_mib={memory}"),
    ])?;
    let open = move |p: &Path, _: &ReadOptions| -> Result<Box<dyn PointSource>, ReadError> {
        Ok(Box::new(Terrain::new(p, points)))
    };
    let inputs = [PathBuf::from("generated:terrain")];

    // The generator's own cost, to subtract from the stage timings.
    let c0 = cpu_seconds();
    let t = Instant::now();
    let mut g = Terrain::new(Path::new("generated:terrain"), points);
    let mut c = PointChunk::default();
    let mut sink = 0.0;
    while g.read_chunk(&mut c, 65_536)? {
        sink += c.xyz[0][0];
    }
    let t_gen = t.elapsed().as_secs_f64();
    let cpu_gen = cpu_seconds() - c0;
    println!(
        "gen:    {points} points in {t_gen:.2} s wall, {cpu_gen:.2} CPU-s ({:.2} Mpts/s; checksum {sink:.0})",
        points as f64 / t_gen / 1e6
    );
    let c0 = cpu_seconds();
    let t = Instant::now();
    let rep = tiling::plan_work_dir(
        &work,
        &inputs,
        &open,
        &cfg,
        &PlanOptions::default(),
        &Silent,
    )?;
    let t_plan = t.elapsed().as_secs_f64();
    let cpu_plan = cpu_seconds() - c0;
    let s = &rep.summary;
    println!(
        "plan:   {points} points, {:.2} s wall, {cpu_plan:.2} CPU-s ({:.2} Mpts/CPU-s scan without the generator), {} tiles, per tile min/median/max {}/{}/{}, halo {:.3} (sigma {:.3} from {}), halo overhead {:.2} %",
        t_plan,
        points as f64 / (cpu_plan - cpu_gen).max(1e-9) / 1e6,
        s.tiles,
        s.points_min,
        s.points_median,
        s.points_max,
        s.halo,
        s.sigma,
        s.sigma_source,
        s.halo_overhead_pct
    );
    let hwm_plan = vm_hwm_kib();
    let c0 = cpu_seconds();
    let t = Instant::now();
    let r = tiling::bucket(&work, &cfg, &open, &BucketOptions { workers }, &Silent)?;
    let secs = t.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - c0;
    println!(
        "bucket: {} points read, {} stored (core + halo), {:.2} s wall ({:.2} Mpts/s), {cpu:.2} CPU-s ({:.2} Mpts/CPU-s without the generator), workers {workers}, zstd {level}",
        r.points_read,
        r.points_written,
        secs,
        r.points_read as f64 / secs / 1e6,
        r.points_read as f64 / (cpu - cpu_gen).max(1e-9) / 1e6
    );
    println!(
        "spill:  {} bytes, {:.2} B per stored point, {:.2} B per input point (raw 13 B), buffer peak {:.1} MiB of {:.1} MiB budget, tiles over budget {}",
        r.spill_bytes,
        r.spill_bytes as f64 / r.points_written as f64,
        r.spill_bytes as f64 / r.points_read as f64,
        r.buffer_peak as f64 / 1048576.0,
        r.buffer_budget as f64 / 1048576.0,
        r.over_budget.len()
    );
    // Read the largest tile back, as the tile stage would.
    let m = tiling::Manifest::load(&work)?.0;
    let rec = tiling::BucketRecord::load(&work)?.unwrap_or_else(|| unreachable!());
    let big = rec
        .tiles
        .iter()
        .max_by_key(|t| t.core_points + t.halo_points)
        .map(|t| t.id)
        .unwrap_or(0);
    let t = Instant::now();
    let tp = tiling::read_tile(&work, big)?;
    let rs = t.elapsed().as_secs_f64();
    let mut b = Bounds3::empty();
    for p in &tp.points_local {
        b.extend(*p);
    }
    println!(
        "read:   tile {big}: {} points in {:.3} s ({:.1} Mpts/s), local extent {:?}, of {} tiles",
        tp.len(),
        rs,
        tp.len() as f64 / rs / 1e6,
        b.extent(),
        m.tiles.len()
    );
    println!(
        "memory: peak RSS {} MiB (after plan {} MiB)",
        vm_hwm_kib().unwrap_or(0) / 1024,
        hwm_plan.unwrap_or(0) / 1024
    );
    Ok(())
}
