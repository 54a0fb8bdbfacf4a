//! Memory budget of bucket on an adversarial input: a million coincident
//! points in one spot plus a sparse field, generated chunk by chunk so the
//! input costs no memory. Heavy, so ignored in debug runs; CI runs it in
//! release (`cargo test --release --test tiling_memory -- --ignored`). It is
//! the only test in this binary, so the process's peak RSS is its own.

use std::path::Path;

use patchgraph::io::{PointChunk, PointSource, Quantization, ReadError, ReadOptions, SourceInfo};
use patchgraph::progress::Silent;
use patchgraph::tiling::{self, BucketOptions, PlanOptions};
use patchgraph::Config;

const N: u64 = 4_000_000;
const COINCIDENT: u64 = 1_000_000;

struct Adversarial {
    info: SourceInfo,
    k: u64,
}

impl Adversarial {
    fn new(p: &Path) -> Adversarial {
        Adversarial {
            info: SourceInfo {
                path: p.to_path_buf(),
                format: "generated".into(),
                version: None,
                point_format: None,
                count: Some(N),
                bounds: None,
                quantization: Some(Quantization {
                    scale: [0.001; 3],
                    offset: [500_000.0, 5_400_000.0, 0.0],
                }),
                uncounted: 0,
                crs: None,
            },
            k: 0,
        }
    }

    fn point(k: u64) -> [f64; 3] {
        if k.is_multiple_of(4) && k / 4 < COINCIDENT {
            return [500_300.3, 5_400_560.6, 12.0];
        }
        // A 1 km × 1 km field on a 1 mm lattice, in a scrambled order.
        let h = k.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let x = (h >> 20) % 1_000_000;
        let y = (h >> 40) % 1_000_000;
        [
            500_000.0 + x as f64 * 0.001,
            5_400_000.0 + y as f64 * 0.001,
            (k % 1000) as f64 * 0.001,
        ]
    }
}

impl PointSource for Adversarial {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        chunk.clear();
        let end = (self.k + max as u64).min(N);
        chunk.xyz.extend((self.k..end).map(Adversarial::point));
        self.k = end;
        Ok(!chunk.is_empty())
    }
}

fn vm_hwm_mib() -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap();
    let l = s.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    l.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() / 1024
}

#[test]
#[ignore = "heavy: run in release"]
fn bucket_holds_its_memory_budget_on_coincident_points() {
    let open = |p: &Path, _: &ReadOptions| -> Result<Box<dyn PointSource>, ReadError> {
        Ok(Box::new(Adversarial::new(p)))
    };
    let cfg = Config::default()
        .with_overrides(&[
            "patch.sigma=0.5",
            "tiling.memory_mib=32",
            "tiling.max_tile_points=1000000",
        ])
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let inputs = [Path::new("generated:adversarial").to_path_buf()];
    // The coincident spot cannot be split: kd planning refuses, naming it.
    let e = tiling::plan_work_dir(
        dir.path(),
        &inputs,
        &open,
        &cfg,
        &PlanOptions::default(),
        &Silent,
    )
    .unwrap_err();
    assert!(
        matches!(e, tiling::TilingError::CannotMeetBudget { .. }),
        "{e}"
    );
    // A forced grid goes ahead; bucket reports the tile over budget.
    let opts = PlanOptions {
        tiles: Some((8, 8)),
        dry_run: false,
        ..PlanOptions::default()
    };
    let rep = tiling::plan_work_dir(dir.path(), &inputs, &open, &cfg, &opts, &Silent).unwrap();
    assert_eq!(rep.summary.over_budget, 1);
    let r = tiling::bucket(
        dir.path(),
        &cfg,
        &open,
        &BucketOptions { workers: 2 },
        &Silent,
    )
    .unwrap();
    assert_eq!(r.points_read, N);
    assert_eq!(r.over_budget.len(), 1);
    assert!(r.over_budget[0].1 >= COINCIDENT);
    assert!(
        r.buffer_peak <= r.buffer_budget + 1024,
        "{} > {}",
        r.buffer_peak,
        r.buffer_budget
    );
    let peak = vm_hwm_mib();
    eprintln!(
        "bucket {} points in {:.2} s, buffers {} of {} bytes, peak RSS {peak} MiB",
        r.points_read, r.seconds, r.buffer_peak, r.buffer_budget
    );
    // 32 MiB budget (8 MiB of buffer data, at most 16 MiB allocated, 8 MiB
    // of chunks in flight) plus the binary itself.
    assert!(peak < 48, "peak RSS {peak} MiB");
    // The coincident tile reads back with every copy.
    let t = r.over_budget[0].0;
    let tp = tiling::read_tile(dir.path(), t).unwrap();
    let spot = tp.points_local.iter().filter(|p| {
        let w = [0, 1, 2].map(|a| tp.origin[a] + p[a]);
        (w[0] - 500_300.3).abs() < 1e-6 && (w[1] - 5_400_560.6).abs() < 1e-6
    });
    assert_eq!(spot.count() as u64, COINCIDENT);
}
