//! A sparse uniform grid over 3-D points: integer cell keys and a hash map
//! with a cheap hasher. Used for Poisson-disc downsampling and the
//! moment-accumulation normals, where k-d tree radius queries with hundreds
//! of neighbours per point would dominate the run time.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// Integer cell coordinates.
pub type Cell = [i32; 3];

/// Multiply-xorshift hasher for cell keys. The default SipHash costs more
/// than the arithmetic it guards here; keys are not attacker-controlled in a
/// way that matters (a degenerate input only slows the map down).
#[derive(Default, Clone, Copy)]
pub struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        let mut x = self.0;
        x ^= x >> 33;
        x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
        x ^= x >> 33;
        x
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn write_i32(&mut self, i: i32) {
        self.0 = (self.0.rotate_left(21) ^ (i as u32 as u64)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
    fn write_usize(&mut self, i: usize) {
        self.0 = (self.0.rotate_left(21) ^ i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

/// Hash map keyed by cell.
pub type CellMap<V> = HashMap<Cell, V, BuildHasherDefault<CellHasher>>;

/// A new empty cell map with room for `n` cells.
pub fn cell_map<V>(n: usize) -> CellMap<V> {
    HashMap::with_capacity_and_hasher(n, BuildHasherDefault::default())
}

/// The offset that, added to a local coordinate, puts the boundaries of a
/// grid of cell size `h` at world multiples of `h`, for a local frame whose
/// origin sits at `origin` in the world. Grids whose cells decide something
/// (the point normals, the border test's subsample) use it so a tile and the
/// whole input, each in its own frame, cut the world into the same cells:
/// with cells aligned to the frame instead, where a cell block straddles a
/// crease depended on the frame, and a one-tile run differed from the
/// untiled one by as much as a 2×2 tiling did (project room, 12 draws:
/// Hausdorff 0.0071 against 0.0089). `%` on floats is exact, so UTM-sized
/// origins lose nothing.
pub fn world_phase(origin: [f64; 3], h: f64) -> [f64; 3] {
    origin.map(|o| {
        let r = o.rem_euclid(h);
        // rem_euclid may round up to h itself for a tiny negative remainder.
        if r.is_finite() && r < h {
            r
        } else {
            0.0
        }
    })
}

/// The cell holding `p` for cell size `h`, or `None` if the cell index
/// overflows i32 (a cell size absurdly small for the extent).
#[inline]
pub fn cell_of(p: [f64; 3], h: f64) -> Option<Cell> {
    let mut c = [0i32; 3];
    for i in 0..3 {
        let f = (p[i] / h).floor();
        if !(f > i32::MIN as f64 + 2.0 && f < i32::MAX as f64 - 2.0) {
            return None;
        }
        c[i] = f as i32;
    }
    Some(c)
}

/// The 27 cells of the 3×3×3 block around `c`, in a fixed order.
#[inline]
pub fn block27(c: Cell) -> impl Iterator<Item = Cell> {
    (-1..=1).flat_map(move |dx| {
        (-1..=1).flat_map(move |dy| (-1..=1).map(move |dz| [c[0] + dx, c[1] + dy, c[2] + dz]))
    })
}

/// Morton (Z-order) permutation of the points: cache-friendly traversal
/// order for every per-point pass. Ties are broken by index, so the order is
/// a pure function of the input.
pub fn morton_order(points: &[[f64; 3]]) -> Vec<u32> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for i in 0..3 {
            lo[i] = lo[i].min(p[i]);
            hi[i] = hi[i].max(p[i]);
        }
    }
    let ext = (0..3).map(|i| hi[i] - lo[i]).fold(0.0f64, f64::max);
    let scale = if ext > 0.0 {
        ((1u64 << 21) - 1) as f64 / ext
    } else {
        0.0
    };
    let mut keyed: Vec<(u64, u32)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let q = |a: usize| ((p[a] - lo[a]) * scale) as u64;
            (
                interleave(q(0)) | interleave(q(1)) << 1 | interleave(q(2)) << 2,
                i as u32,
            )
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Spreads the low 21 bits of `x` to every third bit.
fn interleave(mut x: u64) -> u64 {
    x &= 0x1f_ffff;
    x = (x | x << 32) & 0x1f_0000_0000_ffff;
    x = (x | x << 16) & 0x1f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_orders_a_line() {
        let pts: Vec<[f64; 3]> = (0..8).rev().map(|i| [i as f64, 0.0, 0.0]).collect();
        assert_eq!(morton_order(&pts), vec![7, 6, 5, 4, 3, 2, 1, 0]);
        assert_eq!(interleave(0b11), 0b1001);
    }

    #[test]
    fn cells_and_blocks() {
        assert_eq!(cell_of([-0.5, 0.5, 2.0], 1.0), Some([-1, 0, 2]));
        assert_eq!(cell_of([1e300, 0.0, 0.0], 1.0), None);
        assert_eq!(block27([0, 0, 0]).count(), 27);
    }

    #[test]
    fn world_phase_puts_cells_at_world_multiples() {
        let h = 0.1;
        // One world point seen from two frames falls in cells whose world
        // boundaries coincide.
        let world = [500_123.456_7, 5_400_987.654_3, 12.345];
        for origin in [
            [500_000.0, 5_400_000.0, 0.0],
            [500_117.3, 5_400_981.9, -3.7],
        ] {
            let ph = world_phase(origin, h);
            let local = [0, 1, 2].map(|a| world[a] - origin[a]);
            let c = cell_of([0, 1, 2].map(|a| local[a] + ph[a]), h).unwrap();
            let lower = [0, 1, 2].map(|a| origin[a] - ph[a] + c[a] as f64 * h);
            for a in 0..3 {
                let k = lower[a] / h;
                assert!((k - k.round()).abs() < 1e-6, "axis {a}: {k}");
                assert!(lower[a] <= world[a] + 1e-6 && world[a] < lower[a] + h + 1e-6);
            }
        }
        assert_eq!(world_phase([0.0; 3], h), [0.0; 3]);
        assert!(world_phase([-0.25, 0.0, 0.0], h)[0] > 0.0);
    }
}
