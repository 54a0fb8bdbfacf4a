//! Ground truth derived from a triangle mesh: the undirected edge table,
//! sharp edges (dihedral angle above a threshold, as the judge defines them),
//! border edges, feature polylines and a topology report.
//!
//! These functions take any [`TriMesh`], so other stages' tests can use them
//! to check their own output (watertight, manifold, orientation, borders).

use serde::Serialize;

use crate::geom::TriMesh;
use crate::synth::builder::{dot, norm, tri_normal, P3};

/// One undirected mesh edge and the faces that use it.
#[derive(Clone, Debug)]
pub(crate) struct EdgeUse {
    /// Vertex indices, smaller first.
    pub v: [u32; 2],
    /// (face, whether the face traverses the edge from v[0] to v[1]).
    pub faces: Vec<(u32, bool)>,
}

/// All undirected edges, sorted by vertex pair (deterministic order).
pub(crate) fn edge_table(mesh: &TriMesh) -> Vec<EdgeUse> {
    let mut half: Vec<(u32, u32, u32, bool)> = Vec::with_capacity(mesh.faces.len() * 3);
    for (fi, f) in mesh.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if a < b {
                half.push((a, b, fi as u32, true));
            } else {
                half.push((b, a, fi as u32, false));
            }
        }
    }
    half.sort_unstable();
    let mut out: Vec<EdgeUse> = Vec::with_capacity(half.len() / 2 + 1);
    for (a, b, f, fwd) in half {
        match out.last_mut() {
            Some(e) if e.v == [a, b] => e.faces.push((f, fwd)),
            _ => out.push(EdgeUse {
                v: [a, b],
                faces: vec![(f, fwd)],
            }),
        }
    }
    out
}

/// Unit face normals (zero for degenerate faces).
pub fn face_normals(mesh: &TriMesh) -> Vec<P3> {
    mesh.faces
        .iter()
        .map(|f| {
            let n = tri_normal(
                mesh.vertices[f[0] as usize],
                mesh.vertices[f[1] as usize],
                mesh.vertices[f[2] as usize],
            );
            let l = norm(n);
            if l > 0.0 {
                [n[0] / l, n[1] / l, n[2] / l]
            } else {
                [0.0; 3]
            }
        })
        .collect()
}

/// A ground-truth edge: vertex indices into the scene mesh, its segment and,
/// for sharp edges, the dihedral angle in degrees (0 for border edges).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GtEdge {
    pub v: [u32; 2],
    pub seg: [[f64; 3]; 2],
    pub dihedral_deg: f64,
}

impl GtEdge {
    pub fn length(&self) -> f64 {
        let d = [
            self.seg[1][0] - self.seg[0][0],
            self.seg[1][1] - self.seg[0][1],
            self.seg[1][2] - self.seg[0][2],
        ];
        norm(d)
    }
}

/// Sharp edges (two faces, angle between their normals above `sharp_deg`)
/// and border edges (one face), in vertex-pair order.
pub fn sharp_and_border_edges(mesh: &TriMesh, sharp_deg: f64) -> (Vec<GtEdge>, Vec<GtEdge>) {
    let normals = face_normals(mesh);
    let mut sharp = Vec::new();
    let mut border = Vec::new();
    for e in edge_table(mesh) {
        let seg = [
            mesh.vertices[e.v[0] as usize],
            mesh.vertices[e.v[1] as usize],
        ];
        match e.faces.as_slice() {
            [_] => border.push(GtEdge {
                v: e.v,
                seg,
                dihedral_deg: 0.0,
            }),
            [(f0, d0), (f1, d1)] => {
                let (n0, mut n1) = (normals[*f0 as usize], normals[*f1 as usize]);
                // A flipped neighbour would fake a 180° crease; the judge
                // corrects for it, so do we.
                if d0 == d1 {
                    n1 = [-n1[0], -n1[1], -n1[2]];
                }
                let ang = dot(n0, n1).clamp(-1.0, 1.0).acos().to_degrees();
                if ang > sharp_deg {
                    sharp.push(GtEdge {
                        v: e.v,
                        seg,
                        dihedral_deg: ang,
                    });
                }
            }
            _ => {}
        }
    }
    (sharp, border)
}

/// Chains edges into polylines: open chains between vertices whose degree is
/// not 2 first, then closed loops. Returns vertex index lists and whether
/// each closes on itself (the first vertex is not repeated).
pub fn chain_edges(edges: &[[u32; 2]]) -> Vec<(Vec<u32>, bool)> {
    use std::collections::BTreeMap;
    let mut adj: BTreeMap<u32, Vec<(u32, usize)>> = BTreeMap::new();
    for (i, e) in edges.iter().enumerate() {
        adj.entry(e[0]).or_default().push((e[1], i));
        adj.entry(e[1]).or_default().push((e[0], i));
    }
    let mut used = vec![false; edges.len()];
    let mut out = Vec::new();
    let walk = |start: u32, used: &mut Vec<bool>, out: &mut Vec<(Vec<u32>, bool)>| {
        let nbrs = adj[&start].clone();
        for (first, ei) in nbrs {
            if used[ei] {
                continue;
            }
            used[ei] = true;
            let mut line = vec![start, first];
            let mut cur = first;
            loop {
                let next = adj[&cur]
                    .iter()
                    .find(|(_, e)| !used[*e])
                    .copied()
                    .filter(|_| adj[&cur].len() == 2);
                match next {
                    Some((n, e)) => {
                        used[e] = true;
                        if n == start {
                            out.push((line.clone(), true));
                            line.clear();
                            break;
                        }
                        line.push(n);
                        cur = n;
                    }
                    None => break,
                }
            }
            if !line.is_empty() {
                out.push((line, false));
            }
        }
    };
    let ends: Vec<u32> = adj
        .iter()
        .filter(|(_, n)| n.len() != 2)
        .map(|(v, _)| *v)
        .collect();
    for v in ends {
        walk(v, &mut used, &mut out);
    }
    let all: Vec<u32> = adj.keys().copied().collect();
    for v in all {
        walk(v, &mut used, &mut out);
    }
    out
}

/// Connectivity facts about a mesh, as written (no vertex merging).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Topology {
    pub vertices: usize,
    pub faces: usize,
    pub edges: usize,
    pub boundary_edges: usize,
    pub nonmanifold_edges: usize,
    /// Two-face edges traversed in the same direction by both faces.
    pub inconsistent_orientation_edges: usize,
    /// Connected components of the border-edge graph.
    pub boundary_loops: usize,
    /// Connected components of the faces (through shared vertices).
    pub components: usize,
    pub watertight: bool,
    pub orientation_consistent: bool,
    pub euler_characteristic: i64,
    /// Total genus, when watertight and consistently oriented.
    pub genus_total: Option<i64>,
    /// Signed volume (positive for a closed, outward-oriented solid).
    pub signed_volume: f64,
}

fn find(p: &mut [u32], mut x: u32) -> u32 {
    while p[x as usize] != x {
        p[x as usize] = p[p[x as usize] as usize];
        x = p[x as usize];
    }
    x
}

fn union(p: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(p, a), find(p, b));
    if ra != rb {
        p[ra.max(rb) as usize] = ra.min(rb);
    }
}

/// The topology report of `mesh`.
pub fn topology(mesh: &TriMesh) -> Topology {
    let edges = edge_table(mesh);
    let nv = mesh.vertices.len();
    let mut boundary = 0;
    let mut nonmanifold = 0;
    let mut inconsistent = 0;
    let mut bparent: Vec<u32> = (0..nv as u32).collect();
    let mut bverts = vec![false; nv];
    for e in &edges {
        match e.faces.len() {
            1 => {
                boundary += 1;
                union(&mut bparent, e.v[0], e.v[1]);
                bverts[e.v[0] as usize] = true;
                bverts[e.v[1] as usize] = true;
            }
            2 => {
                if e.faces[0].1 == e.faces[1].1 {
                    inconsistent += 1;
                }
            }
            _ => nonmanifold += 1,
        }
    }
    let boundary_loops = (0..nv as u32)
        .filter(|&v| bverts[v as usize] && find(&mut bparent, v) == v)
        .count();
    let mut cparent: Vec<u32> = (0..nv as u32).collect();
    let mut referenced = vec![false; nv];
    for f in &mesh.faces {
        union(&mut cparent, f[0], f[1]);
        union(&mut cparent, f[0], f[2]);
        for &i in f {
            referenced[i as usize] = true;
        }
    }
    let components = (0..nv as u32)
        .filter(|&v| referenced[v as usize] && find(&mut cparent, v) == v)
        .count();
    let used_vertices = referenced.iter().filter(|&&r| r).count();
    let euler = used_vertices as i64 - edges.len() as i64 + mesh.faces.len() as i64;
    let watertight = boundary == 0 && nonmanifold == 0;
    let orientation_consistent = inconsistent == 0;
    let genus_total =
        (watertight && orientation_consistent).then(|| (2 * components as i64 - euler) / 2);
    let mut vol = 0.0;
    for f in &mesh.faces {
        let (a, b, c) = (
            mesh.vertices[f[0] as usize],
            mesh.vertices[f[1] as usize],
            mesh.vertices[f[2] as usize],
        );
        vol += dot(a, crate::synth::builder::cross(b, c)) / 6.0;
    }
    Topology {
        vertices: nv,
        faces: mesh.faces.len(),
        edges: edges.len(),
        boundary_edges: boundary,
        nonmanifold_edges: nonmanifold,
        inconsistent_orientation_edges: inconsistent,
        boundary_loops,
        components,
        watertight,
        orientation_consistent,
        euler_characteristic: euler,
        genus_total,
        signed_volume: vol,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chains_open_and_closed() {
        // an open chain 0-1-2 and a triangle loop 5-6-7
        let e = [[1, 2], [0, 1], [5, 6], [6, 7], [7, 5]];
        let mut c = chain_edges(&e);
        c.sort();
        assert_eq!(c, vec![(vec![0, 1, 2], false), (vec![5, 6, 7], true)]);
    }

    #[test]
    fn tetrahedron_topology() {
        let m = TriMesh {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            faces: vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
        };
        let t = topology(&m);
        assert!(t.watertight && t.orientation_consistent);
        assert_eq!(
            (t.edges, t.euler_characteristic, t.genus_total),
            (6, 2, Some(0))
        );
        assert!((t.signed_volume - 1.0 / 6.0).abs() < 1e-15);
        let (sharp, border) = sharp_and_border_edges(&m, 25.0);
        assert_eq!((sharp.len(), border.len()), (6, 0));
    }
}
