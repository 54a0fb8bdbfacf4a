//! Small value types shared by every stage: axis-aligned bounds, triangle
//! meshes and feature polylines. This module owns data shapes only; the
//! algorithms that make or consume them live in their stage modules.

use serde::{Deserialize, Serialize};

/// An axis-aligned box in f64. `empty()` is the identity for `extend`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bounds3 {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Bounds3 {
    /// The empty box: min = +inf, max = -inf.
    pub fn empty() -> Self {
        Bounds3 {
            min: [f64::INFINITY; 3],
            max: [f64::NEG_INFINITY; 3],
        }
    }

    pub fn is_empty(&self) -> bool {
        (0..3).any(|i| self.min[i] > self.max[i])
    }

    pub fn extend(&mut self, p: [f64; 3]) {
        for i in 0..3 {
            self.min[i] = self.min[i].min(p[i]);
            self.max[i] = self.max[i].max(p[i]);
        }
    }

    pub fn union(&self, o: &Bounds3) -> Bounds3 {
        let mut b = *self;
        for i in 0..3 {
            b.min[i] = b.min[i].min(o.min[i]);
            b.max[i] = b.max[i].max(o.max[i]);
        }
        b
    }

    pub fn extent(&self) -> [f64; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }

    /// Length of the diagonal; 0 for an empty box.
    pub fn diagonal(&self) -> f64 {
        if self.is_empty() {
            return 0.0;
        }
        let e = self.extent();
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
    }

    pub fn center(&self) -> [f64; 3] {
        [
            0.5 * (self.min[0] + self.max[0]),
            0.5 * (self.min[1] + self.max[1]),
            0.5 * (self.min[2] + self.max[2]),
        ]
    }

    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// An indexed triangle mesh with f64 vertices in the coordinates of whoever
/// made it (tile-local inside the pipeline, world coordinates on output).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<[f64; 3]>,
    pub faces: Vec<[u32; 3]>,
}

/// What a feature line follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LineKind {
    /// A crease: the intersection of two smooth pieces.
    Crease,
    /// An open border of the scanned surface.
    Border,
}

/// One polyline; `closed` means the last point connects back to the first.
#[derive(Clone, Debug, PartialEq)]
pub struct Polyline {
    pub kind: LineKind,
    pub points: Vec<[f64; 3]>,
    pub closed: bool,
}

/// Crease and border polylines plus corner points.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FeatureSet {
    pub lines: Vec<Polyline>,
    pub corners: Vec<[f64; 3]>,
}
