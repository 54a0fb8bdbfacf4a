//! The tiled (out-of-core) pipeline after bucket: `tile`, then
//! [`crate::stitch`], then the per-tile `mesh` and `merge` stages
//! ([`super::tiled_mesh`]), and [`reconstruct_tiled`] which runs scan →
//! plan → bucket → tile → stitch → mesh → merge on one machine.
//!
//! Owns: the tile stage (one spill file → patch graph → features → tile
//! result file), the tile result format, scheduling of tiles under the
//! memory budget, and the one-process reference mesh of the stitched graph.
//! Does not own the per-tile mesh and merge ([`super::tiled_mesh`]), the split
//! into tiles ([`crate::tiling`]), the patch graph ([`crate::patch`]), the
//! features ([`crate::feature`]) or the mesher ([`crate::mesh`]).
//!
//! Work directory additions (next to what [`crate::tiling`] writes):
//!
//! ```text
//! DIR/tiles/tNNNNNN.pgtile   one tile result (zstd-compressed JSON, format below)
//! DIR/stitch/graph.pgstitch  the stitched global patch graph and joined lines
//! ```
//!
//! All geometry in these files is in the *work frame*: world coordinates
//! minus [`work_frame_origin`] (the manifest bounds' centre rounded down to
//! whole units), so every tile writes patches in one common frame and
//! UTM-sized inputs stay small and exact to f64 rounding.
//!
//! A tile result holds the patches the tile *owns* (the tile whose core
//! holds the patch centre, [`crate::tiling::TileIndex::core_tile`]), their
//! topology edges among each other, their edges to patches the tile does not
//! own (recorded by that patch's centre, which stitch matches to its owner),
//! and the tile's feature lines clipped to its core, with a flag on each end
//! that the clip cut (only such ends are joined across tiles).
//!
//! Meshing ([`mesh_and_merge`], as `tiling.mesh` says): tile by tile up to
//! shared seam curves, then welded ([`super::tiled_mesh`]; memory per tile,
//! parallel), or [`mesh_stitched`], the one-process mesh of the whole
//! stitched graph (no seams at all; the output mesh held whole). `auto`
//! takes the one-process mesh up to
//! [`crate::config::WHOLE_MESH_MAX_POINTS`] input points: it is the exact
//! one while the per-tile weld still leaves small holes where a seam curve
//! breaks off.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Condvar, Mutex};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Config, Length};
use crate::geom::{Bounds3, FeatureSet, LineKind, Polyline};
use crate::io::atomic::AtomicFile;
use crate::io::WriteError;
use crate::patch::{self, Frame, Lsf, Patch, PatchGraph, Primitive};
use crate::progress::{Progress, Silent};
use crate::tiling::{self, Manifest, TileIndex, WorkLock};

use super::local::{Reconstruction, RunReport, StageSeconds};

/// Folder of tile results inside a work directory.
pub const TILES_DIR: &str = "tiles";
/// Magic line of a tile result's JSON (`format` field).
pub const TILE_FORMAT: &str = "patchgraph-tile";
/// 3: `halo_lines`, the tile's lines beyond its core from where the clip cut
/// them (stitch extends an unjoined cut end along them).
pub const TILE_VERSION: u32 = 3;
/// zstd level of tile results and the stitched graph: they are small, so
/// the level hardly matters for time.
const ZSTD_LEVEL: i32 = 3;

/// Errors of the tile, stitch and merge stages.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TiledError {
    #[error("{path}: {message}")]
    Corrupt { path: PathBuf, message: String },
    #[error("{work}: {message}")]
    Stage { work: PathBuf, message: String },
    #[error("{path}: {source}")]
    Fs {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Path of tile `id`'s result file.
pub fn tile_result_path(work: &Path, id: u32) -> PathBuf {
    work.join(TILES_DIR).join(format!("t{id:06}.pgtile"))
}

/// The origin of the work frame: the manifest bounds' centre, rounded down
/// to whole units so the shift is exact.
pub fn work_frame_origin(m: &Manifest) -> [f64; 3] {
    if m.bounds.is_empty() {
        return [0.0; 3];
    }
    m.bounds.center().map(f64::floor)
}

/// A primitive as stored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum PrimitiveRecord {
    Plane,
    Cylinder { radius: f64 },
    Sphere { radius: f64 },
}

fn one_layer_kurtosis() -> f64 {
    3.0
}

/// One patch in the work frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatchRecord {
    pub center: [f64; 3],
    /// Frame origin, u, v, n.
    pub frame: [[f64; 3]; 4],
    pub lsf: [f64; 6],
    pub residual: f64,
    /// See [`Patch::kurtosis`]; 3 (claims nothing) in tile files written
    /// before it was recorded.
    #[serde(default = "one_layer_kurtosis")]
    pub kurtosis: f64,
    pub primitive: Option<PrimitiveRecord>,
    /// Points assigned to the patch in its tile.
    pub points: u32,
}

impl PatchRecord {
    fn from_patch(p: &Patch, shift: [f64; 3]) -> PatchRecord {
        let s = |a: [f64; 3]| [a[0] + shift[0], a[1] + shift[1], a[2] + shift[2]];
        PatchRecord {
            center: s(p.center),
            frame: [s(p.frame.origin), p.frame.u, p.frame.v, p.frame.n],
            lsf: p.lsf.c,
            residual: p.residual,
            kurtosis: p.kurtosis,
            primitive: p.primitive.map(|pr| match pr {
                Primitive::Plane => PrimitiveRecord::Plane,
                Primitive::Cylinder { radius } => PrimitiveRecord::Cylinder { radius },
                Primitive::Sphere { radius } => PrimitiveRecord::Sphere { radius },
            }),
            points: p.points.len() as u32,
        }
    }

    /// The patch (without its point list) in the work frame; `id` becomes
    /// its `origin_patch`.
    /// The same patch with the opposite normal ([`crate::patch::fit::flip_frame`]).
    pub fn flip(&mut self) {
        let f = self.to_patch(0);
        let (frame, lsf) = crate::patch::fit::flip_frame(&f.frame, &f.lsf);
        self.frame = [frame.origin, frame.u, frame.v, frame.n];
        self.lsf = lsf.c;
    }

    pub fn to_patch(&self, id: u32) -> Patch {
        Patch {
            center: self.center,
            frame: Frame {
                origin: self.frame[0],
                u: self.frame[1],
                v: self.frame[2],
                n: self.frame[3],
            },
            lsf: Lsf { c: self.lsf },
            points: Vec::new(),
            residual: self.residual,
            kurtosis: self.kurtosis,
            origin_patch: id,
            primitive: self.primitive.map(|pr| match pr {
                PrimitiveRecord::Plane => Primitive::Plane,
                PrimitiveRecord::Cylinder { radius } => Primitive::Cylinder { radius },
                PrimitiveRecord::Sphere { radius } => Primitive::Sphere { radius },
            }),
        }
    }
}

/// A topology edge from an owned patch to one the tile does not own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HaloEdge {
    /// Index into the tile's owned patches.
    pub owned: u32,
    /// Centre of the other patch in the work frame, as this tile fitted it.
    pub center: [f64; 3],
}

/// A feature line in the work frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LineRecord {
    pub kind: LineKind,
    pub points: Vec<[f64; 3]>,
    pub closed: bool,
    /// True where the clip to the tile core cut the line (start, end).
    pub cut: [bool; 2],
}

/// Counts of one tile run. No times: a result is a pure function of
/// (manifest, tile id, configuration), byte for byte.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TileStats {
    pub points: usize,
    /// Core points dropped as isolated ([`crate::patch::outliers`]; the
    /// halo's are dropped too, and counted by their own tile);
    /// `core_points` counts the core points kept.
    #[serde(default)]
    pub isolated_points: usize,
    pub core_points: usize,
    /// Patches of the whole tile graph (core and halo).
    pub patches_built: usize,
    pub patches_split: usize,
    /// Halo patches the optimiser left frozen (`optimize.halo_fringe`).
    #[serde(default)]
    pub patches_frozen: usize,
    pub noise: f64,
    /// Optimiser iterations run, and whether the energy's relative
    /// decrease fell below `optimize.tolerance` before
    /// `optimize.max_iterations` stopped it (a tile stopped by the cap has
    /// fits further from their optimum than a converged whole input).
    #[serde(default)]
    pub optimize_iterations: usize,
    #[serde(default)]
    pub optimize_converged: bool,
}

/// The tile result file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TileResult {
    pub format: String,
    pub version: u32,
    pub tile: u32,
    /// Hash of the manifest the tile was computed from; a result for another
    /// plan is recomputed.
    pub manifest_hash: String,
    /// [`tile_config_hash`] of the configuration the tile ran with; a
    /// result of other patch, segment, optimize, feature or border settings
    /// is recomputed.
    pub config_hash: String,
    pub frame_origin: [f64; 3],
    pub sigma: f64,
    pub patches: Vec<PatchRecord>,
    /// Edges among owned patches, (a, b) with a < b, sorted.
    pub edges: Vec<[u32; 2]>,
    pub halo_edges: Vec<HaloEdge>,
    pub lines: Vec<LineRecord>,
    /// The parts of the tile's lines outside its core that start or end
    /// where the clip cut a piece of `lines` (`cut` marks those ends, bit
    /// for bit the cut ends of `lines`): how the tile saw a crease or a
    /// border run on into its halo, for stitch to continue a cut end its
    /// neighbour did not meet ([`crate::stitch::join_gaps`]).
    #[serde(default)]
    pub halo_lines: Vec<LineRecord>,
    pub corners: Vec<[f64; 3]>,
    pub stats: TileStats,
}

/// Writes `value` as zstd-compressed JSON, atomically. Streams: the JSON
/// text goes through the encoder into the file, never whole into memory
/// (a stitched graph's text is several times its in-memory size).
pub(crate) fn write_zjson<T: Serialize>(path: &Path, value: &T) -> Result<(), WriteError> {
    write_zjson_level(path, value, ZSTD_LEVEL)
}

/// [`write_zjson`] at zstd `level` (the mesh stage's big intermediate
/// files use 1: JSON numbers compress as well there, twice as fast).
pub(crate) fn write_zjson_level<T: Serialize>(
    path: &Path,
    value: &T,
    level: i32,
) -> Result<(), WriteError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| WriteError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let f = AtomicFile::create_hidden(path)?;
    let err = |e: std::io::Error| WriteError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    let mut z = zstd::stream::write::Encoder::new(f, level).map_err(err)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 16, &mut z);
    serde_json::to_writer(&mut w, value).map_err(|e| err(e.into()))?;
    w.flush().map_err(err)?;
    drop(w);
    let f = z.finish().map_err(err)?;
    f.commit()
}

/// Reads zstd-compressed JSON, streaming (no whole-text buffer).
pub(crate) fn read_zjson<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, TiledError> {
    let file = std::fs::File::open(path).map_err(|source| TiledError::Fs {
        path: path.to_path_buf(),
        source,
    })?;
    let d = zstd::stream::read::Decoder::new(file).map_err(|e| TiledError::Corrupt {
        path: path.to_path_buf(),
        message: format!("not a zstd stream: {e}"),
    })?;
    serde_json::from_reader(std::io::BufReader::with_capacity(1 << 16, d)).map_err(|e| {
        TiledError::Corrupt {
            path: path.to_path_buf(),
            message: if e.is_io() {
                format!("not a zstd stream: {e}")
            } else {
                e.to_string()
            },
        }
    })
}

/// Loads a tile result and checks its format.
pub fn read_tile_result(path: &Path) -> Result<TileResult, TiledError> {
    let r: TileResult = read_zjson(path)?;
    check_format(path, (&r.format, r.version), (TILE_FORMAT, TILE_VERSION))?;
    Ok(r)
}

/// The error for a work-directory file of another format or version.
pub(crate) fn check_format(
    path: &Path,
    (format, version): (&str, u32),
    (want, want_version): (&str, u32),
) -> Result<(), TiledError> {
    if format == want && version == want_version {
        return Ok(());
    }
    Err(TiledError::Corrupt {
        path: path.to_path_buf(),
        message: format!("format {format} v{version} (expected {want} v{want_version})"),
    })
}

/// The manifest, its hash, and a check that bucket finished for it.
pub(crate) fn load_bucketed(work: &Path) -> crate::Result<(Manifest, String)> {
    let (m, hash) = Manifest::load(work)?;
    match tiling::BucketRecord::load(work)? {
        Some(rec) if rec.manifest_hash == hash => Ok((m, hash)),
        _ => Err(TiledError::Stage {
            work: work.to_path_buf(),
            message: "bucket has not finished for this plan: run `patchgraph bucket` first".into(),
        }
        .into()),
    }
}

/// True if tile `id` has a finished result for the manifest `hash`.
pub fn tile_done(work: &Path, id: u32, hash: &str, config_hash: &str) -> bool {
    zjson_head(&tile_result_path(work, id)).is_some_and(|head| {
        head.contains(&format!(
            "\"format\":\"{TILE_FORMAT}\",\"version\":{TILE_VERSION},\"tile\":{id},\
             \"manifest_hash\":\"{hash}\",\"config_hash\":\"{config_hash}\""
        ))
    })
}

/// Hash of every configuration field that shapes a tile result: the patch,
/// segment, optimize, feature and border sections, with σ and the noise as
/// the plan fixed them ([`tile_patch_config`]). Input, mesh and tiling
/// settings do not enter (they are the plan's, or later stages').
pub fn tile_config_hash(cfg: &Config, m: &Manifest) -> String {
    let text = serde_json::to_string(&(
        &tile_patch_config(cfg, m),
        &cfg.segment,
        &cfg.optimize,
        &cfg.feature,
        &cfg.border,
    ))
    .unwrap_or_default();
    format!("fnv1a64:{:016x}", crate::tiling::fnv1a64(text.as_bytes()))
}

/// The patch section a tile runs with: the configured one with the plan's
/// σ, so patches agree across borders, and the plan's noise level when it
/// measured one, so every tile tests alike.
fn tile_patch_config(cfg: &Config, m: &Manifest) -> crate::config::PatchConfig {
    let mut patch = cfg.patch.clone();
    patch.sigma = Length::Value(m.sigma);
    if let Some(n) = m.noise {
        patch.noise = Length::Value(n);
    }
    patch
}

/// The first few KiB of a zstd JSON file's text: enough for the leading
/// fields (`format`, `version`, `tile`, `manifest_hash`, which
/// [`TileResult`] serialises first), so done checks over thousands of
/// tiles do not decode whole results. The file is complete whenever it
/// exists (written by rename), so the head decides.
pub(crate) fn zjson_head(path: &Path) -> Option<String> {
    let file = std::fs::File::open(path).ok()?;
    let mut d = zstd::stream::read::Decoder::new(file).ok()?;
    let mut buf = vec![0u8; 4096];
    let mut n = 0;
    while n < buf.len() {
        match d.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(_) => return None,
        }
    }
    buf.truncate(n);
    Some(String::from_utf8_lossy(&buf).into_owned())
}

/// Runs the tile stage for one tile and writes its result; returns it.
/// Holds the tile's lock ([`WorkLock::tile`]) meanwhile; the directory lock
/// is the caller's (the `tile` command holds it shared).
pub fn run_tile(
    work: &Path,
    id: u32,
    cfg: &Config,
    progress: &dyn Progress,
) -> crate::Result<TileResult> {
    let (m, hash) = load_bucketed(work)?;
    let index = TileIndex::new(&m.tiles)?;
    // An id outside the plan is refused before a lock file is made for it.
    m.tile(id)?;
    let _lock = WorkLock::tile(work, id)?;
    let r = compute_tile(work, &m, &hash, &index, id, cfg, progress)?;
    write_zjson(&tile_result_path(work, id), &r)?;
    Ok(r)
}

fn compute_tile(
    work: &Path,
    m: &Manifest,
    hash: &str,
    index: &TileIndex,
    id: u32,
    cfg: &Config,
    progress: &dyn Progress,
) -> crate::Result<TileResult> {
    let mut tp = tiling::read_tile(work, id)?;
    let frame_origin = work_frame_origin(m);
    let shift = [0, 1, 2].map(|a| tp.origin[a] - frame_origin[a]);
    let mut cfg = cfg.clone();
    cfg.patch = tile_patch_config(&cfg, m);
    // Isolated points, by the plan's spacing when it has one: at the
    // defaults the rule's ball (6 spacings) is far inside the halo (2σ or
    // more, σ ≥ 8 spacings), so a core point is judged on all of its
    // neighbours and every tile keeps or drops it as the whole input would.
    let points_read = tp.len();
    let (keep, iso) = patch::outliers::isolated_mask(&tp.points_local, &cfg, m.spacing);
    let isolated_core = (0..tp.len()).filter(|&i| !keep[i] && tp.is_core[i]).count();
    if iso.removed > 0 {
        tp.retain(&keep);
    }
    drop(keep);
    let core_points = tp.is_core.iter().filter(|&&c| c).count();
    let mut out = TileResult {
        format: TILE_FORMAT.into(),
        version: TILE_VERSION,
        tile: id,
        manifest_hash: hash.to_string(),
        config_hash: tile_config_hash(&cfg, m),
        frame_origin,
        sigma: m.sigma,
        patches: Vec::new(),
        edges: Vec::new(),
        halo_edges: Vec::new(),
        lines: Vec::new(),
        halo_lines: Vec::new(),
        corners: Vec::new(),
        stats: TileStats {
            points: points_read,
            isolated_points: isolated_core,
            core_points,
            ..TileStats::default()
        },
    };
    // A tile without core points owns nothing; one with too few points for
    // a graph owns nothing either (its neighbours' halos cover its data).
    if core_points == 0 {
        return Ok(out);
    }
    let seed = tile_seed(cfg.patch.seed, id);
    let (graph, ps) = match build_tile_graph(&tp, m, &cfg, seed, progress) {
        Ok(g) => g,
        Err(patch::PatchError::TooFewPoints { .. }) => {
            return Ok(out);
        }
        Err(e) => return Err(e.into()),
    };
    let short = if m.keep_strong_short_lines {
        crate::feature::ShortLines::KeepStrong
    } else {
        crate::feature::ShortLines::Prune
    };
    let (features, _) =
        crate::feature::extract_with(&graph, &tp.points_local, &cfg.feature, &cfg.border, short);

    let owns = |p: [f64; 3]| index.core_tile(p[0] + tp.origin[0], p[1] + tp.origin[1]) == id;
    let mut local_id = vec![u32::MAX; graph.patches.len()];
    for (k, p) in graph.patches.iter().enumerate() {
        if owns(p.center) {
            local_id[k] = out.patches.len() as u32;
            out.patches.push(PatchRecord::from_patch(p, shift));
        }
    }
    let sh = |a: [f64; 3]| [a[0] + shift[0], a[1] + shift[1], a[2] + shift[2]];
    for (k, nbrs) in graph.adjacency.iter().enumerate() {
        let a = local_id[k];
        if a == u32::MAX {
            continue;
        }
        for &q in nbrs {
            let b = local_id[q as usize];
            if b == u32::MAX {
                out.halo_edges.push(HaloEdge {
                    owned: a,
                    center: sh(graph.patches[q as usize].center),
                });
            } else if a < b {
                out.edges.push([a, b]);
            }
        }
    }
    out.edges.sort_unstable();

    // Features: clipped to the core in the tile frame, then shifted.
    // Faces of the core on the plan's outer bounds do not clip: lines may
    // run a little past the data, and nobody else owns that side.
    let lim = |a: usize| {
        let lo = if tp.core.min[a] <= m.bounds.min[a] {
            f64::NEG_INFINITY
        } else {
            tp.core.min[a] - tp.origin[a]
        };
        let hi = if tp.core.max[a] >= m.bounds.max[a] {
            f64::INFINITY
        } else {
            tp.core.max[a] - tp.origin[a]
        };
        [lo, hi]
    };
    let (cx, cy) = (lim(0), lim(1));
    for l in &features.lines {
        for mut piece in clip_polyline(l, cx, cy) {
            for p in &mut piece.points {
                *p = sh(*p);
            }
            out.lines.push(piece);
        }
        for mut piece in clip_polyline_outside(l, cx, cy) {
            if piece.cut[0] || piece.cut[1] {
                for p in &mut piece.points {
                    *p = sh(*p);
                }
                out.halo_lines.push(piece);
            }
        }
    }
    out.corners = features
        .corners
        .iter()
        .filter(|c| owns(**c))
        .map(|c| sh(*c))
        .collect();
    out.stats.patches_built = ps.patches;
    out.stats.patches_split = ps.split_patches;
    out.stats.patches_frozen = ps.frozen;
    out.stats.noise = ps.noise;
    out.stats.optimize_iterations = ps.iterations;
    out.stats.optimize_converged = ps.iterations < cfg.optimize.max_iterations;
    Ok(out)
}

/// What the tile stage keeps of building its patch graph.
struct TileGraphStats {
    patches: usize,
    split_patches: usize,
    frozen: usize,
    noise: f64,
    iterations: usize,
}

/// The patch graph of one tile: [`patch::init::init`] and segmentation as
/// in [`patch::build`], then the optimisation with the halo's fringe frozen
/// ([`halo_fringe`]).
fn build_tile_graph(
    tp: &tiling::TilePoints,
    m: &Manifest,
    cfg: &Config,
    seed: u64,
    progress: &dyn Progress,
) -> Result<(PatchGraph, TileGraphStats), patch::PatchError> {
    let pts = &tp.points_local;
    let (mut graph, init) = patch::init::init(pts, tp.origin, cfg, progress)?;
    let seg = patch::segment::segment(&mut graph, pts, cfg, seed, progress);
    let frozen = halo_fringe(&graph, tp, m, cfg.optimize.halo_fringe);
    let opt = patch::optimize::optimize_frozen(
        &mut graph,
        pts,
        cfg,
        patch::optimize::CurvatureWeight::Paper,
        &frozen,
        progress,
    );
    let stats = TileGraphStats {
        patches: graph.patches.len(),
        split_patches: seg.split_patches,
        frozen: frozen.iter().filter(|&&f| f).count(),
        noise: init.noise,
        iterations: opt.iterations,
    };
    Ok((graph, stats))
}

/// The patches of a tile whose centre lies within `width`·σ of a face of the
/// halo box that cuts the data (not one on the plan's outer bounds). Centres
/// are at least σ apart, so such a patch's cell reaches past the halo and
/// its points are a cut-off part of it: its fit extrapolates and it misses
/// the neighbours outside. Left in the optimisation, these patches pull the
/// halo and through it the core's border patches towards their bad fits
/// (room 2×2 at a 2σ halo: Chamfer 1σ–4σ inside the core border 30–45 %
/// worse than untiled, against 4 % deep inside); frozen, they keep their
/// own fits and the rest of the halo is fitted against the core alone.
fn halo_fringe(graph: &PatchGraph, tp: &tiling::TilePoints, m: &Manifest, width: f64) -> Vec<bool> {
    let reach = width * m.sigma;
    graph
        .patches
        .iter()
        .map(|p| {
            (0..2).any(|a| {
                let w = p.center[a] + tp.origin[a];
                (tp.halo.min[a] > m.bounds.min[a] && w - tp.halo.min[a] < reach)
                    || (tp.halo.max[a] < m.bounds.max[a] && tp.halo.max[a] - w < reach)
            })
        })
        .collect()
}

/// The seed of a tile: the configured seed mixed with the tile id, so tiles
/// draw independent but reproducible random numbers.
pub fn tile_seed(seed: u64, tile: u32) -> u64 {
    let mut x = seed ^ (u64::from(tile).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Clips a polyline to the XY box [x0, x1) × [y0, y1) (Liang–Barsky per
/// segment). Pieces that stay whole keep `closed`; each piece records which
/// of its ends the clip cut.
pub fn clip_polyline(l: &Polyline, x: [f64; 2], y: [f64; 2]) -> Vec<LineRecord> {
    let pts = &l.points;
    let n = pts.len();
    let inside = |p: &[f64; 3]| p[0] >= x[0] && p[0] < x[1] && p[1] >= y[0] && p[1] < y[1];
    if n == 0 {
        return Vec::new();
    }
    if pts.iter().all(inside) {
        return vec![LineRecord {
            kind: l.kind,
            points: pts.clone(),
            closed: l.closed,
            cut: [false, false],
        }];
    }
    let segs = if l.closed { n } else { n - 1 };
    let mut pieces = Pieces::new(l.kind);
    for s in 0..segs {
        let (a, b) = (pts[s], pts[(s + 1) % n]);
        let Some((t0, t1)) = clip_segment(a, b, x, y) else {
            pieces.end(false);
            continue;
        };
        let cut_start = t0 > 0.0 || !inside(&a);
        pieces.add(lerp(a, b, t0), lerp(a, b, t1), t0 == 0.0, cut_start);
        if t1 < 1.0 || !inside(&b) {
            pieces.end(true);
        }
    }
    let mut out = pieces.finish();
    // A closed line cut open: the piece running through the first point
    // continues the last piece.
    if l.closed && out.len() >= 2 && !out[0].cut[0] && !out[out.len() - 1].cut[1] {
        if let Some(first) = out.first().cloned() {
            let last = out.len() - 1;
            out[last].points.extend_from_slice(&first.points[1..]);
            out[last].cut[1] = first.cut[1];
            out.remove(0);
        }
    }
    out.retain(|r| r.points.len() >= 2);
    out
}

/// The parts of a polyline outside the XY box that [`clip_polyline`] keeps,
/// each piece with the ends that lie on the box (`cut`); those end points
/// are computed as [`clip_polyline`] computes its cut ends, so they match
/// them bit for bit. A closed line's pieces are not joined across its
/// first point.
pub fn clip_polyline_outside(l: &Polyline, x: [f64; 2], y: [f64; 2]) -> Vec<LineRecord> {
    let pts = &l.points;
    let n = pts.len();
    if n < 2 {
        return Vec::new();
    }
    let segs = if l.closed { n } else { n - 1 };
    let mut pieces = Pieces::new(l.kind);
    for s in 0..segs {
        let (a, b) = (pts[s], pts[(s + 1) % n]);
        let inner = clip_segment(a, b, x, y);
        // Outside intervals of this segment, each with whether its ends
        // lie on the box.
        let parts: Vec<(f64, f64, bool, bool)> = match inner {
            None => vec![(0.0, 1.0, false, false)],
            Some((t0, t1)) => {
                let mut v = Vec::new();
                if t0 > 0.0 {
                    v.push((0.0, t0, false, true));
                }
                if t1 < 1.0 {
                    v.push((t1, 1.0, true, false));
                }
                v
            }
        };
        for (u, w, on_u, on_w) in parts {
            pieces.add(lerp(a, b, u), lerp(a, b, w), u == 0.0 && !on_u, on_u);
            if on_w {
                pieces.end(true);
            }
        }
        // A segment ending inside the box ends the piece there.
        if inner.is_some_and(|(_, t1)| t1 == 1.0) {
            pieces.end(false);
        }
    }
    let mut out = pieces.finish();
    out.retain(|r| r.points.len() >= 2);
    out
}

/// The pieces [`clip_polyline`] and [`clip_polyline_outside`] build,
/// segment by segment: the open piece and those already ended.
struct Pieces {
    kind: LineKind,
    out: Vec<LineRecord>,
    cur: Option<LineRecord>,
}

impl Pieces {
    fn new(kind: LineKind) -> Self {
        Pieces {
            kind,
            out: Vec::new(),
            cur: None,
        }
    }

    /// Adds the stretch p→q: onto the open piece if it `joins` it (starts
    /// where that piece ends), else as a new piece whose start is cut by
    /// the box if `cut_start`.
    fn add(&mut self, p: [f64; 3], q: [f64; 3], joins: bool, cut_start: bool) {
        match self.cur.as_mut() {
            Some(c) if joins => c.points.push(q),
            _ => {
                self.end(false);
                self.cur = Some(LineRecord {
                    kind: self.kind,
                    points: vec![p, q],
                    closed: false,
                    cut: [cut_start, false],
                });
            }
        }
    }

    /// Ends the open piece, if any; `cut`: its end lies on the box.
    fn end(&mut self, cut: bool) {
        if let Some(mut c) = self.cur.take() {
            c.cut[1] |= cut;
            self.out.push(c);
        }
    }

    fn finish(mut self) -> Vec<LineRecord> {
        self.end(false);
        self.out
    }
}

/// The point at parameter t of segment a→b, exactly a or b at the ends
/// (so cut points computed from either side of a box match bit for bit).
fn lerp(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    if t == 0.0 {
        a
    } else if t == 1.0 {
        b
    } else {
        [0, 1, 2].map(|i| a[i] + t * (b[i] - a[i]))
    }
}

/// Parameter interval of segment a→b inside the half-open box, or None.
fn clip_segment(a: [f64; 3], b: [f64; 3], x: [f64; 2], y: [f64; 2]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (axis, lim) in [(0, x), (1, y)] {
        let d = b[axis] - a[axis];
        for (p, q) in [(-d, a[axis] - lim[0]), (d, lim[1] - a[axis])] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
    }
    (t0 < t1).then_some((t0, t1))
}

/// Order in which `tile --all` starts tiles. Results do not depend on it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TileOrder {
    /// Largest (most points with halo) first, so the long poles start early.
    #[default]
    LargestFirst,
    /// The reverse of that (tests use it to show order independence).
    Reverse,
}

/// What `tile --all` did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TileAllReport {
    pub tiles: usize,
    pub computed: Vec<u32>,
    /// Computed tiles whose optimiser stopped at `optimize.max_iterations`
    /// before converging.
    pub at_iteration_cap: Vec<u32>,
    pub skipped: usize,
    pub budget_bytes: u64,
    pub seconds: f64,
}

/// Memory budget of the tile stage in bytes: `tiling.memory_mib`, or half
/// the machine's RAM when 0 (4 GiB if that cannot be read).
pub fn memory_budget(cfg: &Config) -> u64 {
    if cfg.tiling.memory_mib > 0 {
        return cfg.tiling.memory_mib << 20;
    }
    let total_kib = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<u64>().ok())
        })
        .unwrap_or(8 << 20);
    total_kib * 1024 / 2
}

/// Runs every tile without a finished result, in parallel under the memory
/// budget (a tile is admitted while the estimates of the tiles in flight
/// fit; one tile always runs even if alone it exceeds the budget). Each
/// tile's lock is held while it is computed.
pub fn run_all_tiles(
    work: &Path,
    cfg: &Config,
    order: TileOrder,
    progress: &dyn Progress,
) -> crate::Result<TileAllReport> {
    let t0 = Instant::now();
    let (m, hash) = load_bucketed(work)?;
    let config_hash = tile_config_hash(cfg, &m);
    let index = TileIndex::new(&m.tiles)?;
    let estimate = |id: u32| {
        let t = &m.tiles[id as usize];
        (t.expected_core + t.expected_halo) * tiling::consts::TILE_BYTES_PER_POINT
    };
    let mut todo: Vec<u32> = m
        .tiles
        .iter()
        .map(|t| t.id)
        .filter(|&id| !tile_done(work, id, &hash, &config_hash))
        .collect();
    todo.sort_by(|&a, &b| estimate(b).cmp(&estimate(a)).then(a.cmp(&b)));
    if order == TileOrder::Reverse {
        todo.reverse();
    }
    let budget = memory_budget(cfg);
    let gate = Gate::new(budget);
    progress.start("tiles", Some(todo.len() as u64));
    let results: Vec<crate::Result<bool>> = todo
        .par_iter()
        .map(|&id| {
            let need = estimate(id);
            gate.acquire(need);
            // The tile's lock while it is computed: another process on it
            // (a `tile --id` task) fails this tile, not the others.
            let r = WorkLock::tile(work, id)
                .map_err(crate::Error::from)
                .and_then(|_lock| {
                    let r = compute_tile(work, &m, &hash, &index, id, cfg, &Silent)?;
                    write_zjson(&tile_result_path(work, id), &r)?;
                    Ok(r.stats.optimize_converged || r.stats.patches_built == 0)
                });
            gate.release(need);
            progress.advance(1);
            r
        })
        .collect();
    progress.finish("tiles");
    let mut at_cap = Vec::new();
    for (r, &id) in results.into_iter().zip(&todo) {
        if !r? {
            at_cap.push(id);
        }
    }
    Ok(TileAllReport {
        tiles: m.tiles.len(),
        skipped: m.tiles.len() - todo.len(),
        at_iteration_cap: at_cap,
        computed: todo,
        budget_bytes: budget,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Admission by estimated bytes.
pub(crate) struct Gate {
    budget: u64,
    used: Mutex<u64>,
    cv: Condvar,
}

impl Gate {
    pub(crate) fn new(budget: u64) -> Gate {
        Gate {
            budget,
            used: Mutex::new(0),
            cv: Condvar::new(),
        }
    }
    pub(crate) fn acquire(&self, need: u64) {
        let mut used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        while *used > 0 && *used + need > self.budget {
            used = self.cv.wait(used).unwrap_or_else(|e| e.into_inner());
        }
        *used += need;
    }
    pub(crate) fn release(&self, need: u64) {
        let mut used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        *used = used.saturating_sub(need);
        self.cv.notify_all();
    }
}

/// The mesh of the whole stitched graph in one process, in world
/// coordinates, with its features and a report: the reference the per-tile
/// mesh ([`super::tiled_mesh`]) is compared with in tests.
pub fn mesh_stitched(
    work: &Path,
    cfg: &Config,
    progress: &dyn Progress,
) -> crate::Result<Reconstruction> {
    let t0 = Instant::now();
    let (m, _) = Manifest::load(work)?;
    let st = crate::stitch::load(work)?;
    let graph = st.to_patch_graph();
    let features = st.features();
    let o = st.frame_origin;
    let mg = super::local::mesh_graph(&graph, features, o, cfg, progress)?;
    let (mesh, features, topo) = (mg.mesh, mg.features, mg.topology);
    let count = |k: LineKind| features.lines.iter().filter(|l| l.kind == k).count();
    let report = RunReport {
        input_points: m.total_points as usize,
        isolated_points: st.report.isolated_points,
        origin: o,
        sigma: graph.sigma,
        noise: graph.noise,
        edge_length: mg.edge_length,
        patches: graph.patches.len(),
        topology_edges: graph.adjacency.iter().map(|a| a.len()).sum::<usize>() / 2,
        crease_lines: count(LineKind::Crease),
        border_lines: count(LineKind::Border),
        corners: features.corners.len(),
        vertices: mesh.vertices.len(),
        faces: mesh.faces.len(),
        non_manifold_edges: topo.non_manifold_edges,
        non_manifold_vertices: topo.non_manifold_vertices,
        inconsistent_orientation_edges: topo.inconsistent_orientation_edges,
        self_intersecting_edges: topo.self_intersecting_edges,
        boundary_loops: topo.boundary_loops,
        components: topo.components,
        open_front_edges: mg.stats.open_edges,
        thin_shells: mg.stats.thin_shells,
        seconds: StageSeconds {
            triangulate: mg.seconds,
            total: t0.elapsed().as_secs_f64(),
            ..StageSeconds::default()
        },
        ..RunReport::default()
    };
    Ok(Reconstruction {
        mesh,
        features,
        report,
    })
}

/// The mesh stage and merge, as `tiling.mesh` chooses
/// ([`crate::config::TilingConfig::mesh_per_tile`]): per tile (meshing the
/// tiles without a finished mesh first) and welded, or the stitched graph
/// in one process.
pub fn mesh_and_merge(
    work: &Path,
    cfg: &Config,
    order: TileOrder,
    progress: &dyn Progress,
) -> crate::Result<Reconstruction> {
    let (m, _) = Manifest::load(work)?;
    if cfg.tiling.mesh_per_tile(m.total_points) {
        super::tiled_mesh::run_all_meshes(work, cfg, order, progress)?;
        Ok(super::weld::merge_meshes(work, cfg, progress)?.0)
    } else {
        mesh_stitched(work, cfg, progress)
    }
}

/// Options of [`reconstruct_tiled`].
#[derive(Clone, Debug, Default)]
pub struct TiledOptions {
    /// Force an N × M grid instead of the budget-driven plan.
    pub tiles: Option<(u32, u32)>,
    pub order: TileOrder,
}

/// [`mesh_and_merge`] with the mesh written to `output` instead of held:
/// per tile it is streamed by the weld ([`super::weld::merge_to_unnamed`]:
/// memory bounded by the largest tile), in one process it is written from
/// memory. Returns the features, the report and the mesh file, complete
/// but not yet under its name: the caller commits it with the run's other
/// outputs ([`AtomicFile::commit_together`], mesh last).
pub fn mesh_and_merge_to(
    work: &Path,
    cfg: &Config,
    order: TileOrder,
    output: &Path,
    opts: &crate::io::MeshWriteOptions,
    progress: &dyn Progress,
) -> crate::Result<(FeatureSet, RunReport, AtomicFile)> {
    let (m, _) = Manifest::load(work)?;
    if cfg.tiling.mesh_per_tile(m.total_points) {
        super::tiled_mesh::run_all_meshes(work, cfg, order, progress)?;
        let (r, file) = super::weld::merge_to_unnamed(work, cfg, output, opts, progress)?;
        Ok((r.features, r.report, file))
    } else {
        let rec = mesh_stitched(work, cfg, progress)?;
        let file = crate::io::mesh_file(output, &rec.mesh, opts)?;
        Ok((rec.features, rec.report, file))
    }
}

/// scan → plan → bucket → tile → stitch → mesh → merge on one machine, reusing
/// whatever finished stages the work directory already holds.
pub fn reconstruct_tiled(
    inputs: &[PathBuf],
    work: &Path,
    open: tiling::Opener,
    cfg: &Config,
    opts: &TiledOptions,
    progress: &dyn Progress,
) -> crate::Result<Reconstruction> {
    run_tiled_stages(inputs, work, open, cfg, opts, progress, || {
        let rec = mesh_and_merge(work, cfg, opts.order, progress)?;
        Ok(((rec.mesh, rec.features), rec.report))
    })
    .map(|((mesh, features), report)| Reconstruction {
        mesh,
        features,
        report,
    })
}

/// [`reconstruct_tiled`] with the mesh written to `output` by
/// [`mesh_and_merge_to`] (the tiled path's write options,
/// [`super::weld::write_options`]); returns the unnamed mesh file with what
/// the other outputs need.
pub fn reconstruct_tiled_to(
    inputs: &[PathBuf],
    work: &Path,
    open: tiling::Opener,
    cfg: &Config,
    opts: &TiledOptions,
    output: &Path,
    progress: &dyn Progress,
) -> crate::Result<TiledOutput> {
    run_tiled_stages(inputs, work, open, cfg, opts, progress, || {
        let wopts = super::weld::write_options(work, cfg)?;
        let (features, report, mesh) =
            mesh_and_merge_to(work, cfg, opts.order, output, &wopts, progress)?;
        Ok(((features, wopts, mesh), report))
    })
    .map(|((features, write_options, mesh), report)| TiledOutput {
        features,
        report,
        write_options,
        mesh,
    })
}

/// What [`reconstruct_tiled_to`] leaves for the caller: the mesh file,
/// complete but not yet under its name, and what the other outputs need.
pub struct TiledOutput {
    pub features: FeatureSet,
    pub report: RunReport,
    pub write_options: crate::io::MeshWriteOptions,
    /// Commit it with the lines and report
    /// ([`AtomicFile::commit_together`], mesh last).
    pub mesh: AtomicFile,
}

/// The stages of [`reconstruct_tiled`], with `mesh` for the last two.
fn run_tiled_stages<T>(
    inputs: &[PathBuf],
    work: &Path,
    open: tiling::Opener,
    cfg: &Config,
    opts: &TiledOptions,
    progress: &dyn Progress,
    mesh: impl FnOnce() -> crate::Result<(T, RunReport)>,
) -> crate::Result<(T, RunReport)> {
    let t0 = Instant::now();
    let popts = tiling::PlanOptions {
        tiles: opts.tiles,
        ..tiling::PlanOptions::default()
    };
    let workers = rayon::current_num_threads().max(1);
    let bopts = tiling::BucketOptions { workers };
    tiling::plan_work_dir(work, inputs, open, cfg, &popts, progress)?;
    tiling::bucket(work, cfg, open, &bopts, progress)?;
    let read_s = t0.elapsed().as_secs_f64();
    let t = Instant::now();
    run_all_tiles(work, cfg, opts.order, progress)?;
    let tiles_s = t.elapsed().as_secs_f64();
    crate::stitch::stitch(work, cfg, progress)?;
    let t = Instant::now();
    let (extra, mut report) = mesh()?;
    report.seconds.triangulate = t.elapsed().as_secs_f64();
    // Per-tile counts for the report.
    let (m, _) = Manifest::load(work)?;
    let mut stats: BTreeMap<u32, TileStats> = BTreeMap::new();
    for t in &m.tiles {
        let r = read_tile_result(&tile_result_path(work, t.id))?;
        stats.insert(t.id, r.stats);
    }
    report.patches_initial = stats.values().map(|s| s.patches_built).sum();
    report.patches_split = stats.values().map(|s| s.patches_split).sum();
    report.seconds.read = read_s;
    report.seconds.init = tiles_s;
    report.seconds.total = t0.elapsed().as_secs_f64();
    Ok((extra, report))
}

/// Bounds of the work frame's tile cores, for tests and reports.
pub fn core_bounds_in_frame(m: &Manifest) -> Vec<Bounds3> {
    let o = work_frame_origin(m);
    m.tiles
        .iter()
        .map(|t| Bounds3 {
            min: [0, 1, 2].map(|a| t.core.min[a] - o[a]),
            max: [0, 1, 2].map(|a| t.core.max[a] - o[a]),
        })
        .collect()
}

/// The feature set of line records (dropping the cut flags).
pub(crate) fn lines_to_features(lines: &[LineRecord], corners: &[[f64; 3]]) -> FeatureSet {
    FeatureSet {
        lines: lines
            .iter()
            .map(|l| Polyline {
                kind: l.kind,
                points: l.points.clone(),
                closed: l.closed,
            })
            .collect(),
        corners: corners.to_vec(),
    }
}

/// An empty graph with the given σ in the frame at `frame_origin`, for
/// callers that assemble one.
pub(crate) fn empty_graph(sigma: f64, noise: f64, frame_origin: [f64; 3]) -> PatchGraph {
    PatchGraph {
        sigma,
        noise,
        patches: Vec::new(),
        adjacency: Vec::new(),
        point_normals: Vec::new(),
        frame_origin,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(pts: &[[f64; 2]], closed: bool) -> Polyline {
        Polyline {
            kind: LineKind::Crease,
            points: pts.iter().map(|p| [p[0], p[1], 0.0]).collect(),
            closed,
        }
    }

    #[test]
    fn clip_cuts_at_the_core_boundary_and_flags_cut_ends() {
        // Runs from x = -1 to x = 3 across the box [0, 2) × [0, 2).
        let l = line(&[[-1.0, 1.0], [0.5, 1.0], [1.5, 1.0], [3.0, 1.0]], false);
        let r = clip_polyline(&l, [0.0, 2.0], [0.0, 2.0]);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].points.len(), 4);
        assert_eq!(r[0].points[0], [0.0, 1.0, 0.0]);
        assert_eq!(r[0].points[3], [2.0, 1.0, 0.0]);
        assert_eq!(r[0].cut, [true, true]);
        // Leaves and re-enters: two pieces.
        let l = line(&[[0.5, 0.5], [0.5, 3.0], [1.5, 3.0], [1.5, 0.5]], false);
        let r = clip_polyline(&l, [0.0, 2.0], [0.0, 2.0]);
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].cut, [false, true]);
        assert_eq!(r[1].cut, [true, false]);
        assert_eq!(r[0].points[1], [0.5, 2.0, 0.0]);
        // Wholly inside and closed stays closed.
        let l = line(&[[0.5, 0.5], [1.0, 0.5], [1.0, 1.0]], true);
        let r = clip_polyline(&l, [0.0, 2.0], [0.0, 2.0]);
        assert_eq!(r.len(), 1);
        assert!(r[0].closed);
        // A closed square straddling x = 2 becomes one open piece, cut twice.
        let l = line(&[[1.0, 0.5], [3.0, 0.5], [3.0, 1.5], [1.0, 1.5]], true);
        let r = clip_polyline(&l, [0.0, 2.0], [0.0, 2.0]);
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(r[0].cut, [true, true]);
        assert_eq!(r[0].points.first(), Some(&[2.0, 1.5, 0.0]));
        assert_eq!(r[0].points.last(), Some(&[2.0, 0.5, 0.0]));
    }

    #[test]
    fn the_outside_pieces_start_where_the_clip_cut_bit_for_bit() {
        // A line leaving the box [0, 2)² at x = 2 and coming back, and
        // running out at y = 0.
        let l = line(
            &[[1.0, 1.0], [3.0, 1.3], [3.0, 1.7], [1.0, 1.9], [0.5, -1.0]],
            false,
        );
        let inside = clip_polyline(&l, [0.0, 2.0], [0.0, 2.0]);
        let outside = clip_polyline_outside(&l, [0.0, 2.0], [0.0, 2.0]);
        assert_eq!(inside.len(), 2, "{inside:?}");
        assert_eq!(outside.len(), 2, "{outside:?}");
        // Out at x = 2 and back: both ends on the box, matching the
        // inside pieces' cut ends exactly.
        let o = &outside[0];
        assert_eq!(o.cut, [true, true]);
        assert_eq!(o.points[0], inside[0].points[inside[0].points.len() - 1]);
        assert_eq!(o.points[o.points.len() - 1], inside[1].points[0]);
        assert_eq!(o.points[1..3], [[3.0, 1.3, 0.0], [3.0, 1.7, 0.0]]);
        // Out at y = 0 to the line's end.
        let o = &outside[1];
        assert_eq!(o.cut, [true, false]);
        assert_eq!(o.points[0], inside[1].points[inside[1].points.len() - 1]);
        assert_eq!(o.points[1], [0.5, -1.0, 0.0]);
        // A line inside has no outside piece.
        let l = line(&[[0.5, 0.5], [1.5, 0.5]], false);
        assert!(clip_polyline_outside(&l, [0.0, 2.0], [0.0, 2.0]).is_empty());
    }

    #[test]
    fn tile_seeds_differ_and_repeat() {
        assert_eq!(tile_seed(7, 3), tile_seed(7, 3));
        assert_ne!(tile_seed(7, 3), tile_seed(7, 4));
        assert_ne!(tile_seed(7, 3), tile_seed(8, 3));
    }
}
