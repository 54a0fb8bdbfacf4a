//! Analytic surfaces for testing and benchmarking the mesher without a patch
//! graph: a sphere, a box (closed or without its top), a flat rectangular
//! sheet and an open cylinder, each with its exact feature lines.
//!
//! Each mimics what the patch graph offers the mesher: pieces that are
//! smooth (one per box face), projection that extrapolates a piece past its
//! edge when given it as a hint (as an LSF does), and `None` far from the
//! surface.

use crate::geom::{Bounds3, FeatureSet, LineKind, Polyline};

use super::vec3::{add, normalize, scale, sub, V3};
use super::Surface;

/// A sphere; one piece.
#[derive(Clone, Copy, Debug)]
pub struct Sphere {
    pub center: V3,
    pub radius: f64,
}

impl Surface for Sphere {
    fn project(&self, p: V3, _hint: Option<u32>) -> Option<(V3, V3, u32)> {
        let n = normalize(sub(p, self.center))?;
        Some((add(self.center, scale(n, self.radius)), n, 0))
    }
    fn connected(&self, _a: u32, _b: u32) -> bool {
        true
    }
    fn bounds(&self) -> Bounds3 {
        let r = self.radius;
        let c = self.center;
        Bounds3 {
            min: [c[0] - r, c[1] - r, c[2] - r],
            max: [c[0] + r, c[1] + r, c[2] + r],
        }
    }
}

/// An axis-aligned box. Pieces are faces: 2·axis + (0 for min, 1 for max).
/// Faces are connected only to themselves. With `open_top` the +z face is
/// missing and its rim is a border.
#[derive(Clone, Copy, Debug)]
pub struct Cuboid {
    pub min: V3,
    pub max: V3,
    pub open_top: bool,
}

impl Cuboid {
    fn has_face(&self, f: u32) -> bool {
        f < 6 && !(self.open_top && f == 5)
    }

    /// Projection onto the (unbounded) plane of face f.
    fn onto(&self, f: u32, p: V3) -> (V3, V3) {
        let axis = (f / 2) as usize;
        let mut q = p;
        let mut n = [0.0; 3];
        if f.is_multiple_of(2) {
            q[axis] = self.min[axis];
            n[axis] = -1.0;
        } else {
            q[axis] = self.max[axis];
            n[axis] = 1.0;
        }
        (q, n)
    }

    /// 12 edges (creases, or borders around an open top) and 8 corners.
    pub fn features(&self) -> FeatureSet {
        let (a, b) = (self.min, self.max);
        let corner = |i: usize| -> V3 {
            [
                if i & 1 == 0 { a[0] } else { b[0] },
                if i & 2 == 0 { a[1] } else { b[1] },
                if i & 4 == 0 { a[2] } else { b[2] },
            ]
        };
        let mut lines = Vec::new();
        for i in 0..8usize {
            for bit in [1usize, 2, 4] {
                let j = i | bit;
                if j == i {
                    continue;
                }
                // Top rim: both ends on z = max and the edge along x or y.
                let top = i & 4 != 0 && j & 4 != 0;
                let kind = if self.open_top && top {
                    LineKind::Border
                } else {
                    LineKind::Crease
                };
                lines.push(Polyline {
                    kind,
                    points: vec![corner(i), corner(j)],
                    closed: false,
                });
            }
        }
        FeatureSet {
            lines,
            corners: (0..8).map(corner).collect(),
        }
    }
}

impl Surface for Cuboid {
    fn project(&self, p: V3, hint: Option<u32>) -> Option<(V3, V3, u32)> {
        if let Some(f) = hint.filter(|&f| self.has_face(f)) {
            let (q, n) = self.onto(f, p);
            return Some((q, n, f));
        }
        let mut best: Option<(f64, u32)> = None;
        for f in (0..6).filter(|&f| self.has_face(f)) {
            let (mut q, _) = self.onto(f, p);
            for i in 0..3 {
                q[i] = q[i].clamp(self.min[i], self.max[i]);
            }
            let d = super::vec3::dist(p, q);
            if best.is_none_or(|b| d < b.0) {
                best = Some((d, f));
            }
        }
        let (_, f) = best?;
        let (mut q, n) = self.onto(f, p);
        for i in 0..3 {
            q[i] = q[i].clamp(self.min[i], self.max[i]);
        }
        Some((q, n, f))
    }
    fn connected(&self, a: u32, b: u32) -> bool {
        a == b
    }
    fn bounds(&self) -> Bounds3 {
        Bounds3 {
            min: self.min,
            max: self.max,
        }
    }
}

/// A flat rectangle z = `z` over [min, max] in x and y; one piece. Points
/// more than `margin` outside the rectangle do not project (the data ends).
#[derive(Clone, Copy, Debug)]
pub struct Sheet {
    pub min: [f64; 2],
    pub max: [f64; 2],
    pub z: f64,
    pub margin: f64,
}

impl Sheet {
    /// The rectangle's rim as one closed border line, corners included.
    pub fn features(&self) -> FeatureSet {
        let (a, b, z) = (self.min, self.max, self.z);
        let c = vec![
            [a[0], a[1], z],
            [b[0], a[1], z],
            [b[0], b[1], z],
            [a[0], b[1], z],
        ];
        FeatureSet {
            lines: vec![Polyline {
                kind: LineKind::Border,
                points: c.clone(),
                closed: true,
            }],
            corners: c,
        }
    }
}

impl Surface for Sheet {
    fn project(&self, p: V3, _hint: Option<u32>) -> Option<(V3, V3, u32)> {
        for i in 0..2 {
            if p[i] < self.min[i] - self.margin || p[i] > self.max[i] + self.margin {
                return None;
            }
        }
        Some(([p[0], p[1], self.z], [0.0, 0.0, 1.0], 0))
    }
    fn connected(&self, _a: u32, _b: u32) -> bool {
        true
    }
    fn bounds(&self) -> Bounds3 {
        Bounds3 {
            min: [self.min[0], self.min[1], self.z],
            max: [self.max[0], self.max[1], self.z],
        }
    }
}

/// An open tube around the z axis through `center`, for z in [z0, z1];
/// one piece. Its two rims are borders.
#[derive(Clone, Copy, Debug)]
pub struct Cylinder {
    pub center: [f64; 2],
    pub radius: f64,
    pub z0: f64,
    pub z1: f64,
}

impl Cylinder {
    /// The two rims as closed border polylines of `segments` points each.
    pub fn features(&self, segments: usize) -> FeatureSet {
        let rim = |z: f64| Polyline {
            kind: LineKind::Border,
            points: (0..segments)
                .map(|k| {
                    let t = 2.0 * std::f64::consts::PI * k as f64 / segments as f64;
                    [
                        self.center[0] + self.radius * t.cos(),
                        self.center[1] + self.radius * t.sin(),
                        z,
                    ]
                })
                .collect(),
            closed: true,
        };
        FeatureSet {
            lines: vec![rim(self.z0), rim(self.z1)],
            corners: Vec::new(),
        }
    }
}

impl Surface for Cylinder {
    fn project(&self, p: V3, _hint: Option<u32>) -> Option<(V3, V3, u32)> {
        let m = 0.25 * self.radius;
        if p[2] < self.z0 - m || p[2] > self.z1 + m {
            return None;
        }
        let n = normalize([p[0] - self.center[0], p[1] - self.center[1], 0.0])?;
        let q = [
            self.center[0] + self.radius * n[0],
            self.center[1] + self.radius * n[1],
            p[2],
        ];
        Some((q, n, 0))
    }
    fn connected(&self, _a: u32, _b: u32) -> bool {
        true
    }
    fn bounds(&self) -> Bounds3 {
        let (c, r) = (self.center, self.radius);
        Bounds3 {
            min: [c[0] - r, c[1] - r, self.z0],
            max: [c[0] + r, c[1] + r, self.z1],
        }
    }
}

/// Another analytic surface moved by a rotation and a shift:
/// world = R · local + shift. Lets tests use arbitrary orientations.
#[derive(Clone, Copy, Debug)]
pub struct Rigid<S> {
    pub inner: S,
    /// Row-major rotation matrix.
    pub rot: [[f64; 3]; 3],
    pub shift: V3,
}

impl<S> Rigid<S> {
    /// Rotation by Euler angles (radians) about z, then y, then x.
    pub fn new(inner: S, angles: V3, shift: V3) -> Rigid<S> {
        let (sx, cx) = angles[0].sin_cos();
        let (sy, cy) = angles[1].sin_cos();
        let (sz, cz) = angles[2].sin_cos();
        let rx = [[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]];
        let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
        let rz = [[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]];
        let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| -> [[f64; 3]; 3] {
            let mut m = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
                }
            }
            m
        };
        Rigid {
            inner,
            rot: mul(rx, mul(ry, rz)),
            shift,
        }
    }

    fn rotate(&self, v: V3) -> V3 {
        let r = &self.rot;
        [
            r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
        ]
    }

    /// Local point to world.
    pub fn to_world(&self, p: V3) -> V3 {
        add(self.rotate(p), self.shift)
    }

    /// World point to local.
    pub fn to_local(&self, p: V3) -> V3 {
        let d = sub(p, self.shift);
        let r = &self.rot;
        [
            r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
            r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
            r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
        ]
    }

    /// Feature lines given in local coordinates, moved to world.
    pub fn features(&self, local: &FeatureSet) -> FeatureSet {
        FeatureSet {
            lines: local
                .lines
                .iter()
                .map(|l| Polyline {
                    kind: l.kind,
                    points: l.points.iter().map(|&p| self.to_world(p)).collect(),
                    closed: l.closed,
                })
                .collect(),
            corners: local.corners.iter().map(|&p| self.to_world(p)).collect(),
        }
    }
}

impl<S: Surface> Surface for Rigid<S> {
    fn project(&self, p: V3, hint: Option<u32>) -> Option<(V3, V3, u32)> {
        let (q, n, piece) = self.inner.project(self.to_local(p), hint)?;
        Some((self.to_world(q), self.rotate(n), piece))
    }
    fn connected(&self, a: u32, b: u32) -> bool {
        self.inner.connected(a, b)
    }
    fn bounds(&self) -> Bounds3 {
        let b = self.inner.bounds();
        let mut out = Bounds3::empty();
        if b.is_empty() {
            return out;
        }
        for i in 0..8 {
            let c = [
                if i & 1 == 0 { b.min[0] } else { b.max[0] },
                if i & 2 == 0 { b.min[1] } else { b.max[1] },
                if i & 4 == 0 { b.min[2] } else { b.max[2] },
            ];
            out.extend(self.to_world(c));
        }
        out
    }
}
