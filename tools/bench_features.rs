//! Benchmark driver for the feature stage (paper §3.4–3.5): creases, corners
//! and borders of one in-memory tile built from a generated scene.
//!
//! ```text
//! cargo run --release --example bench_features -- [--scene block] [--points 1000000]
//!     [--noise 0.2] [--seed 1] [--sigma S] [--no-borders] [--set key=value]...
//! ```
//!
//! Samples the scene uniformly (noise in % of the bbox diagonal, as the
//! judge), builds the patch graph (timed, not part of the feature stage),
//! then times `feature::creases` and `feature::borders` separately and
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

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let scene_name: String = arg(&args, "--scene", "block".to_string());
    let n: f64 = arg(&args, "--points", 1e6);
    let noise: f64 = arg(&args, "--noise", 0.2);
    let seed: u64 = arg(&args, "--seed", 1);
    let sigma: f64 = arg(&args, "--sigma", 0.0);
    let borders = !args.iter().any(|a| a == "--no-borders");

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
    let (graph, stats) = patchgraph::patch::build(&points, &cfg, seed, &Silent)?;
    println!(
        "patch graph: sigma {:.4} m, {} patches, {} edges, built in {:.2} s",
        stats.sigma,
        stats.patches,
        stats.edges,
        t.elapsed().as_secs_f64()
    );

    if args.iter().any(|a| a == "--diagnose") {
        diagnose(&graph, &points, &scene, &cfg);
    }
    let t = Instant::now();
    let fs = feature::creases(&graph, &points, &cfg.feature);
    let t_crease = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let reps = feature::border::grid_subsample(&points, cfg.border.test_spacing * graph.sigma);
    println!(
        "border test subsample: {} of {} points ({:.3} s); normals {}",
        reps.len(),
        points.len(),
        t.elapsed().as_secs_f64(),
        graph.point_normals.len()
    );
    let t = Instant::now();
    let bl = if borders {
        feature::borders_in_graph(&graph, &points, &cfg.border, &cfg.feature)
    } else {
        Vec::new()
    };
    let t_border = t.elapsed().as_secs_f64();
    if args.iter().any(|a| a == "--dump-cands") {
        let c = feature::border_candidates(&points, &graph.point_normals, graph.sigma, &cfg.border);
        let txt: String = c
            .iter()
            .map(|c| format!("{} {} {}\n", c.pos[0], c.pos[1], c.pos[2]))
            .collect();
        std::fs::write("/tmp/cands.txt", txt)?;
    }
    println!(
        "features: {} crease lines, {} corners in {:.3} s; {} border lines ({} closed) in {:.3} s; total {:.3} s on {} threads",
        fs.lines.len(),
        fs.corners.len(),
        t_crease,
        bl.len(),
        bl.iter().filter(|l| l.closed).count(),
        t_border,
        t_crease + t_border,
        rayon::current_num_threads()
    );
    let gt = scene.sharp_segments();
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
            println!(
                "line {} pts len {:.3} closed {}: dist to GT mean {:.4} max {:.4}",
                l.points.len(),
                len,
                l.closed,
                d.iter().sum::<f64>() / d.len() as f64,
                d.iter().fold(0.0f64, |a, &b| a.max(b))
            );
        }
    }
    let out = polyline_segments(fs.lines.iter().filter(|l| l.kind == LineKind::Crease));
    for tau in [0.5, 1.0] {
        let s = feature_score(&gt, &out, tau / 100.0 * scene.diag, 0.0005 * scene.diag);
        println!(
            "tau {tau} %: feature recall {:.3}, precision {:.3} (GT length {:.3} m, output {:.3} m)",
            s.recall.unwrap_or(f64::NAN),
            s.precision.unwrap_or(f64::NAN),
            s.gt_length,
            s.out_length
        );
    }
    if !scene.border_edges.is_empty() {
        let gtb = scene.border_segments();
        let s = feature_score(
            &gtb,
            &polyline_segments(bl.iter()),
            0.01 * scene.diag,
            0.0005 * scene.diag,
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
fn diagnose(
    graph: &patchgraph::patch::PatchGraph,
    points: &[[f64; 3]],
    scene: &Scene,
    cfg: &Config,
) {
    use patchgraph::feature::metric::hausdorff_to_segment;
    let segs = scene.sharp_segments();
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
    let _ = points;
}
