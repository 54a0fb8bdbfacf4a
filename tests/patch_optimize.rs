//! Optimisation (§3.3) on a noisy sphere: the energy never rises, the
//! neighbour consistency gap drops below σ_noise, the surface stays on the
//! sphere, and the choice of curvature weight λ_k.

mod patch_util;

use patchgraph::config::{Config, Length};
use patchgraph::patch::init::init;
use patchgraph::patch::optimize::{consistency_gap, optimize, optimize_with, CurvatureWeight};
use patchgraph::patch::PatchGraph;
use patchgraph::progress::Silent;

fn sphere_graph(noise_frac: f64, seed: u64) -> (Vec<[f64; 3]>, PatchGraph, Config, f64) {
    let r = 1.0;
    let truth = noise_frac * 2.0 * 3f64.sqrt() * r;
    let pts = patch_util::sphere(30_000, [0.0; 3], r, truth, seed);
    let mut cfg = Config::default();
    cfg.patch.sigma = Length::Value(0.15);
    let (g, _) = init(&pts, &cfg, &Silent).unwrap();
    (pts, g, cfg, truth)
}

/// RMS distance of the LSF surface at the patch centres' projections from
/// the true sphere, and the mean of f_uu + f_vv (2/r on a unit sphere).
fn surface_error(g: &PatchGraph) -> (f64, f64) {
    let mut ss = 0.0;
    let mut curv = 0.0;
    for p in &g.patches {
        let (q, _) = p.project(p.center);
        let d = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt() - 1.0;
        ss += d * d;
        curv += 2.0 * (p.lsf.c[4] + p.lsf.c[5]);
    }
    let n = g.patches.len() as f64;
    ((ss / n).sqrt(), curv / n)
}

#[test]
fn optimisation_closes_the_consistency_gap_on_a_noisy_sphere() {
    let (pts, mut g, cfg, truth) = sphere_graph(0.002, 1);
    let before = consistency_gap(&g);
    let (err0, _) = surface_error(&g);
    let st = optimize(&mut g, &pts, &cfg, &Silent);
    let after = consistency_gap(&g);
    let (err1, curv) = surface_error(&g);
    eprintln!(
        "noise {truth:.5} (est {:.5}): gap {before:.5} -> {after:.5}, surface error {err0:.5} -> {err1:.5}, mean 2H {curv:.4}, energy {:?}",
        g.noise, st.energy
    );
    assert!(st.iterations >= 1);
    assert!(
        st.energy.windows(2).all(|w| w[1] <= w[0]),
        "energy rose: {:?}",
        st.energy
    );
    assert!(after < g.noise, "gap {after} not below noise {}", g.noise);
    assert!(after < 0.7 * before, "gap {before} -> {after}");
    assert_eq!(st.gap_after, after);
    // The fit term keeps the surface on the data: no drift, no shrinkage.
    assert!(err1 < 0.5 * truth, "surface error {err1}");
    assert!(
        (curv.abs() / 2.0 - 1.0).abs() < 0.05,
        "mean curvature {curv}"
    );
}

#[test]
fn curvature_weight_choice() {
    // Make patches of uneven size by thinning half the sphere, so λ_k
    // matters, then compare the two readings of the paper's λ_k.
    let (pts, _, cfg, _) = sphere_graph(0.004, 2);
    let pts: Vec<[f64; 3]> = pts
        .into_iter()
        .enumerate()
        .filter(|(i, p)| p[2] > 0.0 || i % 4 == 0)
        .map(|(_, p)| p)
        .collect();
    let (g0, _) = init(&pts, &cfg, &Silent).unwrap();
    let mut res = Vec::new();
    for w in [CurvatureWeight::Paper, CurvatureWeight::Half] {
        let mut g = g0.clone();
        optimize_with(&mut g, &pts, &cfg, w, &Silent);
        let (err, curv) = surface_error(&g);
        eprintln!(
            "{w:?}: surface error {err:.5}, mean curvature / true {:.4}, gap {:.5}",
            curv.abs() / 2.0,
            consistency_gap(&g)
        );
        res.push((err, curv.abs() / 2.0));
    }
    let mut c0 = cfg.clone();
    c0.optimize.lambda_cur = 0.0;
    let mut g = g0.clone();
    optimize(&mut g, &pts, &c0, &Silent);
    let (err_none, curv) = surface_error(&g);
    let err = err_none;
    eprintln!(
        "no curvature term: surface error {err:.5}, mean curvature / true {:.4}, gap {:.5}",
        curv.abs() / 2.0,
        consistency_gap(&g)
    );
    let (err, curv) = surface_error(&g0);
    eprintln!(
        "initial: surface error {err:.5}, mean curvature / true {:.4}, gap {:.5}",
        curv.abs() / 2.0,
        consistency_gap(&g0)
    );
    // Measured (30k-point sphere, a quarter of the points kept on the lower
    // half, 0.4 % noise): Paper error 0.00276 / curvature 0.87, Half 0.00252
    // / 0.67, no term 0.00292 / 0.94. The Paper reading lowers the surface
    // error against no penalty while flattening the sparse half far less
    // than the Half reading, which halves the curvature of *average*
    // patches too. Paper is the default.
    let mut c0 = cfg.clone();
    c0.optimize.lambda_cur = 0.0;
    let mut g = g0.clone();
    optimize(&mut g, &pts, &c0, &Silent);
    let (err_none, curv) = surface_error(&g);
    eprintln!(
        "no curvature term: surface error {err_none:.5}, mean curvature / true {:.4}, gap {:.5}",
        curv.abs() / 2.0,
        consistency_gap(&g)
    );
    let (err_init, curv) = surface_error(&g0);
    eprintln!(
        "initial: surface error {err_init:.5}, mean curvature / true {:.4}, gap {:.5}",
        curv.abs() / 2.0,
        consistency_gap(&g0)
    );
    // Measured (30k-point sphere, a quarter of the points kept on the lower
    // half, 0.4 % noise): Paper error 0.00276 / curvature 0.87, Half 0.00252
    // / 0.67, no term 0.00292 / 0.94. The Paper reading lowers the surface
    // error against no penalty while flattening the sparse half far less
    // than the Half reading, which halves the curvature of *average*
    // patches too. Paper is the default.
    assert!(res[0].0 < err_none, "{res:?} vs {err_none}");
    assert!(res[0].0 < err_init, "{res:?} vs {err_init}");
    assert!((res[0].1 - 1.0).abs() < (res[1].1 - 1.0).abs(), "{res:?}");
    assert!((res[0].1 - 1.0).abs() < 0.2, "{res:?}");
}
