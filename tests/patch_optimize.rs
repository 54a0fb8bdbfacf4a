//! Optimisation (§3.3) on a noisy sphere: the energy never rises, the
//! neighbour consistency gap drops below σ_noise, the surface stays on the
//! sphere, and the choice of curvature weight λ_k.

mod patch_util;

use patchgraph::config::{Config, Length};
use patchgraph::patch::init::init;
use patchgraph::patch::optimize::{
    consistency_gap, optimize, optimize_frozen, optimize_with, patch_energies, CurvatureWeight,
};
use patchgraph::patch::{Lsf, PatchGraph};
use patchgraph::progress::Silent;

fn sphere_graph(noise_frac: f64, seed: u64) -> (Vec<[f64; 3]>, PatchGraph, Config, f64) {
    let r = 1.0;
    let truth = noise_frac * 2.0 * 3f64.sqrt() * r;
    let pts = patch_util::sphere(30_000, [0.0; 3], r, truth, seed);
    let mut cfg = Config::default();
    cfg.patch.sigma = Length::Value(0.15);
    let (g, _) = init(&pts, [0.0; 3], &cfg, &Silent).unwrap();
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
    let (g0, _) = init(&pts, [0.0; 3], &cfg, &Silent).unwrap();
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

/// The thinned sphere of `curvature_weight_choice`: a quarter of the points
/// kept on the lower half, so many patches there have under half the
/// average points and the curvature term weighs them.
/// Also returns each patch's own least-squares fit (init's start differs
/// from it for sparse patches, see `patch::init::initial_lsfs`).
fn thinned_sphere() -> (Vec<[f64; 3]>, PatchGraph, Config, Vec<Lsf>) {
    let (pts, _, cfg, _) = sphere_graph(0.004, 2);
    let pts: Vec<[f64; 3]> = pts
        .into_iter()
        .enumerate()
        .filter(|(i, p)| p[2] > 0.0 || i % 4 == 0)
        .map(|(_, p)| p)
        .collect();
    let (g, st) = init(&pts, [0.0; 3], &cfg, &Silent).unwrap();
    let own = st.fits.iter().map(|f| f.lsf).collect();
    (pts, g, cfg, own)
}

#[test]
fn small_patches_start_from_their_ridge_fit() {
    let (pts, mut g0, cfg, own) = thinned_sphere();
    // From the plain least-squares fits: init starts sparse patches from a
    // neighbourhood fit instead, which the ridge start keeps (unit test
    // `ridge_start_keeps_a_start_that_is_not_the_own_fit`).
    for (p, l) in g0.patches.iter_mut().zip(&own) {
        p.lsf = *l;
    }
    let plain = patch_energies(&g0, &pts, &cfg, CurvatureWeight::Paper);
    let n = plain.len() as f64;
    let e_plain: f64 = plain.iter().map(|e| e.total()).sum::<f64>() / n;
    // No iteration: the graph gets the start the descent would begin from.
    let mut c0 = cfg.clone();
    c0.optimize.max_iterations = 0;
    let mut g = g0.clone();
    let st = optimize(&mut g, &pts, &c0, &Silent);
    let start = patch_energies(&g, &pts, &cfg, CurvatureWeight::Paper);
    let avg = g0.patches.iter().map(|p| p.points.len()).sum::<usize>() as f64 / n;
    let small: Vec<usize> = (0..g0.patches.len())
        .filter(|&k| CurvatureWeight::Paper.lambda(g0.patches[k].points.len(), avg) > 0.0)
        .collect();
    eprintln!(
        "{} of {} patches weighed by the curvature term; start energy {e_plain:.4} (plain fits) -> {:.4} (ridge start)",
        small.len(),
        g0.patches.len(),
        st.energy[0]
    );
    assert!(small.len() >= 20, "only {} small patches", small.len());
    // Each small patch starts at the minimum of its own fit + curvature
    // energy, so no lower than the plain fit's and mostly much lower.
    let mut lower = 0;
    for &k in &small {
        let (a, b) = (plain[k].fit + plain[k].cur, start[k].fit + start[k].cur);
        assert!(b <= a * (1.0 + 1e-9) + 1e-12, "patch {k}: {a} -> {b}");
        if b < 0.9 * a {
            lower += 1;
        }
    }
    assert!(lower * 3 >= small.len(), "{lower} of {} lower", small.len());
    // The other patches start from their least-squares fits, untouched.
    for k in 0..g0.patches.len() {
        if !small.contains(&k) {
            for i in 0..6 {
                let (a, b) = (g0.patches[k].lsf.c[i], g.patches[k].lsf.c[i]);
                assert!(
                    (a - b).abs() <= 1e-12 * (1.0 + a.abs()),
                    "patch {k}: {a} vs {b}"
                );
            }
        }
    }
    assert!(
        st.energy[0] < 0.9 * e_plain,
        "start {} vs plain {e_plain}",
        st.energy[0]
    );
}

#[test]
#[allow(clippy::needless_range_loop)]
fn frozen_patches_keep_their_fit_and_pull_no_neighbour() {
    let (pts, g0, cfg, _) = sphere_graph(0.002, 3);
    let frozen: Vec<bool> = g0.patches.iter().map(|p| p.center[2] > 0.6).collect();
    let nf = frozen.iter().filter(|&&f| f).count();
    assert!(nf > 10 && nf < g0.patches.len() / 2, "{nf} frozen");
    let run = |g: &mut PatchGraph| {
        optimize_frozen(g, &pts, &cfg, CurvatureWeight::Paper, &frozen, &Silent)
    };
    let mut a = g0.clone();
    let st = run(&mut a);
    assert!(st.iterations >= 1);
    // Bending the frozen patches' fits changes nothing for the others.
    let mut b = g0.clone();
    for (p, _) in b.patches.iter_mut().zip(&frozen).filter(|(_, &f)| f) {
        p.lsf.c[0] += 0.05;
        p.lsf.c[4] += 3.0;
    }
    let bent = b.clone();
    run(&mut b);
    let mut moved = 0;
    for k in 0..g0.patches.len() {
        if frozen[k] {
            assert_eq!(
                a.patches[k].lsf, g0.patches[k].lsf,
                "frozen patch {k} moved"
            );
            assert_eq!(
                b.patches[k].lsf, bent.patches[k].lsf,
                "frozen patch {k} moved"
            );
        } else {
            assert_eq!(
                a.patches[k].lsf, b.patches[k].lsf,
                "patch {k} felt a frozen one"
            );
            if a.patches[k].lsf != g0.patches[k].lsf {
                moved += 1;
            }
        }
    }
    assert!(
        moved * 10 >= 9 * (g0.patches.len() - nf),
        "{moved} free patches moved"
    );
}
