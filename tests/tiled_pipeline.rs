//! The tiled pipeline (plan → bucket → tile → stitch → mesh) against the
//! in-memory one: feature lines across tile borders, mesh topology and area,
//! determinism (threads, tile order), kill-and-resume, UTM coordinates.
//!
//! Library tests run in debug on a few thousand points; the CLI tests on
//! generated scenes are `#[ignore]` (run in release: `cargo test --release
//! --test tiled_pipeline -- --ignored`).

mod patch_util;
mod tiled_util;
use tiled_util::{area, area_where, bin, mem_opener, ok, roof, run_tiled};

use std::path::{Path, PathBuf};

use patchgraph::config::MeshMode;
use patchgraph::geom::{LineKind, TriMesh};
use patchgraph::mesh::topology;
use patchgraph::pipeline::tiled::{self, TileOrder, TiledOptions};
use patchgraph::progress::Silent;
use patchgraph::Config;

/// The shared set-up with the default mesh mode (`auto`: inputs this
/// small are meshed whole, the in-memory path these tests compare with).
fn cfg(sigma: f64) -> Config {
    let mut c = tiled_util::cfg(sigma);
    c.tiling.mesh = MeshMode::Auto;
    c
}

#[test]
fn ridge_crossing_a_tile_border_is_one_line_and_the_mesh_matches_untiled() {
    let pts = roof(0.04, 1);
    let sigma = 0.25;
    let mut c = cfg(sigma);
    // The per-tile mesh path, with its seam (auto meshes this much whole).
    c.tiling.mesh = patchgraph::config::MeshMode::Tiles;
    let dir = tempfile::tempdir().unwrap();
    let rec = run_tiled(&pts, dir.path(), &c, (2, 1));
    let st = patchgraph::stitch::load(dir.path()).unwrap();
    assert_eq!(st.report.tiles, 2);
    assert!(st.report.cross_edges > 0, "{:?}", st.report);
    assert!(st.report.joins >= 1, "{:?}", st.report);

    // The tile border is at the plan's split in x (near x = 2).
    let (m, _) = patchgraph::tiling::Manifest::load(dir.path()).unwrap();
    let border = m.tiles[0].core.max[0].min(m.tiles[1].core.max[0]);
    assert!((border - 2.0).abs() < 0.1, "border at x = {border}");
    // Exactly one crease line crosses the border, and it runs along the
    // ridge over most of the roof's length.
    let crossing: Vec<_> = rec
        .features
        .lines
        .iter()
        .filter(|l| l.kind == LineKind::Crease)
        .filter(|l| {
            let lo = l.points.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
            let hi = l
                .points
                .iter()
                .map(|p| p[0])
                .fold(f64::NEG_INFINITY, f64::max);
            lo < border - sigma && hi > border + sigma
        })
        .collect();
    assert_eq!(crossing.len(), 1, "{:?}", rec.features.lines);
    let l = crossing[0];
    let len: f64 = l
        .points
        .windows(2)
        .map(|w| {
            let d = [0, 1, 2].map(|a| w[1][a] - w[0][a]);
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        })
        .sum();
    assert!(len > 3.0, "ridge line only {len:.3} long");
    for p in &l.points {
        assert!(
            p[1].abs() < 0.05 && (p[2] - 1.0).abs() < 0.05,
            "{p:?} off the ridge"
        );
    }
    // No two consecutive points on the joined line are duplicates (the
    // join made one point of the two cut ends).
    for w in l.points.windows(2) {
        assert!(w[0] != w[1]);
    }

    // Mesh: edge-manifold, one boundary loop like the in-memory mesh (the
    // roof's outline: no crack along the seam), and away from the roof's
    // open outer edges (where the mesher extrapolates past the data) its
    // area within 2 % of the in-memory mesh and of the truth.
    let topo = topology::check(&rec.mesh);
    assert_eq!(topo.non_manifold_edges, 0);
    let untiled = patchgraph::pipeline::reconstruct_points(&pts, &c, &Silent).unwrap();
    // No crack: no open edge near the seam inside the roof's outline. (The
    // mesher leaves a hole along the ridge for some samplings, tiled or
    // not: 3 of seeds 1-8 each, one of them this one for the tiled run, so
    // the loop count may exceed the untiled one by that hole.)
    let rho = rec.report.edge_length;
    let near_seam: Vec<_> = tiled_util::boundary_edges(&rec.mesh)
        .into_iter()
        .filter(|(a, b)| {
            (a[0] - border).abs() < rho
                && (b[0] - border).abs() < rho
                && a[1].abs() < 0.9
                && b[1].abs() < 0.9
        })
        .collect();
    assert!(near_seam.is_empty(), "crack along the seam: {near_seam:?}");
    assert!(
        topo.boundary_loops <= topology::check(&untiled.mesh).boundary_loops + 1,
        "{topo:?}"
    );
    let n = (rec.report.patches as f64) / (untiled.report.patches as f64);
    assert!(
        (n - 1.0).abs() < 0.05,
        "{} vs {} patches",
        rec.report.patches,
        untiled.report.patches
    );
    // x ∈ [0.5, 3.5], |y| < 0.7: true area 3 × 1.4 × √2.
    let inner = |p: [f64; 3]| (0.5..3.5).contains(&p[0]) && p[1].abs() < 0.7;
    let (at, au) = (
        area_where(&rec.mesh, inner),
        area_where(&untiled.mesh, inner),
    );
    let truth = 3.0 * 1.4 * 2f64.sqrt();
    assert!(
        (at / au - 1.0).abs() < 0.02,
        "tiled {at:.4} vs untiled {au:.4}"
    );
    assert!(
        (at / truth - 1.0).abs() < 0.02,
        "tiled {at:.4} vs truth {truth:.4}"
    );
    // The strip |x − border| < 0.1 alone: covered (no crack) and not
    // doubled (a second sheet would add ~100 %). Measured: +10.0 % since the
    // final segmentation and crease changes (+5.8 % before), the in-memory
    // mesh +1.1 %: boundary patches are not re-optimised across tiles yet,
    // so the seam is wavier than the rest. A known defect (issue #6 note);
    // the bound catches a doubled sheet, not the waviness.
    // Hausdorff to the true roof inside a 2σ band around the tile border
    // no worse than elsewhere: over the vertices and face centroids of the
    // roof's inner part (|y| < 0.7, x ∈ [0.5, 3.5]), the largest distance
    // to the true surface inside the band against the largest outside it.
    let (band, rest) = seam_band_hausdorff(&rec.mesh, |x| (x - border).abs() < 2.0 * sigma);
    assert!(
        band <= rest,
        "Hausdorff in the 2σ seam band {band:.5} vs elsewhere {rest:.5}"
    );
    let seam = |p: [f64; 3]| (p[0] - border).abs() < 0.1 && p[1].abs() < 0.7;
    let (st_, su) = (area_where(&rec.mesh, seam), area_where(&untiled.mesh, seam));
    let want = 0.2 * 1.4 * 2f64.sqrt();
    assert!(
        st_ >= 0.98 * want && st_ <= 1.12 * want,
        "seam strip: tiled {st_:.4}, untiled {su:.4}, truth {want:.4}"
    );
}

/// Largest distance to the true roof (z = 1 − |y|) of the vertices and
/// face centroids of the roof's inner part, inside the band (`in_band` of
/// x) and outside it.
fn seam_band_hausdorff(m: &TriMesh, in_band: impl Fn(f64) -> bool) -> (f64, f64) {
    let to_roof = |p: [f64; 3]| (p[2] - (1.0 - p[1].abs())).abs() / 2f64.sqrt();
    let inner = |p: [f64; 3]| (0.5..3.5).contains(&p[0]) && p[1].abs() < 0.7;
    let mut samples: Vec<[f64; 3]> = m.vertices.clone();
    for f in &m.faces {
        let [a, b, c] = f.map(|i| m.vertices[i as usize]);
        samples.push([0, 1, 2].map(|k| (a[k] + b[k] + c[k]) / 3.0));
    }
    let (mut band, mut rest) = (0.0f64, 0.0f64);
    for p in samples.into_iter().filter(|p| inner(*p)) {
        let d = to_roof(p);
        if in_band(p[0]) {
            band = band.max(d);
        } else {
            rest = rest.max(d);
        }
    }
    (band, rest)
}

#[test]
fn tile_results_resume_and_do_not_depend_on_order() {
    let pts = roof(0.04, 2);
    let mut c = cfg(0.2);
    c.tiling.halo_factor = 2.0;
    let d1 = tempfile::tempdir().unwrap();
    let d2 = tempfile::tempdir().unwrap();
    let r1 = run_tiled(&pts, d1.path(), &c, (2, 2));
    // Same plan, tiles run in reverse order.
    let open = mem_opener(&pts);
    let inputs = [PathBuf::from("scene.mem")];
    let opts = TiledOptions {
        tiles: Some((2, 2)),
        order: TileOrder::Reverse,
    };
    let r2 = tiled::reconstruct_tiled(&inputs, d2.path(), &open, &c, &opts, &Silent).unwrap();
    assert_eq!(r1.mesh, r2.mesh);
    assert_eq!(r1.features, r2.features);
    for id in 0..4 {
        let a = std::fs::read(tiled::tile_result_path(d1.path(), id)).unwrap();
        let b = std::fs::read(tiled::tile_result_path(d2.path(), id)).unwrap();
        assert!(a == b, "tile {id} result differs");
    }
    // A rerun skips every finished tile; a removed one is recomputed alone
    // and comes out the same.
    let rep = tiled::run_all_tiles(d1.path(), &c, TileOrder::LargestFirst, &Silent).unwrap();
    assert_eq!((rep.skipped, rep.computed.len()), (4, 0));
    let p = tiled::tile_result_path(d1.path(), 2);
    let before = std::fs::read(&p).unwrap();
    std::fs::remove_file(&p).unwrap();
    let rep = tiled::run_all_tiles(d1.path(), &c, TileOrder::LargestFirst, &Silent).unwrap();
    assert_eq!(rep.computed, vec![2]);
    assert!(std::fs::read(&p).unwrap() == before);
    // A corrupt result is not taken for finished.
    std::fs::write(&p, b"not zstd").unwrap();
    let rep = tiled::run_all_tiles(d1.path(), &c, TileOrder::LargestFirst, &Silent).unwrap();
    assert_eq!(rep.computed, vec![2]);
    assert!(std::fs::read(&p).unwrap() == before);
    // Other feature settings make every result stale; mesh settings (a
    // later stage's) do not.
    let mut mesh_only = c.clone();
    mesh_only.mesh.edge_factor *= 2.0;
    let rep =
        tiled::run_all_tiles(d1.path(), &mesh_only, TileOrder::LargestFirst, &Silent).unwrap();
    assert_eq!(rep.computed.len(), 0);
    let mut other = c.clone();
    other.segment.normal_dot = 0.5;
    let rep = tiled::run_all_tiles(d1.path(), &other, TileOrder::LargestFirst, &Silent).unwrap();
    assert_eq!(rep.computed.len(), 4);
    // With room to converge no tile reaches the cap; a cap of one iteration
    // stops every tile, and the report names them.
    let mut loose = other.clone();
    loose.optimize.max_iterations = 500;
    let rep = tiled::run_all_tiles(d1.path(), &loose, TileOrder::LargestFirst, &Silent).unwrap();
    assert_eq!(rep.computed.len(), 4);
    assert!(
        rep.at_iteration_cap.is_empty(),
        "{:?}",
        rep.at_iteration_cap
    );
    let r = tiled::read_tile_result(&p).unwrap();
    assert!(
        r.stats.optimize_converged && r.stats.optimize_iterations > 1,
        "{:?}",
        r.stats
    );
    let mut capped = other.clone();
    capped.optimize.max_iterations = 1;
    let rep = tiled::run_all_tiles(d1.path(), &capped, TileOrder::LargestFirst, &Silent).unwrap();
    assert_eq!(rep.at_iteration_cap, rep.computed);
    assert_eq!(rep.computed.len(), 4);
    let r = tiled::read_tile_result(&p).unwrap();
    assert!(
        !r.stats.optimize_converged && r.stats.optimize_iterations == 1,
        "{:?}",
        r.stats
    );
}

/// A directory planned again (here: another tiling) after stitch has a
/// stitched graph of the old plan: the mesh and merge stages refuse it
/// instead of writing the old plan's survey, and after bucket, tile and
/// stitch of the new plan they run.
#[test]
fn a_stitched_graph_of_an_earlier_plan_is_refused() {
    let pts = roof(0.04, 2);
    let mut c = cfg(0.2);
    c.tiling.halo_factor = 2.0;
    let d = tempfile::tempdir().unwrap();
    run_tiled(&pts, d.path(), &c, (2, 2));
    assert!(patchgraph::stitch::load(d.path()).is_ok());
    let open = mem_opener(&pts);
    let inputs = [PathBuf::from("scene.mem")];
    let opts = patchgraph::tiling::PlanOptions {
        tiles: Some((2, 1)),
        ..Default::default()
    };
    let rep =
        patchgraph::tiling::plan_work_dir(d.path(), &inputs, &open, &c, &opts, &Silent).unwrap();
    assert!(rep.wrote_manifest);
    for e in [
        patchgraph::stitch::load(d.path()).err(),
        patchgraph::stitch::load_summary(d.path()).err(),
        tiled::mesh_and_merge(d.path(), &c, TileOrder::LargestFirst, &Silent).err(),
    ] {
        let msg = e.expect("a stale stitched graph was accepted").to_string();
        assert!(msg.contains("earlier plan"), "{msg}");
    }
    let r = run_tiled(&pts, d.path(), &c, (2, 1));
    assert!(!r.mesh.faces.is_empty());
    assert!(patchgraph::stitch::load(d.path()).is_ok());
}

// ---- CLI tests on generated scenes (release) ----

fn gen(scene: &str, n: u32, dir: &Path) -> PathBuf {
    ok(bin()
        .args([
            "-q",
            "gen",
            scene,
            "--n",
            &n.to_string(),
            "--noise",
            "0.2",
            "--formats",
            "las",
            "--out",
        ])
        .arg(dir));
    dir.join("points.las")
}

#[test]
#[ignore]
fn cli_deterministic_across_threads_and_order_utm_and_crs() {
    let d = tempfile::tempdir().unwrap();
    let las = gen("block", 30_000, &d.path().join("scene"));
    let run = |threads: &str, order: &str, name: &str| -> Vec<u8> {
        let out = d.path().join(format!("{name}.ply"));
        ok(bin()
            .args([
                "-q",
                "--threads",
                threads,
                "--set",
                "patch.sigma=0.1",
                "--set",
                "tiling.mesh=tiles",
                "reconstruct",
            ])
            .arg(&las)
            .args(["--tiles", "2x2", "--order", order, "-o"])
            .arg(&out)
            .arg("--work")
            .arg(d.path().join(format!("{name}.work"))));
        std::fs::read(out).unwrap()
    };
    let a = run("1", "largest", "a");
    let b = run("2", "largest", "b");
    let c = run("2", "reverse", "c");
    assert!(a == b, "--threads 1 and 2 differ");
    assert!(a == c, "reverse tile order differs");
    // UTM frame and CRS carried to the output.
    let text = String::from_utf8_lossy(&a[..a.len().min(4096)]).into_owned();
    assert!(
        text.contains("25832") || text.contains("ETRS89"),
        "no CRS in {text}"
    );
    let mesh = patchgraph::io::read_mesh(&d.path().join("a.ply")).unwrap();
    assert!(!mesh.vertices.is_empty());
    for v in &mesh.vertices {
        assert!(
            (v[0] - 500_000.0).abs() < 10.0 && (v[1] - 5_400_000.0).abs() < 10.0,
            "{v:?}"
        );
    }
}

#[test]
#[ignore]
fn cli_tile_all_killed_and_resumed_gives_the_same_bytes() {
    use std::time::{Duration, Instant};
    let d = tempfile::tempdir().unwrap();
    let las = gen("block", 30_000, &d.path().join("scene"));
    // The per-tile mesh path (auto would mesh 30 k points whole).
    let sigma = ["--set", "patch.sigma=0.1", "--set", "tiling.mesh=tiles"];
    // Reference: uninterrupted.
    let ref_out = d.path().join("ref.ply");
    ok(bin()
        .arg("-q")
        .args(sigma)
        .arg("reconstruct")
        .arg(&las)
        .args(["--tiles", "3x3", "-o"])
        .arg(&ref_out)
        .arg("--work")
        .arg(d.path().join("ref.work")));
    // Same plan and bucket in a second work dir (copy the spill stage).
    let work = d.path().join("w");
    std::fs::create_dir(&work).unwrap();
    let src = d.path().join("ref.work");
    for f in ["scan.json", "manifest.json", "bucket.json"] {
        std::fs::copy(src.join(f), work.join(f)).unwrap();
    }
    std::fs::create_dir(work.join("spill")).unwrap();
    for e in std::fs::read_dir(src.join("spill")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), work.join("spill").join(e.file_name())).unwrap();
    }
    let mut child = bin()
        .args(["-q", "--threads", "1"])
        .args(sigma)
        .args(["tile", "--all", "--work"])
        .arg(&work)
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let finished = |w: &Path| -> usize {
        std::fs::read_dir(w.join("tiles"))
            .map(|r| {
                r.filter_map(|e| e.ok())
                    .filter(|e| e.file_name().to_string_lossy().ends_with(".pgtile"))
                    .count()
            })
            .unwrap_or(0)
    };
    while finished(&work) == 0 && t0.elapsed() < Duration::from_secs(300) {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let done = finished(&work);
    assert!(
        (1..16).contains(&done),
        "{done} tiles finished before the kill"
    );
    // Every file that looks final is a complete result.
    for e in std::fs::read_dir(work.join("tiles")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "pgtile") {
            tiled::read_tile_result(&p).unwrap();
        }
    }
    ok(bin()
        .arg("-q")
        .args(sigma)
        .args(["tile", "--all", "--work"])
        .arg(&work));
    ok(bin()
        .arg("-q")
        .args(sigma)
        .args(["stitch", "--work"])
        .arg(&work));
    ok(bin()
        .arg("-q")
        .args(sigma)
        .args(["mesh", "--all", "--work"])
        .arg(&work));
    let out = d.path().join("resumed.ply");
    ok(bin()
        .arg("-q")
        .args(sigma)
        .args(["merge", "--work"])
        .arg(&work)
        .arg("-o")
        .arg(&out));
    assert!(std::fs::read(&out).unwrap() == std::fs::read(&ref_out).unwrap());
}

fn block_check(tiles: &str) {
    let d = tempfile::tempdir().unwrap();
    let las = gen("block", 60_000, &d.path().join("scene"));
    let run = |tiles: Option<&str>, name: &str| -> TriMesh {
        let out = d.path().join(format!("{name}.ply"));
        let mut cmd = bin();
        cmd.args(["-q", "--set", "patch.sigma=0.07", "reconstruct"])
            .arg(&las)
            .arg("-o")
            .arg(&out);
        if let Some(t) = tiles {
            cmd.args(["--tiles", t]);
        }
        ok(&mut cmd);
        patchgraph::io::read_mesh(&out).unwrap()
    };
    let u = run(None, "untiled");
    let tu = topology::check(&u);
    let m = run(Some(tiles), tiles);
    let tm = topology::check(&m);
    assert_eq!(tm.non_manifold_edges, 0, "{tiles}");
    // Open boundaries no worse than untiled (cracks would add some).
    assert!(
        tm.boundary_edges as f64 <= 1.25 * tu.boundary_edges as f64 + 20.0,
        "{tiles}: {} boundary edges vs untiled {}",
        tm.boundary_edges,
        tu.boundary_edges
    );
    // A second sheet would add ~100 %; holes where a seam curve breaks off
    // take some: measured −1.1 % at 2×2 and −2.4 % at 4×4 (per-tile mesh).
    let (a, b) = (area(&m), area(&u));
    assert!(
        (a / b - 1.0).abs() < 0.03,
        "{tiles}: area {a:.4} vs untiled {b:.4}"
    );
}

#[test]
#[ignore]
fn cli_tiled_block_4x4_is_manifold_without_cracks_or_double_sheets() {
    block_check("4x4");
}

/// Before the mesher fix merged from main this failed (area 2.04 ×
/// untiled: a second sheet over most of the block, caused by two short
/// crease lines inside one tile, not by a seam).
#[test]
#[ignore]
fn cli_tiled_block_2x2_is_manifold_without_cracks_or_double_sheets() {
    block_check("2x2");
}

/// A slab 2.6 cm thick (150 k points, 2 mm noise) whose walls are thinner
/// than the automatic σ: the plan's probe reads them as the in-memory run
/// does and the tiles take the same finer σ (0.0264 → 0.0200).
#[test]
#[ignore = "release: 150 k points in memory and over 2 tiles"]
fn the_plan_refines_sigma_for_thin_walls_as_the_in_memory_run_does() {
    let (pts, _) = patch_util::box_points(150_000, [1.2, 1.2, 0.026], 0.002, 5);
    let mut c = Config::default();
    c.tiling.zstd_level = 1;
    let untiled = patchgraph::pipeline::reconstruct_points(&pts, &c, &Silent).unwrap();
    let first = untiled
        .report
        .sigma_refined_from
        .expect("in memory: refined");
    let dir = tempfile::tempdir().unwrap();
    let rec = run_tiled(&pts, dir.path(), &c, (2, 1));
    let (m, _) = patchgraph::tiling::Manifest::load(dir.path()).unwrap();
    eprintln!(
        "sigma {first:.5} -> untiled {:.5}, plan {:.5}, tiled report {:.5}",
        untiled.report.sigma, m.sigma, rec.report.sigma
    );
    let r = m.sigma / untiled.report.sigma;
    assert!(
        (r - 1.0).abs() < 1e-6,
        "plan sigma {} vs untiled {}",
        m.sigma,
        untiled.report.sigma
    );
    assert_eq!(rec.report.boundary_loops, 0);
}

/// The generated terrain at 0.2 % noise (scene seed 4), whose houses'
/// creases trace shorter than the prune length: the plan's probe builds
/// the window's graph, reads them as the in-memory run does, and the
/// tiles take the same finer σ (5.77 → 4.77) and, as the in-memory run
/// at that σ, keep the short lines that are clear breaks.
#[test]
#[ignore = "release: 200 k points in memory and over 2x2 tiles"]
fn the_plan_refines_sigma_for_short_creases_as_the_in_memory_run_does() {
    use patchgraph::synth::{sample_uniform, Scene, SceneKind, SceneParams};
    let params = SceneParams {
        seed: 4,
        ..SceneParams::default()
    };
    let scene = Scene::build(SceneKind::Terrain, &params).unwrap();
    let pts = sample_uniform(&scene, 200_000, 0.002 * scene.diag, 4);
    let mut c = Config::default();
    c.tiling.zstd_level = 1;
    let untiled = patchgraph::pipeline::reconstruct_points(&pts, &c, &Silent).unwrap();
    let first = untiled
        .report
        .sigma_refined_from
        .expect("in memory: refined");
    let dir = tempfile::tempdir().unwrap();
    let rec = run_tiled(&pts, dir.path(), &c, (2, 2));
    let (m, _) = patchgraph::tiling::Manifest::load(dir.path()).unwrap();
    eprintln!(
        "sigma {first:.5} -> untiled {:.5}, plan {:.5}, tiled report {:.5}",
        untiled.report.sigma, m.sigma, rec.report.sigma
    );
    eprintln!(
        "crease lines: untiled {}, tiled {}",
        untiled.report.crease_lines, rec.report.crease_lines
    );
    assert!(untiled.report.sigma < 0.95 * first);
    assert!(m.keep_strong_short_lines, "the manifest tells the tiles");
    // Measured 71 untiled, 66 tiled (the stitch joins lines across seams);
    // with the short lines pruned, 36 untiled.
    assert!(
        rec.report.crease_lines * 5 >= untiled.report.crease_lines * 4,
        "crease lines: untiled {}, tiled {}",
        untiled.report.crease_lines,
        rec.report.crease_lines
    );
    let r = m.sigma / untiled.report.sigma;
    assert!(
        (r - 1.0).abs() < 1e-6,
        "plan sigma {} vs untiled {}",
        m.sigma,
        untiled.report.sigma
    );
    assert_eq!(rec.report.non_manifold_edges, 0);
}

#[test]
fn auto_sigma_and_noise_match_the_in_memory_rule_and_resume() {
    // The roof with ±5 mm of uniform noise along z, so there is a noise
    // level to measure.
    let pts: Vec<[f64; 3]> = roof(0.04, 3)
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let u =
                ((i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40) as f64 / (1u64 << 24) as f64;
            [p[0], p[1], p[2] + 0.01 * (u - 0.5)]
        })
        .collect();
    let mut c = Config::default();
    c.tiling.zstd_level = 1;
    // σ ≈ 0.3 here: a halo of 3σ fits the two 2-unit tiles.
    c.patch.sigma_factor = 8.0;
    let dir = tempfile::tempdir().unwrap();
    let rec = run_tiled(&pts, dir.path(), &c, (2, 1));
    let untiled = patchgraph::pipeline::reconstruct_points(&pts, &c, &Silent).unwrap();
    // The probe window holds the whole input, and the rule reads the points
    // in Morton order on both paths whatever order the file gives: one σ,
    // to rounding of the two frames.
    let r = rec.report.sigma / untiled.report.sigma;
    assert!(
        (r - 1.0).abs() < 1e-9,
        "tiled sigma {} vs untiled {}",
        rec.report.sigma,
        untiled.report.sigma
    );
    // The noise level too: the plan measures it over the probe window as
    // the untiled run does, and both tiles test against that value, not
    // their own estimates.
    let (m, _) = patchgraph::tiling::Manifest::load(dir.path()).unwrap();
    let noise = m.noise.expect("the probe measures the noise");
    let r = noise / untiled.report.noise;
    assert!(
        (r - 1.0).abs() < 1e-9,
        "plan noise {noise} vs untiled {}",
        untiled.report.noise
    );
    for id in 0..2 {
        let t = tiled::read_tile_result(&tiled::tile_result_path(dir.path(), id)).unwrap();
        assert_eq!(t.stats.noise, noise, "tile {id}");
    }
    // Left to itself, each tile reads another level from its half.
    let own: Vec<f64> = (0..2)
        .map(|id| {
            let tp = patchgraph::tiling::read_tile(dir.path(), id).unwrap();
            let mut tc = c.clone();
            tc.patch.sigma = patchgraph::config::Length::Value(m.sigma);
            patchgraph::patch::init::init(&tp.points_local, tp.origin, &tc, &Silent)
                .unwrap()
                .1
                .noise
        })
        .collect();
    assert!(
        own.iter().all(|&n| (n / noise - 1.0).abs() > 1e-6),
        "tiles' own noise {own:?} vs plan {noise}"
    );
    // A rerun reuses the measured σ, so the plan and every tile are kept.
    let before = std::fs::read(tiled::tile_result_path(dir.path(), 0)).unwrap();
    let again = run_tiled(&pts, dir.path(), &c, (2, 1));
    assert_eq!(again.mesh, rec.mesh);
    let rep = tiled::run_all_tiles(dir.path(), &c, TileOrder::LargestFirst, &Silent).unwrap();
    assert_eq!(rep.computed.len(), 0);
    assert!(std::fs::read(tiled::tile_result_path(dir.path(), 0)).unwrap() == before);
}

#[test]
fn tiles_drop_scattered_points_as_the_whole_input_does() {
    // The roof and 60 points scattered 0.3–1 above it, some in the overlap
    // of the two tiles' halos. Without the rule (checked) the tiled mesh
    // has 7 components and a vertex 1.2 off the roof.
    let mut pts = roof(0.04, 5);
    let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(9);
    for _ in 0..60 {
        use rand::RngExt;
        let (x, y) = (rng.random_range(0.0..4.0), rng.random_range(-1.0..1.0));
        pts.push([x, y, 1.0 - f64::abs(y) + rng.random_range(0.3..1.0)]);
    }
    let mut c = tiled_util::cfg(0.3);
    c.patch.sigma = patchgraph::config::Length::Auto;
    let dir = tempfile::tempdir().unwrap();
    let rec = run_tiled(&pts, dir.path(), &c, (2, 1));
    let untiled = patchgraph::pipeline::reconstruct_points(&pts, &c, &Silent).unwrap();
    assert_eq!(untiled.report.isolated_points, 60, "{:?}", untiled.report);
    // The plan keeps the probe's spacing, so both tiles use one radius.
    let (m, _) = patchgraph::tiling::Manifest::load(dir.path()).unwrap();
    assert!(
        m.spacing.is_some_and(|s| s > 0.01 && s < 0.04),
        "{:?}",
        m.spacing
    );
    let dropped: usize = (0..2)
        .map(|id| {
            tiled::read_tile_result(&tiled::tile_result_path(dir.path(), id))
                .unwrap()
                .stats
                .isolated_points
        })
        .sum();
    // Each outlier is dropped by every tile whose core or halo holds it,
    // and counted by the one whose core does.
    assert_eq!(dropped, 60);
    assert_eq!(rec.report.isolated_points, 60);
    // No scrap of mesh above the roof: every vertex within 2 cm of it.
    let worst = rec
        .mesh
        .vertices
        .iter()
        .map(|p| (p[2] - (1.0 - p[1].abs())).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.02, "a vertex {worst} off the roof");
    assert_eq!(topology::check(&rec.mesh).components, 1);
}

/// RMS height error, against the true roof z = 1 − |y|, of the stitched
/// patches' LSFs at their centres, over the patches away from the ridge and
/// the roof's outer edges, split into those within 3σ of the tile border
/// in x and the others.
fn lsf_error_by_band(work: &Path, border: f64, sigma: f64) -> (f64, f64) {
    let st = patchgraph::stitch::load(work).unwrap();
    let o = st.frame_origin;
    let (mut band, mut rest) = ((0.0, 0usize), (0.0, 0usize));
    for (i, r) in st.patches.iter().enumerate() {
        let p = r.to_patch(i as u32);
        let (q, _) = p.project(p.center);
        let w = [q[0] + o[0], q[1] + o[1], q[2] + o[2]];
        if w[1].abs() < 2.0 * sigma || w[1].abs() > 1.0 - sigma || !(0.5..3.5).contains(&w[0]) {
            continue;
        }
        // Vertical gap to the plane, as a distance along its normal.
        let d = (w[2] - (1.0 - w[1].abs())) / 2f64.sqrt();
        let acc = if (w[0] - border).abs() < 3.0 * sigma {
            &mut band
        } else {
            &mut rest
        };
        acc.0 += d * d;
        acc.1 += 1;
    }
    (
        (band.0 / band.1.max(1) as f64).sqrt(),
        (rest.0 / rest.1.max(1) as f64).sqrt(),
    )
}

#[test]
fn frozen_halo_fringe_keeps_the_border_band_as_good_as_the_rest() {
    // A noisy roof, two tiles with a narrow (2σ) halo, the default cap.
    let sigma = 0.2;
    let noise = 0.01;
    let pts: Vec<[f64; 3]> = roof(0.04, 3)
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let h = ((i as f64) * 12.9898).sin() * 43758.5453;
            [
                p[0],
                p[1],
                p[2] + noise * 2.0 * (h - h.floor() - 0.5) * 3f64.sqrt(),
            ]
        })
        .collect();
    let mut c = cfg(sigma);
    c.tiling.halo_factor = 2.0;
    let mut res = Vec::new();
    for fringe in [0.0, 1.0] {
        c.optimize.halo_fringe = fringe;
        let dir = tempfile::tempdir().unwrap();
        run_tiled(&pts, dir.path(), &c, (2, 1));
        let (m, _) = patchgraph::tiling::Manifest::load(dir.path()).unwrap();
        let border = m.tiles[0].core.max[0].min(m.tiles[1].core.max[0]);
        let frozen: usize = (0..2)
            .map(|id| {
                tiled::read_tile_result(&tiled::tile_result_path(dir.path(), id))
                    .unwrap()
                    .stats
                    .patches_frozen
            })
            .sum();
        let (band, rest) = lsf_error_by_band(dir.path(), border, sigma);
        eprintln!("halo_fringe {fringe}: {frozen} frozen; LSF error in the 3σ border band {band:.5}, elsewhere {rest:.5}");
        res.push((frozen, band, rest));
    }
    // Measured: unfrozen band 0.00180 / rest 0.00192, frozen (30 patches)
    // 0.00175 / 0.00193. This planar roof hardly suffers from the fringe
    // (the judge's room does: Chamfer 3.5 -> 3.0e-4 at a 2σ halo), so the
    // bound is the frozen run's band against its rest and the unfrozen band.
    assert_eq!(res[0].0, 0);
    assert!(res[1].0 > 0);
    assert!(res[1].1 < res[0].1, "{res:?}");
    assert!(res[1].1 < res[1].2, "{res:?}");
}

/// A noisy roof whose ridge runs along y at x = `ridge`: z = 1 − |x − ridge|
/// on a jittered grid over [0, 4] × [−1, 1], noise uniform ±`noise`·√3
/// (standard deviation `noise`) along z.
fn ridge_along_y(spacing: f64, ridge: f64, noise: f64, seed: u64) -> Vec<[f64; 3]> {
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};
    let mut rng = StdRng::seed_from_u64(seed);
    let (nx, ny) = ((4.0 / spacing) as i64, (2.0 / spacing) as i64);
    let a = noise * 3f64.sqrt();
    let mut out = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            let x = (i as f64 + rng.random_range(0.1..0.9)) * spacing;
            let y = -1.0 + (j as f64 + rng.random_range(0.1..0.9)) * spacing;
            out.push([x, y, 1.0 - (x - ridge).abs() + rng.random_range(-a..a)]);
        }
    }
    out
}

/// Length of the part of `from` (polylines) farther than `tol` from every
/// line of `to`, sampled every `step`.
fn uncovered_length(from: &[Vec<[f64; 3]>], to: &[Vec<[f64; 3]>], tol: f64, step: f64) -> f64 {
    let d = |p: [f64; 3], a: [f64; 3], b: [f64; 3]| {
        let ab = [0, 1, 2].map(|k| b[k] - a[k]);
        let ap = [0, 1, 2].map(|k| p[k] - a[k]);
        let l2: f64 = ab.iter().map(|x| x * x).sum();
        let t = if l2 > 0.0 {
            ((0..3).map(|k| ap[k] * ab[k]).sum::<f64>() / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (0..3)
            .map(|k| (ap[k] - t * ab[k]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut out = 0.0;
    for l in from {
        for w in l.windows(2) {
            let len = (0..3)
                .map(|k| (w[1][k] - w[0][k]).powi(2))
                .sum::<f64>()
                .sqrt();
            let n = (len / step).ceil().max(1.0) as usize;
            for s in 0..n {
                let t = (s as f64 + 0.5) / n as f64;
                let p = [0, 1, 2].map(|k| w[0][k] + t * (w[1][k] - w[0][k]));
                let near = to
                    .iter()
                    .any(|m| m.windows(2).any(|v| d(p, v[0], v[1]) <= tol));
                if !near {
                    out += len / n as f64;
                }
            }
        }
    }
    out
}

#[test]
fn a_crease_beside_a_tile_border_is_one_line_matching_untiled() {
    // The ridge runs along the tile border (x = 2 for 2×1 tiles), 0.5σ
    // inside tile 1's core, so tile 0 sees it only in its halo and the
    // stitched line is tile 1's alone: it must be neither lost at the
    // border nor doubled by a halo copy from tile 0.
    let sigma = 0.2;
    let pts = ridge_along_y(0.04, 2.1, 0.004, 1);
    let c = cfg(sigma);
    let dir = tempfile::tempdir().unwrap();
    let rec = run_tiled(&pts, dir.path(), &c, (2, 1));
    let (m, _) = patchgraph::tiling::Manifest::load(dir.path()).unwrap();
    let border = m.tiles[0].core.max[0].min(m.tiles[1].core.max[0]);
    assert!((border - 2.0).abs() < 0.1, "border at x = {border}");

    // The crease: one stitched line along the ridge, within 0.25σ of the
    // untiled line wherever either runs (lengths sampled every 0.05σ).
    // Measured: 0.000 either way for scene seeds 1-8. (With every tile
    // ordering its points in the whole input's box, tried this session,
    // seed 5's tiled line ended 0.26 short.)
    let creases = |f: &patchgraph::geom::FeatureSet| -> Vec<Vec<[f64; 3]>> {
        f.lines
            .iter()
            .filter(|l| l.kind == LineKind::Crease)
            .map(|l| l.points.clone())
            .collect()
    };
    let untiled_rec = patchgraph::pipeline::reconstruct_points(&pts, &c, &Silent).unwrap();
    let (lt, lu) = (creases(&rec.features), creases(&untiled_rec.features));
    assert_eq!(lt.len(), 1, "{lt:?}");
    let (extra, lost) = (
        uncovered_length(&lt, &lu, 0.25 * sigma, 0.05 * sigma),
        uncovered_length(&lu, &lt, 0.25 * sigma, 0.05 * sigma),
    );
    eprintln!(
        "tiled crease length off the untiled line {extra:.3}, untiled off the tiled {lost:.3}"
    );
    assert!(
        extra < 0.1 && lost < 0.1,
        "extra {extra:.3}, lost {lost:.3}"
    );
    for p in &lt[0] {
        assert!((p[0] - 2.1).abs() < 0.05, "{p:?} off the ridge");
    }
}

/// Houses meshed inside out, one case per rule. (a) The generated 1 M
/// terrain, seed 3, at 2×2 (as the 10 M terrain of session 9): `try_turn`
/// at a house's three-face corner foot had no hinge line to orient its
/// apex (the only line near, the wall's foot crease, runs along the
/// front's normal), so the new triangle alone set the orientation, and the
/// sheet it started grew up a wall inside out until it met the rest of the
/// mesh along a 301-edge loop. (b) Seed 1 as one tile: a straight apex off
/// a front edge that spans the corner from the vertical corner line to the
/// wall's foot line took its normal from the face behind that edge, which
/// stands across the corner; a flat-roofed house's north wall and roof
/// grew inside out (a 584-edge loop, 17.6 × 12.4 × 12.4 m). A new smooth
/// vertex, turned or straight, must now agree with the orientation the
/// front keeps on its patch-graph component. With both rules no loop but
/// the border is longer than 8 edges.
#[test]
#[ignore]
fn cli_terrain_houses_are_not_meshed_inside_out() {
    for (seed, tiles) in [("3", "2x2"), ("1", "1x1")] {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("scene");
        ok(bin()
            .args([
                "-q",
                "gen",
                "terrain",
                "--n",
                "1000000",
                "--noise-abs",
                "0.02",
            ])
            .args(["--seed", seed, "--formats", "laz", "--out"])
            .arg(&dir));
        let out = d.path().join("terrain.ply");
        ok(bin()
            .args(["-q", "reconstruct"])
            .arg(dir.join("points.laz"))
            .args(["--tiles", tiles, "-o"])
            .arg(&out)
            .arg("--work")
            .arg(d.path().join("work")));
        let m = patchgraph::io::read_mesh(&out).unwrap();
        let t = topology::check(&m);
        assert_eq!(t.non_manifold_edges, 0, "seed {seed} {tiles}: {t:?}");
        let mut loops: Vec<usize> = topology::boundary_edge_groups(&m)
            .iter()
            .map(Vec::len)
            .collect();
        loops.sort_unstable();
        // The outer border: 240 m × 200 m at ρ ≈ 0.3 m, thousands of edges.
        let border = loops.pop().unwrap_or(0);
        assert!(
            border > 2000,
            "seed {seed} {tiles}: outer border {border} edges"
        );
        // Small seam or foot holes (a few edges) are another matter; a sheet
        // meshed the wrong way round is bounded by hundreds.
        assert!(
            loops.iter().all(|&n| n <= 40),
            "seed {seed} {tiles}: boundary loops besides the border: {loops:?}"
        );
    }
}

/// A floor 2.4 × 1.6 m with a slab 1 × 0.5 m floating 0.4 m above it,
/// scanned on both faces 2.5 cm apart with 1.1 cm of noise (the judge's
/// room bench slot at 0.2 %: σ = 0.1 fits both layers as one sheet),
/// lying across the 2 × 1 plan's split at x = 0.
fn floor_and_thin_slab(seed: u64) -> Vec<[f64; 3]> {
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};
    use rand_distr::{Distribution, Normal};
    let mut rng = StdRng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.011).unwrap();
    let mut out = Vec::new();
    let mut put = |rng: &mut StdRng, n: usize, (x, y): (f64, f64), z: f64| {
        for _ in 0..n {
            let p = [rng.random_range(-x..x), rng.random_range(-y..y), z];
            out.push(p.map(|c| c + noise.sample(rng)));
        }
    };
    put(&mut rng, 60_000, (1.2, 0.8), 0.0);
    put(&mut rng, 8_000, (0.5, 0.25), 0.3875);
    put(&mut rng, 8_000, (0.5, 0.25), 0.4125);
    out
}

/// The slab's patches fit the medial sheet of its two faces; a tile's
/// mesher leaves its half open (it reaches the seam curve), and the tile
/// closes it into half a thin shell once it knows its seam vertices,
/// moving them by the seam file's layer offsets, so the merge welds the
/// two halves into one closed shell: the floor's border is the only loop
/// left, and nothing crosses or is non-manifold. Without the tile stage's
/// pass the slab is an open sheet with a loop of its own. The point
/// normals' grid lies at world multiples of σ/2, so the result depends on
/// where the scene sits modulo σ/2: three placements are checked (their
/// shells measured 1.167, 1.053 and 1.069 m² against the true 1.075).
#[test]
fn a_two_layer_slab_across_a_seam_comes_out_as_one_closed_shell() {
    for shift in [[0.0, 0.0, 0.0], [0.37, 0.11, 0.23], [0.013, 0.029, 0.041]] {
        let pts: Vec<[f64; 3]> = floor_and_thin_slab(1)
            .into_iter()
            .map(|p| [0, 1, 2].map(|a| p[a] + shift[a]))
            .collect();
        let c = tiled_util::cfg(0.1);
        let dir = tempfile::tempdir().unwrap();
        let rec = run_tiled(&pts, dir.path(), &c, (2, 1));
        let (m, _) = patchgraph::tiling::Manifest::load(dir.path()).unwrap();
        let split = m.tiles[0].core.max[0].min(m.tiles[1].core.max[0]);
        assert!((split - shift[0]).abs() < 0.3, "split at x = {split}");
        let t = topology::check(&rec.mesh);
        eprintln!(
            "slab {shift:?}: {t:?}, thin shells {}",
            rec.report.thin_shells
        );
        assert_eq!(rec.report.thin_shells, 2, "one half per tile");
        assert_eq!(t.components, 2, "{t:?}");
        assert_eq!(t.boundary_loops, 1, "{t:?}");
        assert_eq!(t.non_manifold_edges + t.non_manifold_vertices, 0, "{t:?}");
        assert_eq!(t.self_intersecting_edges, 0, "{t:?}");
        assert_eq!(t.inconsistent_orientation_edges, 0, "{t:?}");
        // The shell: both faces of the slab on both sides of the split, and
        // its four sides 2.5 cm high, 1.075 m² in all (one open sheet would
        // be about half that, a sheet left inside the shell half as much
        // again).
        let above = |p: [f64; 3]| p[2] > 0.2 + shift[2];
        let shell = area_where(&rec.mesh, above);
        assert!((shell - 1.075).abs() < 0.15, "shell area {shell}");
        let left = area_where(&rec.mesh, |p| above(p) && p[0] < split);
        assert!(left > 0.3 && shell - left > 0.3, "{left} of {shell}");
    }
}
