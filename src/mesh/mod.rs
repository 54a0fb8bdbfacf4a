//! Projection onto the patch graph and the feature-aware front-growing mesher
//! (paper §3.6).
//!
//! Owns: the [`Surface`] abstraction the mesher walks on, its patch-graph
//! implementation [`PatchSurface`] (the paper's projection operator), the
//! mesher itself ([`triangulate`], see [`front`] for the algorithm and where
//! it deviates from the paper), seed selection from a patch graph
//! ([`seeds_from_patch_graph`]), analytic test surfaces ([`analytic`]) and the
//! mesh topology checker ([`topology`]). Holes the front leaves are closed
//! afterwards by the repair stage (`repair`). It does not own the patch graph,
//! feature detection, tiling or seams between tiles.
//!
//! The mesher talks to the surface only through [`Surface`], so it can be
//! tested on analytic surfaces and driven by the patch graph alike.

pub mod analytic;
mod chains;
pub mod front;
mod grid;
mod projection;
mod repair;
pub mod seam;
mod thin;
pub mod topology;
mod vec3;

pub use front::{triangulate, MeshError, MeshOptions, MeshResult, MeshStats, VertexKind};
pub use projection::{seeds_from_patch_graph, PatchSurface};
pub(crate) use repair::{
    fill_band_holes, fill_seam_gaps, is_slit, BAND_LONG_MAX_LOOP, CLIP_MARGIN,
    SEAM_GAP_MAX_DIHEDRAL_DEG,
};
pub(crate) use thin::{close_thin_sheets, Seams as ThinSeams, ThinMesh};

use crate::geom::Bounds3;

/// A surface the mesher can walk on. Pieces are numbered; for the patch
/// graph a piece is a patch.
pub trait Surface: Sync {
    /// Projects `p` onto the surface, preferring the piece `hint` (the last
    /// patch used) so the front never jumps to a near but disconnected piece.
    /// Returns (point, unit normal, piece id), or `None` if `p` is too far
    /// from any piece. The normal's sign need not be consistent between
    /// pieces: the mesher orients by its own front.
    fn project(&self, p: [f64; 3], hint: Option<u32>) -> Option<([f64; 3], [f64; 3], u32)>;
    /// True if pieces a and b are the same or topologically connected.
    fn connected(&self, a: u32, b: u32) -> bool;
    /// A box holding the surface; the mesher makes no vertex farther than ρ
    /// outside it. An empty box means no limit.
    fn bounds(&self) -> Bounds3;
    /// How far `p` (on piece `piece`) is from the data that piece was fitted
    /// to: zero on an analytic surface. A patch's LSF runs on past its
    /// points (a floor's under a pillar standing on it), so of two places a
    /// front could put the same sheet, the nearer one is where it is.
    fn data_distance(&self, _p: [f64; 3], _piece: u32) -> f64 {
        0.0
    }
    /// How far `p`, a projected point on `piece`, lies from that piece's
    /// own fitted surface: the blend of neighbouring pieces moves it off,
    /// most where two sheets meet at a crease and the blend cuts the
    /// corner. Zero on an analytic surface (one exact piece).
    fn own_fit_distance(&self, _p: [f64; 3], _piece: u32) -> f64 {
        0.0
    }
    /// Which side of the plane through `m` with normal `n` the data of
    /// `piece`'s sheet near `m` lies on: the mean signed offset along `n`
    /// of that data, `None` where the surface cannot tell (the default: an
    /// analytic surface has no data beside it). The mesher crossing a
    /// crease asks it of the far sheet, whose LSF runs on past the crease
    /// under the near one while its data stops there.
    fn data_side(&self, _piece: u32, _m: [f64; 3], _n: [f64; 3]) -> Option<f64> {
        None
    }
    /// The piece's orientation, where the surface carries one: the id of its
    /// connected component and its normal, oriented consistently across that
    /// component (a patch graph propagates one orientation per component).
    /// `None` (the default) where there is none.
    fn oriented(&self, _piece: u32) -> Option<(u32, [f64; 3])> {
        None
    }
    /// Half the separation of two facing layers of data the piece was
    /// fitted through at once, as far as its fit shows them: zero for a
    /// piece fitted to one layer, and on an analytic surface (see
    /// `thin`, which closes a sheet of such pieces into a thin shell).
    fn layer_offset(&self, _piece: u32) -> f64 {
        0.0
    }
}
