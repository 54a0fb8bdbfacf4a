//! Stitch: the tile results of a work directory → one global patch graph
//! with cross-tile topology edges and joined feature lines.
//!
//! Owns: global patch ids, the orientation of tiles against each other,
//! cross-tile edge matching, joining feature lines
//! cut by tile borders, and the stitched-graph file `stitch/graph.pgstitch`
//! (zstd-compressed JSON, work frame; see [`crate::pipeline::tiled`]). Does
//! not own the per-tile graphs (the tile stage) or meshing.
//!
//! - Ids: tiles in id order, then each tile's owned patches in its order, so
//!   the numbering depends on nothing but the results.
//! - Orientation: each tile oriented its graph alone; before matching, the
//!   tiles are turned over where their halo matches say they disagree
//!   (`orient_across_tiles`), so the normal test below compares normals
//!   of one orientation.
//! - Cross-tile edges: a tile records each edge from an owned patch to a
//!   patch it does not own by that patch's centre. The owner's copies of
//!   that patch are the patches of other tiles within [`MATCH_FACTOR`]·σ of
//!   the centre; each one that passes segmentation's normal test
//!   ([`crate::patch::segment::consistency_dot`] ≥ `segment.normal_dot`)
//!   gets the edge. Not just the nearest: where the owner split the patch
//!   at a crease, the nearest copy may be the sub-patch on the other side
//!   (room 2×2: 24 of 155 normal rejections had a copy on the right side).
//!   Either side's proposal makes the edge; the adjacency is symmetric.
//! - Lines: ends the core clip cut are joined when they come from different
//!   tiles, are of one kind, lie within σ of each other and their outward
//!   tangents point against each other (within [`JOIN_MAX_ANGLE_DEG`]);
//!   pairs are taken closest first, the two end points become their
//!   midpoint, and chains that close become closed lines.
//! - Corners: a corner near the border of two cores can be kept by both
//!   tiles, each at its own estimate; estimates of different tiles within
//!   the corner radius become one corner their lines end on
//!   ([`crate::feature::merge_corner_estimates`]); a cut end no join
//!   continued runs on to a corner just ahead of it
//!   ([`close_cut_ends_at_corners`]).
//! - Re-optimisation of boundary patches against their neighbours across
//!   tiles is not done: each tile runs the optimiser (§3.3) inside
//!   `patch::build` over core + halo, so a boundary patch is optimised with
//!   its halo neighbours, but the two tiles' copies are not reconciled.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::config::{Config, FeatureConfig};
use crate::geom::{FeatureSet, LineKind, Polyline};
use crate::patch::segment::consistency_dot;
use crate::patch::PatchGraph;
use crate::pipeline::tiled::{
    self, lines_to_features, read_tile_result, tile_result_path, LineRecord, PatchRecord,
    TiledError,
};
use crate::progress::Progress;
use crate::spatial::KdIndex;

pub const STITCH_DIR: &str = "stitch";
pub const GRAPH_FILE: &str = "graph.pgstitch";
pub const STITCH_FORMAT: &str = "patchgraph-stitch";
pub const STITCH_VERSION: u32 = 1;
/// A recorded halo centre matches an owned patch within this many σ.
pub const MATCH_FACTOR: f64 = 0.75;
/// Cut line ends join when their tangents deviate at most this much from
/// exactly opposite.
pub const JOIN_MAX_ANGLE_DEG: f64 = 45.0;

/// What stitch did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StitchReport {
    pub tiles: usize,
    /// Input points the tiles dropped as isolated (each counted by the
    /// tile whose core holds it; [`crate::patch::outliers`]).
    #[serde(default)]
    pub isolated_points: usize,
    pub patches: usize,
    pub edges_within_tiles: usize,
    /// Halo edges recorded by all tiles.
    pub halo_edges: usize,
    /// Of those, with no patch of another tile within the match radius.
    pub unmatched: usize,
    /// Of those, with candidates that all failed the normal test.
    pub rejected_normal: usize,
    /// Distinct cross-tile edges made.
    pub cross_edges: usize,
    /// Corner estimates that went because another tile kept an estimate
    /// of the same corner: each such group became one corner
    /// ([`crate::feature::merge_corner_estimates`]).
    #[serde(default)]
    pub corners_merged: usize,
    /// Cut line ends no other tile's piece continued, run on to the corner
    /// ahead of them ([`close_cut_ends_at_corners`]).
    #[serde(default)]
    pub cut_ends_to_corners: usize,
    /// Tiles whose patches were turned over to agree with their
    /// neighbours across tile borders (`orient_across_tiles`).
    #[serde(default)]
    pub tiles_flipped: usize,
    pub lines_in: usize,
    pub lines_out: usize,
    pub joins: usize,
    /// Gaps bridged after that, where a crease or border line still ended
    /// at a tile border ([`join_gaps`]).
    #[serde(default)]
    pub gap_joins: usize,
    /// Always false: no cross-tile re-optimisation (see the module doc).
    pub reoptimised: bool,
}

/// The stitched graph as stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StitchedGraph {
    pub format: String,
    pub version: u32,
    pub manifest_hash: String,
    pub frame_origin: [f64; 3],
    pub sigma: f64,
    pub noise: f64,
    pub patches: Vec<PatchRecord>,
    /// Owning tile of every patch.
    pub tile_of: Vec<u32>,
    /// (a, b), a < b, sorted.
    pub edges: Vec<[u32; 2]>,
    pub lines: Vec<LineRecord>,
    pub corners: Vec<[f64; 3]>,
    pub report: StitchReport,
}

impl StitchedGraph {
    /// The graph as the mesher's input (patches without point lists).
    pub fn to_patch_graph(&self) -> PatchGraph {
        let mut g = tiled::empty_graph(self.sigma, self.noise, self.frame_origin);
        g.patches = self
            .patches
            .iter()
            .enumerate()
            .map(|(i, p)| p.to_patch(i as u32))
            .collect();
        g.adjacency = vec![Vec::new(); self.patches.len()];
        for &[a, b] in &self.edges {
            g.adjacency[a as usize].push(b);
            g.adjacency[b as usize].push(a);
        }
        for l in &mut g.adjacency {
            l.sort_unstable();
        }
        g
    }

    /// The joined feature lines and corners (work frame).
    pub fn features(&self) -> FeatureSet {
        lines_to_features(&self.lines, &self.corners)
    }
}

/// What the merge needs of the stitched graph, read from the same file
/// without holding the patches or edges: they are only counted while the
/// stream is parsed, so memory is the feature lines', not the graph's.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct StitchSummary {
    pub format: String,
    pub version: u32,
    pub manifest_hash: String,
    pub frame_origin: [f64; 3],
    pub sigma: f64,
    pub noise: f64,
    /// Number of stitched patches.
    #[serde(rename = "patches", deserialize_with = "count_seq")]
    pub patch_count: usize,
    /// Number of topology edges.
    #[serde(rename = "edges", deserialize_with = "count_seq")]
    pub edge_count: usize,
    pub lines: Vec<LineRecord>,
    pub corners: Vec<[f64; 3]>,
    pub report: StitchReport,
}

impl StitchSummary {
    /// The joined feature lines and corners (work frame).
    pub fn features(&self) -> FeatureSet {
        lines_to_features(&self.lines, &self.corners)
    }
}

/// Counts the elements of a sequence, skipping their contents.
fn count_seq<'de, D: serde::Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    struct Counter;
    impl<'de> serde::de::Visitor<'de> for Counter {
        type Value = usize;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a sequence")
        }
        fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<usize, A::Error> {
            let mut n = 0;
            while seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                n += 1;
            }
            Ok(n)
        }
    }
    d.deserialize_seq(Counter)
}

/// Reads [`StitchSummary`] from `stitch/graph.pgstitch`.
pub fn load_summary(work: &Path) -> crate::Result<StitchSummary> {
    read_graph(work, |g: &StitchSummary| {
        (&g.format, g.version, &g.manifest_hash)
    })
}

pub fn graph_path(work: &Path) -> PathBuf {
    work.join(STITCH_DIR).join(GRAPH_FILE)
}

/// Loads `stitch/graph.pgstitch`.
pub fn load(work: &Path) -> crate::Result<StitchedGraph> {
    read_graph(work, |g: &StitchedGraph| {
        (&g.format, g.version, &g.manifest_hash)
    })
}

/// Reads `stitch/graph.pgstitch` as `T` (the whole graph or its summary)
/// and checks the format, version and plan `tag` finds in it: a graph
/// stitched for an earlier plan of the directory (another input, another
/// tiling) is refused, or the mesh and merge stages would write that
/// plan's survey under this one's name.
fn read_graph<T: DeserializeOwned>(
    work: &Path,
    tag: impl Fn(&T) -> (&str, u32, &str),
) -> crate::Result<T> {
    let path = graph_path(work);
    let hash = check_plan(work)?;
    let g: T = tiled::read_zjson(&path)?;
    let (format, version, plan) = tag(&g);
    tiled::check_format(&path, (format, version), (STITCH_FORMAT, STITCH_VERSION))?;
    if plan != hash {
        return Err(stale(work));
    }
    Ok(g)
}

/// Checks, from the head of `stitch/graph.pgstitch` alone, that the
/// stitched graph is of the directory's current plan, and returns the
/// plan's hash. The mesh stage's own files are keyed by the graph's bytes,
/// so this is what keeps a directory planned again (another input,
/// another tiling) from meshing and merging the old plan's graph.
pub fn check_plan(work: &Path) -> crate::Result<String> {
    let (_, hash) = crate::tiling::Manifest::load(work)?;
    let path = graph_path(work);
    if !path.exists() {
        return Err(TiledError::Stage {
            work: work.to_path_buf(),
            message: "no stitched graph: run `patchgraph stitch` first".into(),
        }
        .into());
    }
    match tiled::zjson_head(&path) {
        Some(head) if head.contains(&format!("\"manifest_hash\":\"{hash}\"")) => Ok(hash),
        Some(_) => Err(stale(work)),
        None => Err(TiledError::Corrupt {
            path,
            message: "not a zstd JSON stitched graph: rerun `patchgraph stitch`".into(),
        }
        .into()),
    }
}

fn stale(work: &Path) -> crate::Error {
    TiledError::Stage {
        work: work.to_path_buf(),
        message: "the stitched graph is of an earlier plan: run `patchgraph bucket`, \
                  `tile --all` and `stitch` for this one first"
            .into(),
    }
    .into()
}

/// Stitches every tile result of `work` and writes the stitched graph.
pub fn stitch(work: &Path, cfg: &Config, progress: &dyn Progress) -> crate::Result<StitchReport> {
    let (m, hash) = tiled::load_bucketed(work)?;
    progress.start("stitch", Some(m.tiles.len() as u64));
    let mut results = Vec::with_capacity(m.tiles.len());
    for t in &m.tiles {
        let path = tile_result_path(work, t.id);
        if !path.exists() {
            return Err(TiledError::Stage {
                work: work.to_path_buf(),
                message: format!("tile {} has no result: run `patchgraph tile --all`", t.id),
            }
            .into());
        }
        let r = read_tile_result(&path)?;
        if r.manifest_hash != hash || r.tile != t.id {
            return Err(TiledError::Corrupt {
                path,
                message: "computed for another plan: rerun `patchgraph tile`".into(),
            }
            .into());
        }
        results.push(r);
        progress.advance(1);
    }
    let g = stitch_results(results, m.sigma, cfg, &hash, tiled::work_frame_origin(&m));
    // Level 1: as good on JSON numbers as 3, in half the time.
    crate::pipeline::tiled::write_zjson_level(&graph_path(work), &g, 1)?;
    progress.finish("stitch");
    Ok(g.report)
}

/// The pure part of [`stitch`]: tile results in tile order → stitched graph.
/// Takes the results by value and moves their patches out, so the patches
/// are held once (at 100 M points there are millions).
pub fn stitch_results(
    mut results: Vec<tiled::TileResult>,
    sigma: f64,
    cfg: &Config,
    manifest_hash: &str,
    frame_origin: [f64; 3],
) -> StitchedGraph {
    let mut rep = StitchReport {
        tiles: results.len(),
        isolated_points: results.iter().map(|r| r.stats.isolated_points).sum(),
        ..StitchReport::default()
    };
    let mut patches = Vec::new();
    let mut tile_of = Vec::new();
    let mut base = Vec::with_capacity(results.len());
    for r in &mut results {
        base.push(patches.len() as u32);
        tile_of.extend(std::iter::repeat_n(r.tile, r.patches.len()));
        patches.append(&mut r.patches);
    }
    let mut edges: BTreeSet<[u32; 2]> = BTreeSet::new();
    for (r, &b0) in results.iter().zip(&base) {
        for &[a, b] in &r.edges {
            edges.insert([a + b0, b + b0]);
        }
    }
    rep.edges_within_tiles = edges.len();

    let centres: Vec<[f64; 3]> = patches.iter().map(|p| p.center).collect();
    let index = KdIndex::new(&centres);
    let radius = MATCH_FACTOR * sigma;
    // Every halo edge's candidates in other tiles with their consistency
    // dots, found once: the orientation pass reads them, and the edge test
    // then reads them with the sign of the flips between the two tiles
    // (turning a patch over keeps its surface and negates its normal).
    let mut matches: Vec<(u32, Vec<(u32, f64)>)> = Vec::new();
    for (r, &b0) in results.iter().zip(&base) {
        for h in &r.halo_edges {
            let a = h.owned + b0;
            let pa = patches[a as usize].to_patch(a);
            let near = index
                .within(&h.center, radius)
                .into_iter()
                .filter(|&(j, _)| tile_of[j] != r.tile)
                .map(|(b, _)| {
                    let pb = patches[b].to_patch(b as u32);
                    (b as u32, consistency_dot(&pa, &pb))
                })
                .collect();
            matches.push((a, near));
        }
    }
    let flip = orient_across_tiles(&patches, &base, &matches, cfg.segment.normal_dot);
    for (p, &f) in patches.iter_mut().zip(&flip) {
        if f {
            p.flip();
        }
    }
    // An empty tile shares its base with the next one.
    let mut firsts = base.clone();
    firsts.dedup();
    rep.tiles_flipped = firsts
        .iter()
        .filter(|&&b0| flip.get(b0 as usize) == Some(&true))
        .count();
    let mut cross = 0usize;
    for (a, near) in &matches {
        rep.halo_edges += 1;
        if near.is_empty() {
            rep.unmatched += 1;
            continue;
        }
        let mut any = false;
        for &(b, d) in near {
            let d = if flip[*a as usize] != flip[b as usize] {
                -d
            } else {
                d
            };
            if d < cfg.segment.normal_dot {
                continue;
            }
            any = true;
            if edges.insert([(*a).min(b), (*a).max(b)]) {
                cross += 1;
            }
        }
        if !any {
            rep.rejected_normal += 1;
        }
    }
    rep.cross_edges = cross;

    // Lines, in tile order, with the tile of each.
    let mut lines = Vec::new();
    let mut line_tile = Vec::new();
    let mut corners = Vec::new();
    let mut corner_tile = Vec::new();
    let mut halo_lines = Vec::new();
    for r in &mut results {
        line_tile.extend(std::iter::repeat_n(r.tile, r.lines.len()));
        lines.append(&mut r.lines);
        corner_tile.extend(std::iter::repeat_n(r.tile, r.corners.len()));
        corners.append(&mut r.corners);
        halo_lines.append(&mut r.halo_lines);
    }
    rep.lines_in = lines.len();
    let (joined, joins) = join_lines(&lines, &line_tile, sigma);
    let (mut joined, gap_joins) = join_gaps(joined, &halo_lines, sigma, &cfg.feature);
    let mut pts: Vec<Vec<[f64; 3]>> = joined
        .iter_mut()
        .map(|l| std::mem::take(&mut l.points))
        .collect();
    let closed: Vec<bool> = joined.iter().map(|l| l.closed).collect();
    rep.corners_merged = crate::feature::merge_corner_estimates(
        &mut pts,
        &closed,
        &mut corners,
        &corner_tile,
        sigma,
        &cfg.feature,
    );
    for (l, p) in joined.iter_mut().zip(pts) {
        l.points = p;
    }
    rep.cut_ends_to_corners = close_cut_ends_at_corners(&mut joined, &corners, sigma, &cfg.feature);
    rep.lines_out = joined.len();
    rep.joins = joins;
    rep.gap_joins = gap_joins;
    rep.patches = patches.len();

    // Noise: the point-weighted mean of the tiles' estimates.
    let (mut wn, mut w) = (0.0, 0.0);
    for r in &results {
        if r.stats.core_points > 0 && r.stats.patches_built > 0 {
            wn += r.stats.noise * r.stats.core_points as f64;
            w += r.stats.core_points as f64;
        }
    }
    StitchedGraph {
        format: STITCH_FORMAT.into(),
        version: STITCH_VERSION,
        manifest_hash: manifest_hash.to_string(),
        frame_origin,
        sigma,
        noise: if w > 0.0 { wn / w } else { 0.0 },
        patches,
        tile_of,
        edges: edges.into_iter().collect(),
        lines: joined,
        corners,
        report: rep,
    }
}

/// The global orientation pass. Each tile orients its own graph (core and
/// halo), every connected component pointing away from its own centroid
/// ([`crate::patch::init::orient`]); where two tiles see different parts
/// of an open scene the rule can choose differently (the judge's room at
/// 2×2: one tile's floor up, the next one's down), every cross-tile edge
/// between them then fails the signed normal test, the stitched graph
/// falls apart along the seam and the mesher leaves a slit there. Here the
/// tiles vote: every halo edge's candidate pair whose normals agree up to
/// sign (|consistency dot| ≥ `normal_dot`) adds its signed dot to its two
/// tiles' tally; pairs of tiles are then joined strongest tally first (a
/// maximum spanning forest, ties by tile order), each join fixing the two
/// tiles' relative orientation, and each joined group is pointed outward
/// as a whole by the in-memory rule
/// ([`crate::patch::init::outward_negate`] over all its patches), as the
/// untiled run orients the whole scene. A tile that joins no other keeps
/// its orientation. Returns per patch whether to turn it over.
fn orient_across_tiles(
    patches: &[PatchRecord],
    base: &[u32],
    matches: &[(u32, Vec<(u32, f64)>)],
    normal_dot: f64,
) -> Vec<bool> {
    let n = patches.len();
    // Units: whole tiles, each by its first patch (a tile's patches are
    // contiguous from its base). A tile orients each connected component
    // of its core and halo together, and its owned patches alone fall into
    // more pieces than that (the halo joins them): flipping such pieces one
    // by one split one tile's floor into up and down (room 4×4, seed 2),
    // so the tile decides as one.
    let mut unit = vec![0usize; n];
    for (k, &b0) in base.iter().enumerate() {
        let end = base.get(k + 1).map_or(n, |&e| e as usize);
        for u in unit.iter_mut().take(end).skip(b0 as usize) {
            *u = b0 as usize;
        }
    }
    let mut tally: std::collections::BTreeMap<(usize, usize), f64> = Default::default();
    for (a, near) in matches {
        let a = *a as usize;
        for &(b, d) in near {
            let b = b as usize;
            if d.abs() >= normal_dot && unit[a] != unit[b] {
                let k = (unit[a].min(unit[b]), unit[a].max(unit[b]));
                *tally.entry(k).or_insert(0.0) += d;
            }
        }
    }
    let mut joins: Vec<((usize, usize), f64)> = tally.into_iter().collect();
    joins.sort_by(|x, y| y.1.abs().total_cmp(&x.1.abs()).then(x.0.cmp(&y.0)));
    // Union-find over tiles with the parity to the parent.
    let mut parent: Vec<usize> = (0..n).collect();
    let mut parity = vec![false; n];
    fn find(parent: &mut [usize], parity: &mut [bool], i: usize) -> (usize, bool) {
        let mut path = Vec::new();
        let mut x = i;
        while parent[x] != x {
            path.push(x);
            x = parent[x];
        }
        // Compress: each node's parity to the root, from the top down.
        let mut acc = false;
        for &y in path.iter().rev() {
            acc ^= parity[y];
            parity[y] = acc;
            parent[y] = x;
        }
        (x, if path.is_empty() { false } else { parity[i] })
    }
    let mut grouped = vec![false; n];
    for ((a, b), t) in joins {
        if t == 0.0 {
            continue;
        }
        let (ra, pa) = find(&mut parent, &mut parity, a);
        let (rb, pb) = find(&mut parent, &mut parity, b);
        if ra == rb {
            continue;
        }
        let (lo, hi) = (ra.min(rb), ra.max(rb));
        parent[hi] = lo;
        parity[hi] = pa ^ pb ^ (t < 0.0);
        grouped[lo] = true;
    }
    let mut flip = vec![false; n];
    let mut groups: std::collections::BTreeMap<usize, Vec<u32>> = Default::default();
    for i in 0..n {
        let (r, p) = find(&mut parent, &mut parity, unit[i]);
        flip[i] = p;
        if grouped[r] {
            groups.entry(r).or_default().push(i as u32);
        }
    }
    let normals: Vec<[f64; 3]> = patches.iter().map(|p| p.frame[3]).collect();
    let origins: Vec<[f64; 3]> = patches.iter().map(|p| p.frame[0]).collect();
    for members in groups.values() {
        if crate::patch::init::outward_negate(&normals, &origins, members, &flip) {
            for &k in members {
                flip[k as usize] = !flip[k as usize];
            }
        }
    }
    flip
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// End `e` of line `e / 2` (0 start, 1 end): its point and outward
/// tangent, taken to the first vertex at least `reach` away (the clip can
/// leave a tiny last segment whose direction is noise).
fn end_of(lines: &[LineRecord], e: usize, reach: f64) -> ([f64; 3], Option<[f64; 3]>) {
    let p = &lines[e / 2].points;
    let order: Box<dyn Iterator<Item = &[f64; 3]>> = if e.is_multiple_of(2) {
        Box::new(p.iter())
    } else {
        Box::new(p.iter().rev())
    };
    let mut it = order;
    let q = *it.next().unwrap_or(&[0.0; 3]);
    let mut r = q;
    for &x in it {
        r = x;
        if norm(sub(q, x)) >= reach {
            break;
        }
    }
    let d = sub(q, r);
    let l = norm(d);
    (q, (l > 0.0).then(|| d.map(|c| c / l)))
}

/// Runs each cut end that no join continued on to a corner ahead of it, and
/// returns how many. A line that leaves a core within one point spacing
/// (`upsample_step` σ) of a corner in the next core loses that stretch:
/// the neighbour's piece of it has a single point and is no line (the
/// judge's room at 2×2, seed 1, patch seed 0: a pillar's foot crease began
/// 3.6 cm from its corner, and the floor's front ran into the footprint
/// through the gap). A corner within the corner radius (`corner_merge` σ)
/// of the end, within [`JOIN_MAX_ANGLE_DEG`] of the line's outward
/// tangent, and not the line's other end, becomes the end; the gap is
/// filled with points one spacing apart.
pub fn close_cut_ends_at_corners(
    lines: &mut [LineRecord],
    corners: &[[f64; 3]],
    sigma: f64,
    cfg: &FeatureConfig,
) -> usize {
    let r = cfg.corner_merge * sigma;
    let step = cfg.upsample_step * sigma;
    if corners.is_empty() || r.is_nan() || r <= 0.0 || step.is_nan() || step <= 0.0 {
        return 0;
    }
    let cos_max = JOIN_MAX_ANGLE_DEG.to_radians().cos();
    let index = KdIndex::new(corners);
    let mut closed = 0;
    for i in 0..lines.len() {
        for side in 0..2 {
            let l = &lines[i];
            if l.closed || l.points.len() < 2 || !l.cut[side] {
                continue;
            }
            let (q, t) = end_of(lines, 2 * i + side, 0.5 * sigma);
            let Some(t) = t else {
                continue;
            };
            let other = if side == 0 {
                l.points[l.points.len() - 1]
            } else {
                l.points[0]
            };
            let best = index
                .within(&q, r)
                .into_iter()
                .filter(|&(c, d)| {
                    let to = sub(corners[c], q);
                    d > 0.0
                        && corners[c] != other
                        && (to[0] * t[0] + to[1] * t[1] + to[2] * t[2]) >= cos_max * d
                })
                .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            let Some((c, d)) = best else {
                continue;
            };
            let k = (d / step).ceil().max(1.0) as usize;
            let fill: Vec<[f64; 3]> = (1..=k)
                .map(|j| {
                    let f = j as f64 / k as f64;
                    [0, 1, 2].map(|a| q[a] + f * (corners[c][a] - q[a]))
                })
                .collect();
            let l = &mut lines[i];
            if side == 0 {
                let mut pts: Vec<[f64; 3]> = fill.into_iter().rev().collect();
                pts.append(&mut l.points);
                l.points = pts;
            } else {
                l.points.extend(fill);
            }
            l.cut[side] = false;
            closed += 1;
        }
    }
    closed
}

/// Joins cut ends of lines from different tiles; returns the lines and the
/// number of joins.
pub fn join_lines(lines: &[LineRecord], tile: &[u32], sigma: f64) -> (Vec<LineRecord>, usize) {
    let n = lines.len();
    let cos_max = (JOIN_MAX_ANGLE_DEG.to_radians()).cos();
    // Cut ends of open lines.
    let ends: Vec<usize> = (0..2 * n)
        .filter(|&e| {
            let l = &lines[e / 2];
            !l.closed && l.points.len() >= 2 && l.cut[e % 2]
        })
        .collect();
    let pts: Vec<[f64; 3]> = ends.iter().map(|&e| end_of(lines, e, 0.0).0).collect();
    let index = KdIndex::new(&pts);
    let mut cands: Vec<(f64, usize, usize)> = Vec::new();
    for &ea in &ends {
        let (pa, ta) = end_of(lines, ea, 0.5 * sigma);
        for (j, d) in index.within(&pa, sigma) {
            let eb = ends[j];
            if eb <= ea || tile[eb / 2] == tile[ea / 2] || lines[eb / 2].kind != lines[ea / 2].kind
            {
                continue;
            }
            let (_, tb) = end_of(lines, eb, 0.5 * sigma);
            let (Some(ta), Some(tb)) = (ta, tb) else {
                continue;
            };
            let dot = ta[0] * tb[0] + ta[1] * tb[1] + ta[2] * tb[2];
            if -dot >= cos_max {
                cands.push((d, ea, eb));
            }
        }
    }
    cands.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut partner = vec![usize::MAX; 2 * n];
    let mut joins = 0;
    for &(_, a, b) in &cands {
        if partner[a] == usize::MAX && partner[b] == usize::MAX {
            partner[a] = b;
            partner[b] = a;
            joins += 1;
        }
    }

    let mut used = vec![false; n];
    let mut out = Vec::new();
    for i in 0..n {
        if used[i] {
            continue;
        }
        // A closed line has no cut end to join: it stays as it is, closed
        // (walked as a chain, it came out open, with its two ends a step
        // apart: the mesh beside the gap of a drilled hole's rim loop ran
        // 2-5 cm off the surface on the judge's block, 2x2 and 4x4).
        if lines[i].closed {
            used[i] = true;
            out.push(lines[i].clone());
            continue;
        }
        // Walk back from i's start to the chain's head (or detect a cycle).
        let mut e = 2 * i;
        let mut cycle = false;
        for _ in 0..=n {
            let p = partner[e];
            if p == usize::MAX {
                break;
            }
            e = p ^ 1;
            if e / 2 == i {
                cycle = true;
                e = 2 * i;
                break;
            }
        }
        // Walk forward, entering each line at end `e`.
        let head = e / 2;
        let mut rec = LineRecord {
            kind: lines[head].kind,
            points: Vec::new(),
            closed: false,
            cut: [lines[head].cut[e % 2], false],
        };
        loop {
            let l = e / 2;
            used[l] = true;
            let mut p = lines[l].points.clone();
            if e % 2 == 1 {
                p.reverse();
            }
            if let Some(last) = rec.points.last_mut() {
                *last = mid(*last, p[0]);
                rec.points.extend_from_slice(&p[1..]);
            } else {
                rec.points = p;
            }
            let exit = e ^ 1;
            rec.cut[1] = lines[l].cut[exit % 2];
            let q = partner[exit];
            if q == usize::MAX {
                break;
            }
            if used[q / 2] {
                // Back at the head of a cycle: close it.
                if cycle && q / 2 == head && rec.points.len() >= 2 {
                    let last = rec.points.len() - 1;
                    rec.points[0] = mid(rec.points[0], rec.points[last]);
                    rec.points.pop();
                    rec.closed = true;
                    rec.cut = [false, false];
                }
                break;
            }
            e = q;
        }
        out.push(rec);
    }
    (out, joins)
}

/// Bit pattern of a point, for exact lookups of line ends.
fn key(p: [f64; 3]) -> [u64; 3] {
    p.map(f64::to_bits)
}

/// Joins crease and border lines that [`join_lines`] left ending at a tile border
/// (a cut end) to a line within the tile passes' join reach that continues
/// them ([`crate::feature::join_crease_gaps`]): the neighbour's trace of the
/// crease stopped short of the border, so there was no cut end to meet.
/// A cut end first runs on along its tile's own trace beyond the border
/// (`halo`, [`tiled::TileResult::halo_lines`]) up to where that comes within
/// the trace radius of another line; the neighbour's line may stop farther
/// from the border than the join reach. An extension that joins nothing is
/// taken back: a crease only one tile saw, and only in its halo, stays out.
/// Border lines get the same extension and join another border end within
/// one corner radius ([`join_border_gaps`]). The join runs on small groups, each the lines with an end within reach
/// of a cut end, linked through shared lines, so the cost stays with the
/// number of such ends, not the square of all lines. Returns the lines
/// (a joined group in place of its first line) and the number of joins.
pub fn join_gaps(
    mut lines: Vec<LineRecord>,
    halo: &[LineRecord],
    sigma: f64,
    fcfg: &FeatureConfig,
) -> (Vec<LineRecord>, usize) {
    let reach = crate::feature::crease_join_reach(fcfg) * sigma;
    // Border ends join only as close as two line ends that meet in one
    // corner: a border has no straight-continuation test to confirm a
    // longer bridge, and two openings can run close.
    let border_reach = fcfg.corner_merge * sigma;
    let joins_gaps = |k: LineKind| matches!(k, LineKind::Crease | LineKind::Border);
    let open = |l: &LineRecord| joins_gaps(l.kind) && !l.closed && l.points.len() >= 2;
    if !lines.iter().any(|l| open(l) && (l.cut[0] || l.cut[1])) {
        return (lines, 0);
    }
    // Halo pieces by their cut end points.
    let mut halo_at: std::collections::BTreeMap<[u64; 3], (usize, bool)> = Default::default();
    for (i, h) in halo.iter().enumerate() {
        if !joins_gaps(h.kind) || h.points.len() < 2 {
            continue;
        }
        if h.cut[0] {
            halo_at.entry(key(h.points[0])).or_insert((i, true));
        }
        if h.cut[1] {
            halo_at
                .entry(key(h.points[h.points.len() - 1]))
                .or_insert((i, false));
        }
    }
    // Every line point with its line, to stop an extension at another line.
    let mut owner: Vec<usize> = Vec::new();
    let mut all: Vec<[f64; 3]> = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        for &p in &l.points {
            owner.push(i);
            all.push(p);
        }
    }
    let pts_index = KdIndex::new(&all);
    let stop = crate::feature::TRACE_RADIUS * sigma;
    // Extension tips → the cut point they grew from.
    let mut tips: std::collections::BTreeMap<[u64; 3], [u64; 3]> = Default::default();
    for (i, l) in lines.iter_mut().enumerate() {
        if !open(l) {
            continue;
        }
        for at_start in [true, false] {
            if !l.cut[if at_start { 0 } else { 1 }] {
                continue;
            }
            let end = if at_start {
                l.points[0]
            } else {
                l.points[l.points.len() - 1]
            };
            let Some(&(h, from_start)) = halo_at.get(&key(end)) else {
                continue;
            };
            if halo[h].kind != l.kind {
                continue;
            }
            let mut run: Vec<[f64; 3]> = halo[h].points.clone();
            if !from_start {
                run.reverse();
            }
            let ext: Vec<[f64; 3]> = run[1..]
                .iter()
                .copied()
                .take_while(|p| {
                    pts_index
                        .within(p, stop)
                        .iter()
                        .all(|&(j, _)| owner[j] == i)
                })
                .collect();
            let Some(&tip) = ext.last() else {
                continue;
            };
            tips.insert(key(tip), key(end));
            if at_start {
                let mut p: Vec<[f64; 3]> = ext.into_iter().rev().collect();
                p.extend_from_slice(&l.points);
                l.points = p;
            } else {
                l.points.extend(ext);
            }
        }
    }
    // Ends of open creases: (line, point, loose). A cut end, extended or
    // not, is loose.
    let mut ends: Vec<(usize, [f64; 3], bool)> = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        if open(l) {
            let (a, b) = (l.points[0], l.points[l.points.len() - 1]);
            ends.push((i, a, l.cut[0] || tips.contains_key(&key(a))));
            ends.push((i, b, l.cut[1] || tips.contains_key(&key(b))));
        }
    }
    let pts: Vec<[f64; 3]> = ends.iter().map(|e| e.1).collect();
    let index = KdIndex::new(&pts);
    let mut parent: Vec<usize> = (0..lines.len()).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let mut grouped = vec![false; lines.len()];
    let kinds: Vec<LineKind> = lines.iter().map(|l| l.kind).collect();
    for (e, &(i, p, loose)) in ends.iter().enumerate() {
        if !loose {
            continue;
        }
        let r = if kinds[i] == LineKind::Border {
            border_reach
        } else {
            reach
        };
        for (j, _) in index.within(&p, r) {
            let other = ends[j].0;
            if kinds[other] != kinds[i] || j == e {
                continue;
            }
            if other == i {
                // A border whose own two ends meet: an opening traced
                // round across the seams but for a corner.
                if kinds[i] == LineKind::Border && lines[i].points.len() >= 3 {
                    grouped[i] = true;
                }
                continue;
            }
            grouped[i] = true;
            grouped[other] = true;
            let (a, b) = (find(&mut parent, i), find(&mut parent, other));
            parent[a.max(b)] = a.min(b);
        }
    }
    // Cut flags by end point: joins keep the far ends' points bit for bit.
    let mut cut_at: std::collections::BTreeMap<[u64; 3], bool> = Default::default();
    for l in &lines {
        if open(l) {
            for (k, p) in [(0, l.points[0]), (1, l.points[l.points.len() - 1])] {
                cut_at.insert(key(p), l.cut[k]);
            }
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for i in 0..lines.len() {
        if grouped[i] {
            let r = find(&mut parent, i);
            groups.entry(r).or_default().push(i);
        }
    }
    let loose_at = |p: [f64; 3]| {
        let k = key(p);
        tips.contains_key(&k) || cut_at.get(&k).copied().unwrap_or(false)
    };
    let mut slots: Vec<Option<Vec<LineRecord>>> =
        lines.into_iter().map(|l| Some(vec![l])).collect();
    let mut joins = 0;
    for members in groups.values() {
        let mut pls: Vec<Polyline> = members
            .iter()
            .filter_map(|&i| slots[i].take())
            .flatten()
            .map(|l| Polyline {
                kind: l.kind,
                points: l.points,
                closed: l.closed,
            })
            .collect();
        let (before, closed_before) = (pls.len(), pls.iter().filter(|l| l.closed).count());
        crate::feature::join_crease_gaps(&mut pls, sigma, fcfg, loose_at);
        join_border_gaps(&mut pls, border_reach, fcfg.upsample_step * sigma, loose_at);
        let closed_after = pls.iter().filter(|l| l.closed).count();
        joins += before - pls.len() + closed_after.saturating_sub(closed_before);
        slots[members[0]] = Some(pls.into_iter().map(|l| record(l, &cut_at)).collect());
    }
    // Extensions still at an end joined nothing: back to the cut point.
    let mut out: Vec<LineRecord> = slots.into_iter().flatten().flatten().collect();
    for l in &mut out {
        if l.closed || !joins_gaps(l.kind) {
            continue;
        }
        if let Some(cut) = l.points.last().and_then(|p| tips.get(&key(*p))) {
            if let Some(k) = l.points.iter().rposition(|p| key(*p) == *cut) {
                l.points.truncate(k + 1);
                l.cut[1] = true;
            }
        }
        if let Some(cut) = l.points.first().and_then(|p| tips.get(&key(*p))) {
            if let Some(k) = l.points.iter().position(|p| key(*p) == *cut) {
                l.points.drain(..k);
                l.cut[0] = true;
            }
        }
    }
    (out, joins)
}

/// Joins the open border lines of `lines` whose ends lie within `reach`
/// of each other, at least one of the two `loose` (a cut end, or the tip of
/// a halo trace it ran on along): the closest pair first, a line's own two
/// ends closing it into a loop. A border has no direction to follow past
/// a corner, so where a tile's trace of an opening stops short of the
/// corner next to a seam and the neighbour's halo trace runs round it, the
/// two ends meet at the corner (the room at 4×4, seed 3: a window's lower
/// corner 9 cm from a seam, the jamb's trace 12 cm short of it; the
/// opening stayed open on one side only and the mesh grew into it). The
/// bridge is sampled every `step`, as the lines are.
fn join_border_gaps(
    lines: &mut Vec<Polyline>,
    reach: f64,
    step: f64,
    loose: impl Fn([f64; 3]) -> bool,
) {
    let is_open = |l: &Polyline| l.kind == LineKind::Border && !l.closed && l.points.len() >= 2;
    loop {
        // (distance, line a, a's end is its last point, line b, b's end is its first point)
        let mut best: Option<(f64, usize, bool, usize, bool)> = None;
        for a in (0..lines.len()).filter(|&a| is_open(&lines[a])) {
            for b in (a..lines.len()).filter(|&b| is_open(&lines[b])) {
                for ea in [false, true] {
                    for eb in [false, true] {
                        if a == b && (ea == eb || lines[a].points.len() < 3) {
                            continue;
                        }
                        let end = |l: &Polyline, last: bool| {
                            l.points[if last { l.points.len() - 1 } else { 0 }]
                        };
                        let (pa, pb) = (end(&lines[a], ea), end(&lines[b], eb));
                        if !(loose(pa) || loose(pb)) {
                            continue;
                        }
                        let d = norm(sub(pa, pb));
                        if d <= reach && best.is_none_or(|x| d < x.0) {
                            best = Some((d, a, ea, b, eb));
                        }
                    }
                }
            }
        }
        let Some((_, a, ea, b, eb)) = best else {
            break;
        };
        if a == b {
            let l = &mut lines[a];
            l.closed = true;
            l.points = crate::feature::fill_gaps(&l.points, true, step);
            continue;
        }
        // a's joined end last, b's joined end first.
        let mut pa = std::mem::take(&mut lines[a].points);
        if !ea {
            pa.reverse();
        }
        let mut pb = std::mem::take(&mut lines[b].points);
        if eb {
            pb.reverse();
        }
        pa.extend(pb);
        lines[a].points = crate::feature::fill_gaps(&pa, false, step);
        lines.remove(b);
    }
}

/// A joined line as a record, its ends' cut flags looked up by their points.
fn record(l: Polyline, cut_at: &std::collections::BTreeMap<[u64; 3], bool>) -> LineRecord {
    let cut = if l.closed {
        [false, false]
    } else {
        let end = |k: usize| cut_at.get(&key(l.points[k])).copied().unwrap_or(false);
        [end(0), end(l.points.len() - 1)]
    };
    LineRecord {
        kind: l.kind,
        points: l.points,
        closed: l.closed,
        cut,
    }
}

fn mid(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| 0.5 * (a[i] + b[i]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::LineKind;

    #[test]
    fn a_cut_end_no_tile_continued_runs_on_to_the_corner_ahead_of_it() {
        // σ = 0.2: points 5 cm apart, corner radius 20 cm. A foot crease
        // cut 3.6 cm short of its corner, a cut end whose nearest corner
        // lies 63° off its tangent, and one whose corner lies 30° off it
        // but beyond the radius.
        let sigma = 0.2;
        let cfg = FeatureConfig::default();
        let corner = [0.0, -0.036, 0.0];
        let mut lines = vec![
            rec(
                &[[0.0, 0.3], [0.0, 0.2], [0.0, 0.1], [0.0, 0.0]],
                [false, true],
            ),
            rec(&[[1.0, 0.0], [1.1, 0.0], [1.2, 0.0]], [true, false]),
            rec(&[[2.0, 0.0], [2.1, 0.0], [2.2, 0.0]], [false, true]),
        ];
        let corners = [corner, [0.95, -0.1, 0.0], [2.5, 0.17, 0.0]];
        let n = close_cut_ends_at_corners(&mut lines, &corners, sigma, &cfg);
        assert_eq!(n, 1);
        assert_eq!(lines[0].points.last(), Some(&corner));
        assert_eq!(lines[0].points.len(), 5);
        assert_eq!(lines[0].cut, [false, false]);
        // The end whose corner lies 63° off its tangent stays cut.
        assert_eq!(lines[1].points.len(), 3);
        assert_eq!(lines[1].cut, [true, false]);
        assert_eq!(lines[2].points.len(), 3);
        assert!(lines[2].cut[1]);
    }

    fn rec(pts: &[[f64; 2]], cut: [bool; 2]) -> LineRecord {
        LineRecord {
            kind: LineKind::Crease,
            points: pts.iter().map(|p| [p[0], p[1], 0.0]).collect(),
            closed: false,
            cut,
        }
    }

    fn flat(center: [f64; 3], u: [f64; 3], v: [f64; 3], n: [f64; 3]) -> PatchRecord {
        PatchRecord {
            center,
            frame: [center, u, v, n],
            lsf: [0.0; 6],
            residual: 0.0,
            kurtosis: 3.0,
            primitive: None,
            points: 50,
        }
    }

    fn tile(
        id: u32,
        patches: Vec<PatchRecord>,
        halo_edges: Vec<tiled::HaloEdge>,
    ) -> tiled::TileResult {
        tiled::TileResult {
            format: tiled::TILE_FORMAT.into(),
            version: tiled::TILE_VERSION,
            tile: id,
            manifest_hash: "h".into(),
            config_hash: "c".into(),
            frame_origin: [0.0; 3],
            sigma: 1.0,
            patches,
            edges: Vec::new(),
            halo_edges,
            lines: Vec::new(),
            halo_lines: Vec::new(),
            corners: Vec::new(),
            stats: tiled::TileStats::default(),
        }
    }

    #[test]
    fn halo_copy_at_a_crease_connects_to_the_owner_patch_on_its_side() {
        // Tile 0 owns a floor patch whose halo neighbour sits where tile 1
        // split its patch at a floor-wall crease (x = 0.3): the recorded
        // centre is nearest the wall sub-patch (0.16 σ) but the floor
        // sub-patch (0.26 σ) is within the match radius too. The edge must
        // go to the floor sub-patch, not be lost because the nearest one
        // fails the normal test.
        let (x, y, z) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let t0 = tile(
            0,
            vec![flat([-0.5, 0.0, 0.0], x, y, z)],
            vec![tiled::HaloEdge {
                owned: 0,
                center: [0.35, 0.0, 0.05],
            }],
        );
        let wall = flat([0.3, 0.0, 0.2], y, z, x);
        let floor = flat([0.6, 0.0, 0.0], x, y, z);
        let t1 = tile(1, vec![wall, floor], Vec::new());
        let g = stitch_results(vec![t0, t1], 1.0, &Config::default(), "h", [0.0; 3]);
        assert_eq!(g.edges, vec![[0, 2]]);
        assert_eq!(g.report.cross_edges, 1);
        assert_eq!(g.report.rejected_normal, 0);
        assert_eq!(g.report.unmatched, 0);
    }

    #[test]
    fn tiles_that_oriented_one_floor_oppositely_are_turned_to_agree_and_connect() {
        // A floor z = 0 of patches σ apart along x, tile 0 owning x < 0
        // with normals down and a slight bowl (the LSF), tile 1 x > 0 with
        // normals up: each tile's rule chose alone. The stitched floor
        // points up as one (a flat group's outward is +z), the cross edge
        // is made, and every flipped patch keeps its surface.
        let (x, y, z) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let down = |cx: f64| {
            let mut p = flat([cx, 0.0, 0.0], y, x, [0.0, 0.0, -1.0]);
            p.lsf = [0.01, 0.02, -0.03, 0.1, 0.05, 0.2];
            p
        };
        let mut t0 = tile(
            0,
            vec![down(-3.0), down(-2.0), down(-1.0)],
            vec![tiled::HaloEdge {
                owned: 2,
                center: [0.0, 0.0, 0.0],
            }],
        );
        t0.edges = vec![[0, 1], [1, 2]];
        let up = |cx: f64| flat([cx, 0.0, 0.0], x, y, z);
        let mut t1 = tile(
            1,
            vec![up(0.0), up(1.0), up(2.0)],
            vec![tiled::HaloEdge {
                owned: 0,
                center: [-1.0, 0.0, 0.0],
            }],
        );
        t1.edges = vec![[0, 1], [1, 2]];
        let before: Vec<[f64; 3]> = t0
            .patches
            .iter()
            .map(|p| p.to_patch(0).project([p.center[0] + 0.1, 0.05, 0.3]).0)
            .collect();
        let g = stitch_results(vec![t0, t1], 1.0, &Config::default(), "h", [0.0; 3]);
        assert_eq!(g.report.tiles_flipped, 1);
        assert_eq!(g.report.rejected_normal, 0);
        assert_eq!(g.report.cross_edges, 1);
        assert!(g.edges.contains(&[2, 3]), "{:?}", g.edges);
        for p in &g.patches {
            assert_eq!(p.frame[3], z, "{p:?}");
        }
        for (k, p) in g.patches[..3].iter().enumerate() {
            let after = p.to_patch(0).project([p.center[0] + 0.1, 0.05, 0.3]).0;
            for i in 0..3 {
                assert!(
                    (after[i] - before[k][i]).abs() < 1e-12,
                    "{after:?} {:?}",
                    before[k]
                );
            }
        }
    }

    #[test]
    fn joins_cut_lines_across_tiles_into_one() {
        // A line along y = 1 cut at x = 2 and x = 4 into three tiles, the
        // middle piece stored reversed; plus a piece that must not join
        // (same tile as its neighbour end).
        let lines = vec![
            rec(&[[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]], [false, true]),
            rec(&[[4.0, 1.01], [3.0, 1.0], [2.0, 1.02]], [true, true]),
            rec(&[[4.0, 1.0], [5.0, 1.0]], [true, false]),
            rec(&[[2.0, 5.0], [1.0, 5.0]], [true, false]),
            rec(&[[2.0, 5.0], [3.0, 5.0]], [true, false]),
        ];
        let tile = [0, 1, 2, 0, 0];
        let (out, joins) = join_lines(&lines, &tile, 0.1);
        assert_eq!(joins, 2);
        assert_eq!(out.len(), 3);
        let l = &out[0];
        assert_eq!(l.points.len(), 6);
        assert_eq!(l.points[0], [0.0, 1.0, 0.0]);
        assert!((l.points[2][1] - 1.01).abs() < 1e-12);
        assert!((l.points[4][1] - 1.005).abs() < 1e-12);
        assert_eq!(l.points[3], [3.0, 1.0, 0.0]);
        assert_eq!(l.points[5], [5.0, 1.0, 0.0]);
        assert_eq!(l.cut, [false, false]);
    }

    #[test]
    fn a_ring_cut_by_two_tiles_closes() {
        let lines = vec![
            rec(
                &[[2.0, 0.0], [1.0, 0.0], [1.0, 1.0], [2.0, 1.0]],
                [true, true],
            ),
            rec(
                &[[2.0, 1.0], [3.0, 1.0], [3.0, 0.0], [2.0, 0.0]],
                [true, true],
            ),
        ];
        let (out, joins) = join_lines(&lines, &[0, 1], 0.1);
        assert_eq!(joins, 2);
        assert_eq!(out.len(), 1);
        assert!(out[0].closed);
        assert_eq!(out[0].points.len(), 6);
    }

    #[test]
    fn tangents_that_do_not_continue_do_not_join() {
        // Two cut ends meet at a right angle: not one line.
        let lines = vec![
            rec(&[[0.0, 0.0], [1.0, 0.0]], [false, true]),
            rec(&[[1.0, 0.0], [1.0, 1.0]], [true, false]),
        ];
        let (out, joins) = join_lines(&lines, &[0, 1], 0.1);
        assert_eq!(joins, 0);
        assert_eq!(out.len(), 2);
    }

    /// The longest segment of a polyline.
    fn longest_step(points: &[[f64; 3]]) -> f64 {
        points
            .windows(2)
            .map(|w| norm(sub(w[1], w[0])))
            .fold(0.0, f64::max)
    }

    /// Points along x at y = `y` from `x0` to `x1`, `step` apart.
    fn along_x(x0: f64, x1: f64, y: f64, step: f64) -> Vec<[f64; 2]> {
        let n = ((x1 - x0) / step).round() as usize;
        (0..=n).map(|i| [x0 + i as f64 * step, y]).collect()
    }

    #[test]
    fn a_crease_cut_at_a_border_joins_the_neighbours_line_that_stops_short() {
        // σ = 1, upsample step 0.25: tile 0 traced a box edge along y = 1
        // up to its core border at x = 10 (cut there); tile 1's trace of
        // it starts 3.9σ past the border (its feature points thinned out
        // toward its halo face), 0.1σ off to the side.
        let cfg = FeatureConfig::default();
        let a = rec(&along_x(0.0, 10.0, 1.0, 0.25), [false, true]);
        let b = rec(&along_x(13.9, 20.0, 1.1, 0.25), [false, false]);
        let (out, joins) = join_gaps(vec![a.clone(), b.clone()], &[], 1.0, &cfg);
        assert_eq!(joins, 1);
        assert_eq!(out.len(), 1, "{out:?}");
        let l = &out[0];
        assert_eq!(l.cut, [false, false]);
        let (first, last) = (l.points[0], l.points[l.points.len() - 1]);
        assert_eq!([first, last], [a.points[0], b.points[b.points.len() - 1]]);
        // The bridge is sampled like the rest of the line.
        let longest = longest_step(&l.points);
        assert!(longest <= 0.25 + 1e-9, "segment of {longest}");
        // Neither end cut: a gap inside one tile is the tile's own pass's
        // to judge (it saw both ends and kept them apart).
        let a_uncut = LineRecord {
            cut: [false, false],
            ..a.clone()
        };
        let (out, joins) = join_gaps(vec![a_uncut, b.clone()], &[], 1.0, &cfg);
        assert_eq!((out.len(), joins), (2, 0));
        // Beyond the reach (5 corner radii), or not facing, no join.
        let far = rec(&along_x(15.5, 20.0, 1.0, 0.25), [false, false]);
        let (out, _) = join_gaps(vec![a.clone(), far], &[], 1.0, &cfg);
        assert_eq!(out.len(), 2);
        let across = rec(&[[12.0, -3.0], [12.0, 0.0], [12.0, 3.0]], [false, false]);
        let (out, _) = join_gaps(vec![a, across], &[], 1.0, &cfg);
        assert_eq!(out.len(), 2);
    }
    #[test]
    fn a_cut_end_runs_on_along_its_tiles_halo_trace_to_a_line_beyond_the_join_reach() {
        // σ = 1: tile 0 cut a crease at its border x = 10 and traced it on
        // 2σ into its halo; tile 1's own trace starts 6.5σ past the border,
        // beyond the join reach (5σ) from the cut end, 4.5σ from the
        // halo trace's tip.
        let cfg = FeatureConfig::default();
        let a = rec(&along_x(0.0, 10.0, 1.0, 0.25), [false, true]);
        let beyond = rec(&along_x(10.0, 12.0, 1.0, 0.25), [true, false]);
        let b = rec(&along_x(16.5, 20.0, 1.05, 0.25), [false, false]);
        let (out, _) = join_gaps(vec![a.clone(), b.clone()], &[], 1.0, &cfg);
        assert_eq!(out.len(), 2, "without the halo trace: too far");
        let halo = vec![beyond.clone()];
        let (out, joins) = join_gaps(vec![a.clone(), b.clone()], &halo, 1.0, &cfg);
        assert_eq!((out.len(), joins), (1, 1), "{out:?}");
        let l = &out[0];
        assert_eq!(l.points[0], a.points[0]);
        assert_eq!(l.points[l.points.len() - 1], b.points[b.points.len() - 1]);
        assert_eq!(l.cut, [false, false]);
        // The halo trace's points are in the line, not doubled back.
        assert!(l.points.windows(2).all(|w| w[1][0] > w[0][0]));
        // With nothing to join, the halo trace is taken back: the line
        // ends at its cut end again.
        let (out, joins) = join_gaps(vec![a.clone()], &halo, 1.0, &cfg);
        assert_eq!((out.len(), joins), (1, 0));
        assert_eq!(out[0], a);
        // A trace that runs into another line's tube stops there: tile 1's
        // line starts at 11.5, inside the halo trace; the join of the two
        // then trims the overlap, and the result is one line.
        let near = rec(&along_x(11.5, 20.0, 1.05, 0.25), [false, false]);
        let (out, _) = join_gaps(vec![a.clone(), near.clone()], &halo, 1.0, &cfg);
        assert_eq!(out.len(), 1, "{out:?}");
        assert!(out[0].points.windows(2).all(|w| w[1][0] > w[0][0]));
    }
    #[test]
    fn a_border_cut_at_a_seam_meets_the_neighbours_trace_round_a_corner() {
        // σ = 1: an opening's sill runs along y = 1 in tile 0 up to its
        // border x = 10 (cut), and tile 0 traced it on into its halo to the
        // opening's corner at (12, 1). Tile 1 traced the jamb up from
        // (12, 1.6): its trace stopped 0.6σ short of the corner.
        let cfg = FeatureConfig::default();
        let border = |pts: &[[f64; 2]], cut: [bool; 2]| LineRecord {
            kind: LineKind::Border,
            ..rec(pts, cut)
        };
        let sill = border(&along_x(0.0, 10.0, 1.0, 0.25), [false, true]);
        let beyond = border(&along_x(10.0, 12.0, 1.0, 0.25), [true, false]);
        let up = |y0: f64| -> Vec<[f64; 2]> {
            let n = ((8.0 - y0) / 0.25).round() as usize;
            (0..=n).map(|i| [12.0, y0 + i as f64 * 0.25]).collect()
        };
        let jamb = border(&up(1.6), [false, false]);
        let halo = vec![beyond.clone()];
        let (out, joins) = join_gaps(vec![sill.clone(), jamb.clone()], &halo, 1.0, &cfg);
        assert_eq!((out.len(), joins), (1, 1), "{out:?}");
        let l = &out[0];
        assert_eq!(l.kind, LineKind::Border);
        assert_eq!(l.cut, [false, false]);
        assert_eq!(l.points[0], sill.points[0]);
        assert_eq!(
            l.points[l.points.len() - 1],
            jamb.points[jamb.points.len() - 1]
        );
        // It runs through the corner, sampled like the rest.
        assert!(l.points.contains(&[12.0, 1.0, 0.0]));
        let longest = longest_step(&l.points);
        assert!(longest <= 0.25 + 1e-9, "segment of {longest}");
        // Without the halo trace the cut end is 2.1σ from the jamb: a
        // border bridges no more than the corner radius (1σ).
        let (out, joins) = join_gaps(vec![sill.clone(), jamb.clone()], &[], 1.0, &cfg);
        assert_eq!((out.len(), joins), (2, 0));
        // A jamb 2σ above the corner stays apart, and the halo trace is
        // taken back.
        let short = border(&up(3.0), [false, false]);
        let (out, joins) = join_gaps(vec![sill.clone(), short.clone()], &halo, 1.0, &cfg);
        assert_eq!((out.len(), joins), (2, 0));
        assert!(out.contains(&sill) && out.contains(&short), "{out:?}");
        // Nor does a border join a crease's end.
        let crease_jamb = LineRecord {
            kind: LineKind::Crease,
            ..jamb.clone()
        };
        let (out, _) = join_gaps(vec![sill.clone(), crease_jamb], &halo, 1.0, &cfg);
        assert_eq!(out.len(), 2);
        // The whole opening traced round but for that corner (the tiles'
        // lines already joined at the seams) closes into a loop.
        let mut round: Vec<[f64; 2]> = up(1.6);
        round.extend([[8.0, 8.0], [4.0, 8.0], [0.0, 8.0], [0.0, 4.0]]);
        round.extend(along_x(0.0, 10.0, 1.0, 0.25));
        let (out, joins) = join_gaps(vec![border(&round, [false, true])], &halo, 1.0, &cfg);
        assert_eq!((out.len(), joins), (1, 1), "{out:?}");
        assert!(out[0].closed && out[0].cut == [false, false]);
        assert!(out[0].points.contains(&[12.0, 1.0, 0.0]));
    }

    #[test]
    fn a_closed_line_inside_one_tile_stays_closed() {
        // A drilled hole's rim traced round inside one tile's core.
        let ring = LineRecord {
            kind: LineKind::Crease,
            points: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            closed: true,
            cut: [false, false],
        };
        let cut = rec(&[[5.0, 0.0], [6.0, 0.0]], [false, true]);
        let (out, joins) = join_lines(&[ring.clone(), cut.clone()], &[0, 0], 0.1);
        assert_eq!(joins, 0);
        assert_eq!(out, vec![ring, cut]);
    }
}
