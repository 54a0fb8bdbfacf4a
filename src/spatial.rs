//! Spatial queries shared by every geometry stage: a k-d tree over 3-D points
//! (kiddo) with the handful of queries the algorithm needs, and PCA normals.
//!
//! Owns: neighbour queries and local covariance. Does not own what the
//! neighbours mean; that is for the stages.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

/// A static k-d tree over a point slice; item ids are indices into it.
pub struct KdIndex {
    tree: Option<ImmutableKdTree<f64, 3>>,
    len: usize,
}

impl KdIndex {
    /// Builds the index. An empty slice gives an index that answers nothing.
    pub fn new(points: &[[f64; 3]]) -> KdIndex {
        let tree = if points.is_empty() {
            None
        } else {
            ImmutableKdTree::new_from_slice(points).ok()
        };
        KdIndex {
            tree,
            len: points.len(),
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Nearest point: (index, distance).
    pub fn nearest(&self, q: &[f64; 3]) -> Option<(usize, f64)> {
        let tree = self.tree.as_ref()?;
        let r = tree
            .query(q)
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        Some((r.item as usize, r.distance.sqrt()))
    }

    /// Up to `k` nearest points, sorted by distance: (index, distance).
    pub fn nearest_k(&self, q: &[f64; 3], k: usize) -> Vec<(usize, f64)> {
        let (Some(tree), Some(k)) = (self.tree.as_ref(), NonZeroUsize::new(k)) else {
            return Vec::new();
        };
        tree.query(q)
            .nearest_n::<SquaredEuclidean<f64>>(k)
            .execute()
            .into_iter()
            .map(|r| (r.item as usize, r.distance.sqrt()))
            .collect()
    }

    /// All points within `radius` (inclusive), in index order so results do
    /// not depend on tree internals: (index, distance).
    pub fn within(&self, q: &[f64; 3], radius: f64) -> Vec<(usize, f64)> {
        let Some(tree) = self.tree.as_ref() else {
            return Vec::new();
        };
        let mut v: Vec<(usize, f64)> = tree
            .query(q)
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .unsorted()
            .execute()
            .into_iter()
            .map(|r| (r.item as usize, r.distance.sqrt()))
            .collect();
        v.sort_unstable_by_key(|a| a.0);
        v
    }
}

/// Centroid and covariance eigen-decomposition (ascending) of a point set,
/// accumulated about the first point so large offsets cancel before
/// squaring. `None` for fewer than 3 points or non-finite input.
pub fn pca(pts: &[[f64; 3]]) -> Option<([f64; 3], [f64; 3], Matrix3<f64>)> {
    if pts.len() < 3 {
        return None;
    }
    let r = Vector3::from(pts[0]);
    let mut s = Vector3::zeros();
    let mut m = Matrix3::zeros();
    for p in pts {
        let d = Vector3::from(*p) - r;
        s += d;
        m += d * d.transpose();
    }
    let n = pts.len() as f64;
    let mean = s / n;
    let cov = m / n - mean * mean.transpose();
    if !cov.iter().all(|x| x.is_finite()) {
        return None;
    }
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let vals = [
        eig.eigenvalues[order[0]],
        eig.eigenvalues[order[1]],
        eig.eigenvalues[order[2]],
    ];
    let vecs = Matrix3::from_columns(&[
        eig.eigenvectors.column(order[0]).into_owned(),
        eig.eigenvectors.column(order[1]).into_owned(),
        eig.eigenvectors.column(order[2]).into_owned(),
    ]);
    Some(((r + mean).into(), vals, vecs))
}

/// PCA normal per point over the neighbours within `radius` (falling back to
/// the 8 nearest when the ball holds fewer than 3 points). Normals are
/// unoriented: sign is chosen so the normal points toward +z where possible,
/// which is arbitrary but deterministic.
pub fn pca_normals(points: &[[f64; 3]], index: &KdIndex, radius: f64) -> Vec<[f64; 3]> {
    points
        .par_iter()
        .map(|q| {
            let mut nb = index.within(q, radius);
            if nb.len() < 3 {
                nb = index.nearest_k(q, 8);
            }
            let pts: Vec<[f64; 3]> = nb.iter().map(|&(i, _)| points[i]).collect();
            match pca(&pts) {
                Some((_, _, vecs)) => {
                    let n = vecs.column(0);
                    let s = if n[2] < 0.0 { -1.0 } else { 1.0 };
                    [s * n[0], s * n[1], s * n[2]]
                }
                None => [0.0, 0.0, 1.0],
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queries_on_a_grid() {
        let pts: Vec<[f64; 3]> = (0..10)
            .flat_map(|i| (0..10).map(move |j| [i as f64, j as f64, 0.0]))
            .collect();
        let idx = KdIndex::new(&pts);
        assert_eq!(idx.nearest(&[3.1, 4.2, 0.3]).unwrap().0, 34);
        assert_eq!(idx.within(&[5.0, 5.0, 0.0], 1.0).len(), 5);
        assert_eq!(idx.nearest_k(&[0.0, 0.0, 0.0], 3).len(), 3);
        let n = pca_normals(&pts, &idx, 1.5);
        assert!(n.iter().all(|n| (n[2] - 1.0).abs() < 1e-12));
        assert!(KdIndex::new(&[]).nearest(&[0.0; 3]).is_none());
    }
}
