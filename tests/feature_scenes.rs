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
    let (graph, _) = patchgraph::patch::build(&points, &cfg, seed, &Silent).unwrap();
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

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}
