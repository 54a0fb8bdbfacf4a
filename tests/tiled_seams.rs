//! Per-tile meshing with shared seam curves (`mesh` and `merge` stages):
//! the welded mesh against the untiled one on generated scenes that cross
//! tile borders.
//!
//! Library tests run in debug on a few thousand points; the CLI tests on
//! the generated block are `#[ignore]` (run in release: `cargo test
//! --release --test tiled_seams -- --ignored`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use patchgraph::config::Length;
use patchgraph::geom::TriMesh;
use patchgraph::io::{MemorySource, PointSource, ReadError, ReadOptions};
use patchgraph::mesh::topology;
use patchgraph::pipeline::tiled::{self, TileOrder, TiledOptions};
use patchgraph::pipeline::tiled_mesh;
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
    c
}

fn run_tiled(
    points: &[[f64; 3]],
    work: &Path,
    c: &Config,
    tiles: (u32, u32),
) -> patchgraph::pipeline::Reconstruction {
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
    tiled::reconstruct_tiled(&inputs, work, &open, c, &opts, &Silent).unwrap()
}

/// Edges with more than two faces, with their ends.
fn non_manifold(m: &TriMesh) -> Vec<([f64; 3], [f64; 3], usize)> {
    let mut count: HashMap<(u32, u32), usize> = HashMap::new();
    for f in &m.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut out: Vec<_> = count
        .into_iter()
        .filter(|&(_, n)| n > 2)
        .map(|((a, b), n)| (m.vertices[a as usize], m.vertices[b as usize], n))
        .collect();
    out.sort_by(|x, y| x.0[0].total_cmp(&y.0[0]));
    out
}

#[test]
fn roof_2x1_welds_into_one_manifold_sheet() {
    let pts = roof(0.04, 1);
    let c = cfg(0.25);
    let dir = tempfile::tempdir().unwrap();
    let rec = run_tiled(&pts, dir.path(), &c, (2, 1));
    let (seams, _) = tiled_mesh::prepare_seams(dir.path(), &c).unwrap();
    eprintln!("{:?} {:?}", seams.set.stats, seams.seams);
    for cv in &seams.set.curves {
        eprintln!(
            "curve seam {} {} pts closed {} first {:?} last {:?}",
            cv.seam,
            cv.points.len(),
            cv.closed,
            cv.points.first(),
            cv.points.last()
        );
    }
    let st = patchgraph::stitch::load(dir.path()).unwrap();
    let f = st.features();
    for l in &f.lines {
        let xs: Vec<f64> = l.points.iter().map(|p| p[0]).collect();
        eprintln!(
            "stitched {:?} closed {} xs {:?}",
            l.kind,
            l.closed,
            &xs[..xs.len().min(100)]
        );
    }
    let (sp, cr) = patchgraph::mesh::seam::split_lines(&f.lines, &seams.seams);
    eprintln!("split {} {}", sp.len(), cr.len());
    for l in &seams.lines {
        eprintln!(
            "line tile {} {:?} {} pts {:?} .. {:?}",
            l.tile,
            l.kind,
            l.points.len(),
            l.points.first(),
            l.points.last()
        );
    }
    for id in 0..2 {
        let tm = tiled_mesh::read_tile_mesh(&tiled_mesh::tile_mesh_path(dir.path(), id)).unwrap();
        eprintln!(
            "tile {id}: {:?} v {} f {}",
            tm.stats,
            tm.vertices.len(),
            tm.faces.len()
        );
    }
    for id in 0..2 {
        let tm = tiled_mesh::read_tile_mesh(&tiled_mesh::tile_mesh_path(dir.path(), id)).unwrap();
        let m = TriMesh {
            vertices: tm.vertices.clone(),
            faces: tm.faces.clone(),
        };
        for f in &tm.faces {
            let p = f.map(|v| tm.vertices[v as usize]);
            if p.iter()
                .all(|q| (q[1] - 1.9).abs() < 0.15 && (q[0] - 0.99994).abs() < 0.2)
            {
                eprintln!("tile {id} face {:?}", p);
            }
        }
        eprintln!(
            "tile {id} nm {:?} topo {:?}",
            non_manifold(&m),
            topology::check(&m)
        );
    }
    let one = tiled::mesh_stitched(dir.path(), &c, &Silent).unwrap();
    eprintln!("one-process {:?}", topology::check(&one.mesh));
    let topo = topology::check(&rec.mesh);
    eprintln!("{topo:?}");
    for e in non_manifold(&rec.mesh) {
        eprintln!("non-manifold {e:?}");
    }
    for (a, b) in boundary(&rec.mesh) {
        if a[1].abs() < 0.9 && a[0] > 0.1 && a[0] < 3.9 {
            eprintln!("boundary {a:?} {b:?}");
        }
    }
    assert_eq!(topo.non_manifold_edges, 0);
}

fn boundary(m: &TriMesh) -> Vec<([f64; 3], [f64; 3])> {
    let mut count: HashMap<(u32, u32), usize> = HashMap::new();
    for f in &m.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut out: Vec<_> = count
        .into_iter()
        .filter(|&(_, n)| n == 1)
        .map(|((a, b), _)| (m.vertices[a as usize], m.vertices[b as usize]))
        .collect();
    out.sort_by(|x, y| x.0[0].total_cmp(&y.0[0]).then(x.0[1].total_cmp(&y.0[1])));
    out
}
