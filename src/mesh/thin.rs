//! Thin sheets: an open piece of the mesh that the data show to be two
//! facing layers closer than the mesher can resolve, closed into a thin
//! shell.
//!
//! Owns: [`close_thin_sheets`], run on the mesher's finished faces after
//! pinched vertices are split and before closed components are oriented.
//! It does not own the front, the hole repair or the patch fits it reads
//! the layer offset from ([`super::Surface::layer_offset`]).
//!
//! Why: where two surfaces face each other across a gap narrower than
//! about ρ (a slot between a bench and the wall behind it, a door ajar, a
//! panel scanned from both sides), every patch there is fitted through both
//! layers of points at once: the blended surface is their medial sheet and
//! the front meshes it as one open sheet. Its rim is no border of the
//! scanned surface (the two real surfaces go on into the sheets around),
//! and the one sheet stands half the gap off each of them with a single
//! normal. The patches' residuals measure the gap: two layers ±h with
//! noise s give a residual of √(s² + h²) about their medial plane, so
//! h = √(r² − s²), where the residuals' kurtosis says two layers (below
//! 2.8; one Gaussian layer, however noisy, gives 3). An open component whose patches read a layer offset
//! of at least [`MIN_OFFSET`] ρ (median over its vertices) becomes a
//! closed shell: each inner vertex moves h along its normal and gets a
//! copy h the other way, the copy carries the faces reversed, and the rim
//! vertices stay shared, so the two sheets meet there as a lens. The
//! result is a closed two-manifold component and each sheet lies on its
//! layer. What is not done: zipping the shell into the sheet that closes
//! over the gap's mouth (the gap stays a body of its own under it).
//!
//! The largest component is never closed: the fin lies beside the surface
//! it hangs from, while a whole surface that reads as two layers is
//! likelier one whose noise was read too low (a real scan of eight
//! patches, PCL's min-cut tutorial cloud, came out as one 120-face sheet
//! that did). An inner edge joining two rim vertices (a face across a rim corner,
//! a strip one face wide) is split at its midpoint first: its copy would
//! give that edge a third and a fourth face. In the mesher's own pass a
//! component is left open when a feature vertex of it lies within
//! [`super::repair::CLIP_MARGIN`] ρ of the clip box: in a tile, the seam
//! curves are border chains of such vertices, and a piece that reaches one
//! is welded to the next tile's part of it by the merge. The tiled mesh
//! stage runs the stage again on such pieces once its seam work is done
//! and it knows its seam vertices ([`Seams`]): a piece with none is closed
//! on its own, one with seam vertices as its tile's half of one shell,
//! each inner seam vertex moved by the offset the seam file gives it, so
//! the neighbour's half makes the same copies and the merge welds them.
//! A component is also left open when a face of the shell would cross a
//! face nearby (the judge's self-intersection test) even at a quarter of
//! the offset (half and a quarter are tried after the full one; a seam
//! vertex's offset is never made thinner, both halves must agree on it).
//!
//! A fin the front grew onto a bigger sheet (its foot joined to the floor
//! at the slot's open end, bits of it running under the floor) is part of
//! that sheet's component and its rim one of the sheet's loops. Last, such
//! fins are taken off ([`detach_fins`]): a piece of an open component
//! between sharp edges (where the fin stands on the sheet) whose vertices
//! read two layers (median), whose open rim is at least twice as long as
//! its joins to the rest, is cut off, closed as a shell whose rim runs
//! along the cut, and the opening it leaves in the sheet is closed by the
//! repair, or nothing is done (also where a vertex would be left pinched).

use super::front::VertexKind;
use super::grid::{key, FastMap};
use super::topology::{pinched_vertex_count, self_intersecting_edges, Dsu, VertexFaces};
use super::vec3::*;
use crate::geom::{Bounds3, LineKind, TriMesh};

/// Least median layer offset (× ρ) for a component to be two layers. At
/// 0.2 % noise on the judge's room a 5 cm slot reads about 0.3 ρ; single
/// layers read 0 (their residual is the noise the estimate came from).
pub(crate) const MIN_OFFSET: f64 = 0.1;
/// Largest offset used (× ρ): past half ρ the gap is wide enough for the
/// front to mesh both walls, and the residual then measures something else.
pub(crate) const MAX_OFFSET: f64 = 0.5;

/// Fractions of the measured offset tried in turn until the shell crosses
/// no face nearby.
const THINNER: [f64; 3] = [1.0, 0.5, 0.25];

/// What [`close_thin_sheets`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct ThinStats {
    /// Components closed into shells, and fins cut off a bigger component
    /// and closed ([`detach_fins`]).
    pub shells: usize,
    /// Components and fins that read as two layers but stayed open (a
    /// seam curve near, a shell that would cross a face nearby, an
    /// opening the repair could not close).
    pub refused: usize,
}

/// The mesher's output as this stage needs it.
pub(crate) struct ThinMesh<'a> {
    pub pos: &'a mut Vec<V3>,
    pub kinds: &'a mut Vec<VertexKind>,
    pub faces: &'a mut Vec<[u32; 3]>,
    /// For every vertex appended here, the vertex it copies.
    pub copied_from: &'a mut Vec<u32>,
    /// Layer offset (see [`super::Surface::layer_offset`]) per vertex;
    /// `None` where the vertex has no patch (feature vertices).
    pub offset: &'a [Option<f64>],
    /// A tile's seam vertices, once the tile's seam work is done: given,
    /// the exact seam edges replace the clip-box rule (see [`Seams`]).
    pub seams: Option<Seams<'a>>,
    /// The mesher's feature-chain edges by `key(min, max)`: given, the
    /// opening a detached fin leaves ([`detach_fins`]) is closed by the
    /// mesher's whole repair; in a tile's seam pass (not given) by the
    /// fill of the seam gaps, loop by loop.
    pub cons: Option<&'a FastMap<u64, LineKind>>,
}

/// The seam vertices of a tile mesh and the layer offsets the seam file
/// gives them. A piece with seam edges is half of a piece the merge welds
/// from two tiles: its seam edges are inner edges of the welded piece, so
/// they do not make rim, and an inner seam vertex moves by the seam file's
/// offset `d` (towards the side its faces face, the copy the other way),
/// which both tiles compute from the same bits, so the two halves' offset
/// copies weld as the seam vertices did. A piece with an inner seam vertex
/// the seam file gives no offset (one layer there) stays open, and so does
/// one with a seam edge between two rim vertices (the welded edge would get
/// four faces).
#[derive(Clone, Copy)]
pub(crate) struct Seams<'a> {
    /// Per vertex (of the mesh as given): whether it is a seam vertex.
    pub is_seam: &'a [bool],
    /// Offset of the seam vertices that lie over two layers.
    pub layer: &'a std::collections::HashMap<u32, V3>,
}

impl Seams<'_> {
    fn seam(&self, v: u32) -> bool {
        self.is_seam.get(v as usize).copied().unwrap_or(false)
    }
}

/// Closes the open components that read as two layers (module docs).
/// New vertices are appended; faces of a closed component are replaced in
/// place and its copies appended, so the other faces keep their order.
pub(crate) fn close_thin_sheets(mut m: ThinMesh, rho: f64, clip: Option<&Bounds3>) -> ThinStats {
    let mut st = ThinStats::default();
    let nf = m.faces.len();
    if nf == 0 {
        return st;
    }
    // Components through shared edges, and how many faces hold each edge.
    let mut dsu = Dsu::new(nf);
    let mut edge: FastMap<u64, (u32, u32)> = FastMap::default();
    for (fi, f) in m.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let e = edge
                .entry(key(a.min(b), a.max(b)))
                .or_insert((fi as u32, 0));
            e.1 += 1;
            let first = e.0;
            dsu.union(first, fi as u32);
        }
    }
    let mut members: FastMap<u32, Vec<u32>> = FastMap::default();
    for fi in 0..nf as u32 {
        members.entry(dsu.find(fi)).or_default().push(fi);
    }
    let mut roots: Vec<u32> = members.keys().copied().collect();
    roots.sort_unstable();
    let largest = members.values().map(Vec::len).max().unwrap_or(0);
    let mut shelled: Vec<u32> = Vec::new();
    for r in roots {
        let fs = &members[&r];
        if fs.len() == largest {
            continue;
        }
        let Some(h) = component_offset(&m, fs, &edge, rho) else {
            continue;
        };
        // Without the seam vertices at hand (the mesher's own pass), a
        // feature vertex near the clip box may be one: the piece waits.
        let near_clip = m.seams.is_none()
            && clip.is_some_and(|c| {
                fs.iter().any(|&f| {
                    m.faces[f as usize].iter().any(|&v| {
                        let p = m.pos[v as usize];
                        m.kinds[v as usize] != VertexKind::Smooth && near_box(c, p, rho)
                    })
                })
            });
        // A shell that crosses a sheet nearby (where the piece runs under
        // the floor or into another piece) may still fit thinner.
        let nv = m.pos.len() as u32;
        if near_clip || !THINNER.iter().any(|&k| shell(&mut m, fs, k * h, rho)) {
            st.refused += 1;
        } else {
            st.shells += 1;
            shelled.extend(fs.iter().flat_map(|&f| m.faces[f as usize]));
            shelled.extend(nv..m.pos.len() as u32);
        }
    }
    // The component maps go before the fins' own (a survey tile's mesh
    // has millions of edges).
    drop((edge, members, dsu));
    // A shell made here may be a tile's half, open along its seam edges:
    // never a fin to take off.
    shelled.sort_unstable();
    shelled.dedup();
    detach_fins(&mut m, rho, clip, &shelled, &mut st);
    st
}

/// Least faces of a two-layer region inside a component for
/// [`detach_fins`] to take it off (fewer are one layer's noise read high).
const MIN_FIN_FACES: usize = 12;
/// A region is taken off only if its open rim is at least this many times
/// as long as its attachment to the rest (a fin grown onto the sheet at a
/// short foot, not a stretch of the sheet itself that reads two layers).
const MIN_RIM_PER_ATTACHMENT: f64 = 2.0;
/// Faces meeting at more than this bend (degrees) bound the regions
/// [`detach_fins`] looks at.
const FIN_SHARP_DEG: f64 = 45.0;

/// Two-layer fins grown onto a bigger open component: where the front
/// reached the fin's foot from the sheet beside it (the floor at the open
/// end of a slot), the fin is part of that sheet and its rim a loop of the
/// sheet's, which no shell of a whole component can close. A region (see
/// [`fin_regions`]: pieces between sharp edges whose vertices read two
/// layers by their median) of at least [`MIN_FIN_FACES`] faces, whose
/// open rim is at least [`MIN_RIM_PER_ATTACHMENT`] times its attachment,
/// is cut off (the vertices it shares with the rest get copies; pieces the
/// cut would leave hanging go with it, [`debris_beside`]), closed as a
/// shell whose rim runs along the cut, and the opening the cut leaves in
/// the sheet is closed: by the mesher's whole repair in its own pass
/// (`cons` given), by the fill of the seam gaps
/// ([`super::repair::fill_seam_gaps`]) in a tile's seam pass. All of it
/// or nothing: a region whose shell crosses a face, whose opening stays
/// open, or whose cut leaves a vertex with two fans stays as it was
/// (counted refused). As for whole components, a region with a feature
/// vertex near the clip box waits for the tile's seam pass, and there a
/// region that would cut at a seam vertex stays (the copy would weld back
/// onto it). Shells made of whole components before (`shelled`, their
/// vertices, sorted) are left alone.
fn detach_fins(
    m: &mut ThinMesh,
    rho: f64,
    clip: Option<&Bounds3>,
    shelled: &[u32],
    st: &mut ThinStats,
) {
    // Regions by their vertices, which neither a cut (it appends vertices)
    // nor a fill (it adds none) renumbers.
    let mut tried: Vec<Vec<u32>> = Vec::new();
    'again: loop {
        for (fs, vs, h) in fin_regions(m, rho) {
            if tried.contains(&vs) || vs.iter().any(|v| shelled.binary_search(v).is_ok()) {
                continue;
            }
            tried.push(vs);
            let near_clip = m.seams.is_none()
                && clip.is_some_and(|c| {
                    fs.iter().any(|&f| {
                        m.faces[f as usize].iter().any(|&v| {
                            m.kinds[v as usize] != VertexKind::Smooth
                                && near_box(c, m.pos[v as usize], rho)
                        })
                    })
                });
            if !near_clip && detach(m, &fs, h, rho, clip) {
                st.shells += 1;
                // The fill may renumber faces: find the regions again.
                continue 'again;
            }
            st.refused += 1;
        }
        return;
    }
}

/// The faces that the cut of region `mine` would leave as pieces of fewer
/// than [`MIN_FIN_FACES`] faces (joined through edges, outside the region)
/// holding no seam vertex: bits of the fin's foot the sharp edges kept out
/// of it, which go with it (a piece running under the floor left four
/// faces and a hole of six edges).
fn debris_beside(m: &ThinMesh, mine: &FastMap<u32, ()>) -> FastMap<u32, ()> {
    let mut at: FastMap<u32, ()> = FastMap::default();
    for &f in mine.keys() {
        for v in m.faces[f as usize] {
            at.insert(v, ());
        }
    }
    let vf = VertexFaces::new(m.pos.len(), m.faces);
    let starts: Vec<u32> = (0..m.faces.len() as u32)
        .filter(|f| !mine.contains_key(f))
        .filter(|&f| m.faces[f as usize].iter().any(|v| at.contains_key(v)))
        .collect();
    let mut seen = vec![false; m.faces.len()];
    let mut debris: FastMap<u32, ()> = FastMap::default();
    for s in starts {
        if std::mem::replace(&mut seen[s as usize], true) {
            continue;
        }
        let mut piece = vec![s];
        let mut i = 0;
        while i < piece.len() {
            let t = m.faces[piece[i] as usize];
            i += 1;
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                for &g in vf.around(a as usize) {
                    if m.faces[g as usize].contains(&b)
                        && !mine.contains_key(&g)
                        && !std::mem::replace(&mut seen[g as usize], true)
                    {
                        piece.push(g);
                    }
                }
            }
        }
        let big = piece.len() >= MIN_FIN_FACES;
        let seam = piece
            .iter()
            .flat_map(|&f| m.faces[f as usize])
            .any(|v| m.seams.is_some_and(|s| s.seam(v)));
        if !big && !seam {
            debris.extend(piece.into_iter().map(|f| (f, ())));
        }
    }
    debris
}

/// Is `p` within [`super::repair::CLIP_MARGIN`] ρ of the faces of `c`?
fn near_box(c: &Bounds3, p: V3, rho: f64) -> bool {
    (0..3).any(|i| {
        p[i] - c.min[i] < super::repair::CLIP_MARGIN * rho
            || c.max[i] - p[i] < super::repair::CLIP_MARGIN * rho
    })
}

/// The fin candidates of [`detach_fins`]: per region its faces, its
/// vertices and their median layer offset, by first face.
/// Regions are the pieces of the open components between sharp edges
/// (faces meeting at more than [`FIN_SHARP_DEG`]): a fin stands on the
/// sheet it grew onto at about a right angle, and not every patch of a fin
/// reads two layers (one whose points came from one side reads one), so
/// the region is told by the median reading of its vertices.
fn fin_regions(m: &ThinMesh, rho: f64) -> Vec<(Vec<u32>, Vec<u32>, f64)> {
    let nf = m.faces.len();
    let reading = |v: u32| m.offset.get(v as usize).copied().flatten();
    if !m
        .faces
        .iter()
        .flatten()
        .any(|&v| reading(v).is_some_and(|h| h >= MIN_OFFSET * rho))
    {
        return Vec::new();
    }
    // Faces per vertex (4 bytes a corner: tiles of a large survey hold
    // millions of faces); components.
    let vf = VertexFaces::new(m.pos.len(), m.faces);
    let mut dsu = Dsu::new(nf);
    for (fi, t) in m.faces.iter().enumerate() {
        for k in 0..3 {
            let (n, e) = vf.on_edge(m.faces, t[k], t[(k + 1) % 3]);
            for &g in &e[..n.min(2)] {
                dsu.union(g, fi as u32);
            }
        }
    }
    let mut comp_size: FastMap<u32, usize> = FastMap::default();
    for fi in 0..nf as u32 {
        *comp_size.entry(dsu.find(fi)).or_insert(0) += 1;
    }
    let normal = |f: u32| {
        let p = m.faces[f as usize].map(|v| m.pos[v as usize]);
        normalize(cross(sub(p[1], p[0]), sub(p[2], p[0])))
    };
    let cos_sharp = FIN_SHARP_DEG.to_radians().cos();
    let smooth = |f: u32, g: u32| match (normal(f), normal(g)) {
        (Some(a), Some(b)) => dot(a, b) > cos_sharp,
        _ => true,
    };
    let seam_edge = |a: u32, b: u32| m.seams.is_some_and(|s| s.seam(a) && s.seam(b));
    // Smooth pieces (flood fill within the sharp edges), each kept if the
    // median reading of its vertices says two layers.
    let mut piece = vec![u32::MAX; nf];
    let mut two: FastMap<u32, ()> = FastMap::default();
    for seed in 0..nf {
        if piece[seed] != u32::MAX {
            continue;
        }
        piece[seed] = seed as u32;
        let mut fs = vec![seed as u32];
        let mut i = 0;
        while i < fs.len() {
            let f = fs[i];
            let t = m.faces[f as usize];
            i += 1;
            for k in 0..3 {
                let (n, e) = vf.on_edge(m.faces, t[k], t[(k + 1) % 3]);
                if n != 2 {
                    continue;
                }
                for g in e {
                    if piece[g as usize] == u32::MAX && smooth(f, g) {
                        piece[g as usize] = seed as u32;
                        fs.push(g);
                    }
                }
            }
        }
        let mut vs: Vec<u32> = fs.iter().flat_map(|&f| m.faces[f as usize]).collect();
        vs.sort_unstable();
        vs.dedup();
        let mut hs: Vec<f64> = vs.iter().filter_map(|&v| reading(v)).collect();
        hs.sort_unstable_by(f64::total_cmp);
        if hs.len() >= 3 && hs[hs.len() / 2] >= MIN_OFFSET * rho {
            two.insert(seed as u32, ());
        }
    }
    // Regions: two-layer pieces joined where they meet (a fin folded
    // sharper than the bound is one fin).
    let mut joined = Dsu::new(nf);
    for t in m.faces.iter() {
        for k in 0..3 {
            if let (2, [f, g]) = vf.on_edge(m.faces, t[k], t[(k + 1) % 3]) {
                let (pf, pg) = (piece[f as usize], piece[g as usize]);
                if pf != pg && two.contains_key(&pf) && two.contains_key(&pg) {
                    joined.union(pf, pg);
                }
            }
        }
    }
    let label: Vec<u32> = piece
        .iter()
        .map(|&p| {
            if two.contains_key(&p) {
                joined.find(p)
            } else {
                u32::MAX
            }
        })
        .collect();
    let mut regions: FastMap<u32, Vec<u32>> = FastMap::default();
    for (f, &l) in label.iter().enumerate() {
        if l != u32::MAX {
            regions.entry(l).or_default().push(f as u32);
        }
    }
    let mut out = Vec::new();
    for (r, fs) in regions {
        let size = comp_size[&dsu.find(fs[0])];
        if fs.len() < MIN_FIN_FACES || fs.len() == size {
            continue;
        }
        let inside = |g: u32| label[g as usize] == r;
        let (mut rim, mut attached) = (0.0, 0.0);
        for &f in &fs {
            let t = m.faces[f as usize];
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let (n, e) = vf.on_edge(m.faces, a, b);
                let len = dist(m.pos[a as usize], m.pos[b as usize]);
                if n == 1 && !seam_edge(a, b) {
                    rim += len;
                } else if n > 2 || e[..n].iter().any(|&g| !inside(g)) {
                    attached += len;
                }
            }
        }
        if rim < MIN_RIM_PER_ATTACHMENT * attached {
            continue;
        }
        let mut vs: Vec<u32> = fs.iter().flat_map(|&f| m.faces[f as usize]).collect();
        vs.sort_unstable();
        vs.dedup();
        let mut hs: Vec<f64> = vs.iter().filter_map(|&v| reading(v)).collect();
        hs.sort_unstable_by(f64::total_cmp);
        let h = hs[hs.len() / 2];
        out.push((fs, vs, h.min(MAX_OFFSET * rho)));
    }
    // Faces are listed in order; regions are disjoint, so their first
    // faces order them.
    out.sort_unstable_by_key(|r| r.0[0]);
    out
}

/// Cuts the region of faces `fs` off the rest, closes it as a shell of
/// half-thickness `h` (or thinner) and fills the opening left beside it;
/// all or nothing (see [`detach_fins`]).
fn detach(m: &mut ThinMesh, fs: &[u32], h: f64, rho: f64, clip: Option<&Bounds3>) -> bool {
    let mine: FastMap<u32, ()> = fs.iter().map(|&f| (f, ())).collect();
    let debris = debris_beside(m, &mine);
    let mut used_outside: FastMap<u32, ()> = FastMap::default();
    for (f, t) in m.faces.iter().enumerate() {
        if !mine.contains_key(&(f as u32)) && !debris.contains_key(&(f as u32)) {
            for &v in t {
                used_outside.insert(v, ());
            }
        }
    }
    let mut cut: Vec<u32> = fs
        .iter()
        .flat_map(|&f| m.faces[f as usize])
        .filter(|v| used_outside.contains_key(v))
        .collect();
    cut.sort_unstable();
    cut.dedup();
    if cut.iter().any(|&v| m.seams.is_some_and(|s| s.seam(v))) {
        return false;
    }
    let mut pos = m.pos.clone();
    let mut kinds = m.kinds.clone();
    let mut faces = m.faces.clone();
    let mut copied_from = m.copied_from.clone();
    let mut copy: FastMap<u32, u32> = FastMap::default();
    for &v in &cut {
        copy.insert(v, pos.len() as u32);
        pos.push(pos[v as usize]);
        kinds.push(kinds[v as usize]);
        copied_from.push(v);
    }
    for &f in fs {
        let t = &mut faces[f as usize];
        *t = t.map(|v| copy.get(&v).copied().unwrap_or(v));
    }
    let closed = {
        let mut t = ThinMesh {
            pos: &mut pos,
            kinds: &mut kinds,
            faces: &mut faces,
            copied_from: &mut copied_from,
            offset: m.offset,
            seams: m.seams,
            cons: m.cons,
        };
        THINNER.iter().any(|&k| shell(&mut t, fs, k * h, rho))
    };
    if !closed {
        return false;
    }
    if !debris.is_empty() {
        // Debris ids are below the shell's appended faces.
        let mut f = 0u32;
        faces.retain(|_| {
            f += 1;
            !debris.contains_key(&(f - 1))
        });
    }
    match m.cons {
        // The mesher's own pass: its whole repair, which also takes the
        // flaps and flanges a cut leaves at the fin's foot.
        Some(cons) => {
            super::repair::close_holes(
                super::repair::RepairMesh {
                    pos: &pos,
                    kinds: &kinds,
                    faces: &mut faces,
                    cons,
                },
                rho,
                clip.copied(),
            );
        }
        None => {
            let Some(loops) = super::repair::hole_loops_through(&faces, &cut) else {
                return false;
            };
            super::repair::fill_seam_gaps(&pos, &kinds, &mut faces, &[], &loops, rho, None);
        }
    }
    if super::repair::hole_loops_through(&faces, &cut).is_none_or(|l| !l.is_empty()) {
        return false;
    }
    // The mesher splits pinched vertices before this stage; a cut and its
    // fill must not make one (a building scan's fin left two).
    if pinched_vertex_count(pos.len(), &faces) > pinched_vertex_count(m.pos.len(), m.faces) {
        return false;
    }
    *m.pos = pos;
    *m.kinds = kinds;
    *m.faces = faces;
    *m.copied_from = copied_from;
    true
}

/// The layer offset to use for the component of faces `fs`, if it is open
/// and reads as two layers.
fn component_offset(
    m: &ThinMesh,
    fs: &[u32],
    edge: &FastMap<u64, (u32, u32)>,
    rho: f64,
) -> Option<f64> {
    let open = fs.iter().any(|&f| {
        let t = m.faces[f as usize];
        (0..3).any(|k| {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            edge[&key(a.min(b), a.max(b))].1 == 1
        })
    });
    if !open {
        return None;
    }
    let mut vs: Vec<u32> = fs.iter().flat_map(|&f| m.faces[f as usize]).collect();
    vs.sort_unstable();
    vs.dedup();
    let mut hs: Vec<f64> = vs
        .iter()
        .filter_map(|&v| m.offset.get(v as usize).copied().flatten())
        .collect();
    if hs.len() < 3 {
        return None;
    }
    hs.sort_unstable_by(f64::total_cmp);
    let h = hs[hs.len() / 2];
    (h >= MIN_OFFSET * rho).then_some(h.min(MAX_OFFSET * rho))
}

/// Makes the component of faces `fs` a closed shell of half-thickness `h`,
/// or leaves everything as it was and returns false.
fn shell(m: &mut ThinMesh, fs: &[u32], h: f64, rho: f64) -> bool {
    let nv = m.pos.len() as u32;
    let mut comp: Vec<[u32; 3]> = fs.iter().map(|&f| m.faces[f as usize]).collect();
    // Vertices made here: ids from `nv` on, with the vertex each copies.
    let mut new_pos: Vec<V3> = Vec::new();
    let mut new_from: Vec<u32> = Vec::new();
    let mut new_kind: Vec<VertexKind> = Vec::new();
    let edge_count = |comp: &[[u32; 3]]| {
        let mut c: FastMap<u64, u32> = FastMap::default();
        for t in comp {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *c.entry(key(a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        c
    };
    let count = edge_count(&comp);
    let seams = m.seams;
    let seam_edge = |e: u64| seams.is_some_and(|s| s.seam((e >> 32) as u32) && s.seam(e as u32));
    let mut rim: FastMap<u32, ()> = FastMap::default();
    for (&e, &n) in &count {
        if n == 1 && !seam_edge(e) {
            rim.insert((e >> 32) as u32, ());
            rim.insert(e as u32, ());
        }
    }
    if let Some(s) = seams {
        let rim_to_rim = count.iter().any(|(&e, &n)| {
            n == 1
                && seam_edge(e)
                && rim.contains_key(&((e >> 32) as u32))
                && rim.contains_key(&(e as u32))
        });
        let bare = count
            .keys()
            .flat_map(|&e| [(e >> 32) as u32, e as u32])
            .any(|v| s.seam(v) && !rim.contains_key(&v) && !s.layer.contains_key(&v));
        if rim_to_rim || bare {
            return false;
        }
    }
    // An inner edge between two rim vertices (a face at a rim corner, a
    // strip one face wide) would get a third and a fourth face from the
    // copy: it is split at its midpoint first, which is an inner vertex.
    let mut chords: Vec<u64> = count
        .iter()
        .filter(|&(&e, &n)| {
            n == 2 && rim.contains_key(&((e >> 32) as u32)) && rim.contains_key(&(e as u32))
        })
        .map(|(&e, _)| e)
        .collect();
    chords.sort_unstable();
    for e in chords {
        let (a, b) = ((e >> 32) as u32, e as u32);
        let mid_id = nv + new_pos.len() as u32;
        new_pos.push(mid(m.pos[a as usize], m.pos[b as usize]));
        new_from.push(a);
        new_kind.push(VertexKind::Smooth);
        let mut halves = Vec::new();
        for t in comp.iter_mut() {
            for k in 0..3 {
                let (x, y, z) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
                if (x, y) == (a, b) || (x, y) == (b, a) {
                    *t = [x, mid_id, z];
                    halves.push([mid_id, y, z]);
                    break;
                }
            }
        }
        comp.extend(halves);
    }
    let at = |v: u32| {
        if v < nv {
            m.pos[v as usize]
        } else {
            new_pos[(v - nv) as usize]
        }
    };
    // Area-weighted vertex normals; the component is consistently oriented.
    let mut vn: FastMap<u32, V3> = FastMap::default();
    for t in &comp {
        let p = t.map(at);
        let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        for v in *t {
            let e = vn.entry(v).or_insert([0.0; 3]);
            *e = add(*e, n);
        }
    }
    let mut inner: Vec<u32> = vn
        .keys()
        .copied()
        .filter(|v| !rim.contains_key(v))
        .collect();
    if inner.is_empty() {
        return false;
    }
    inner.sort_unstable();
    let mut copy: FastMap<u32, u32> = FastMap::default();
    let mut moved: Vec<(u32, V3)> = Vec::with_capacity(inner.len());
    let mut copies: Vec<(u32, V3)> = Vec::with_capacity(inner.len());
    for &v in &inner {
        let Some(n) = normalize(vn[&v]) else {
            return false;
        };
        let p = at(v);
        match seams.and_then(|s| s.layer.get(&v)) {
            Some(&d) => {
                let d = if dot(d, n) < 0.0 { scale(d, -1.0) } else { d };
                moved.push((v, add(p, d)));
                copies.push((v, sub(p, d)));
            }
            None => {
                moved.push((v, axpy(p, h, n)));
                copies.push((v, axpy(p, -h, n)));
            }
        }
    }
    for (i, &(v, _)) in copies.iter().enumerate() {
        copy.insert(v, nv + (new_pos.len() + i) as u32);
    }
    for &(v, p) in &moved {
        if v >= nv {
            new_pos[(v - nv) as usize] = p;
        }
    }
    for &(v, p) in &copies {
        new_pos.push(p);
        new_from.push(if v < nv {
            v
        } else {
            new_from[(v - nv) as usize]
        });
        new_kind.push(if v < nv {
            m.kinds[v as usize]
        } else {
            VertexKind::Smooth
        });
    }
    let c = |v: u32| copy.get(&v).copied().unwrap_or(v);
    let added: Vec<[u32; 3]> = comp.iter().map(|t| [c(t[0]), c(t[2]), c(t[1])]).collect();
    // Positions after: the mesh's with the component's vertices moved,
    // then the new ones.
    let mut after_pos = m.pos.clone();
    for &(v, p) in &moved {
        if v < nv {
            after_pos[v as usize] = p;
        }
    }
    after_pos.extend_from_slice(&new_pos);
    let mut after_faces = comp;
    after_faces.extend(added);
    if !crossing_free(m, fs, &after_pos, &after_faces, h + rho) {
        return false;
    }
    *m.pos = after_pos;
    m.kinds.extend(new_kind);
    m.copied_from.extend(new_from);
    for (&f, t) in fs.iter().zip(&after_faces) {
        m.faces[f as usize] = *t;
    }
    m.faces.extend_from_slice(&after_faces[fs.len()..]);
    true
}

/// Whether the shell (vertex positions `after_pos`, the component's faces
/// `fs` replaced by `after`) crosses no more faces nearby than the open
/// component did: the faces within `reach` of the component's box are
/// checked before and after with the judge's test.
fn crossing_free(
    m: &ThinMesh,
    fs: &[u32],
    after_pos: &[V3],
    after: &[[u32; 3]],
    reach: f64,
) -> bool {
    let mut b = Bounds3::empty();
    for &f in fs {
        for v in m.faces[f as usize] {
            b.extend(m.pos[v as usize]);
        }
    }
    for i in 0..3 {
        b.min[i] -= reach;
        b.max[i] += reach;
    }
    let mine: FastMap<u32, ()> = fs.iter().map(|&f| (f, ())).collect();
    let near: Vec<[u32; 3]> = m
        .faces
        .iter()
        .enumerate()
        .filter(|(f, t)| {
            !mine.contains_key(&(*f as u32)) && t.iter().any(|&v| b.contains(m.pos[v as usize]))
        })
        .map(|(_, t)| *t)
        .collect();
    let mut before_faces = near.clone();
    before_faces.extend(fs.iter().map(|&f| m.faces[f as usize]));
    let before = self_intersecting_edges(&local(m.pos, &before_faces)).len();
    let mut after_faces = near;
    after_faces.extend_from_slice(after);
    let after = self_intersecting_edges(&local(after_pos, &after_faces)).len();
    after <= before
}

/// The faces `faces` of a mesh with vertices `pos`, renumbered compactly.
fn local(pos: &[V3], faces: &[[u32; 3]]) -> TriMesh {
    let mut id: FastMap<u32, u32> = FastMap::default();
    let mut vertices = Vec::new();
    let faces = faces
        .iter()
        .map(|t| {
            t.map(|v| {
                *id.entry(v).or_insert_with(|| {
                    vertices.push(pos[v as usize]);
                    vertices.len() as u32 - 1
                })
            })
        })
        .collect();
    TriMesh { vertices, faces }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::topology::check;
    use std::collections::HashMap;

    /// An n × n grid of unit squares in z = 0, two faces each, oriented +z.
    use crate::mesh::repair::tests::grid_mesh as sheet;

    /// One component closed, none refused.
    const SHELLED: ThinStats = ThinStats {
        shells: 1,
        refused: 0,
    };

    /// Runs the stage at ρ = 1 with every vertex reading offset `h`.
    fn run(
        pos: &mut Vec<V3>,
        faces: &mut Vec<[u32; 3]>,
        h: f64,
        clip: Option<&Bounds3>,
    ) -> (ThinStats, Vec<u32>) {
        let mut kinds = vec![VertexKind::Smooth; pos.len()];
        let offset = vec![Some(h); pos.len()];
        run_with(pos, faces, &mut kinds, &offset, clip, None)
    }

    /// Runs the stage at ρ = 1 beside a bigger sheet reading one layer
    /// (the largest component is never closed), 50 below, that is taken
    /// out again afterwards: ids are as if it had never been there.
    fn run_with(
        pos: &mut Vec<V3>,
        faces: &mut Vec<[u32; 3]>,
        kinds: &mut Vec<VertexKind>,
        offset: &[Option<f64>],
        clip: Option<&Bounds3>,
        seams: Option<Seams>,
    ) -> (ThinStats, Vec<u32>) {
        let (nv, nf) = (pos.len() as u32, faces.len());
        let (main_pos, main_faces) = sheet(12);
        let nm = main_pos.len() as u32;
        pos.extend(main_pos.iter().map(|p| [p[0] - 3.0, p[1] - 3.0, -50.0]));
        faces.extend(main_faces.iter().map(|t| t.map(|v| v + nv)));
        kinds.extend(std::iter::repeat_n(VertexKind::Smooth, nm as usize));
        let mut offset = offset.to_vec();
        offset.extend(std::iter::repeat_n(Some(0.0), nm as usize));
        let mut copied_from = Vec::new();
        let st = close_thin_sheets(
            ThinMesh {
                pos,
                kinds,
                faces,
                copied_from: &mut copied_from,
                offset: &offset,
                seams,
                cons: None,
            },
            1.0,
            clip,
        );
        assert_eq!(kinds.len(), pos.len());
        // Take the big sheet out again.
        let back = |v: u32| if v >= nv + nm { v - nm } else { v };
        faces.drain(nf..nf + main_faces.len());
        assert!(faces.iter().flatten().all(|&v| v < nv || v >= nv + nm));
        for t in faces.iter_mut() {
            *t = t.map(back);
        }
        pos.drain(nv as usize..(nv + nm) as usize);
        kinds.drain(nv as usize..(nv + nm) as usize);
        (st, copied_from.into_iter().map(back).collect())
    }

    #[test]
    fn a_two_layer_sheet_becomes_a_closed_lens_on_both_layers() {
        let (mut pos, mut faces) = sheet(6);
        let (nv, nf) = (pos.len(), faces.len());
        let (st, copied) = run(&mut pos, &mut faces, 0.3, None);
        assert_eq!(st, SHELLED);
        // Two rim corners have a diagonal between rim vertices: split
        // first (2 midpoints, 4 more faces); then 5 × 5 + 2 inner vertices
        // copied and every face copied.
        assert_eq!(copied.len(), 2 + 27);
        assert_eq!(pos.len(), nv + 29);
        assert_eq!(faces.len(), 2 * (nf + 4));
        assert_clean_shell(&pos, &faces);
        // Rim vertices stay, inner ones (and the midpoints) sit on the
        // layers ±h.
        for (v, p) in pos.iter().enumerate() {
            let rim = v < nv && {
                let (i, j) = (v % 7, v / 7);
                i == 0 || j == 0 || i == 6 || j == 6
            };
            let want = if rim {
                0.0
            } else if v < nv + 2 {
                0.3
            } else {
                -0.3
            };
            assert!((p[2] - want).abs() < 1e-12, "vertex {v} at {p:?}");
        }
    }

    fn assert_clean_shell(pos: &[V3], faces: &[[u32; 3]]) {
        let r = check(&TriMesh {
            vertices: pos.to_vec(),
            faces: faces.to_vec(),
        });
        assert_eq!(r.boundary_edges, 0, "{r:?}");
        assert_eq!(r.non_manifold_edges + r.non_manifold_vertices, 0, "{r:?}");
        assert_eq!(r.inconsistent_orientation_edges, 0, "{r:?}");
        assert_eq!(r.degenerate_faces + r.self_intersecting_edges, 0, "{r:?}");
        assert!(r.watertight && r.components == 1, "{r:?}");
    }

    #[test]
    fn the_largest_component_stays_open() {
        // Alone, the sheet is the mesh's main surface: a surface that is
        // all two layers is likelier a noise level read too low than a
        // thin body.
        let (mut pos, mut faces) = sheet(6);
        let before = (pos.clone(), faces.clone());
        let mut kinds = vec![VertexKind::Smooth; pos.len()];
        let offset = vec![Some(0.3); pos.len()];
        let st = close_thin_sheets(
            ThinMesh {
                pos: &mut pos,
                kinds: &mut kinds,
                faces: &mut faces,
                copied_from: &mut Vec::new(),
                offset: &offset,
                seams: None,
                cons: None,
            },
            1.0,
            None,
        );
        assert_eq!(st, ThinStats::default());
        assert_eq!((pos, faces), before);
    }

    #[test]
    fn a_single_layer_sheet_stays_open() {
        let (mut pos, mut faces) = sheet(6);
        let before = (pos.clone(), faces.clone());
        let (st, _) = run(&mut pos, &mut faces, 0.05, None);
        assert_eq!(st, ThinStats::default());
        assert_eq!((pos, faces), before);
    }

    #[test]
    fn a_sheet_reaching_a_seam_stays_open_and_one_only_near_it_closes() {
        let clip = Bounds3 {
            min: [-10.0, -10.0, f64::NEG_INFINITY],
            max: [7.5, 10.0, f64::INFINITY],
        };
        // Its rim at x = 6 runs 1.5 from the clip box: a seam curve there
        // (border-chain vertices) is welded to the next tile's piece.
        let (mut pos, mut faces) = sheet(6);
        let mut kinds = vec![VertexKind::Smooth; pos.len()];
        for j in 0..7 {
            kinds[j * 7 + 6] = VertexKind::Border;
        }
        let offset = vec![Some(0.3); pos.len()];
        let before = (pos.clone(), faces.clone());
        let (st, _) = run_with(&mut pos, &mut faces, &mut kinds, &offset, Some(&clip), None);
        assert_eq!(
            st,
            ThinStats {
                shells: 0,
                refused: 1
            }
        );
        assert_eq!((&pos, &faces), (&before.0, &before.1));
        // The same piece with no seam curve on it shares nothing with the
        // next tile: closed.
        let (st, _) = run(&mut pos, &mut faces, 0.3, Some(&clip));
        assert_eq!(st.shells, 1);
        assert_clean_shell(&pos, &faces);
    }

    #[test]
    fn a_strip_one_face_wide_closes_through_its_split_chords() {
        // 1 × 4 squares: every vertex is on the rim, and every inner edge
        // joins two rim vertices.
        let mut pos = Vec::new();
        for i in 0..5 {
            pos.push([i as f64, 0.0, 0.0]);
            pos.push([i as f64, 1.0, 0.0]);
        }
        let mut faces = Vec::new();
        for i in 0..4u32 {
            faces.push([2 * i, 2 * i + 2, 2 * i + 3]);
            faces.push([2 * i, 2 * i + 3, 2 * i + 1]);
        }
        let (st, copied) = run(&mut pos, &mut faces, 0.3, None);
        assert_eq!(st, SHELLED);
        // 7 inner edges split, each midpoint copied.
        assert_eq!(copied.len(), 14);
        assert_clean_shell(&pos, &faces);
    }

    /// A floor of 8 × 8 unit squares in z = 0 (facing +z, its outer rim a
    /// border line) with the square at (3, 4) missing, and a fin in the
    /// plane y = 4 (x 0..7, z 1..3) that stands on the missing square's
    /// lower edge by a stem one square wide (x 3..4, z 0..1): one
    /// consistently oriented open component. The fin reads layer offset
    /// `h`, the floor none.
    fn fin_on_a_floor(h: f64) -> FinScene {
        let fv = |i: u32, j: u32| i + 9 * j;
        let mut pos: Vec<V3> = Vec::new();
        for j in 0..9 {
            for i in 0..9 {
                pos.push([i as f64, j as f64, 0.0]);
            }
        }
        let mut faces = Vec::new();
        for j in 0..8 {
            for i in 0..8 {
                if (i, j) != (3, 4) {
                    faces.push([fv(i, j), fv(i + 1, j), fv(i + 1, j + 1)]);
                    faces.push([fv(i, j), fv(i + 1, j + 1), fv(i, j + 1)]);
                }
            }
        }
        let nfloor = pos.len() as u32;
        let pv = |i: u32, k: u32| nfloor + i + 8 * (k - 1);
        for k in 1..4 {
            for i in 0..8 {
                pos.push([i as f64, 4.0, k as f64]);
            }
        }
        for k in 1..3 {
            for i in 0..7 {
                faces.push([pv(i, k), pv(i + 1, k), pv(i + 1, k + 1)]);
                faces.push([pv(i, k), pv(i + 1, k + 1), pv(i, k + 1)]);
            }
        }
        // The stem: the floor's faces below hold b → a, so it holds a → b.
        let (a, b) = (fv(3, 4), fv(4, 4));
        faces.push([a, b, pv(4, 1)]);
        faces.push([a, pv(4, 1), pv(3, 1)]);
        let mut kinds = vec![VertexKind::Smooth; pos.len()];
        let mut cons: FastMap<u64, LineKind> = FastMap::default();
        let rim: Vec<u32> = (0..8)
            .map(|i| fv(i, 0))
            .chain((0..8).map(|j| fv(8, j)))
            .chain((1..9).rev().map(|i| fv(i, 8)))
            .chain((1..9).rev().map(|j| fv(0, j)))
            .collect();
        for (k, &v) in rim.iter().enumerate() {
            kinds[v as usize] = VertexKind::Border;
            let w = rim[(k + 1) % rim.len()];
            cons.insert(key(v.min(w), v.max(w)), LineKind::Border);
        }
        let offset = (0..pos.len() as u32)
            .map(|v| Some(if v < nfloor { 0.0 } else { h }))
            .collect();
        FinScene {
            pos,
            faces,
            kinds,
            cons,
            offset,
        }
    }

    struct FinScene {
        pos: Vec<V3>,
        faces: Vec<[u32; 3]>,
        kinds: Vec<VertexKind>,
        cons: FastMap<u64, LineKind>,
        offset: Vec<Option<f64>>,
    }

    fn run_fin(sc: &mut FinScene) -> ThinStats {
        close_thin_sheets(
            ThinMesh {
                pos: &mut sc.pos,
                kinds: &mut sc.kinds,
                faces: &mut sc.faces,
                copied_from: &mut Vec::new(),
                offset: &sc.offset,
                seams: None,
                cons: Some(&sc.cons),
            },
            1.0,
            None,
        )
    }

    #[test]
    fn a_fin_grown_onto_the_floor_is_cut_off_closed_and_the_floor_mended() {
        let mut sc = fin_on_a_floor(0.3);
        let before = check(&TriMesh {
            vertices: sc.pos.clone(),
            faces: sc.faces.clone(),
        });
        assert_eq!(before.components, 1, "{before:?}");
        // The floor's 32 rim edges, the missing square's three free edges
        // and the fin's 19.
        assert_eq!(before.boundary_edges, 32 + 3 + 19, "{before:?}");
        assert_eq!(
            run_fin(&mut sc),
            ThinStats {
                shells: 1,
                refused: 0
            }
        );
        let r = check(&TriMesh {
            vertices: sc.pos.clone(),
            faces: sc.faces.clone(),
        });
        // The floor keeps only its border; the fin is a closed lens of its
        // own; nothing crosses, folds or pinches.
        assert_eq!(r.components, 2, "{r:?}");
        assert_eq!(r.boundary_edges, 32, "{r:?}");
        assert_eq!(r.non_manifold_edges + r.non_manifold_vertices, 0, "{r:?}");
        assert_eq!(r.inconsistent_orientation_edges, 0, "{r:?}");
        assert_eq!(r.degenerate_faces + r.self_intersecting_edges, 0, "{r:?}");
        // The floor's faces all lie in z = 0 and cover its 64 squares.
        let floor: Vec<&[u32; 3]> = sc
            .faces
            .iter()
            .filter(|t| t.iter().all(|&v| sc.pos[v as usize][2] == 0.0))
            .collect();
        let area: f64 = floor
            .iter()
            .map(|t| {
                let p = t.map(|v| sc.pos[v as usize]);
                0.5 * cross(sub(p[1], p[0]), sub(p[2], p[0]))[2]
            })
            .sum();
        assert!((area - 64.0).abs() < 1e-9, "floor area {area}");
        // Every fin vertex off its rim sits on one of the layers y = 4 ± h.
        for p in &sc.pos {
            if p[2] > 0.0 {
                let off = (p[1] - 4.0).abs();
                assert!(off < 1e-12 || (off - 0.3).abs() < 1e-12, "{p:?}");
            }
        }
    }

    #[test]
    fn a_fin_over_one_layer_or_held_along_most_of_its_rim_stays() {
        let mut sc = fin_on_a_floor(0.05);
        let before = (sc.pos.clone(), sc.faces.clone());
        assert_eq!(run_fin(&mut sc), ThinStats::default());
        assert_eq!((sc.pos.clone(), sc.faces.clone()), before);
        // Two layers, but the fin's top joined to a ceiling two squares
        // deep along its whole length: held along 7 + 1 (the stem), its
        // rim (6 + 2 + 2 + 2) is shorter than twice that: a wall.
        let mut sc = fin_on_a_floor(0.3);
        let top: Vec<u32> = (0..8).map(|i| 81 + i + 16).collect();
        let n = sc.pos.len() as u32;
        for y in [5.0, 6.0] {
            for i in 0..8 {
                sc.pos.push([i as f64, y, 3.0]);
            }
        }
        sc.kinds.resize(sc.pos.len(), VertexKind::Smooth);
        sc.offset.resize(sc.pos.len(), Some(0.0));
        let row = |r: u32, i: u32| {
            if r == 0 {
                top[i as usize]
            } else {
                n + 8 * (r - 1) + i
            }
        };
        for r in 0..2 {
            for i in 0..7u32 {
                sc.faces.push([row(r, i + 1), row(r, i), row(r + 1, i)]);
                sc.faces
                    .push([row(r, i + 1), row(r + 1, i), row(r + 1, i + 1)]);
            }
        }
        let before = (sc.pos.clone(), sc.faces.clone());
        assert_eq!(run_fin(&mut sc), ThinStats::default());
        assert_eq!((sc.pos.clone(), sc.faces.clone()), before);
    }

    #[test]
    fn small_pieces_a_cut_leaves_hanging_go_with_the_fin_unless_on_a_seam() {
        // The fin of `fin_on_a_floor` with a flap of two faces on its end
        // (x = 7, turned 90° into y > 4): cut off the fin, the flap would
        // hang alone; the floor is no debris.
        let mut sc = fin_on_a_floor(0.3);
        let nfin = 81u32;
        let (top, bottom) = (nfin + 7 + 8, nfin + 7);
        let n = sc.pos.len() as u32;
        sc.pos.push([7.0, 5.0, 1.0]);
        sc.pos.push([7.0, 5.0, 2.0]);
        sc.kinds.resize(sc.pos.len(), VertexKind::Smooth);
        sc.offset.resize(sc.pos.len(), Some(0.0));
        sc.faces.push([bottom, n, n + 1]);
        sc.faces.push([bottom, n + 1, top]);
        let nf = sc.faces.len() as u32;
        let fin: FastMap<u32, ()> = (0..nf - 2)
            .filter(|&f| sc.faces[f as usize].iter().any(|&v| v >= nfin))
            .filter(|&f| !sc.faces[f as usize].contains(&n))
            .map(|f| (f, ()))
            .collect();
        assert_eq!(fin.len(), 28 + 2);
        let debris = |is_seam: &[bool]| {
            let layer = std::collections::HashMap::new();
            let m = ThinMesh {
                pos: &mut sc.pos.clone(),
                kinds: &mut sc.kinds.clone(),
                faces: &mut sc.faces.clone(),
                copied_from: &mut Vec::new(),
                offset: &sc.offset,
                seams: Some(Seams {
                    is_seam,
                    layer: &layer,
                }),
                cons: None,
            };
            let mut d: Vec<u32> = debris_beside(&m, &fin).into_keys().collect();
            d.sort_unstable();
            d
        };
        let mut is_seam = vec![false; sc.pos.len()];
        assert_eq!(debris(&is_seam), vec![nf - 2, nf - 1]);
        // A flap holding a seam vertex is the tile's part of something
        // the neighbour tile goes on with: it stays.
        is_seam[n as usize] = true;
        assert!(debris(&is_seam).is_empty());
    }

    /// The sheet of [`sheet`] with a vertical triangle standing over its
    /// middle from `z0` to 2 above it (clear of the sheet, a component of
    /// its own that reads as one layer), the stage run with offset 0.3.
    fn under_a_standing_face(z0: f64) -> (ThinStats, Vec<V3>, Vec<[u32; 3]>) {
        let (mut pos, mut faces) = sheet(6);
        let t = pos.len() as u32;
        pos.extend([[2.5, 3.2, z0], [3.5, 3.2, z0], [3.0, 3.2, 2.0]]);
        faces.push([t, t + 1, t + 2]);
        let mut kinds = vec![VertexKind::Smooth; pos.len()];
        let mut offset = vec![Some(0.3); 49];
        offset.extend([Some(0.0); 3]);
        let (st, _) = run_with(&mut pos, &mut faces, &mut kinds, &offset, None, None);
        (st, pos, faces)
    }

    #[test]
    fn a_shell_that_would_cross_a_face_nearby_is_refused_or_made_thinner() {
        // At 0.02 above the sheet even a quarter of the offset cuts it.
        let (st, pos, faces) = under_a_standing_face(0.02);
        assert_eq!(
            st,
            ThinStats {
                shells: 0,
                refused: 1
            }
        );
        assert!(pos.len() == 52 && faces.len() == 73);
        assert!(pos.iter().all(|p| p[2] == 0.0 || p[2] >= 0.02));
        // At 0.2 the full offset cuts it and half of it passes.
        let (st, pos, faces) = under_a_standing_face(0.2);
        assert_eq!(st, SHELLED);
        let top = pos[..49].iter().map(|p| p[2]).fold(0.0, f64::max);
        assert!((top - 0.15).abs() < 1e-12, "upper layer at {top}");
        let r = check(&TriMesh {
            vertices: pos,
            faces,
        });
        assert_eq!(r.self_intersecting_edges + r.non_manifold_edges, 0, "{r:?}");
        // Only the standing triangle's own three edges are open.
        assert_eq!(r.boundary_edges, 3, "{r:?}");
    }
    /// One tile's half of the 6 × 6 sheet cut by the seam plane x = 3
    /// (`lo`: the columns below it), renumbered, with its seam flags; seam
    /// vertices are border vertices without a patch, as a tile's mesher
    /// gives them, and inner ones between the sheet's two edges get the
    /// seam file's offset 0.3 (`bare`: all but the middle one).
    /// A tile's half: positions, faces, seam flags, seam layer offsets.
    type Half = (Vec<V3>, Vec<[u32; 3]>, Vec<bool>, HashMap<u32, V3>);

    fn half(lo: bool, bare: bool) -> Half {
        let (all, faces) = sheet(6);
        let mut id: FastMap<u32, u32> = FastMap::default();
        let mut pos = Vec::new();
        let faces: Vec<[u32; 3]> = faces
            .iter()
            .filter(|t| (t.iter().map(|&v| all[v as usize][0]).sum::<f64>() < 9.0) == lo)
            .map(|t| {
                t.map(|v| {
                    *id.entry(v).or_insert_with(|| {
                        pos.push(all[v as usize]);
                        pos.len() as u32 - 1
                    })
                })
            })
            .collect();
        let is_seam: Vec<bool> = pos.iter().map(|p| p[0] == 3.0).collect();
        let layer = pos
            .iter()
            .enumerate()
            .filter(|&(i, p)| is_seam[i] && p[1] > 0.0 && p[1] < 6.0 && !(bare && p[1] == 3.0))
            .map(|(i, _)| (i as u32, [0.0, 0.0, 0.3]))
            .collect();
        (pos, faces, is_seam, layer)
    }

    fn run_half(
        pos: &mut Vec<V3>,
        faces: &mut Vec<[u32; 3]>,
        is_seam: &[bool],
        layer: &HashMap<u32, V3>,
    ) -> ThinStats {
        let mut kinds: Vec<VertexKind> = is_seam
            .iter()
            .map(|&s| {
                if s {
                    VertexKind::Border
                } else {
                    VertexKind::Smooth
                }
            })
            .collect();
        let offset: Vec<Option<f64>> = is_seam.iter().map(|&s| (!s).then_some(0.3)).collect();
        let seams = Seams { is_seam, layer };
        run_with(pos, faces, &mut kinds, &offset, None, Some(seams)).0
    }

    #[test]
    fn two_tiles_halves_of_a_two_layer_sheet_weld_into_one_closed_lens() {
        let (mut pos, mut faces) = (Vec::new(), Vec::new());
        for lo in [true, false] {
            let (mut p, mut f, is_seam, layer) = half(lo, false);
            if !lo {
                // The other tile's front turned its half the other way.
                for t in &mut f {
                    t.swap(1, 2);
                }
            }
            assert_eq!(run_half(&mut p, &mut f, &is_seam, &layer), SHELLED);
            let base = pos.len() as u32;
            pos.extend(p);
            faces.extend(f.iter().map(|t| t.map(|v| v + base)));
        }
        // The merge's weld: equal bits, one vertex.
        let mut first: HashMap<[u64; 3], u32> = HashMap::new();
        let mut welded = Vec::new();
        let id: Vec<u32> = pos
            .iter()
            .map(|p| {
                *first.entry(p.map(f64::to_bits)).or_insert_with(|| {
                    welded.push(*p);
                    welded.len() as u32 - 1
                })
            })
            .collect();
        let faces: Vec<[u32; 3]> = faces.iter().map(|t| t.map(|v| id[v as usize])).collect();
        assert_clean_shell(&welded, &faces);
        for p in &welded {
            let rim = p[0] == 0.0 || p[0] == 6.0 || p[1] == 0.0 || p[1] == 6.0;
            let want: &[f64] = if rim { &[0.0] } else { &[0.3, -0.3] };
            assert!(want.iter().any(|z| (p[2] - z).abs() < 1e-12), "{p:?}");
        }
    }

    #[test]
    fn a_half_with_an_inner_seam_vertex_over_one_layer_stays_open() {
        let (mut pos, mut faces, is_seam, layer) = half(true, true);
        let before = (pos.clone(), faces.clone());
        let st = run_half(&mut pos, &mut faces, &is_seam, &layer);
        assert_eq!(
            st,
            ThinStats {
                shells: 0,
                refused: 1
            }
        );
        assert_eq!((pos, faces), before);
    }
}
