//! The analytic scenes. Each builder draws its dimensions from a seeded RNG
//! (the same ranges as the Python judge's `scenes.py`), builds the surface
//! face by face with [`MeshBuilder`] and returns it in the scene's own frame
//! (rotation and normalisation are applied by the caller).
//!
//! Curved surfaces use [`CIRCLE_SEGMENTS`] segments per full circle, so two
//! adjacent facets differ by 1.4°, far below any sharp-edge threshold.

use std::f64::consts::{PI, TAU};

use rand::rngs::StdRng;
use rand::RngExt;
use serde_json::json;

use crate::synth::builder::{MeshBuilder, P3};
use crate::synth::SynthError;

/// Segments per full circle for cylinders and spheres.
pub const CIRCLE_SEGMENTS: usize = 256;

/// LAS classification codes used as per-face labels.
pub const CLASS_UNCLASSIFIED: u8 = 1;
pub const CLASS_GROUND: u8 = 2;
pub const CLASS_BUILDING: u8 = 6;

/// What a builder returns before placement.
pub(crate) struct Raw {
    pub builder: MeshBuilder,
    pub params: serde_json::Value,
    /// Scanner positions inside the scene (room, terrain), same frame.
    pub stations: Vec<P3>,
}

fn u(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// Corners of the axis-aligned box [x0,x1]×[y0,y1]×[z0,z1], indexed by bits
/// (bit 0: x1, bit 1: y1, bit 2: z1).
fn box_corners(x: [f64; 2], y: [f64; 2], z: [f64; 2]) -> [P3; 8] {
    let mut c = [[0.0; 3]; 8];
    for (i, p) in c.iter_mut().enumerate() {
        *p = [x[i & 1], y[(i >> 1) & 1], z[(i >> 2) & 1]];
    }
    c
}

/// The six faces of a box, outward.
fn add_box(b: &mut MeshBuilder, c: &[P3; 8]) -> Result<(), SynthError> {
    b.polygon(&[c[0], c[1], c[3], c[2]], &[], [0.0, 0.0, -1.0])?;
    b.polygon(&[c[4], c[5], c[7], c[6]], &[], [0.0, 0.0, 1.0])?;
    b.polygon(&[c[0], c[1], c[5], c[4]], &[], [0.0, -1.0, 0.0])?;
    b.polygon(&[c[2], c[3], c[7], c[6]], &[], [0.0, 1.0, 0.0])?;
    b.polygon(&[c[0], c[2], c[6], c[4]], &[], [-1.0, 0.0, 0.0])?;
    b.polygon(&[c[1], c[3], c[7], c[5]], &[], [1.0, 0.0, 0.0])?;
    Ok(())
}

/// A cube of side 0.9–1.1 m.
pub(crate) fn cube(rng: &mut StdRng) -> Result<Raw, SynthError> {
    let s = u(rng, 0.9, 1.1);
    let h = 0.5 * s;
    let mut b = MeshBuilder::new("cube");
    add_box(&mut b, &box_corners([-h, h], [-h, h], [-h, h]))?;
    Ok(Raw {
        builder: b,
        params: json!({"side": s, "expected_sharp_length": 12.0 * s}),
        stations: vec![],
    })
}

/// The block: a box with a drilled vertical through-hole, a 45° chamfer on
/// the long top edge at y = 0 and a shallow 28° wedge past x = 0.62 Lx.
///
/// Box ∩ chamfer half-space ∩ wedge half-space is a convex polyhedron, so its
/// faces are written out directly; the hole pierces the flat top and the
/// bottom, which become polygons with a circular hole, and adds the
/// cylinder wall.
pub(crate) fn block(rng: &mut StdRng) -> Result<Raw, SynthError> {
    let lx = u(rng, 1.8, 2.2);
    let ly = u(rng, 1.1, 1.3);
    let lz = u(rng, 0.75, 0.85);
    let r = u(rng, 0.15, 0.2);
    let (hx, hy) = (0.28 * lx, 0.5 * ly);
    let c = u(rng, 0.1, 0.14);
    let alpha: f64 = 28.0;
    let ta = alpha.to_radians().tan();
    let x0 = 0.62 * lx;
    // Heights: the wedge plane z = lz - ta (x - x0) at x = lx; the chamfer
    // plane z = lz + y - c meets the wedge plane along a line from
    // (x0, c, lz) to (x0 + c / ta, 0, lz - c).
    let zw = lz - ta * (lx - x0);
    let xc = x0 + c / ta;

    let p = |x: f64, y: f64, z: f64| -> P3 { [x, y, z] };
    // bottom corners
    let b00 = p(0.0, 0.0, 0.0);
    let b10 = p(lx, 0.0, 0.0);
    let b11 = p(lx, ly, 0.0);
    let b01 = p(0.0, ly, 0.0);
    // top and chamfer/wedge corners
    let l0 = p(0.0, 0.0, lz - c); // left end of the chamfer's lower edge
    let lc = p(0.0, c, lz); // left end of the chamfer's upper edge
    let l1 = p(0.0, ly, lz);
    let t0 = p(x0, c, lz); // top / chamfer / wedge corner
    let t1 = p(x0, ly, lz);
    let f0 = p(xc, 0.0, lz - c); // front / chamfer / wedge corner
    let r0 = p(lx, 0.0, zw);
    let r1 = p(lx, ly, zw);

    let ring = |z: f64| -> Vec<P3> {
        (0..CIRCLE_SEGMENTS)
            .map(|i| {
                let t = TAU * i as f64 / CIRCLE_SEGMENTS as f64;
                [hx + r * t.cos(), hy + r * t.sin(), z]
            })
            .collect()
    };
    let ring_bot = ring(0.0);
    let ring_top = ring(lz);

    let mut b = MeshBuilder::new("block");
    b.polygon(&[b00, b10, b11, b01], &[&ring_bot], [0.0, 0.0, -1.0])?;
    b.polygon(&[lc, t0, t1, l1], &[&ring_top], [0.0, 0.0, 1.0])?;
    b.polygon(&[l0, f0, t0, lc], &[], [0.0, -1.0, 1.0])?;
    let wn = [ta, 0.0, 1.0];
    b.polygon(&[t0, f0, r0, r1, t1], &[], wn)?;
    b.polygon(&[b00, b10, r0, f0, l0], &[], [0.0, -1.0, 0.0])?;
    b.polygon(&[b01, b11, r1, t1, l1], &[], [0.0, 1.0, 0.0])?;
    b.polygon(&[b00, b01, l1, lc, l0], &[], [-1.0, 0.0, 0.0])?;
    b.polygon(&[b10, b11, r1, r0], &[], [1.0, 0.0, 0.0])?;
    // the hole's wall faces the axis
    let n = ring_bot.len();
    b.strip(&ring_bot, &ring_top, true, |i| {
        let m = 0.5 * (ring_bot[i][0] + ring_bot[(i + 1) % n][0]);
        let k = 0.5 * (ring_bot[i][1] + ring_bot[(i + 1) % n][1]);
        [hx - m, hy - k, 0.0]
    });
    Ok(Raw {
        builder: b,
        params: json!({"size": [lx, ly, lz], "hole_radius": r, "hole_center": [hx, hy],
                       "chamfer": c, "wedge_deg": alpha, "wedge_x": x0}),
        stations: vec![],
    })
}

/// Stairs: 6–8 steps and a landing, with a side wall whose top slopes.
pub(crate) fn stairs(rng: &mut StdRng) -> Result<Raw, SynthError> {
    let n = 6 + (rng.random::<u32>() % 3) as usize;
    let tread = u(rng, 0.27, 0.32);
    let riser = u(rng, 0.16, 0.19);
    let w = u(rng, 1.2, 1.5);
    let landing = u(rng, 0.9, 1.2);
    let xend = n as f64 * tread + landing;
    let top = (n + 1) as f64 * riser;
    let wt = 0.2;
    let (wx0, wz0, wz1) = (-0.3, 0.9, top + 0.9);
    let yw = w + wt;

    // The flight's profile in (x, z), counter-clockwise seen from -y:
    // up the front edge of each step, then the landing and down the back.
    let mut prof: Vec<[f64; 2]> = vec![[0.0, 0.0], [xend, 0.0], [xend, top]];
    for k in (0..=n).rev() {
        let x = k as f64 * tread;
        prof.push([x, (k + 1) as f64 * riser]);
        if k > 0 {
            prof.push([x, k as f64 * riser]);
        }
    }
    // prof now: (0,0) (xend,0) (xend,top) (n t, top) (n t, n r) ... (0, r)
    let at = |q: [f64; 2], y: f64| -> P3 { [q[0], y, q[1]] };

    let mut b = MeshBuilder::new("stairs");
    // open side of the flight (y = 0)
    let side0: Vec<P3> = prof.iter().map(|&q| at(q, 0.0)).collect();
    b.polygon(&side0, &[], [0.0, -1.0, 0.0])?;
    // treads and risers: the profile edges from (xend, top) down to (0, r)
    // and back to (0, 0); each becomes a rectangle from y = 0 to y = w
    let m = prof.len();
    for i in 2..m {
        let (qa, qb) = (prof[i], prof[(i + 1) % m]);
        let (a0, b0, b1, a1) = (at(qa, 0.0), at(qb, 0.0), at(qb, w), at(qa, w));
        // outward normal of a profile edge (profile is CCW in x-z seen from -y)
        let d = [qb[0] - qa[0], qb[1] - qa[1]];
        let nrm = [d[1], 0.0, -d[0]];
        b.polygon(&[a0, b0, b1, a1], &[], nrm)?;
    }
    // the wall's inner face (y = w): its quadrilateral minus the flight's
    // profile, which touches the wall's bottom and back edges
    let mut inner: Vec<P3> = vec![at([wx0, 0.0], w)];
    // along the flight profile from (0,0) up the steps to (xend, top),
    // i.e. the profile reversed from index m-1 back to 2, then (0,0) first
    inner.push(at([0.0, 0.0], w));
    for i in (2..m).rev() {
        inner.push(at(prof[i], w));
    }
    inner.push(at([xend, wz1], w));
    inner.push(at([wx0, wz0], w));
    b.polygon(&inner, &[], [0.0, -1.0, 0.0])?;
    // bottom (flight + wall, one L-shaped face)
    let bottom = [
        at([0.0, 0.0], 0.0),
        at([xend, 0.0], 0.0),
        at([xend, 0.0], yw),
        at([wx0, 0.0], yw),
        at([wx0, 0.0], w),
        at([0.0, 0.0], w),
    ];
    b.polygon(&bottom, &[], [0.0, 0.0, -1.0])?;
    // back (x = xend, flight + wall)
    let back = [
        at([xend, 0.0], 0.0),
        at([xend, 0.0], yw),
        at([xend, wz1], yw),
        at([xend, wz1], w),
        at([xend, top], w),
        at([xend, top], 0.0),
    ];
    b.polygon(&back, &[], [1.0, 0.0, 0.0])?;
    // the rest of the wall
    let (f0, f1) = (at([wx0, 0.0], w), at([wx0, 0.0], yw));
    let (g0, g1) = (at([wx0, wz0], w), at([wx0, wz0], yw));
    let (h0, h1) = (at([xend, wz1], w), at([xend, wz1], yw));
    let k1 = at([xend, 0.0], yw);
    b.polygon(&[f0, f1, g1, g0], &[], [-1.0, 0.0, 0.0])?;
    b.polygon(&[g0, g1, h1, h0], &[], [-(wz1 - wz0), 0.0, xend - wx0])?;
    b.polygon(&[f1, k1, h1, g1], &[], [0.0, 1.0, 0.0])?;
    Ok(Raw {
        builder: b,
        params: json!({"steps": n, "tread": tread, "riser": riser, "width": w,
                       "landing": landing, "wall": [wt, wz0]}),
        stations: vec![],
    })
}

/// A roofless room seen from inside: the floor and the inner faces of four
/// walls, a window opening, a pillar and a bench. Its borders are the open
/// ceiling and the window: two loops.
pub(crate) fn room(rng: &mut StdRng) -> Result<Raw, SynthError> {
    let l = u(rng, 5.5, 6.5);
    let w = u(rng, 4.0, 5.0);
    let h = u(rng, 2.8, 3.2);
    let ww = u(rng, 1.0, 1.4);
    let wh = u(rng, 0.9, 1.2);
    let sill = 0.9;
    let wx = u(rng, 0.3, 0.6) * (l - ww);
    let pw = 0.4;
    let px = u(rng, 0.35, 0.5) * l;
    let py = u(rng, 0.4, 0.55) * w;
    let ph = u(rng, 2.0, 2.4);
    let bench_x = [l - 1.3, l - 0.05];
    let bench_y = [0.05, 0.65];
    let bench_h = 0.45;

    let c = box_corners([0.0, l], [0.0, w], [0.0, h]);
    let pillar = box_corners([px, px + pw], [py, py + pw], [0.0, ph]);
    let bench = box_corners(bench_x, bench_y, [0.0, bench_h]);
    let foot = |k: &[P3; 8]| [k[0], k[1], k[3], k[2]];

    let mut b = MeshBuilder::new("room");
    // floor, seen from above, with the pillar's and bench's footprints cut out
    b.polygon(&foot(&c), &[&foot(&pillar), &foot(&bench)], [0.0, 0.0, 1.0])?;
    // inner wall faces point into the room
    b.polygon(&[c[0], c[1], c[5], c[4]], &[], [0.0, 1.0, 0.0])?;
    b.polygon(&[c[1], c[3], c[7], c[5]], &[], [-1.0, 0.0, 0.0])?;
    b.polygon(&[c[2], c[0], c[4], c[6]], &[], [1.0, 0.0, 0.0])?;
    let win = [
        [wx, w, sill],
        [wx + ww, w, sill],
        [wx + ww, w, sill + wh],
        [wx, w, sill + wh],
    ];
    b.polygon(&[c[3], c[2], c[6], c[7]], &[&win], [0.0, -1.0, 0.0])?;
    // pillar and bench: sides and top, standing on the floor
    for k in [&pillar, &bench] {
        b.polygon(&[k[4], k[5], k[7], k[6]], &[], [0.0, 0.0, 1.0])?;
        b.polygon(&[k[0], k[1], k[5], k[4]], &[], [0.0, -1.0, 0.0])?;
        b.polygon(&[k[2], k[3], k[7], k[6]], &[], [0.0, 1.0, 0.0])?;
        b.polygon(&[k[0], k[2], k[6], k[4]], &[], [-1.0, 0.0, 0.0])?;
        b.polygon(&[k[1], k[3], k[7], k[5]], &[], [1.0, 0.0, 0.0])?;
    }
    Ok(Raw {
        builder: b,
        params: json!({"size": [l, w, h], "window": [wx, ww, sill, wh],
                       "pillar": [px, py, pw, ph], "bench": [bench_x, bench_y, bench_h]}),
        stations: vec![[0.25 * l, 0.3 * w, 1.5], [0.75 * l, 0.7 * w, 1.65]],
    })
}

/// A sphere of radius 0.45–0.55 m (smooth: no sharp edges).
pub(crate) fn sphere(rng: &mut StdRng) -> Result<Raw, SynthError> {
    let r = u(rng, 0.45, 0.55);
    let nlon = CIRCLE_SEGMENTS;
    let nlat = CIRCLE_SEGMENTS / 2;
    let rings: Vec<Vec<P3>> = (1..nlat)
        .map(|i| {
            let th = PI * i as f64 / nlat as f64;
            (0..nlon)
                .map(|j| {
                    let ph = TAU * j as f64 / nlon as f64;
                    [
                        r * th.sin() * ph.cos(),
                        r * th.sin() * ph.sin(),
                        r * th.cos(),
                    ]
                })
                .collect()
        })
        .collect();
    let north = [0.0, 0.0, r];
    let south = [0.0, 0.0, -r];
    let mut b = MeshBuilder::new("sphere");
    for j in 0..nlon {
        let k = (j + 1) % nlon;
        b.tri(north, rings[0][j], rings[0][k]);
        let last = &rings[nlat - 2];
        b.tri(south, last[k], last[j]);
    }
    for i in 0..nlat - 2 {
        let (a, c) = (&rings[i], &rings[i + 1]);
        for j in 0..nlon {
            let k = (j + 1) % nlon;
            b.quad(a[j], c[j], c[k], a[k]);
        }
    }
    Ok(Raw {
        builder: b,
        params: json!({"radius": r, "segments": [nlon, nlat]}),
        stations: vec![],
    })
}

/// Terrain height: five Gaussian hills, a tilt and three undulations (the
/// judge's recipe), before shifting the minimum to 0.
struct Height {
    hills: Vec<[f64; 4]>,
    tilt: [f64; 2],
    waves: Vec<[f64; 3]>,
}

impl Height {
    fn new(rng: &mut StdRng, lx: f64, ly: f64) -> Height {
        let hills = (0..5)
            .map(|_| {
                let cx = u(rng, 0.0, lx);
                let cy = u(rng, 0.0, ly);
                let s = u(rng, 30.0, 60.0);
                let a = u(rng, -8.0, 12.0);
                [cx, cy, s, a]
            })
            .collect();
        let tilt = [u(rng, -0.04, 0.04), u(rng, -0.04, 0.04)];
        let waves = (0..3)
            .map(|_| {
                let k0 = u(rng, TAU / 80.0, TAU / 40.0);
                let k1 = u(rng, TAU / 80.0, TAU / 40.0);
                [k0, k1, u(rng, 0.0, TAU)]
            })
            .collect();
        Height { hills, tilt, waves }
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        let mut h = self.tilt[0] * x + self.tilt[1] * y;
        for [cx, cy, s, a] in &self.hills {
            h += a * (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp();
        }
        for [k0, k1, ph] in &self.waves {
            h += 0.8 * (k0 * x + k1 * y + ph).sin();
        }
        h
    }
}

/// An axis-aligned building on whole-metre grid lines.
struct Building {
    /// Grid index ranges [i0, i1] × [j0, j1] of the footprint corners.
    i: [usize; 2],
    j: [usize; 2],
    gable: bool,
    height: f64,
    slope_deg: f64,
}

/// A 240 × 200 m height field on a 1 m grid with six box buildings (three
/// gable roofs, three flat) standing on it, like a LiDAR tile. The slab's
/// rim is an open border (one loop).
///
/// Footprints lie on grid lines, so the terrain keeps its own triangles
/// outside them and each wall's bottom edge runs exactly through the terrain
/// vertices along the footprint.
pub(crate) fn terrain(rng: &mut StdRng) -> Result<Raw, SynthError> {
    let (lx, ly) = (240.0, 200.0);
    let (nx, ny) = (241usize, 201usize);
    let height = Height::new(rng, lx, ly);
    let mut z: Vec<f64> = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            z.push(height.at(i as f64, j as f64));
        }
    }
    let zmin = z.iter().copied().fold(f64::INFINITY, f64::min);
    for v in z.iter_mut() {
        *v -= zmin;
    }
    let grid = |i: usize, j: usize| -> P3 { [i as f64, j as f64, z[j * nx + i]] };

    let mut buildings: Vec<Building> = Vec::new();
    for k in 0..6 {
        let gable = k < 3;
        let mut pick = None;
        for _ in 0..500 {
            let bw = 10 + (rng.random::<u32>() % 13) as usize;
            let bd = 8 + (rng.random::<u32>() % 7) as usize;
            let i0 = 25 + (rng.random::<u32>() % (nx as u32 - 50 - bw as u32)) as usize;
            let j0 = 25 + (rng.random::<u32>() % (ny as u32 - 50 - bd as u32)) as usize;
            let clear = buildings.iter().all(|o| {
                i0 + bw + 6 < o.i[0] || o.i[1] + 6 < i0 || j0 + bd + 6 < o.j[0] || o.j[1] + 6 < j0
            });
            if clear {
                pick = Some(([i0, i0 + bw], [j0, j0 + bd]));
                break;
            }
        }
        let Some((i, j)) = pick else { continue };
        buildings.push(Building {
            i,
            j,
            gable,
            height: u(rng, 6.0, 14.0),
            slope_deg: u(rng, 30.0, 42.0),
        });
    }
    let inside = |ci: usize, cj: usize| {
        buildings
            .iter()
            .any(|b| ci >= b.i[0] && ci < b.i[1] && cj >= b.j[0] && cj < b.j[1])
    };

    let mut b = MeshBuilder::new("terrain");
    b.label = CLASS_GROUND;
    for cj in 0..ny - 1 {
        for ci in 0..nx - 1 {
            if inside(ci, cj) {
                continue;
            }
            let (p00, p10, p11, p01) = (
                grid(ci, cj),
                grid(ci + 1, cj),
                grid(ci + 1, cj + 1),
                grid(ci, cj + 1),
            );
            b.tri(p00, p10, p11);
            b.tri(p00, p11, p01);
        }
    }
    b.label = CLASS_BUILDING;
    let mut infos = Vec::new();
    for bl in &buildings {
        let [i0, i1] = bl.i;
        let [j0, j1] = bl.j;
        let mut ground_max = f64::NEG_INFINITY;
        for i in i0..=i1 {
            for j in [j0, j1] {
                ground_max = ground_max.max(grid(i, j)[2]);
            }
        }
        for j in j0..=j1 {
            for i in [i0, i1] {
                ground_max = ground_max.max(grid(i, j)[2]);
            }
        }
        let (x0, x1, y0, y1) = (i0 as f64, i1 as f64, j0 as f64, j1 as f64);
        let eave = ground_max + if bl.gable { 0.7 } else { 1.0 } * bl.height;
        let e00 = [x0, y0, eave];
        let e10 = [x1, y0, eave];
        let e11 = [x1, y1, eave];
        let e01 = [x0, y1, eave];
        // walls: the terrain polyline along the footprint edge, then the top
        let south: Vec<P3> = (i0..=i1).map(|i| grid(i, j0)).collect();
        let north: Vec<P3> = (i0..=i1).map(|i| grid(i, j1)).collect();
        let west: Vec<P3> = (j0..=j1).map(|j| grid(i0, j)).collect();
        let east: Vec<P3> = (j0..=j1).map(|j| grid(i1, j)).collect();
        let wall = |b: &mut MeshBuilder, bottom: &[P3], top: &[P3], n: P3| {
            let mut ring = bottom.to_vec();
            ring.extend(top.iter().rev());
            b.polygon(&ring, &[], n)
        };
        if bl.gable {
            // ridge along x at mid-depth
            let ym = 0.5 * (y0 + y1);
            let ridge = eave + bl.slope_deg.to_radians().tan() * 0.5 * (y1 - y0);
            let (r0, r1) = ([x0, ym, ridge], [x1, ym, ridge]);
            wall(&mut b, &south, &[e00, e10], [0.0, -1.0, 0.0])?;
            wall(&mut b, &north, &[e01, e11], [0.0, 1.0, 0.0])?;
            wall(&mut b, &west, &[e00, r0, e01], [-1.0, 0.0, 0.0])?;
            wall(&mut b, &east, &[e10, r1, e11], [1.0, 0.0, 0.0])?;
            let (dy, dz) = (0.5 * (y1 - y0), ridge - eave);
            b.polygon(&[e00, e10, r1, r0], &[], [0.0, -dz, dy])?;
            b.polygon(&[e01, e11, r1, r0], &[], [0.0, dz, dy])?;
        } else {
            wall(&mut b, &south, &[e00, e10], [0.0, -1.0, 0.0])?;
            wall(&mut b, &north, &[e01, e11], [0.0, 1.0, 0.0])?;
            wall(&mut b, &west, &[e00, e01], [-1.0, 0.0, 0.0])?;
            wall(&mut b, &east, &[e10, e11], [1.0, 0.0, 0.0])?;
            b.polygon(&[e00, e10, e11, e01], &[], [0.0, 0.0, 1.0])?;
        }
        infos.push(json!({"kind": if bl.gable { "gable" } else { "flat" },
                          "footprint": [[x0, y0], [x1, y1]], "eave": eave,
                          "roof_slope_deg": if bl.gable { bl.slope_deg } else { 0.0 }}));
    }
    // three scanner stations 1.8 m above open ground, clear of buildings
    let mut stations = Vec::new();
    for _ in 0..3 {
        let mut s = [lx / 2.0, ly / 2.0];
        for _ in 0..500 {
            s = [u(rng, 40.0, lx - 40.0), u(rng, 40.0, ly - 40.0)];
            let clear = buildings.iter().all(|b| {
                s[0] < b.i[0] as f64 - 6.0
                    || s[0] > b.i[1] as f64 + 6.0
                    || s[1] < b.j[0] as f64 - 6.0
                    || s[1] > b.j[1] as f64 + 6.0
            });
            if clear {
                break;
            }
        }
        stations.push([s[0], s[1], height.at(s[0], s[1]) - zmin + 1.8]);
    }
    Ok(Raw {
        builder: b,
        params: json!({"extent": [lx, ly], "grid": 1.0, "buildings": infos}),
        stations,
    })
}
