//! The streamed merge (`pipeline::weld`): its output against the weld of
//! the whole mesh in memory (`weld::merge_whole`), byte for byte, and its
//! topology report against `topology::check` of that mesh.

use std::path::{Path, PathBuf};

use patchgraph::config::Length;
use patchgraph::io::{self, MemorySource, MeshWriteOptions, PointSource, ReadError, ReadOptions};
use patchgraph::mesh::topology;
use patchgraph::pipeline::tiled::{self, TileOrder, TiledOptions};
use patchgraph::pipeline::weld;
use patchgraph::progress::Silent;
use patchgraph::Config;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// A roof: two planes z = 1 − |y| meeting in a 90° ridge along x.
fn roof(spacing: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = StdRng::seed_from_u64(seed);
    let (nx, ny) = ((4.0 / spacing) as i64, (2.0 / spacing) as i64);
    let mut out = Vec::new();
    for i in 0..nx {
        for j in 0..ny {
            let x = (i as f64 + rng.random_range(0.1..0.9)) * spacing;
            let y = -1.0 + (j as f64 + rng.random_range(0.1..0.9)) * spacing;
            out.push([x, y, 1.0 - y.abs()]);
        }
    }
    out
}

fn cfg(sigma: f64) -> Config {
    let mut c = Config::default();
    c.patch.sigma = Length::Value(sigma);
    c.tiling.zstd_level = 1;
    c.tiling.mesh = patchgraph::config::MeshMode::Tiles;
    c
}

fn run_tiled(points: &[[f64; 3]], work: &Path, c: &Config, tiles: (u32, u32)) {
    let pts = points.to_vec();
    let open = move |p: &Path, _: &ReadOptions| -> Result<Box<dyn PointSource>, ReadError> {
        Ok(Box::new(MemorySource::new(
            &p.display().to_string(),
            pts.clone(),
        )))
    };
    let inputs = [PathBuf::from("scene.mem")];
    let opts = TiledOptions {
        tiles: Some(tiles),
        order: TileOrder::LargestFirst,
    };
    tiled::reconstruct_tiled(&inputs, work, &open, c, &opts, &Silent).unwrap();
}

/// Streams the merge of `work` into PLY (double and float) and OBJ and
/// checks each file against the whole-mesh weld written from memory.
fn streamed_equals_whole(work: &Path, c: &Config) -> weld::Merged {
    let (whole, wweld) = weld::merge_whole(work, c, &Silent).unwrap();
    let (mem, mweld) = weld::merge_meshes(work, c, &Silent).unwrap();
    assert_eq!(
        mem.mesh, whole.mesh,
        "streamed weld differs from the whole-mesh weld"
    );
    assert_eq!(mweld.welded_vertices, wweld.welded_vertices);
    assert_eq!(mweld.split_vertices, wweld.split_vertices);
    assert_eq!(
        mweld.closed_components_flipped,
        wweld.closed_components_flipped
    );
    assert_eq!(mem.features, whole.features);
    let out = tempfile::tempdir().unwrap();
    let base = weld::write_options(work, c).unwrap();
    let float = MeshWriteOptions {
        float_origin: Some(whole.report.origin),
        ..base.clone()
    };
    let mut merged = None;
    for (name, opts) in [("a.ply", &base), ("b.ply", &float), ("c.obj", &base)] {
        let streamed = out.path().join(name);
        let reference = out.path().join(format!("ref-{name}"));
        let m = weld::merge_to_file(work, c, &streamed, opts, &Silent).unwrap();
        io::write_mesh(&reference, &whole.mesh, opts).unwrap();
        assert!(
            std::fs::read(&streamed).unwrap() == std::fs::read(&reference).unwrap(),
            "{name}: streamed bytes differ"
        );
        merged = Some(m);
    }
    // Nothing but the outputs (no scratch file, no temporary).
    assert_eq!(std::fs::read_dir(out.path()).unwrap().count(), 6);
    let merged = merged.unwrap();
    let topo = topology::check(&whole.mesh);
    assert_eq!(merged.topology, topo);
    let r = &merged.report;
    assert_eq!(
        (r.vertices, r.faces, r.boundary_loops, r.components),
        (
            topo.vertices,
            topo.faces,
            topo.boundary_loops,
            topo.components
        )
    );
    assert_eq!(r.self_intersecting_edges, topo.self_intersecting_edges);
    merged
}

#[test]
fn roof_2x2_streamed_merge_is_the_whole_mesh_weld_byte_for_byte() {
    let pts = roof(0.04, 4);
    let mut c = cfg(0.2);
    c.tiling.halo_factor = 2.0;
    let d = tempfile::tempdir().unwrap();
    run_tiled(&pts, d.path(), &c, (2, 2));
    let m = streamed_equals_whole(d.path(), &c);
    eprintln!("{:?}\n{:?}", m.weld, m.topology);
    assert_eq!(m.weld.orientation_conflicts, 0);
    assert_eq!(m.topology.inconsistent_orientation_edges, 0);
    assert!(m.weld.welded_vertices > 0 && m.weld.seam_edges > 0);
    assert!(m.weld.seam_band_faces > 0 && m.weld.seam_band_faces < m.topology.faces / 2);
}

// ---- CLI on the generated block (release: `cargo test --release --test tiled_weld -- --ignored`) ----

fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_patchgraph"))
}

fn ok(cmd: &mut std::process::Command) {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

const SIGMA: [&str; 4] = ["--set", "patch.sigma=0.07", "--set", "tiling.mesh=tiles"];

/// A 60 k-point block reconstructed with `--tiles`, streamed; returns the
/// work directory and the mesh bytes.
fn block_run(d: &Path, tiles: &str) -> (PathBuf, PathBuf) {
    let scene = d.join("scene");
    ok(bin()
        .args(["-q", "gen", "block", "--n", "60000", "--noise", "0.2"])
        .args(["--formats", "las", "--out"])
        .arg(&scene));
    let work = d.join("work");
    let out = d.join("ref.ply");
    ok(bin()
        .arg("-q")
        .args(SIGMA)
        .arg("reconstruct")
        .arg(scene.join("points.las"))
        .args(["--tiles", tiles, "-o"])
        .arg(&out)
        .arg("--work")
        .arg(&work));
    (work, out)
}

#[test]
#[ignore]
fn cli_block_2x2_streamed_merge_is_oriented_and_reports_what_check_finds() {
    let d = tempfile::tempdir().unwrap();
    let (work, out) = block_run(d.path(), "2x2");
    let mesh = io::read_mesh(&out).unwrap();
    let topo = topology::check(&mesh);
    let mut c = cfg(0.07);
    c.tiling.zstd_level = Config::default().tiling.zstd_level;
    let m = weld::merge_to_file(
        &work,
        &c,
        &d.path().join("again.ply"),
        &weld::write_options(&work, &c).unwrap(),
        &Silent,
    )
    .unwrap();
    eprintln!("block 2x2: {topo:?}\n{:?}", m.weld);
    assert_eq!(topo.inconsistent_orientation_edges, 0, "{topo:?}");
    assert_eq!(topo.non_manifold_edges, 0, "{topo:?}");
    assert_eq!(topo.non_manifold_vertices, 0, "{topo:?}");
    assert_eq!(m.weld.orientation_conflicts, 0, "{:?}", m.weld);
    assert_eq!(m.topology, topo);
    assert!(std::fs::read(d.path().join("again.ply")).unwrap() == std::fs::read(&out).unwrap());
}

#[test]
#[ignore]
fn cli_merge_killed_leaves_nothing_and_the_rerun_gives_the_same_bytes() {
    use std::time::Duration;
    let d = tempfile::tempdir().unwrap();
    let (work, reference) = block_run(d.path(), "3x3");
    let outdir = d.path().join("out");
    std::fs::create_dir(&outdir).unwrap();
    let merge = |outdir: &Path| {
        let mut cmd = bin();
        cmd.arg("-q")
            .args(SIGMA)
            .args(["merge", "--work"])
            .arg(&work)
            .arg("-o")
            .arg(outdir.join("mesh.ply"))
            .arg("--features")
            .arg(outdir.join("lines.ply"))
            .arg("--report")
            .arg(outdir.join("run.json"));
        cmd
    };
    // Kill at growing delays until a kill lands while merge runs.
    let mut killed = 0;
    for ms in [20u64, 50, 100, 200, 300, 500, 800] {
        let mut child = merge(&outdir).spawn().unwrap();
        std::thread::sleep(Duration::from_millis(ms));
        if child.try_wait().unwrap().is_some() {
            break;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        killed += 1;
        let mut left: Vec<_> = std::fs::read_dir(&outdir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        // The outputs are committed together, mesh last, after every byte
        // is on disk: a kill leaves nothing, or (when it lands in the last
        // microseconds) complete files only; a mesh means all three.
        if left.is_empty() {
            continue;
        }
        assert!(
            left.iter()
                .all(|n| ["lines.ply", "mesh.ply", "run.json"].contains(&n.as_str())),
            "killed after {ms} ms, left temporaries: {left:?}"
        );
        if left.iter().any(|n| n == "mesh.ply") {
            assert_eq!(
                left.len(),
                3,
                "killed after {ms} ms: mesh without the others: {left:?}"
            );
            let mesh = std::fs::read(outdir.join("mesh.ply")).unwrap();
            assert!(
                mesh == std::fs::read(&reference).unwrap(),
                "killed after {ms} ms"
            );
        }
        for n in &left {
            std::fs::remove_file(outdir.join(n)).unwrap();
        }
    }
    assert!(killed > 0, "merge finished before the first kill");
    ok(&mut merge(&outdir));
    assert!(std::fs::read(outdir.join("mesh.ply")).unwrap() == std::fs::read(&reference).unwrap());
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(outdir.join("run.json")).unwrap()).unwrap();
    assert!(report["run"]["faces"].as_u64().unwrap() > 0, "{report}");
    assert_eq!(std::fs::read_dir(&outdir).unwrap().count(), 3);
}
