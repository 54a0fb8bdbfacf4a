//! Issue #4 on generated scenes through the real pipeline (`synth` →
//! `patch::build` → `feature`): the block's crease recall and precision with
//! the judge's metric and the room's two border loops (the cube's twelve
//! edges are in `feature_cube.rs`).

use patchgraph::config::Config;
use patchgraph::feature::{self, feature_score, polyline_segments};
use patchgraph::geom::{FeatureSet, LineKind};
use patchgraph::patch::PatchGraph;
use patchgraph::progress::Silent;
use patchgraph::synth::{sample_uniform, Scene, SceneKind, SceneParams};

/// The judge's uniform scenes: 200 000 points, noise in % of the diagonal.
fn run(
    kind: SceneKind,
    noise_pct: f64,
    seed: u64,
) -> (Scene, PatchGraph, Vec<[f64; 3]>, FeatureSet) {
    let scene = Scene::build(
        kind,
        &SceneParams {
            seed,
            ..SceneParams::default()
        },
    )
    .unwrap();
    let points = sample_uniform(&scene, 200_000, noise_pct / 100.0 * scene.diag, seed);
    let cfg = Config::default();
    let (graph, _) = patchgraph::patch::build(&points, [0.0; 3], &cfg, seed, &Silent).unwrap();
    let fs = feature::extract(&graph, &points, &cfg.feature, &cfg.border);
    (scene, graph, points, fs)
}

/// The judge samples segments every 0.05 % of the diagonal (τ_min / 10).
fn score(scene: &Scene, fs: &FeatureSet, kind: LineKind, tau_pct: f64) -> (f64, f64) {
    let gt = match kind {
        LineKind::Crease => scene.sharp_segments(),
        LineKind::Border => scene.border_segments(),
    };
    let out = polyline_segments(fs.lines.iter().filter(|l| l.kind == kind));
    let s = feature_score(&gt, &out, tau_pct / 100.0 * scene.diag, 0.0005 * scene.diag);
    (s.recall.unwrap_or(0.0), s.precision.unwrap_or(0.0))
}

// Each scene test builds a 200 000-point patch graph: seconds in release,
// minutes in debug, hence ignored (CI runs ignored tests in release).
#[test]
#[ignore]
fn block_crease_recall_and_precision_at_half_percent() {
    let (scene, _, _, fs) = run(SceneKind::Block, 0.2, 1);
    let (r, p) = score(&scene, &fs, LineKind::Crease, 0.5);
    eprintln!(
        "block: {} crease lines, {} corners, recall {r:.3}, precision {p:.3}",
        fs.lines.len(),
        fs.corners.len()
    );
    assert!(r >= 0.9 && p >= 0.9, "recall {r}, precision {p}");
}

#[test]
#[ignore]
fn room_open_top_and_window_are_two_closed_border_loops() {
    let (scene, _, _, fs) = run(SceneKind::Room, 0.2, 1);
    let loops: Vec<_> = fs
        .lines
        .iter()
        .filter(|l| l.kind == LineKind::Border && l.closed)
        .collect();
    assert_eq!(loops.len(), 2, "closed border loops");
    let (r, p) = score(&scene, &fs, LineKind::Border, 1.0);
    eprintln!("room borders: recall {r:.3}, precision {p:.3}");
    assert!(r >= 0.95, "border recall {r}");
    assert!(p >= 0.9, "border precision {p}");
    // Each loop follows a true border: the open top is the long one.
    let gt = scene.border_segments();
    for l in &loops {
        let s = feature_score(
            &gt,
            &polyline_segments([*l]),
            0.01 * scene.diag,
            0.0005 * scene.diag,
        );
        let p = s.precision.unwrap_or(0.0);
        // Measured 0.967 for the window loop at τ = 1 % (a loop that left the
        // border would score far lower).
        assert!(p > 0.95, "loop off the true border: precision {p:.3}");
    }
    let mut lens: Vec<f64> = loops
        .iter()
        .map(|l| {
            polyline_segments([*l])
                .iter()
                .map(|s| dist(s[0], s[1]))
                .sum()
        })
        .collect();
    lens.sort_by(f64::total_cmp);
    let gt_len: f64 = gt.iter().map(|s| dist(s[0], s[1])).sum();
    assert!(
        (lens[0] + lens[1] - gt_len).abs() < 0.05 * gt_len,
        "{lens:?} vs {gt_len}"
    );
}

/// The room's bench: its four vertical edges are 0.45 m long (2σ at 0.2 %
/// noise, below the 3σ length pruning) and run between its top and its foot
/// creases, within the pair distance (1.5σ) of both but across them. They
/// used to be dropped, as stubs beside those creases and as short lines
/// (the judge's room at 0.2 %: about a quarter of their length found).
/// Now each links the ends of two long creases and stays.
#[test]
#[ignore]
fn room_short_edges_between_corners_are_crease_lines() {
    let (scene, _, _, fs) = run(SceneKind::Room, 0.2, 1);
    let gt = scene.sharp_segments();
    let flat = |s: &[[f64; 3]; 2]| (s[0][2] - s[1][2]).abs() < 1e-6;
    // The only vertical sharp edges ending below 0.5 m are the bench's;
    // wall tops and the window are borders, so the only sharp horizontal
    // edges above 1 m are the pillar's top (reported, not pinned: see below).
    let bench_vertical: Vec<_> = gt
        .iter()
        .copied()
        .filter(|s| !flat(s) && s[0][2].max(s[1][2]) < 0.5)
        .collect();
    let pillar_top: Vec<_> = gt
        .iter()
        .copied()
        .filter(|s| flat(s) && s[0][2] > 1.0)
        .collect();
    let len = |s: &[[[f64; 3]; 2]]| s.iter().map(|x| dist(x[0], x[1])).sum::<f64>();
    assert!(
        (len(&bench_vertical) - 1.8).abs() < 1e-6,
        "{}",
        len(&bench_vertical)
    );
    assert!(
        (len(&pillar_top) - 1.6).abs() < 1e-6,
        "{}",
        len(&pillar_top)
    );
    let creases = polyline_segments(fs.lines.iter().filter(|l| l.kind == LineKind::Crease));
    let recall = |gt: &[[[f64; 3]; 2]]| {
        feature_score(gt, &creases, 0.005 * scene.diag, 0.0005 * scene.diag)
            .recall
            .unwrap_or(0.0)
    };
    let (rb, rt) = (recall(&bench_vertical), recall(&pillar_top));
    let (r, p) = score(&scene, &fs, LineKind::Crease, 0.5);
    // Measured: bench verticals 0.765, all creases recall 0.887 and
    // precision 0.958; the feature code before the short-line rules gives
    // 0.375 on the same patch graph (and 0.966 against 0.591 on the graph
    // before the optimiser's ridge start: how much of the bench survives
    // depends on the fits beside it, hence the margin). The pillar's top
    // edges (1.8σ here) come out at 0.32: two of them are still lost (on
    // the judge's room, 2.1σ, all four stay).
    eprintln!(
        "room: bench verticals recall {rb:.3}, pillar top {rt:.3}; all creases recall {r:.3}, precision {p:.3}"
    );
    assert!(rb >= 0.7, "bench vertical edges: recall {rb:.3}");
    assert!(p >= 0.94, "crease precision {p:.3}");
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The stairs' short creases: against the side wall every riser meets it
/// in a 0.16 m vertical edge (1.8σ at 0.2 % noise) and every tread in a
/// 3.2σ one; at the open side the same edges are convex. Each runs between
/// two corners a few σ apart, where the longer tread/riser creases end.
/// The duplicate pass used to drop a riser's edge (most of its points lie
/// within the trace radius of the creases ending at its corners, if across
/// them), and the corner clusters of neighbouring steps chained into one,
/// dragging the line ends between the steps. The stub pass then dropped
/// the riser edges the tracer had followed 1–1.3σ past a corner, up the
/// wall (their ends too far from the corners to count as linking two long
/// creases); now they are cut back to the corners. Measured (τ = 0.5 % of
/// the diagonal): recall of the 17 creases under 2.5σ 1.000, all creases
/// recall 1.000 and precision 0.987 (before the cut 0.960, 0.998, 0.993;
/// before the duplicate-pass rule 0.475, 0.965, 0.984, same patch graph).
#[test]
#[ignore]
fn stairs_short_creases_between_steps_are_crease_lines() {
    let (scene, graph, _, fs) = run(SceneKind::Stairs, 0.2, 1);
    let short: Vec<_> = scene
        .sharp_segments()
        .into_iter()
        .filter(|s| dist(s[0], s[1]) < 2.5 * graph.sigma)
        .collect();
    let len: f64 = short.iter().map(|s| dist(s[0], s[1])).sum();
    let creases = polyline_segments(fs.lines.iter().filter(|l| l.kind == LineKind::Crease));
    let rs = feature_score(&short, &creases, 0.005 * scene.diag, 0.0005 * scene.diag)
        .recall
        .unwrap_or(0.0);
    let (r, p) = score(&scene, &fs, LineKind::Crease, 0.5);
    eprintln!(
        "stairs: {} short creases ({len:.2} m), recall {rs:.3}; all creases recall {r:.3}, precision {p:.3}",
        short.len()
    );
    assert_eq!(short.len(), 17, "short creases");
    assert!(rs >= 0.97, "short creases: recall {rs:.3}");
    assert!(r >= 0.95 && p >= 0.95, "recall {r:.3}, precision {p:.3}");
}

/// Length of the crease lines of `fs` lying farther than `r` from every
/// true crease of `scene` (sampled every 0.05 % of the diagonal).
fn length_off_creases(scene: &Scene, fs: &FeatureSet, r: f64) -> f64 {
    let gt = scene.sharp_segments();
    let step = 0.0005 * scene.diag;
    let near = |p: [f64; 3]| {
        gt.iter()
            .any(|s| patchgraph::geom::point_segment_distance(p, s[0], s[1]) <= r)
    };
    let mut off = 0.0;
    for s in polyline_segments(fs.lines.iter().filter(|l| l.kind == LineKind::Crease)) {
        let l = dist(s[0], s[1]);
        let n = (l / step).ceil().max(1.0) as usize;
        for k in 0..n {
            let t = (k as f64 + 0.5) / n as f64;
            let p = [
                s[0][0] + t * (s[1][0] - s[0][0]),
                s[0][1] + t * (s[1][1] - s[0][1]),
                s[0][2] + t * (s[1][2] - s[0][2]),
            ];
            if !near(p) {
                off += l / n as f64;
            }
        }
    }
    off
}

/// Issue #5 item 5: the block's drilled hole (radius 0.15–0.2 m, 2–2.8σ at
/// 0.2 % noise) turns its wall 30–40° between neighbouring patches. Such
/// linked pairs passed the normal-break test with their tangent planes,
/// whose intersection lies 0.1σ outside the wall, and traced 3–6σ spurs
/// down the wall from the rims, each ending on a rim in a false corner.
/// The LSFs themselves, curved like the wall, meet there at a few degrees:
/// no crease. Measured (crease line length farther than 1σ from every true
/// crease; seeds 1 and 3–7 have none either way): seed 2 11.0σ → 1.5σ,
/// seed 8 13.6σ → 2.8σ.
#[test]
#[ignore]
fn block_hole_wall_traces_no_crease_lines() {
    for seed in [2, 8] {
        let (scene, graph, _, fs) = run(SceneKind::Block, 0.2, seed);
        let off = length_off_creases(&scene, &fs, graph.sigma) / graph.sigma;
        eprintln!(
            "block seed {seed}: {} crease lines, {} corners, {off:.2}σ of line farther than 1σ from every true crease",
            fs.lines.len(),
            fs.corners.len(),
        );
        // Less than one spur (3–6σ each, two to four per seed before).
        assert!(off < 4.0, "seed {seed}: {off:.2}σ off the creases");
    }
}

/// Issue #5 item 5: the block's drilled hole rims (2.2–2.8σ radius at 0.2 %
/// noise) are traced in pieces whose ends overlap by up to 1σ (each seed
/// consumes a ball around its start). Unjoined, overlapping ends made false
/// corners, or a 4–5-point piece between two others went as a stub beside
/// them, and the rim kept a gap of 2–5σ along which the mesh kept a hole
/// (the judge's block at seed 2, patch seed 12: a 40-edge hole, crease
/// recall 0.876). Which rims close is a draw of the sampling: a rim whose
/// pieces end too far apart stays in two, meeting in two false corners, and
/// a 1–3 % change of σ moves which seeds that happens at. So the test
/// counts over seeds 1–8 and allows one draw below the worst measured:
/// closed rims of 16, 9 before the joins, 14 on σ = 10 × noise (seeds 2
/// and 8 keep one rim in two pieces), 15 on σ = 10.7 √(noise × spacing)
/// (seed 5); and no seed has a closed line that is not a rim (the block
/// has no other smooth closed crease; a rim is 15–20σ long).
#[test]
#[ignore]
fn block_hole_rims_are_closed_crease_loops() {
    let mut rims = 0;
    for seed in 1..=8 {
        let (_, graph, _, fs) = run(SceneKind::Block, 0.2, seed);
        let closed: Vec<f64> = fs
            .lines
            .iter()
            .filter(|l| l.kind == LineKind::Crease && l.closed)
            .map(|l| l.points.windows(2).map(|w| dist(w[0], w[1])).sum::<f64>() / graph.sigma)
            .collect();
        eprintln!(
            "block seed {seed}: {} crease lines, {} corners, closed lines of length (σ) {closed:.1?}",
            fs.lines.len(),
            fs.corners.len(),
        );
        assert!(closed.len() <= 2, "seed {seed}: closed lines {closed:.1?}");
        assert!(
            closed.iter().all(|&l| l > 12.0),
            "seed {seed}: {closed:.1?}"
        );
        rims += closed.len();
    }
    eprintln!("block seeds 1-8: {rims} of 16 rims closed");
    assert!(rims >= 13, "{rims} of 16 rims closed");
}

/// The room's border corners: the window's four, where the surface fills
/// three quarters around the corner, and the open top's four, where two
/// walls' rims meet. Near a window corner the cone test finds no border
/// candidates within about σ, and the traced loop used to cut each corner
/// with a chord or round it (0.12 m of mesh across the window, the judge's
/// largest distance in most runs); such corners are now restored. Over
/// seeds 1–3, 10 of the 12 window corners have an output border point
/// within 0.35σ (before: 1 of 12; distances 0.42σ–0.97σ); the rim corners,
/// made where a crease meets the rim, stay within 0.3σ.
#[test]
#[ignore]
fn room_border_corners_are_kept_sharp() {
    let (mut window, mut rim) = (Vec::new(), Vec::new());
    for seed in 1..=3 {
        for (c, d) in room_border_corners(seed) {
            // The open top is at the walls' height, the window below 2.1 m.
            if c[2] < 2.5 {
                window.push(d);
            } else {
                rim.push(d);
            }
        }
    }
    eprintln!("window corners (σ): {window:.3?}; rim corners: {rim:.3?}");
    assert_eq!((window.len(), rim.len()), (12, 12));
    let sharp = window.iter().filter(|&&d| d < 0.35).count();
    assert!(sharp >= 9, "{sharp} of 12 window corners within 0.35σ");
    assert!(rim.iter().all(|&d| d < 0.3), "rim corners {rim:.3?}");
}

/// Each GT border corner of the room with the distance, in σ, to the
/// nearest point of an output border line.
fn room_border_corners(seed: u64) -> Vec<([f64; 3], f64)> {
    let (scene, graph, _, fs) = run(SceneKind::Room, 0.2, seed);
    let segs = scene.border_segments();
    // GT corners: shared segment ends where the border turns by more than
    // 45° (the two segments, seen from the shared end, less than 135° apart).
    let mut corners: Vec<[f64; 3]> = Vec::new();
    for (k, a) in segs.iter().enumerate() {
        for b in &segs[k + 1..] {
            for (p, pa) in [(a[0], a[1]), (a[1], a[0])] {
                for (q, qb) in [(b[0], b[1]), (b[1], b[0])] {
                    if dist(p, q) > 1e-9 {
                        continue;
                    }
                    let (u, w) = (sub(pa, p), sub(qb, p));
                    let cos = dot(u, w) / (dot(u, u) * dot(w, w)).sqrt();
                    if cos > -(45f64.to_radians().cos())
                        && !corners.iter().any(|&c| dist(c, p) < 1e-9)
                    {
                        corners.push(p);
                    }
                }
            }
        }
    }
    assert_eq!(corners.len(), 8, "GT border corners {corners:?}");
    let border_pts: Vec<[f64; 3]> = fs
        .lines
        .iter()
        .filter(|l| l.kind == LineKind::Border)
        .flat_map(|l| l.points.iter().copied())
        .collect();
    corners
        .iter()
        .map(|&c| {
            let d = border_pts
                .iter()
                .map(|&p| dist(p, c))
                .fold(f64::MAX, f64::min);
            (c, d / graph.sigma)
        })
        .collect()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A closed prism whose cross-section is a right triangle with a 35° angle:
/// along that edge the faces turn by 145°, the knife edges of machined
/// parts (the shared CAD set's sharp_sphere, twirl, angle block). Points
/// uniform over the five faces, isotropic noise of 0.2 % of the diagonal,
/// the prism turned off the axes.
fn knife_prism(n: usize, seed: u64) -> Vec<[f64; 3]> {
    use rand::{RngExt, SeedableRng};
    use rand_distr::{Distribution, Normal};
    let (len, w) = (2.0, 1.0);
    let h = w * 35f64.to_radians().tan();
    let hyp = (w * w + h * h).sqrt();
    // Areas: bottom, back, slanted face, two triangular ends.
    let areas = [len * w, len * h, len * hyp, w * h / 2.0, w * h / 2.0];
    let total: f64 = areas.iter().sum();
    let diag = (len * len + w * w + h * h).sqrt();
    let noise = Normal::new(0.0, 0.002 * diag).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let (ca, sa) = (0.7f64.cos(), 0.7f64.sin());
    let (cb, sb) = (0.4f64.cos(), 0.4f64.sin());
    (0..n)
        .map(|_| {
            let mut r = rng.random::<f64>() * total;
            let mut face = 0;
            while face < 4 && r > areas[face] {
                r -= areas[face];
                face += 1;
            }
            let (s, t) = (rng.random::<f64>(), rng.random::<f64>());
            // (x along the prism, y across, z up); the knife edge is x's axis.
            let p = match face {
                0 => [s * len, t * w, 0.0],
                1 => [s * len, w, t * h],
                2 => [s * len, t * w, t * h],
                _ => {
                    // Uniform in the end triangle (0,0), (w,0), (w,h).
                    let (a, b) = if s + t > 1.0 {
                        (1.0 - s, 1.0 - t)
                    } else {
                        (s, t)
                    };
                    let y = (a + b) * w;
                    let z = b * h;
                    [if face == 3 { 0.0 } else { len }, y, z]
                }
            };
            // Turned about z, then about x.
            let q = [p[0] * ca - p[1] * sa, p[0] * sa + p[1] * ca, p[2]];
            let q = [q[0], q[1] * cb - q[2] * sb, q[1] * sb + q[2] * cb];
            [
                q[0] + noise.sample(&mut rng),
                q[1] + noise.sample(&mut rng),
                q[2] + noise.sample(&mut rng),
            ]
        })
        .collect()
}

/// The prism is closed: no border line. Its knife edge used to read as
/// one: the slanted face leans over the bottom, its points project back
/// onto the bottom's side, and the sectors beyond the edge read empty. The
/// cone test now also reads each point near a sharp crease pair's line
/// with the far face unfolded into the near face's plane. Over several
/// sampling draws: where crease pairs leave gaps along the edge, one draw
/// in two kept a short border line when only pairs within 0.75σ counted.
#[test]
#[ignore]
fn a_knife_edge_is_no_border() {
    let cfg = Config::default();
    for seed in 1..=4 {
        let points = knife_prism(100_000, seed);
        let (graph, _) = patchgraph::patch::build(&points, [0.0; 3], &cfg, 0, &Silent).unwrap();
        let fs = feature::extract(&graph, &points, &cfg.feature, &cfg.border);
        let borders: Vec<usize> = fs
            .lines
            .iter()
            .filter(|l| l.kind == LineKind::Border)
            .map(|l| l.points.len())
            .collect();
        let creases = fs
            .lines
            .iter()
            .filter(|l| l.kind == LineKind::Crease)
            .count();
        eprintln!(
            "knife prism, seed {seed}: {creases} crease lines, border lines of {borders:?} points"
        );
        assert!(
            borders.is_empty(),
            "border lines on a closed prism (seed {seed}): {borders:?}"
        );
    }
}

/// Two 2 m × 1 m sheets meeting at a knife edge (a 145° turn), open
/// everywhere else: the sheets' free edges stay border lines, and the
/// knife edge keeps little of its false border (only where no crease
/// pair says a fold is there). The unfolding may only take the misreading
/// away, never a true border beside the crease.
#[test]
#[ignore]
fn an_open_wedge_keeps_its_free_borders_and_loses_the_knife_edge() {
    use rand::{RngExt, SeedableRng};
    use rand_distr::{Distribution, Normal};
    let (len, w) = (2.0f64, 1.0f64);
    let open = 35f64.to_radians();
    let noise = Normal::new(0.0, 0.002 * (len * len + 4.0 * w * w).sqrt()).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let points: Vec<[f64; 3]> = (0..80_000)
        .map(|k| {
            let (s, t) = (rng.random::<f64>() * len, rng.random::<f64>() * w);
            let p = if k % 2 == 0 {
                [s, t, 0.0]
            } else {
                [s, t * open.cos(), t * open.sin()]
            };
            [
                p[0] + noise.sample(&mut rng),
                p[1] + noise.sample(&mut rng),
                p[2] + noise.sample(&mut rng),
            ]
        })
        .collect();
    let cfg = Config::default();
    let (graph, _) = patchgraph::patch::build(&points, [0.0; 3], &cfg, 0, &Silent).unwrap();
    let sigma = graph.sigma;
    let fs = feature::extract(&graph, &points, &cfg.feature, &cfg.border);
    let border: Vec<[f64; 3]> = fs
        .lines
        .iter()
        .filter(|l| l.kind == LineKind::Border)
        .flat_map(|l| l.points.iter().copied())
        .collect();
    // Away from the ends, the knife edge is the x axis.
    let on_knife = border
        .iter()
        .filter(|p| p[0] > 2.0 * sigma && p[0] < len - 2.0 * sigma)
        .filter(|p| (p[1] * p[1] + p[2] * p[2]).sqrt() < 0.5 * sigma)
        .count();
    // The free long edges: each sheet's far side, sampled every σ.
    let free = |x: f64, e: [f64; 3]| {
        border.iter().any(|p| {
            ((p[0] - x).powi(2) + (p[1] - e[1]).powi(2) + (p[2] - e[2]).powi(2)).sqrt() < sigma
        })
    };
    let stations: Vec<f64> = (1..(len / sigma) as usize)
        .map(|k| k as f64 * sigma)
        .collect();
    let covered = |e: [f64; 3]| {
        stations.iter().filter(|&&x| free(x, e)).count() as f64 / stations.len() as f64
    };
    let (c0, c1) = (
        covered([0.0, w, 0.0]),
        covered([0.0, w * open.cos(), w * open.sin()]),
    );
    eprintln!(
        "open wedge: {} border points, {on_knife} on the knife edge, free edges covered {c0:.2} and {c1:.2}",
        border.len()
    );
    // 141 before the unfolding; 28 with the faces taken from the ball's
    // patches (where crease pairs left gaps); 8 with the pair's own faces
    // carried 2σ along the crease.
    assert!(on_knife <= 20, "{on_knife} border points on the knife edge");
    assert!(c0 > 0.9 && c1 > 0.9, "free edges covered {c0:.2}, {c1:.2}");
}

/// The generated terrain (scene seed 4) at the judge's 0.2 % noise, on the
/// graph at the σ the run refines to for its short creases (5.77 → 4.77):
/// many house edges are still under the 3σ prune length or lie under the
/// 1.5σ pair distance from another (an eave above its wall's foot), and
/// the paper's rules drop them as noise. Kept where their crease points
/// are a clear break ([`feature::ShortLines::KeepStrong`], what the run
/// does at that σ), the lines find more of the true creases and stay as
/// precise (measured: 36 → 71 crease lines, recall 0.627 → 0.922,
/// precision 0.948 → 0.961).
#[test]
#[ignore]
fn terrain_short_creases_that_are_clear_breaks_are_kept_at_the_refined_sigma() {
    let scene = Scene::build(
        SceneKind::Terrain,
        &SceneParams {
            seed: 4,
            ..SceneParams::default()
        },
    )
    .unwrap();
    let points = sample_uniform(&scene, 200_000, 0.002 * scene.diag, 4);
    let cfg = Config::default();
    let built = patchgraph::pipeline::local::build_graph(&points, [0.0; 3], &cfg, &Silent).unwrap();
    assert!(
        built.sigma_refined_from.is_some(),
        "sigma refined for short creases"
    );
    let (pruned, _) = feature::extract_with(
        &built.graph,
        &points,
        &built.cfg.feature,
        &built.cfg.border,
        feature::ShortLines::Prune,
    );
    let (r0, p0) = score(&scene, &pruned, LineKind::Crease, 0.5);
    let (r1, p1) = score(&scene, &built.features, LineKind::Crease, 0.5);
    let count = |fs: &FeatureSet| {
        fs.lines
            .iter()
            .filter(|l| l.kind == LineKind::Crease)
            .count()
    };
    eprintln!(
        "terrain at sigma {:.3}: crease lines {} -> {}, recall {r0:.3} -> {r1:.3}, precision {p0:.3} -> {p1:.3}",
        built.graph.sigma,
        count(&pruned),
        count(&built.features)
    );
    assert!(count(&built.features) > count(&pruned));
    assert!(r1 >= r0 + 0.2, "recall {r0:.3} -> {r1:.3}");
    assert!(p1 >= p0 - 0.03, "precision {p0:.3} -> {p1:.3}");
}
