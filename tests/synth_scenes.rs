//! Ground-truth scenes: closed scenes are watertight, outward-oriented
//! manifolds; open ones have the right borders; sharp edges are where the
//! geometry says they are.

use patchgraph::synth::{topology, Scene, SceneKind, SceneParams};

fn build(kind: SceneKind, seed: u64) -> Scene {
    Scene::build(
        kind,
        &SceneParams {
            seed,
            ..SceneParams::default()
        },
    )
    .unwrap()
}

#[test]
fn closed_scenes_are_watertight_outward_manifolds() {
    for kind in [
        SceneKind::Cube,
        SceneKind::Block,
        SceneKind::Stairs,
        SceneKind::Sphere,
    ] {
        for seed in [1, 2, 3] {
            let s = build(kind, seed);
            let t = topology(&s.mesh);
            assert!(s.solid, "{kind}");
            assert_eq!(t.boundary_edges, 0, "{kind} seed {seed}: {t:?}");
            assert_eq!(t.nonmanifold_edges, 0, "{kind} seed {seed}: {t:?}");
            assert_eq!(
                t.inconsistent_orientation_edges, 0,
                "{kind} seed {seed}: {t:?}"
            );
            assert_eq!(t.components, 1, "{kind} seed {seed}");
            assert!(
                t.signed_volume > 0.0,
                "{kind} seed {seed}: inward ({})",
                t.signed_volume
            );
            // genus: the block has one through-hole, the others none
            let genus = if kind == SceneKind::Block { 1 } else { 0 };
            assert_eq!(t.genus_total, Some(genus), "{kind} seed {seed}: {t:?}");
            assert!(s.border_edges.is_empty());
        }
    }
}

#[test]
fn scenes_sit_in_the_judges_local_frame() {
    for kind in SceneKind::ALL {
        let s = build(kind, 4);
        let (lo, hi) = (s.bounds.min, s.bounds.max);
        assert!(
            (lo[0] + hi[0]).abs() < 1e-9 && (lo[1] + hi[1]).abs() < 1e-9,
            "{kind}"
        );
        assert!(lo[2].abs() < 1e-12, "{kind}");
        assert!((s.diag - s.bounds.diagonal()).abs() < 1e-12);
    }
}

#[test]
fn cube_has_twelve_right_angle_edges_of_total_length_twelve_sides() {
    let s = build(SceneKind::Cube, 1);
    let side = s.dims["side"].as_f64().unwrap();
    assert_eq!(s.sharp_edges.len(), 12);
    for e in &s.sharp_edges {
        assert!((e.dihedral_deg - 90.0).abs() < 1e-9);
        assert!((e.length() - side).abs() < 1e-12);
    }
    assert!((s.sharp_length() - 12.0 * side).abs() < 1e-12);
    assert!((s.area - 6.0 * side * side).abs() < 1e-12);
    // the diagonal of a rotated cube's bbox is at least the cube's own
    assert!(s.diag >= side * 3f64.sqrt() - 1e-12);
    let f = s.features();
    assert_eq!(
        f.lines
            .iter()
            .map(|l| l.points.len() - 1 + l.closed as usize)
            .sum::<usize>(),
        12
    );
}

#[test]
fn block_rims_and_creases_are_sharp_and_facets_are_not() {
    let s = build(SceneKind::Block, 1);
    let r = s.dims["hole_radius"].as_f64().unwrap();
    let lz = s.dims["size"][2].as_f64().unwrap();
    // rim edges: both rims are full circles of 256 segments at 90°
    let seg = 2.0 * r * (std::f64::consts::PI / 256.0).sin();
    let rim: Vec<_> = s
        .sharp_edges
        .iter()
        .filter(|e| (e.length() - seg).abs() < 1e-9 && (e.dihedral_deg - 90.0).abs() < 1e-6)
        .collect();
    assert_eq!(rim.len(), 2 * 256);
    let rim_len: f64 = rim.iter().map(|e| e.length()).sum();
    assert!((rim_len - 2.0 * 256.0 * seg).abs() < 1e-9);
    // no cylinder facet edge is sharp: every sharp edge has dihedral >= 28°
    // and the crease angles are the block's: 28, 45, 51ish, 62, 90
    let mut angles: Vec<i64> = s
        .sharp_edges
        .iter()
        .map(|e| e.dihedral_deg.round() as i64)
        .collect();
    angles.sort();
    angles.dedup();
    assert_eq!(angles, vec![28, 45, 51, 62, 90]);
    let count = |a: i64| {
        s.sharp_edges
            .iter()
            .filter(|e| e.dihedral_deg.round() as i64 == a)
            .count()
    };
    // one wedge crease, chamfer/top and chamfer/front, chamfer/wedge,
    // wedge/back... and 13 box edges plus the two rims at 90°
    assert_eq!(
        (count(28), count(45), count(51), count(62), count(90)),
        (1, 2, 1, 1, 13 + 512)
    );
    // the wall's vertical edges are not sharp: count sharp edges whose
    // length equals the block height (none: wall seams are 1.4°)
    assert!(!s
        .sharp_edges
        .iter()
        .any(|e| (e.length() - lz).abs() < 1e-9 && e.dihedral_deg < 5.0));
}

#[test]
fn sphere_has_no_sharp_edges() {
    let s = build(SceneKind::Sphere, 1);
    assert!(s.sharp_edges.is_empty());
    let r = s.dims["radius"].as_f64().unwrap();
    let want = 4.0 * std::f64::consts::PI * r * r;
    assert!((s.area - want).abs() / want < 1e-3);
}

#[test]
fn room_is_open_with_two_border_loops() {
    let s = build(SceneKind::Room, 1);
    let t = topology(&s.mesh);
    assert!(!s.solid);
    assert_eq!(t.boundary_loops, 2, "{t:?}");
    assert_eq!(t.nonmanifold_edges, 0);
    assert_eq!(t.inconsistent_orientation_edges, 0);
    assert_eq!(t.components, 1);
    // ceiling rim + window: 2(L + W) + 2(ww + wh)
    let size = &s.dims["size"];
    let (l, w) = (size[0].as_f64().unwrap(), size[1].as_f64().unwrap());
    let win = &s.dims["window"];
    let (ww, wh) = (win[1].as_f64().unwrap(), win[3].as_f64().unwrap());
    assert!((s.border_length() - 2.0 * (l + w) - 2.0 * (ww + wh)).abs() < 1e-9);
    let f = s.features();
    let borders = f
        .lines
        .iter()
        .filter(|l| l.kind == patchgraph::geom::LineKind::Border)
        .count();
    assert_eq!(borders, 2);
    assert!(f
        .lines
        .iter()
        .filter(|l| l.kind == patchgraph::geom::LineKind::Border)
        .all(|l| l.closed));
    assert_eq!(s.inside_stations.len(), 2);
}

#[test]
fn terrain_has_one_border_loop_and_building_creases() {
    let s = build(SceneKind::Terrain, 1);
    let t = topology(&s.mesh);
    assert_eq!(t.boundary_loops, 1, "{t:?}");
    assert_eq!(t.nonmanifold_edges, 0);
    assert_eq!(t.inconsistent_orientation_edges, 0);
    // the rim runs over the hills; its plan length is the slab's perimeter
    let plan: f64 = s
        .border_edges
        .iter()
        .map(|e| (e.seg[1][0] - e.seg[0][0]).hypot(e.seg[1][1] - e.seg[0][1]))
        .sum();
    assert!((plan - 2.0 * (240.0 + 200.0)).abs() < 1e-9, "{plan}");
    assert_eq!(s.border_edges.len(), 2 * (240 + 200));
    // every sharp edge lies on a building footprint's boundary or inside it
    // (terrain facets are gentle); footprints are in the unshifted frame,
    // the slab spanned x 0..240, y 0..200
    let feet: Vec<[f64; 4]> = s.dims["buildings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            let f = &b["footprint"];
            let g = |i: usize, j: usize| f[i][j].as_f64().unwrap();
            [
                g(0, 0) - 120.0,
                g(0, 1) - 100.0,
                g(1, 0) - 120.0,
                g(1, 1) - 100.0,
            ]
        })
        .collect();
    assert_eq!(feet.len(), 6);
    for e in &s.sharp_edges {
        for p in e.seg {
            let on = feet.iter().any(|f| {
                p[0] >= f[0] - 1e-9
                    && p[0] <= f[2] + 1e-9
                    && p[1] >= f[1] - 1e-9
                    && p[1] <= f[3] + 1e-9
            });
            assert!(on, "sharp edge off the buildings at {p:?}");
        }
    }
    assert!(s.sharp_edges.len() > 6 * 12, "{}", s.sharp_edges.len());
    assert!(s.face_class.contains(&6) && s.face_class.contains(&2));
    assert_eq!(s.inside_stations.len(), 3);
}

#[test]
fn same_seed_same_scene_other_seed_other_scene() {
    let a = build(SceneKind::Stairs, 5);
    let b = build(SceneKind::Stairs, 5);
    let c = build(SceneKind::Stairs, 6);
    assert_eq!(a.mesh, b.mesh);
    assert_ne!(a.mesh, c.mesh);
}
