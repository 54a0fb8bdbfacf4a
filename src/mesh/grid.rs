//! A uniform hash grid of ids for the mesher's moving sets (front vertices,
//! recent faces, constraint edges). A k-d tree does not fit: these sets
//! change after every triangle.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use super::vec3::V3;

/// Multiply-xor hasher for the packed cell key; SipHash costs more than the
/// geometry it guards here, and the keys are not attacker-controlled.
#[derive(Default)]
pub struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(5) ^ b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0 ^ x).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 ^= self.0 >> 29;
    }
    fn write_u32(&mut self, x: u32) {
        self.write_u64(x as u64);
    }
}

pub type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<CellHasher>>;

/// Packs a pair of ids into one key (the maps keyed by edges use it).
#[inline]
pub fn key(a: u32, b: u32) -> u64 {
    ((a as u64) << 32) | b as u64
}

pub struct Grid {
    inv: f64,
    cells: FastMap<u64, Vec<u32>>,
}

impl Grid {
    pub fn new(cell: f64) -> Grid {
        Grid {
            inv: 1.0 / cell,
            cells: FastMap::default(),
        }
    }

    #[inline]
    fn coord(&self, x: f64) -> i64 {
        (x * self.inv).floor() as i64
    }

    #[inline]
    fn pack(i: i64, j: i64, k: i64) -> u64 {
        // 21 bits per axis is ±1 M cells: a tile never spans more.
        let m = (1u64 << 21) - 1;
        ((i as u64) & m) | (((j as u64) & m) << 21) | (((k as u64) & m) << 42)
    }

    fn cell_of(&self, p: V3) -> u64 {
        Grid::pack(self.coord(p[0]), self.coord(p[1]), self.coord(p[2]))
    }

    pub fn insert(&mut self, id: u32, p: V3) {
        let c = self.cell_of(p);
        self.cells.entry(c).or_default().push(id);
    }

    pub fn remove(&mut self, id: u32, p: V3) {
        let c = self.cell_of(p);
        if let Some(v) = self.cells.get_mut(&c) {
            if let Some(i) = v.iter().position(|&x| x == id) {
                v.swap_remove(i);
            }
        }
    }

    /// Calls `f` for every id stored in a cell overlapping the cube of
    /// half-width `r` around `p` (a superset of the ball; callers filter).
    pub fn for_each(&self, p: V3, r: f64, mut f: impl FnMut(u32)) {
        let lo = [
            self.coord(p[0] - r),
            self.coord(p[1] - r),
            self.coord(p[2] - r),
        ];
        let hi = [
            self.coord(p[0] + r),
            self.coord(p[1] + r),
            self.coord(p[2] + r),
        ];
        for i in lo[0]..=hi[0] {
            for j in lo[1]..=hi[1] {
                for k in lo[2]..=hi[2] {
                    if let Some(v) = self.cells.get(&Grid::pack(i, j, k)) {
                        for &id in v {
                            f(id);
                        }
                    }
                }
            }
        }
    }
}
