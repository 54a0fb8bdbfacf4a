//! The `merge` stage of the tiled pipeline: the tile meshes of a work
//! directory welded into one mesh.
//!
//! Owns: the weld (seam vertices by bits, pinched-vertex splits,
//! orientation across tiles, closed components turned outward) and its
//! [`WeldReport`]. Does not own the tile meshes or the seam file
//! ([`super::tiled_mesh`]), the topology checker ([`crate::mesh::topology`])
//! or the stitched graph ([`crate::stitch`]).
//!
//! Tile meshes are read in tile order; every copy of a seam vertex is
//! welded to the first vertex with the same bits (copies the mesher made
//! where two holes touch included), then every vertex whose faces form
//! several fans is split again per fan, so the fans that meet through seam
//! edges end up joined. Orientation is propagated face to face across the
//! whole welded mesh (flipping tiles whose front grew the other way),
//! closed components are turned outward, and the result is shifted to
//! world coordinates. The output is a function of the files alone: the
//! same bytes for any thread count and tile order.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::geom::{LineKind, TriMesh};
use crate::mesh;
use crate::progress::Progress;
use crate::stitch;
use crate::tiling::Manifest;

use super::local::{Reconstruction, RunReport, StageSeconds};
use super::tiled::TiledError;
use super::tiled_mesh::{edge_length, read_tile_mesh, seams_key, tile_mesh_path};

/// Counts of the weld.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WeldReport {
    pub tiles: usize,
    /// Seam vertex copies welded to an earlier copy.
    pub welded_vertices: usize,
    /// Faces flipped to agree with their neighbours.
    pub flipped_faces: usize,
    /// Edges whose two faces disagree after propagation (a Möbius-like
    /// weld; zero on sound input).
    pub orientation_conflicts: usize,
    pub closed_components_flipped: usize,
    /// Welded vertices whose faces form several fans (two tiles' holes
    /// touching there), duplicated per extra fan as the mesher does.
    pub split_vertices: usize,
    /// The same, done by the mesher inside the tiles.
    pub tile_split_vertices: usize,
}

/// Gives every extra fan of faces around a vertex its own copy of the
/// vertex, so the mesh is vertex-manifold (where holes of two tiles touch
/// at a seam vertex). Returns the number of copies made.
fn split_pinched(vertices: &mut Vec<[f64; 3]>, faces: &mut [[u32; 3]]) -> usize {
    let nv = vertices.len();
    crate::mesh::topology::split_pinched_vertices(faces, nv, |v, _| {
        vertices.push(vertices[v as usize]);
        vertices.len() as u32 - 1
    })
}

/// Welds the tile meshes of `work` into one mesh in world coordinates, with
/// the stitched features and a report.
pub fn merge_meshes(
    work: &Path,
    cfg: &Config,
    progress: &dyn Progress,
) -> crate::Result<(Reconstruction, WeldReport)> {
    let t0 = Instant::now();
    let (m, _) = Manifest::load(work)?;
    let key = seams_key(work).map_err(|_| TiledError::Stage {
        work: work.to_path_buf(),
        message: "no seam file: run `patchgraph mesh --all` first".into(),
    })?;
    let st = stitch::load(work)?;
    progress.start("merge", Some(m.tiles.len() as u64));
    let mut wr = WeldReport {
        tiles: m.tiles.len(),
        ..WeldReport::default()
    };
    let mut vertices: Vec<[f64; 3]> = Vec::new();
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let mut welded: HashMap<[u64; 3], u32> = HashMap::new();
    let mut open_edges = 0usize;
    for t in &m.tiles {
        let path = tile_mesh_path(work, t.id);
        let tm = read_tile_mesh(&path).map_err(|e| match e {
            TiledError::Fs { .. } => TiledError::Stage {
                work: work.to_path_buf(),
                message: format!("tile {} has no mesh: run `patchgraph mesh --all`", t.id),
            },
            e => e,
        })?;
        if tm.tile != t.id || tm.seams_key != key {
            return Err(TiledError::Corrupt {
                path,
                message: "meshed with other seams: rerun `patchgraph mesh`".into(),
            }
            .into());
        }
        open_edges += tm.stats.open_edges;
        wr.tile_split_vertices += tm.stats.split_vertices;
        let mut map: Vec<u32> = vec![u32::MAX; tm.vertices.len()];
        let mut is_seam = vec![false; tm.vertices.len()];
        for &s in &tm.seam {
            let Some(flag) = is_seam.get_mut(s as usize) else {
                return Err(TiledError::Corrupt {
                    path,
                    message: format!("seam vertex {s} out of range"),
                }
                .into());
            };
            *flag = true;
        }
        for (i, p) in tm.vertices.iter().enumerate() {
            if is_seam[i] {
                let b = p.map(f64::to_bits);
                if let Some(&g) = welded.get(&b) {
                    map[i] = g;
                    wr.welded_vertices += 1;
                    continue;
                }
                welded.insert(b, vertices.len() as u32);
            }
            map[i] = vertices.len() as u32;
            vertices.push(*p);
        }
        for f in &tm.faces {
            let g = f.map(|v| map.get(v as usize).copied().unwrap_or(u32::MAX));
            if g.contains(&u32::MAX) {
                return Err(TiledError::Corrupt {
                    path,
                    message: format!("face {f:?} out of range"),
                }
                .into());
            }
            faces.push(g);
        }
        progress.advance(1);
    }
    drop(welded);
    wr.split_vertices = split_pinched(&mut vertices, &mut faces);
    orient(&vertices, &mut faces, &mut wr);
    progress.finish("merge");

    let o = st.frame_origin;
    let shift = |p: [f64; 3]| [p[0] + o[0], p[1] + o[1], p[2] + o[2]];
    let mesh = TriMesh {
        vertices: vertices.iter().map(|&p| shift(p)).collect(),
        faces,
    };
    let mut features = st.features();
    for l in &mut features.lines {
        for p in &mut l.points {
            *p = shift(*p);
        }
    }
    for c in &mut features.corners {
        *c = shift(*c);
    }
    let topo = mesh::topology::check(&mesh);
    let count = |k: LineKind| features.lines.iter().filter(|l| l.kind == k).count();
    let report = RunReport {
        input_points: m.total_points as usize,
        origin: o,
        sigma: st.sigma,
        noise: st.noise,
        edge_length: edge_length(cfg, st.sigma),
        patches: st.patches.len(),
        topology_edges: st.edges.len(),
        crease_lines: count(LineKind::Crease),
        border_lines: count(LineKind::Border),
        corners: features.corners.len(),
        vertices: mesh.vertices.len(),
        faces: mesh.faces.len(),
        non_manifold_edges: topo.non_manifold_edges,
        non_manifold_vertices: topo.non_manifold_vertices,
        boundary_loops: topo.boundary_loops,
        components: topo.components,
        open_front_edges: open_edges,
        seconds: StageSeconds {
            total: t0.elapsed().as_secs_f64(),
            ..StageSeconds::default()
        },
        ..RunReport::default()
    };
    Ok((
        Reconstruction {
            mesh,
            features,
            report,
        },
        wr,
    ))
}

/// Makes orientation consistent across edges shared by two faces (breadth
/// first from the lowest unvisited face), then flips every closed component
/// with negative signed volume.
fn orient(vertices: &[[f64; 3]], faces: &mut [[u32; 3]], wr: &mut WeldReport) {
    let nf = faces.len();
    let ekey = |a: u32, b: u32| ((a.min(b) as u64) << 32) | a.max(b) as u64;
    let mut by_edge: HashMap<u64, Vec<u32>> = HashMap::with_capacity(nf * 3 / 2);
    for (fi, f) in faces.iter().enumerate() {
        for k in 0..3 {
            by_edge
                .entry(ekey(f[k], f[(k + 1) % 3]))
                .or_default()
                .push(fi as u32);
        }
    }
    let has = |f: &[u32; 3], a: u32, b: u32| (0..3).any(|k| f[k] == a && f[(k + 1) % 3] == b);
    let mut seen = vec![false; nf];
    let mut queue = std::collections::VecDeque::new();
    for s in 0..nf {
        if seen[s] {
            continue;
        }
        seen[s] = true;
        queue.push_back(s as u32);
        let mut members = Vec::new();
        let mut closed = true;
        while let Some(f) = queue.pop_front() {
            members.push(f);
            let fv = faces[f as usize];
            for k in 0..3 {
                let (a, b) = (fv[k], fv[(k + 1) % 3]);
                let Some(nb) = by_edge.get(&ekey(a, b)) else {
                    continue;
                };
                if nb.len() != 2 {
                    closed = false;
                    continue;
                }
                let g = if nb[0] == f { nb[1] } else { nb[0] };
                if seen[g as usize] {
                    continue;
                }
                seen[g as usize] = true;
                // Consistent neighbours use the shared edge the other way.
                if has(&faces[g as usize], a, b) {
                    faces[g as usize].swap(1, 2);
                    wr.flipped_faces += 1;
                }
                queue.push_back(g);
            }
        }
        let mut conflicts = 0;
        let mut vol = 0.0;
        let o = vertices[faces[s][0] as usize];
        for &f in &members {
            let fv = faces[f as usize];
            let [a, b, c] = fv.map(|v| {
                let p = vertices[v as usize];
                [p[0] - o[0], p[1] - o[1], p[2] - o[2]]
            });
            vol += a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]);
            for k in 0..3 {
                let (x, y) = (fv[k], fv[(k + 1) % 3]);
                if let Some(nb) = by_edge.get(&ekey(x, y)) {
                    if nb.len() == 2 {
                        let g = if nb[0] == f { nb[1] } else { nb[0] };
                        if g > f && has(&faces[g as usize], x, y) {
                            conflicts += 1;
                        }
                    }
                }
            }
        }
        wr.orientation_conflicts += conflicts;
        if closed && conflicts == 0 && vol < 0.0 {
            for &f in &members {
                faces[f as usize].swap(1, 2);
            }
            wr.closed_components_flipped += 1;
        }
    }
}
