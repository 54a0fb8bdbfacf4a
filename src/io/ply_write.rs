//! Binary PLY output for meshes and feature lines.
//!
//! Meshes are `binary_little_endian` with `double x, y, z` by default so
//! survey coordinates survive exactly; [`PlyOptions::float_origin`] writes
//! `float` coordinates relative to an origin recorded in a header comment
//! (`comment origin X Y Z`) for tools that only read float PLY. A CRS is
//! recorded as `comment crs_wkt ...`.

use std::io::Write;
use std::path::Path;

use crate::geom::{FeatureSet, LineKind, TriMesh};
use crate::io::atomic::AtomicFile;
use crate::io::WriteError;

/// How to write vertex coordinates: the options every mesh writer shares.
/// `None` origin: `double` coordinates as they are; `Some(o)`: `float`
/// coordinates minus `o`, with `o` in a header comment.
pub type PlyOptions = crate::io::mesh_io::MeshWriteOptions;

fn check_vertex(f: &AtomicFile, i: usize, p: [f64; 3]) -> Result<(), WriteError> {
    if p.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(WriteError::Invalid {
            path: f.path().to_path_buf(),
            reason: format!("vertex {i} is not finite: {p:?}"),
        })
    }
}

fn header_common(out: &mut Vec<u8>, opts: &PlyOptions) {
    out.extend_from_slice(b"ply\nformat binary_little_endian 1.0\ncomment written by patchgraph\n");
    for c in &opts.comments {
        out.extend_from_slice(format!("comment {}\n", c.replace('\n', " ")).as_bytes());
    }
    if let Some(w) = &opts.crs_wkt {
        out.extend_from_slice(format!("comment crs_wkt {}\n", w.replace('\n', " ")).as_bytes());
    }
    if let Some(o) = opts.float_origin {
        out.extend_from_slice(format!("comment origin {} {} {}\n", o[0], o[1], o[2]).as_bytes());
    }
}

fn vertex_header(out: &mut Vec<u8>, n: usize, opts: &PlyOptions) {
    let ty = if opts.float_origin.is_some() {
        "float"
    } else {
        "double"
    };
    out.extend_from_slice(
        format!("element vertex {n}\nproperty {ty} x\nproperty {ty} y\nproperty {ty} z\n")
            .as_bytes(),
    );
}

fn put_vertex(buf: &mut Vec<u8>, p: [f64; 3], opts: &PlyOptions) {
    match opts.float_origin {
        None => {
            for c in p {
                buf.extend_from_slice(&c.to_le_bytes());
            }
        }
        Some(o) => {
            for i in 0..3 {
                buf.extend_from_slice(&((p[i] - o[i]) as f32).to_le_bytes());
            }
        }
    }
}

/// The header of a binary PLY mesh with `nv` vertices and `nf` triangles.
pub(crate) fn mesh_header(nv: usize, nf: usize, opts: &PlyOptions) -> Vec<u8> {
    let mut head = Vec::new();
    header_common(&mut head, opts);
    vertex_header(&mut head, nv, opts);
    head.extend_from_slice(
        format!("element face {nf}\nproperty list uchar int vertex_indices\nend_header\n")
            .as_bytes(),
    );
    head
}

/// One vertex record (`double` or `float` minus the origin).
pub(crate) fn mesh_vertex(buf: &mut Vec<u8>, p: [f64; 3], opts: &PlyOptions) {
    put_vertex(buf, p, opts);
}

/// One triangle record: `uchar 3` and three `int` indices.
pub(crate) fn mesh_face(buf: &mut Vec<u8>, t: [u32; 3]) {
    buf.push(3);
    for i in t {
        buf.extend_from_slice(&(i as i32).to_le_bytes());
    }
}

/// Writes a triangle mesh as binary PLY, atomically.
pub fn write_mesh_ply(path: &Path, mesh: &TriMesh, opts: &PlyOptions) -> Result<(), WriteError> {
    crate::io::mesh_io::mesh_file_as(path, mesh, opts, crate::io::mesh_io::MeshFormat::Ply)?
        .commit()
}

/// Writes feature lines as binary PLY: a `vertex` element (x, y, z and
/// `uchar kind`: 0 crease, 1 border, 2 corner) and an `edge` element
/// (`int vertex1, int vertex2, uchar kind`). Corners are isolated vertices.
pub fn write_features_ply(
    path: &Path,
    fs: &FeatureSet,
    opts: &PlyOptions,
) -> Result<(), WriteError> {
    features_file_ply(path, fs, opts)?.commit()
}

/// [`write_features_ply`] up to the commit.
pub(crate) fn features_file_ply(
    path: &Path,
    fs: &FeatureSet,
    opts: &PlyOptions,
) -> Result<AtomicFile, WriteError> {
    let kind_code = |k: LineKind| match k {
        LineKind::Crease => 0u8,
        LineKind::Border => 1u8,
    };
    let mut verts: Vec<([f64; 3], u8)> = Vec::new();
    let mut edges: Vec<(u32, u32, u8)> = Vec::new();
    for l in &fs.lines {
        let base = verts.len() as u32;
        let k = kind_code(l.kind);
        verts.extend(l.points.iter().map(|&p| (p, k)));
        let n = l.points.len() as u32;
        for i in 1..n {
            edges.push((base + i - 1, base + i, k));
        }
        if l.closed && n > 2 {
            edges.push((base + n - 1, base, k));
        }
    }
    verts.extend(fs.corners.iter().map(|&p| (p, 2u8)));
    let mut f = AtomicFile::create_hidden(path)?;
    let mut buf = Vec::new();
    header_common(&mut buf, opts);
    vertex_header(&mut buf, verts.len(), opts);
    buf.extend_from_slice(b"property uchar kind\n");
    buf.extend_from_slice(
        format!(
            "element edge {}\nproperty int vertex1\nproperty int vertex2\nproperty uchar kind\nend_header\n",
            edges.len()
        )
        .as_bytes(),
    );
    for (i, (p, k)) in verts.iter().enumerate() {
        check_vertex(&f, i, *p)?;
        put_vertex(&mut buf, *p, opts);
        buf.push(*k);
    }
    for (a, b, k) in &edges {
        buf.extend_from_slice(&(*a as i32).to_le_bytes());
        buf.extend_from_slice(&(*b as i32).to_le_bytes());
        buf.push(*k);
    }
    f.write_all(&buf).map_err(|e| f.err(e))?;
    Ok(f)
}
