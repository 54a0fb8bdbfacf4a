//! scan → plan → bucket → read_tile on generated inputs: counts, bounds,
//! tile coverage, exact round trips, determinism and restart safety.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use patchgraph::geom::Bounds3;
use patchgraph::io::{PointChunk, PointSource, Quantization, ReadError, ReadOptions, SourceInfo};
use patchgraph::progress::Silent;
use patchgraph::tiling::{self, BucketOptions, PlanOptions, TileIndex, TilingError};
use patchgraph::Config;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// LAS-like integer points with scale and offset, optionally failing after
/// `fail_after` chunks (an injected crash).
#[derive(Clone)]
struct Data {
    ints: Arc<Vec<[i64; 3]>>,
    q: Quantization,
}

impl Data {
    fn world(&self, n: &[i64; 3]) -> [f64; 3] {
        // The las crate's Transform::direct: scale * n + offset.
        [0, 1, 2].map(|a| self.q.scale[a] * n[a] as f64 + self.q.offset[a])
    }
}

struct QSource {
    info: SourceInfo,
    data: Data,
    pos: usize,
    chunks: usize,
    fail_after: Option<usize>,
}

impl QSource {
    fn new(path: &Path, data: Data, fail_after: Option<usize>) -> QSource {
        let mut b = Bounds3::empty();
        for n in data.ints.iter() {
            b.extend(data.world(n));
        }
        QSource {
            info: SourceInfo {
                path: path.to_path_buf(),
                format: "LAS".into(),
                version: Some("1.4".into()),
                point_format: Some(6),
                count: Some(data.ints.len() as u64),
                bounds: Some(b),
                quantization: Some(data.q),
                uncounted: 0,
                crs: Some(patchgraph::io::Crs {
                    wkt: Some("PROJCS[\"test\"]".into()),
                    geotiff_keys: None,
                }),
            },
            data,
            pos: 0,
            chunks: 0,
            fail_after,
        }
    }
}

impl PointSource for QSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        chunk.clear();
        if Some(self.chunks) == self.fail_after {
            return Err(ReadError::Io {
                path: self.info.path.clone(),
                source: std::io::Error::other("injected failure"),
            });
        }
        self.chunks += 1;
        let end = (self.pos + max.max(1)).min(self.data.ints.len());
        for n in &self.data.ints[self.pos..end] {
            chunk.xyz.push(self.data.world(n));
            chunk.classification.push((n[2].rem_euclid(5)) as u8);
        }
        self.pos = end;
        Ok(!chunk.is_empty())
    }
}

type Inputs = HashMap<PathBuf, Data>;

fn opener(
    inputs: &Inputs,
    fail_after: Option<usize>,
) -> impl Fn(&Path, &ReadOptions) -> Result<Box<dyn PointSource>, ReadError> + Sync + '_ {
    move |p: &Path, _: &ReadOptions| {
        let d = inputs.get(p).ok_or_else(|| ReadError::Io {
            path: p.to_path_buf(),
            source: std::io::Error::from(std::io::ErrorKind::NotFound),
        })?;
        Ok(Box::new(QSource::new(p, d.clone(), fail_after)) as Box<dyn PointSource>)
    }
}

fn quant(scale: f64, offset: [f64; 3]) -> Quantization {
    Quantization {
        scale: [scale; 3],
        offset,
    }
}

/// `n` distinct integer points: uniform over `[0, w)²` (in quanta) plus
/// `dense` more in the corner `[0, w/10)²`.
fn skewed(seed: u64, n: usize, dense: usize, w: i64) -> Vec<[i64; 3]> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut set = BTreeSet::new();
    let mut out = Vec::new();
    while out.len() < n + dense {
        let lim = if out.len() < n { w } else { w / 10 };
        let p = [
            rng.random_range(0..lim),
            rng.random_range(0..lim),
            rng.random_range(0..2000),
        ];
        if set.insert(p) {
            out.push(p);
        }
    }
    out
}

fn cfg(budget: u64, sigma: f64) -> Config {
    Config::default()
        .with_overrides(&[
            format!("tiling.max_tile_points={budget}"),
            format!("patch.sigma={sigma}"),
            "tiling.zstd_level=1".to_string(),
        ])
        .unwrap()
}

fn plan_bucket(
    work: &Path,
    inputs: &Inputs,
    order: &[PathBuf],
    c: &Config,
    opts: PlanOptions,
    workers: usize,
) -> tiling::Manifest {
    let open = opener(inputs, None);
    let rep = tiling::plan_work_dir(work, order, &open, c, &opts, &Silent).unwrap();
    tiling::bucket(work, c, &open, &BucketOptions { workers }, &Silent).unwrap();
    rep.manifest
}

#[test]
fn scan_counts_bounds_and_grid() {
    let a = Data {
        ints: Arc::new(skewed(1, 3000, 0, 100_000)),
        q: quant(0.01, [1000.0, 2000.0, 0.0]),
    };
    let b = Data {
        ints: Arc::new(skewed(2, 2000, 500, 50_000)),
        q: quant(0.01, [1500.0, 2100.0, 5.0]),
    };
    let mut expect = Bounds3::empty();
    for d in [&a, &b] {
        for n in d.ints.iter() {
            expect.extend(d.world(n));
        }
    }
    let mut sources: Vec<Box<dyn PointSource>> = vec![
        Box::new(QSource::new(Path::new("mem:a"), a.clone(), None)),
        Box::new(QSource::new(Path::new("mem:b"), b.clone(), None)),
    ];
    let s = tiling::scan(&mut sources, 777, &Silent).unwrap();
    assert_eq!(s.total_points, 5500);
    assert_eq!(s.inputs[0].count, 3000);
    assert_eq!(s.inputs[1].count, 2500);
    assert_eq!(s.bounds.unwrap(), expect);
    assert_eq!(s.grid.total(), 5500);
    assert!(s.grid.nx <= 512 && s.grid.ny <= 512);
    assert_eq!(s.inputs[1].quantization, Some(b.q));
    assert!(s.inputs[0].crs.as_ref().unwrap().wkt.as_deref() == Some("PROJCS[\"test\"]"));
    assert!(s.inputs[0].has_classification && !s.inputs[0].has_normals);
    // Header-only fast path agrees on count; header bounds are the same here.
    let (n, hb) =
        tiling::scan::scan_headers(&sources.iter().map(|s| s.info().clone()).collect::<Vec<_>>())
            .unwrap();
    assert_eq!((n, hb), (5500, expect));
    // Every grid cell count is the number of points in it.
    let g = &s.grid;
    let mut counts = vec![0u64; g.nx * g.ny];
    for d in [&a, &b] {
        for n in d.ints.iter() {
            let p = d.world(n);
            let i = ((p[0] - g.origin[0]) / g.cell).floor() as i64 - g.i0;
            let j = ((p[1] - g.origin[1]) / g.cell).floor() as i64 - g.j0;
            counts[j as usize * g.nx + i as usize] += 1;
        }
    }
    assert_eq!(counts, g.counts);
}

fn area(b: &Bounds3) -> f64 {
    (b.max[0] - b.min[0]) * (b.max[1] - b.min[1])
}

fn overlap(a: &Bounds3, b: &Bounds3) -> f64 {
    let w = a.max[0].min(b.max[0]) - a.min[0].max(b.min[0]);
    let h = a.max[1].min(b.max[1]) - a.min[1].max(b.min[1]);
    w.max(0.0) * h.max(0.0)
}

#[test]
fn plan_refines_a_dense_corner_within_budget_and_covers_exactly() {
    let d = Data {
        ints: Arc::new(skewed(3, 20_000, 60_000, 100_000)),
        q: quant(0.01, [0.0; 3]),
    };
    let mut sources: Vec<Box<dyn PointSource>> =
        vec![Box::new(QSource::new(Path::new("mem:s"), d.clone(), None))];
    let s = tiling::scan(&mut sources, 4096, &Silent).unwrap();
    let c = cfg(10_000, 1.0);
    let (m, sum) = tiling::plan(&s, &c, &PlanOptions::default()).unwrap();
    assert_eq!(m.layout, "kd");
    assert!(m.tiles.len() >= 8, "{} tiles", m.tiles.len());
    assert_eq!(m.halo, 3.0);
    for t in &m.tiles {
        assert!(
            t.expected_core + t.expected_halo <= 10_000,
            "tile {} {:?}",
            t.id,
            t
        );
    }
    assert_eq!(
        sum.points_max,
        m.tiles
            .iter()
            .map(|t| t.expected_core + t.expected_halo)
            .max()
            .unwrap()
    );
    assert!(sum.points_max <= 10_000 && sum.points_min > 0);
    assert!(
        sum.halo_overhead_pct > 0.0 && sum.halo_overhead_pct < 50.0,
        "{}",
        sum.halo_overhead_pct
    );
    assert_eq!(
        sum.memory_per_tile_max,
        sum.points_max * sum.bytes_per_point
    );
    // Dense corner: smaller tiles there.
    let corner_area: Vec<f64> = m
        .tiles
        .iter()
        .filter(|t| t.core.max[0] <= 100.0 && t.core.max[1] <= 100.0)
        .map(|t| area(&t.core))
        .collect();
    assert!(corner_area.len() >= 4, "{corner_area:?}");
    let max_area = m.tiles.iter().map(|t| area(&t.core)).fold(0.0, f64::max);
    assert!(corner_area.iter().all(|&a| a * 4.0 < max_area));
    // Cores cover the bounds exactly: areas sum up, no pair overlaps.
    let b = m.bounds;
    let total: f64 = m.tiles.iter().map(|t| area(&t.core)).sum();
    assert!(
        (total - area(&b)).abs() <= 1e-9 * area(&b),
        "{total} vs {}",
        area(&b)
    );
    for (i, t) in m.tiles.iter().enumerate() {
        for u in &m.tiles[i + 1..] {
            assert_eq!(
                overlap(&t.core, &u.core),
                0.0,
                "tiles {} and {} overlap",
                t.id,
                u.id
            );
        }
        for a in 0..2 {
            assert!(t.core.min[a] >= b.min[a] && t.core.max[a] <= b.max[a]);
            assert_eq!(t.halo.min[a], t.core.min[a] - m.halo);
            assert_eq!(t.halo.max[a], t.core.max[a] + m.halo);
        }
    }
    // The index agrees with the boxes for every point.
    let idx = TileIndex::new(&m.tiles).unwrap();
    for n in d.ints.iter() {
        let p = d.world(n);
        let t = &m.tiles[idx.core_tile(p[0], p[1]) as usize];
        assert!(t.core.contains(p));
    }
    // Actual counts after bucketing stay near the estimates (uniform cells).
    let dir = tempfile::tempdir().unwrap();
    let inputs: Inputs = [(PathBuf::from("mem:s"), d)].into();
    let m2 = plan_bucket(
        dir.path(),
        &inputs,
        &[PathBuf::from("mem:s")],
        &c,
        PlanOptions::default(),
        2,
    );
    assert_eq!(m2.tiles, m.tiles);
    let rec = tiling::BucketRecord::load(dir.path()).unwrap().unwrap();
    for t in &rec.tiles {
        assert!(
            t.core_points + t.halo_points <= 11_000,
            "tile {}: {}",
            t.id,
            t.core_points + t.halo_points
        );
    }
}

#[test]
fn forced_grid_and_bad_options() {
    let d = Data {
        ints: Arc::new(skewed(4, 5000, 0, 100_000)),
        q: quant(0.01, [0.0; 3]),
    };
    let mut sources: Vec<Box<dyn PointSource>> =
        vec![Box::new(QSource::new(Path::new("mem:g"), d, None))];
    let s = tiling::scan(&mut sources, 1000, &Silent).unwrap();
    let b = s.bounds.unwrap();
    let c = cfg(1_000_000, 1.0);
    let opts = PlanOptions {
        tiles: Some((2, 2)),
        dry_run: true,
        ..PlanOptions::default()
    };
    let (m, sum) = tiling::plan(&s, &c, &opts).unwrap();
    assert_eq!((m.tiles.len(), m.layout.as_str()), (4, "regular 2x2"));
    let mx = 0.5 * (b.min[0] + b.max[0]);
    let my = b.min[1] + (b.max[1] - b.min[1]) * 0.5;
    assert_eq!(m.tiles[0].core.min[..2], b.min[..2]);
    assert_eq!(
        m.tiles[0].core.max[..2],
        [b.min[0] + (b.max[0] - b.min[0]) * 0.5, my]
    );
    assert!((m.tiles[0].core.max[0] - mx).abs() < 1e-9);
    assert_eq!(m.tiles[3].core.max[..2], b.max[..2]);
    assert_eq!(m.tiles[1].core.min[0], m.tiles[0].core.max[0]);
    assert_eq!(m.tiles[2].core.min[1], m.tiles[0].core.max[1]);
    let e: u64 = m.tiles.iter().map(|t| t.expected_core).sum();
    assert!((e as i64 - 5000).abs() <= 4, "{e}");
    assert_eq!(sum.tiles, 4);
    // A halo of at least half the tile is refused, naming both numbers.
    let e = tiling::plan(
        &s,
        &c,
        &PlanOptions {
            tiles: Some((400, 1)),
            dry_run: true,
            ..PlanOptions::default()
        },
    )
    .unwrap_err();
    assert!(matches!(e, TilingError::HaloTooWide { .. }), "{e}");
    assert!(e.to_string().contains("halo width 3.0000"), "{e}");
    let e = tiling::plan(
        &s,
        &c,
        &PlanOptions {
            tiles: Some((0, 3)),
            dry_run: true,
            ..PlanOptions::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("--tiles"), "{e}");
    // A zstd level past zstd's range: refused when the configuration
    // loads, and by plan for a configuration built in code.
    let e = c.with_overrides(&["tiling.zstd_level=40"]).unwrap_err();
    assert!(e.to_string().contains("tiling.zstd_level"), "{e}");
    let mut cz = c.clone();
    cz.tiling.zstd_level = 40;
    let e = tiling::plan(&s, &cz, &PlanOptions::default()).unwrap_err();
    assert!(e.to_string().contains("tiling.zstd_level = 40"), "{e}");
    // A budget the halo alone cannot meet is refused with the tile named.
    let c2 = cfg(1000, 2000.0);
    let e = tiling::plan(&s, &c2, &PlanOptions::default()).unwrap_err();
    assert!(matches!(e, TilingError::CannotMeetBudget { .. }), "{e}");
}

/// Reads every tile back and checks membership and exactness against the
/// inputs by brute force.
fn check_round_trip(work: &Path, m: &tiling::Manifest, data: &[&Data]) {
    // The manifest survives JSON exactly (tile edges decide membership).
    assert_eq!(&tiling::Manifest::load(work).unwrap().0, m);
    let q = &m.quantization;
    assert!(q.lossless);
    // Stored integer (from the global origin) of every input point.
    let mut expect: HashMap<[i64; 3], [f64; 3]> = HashMap::new();
    for d in data {
        for n in d.ints.iter() {
            let g = [0, 1, 2]
                .map(|a| n[a] + ((d.q.offset[a] - q.origin[a]) / q.scale[a]).round() as i64);
            assert!(expect.insert(g, d.world(n)).is_none());
        }
    }
    let mut core_seen: HashMap<[i64; 3], u32> = HashMap::new();
    let mut per_tile: Vec<BTreeSet<[i64; 3]>> = Vec::new();
    for t in &m.tiles {
        let tp = tiling::read_tile(work, t.id).unwrap();
        assert_eq!(tp.origin, m.tile_origin(t));
        let mut set = BTreeSet::new();
        for i in 0..tp.len() {
            let g = tp.quantized(i);
            let w = *expect
                .get(&g)
                .unwrap_or_else(|| panic!("tile {} holds unknown point {g:?}", t.id));
            let back = tp.world(i);
            for a in 0..3 {
                assert!(
                    (back[a] - w[a]).abs() <= 1e-9 * w[a].abs().max(1.0),
                    "{back:?} vs {w:?}"
                );
            }
            if tp.is_core[i] {
                assert!(
                    core_seen.insert(g, t.id).is_none(),
                    "point {g:?} in two cores"
                );
                assert!(
                    t.core.contains(w),
                    "core point outside the core box of tile {}",
                    t.id
                );
            } else {
                assert!(
                    t.halo.contains(w) && !t.core.contains(w) || on_core_max_edge(t, w),
                    "tile {}: halo point {w:?}",
                    t.id
                );
            }
            assert!(set.insert(g), "duplicate point in tile {}", t.id);
        }
        assert_eq!(tp.classification.len(), tp.len());
        per_tile.push(set);
    }
    assert_eq!(
        core_seen.len(),
        expect.len(),
        "every point in exactly one core"
    );
    // Every tile holds every point its closed halo box holds.
    for t in &m.tiles {
        let want = expect
            .iter()
            .filter(|(_, w)| {
                w[0] >= t.halo.min[0]
                    && w[0] <= t.halo.max[0]
                    && w[1] >= t.halo.min[1]
                    && w[1] <= t.halo.max[1]
            })
            .count();
        assert_eq!(per_tile[t.id as usize].len(), want, "tile {}", t.id);
    }
}

/// Core boxes are half-open: a point on an inner max edge is a halo point of
/// the tile below/left of it although its closed core box holds it.
fn on_core_max_edge(t: &tiling::TileRecord, w: [f64; 3]) -> bool {
    t.core.contains(w) && (w[0] == t.core.max[0] || w[1] == t.core.max[1])
}

#[test]
fn bucket_round_trip_two_inputs_exact() {
    let a = Data {
        ints: Arc::new(skewed(5, 6000, 6000, 40_000)),
        q: quant(0.01, [100.0, 200.0, 0.0]),
    };
    let b = Data {
        ints: Arc::new(skewed(6, 4000, 0, 40_000)),
        q: quant(0.01, [150.0, 180.0, -3.0]),
    };
    let inputs: Inputs = [
        (PathBuf::from("mem:a"), a.clone()),
        (PathBuf::from("mem:b"), b.clone()),
    ]
    .into();
    let dir = tempfile::tempdir().unwrap();
    let c = cfg(4000, 0.5);
    let m = plan_bucket(
        dir.path(),
        &inputs,
        &[PathBuf::from("mem:a"), PathBuf::from("mem:b")],
        &c,
        PlanOptions::default(),
        2,
    );
    assert!(m.tiles.len() >= 4);
    assert!(m.columns.classification && !m.columns.normals);
    check_round_trip(dir.path(), &m, &[&a, &b]);
    // Out-of-range tile ids are refused.
    let e = tiling::read_tile(dir.path(), m.tiles.len() as u32).unwrap_err();
    assert!(matches!(e, TilingError::NoSuchTile { .. }), "{e}");
}

#[test]
fn utm_coordinates_round_trip_exactly() {
    // Two files with scale 0.001: one offset at the site, one with offset 0
    // (integers beyond i32), both on one lattice.
    let mut rng = StdRng::seed_from_u64(7);
    let site: Vec<[i64; 3]> = (0..8000)
        .map(|_| {
            [
                rng.random_range(0..300_000),
                rng.random_range(0..300_000),
                rng.random_range(0..50_000),
            ]
        })
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let a = Data {
        ints: Arc::new(site.clone()),
        q: quant(0.001, [500_000.0, 5_400_000.0, 0.0]),
    };
    let b = Data {
        ints: Arc::new(
            site.iter()
                .map(|n| {
                    [
                        n[0] + 500_000_000 + 150_000,
                        n[1] + 5_400_000_000 + 1,
                        n[2] + 7,
                    ]
                })
                .collect(),
        ),
        q: quant(0.001, [0.0; 3]),
    };
    let inputs: Inputs = [
        (PathBuf::from("mem:site"), a.clone()),
        (PathBuf::from("mem:zero"), b.clone()),
    ]
    .into();
    let dir = tempfile::tempdir().unwrap();
    let c = cfg(5000, 2.0);
    let m = plan_bucket(
        dir.path(),
        &inputs,
        &[PathBuf::from("mem:site"), PathBuf::from("mem:zero")],
        &c,
        PlanOptions {
            tiles: Some((3, 2)),
            dry_run: false,
            ..PlanOptions::default()
        },
        1,
    );
    assert_eq!(m.quantization.origin, [500_000.0, 5_400_000.0, 0.0]);
    assert!(m.tiles.iter().all(|t| t.coord_bytes == 4));
    check_round_trip(dir.path(), &m, &[&a, &b]);
    // Integer equality with the LAS integers of file a, and local frames are
    // small numbers.
    let by_int: BTreeSet<[i64; 3]> = site.iter().copied().collect();
    let mut found = 0;
    for t in &m.tiles {
        let tp = tiling::read_tile(dir.path(), t.id).unwrap();
        for i in 0..tp.len() {
            let g = tp.quantized(i);
            if tp.is_core[i] && by_int.contains(&g) {
                found += 1;
            }
            assert!(tp.points_local[i][0].abs() < 1000.0 && tp.points_local[i][1].abs() < 1000.0);
        }
    }
    // b's points land on a's lattice too (shifted), so at least a's count.
    assert!(found >= site.len(), "{found}");
}

fn spill_bytes(work: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(work.join("spill"))
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn deterministic_across_worker_counts_and_memory_pressure() {
    // 200k points in 16 tiles: buffers pass the 4 MiB floor of the budget,
    // so forced partial flushes (largest first) happen.
    let d = Data {
        ints: Arc::new(skewed(8, 200_000, 0, 1_000_000)),
        q: quant(0.001, [500_000.0, 5_400_000.0, 0.0]),
    };
    let inputs: Inputs = [(PathBuf::from("mem:d"), d.clone())].into();
    let order = [PathBuf::from("mem:d")];
    let c = cfg(1_000_000, 1.0)
        .with_overrides(&["tiling.memory_mib=1"])
        .unwrap();
    let opts = PlanOptions {
        tiles: Some((4, 4)),
        dry_run: false,
        ..PlanOptions::default()
    };
    let (d1, d2) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let open = opener(&inputs, None);
    tiling::plan_work_dir(d1.path(), &order, &open, &c, &opts, &Silent).unwrap();
    tiling::plan_work_dir(d2.path(), &order, &open, &c, &opts, &Silent).unwrap();
    let r1 = tiling::bucket(d1.path(), &c, &open, &BucketOptions { workers: 1 }, &Silent).unwrap();
    let r2 = tiling::bucket(d2.path(), &c, &open, &BucketOptions { workers: 3 }, &Silent).unwrap();
    assert_eq!((r1.points_read, r2.points_read), (200_000, 200_000));
    assert!(
        r1.buffer_peak <= r1.buffer_budget + 256,
        "{} > {}",
        r1.buffer_peak,
        r1.buffer_budget
    );
    let rec = tiling::BucketRecord::load(d1.path()).unwrap().unwrap();
    assert!(
        rec.tiles
            .iter()
            .any(|t| t.blocks >= 2 && t.core_points + t.halo_points < 65_536),
        "no forced flush: {:?}",
        rec.tiles
    );
    assert_eq!(spill_bytes(d1.path()), spill_bytes(d2.path()));
    assert_eq!(
        std::fs::read(d1.path().join("manifest.json")).unwrap(),
        std::fs::read(d2.path().join("manifest.json")).unwrap()
    );
    let m = tiling::Manifest::load(d1.path()).unwrap().0;
    check_round_trip(d1.path(), &m, &[&d]);
    // With a roomier budget the chunk size differs between worker counts
    // (it is derived from both); the bytes still do not.
    let c64 = c.with_overrides(&["tiling.memory_mib=64"]).unwrap();
    let (d3, d4) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    for (d, w) in [(&d3, 1), (&d4, 3)] {
        tiling::plan_work_dir(d.path(), &order, &open, &c64, &opts, &Silent).unwrap();
        tiling::bucket(
            d.path(),
            &c64,
            &open,
            &BucketOptions { workers: w },
            &Silent,
        )
        .unwrap();
    }
    assert_eq!(spill_bytes(d3.path()), spill_bytes(d4.path()));
    assert_ne!(
        spill_bytes(d3.path()),
        spill_bytes(d1.path()),
        "memory_mib=1 should have forced partial blocks"
    );
}

#[test]
fn interrupted_bucket_leaves_nothing_finished_and_reruns_clean() {
    let d = Data {
        ints: Arc::new(skewed(9, 150_000, 0, 100_000)),
        q: quant(0.01, [0.0; 3]),
    };
    let inputs: Inputs = [(PathBuf::from("mem:k"), d.clone())].into();
    let order = [PathBuf::from("mem:k")];
    let c = cfg(1_000_000, 1.0);
    let opts = PlanOptions {
        tiles: Some((3, 3)),
        dry_run: false,
        ..PlanOptions::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path();
    let good = opener(&inputs, None);
    tiling::plan_work_dir(w, &order, &good, &c, &opts, &Silent).unwrap();
    // Crash when the third chunk is asked for.
    let bad = opener(&inputs, Some(2));
    let e = tiling::bucket(w, &c, &bad, &BucketOptions { workers: 2 }, &Silent).unwrap_err();
    assert!(e.to_string().contains("injected failure"), "{e}");
    assert!(!w.join("bucket.json").exists());
    assert!(!w.join("spill").exists());
    assert!(!w.join(".bucket.staging").exists());
    let e = tiling::read_tile(w, 0).unwrap_err();
    assert!(e.to_string().contains("bucket has not finished"), "{e}");
    // A kill leaves the staging folder and maybe a renamed spill folder
    // without bucket.json; the rerun discards both.
    std::fs::create_dir_all(w.join(".bucket.staging")).unwrap();
    std::fs::write(w.join(".bucket.staging/t000000.pgspill"), b"half").unwrap();
    std::fs::create_dir_all(w.join("spill")).unwrap();
    std::fs::write(w.join("spill/t000099.pgspill"), b"stale").unwrap();
    let r = tiling::bucket(w, &c, &good, &BucketOptions { workers: 1 }, &Silent).unwrap();
    assert!(!r.skipped);
    assert!(!w.join("spill/t000099.pgspill").exists());
    let m = tiling::Manifest::load(w).unwrap().0;
    check_round_trip(w, &m, &[&d]);
    // Same bytes as a clean run elsewhere.
    let other = tempfile::tempdir().unwrap();
    tiling::plan_work_dir(other.path(), &order, &good, &c, &opts, &Silent).unwrap();
    tiling::bucket(
        other.path(),
        &c,
        &good,
        &BucketOptions { workers: 2 },
        &Silent,
    )
    .unwrap();
    assert_eq!(spill_bytes(w), spill_bytes(other.path()));
    // Rerun after success: a no-op that does not even open the inputs.
    let before = spill_bytes(w);
    let none = |p: &Path, _: &ReadOptions| -> Result<Box<dyn PointSource>, ReadError> {
        panic!("opened {p:?}")
    };
    let r = tiling::bucket(w, &c, &none, &BucketOptions { workers: 1 }, &Silent).unwrap();
    assert!(r.skipped);
    assert_eq!(r.points_read, 150_000);
    assert_eq!(spill_bytes(w), before);
    // Bucket follows the manifest: another config does not redo the work.
    let c2 = cfg(2_000_000, 1.0);
    assert!(
        tiling::bucket(w, &c2, &none, &BucketOptions { workers: 1 }, &Silent)
            .unwrap()
            .skipped
    );
}

#[test]
fn plan_reuses_fresh_scan_and_detects_changed_inputs() {
    let d = Data {
        ints: Arc::new(skewed(10, 3000, 0, 10_000)),
        q: quant(0.01, [0.0; 3]),
    };
    let files = tempfile::tempdir().unwrap();
    // A real file gives the input a size and mtime; its content is not read
    // (the opener serves the points).
    let f = files.path().join("in.las");
    std::fs::write(&f, b"0123456789").unwrap();
    let f = std::path::absolute(&f).unwrap();
    let inputs: Inputs = [(f.clone(), d.clone())].into();
    let inner = opener(&inputs, None);
    // Both passes read with the planned class filter.
    let open = |p: &Path, o: &ReadOptions| {
        assert_eq!(o.classes, [2, 6]);
        inner(p, o)
    };
    let c = cfg(1000, 0.5)
        .with_overrides(&["input.classes=[2, 6]"])
        .unwrap();
    let work = files.path().join("work");
    // Dry run: nothing written.
    let dry = tiling::plan_work_dir(
        &work,
        std::slice::from_ref(&f),
        &open,
        &c,
        &PlanOptions {
            tiles: None,
            dry_run: true,
            ..PlanOptions::default()
        },
        &Silent,
    )
    .unwrap();
    assert!(!work.exists());
    assert!(!dry.wrote_manifest && !dry.reused_scan);
    let r1 = tiling::plan_work_dir(
        &work,
        std::slice::from_ref(&f),
        &open,
        &c,
        &PlanOptions::default(),
        &Silent,
    )
    .unwrap();
    assert!(r1.wrote_manifest && !r1.reused_scan);
    assert_eq!(r1.manifest.inputs[0].file.unwrap().size, 10);
    tiling::bucket(&work, &c, &open, &BucketOptions::default(), &Silent).unwrap();
    let r2 = tiling::plan_work_dir(
        &work,
        std::slice::from_ref(&f),
        &open,
        &c,
        &PlanOptions::default(),
        &Silent,
    )
    .unwrap();
    assert!(r2.reused_scan && !r2.wrote_manifest);
    assert!(
        work.join("bucket.json").exists(),
        "an unchanged plan keeps the bucket result"
    );
    // A different plan drops the done marker.
    let r3 = tiling::plan_work_dir(
        &work,
        std::slice::from_ref(&f),
        &open,
        &c,
        &PlanOptions {
            tiles: Some((2, 1)),
            dry_run: false,
            ..PlanOptions::default()
        },
        &Silent,
    )
    .unwrap();
    assert!(r3.wrote_manifest && !work.join("bucket.json").exists());
    // Changing the file after plan makes bucket refuse.
    std::fs::write(&f, b"01234567890").unwrap();
    let e = tiling::bucket(&work, &c, &open, &BucketOptions::default(), &Silent).unwrap_err();
    assert!(matches!(e, TilingError::InputChanged { .. }), "{e}");
    // No points at all is a clear error.
    let empty: Inputs = [(
        PathBuf::from("mem:e"),
        Data {
            ints: Arc::new(Vec::new()),
            q: d.q,
        },
    )]
    .into();
    let oe = opener(&empty, None);
    let e = tiling::plan_work_dir(
        &work,
        &[PathBuf::from("mem:e")],
        &oe,
        &c,
        &PlanOptions::default(),
        &Silent,
    )
    .unwrap_err();
    assert!(matches!(e, TilingError::NoPoints { .. }), "{e}");
}

/// A source that counts how many sources are open at once.
struct Tracked {
    inner: QSource,
    live: Arc<std::sync::atomic::AtomicUsize>,
}

impl PointSource for Tracked {
    fn info(&self) -> &SourceInfo {
        self.inner.info()
    }
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        self.inner.read_chunk(chunk, max)
    }
}

impl Drop for Tracked {
    fn drop(&mut self) {
        self.live.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
    }
}

#[test]
fn many_inputs_are_opened_one_at_a_time() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let names: Vec<PathBuf> = (0..6)
        .map(|i| PathBuf::from(format!("mem:part{i}")))
        .collect();
    let inputs: Inputs = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let d = Data {
                ints: Arc::new(skewed(20 + i as u64, 2000, 0, 10_000)),
                q: quant(0.01, [i as f64 * 100.0, 0.0, 0.0]),
            };
            (n.clone(), d)
        })
        .collect();
    let live = Arc::new(AtomicUsize::new(0));
    let most = Arc::new(AtomicUsize::new(0));
    let open = |p: &Path, _: &ReadOptions| -> Result<Box<dyn PointSource>, ReadError> {
        let now = live.fetch_add(1, Ordering::SeqCst) + 1;
        most.fetch_max(now, Ordering::SeqCst);
        let d = inputs[p].clone();
        Ok(Box::new(Tracked {
            inner: QSource::new(p, d, None),
            live: live.clone(),
        }))
    };
    let dir = tempfile::tempdir().unwrap();
    let c = cfg(3000, 0.5);
    let rep = tiling::plan_work_dir(
        dir.path(),
        &names,
        &open,
        &c,
        &PlanOptions::default(),
        &Silent,
    )
    .unwrap();
    assert_eq!(rep.manifest.total_points, 12_000);
    assert_eq!(rep.manifest.inputs.len(), 6);
    let r = tiling::bucket(
        dir.path(),
        &c,
        &open,
        &BucketOptions { workers: 2 },
        &Silent,
    )
    .unwrap();
    assert_eq!(r.points_read, 12_000);
    assert_eq!(most.load(Ordering::SeqCst), 1);
    assert_eq!(live.load(Ordering::SeqCst), 0);
    let data: Vec<&Data> = names.iter().map(|n| &inputs[n]).collect();
    check_round_trip(dir.path(), &rep.manifest, &data);
    // Largest tile first, as recorded.
    let rec = tiling::BucketRecord::load(dir.path()).unwrap().unwrap();
    let order = rec.largest_first();
    let size = |id: u32| rec.tiles[id as usize].core_points + rec.tiles[id as usize].halo_points;
    assert_eq!(order.len(), rec.tiles.len());
    assert!(order.windows(2).all(|w| size(w[0]) >= size(w[1])));
}
