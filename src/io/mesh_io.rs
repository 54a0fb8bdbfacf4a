//! Mesh and feature-line files by extension: `.ply` (binary, see
//! [`crate::io::ply_write`] and [`crate::io::ply`]) and `.obj` (text, see
//! [`crate::io::obj`]). Writes are atomic; a failed write leaves neither the
//! file nor a temporary behind (an existing file is left as it was).

use std::path::Path;

use crate::geom::{FeatureSet, TriMesh};
use crate::io::{obj, ply, ply_write, ReadError, WriteError};

/// How to write vertex coordinates, for every mesh/line format.
#[derive(Clone, Debug, Default)]
pub struct MeshWriteOptions {
    /// `None`: coordinates as they are (PLY `double`; OBJ with shortest
    /// round-trip decimals, so they read back bit-identical). `Some(o)`:
    /// coordinates minus `o` (PLY `float`), with `o` recorded in a header
    /// comment (`origin X Y Z`) that the readers here add back.
    pub float_origin: Option<[f64; 3]>,
    /// OGC WKT to record in a header comment.
    pub crs_wkt: Option<String>,
    /// Extra header comments (one line each).
    pub comments: Vec<String>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum MeshFormat {
    Ply,
    Obj,
}

fn ext(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

fn out_format(path: &Path) -> Result<MeshFormat, WriteError> {
    match ext(path).as_str() {
        "ply" => Ok(MeshFormat::Ply),
        "obj" => Ok(MeshFormat::Obj),
        e => Err(WriteError::UnknownFormat {
            path: path.to_path_buf(),
            extension: e.to_string(),
        }),
    }
}

fn in_format(path: &Path) -> Result<MeshFormat, ReadError> {
    match ext(path).as_str() {
        "ply" => Ok(MeshFormat::Ply),
        "obj" => Ok(MeshFormat::Obj),
        e => Err(ReadError::UnknownFormat {
            path: path.to_path_buf(),
            extension: e.to_string(),
        }),
    }
}

/// Writes a triangle mesh as PLY or OBJ, by extension, atomically.
pub fn write_mesh(path: &Path, mesh: &TriMesh, opts: &MeshWriteOptions) -> Result<(), WriteError> {
    match out_format(path)? {
        MeshFormat::Ply => ply_write::write_mesh_ply(path, mesh, opts),
        MeshFormat::Obj => obj::write_mesh_obj(path, mesh, opts),
    }
}

/// Writes feature lines and corners as PLY or OBJ, by extension, atomically.
pub fn write_features(
    path: &Path,
    fs: &FeatureSet,
    opts: &MeshWriteOptions,
) -> Result<(), WriteError> {
    match out_format(path)? {
        MeshFormat::Ply => ply_write::write_features_ply(path, fs, opts),
        MeshFormat::Obj => obj::write_features_obj(path, fs, opts),
    }
}

/// Reads a triangle mesh from PLY (ascii or binary) or OBJ, by extension.
/// Polygons are fanned into triangles; a recorded origin is added back.
pub fn read_mesh(path: &Path) -> Result<TriMesh, ReadError> {
    crate::io::check_file(path)?;
    match in_format(path)? {
        MeshFormat::Ply => ply::read_mesh_ply(path),
        MeshFormat::Obj => obj::read_mesh_obj(path),
    }
}

/// Reads feature lines and corners from PLY or OBJ, by extension.
pub fn read_features(path: &Path) -> Result<FeatureSet, ReadError> {
    crate::io::check_file(path)?;
    match in_format(path)? {
        MeshFormat::Ply => ply::read_features_ply(path),
        MeshFormat::Obj => obj::read_features_obj(path),
    }
}
