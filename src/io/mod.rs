//! Point readers and mesh/line writers for the survey and mesh formats.
//!
//! Owns: turning files into chunks of f64 points ([`PointSource`]) and
//! meshes/feature lines into files, atomically. Knows nothing of geometry
//! processing.

pub mod atomic;
pub mod ply_write;

use std::path::PathBuf;

use crate::geom::Bounds3;

/// A chunk of points handed out by a [`PointSource`]. Coordinates are world
/// coordinates in f64 (scale and offset already applied). Optional columns
/// are either empty or exactly as long as `xyz`.
#[derive(Clone, Debug, Default)]
pub struct PointChunk {
    pub xyz: Vec<[f64; 3]>,
    /// Per-point normals if the file has them.
    pub normals: Vec<[f32; 3]>,
    /// LAS classification if the file has it.
    pub classification: Vec<u8>,
}

impl PointChunk {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }
    pub fn clear(&mut self) {
        self.xyz.clear();
        self.normals.clear();
        self.classification.clear();
    }
}

/// Coordinate reference system carried from input to output, as found in the
/// file. Either field may be absent.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Crs {
    /// OGC WKT (LAS 1.4 WKT VLR, or a PLY comment).
    pub wkt: Option<String>,
    /// Raw GeoTIFF GeoKeyDirectory (VLR 34735) as u16 words.
    pub geotiff_keys: Option<Vec<u16>>,
}

/// Scale and offset: world = offset + scale · integer.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Quantization {
    pub scale: [f64; 3],
    pub offset: [f64; 3],
}

/// What a reader knows about its file before reading points.
#[derive(Clone, Debug)]
pub struct SourceInfo {
    pub path: PathBuf,
    /// "LAS", "LAZ", "PLY", "XYZ".
    pub format: String,
    /// Format version, e.g. "1.4" for LAS, "binary_little_endian 1.0" for PLY.
    pub version: Option<String>,
    /// LAS point data record format.
    pub point_format: Option<u8>,
    /// Number of points the header promises, if it promises one (XYZ does not).
    pub count: Option<u64>,
    /// Bounds from the header, if the format stores them.
    pub bounds: Option<Bounds3>,
    pub quantization: Option<Quantization>,
    pub crs: Option<Crs>,
}

/// A streaming source of points in chunks of bounded size. Memory held by a
/// source does not grow with the file.
pub trait PointSource: Send {
    fn info(&self) -> &SourceInfo;
    /// Clears `chunk` and fills it with up to `max` points. Returns `Ok(false)`
    /// (and an empty chunk) when the source is exhausted.
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError>;
}

/// Errors from reading point files. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Errors from writing outputs. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// A point source over points already in memory (tests, generated scenes).
pub struct MemorySource {
    info: SourceInfo,
    xyz: Vec<[f64; 3]>,
    pos: usize,
}

impl MemorySource {
    pub fn new(name: &str, xyz: Vec<[f64; 3]>) -> MemorySource {
        let mut b = Bounds3::empty();
        for p in &xyz {
            b.extend(*p);
        }
        MemorySource {
            info: SourceInfo {
                path: PathBuf::from(name),
                format: "memory".into(),
                version: None,
                point_format: None,
                count: Some(xyz.len() as u64),
                bounds: Some(b),
                quantization: None,
                crs: None,
            },
            xyz,
            pos: 0,
        }
    }
}

impl PointSource for MemorySource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError> {
        chunk.clear();
        let end = (self.pos + max.max(1)).min(self.xyz.len());
        chunk.xyz.extend_from_slice(&self.xyz[self.pos..end]);
        self.pos = end;
        Ok(!chunk.is_empty())
    }
}
