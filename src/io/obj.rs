//! Wavefront OBJ output and input for meshes (`v`, `f`) and feature lines
//! (`v`, `l`, corners as `p`, grouped by kind with `g crease`, `g border`,
//! `g corner`).
//!
//! Coordinates are written as Rust's shortest round-trip decimals, so an OBJ
//! reads back bit-identical. With an origin (see
//! [`MeshWriteOptions::float_origin`]) coordinates are written minus the
//! origin and a `# origin X Y Z` comment records it; the reader adds it
//! back. The reader accepts what other tools write: `v x y z [w|r g b]`,
//! faces as `a`, `a/b`, `a//c`, `a/b/c`, negative (relative) indices, and
//! ignores normals, texture coordinates and materials.

use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

use crate::geom::{FeatureSet, LineKind, Polyline, TriMesh};
use crate::io::atomic::AtomicFile;
use crate::io::mesh_io::MeshWriteOptions;
use crate::io::{ReadError, WriteError};

fn header(out: &mut impl Write, opts: &MeshWriteOptions) -> std::io::Result<()> {
    writeln!(out, "# written by patchgraph")?;
    for c in &opts.comments {
        writeln!(out, "# {}", c.replace('\n', " "))?;
    }
    if let Some(w) = &opts.crs_wkt {
        writeln!(out, "# crs_wkt {}", w.replace('\n', " "))?;
    }
    if let Some(o) = opts.float_origin {
        writeln!(out, "# origin {} {} {}", o[0], o[1], o[2])?;
    }
    Ok(())
}

/// Writes one `v` line, refusing non-finite coordinates.
fn vertex(
    f: &mut AtomicFile,
    p: [f64; 3],
    i: usize,
    opts: &MeshWriteOptions,
) -> Result<(), WriteError> {
    if !p.iter().all(|c| c.is_finite()) {
        return Err(WriteError::Invalid {
            path: f.path().to_path_buf(),
            reason: format!("vertex {i} is not finite: {p:?}"),
        });
    }
    let o = opts.float_origin.unwrap_or([0.0; 3]);
    let q = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
    writeln!(f, "v {} {} {}", q[0], q[1], q[2]).map_err(|e| f.err(e))
}

/// The header of a mesh OBJ with `nv` vertices and `nf` triangles.
pub(crate) fn mesh_header(nv: usize, nf: usize, opts: &MeshWriteOptions) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail.
    let _ = header(&mut out, opts);
    let _ = writeln!(out, "# {nv} vertices, {nf} faces");
    out
}

/// One `v` line (coordinates minus the origin, if any).
pub(crate) fn mesh_vertex(buf: &mut Vec<u8>, p: [f64; 3], opts: &MeshWriteOptions) {
    let o = opts.float_origin.unwrap_or([0.0; 3]);
    let q = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
    let _ = writeln!(buf, "v {} {} {}", q[0], q[1], q[2]);
}

/// One `f` line (1-based indices).
pub(crate) fn mesh_face(buf: &mut Vec<u8>, t: [u32; 3]) {
    let _ = writeln!(buf, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
}

/// Writes a triangle mesh as OBJ, atomically.
pub fn write_mesh_obj(
    path: &Path,
    mesh: &TriMesh,
    opts: &MeshWriteOptions,
) -> Result<(), WriteError> {
    crate::io::mesh_io::mesh_file_as(path, mesh, opts, crate::io::mesh_io::MeshFormat::Obj)?
        .commit()
}

fn kind_name(k: LineKind) -> &'static str {
    match k {
        LineKind::Crease => "crease",
        LineKind::Border => "border",
    }
}

/// Writes feature lines as OBJ `l` elements (a closed line repeats its first
/// vertex at the end) and corners as `p` points, atomically.
pub fn write_features_obj(
    path: &Path,
    fs: &FeatureSet,
    opts: &MeshWriteOptions,
) -> Result<(), WriteError> {
    features_file_obj(path, fs, opts)?.commit()
}

/// [`write_features_obj`] up to the commit.
pub(crate) fn features_file_obj(
    path: &Path,
    fs: &FeatureSet,
    opts: &MeshWriteOptions,
) -> Result<AtomicFile, WriteError> {
    let mut f = AtomicFile::create_hidden(path)?;
    header(&mut f, opts).map_err(|e| f.err(e))?;
    let mut next = 1usize;
    for (li, l) in fs.lines.iter().enumerate() {
        if l.points.is_empty() {
            continue;
        }
        writeln!(f, "g {}", kind_name(l.kind)).map_err(|e| f.err(e))?;
        let base = next;
        for (i, p) in l.points.iter().enumerate() {
            vertex(&mut f, *p, next - 1, opts).map_err(|e| match e {
                WriteError::Invalid { path, reason } => WriteError::Invalid {
                    path,
                    reason: format!("line {li}, point {i}: {reason}"),
                },
                e => e,
            })?;
            next += 1;
        }
        let mut s = String::from("l");
        for i in base..next {
            s.push_str(&format!(" {i}"));
        }
        if l.closed && l.points.len() > 2 {
            s.push_str(&format!(" {base}"));
        }
        writeln!(f, "{s}").map_err(|e| f.err(e))?;
    }
    if !fs.corners.is_empty() {
        writeln!(f, "g corner").map_err(|e| f.err(e))?;
        let base = next;
        for p in &fs.corners {
            vertex(&mut f, *p, next - 1, opts)?;
            next += 1;
        }
        for i in base..next {
            writeln!(f, "p {i}").map_err(|e| f.err(e))?;
        }
    }
    Ok(f)
}

/// What an OBJ file holds, as far as patchgraph cares.
#[derive(Default)]
struct Obj {
    verts: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
    /// Polylines as vertex indices, with the group they were in.
    lines: Vec<(String, Vec<u32>)>,
    points: Vec<u32>,
}

fn parse_obj(path: &Path) -> Result<Obj, ReadError> {
    let f = File::open(path).map_err(|e| ReadError::io(path, e))?;
    let mut rd = BufReader::new(f);
    let mut obj = Obj::default();
    let mut origin = [0.0; 3];
    let mut group = String::new();
    let mut buf = String::new();
    let mut line = 0u64;
    loop {
        buf.clear();
        if rd.read_line(&mut buf).map_err(|e| ReadError::io(path, e))? == 0 {
            break;
        }
        line += 1;
        let t = buf.trim();
        if let Some(c) = t.strip_prefix('#') {
            if let Some(rest) = c.trim().strip_prefix("origin ") {
                let v: Vec<f64> = rest
                    .split_ascii_whitespace()
                    .filter_map(|s| s.parse().ok())
                    .collect();
                if v.len() == 3 && v.iter().all(|x| x.is_finite()) {
                    origin = [v[0], v[1], v[2]];
                }
            }
            continue;
        }
        let mut tok = t.split_ascii_whitespace();
        let Some(kw) = tok.next() else { continue };
        let n = obj.verts.len();
        // OBJ indices are 1-based; negative ones count back from the last
        // vertex defined so far.
        let idx = |s: &str| -> Result<u32, ReadError> {
            let first = s.split('/').next().unwrap_or("");
            let i: i64 = first
                .parse()
                .map_err(|_| ReadError::line(path, line, format!("bad vertex index {s:?}")))?;
            let r = if i < 0 { n as i64 + i } else { i - 1 };
            if r < 0 || r >= n as i64 {
                return Err(ReadError::line(
                    path,
                    line,
                    format!("vertex index {i} out of range ({n} vertices so far)"),
                ));
            }
            Ok(r as u32)
        };
        match kw {
            "v" => {
                let mut p = [0.0; 3];
                for (k, c) in p.iter_mut().enumerate() {
                    let s = tok.next().ok_or_else(|| {
                        ReadError::line(path, line, "vertex has fewer than 3 coordinates")
                    })?;
                    let v: f64 = s.parse().map_err(|_| {
                        ReadError::line(path, line, format!("{s:?} is not a number"))
                    })?;
                    if !v.is_finite() {
                        return Err(ReadError::NonFinite {
                            path: path.to_path_buf(),
                            line_or_index: format!("line {line}"),
                        });
                    }
                    *c = v + origin[k];
                }
                obj.verts.push(p);
            }
            "f" => {
                let ids = tok.map(idx).collect::<Result<Vec<u32>, _>>()?;
                if ids.len() < 3 {
                    return Err(ReadError::line(
                        path,
                        line,
                        "face with fewer than 3 vertices",
                    ));
                }
                for k in 1..ids.len() - 1 {
                    obj.faces.push([ids[0], ids[k], ids[k + 1]]);
                }
            }
            "l" => {
                let ids = tok.map(idx).collect::<Result<Vec<u32>, _>>()?;
                if ids.len() >= 2 {
                    obj.lines.push((group.clone(), ids));
                }
            }
            "p" => {
                for s in tok {
                    obj.points.push(idx(s)?);
                }
            }
            "g" | "o" => group = tok.collect::<Vec<_>>().join(" "),
            _ => {}
        }
    }
    Ok(obj)
}

/// Reads an OBJ triangle mesh (polygons fanned into triangles).
pub fn read_mesh_obj(path: &Path) -> Result<TriMesh, ReadError> {
    let o = parse_obj(path)?;
    Ok(TriMesh {
        vertices: o.verts,
        faces: o.faces,
    })
}

/// Reads OBJ feature lines: each `l` is one polyline, a border if its group
/// is named `border`, else a crease; an `l` whose last index repeats its
/// first is closed. `p` points are corners.
pub fn read_features_obj(path: &Path) -> Result<FeatureSet, ReadError> {
    let o = parse_obj(path)?;
    let mut fs = FeatureSet::default();
    for (g, mut ids) in o.lines {
        let closed = ids.len() > 3 && ids.first() == ids.last();
        if closed {
            ids.pop();
        }
        fs.lines.push(Polyline {
            kind: if g
                .split_whitespace()
                .any(|w| w.eq_ignore_ascii_case("border"))
            {
                LineKind::Border
            } else {
                LineKind::Crease
            },
            points: ids.iter().map(|&i| o.verts[i as usize]).collect(),
            closed,
        });
    }
    fs.corners = o.points.iter().map(|&i| o.verts[i as usize]).collect();
    Ok(fs)
}
