//! Initialisation (§3.1) on analytic geometry: exact fits on noise-free
//! primitives, the noise estimate on noisy smooth surfaces, graph
//! invariants and determinism.

mod patch_util;

use patchgraph::config::{Config, Length};
use patchgraph::patch::init::{init, probe_noise};
use patchgraph::progress::Silent;
use patchgraph::spatial::KdIndex;

fn cfg_sigma(s: f64) -> Config {
    let mut c = Config::default();
    c.patch.sigma = Length::Value(s);
    c
}

/// Worst RMS residual over patches with at least 6 points, and the LSF
/// curvatures (f_uu + f_vv over patches, i.e. mean curvature × 2) seen.
fn fit_quality(points: &[[f64; 3]], sigma: f64) -> (f64, usize, Vec<f64>) {
    let (g, _) = init(points, [0.0; 3], &cfg_sigma(sigma), &Silent).unwrap();
    let mut worst: f64 = 0.0;
    let mut used = 0;
    let mut curv = Vec::new();
    for p in &g.patches {
        if p.points.len() < 12 {
            continue;
        }
        used += 1;
        let mut ss = 0.0;
        for &i in &p.points {
            let l = p.frame.to_local(points[i as usize]);
            ss += (p.lsf.eval(l[0], l[1]) - l[2]).powi(2);
        }
        worst = worst.max((ss / p.points.len() as f64).sqrt());
        curv.push(2.0 * (p.lsf.c[4] + p.lsf.c[5]));
    }
    (worst, used, curv)
}

#[test]
fn noise_free_plane_is_fitted_exactly() {
    let pts = patch_util::plane(
        20_000,
        [0.3, -0.2, 0.1],
        [0.8, 0.6, 0.0],
        [0.0, 0.0, 1.0],
        1.0,
        0.0,
        1,
    );
    let sigma = 0.08;
    let (w, used, curv) = fit_quality(&pts, sigma);
    assert!(used > 50, "{used}");
    assert!(w / sigma < 1e-9, "plane residual {:e} σ", w / sigma);
    assert!(curv.iter().all(|c| c.abs() * sigma < 1e-9));
}

// A quadratic LSF is the osculating paraboloid: on a cylinder or sphere of
// radius r it is exact to O((σ/r)^4 r). With σ/r = 0.01 that is ~1e-11 r,
// so "fitted to 1e-9 relative" is asserted relative to the radius, and the
// fitted curvature must match 1/r (cylinder) or 2/r (sphere, f_uu + f_vv).

#[test]
fn noise_free_cylinder_is_fitted_to_1e9_of_its_radius() {
    let r = 5.0;
    let pts = patch_util::cylinder_arc(20_000, r, 1.0, 0.6, 0.0, 2);
    let (w, used, curv) = fit_quality(&pts, 0.05);
    assert!(used > 50, "{used}");
    assert!(w / r < 1e-9, "cylinder residual {:e} r", w / r);
    for c in curv {
        assert!((c.abs() * r - 1.0).abs() < 1e-3, "curvature {c} vs 1/r");
    }
}

#[test]
fn noise_free_sphere_is_fitted_to_1e9_of_its_radius() {
    let r = 5.0;
    let pts = patch_util::sphere_cap(20_000, r, 4.8, 0.0, 3);
    let (w, used, curv) = fit_quality(&pts, 0.05);
    assert!(used > 50, "{used}");
    assert!(w / r < 1e-9, "sphere residual {:e} r", w / r);
    for c in curv {
        assert!(
            (c.abs() * r / 2.0 - 1.0).abs() < 1e-3,
            "curvature {c} vs 2/r"
        );
    }
}

fn noise_error(pts: &[[f64; 3]], truth: f64, sigma: f64) -> f64 {
    let (g, _) = init(pts, [0.0; 3], &cfg_sigma(sigma), &Silent).unwrap();
    (g.noise - truth).abs() / truth
}

#[test]
fn noise_estimate_on_a_sphere_is_within_15_percent() {
    for (k, frac) in [0.002, 0.004, 0.008].into_iter().enumerate() {
        let r = 1.0;
        let diag = 2.0 * 3f64.sqrt() * r;
        let truth = frac * diag;
        let pts = patch_util::sphere(30_000, [0.0; 3], r, truth, 10 + k as u64);
        let err = noise_error(&pts, truth, 0.2);
        assert!(err < 0.15, "noise {frac}: relative error {err}");
    }
}

#[test]
fn noise_estimate_on_a_curved_sheet_is_within_15_percent() {
    for (k, frac) in [0.002, 0.004, 0.008].into_iter().enumerate() {
        let pts = patch_util::sheet(20_000, 1.0, 0.4, 0.0, 20 + k as u64);
        let truth = frac * patch_util::diagonal(&pts);
        let pts = patch_util::sheet(20_000, 1.0, 0.4, truth, 20 + k as u64);
        let err = noise_error(&pts, truth, 0.1);
        assert!(err < 0.15, "noise {frac}: relative error {err}");
    }
}

#[test]
fn graph_invariants_hold() {
    let pts = patch_util::sphere(10_000, [0.0; 3], 1.0, 0.002, 5);
    let sigma = 0.15;
    let (g, st) = init(&pts, [0.0; 3], &cfg_sigma(sigma), &Silent).unwrap();
    // Every point in exactly one patch.
    let mut seen = vec![0u8; pts.len()];
    for p in &g.patches {
        for &i in &p.points {
            seen[i as usize] += 1;
        }
    }
    assert!(seen.iter().all(|&s| s == 1));
    // Centres at least σ apart, edges only within 2σ, symmetric.
    for (k, l) in g.adjacency.iter().enumerate() {
        assert!(l.windows(2).all(|w| w[0] < w[1]));
        for &j in l {
            assert!(g.connected(j, k as u32));
            let (a, b) = (g.patches[k].center, g.patches[j as usize].center);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            assert!(d >= sigma && d <= 2.0 * sigma, "{d}");
        }
    }
    assert_eq!(
        st.edges,
        g.adjacency.iter().map(|l| l.len()).sum::<usize>() / 2
    );
    // Frames oriented outward on a sphere, right-handed.
    for p in &g.patches {
        let c = p.center;
        let out = p.frame.n[0] * c[0] + p.frame.n[1] * c[1] + p.frame.n[2] * c[2];
        assert!(out > 0.9, "frame normal not outward: {out}");
    }
    // Point normals agree with the true normal to a few degrees.
    let worst = pts
        .iter()
        .zip(&g.point_normals)
        .map(|(p, n)| {
            (p[0] * n[0] + p[1] * n[1] + p[2] * n[2])
                / (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
        })
        .fold(1.0f64, f64::min);
    assert!(worst > 0.97, "worst point normal dot {worst}");
}

#[test]
fn auto_sigma_follows_the_spacing_rule() {
    let pts = patch_util::plane(
        20_000,
        [0.0; 3],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        1.0,
        0.0,
        7,
    );
    let (g, st) = init(&pts, [0.0; 3], &Config::default(), &Silent).unwrap();
    let m = st.median_spacing.unwrap();
    // Poisson points of density ρ: median NN distance sqrt(ln 2 / (π ρ)).
    let expect = (2f64.ln() / (std::f64::consts::PI * 20_000.0)).sqrt();
    assert!((m / expect - 1.0).abs() < 0.05, "{m} vs {expect}");
    assert_eq!(g.sigma, Config::default().patch.sigma_factor * m);
}

#[test]
fn bad_input_is_refused() {
    assert!(init(&[[0.0; 3]; 2], [0.0; 3], &Config::default(), &Silent).is_err());
    let mut pts = patch_util::sphere(100, [0.0; 3], 1.0, 0.0, 1);
    pts[7][1] = f64::NAN;
    let e = init(&pts, [0.0; 3], &Config::default(), &Silent).unwrap_err();
    assert!(e.to_string().contains("point 7"), "{e}");
    assert!(init(&[[1.0; 3]; 50], [0.0; 3], &Config::default(), &Silent).is_err());
}

#[test]
fn auto_sigma_rises_with_the_noise_and_falls_with_the_density() {
    // Dense and noisy: 8 × spacing is well below the noise rule, which
    // lifts σ to 10.7 × √(noise × spacing), and the noise estimate is then
    // unbiased.
    let noise = 0.006;
    let plane = |n| {
        patch_util::plane(
            n,
            [0.0; 3],
            [0.6, 0.8, 0.0],
            [0.0, 0.0, 1.0],
            1.0,
            noise,
            12,
        )
    };
    let dense = plane(50_000);
    let (g, st) = init(&dense, [0.0; 3], &Config::default(), &Silent).unwrap();
    let spacing = st.median_spacing.unwrap();
    assert!(
        8.0 * spacing < 0.7 * g.sigma,
        "test premise: spacing {spacing}, sigma {}",
        g.sigma
    );
    let rule = 10.7 * (noise * spacing).sqrt();
    assert!(
        (g.sigma / rule - 1.0).abs() < 0.1,
        "sigma {} against the rule's {rule} (noise {noise}, spacing {spacing})",
        g.sigma
    );
    assert!(
        (g.noise / noise - 1.0).abs() < 0.1,
        "noise {} vs {noise}",
        g.noise
    );
    // A quarter of the points: twice the spacing, each patch holds as many
    // points at √2 × σ, so σ grows by about √2 (a fixed multiple of the
    // noise would not move).
    let (g4, st4) = init(&plane(12_500), [0.0; 3], &Config::default(), &Silent).unwrap();
    let ratio = g4.sigma / g.sigma;
    assert!(
        (ratio / 2f64.sqrt() - 1.0).abs() < 0.1,
        "sigma {} at 12.5 k points, {} at 50 k (spacing {} and {spacing})",
        g4.sigma,
        g.sigma,
        st4.median_spacing.unwrap()
    );
    // Without the rule, σ is the spacing multiple and the noise reads lower.
    let mut cfg = Config::default();
    cfg.patch.sigma_noise_spacing_factor = 0.0;
    let (g0, _) = init(&dense, [0.0; 3], &cfg, &Silent).unwrap();
    assert_eq!(g0.sigma, 8.0 * spacing);
    assert!(
        (g.noise - noise).abs() < (g0.noise - noise).abs(),
        "with rule {} (σ {}), without {} (σ {})",
        g.noise,
        g.sigma,
        g0.noise,
        g0.sigma
    );
}

#[test]
fn noise_probe_reads_the_same_from_other_probe_points() {
    // A noisy cube: probes straddling its edges read high, so single
    // probes scatter and their median moves with the probe draw. Rotating
    // the point order by fewer places than the probe step puts every probe
    // on another point; the reading must stay within 1 % (with 128 probes
    // it moved by 3.4 % here).
    let noise = 0.01;
    let (pts, _) = patch_util::cube(40_000, 1.0, noise, 7);
    let read = |shift: usize| {
        let mut p = pts.clone();
        p.rotate_left(shift);
        probe_noise(&p, &KdIndex::new(&p), 10.0 * noise).unwrap()
    };
    let r: Vec<f64> = [0, 7, 13, 29].into_iter().map(read).collect();
    let lo = r.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = r.iter().cloned().fold(0.0, f64::max);
    assert!((lo / noise - 1.0).abs() < 0.15, "readings {r:?}");
    assert!(hi / lo < 1.01, "readings {r:?}");
}

#[test]
fn auto_sigma_does_not_depend_on_the_point_order() {
    // The same noisy cube in its own order, reversed, and shuffled: the
    // σ rule samples spacing and noise probes by position, so it is run on
    // the points in Morton order, and all three read one σ. (Before, the
    // tiled path's probe ran the rule in file order and the untiled run in
    // Morton order: 0.20816 against 0.20882 on the project's room, seed 3.)
    use patchgraph::patch::init::{choose_sigma, choose_sigma_unordered};
    use rand::seq::SliceRandom;
    use rand::SeedableRng;
    let (pts, _) = patch_util::cube(30_000, 1.0, 0.01, 3);
    let mut rev = pts.clone();
    rev.reverse();
    let mut shuf = pts.clone();
    shuf.shuffle(&mut rand::rngs::StdRng::seed_from_u64(5));
    let c = Config::default();
    let s: Vec<f64> = [&pts, &rev, &shuf]
        .map(|p| choose_sigma_unordered(p, &c).unwrap().0)
        .to_vec();
    assert!(s[0] > 0.0 && s[0] == s[1] && s[0] == s[2], "{s:?}");
    // The order-dependent rule is what the test guards against.
    let plain: Vec<f64> = [&pts, &shuf]
        .map(|p| choose_sigma(p, &KdIndex::new(p), &c).unwrap().0)
        .to_vec();
    assert_ne!(plain[0], plain[1], "{plain:?}");
}

#[test]
fn point_normals_depend_on_the_world_position_not_on_the_frame() {
    // A noise-free cube of side 1 near survey coordinates, seen from two
    // local frames whose origins differ by no multiple of any cell size
    // (a tile's frame and the whole run's). Told where each frame sits, the
    // normal grid cuts the world into the same cells, so every point gets
    // the same normal in both (up to sign and rounding); cells aligned to
    // each frame instead give different normals near the edges.
    use patchgraph::patch::init::grid_normals;
    let (pts, _) = patch_util::cube(30_000, 1.0, 0.0, 11);
    let sigma = 0.1;
    let world_origin = [500_000.0, 5_400_000.0, 100.0];
    let frames = [world_origin, [500_000.313_7, 5_399_999.728_2, 100.1414]];
    let local = |o: [f64; 3]| -> Vec<[f64; 3]> {
        pts.iter()
            .map(|p| [0, 1, 2].map(|a| (world_origin[a] + p[a]) - o[a]))
            .collect()
    };
    let order: Vec<u32> = (0..pts.len() as u32).collect();
    let (la, lb) = (local(frames[0]), local(frames[1]));
    let agree = |a: &[Option<[f64; 3]>], b: &[Option<[f64; 3]>]| {
        a.iter()
            .zip(b)
            .filter(|(na, nb)| match (na, nb) {
                (Some(x), Some(y)) => (x[0] * y[0] + x[1] * y[1] + x[2] * y[2]).abs() > 1.0 - 1e-9,
                _ => false,
            })
            .count()
    };
    let anchored = agree(
        &grid_normals(&la, &order, sigma, frames[0]),
        &grid_normals(&lb, &order, sigma, frames[1]),
    );
    assert_eq!(anchored, pts.len());
    let aligned = agree(
        &grid_normals(&la, &order, sigma, [0.0; 3]),
        &grid_normals(&lb, &order, sigma, [0.0; 3]),
    );
    assert!(aligned < pts.len() * 99 / 100, "{aligned} of {}", pts.len());
}

#[test]
fn auto_sigma_reads_the_noise_under_relief_finer_than_sigma() {
    // A sheet corrugated with 3 cm waves 12 cm long, under 6 mm of noise:
    // quadratic fits over balls as wide as σ (about 6 cm here) read the
    // waves as noise, and the rule that probed at σ raised σ, probed wider
    // and read more (1.29× the flat sheet's σ here; a machined plate with
    // an octagonal pocket: 2.8× the true noise, σ twice too large). The
    // noise is read in the narrowest ball wide enough for it (0.92×).
    use patchgraph::patch::init::choose_sigma_unordered;
    use rand::{RngExt, SeedableRng};
    use rand_distr::{Distribution, Normal};
    let noise = 0.006;
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    let gauss = Normal::new(0.0, noise).unwrap();
    let sheet = |relief: f64, rng: &mut rand::rngs::StdRng| -> Vec<[f64; 3]> {
        (0..50_000)
            .map(|_| {
                let (x, y) = (rng.random::<f64>(), rng.random::<f64>());
                let z = relief * (2.0 * std::f64::consts::PI * x / 0.12).sin();
                [x, y, z + gauss.sample(rng)]
            })
            .collect()
    };
    let c = Config::default();
    let (flat, m) = choose_sigma_unordered(&sheet(0.0, &mut rng), &c).unwrap();
    let (ridged, _) = choose_sigma_unordered(&sheet(0.03, &mut rng), &c).unwrap();
    let m = m.unwrap();
    let rule = 10.7 * (noise * m).sqrt();
    assert!((flat / rule - 1.0).abs() < 0.1, "flat {flat}, rule {rule}");
    assert!(
        ridged / flat < 1.1,
        "ridged sheet sigma {ridged} against {flat} flat (spacing {m})"
    );
}
