//! One interface for every executor: the host prepares a launch (specialises the programs,
//! plans and checks it, builds the structures) and an [`Executor`] runs a range of its
//! launch indices. The interpreter (`rtx_interp::Interp`) and the JIT (`rtx_jit::Jit`)
//! implement it; a launch split across threads or machines is a set of ranges.

use crate::context::Context;
use crate::launch::{launch_grid, LaunchStats, MAX_DEPTH};
use crate::plan::{LaunchPlan, Place};
use crate::tiles::TilePos;
use crate::HostError;
use std::time::Instant;

/// A box of launch indices inside a launch's grid: `offset` is its first index, `size` its
/// extent per dimension. Programs see the whole grid (`launch_dim`) and their own index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LaunchRange {
    pub offset: [u32; 3],
    pub size: [u32; 3],
}

impl LaunchRange {
    /// The whole grid.
    pub fn full(grid: [u32; 3]) -> LaunchRange {
        LaunchRange {
            offset: [0; 3],
            size: grid,
        }
    }

    /// How many launch indices the range holds.
    pub fn len(&self) -> u64 {
        self.size.iter().map(|&d| d as u64).product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The launch index of the range's `i`-th index, x varying fastest.
    pub fn index(&self, i: u64) -> [u32; 3] {
        let [sx, sy, _] = self.size.map(|d| d.max(1) as u64);
        [
            self.offset[0] + (i % sx) as u32,
            self.offset[1] + (i / sx % sy) as u32,
            self.offset[2] + (i / (sx * sy)) as u32,
        ]
    }

    /// The launch index of the range's `i`-th index in tile order: each z slice in bands of
    /// `h` rows, each band in tiles of `w` columns left to right, each tile in scanline
    /// order; the tiles cut by the range's edge keep only their indices inside it. So `w * h`
    /// consecutive indices (a lane group) form a `w` x `h` block wherever whole tiles fit.
    /// A bijection onto the range, as [`LaunchRange::index`] is.
    pub fn tiled_index(&self, i: u64, w: u32, h: u32) -> [u32; 3] {
        TilePos::seek(self, i, w, h).index(self)
    }

    /// The tiled indices ([`LaunchRange::tiled_index`]) of the `out.len()` positions from
    /// `first` on, each past the range's end taken as its last: what a lane group asks for
    /// once per group, stepped through the tiles with one set of divisions
    /// ([`TilePos`]).
    pub fn tiled_indices(&self, first: u64, w: u32, h: u32, out: &mut [[u32; 3]]) {
        let total = self.len();
        if total == 0 || out.is_empty() {
            return;
        }
        let last = total - 1;
        let mut p = TilePos::seek(self, first.min(last), w, h);
        for n in 0..out.len() {
            if n > 0 && first + n as u64 > last {
                out[n] = out[n - 1];
                continue;
            }
            if p.whole_tile(out.len() - n) {
                p.fill_tile(self, &mut out[n..]);
                return;
            }
            out[n] = p.index(self);
            p.step();
        }
    }

    /// Checks that the range is non-empty and lies inside `grid`.
    pub fn check(&self, grid: [u32; 3]) -> Result<(), HostError> {
        let inside = (0..3).all(|k| {
            (self.offset[k] as u64 + self.size[k] as u64) <= grid[k] as u64 && self.size[k] > 0
        });
        if inside {
            Ok(())
        } else {
            Err(HostError::new(format!(
                "the launch range at {:?} of size {:?} is empty or outside the grid {grid:?}",
                self.offset, self.size
            )))
        }
    }
}

/// The ranges one run of an executor covers (a shard's tiles; usually a single range),
/// numbered range after range: so that workers take lane groups from all of them with one
/// set-up and no wait between ranges.
#[derive(Clone, Debug)]
pub struct LaunchRanges {
    ranges: Vec<LaunchRange>,
    /// Where each range starts in the numbering.
    starts: Vec<u64>,
    len: u64,
}

impl LaunchRanges {
    pub fn new(ranges: &[LaunchRange]) -> LaunchRanges {
        let mut starts = Vec::with_capacity(ranges.len());
        let mut len = 0;
        for r in ranges {
            starts.push(len);
            len += r.len();
        }
        LaunchRanges {
            ranges: ranges.to_vec(),
            starts,
            len,
        }
    }

    pub fn ranges(&self) -> &[LaunchRange] {
        &self.ranges
    }

    /// How many launch indices the ranges hold.
    pub fn len(&self) -> u64 {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether some range has more than one row (lane groups then take 2D blocks).
    pub fn has_rows(&self) -> bool {
        self.ranges.iter().any(|r| r.size[1] > 1)
    }

    /// The range holding index `i` (below [`LaunchRanges::len`]) and `i` inside it.
    pub(crate) fn locate(&self, i: u64) -> (usize, u64) {
        let r = self.starts.partition_point(|&s| s <= i) - 1;
        (r, i - self.starts[r])
    }

    /// The launch index of the `i`-th index ([`LaunchRange::index`] within its range).
    pub fn index(&self, i: u64) -> [u32; 3] {
        let (r, j) = self.locate(i);
        self.ranges[r].index(j)
    }

    /// [`LaunchRange::tiled_indices`] across the ranges: the `out.len()` indices from
    /// `first` on, in tile order within each range, each past the last taken as the last.
    pub fn tiled_indices(&self, first: u64, w: u32, h: u32, out: &mut [[u32; 3]]) {
        if self.len == 0 || out.is_empty() {
            return;
        }
        let mut n = 0;
        let mut i = first.min(self.len - 1);
        while n < out.len() {
            let (r, j) = self.locate(i);
            let range = &self.ranges[r];
            // This range's share of `out`, or all that is left past the last index.
            let take = if first + (n as u64) < self.len {
                ((range.len() - j) as usize).min(out.len() - n)
            } else {
                out.len() - n
            };
            range.tiled_indices(j, w, h, &mut out[n..n + take]);
            n += take;
            i = (first + n as u64).min(self.len - 1);
        }
    }
}

/// The position of launch index `idx` in launch order over `grid` (x fastest): the order in
/// which errors are reported first, whatever the executor and the range.
pub fn linear_index(idx: [u32; 3], grid: [u32; 3]) -> u64 {
    (idx[2] as u64 * grid[1] as u64 + idx[1] as u64) * grid[0] as u64 + idx[0] as u64
}

/// What an executor's run counted.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunCounts {
    /// Launch indices whose program raised an exception.
    pub exceptions: u64,
    /// Rays traced (every `trace`, all ray types).
    pub rays: u64,
}

/// Runs launch indices of a prepared launch.
pub trait Executor: Sync {
    /// A name for messages: `interpreter`, `JIT`.
    fn name(&self) -> &str;

    /// Runs `ranges` (non-empty, disjoint, inside `grid`) of entry `entry`'s launch over
    /// `grid`. The context has been specialised, `plan` checked and the structures built
    /// ([`Context::launch_on`] does all three), so the context is only read.
    /// `progress(done, total)` is called as work finishes, with `total` the ranges' size. An
    /// error ends the run; the first in launch order is the one reported.
    fn run(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        entry: usize,
        grid: [u32; 3],
        ranges: &LaunchRanges,
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<RunCounts, HostError>;

    /// Runs the bounds program at `place` (of `plan`) for primitives 0..`primitives` of its
    /// geometry: each primitive's box as its last `report_bounds` gave it, if any. An error
    /// is the primitive it stopped at and why.
    fn bounds(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        place: &Place,
        primitives: u32,
    ) -> Result<Vec<ReportedBox>, (u32, String)>;
}

/// A box (lo, hi) a bounds program reported, if it reported one.
pub type ReportedBox = Option<([f32; 3], [f32; 3])>;

impl Context {
    /// Runs the launch of entry `entry` over `dims` (1 to 3 sizes) on `executor`: specialises
    /// the programs ([`Context::specialise`]), plans and checks the launch, builds what is
    /// dirty, then runs `range` (the whole grid when `None`).
    pub fn launch_on(
        &mut self,
        executor: &dyn Executor,
        entry: usize,
        dims: &[u32],
        range: Option<LaunchRange>,
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<LaunchStats, HostError> {
        let grid = launch_grid(dims)?;
        let range = range.unwrap_or(LaunchRange::full(grid));
        self.launch_ranges_on(executor, entry, dims, &[range], progress)
    }

    /// [`Context::launch_on`] for several disjoint ranges of one launch (a shard's tiles),
    /// run as one: `progress` counts across them all.
    pub fn launch_ranges_on(
        &mut self,
        executor: &dyn Executor,
        entry: usize,
        dims: &[u32],
        ranges: &[LaunchRange],
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<LaunchStats, HostError> {
        if entry >= self.entries.len() {
            return Err(HostError::new(format!(
                "entry point {entry} does not exist ({} entries)",
                self.entries.len()
            )));
        }
        if self.config.interp.max_depth > MAX_DEPTH {
            return Err(HostError::new(format!(
                "the recursion limit {} is above the maximum of {MAX_DEPTH}",
                self.config.interp.max_depth
            )));
        }
        let grid = launch_grid(dims)?;
        for r in ranges {
            r.check(grid)?;
        }
        self.specialise()?;
        let plan = self.plan(Some(entry))?;
        let builds = self.build_on(Some(executor), Some(&plan))?;
        let start = Instant::now();
        let ranges = LaunchRanges::new(ranges);
        let counts = if ranges.ranges().is_empty() {
            RunCounts::default()
        } else {
            executor.run(self, &plan, entry, grid, &ranges, progress)?
        };
        Ok(LaunchStats {
            indices: ranges.len(),
            exceptions: counts.exceptions,
            rays: counts.rays,
            time: start.elapsed(),
            builds,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::{LaunchRange, LaunchRanges};

    /// A set of ranges is numbered range after range, each in its own order; a lane
    /// group's window may straddle ranges and run past the end.
    #[test]
    fn a_set_of_ranges_is_numbered_range_after_range() {
        let a = LaunchRange {
            offset: [0, 0, 0],
            size: [5, 3, 1],
        };
        let b = LaunchRange {
            offset: [5, 0, 0],
            size: [3, 2, 1],
        };
        let c = LaunchRange {
            offset: [0, 3, 0],
            size: [1, 1, 1],
        };
        let set = LaunchRanges::new(&[a, b, c]);
        assert_eq!(set.len(), 22);
        let want: Vec<[u32; 3]> = (0..a.len())
            .map(|i| a.tiled_index(i, 4, 2))
            .chain((0..b.len()).map(|i| b.tiled_index(i, 4, 2)))
            .chain([[0, 3, 0]])
            .collect();
        let plain: Vec<[u32; 3]> = [a, b, c]
            .iter()
            .flat_map(|r| (0..r.len()).map(move |j| r.index(j)))
            .collect();
        for (i, p) in plain.iter().enumerate() {
            assert_eq!(set.index(i as u64), *p, "{i}");
        }
        // Every window of every width, straddling ranges and past the end.
        for width in 1..=9 {
            for first in 0..set.len() + 2 {
                let mut out = vec![[9; 3]; width];
                set.tiled_indices(first, 4, 2, &mut out);
                for (n, got) in out.iter().enumerate() {
                    let i = (first + n as u64).min(set.len() - 1) as usize;
                    assert_eq!(*got, want[i], "first {first}, width {width}, lane {n}");
                }
            }
        }
        assert!(set.has_rows());
        assert!(LaunchRanges::new(&[]).is_empty());
    }

    /// Tile order visits every index of the range once, and whole tiles are blocks.
    #[test]
    fn tile_order_is_a_bijection_whose_whole_tiles_are_blocks() {
        for (size, offset) in [
            ([5, 3, 1], [0, 0, 0]),
            ([8, 4, 1], [2, 1, 0]),
            ([7, 5, 2], [1, 0, 3]),
            ([1, 9, 1], [0, 0, 0]),
            ([13, 1, 1], [0, 0, 0]),
            ([64, 48, 1], [0, 0, 0]),
        ] {
            let r = LaunchRange { offset, size };
            let mut seen = std::collections::HashSet::new();
            for i in 0..r.len() {
                let t = r.tiled_index(i, 4, 2);
                assert!(
                    (0..3).all(|k| t[k] >= offset[k] && t[k] < offset[k] + size[k]),
                    "{size:?} {i}: {t:?} is outside the range"
                );
                assert!(seen.insert(t), "{size:?} {i}: {t:?} twice");
            }
            assert_eq!(seen.len() as u64, r.len());
            // Where 4x2 tiles fit, each group of eight is one.
            if size[0] % 4 == 0 && size[1] % 2 == 0 {
                for g in 0..r.len() / 8 {
                    let t: Vec<[u32; 3]> = (0..8).map(|l| r.tiled_index(8 * g + l, 4, 2)).collect();
                    let (x0, y0) = (t[0][0], t[0][1]);
                    for (l, p) in t.iter().enumerate() {
                        assert_eq!(
                            (p[0], p[1]),
                            (x0 + l as u32 % 4, y0 + l as u32 / 4),
                            "{size:?} group {g}"
                        );
                    }
                }
            }
        }
        // Stepping through a group gives what `tiled_index` gives each of its indices (whole
        // tiles from their first index take a shorter path).
        for (size, offset) in [
            ([5, 3, 1], [0, 0, 0]),
            ([8, 4, 3], [2, 1, 0]),
            ([7, 5, 2], [1, 0, 3]),
            ([13, 1, 1], [2, 0, 0]),
        ] {
            let r = LaunchRange { offset, size };
            for (w, h) in [(4, 2), (1, 1), (3, 4), (8, 1)] {
                for first in 0..r.len() + 3 {
                    let mut out = [[0; 3]; 8];
                    r.tiled_indices(first, w, h, &mut out);
                    for (n, o) in out.iter().enumerate() {
                        let i = (first + n as u64).min(r.len() - 1);
                        assert_eq!(*o, r.tiled_index(i, w, h), "{size:?} {w}x{h} {first}+{n}");
                    }
                }
            }
        }
        // Tiles of 1x1 are the scanline order.
        let r = LaunchRange::full([6, 4, 2]);
        assert!((0..r.len()).all(|i| r.tiled_index(i, 1, 1) == r.index(i)));
    }
}
