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
    // The band fill sweeps the band in windows in the stream and takes it
    // in one piece on the whole mesh: the same band, the same fills.
    assert_eq!(
        (
            mweld.band_faces,
            mweld.band_holes_filled,
            mweld.band_removed_faces,
            mweld.band_fill_faces
        ),
        (
            wweld.band_faces,
            wweld.band_holes_filled,
            wweld.band_removed_faces,
            wweld.band_fill_faces
        )
    );
    assert!(mweld.band_peak_faces <= mweld.band_faces);
    assert_eq!(wweld.band_peak_faces, wweld.band_faces);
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

#[test]
fn roof_3x1_merge_is_the_same_bytes_with_one_and_two_threads() {
    // The self-intersection tests inside the weld run on the rayon pool.
    let pts = roof(0.05, 5);
    let c = cfg(0.2);
    let d = tempfile::tempdir().unwrap();
    run_tiled(&pts, d.path(), &c, (3, 1));
    let opts = weld::write_options(d.path(), &c).unwrap();
    let merged = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let out = d.path().join(format!("t{threads}.ply"));
        let m = pool
            .install(|| weld::merge_to_file(d.path(), &c, &out, &opts, &Silent))
            .unwrap();
        (std::fs::read(&out).unwrap(), m.topology, m.weld)
    };
    let (one, two) = (merged(1), merged(2));
    assert!(one.0 == two.0, "1 and 2 threads wrote different bytes");
    assert_eq!((&one.1, &one.2), (&two.1, &two.2));
    assert!(one.2.welded_vertices > 0, "{:?}", one.2);
    streamed_equals_whole(d.path(), &c);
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

/// A flat sheet of ρ-spaced grid cells on both sides of the work
/// directory's seam plane (columns `-4..4` from the plane, rows `0..8`),
/// split into its two tiles at the plane, without the cells touching the
/// grid points in `holes` (column, row). Returns the two tiles' vertices,
/// faces and seam vertices.
#[allow(clippy::type_complexity)]
fn sheet_tiles(
    work: &Path,
    c: &Config,
    holes: &[(i32, i32)],
) -> [(Vec<[f64; 3]>, Vec<[u32; 3]>, Vec<u32>); 2] {
    let (seams, _) = tiled_mesh::prepare_seams(work, c).unwrap();
    let (sm, rho) = (seams.seams[0], seams.edge_length);
    let ax = sm.axis as usize;
    let at = |i: i32, j: i32| {
        let mut p = [0.0; 3];
        p[ax] = sm.at + i as f64 * rho;
        p[1 - ax] = j as f64 * rho;
        p
    };
    // Counter-clockwise seen from +z whichever axis the seam crosses.
    let ccw = ax == 0;
    std::array::from_fn(|t| {
        let cols = if t == 0 { -4..0 } else { 0..4 };
        let mut index: std::collections::HashMap<(i32, i32), u32> = Default::default();
        let (mut vs, mut fs, mut seam) = (Vec::new(), Vec::new(), Vec::new());
        for i in cols {
            for j in 0..8 {
                let cell = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
                for tri in [[0, 1, 2], [0, 2, 3]] {
                    let q = tri.map(|k| cell[k]);
                    if q.iter().any(|g| holes.contains(g)) {
                        continue;
                    }
                    let mut f = q.map(|g| {
                        *index.entry(g).or_insert_with(|| {
                            vs.push(at(g.0, g.1));
                            if g.0 == 0 {
                                seam.push(vs.len() as u32 - 1);
                            }
                            vs.len() as u32 - 1
                        })
                    });
                    if !ccw {
                        f.swap(1, 2);
                    }
                    fs.push(f);
                }
            }
        }
        (vs, fs, seam)
    })
}

#[test]
fn a_hole_both_tiles_leave_at_a_seam_is_filled_by_the_merge() {
    let (d, c) = work_2x1();
    let w = d.path();
    // The cells round seam point (0, 4) are missing in both tiles (both
    // fronts stopped short of it), and those round (-2, 6), a hole of
    // tile 0 alone beside the seam that holds no seam vertex but comes
    // within the tile's 2 ρ clip margin of the plane: the tile's repair
    // leaves such a hole to the merge, which fills it too (one farther
    // from the plane stays the tile's: `weld` unit tests).
    for (id, (vs, fs, seam)) in sheet_tiles(w, &c, &[(0, 4), (-2, 6)])
        .into_iter()
        .enumerate()
    {
        put_tile(w, id as u32, &vs, &fs, &seam);
    }
    let m = streamed_equals_whole(w, &c);
    eprintln!("{:?}\n{:?}", m.weld, m.topology);
    // Each hole (a hexagon: the six cells round the point) is closed by
    // four faces; the outer border stays.
    assert_eq!(m.weld.band_holes_filled, 2);
    assert_eq!(m.weld.band_fill_faces, 8);
    let t = &m.topology;
    assert_eq!(
        (t.faces, t.boundary_loops, t.components),
        (128 - 12 + 8, 1, 1)
    );
    assert_eq!(t.boundary_edges, 2 * (8 + 8));
    assert_eq!(
        (t.non_manifold_edges, t.non_manifold_vertices),
        (0, 0),
        "{t:?}"
    );
    assert_eq!(t.inconsistent_orientation_edges, 0);
    assert_eq!(t.self_intersecting_edges, 0);
    // Without the seam hole, the one-tile hole alone is filled.
    for (id, (vs, fs, seam)) in sheet_tiles(w, &c, &[(-2, 6)]).into_iter().enumerate() {
        put_tile(w, id as u32, &vs, &fs, &seam);
    }
    let m = streamed_equals_whole(w, &c);
    assert_eq!(m.weld.band_holes_filled, 1);
    assert_eq!(m.topology.boundary_loops, 1);
}

#[test]
fn vertices_a_band_fill_leaves_without_faces_are_dropped_from_the_output() {
    let (d, c) = work_2x1();
    let w = d.path();
    let (seams, _) = tiled_mesh::prepare_seams(w, &c).unwrap();
    let (sm, rho) = (seams.seams[0], seams.edge_length);
    // The seam hole of the test above, and tile 1's rim vertex (1, 4)
    // pulled across the hole and up (its faces fold back over the seam):
    // no fill of the hole alone passes, so the fill removes a ring of
    // faces round the hole, which leaves (1, 4) with no face.
    let mut tiles = sheet_tiles(w, &c, &[(0, 4)]);
    let ax = sm.axis as usize;
    let (vs, _, _) = &mut tiles[1];
    let peak = vs
        .iter()
        .position(|p| {
            (p[ax] - (sm.at + rho)).abs() < 1e-9 * rho && (p[1 - ax] - 4.0 * rho).abs() < 1e-9 * rho
        })
        .unwrap();
    vs[peak][ax] = sm.at - 1.5 * rho;
    vs[peak][2] = 0.5 * rho;
    let lifted = vs[peak];
    for (id, (vs, fs, seam)) in tiles.iter().enumerate() {
        put_tile(w, id as u32, vs, fs, seam);
    }
    let m = streamed_equals_whole(w, &c);
    assert_eq!(m.weld.band_holes_filled, 1, "{:?}", m.weld);
    assert!(m.weld.band_removed_faces > 0, "{:?}", m.weld);
    assert!(m.weld.band_dropped_vertices >= 1, "{:?}", m.weld);
    let t = &m.topology;
    assert_eq!(t.vertices, t.referenced_vertices, "{t:?}");
    // The grid's 2 x 5 x 9 vertices less the one seam column counted twice,
    // the hole's centre and what the fill dropped.
    assert_eq!(
        t.vertices,
        9 * 9 - 1 - m.weld.band_dropped_vertices,
        "{:?}",
        m.weld
    );
    let (whole, _) = weld::merge_whole(w, &c, &Silent).unwrap();
    assert!(!whole.mesh.vertices.iter().any(|&p| {
        let o = whole.report.origin;
        [p[0] - o[0], p[1] - o[1], p[2] - o[2]]
            .iter()
            .zip(lifted)
            .all(|(a, b)| (a - b).abs() < 1e-6)
    }));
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

/// Rewrites tile 1's mesh when the merge's first pass is through both
/// tiles (the merge advances once per tile and pass), as a `mesh --id 1`
/// rerun would while `merge` runs.
struct RewriteAfterPass1<'a> {
    work: &'a Path,
    done: std::sync::atomic::AtomicU64,
}

impl patchgraph::progress::Progress for RewriteAfterPass1<'_> {
    fn advance(&self, n: u64) {
        use std::sync::atomic::Ordering;
        if self.done.fetch_add(n, Ordering::SeqCst) + n == 2 {
            // One more face, far from the first: a second tile component.
            put_tile(
                self.work,
                1,
                &[
                    A,
                    B,
                    RIGHT,
                    [3.0, 0.0, 0.0],
                    [3.0, 1.0, 0.0],
                    [3.5, 0.5, 0.0],
                ],
                &[[1, 0, 2], [3, 5, 4]],
                &[0, 1],
            );
        }
    }
}

#[test]
fn a_tile_rewritten_during_the_merge_is_refused_not_misread() {
    let (d, c) = work_2x1();
    let w = d.path();
    put_tile(w, 0, &[A, B, LEFT], &[[0, 1, 2]], &[0, 1]);
    put_tile(w, 1, &[A, B, RIGHT], &[[1, 0, 2]], &[0, 1]);
    let p = RewriteAfterPass1 {
        work: w,
        done: Default::default(),
    };
    let Err(e) = weld::merge_meshes(w, &c, &p) else {
        panic!("merged a tile that changed between the passes");
    };
    let e = e.to_string();
    assert!(e.contains("t000001.pgmesh"), "{e}");
    assert!(
        e.contains("tile 1: changed since the merge's first pass")
            && e.contains("[1, 1, 1], now [4, 2, 2]"),
        "{e}"
    );
    // Merged again, it is the new tile.
    let (rec, _) = weld::merge_meshes(w, &c, &Silent).unwrap();
    assert_eq!((rec.mesh.vertices.len(), rec.mesh.faces.len()), (7, 3));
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
    assert_eq!(
        m.report.inconsistent_orientation_edges,
        topo.inconsistent_orientation_edges
    );
    assert_eq!(m.report.non_manifold_edges, topo.non_manifold_edges);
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
