//! One interface for every executor: the host prepares a launch (specialises the programs,
//! plans and checks it, builds the structures) and an [`Executor`] runs a range of its
//! launch indices. The interpreter ([`Interp`]) and the JIT implement it; a launch split
//! across threads or machines is a set of ranges.

use crate::context::Context;
use crate::launch::{launch_grid, LaunchStats, MAX_DEPTH};
use crate::plan::{LaunchPlan, Place};
use crate::traverse::SceneHost;
use crate::HostError;
use rayon::prelude::*;
use rtx_core::Trap;
use rtx_interp::{Interpreter, LaunchOutcome};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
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

    /// Runs `range` of entry `entry`'s launch over `grid`. The context has been specialised,
    /// `plan` checked and the structures built ([`Context::launch_on`] does all three), so
    /// the context is only read. `progress(done, total)` is called as work finishes, with
    /// `total` the range's size. An error ends the run; the first in launch order is the one
    /// reported.
    fn run(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        entry: usize,
        grid: [u32; 3],
        range: LaunchRange,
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
        let range = range.unwrap_or(LaunchRange::full(grid));
        range.check(grid)?;
        self.specialise()?;
        let plan = self.plan(Some(entry))?;
        let builds = self.build_on(executor, Some(&plan))?;
        let start = Instant::now();
        let counts = executor.run(self, &plan, entry, grid, range, progress)?;
        Ok(LaunchStats {
            indices: range.len(),
            exceptions: counts.exceptions,
            rays: counts.rays,
            time: start.elapsed(),
            builds,
        })
    }

    /// [`Context::launch_on`] the interpreter over the whole grid.
    pub fn launch(&mut self, entry: usize, dims: &[u32]) -> Result<LaunchStats, HostError> {
        self.launch_on(&Interp, entry, dims, None, &|_, _| {})
    }

    /// As [`Context::launch`], calling `progress(done, total)` as tiles finish.
    pub fn launch_with_progress(
        &mut self,
        entry: usize,
        dims: &[u32],
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<LaunchStats, HostError> {
        self.launch_on(&Interp, entry, dims, None, progress)
    }
}

/// The reference interpreter as an executor: one launch index at a time, in parallel tiles
/// of `LaunchConfig::tile` indices.
pub struct Interp;

impl Executor for Interp {
    fn name(&self) -> &str {
        "interpreter"
    }

    fn run(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        entry: usize,
        grid: [u32; 3],
        range: LaunchRange,
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<RunCounts, HostError> {
        let e = ctx.entries[entry];
        let host = SceneHost::new(ctx, &plan.tables);
        let module = ctx.module.clone();
        let interp = Interpreter::new(&module, ctx.config.interp.clone());
        let [tw, th] = ctx.config.tile.map(|t| t.max(1));
        let (o, s) = (range.offset, range.size);
        let mut tiles = Vec::new();
        for z in o[2]..o[2] + s[2] {
            for y in (o[1]..o[1] + s[1]).step_by(th as usize) {
                for x in (o[0]..o[0] + s[0]).step_by(tw as usize) {
                    tiles.push([x, y, z]);
                }
            }
        }
        let total = range.len();
        let done = AtomicU64::new(0);
        let exceptions = AtomicU64::new(0);
        let abort = AtomicBool::new(false);
        // The first error in launch order, so that the message is the same on every run.
        let first_error: Mutex<Option<(u64, [u32; 3], Trap)>> = Mutex::new(None);
        let run_tile = |t: &[u32; 3]| {
            if abort.load(Ordering::Relaxed) {
                return;
            }
            let mut n = 0u64;
            for y in t[1]..(t[1] + th).min(o[1] + s[1]) {
                for x in t[0]..(t[0] + tw).min(o[0] + s[0]) {
                    let idx = [x, y, t[2]];
                    n += 1;
                    match interp.launch_index(&host, e.raygen, e.exception, idx, grid) {
                        Ok(LaunchOutcome::Completed) => {}
                        Ok(LaunchOutcome::Exception { .. }) => {
                            exceptions.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(trap) => {
                            let linear = linear_index(idx, grid);
                            let mut fe = first_error.lock().unwrap_or_else(|p| p.into_inner());
                            if fe.as_ref().is_none_or(|(i, _, _)| linear < *i) {
                                *fe = Some((linear, idx, trap));
                            }
                            abort.store(true, Ordering::Relaxed);
                            return;
                        }
                    }
                }
            }
            let d = done.fetch_add(n, Ordering::Relaxed) + n;
            progress(d, total);
        };
        ctx.in_pool(|| tiles.par_iter().for_each(run_tile))?;
        if let Some((_, [x, y, z], trap)) =
            first_error.into_inner().unwrap_or_else(|p| p.into_inner())
        {
            return Err(HostError::new(format!(
                "launch index ({x}, {y}, {z}): {trap}"
            )));
        }
        Ok(RunCounts {
            exceptions: exceptions.into_inner(),
            rays: host.rays.load(Ordering::Relaxed),
        })
    }

    fn bounds(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        place: &Place,
        primitives: u32,
    ) -> Result<Vec<ReportedBox>, (u32, String)> {
        let host = SceneHost::new(ctx, &plan.tables);
        let interp = Interpreter::new(&ctx.module, ctx.config.interp.clone());
        (0..primitives)
            .map(|p| {
                interp
                    .bounds(&host, place.program, &place.scope, p)
                    .map_err(|t| (p, t.to_string()))
            })
            .collect()
    }
}
