//! Terrestrial-scanner sampling against the patch fits (issue #5 items 4-5):
//! a simulated two-station scan of the room varies in density by two
//! orders of magnitude over its floor, and the patches of its sparse parts
//! hold a handful of points. Their own quadratic fits are mostly noise
//! where the projection evaluates them (out to 1.75σ); the starting LSFs
//! of `patch::init` fit a sparse patch's neighbourhood instead.
//!
//! Measured on the floor: the height of every floor patch's starting LSF
//! on a ring at σ around its centre, against the true floor z = 0.

use patchgraph::config::Config;
use patchgraph::patch::init::init;
use patchgraph::patch::optimize::optimize;
use patchgraph::patch::{Lsf, PatchGraph};
use patchgraph::progress::Silent;
use patchgraph::synth::{sample_tls, Scene, SceneKind, SceneParams, TlsParams};

/// Room without rotation (floor z = 0, walls axis-aligned), two stations,
/// 60 000 points with 2 cm range noise (about the judge's 0.2 % of the
/// room's diagonal).
fn tls_room() -> (Scene, Vec<[f64; 3]>) {
    let scene = Scene::build(
        SceneKind::Room,
        &SceneParams {
            rotate: false,
            ..SceneParams::default()
        },
    )
    .expect("room");
    let p = TlsParams {
        n: 60_000,
        sigma: 0.02,
        seed: 1,
        ..TlsParams::default()
    };
    let pts = sample_tls(&scene, &p).expect("scan").xyz;
    (scene, pts)
}

/// Per floor patch (centre within 5 cm of z = 0, normal within 10° of
/// vertical, no centre above 5 cm within 2σ, so away from walls, bench and
/// pillar): the RMS of the LSF's world height on 16 points of a ring at σ.
/// Returns (point count, RMS height of `graph`'s LSF, RMS height of
/// `own[k]`) per patch.
fn floor_rows(graph: &PatchGraph, own: &[Lsf]) -> Vec<(usize, f64, f64)> {
    let s = graph.sigma;
    let high: Vec<[f64; 3]> = graph
        .patches
        .iter()
        .map(|p| p.center)
        .filter(|c| c[2] > 0.05)
        .collect();
    let mut out = Vec::new();
    for (k, p) in graph.patches.iter().enumerate() {
        let c = p.center;
        if c[2].abs() > 0.05 || p.frame.n[2].abs() < 0.985 {
            continue;
        }
        if high
            .iter()
            .any(|h| (h[0] - c[0]).powi(2) + (h[1] - c[1]).powi(2) < 4.0 * s * s)
        {
            continue;
        }
        let rms = |lsf: &Lsf| {
            let mut ss = 0.0;
            for i in 0..16 {
                let a = i as f64 * std::f64::consts::TAU / 16.0;
                let (u, v) = (s * a.cos(), s * a.sin());
                let w = p.frame.to_world([u, v, lsf.eval(u, v)]);
                ss += w[2] * w[2];
            }
            (ss / 16.0).sqrt()
        };
        out.push((p.points.len(), rms(&p.lsf), rms(&own[k])));
    }
    out
}

/// [`floor_rows`] of the initial graph: starting LSFs against the
/// patches' own least-squares fits.
fn floor_heights(points: &[[f64; 3]]) -> (Vec<(usize, f64, f64)>, f64) {
    let cfg = Config::default();
    let (graph, stats) = init(points, [0.0; 3], &cfg, &Silent).expect("init");
    let own: Vec<Lsf> = stats.fits.iter().map(|f| f.lsf).collect();
    (floor_rows(&graph, &own), graph.sigma)
}

/// Median of `v` and how many exceed `over`.
fn median_over(mut v: Vec<f64>, over: f64) -> (f64, usize) {
    v.sort_by(f64::total_cmp);
    let n = v.iter().filter(|&&h| h > over).count();
    (v[v.len() / 2], n)
}

#[test]
fn sparse_floor_patches_start_from_smooth_fits() {
    let (_, points) = tls_room();
    let (floor, sigma) = floor_heights(&points);
    let mut counts: Vec<usize> = floor.iter().map(|f| f.0).collect();
    counts.sort_unstable();
    let median = counts[counts.len() / 2];
    let sparse: Vec<&(usize, f64, f64)> = floor.iter().filter(|f| 2 * f.0 < median).collect();
    // Ring heights have a heavy tail (an own quadratic through 3 points can
    // stand metres off at σ), so the statistics are counts and medians.
    let rough = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let over = v.iter().filter(|&&h| h > 0.02).count();
        (v[v.len() / 2], over)
    };
    let (start_med, start_over) = rough(&mut sparse.iter().map(|f| f.1).collect());
    let (own_med, own_over) = rough(&mut sparse.iter().map(|f| f.2).collect());
    let (dense_med, _) = rough(
        &mut floor
            .iter()
            .filter(|f| 2 * f.0 >= median)
            .map(|f| f.1)
            .collect(),
    );
    eprintln!(
        "sigma {sigma:.3}: {} floor patches (median {median} points), {} sparse: ring height \
         median start {start_med:.4} own {own_med:.4} dense {dense_med:.4}; over 2 cm: start {start_over} own {own_over}",
        floor.len(),
        sparse.len()
    );
    // The scan is uneven enough to have sparse floor patches at all.
    assert!(floor.len() > 100, "{} floor patches", floor.len());
    assert!(sparse.len() >= 10, "{} sparse floor patches", sparse.len());
    // Own fits of sparse patches: a third or more stand over 2 cm (the
    // range noise) off the floor at σ (31 of 53 when written). The starting
    // LSFs: at most a fifth (6), with a median height under half that of
    // the dense patches' own fits (0.006 against 0.022 m).
    assert!(
        3 * own_over >= sparse.len(),
        "own {own_over} of {}",
        sparse.len()
    );
    assert!(
        5 * start_over <= sparse.len(),
        "start {start_over} of {}",
        sparse.len()
    );
    assert!(start_med < own_med / 2.0, "start {start_med} own {own_med}");
    assert!(
        start_med < 0.5 * dense_med,
        "start {start_med} dense {dense_med}"
    );
}

/// The optimiser's ridge start (a patch under half the average count
/// starts from the minimiser of its own fit and curvature terms) used to
/// replace the neighbourhood start above by a fit to the sparse patch's own
/// 2–5 points: a plane through them, tilted by their noise. It now keeps a
/// start that is not the patch's own least-squares fit. Measured on the
/// optimiser's start (0 iterations) and after its default 10.
#[test]
fn optimiser_keeps_the_neighbourhood_start_of_sparse_patches() {
    let (_, points) = tls_room();
    let mut cfg = Config::default();
    let (graph, stats) = init(&points, [0.0; 3], &cfg, &Silent).expect("init");
    let own: Vec<Lsf> = stats.fits.iter().map(|f| f.lsf).collect();
    let start = floor_rows(&graph, &own);
    let mut counts: Vec<usize> = start.iter().map(|f| f.0).collect();
    counts.sort_unstable();
    let median = counts[counts.len() / 2];
    let sparse = |rows: &[(usize, f64, f64)]| -> Vec<f64> {
        rows.iter()
            .filter(|f| 2 * f.0 < median)
            .map(|f| f.1)
            .collect()
    };
    let mut run = |iters: usize| {
        cfg.optimize.max_iterations = iters;
        let mut g = graph.clone();
        optimize(&mut g, &points, &cfg, &Silent);
        median_over(sparse(&floor_rows(&g, &own)), 0.02)
    };
    let (m0, o0) = run(0);
    let (m10, o10) = run(10);
    let (ms, os) = median_over(sparse(&start), 0.02);
    let n = sparse(&start).len();
    eprintln!(
        "{n} sparse floor patches: ring height median / over 2 cm: init start {ms:.4} / {os}, \
         optimiser start {m0:.4} / {o0}, after 10 iterations {m10:.4} / {o10}"
    );
    assert!(n >= 10, "{n} sparse floor patches");
    // The optimiser starts where init left the sparse patches (the one
    // fewer over 2 cm had no agreeing neighbour and takes the ridge start).
    // With the ridge start replacing every sparse start: median 0.0176 m,
    // 21 over 2 cm; after 10 iterations 0.0196 m and 26.
    assert!(
        m0 <= 1.1 * ms && o0 <= os,
        "start {m0} / {o0}, init {ms} / {os}"
    );
    // And the descent keeps them smooth (0.0060 m, 5 when written).
    assert!(m10 < 0.01, "after 10: median {m10}");
    assert!(o10 <= 10, "after 10: {o10} over 2 cm");
}
