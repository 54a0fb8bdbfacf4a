//! Diagnostic driver for the optimiser on the tiles of a bucketed work
//! directory: for every tile, builds the patch graph up to the optimisation
//! (init + segment, with the plan's σ and the tile's seed, as `tile` does),
//! then prints where the energy sits — per-patch shares binned by the
//! patch centre's distance to the tile's core box (in σ, negative inside)
//! and by point count — before and after the optimisation, and what the
//! optimisation cost (iterations, energy evaluations, CPU seconds).
//!
//! ```text
//! patchgraph plan IN.laz --work W --tiles 2x2 && patchgraph bucket --work W
//! cargo run --release --example opt_tiles -- W [--tile N] [--set key=value ...]
//! ```
//!
//! A 1×1 plan gives the untiled graph with the same σ for comparison.

use std::path::PathBuf;
use std::time::Instant;

use patchgraph::config::Length;
use patchgraph::geom::Bounds3;
use patchgraph::patch::optimize::{self, CurvatureWeight, PatchEnergy};
use patchgraph::patch::{init, segment, PatchGraph};
use patchgraph::pipeline::tiled::tile_seed;
use patchgraph::progress::Silent;
use patchgraph::tiling::{self, Manifest};
use patchgraph::Config;

fn cpu_seconds() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    let Some(rest) = s.rsplit_once(')').map(|r| r.1) else {
        return f64::NAN;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    (tick(11) + tick(12)) / 100.0
}

/// Signed xy distance from p to the box's boundary: negative inside.
#[allow(clippy::needless_range_loop)]
fn signed_xy(p: [f64; 3], b: &Bounds3) -> f64 {
    let mut out = 0.0f64;
    let mut inside = f64::INFINITY;
    for a in 0..2 {
        let d = (b.min[a] - p[a]).max(p[a] - b.max[a]);
        if d > 0.0 {
            out += d * d;
        }
        inside = inside.min(-d);
    }
    if out > 0.0 {
        out.sqrt()
    } else {
        -inside
    }
}

const EDGES: [f64; 7] = [-8.0, -4.0, -2.0, 0.0, 1.0, 2.0, 3.0];

fn bin_of(d: f64) -> usize {
    EDGES.iter().take_while(|&&e| d >= e).count()
}

fn bin_name(b: usize) -> String {
    match b {
        0 => format!("d<{}", EDGES[0]),
        b if b == EDGES.len() => format!("d>={}", EDGES[b - 1]),
        b => format!("[{},{})", EDGES[b - 1], EDGES[b]),
    }
}

fn table(title: &str, graph: &PatchGraph, e: &[PatchEnergy], dist: &[f64]) {
    let np = e.len().max(1) as f64;
    let total: f64 = e.iter().map(|p| p.total()).sum::<f64>() / np;
    let avg = graph.patches.iter().map(|p| p.points.len()).sum::<usize>() as f64 / np;
    println!(
        "  {title}: E {total:.5}  (patches {}, avg points {avg:.1})",
        e.len()
    );
    println!(
        "    {:>10} {:>6} {:>7} {:>9} {:>9} {:>9} {:>9} {:>7}",
        "d/σ", "n", "pts", "fit", "cur", "con", "total", "E share"
    );
    for b in 0..=EDGES.len() {
        let ids: Vec<usize> = (0..e.len()).filter(|&k| bin_of(dist[k]) == b).collect();
        if ids.is_empty() {
            continue;
        }
        let n = ids.len() as f64;
        let m = |f: &dyn Fn(&PatchEnergy) -> f64| ids.iter().map(|&k| f(&e[k])).sum::<f64>() / n;
        let pts = ids
            .iter()
            .map(|&k| graph.patches[k].points.len())
            .sum::<usize>() as f64
            / n;
        let tot = m(&|p| p.total());
        println!(
            "    {:>10} {:>6} {:>7.1} {:>9.4} {:>9.4} {:>9.4} {:>9.4} {:>6.1}%",
            bin_name(b),
            ids.len(),
            pts,
            m(&|p| p.fit),
            m(&|p| p.cur),
            m(&|p| p.con),
            tot,
            100.0 * tot * n / np / total.max(f64::MIN_POSITIVE)
        );
    }
    // By point count relative to the average (λ_k > 0 below one half).
    let small: Vec<usize> = (0..e.len())
        .filter(|&k| (graph.patches[k].points.len() as f64) < 0.5 * avg)
        .collect();
    let s: f64 = small.iter().map(|&k| e[k].total()).sum::<f64>();
    println!(
        "    patches under half the average points: {} ({:.1} % of E)",
        small.len(),
        100.0 * s / np / total.max(f64::MIN_POSITIVE)
    );
    let mut order: Vec<usize> = (0..e.len()).collect();
    order.sort_by(|&a, &b| e[b].total().total_cmp(&e[a].total()));
    let top: Vec<String> = order
        .iter()
        .take(TOP)
        .map(|&k| {
            format!(
                "{:.1}@d{:.1}/n{}/deg{}(cur {:.1}, con {:.1})",
                e[k].total(),
                dist[k],
                graph.patches[k].points.len(),
                graph.adjacency[k].len(),
                e[k].cur,
                e[k].con
            )
        })
        .collect();
    let mut tot: Vec<f64> = e.iter().map(|p| p.total()).collect();
    tot.sort_by(|a, b| a.total_cmp(b));
    println!(
        "    median {:.3}; top {TOP}: {}",
        tot.get(tot.len() / 2).copied().unwrap_or(0.0),
        top.join(" ")
    );
}

const TOP: usize = 8;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut work: Option<PathBuf> = None;
    let mut only: Option<u32> = None;
    let mut sets = Vec::new();
    let mut whole: Option<PathBuf> = None;
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--tile" => {
                i += 1;
                only = Some(args.get(i).ok_or("--tile needs a value")?.parse()?);
            }
            "--whole" => {
                i += 1;
                whole = Some(PathBuf::from(args.get(i).ok_or("--whole needs a value")?));
            }
            "--set" => {
                i += 1;
                sets.push(args.get(i).ok_or("--set needs a value")?.clone());
            }
            a => work = Some(PathBuf::from(a)),
        }
        i += 1;
    }
    let work = work.ok_or("usage: opt_tiles WORK [--tile N] [--set k=v]")?;
    let (m, _): (Manifest, String) = Manifest::load(&work)?;
    let mut cfg = Config::default().with_overrides(&sets)?;
    cfg.patch.sigma = Length::Value(m.sigma);
    println!("sigma {:.5}  tiles {}", m.sigma, m.tiles.len());
    // The untiled graph (a 1×1 plan of the same input and σ): its patch
    // centres in world coordinates and energies before and after.
    let reference = match &whole {
        Some(w) => {
            let (wm, _) = Manifest::load(w)?;
            let tp = tiling::read_tile(w, 0)?;
            let (mut g, _) = init::init(&tp.points_local, tp.origin, &cfg, &Silent)?;
            segment::segment(
                &mut g,
                &tp.points_local,
                &cfg,
                tile_seed(cfg.patch.seed, 0),
                &Silent,
            );
            let e0 = optimize::patch_energies(&g, &tp.points_local, &cfg, CurvatureWeight::Paper);
            optimize::optimize(&mut g, &tp.points_local, &cfg, &Silent);
            let e1 = optimize::patch_energies(&g, &tp.points_local, &cfg, CurvatureWeight::Paper);
            let c: Vec<[f64; 3]> = g
                .patches
                .iter()
                .map(|p| [0, 1, 2].map(|a| p.center[a] + tp.origin[a]))
                .collect();
            println!("whole: sigma {:.5}, patches {}", wm.sigma, c.len());
            Some((c, e0, e1))
        }
        None => None,
    };
    for rec in &m.tiles {
        if only.is_some_and(|t| t != rec.id) {
            continue;
        }
        let tp = tiling::read_tile(&work, rec.id)?;
        let pts = &tp.points_local;
        let (mut g, st) = init::init(pts, tp.origin, &cfg, &Silent)?;
        let seed = tile_seed(cfg.patch.seed, rec.id);
        segment::segment(&mut g, pts, &cfg, seed, &Silent);
        let dist: Vec<f64> = g
            .patches
            .iter()
            .map(|p| {
                let w = [0, 1, 2].map(|a| p.center[a] + tp.origin[a]);
                signed_xy(w, &tp.core) / m.sigma
            })
            .collect();
        println!(
            "tile {}: points {} (core {}), noise {:.6}, patches {}",
            rec.id,
            pts.len(),
            tp.is_core.iter().filter(|&&c| c).count(),
            st.noise,
            g.patches.len()
        );
        let e0 = optimize::patch_energies(&g, pts, &cfg, CurvatureWeight::Paper);
        table("start", &g, &e0, &dist);
        let c0 = cpu_seconds();
        let t0 = Instant::now();
        let os = optimize::optimize(&mut g, pts, &cfg, &Silent);
        let (t, c) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
        let e1 = optimize::patch_energies(&g, pts, &cfg, CurvatureWeight::Paper);
        table("after", &g, &e1, &dist);
        if let Some((c, w0, w1)) = &reference {
            let mean = |ids: &[usize], e: &[PatchEnergy]| {
                let n = ids.len().max(1) as f64;
                [
                    ids.iter().map(|&k| e[k].fit).sum::<f64>() / n,
                    ids.iter().map(|&k| e[k].cur).sum::<f64>() / n,
                    ids.iter().map(|&k| e[k].con).sum::<f64>() / n,
                ]
            };
            let wid: Vec<usize> = (0..c.len())
                .filter(|&k| signed_xy(c[k], &tp.core) < 0.0)
                .collect();
            let tid: Vec<usize> = (0..dist.len()).filter(|&k| dist[k] < 0.0).collect();
            let f = |v: [f64; 3]| {
                format!(
                    "fit {:.3} cur {:.3} con {:.3} = {:.3}",
                    v[0],
                    v[1],
                    v[2],
                    v[0] + v[1] + v[2]
                )
            };
            println!(
                "  core patches, start: tile {} {} | whole {} {}",
                tid.len(),
                f(mean(&tid, &e0)),
                wid.len(),
                f(mean(&wid, w0))
            );
            println!(
                "  core patches, after: tile {} {} | whole {} {}",
                tid.len(),
                f(mean(&tid, &e1)),
                wid.len(),
                f(mean(&wid, w1))
            );
        }
        let traj: Vec<String> = os.energy.iter().map(|e| format!("{e:.4}")).collect();
        println!(
            "  optimise: {} iterations, {} evaluations, {t:.2} s, {c:.2} CPU-s; E {}",
            os.iterations,
            os.evaluations,
            traj.join(" ")
        );
    }
    Ok(())
}
