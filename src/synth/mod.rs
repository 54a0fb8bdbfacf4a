//! Analytic scenes with known sharp edges and borders, sampled uniformly or
//! by a simulated terrestrial scanner: the project's own test-input
//! generator, the Rust twin of the judge's `gen.py`.
//!
//! Owns: building ground-truth meshes ([`Scene::build`]), deriving their
//! sharp and border edges ([`gt`]), sampling points ([`sample`]: uniform by
//! area, or TLS ray casting through [`bvh`]) and writing a scene directory in
//! the judge's layout ([`write`]). It does not read point files and knows
//! nothing of the reconstruction stages.
//!
//! In memory, for tests of other stages:
//!
//! ```
//! use patchgraph::synth::{sample_uniform, Scene, SceneKind, SceneParams};
//! let scene = Scene::build(SceneKind::Cube, &SceneParams::default()).unwrap();
//! assert_eq!(scene.sharp_edges.len(), 12);
//! let pts = sample_uniform(&scene, 1000, 0.001 * scene.diag, 7);
//! assert_eq!(pts.len(), 1000);
//! ```
//!
//! Scenes live in a local frame (metres, bbox centred on x = y = 0, min
//! z = 0). Files are written in the world frame = local + offset.

pub mod builder;
pub mod bvh;
pub mod gt;
pub mod sample;
pub mod scenes;
pub mod write;

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::geom::{Bounds3, FeatureSet, LineKind, Polyline, TriMesh};
use crate::io::WriteError;

pub use gt::{chain_edges, face_normals, sharp_and_border_edges, topology, GtEdge, Topology};
pub use sample::{
    collect_all, sample_tls, sample_uniform, sample_uniform_with_normals, Chained, ChunkedSampler,
    NoiseDir, OutlierSampler, SampleChunk, Station, TlsParams, TlsSampler, UniformSampler,
};
pub use write::{generate, GenOptions, GenReport, PointFormat};

/// Errors of the generator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthError {
    #[error("unknown scene {name:?}; choose from {}", SceneKind::NAMES.join(", "))]
    UnknownScene { name: String },
    #[error(
        "scene {scene}: earcut made {triangles} triangles for a polygon of {vertices} vertices \
         and {holes} holes, expected {expected} (repeated or collinear ring points?)"
    )]
    Triangulation {
        scene: &'static str,
        vertices: usize,
        holes: usize,
        triangles: usize,
        expected: usize,
    },
    #[error("{name} = {value}: {reason}")]
    InvalidParam {
        name: &'static str,
        value: String,
        reason: &'static str,
    },
    #[error("TLS: no station sees any part of scene {scene} (pilot scan had no valid returns)")]
    NoHits { scene: String },
    #[error("{path}: point count {written} differs from the {expected} announced in the header")]
    CountMismatch {
        path: PathBuf,
        written: u64,
        expected: u64,
    },
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error("{path}: LAS/LAZ: {source}")]
    Las {
        path: PathBuf,
        #[source]
        source: las::Error,
    },
}

/// The scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// A cube, ~1 m: 12 sharp edges of 90°.
    Cube,
    /// 2 × 1.2 × 0.8 m box with a drilled through-hole, a 45° chamfer and a
    /// 28° wedge.
    Block,
    /// 6–8 steps, a landing and a side wall with a sloped top.
    Stairs,
    /// Roofless room from inside: floor, 4 walls, window, pillar, bench; two
    /// border loops (ceiling, window).
    Room,
    /// A sphere: smooth, no sharp edges.
    Sphere,
    /// 240 × 200 m height field with six buildings; open rim (one loop).
    Terrain,
}

impl SceneKind {
    pub const ALL: [SceneKind; 6] = [
        SceneKind::Cube,
        SceneKind::Block,
        SceneKind::Stairs,
        SceneKind::Room,
        SceneKind::Sphere,
        SceneKind::Terrain,
    ];
    pub const NAMES: [&'static str; 6] = ["cube", "block", "stairs", "room", "sphere", "terrain"];

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// Closed solids are watertight; the others are open surfaces.
    pub fn is_solid(self) -> bool {
        !matches!(self, SceneKind::Room | SceneKind::Terrain)
    }

    /// How the seeded rotation is applied, as in the judge: full for the
    /// parts, about z for stairs and room, none for terrain (a LiDAR tile is
    /// axis-aligned).
    fn rotation_kind(self) -> Rotation {
        match self {
            SceneKind::Cube | SceneKind::Block | SceneKind::Sphere => Rotation::Full,
            SceneKind::Stairs | SceneKind::Room => Rotation::AboutZ,
            SceneKind::Terrain => Rotation::None,
        }
    }
}

enum Rotation {
    Full,
    AboutZ,
    None,
}

impl fmt::Display for SceneKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SceneKind {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, SynthError> {
        let s = s.to_ascii_lowercase();
        let s = match s.as_str() {
            "terrain+buildings" | "terrain_buildings" => "terrain",
            other => other,
        };
        SceneKind::NAMES
            .iter()
            .position(|n| *n == s)
            .map(|i| SceneKind::ALL[i])
            .ok_or(SynthError::UnknownScene {
                name: s.to_string(),
            })
    }
}

/// How to build a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneParams {
    /// Seeds the dimensions and the rotation.
    pub seed: u64,
    /// Apply the seeded rotation (see [`SceneKind`]); terrain never rotates.
    pub rotate: bool,
    /// Ground-truth sharp-edge threshold: dihedral angle in degrees.
    pub sharp_deg: f64,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            seed: 1,
            rotate: true,
            sharp_deg: 25.0,
        }
    }
}

/// A ground-truth scene in its local frame.
#[derive(Clone, Debug)]
pub struct Scene {
    pub kind: SceneKind,
    pub params: SceneParams,
    /// Watertight solid (true) or open surface with borders (false).
    pub solid: bool,
    pub mesh: TriMesh,
    /// LAS class per face (1 unclassified, 2 ground, 6 building).
    pub face_class: Vec<u8>,
    /// Mesh edges whose dihedral angle exceeds `params.sharp_deg`.
    pub sharp_edges: Vec<GtEdge>,
    /// Mesh edges with one face (open surfaces only).
    pub border_edges: Vec<GtEdge>,
    pub bounds: Bounds3,
    /// Bounding-box diagonal: the judge's unit of distance.
    pub diag: f64,
    /// Total surface area.
    pub area: f64,
    /// The rotation applied (row-major), identity if none.
    pub rotation: [[f64; 3]; 3],
    /// Scene dimensions as drawn (for scene.json).
    pub dims: serde_json::Value,
    /// Scanner positions inside the scene (room, terrain); empty for parts,
    /// whose stations are placed around them.
    pub inside_stations: Vec<[f64; 3]>,
}

/// SplitMix64 finaliser: decorrelates seeds that differ in a few bits.
pub(crate) fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed from several parts (seed, stream tag, chunk index, ...).
pub(crate) fn seed_of(parts: &[u64]) -> u64 {
    parts.iter().fold(0x5EED_u64, |h, &p| mix(h ^ mix(p)))
}

impl Scene {
    /// Builds `kind` with dimensions and rotation drawn from `params.seed`.
    pub fn build(kind: SceneKind, params: &SceneParams) -> Result<Scene, SynthError> {
        if !(params.sharp_deg > 0.0 && params.sharp_deg < 180.0) {
            return Err(SynthError::InvalidParam {
                name: "sharp_deg",
                value: params.sharp_deg.to_string(),
                reason: "must lie strictly between 0 and 180 degrees",
            });
        }
        let tag = kind.name().bytes().fold(0u64, |h, b| h * 131 + b as u64);
        let mut rng = StdRng::seed_from_u64(seed_of(&[params.seed, tag]));
        let raw = match kind {
            SceneKind::Cube => scenes::cube(&mut rng)?,
            SceneKind::Block => scenes::block(&mut rng)?,
            SceneKind::Stairs => scenes::stairs(&mut rng)?,
            SceneKind::Room => scenes::room(&mut rng)?,
            SceneKind::Sphere => scenes::sphere(&mut rng)?,
            SceneKind::Terrain => scenes::terrain(&mut rng)?,
        };
        let rotation = match (params.rotate, kind.rotation_kind()) {
            (false, _) | (_, Rotation::None) => builder::IDENTITY,
            (true, Rotation::Full) => builder::random_rotation([
                rng.random::<f64>(),
                rng.random::<f64>(),
                rng.random::<f64>(),
            ]),
            (true, Rotation::AboutZ) => {
                builder::rotation_z(std::f64::consts::TAU * rng.random::<f64>())
            }
        };
        let (mut mesh, face_class) = raw.builder.finish();
        let mut stations = raw.stations;
        builder::place(&mut mesh, &rotation, &mut stations);
        let mut bounds = Bounds3::empty();
        for v in &mesh.vertices {
            bounds.extend(*v);
        }
        let (sharp_edges, border_edges) = sharp_and_border_edges(&mesh, params.sharp_deg);
        let area = mesh
            .faces
            .iter()
            .map(|f| {
                0.5 * builder::norm(builder::tri_normal(
                    mesh.vertices[f[0] as usize],
                    mesh.vertices[f[1] as usize],
                    mesh.vertices[f[2] as usize],
                ))
            })
            .sum();
        Ok(Scene {
            kind,
            params: params.clone(),
            solid: kind.is_solid(),
            diag: bounds.diagonal(),
            mesh,
            face_class,
            sharp_edges,
            border_edges,
            bounds,
            area,
            rotation,
            dims: raw.params,
            inside_stations: stations,
        })
    }

    /// Sharp edges as segments.
    pub fn sharp_segments(&self) -> Vec<[[f64; 3]; 2]> {
        self.sharp_edges.iter().map(|e| e.seg).collect()
    }

    /// Border edges as segments.
    pub fn border_segments(&self) -> Vec<[[f64; 3]; 2]> {
        self.border_edges.iter().map(|e| e.seg).collect()
    }

    pub fn sharp_length(&self) -> f64 {
        self.sharp_edges
            .iter()
            .map(GtEdge::length)
            .fold(0.0, |a, b| a + b)
    }

    pub fn border_length(&self) -> f64 {
        self.border_edges
            .iter()
            .map(GtEdge::length)
            .fold(0.0, |a, b| a + b)
    }

    fn polylines(&self, edges: &[GtEdge], kind: LineKind) -> Vec<Polyline> {
        let idx: Vec<[u32; 2]> = edges.iter().map(|e| e.v).collect();
        chain_edges(&idx)
            .into_iter()
            .map(|(vs, closed)| Polyline {
                kind,
                points: vs.iter().map(|&v| self.mesh.vertices[v as usize]).collect(),
                closed,
            })
            .collect()
    }

    /// Ground-truth creases and borders as polylines (corners are not
    /// listed separately: they are the crease polylines' end points).
    pub fn features(&self) -> FeatureSet {
        let mut lines = self.polylines(&self.sharp_edges, LineKind::Crease);
        lines.extend(self.polylines(&self.border_edges, LineKind::Border));
        FeatureSet {
            lines,
            corners: Vec::new(),
        }
    }

    /// Unit normal of every face (outward for solids; for the room, into the
    /// room; for terrain, up).
    pub fn face_normals(&self) -> Vec<[f64; 3]> {
        face_normals(&self.mesh)
    }

    /// The topology report of the ground-truth mesh.
    pub fn topology(&self) -> Topology {
        topology(&self.mesh)
    }
}
