//! A bounding-volume hierarchy over a mesh's triangles for first-hit ray
//! casting (the simulated scanner). f64 throughout; triangles are hit from
//! either side, as a laser sees any surface it points at.
//!
//! Built once per scene by median splits of triangle centroids along the
//! longest axis; queries are read-only, so one tree serves all threads.

use crate::geom::TriMesh;
use crate::synth::builder::{cross, dot, sub, P3};

/// Triangles per leaf at most.
const LEAF_SIZE: usize = 4;

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: P3,
    hi: P3,
    /// Leaf: first index into `order`; inner node: index of the left child
    /// (the right child follows it).
    first: u32,
    /// Triangles in a leaf; 0 for an inner node.
    count: u32,
}

/// Precomputed triangle: a vertex and two edge vectors.
#[derive(Clone, Copy, Debug)]
struct Tri {
    p0: P3,
    e1: P3,
    e2: P3,
}

/// The first surface a ray meets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) direction.
    pub t: f64,
    /// Face index in the mesh.
    pub face: u32,
}

/// BVH over the triangles of one mesh.
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangles in leaf order.
    tris: Vec<Tri>,
    /// Face index of each entry in `tris`.
    face: Vec<u32>,
}

fn bounds_of(tris: &[Tri], idx: &[u32]) -> (P3, P3) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in idx {
        let t = &tris[i as usize];
        for p in [t.p0, add(t.p0, t.e1), add(t.p0, t.e2)] {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    (lo, hi)
}

fn add(a: P3, b: P3) -> P3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

impl Bvh {
    pub fn new(mesh: &TriMesh) -> Bvh {
        let tris: Vec<Tri> = mesh
            .faces
            .iter()
            .map(|f| {
                let p0 = mesh.vertices[f[0] as usize];
                Tri {
                    p0,
                    e1: sub(mesh.vertices[f[1] as usize], p0),
                    e2: sub(mesh.vertices[f[2] as usize], p0),
                }
            })
            .collect();
        let cent: Vec<P3> = tris
            .iter()
            .map(|t| {
                let s = add(t.e1, t.e2);
                [
                    t.p0[0] + s[0] / 3.0,
                    t.p0[1] + s[1] / 3.0,
                    t.p0[2] + s[2] / 3.0,
                ]
            })
            .collect();
        let mut order: Vec<u32> = (0..tris.len() as u32).collect();
        let mut nodes: Vec<Node> = Vec::with_capacity(2 * tris.len() / LEAF_SIZE + 1);
        let (lo, hi) = bounds_of(&tris, &order);
        nodes.push(Node {
            lo,
            hi,
            first: 0,
            count: order.len() as u32,
        });
        // (node, start, end) ranges of `order` still to split
        let mut stack = vec![(0usize, 0usize, order.len())];
        while let Some((ni, s, e)) = stack.pop() {
            if e - s <= LEAF_SIZE {
                continue;
            }
            let slice = &mut order[s..e];
            let mut clo = [f64::INFINITY; 3];
            let mut chi = [f64::NEG_INFINITY; 3];
            for &i in slice.iter() {
                for k in 0..3 {
                    clo[k] = clo[k].min(cent[i as usize][k]);
                    chi[k] = chi[k].max(cent[i as usize][k]);
                }
            }
            let ext = [chi[0] - clo[0], chi[1] - clo[1], chi[2] - clo[2]];
            let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
                0
            } else if ext[1] >= ext[2] {
                1
            } else {
                2
            };
            let mid = slice.len() / 2;
            slice.select_nth_unstable_by(mid, |&a, &b| {
                cent[a as usize][axis].total_cmp(&cent[b as usize][axis])
            });
            let left = nodes.len();
            for (a, b) in [(s, s + mid), (s + mid, e)] {
                let (lo, hi) = bounds_of(&tris, &order[a..b]);
                nodes.push(Node {
                    lo,
                    hi,
                    first: a as u32,
                    count: (b - a) as u32,
                });
            }
            nodes[ni].first = left as u32;
            nodes[ni].count = 0;
            stack.push((left, s, s + mid));
            stack.push((left + 1, s + mid, e));
        }
        let tris_ordered = order.iter().map(|&i| tris[i as usize]).collect();
        Bvh {
            nodes,
            tris: tris_ordered,
            face: order,
        }
    }

    /// Entry distance of the ray into a node's box, if it enters before
    /// `tmax`.
    fn enter(n: &Node, o: P3, inv: P3, tmax: f64) -> Option<f64> {
        let mut t0 = 0.0f64;
        let mut t1 = tmax;
        for k in 0..3 {
            let a = (n.lo[k] - o[k]) * inv[k];
            let b = (n.hi[k] - o[k]) * inv[k];
            let (a, b) = if a <= b { (a, b) } else { (b, a) };
            // NaN (0 · inf when the origin lies on a slab plane) must not
            // reject the box: max/min ignore a NaN operand.
            t0 = t0.max(a);
            t1 = t1.min(b);
            if t0 > t1 {
                return None;
            }
        }
        Some(t0)
    }

    /// The nearest hit along the unit direction `d` from `o` with
    /// `1e-9 < t < tmax`.
    pub fn first_hit(&self, o: P3, d: P3, tmax: f64) -> Option<Hit> {
        if self.tris.is_empty() {
            return None;
        }
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut best: Option<Hit> = None;
        let mut tbest = tmax;
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        if Self::enter(&self.nodes[0], o, inv, tbest).is_some() {
            stack.push(0);
        }
        while let Some(ni) = stack.pop() {
            let n = &self.nodes[ni as usize];
            if n.count > 0 {
                let s = n.first as usize;
                for k in s..s + n.count as usize {
                    let tr = &self.tris[k];
                    if let Some(t) = intersect(tr, o, d) {
                        if t < tbest {
                            tbest = t;
                            best = Some(Hit {
                                t,
                                face: self.face[k],
                            });
                        }
                    }
                }
                continue;
            }
            let (l, r) = (n.first, n.first + 1);
            let tl = Self::enter(&self.nodes[l as usize], o, inv, tbest);
            let tr = Self::enter(&self.nodes[r as usize], o, inv, tbest);
            match (tl, tr) {
                (Some(a), Some(b)) => {
                    // nearer child on top of the stack
                    if a <= b {
                        stack.push(r);
                        stack.push(l);
                    } else {
                        stack.push(l);
                        stack.push(r);
                    }
                }
                (Some(_), None) => stack.push(l),
                (None, Some(_)) => stack.push(r),
                (None, None) => {}
            }
        }
        best
    }
}

/// Möller–Trumbore, both sides, edges inclusive (a ray through a shared
/// edge hits one of its triangles, so nothing leaks between faces).
fn intersect(tr: &Tri, o: P3, d: P3) -> Option<f64> {
    let p = cross(d, tr.e2);
    let det = dot(tr.e1, p);
    let scale = dot(tr.e1, tr.e1).max(dot(tr.e2, tr.e2));
    if det.abs() <= 1e-14 * scale {
        return None;
    }
    let inv = 1.0 / det;
    let tv = sub(o, tr.p0);
    let u = dot(tv, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = cross(tv, tr.e1);
    let v = dot(d, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = dot(tr.e2, q) * inv;
    (t > 1e-9).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_mesh(n: usize) -> TriMesh {
        // an n×n grid of unit squares in z = 0
        let mut m = TriMesh::default();
        for j in 0..=n {
            for i in 0..=n {
                m.vertices.push([i as f64, j as f64, 0.0]);
            }
        }
        let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        for j in 0..n {
            for i in 0..n {
                m.faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                m.faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        m
    }

    #[test]
    fn matches_brute_force() {
        let m = grid_mesh(20);
        let bvh = Bvh::new(&m);
        let tris: Vec<Tri> = (0..m.faces.len())
            .map(|k| bvh.tris[bvh.face.iter().position(|&f| f as usize == k).unwrap()])
            .collect();
        for k in 0..400 {
            let x = 0.05 + (k % 20) as f64 * 1.013;
            let y = 0.07 + (k / 20) as f64 * 0.991;
            let o = [x, y, 5.0];
            let d = crate::synth::builder::normalize([0.1, -0.05, -1.0]);
            let h = bvh.first_hit(o, d, 100.0);
            let brute = tris
                .iter()
                .enumerate()
                .filter_map(|(i, t)| intersect(t, o, d).map(|t| (t, i)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            match (h, brute) {
                (Some(h), Some((t, _))) => assert!((h.t - t).abs() < 1e-12),
                (None, None) => {}
                other => panic!("ray {k}: {other:?}"),
            }
        }
        // a ray from below hits the back side; one pointing away misses
        let up = bvh
            .first_hit([3.3, 4.4, -2.0], [0.0, 0.0, 1.0], 10.0)
            .unwrap();
        assert!((up.t - 2.0).abs() < 1e-12);
        assert!(bvh
            .first_hit([3.3, 4.4, -2.0], [0.0, 0.0, -1.0], 10.0)
            .is_none());
        assert!(bvh
            .first_hit([3.3, 4.4, -2.0], [0.0, 0.0, 1.0], 1.5)
            .is_none());
    }
}
