//! Segmentation (§3.2) on analytic geometry: crease patches of a noisy cube
//! are split and face-interior patches are not; RANSAC recovers a
//! cylinder's radius; edges across creases are gone.

mod patch_util;

use patchgraph::config::{Config, Length};
use patchgraph::patch::init::init;
use patchgraph::patch::ransac::{detect, RansacParams, Shape};
use patchgraph::patch::segment::{patch_rng, segment};
use patchgraph::patch::Primitive;
use patchgraph::progress::Silent;

fn cfg_sigma(s: f64) -> Config {
    let mut c = Config::default();
    c.patch.sigma = Length::Value(s);
    c
}

/// Share of the patch's points per cube face.
fn face_shares(pts: &[u32], face: &[u8]) -> [f64; 6] {
    let mut c = [0.0; 6];
    for &i in pts {
        c[face[i as usize] as usize] += 1.0;
    }
    let n = pts.len().max(1) as f64;
    c.map(|x| x / n)
}

/// A patch straddles an edge when its second-largest face share is at least
/// this; it is face-interior when all its points come from one face.
const MEANINGFUL_SHARE: f64 = 0.15;

#[test]
fn cube_crease_patches_split_and_face_patches_do_not() {
    let side = 1.0;
    let noise = 0.002 * side * 3f64.sqrt();
    let (pts, face) = patch_util::cube(60_000, side, noise, 42);
    let cfg = cfg_sigma(0.1);
    let t = std::time::Instant::now();
    let (g0, _) = init(&pts, [0.0; 3], &cfg, &Silent).unwrap();
    eprintln!("init {:?}", t.elapsed());
    assert!(
        (g0.noise / noise - 1.0).abs() < 0.15,
        "noise {} vs {noise}",
        g0.noise
    );
    let mut g = g0.clone();
    let t = std::time::Instant::now();
    let st = segment(&mut g, &pts, &cfg, 7, &Silent);
    eprintln!("segment {:?}", t.elapsed());
    let mut parts = vec![0usize; g0.patches.len()];
    for p in &g.patches {
        parts[p.origin_patch as usize] += 1;
    }
    let (mut straddle, mut interior, mut straddle_split, mut interior_split) = (0, 0, 0, 0);
    for (k, p) in g0.patches.iter().enumerate() {
        let mut s = face_shares(&p.points, &face);
        s.sort_by(|a, b| b.total_cmp(a));
        if s[1] >= MEANINGFUL_SHARE {
            straddle += 1;
            straddle_split += (parts[k] > 1) as usize;
        } else if s[0] == 1.0 {
            interior += 1;
            interior_split += (parts[k] > 1) as usize;
        }
    }
    eprintln!(
        "patches {}, straddling {straddle} (split {straddle_split}), interior {interior} (split {interior_split}), {st:?}",
        g0.patches.len()
    );
    assert!(straddle > 20 && interior > 100);
    assert_eq!(straddle_split, straddle, "every straddling patch is split");
    assert_eq!(interior_split, 0, "no face-interior patch is split");

    // Sub-patches are pure: ≥ 90 % of their points from one face. Points
    // closer to the edge than their noise are ambiguous, which on small
    // slivers costs a few points: allow 10 % of sub-patches down to 75 %.
    let subs: Vec<f64> = g
        .patches
        .iter()
        .filter(|p| p.primitive.is_some())
        .map(|p| {
            assert!(
                matches!(p.primitive, Some(Primitive::Plane)),
                "{:?}",
                p.primitive
            );
            face_shares(&p.points, &face)
                .iter()
                .cloned()
                .fold(0.0, f64::max)
        })
        .collect();
    let impure = subs.iter().filter(|&&m| m < 0.9).count();
    eprintln!(
        "sub-patches {}, below 90 % purity {impure}, worst {:?}",
        subs.len(),
        subs.iter().cloned().reduce(f64::min)
    );
    assert!(impure as f64 <= 0.1 * subs.len() as f64);
    assert!(subs.iter().all(|&m| m >= 0.75));
    // No edge joins patches that lie (≥ 90 %) on different faces.
    let major = |k: usize| {
        let s = face_shares(&g.patches[k].points, &face);
        let (f, m) = s
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap();
        (f, *m)
    };
    for (a, l) in g.adjacency.iter().enumerate() {
        for &b in l {
            let (fa, ma) = major(a);
            let (fb, mb) = major(b as usize);
            if ma >= 0.9 && mb >= 0.9 {
                assert_eq!(fa, fb, "edge {a}-{b} crosses a crease");
            }
        }
    }
}

#[test]
fn smooth_sphere_is_not_split() {
    let pts = patch_util::sphere(30_000, [0.0; 3], 1.0, 0.002 * 2.0 * 3f64.sqrt(), 9);
    let cfg = cfg_sigma(0.15);
    let (mut g, _) = init(&pts, [0.0; 3], &cfg, &Silent).unwrap();
    let n0 = g.patches.len();
    let e0: usize = g.adjacency.iter().map(|l| l.len()).sum();
    let st = segment(&mut g, &pts, &cfg, 1, &Silent);
    assert_eq!(st.split_patches, 0, "{st:?}");
    assert_eq!(g.patches.len(), n0);
    assert_eq!(g.adjacency.iter().map(|l| l.len()).sum::<usize>(), e0);
}

#[test]
fn ransac_recovers_a_cylinder_radius_within_2_percent() {
    let r = 0.3;
    let pts = patch_util::cylinder(40_000, r, 1.0, 0.0, 4);
    let noise = 0.002 * patch_util::diagonal(&pts);
    let pts = patch_util::cylinder(40_000, r, 1.0, noise, 4);
    let cfg = cfg_sigma(0.08);
    let (g, _) = init(&pts, [0.0; 3], &cfg, &Silent).unwrap();
    let mut tested = 0;
    for k in (0..g.patches.len()).step_by(7).take(10) {
        let mut cand = g.patches[k].points.clone();
        for &j in &g.adjacency[k] {
            cand.extend_from_slice(&g.patches[j as usize].points);
        }
        cand.sort_unstable();
        let params = RansacParams {
            threshold: 2.5 * g.noise,
            iterations: 200,
            min_points: 50,
            min_radius: 0.02,
            max_radius: 80.0,
            max_shapes: 3,
            min_normal_dot: 0.866,
            curved_normal_dot: 0.94,
            planes_only: false,
        };
        let shapes = detect(
            &pts,
            &g.point_normals,
            &cand,
            &params,
            &mut patch_rng(3, k as u32),
        );
        let (shape, inl) = &shapes[0];
        match shape {
            Shape::Cylinder { radius, axis, .. } => {
                assert!((radius / r - 1.0).abs() < 0.02, "radius {radius} vs {r}");
                assert!(axis[2].abs() > 0.99, "axis {axis:?}");
            }
            s => panic!("patch {k}: expected a cylinder, got {s:?}"),
        }
        assert!(inl.len() as f64 > 0.9 * cand.len() as f64);
        tested += 1;
    }
    assert_eq!(tested, 10);
}

#[test]
fn segmentation_is_deterministic() {
    let (pts, _) = patch_util::cube(20_000, 1.0, 0.003, 5);
    let cfg = cfg_sigma(0.15);
    let run = || {
        let (mut g, _) = init(&pts, [0.0; 3], &cfg, &Silent).unwrap();
        segment(&mut g, &pts, &cfg, 11, &Silent);
        g
    };
    let a = run();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool.install(run);
    assert_eq!(a.patches.len(), b.patches.len());
    assert_eq!(a.adjacency, b.adjacency);
    for (p, q) in a.patches.iter().zip(&b.patches) {
        assert_eq!(p.points, q.points);
        assert_eq!(p.lsf, q.lsf);
        assert_eq!(p.frame, q.frame);
    }
}

/// At a wall's foot, a band of the wall a few centimetres up whose point
/// normals are blended with the floor's (estimated over a ball that reaches
/// it) lies within the inlier threshold of any plane containing it. No
/// point normal there agrees with any of those planes. RANSAC must not
/// make one of them a primitive (the judge's room at a pillar's foot: a
/// horizontal plane through three wall points owned such a band, and its
/// LSF met the wall 12 cm above the floor); a supported plane that scores
/// fewer points, a second wall, is found instead.
#[test]
fn a_band_whose_normals_agree_with_no_plane_makes_no_primitive() {
    use rand::RngExt;
    let mut rng = patch_util::rng(21);
    let mut pts = Vec::new();
    let mut nrm = Vec::new();
    let noise = 0.005;
    // Floor z = 0 over [0.05, 0.4] × [0, 0.4], normals up.
    for _ in 0..200 {
        let (x, y) = (rng.random_range(0.05..0.4), rng.random_range(0.0..0.4));
        pts.push([x, y, noise * patch_util::gauss(&mut rng)]);
        nrm.push([0.0, 0.0, 1.0]);
    }
    // Band of the wall x = 0 at 10–14 cm, normals 45° between wall and
    // floor: more points than the second wall.
    let band = pts.len();
    for _ in 0..60 {
        let (y, z) = (rng.random_range(0.0..0.4), rng.random_range(0.10..0.14));
        pts.push([noise * patch_util::gauss(&mut rng), y, z]);
        nrm.push([
            std::f64::consts::FRAC_1_SQRT_2,
            0.0,
            std::f64::consts::FRAC_1_SQRT_2,
        ]);
    }
    // A second wall y = 0.45 with its own normals.
    let wall = pts.len();
    for _ in 0..40 {
        let (x, z) = (rng.random_range(0.05..0.4), rng.random_range(0.3..0.6));
        pts.push([x, 0.45 + noise * patch_util::gauss(&mut rng), z]);
        nrm.push([0.0, 1.0, 0.0]);
    }
    let cand: Vec<u32> = (0..pts.len() as u32).collect();
    let params = RansacParams {
        threshold: 0.03,
        iterations: 500,
        min_points: 20,
        min_radius: 0.02,
        max_radius: 80.0,
        max_shapes: 4,
        min_normal_dot: 0.866,
        curved_normal_dot: 0.94,
        planes_only: true,
    };
    for seed in 0..8 {
        let shapes = detect(&pts, &nrm, &cand, &params, &mut patch_rng(seed, 0));
        let mut found_wall = false;
        for (shape, inl) in &shapes {
            let Shape::Plane { normal, .. } = shape else {
                panic!("seed {seed}: not a plane: {shape:?}");
            };
            let banded = inl
                .iter()
                .filter(|&&i| (band..wall).contains(&(i as usize)))
                .count();
            assert!(
                banded * 2 < inl.len(),
                "seed {seed}: a plane with normal {normal:?} takes {banded} of its {} points from the band",
                inl.len()
            );
            found_wall |= normal[1].abs() > 0.95 && inl.iter().all(|&i| i as usize >= wall);
        }
        assert!(
            found_wall,
            "seed {seed}: the second wall is missing: {shapes:?}"
        );
    }
}
