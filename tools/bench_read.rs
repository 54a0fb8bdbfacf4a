//! Read-throughput benchmark for `io::open_points`.
//!
//! Generates a scan-like point cloud (default 10 M points; first argument
//! overrides) as LAS 1.4 PF6, LAZ PF6 (both written with the `las` crate)
//! and binary PLY with double coordinates in a temporary directory, then
//! streams each through `open_points` in 1 M-point chunks and prints points
//! per second (wall and per CPU-second) and the peak resident memory of the
//! read (VmHWM, reset before each read via /proc/self/clear_refs).
//!
//! Run: `cargo run --release --example bench_read [-- N]`
//!
//! Measured 2026-12-13 on the 2-core KVM Xeon while other jobs kept the load
//! average at 6–12 (so wall rates are far below what the CPU time shows),
//! 10 M points, 1 M-point chunks:
//!
//! | file | size | wall Mpts/s | Mpts per CPU-s | peak RSS of the read |
//! |---|---|---|---|---|
//! | LAS PF6 | 286 MiB | 14–30 | 56–77 | 60 MiB |
//! | LAZ PF6 | 18 MiB | 2.7–4.8 | 8.8–10.8 | 79 MiB |
//! | PLY double | 229 MiB | 13–28 | 40–56 | 74 MiB |

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use las::point::Classification;
use patchgraph::geom::TriMesh;
use patchgraph::io::{open_points, write_mesh, MeshWriteOptions, PointChunk, ReadOptions};

/// Scan-like points: scan lines 2 cm apart along y, 1 cm spacing along x,
/// over a gently undulating ground with a box-shaped building, at UTM
/// coordinates; in acquisition order.
fn scan_point(i: u64) -> [f64; 3] {
    let per_line = 4000u64;
    let (line, k) = (i / per_line, i % per_line);
    let x = 500_000.0 + k as f64 * 0.01;
    let y = 5_400_000.0 + line as f64 * 0.02;
    let (u, v) = (x - 500_000.0, y - 5_400_000.0);
    let mut z = 120.0 + 0.3 * (u * 0.2).sin() + 0.2 * (v * 0.15).cos();
    if (10.0..25.0).contains(&u) && (5.0..30.0).contains(&(v % 40.0)) {
        z += 8.0;
    }
    [x, y, z]
}

fn write_las(path: &Path, n: u64) {
    let mut b = las::Builder::from((1, 4));
    b.point_format = las::point::Format::new(6).unwrap();
    let t = |o| las::Transform {
        scale: 0.001,
        offset: o,
    };
    b.transforms = las::Vector {
        x: t(500_000.0),
        y: t(5_400_000.0),
        z: t(0.0),
    };
    let mut w = las::Writer::from_path(path, b.into_header().unwrap()).unwrap();
    for i in 0..n {
        let [x, y, z] = scan_point(i);
        w.write_point(las::Point {
            x,
            y,
            z,
            intensity: (i % 4096) as u16,
            return_number: 1,
            number_of_returns: 1,
            classification: Classification::new(if z > 125.0 { 6 } else { 2 }).unwrap(),
            gps_time: Some(i as f64 * 1e-6),
            ..Default::default()
        })
        .unwrap();
    }
    w.close().unwrap();
}

/// (user + system) CPU seconds of this process so far.
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are the
    // 14th and 15th fields overall, in clock ticks (100 Hz on Linux).
    let rest = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    // rest[0] is field 3 (state), so utime/stime are rest[11], rest[12].
    let tick = |i: usize| f.get(i).and_then(|t| t.parse::<f64>().ok());
    match (tick(11), tick(12)) {
        (Some(u), Some(s)) => (u + s) / 100.0,
        _ => f64::NAN,
    }
}

fn vm_hwm_mib() -> f64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|k| k.parse::<f64>().ok())
        .map(|k| k / 1024.0)
        .unwrap_or(f64::NAN)
}

fn reset_hwm() {
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .write(true)
        .open("/proc/self/clear_refs")
    {
        let _ = f.write_all(b"5");
    }
}

fn bench(path: &Path, n: u64) {
    reset_hwm();
    let base = vm_hwm_mib();
    let (t0, c0) = (Instant::now(), cpu_seconds());
    let mut src = open_points(path, &ReadOptions::default()).unwrap();
    let mut chunk = PointChunk::default();
    let (mut count, mut sum) = (0u64, 0.0f64);
    while src.read_chunk(&mut chunk, 1 << 20).unwrap() {
        count += chunk.len() as u64;
        sum += chunk.xyz[chunk.len() - 1][2];
    }
    let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
    assert_eq!(count, n);
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0) as f64 / (1 << 20) as f64;
    println!(
        "{:<10} {:>8.0} MiB  {:>6.2} s  {:>7.1} Mpts/s wall  {:>7.1} Mpts/CPU-s  peak RSS {:>6.0} MiB (before {:.0})  [{sum:.1}]",
        path.file_name().unwrap().to_string_lossy(),
        size,
        wall,
        n as f64 / wall / 1e6,
        n as f64 / cpu / 1e6,
        vm_hwm_mib(),
        base,
    );
}

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10_000_000);
    let dir = tempfile::tempdir().unwrap();
    let (las, laz, ply) = (
        dir.path().join("scan.las"),
        dir.path().join("scan.laz"),
        dir.path().join("scan.ply"),
    );
    let t = Instant::now();
    write_las(&las, n);
    write_las(&laz, n);
    {
        let mesh = TriMesh {
            vertices: (0..n).map(scan_point).collect(),
            faces: Vec::new(),
        };
        write_mesh(&ply, &mesh, &MeshWriteOptions::default()).unwrap();
    }
    println!(
        "generated {n} points as LAS PF6, LAZ PF6, PLY double in {:.1} s ({} threads)",
        t.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    for p in [&las, &laz, &ply] {
        bench(p, n);
    }
}
