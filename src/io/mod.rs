//! Point readers and mesh/line writers for the survey and mesh formats.
//!
//! Owns: turning files into chunks of f64 points ([`PointSource`], opened by
//! extension with [`open_points`]), describing point files ([`describe`]),
//! and reading/writing meshes and feature lines ([`write_mesh`],
//! [`write_features`], [`read_mesh`], [`read_features`]), every write atomic.
//! Knows nothing of geometry processing.
//!
//! Formats: LAS 1.0–1.4 and LAZ (incl. COPC, read as plain LAZ) through the
//! `las` crate ([`las`]), PLY point clouds and meshes ([`ply`]), PCL's PCD
//! ([`pcd`]), XYZ/TXT/PTS text ([`xyz`]), OBJ meshes and lines ([`obj`]).

pub mod atomic;
pub mod crs;
pub mod describe;
pub mod las;
pub mod mesh_io;
pub mod obj;
pub mod pcd;
pub mod ply;
pub mod ply_write;
pub mod xyz;

use std::path::{Path, PathBuf};

pub use describe::{describe, ClassCount, FileReport};
pub use mesh_io::{
    check_mesh_output, features_file, mesh_file, read_features, read_mesh, write_features,
    write_mesh, MeshWriteOptions, MeshWriter,
};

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
    /// Whole records the file holds past the header's point count
    /// (uncompressed LAS, before any EVLRs): a writer that did not update
    /// the count. The reader reads what the header promises, as PDAL and
    /// LAStools do, and says so through this; 0 elsewhere.
    pub uncounted: u64,
}

/// The warning for a file holding `uncounted` whole records past the
/// `header_count` its header gives ([`SourceInfo::uncounted`]).
pub fn uncounted_warning(path: &Path, header_count: Option<u64>, uncounted: u64) -> String {
    let n = header_count.unwrap_or(0);
    format!(
        "{}: its header counts {n} points but the file holds {uncounted} more records after them; \
         only the {n} are read (the writer did not update the count; to use them, repair the \
         header, e.g. with LAStools' lasinfo -repair)",
        path.display()
    )
}

/// A streaming source of points in chunks of bounded size. Memory held by a
/// source does not grow with the file.
pub trait PointSource: Send {
    fn info(&self) -> &SourceInfo;
    /// Clears `chunk` and fills it with up to `max` points. Returns `Ok(false)`
    /// (and an empty chunk) when the source is exhausted.
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<bool, ReadError>;
}

/// Errors from reading point, mesh and line files. Every variant names the
/// file and carries the offending values; every message is one line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: is a directory, not a file")]
    NotAFile { path: PathBuf },
    #[error("{path}: file is empty")]
    Empty { path: PathBuf },
    #[error(
        "{path}: unknown file extension {extension:?} (expected .las, .laz, .ply, .pcd, .xyz, .txt or .pts)"
    )]
    UnknownFormat { path: PathBuf, extension: String },
    #[error("{path}: unknown mesh file extension {extension:?} (expected .ply or .obj)")]
    UnknownMeshFormat { path: PathBuf, extension: String },
    #[error("{path}: bad header: {reason}")]
    BadHeader { path: PathBuf, reason: String },
    #[error("{path}: truncated: header says {promised} points, file holds {found}")]
    Truncated {
        path: PathBuf,
        promised: u64,
        found: u64,
    },
    #[error("{path}: non-finite coordinate at {line_or_index}")]
    NonFinite {
        path: PathBuf,
        line_or_index: String,
    },
    #[error("{path}: line {line}: {reason}")]
    BadLine {
        path: PathBuf,
        line: u64,
        reason: String,
    },
    #[error("{path}: {reason}")]
    BadData { path: PathBuf, reason: String },
    #[error("{path}: {source}")]
    Las {
        path: PathBuf,
        #[source]
        source: ::las::Error,
    },
    #[error(
        "{path}: LAZ data is corrupt or truncated: decoding {} (of {promised}) failed: {source}",
        span(*.first, *.end)
    )]
    LazDecode {
        path: PathBuf,
        first: u64,
        end: u64,
        promised: u64,
        #[source]
        source: laz::LasZipError,
    },
    #[error(
        "{path}: a classification filter was given but {format} files carry no classification"
    )]
    NoClassification { path: PathBuf, format: String },
}

/// "point 7" or "points 0..1065" for error messages.
fn span(first: u64, end: u64) -> String {
    if end == first + 1 {
        format!("point {first}")
    } else {
        format!("points {first}..{end}")
    }
}

impl ReadError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> ReadError {
        ReadError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
    pub(crate) fn header(path: &Path, reason: impl Into<String>) -> ReadError {
        ReadError::BadHeader {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
    pub(crate) fn data(path: &Path, reason: impl Into<String>) -> ReadError {
        ReadError::BadData {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
    pub(crate) fn line(path: &Path, line: u64, reason: impl Into<String>) -> ReadError {
        ReadError::BadLine {
            path: path.to_path_buf(),
            line,
            reason: reason.into(),
        }
    }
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
    #[error("{path}: unknown output extension {extension:?} (expected .ply or .obj)")]
    UnknownFormat { path: PathBuf, extension: String },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

/// What to read. `Default` reads every point.
#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    /// LAS classification codes to keep; empty keeps every point. Filtering
    /// happens while decoding (LAS/LAZ, and PCD files with a classification
    /// field). Formats without classification refuse a
    /// non-empty filter ([`ReadError::NoClassification`]).
    pub classes: Vec<u8>,
}

/// The point formats [`open_points`] knows, chosen by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointFormat {
    Las,
    Laz,
    Ply,
    Pcd,
    Xyz,
}

impl PointFormat {
    /// The format for `path` by its extension (case-insensitive); `.copc.laz`
    /// is LAZ.
    pub fn from_path(path: &Path) -> Result<PointFormat, ReadError> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "las" => Ok(PointFormat::Las),
            "laz" => Ok(PointFormat::Laz),
            "ply" => Ok(PointFormat::Ply),
            "pcd" => Ok(PointFormat::Pcd),
            "xyz" | "txt" | "pts" => Ok(PointFormat::Xyz),
            _ => Err(ReadError::UnknownFormat {
                path: path.to_path_buf(),
                extension: ext,
            }),
        }
    }
}

/// Checks that `path` is a readable, non-empty regular file and returns its
/// length. Directories are refused here because `File::open` accepts them on
/// Unix and the failure would only show up as a confusing read error later.
pub(crate) fn check_file(path: &Path) -> Result<u64, ReadError> {
    let meta = std::fs::metadata(path).map_err(|e| ReadError::io(path, e))?;
    if meta.is_dir() {
        return Err(ReadError::NotAFile {
            path: path.to_path_buf(),
        });
    }
    if meta.len() == 0 {
        return Err(ReadError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(meta.len())
}

/// Opens a point file as a streaming [`PointSource`], choosing the reader by
/// extension (case-insensitive): `.las`, `.laz` (and `.copc.laz`), `.ply`,
/// `.pcd`, `.xyz`/`.txt`/`.pts`. The header is read and checked here, so a file whose
/// header promises more points than it holds fails at open.
pub fn open_points(path: &Path, opts: &ReadOptions) -> Result<Box<dyn PointSource>, ReadError> {
    let format = PointFormat::from_path(path)?;
    check_file(path)?;
    match format {
        PointFormat::Las | PointFormat::Laz => Ok(Box::new(las::LasSource::open(path, opts)?)),
        PointFormat::Ply => {
            no_filter(path, opts, "PLY")?;
            ply::open_ply_points(path)
        }
        PointFormat::Pcd => Ok(Box::new(pcd::PcdSource::open(path, opts)?)),
        PointFormat::Xyz => {
            no_filter(path, opts, "XYZ")?;
            Ok(Box::new(xyz::XyzSource::open(path)?))
        }
    }
}

fn no_filter(path: &Path, opts: &ReadOptions, format: &str) -> Result<(), ReadError> {
    if opts.classes.is_empty() {
        Ok(())
    } else {
        Err(ReadError::NoClassification {
            path: path.to_path_buf(),
            format: format.into(),
        })
    }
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
                uncounted: 0,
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
