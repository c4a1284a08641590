//! The interpreter over `rtx-host`: [`Interp`], the reference executor of a launch, and the
//! [`Host`] it runs against, which resolves reads through the host's launch plan, owns
//! nothing, and traverses with the host's walk. [`Launch`] gives `Context` the plain
//! `launch` calls that run on it.

use crate::{Candidate, FixedHit, Host, Interpreter, LaunchOutcome, Traversal};
use rayon::prelude::*;
use rtx_core::{Flow, Ray, Scope, Transform, Trap, Value};
use rtx_host::{
    linear_index, Binding, Buffer, Context, Executor, HostError, InstanceHandle, LaunchPlan,
    LaunchRanges, LaunchStats, Place, ReportedBox, RunCounts, Visitor, WalkCx,
};
use rtx_ir::{BufferId, ProgId, ScopeSet, TextureId, VarId};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

/// The scene as the interpreter sees it: reads through the plan, traversal through the
/// host's walk.
pub struct SceneHost<'a> {
    ctx: &'a Context,
    plan: &'a LaunchPlan,
    walk: WalkCx<'a>,
    /// Rays traced (every `trace`).
    pub rays: AtomicU64,
}

impl<'a> SceneHost<'a> {
    pub fn new(ctx: &'a Context, plan: &'a LaunchPlan) -> SceneHost<'a> {
        SceneHost {
            ctx,
            plan,
            walk: WalkCx::new(ctx),
            rays: AtomicU64::new(0),
        }
    }

    fn buffer_of(&self, program: ProgId, scope: &Scope, buf: BufferId) -> Result<&Buffer, String> {
        let place = Place {
            program,
            scope: *scope,
        };
        let name = &self.ctx.module().buffers[buf.index()].name;
        match self.plan.buffer(&place, buf) {
            Some(h) => Ok(self.ctx.buffer(h)),
            None => Err(format!(
                "`{name}` is not bound to a buffer in any scope this program searches"
            )),
        }
    }
}

impl Host for SceneHost<'_> {
    fn variable(&self, program: ProgId, scope: &Scope, var: VarId) -> Result<Value, String> {
        self.variable_in(program, scope, var, ScopeSet::ALL)
    }
    fn variable_in(
        &self,
        program: ProgId,
        scope: &Scope,
        var: VarId,
        scopes: ScopeSet,
    ) -> Result<Value, String> {
        let name = &self.ctx.module().variables[var.index()].name;
        let place = Place {
            program,
            scope: *scope,
        };
        match self.plan.variable(&place, var, scopes) {
            Some((Binding::Value(v), _)) => Ok(v.clone()),
            Some(_) => Err(format!(
                "`{name}` is bound to a buffer or texture, not a value"
            )),
            None if scopes == ScopeSet::ALL => Err(format!(
                "`{name}` is not set in any scope this program searches"
            )),
            None => Err(format!(
                "`{name}` is not set in the scopes {} (ld.scoped)",
                scopes.name()
            )),
        }
    }
    fn buffer_size(
        &self,
        program: ProgId,
        scope: &Scope,
        buf: BufferId,
    ) -> Result<[u32; 3], String> {
        Ok(self.buffer_of(program, scope, buf)?.size())
    }
    fn buffer_load(
        &self,
        program: ProgId,
        scope: &Scope,
        buf: BufferId,
        index: [u32; 3],
    ) -> Result<Value, String> {
        let b = self.buffer_of(program, scope, buf)?;
        let off = b.offset(index).ok_or("index out of range")?;
        Ok(b.load(off, &self.ctx.module().structs))
    }
    fn buffer_update(
        &self,
        program: ProgId,
        scope: &Scope,
        buf: BufferId,
        index: [u32; 3],
        f: &mut dyn FnMut(&Value) -> Value,
    ) -> Result<Value, String> {
        let b = self.buffer_of(program, scope, buf)?;
        let off = b.offset(index).ok_or("index out of range")?;
        Ok(b.update(off, &self.ctx.module().structs, f))
    }
    fn texture(
        &self,
        program: ProgId,
        scope: &Scope,
        tex: TextureId,
        coord: [f32; 3],
    ) -> Result<Value, String> {
        let place = Place {
            program,
            scope: *scope,
        };
        let name = &self.ctx.module().textures[tex.index()].name;
        match self.plan.texture(&place, tex) {
            Some(h) => {
                let s = self.ctx.texture(h);
                Ok(rtx_host::buffer::sample(
                    s,
                    self.ctx.buffer(s.buffer),
                    coord,
                ))
            }
            None => Err(format!(
                "`{name}` is not bound to a texture in any scope this program searches"
            )),
        }
    }
    fn traverse(&self, node: u32, ray: &Ray, tr: &mut Traversal) -> Result<Flow, Trap> {
        self.rays.fetch_add(1, Ordering::Relaxed);
        self.walk.walk(&mut InterpVisitor { tr }, node, ray)
    }
    fn miss_program(&self, ray_type: u32) -> Option<ProgId> {
        self.ctx.miss_program(ray_type)
    }
    fn print(&self, line: &str) {
        match &self.ctx.config.print {
            Some(f) => f(line),
            None => println!("{line}"),
        }
    }
}

/// The interpreter's visitor of the host's walk: candidates run their intersection
/// programs, built-in triangle hits go through the report protocol, selectors run their
/// visit programs.
struct InterpVisitor<'t, 'a> {
    tr: &'t mut Traversal<'a>,
}

impl Visitor for InterpVisitor<'_, '_> {
    fn tmax(&self) -> f64 {
        self.tr.tmax()
    }
    fn triangle(
        &mut self,
        hit: FixedHit,
        _: InstanceHandle,
        _: [f32; 2],
    ) -> Result<(Flow, bool), Trap> {
        self.tr.fixed_function_hit(hit)
    }
    fn programmable(&mut self, c: Candidate, _: &str) -> Result<Flow, Trap> {
        self.tr.candidate(c)
    }
    fn selector(
        &mut self,
        visit: ProgId,
        scope: Scope,
        xf: Option<Transform>,
        _children: usize,
        child: &mut dyn FnMut(&mut dyn Visitor, u32) -> Result<Flow, Trap>,
    ) -> Result<Flow, Trap> {
        self.tr.visit(visit, scope, xf, &mut |sub, i| {
            child(&mut InterpVisitor { tr: sub }, i)
        })
    }
}

/// The launches that run on the interpreter, as methods of `Context`.
pub trait Launch {
    /// [`Context::launch_on`] the interpreter over the whole grid.
    fn launch(&mut self, entry: usize, dims: &[u32]) -> Result<LaunchStats, HostError>;
    /// As [`Launch::launch`], calling `progress(done, total)` as tiles finish.
    fn launch_with_progress(
        &mut self,
        entry: usize,
        dims: &[u32],
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<LaunchStats, HostError>;
}

impl Launch for Context {
    fn launch(&mut self, entry: usize, dims: &[u32]) -> Result<LaunchStats, HostError> {
        self.launch_on(&Interp, entry, dims, None, &|_, _| {})
    }
    fn launch_with_progress(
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
        ranges: &LaunchRanges,
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<RunCounts, HostError> {
        let e = ctx.entries()[entry];
        let host = SceneHost::new(ctx, plan);
        let interp = Interpreter::new(ctx.verified(), ctx.config.interp.clone());
        let [tw, th] = ctx.config.tile.map(|t| t.max(1));
        // Tiles of every range, each with the range's end.
        let mut tiles = Vec::new();
        for r in ranges.ranges() {
            let (o, s) = (r.offset, r.size);
            let end = [o[0] + s[0], o[1] + s[1]];
            for z in o[2]..o[2] + s[2] {
                for y in (o[1]..end[1]).step_by(th as usize) {
                    for x in (o[0]..end[0]).step_by(tw as usize) {
                        tiles.push(([x, y, z], end));
                    }
                }
            }
        }
        let total = ranges.len();
        let done = AtomicU64::new(0);
        let exceptions = AtomicU64::new(0);
        let abort = AtomicBool::new(false);
        // The first error in launch order, so that the message is the same on every run.
        let first_error: Mutex<Option<(u64, [u32; 3], Trap)>> = Mutex::new(None);
        let run_tile = |(t, end): &([u32; 3], [u32; 2])| {
            if abort.load(Ordering::Relaxed) {
                return;
            }
            let mut n = 0u64;
            for y in t[1]..(t[1] + th).min(end[1]) {
                for x in t[0]..(t[0] + tw).min(end[0]) {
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
        let host = SceneHost::new(ctx, plan);
        let interp = Interpreter::new(ctx.verified(), ctx.config.interp.clone());
        (0..primitives)
            .map(|p| {
                interp
                    .bounds(&host, place.program, &place.scope, p)
                    .map_err(|t| (p, t.to_string()))
            })
            .collect()
    }
}
