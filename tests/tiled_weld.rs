//! The streamed merge (`pipeline::weld`): its output against the weld of
//! the whole mesh in memory (`weld::merge_whole`), byte for byte, and its
//! topology report against `topology::check` of that mesh.

mod tiled_util;

use std::path::{Path, PathBuf};

use patchgraph::io::{self, MeshWriteOptions};
use patchgraph::mesh::topology;
use patchgraph::pipeline::tiled_mesh::{self, TileMesh, TileMeshStats};
use patchgraph::pipeline::weld;
use patchgraph::progress::Silent;
use patchgraph::tiling::Manifest;
use patchgraph::Config;
use tiled_util::{bin, cfg, ok, roof, run_tiled};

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

// ---- Synthetic tile meshes in a real work directory ----

/// A finished 2×1 work directory (the roof), whose tile meshes the tests
/// below replace with hand-made ones carrying the same seam key.
fn work_2x1() -> (tempfile::TempDir, Config) {
    let c = cfg(0.2);
    let d = tempfile::tempdir().unwrap();
    run_tiled(&roof(0.05, 6), d.path(), &c, (2, 1));
    let (m, _) = Manifest::load(d.path()).unwrap();
    assert_eq!(m.tiles.iter().map(|t| t.id).collect::<Vec<_>>(), [0, 1]);
    (d, c)
}

/// Writes tile `id`'s mesh through the tile-mesh file API.
fn put_tile(work: &Path, id: u32, vertices: &[[f64; 3]], faces: &[[u32; 3]], seam: &[u32]) {
    let m = TileMesh {
        format: tiled_mesh::MESH_FORMAT.into(),
        version: tiled_mesh::MESH_VERSION,
        tile: id,
        seams_key: tiled_mesh::seams_key(work).unwrap(),
        vertices: vertices.to_vec(),
        faces: faces.to_vec(),
        seam: seam.to_vec(),
        stats: TileMeshStats::default(),
    };
    tiled_mesh::write_tile_mesh(&tiled_mesh::tile_mesh_path(work, id), &m).unwrap();
}

// Two seam vertices shared by both tiles, and points off the seam.
const A: [f64; 3] = [0.0, 0.0, 0.0];
const B: [f64; 3] = [0.0, 1.0, 0.0];
const LEFT: [f64; 3] = [-0.5, 0.5, 0.0];
const LEFT_UP: [f64; 3] = [-0.5, 0.5, 0.5];
const LEFT_DOWN: [f64; 3] = [-0.5, 0.5, -0.5];
const RIGHT: [f64; 3] = [0.5, 0.5, 0.0];

#[test]
fn a_seam_edge_with_three_faces_is_cut_in_the_later_tile() {
    let (d, c) = work_2x1();
    let w = d.path();
    // Tile 0 holds seam edge AB from two sheets, tile 1 from a third.
    put_tile(
        w,
        0,
        &[A, B, LEFT, LEFT_UP],
        &[[0, 1, 2], [1, 0, 3]],
        &[0, 1],
    );
    put_tile(w, 1, &[A, B, RIGHT], &[[1, 0, 2]], &[0, 1]);
    // The plain weld gives AB three faces.
    let (whole, _) = weld::merge_whole(w, &c, &Silent).unwrap();
    assert_eq!(topology::check(&whole.mesh).non_manifold_edges, 1);

    let (rec, wr) = weld::merge_meshes(w, &c, &Silent).unwrap();
    let topo = topology::check(&rec.mesh);
    eprintln!("{wr:?}\n{topo:?}");
    assert_eq!(wr.welded_vertices, 2);
    // Tile 1's copy of A (the lower of two equal choices) is unwelded, so
    // AB keeps tile 0's two faces; B is then a pinch of two fans (tile 0's
    // pair, tile 1's face) and is split.
    assert_eq!(wr.unwelded_vertices, 1);
    assert_eq!(wr.split_vertices, 1);
    assert_eq!(wr.orientation_conflicts, 0);
    assert_eq!(topo.non_manifold_edges, 0);
    assert_eq!(topo.non_manifold_vertices, 0);
    assert_eq!(topo.inconsistent_orientation_edges, 0);
    assert_eq!((topo.vertices, topo.faces, topo.edges), (7, 3, 8));
    assert_eq!(
        (topo.boundary_edges, topo.boundary_loops, topo.components),
        (7, 2, 2)
    );
    // Tile 1's face uses only new vertices; the unwelded copy sits
    // exactly on A (world frame: the work frame's origin added).
    let o = rec.report.origin;
    let a = [A[0] + o[0], A[1] + o[1], A[2] + o[2]];
    let f = rec.mesh.faces[2];
    assert!(f.iter().all(|&v| v >= 4), "{f:?}");
    assert!(f.iter().any(|&v| rec.mesh.vertices[v as usize] == a));
    // The streamed report is the check of the streamed mesh.
    let out = d.path().join("m.ply");
    let m = weld::merge_to_file(w, &c, &out, &MeshWriteOptions::default(), &Silent).unwrap();
    assert_eq!(m.topology, topo);
    assert_eq!(m.weld.unwelded_vertices, 1);
    assert_eq!(topology::check(&io::read_mesh(&out).unwrap()), topo);
}

#[test]
fn three_faces_of_one_tile_on_a_seam_edge_are_reported_not_cut() {
    let (d, c) = work_2x1();
    let w = d.path();
    // All three faces at AB are tile 0's: unwelding a vertex of tile 0
    // would rename all three, so no cut can open the edge.
    put_tile(
        w,
        0,
        &[A, B, LEFT, LEFT_UP, LEFT_DOWN],
        &[[0, 1, 2], [1, 0, 3], [0, 1, 4]],
        &[0, 1],
    );
    put_tile(w, 1, &[B, RIGHT, [0.5, 1.5, 0.0]], &[[0, 1, 2]], &[0]);
    let (rec, wr) = weld::merge_meshes(w, &c, &Silent).unwrap();
    let topo = topology::check(&rec.mesh);
    assert_eq!(wr.unwelded_vertices, 0, "{wr:?}");
    assert_eq!(wr.orientation_conflicts, 0, "{wr:?}");
    assert_eq!(rec.mesh.vertices.len(), 7 + wr.split_vertices);
    assert_eq!(topo.non_manifold_edges, 1);
    let out = d.path().join("m.ply");
    let m = weld::merge_to_file(w, &c, &out, &MeshWriteOptions::default(), &Silent).unwrap();
    assert_eq!(m.topology, topo);
}

#[test]
fn a_corrupt_tile_mesh_is_an_error_naming_the_tile() {
    let (d, c) = work_2x1();
    let w = d.path();
    put_tile(w, 0, &[A, B, LEFT], &[[0, 1, 2]], &[0, 1]);
    let merge_error = |w: &Path| {
        let Err(e) = weld::merge_meshes(w, &c, &Silent) else {
            panic!("merged a corrupt tile");
        };
        let e = e.to_string();
        let out = w.join("m.ply");
        let f = weld::merge_to_file(w, &c, &out, &MeshWriteOptions::default(), &Silent);
        assert_eq!(f.unwrap_err().to_string(), e);
        assert!(!out.exists());
        assert!(e.contains("t000001.pgmesh") && e.contains("tile 1:"), "{e}");
        e
    };
    put_tile(w, 1, &[A, B, RIGHT], &[[1, 0, 2]], &[0, 1, 7]);
    let e = merge_error(w);
    assert!(e.contains("seam vertex 7 out of range (3 vertices)"), "{e}");
    put_tile(w, 1, &[A, B, RIGHT], &[[1, 0, 3]], &[0, 1]);
    let e = merge_error(w);
    assert!(
        e.contains("face [1, 0, 3] out of range (3 vertices)"),
        "{e}"
    );
    put_tile(w, 1, &[A, B, [0.5, f64::NAN, 0.0]], &[[1, 0, 2]], &[0, 1]);
    let e = merge_error(w);
    assert!(e.contains("vertex 2 is not finite"), "{e}");
    // Sound again: merges.
    put_tile(w, 1, &[A, B, RIGHT], &[[1, 0, 2]], &[0, 1]);
    let (rec, wr) = weld::merge_meshes(w, &c, &Silent).unwrap();
    assert_eq!((rec.mesh.vertices.len(), wr.welded_vertices), (4, 2));
}

// ---- CLI on the generated block (release: `cargo test --release --test tiled_weld -- --ignored`) ----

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
