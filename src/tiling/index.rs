//! Point-to-tile lookup: which tile's core holds a point, and which other
//! tiles' halos hold it.
//!
//! Built from the tiles' core boxes alone (the manifest is the source of
//! truth, the index is derived), as a binary split tree: any plan this
//! module makes is a guillotine partition (kd refinement or a regular grid),
//! so the boxes can always be separated by an axis-parallel line that cuts
//! no box. Lookups walk that tree: `p[axis] < at` goes left, else right, so
//! core boxes are half-open `[min, max)` and the outermost tiles also take
//! points on (or beyond) the global maximum edge. Halo membership is the
//! closed XY halo box, exactly as recorded in the manifest.

use super::manifest::TileRecord;
use super::TilingError;

#[derive(Clone, Debug)]
enum Node {
    Leaf(u32),
    Split {
        axis: usize,
        at: f64,
        left: usize,
        right: usize,
    },
}

/// Lookup of tiles by XY position.
#[derive(Clone, Debug)]
pub struct TileIndex {
    nodes: Vec<Node>,
    /// Halo boxes by tile id: [xmin, xmax, ymin, ymax].
    halo: Vec<[f64; 4]>,
    /// Largest halo width beyond a core edge (for pruning the walk).
    reach: f64,
}

impl TileIndex {
    /// Builds the index; tile ids must be 0..n in order.
    pub fn new(tiles: &[TileRecord]) -> Result<TileIndex, TilingError> {
        let bad = |message: String| TilingError::Manifest {
            path: super::layout::MANIFEST.into(),
            message,
        };
        if tiles.is_empty() {
            return Err(bad("the plan has no tiles".into()));
        }
        for (k, t) in tiles.iter().enumerate() {
            if t.id as usize != k {
                return Err(bad(format!("tile at position {k} has id {}", t.id)));
            }
        }
        let mut reach: f64 = 0.0;
        for t in tiles {
            for a in 0..2 {
                reach = reach
                    .max(t.core.min[a] - t.halo.min[a])
                    .max(t.halo.max[a] - t.core.max[a]);
            }
        }
        let mut idx = TileIndex {
            nodes: Vec::with_capacity(2 * tiles.len()),
            halo: tiles
                .iter()
                .map(|t| [t.halo.min[0], t.halo.max[0], t.halo.min[1], t.halo.max[1]])
                .collect(),
            reach,
        };
        let ids: Vec<u32> = (0..tiles.len() as u32).collect();
        idx.build(tiles, ids).map_err(bad)?;
        Ok(idx)
    }

    /// Adds the subtree for `ids`, returns its node index.
    fn build(&mut self, tiles: &[TileRecord], ids: Vec<u32>) -> Result<usize, String> {
        if ids.len() == 1 {
            self.nodes.push(Node::Leaf(ids[0]));
            return Ok(self.nodes.len() - 1);
        }
        // Find the separating line closest to the middle of the list.
        let mut best: Option<(usize, f64, usize)> = None; // axis, at, imbalance
        for axis in 0..2 {
            let mut cands: Vec<f64> = ids
                .iter()
                .map(|&i| tiles[i as usize].core.min[axis])
                .collect();
            cands.sort_by(f64::total_cmp);
            cands.dedup();
            let lo = cands[0];
            for &at in cands.iter().filter(|&&c| c > lo) {
                let mut left = 0usize;
                let mut ok = true;
                for &i in &ids {
                    let c = &tiles[i as usize].core;
                    if c.max[axis] <= at {
                        left += 1;
                    } else if c.min[axis] < at {
                        ok = false;
                        break;
                    }
                }
                if ok {
                    let imb = left.abs_diff(ids.len() - left);
                    if best.is_none_or(|b| imb < b.2) {
                        best = Some((axis, at, imb));
                    }
                }
            }
        }
        let Some((axis, at, _)) = best else {
            return Err(format!(
                "tiles {:?} are not a guillotine partition",
                &ids[..ids.len().min(8)]
            ));
        };
        let (l, r): (Vec<u32>, Vec<u32>) = ids
            .into_iter()
            .partition(|&i| tiles[i as usize].core.max[axis] <= at);
        let me = self.nodes.len();
        self.nodes.push(Node::Leaf(u32::MAX));
        let left = self.build(tiles, l)?;
        let right = self.build(tiles, r)?;
        self.nodes[me] = Node::Split {
            axis,
            at,
            left,
            right,
        };
        Ok(me)
    }

    /// The tile whose core holds (x, y). Every point has exactly one.
    pub fn core_tile(&self, x: f64, y: f64) -> u32 {
        let p = [x, y];
        let mut n = 0;
        loop {
            match self.nodes[n] {
                Node::Leaf(id) => return id,
                Node::Split {
                    axis,
                    at,
                    left,
                    right,
                } => n = if p[axis] < at { left } else { right },
            }
        }
    }

    /// Appends to `out` every tile other than `core` whose closed halo box
    /// holds (x, y), in ascending id order.
    pub fn halo_tiles(&self, x: f64, y: f64, core: u32, out: &mut Vec<u32>) {
        let start = out.len();
        self.halo_walk(0, [x, y], core, out);
        out[start..].sort_unstable();
    }

    fn halo_walk(&self, n: usize, p: [f64; 2], core: u32, out: &mut Vec<u32>) {
        match self.nodes[n] {
            Node::Leaf(id) => {
                let h = &self.halo[id as usize];
                if id != core && p[0] >= h[0] && p[0] <= h[1] && p[1] >= h[2] && p[1] <= h[3] {
                    out.push(id);
                }
            }
            Node::Split {
                axis,
                at,
                left,
                right,
            } => {
                // Tiles left of the line end at or before `at`, so their
                // halos end at or before `at + reach`.
                if p[axis] <= at + self.reach {
                    self.halo_walk(left, p, core, out);
                }
                if p[axis] >= at - self.reach {
                    self.halo_walk(right, p, core, out);
                }
            }
        }
    }
}
