//! The `mesh` and `merge` stages of the tiled pipeline: every tile's core is
//! triangulated on its own, up to seam curves shared with its neighbours;
//! `merge` ([`super::weld`]) welds the tile meshes into one.
//!
//! Owns: the seam file (seam curves, feature lines split at seams, each
//! piece with its owning tile), the per-tile mesh files and their
//! done-check. Does not own the weld ([`super::weld`]), the seam geometry
//! ([`crate::mesh::seam`]), the mesher ([`crate::mesh::triangulate`]) or
//! the stitched graph ([`crate::stitch`]).
//!
//! Work directory additions:
//!
//! ```text
//! DIR/mesh/seams.pgseam     seam curves and split feature lines (zstd JSON, work frame)
//! DIR/mesh/tNNNNNN.pgmin    one tile's input: its patches, seams, feature pieces
//! DIR/mesh/tNNNNNN.pgmesh   one tile's mesh (zstd: a JSON head line, then binary arrays; work frame)
//! ```
//!
//! - **Seams, once.** [`prepare_seams`] computes the seam curves from the
//!   whole stitched graph (a pure function of it, the plan's cores and the
//!   `mesh` configuration) and writes them atomically, after one input file
//!   per tile (its slice of patches, seam curves and feature pieces); a tile
//!   job reads only its input, so both neighbours of a seam place its
//!   vertices with the same f64 bits and a job's memory is bounded by its
//!   tile. Several jobs racing to prepare write identical bytes.
//! - **A tile's mesh.** The tile's patches (centres within its core plus a
//!   margin of [`MARGIN_SIGMA`] σ + 2 ρ), its feature pieces, and its seam
//!   curves as *border* lines whose every vertex is also given as a corner
//!   (so the mesher keeps them exactly, unresampled); seeds only inside the
//!   core; no new vertex outside the core ([`MeshOptions::clip`]; faces of
//!   the plan's outer bounds do not clip). The gaps its front left on the
//!   seam curves are filled (`fill_seam_gaps`), then the holes beside the
//!   seams the mesher's repair leaves open (`close_seam_side_holes`), then
//!   the pieces over two layers that the mesher left open because they
//!   may reach a seam are closed into thin shells, a piece across a seam
//!   as two halves whose seam vertices both tiles offset alike
//!   ([`close_thin_at_seams`], the offsets in the seam file). The
//!   file records which vertices are seam vertices.
//! - **Merge.** The weld of the tile meshes is [`super::weld`].
//!
//! The one-process mesh of the whole stitched graph
//! ([`super::tiled::mesh_stitched`]) is kept as a reference for tests and
//! is not used by `reconstruct` or `merge`.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Config, Length};
use crate::geom::{Bounds3, FeatureSet, LineKind, Polyline, TriMesh};
use crate::mesh::seam::{self, Seam, SeamSet};
use crate::mesh::{self, MeshError, MeshOptions, PatchSurface};
use crate::patch::PatchGraph;
use crate::progress::{Progress, Silent};
use crate::stitch::{self, StitchedGraph};
use crate::tiling::{Manifest, WorkLock};

use super::tiled::{
    self, check_format, read_zjson, write_zjson_level, PatchRecord, TileOrder, TiledError,
};

/// Folder of the mesh stage inside a work directory.
pub const MESH_DIR: &str = "mesh";
pub const SEAMS_FILE: &str = "seams.pgseam";
pub const SEAMS_FORMAT: &str = "patchgraph-seams";
/// 5: short spurs dropped (`seam::MAX_SPUR_POINTS`), loose ends bridged
/// (`seam::MAX_BRIDGE`). 6: loose ends at a tile corner joined on a new
/// junction (`seam::MAX_CORNER_JOIN`). 7: second traces of a curve
/// dropped (`seam::MAX_DUPLICATE_GAP`). 8: vertices beside crease
/// crossings relaxed along their curve. 9: points on a plane between
/// patch centres on both sides of it projected
/// ([`crate::mesh::PatchSurface::project_across`]). 10: lone crease
/// crossings bridged, bridges at a crossing reach
/// `seam::MAX_BRIDGE_CROSSING`. 11: seam vertices over two layers carry
/// their layer offset ([`seam::SeamLayer`]). 12: no seam point beyond a
/// feature line along the plane, detours dropped (`seam::MAX_DETOUR_GAP`).
pub const SEAMS_VERSION: u32 = 12;
pub const MESH_FORMAT: &str = "patchgraph-tile-mesh";
/// 2: binary arrays after a JSON head line (1 was all JSON). 3: no vertex
/// without a face (a resumed run remeshes tiles written before). 4: slivers
/// along seam curves flipped ([`flip_seam_slivers`]). 5: pieces over two
/// layers that reach a seam closed into thin shells ([`close_thin_at_seams`]).
pub const MESH_VERSION: u32 = 5;
/// zstd level of the mesh stage's files (tile inputs, tile meshes, seams):
/// they are large and short-lived; level 1 compresses JSON numbers as
/// well as 3 here, in half the time.
const MESH_ZSTD_LEVEL: i32 = 1;
/// Peak memory of one tile's mesh job per patch of its input (patch
/// surface, mesher state, output; faces grow with patches, ≈ 25 per patch,
/// not with points): measured 11.5 kB on the 10 M-point terrain (4 × 4)
/// and 11.8 kB on a 3.3 M-point tile of the 100 M one.
pub const MESH_BYTES_PER_PATCH: u64 = 12_000;
/// Memory the mesh stage keeps out of the budget for the process itself:
/// binary, allocator, and what `reconstruct` still holds from the stages
/// before. Without it, `reconstruct --memory 2G` on the 10 M-point terrain
/// (4 tiles of 87 k patches, two admitted at 2 × 1.04 GB) peaked at
/// 2.09 GiB, over its budget.
pub const MESH_RESERVE_BYTES: u64 = 512 << 20;
/// A tile meshes over the patches with centres within this many σ (plus
/// 2 ρ) of its core: the projection near the core then sees every patch it
/// would see in the whole graph (blend radius 1.75 σ, reach 2.5 σ).
pub const MARGIN_SIGMA: f64 = 3.0;

/// A feature line piece with the tile whose core holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OwnedLine {
    pub tile: u32,
    pub kind: LineKind,
    pub points: Vec<[f64; 3]>,
    pub closed: bool,
}

/// `mesh/seams.pgseam`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeamsRecord {
    pub format: String,
    pub version: u32,
    /// Hash of the stitched graph file the seams were computed from.
    pub stitch_hash: String,
    /// Hash of the `mesh` configuration section.
    pub config_hash: String,
    pub edge_length: f64,
    /// The cores meshed (work frame): the plan's, with interior planes
    /// moved ([`seam::move_seams`]).
    pub cores: Vec<Bounds3>,
    pub shifts: Vec<seam::SeamShift>,
    pub seams: Vec<Seam>,
    pub set: SeamSet,
    /// The stitched lines split at the seams, each piece with its tile.
    pub lines: Vec<OwnedLine>,
    /// The stitched corners with their tiles.
    pub corners: Vec<(u32, [f64; 3])>,
    /// Seam vertices over two layers ([`seam::seam_layers`]).
    #[serde(default)]
    pub layers: Vec<seam::SeamLayer>,
}

/// Counts of one tile's mesh.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TileMeshStats {
    pub patches: usize,
    pub seam_vertices_given: usize,
    pub seam_vertices_used: usize,
    pub seeds: usize,
    pub open_edges: usize,
    pub border_edges: usize,
    /// Faces dropped on the far side of a seam edge (see
    /// `drop_far_side_faces`).
    pub dropped_faces: usize,
    /// Vertices no face used after that and the seam fills, dropped.
    #[serde(default)]
    pub dropped_vertices: usize,
    /// Vertices the mesher duplicated where two holes touch (same position,
    /// kept apart on purpose).
    pub split_vertices: usize,
    /// Open pieces closed into thin shells (two layers of data closer
    /// than ρ, see `mesh::thin`).
    #[serde(default)]
    pub thin_shells: usize,
    /// The seam-gap fill (see `fill_seam_gaps`).
    #[serde(default)]
    pub seam_fill: SeamFillStats,
}

/// `mesh/tNNNNNN.pgmesh`: one tile's mesh in the work frame.
///
/// On disk (zstd): one JSON line, [`TileMeshHead`], then the vertices
/// (3 × f64), faces (3 × u32) and seam indices (u32), little-endian: the
/// merge reads millions of vertices, and parsing them as JSON text cost
/// more than welding them.
#[derive(Clone, Debug, PartialEq)]
pub struct TileMesh {
    pub format: String,
    pub version: u32,
    pub tile: u32,
    /// Hash of the seam file the mesh was made with ([`seams_key`]).
    pub seams_key: String,
    pub vertices: Vec<[f64; 3]>,
    pub faces: Vec<[u32; 3]>,
    /// Indices of the seam vertices, ascending.
    pub seam: Vec<u32>,
    pub stats: TileMeshStats,
}

/// The JSON line opening a `.pgmesh` file; the counts say how many array
/// elements follow.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct TileMeshHead {
    format: String,
    version: u32,
    tile: u32,
    seams_key: String,
    stats: TileMeshStats,
    vertices: u64,
    faces: u64,
    seam: u64,
}

/// The head line is small; a longer one means the file is not a mesh.
const MESH_HEAD_MAX: u64 = 1 << 16;

pub fn seams_path(work: &Path) -> PathBuf {
    work.join(MESH_DIR).join(SEAMS_FILE)
}

pub fn tile_mesh_path(work: &Path, id: u32) -> PathBuf {
    work.join(MESH_DIR).join(format!("t{id:06}.pgmesh"))
}

fn fnv_hex(bytes: &[u8]) -> String {
    format!("fnv1a64:{:016x}", crate::tiling::fnv1a64(bytes))
}

/// [`fnv_hex`] of a file, read in blocks (the stitched graph can be large).
fn fnv_hex_file(path: &Path) -> Result<String, TiledError> {
    use std::io::Read;
    let fs_err = |source| TiledError::Fs {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(fs_err)?;
    let mut buf = vec![0u8; 1 << 20];
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    loop {
        let n = f.read(&mut buf).map_err(fs_err)?;
        if n == 0 {
            break;
        }
        for &b in &buf[..n] {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    Ok(format!("fnv1a64:{h:016x}"))
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, TiledError> {
    std::fs::read(path).map_err(|source| TiledError::Fs {
        path: path.to_path_buf(),
        source,
    })
}

/// The mesh edge length ρ for the stitched σ (as the in-memory path).
pub fn edge_length(cfg: &Config, sigma: f64) -> f64 {
    match cfg.mesh.edge_length {
        Length::Value(v) => v,
        Length::Auto => cfg.mesh.edge_factor * sigma,
    }
}

fn config_hash(cfg: &Config) -> String {
    fnv_hex(&serde_json::to_vec(&cfg.mesh).unwrap_or_default())
}

/// The key a finished tile mesh must carry: the hash of the seam file.
pub fn seams_key(work: &Path) -> Result<String, TiledError> {
    Ok(fnv_hex(&read_bytes(&seams_path(work))?))
}

/// True if tile `id` has a finished mesh made with the seam file of `key`
/// (its head line decides: the file is complete whenever it exists).
pub fn mesh_done(work: &Path, id: u32, key: &str) -> bool {
    let path = tile_mesh_path(work, id);
    open_tile_mesh(&path)
        .map(|(h, _)| h.tile == id && h.seams_key == key)
        .unwrap_or(false)
}

type MeshReader =
    std::io::BufReader<zstd::stream::read::Decoder<'static, std::io::BufReader<std::fs::File>>>;

/// Opens a `.pgmesh` file and reads its head line.
fn open_tile_mesh(path: &Path) -> Result<(TileMeshHead, MeshReader), TiledError> {
    use std::io::{BufRead, Read};
    let corrupt = |message: String| TiledError::Corrupt {
        path: path.to_path_buf(),
        message,
    };
    let file = std::fs::File::open(path).map_err(|source| TiledError::Fs {
        path: path.to_path_buf(),
        source,
    })?;
    let d = zstd::stream::read::Decoder::new(file)
        .map_err(|e| corrupt(format!("not a zstd stream: {e}")))?;
    let mut r = std::io::BufReader::with_capacity(1 << 16, d);
    let mut line = Vec::new();
    (&mut r)
        .take(MESH_HEAD_MAX)
        .read_until(b'\n', &mut line)
        .map_err(|e| corrupt(format!("not a zstd stream: {e}")))?;
    if line.last() != Some(&b'\n') {
        return Err(corrupt(format!(
            "no head line (not a {MESH_FORMAT} v{MESH_VERSION} file)"
        )));
    }
    // Format and version first, so an older layout gets the version error.
    #[derive(Deserialize)]
    struct Tag {
        format: String,
        version: u32,
    }
    let tag: Tag = serde_json::from_slice(&line).map_err(|e| corrupt(e.to_string()))?;
    check_format(
        path,
        (&tag.format, tag.version),
        (MESH_FORMAT, MESH_VERSION),
    )?;
    let h: TileMeshHead = serde_json::from_slice(&line).map_err(|e| corrupt(e.to_string()))?;
    Ok((h, r))
}

pub fn read_tile_mesh(path: &Path) -> Result<TileMesh, TiledError> {
    use std::io::Read;
    let (h, mut r) = open_tile_mesh(path)?;
    let corrupt = |message: String| TiledError::Corrupt {
        path: path.to_path_buf(),
        message,
    };
    let want = h
        .vertices
        .checked_mul(24)
        .zip(h.faces.checked_mul(12))
        .and_then(|(v, f)| v.checked_add(f)?.checked_add(h.seam.checked_mul(4)?))
        .ok_or_else(|| corrupt("impossible array counts".into()))?;
    // Read what is there (never trusting the counts for an allocation),
    // then check it is exactly what the head announced.
    let mut bytes = Vec::new();
    r.read_to_end(&mut bytes)
        .map_err(|e| corrupt(format!("not a zstd stream: {e}")))?;
    if bytes.len() as u64 != want {
        return Err(corrupt(format!(
            "{} bytes of arrays, the head announces {want}",
            bytes.len()
        )));
    }
    let (vb, rest) = bytes.split_at(24 * h.vertices as usize);
    let (fb, sb) = rest.split_at(12 * h.faces as usize);
    let f64_at = |b: &[u8], i: usize| {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[8 * i..8 * i + 8]);
        f64::from_le_bytes(a)
    };
    let u32_at = |b: &[u8], i: usize| {
        let mut a = [0u8; 4];
        a.copy_from_slice(&b[4 * i..4 * i + 4]);
        u32::from_le_bytes(a)
    };
    let vertices = (0..h.vertices as usize)
        .map(|i| [0, 1, 2].map(|k| f64_at(vb, 3 * i + k)))
        .collect();
    let faces = (0..h.faces as usize)
        .map(|i| [0, 1, 2].map(|k| u32_at(fb, 3 * i + k)))
        .collect();
    let seam = (0..h.seam as usize).map(|i| u32_at(sb, i)).collect();
    Ok(TileMesh {
        format: h.format,
        version: h.version,
        tile: h.tile,
        seams_key: h.seams_key,
        vertices,
        faces,
        seam,
        stats: h.stats,
    })
}

/// Writes a tile mesh atomically in the layout [`read_tile_mesh`] reads.
pub fn write_tile_mesh(path: &Path, m: &TileMesh) -> Result<(), crate::io::WriteError> {
    use crate::io::WriteError;
    use std::io::Write;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let err = |source: std::io::Error| WriteError::Io {
        path: path.to_path_buf(),
        source,
    };
    let head = TileMeshHead {
        format: m.format.clone(),
        version: m.version,
        tile: m.tile,
        seams_key: m.seams_key.clone(),
        stats: m.stats.clone(),
        vertices: m.vertices.len() as u64,
        faces: m.faces.len() as u64,
        seam: m.seam.len() as u64,
    };
    let f = crate::io::atomic::AtomicFile::create_hidden(path)?;
    let mut z = zstd::stream::write::Encoder::new(f, MESH_ZSTD_LEVEL).map_err(err)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 16, &mut z);
    serde_json::to_writer(&mut w, &head).map_err(|e| err(e.into()))?;
    w.write_all(b"\n").map_err(err)?;
    for p in &m.vertices {
        for c in p {
            w.write_all(&c.to_le_bytes()).map_err(err)?;
        }
    }
    for f in &m.faces {
        for v in f {
            w.write_all(&v.to_le_bytes()).map_err(err)?;
        }
    }
    for v in &m.seam {
        w.write_all(&v.to_le_bytes()).map_err(err)?;
    }
    w.flush().map_err(err)?;
    drop(w);
    let f = z.finish().map_err(err)?;
    f.commit()
}

fn read_seams(path: &Path) -> Result<SeamsRecord, TiledError> {
    let r: SeamsRecord = read_zjson(path)?;
    check_format(path, (&r.format, r.version), (SEAMS_FORMAT, SEAMS_VERSION))?;
    check_seams(path, &r.seams, Some(r.cores.len()))?;
    for s in &r.shifts {
        if s.axis > 1 || !s.at.is_finite() || !s.moved.is_finite() {
            return Err(corrupt_seam(path, format!("seam shift {s:?}")));
        }
    }
    Ok(r)
}

/// Seams are vertical planes (`axis` 0 or 1) with finite bounds between
/// two of the `cores` (when known): the code that uses them indexes
/// coordinates and tiles by these fields, so a damaged file must stop at
/// the read with its name, not deep inside the merge.
pub(crate) fn check_seams(
    path: &Path,
    seams: &[Seam],
    cores: Option<usize>,
) -> Result<(), TiledError> {
    for s in seams {
        let tiles_ok = cores.is_none_or(|n| s.tiles.iter().all(|&t| (t as usize) < n));
        let finite = s.at.is_finite() && s.lo.is_finite() && s.hi.is_finite();
        if s.axis > 1 || !finite || s.lo > s.hi || !tiles_ok {
            return Err(corrupt_seam(path, format!("seam {s:?}")));
        }
    }
    Ok(())
}

fn corrupt_seam(path: &Path, what: String) -> TiledError {
    TiledError::Corrupt {
        path: path.to_path_buf(),
        message: format!("{what} is not a vertical plane between two tiles"),
    }
}

/// The seam file for the current stitched graph and configuration:
/// computed and written unless an up-to-date one exists. Returns it with
/// its key ([`seams_key`]).
pub fn prepare_seams(work: &Path, cfg: &Config) -> crate::Result<(SeamsRecord, String)> {
    stitch::check_plan(work)?;
    let stitch_hash = fnv_hex_file(&stitch::graph_path(work))?;
    let chash = config_hash(cfg);
    let path = seams_path(work);
    if let Ok(r) = read_seams(&path) {
        let inputs = (0..r.cores.len() as u32).all(|id| tile_input_path(work, id).exists());
        if r.stitch_hash == stitch_hash && r.config_hash == chash && inputs {
            return Ok((r, seams_key(work)?));
        }
    }
    let (m, _) = Manifest::load(work)?;
    let st = stitch::load(work)?;
    let rec = compute_seams(&m, &st, cfg, stitch_hash, chash)?;
    // Every tile's input first, the seam file last: a seam file on disk
    // means all inputs next to it are complete. The inputs are cut from
    // one pass over the graph and written in parallel (compressing them is
    // most of the work); each is a pure function of (graph, seams, id).
    let slices = TileSlices::new(&st, &rec);
    let written: Vec<crate::Result<()>> = m
        .tiles
        .par_iter()
        .map(|t| {
            let input = slices.input(&st, &rec, t.id);
            Ok(write_zjson_level(
                &tile_input_path(work, t.id),
                &input,
                MESH_ZSTD_LEVEL,
            )?)
        })
        .collect();
    for w in written {
        w?;
    }
    write_zjson_level(&path, &rec, MESH_ZSTD_LEVEL)?;
    Ok((rec, seams_key(work)?))
}

/// Tile `id`'s input if the seam file and the input are up to date for the
/// stitched graph and `cfg`, checked without loading the graph (it is
/// hashed in blocks).
fn fresh_input(work: &Path, cfg: &Config, id: u32) -> crate::Result<Option<TileMeshInput>> {
    stitch::check_plan(work)?;
    if !seams_path(work).exists() {
        return Ok(None);
    }
    let Ok(input) = read_tile_input(&tile_input_path(work, id)) else {
        return Ok(None);
    };
    let fresh = input.tile == id
        && input.config_hash == config_hash(cfg)
        && input.stitch_hash == fnv_hex_file(&stitch::graph_path(work))?;
    Ok(fresh.then_some(input))
}

/// What one tile's mesh job reads: its patches (core plus margin), its
/// seam curves, its feature pieces and corners, in the work frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TileMeshInput {
    pub format: String,
    pub version: u32,
    pub tile: u32,
    pub stitch_hash: String,
    pub config_hash: String,
    pub sigma: f64,
    pub noise: f64,
    pub edge_length: f64,
    /// The core meshed (moved planes), work frame.
    pub core: Bounds3,
    pub patches: Vec<PatchRecord>,
    /// Stitched ids of `patches`.
    pub ids: Vec<u32>,
    /// Edges among `patches` (local indices), a < b, sorted.
    pub edges: Vec<[u32; 2]>,
    pub seams: Vec<Seam>,
    /// Curves of this tile's seams; `seam` indexes `seams` above.
    pub curves: Vec<seam::SeamCurve>,
    pub lines: Vec<OwnedLine>,
    pub corners: Vec<[f64; 3]>,
    /// The seam file's [`seam::SeamLayer`]s on this tile's curves.
    #[serde(default)]
    pub layers: Vec<seam::SeamLayer>,
}

pub const INPUT_FORMAT: &str = "patchgraph-tile-mesh-input";
/// 2: seam layers.
pub const INPUT_VERSION: u32 = 2;

pub fn tile_input_path(work: &Path, id: u32) -> PathBuf {
    work.join(MESH_DIR).join(format!("t{id:06}.pgmin"))
}

pub fn read_tile_input(path: &Path) -> Result<TileMeshInput, TiledError> {
    let r: TileMeshInput = read_zjson(path)?;
    check_format(path, (&r.format, r.version), (INPUT_FORMAT, INPUT_VERSION))?;
    Ok(r)
}

/// Which patches and edges every tile's input holds, found in one pass over
/// the stitched graph (not one pass per tile: at 100 M points there are
/// ~10⁶ patches and tens of tiles).
struct TileSlices {
    /// Per tile, the stitched ids of its patches, ascending.
    members: Vec<Vec<u32>>,
    /// The stitched edges as adjacency lists (CSR: `offsets[i]..offsets[i + 1]`
    /// of `nbrs`), each list ascending.
    offsets: Vec<u32>,
    nbrs: Vec<u32>,
}

impl TileSlices {
    fn new(st: &StitchedGraph, seams: &SeamsRecord) -> TileSlices {
        let margin = MARGIN_SIGMA * st.sigma + 2.0 * seams.edge_length;
        let boxes: Vec<([f64; 2], [f64; 2])> = seams
            .cores
            .iter()
            .map(|c| {
                (
                    [c.min[0] - margin, c.min[1] - margin],
                    [c.max[0] + margin, c.max[1] + margin],
                )
            })
            .collect();
        let mut members = vec![Vec::new(); boxes.len()];
        for (i, p) in st.patches.iter().enumerate() {
            let c = p.center;
            for (t, (lo, hi)) in boxes.iter().enumerate() {
                if (0..2).all(|a| c[a] >= lo[a] && c[a] <= hi[a]) {
                    members[t].push(i as u32);
                }
            }
        }
        let n = st.patches.len();
        let mut deg = vec![0u32; n + 1];
        for &[a, b] in &st.edges {
            if (a as usize) < n && (b as usize) < n {
                deg[a as usize] += 1;
                deg[b as usize] += 1;
            }
        }
        let mut offsets = vec![0u32; n + 1];
        for i in 0..n {
            offsets[i + 1] = offsets[i] + deg[i];
        }
        let mut fill = offsets.clone();
        let mut nbrs = vec![0u32; offsets[n] as usize];
        // `edges` is sorted by (a, b), so every list comes out ascending:
        // a's lists get b in ascending order, b's lists get a ascending.
        for &[a, b] in &st.edges {
            if (a as usize) < n && (b as usize) < n {
                nbrs[fill[a as usize] as usize] = b;
                fill[a as usize] += 1;
                nbrs[fill[b as usize] as usize] = a;
                fill[b as usize] += 1;
            }
        }
        for i in 0..n {
            nbrs[offsets[i] as usize..offsets[i + 1] as usize].sort_unstable();
        }
        TileSlices {
            members,
            offsets,
            nbrs,
        }
    }

    /// Tile `id`'s slice of the stitched graph and the seam file.
    fn input(&self, st: &StitchedGraph, seams: &SeamsRecord, id: u32) -> TileMeshInput {
        let core = seams.cores[id as usize];
        let ids = self.members[id as usize].clone();
        let patches: Vec<PatchRecord> = ids
            .iter()
            .map(|&i| st.patches[i as usize].clone())
            .collect();
        // Members ascend, so a member's local index is its rank in `ids`,
        // local order is stitched order and an edge (a < b) stays (la < lb):
        // the edges come out sorted.
        let mut edges: Vec<[u32; 2]> = Vec::new();
        for (la, &a) in ids.iter().enumerate() {
            let (s, e) = (
                self.offsets[a as usize] as usize,
                self.offsets[a as usize + 1] as usize,
            );
            for &b in &self.nbrs[s..e] {
                if b > a {
                    if let Ok(lb) = ids.binary_search(&b) {
                        edges.push([la as u32, lb as u32]);
                    }
                }
            }
        }
        let mut seam_ids = Vec::new();
        let mut my_seams = Vec::new();
        for (k, sm) in seams.seams.iter().enumerate() {
            if sm.tiles.contains(&id) {
                seam_ids.push(k as u32);
                my_seams.push(*sm);
            }
        }
        let curves: Vec<seam::SeamCurve> = seams
            .set
            .curves
            .iter()
            .filter_map(|c| {
                let j = seam_ids.iter().position(|&k| k == c.seam)?;
                Some(seam::SeamCurve {
                    seam: j as u32,
                    ..c.clone()
                })
            })
            .collect();
        let on_curves: HashSet<[u64; 3]> = curves
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.map(f64::to_bits)))
            .collect();
        let layers = seams
            .layers
            .iter()
            .filter(|l| on_curves.contains(&l.point.map(f64::to_bits)))
            .copied()
            .collect();
        TileMeshInput {
            format: INPUT_FORMAT.into(),
            version: INPUT_VERSION,
            tile: id,
            stitch_hash: seams.stitch_hash.clone(),
            config_hash: seams.config_hash.clone(),
            sigma: st.sigma,
            noise: st.noise,
            edge_length: seams.edge_length,
            core,
            patches,
            ids,
            edges,
            seams: my_seams,
            curves,
            lines: seams
                .lines
                .iter()
                .filter(|l| l.tile == id)
                .cloned()
                .collect(),
            corners: seams
                .corners
                .iter()
                .filter(|(t, _)| *t == id)
                .map(|(_, c)| *c)
                .collect(),
            layers,
        }
    }
}

/// Patches within this many σ (plus 4 ρ and the largest plane move) of an
/// interior plane of the plan make the seam computation's graph: every
/// projection the trace makes is of a point within a few ρ of a (moved)
/// plane, and sees only patches within 2.5 σ of it (farther primaries are
/// refused), reached by hint walks that only get closer to the point.
pub const SEAM_BAND_SIGMA: f64 = 3.0;

/// The part of the stitched graph the seams are computed from: the patches
/// in the band around the interior planes ([`SEAM_BAND_SIGMA`]) with their
/// full adjacency, plus their neighbours (blended, never primary), in
/// stitched order, `origin_patch` = stitched id. The seams come out as
/// from the whole graph (the 10 M-point terrain: the same bytes) at a
/// tenth of its memory.
fn seam_band_graph(st: &StitchedGraph, cores: &[Bounds3], max_shift: f64, rho: f64) -> PatchGraph {
    let band = max_shift + SEAM_BAND_SIGMA * st.sigma + 4.0 * rho;
    let mut planes: Vec<(usize, f64)> = seam::seams_of(cores)
        .iter()
        .map(|sm| (sm.axis as usize, sm.at))
        .collect();
    planes.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
    planes.dedup();
    let n = st.patches.len();
    // 0: out, 1: in the band, 2: a neighbour of the band only.
    let mut mark = vec![0u8; n];
    for (i, p) in st.patches.iter().enumerate() {
        if planes
            .iter()
            .any(|&(a, at)| (p.center[a] - at).abs() <= band)
        {
            mark[i] = 1;
        }
    }
    let valid = |a: u32, b: u32| (a as usize) < n && (b as usize) < n;
    for &[a, b] in &st.edges {
        if valid(a, b) {
            let (ma, mb) = (mark[a as usize], mark[b as usize]);
            if ma == 1 && mb == 0 {
                mark[b as usize] = 2;
            } else if mb == 1 && ma == 0 {
                mark[a as usize] = 2;
            }
        }
    }
    let mut local = vec![u32::MAX; n];
    let mut g = tiled::empty_graph(st.sigma, st.noise, st.frame_origin);
    for (i, p) in st.patches.iter().enumerate() {
        if mark[i] != 0 {
            local[i] = g.patches.len() as u32;
            g.patches.push(p.to_patch(i as u32));
        }
    }
    g.adjacency = vec![Vec::new(); g.patches.len()];
    for &[a, b] in &st.edges {
        if valid(a, b) {
            let (la, lb) = (local[a as usize], local[b as usize]);
            if la != u32::MAX && lb != u32::MAX {
                g.adjacency[la as usize].push(lb);
                g.adjacency[lb as usize].push(la);
            }
        }
    }
    for l in &mut g.adjacency {
        l.sort_unstable();
    }
    g
}

fn compute_seams(
    m: &Manifest,
    st: &StitchedGraph,
    cfg: &Config,
    stitch_hash: String,
    config_hash: String,
) -> crate::Result<SeamsRecord> {
    let rho = edge_length(cfg, st.sigma);
    let graph = seam_band_graph(st, &tiled::core_bounds_in_frame(m), 0.5 * m.halo, rho);
    let features = st.features();
    // Planes move by at most half the halo, so every core keeps at least
    // the halo's width (plan keeps sides ≥ 2 halos).
    let (cores, shifts) = seam::move_seams(
        &tiled::core_bounds_in_frame(m),
        &graph,
        &features.lines,
        rho,
        0.5 * m.halo,
    );
    let seams = seam::seams_of(&cores);
    let (pieces, crossings) = seam::split_lines(&features.lines, &seams);
    let set = seam::trace_seams(&graph, &seams, &features.lines, &crossings, rho);
    let layers = seam::seam_layers(&graph, &set, rho);
    let owner = |p: [f64; 3]| seam::owner(&cores, p);
    let lines = pieces
        .into_iter()
        .map(|l| {
            let k = (l.points.len() - 1) / 2;
            let (a, b) = (l.points[k], l.points[(k + 1) % l.points.len()]);
            OwnedLine {
                tile: owner([0, 1, 2].map(|i| 0.5 * (a[i] + b[i]))),
                kind: l.kind,
                points: l.points,
                closed: l.closed,
            }
        })
        .collect();
    let corners = features.corners.iter().map(|&c| (owner(c), c)).collect();
    Ok(SeamsRecord {
        format: SEAMS_FORMAT.into(),
        version: SEAMS_VERSION,
        stitch_hash,
        config_hash,
        edge_length: rho,
        cores,
        shifts,
        seams,
        set,
        lines,
        corners,
        layers,
    })
}

/// Tile `id`'s core in the work frame as a clip box: faces on the plan's
/// outer bounds are open (nobody else meshes beyond them), z is open.
fn clip_box(m: &Manifest, core: Bounds3, id: u32) -> Result<Bounds3, TiledError> {
    let t = m.tiles.get(id as usize).ok_or_else(|| TiledError::Stage {
        work: PathBuf::new(),
        message: format!("tile {id} is not in the plan ({} tiles)", m.tiles.len()),
    })?;
    let mut clip = core;
    for a in 0..2 {
        if t.core.min[a] <= m.bounds.min[a] {
            clip.min[a] = f64::NEG_INFINITY;
        }
        if t.core.max[a] >= m.bounds.max[a] {
            clip.max[a] = f64::INFINITY;
        }
    }
    clip.min[2] = f64::NEG_INFINITY;
    clip.max[2] = f64::INFINITY;
    Ok(clip)
}

/// Meshes one tile from its input.
pub fn compute_tile_mesh(
    m: &Manifest,
    input: &TileMeshInput,
    key: &str,
    progress: &dyn Progress,
) -> crate::Result<TileMesh> {
    let id = input.tile;
    let clip = clip_box(m, input.core, id)?;
    let rho = input.edge_length;
    let mut graph: PatchGraph =
        tiled::empty_graph(input.sigma, input.noise, tiled::work_frame_origin(m));
    graph.patches = input
        .patches
        .iter()
        .zip(&input.ids)
        .map(|(p, &i)| p.to_patch(i))
        .collect();
    graph.adjacency = vec![Vec::new(); graph.patches.len()];
    for &[a, b] in &input.edges {
        if (a as usize) < graph.patches.len() && (b as usize) < graph.patches.len() {
            graph.adjacency[a as usize].push(b);
            graph.adjacency[b as usize].push(a);
        }
    }
    for l in &mut graph.adjacency {
        l.sort_unstable();
    }

    // Features: seam vertices first (as corners, so the mesher keeps them
    // exactly and snaps nearby line ends onto them), then the tile's own.
    let mine: Vec<&seam::SeamCurve> = input.curves.iter().collect();
    let mut features = FeatureSet::default();
    let mut seam_bits: HashSet<[u64; 3]> = HashSet::new();
    for c in &mine {
        for &p in &c.points {
            if seam_bits.insert(p.map(f64::to_bits)) {
                features.corners.push(p);
            }
        }
        if c.points.len() >= 2 {
            features.lines.push(Polyline {
                kind: LineKind::Border,
                points: c.points.clone(),
                closed: c.closed && c.points.len() >= 3,
            });
        }
    }
    let seam_given = features.corners.len();
    for l in &input.lines {
        features.lines.push(Polyline {
            kind: l.kind,
            points: l.points.clone(),
            closed: l.closed,
        });
    }
    features.corners.extend(input.corners.iter().copied());

    let mut out = TileMesh {
        format: MESH_FORMAT.into(),
        version: MESH_VERSION,
        tile: id,
        seams_key: key.to_string(),
        vertices: Vec::new(),
        faces: Vec::new(),
        seam: Vec::new(),
        stats: TileMeshStats {
            patches: graph.patches.len(),
            seam_vertices_given: seam_given,
            ..TileMeshStats::default()
        },
    };
    if graph.patches.is_empty() {
        return Ok(out);
    }
    // Seeds well inside the core (a seed triangle reaches ρ/√3 around it).
    let in_core =
        |p: &[f64; 3]| (0..2).all(|a| p[a] >= clip.min[a] + rho && p[a] <= clip.max[a] - rho);
    // Every patch centre of the core is offered (the good ones first), so
    // a core holding only a corner of an object, or a face its front cannot
    // reach across a crease, still gets a seed there.
    let seeds: Vec<[f64; 3]> = mesh::seeds_from_patch_graph(&graph, &features, rho)
        .into_iter()
        .filter(in_core)
        .collect();
    let surface = PatchSurface::new(&graph);
    let mut opts = MeshOptions::new(rho);
    opts.clip = Some(clip);
    let result = match mesh::triangulate(&surface, &features, &seeds, &opts, progress) {
        Ok(r) => r,
        // Nothing of the surface in this core.
        Err(MeshError::NoSeed { .. }) => return Ok(out),
        Err(e) => return Err(e.into()),
    };
    out.stats.seeds = result.stats.seeds;
    out.stats.open_edges = result.stats.open_edges;
    out.stats.border_edges = result.stats.border_edges;
    out.stats.split_vertices = result.stats.split_vertices;
    out.stats.thin_shells = result.stats.thin_shells;
    // The layer offsets of the mesher's vertices, by position (the seam
    // work below adds vertices), only when it left two-layer pieces open.
    let offsets: HashMap<[u64; 3], f64> = result
        .mesh
        .vertices
        .iter()
        .zip(&result.layer_offset)
        .filter_map(|(p, h)| Some((p.map(f64::to_bits), (*h)?)))
        .collect();
    let refused = !result.layer_offset.is_empty();
    let mut tm = result.mesh;
    let mut kinds = result.kinds;
    out.stats.dropped_faces = drop_far_side_faces(&mut tm, &mut kinds, &mine, &input.seams);
    out.stats.seam_fill = fill_seam_gaps(&mut tm, &mut kinds, &mine, rho);
    let (tried, closed) = close_seam_side_holes(&mut tm, &kinds, &mine, &input.seams, clip, rho);
    out.stats.seam_fill.side_holes = tried;
    out.stats.seam_fill.side_closed = closed;
    out.stats.seam_fill.slivers_flipped = flip_seam_slivers(&mut tm, &mine);
    if refused {
        out.stats.thin_shells += close_thin_at_seams(
            &mut tm,
            &mut kinds,
            &offsets,
            &input.layers,
            &mut seam_bits,
            rho,
        );
    }
    out.stats.dropped_vertices = tm.drop_unreferenced();
    for (i, p) in tm.vertices.iter().enumerate() {
        if seam_bits.contains(&p.map(f64::to_bits)) {
            out.seam.push(i as u32);
        }
    }
    out.stats.seam_vertices_used = out.seam.len();
    out.vertices = tm.vertices;
    out.faces = tm.faces;
    Ok(out)
}

/// Closes the pieces of a tile mesh that read as two layers and that the
/// mesher left open because they may reach a seam curve
/// ([`mesh::close_thin_sheets`] with the tile's seam vertices, which the
/// mesher does not know): a piece with no seam vertex is closed on its
/// own, one with seam vertices as this tile's half of a shell, its seam
/// vertices moved by the seam file's `layers` (the neighbour tile, reading
/// the same offsets, makes the other half with the same copies). The
/// copies' positions join `seam_bits`, so the tile file lists them as seam
/// vertices and the merge welds them. Returns the shells made.
fn close_thin_at_seams(
    tm: &mut TriMesh,
    kinds: &mut Vec<mesh::VertexKind>,
    offsets: &HashMap<[u64; 3], f64>,
    layers: &[seam::SeamLayer],
    seam_bits: &mut HashSet<[u64; 3]>,
    rho: f64,
) -> usize {
    let bits = |p: &[f64; 3]| p.map(f64::to_bits);
    let offset: Vec<Option<f64>> = tm
        .vertices
        .iter()
        .zip(kinds.iter())
        .map(|(p, k)| {
            (*k == mesh::VertexKind::Smooth)
                .then(|| offsets.get(&bits(p)).copied())
                .flatten()
        })
        .collect();
    let is_seam: Vec<bool> = tm
        .vertices
        .iter()
        .map(|p| seam_bits.contains(&bits(p)))
        .collect();
    let by_point: HashMap<[u64; 3], [f64; 3]> =
        layers.iter().map(|l| (bits(&l.point), l.offset)).collect();
    let layer: HashMap<u32, [f64; 3]> = tm
        .vertices
        .iter()
        .enumerate()
        .filter(|&(i, _)| is_seam[i])
        .filter_map(|(i, p)| Some((i as u32, *by_point.get(&bits(p))?)))
        .collect();
    let mut copied_from = Vec::new();
    let st = mesh::close_thin_sheets(
        mesh::ThinMesh {
            pos: &mut tm.vertices,
            kinds,
            faces: &mut tm.faces,
            copied_from: &mut copied_from,
            offset: &offset,
            seams: Some(mesh::ThinSeams {
                is_seam: &is_seam,
                layer: &layer,
            }),
            cons: None,
        },
        rho,
        None,
    );
    // The shell puts a seam vertex at p + d' and p − d' with d' = ±d: as
    // bits these are p + d and p − d either way (x − (−d) is x + d exactly).
    for l in layers {
        let (p, d) = (l.point, l.offset);
        seam_bits.insert(bits(&[0, 1, 2].map(|i| p[i] + d[i])));
        seam_bits.insert(bits(&[0, 1, 2].map(|i| p[i] - d[i])));
    }
    st.shells
}

/// What [`fill_seam_gaps`] found along a tile's seam curves and did.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeamFillStats {
    /// Seam segments no face of the tile held before the fill.
    pub unheld: usize,
    /// Runs found: paths of unheld segments between two mesh vertices.
    pub runs: usize,
    /// Unheld segments in no run: their path ends at a curve end or a
    /// branch before it meets a mesh vertex.
    pub unanchored: usize,
    /// Runs whose ends the tile's boundary does not join (an interior end,
    /// a walk longer than a hole, or one along the seam).
    pub no_walk: usize,
    /// Runs closed by the fill.
    pub closed: usize,
    /// Seam segments still unheld after the fill.
    pub left: usize,
    /// Holes beside the seams (see [`close_seam_side_holes`]) tried.
    #[serde(default)]
    pub side_holes: usize,
    /// ... and closed.
    #[serde(default)]
    pub side_closed: usize,
    /// Slivers along a seam curve replaced (see [`flip_seam_slivers`]).
    #[serde(default)]
    pub slivers_flipped: usize,
}

/// Replaces the slivers a tile mesh has along its seam curves. Where the
/// front (or the seam fill) joined two seam points across the one between
/// them, the face over the three of them lies in the seam plane, across
/// the surface: its dihedral with the face on the chord's other side is
/// 50–70° on a flat wall (judge's block 4×4: 1.5 m of false sharp edges
/// over 12 draws, 7 % of all). Such a face (a, b, s), with seam segments
/// b–s and s–a and a chord a–b that is none, and its neighbour (b, a, x)
/// across the chord become (a, x, s) and (x, b, s): each seam segment is
/// then held by a face running into the tile, as the weld expects, and the
/// chord is gone. Only where x–s is not already an edge and the two new
/// faces agree better with each other than the old two did and keep the
/// neighbour's side (so a flip never folds the mesh). Faces in index
/// order, so the result is a pure function of the mesh. Returns the
/// number of flips.
fn flip_seam_slivers(tm: &mut TriMesh, curves: &[&seam::SeamCurve]) -> usize {
    let hk = |a: u32, b: u32| ((a as u64) << 32) | b as u64;
    let bits = |p: [f64; 3]| p.map(f64::to_bits);
    // Seam segments by their end points' bits (unordered).
    let mut seg: HashSet<([u64; 3], [u64; 3])> = HashSet::new();
    for c in curves {
        let n = c.points.len();
        let nseg = if c.closed && n >= 3 {
            n
        } else {
            n.saturating_sub(1)
        };
        for i in 0..nseg {
            let (a, b) = (bits(c.points[i]), bits(c.points[(i + 1) % n]));
            seg.insert((a.min(b), a.max(b)));
        }
    }
    if seg.is_empty() {
        return 0;
    }
    let is_seg = |tm: &TriMesh, a: u32, b: u32| {
        let (pa, pb) = (bits(tm.vertices[a as usize]), bits(tm.vertices[b as usize]));
        seg.contains(&(pa.min(pb), pa.max(pb)))
    };
    let normal = |tm: &TriMesh, f: [u32; 3]| {
        let [a, b, c] = f.map(|i| tm.vertices[i as usize]);
        let (u, v) = (
            [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
            [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
        );
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        (l > 0.0).then(|| n.map(|x| x / l))
    };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    // Half-edge → face.
    let mut face_of: HashMap<u64, usize> = HashMap::new();
    for (fi, f) in tm.faces.iter().enumerate() {
        for k in 0..3 {
            face_of.insert(hk(f[k], f[(k + 1) % 3]), fi);
        }
    }
    let mut flips = 0;
    for fi in 0..tm.faces.len() {
        let f = tm.faces[fi];
        // Rotate so that the chord is (a, b): b–s and s–a seam segments.
        let Some(k) = (0..3).find(|&k| {
            let (a, b, s) = (f[k], f[(k + 1) % 3], f[(k + 2) % 3]);
            !is_seg(tm, a, b) && is_seg(tm, b, s) && is_seg(tm, s, a)
        }) else {
            continue;
        };
        let (a, b, s) = (f[k], f[(k + 1) % 3], f[(k + 2) % 3]);
        let Some(&gi) = face_of.get(&hk(b, a)) else {
            continue;
        };
        let g = tm.faces[gi];
        let Some(&x) = g.iter().find(|&&v| v != a && v != b) else {
            continue;
        };
        if x == s || face_of.contains_key(&hk(x, s)) || face_of.contains_key(&hk(s, x)) {
            continue;
        }
        let (f1, g1) = ([a, x, s], [x, b, s]);
        let (Some(nf), Some(ng), Some(n1), Some(n2)) =
            (normal(tm, f), normal(tm, g), normal(tm, f1), normal(tm, g1))
        else {
            continue;
        };
        if dot(n1, n2) <= dot(nf, ng) || dot(n1, ng) <= 0.0 || dot(n2, ng) <= 0.0 {
            continue;
        }
        for t in [f, g] {
            for k in 0..3 {
                face_of.remove(&hk(t[k], t[(k + 1) % 3]));
            }
        }
        tm.faces[fi] = f1;
        tm.faces[gi] = g1;
        for (t, ti) in [(f1, fi), (g1, gi)] {
            for k in 0..3 {
                face_of.insert(hk(t[k], t[(k + 1) % 3]), ti);
            }
        }
        flips += 1;
    }
    flips
}

/// Closes the gaps a tile's front left along its seam curves. The tile's
/// curves are joined into one graph over their points (by bits): curves
/// sharing an end (a junction at a tile corner, a crease or border
/// crossing) continue into each other. A run is a path of segments no face
/// holds, from a mesh vertex `s` through points the mesh does not have to
/// a mesh vertex `e` (a point the mesh touches splits runs); with the
/// tile's boundary walked from one end to the other (at most a hole's
/// length, never along a seam segment) it forms a polygon, filled by
/// [`mesh::fill_seam_gaps`] (the repair stage's fill and checks). The
/// run's inner points are added with their exact bits (the weld welds by
/// bits); those no fill uses are dropped again. A pure function of the
/// tile mesh and its curves.
fn fill_seam_gaps(
    tm: &mut TriMesh,
    kinds_out: &mut Vec<mesh::VertexKind>,
    curves: &[&seam::SeamCurve],
    rho: f64,
) -> SeamFillStats {
    /// Longest boundary walk (edges) from one end of a run to the other.
    const MAX_WALK: usize = 64;
    let mut stats = SeamFillStats::default();
    let nv0 = tm.vertices.len();
    // The mesh vertices at each position: several where the mesher split
    // a pinched vertex (the copies are told apart by the boundary walk).
    let mut at: HashMap<[u64; 3], Vec<u32>> = HashMap::new();
    for (i, p) in tm.vertices.iter().enumerate() {
        at.entry(p.map(f64::to_bits)).or_default().push(i as u32);
    }
    let hk = |a: u32, b: u32| ((a as u64) << 32) | b as u64;
    let (he, out) = half_edges_and_hole_steps(tm);

    // The seam graph: points numbered in curve order, segments deduped.
    let mut node_of: HashMap<[u64; 3], u32> = HashMap::new();
    let mut pos: Vec<[f64; 3]> = Vec::new();
    let mut segs: Vec<[u32; 2]> = Vec::new();
    let mut seg_seen: HashSet<u64> = HashSet::new();
    for c in curves {
        let n = c.points.len();
        if n < 2 {
            continue;
        }
        let nseg = if c.closed && n >= 3 { n } else { n - 1 };
        let mut node = |p: [f64; 3]| -> u32 {
            *node_of.entry(p.map(f64::to_bits)).or_insert_with(|| {
                pos.push(p);
                (pos.len() - 1) as u32
            })
        };
        for i in 0..nseg {
            let (a, b) = (node(c.points[i]), node(c.points[(i + 1) % n]));
            if a != b && seg_seen.insert(hk(a.min(b), a.max(b))) {
                segs.push([a, b]);
            }
        }
    }
    let none: Vec<u32> = Vec::new();
    let copies: Vec<&Vec<u32>> = pos
        .iter()
        .map(|p| at.get(&p.map(f64::to_bits)).unwrap_or(&none))
        .collect();
    // Mesh edges along a seam segment (held or not): a boundary walk never
    // takes one (it would run along the seam, not round the gap).
    let mut seam_edge: HashSet<u64> = HashSet::new();
    let mut unheld_at: Vec<Vec<u32>> = vec![Vec::new(); pos.len()];
    for (si, &[a, b]) in segs.iter().enumerate() {
        let mut held = false;
        for &va in copies[a as usize] {
            for &vb in copies[b as usize] {
                seam_edge.insert(hk(va.min(vb), va.max(vb)));
                held |= he.contains(&hk(va, vb)) || he.contains(&hk(vb, va));
            }
        }
        if !held {
            unheld_at[a as usize].push(si as u32);
            unheld_at[b as usize].push(si as u32);
        }
    }
    stats.unheld = unheld_at.iter().map(Vec::len).sum::<usize>() / 2;
    if stats.unheld == 0 {
        return stats;
    }

    // Runs, from each mesh vertex in point order along each unheld
    // segment not yet taken.
    let other = |si: u32, v: u32| {
        let [a, b] = segs[si as usize];
        if a == v {
            b
        } else {
            a
        }
    };
    let mut taken = vec![false; segs.len()];
    let mut runs: Vec<(u32, u32, Vec<u32>)> = Vec::new();
    for start in 0..pos.len() as u32 {
        if copies[start as usize].is_empty() {
            continue;
        }
        for &first in &unheld_at[start as usize] {
            if taken[first as usize] {
                continue;
            }
            taken[first as usize] = true;
            let mut steps = 1;
            let mut inner: Vec<u32> = Vec::new();
            let (mut prev, mut cur) = (first, other(first, start));
            let end = loop {
                if !copies[cur as usize].is_empty() {
                    break Some(cur);
                }
                // A free point continues the run only where exactly one
                // other unheld segment leaves it (no curve end, no branch).
                let nx: Vec<u32> = unheld_at[cur as usize]
                    .iter()
                    .copied()
                    .filter(|&x| x != prev)
                    .collect();
                if nx.len() != 1 || taken[nx[0] as usize] {
                    break None;
                }
                taken[nx[0] as usize] = true;
                steps += 1;
                inner.push(cur);
                prev = nx[0];
                cur = other(nx[0], cur);
            };
            match end {
                Some(e) if e != start => runs.push((start, e, inner)),
                _ => stats.unanchored += steps,
            }
        }
    }
    stats.runs = runs.len();

    let walk = |from: u32, to: u32| -> Option<Vec<u32>> {
        let mut path = vec![from];
        let mut cur = from;
        for _ in 0..MAX_WALK {
            let nx = out.get(&cur)?;
            if nx.len() != 1 {
                return None;
            }
            let x = nx[0];
            if seam_edge.contains(&hk(cur.min(x), cur.max(x))) {
                return None;
            }
            if x == to {
                return Some(path);
            }
            if path.contains(&x) {
                return None;
            }
            path.push(x);
            cur = x;
        }
        None
    };
    let mut kinds: Vec<mesh::VertexKind> = kinds_out.clone();
    kinds.resize(nv0, mesh::VertexKind::Smooth);
    let mut chains: Vec<([u32; 2], LineKind)> = Vec::new();
    let mut loops: Vec<Vec<u32>> = Vec::new();
    let mut added: HashMap<u32, u32> = HashMap::new();
    for (sn, en, inner) in &runs {
        // Fill orientation: s → run → e, then the boundary e → … → s; or
        // the boundary s → … → e, then the run backwards. Of pinch copies,
        // the first pair the boundary joins.
        let mut found = None;
        'pairs: for &s in copies[*sn as usize] {
            for &e in copies[*en as usize] {
                if s == e {
                    continue;
                }
                if let Some(wk) = walk(e, s) {
                    found = Some((s, e, wk, true));
                    break 'pairs;
                }
                if let Some(wk) = walk(s, e) {
                    found = Some((s, e, wk, false));
                    break 'pairs;
                }
            }
        }
        let Some((s, e, wk, forward)) = found else {
            stats.no_walk += 1;
            continue;
        };
        let mut run: Vec<u32> = vec![s];
        for &q in inner {
            let id = *added.entry(q).or_insert_with(|| {
                tm.vertices.push(pos[q as usize]);
                kinds.push(mesh::VertexKind::Corner);
                (tm.vertices.len() - 1) as u32
            });
            run.push(id);
        }
        run.push(e);
        for w in run.windows(2) {
            chains.push(([w[0].min(w[1]), w[0].max(w[1])], LineKind::Border));
        }
        let mut lp = wk;
        if forward {
            lp.extend(run[..run.len() - 1].iter().copied());
        } else {
            lp.extend(run[1..].iter().rev().copied());
        }
        loops.push(lp);
    }
    if loops.is_empty() {
        tm.vertices.truncate(nv0);
        kinds_out.resize(nv0, mesh::VertexKind::Smooth);
        stats.left = stats.unheld;
        return stats;
    }
    // Seam segments the mesh holds stay border lines; other edges between
    // two feature vertices count as crease chain edges (the fill re-makes
    // them if it removes their faces).
    for f in &tm.faces {
        for k in 0..3 {
            let (a, b) = (f[k].min(f[(k + 1) % 3]), f[k].max(f[(k + 1) % 3]));
            let feature = |v: u32| {
                matches!(
                    kinds[v as usize],
                    mesh::VertexKind::Crease | mesh::VertexKind::Corner
                )
            };
            if seam_edge.contains(&hk(a, b)) {
                chains.push(([a, b], LineKind::Border));
            } else if feature(a) && feature(b) {
                chains.push(([a, b], LineKind::Crease));
            }
        }
    }
    chains.sort_by_key(|&(e, k)| (e, k != LineKind::Border));
    chains.dedup_by_key(|&mut (e, _)| e);
    // One loop at a time, each undone if the weld would make it
    // non-manifold ([`welds_manifold`]); each sees the fills before it.
    stats.closed += fill_loops_one_by_one(
        tm,
        &kinds,
        &chains,
        &loops,
        rho,
        Some(mesh::SEAM_GAP_MAX_DIHEDRAL_DEG),
        |_, _| true,
    );
    // Drop the added points no fill uses (they are the last vertices).
    let mut used = vec![false; tm.vertices.len() - nv0];
    for f in &tm.faces {
        for &v in f {
            if v as usize >= nv0 {
                used[v as usize - nv0] = true;
            }
        }
    }
    let mut remap: Vec<u32> = Vec::with_capacity(used.len());
    let mut next = nv0 as u32;
    let mut keep: Vec<[f64; 3]> = Vec::new();
    for (q, &u) in used.iter().enumerate() {
        remap.push(next);
        if u {
            keep.push(tm.vertices[nv0 + q]);
            next += 1;
        }
    }
    tm.vertices.truncate(nv0);
    tm.vertices.extend(keep);
    // The points kept are seam points, corners to the stages after.
    kinds_out.resize(nv0, mesh::VertexKind::Smooth);
    kinds_out.resize(tm.vertices.len(), mesh::VertexKind::Corner);
    for f in &mut tm.faces {
        for v in f.iter_mut() {
            if *v as usize >= nv0 {
                *v = remap[*v as usize - nv0];
            }
        }
    }
    stats.left = unheld_segments(tm, curves);
    stats
}

/// Closes the holes of a tile mesh that lie beside its seams but hold no
/// seam edge (issue #6 item 2). The mesher's own hole repair leaves every
/// hole within 2 ρ of the clip box open (it cannot tell a seam, open on
/// purpose, from a hole), so where the front folded or stopped a few ρ
/// from a seam, or a hole touches the seam at one seam vertex, the welded
/// mesh keeps it (judge block 4×4: most of its boundary loops). A loop
/// taken here is a boundary loop of the tile that is simple, has a vertex
/// within 2 ρ of the clip box, no edge between two seam vertices of one
/// plane (those are the seam side: the neighbour's faces close them) and
/// no edge of a true border line. Each is filled on its own with the
/// repair stage's fill ([`mesh::fill_seam_gaps`]: seam edges stay, no fold,
/// no crossing) and the fill is undone if it drew an edge between two seam
/// vertices of one plane (the neighbour has no face there: a crack or a
/// third face). Adds no vertex, moves none. Returns (loops tried, closed).
fn close_seam_side_holes(
    tm: &mut TriMesh,
    kinds: &[mesh::VertexKind],
    curves: &[&seam::SeamCurve],
    seams: &[Seam],
    clip: Bounds3,
    rho: f64,
) -> (usize, usize) {
    // The repair's margin plus 1 ρ: it judged the hole on the vertices
    // before the crease-ring relaxation, which moves them by a fraction of
    // ρ, so a hole it left open within its margin of the clip box can lie
    // just outside it here and was then closed by neither (a block at 2×2
    // in session 27: a 7-edge hole 2.04 ρ from a moved seam plane, the
    // run's only boundary loop).
    const CLIP_MARGIN: f64 = mesh::CLIP_MARGIN + 1.0;
    let hk = |a: u32, b: u32| ((a as u64) << 32) | b as u64;
    let ek = |a: u32, b: u32| hk(a.min(b), a.max(b));
    // Planes of each seam vertex (by bits: pinch copies share them).
    let mut planes_at: HashMap<[u64; 3], Vec<(u8, u64)>> = HashMap::new();
    for c in curves {
        let sm = &seams[c.seam as usize];
        let pl = (sm.axis, sm.at.to_bits());
        for p in &c.points {
            let e = planes_at.entry(p.map(f64::to_bits)).or_default();
            if !e.contains(&pl) {
                e.push(pl);
            }
        }
    }
    let planes: Vec<Option<&Vec<(u8, u64)>>> = tm
        .vertices
        .iter()
        .map(|p| planes_at.get(&p.map(f64::to_bits)))
        .collect();
    let on_one_plane = |a: u32, b: u32| match (planes[a as usize], planes[b as usize]) {
        (Some(pa), Some(pb)) => pa.iter().any(|x| pb.contains(x)),
        _ => false,
    };
    // The seam-gap fill has given the points it added their kind (corner).
    let true_border =
        |v: u32| kinds[v as usize] == mesh::VertexKind::Border && planes[v as usize].is_none();
    let near_clip = |v: u32| {
        let p = tm.vertices[v as usize];
        (0..2).any(|i| {
            p[i] - clip.min[i] < CLIP_MARGIN * rho || clip.max[i] - p[i] < CLIP_MARGIN * rho
        })
    };
    let (_, out) = half_edges_and_hole_steps(tm);
    let mut starts: Vec<u32> = out.keys().copied().collect();
    starts.sort_unstable();
    let mut seen: HashSet<u32> = HashSet::new();
    let mut loops: Vec<Vec<u32>> = Vec::new();
    for s0 in starts {
        if seen.contains(&s0) {
            continue;
        }
        let mut lp = vec![s0];
        let mut cur = s0;
        let ok = loop {
            let Some(nx) = out.get(&cur) else { break false };
            if nx.len() != 1 {
                break false;
            }
            let x = nx[0];
            if on_one_plane(cur, x) || (true_border(cur) && true_border(x)) {
                break false;
            }
            if x == s0 {
                break true;
            }
            if lp.contains(&x) || lp.len() > 200 {
                break false;
            }
            lp.push(x);
            cur = x;
        };
        seen.extend(lp.iter().copied());
        if ok && lp.len() >= 3 && lp.iter().any(|&v| near_clip(v)) {
            loops.push(lp);
        }
    }
    if loops.is_empty() {
        return (0, 0);
    }
    // Constraints as in the seam-gap fill: seam edges the mesh holds stay
    // (border lines), edges between two feature vertices count as creases.
    let mut chains: Vec<([u32; 2], LineKind)> = Vec::new();
    for f in &tm.faces {
        for k in 0..3 {
            let (a, b) = (f[k].min(f[(k + 1) % 3]), f[k].max(f[(k + 1) % 3]));
            let feature = |v: u32| {
                matches!(
                    kinds[v as usize],
                    mesh::VertexKind::Crease | mesh::VertexKind::Corner
                )
            };
            if on_one_plane(a, b) {
                chains.push(([a, b], LineKind::Border));
            } else if feature(a) && feature(b) {
                chains.push(([a, b], LineKind::Crease));
            }
        }
    }
    chains.sort_by_key(|&(e, k)| (e, k != LineKind::Border));
    chains.dedup_by_key(|&mut (e, _)| e);
    let tried = loops.len();
    // A fill must not add an edge lying on one seam plane (a chord across
    // the seam the other tile meshes up to).
    let no_chord = |tm: &TriMesh, before: &[[u32; 3]]| {
        let edges: HashSet<u64> = before
            .iter()
            .flat_map(|f| (0..3).map(move |k| ek(f[k], f[(k + 1) % 3])))
            .collect();
        !tm.faces.iter().any(|f| {
            (0..3).any(|k| {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                !edges.contains(&ek(a, b)) && on_one_plane(a, b)
            })
        })
    };
    let closed = fill_loops_one_by_one(tm, kinds, &chains, &loops, rho, None, no_chord);
    (tried, closed)
}

/// Fills `loops` with [`mesh::fill_seam_gaps`] one at a time, each seeing
/// the fills before it, and undoes a fill that `accept` refuses or that
/// the weld would make non-manifold ([`welds_manifold`]). Returns how many
/// loops were closed and kept.
fn fill_loops_one_by_one(
    tm: &mut TriMesh,
    kinds: &[mesh::VertexKind],
    chains: &[([u32; 2], LineKind)],
    loops: &[Vec<u32>],
    rho: f64,
    max_dihedral_deg: Option<f64>,
    accept: impl Fn(&TriMesh, &[[u32; 3]]) -> bool,
) -> usize {
    let canon = same_position(tm);
    let mut closed = 0;
    for lp in loops {
        let before = tm.faces.clone();
        let st = mesh::fill_seam_gaps(
            &tm.vertices,
            kinds,
            &mut tm.faces,
            chains,
            std::slice::from_ref(lp),
            rho,
            max_dihedral_deg,
        );
        if st.closed == 0 {
            continue;
        }
        if accept(tm, &before) && welds_manifold(tm, &canon, &before) {
            closed += 1;
        } else {
            tm.faces = before;
        }
    }
    closed
}

/// Per vertex, the lowest index of a vertex at the same position (by
/// bits): the weld makes them one, and the mesher keeps copies of a
/// vertex where two holes touch (pinch copies).
fn same_position(tm: &TriMesh) -> Vec<u32> {
    let mut first: HashMap<[u64; 3], u32> = HashMap::new();
    (0..tm.vertices.len() as u32)
        .map(|v| {
            *first
                .entry(tm.vertices[v as usize].map(f64::to_bits))
                .or_insert(v)
        })
        .collect()
}

/// Whether the faces of `tm` not in `before` (a fill's) stay
/// edge-manifold once the vertices at one position are one (`canon`, see
/// [`same_position`]; vertices past it are the fill's own): no edge with
/// more than two faces, no half-edge twice. A fill along a seam walks the
/// tile's boundary through pinch copies, and the repair's checks, which
/// see the copy as another vertex, passed a face mirroring the one beside
/// it (the 100 M-point terrain: two non-manifold edges in the merged
/// mesh, where a seam curve ends on the ground at a wall's foot).
fn welds_manifold(tm: &TriMesh, canon: &[u32], before: &[[u32; 3]]) -> bool {
    let c = |v: u32| canon.get(v as usize).copied().unwrap_or(v);
    let old: HashSet<[u32; 3]> = before.iter().copied().collect();
    let mut edges: HashMap<u64, (u32, u32)> = HashMap::new();
    for f in tm.faces.iter().filter(|f| !old.contains(*f)) {
        for k in 0..3 {
            let (a, b) = (c(f[k]), c(f[(k + 1) % 3]));
            if a == b {
                return false;
            }
            edges.insert(((a.min(b) as u64) << 32) | a.max(b) as u64, (0, 0));
        }
    }
    if edges.is_empty() {
        return true;
    }
    for f in &tm.faces {
        for k in 0..3 {
            let (a, b) = (c(f[k]), c(f[(k + 1) % 3]));
            if let Some(e) = edges.get_mut(&(((a.min(b) as u64) << 32) | a.max(b) as u64)) {
                // Counts of the two directions.
                if a < b {
                    e.0 += 1;
                } else {
                    e.1 += 1;
                }
                if e.0 > 1 || e.1 > 1 {
                    return false;
                }
            }
        }
    }
    true
}

/// The mesh's directed half-edges (a << 32 | b) and, for each half-edge
/// a → b without a twin, the hole step b → a (keyed by b): the walk along
/// hole rims both the seam-gap fill and the side-hole closing start from.
fn half_edges_and_hole_steps(tm: &TriMesh) -> (HashSet<u64>, HashMap<u32, Vec<u32>>) {
    let hk = |a: u32, b: u32| ((a as u64) << 32) | b as u64;
    let mut he: HashSet<u64> = HashSet::new();
    for f in &tm.faces {
        for k in 0..3 {
            he.insert(hk(f[k], f[(k + 1) % 3]));
        }
    }
    let mut out: HashMap<u32, Vec<u32>> = HashMap::new();
    for f in &tm.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            if !he.contains(&hk(b, a)) {
                out.entry(b).or_default().push(a);
            }
        }
    }
    (he, out)
}

/// Seam segments of `curves` no face of `tm` holds (both ends must be
/// vertices with those exact bits and an edge between them).
fn unheld_segments(tm: &TriMesh, curves: &[&seam::SeamCurve]) -> usize {
    let mut at: HashMap<[u64; 3], Vec<u32>> = HashMap::new();
    for (i, p) in tm.vertices.iter().enumerate() {
        at.entry(p.map(f64::to_bits)).or_default().push(i as u32);
    }
    let mut edges: HashSet<(u32, u32)> = HashSet::new();
    for f in &tm.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            edges.insert((a.min(b), a.max(b)));
        }
    }
    let mut seen: HashSet<([u64; 3], [u64; 3])> = HashSet::new();
    let mut n = 0;
    for c in curves {
        let m = c.points.len();
        if m < 2 {
            continue;
        }
        let nseg = if c.closed && m >= 3 { m } else { m - 1 };
        for i in 0..nseg {
            let (p, q) = (
                c.points[i].map(f64::to_bits),
                c.points[(i + 1) % m].map(f64::to_bits),
            );
            if p == q || !seen.insert((p.min(q), p.max(q))) {
                continue;
            }
            let held = match (at.get(&p), at.get(&q)) {
                (Some(va), Some(vb)) => va
                    .iter()
                    .any(|&a| vb.iter().any(|&b| edges.contains(&(a.min(b), a.max(b))))),
                _ => false,
            };
            n += usize::from(!held);
        }
    }
    n
}

/// Where the surface grazes a seam plane it can fold back to the same side
/// on both sides of the seam curve, and the tile then meshes both sides of
/// a seam edge; with the neighbour's face that edge would have three. Of
/// the faces on one seam edge (a curve segment, or a chord the mesher drew
/// between two seam vertices of one plane) only the one reaching farthest
/// into the core is kept (the dropped ones leave a small hole where the fold is). Unused
/// vertices are removed. Returns the number of faces dropped.
fn drop_far_side_faces(
    m: &mut TriMesh,
    kinds: &mut Vec<mesh::VertexKind>,
    curves: &[&seam::SeamCurve],
    seams: &[Seam],
) -> usize {
    let mut index: HashMap<[u64; 3], u32> = HashMap::new();
    for (i, p) in m.vertices.iter().enumerate() {
        index.entry(p.map(f64::to_bits)).or_insert(i as u32);
    }
    let ekey = |a: u32, b: u32| ((a.min(b) as u64) << 32) | a.max(b) as u64;
    // Seam edge → (axis, plane): every edge between two seam vertices of
    // one plane, the curves' own segments and the chords the mesher draws
    // across a gap between two curve ends alike.
    let mut planes_of: HashMap<u32, Vec<(usize, f64)>> = HashMap::new();
    for c in curves {
        let sm = &seams[c.seam as usize];
        for p in &c.points {
            if let Some(&v) = index.get(&p.map(f64::to_bits)) {
                let e = planes_of.entry(v).or_default();
                if !e.contains(&(sm.axis as usize, sm.at)) {
                    e.push((sm.axis as usize, sm.at));
                }
            }
        }
    }
    let mut seam_edges: HashMap<u64, (usize, f64)> = HashMap::new();
    for f in &m.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let (Some(pa), Some(pb)) = (planes_of.get(&a), planes_of.get(&b)) else {
                continue;
            };
            if let Some(&pl) = pa.iter().find(|x| pb.contains(x)) {
                seam_edges.insert(ekey(a, b), pl);
            }
        }
    }
    // Faces per seam edge, in face order.
    let mut on_edge: HashMap<u64, Vec<u32>> = HashMap::new();
    for (fi, f) in m.faces.iter().enumerate() {
        for k in 0..3 {
            let e = ekey(f[k], f[(k + 1) % 3]);
            if seam_edges.contains_key(&e) {
                on_edge.entry(e).or_default().push(fi as u32);
            }
        }
    }
    let mut drop = vec![false; m.faces.len()];
    let mut keys: Vec<u64> = on_edge.keys().copied().collect();
    keys.sort_unstable();
    for e in keys {
        let fs = &on_edge[&e];
        if fs.len() < 2 {
            continue;
        }
        let (axis, at) = seam_edges[&e];
        let (a, b) = ((e >> 32) as u32, e as u32);
        let reach = |fi: u32| {
            let f = m.faces[fi as usize];
            let apex = f.iter().copied().find(|&v| v != a && v != b).unwrap_or(a);
            (m.vertices[apex as usize][axis] - at).abs()
        };
        let keep = fs
            .iter()
            .copied()
            .max_by(|&x, &y| reach(x).total_cmp(&reach(y)).then(y.cmp(&x)))
            .unwrap_or(fs[0]);
        for &fi in fs {
            if fi != keep {
                drop[fi as usize] = true;
            }
        }
    }
    let dropped = drop.iter().filter(|&&d| d).count();
    if dropped == 0 {
        return 0;
    }
    let faces: Vec<[u32; 3]> = m
        .faces
        .iter()
        .zip(&drop)
        .filter(|(_, &d)| !d)
        .map(|(f, _)| *f)
        .collect();
    let mut remap = vec![u32::MAX; m.vertices.len()];
    let mut vertices = Vec::new();
    for f in &faces {
        for &v in f {
            if remap[v as usize] == u32::MAX {
                remap[v as usize] = 0;
            }
        }
    }
    let mut kept_kinds = Vec::new();
    for (i, p) in m.vertices.iter().enumerate() {
        if remap[i] != u32::MAX {
            remap[i] = vertices.len() as u32;
            vertices.push(*p);
            kept_kinds.push(kinds.get(i).copied().unwrap_or(mesh::VertexKind::Smooth));
        }
    }
    // The vertex kinds follow their vertices (the fill reads them).
    *kinds = kept_kinds;
    m.faces = faces
        .into_iter()
        .map(|f| f.map(|v| remap[v as usize]))
        .collect();
    m.vertices = vertices;
    dropped
}

/// Runs the mesh stage for one tile and writes its mesh; returns it.
/// Holds the tile's lock ([`WorkLock::tile`]) while meshing; the directory
/// lock is the caller's (the `mesh` command holds it shared: seams it must
/// prepare first are written as several racing jobs would, identically).
pub fn run_tile_mesh(
    work: &Path,
    id: u32,
    cfg: &Config,
    progress: &dyn Progress,
) -> crate::Result<TileMesh> {
    let (m, _) = Manifest::load(work)?;
    if m.tiles.get(id as usize).is_none() {
        return Err(TiledError::Stage {
            work: work.to_path_buf(),
            message: format!("tile {id} is not in the plan ({} tiles)", m.tiles.len()),
        }
        .into());
    }
    // Only this tile's slice is loaded, unless the seams must be made.
    let input = match fresh_input(work, cfg, id)? {
        Some(input) => input,
        None => {
            prepare_seams(work, cfg)?;
            read_tile_input(&tile_input_path(work, id))?
        }
    };
    let key = seams_key(work)?;
    let _lock = WorkLock::tile(work, id)?;
    let r = compute_tile_mesh(&m, &input, &key, progress)?;
    write_tile_mesh(&tile_mesh_path(work, id), &r)?;
    Ok(r)
}

/// What `mesh --all` did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct MeshAllReport {
    pub tiles: usize,
    pub computed: Vec<u32>,
    pub skipped: usize,
    pub seconds: f64,
}

/// Meshes every tile without a finished mesh, in parallel under the memory
/// budget ([`MESH_BYTES_PER_PATCH`]), largest first.
pub fn run_all_meshes(
    work: &Path,
    cfg: &Config,
    order: TileOrder,
    progress: &dyn Progress,
) -> crate::Result<MeshAllReport> {
    let t0 = Instant::now();
    let (m, _) = Manifest::load(work)?;
    let (_, key) = prepare_seams(work, cfg)?;
    let mut todo: Vec<u32> = m
        .tiles
        .iter()
        .map(|t| t.id)
        .filter(|&id| !mesh_done(work, id, &key))
        .collect();
    let size = |id: u32| {
        let t = &m.tiles[id as usize];
        t.expected_core
    };
    todo.sort_by(|&a, &b| size(b).cmp(&size(a)).then(a.cmp(&b)));
    if order == TileOrder::Reverse {
        todo.reverse();
    }
    if !todo.is_empty() {
        progress.start("mesh tiles", Some(todo.len() as u64));
        // As many tiles in flight as the memory budget allows (always one).
        let gate = tiled::Gate::new(tiled::memory_budget(cfg).saturating_sub(MESH_RESERVE_BYTES));
        let results: Vec<crate::Result<()>> = todo
            .par_iter()
            .map(|&id| {
                // The input is small next to the mesh job; its patch count
                // sizes the job.
                let r = read_tile_input(&tile_input_path(work, id))
                    .map_err(crate::Error::from)
                    .and_then(|input| {
                        let need =
                            (input.patches.len() as u64).saturating_mul(MESH_BYTES_PER_PATCH);
                        gate.acquire(need);
                        let r = WorkLock::tile(work, id)
                            .map_err(crate::Error::from)
                            .and_then(|_lock| {
                                let r = compute_tile_mesh(&m, &input, &key, &Silent)?;
                                Ok(write_tile_mesh(&tile_mesh_path(work, id), &r)?)
                            });
                        gate.release(need);
                        r
                    });
                progress.advance(1);
                r
            })
            .collect();
        progress.finish("mesh tiles");
        for r in results {
            r?;
        }
    }
    Ok(MeshAllReport {
        tiles: m.tiles.len(),
        skipped: m.tiles.len() - todo.len(),
        computed: todo,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fill_through_a_pinch_copy_that_welds_non_manifold_is_refused() {
        // Two fans around a vertex pinched by the mesher: vertex 0 and its
        // copy 5 at the same position. Fan of 0: faces (0 1 2), (0 2 3);
        // fan of 5: (5 3 4).
        let p = |x: f64, y: f64| [x, y, 0.0];
        let tm = |faces: Vec<[u32; 3]>| TriMesh {
            vertices: vec![
                p(0.0, 0.0),
                p(1.0, 0.0),
                p(1.0, 1.0),
                p(0.0, 1.0),
                p(-1.0, 1.0),
                p(0.0, 0.0),
                p(-1.0, -1.0),
            ],
            faces,
        };
        let before = vec![[0, 1, 2], [0, 2, 3], [5, 3, 4]];
        let canon = same_position(&tm(before.clone()));
        assert_eq!(canon, vec![0, 1, 2, 3, 4, 0, 6]);
        // The mirror of (0 1 2) made on the copy: a second sheet once 5 is 0.
        let mut mirror = before.clone();
        mirror.push([5, 2, 1]);
        assert!(!welds_manifold(&tm(mirror), &canon, &before));
        // A third face on edge 0–2 through the copy.
        let mut third = before.clone();
        third.push([5, 6, 2]);
        assert!(!welds_manifold(&tm(third), &canon, &before));
        // A face closing the gap between the two fans is fine.
        let mut gap = before.clone();
        gap.push([5, 4, 6]);
        assert!(welds_manifold(&tm(gap), &canon, &before));
    }

    #[test]
    fn damaged_seams_are_refused_with_the_file_and_the_seam() {
        let path = Path::new("work/seams.json.zst");
        let good = Seam {
            axis: 1,
            at: 2.5,
            lo: -1.0,
            hi: 4.0,
            tiles: [0, 3],
        };
        assert!(check_seams(path, &[good], Some(4)).is_ok());
        let bad = [
            Seam { axis: 2, ..good },
            Seam {
                at: f64::NAN,
                ..good
            },
            Seam { lo: 5.0, ..good },
            Seam {
                tiles: [0, 4],
                ..good
            },
        ];
        for s in bad {
            let e = check_seams(path, &[good, s], Some(4))
                .expect_err("damaged seam accepted")
                .to_string();
            assert!(e.contains("work/seams.json.zst"), "{e}");
            assert!(e.contains(&format!("{:?}", s.tiles)), "{e}");
        }
        // The weld knows no cores: only the tile indices go unchecked.
        assert!(check_seams(path, &[bad[3]], None).is_ok());
        assert!(check_seams(path, &[bad[0]], None).is_err());
    }

    fn sample() -> TileMesh {
        TileMesh {
            format: MESH_FORMAT.into(),
            version: MESH_VERSION,
            tile: 7,
            seams_key: "fnv1a64:0123456789abcdef".into(),
            vertices: vec![
                [0.1, -2.5e5, 3.0],
                [f64::MIN_POSITIVE, 1.0 / 3.0, -0.0],
                [4.0; 3],
            ],
            faces: vec![[0, 1, 2], [2, 1, 0]],
            seam: vec![1, 2],
            stats: TileMeshStats {
                patches: 11,
                seeds: 2,
                ..TileMeshStats::default()
            },
        }
    }

    /// Point (i, j) of the test grids: spacing 0.1 over [0, 1]² on z = 0.
    fn grid_point(i: u32, j: u32) -> [f64; 3] {
        [f64::from(i) * 0.1, f64::from(j) * 0.1, 0.0]
    }

    /// The 10 × 10 test grid without the vertices `gone_vertex` names and
    /// the cells (two faces each) `gone_cell` names: vertices, their kinds
    /// (the column x = 1, the seam, `Corner`, the rest `Smooth`), the
    /// vertex index of each grid point kept, faces.
    #[allow(clippy::type_complexity)]
    fn grid(
        gone_vertex: impl Fn(u32, u32) -> bool,
        gone_cell: impl Fn(u32, u32) -> bool,
    ) -> (
        Vec<[f64; 3]>,
        Vec<mesh::VertexKind>,
        HashMap<(u32, u32), u32>,
        Vec<[u32; 3]>,
    ) {
        let mut vertices = Vec::new();
        let mut kinds = Vec::new();
        let mut id: HashMap<(u32, u32), u32> = HashMap::new();
        for i in 0..=10 {
            for j in 0..=10 {
                if !gone_vertex(i, j) {
                    id.insert((i, j), vertices.len() as u32);
                    vertices.push(grid_point(i, j));
                    kinds.push(if i == 10 {
                        mesh::VertexKind::Corner
                    } else {
                        mesh::VertexKind::Smooth
                    });
                }
            }
        }
        let mut faces = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                if !gone_cell(i, j) {
                    let [a, b, c, d] =
                        [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)].map(|k| id[&k]);
                    faces.push([a, b, c]);
                    faces.push([a, c, d]);
                }
            }
        }
        (vertices, kinds, id, faces)
    }

    /// A flat tile mesh on z = 0, a grid of spacing 0.1 over [0, 1]², its
    /// seam the line x = 1 given as two curves meeting at y = 0.5 (a
    /// junction). The front stopped short of the seam between y = 0.3 and
    /// y = 0.7: the faces of the last column there and the seam points
    /// inside are missing. With `touch`, two faces reach the seam point
    /// y = 0.5 alone (the mesh touches the curve there, holding no segment).
    fn short_of_the_seam(touch: bool) -> (TriMesh, Vec<mesh::VertexKind>, [seam::SeamCurve; 2]) {
        let (vertices, kinds, id, mut faces) = grid(
            |i, j| i == 10 && (4..=6).contains(&j) && !(touch && j == 5),
            |i, j| i == 9 && (3..7).contains(&j),
        );
        if touch {
            let v = |i, j| id[&(i, j)];
            faces.push([v(9, 4), v(10, 5), v(9, 5)]);
            faces.push([v(9, 5), v(10, 5), v(9, 6)]);
        }
        let curve = |js: std::ops::RangeInclusive<u32>| seam::SeamCurve {
            seam: 0,
            points: js.map(|j| grid_point(10, j)).collect(),
            closed: false,
        };
        (
            TriMesh { vertices, faces },
            kinds,
            [curve(0..=5), curve(5..=10)],
        )
    }

    /// Faces on each seam segment, by the segment's exact end bits.
    fn faces_per_segment(m: &TriMesh, curves: &[seam::SeamCurve]) -> Vec<usize> {
        let mut count: HashMap<([u64; 3], [u64; 3]), usize> = HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                let (a, b) = (
                    m.vertices[f[k] as usize].map(f64::to_bits),
                    m.vertices[f[(k + 1) % 3] as usize].map(f64::to_bits),
                );
                *count.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        curves
            .iter()
            .flat_map(|c| c.points.windows(2))
            .map(|w| {
                let (a, b) = (w[0].map(f64::to_bits), w[1].map(f64::to_bits));
                count.get(&(a.min(b), a.max(b))).copied().unwrap_or(0)
            })
            .collect()
    }

    #[test]
    fn holes_beside_a_seam_are_closed_and_the_seam_side_stays_open() {
        // A flat 10 × 10 grid (h = ρ = 0.1) whose column x = 1 is the seam;
        // a hole of two cells beside it at x 0.8–0.9, and a cell on the seam
        // missing (a seam-gap, the seam-gap fill's: it stays open here).
        let (vertices, kinds, _, faces) = grid(
            |_, _| false,
            |i, j| (i == 8 && (5..7).contains(&j)) || (i == 9 && j == 8),
        );
        let mut m = TriMesh { vertices, faces };
        let curve = seam::SeamCurve {
            seam: 0,
            points: (0..=10).map(|j| grid_point(10, j)).collect(),
            closed: false,
        };
        let seams = [Seam {
            axis: 0,
            at: 1.0,
            lo: 0.0,
            hi: 1.0,
            tiles: [0, 1],
        }];
        let clip = Bounds3 {
            min: [f64::NEG_INFINITY; 3],
            max: [1.0, f64::INFINITY, f64::INFINITY],
        };
        let (nv, nf) = (m.vertices.len(), m.faces.len());
        let r = close_seam_side_holes(&mut m, &kinds, &[&curve], &seams, clip, 0.1);
        assert_eq!(r, (1, 1));
        assert_eq!(m.vertices.len(), nv);
        assert_eq!(m.faces.len(), nf + 4);
        // Only the grid's outer border is open (round the missing cell),
        // every seam segment but that cell's has one face.
        let mut count: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        assert!(count.values().all(|&n| n <= 2));
        assert_eq!(count.values().filter(|&&n| n == 1).count(), 42);
        let mut want = vec![1; 10];
        want[8] = 0;
        assert_eq!(faces_per_segment(&m, &[curve]), want);
    }

    #[test]
    fn seam_gap_fill_runs_through_a_junction_and_splits_where_the_mesh_touches() {
        for touch in [false, true] {
            let (mut m, mut kinds, curves) = short_of_the_seam(touch);
            let (nv, nf) = (m.vertices.len(), m.faces.len());
            let before = faces_per_segment(&m, &curves);
            assert_eq!(before.iter().filter(|&&n| n == 0).count(), 4, "{before:?}");
            let refs: Vec<&seam::SeamCurve> = curves.iter().collect();
            let st = fill_seam_gaps(&mut m, &mut kinds, &refs, 0.1);
            // The kinds follow the vertices the fill keeps.
            assert_eq!(kinds.len(), m.vertices.len());
            let runs = if touch { 2 } else { 1 };
            assert_eq!(
                st,
                SeamFillStats {
                    unheld: 4,
                    runs,
                    closed: runs,
                    ..SeamFillStats::default()
                }
            );
            // Every seam segment now has exactly one face; the added seam
            // points are the curves' own, bit for bit.
            assert_eq!(faces_per_segment(&m, &curves), vec![1; 10]);
            let added = if touch { 2 } else { 3 };
            assert_eq!(m.vertices.len(), nv + added);
            for v in &m.vertices[nv..] {
                assert!(curves.iter().any(|c| c.points.contains(v)), "{v:?}");
            }
            // The gap was 4 cells (8 triangles) less the 2 touching faces.
            assert_eq!(m.faces.len(), nf + if touch { 6 } else { 8 });
            let topo = crate::mesh::topology::check(&m);
            assert_eq!(topo.non_manifold_edges, 0, "{topo:?}");
            assert_eq!(topo.non_manifold_vertices, 0, "{topo:?}");
            assert_eq!(topo.inconsistent_orientation_edges, 0, "{topo:?}");
            assert_eq!(topo.boundary_loops, 1, "{topo:?}");
        }
    }

    #[test]
    fn tile_mesh_files_round_trip_bit_for_bit_and_reject_damage() {
        let dir = tempfile::tempdir().unwrap();
        let work = dir.path();
        let m = sample();
        let path = tile_mesh_path(work, 7);
        write_tile_mesh(&path, &m).unwrap();
        let r = read_tile_mesh(&path).unwrap();
        assert_eq!(r, m);
        let bits =
            |v: &[[f64; 3]]| -> Vec<[u64; 3]> { v.iter().map(|p| p.map(f64::to_bits)).collect() };
        assert_eq!(bits(&r.vertices), bits(&m.vertices));
        assert!(mesh_done(work, 7, &m.seams_key));
        assert!(!mesh_done(work, 7, "fnv1a64:other"));
        assert!(!mesh_done(work, 8, &m.seams_key));

        // Arrays cut short: the head's counts no longer match.
        let mut short = m.clone();
        short.faces.pop();
        let raw = {
            let p2 = work.join("short.pgmesh");
            write_tile_mesh(&p2, &short).unwrap();
            let mut head = zstd::decode_all(std::fs::read(&p2).unwrap().as_slice()).unwrap();
            // Announce the original face count over the shorter arrays.
            let text = String::from_utf8_lossy(&head).into_owned();
            let nl = text.find('\n').unwrap();
            let fixed = text[..nl].replace("\"faces\":1", "\"faces\":2");
            let mut out = fixed.into_bytes();
            out.extend_from_slice(&head.split_off(nl));
            out
        };
        std::fs::write(&path, zstd::encode_all(raw.as_slice(), 1).unwrap()).unwrap();
        let e = read_tile_mesh(&path).unwrap_err().to_string();
        assert!(e.contains("the head announces"), "{e}");
        // Not zstd at all, and a version-1 (all JSON) file.
        std::fs::write(&path, b"not a mesh").unwrap();
        assert!(read_tile_mesh(&path).is_err());
        assert!(!mesh_done(work, 7, &m.seams_key));
        let v1 = "{\"format\":\"patchgraph-tile-mesh\",\"version\":1,\"tile\":7}\n";
        std::fs::write(&path, zstd::encode_all(v1.as_bytes(), 1).unwrap()).unwrap();
        let e = read_tile_mesh(&path).unwrap_err().to_string();
        assert!(
            e.contains(&format!(
                "v1 (expected patchgraph-tile-mesh v{MESH_VERSION})"
            )),
            "{e}"
        );
    }
    #[test]
    fn a_sliver_over_three_seam_points_is_flipped_into_the_tile() {
        // Seam plane y = 0, the tile on y > 0, a floor z = 0. The front
        // joined seam points a and b across s (raised 0.01 by the
        // surface's noise): the face (a, b, s) stands in the seam plane,
        // at 90° to the floor face (b, a, x) beside it.
        let (a, s, b, x) = (
            [0.0, 0.0, 0.0],
            [0.5, 0.0, 0.01],
            [1.0, 0.0, 0.0],
            [0.5, 0.8, 0.0],
        );
        let curve = seam::SeamCurve {
            seam: 0,
            points: vec![a, s, b],
            closed: false,
        };
        let mut m = TriMesh {
            vertices: vec![a, s, b, x],
            faces: vec![[0, 2, 1], [2, 0, 3]],
        };
        assert_eq!(flip_seam_slivers(&mut m, &[&curve]), 1);
        // Both seam segments are now held by faces running into the tile,
        // the chord a–b is gone, and the orientation is kept.
        assert_eq!(m.faces, vec![[0, 3, 1], [3, 2, 1]]);
        let topo = crate::mesh::topology::check(&m);
        assert_eq!(topo.non_manifold_edges, 0, "{topo:?}");
        assert_eq!(unheld_segments(&m, &[&curve]), 0);
        // Where the seam curve bends in the floor (s beside the chord, not
        // above it), the face over the three points is part of the floor:
        // it stays.
        let bent = seam::SeamCurve {
            seam: 0,
            points: vec![a, [0.5, -0.3, 0.0], b],
            closed: false,
        };
        let mut m = TriMesh {
            vertices: vec![a, [0.5, -0.3, 0.0], b, x],
            faces: vec![[0, 2, 1], [2, 0, 3]],
        };
        let before = m.faces.clone();
        assert_eq!(flip_seam_slivers(&mut m, &[&bent]), 0);
        assert_eq!(m.faces, before);
    }
}
