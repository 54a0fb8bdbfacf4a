//! The whole patch-graph build: independent of the thread count, and sound
//! on surfaces that fit no primitive.

mod patch_util;

use patchgraph::config::{Config, Length};
use patchgraph::patch::{build, PatchGraph};
use patchgraph::progress::Silent;

fn same(a: &PatchGraph, b: &PatchGraph) {
    assert_eq!(a.sigma.to_bits(), b.sigma.to_bits());
    assert_eq!(a.noise.to_bits(), b.noise.to_bits());
    assert_eq!(a.adjacency, b.adjacency);
    assert_eq!(a.patches.len(), b.patches.len());
    for (p, q) in a.patches.iter().zip(&b.patches) {
        assert_eq!(p.points, q.points);
        assert_eq!(p.frame, q.frame);
        let bits = |l: &[f64; 6]| l.map(f64::to_bits);
        assert_eq!(bits(&p.lsf.c), bits(&q.lsf.c));
        assert_eq!(p.residual.to_bits(), q.residual.to_bits());
        assert_eq!(p.primitive, q.primitive);
    }
    assert_eq!(a.point_normals, b.point_normals);
}

#[test]
fn build_does_not_depend_on_thread_count() {
    let (pts, _) = patch_util::cube(15_000, 1.0, 0.003, 8);
    let cfg = Config::default();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| build(&pts, [0.0; 3], &cfg, 99, &Silent).unwrap())
    };
    let (a, sa) = run(1);
    let (b, sb) = run(3);
    same(&a, &b);
    assert_eq!(sa.energy, sb.energy);
    assert!(sa.split_patches > 0, "{sa:?}");
    // A different seed may change RANSAC choices but never the init.
    let (c, sc) = build(&pts, [0.0; 3], &cfg, 100, &Silent).unwrap();
    assert_eq!(sc.initial_patches, sa.initial_patches);
    assert_eq!(c.sigma, a.sigma);
}

#[test]
fn freeform_surface_stays_whole() {
    // A saddle-like sheet fits no plane, cylinder or sphere: nothing splits,
    // no edge is cut, and the optimisation still closes the gaps.
    let pts = patch_util::sheet(20_000, 1.0, 0.6, 0.002, 4);
    let mut cfg = Config::default();
    cfg.patch.sigma = Length::Value(0.08);
    let (g, st) = build(&pts, [0.0; 3], &cfg, 1, &Silent).unwrap();
    assert_eq!(st.split_patches, 0, "{st:?}");
    assert_eq!(st.edges_removed_normal, 0, "{st:?}");
    assert_eq!(st.edges, st.initial_edges);
    assert!(st.gap_after < 0.5 * st.gap_before, "{st:?}");
    assert!(g.patches.iter().all(|p| p.primitive.is_none()));
}

#[test]
fn folded_freeform_surface_does_not_break() {
    // Two curved (parabolic, not circular) sheets meeting at a 90° fold:
    // patches on the fold are candidates; whatever RANSAC makes of them, the
    // graph stays valid, every point stays assigned, the energy falls.
    let mut g = patch_util::rng(6);
    let pts: Vec<[f64; 3]> = (0..20_000)
        .map(|_| {
            use rand::RngExt;
            let x: f64 = g.random::<f64>() - 0.5;
            let y: f64 = g.random::<f64>() - 0.5;
            [x, y, x.abs() + 0.8 * y * y]
        })
        .collect();
    let mut cfg = Config::default();
    cfg.patch.sigma = Length::Value(0.08);
    let (g, st) = build(&pts, [0.0; 3], &cfg, 1, &Silent).unwrap();
    let mut seen = vec![0u8; pts.len()];
    for p in &g.patches {
        for &i in &p.points {
            seen[i as usize] += 1;
        }
    }
    assert!(seen.iter().all(|&s| s == 1));
    for (k, l) in g.adjacency.iter().enumerate() {
        for &j in l {
            assert!(g.connected(j, k as u32));
        }
    }
    assert!(st.energy.windows(2).all(|w| w[1] <= w[0]));
    assert!(st.split_candidates > 0, "{st:?}");
}
