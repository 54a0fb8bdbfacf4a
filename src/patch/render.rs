//! A picture of a patch graph (the paper's Fig. 1 b/c): each patch's LSF
//! sampled over a disc around its centre as a small polar triangle grid,
//! coloured per patch, plus a binary PLY writer with vertex colours.
//!
//! Unsplit patches get muted colours, RANSAC sub-patches saturated ones, so
//! splits stand out. Meshes are in the graph's (tile-local) coordinates; the
//! writer adds the tile origin back.

use std::io::Write;
use std::path::Path;

use super::PatchGraph;
use crate::geom::TriMesh;
use crate::io::atomic::AtomicFile;
use crate::io::WriteError;

/// Rings and sectors of each patch's disc.
const RINGS: usize = 3;
const SECTORS: usize = 12;

/// Disc radius as a fraction of σ: centres are ≥ σ apart, so 0.6σ discs
/// just touch and overlapping LSFs show as seams rather than a mess.
pub const DISC_RADIUS: f64 = 0.6;

/// Samples every patch's LSF over a disc of radius [`DISC_RADIUS`]·σ around
/// its centre: (mesh, one colour per vertex).
pub fn render_patches(graph: &PatchGraph) -> (TriMesh, Vec<[u8; 3]>) {
    let per = 1 + RINGS * SECTORS;
    let mut mesh = TriMesh {
        vertices: Vec::with_capacity(per * graph.patches.len()),
        faces: Vec::with_capacity(SECTORS * (2 * RINGS - 1) * graph.patches.len()),
    };
    let mut colors = Vec::with_capacity(per * graph.patches.len());
    let r = DISC_RADIUS * graph.sigma;
    for (k, p) in graph.patches.iter().enumerate() {
        let base = mesh.vertices.len() as u32;
        let c = p.frame.to_local(p.center);
        let col = patch_color(k as u32, p.primitive.is_some());
        let mut push = |u: f64, v: f64| {
            mesh.vertices
                .push(p.frame.to_world([u, v, p.lsf.eval(u, v)]));
            colors.push(col);
        };
        push(c[0], c[1]);
        for ring in 1..=RINGS {
            let rho = r * ring as f64 / RINGS as f64;
            for s in 0..SECTORS {
                let t = std::f64::consts::TAU * s as f64 / SECTORS as f64;
                push(c[0] + rho * t.cos(), c[1] + rho * t.sin());
            }
        }
        let at = |ring: usize, s: usize| -> u32 {
            if ring == 0 {
                base
            } else {
                base + 1 + ((ring - 1) * SECTORS + s % SECTORS) as u32
            }
        };
        // Counter-clockwise in (u, v), so faces point along the frame normal.
        for s in 0..SECTORS {
            mesh.faces.push([at(0, 0), at(1, s), at(1, s + 1)]);
        }
        for ring in 1..RINGS {
            for s in 0..SECTORS {
                let (a, b) = (at(ring, s), at(ring, s + 1));
                let (c2, d) = (at(ring + 1, s), at(ring + 1, s + 1));
                mesh.faces.push([a, c2, d]);
                mesh.faces.push([a, d, b]);
            }
        }
    }
    (mesh, colors)
}

/// A deterministic colour per patch: hue from a hash of the id; saturated
/// for sub-patches, muted for whole patches.
pub fn patch_color(id: u32, split: bool) -> [u8; 3] {
    let mut h = id.wrapping_mul(0x9e37_79b9) ^ 0x85eb_ca6b;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    let hue = (h % 360) as f64;
    let (s, v) = if split { (0.95, 1.0) } else { (0.35, 0.85) };
    hsv(hue, s, v)
}

fn hsv(h: f64, s: f64, v: f64) -> [u8; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let m = v - c;
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let q = |f: f64| ((f + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    [q(r), q(g), q(b)]
}

/// Writes a mesh with per-vertex colours as binary little-endian PLY
/// (`double x, y, z`, `uchar red, green, blue`, `list uchar int
/// vertex_indices`), atomically. `origin` is added to every vertex, so a
/// tile-local mesh comes out in world coordinates.
pub fn write_colored_ply(
    path: &Path,
    mesh: &TriMesh,
    colors: &[[u8; 3]],
    origin: [f64; 3],
) -> Result<(), WriteError> {
    if colors.len() != mesh.vertices.len() {
        return Err(WriteError::Invalid {
            path: path.to_path_buf(),
            reason: format!(
                "{} colours for {} vertices",
                colors.len(),
                mesh.vertices.len()
            ),
        });
    }
    let mut f = AtomicFile::create_hidden(path)?;
    let head = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by patchgraph (patch graph)\n\
         element vertex {}\nproperty double x\nproperty double y\nproperty double z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.vertices.len(),
        mesh.faces.len()
    );
    f.write_all(head.as_bytes()).map_err(|e| f.err(e))?;
    let mut buf = Vec::with_capacity(1 << 16);
    for (v, c) in mesh.vertices.iter().zip(colors) {
        for i in 0..3 {
            buf.extend_from_slice(&(v[i] + origin[i]).to_le_bytes());
        }
        buf.extend_from_slice(c);
        if buf.len() > 1 << 16 {
            f.write_all(&buf).map_err(|e| f.err(e))?;
            buf.clear();
        }
    }
    for t in &mesh.faces {
        buf.push(3);
        for &i in t {
            buf.extend_from_slice(&(i as i32).to_le_bytes());
        }
        if buf.len() > 1 << 16 {
            f.write_all(&buf).map_err(|e| f.err(e))?;
            buf.clear();
        }
    }
    f.write_all(&buf).map_err(|e| f.err(e))?;
    f.commit()
}
