//! Issue #5 item 5: every real scan in the shared data (`scans/`: City3D
//! building PLYs, MeshLab scans, PCL and PDAL PCDs) and the building LAS/LAZ
//! files named in its SOURCES.md reconstruct without error, into clean
//! meshes (no non-manifold edges or vertices, consistently oriented) free of
//! self-intersections. Skipped loudly when the shared folder is absent.

mod real_data;

use std::path::PathBuf;
use std::time::Instant;

use patchgraph::config::Config;
use patchgraph::io::{open_points, PointChunk, ReadOptions};
use patchgraph::mesh::topology::check;
use patchgraph::progress::Silent;

/// The buildings in LAS/LAZ (SOURCES.md, "Buildings in LAS/LAZ").
const BUILDINGS: [&str; 5] = [
    "laz/3dfier/ahn3_cropped_1.laz",
    "las/pdal/sample_c.las",
    "las/laspy/file_with_both_wkt_and_geotiff_vlrs.las",
    "las/pdal/autzen_trim.las",
    "las/pdal/autzen-utm.las",
];

fn read(path: &std::path::Path) -> Vec<[f64; 3]> {
    let mut src = open_points(path, &ReadOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut chunk = PointChunk::default();
    let mut pts = Vec::new();
    while src
        .read_chunk(&mut chunk, 1 << 20)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    {
        pts.extend_from_slice(&chunk.xyz);
    }
    pts
}

#[test]
#[ignore = "reconstructs ~20 real files (about 1 M points in all); run with --ignored in release"]
fn every_real_scan_and_building_file_reconstructs_cleanly() {
    let Some(root) = real_data::shared_root("scans") else {
        return;
    };
    let mut files: Vec<PathBuf> = Vec::new();
    for d in std::fs::read_dir(root.join("scans")).expect("scans/") {
        let d = d.expect("entry").path();
        for f in std::fs::read_dir(&d).expect("scan folder") {
            let f = f.expect("entry").path();
            let ext = f
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase())
                .unwrap_or_default();
            // City3D ships building footprints as OBJ next to the scans.
            if ["ply", "pcd", "las", "laz", "xyz"].contains(&ext.as_str()) {
                files.push(f);
            }
        }
    }
    files.sort();
    for b in BUILDINGS {
        let p = root.join(b);
        assert!(p.is_file(), "{} missing from the shared data", p.display());
        files.push(p);
    }
    let cfg = Config::default();
    let mut failures = Vec::new();
    for f in &files {
        let points = read(f);
        let t = Instant::now();
        match patchgraph::pipeline::reconstruct_points(&points, &cfg, &Silent) {
            Ok(rec) => {
                let topo = check(&rec.mesh);
                eprintln!(
                    "{}: {} points -> {} faces, {} boundary loops, {} components, {} self-intersecting edges, {:.2} s",
                    f.strip_prefix(&root).unwrap_or(f).display(),
                    points.len(),
                    topo.faces,
                    topo.boundary_loops,
                    topo.components,
                    topo.self_intersecting_edges,
                    t.elapsed().as_secs_f64()
                );
                if rec.mesh.faces.is_empty() || !topo.is_clean() || topo.self_intersecting_edges > 0
                {
                    failures.push(format!("{}: {topo:?}", f.display()));
                }
            }
            Err(e) => failures.push(format!("{}: {e}", f.display())),
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
