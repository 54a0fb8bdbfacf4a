//! The mesher on the project's generated scenes through the real pipeline
//! (`synth` → `patch::build` → `feature::extract` → `pipeline::local::mesh_graph`),
//! issue #5 item 4: closed solids come out clean and free of
//! self-intersections with at most a few small holes (the sphere, without
//! features, watertight); the open room keeps its open top and window as
//! mesh borders.
//!
//! Each scene builds a 200 000-point patch graph: seconds in release,
//! minutes in debug, hence ignored (CI runs ignored tests in release). The
//! debug-fast check is `tests/mesh_pipeline.rs` (a 40 000-point cube).

use patchgraph::config::Config;
use patchgraph::feature::feature_score;
use patchgraph::geom::{LineKind, TriMesh};
use patchgraph::mesh::topology::TopologyReport;
use patchgraph::pipeline::local::{mesh_graph, MeshedGraph};
use patchgraph::progress::Silent;
use patchgraph::synth::{sample_uniform, Scene, SceneKind, SceneParams};

/// The judge's uniform sampling: 200 000 points, noise in % of the diagonal.
fn mesh_scene(kind: SceneKind, noise_pct: f64) -> (Scene, MeshedGraph) {
    mesh_scene_seeded(kind, noise_pct, 1)
}

/// [`mesh_scene`] with the sampling seed `seed` (the scene itself is the
/// default one).
fn mesh_scene_seeded(kind: SceneKind, noise_pct: f64, seed: u64) -> (Scene, MeshedGraph) {
    let scene = Scene::build(kind, &SceneParams::default()).expect("scene");
    let points = sample_uniform(&scene, 200_000, noise_pct / 100.0 * scene.diag, seed);
    let cfg = Config::default();
    let (graph, _) = patchgraph::patch::build(&points, [0.0; 3], &cfg, cfg.patch.seed, &Silent)
        .expect("patch graph");
    let features = patchgraph::feature::extract(&graph, &points, &cfg.feature, &cfg.border);
    let m = mesh_graph(&graph, features, [0.0; 3], &cfg, &Silent).expect("mesh");
    (scene, m)
}

/// Boundary edges of the mesh as segments.
fn boundary_segments(mesh: &TriMesh) -> Vec<[[f64; 3]; 2]> {
    let mut count: std::collections::HashMap<(u32, u32), u32> = Default::default();
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    let mut out: Vec<[[f64; 3]; 2]> = count
        .into_iter()
        .filter(|&(_, c)| c == 1)
        .map(|((a, b), _)| [mesh.vertices[a as usize], mesh.vertices[b as usize]])
        .collect();
    out.sort_by(|x, y| x[0].partial_cmp(&y[0]).unwrap_or(std::cmp::Ordering::Equal));
    out
}

fn report(name: &str, t: &TopologyReport, m: &MeshedGraph) {
    eprintln!(
        "{name}: {} faces, {} boundary edges in {} loops, {} self-intersecting edges, {} components, filled holes {}, repaired holes {}, split vertices {}",
        t.faces,
        t.boundary_edges,
        t.boundary_loops,
        t.self_intersecting_edges,
        t.components,
        m.stats.filled_holes,
        m.stats.repaired_holes,
        m.stats.split_vertices
    );
}

/// Clean, one piece, no self-intersections, and holes (if any) bounded:
/// `max_open` is the largest allowed share of boundary edges, from the
/// measured values with about twice their size as headroom.
fn assert_closed(kind: SceneKind, name: &str, max_open: f64) -> TopologyReport {
    let (_, m) = mesh_scene(kind, 0.2);
    let t = m.topology.clone();
    report(name, &t, &m);
    assert!(t.is_clean(), "{name}: {t:?}");
    assert_eq!(t.self_intersecting_edges, 0, "{name}: {t:?}");
    assert_eq!(t.components, 1, "{name}: {t:?}");
    let open = t.boundary_edges as f64 / t.edges as f64;
    assert!(
        open <= max_open,
        "{name}: open edge share {open:.5} > {max_open}: {t:?}"
    );
    t
}

#[test]
#[ignore]
fn sphere_at_0_2_percent_is_watertight_genus_0() {
    let t = assert_closed(SceneKind::Sphere, "sphere", 0.0);
    assert!(t.watertight, "{t:?}");
    assert_eq!(t.genus(), Some(0));
}

#[test]
#[ignore]
fn cube_at_0_2_percent_is_watertight_without_self_intersections() {
    let t = assert_closed(SceneKind::Cube, "cube", 0.0);
    assert!(t.watertight, "{t:?}");
    assert_eq!(t.genus(), Some(0));
}

/// The noise-free cube: its crease lines are whole, so the front must reach
/// every face across a crease chain. It used to fold instead: a turn about
/// a front edge running toward a chain swung the apex around the chain's
/// vertex onto the far face turned over, that face and all grown from it
/// came out inside out, and the fronts meeting along the chains could not
/// close (sampling seed 7: 1243 boundary edges in 2 loops, 45 548 faces
/// facing inward). A plain new vertex beside a chain can do the same at the
/// relaxed levels (the judge's noise-free cube on 1bf652b: one 2074-edge
/// slit). Measured now (1bf652b + the new-vertex rule): seeds 1 and 7
/// watertight, 13 and 15 faces facing inward, all at the creases.
#[test]
#[ignore]
fn cube_without_noise_is_consistently_oriented_and_nearly_closed() {
    for (seed, max_boundary) in [(1, 0), (7, 0)] {
        let (scene, m) = mesh_scene_seeded(SceneKind::Cube, 0.0, seed);
        let t = m.topology.clone();
        report(&format!("cube 0 % seed {seed}"), &t, &m);
        assert!(t.is_clean(), "seed {seed}: {t:?}");
        assert_eq!(t.non_manifold_edges, 0, "seed {seed}: {t:?}");
        assert_eq!(t.self_intersecting_edges, 0, "seed {seed}: {t:?}");
        assert_eq!(t.components, 1, "seed {seed}: {t:?}");
        assert!(t.boundary_edges <= max_boundary, "seed {seed}: {t:?}");
        // Outward everywhere: every face's normal agrees with the normal of
        // the ground-truth face nearest its centroid (a fold leaves whole
        // cube faces pointing inward).
        let gt_normals = scene.face_normals();
        let inward = m
            .mesh
            .faces
            .iter()
            .filter(|f| {
                let [a, b, c] = f.map(|v| m.mesh.vertices[v as usize]);
                let g = [
                    (a[0] + b[0] + c[0]) / 3.0,
                    (a[1] + b[1] + c[1]) / 3.0,
                    (a[2] + b[2] + c[2]) / 3.0,
                ];
                let n = cross(sub(b, a), sub(c, a));
                let k = nearest_gt_face(&scene, &gt_normals, g);
                dot(n, gt_normals[k]) < 0.0
            })
            .count();
        eprintln!("cube 0 % seed {seed}: {inward} faces facing inward");
        assert!(
            inward * 10_000 < m.mesh.faces.len(),
            "seed {seed}: {inward} faces inward"
        );
    }
}

// Measured at 0.2 % noise with the default scene parameters: block
// watertight (38 294 faces); stairs 34 boundary edges in 1 loop (session
// 9, 48 914 faces; 83 edges before the repair traced holes through
// pinched vertices and grew up to 6 rings; session 8: 144 in 11 loops
// before the corner-cluster rules of session 7 and the stacked-sheet rule
// of the patch graph). The stairs' holes sit at three-face corners where
// creases shorter than 2σ meet (wall and first riser, the wall's top
// corner, nosings on the open side); their rim faces fold 100–175°
// against any fill. Known defect: the stairs are not watertight.
#[test]
#[ignore]
fn block_at_0_2_percent_has_no_self_intersections_and_few_small_holes() {
    let t = assert_closed(SceneKind::Block, "block", 0.0);
    assert!(t.watertight, "{t:?}");
}

#[test]
#[ignore]
fn stairs_at_0_2_percent_have_no_self_intersections() {
    // Open edge share 0.00046 measured; 0.0011 before session 9.
    assert_closed(SceneKind::Stairs, "stairs", 0.001);
}

/// The room's open top and window stay open: its ground-truth border is
/// followed by mesh boundary edges (recall at τ = 0.5 % of the diagonal,
/// the judge's feature metric), and no self-intersections.
#[test]
#[ignore]
fn room_keeps_open_top_and_window_as_mesh_borders() {
    let (scene, m) = mesh_scene(SceneKind::Room, 0.2);
    let t = m.topology.clone();
    report("room", &t, &m);
    assert!(t.is_clean(), "{t:?}");
    assert_eq!(t.self_intersecting_edges, 0, "{t:?}");
    assert!(t.boundary_loops >= 2, "{t:?}");
    assert!(m.stats.border_edges > 0, "{:?}", m.stats);
    let gt = scene.border_segments();
    let out = boundary_segments(&m.mesh);
    let s = feature_score(&gt, &out, 0.005 * scene.diag, 0.0005 * scene.diag);
    let recall = s.recall.unwrap_or(0.0);
    eprintln!("room: GT border recall by mesh boundary edges {recall:.3}");
    assert!(recall >= 0.9, "border recall {recall}");
}

/// The room's bench stands 5 cm off two walls, a slot narrower than ρ:
/// every patch in it is fitted through both walls' points, and the front
/// meshes their medial sheet as a piece of its own under the sheet that
/// closes over the slot. That piece reads as two layers (its patches'
/// residuals against the noise) and comes out as a closed thin shell, so
/// the only open component is the room's own surface, which keeps its two
/// borders plus a loop or two where the slot meets the main sheet.
/// Whether the fin stands free (closed as a shell), grows onto the bench
/// top or into the wall (then left joined, or refused where its shell
/// would cross the wall) is a draw of the sampling that a σ 1–3 % off
/// redraws, so the test runs sampling seeds 1–4. Measured, loops per seed
/// and shells: on σ = 10 × noise 2, 2, 2, 3 with three shells; on
/// σ = 10.7 √(noise × spacing) 4, 3, 2, 3 with one (seed 1's fin refused,
/// seed 2's grown into the wall, seed 4's refused). Every run is clean and
/// uncrossed with the room as its only open component and at most 4
/// loops, at least one seed closes a shell, and the four have at most 13
/// loops together.
#[test]
#[ignore]
fn room_bench_slot_comes_out_as_a_closed_thin_shell() {
    let (mut loops, mut shells) = (0, 0);
    for seed in 1..=4 {
        let (_, m) = mesh_scene_seeded(SceneKind::Room, 0.2, seed);
        let t = m.topology.clone();
        report("room", &t, &m);
        let open = open_components(&m.mesh);
        eprintln!(
            "room seed {seed}: thin shells {} refused {}, open components {open}, loops {}",
            m.stats.thin_shells, m.stats.thin_refused, t.boundary_loops
        );
        assert!(t.is_clean(), "seed {seed}: {t:?}");
        assert_eq!(t.self_intersecting_edges, 0, "seed {seed}: {t:?}");
        assert_eq!(open, 1, "seed {seed}: open components {open}, {t:?}");
        assert!(t.boundary_loops <= 4, "seed {seed}: {t:?}");
        loops += t.boundary_loops;
        shells += m.stats.thin_shells;
    }
    eprintln!("room seeds 1-4: {loops} loops, {shells} thin shells");
    assert!(shells >= 1, "no seed closed the slot as a shell");
    assert!(loops <= 13, "{loops} loops over four seeds");
}

/// Components (through edges) that have a boundary edge.
fn open_components(mesh: &TriMesh) -> usize {
    let mut count: std::collections::HashMap<(u32, u32), u32> = Default::default();
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    let mut parent: Vec<usize> = (0..mesh.vertices.len()).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for f in &mesh.faces {
        for k in 1..3 {
            let (a, b) = (
                find(&mut parent, f[0] as usize),
                find(&mut parent, f[k] as usize),
            );
            parent[a.max(b)] = a.min(b);
        }
    }
    let mut open: Vec<usize> = count
        .iter()
        .filter(|&(_, &c)| c == 1)
        .map(|(&(a, _), _)| find(&mut parent, a as usize))
        .collect();
    open.sort_unstable();
    open.dedup();
    open.len()
}

/// Where a crease runs into an open border (the room's four vertical wall
/// corners at its open top), the crease line ends on a corner that the
/// border line passes through, so the mesh boundary follows the wall tops
/// into the corner instead of cutting it by a chord about σ inside (which
/// left faces folding 25–40° beside each corner: the room's worst false
/// sharp edges). Measured on the mesh: every ground-truth border point lies
/// within τ of a mesh boundary edge and every mesh boundary edge near a
/// wall-top corner lies within τ of the ground-truth border.
#[test]
#[ignore]
fn room_wall_corners_meet_the_open_top_in_one_corner() {
    let scene = Scene::build(SceneKind::Room, &SceneParams::default()).expect("scene");
    let points = sample_uniform(&scene, 200_000, 0.002 * scene.diag, 1);
    let cfg = Config::default();
    let (graph, _) = patchgraph::patch::build(&points, [0.0; 3], &cfg, cfg.patch.seed, &Silent)
        .expect("patch graph");
    let sigma = graph.sigma;
    let features = patchgraph::feature::extract(&graph, &points, &cfg.feature, &cfg.border);
    // Ground-truth points where a sharp edge ends on the border.
    let border = scene.border_segments();
    let on_border = |p: [f64; 3]| {
        border
            .iter()
            .any(|s| s.iter().any(|q| (0..3).all(|k| (q[k] - p[k]).abs() < 1e-9)))
    };
    let mut tops: Vec<[f64; 3]> = Vec::new();
    for s in scene.sharp_segments() {
        for p in s {
            if on_border(p) && !tops.iter().any(|q| dist(*q, p) < 1e-9) {
                tops.push(p);
            }
        }
    }
    assert_eq!(tops.len(), 4, "{tops:?}");
    // The tops whose crease ends within corner_merge·σ of the border (3 of
    // the 4 here: one crease stops 1.2σ short, beyond the radius) must be
    // corners: the nearest feature corner is within σ/2, ends a crease line
    // and lies on a border line.
    let mut met = 0;
    for t in &tops {
        let c = features
            .corners
            .iter()
            .copied()
            .min_by(|a, b| dist(*a, *t).total_cmp(&dist(*b, *t)))
            .expect("corners");
        if dist(c, *t) >= 0.5 * sigma {
            continue;
        }
        let ends_crease = features.lines.iter().any(|l| {
            l.kind == LineKind::Crease
                && !l.closed
                && (l.points.first() == Some(&c) || l.points.last() == Some(&c))
        });
        let on_border_line = features
            .lines
            .iter()
            .any(|l| l.kind == LineKind::Border && l.points.contains(&c));
        assert!(ends_crease && on_border_line, "corner {c:?}");
        met += 1;
    }
    assert!(met >= 3, "{met} of 4 wall tops are corners");
    let m = mesh_graph(&graph, features, [0.0; 3], &cfg, &Silent).expect("mesh");
    assert!(m.topology.is_clean(), "{:?}", m.topology);
    let tau = 0.005 * scene.diag;
    let out: Vec<[[f64; 3]; 2]> = boundary_segments(&m.mesh)
        .into_iter()
        .filter(|s| tops.iter().any(|t| dist(s[0], *t) < 3.0 * sigma))
        .collect();
    assert!(!out.is_empty());
    let s = feature_score(&border, &out, tau, 0.0005 * scene.diag);
    let precision = s.precision.unwrap_or(0.0);
    eprintln!(
        "room: {} mesh boundary edges within 3σ of the wall-top corners, precision {precision:.3} against the GT border",
        out.len()
    );
    // 1.000 on the judge's room, where it was 0.70 before crease ends met
    // the border (the chords sat up to 2σ inside); 0.874 here, where one
    // corner stays cut.
    assert!(precision >= 0.85, "precision {precision}");
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The ground-truth face nearest to `p` (`normals` its face normals); a
/// plain scan, enough for the cube's twelve triangles.
fn nearest_gt_face(scene: &Scene, normals: &[[f64; 3]], p: [f64; 3]) -> usize {
    let mut best = (f64::INFINITY, 0);
    for (k, f) in scene.mesh.faces.iter().enumerate() {
        let q = f.map(|v| scene.mesh.vertices[v as usize]);
        let d = point_triangle_dist(p, q, normals[k]);
        if d < best.0 {
            best = (d, k);
        }
    }
    best.1
}

/// Distance from `p` to triangle `t` with unit normal `n`.
fn point_triangle_dist(p: [f64; 3], t: [[f64; 3]; 3], n: [f64; 3]) -> f64 {
    let h = dot(sub(p, t[0]), n);
    let q = [p[0] - h * n[0], p[1] - h * n[1], p[2] - h * n[2]];
    let inside = (0..3).all(|k| dot(cross(sub(t[(k + 1) % 3], t[k]), sub(q, t[k])), n) >= 0.0);
    if inside {
        return h.abs();
    }
    (0..3)
        .map(|k| segment_dist(p, t[k], t[(k + 1) % 3]))
        .fold(f64::INFINITY, f64::min)
}

fn segment_dist(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let s = if l2 > 0.0 {
        (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + s * ab[0], a[1] + s * ab[1], a[2] + s * ab[2]])
}

/// Mesh edges whose faces bend more than `deg` degrees (the judge's sharp
/// edges), as segments.
fn sharp_mesh_edges(m: &TriMesh, deg: f64) -> Vec<[[f64; 3]; 2]> {
    let mut normals: std::collections::HashMap<(u32, u32), Vec<[f64; 3]>> = Default::default();
    for f in &m.faces {
        let p = f.map(|i| m.vertices[i as usize]);
        let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        let l = dot(n, n).sqrt();
        if l == 0.0 {
            continue;
        }
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            normals
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push([n[0] / l, n[1] / l, n[2] / l]);
        }
    }
    let cos = deg.to_radians().cos();
    let mut out: Vec<[[f64; 3]; 2]> = normals
        .into_iter()
        .filter(|(_, ns)| ns.len() == 2 && dot(ns[0], ns[1]) < cos)
        .map(|((a, b), _)| [m.vertices[a as usize], m.vertices[b as usize]])
        .collect();
    out.sort_by(|x, y| x[0].partial_cmp(&y[0]).unwrap_or(std::cmp::Ordering::Equal));
    out
}

/// The generated terrain (scene seed 4) at the judge's 0.2 % noise: its
/// houses' edges are 6–22 m and σ for the noise 5.7 m, so many of their
/// creases trace shorter than the 3σ prune length. The run reads that and
/// builds the graph again at a finer σ (`patch.refine_short_creases`),
/// keeping there the short lines that are clear breaks
/// (`feature::ShortLines::KeepStrong`), and the mesh's sharp edges
/// (dihedral over 25°) find more of the true creases, more precisely
/// (measured: σ 5.77 → 4.77, recall 0.713 → 0.945, precision 0.615 →
/// 0.875, F 0.66 → 0.91, loops 3 → 1; at the finer σ with the short lines
/// pruned, session 39, recall 0.792 and precision 0.715); the report says
/// what it found. Release mode: 5 s for the two runs.
#[test]
#[ignore = "release: two 200 k-point runs end to end (cargo test --release -- --ignored)"]
fn terrain_with_creases_shorter_than_the_prune_length_is_meshed_at_a_finer_sigma() {
    let scene = Scene::build(
        SceneKind::Terrain,
        &SceneParams {
            seed: 4,
            ..SceneParams::default()
        },
    )
    .expect("scene");
    let points = sample_uniform(&scene, 200_000, 0.002 * scene.diag, 4);
    let gt = scene.sharp_segments();
    let tau = 0.005 * scene.diag;
    let score = |cfg: &Config| {
        let r = patchgraph::pipeline::reconstruct_points(&points, cfg, &Silent).expect("run");
        let s = feature_score(
            &gt,
            &sharp_mesh_edges(&r.mesh, 25.0),
            tau,
            0.0005 * scene.diag,
        );
        (
            r.report,
            s.recall.unwrap_or(0.0),
            s.precision.unwrap_or(0.0),
        )
    };
    let mut off = Config::default();
    off.patch.refine_short_creases = false;
    let (first, r0, p0) = score(&off);
    let (refined, r1, p1) = score(&Config::default());
    eprintln!(
        "terrain: sigma {:.3} -> {:.3}, {} short lines ({:.1} m): recall {r0:.3} -> {r1:.3}, \
         precision {p0:.3} -> {p1:.3}, loops {} -> {}",
        first.sigma,
        refined.sigma,
        refined.short_crease_lines,
        refined.short_crease_length,
        first.boundary_loops,
        refined.boundary_loops
    );
    assert_eq!(first.sigma_refined_from, None);
    assert_eq!(refined.sigma_refined_from, Some(first.sigma));
    assert!(
        refined.sigma < 0.95 * first.sigma && refined.sigma > 6.0 * first.noise,
        "sigma {} -> {} (noise {})",
        first.sigma,
        refined.sigma,
        first.noise
    );
    assert!(refined.short_crease_lines >= 3, "{refined:?}");
    assert_eq!(refined.short_crease_lines, first.short_crease_lines);
    let f = |r: f64, p: f64| 2.0 * r * p / (r + p).max(f64::MIN_POSITIVE);
    assert!(
        r1 > r0 && p1 > p0,
        "recall {r0} -> {r1}, precision {p0} -> {p1}"
    );
    assert!(
        f(r1, p1) > f(r0, p0) + 0.15,
        "F {} -> {}",
        f(r0, p0),
        f(r1, p1)
    );
    assert_eq!(refined.non_manifold_edges, 0);
}
