//! Projection onto the patch graph and the feature-aware front-growing mesher
//! (paper §3.6).
//!
//! The mesher talks to the surface only through [`Surface`], so it can be
//! tested on analytic surfaces and driven by the patch graph alike.

pub mod topology;

use crate::geom::FeatureSet;

/// A surface the mesher can walk on.
pub trait Surface: Sync {
    /// Projects `p` onto the surface, preferring the piece `hint` (the last
    /// patch used) so the front never jumps to a near but disconnected piece.
    /// Returns (point, unit normal, piece id), or `None` if `p` is too far
    /// from any piece.
    fn project(&self, p: [f64; 3], hint: Option<u32>) -> Option<([f64; 3], [f64; 3], u32)>;
    /// True if pieces a and b are the same or topologically connected.
    fn connected(&self, a: u32, b: u32) -> bool;
}

/// What the mesher needs besides the surface.
pub struct MeshInput<'a> {
    pub surface: &'a dyn Surface,
    /// Crease and border lines the mesh must carry as edge chains.
    pub features: &'a FeatureSet,
    /// Target edge length ρ.
    pub edge_length: f64,
    /// Seed points, one per connected component, on smooth parts.
    pub seeds: Vec<[f64; 3]>,
}
