//! Building exact ground-truth meshes from planar polygons and strips.
//!
//! Scenes are assembled face by face. Vertices are welded by their exact bit
//! pattern, so two faces share an edge exactly when the scene code passes the
//! same computed points to both; every scene computes each shared corner once
//! and reuses it. Planar polygons (with holes) are triangulated by `earcut`
//! and oriented to the outward normal the caller states, so closed scenes come
//! out watertight and consistently oriented by construction (and the tests
//! check it).

use std::collections::HashMap;

use crate::geom::TriMesh;
use crate::synth::SynthError;

pub(crate) type P3 = [f64; 3];

pub(crate) fn sub(a: P3, b: P3) -> P3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn add(a: P3, b: P3) -> P3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn scale(a: P3, s: f64) -> P3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub(crate) fn dot(a: P3, b: P3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: P3, b: P3) -> P3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn norm(a: P3) -> f64 {
    dot(a, a).sqrt()
}
pub(crate) fn normalize(a: P3) -> P3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

/// Unnormalised normal of a triangle (length = twice its area).
pub(crate) fn tri_normal(a: P3, b: P3, c: P3) -> P3 {
    cross(sub(b, a), sub(c, a))
}

/// Accumulates welded vertices, triangles and per-face labels.
pub(crate) struct MeshBuilder {
    vertices: Vec<P3>,
    faces: Vec<[u32; 3]>,
    labels: Vec<u8>,
    index: HashMap<[u64; 3], u32>,
    /// Label given to faces added from now on (LAS class codes).
    pub label: u8,
    earcut: earcut::Earcut<f64>,
    scene: &'static str,
}

impl MeshBuilder {
    pub fn new(scene: &'static str) -> MeshBuilder {
        MeshBuilder {
            vertices: Vec::new(),
            faces: Vec::new(),
            labels: Vec::new(),
            index: HashMap::new(),
            label: 1,
            earcut: earcut::Earcut::new(),
            scene,
        }
    }

    /// The index of `p`, adding it if no vertex has exactly these bits.
    pub fn vertex(&mut self, p: P3) -> u32 {
        // +0.0 and -0.0 compare equal but differ in bits; adding 0.0 maps
        // -0.0 to +0.0 and leaves every other value alone.
        let key = [
            (p[0] + 0.0).to_bits(),
            (p[1] + 0.0).to_bits(),
            (p[2] + 0.0).to_bits(),
        ];
        if let Some(&i) = self.index.get(&key) {
            return i;
        }
        let i = self.vertices.len() as u32;
        self.vertices.push(p);
        self.index.insert(key, i);
        i
    }

    pub fn tri_idx(&mut self, t: [u32; 3]) {
        self.faces.push(t);
        self.labels.push(self.label);
    }

    /// A triangle in the given winding (counter-clockwise seen from outside).
    pub fn tri(&mut self, a: P3, b: P3, c: P3) {
        let t = [self.vertex(a), self.vertex(b), self.vertex(c)];
        self.tri_idx(t);
    }

    /// A quad a-b-c-d (counter-clockwise from outside), split along a-c.
    pub fn quad(&mut self, a: P3, b: P3, c: P3, d: P3) {
        self.tri(a, b, c);
        self.tri(a, c, d);
    }

    /// A planar polygon with holes whose front side faces `outward`. Ring
    /// orientation does not matter; the triangles are wound to `outward`.
    /// Rings must not repeat points or have collinear consecutive points
    /// (earcut would drop those, leaving a T-junction): that is checked.
    pub fn polygon(
        &mut self,
        outer: &[P3],
        holes: &[&[P3]],
        outward: P3,
    ) -> Result<(), SynthError> {
        let n = normalize(outward);
        // Any vector not parallel to n gives a basis u, v with u × v = n.
        let helper = if n[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u = normalize(cross(helper, n));
        let v = cross(n, u);
        let mut pts: Vec<P3> = Vec::with_capacity(outer.len());
        pts.extend_from_slice(outer);
        let mut hole_starts: Vec<u32> = Vec::with_capacity(holes.len());
        for h in holes {
            hole_starts.push(pts.len() as u32);
            pts.extend_from_slice(h);
        }
        let flat: Vec<[f64; 2]> = pts.iter().map(|&p| [dot(p, u), dot(p, v)]).collect();
        // Refuse collinear or repeated consecutive ring points up front:
        // earcut may drop them (a T-junction) or make a zero-area triangle.
        let mut starts: Vec<usize> = vec![0];
        starts.extend(hole_starts.iter().map(|&h| h as usize));
        starts.push(pts.len());
        let mut degenerate = 0;
        for w in starts.windows(2) {
            let ring = &flat[w[0]..w[1]];
            let m = ring.len();
            for i in 0..m {
                let (a, b, c) = (ring[(i + m - 1) % m], ring[i], ring[(i + 1) % m]);
                let e1 = [b[0] - a[0], b[1] - a[1]];
                let e2 = [c[0] - b[0], c[1] - b[1]];
                let cr = e1[0] * e2[1] - e1[1] * e2[0];
                let l = e1[0].hypot(e1[1]) * e2[0].hypot(e2[1]);
                if m < 3 || cr.abs() <= 1e-12 * l || l == 0.0 {
                    degenerate += 1;
                }
            }
        }
        let mut tris: Vec<u32> = Vec::new();
        self.earcut
            .earcut(flat.iter().copied(), &hole_starts, &mut tris);
        let expected = pts.len() + 2 * holes.len() - 2;
        if tris.len() != 3 * expected || degenerate > 0 {
            return Err(SynthError::Triangulation {
                scene: self.scene,
                vertices: pts.len(),
                holes: holes.len(),
                triangles: tris.len() / 3,
                expected,
            });
        }
        let idx: Vec<u32> = pts.iter().map(|&p| self.vertex(p)).collect();
        for t in tris.chunks_exact(3) {
            let (a, b, c) = (t[0] as usize, t[1] as usize, t[2] as usize);
            let area2 = (flat[b][0] - flat[a][0]) * (flat[c][1] - flat[a][1])
                - (flat[b][1] - flat[a][1]) * (flat[c][0] - flat[a][0]);
            if area2 >= 0.0 {
                self.tri_idx([idx[a], idx[b], idx[c]]);
            } else {
                self.tri_idx([idx[a], idx[c], idx[b]]);
            }
        }
        Ok(())
    }

    /// Quads between two rings of equal length (closed when `closed`), wound
    /// so that the side `outward_of(i)` faces is the front. `a[i]`, `b[i]`
    /// are corresponding points (e.g. bottom and top of a wall).
    pub fn strip(&mut self, a: &[P3], b: &[P3], closed: bool, front: impl Fn(usize) -> P3) {
        let n = a.len();
        let segs = if closed { n } else { n.saturating_sub(1) };
        for i in 0..segs {
            let j = (i + 1) % n;
            let (p0, p1, q1, q0) = (a[i], a[j], b[j], b[i]);
            let want = front(i);
            if dot(tri_normal(p0, p1, q1), want) >= 0.0 {
                self.quad(p0, p1, q1, q0);
            } else {
                self.quad(p0, q0, q1, p1);
            }
        }
    }

    pub fn finish(self) -> (TriMesh, Vec<u8>) {
        (
            TriMesh {
                vertices: self.vertices,
                faces: self.faces,
            },
            self.labels,
        )
    }
}

/// A 3×3 rotation matrix (row-major).
pub(crate) type Mat3 = [[f64; 3]; 3];

pub(crate) const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

pub(crate) fn mat_apply(m: &Mat3, p: P3) -> P3 {
    [dot(m[0], p), dot(m[1], p), dot(m[2], p)]
}

/// A uniformly random rotation from three uniforms in [0, 1) (Shoemake's
/// unit-quaternion method).
pub(crate) fn random_rotation(u: [f64; 3]) -> Mat3 {
    use std::f64::consts::TAU;
    let (a, b) = ((1.0 - u[0]).sqrt(), u[0].sqrt());
    let (w, x, y, z) = (
        a * (TAU * u[1]).sin(),
        a * (TAU * u[1]).cos(),
        b * (TAU * u[2]).sin(),
        b * (TAU * u[2]).cos(),
    );
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// A rotation by `angle` radians about +z.
pub(crate) fn rotation_z(angle: f64) -> Mat3 {
    let (s, c) = angle.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// Rotates the mesh about its vertex centroid, then moves it so that its
/// bounding box is centred on x = y = 0 with min z = 0 (the judge's local
/// frame). `extra` points (scanner positions) get the same map.
pub(crate) fn place(mesh: &mut TriMesh, rot: &Mat3, extra: &mut [P3]) {
    let n = mesh.vertices.len().max(1) as f64;
    let mut cm = [0.0; 3];
    for v in &mesh.vertices {
        cm = add(cm, *v);
    }
    cm = scale(cm, 1.0 / n);
    let map = |p: P3| add(mat_apply(rot, sub(p, cm)), cm);
    for v in mesh.vertices.iter_mut() {
        *v = map(*v);
    }
    for p in extra.iter_mut() {
        *p = map(*p);
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for v in &mesh.vertices {
        for i in 0..3 {
            lo[i] = lo[i].min(v[i]);
            hi[i] = hi[i].max(v[i]);
        }
    }
    let shift = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]];
    for v in mesh.vertices.iter_mut() {
        *v = sub(*v, shift);
    }
    for p in extra.iter_mut() {
        *p = sub(*p, shift);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_rotation_is_orthonormal() {
        let m = random_rotation([0.3, 0.7, 0.1]);
        for i in 0..3 {
            for j in 0..3 {
                let d = dot(m[i], m[j]);
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-12);
            }
        }
        // proper rotation: det = +1
        let det = dot(m[0], cross(m[1], m[2]));
        assert!((det - 1.0).abs() < 1e-12);
    }

    #[test]
    fn polygon_with_hole_is_wound_outward() {
        let mut b = MeshBuilder::new("test");
        let outer = [
            [0.0, 0.0, 1.0],
            [2.0, 0.0, 1.0],
            [2.0, 2.0, 1.0],
            [0.0, 2.0, 1.0],
        ];
        let hole = [
            [0.5, 0.5, 1.0],
            [1.5, 0.5, 1.0],
            [1.5, 1.5, 1.0],
            [0.5, 1.5, 1.0],
        ];
        b.polygon(&outer, &[&hole], [0.0, 0.0, 1.0]).unwrap();
        let (m, _) = b.finish();
        assert_eq!(m.faces.len(), 8);
        let mut area = 0.0;
        for f in &m.faces {
            let n = tri_normal(
                m.vertices[f[0] as usize],
                m.vertices[f[1] as usize],
                m.vertices[f[2] as usize],
            );
            assert!(n[2] > 0.0);
            area += 0.5 * n[2];
        }
        assert!((area - 3.0).abs() < 1e-12);
    }

    #[test]
    fn collinear_ring_is_refused() {
        let mut b = MeshBuilder::new("test");
        let outer = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
        ];
        assert!(b.polygon(&outer, &[], [0.0, 0.0, 1.0]).is_err());
    }
}
