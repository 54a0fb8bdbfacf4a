//! Benchmark driver for the feature stage (paper §3.4–3.5): creases, corners
//! and borders of one in-memory tile built from a generated scene.
//!
//! ```text
//! cargo run --release --example bench_features -- [--scene block] [--points 1000000]
//!     [--noise 0.2] [--seed 1] [--sigma S] [--no-borders] [--set key=value]...
//!     [--input DIR/points.laz] [--lines] [--gaps] [--diagnose]
//! ```
//!
//! Samples the scene uniformly (noise in % of the bbox diagonal, as the
//! judge), builds the patch graph (timed, not part of the feature stage),
//! then times `feature::creases` and `feature::borders_in_graph` (together
//! exactly `feature::extract`, the pipeline's feature stage) separately, in
//! wall and CPU seconds, and
//! prints line/corner counts and the judge's feature recall and precision at
//! τ = 0.5 % and 1 % of the diagonal (crease lines only, as the judge wants
//! them), plus peak RSS.

#![allow(clippy::needless_range_loop)]

use std::time::Instant;

use patchgraph::feature::{self, feature_score, polyline_segments};
use patchgraph::geom::LineKind;
use patchgraph::progress::Silent;
use patchgraph::synth::{sample_uniform, Scene, SceneKind, SceneParams};
use patchgraph::Config;

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// CPU seconds (user + system, all threads) this process has used so far:
/// on a shared machine the CPU time tells what an idle machine would take
/// far better than the wall time does.
fn cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // Fields after the parenthesised command name; utime and stime
            // are fields 14 and 15 of the whole line, in clock ticks.
            let rest = s.rsplit_once(')')?.1;
            let f: Vec<&str> = rest.split_whitespace().collect();
            let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks / 100.0)
        })
        .unwrap_or(f64::NAN)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let scene_name: String = arg(&args, "--scene", "block".to_string());
    let n: f64 = arg(&args, "--points", 1e6);
    let noise: f64 = arg(&args, "--noise", 0.2);
    let seed: u64 = arg(&args, "--seed", 1);
    let sigma: f64 = arg(&args, "--sigma", 0.0);
    let borders = !args.iter().any(|a| a == "--no-borders");

    // `--input FILE` benchmarks a point file instead (for a judge scene
    // directory written by gen.py: its sharp edges are the ground truth).
    let input: Option<String> = args
        .iter()
        .position(|a| a == "--input")
        .and_then(|i| args.get(i + 1).cloned());
    let (points, gt, gt_border) = match &input {
        Some(path) => load_input(path)?,
        None => {
            let kind: SceneKind = scene_name.parse()?;
            let scene = Scene::build(
                kind,
                &SceneParams {
                    seed,
                    ..SceneParams::default()
                },
            )?;
            let t = Instant::now();
            let points = sample_uniform(&scene, n as usize, noise / 100.0 * scene.diag, seed);
            println!(
                "scene {scene_name}: {} points, noise {noise} % of diag {:.3} m, sampled in {:.2} s",
                points.len(),
                scene.diag,
                t.elapsed().as_secs_f64()
            );
            (points, scene.sharp_segments(), scene.border_segments())
        }
    };
    let diag = {
        let mut b = patchgraph::geom::Bounds3::empty();
        for p in &points {
            b.extend(*p);
        }
        b.diagonal()
    };
    let sets: Vec<String> = args
        .windows(2)
        .filter(|w| w[0] == "--set")
        .map(|w| w[1].clone())
        .collect();
    let mut cfg = Config::default().with_overrides(&sets)?;
    if sigma > 0.0 {
        cfg.patch.sigma = patchgraph::config::Length::Value(sigma);
    }
    let t = Instant::now();
    let (graph, stats) = patchgraph::patch::build(&points, [0.0; 3], &cfg, seed, &Silent)?;
    println!(
        "patch graph: sigma {:.4} m, {} patches, {} edges, built in {:.2} s",
        stats.sigma,
        stats.patches,
        stats.edges,
        t.elapsed().as_secs_f64()
    );

    if args.iter().any(|a| a == "--linked") {
        linked_pairs(&graph, &points, &gt, 0.005 * diag, &cfg);
    }
    if args.iter().any(|a| a == "--diagnose") {
        diagnose(&graph, &gt, &cfg);
    }
    // Exactly what `feature::extract` (the pipeline's feature stage) runs:
    // creases, then borders of the suspect patches.
    let (t, c) = (Instant::now(), cpu_seconds());
    let pairs = feature::crease_pair_points(&graph, &points, &cfg.feature);
    let fp: Vec<feature::FeaturePoint> = pairs.iter().map(|p| p.point).collect();
    let fs = feature::creases_from(&fp, graph.sigma, &cfg.feature);
    let (t_crease, c_crease) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
    let (t, c) = (Instant::now(), cpu_seconds());
    let bl = if borders {
        feature::borders_in_graph(&graph, &points, &pairs, &cfg.border, &cfg.feature)
    } else {
        Vec::new()
    };
    let (t_border, c_border) = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
    println!(
        "features: {} crease lines, {} corners in {:.3} s; {} border lines ({} closed) in {:.3} s; total {:.3} s wall, {:.2} CPU-s (creases {:.2}, borders {:.2}) on {} threads",
        fs.lines.len(),
        fs.corners.len(),
        t_crease,
        bl.len(),
        bl.iter().filter(|l| l.closed).count(),
        t_border,
        t_crease + t_border,
        c_crease + c_border,
        c_crease,
        c_border,
        rayon::current_num_threads()
    );
    if args.iter().any(|a| a == "--lines") {
        for l in &bl {
            let len: f64 = l
                .points
                .windows(2)
                .map(|w| {
                    ((w[0][0] - w[1][0]).powi(2)
                        + (w[0][1] - w[1][1]).powi(2)
                        + (w[0][2] - w[1][2]).powi(2))
                    .sqrt()
                })
                .sum();
            let (a, b) = (l.points[0], l.points[l.points.len() - 1]);
            println!(
                "border {} pts len {len:.2} closed {}: {:.2?} .. {:.2?}",
                l.points.len(),
                l.closed,
                a,
                b
            );
        }
        for l in &fs.lines {
            let d: Vec<f64> = l
                .points
                .iter()
                .map(|p| {
                    gt.iter()
                        .map(|s| feature::metric::hausdorff_to_segment(&[*p], s[0], s[1]))
                        .fold(f64::INFINITY, f64::min)
                })
                .collect();
            let len: f64 = l
                .points
                .windows(2)
                .map(|w| {
                    ((w[0][0] - w[1][0]).powi(2)
                        + (w[0][1] - w[1][1]).powi(2)
                        + (w[0][2] - w[1][2]).powi(2))
                    .sqrt()
                })
                .sum();
            let (a, b) = (l.points[0], l.points[l.points.len() - 1]);
            let gap =
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            println!(
                "line {} pts len {:.3} closed {} ends {:.3?} .. {:.3?} ({gap:.3} apart): dist to GT mean {:.4} max {:.4}",
                l.points.len(),
                len,
                l.closed,
                a,
                b,
                d.iter().sum::<f64>() / d.len() as f64,
                d.iter().fold(0.0f64, |a, &b| a.max(b))
            );
        }
    }
    let out = polyline_segments(fs.lines.iter().filter(|l| l.kind == LineKind::Crease));
    if args.iter().any(|a| a == "--gaps") {
        gaps(&graph, &points, &gt, &out, 0.005 * diag, &cfg);
    }
    for tau in [0.5, 1.0] {
        let s = feature_score(&gt, &out, tau / 100.0 * diag, 0.0005 * diag);
        println!(
            "tau {tau} %: feature recall {:.3}, precision {:.3} (GT length {:.3} m, output {:.3} m)",
            s.recall.unwrap_or(f64::NAN),
            s.precision.unwrap_or(f64::NAN),
            s.gt_length,
            s.out_length
        );
    }
    if !gt_border.is_empty() {
        let s = feature_score(
            &gt_border,
            &polyline_segments(bl.iter()),
            0.01 * diag,
            0.0005 * diag,
        );
        println!(
            "borders at tau 1 %: recall {:.3}, precision {:.3}",
            s.recall.unwrap_or(f64::NAN),
            s.precision.unwrap_or(f64::NAN)
        );
    }
    println!("peak RSS {:.0} MiB", peak_rss_mib());
    Ok(())
}

/// Why patch pairs near the true creases do or do not give feature points.
fn diagnose(graph: &patchgraph::patch::PatchGraph, segs: &[[[f64; 3]; 2]], cfg: &Config) {
    use patchgraph::feature::metric::hausdorff_to_segment;
    let near_crease = |p: [f64; 3]| {
        segs.iter()
            .map(|s| hausdorff_to_segment(&[p], s[0], s[1]))
            .fold(f64::INFINITY, f64::min)
    };
    let sigma = graph.sigma;
    let centres: Vec<[f64; 3]> = graph.patches.iter().map(|p| p.center).collect();
    let index = patchgraph::spatial::KdIndex::new(&centres);
    let (mut conn, mut share, mut ok, mut fail, mut total) = (0, 0, 0, 0, 0);
    let mut split = 0;
    for a in 0..graph.patches.len() {
        if near_crease(centres[a]) > sigma {
            continue;
        }
        if graph.patches[a].primitive.is_some() {
            split += 1;
        }
        for (b, _) in index.within(&centres[a], cfg.feature.pair_distance * sigma) {
            if b <= a || near_crease(centres[b]) > sigma {
                continue;
            }
            let (_, na) = graph.patches[a].project(centres[a]);
            let (_, nb) = graph.patches[b].project(centres[b]);
            let c = (na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2]).abs();
            if c > 0.9 {
                continue; // same side
            }
            total += 1;
            if graph.connected(a as u32, b as u32) {
                conn += 1;
                continue;
            }
            let sa = &graph.adjacency[a];
            if graph.adjacency[b]
                .iter()
                .any(|x| sa.binary_search(x).is_ok())
            {
                share += 1;
                continue;
            }
            match feature::crease::intersect(
                &graph.patches[a],
                &graph.patches[b],
                true,
                None,
                0.2,
                sigma,
            ) {
                Some(_) => ok += 1,
                None => fail += 1,
            }
        }
    }
    println!(
        "diagnose: {split} split patches within sigma of a crease; cross-crease pairs {total}: connected {conn}, share a neighbour {share}, intersect ok {ok}, failed {fail}"
    );
    let mut angs: Vec<f64> = graph
        .patches
        .iter()
        .map(|p| {
            let (_, n) = feature::crease::frame_plane(p);
            let f = p.frame.n;
            (n[0] * f[0] + n[1] * f[1] + n[2] * f[2])
                .abs()
                .min(1.0)
                .acos()
                .to_degrees()
        })
        .collect();
    angs.sort_by(f64::total_cmp);
    let k = angs.len();
    println!(
        "angle(frame n, LSF n at origin): p50 {:.1} p90 {:.1} p99 {:.1}",
        angs[k / 2],
        angs[k * 9 / 10],
        angs[k * 99 / 100]
    );
    let mut sizes: Vec<usize> = graph.patches.iter().map(|p| p.points.len()).collect();
    sizes.sort();
    println!(
        "patch sizes p10 {} p50 {} p90 {}; noise {:.5}",
        sizes[k / 10],
        sizes[k / 2],
        sizes[k * 9 / 10],
        graph.noise
    );
    // Pairs whose intersection lands far from every true crease.
    let mut far = std::collections::BTreeMap::<String, usize>::new();
    let max_res = 2.0 * graph.noise;
    for a in 0..graph.patches.len() {
        for (b, _) in index.within(&centres[a], cfg.feature.pair_distance * sigma) {
            if b <= a {
                continue;
            }
            let (pa, pb) = (&graph.patches[a], &graph.patches[b]);
            let Some(fp) = feature::crease::intersect(pa, pb, true, None, 0.26, sigma) else {
                continue;
            };
            let d = near_crease(fp.pos);
            let linked = graph.connected(a as u32, b as u32)
                || graph.adjacency[b]
                    .iter()
                    .any(|x| graph.adjacency[a].binary_search(x).is_ok());
            let (_, na) = feature::crease::frame_plane(pa);
            let (_, nb) = feature::crease::frame_plane(pb);
            let ang = (na[0] * nb[0] + na[1] * nb[1] + na[2] * nb[2])
                .abs()
                .min(1.0)
                .acos()
                .to_degrees();
            let key = format!(
                "{} linked={} clean={}{} prim={}{} ang>{}",
                if d > 3.0 * sigma { "FAR " } else { "NEAR" },
                linked,
                pa.residual <= max_res,
                pb.residual <= max_res,
                pa.primitive.is_some() as u8,
                pb.primitive.is_some() as u8,
                (ang / 10.0).floor() * 10.0
            );
            *far.entry(key).or_default() += 1;
        }
    }
    for (k, v) in far {
        println!("  {k}: {v}");
    }
}

type Segments = Vec<[[f64; 3]; 2]>;

/// Points of a file in the frame of its judge scene (`scene.json` offset
/// next to it, else the floor of the first point), with the scene's sharp
/// and border edges when `gt_sharp_edges.txt` / `gt_boundary_edges.txt` sit
/// beside it.
fn load_input(path: &str) -> anyhow::Result<(Vec<[f64; 3]>, Segments, Segments)> {
    use patchgraph::io::{open_points, PointChunk, ReadOptions};
    let path = std::path::Path::new(path);
    let dir = path.parent().unwrap_or(std::path::Path::new("."));
    let mut src = open_points(path, &ReadOptions::default())?;
    let mut chunk = PointChunk::default();
    let mut world = Vec::new();
    while src.read_chunk(&mut chunk, 1 << 20)? {
        world.extend_from_slice(&chunk.xyz);
    }
    let offset = std::fs::read_to_string(dir.join("scene.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
        .and_then(|j| {
            let o = j.get("offset")?.as_array()?.clone();
            Some([
                o.first()?.as_f64()?,
                o.get(1)?.as_f64()?,
                o.get(2)?.as_f64()?,
            ])
        })
        .or_else(|| world.first().map(|p: &[f64; 3]| p.map(f64::floor)))
        .unwrap_or([0.0; 3]);
    let shift = |p: [f64; 3]| [p[0] - offset[0], p[1] - offset[1], p[2] - offset[2]];
    let points: Vec<[f64; 3]> = world.into_iter().map(shift).collect();
    let edges = |name: &str| -> Segments {
        std::fs::read_to_string(dir.join(name))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| {
                let v: Vec<f64> = l
                    .split_whitespace()
                    .filter_map(|t| t.parse().ok())
                    .collect();
                (v.len() >= 6).then(|| [shift([v[0], v[1], v[2]]), shift([v[3], v[4], v[5]])])
            })
            .collect()
    };
    println!(
        "input {}: {} points, offset {offset:?}",
        path.display(),
        points.len()
    );
    Ok((
        points,
        edges("gt_sharp_edges.txt"),
        edges("gt_boundary_edges.txt"),
    ))
}

/// Ground-truth crease stretches no output line covers, with the crease
/// feature points found near each: tells a pair failure (none) from a
/// tracing failure (some).
fn gaps(
    graph: &patchgraph::patch::PatchGraph,
    points: &[[f64; 3]],
    gt: &[[[f64; 3]; 2]],
    out: &[[[f64; 3]; 2]],
    tau: f64,
    cfg: &Config,
) {
    use patchgraph::feature::metric::hausdorff_to_segment;
    let fp = feature::crease_points(graph, points, &cfg.feature);
    let sigma = graph.sigma;
    let step = 0.5 * sigma;
    let centres: Vec<[f64; 3]> = graph.patches.iter().map(|p| p.center).collect();
    let index = patchgraph::spatial::KdIndex::new(&centres);
    let max_res = 2.0 * graph.noise;
    let explain = |m: [f64; 3]| {
        let near = index.within(&m, 1.5 * sigma);
        for &(a, _) in &near {
            let pa = &graph.patches[a];
            let (_, na) = feature::crease::frame_plane(pa);
            println!(
                "    patch {a}: {} pts, residual {:.2e} (2 noise {:.2e}), prim {:?}, n {:.2?}, adj {:?}",
                pa.points.len(),
                pa.residual,
                max_res,
                pa.primitive.is_some(),
                na,
                graph.adjacency[a]
            );
        }
        for &(a, _) in &near {
            for &(b, _) in &near {
                if b <= a {
                    continue;
                }
                let (pa, pb) = (&graph.patches[a], &graph.patches[b]);
                let linked = graph.connected(a as u32, b as u32)
                    || graph.adjacency[b]
                        .iter()
                        .any(|x| graph.adjacency[a].binary_search(x).is_ok());
                let r = feature::crease::intersect(pa, pb, true, None, 0.26, sigma);
                println!(
                    "    pair {a}-{b}: linked {linked}, intersect {:?}",
                    r.map(|f| f.pos)
                );
            }
        }
    };
    let mut run: Option<([f64; 3], usize, usize, f64)> = None;
    let flush = |r: &mut Option<([f64; 3], usize, usize, f64)>, end: [f64; 3]| {
        if let Some((a, nfp, n, len)) = r.take() {
            let to_end = |q: [f64; 3]| {
                gt.iter()
                    .flat_map(|s| s.iter())
                    .map(|e| hausdorff_to_segment(&[q], *e, *e))
                    .fold(f64::INFINITY, f64::min)
            };
            println!(
                "gap {:.3?} .. {:.3?} ({:.3}, {:.3} m from a GT vertex): {:.3} m, {} feature points within sigma over {} samples",
                a,
                end,
                to_end(a),
                to_end(end),
                len,
                nfp,
                n
            );
            if nfp < n {
                explain(end);
            }
        }
    };
    let mut last = [0.0; 3];
    for s in gt {
        let d = [s[1][0] - s[0][0], s[1][1] - s[0][1], s[1][2] - s[0][2]];
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let k = ((len / step).ceil() as usize).max(1);
        for j in 0..k {
            let t = (j as f64 + 0.5) / k as f64;
            let p = [s[0][0] + t * d[0], s[0][1] + t * d[1], s[0][2] + t * d[2]];
            let covered = out
                .iter()
                .any(|o| hausdorff_to_segment(&[p], o[0], o[1]) <= tau);
            if covered {
                flush(&mut run, p);
            } else {
                let nfp = fp
                    .iter()
                    .filter(|f| hausdorff_to_segment(&[f.pos], p, p) <= sigma)
                    .count();
                let r = run.get_or_insert((p, 0, 0, 0.0));
                r.1 += nfp;
                r.2 += 1;
                r.3 += len / k as f64;
            }
            last = p;
        }
    }
    // Stretches run on across consecutive GT segments (a chained crease).
    flush(&mut run, last);
}

/// Linked pairs (connected directly or through a shared neighbour) whose
/// centre normals differ by 10–40°: the angle between their centre normals
/// and between their LSF normals at the midpoint, for pairs whose
/// intersection lies on a true crease (NEAR) and elsewhere (FAR).
fn linked_pairs(
    graph: &patchgraph::patch::PatchGraph,
    points: &[[f64; 3]],
    gt: &[[[f64; 3]; 2]],
    tau: f64,
    cfg: &Config,
) {
    use patchgraph::feature::metric::hausdorff_to_segment;
    let _ = points;
    let sigma = graph.sigma;
    let centres: Vec<[f64; 3]> = graph.patches.iter().map(|p| p.center).collect();
    let index = patchgraph::spatial::KdIndex::new(&centres);
    let ang = |a: [f64; 3], b: [f64; 3]| {
        (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
            .abs()
            .min(1.0)
            .acos()
            .to_degrees()
    };
    let mut hist = std::collections::BTreeMap::<String, usize>::new();
    for a in 0..graph.patches.len() {
        for (b, _) in index.within(&centres[a], cfg.feature.pair_distance * sigma) {
            if b <= a {
                continue;
            }
            let linked = graph.connected(a as u32, b as u32)
                || graph.adjacency[b]
                    .iter()
                    .any(|x| graph.adjacency[a].binary_search(x).is_ok());
            if !linked {
                continue;
            }
            let (pa, pb) = (&graph.patches[a], &graph.patches[b]);
            let (_, na) = feature::crease::frame_plane(pa);
            let (_, nb) = feature::crease::frame_plane(pb);
            let ac = ang(na, nb);
            if !(10.0..40.0).contains(&ac) {
                continue;
            }
            let mid = [
                0.5 * (pa.center[0] + pb.center[0]),
                0.5 * (pa.center[1] + pb.center[1]),
                0.5 * (pa.center[2] + pb.center[2]),
            ];
            let (_, ma) = pa.project(mid);
            let (_, mb) = pb.project(mid);
            let am = ang(ma, mb);
            let Some(fp) = feature::crease::intersect(pa, pb, true, None, 0.26, sigma) else {
                continue;
            };
            let d = gt
                .iter()
                .map(|s| hausdorff_to_segment(&[fp.pos], s[0], s[1]))
                .fold(f64::INFINITY, f64::min);
            let key = format!(
                "{} centre {:>2}-{:>2} mid {:>2}-{:>2}",
                if d <= tau {
                    "NEAR"
                } else if d <= 3.0 * sigma {
                    "MISS"
                } else {
                    "FAR "
                },
                (ac / 5.0).floor() * 5.0,
                (ac / 5.0).floor() * 5.0 + 5.0,
                (am / 5.0).floor() * 5.0,
                (am / 5.0).floor() * 5.0 + 5.0
            );
            *hist.entry(key).or_default() += 1;
        }
    }
    for (k, v) in hist {
        println!("  {k}: {v}");
    }
}
