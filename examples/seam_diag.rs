//! Classifies the seam segments of a meshed work directory that do not end
//! with one face on each side (issue #6 item 2): which tile left each one
//! open, and what is there (a loose curve end, a branch, a tile corner, a
//! feature crossing, or the middle of a seam).
//!
//! `cargo run --release --example seam_diag -- WORK [MESH.ply [dump.txt]]`
//!
//! With the merged mesh, its open edges lying in a seam plane are also
//! sorted: a curve segment one tile left open, a segment both tiles hold
//! that the weld left apart, or an edge between seam points that is no
//! curve segment (a chord); and its boundary loops counted by whether
//! they reach a seam plane.
//!
//! Reads the seam file and the tile meshes only (work frame). Prints the
//! per-tile seam-fill counts, then the open segments grouped into runs per
//! tile with their class, then totals. With a second argument, writes one
//! line per run (class, tile, seam, run length, first point) for plotting.

use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::Path;

use patchgraph::pipeline::tiled_mesh::{self, TileMesh};
use patchgraph::Config;

type Bits = [u64; 3];

fn bits(p: [f64; 3]) -> Bits {
    p.map(f64::to_bits)
}

fn d(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

struct Tile {
    at: HashMap<Bits, Vec<u32>>,
    /// Undirected edge → faces.
    edges: HashMap<(u32, u32), u32>,
    m: TileMesh,
}

impl Tile {
    fn new(m: TileMesh) -> Tile {
        let mut at: HashMap<Bits, Vec<u32>> = HashMap::new();
        for (i, p) in m.vertices.iter().enumerate() {
            at.entry(bits(*p)).or_default().push(i as u32);
        }
        let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        Tile { at, edges, m }
    }
    fn faces_on(&self, p: Bits, q: Bits) -> u32 {
        let (Some(va), Some(vb)) = (self.at.get(&p), self.at.get(&q)) else {
            return 0;
        };
        let mut n = 0;
        for &a in va {
            for &b in vb {
                n += self.edges.get(&(a.min(b), a.max(b))).copied().unwrap_or(0);
            }
        }
        n
    }
    fn has(&self, p: Bits) -> bool {
        self.at.contains_key(&p)
    }
    fn nearest(&self, p: [f64; 3]) -> f64 {
        self.m
            .vertices
            .iter()
            .map(|&v| d(v, p))
            .fold(f64::INFINITY, f64::min)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let work = Path::new(
        args.get(1)
            .ok_or("usage: seam_diag WORK [MESH.ply [dump.txt]]")?,
    );
    let cfg = Config::default();
    let (rec, _) = tiled_mesh::prepare_seams(work, &cfg)?;
    let rho = rec.edge_length;
    let ntiles = rec.cores.len();
    let tiles: Vec<Tile> = (0..ntiles as u32)
        .map(|id| tiled_mesh::read_tile_mesh(&tiled_mesh::tile_mesh_path(work, id)).map(Tile::new))
        .collect::<Result<_, _>>()?;
    println!(
        "rho {rho:.5}, {} seams, {} curves",
        rec.seams.len(),
        rec.set.curves.len()
    );
    println!("seam stats: {:?}", rec.set.stats);
    for t in &tiles {
        println!(
            "tile {}: faces {} fill {:?} dropped {}",
            t.m.tile,
            t.m.faces.len(),
            t.m.stats.seam_fill,
            t.m.stats.dropped_faces
        );
    }
    for j in &rec.set.junctions {
        let ends = rec
            .set
            .curves
            .iter()
            .filter(|c| c.points.first() == Some(j) || c.points.last() == Some(j))
            .count();
        println!(
            "junction {:.3},{:.3},{:.3}: {ends} curve ends",
            j[0], j[1], j[2]
        );
    }
    // Curve ends within 2 ρ of a tile corner's vertical that are no junction.
    let corners: Vec<[f64; 2]> = {
        let mut v: Vec<[f64; 2]> = Vec::new();
        for s in &rec.seams {
            let a = s.axis as usize;
            for e in [s.lo, s.hi] {
                let mut xy = [0.0; 2];
                xy[a] = s.at;
                xy[1 - a] = e;
                if !v.contains(&xy) {
                    v.push(xy);
                }
            }
        }
        v
    };
    for c in &rec.set.curves {
        for p in [c.points[0], c.points[c.points.len() - 1]] {
            for xy in &corners {
                let h = ((p[0] - xy[0]).powi(2) + (p[1] - xy[1]).powi(2)).sqrt();
                if h < 2.0 * rho && !rec.set.junctions.contains(&p) {
                    println!(
                        "loose corner end seam {} at {:.3},{:.3},{:.3} ({:.2} rho from the corner line)",
                        c.seam,
                        p[0],
                        p[1],
                        p[2],
                        h / rho
                    );
                }
            }
        }
    }
    // Crossings: ends of split feature pieces lying on a seam plane.
    let mut crossings: Vec<[f64; 3]> = Vec::new();
    for l in &rec.lines {
        for p in [l.points[0], l.points[l.points.len() - 1]] {
            if rec.seams.iter().any(|s| p[s.axis as usize] == s.at) {
                crossings.push(p);
            }
        }
    }
    // Segments per seam, and point degrees over all curves of a seam.
    let mut seen: HashSet<(u32, Bits, Bits)> = HashSet::new();
    let mut segs: Vec<(u32, [f64; 3], [f64; 3])> = Vec::new();
    let mut deg: HashMap<(u32, Bits), usize> = HashMap::new();
    for c in &rec.set.curves {
        let n = c.points.len();
        if n < 2 {
            continue;
        }
        let nseg = if c.closed && n >= 3 { n } else { n - 1 };
        for i in 0..nseg {
            let (p, q) = (c.points[i], c.points[(i + 1) % n]);
            let (bp, bq) = (bits(p), bits(q));
            if bp == bq || !seen.insert((c.seam, bp.min(bq), bp.max(bq))) {
                continue;
            }
            *deg.entry((c.seam, bp)).or_default() += 1;
            *deg.entry((c.seam, bq)).or_default() += 1;
            segs.push((c.seam, p, q));
        }
    }
    // Any seam's curves through a point (junction points are on several).
    let mut deg_all: HashMap<Bits, usize> = HashMap::new();
    for ((_, b), n) in &deg {
        *deg_all.entry(*b).or_default() += n;
    }
    let mut third = 0;
    let mut ok = 0;
    // Open segments per (tile, seam).
    let mut open: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (si, &(s, p, q)) in segs.iter().enumerate() {
        let sm = rec.seams[s as usize];
        let (bp, bq) = (bits(p), bits(q));
        let h = sm.tiles.map(|t| tiles[t as usize].faces_on(bp, bq));
        if h[0] + h[1] > 2 {
            third += 1;
        }
        if h[0] > 0 && h[1] > 0 {
            ok += 1;
            continue;
        }
        for (&held, &t) in h.iter().zip(&sm.tiles) {
            if held == 0 {
                open.entry((t, s)).or_default().push(si);
            }
        }
    }
    println!(
        "{} segments: {ok} with faces on both sides, {third} with > 2 faces",
        segs.len()
    );
    let mut keys: Vec<_> = open.keys().copied().collect();
    keys.sort_unstable();
    let mut totals: HashMap<String, (usize, usize)> = HashMap::new();
    let mut dump = String::new();
    for key in keys {
        let (t, s) = key;
        let tile = &tiles[t as usize];
        let other = {
            let tl = rec.seams[s as usize].tiles;
            if tl[0] == t {
                tl[1]
            } else {
                tl[0]
            }
        };
        let list = &open[&key];
        // Runs: connected over shared points.
        let mut by_pt: HashMap<Bits, Vec<usize>> = HashMap::new();
        for &si in list {
            let (_, p, q) = segs[si];
            by_pt.entry(bits(p)).or_default().push(si);
            by_pt.entry(bits(q)).or_default().push(si);
        }
        let mut done: HashSet<usize> = HashSet::new();
        for &si in list {
            if done.contains(&si) {
                continue;
            }
            let mut run = vec![si];
            done.insert(si);
            let mut k = 0;
            while k < run.len() {
                let (_, p, q) = segs[run[k]];
                for b in [bits(p), bits(q)] {
                    for &x in &by_pt[&b] {
                        if done.insert(x) {
                            run.push(x);
                        }
                    }
                }
                k += 1;
            }
            // Points of the run, and its ends (points on one run segment).
            let mut cnt: HashMap<Bits, (usize, [f64; 3])> = HashMap::new();
            for &x in &run {
                let (_, p, q) = segs[x];
                cnt.entry(bits(p)).or_insert((0, p)).0 += 1;
                cnt.entry(bits(q)).or_insert((0, q)).0 += 1;
            }
            let ends: Vec<[f64; 3]> = cnt.values().filter(|c| c.0 == 1).map(|c| c.1).collect();
            let pts: Vec<[f64; 3]> = cnt.values().map(|c| c.1).collect();
            let loose = pts
                .iter()
                .any(|p| deg[&(s, bits(*p))] == 1 && deg_all[&bits(*p)] == 1);
            let branch = pts.iter().any(|p| deg_all[&bits(*p)] >= 3);
            let near = |set: &[[f64; 3]]| {
                pts.iter()
                    .flat_map(|p| set.iter().map(move |j| d(*p, *j)))
                    .fold(f64::INFINITY, f64::min)
            };
            let dj = near(&rec.set.junctions);
            let dx = near(&crossings);
            let anchored = ends.len() == 2 && ends.iter().all(|p| tile.has(bits(*p)));
            let inner_missing = pts.iter().filter(|p| !tile.has(bits(**p))).count();
            let gap = pts.iter().map(|p| tile.nearest(*p)).fold(0.0, f64::max) / rho;
            let other_holds = run.iter().all(|&x| {
                let (_, p, q) = segs[x];
                tiles[other as usize].faces_on(bits(p), bits(q)) > 0
            });
            let class = if !other_holds {
                "both open"
            } else if loose {
                "loose curve end"
            } else if branch {
                "branch point"
            } else if dj < 2.0 * rho {
                "tile corner"
            } else if dx < 2.0 * rho {
                "crossing"
            } else if anchored {
                "anchored, not filled"
            } else {
                "mid-seam, unanchored"
            };
            let e = totals.entry(class.to_string()).or_default();
            e.0 += 1;
            e.1 += run.len();
            let p0 = segs[run[0]].1;
            println!(
                "  tile {t} seam {s}: {} segs [{class}] ends {} anchored {anchored} missing pts {inner_missing} gap {gap:.1}ρ dj {:.1}ρ dx {:.1}ρ at {:.3},{:.3},{:.3}",
                run.len(),
                ends.len(),
                dj / rho,
                dx / rho,
                p0[0],
                p0[1],
                p0[2]
            );
            dump.push_str(&format!(
                "{} {t} {s} {} {} {} {}\n",
                class.replace(' ', "_"),
                run.len(),
                p0[0],
                p0[1],
                p0[2]
            ));
        }
    }
    let mut tk: Vec<_> = totals.into_iter().collect();
    tk.sort();
    println!("totals (runs, segments):");
    for (k, (r, n)) in tk {
        println!("  {k}: {r} runs, {n} segments");
    }
    if let Some(mesh) = args.get(2) {
        final_mesh(work, Path::new(mesh), &rec, &segs, &tiles)?;
    }
    if let Some(out) = args.get(3) {
        std::fs::File::create(out)?.write_all(dump.as_bytes())?;
    }
    Ok(())
}

/// Open edges of the merged mesh lying in a seam plane, by kind, and its
/// boundary loops by whether they touch a seam plane.
fn final_mesh(
    work: &Path,
    mesh: &Path,
    rec: &tiled_mesh::SeamsRecord,
    segs: &[(u32, [f64; 3], [f64; 3])],
    tiles: &[Tile],
) -> Result<(), Box<dyn std::error::Error>> {
    let m = patchgraph::io::read_mesh(mesh)?;
    let o = patchgraph::stitch::load(work)?.frame_origin;
    // World points rounded to 1e-7: the weld adds the origin once.
    let key = |p: [f64; 3]| [0, 1, 2].map(|i| ((p[i]) * 1e7).round() as i64);
    let world = |p: [f64; 3]| [0, 1, 2].map(|i| p[i] + o[i]);
    let mut seg_of: HashMap<([i64; 3], [i64; 3]), usize> = HashMap::new();
    let mut seam_pt: HashSet<[i64; 3]> = HashSet::new();
    for (si, &(_, p, q)) in segs.iter().enumerate() {
        let (a, b) = (key(world(p)), key(world(q)));
        seg_of.insert((a.min(b), a.max(b)), si);
        seam_pt.insert(a);
        seam_pt.insert(b);
    }
    let planes: Vec<(usize, f64)> = rec
        .seams
        .iter()
        .map(|s| (s.axis as usize, s.at + o[s.axis as usize]))
        .collect();
    for s in &rec.seams {
        let a = s.axis as usize;
        println!(
            "plane {a} {:.9} {:.9} {:.9}",
            s.at + o[a],
            s.lo + o[1 - a],
            s.hi + o[1 - a]
        );
    }
    let on_plane = |a: [f64; 3], b: [f64; 3]| {
        planes
            .iter()
            .any(|&(ax, at)| (a[ax] - at).abs() < 1e-9 && (b[ax] - at).abs() < 1e-9)
    };
    let mut cnt: HashMap<(u32, u32), u32> = HashMap::new();
    for f in &m.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *cnt.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut kinds: HashMap<&str, usize> = HashMap::new();
    let mut open_v: Vec<(u32, u32)> = Vec::new();
    for (&(a, b), &n) in &cnt {
        if n != 1 {
            continue;
        }
        open_v.push((a, b));
        let (pa, pb) = (m.vertices[a as usize], m.vertices[b as usize]);
        if !on_plane(pa, pb) {
            continue;
        }
        let (ka, kb) = (key(pa), key(pb));
        let k = match seg_of.get(&(ka.min(kb), ka.max(kb))) {
            Some(&si) => {
                let (s, p, q) = segs[si];
                let tl = rec.seams[s as usize].tiles;
                let h = tl.map(|t| tiles[t as usize].faces_on(bits(p), bits(q)));
                if h[0] > 0 && h[1] > 0 {
                    "segment held by both tiles, unwelded"
                } else {
                    "segment one tile left open"
                }
            }
            None if seam_pt.contains(&ka) && seam_pt.contains(&kb) => "chord between seam points",
            None => "on a plane, not seam points",
        };
        *kinds.entry(k).or_default() += 1;
    }
    let total: usize = kinds.values().sum();
    println!("merged mesh: {total} open edges in seam planes");
    let mut kk: Vec<_> = kinds.into_iter().collect();
    kk.sort();
    for (k, n) in kk {
        println!("  {k}: {n}");
    }
    // Boundary loops: components of the open edges.
    let mut parent: HashMap<u32, u32> = HashMap::new();
    fn find(p: &mut HashMap<u32, u32>, x: u32) -> u32 {
        let mut r = x;
        while let Some(&q) = p.get(&r) {
            if q == r {
                break;
            }
            r = q;
        }
        p.insert(x, r);
        r
    }
    for &(a, b) in &open_v {
        parent.entry(a).or_insert(a);
        parent.entry(b).or_insert(b);
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra != rb {
            parent.insert(ra.max(rb), ra.min(rb));
        }
    }
    let mut loops: HashMap<u32, (usize, bool, [f64; 3])> = HashMap::new();
    for &(a, b) in &open_v {
        let r = find(&mut parent, a);
        let (pa, pb) = (m.vertices[a as usize], m.vertices[b as usize]);
        let near = planes
            .iter()
            .any(|&(ax, at)| (pa[ax] - at).abs() < 1e-9 || (pb[ax] - at).abs() < 1e-9);
        let e = loops.entry(r).or_insert((0, false, pa));
        e.0 += 1;
        e.1 |= near;
    }
    let seam_loops = loops.values().filter(|l| l.1).count();
    println!(
        "merged mesh: {} boundary edges in {} edge components, {seam_loops} touching a seam plane",
        open_v.len(),
        loops.len()
    );
    // Each loop touching a seam plane, with why the band fill left it:
    // a vertex the weld unwelded or split (another vertex has its exact
    // position), a vertex outside the band, more than the fill's 30 ρ of
    // perimeter or 72 edges; else the fill refused it (a fold or crossing).
    let rho = rec.edge_length;
    let width = patchgraph::pipeline::weld::BAND_FILL_RHO * rho;
    let used: HashSet<u32> = m.faces.iter().flatten().copied().collect();
    let mut at_pos: HashMap<[u64; 3], u32> = HashMap::new();
    for &v in &used {
        *at_pos
            .entry(m.vertices[v as usize].map(f64::to_bits))
            .or_default() += 1;
    }
    let mut info: HashMap<u32, (f64, bool, bool)> = HashMap::new();
    for &(a, b) in &open_v {
        let r = find(&mut parent, a);
        let (pa, pb) = (m.vertices[a as usize], m.vertices[b as usize]);
        let d =
            ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt();
        let e = info.entry(r).or_insert((0.0, false, true));
        e.0 += d;
        for p in [pa, pb] {
            e.1 |= at_pos.get(&p.map(f64::to_bits)).is_some_and(|&n| n > 1);
            e.2 &= planes.iter().any(|&(ax, at)| (p[ax] - at).abs() <= width);
        }
    }
    let mut ls: Vec<_> = loops
        .iter()
        .filter(|l| l.1 .1)
        .map(|(r, l)| (l, info[r]))
        .collect();
    ls.sort_by(|a, b| a.0 .2[0].total_cmp(&b.0 .2[0]));
    let mut classes: HashMap<&str, usize> = HashMap::new();
    for (l, (perim, dup, inside)) in ls {
        let class = if dup {
            "unwelded or split vertex"
        } else if !inside {
            "leaves the band"
        } else if perim > 30.0 * rho {
            "over 30 rho"
        } else if l.0 > 72 {
            "over 72 edges"
        } else {
            "fill refused (fold or crossing)"
        };
        *classes.entry(class).or_default() += 1;
        println!(
            "  seam loop: {} edges, {:.1} rho, {class} (split {dup}, in band {inside}), at {:.3},{:.3},{:.3}",
            l.0,
            perim / rho,
            l.2[0] - o[0],
            l.2[1] - o[1],
            l.2[2] - o[2]
        );
    }
    let mut cc: Vec<_> = classes.into_iter().collect();
    cc.sort();
    for (k, n) in cc {
        println!("loop class: {k}: {n}");
    }
    Ok(())
}
