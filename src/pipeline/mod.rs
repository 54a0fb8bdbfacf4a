//! Stage orchestration: runs the library's stages in order.
//!
//! [`local`] is the in-memory path: one point set, one patch graph, one
//! mesh. It needs the whole input in memory and is what `reconstruct` runs
//! when the input fits the memory budget. [`tiled`] is the out-of-core
//! path after bucket: per-tile patch graphs, stitch, mesh.

pub mod local;
pub mod slurm;
pub mod tiled;
pub mod tiled_mesh;
pub mod weld;

pub use local::{reconstruct_points, Reconstruction, RunReport};
