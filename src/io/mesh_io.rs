//! Mesh and feature-line files by extension: `.ply` (binary, see
//! [`crate::io::ply_write`] and [`crate::io::ply`]) and `.obj` (text, see
//! [`crate::io::obj`]). Writes are atomic; a failed write leaves neither the
//! file nor a temporary behind (an existing file is left as it was).
//!
//! [`MeshWriter`] writes a mesh whose vertex and face counts are known but
//! whose records arrive in pieces (the streamed tile merge): vertices go
//! straight to the output; faces that arrive before the last vertex wait in
//! an unnamed scratch file next to the output and are appended at the end.
//! [`write_mesh`] is the same writer fed from memory, so both paths write
//! the same bytes. Mesh files get no name before they are complete, so a
//! killed writer leaves nothing ([`AtomicFile::create_hidden`]).

use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use crate::geom::{FeatureSet, TriMesh};
use crate::io::atomic::{anonymous_temp, AtomicFile};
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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum MeshFormat {
    Ply,
    Obj,
}

fn ext(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

/// Checks that `path` names a mesh or feature-line output this crate
/// writes (by extension: `.ply`, `.obj`), before any work is done.
pub fn check_mesh_output(path: &Path) -> Result<(), WriteError> {
    out_format(path).map(|_| ())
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
        e => Err(ReadError::UnknownMeshFormat {
            path: path.to_path_buf(),
            extension: e.to_string(),
        }),
    }
}

/// Writes a triangle mesh as PLY or OBJ, by extension, atomically.
pub fn write_mesh(path: &Path, mesh: &TriMesh, opts: &MeshWriteOptions) -> Result<(), WriteError> {
    mesh_file(path, mesh, opts)?.commit()
}

/// [`write_mesh`] up to the commit: the complete file, not yet under its
/// name (for [`AtomicFile::commit_together`]).
pub fn mesh_file(
    path: &Path,
    mesh: &TriMesh,
    opts: &MeshWriteOptions,
) -> Result<AtomicFile, WriteError> {
    mesh_file_as(path, mesh, opts, out_format(path)?)
}

pub(crate) fn mesh_file_as(
    path: &Path,
    mesh: &TriMesh,
    opts: &MeshWriteOptions,
    format: MeshFormat,
) -> Result<AtomicFile, WriteError> {
    let mut w = MeshWriter::with_format(path, mesh.vertices.len(), mesh.faces.len(), opts, format)?;
    for &p in &mesh.vertices {
        w.vertex(p)?;
    }
    for &f in &mesh.faces {
        w.face(f)?;
    }
    w.finish_unnamed()
}

/// Records buffered before a write to the file.
const BLOCK: usize = 1 << 16;

/// A mesh file (PLY or OBJ, by extension) written record by record, with
/// its counts given up front. Vertices must come in order; faces may come
/// at any time and are written in the order given. Nothing appears under
/// the final name until [`MeshWriter::finish`] succeeds.
pub struct MeshWriter {
    format: MeshFormat,
    opts: MeshWriteOptions,
    out: AtomicFile,
    /// Faces that came before the last vertex, in output encoding.
    spill: Option<BufWriter<File>>,
    buf: Vec<u8>,
    spill_buf: Vec<u8>,
    nv: usize,
    nf: usize,
    vertices: usize,
    faces: usize,
}

impl MeshWriter {
    /// Starts `path` for a mesh of `nv` vertices and `nf` triangles.
    pub fn create(
        path: &Path,
        nv: usize,
        nf: usize,
        opts: &MeshWriteOptions,
    ) -> Result<MeshWriter, WriteError> {
        MeshWriter::with_format(path, nv, nf, opts, out_format(path)?)
    }

    fn with_format(
        path: &Path,
        nv: usize,
        nf: usize,
        opts: &MeshWriteOptions,
        format: MeshFormat,
    ) -> Result<MeshWriter, WriteError> {
        let too_many = |what: &str, n: usize| WriteError::Invalid {
            path: path.to_path_buf(),
            reason: format!("{n} {what}: more than a PLY int index holds"),
        };
        if nv > i32::MAX as usize {
            return Err(too_many("vertices", nv));
        }
        let mut out = AtomicFile::create_hidden(path)?;
        let head = match format {
            MeshFormat::Ply => ply_write::mesh_header(nv, nf, opts),
            MeshFormat::Obj => obj::mesh_header(nv, nf, opts),
        };
        out.write_all(&head).map_err(|e| out.err(e))?;
        Ok(MeshWriter {
            format,
            opts: opts.clone(),
            out,
            spill: None,
            buf: Vec::with_capacity(BLOCK + 64),
            spill_buf: Vec::new(),
            nv,
            nf,
            vertices: 0,
            faces: 0,
        })
    }

    fn invalid(&self, reason: String) -> WriteError {
        WriteError::Invalid {
            path: self.out.path().to_path_buf(),
            reason,
        }
    }

    /// The next vertex (world coordinates; finite).
    pub fn vertex(&mut self, p: [f64; 3]) -> Result<(), WriteError> {
        let i = self.vertices;
        if i >= self.nv {
            return Err(self.invalid(format!("more than the {} vertices announced", self.nv)));
        }
        if !p.iter().all(|c| c.is_finite()) {
            return Err(self.invalid(format!("vertex {i} is not finite: {p:?}")));
        }
        match self.format {
            MeshFormat::Ply => ply_write::mesh_vertex(&mut self.buf, p, &self.opts),
            MeshFormat::Obj => obj::mesh_vertex(&mut self.buf, p, &self.opts),
        }
        self.vertices += 1;
        if self.buf.len() >= BLOCK {
            self.flush_buf()?;
        }
        Ok(())
    }

    fn flush_buf(&mut self) -> Result<(), WriteError> {
        self.out.write_all(&self.buf).map_err(|e| self.out.err(e))?;
        self.buf.clear();
        Ok(())
    }

    /// The next triangle; its indices must be below the announced vertex
    /// count.
    pub fn face(&mut self, t: [u32; 3]) -> Result<(), WriteError> {
        let i = self.faces;
        if i >= self.nf {
            return Err(self.invalid(format!("more than the {} faces announced", self.nf)));
        }
        if let Some(&bad) = t.iter().find(|&&v| v as usize >= self.nv) {
            let n = self.nv;
            return Err(self.invalid(format!("face {i} uses vertex {bad}, mesh has {n}")));
        }
        self.faces += 1;
        let direct = self.vertices == self.nv && self.spill.is_none() && self.spill_buf.is_empty();
        let buf = if direct {
            &mut self.buf
        } else {
            &mut self.spill_buf
        };
        match self.format {
            MeshFormat::Ply => ply_write::mesh_face(buf, t),
            MeshFormat::Obj => obj::mesh_face(buf, t),
        }
        if direct {
            if self.buf.len() >= BLOCK {
                self.flush_buf()?;
            }
        } else if self.spill_buf.len() >= BLOCK {
            self.flush_spill()?;
        }
        Ok(())
    }

    fn flush_spill(&mut self) -> Result<(), WriteError> {
        let err = |e| WriteError::Io {
            path: self.out.path().to_path_buf(),
            source: e,
        };
        if self.spill.is_none() {
            let dir = match self.out.path().parent() {
                Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                _ => std::path::PathBuf::from("."),
            };
            self.spill = Some(BufWriter::with_capacity(
                1 << 20,
                anonymous_temp(&dir).map_err(err)?,
            ));
        }
        if let Some(s) = self.spill.as_mut() {
            s.write_all(&self.spill_buf).map_err(err)?;
        }
        self.spill_buf.clear();
        Ok(())
    }

    /// Checks the counts, appends the waiting faces and puts the file in
    /// place.
    pub fn finish(self) -> Result<(), WriteError> {
        self.finish_unnamed()?.commit()
    }

    /// [`MeshWriter::finish`] without the commit: the complete file, still
    /// unnamed, for [`AtomicFile::commit_together`] with the run's other
    /// outputs.
    pub fn finish_unnamed(mut self) -> Result<AtomicFile, WriteError> {
        if self.vertices != self.nv || self.faces != self.nf {
            return Err(self.invalid(format!(
                "{} vertices and {} faces written, {} and {} announced",
                self.vertices, self.faces, self.nv, self.nf
            )));
        }
        self.flush_buf()?;
        if let Some(s) = self.spill.take() {
            let path = self.out.path().to_path_buf();
            let err = |e| WriteError::Io {
                path: path.clone(),
                source: e,
            };
            let mut f = s.into_inner().map_err(|e| err(e.into_error()))?;
            f.rewind().map_err(err)?;
            std::io::copy(&mut f, &mut self.out).map_err(err)?;
        }
        let rest = std::mem::take(&mut self.spill_buf);
        self.out.write_all(&rest).map_err(|e| self.out.err(e))?;
        Ok(self.out)
    }
}

/// Writes feature lines and corners as PLY or OBJ, by extension, atomically.
pub fn write_features(
    path: &Path,
    fs: &FeatureSet,
    opts: &MeshWriteOptions,
) -> Result<(), WriteError> {
    features_file(path, fs, opts)?.commit()
}

/// [`write_features`] up to the commit (for [`AtomicFile::commit_together`]).
pub fn features_file(
    path: &Path,
    fs: &FeatureSet,
    opts: &MeshWriteOptions,
) -> Result<AtomicFile, WriteError> {
    match out_format(path)? {
        MeshFormat::Ply => ply_write::features_file_ply(path, fs, opts),
        MeshFormat::Obj => obj::features_file_obj(path, fs, opts),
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
