//! patchgraph: feature-preserving, out-of-core surface reconstruction from
//! laser scans, after Jenke, Wand and Straßer, "Patch-Graph Reconstruction for
//! Piecewise Smooth Surfaces" (VMV 2008).
//!
//! The crate is laid out as the pipeline reads, top to bottom:
//!
//! - [`config`]: the one parameter struct and its TOML form.
//! - [`geom`]: small value types shared by every stage (bounds, meshes,
//!   feature lines). No algorithms.
//! - [`io`]: point readers (LAS/LAZ, PLY, XYZ) and mesh/line writers. Knows
//!   nothing of geometry processing.
//! - [`synth`]: analytic test scenes with ground truth (the generator).
//! - [`patch`]: the patch graph of one in-memory tile (§3.1–3.3).
//! - [`feature`]: creases, corners and borders (§3.4–3.5).
//! - [`mesh`]: projection operator and front-growing mesher (§3.6).
//! - [`tiling`]: scan, plan, bucket: the out-of-core split into tiles.
//! - [`pipeline`]: stage orchestration.
//! - [`stitch`]: tile results → one global patch graph (the tiled path).
//! - [`spatial`]: k-d tree queries and PCA normals shared by the geometry stages.
//! - [`render`]: a software rasterizer for looking at meshes and feature lines.
//! - [`progress`]: the observer through which the library reports progress;
//!   the library itself never prints.

// Geometry code indexes coordinates by axis (`for i in 0..3`); rewriting
// that as iterator chains hides the arithmetic it is about.
#![allow(clippy::needless_range_loop)]

pub mod config;
pub mod error;
pub mod feature;
pub mod geom;
pub mod io;
pub mod mesh;
pub mod patch;
pub mod pipeline;
pub mod progress;
pub mod render;
pub mod spatial;
pub mod stitch;
pub mod synth;
pub mod tiling;

pub use config::Config;
pub use error::{Error, Result};
