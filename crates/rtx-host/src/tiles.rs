//! Tile order ([`LaunchRange::tiled_index`]) stepped rather than computed: a position in a
//! range's tiles found once with divisions ([`TilePos::seek`]) moves on index by index or
//! tile by tile, and a worker that takes lane groups one after another keeps its position
//! from group to group ([`TileCursor`]).

use crate::executor::{LaunchRange, LaunchRanges};

/// Where an index lies in a range's tile order: slice `z`, band of rows, tile of the band
/// (`wt` x `hb`, clipped at the range's edge), and (`kx`, `ky`) inside the tile.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TilePos {
    w: u64,
    h: u64,
    sx: u64,
    sy: u64,
    z: u64,
    band: u64,
    hb: u64,
    tile: u64,
    wt: u64,
    kx: u64,
    ky: u64,
}

impl TilePos {
    /// The position of the range's `i`-th index (below its length) in tiles of `w` x `h`.
    pub(crate) fn seek(r: &LaunchRange, i: u64, w: u32, h: u32) -> TilePos {
        let [sx, sy, _] = r.size.map(|d| d.max(1) as u64);
        let (w, h) = (w.max(1) as u64, h.max(1) as u64);
        let (z, rest) = (i / (sx * sy), i % (sx * sy));
        let band = rest / (sx * h);
        let hb = h.min(sy - band * h);
        let j = rest % (sx * h);
        let tile = j / (w * hb);
        let wt = w.min(sx - tile * w);
        let k = j % (w * hb);
        TilePos {
            w,
            h,
            sx,
            sy,
            z,
            band,
            hb,
            tile,
            wt,
            kx: k % wt,
            ky: k / wt,
        }
    }

    /// The launch index at this position.
    #[inline]
    pub(crate) fn index(&self, r: &LaunchRange) -> [u32; 3] {
        [
            r.offset[0] + (self.tile * self.w + self.kx) as u32,
            r.offset[1] + (self.band * self.h + self.ky) as u32,
            r.offset[2] + self.z as u32,
        ]
    }

    /// On to the next index (past the range's last, the position means nothing).
    #[inline]
    pub(crate) fn step(&mut self) {
        self.kx += 1;
        if self.kx == self.wt {
            self.kx = 0;
            self.ky += 1;
            if self.ky == self.hb {
                self.ky = 0;
                self.next_tile();
            }
        }
    }

    #[inline]
    fn next_tile(&mut self) {
        self.tile += 1;
        if self.tile * self.w >= self.sx {
            self.tile = 0;
            self.band += 1;
            if self.band * self.h >= self.sy {
                self.band = 0;
                self.z += 1;
            }
            self.hb = self.h.min(self.sy - self.band * self.h);
        }
        self.wt = self.w.min(self.sx - self.tile * self.w);
    }

    /// Whether the next `n` indices are exactly this tile, from its first index (a tile lies
    /// inside its range, so they all exist).
    #[inline]
    pub(crate) fn whole_tile(&self, n: usize) -> bool {
        self.kx == 0 && self.ky == 0 && self.wt * self.hb == n as u64
    }

    /// The indices of this tile ([`TilePos::whole_tile`] of `out.len()`), row by row, and on
    /// to the next tile.
    #[inline]
    pub(crate) fn fill_tile(&mut self, r: &LaunchRange, out: &mut [[u32; 3]]) {
        let [x, y, z] = self.index(r);
        for (row, o) in out.chunks_exact_mut(self.wt as usize).enumerate() {
            for (kx, o) in o.iter_mut().enumerate() {
                *o = [x + kx as u32, y + row as u32, z];
            }
        }
        self.next_tile();
    }
}

/// [`LaunchRanges::tiled_indices`] for a worker that takes lane groups mostly one after
/// another (as a parallel loop's worker does its share of a range): a group that starts
/// where the last one ended, inside the same range, steps on from where that one stopped
/// instead of locating its first index with divisions. It gives what `tiled_indices` gives
/// for every `first`, in any order.
#[derive(Clone, Debug)]
pub struct TileCursor<'r> {
    ranges: &'r LaunchRanges,
    w: u32,
    h: u32,
    /// Where the last group ended, when inside a range (`u64::MAX` otherwise): the index's
    /// number, its range, how many of the range's indices are left from it, and its
    /// position. Kept in place, not moved in and out, as it is read on every group.
    at: u64,
    range: usize,
    left: u64,
    pos: TilePos,
}

impl<'r> TileCursor<'r> {
    /// A cursor over `ranges` in tiles of `w` x `h`.
    pub fn new(ranges: &'r LaunchRanges, w: u32, h: u32) -> TileCursor<'r> {
        let empty = LaunchRange {
            offset: [0; 3],
            size: [1; 3],
        };
        TileCursor {
            ranges,
            w,
            h,
            at: u64::MAX,
            range: 0,
            left: 0,
            pos: TilePos::seek(&empty, 0, w, h),
        }
    }

    /// `ranges.tiled_indices(first, w, h, out)`.
    #[inline]
    pub fn fill(&mut self, first: u64, out: &mut [[u32; 3]]) {
        let n = out.len() as u64;
        if self.at == first && n <= self.left {
            let range = &self.ranges.ranges()[self.range];
            let p = &mut self.pos;
            if p.whole_tile(out.len()) {
                p.fill_tile(range, out);
            } else {
                for o in out.iter_mut() {
                    *o = p.index(range);
                    p.step();
                }
            }
            self.left -= n;
            self.at = if self.left > 0 { first + n } else { u64::MAX };
            return;
        }
        self.seek(first, out);
    }

    /// [`TileCursor::fill`] of a group that does not go on from the last one: kept out of
    /// line, so that the one that does takes no frame for it.
    #[inline(never)]
    fn seek(&mut self, first: u64, out: &mut [[u32; 3]]) {
        let n = out.len() as u64;
        self.ranges.tiled_indices(first, self.w, self.h, out);
        let at = first + n;
        self.at = u64::MAX;
        if at < self.ranges.len() {
            let (r, j) = self.ranges.locate(at);
            let range = &self.ranges.ranges()[r];
            self.pos = TilePos::seek(range, j, self.w, self.h);
            (self.at, self.range, self.left) = (at, r, range.len() - j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cursor gives what `tiled_indices` gives, for groups in order, out of order,
    /// straddling ranges and past the end, with tiles whole, clipped and of one index.
    #[test]
    fn a_cursor_gives_what_tiled_indices_gives_in_any_order() {
        let ranges = LaunchRanges::new(&[
            LaunchRange {
                offset: [1, 2, 0],
                size: [9, 5, 2],
            },
            LaunchRange {
                offset: [0, 0, 0],
                size: [8, 4, 1],
            },
            LaunchRange {
                offset: [3, 0, 1],
                size: [1, 3, 1],
            },
        ]);
        let len = ranges.len();
        for (w, h) in [(4, 2), (1, 1), (3, 4), (8, 1)] {
            for width in [1usize, 3, 8] {
                // In order, then every other group, then backwards, then one group twice.
                let step = width as u64;
                let mut firsts: Vec<u64> = (0..len.div_ceil(step) + 1).map(|g| g * step).collect();
                firsts.extend((0..len / step).step_by(2).map(|g| g * step));
                firsts.extend((0..len / step).rev().map(|g| g * step + 1));
                firsts.extend([5, 5, 5 + step, len - 1, len + 4]);
                let mut cursor = TileCursor::new(&ranges, w, h);
                for &first in &firsts {
                    let mut want = vec![[0; 3]; width];
                    let mut got = vec![[7; 3]; width];
                    ranges.tiled_indices(first, w, h, &mut want);
                    cursor.fill(first, &mut got);
                    assert_eq!(got, want, "{w}x{h}, {width} from {first}");
                }
            }
        }
    }
}
