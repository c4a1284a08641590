//! The JIT as an executor: compiling a plan's programs, binding, and running a launch
//! range in lane groups (or through the scheduler), with the support check `rtxc` uses.

use super::*;

/// Launches entry `entry` of `ctx` over `dims` with its programs compiled (see
/// [`launch_with`]); nothing is kept for the next launch.
pub fn launch(
    ctx: &mut Context,
    entry: usize,
    dims: &[u32],
) -> Result<(LaunchStats, JitReport), JitError> {
    launch_with(ctx, entry, dims, &Cache::new())
}

/// The programs of `plan`, each once, the ray generation program first: the JIT compiles
/// every one (bounds programs run when a structure is built, exception programs after the
/// launch).
pub(crate) fn programs_of(plan: &LaunchPlan) -> Vec<ProgId> {
    plan.programs()
}

/// Launches entry `entry` of `ctx` over `dims` with its programs compiled, taking them from
/// `cache` when they are there. Bindings are checked first, as for an interpreted launch.
/// `trace` runs in recursive mode: the host traverses each lane's ray, running compiled any
/// hit and intersection programs, and calls the compiled closest hit or miss program for
/// each group of lanes that reached the same object (no continuations or state scheduler
/// yet). After the launch, the compiled exception program runs for the launch indices that
/// raised an exception. Returns the launch's statistics and the time spent compiling.
pub fn launch_with(
    ctx: &mut Context,
    entry: usize,
    dims: &[u32],
    cache: &Cache,
) -> Result<(LaunchStats, JitReport), JitError> {
    launch_opts(ctx, entry, dims, cache, &LaunchOptions::default())
}

/// [`launch_with`] with the schedule chosen: the recursive mode (the default) or the state
/// scheduler over the programs' continuation form.
pub fn launch_opts(
    ctx: &mut Context,
    entry: usize,
    dims: &[u32],
    cache: &Cache,
    opts: &LaunchOptions,
) -> Result<(LaunchStats, JitReport), JitError> {
    let jit = Jit::new(cache, *opts);
    let stats = ctx.launch_on(&jit, entry, dims, None, &|_, _| {})?;
    let report = jit.reports().pop().unwrap_or_default();
    Ok((stats, report))
}

/// The JIT as an [`Executor`]: compiles the programs of the plan (or takes them from its
/// cache), binds every place, and runs the range in lane groups. Each run's [`JitReport`]
/// is kept ([`Jit::reports`]).
pub struct Jit<'c> {
    pub cache: &'c Cache,
    pub options: LaunchOptions,
    reports: Mutex<Vec<JitReport>>,
}

impl<'c> Jit<'c> {
    pub fn new(cache: &'c Cache, options: LaunchOptions) -> Jit<'c> {
        Jit {
            cache,
            options,
            reports: Mutex::new(Vec::new()),
        }
    }

    /// The report of every run so far, in order.
    pub fn reports(&self) -> Vec<JitReport> {
        self.reports
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

impl Executor for Jit<'_> {
    fn name(&self) -> &str {
        "JIT"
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
        let (counts, report) = run_jit(ctx, plan, entry, grid, ranges, self, progress)
            .map_err(|e| HostError::new(e.0))?;
        self.reports
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(report);
        Ok(counts)
    }

    fn bounds(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        place: &Place,
        primitives: u32,
    ) -> Result<Vec<rtx_host::ReportedBox>, (u32, String)> {
        run_bounds(ctx, plan, place, primitives, self.cache).map_err(|(p, e)| (p, e.0))
    }
}

/// Runs the compiled bounds program at `place` over primitives 0..`n` in lane groups: each
/// lane's `report_bounds` leaves its box in `env.ret` (six slabs and a flag).
fn run_bounds(
    ctx: &Context,
    plan: &LaunchPlan,
    place: &Place,
    n: u32,
    cache: &Cache,
) -> Result<Vec<rtx_host::ReportedBox>, (u32, JitError)> {
    let at0 = |e: JitError| (0, e);
    let v = ctx.verified();
    let fp = fingerprint(v);
    let no_transforms = !plan.facts.has_transforms;
    let mut programs = rustc_hash::FxHashMap::default();
    for p in programs_of(plan) {
        programs.insert(
            p,
            cache.get_for(v, fp, p, no_transforms, false).map_err(at0)?,
        );
    }
    let Some(compiled) = programs.get(&place.program).cloned() else {
        return Err(at0(JitError(format!(
            "internal error: the bounds program @{} is not in the launch plan",
            ctx.module().program(place.program).name
        ))));
    };
    let bound = bind_all(ctx, plan, &compiled, &programs);
    // A bounds program cannot trace; the query is there for the context's shape.
    let no_query = |_: rtx_host::NodeHandle,
                    _: &rtx_host::Ray,
                    _: bool,
                    _: Option<&mut dyn rtx_host::QueryHooks>|
     -> Result<Option<rtx_host::QueryHit>, HostError> {
        Err(HostError::new("a bounds program cannot trace"))
    };
    let no_packet =
        |_: rtx_host::NodeHandle,
         _: &[rtx_host::Ray],
         _: bool,
         _: Option<&mut [Option<rtx_host::Transform>; rtx_host::PACKET]>| None;
    let no_rounds = |_: rtx_host::NodeHandle,
                     _: &[rtx_host::Ray],
                     _: &mut dyn rtx_host::RoundHooks,
                     _: &mut [Option<rtx_host::QueryHit>],
                     _: Option<&mut [Option<rtx_host::Transform>]>| false;
    let start = Instant::now();
    let tc = TraceCx {
        ctx,
        query: &no_query,
        packet: &no_packet,
        rounds: &no_rounds,
        programs,
        max_depth: ctx.config.interp.max_depth,
        attr_total: compiled.attr_total,
        triangle_slabs: TriangleSlabs::new(ctx.module(), &compiled.attr_slabs),
        constant_any_hit: Default::default(),
        occlusion: Vec::new(),
        triangle_only: plan.facts.triangle_only,
        has_transforms: plan.facts.has_transforms,
        hit_transforms: false,
        has_selectors: plan.facts.has_selectors,
        filter_needed: Vec::new(),
        bound: &bound,
        records: crate::records::Records::none(),
        error: Mutex::new(None),
        deadline: ctx
            .config
            .interp
            .time_limit
            .and_then(|l| Some((start.checked_add(l)?, l))),
        counts: Mutex::new(CallCounts::default()),
        identity: xform_slabs(&[None; LANES]),
    };
    let Some(bound) = tc.bound.get(&(place.program, place.scope)) else {
        return Err(at0(JitError(
            "internal error: the bounds program's place is not bound".into(),
        )));
    };
    let mut out = Vec::with_capacity(n as usize);
    let index = [0u32; 3 * LANES];
    for first in (0..n).step_by(LANES) {
        let mut frame = vec![0u128; (compiled.layout.size as usize).div_ceil(16)];
        let base = frame.as_mut_ptr() as *mut u8;
        let mut prim = [0u32; LANES];
        for (lane, p) in prim.iter_mut().enumerate() {
            *p = first + lane as u32;
        }
        start_lanes(base, &compiled.layout, first_lanes((n - first) as u64));
        let mut ret = [0u32; 7 * LANES];
        let mut counts = CallCounts::default();
        let mut hc = HostCx::new(&compiled.printfs, bound, Some(&tc), place.scope);
        let mut env = Env {
            vars: bound.vars.as_ptr(),
            views: bound.views.as_ptr(),
            host: (&mut hc as *mut HostCx).cast(),
            // Bounds programs may not use `xform`, so `xforms` stays null.
            prim: prim.as_ptr(),
            counts: &mut counts,
            ret: ret.as_mut_ptr(),
            ..Env::new(index.as_ptr(), [0; 3], ctx.config.interp.fuel)
        };
        // SAFETY: the frame has the layout's size, `env` matches `codegen::env`.
        unsafe { (compiled.func)(base, &mut env) };
        if env.status != 0 {
            return Err((
                first,
                JitError(stopped(&tc, env.status, "a bounds program")),
            ));
        }
        if let Some((_, e)) = tc.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            return Err((first, JitError(e)));
        }
        for lane in 0..LANES {
            let p = first + lane as u32;
            if p >= n {
                break;
            }
            if let Some((code, detail)) = hc.faults[lane] {
                let trap = rtx_core::Trap::Exception { code, detail };
                return Err((p, JitError(trap.to_string())));
            }
            let w = |k: usize| f32::from_bits(ret[k * LANES + lane]);
            out.push(
                (ret[6 * LANES + lane] != 0).then(|| ([w(0), w(1), w(2)], [w(3), w(4), w(5)])),
            );
        }
    }
    Ok(out)
}

pub(crate) fn run_jit(
    ctx: &Context,
    plan: &LaunchPlan,
    entry: usize,
    dim: [u32; 3],
    ranges: &LaunchRanges,
    jit: &Jit,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(RunCounts, JitReport), JitError> {
    let (cache, opts) = (jit.cache, &jit.options);
    let e = ctx.entries()[entry];
    let summary = plan.facts.clone();
    let no_transforms = !summary.has_transforms;
    let start_compile = Instant::now();
    let scheduled = opts.schedule != Schedule::Recursive;
    let (verified, fp) = if scheduled {
        cache.continuation_form(ctx.verified())?
    } else {
        let v = ctx.verified().clone();
        let fp = fingerprint(&v);
        (v, fp)
    };
    let mut programs = rustc_hash::FxHashMap::default();
    for p in programs_of(plan) {
        programs.insert(
            p,
            // Callables run to completion inside their caller's host call, so a `trace` in
            // one is recursive under every schedule.
            cache.get_for(
                &verified,
                fp,
                p,
                no_transforms,
                scheduled && ctx.module().program(p).kind != ProgramKind::Callable,
            )?,
        );
    }
    let raygen = programs[&e.raygen].clone();
    let ray_types = ctx.ray_type_count();
    let compile_time = start_compile.elapsed();
    let ctx_ref: &Context = ctx;
    // Read guards on every buffer bound under a `read` declaration and under no
    // declaration that writes, held for the launch (declared first, so that they outlive
    // the bindings that borrow them). A buffer also bound for writing is mapped by each
    // access instead: a guard held for the launch would stall its stores.
    let mut guards: Vec<(*const Buffer, std::sync::RwLockReadGuard<'_, Vec<u8>>)> = Vec::new();
    let bound_ctx = bind_all(ctx_ref, plan, &raygen, &programs);
    let m = ctx_ref.module();
    // Whether every binding of the launch that binds buffer `p` does so under an access
    // that `ok` accepts (and, with `sampled`, whether a texture may read it too).
    let bound_only = |p: *const Buffer, ok: &dyn Fn(rtx_ir::Access) -> bool, sampled: bool| {
        bound_ctx.values().all(|o| {
            o.buffers
                .iter()
                .enumerate()
                .all(|(j, x)| x.is_none_or(|x| !std::ptr::eq(x, p) || ok(m.buffers[j].access)))
                && (sampled
                    || o.textures
                        .iter()
                        .flatten()
                        .all(|(_, t)| !std::ptr::eq(*t, p)))
        })
    };
    for b in bound_ctx.values() {
        for (i, buf) in b.buffers.iter().enumerate() {
            if let Some(buf) = buf {
                let p = *buf as *const Buffer;
                if m.buffers[i].access == rtx_ir::Access::Read
                    && !guards.iter().any(|g| g.0 == p)
                    && bound_only(p, &|a| !a.can_write(), true)
                {
                    guards.push((p, buf.map()));
                }
            }
        }
    }
    // Write guards on every buffer that each binding declares `write` and no texture
    // samples: nothing reads it during the launch, so stores need no lock per lane group.
    let mut written: Vec<(*const Buffer, std::sync::RwLockWriteGuard<'_, Vec<u8>>)> = Vec::new();
    for b in bound_ctx.values() {
        for (i, buf) in b.buffers.iter().enumerate() {
            let Some(buf) = buf else { continue };
            let p = *buf as *const Buffer;
            if m.buffers[i].access == rtx_ir::Access::Write
                && b.packed[i].is_none()
                && !written.iter().any(|g| g.0 == p)
                && bound_only(p, &|a| a == rtx_ir::Access::Write, false)
            {
                written.push((p, buf.map_mut()));
            }
        }
    }
    let written_views: Vec<(*const Buffer, WriteView)> = written
        .iter_mut()
        .filter(|g| (g.1.as_ptr() as usize).is_multiple_of(4))
        .map(|g| {
            (
                g.0,
                WriteView {
                    ptr: g.1.as_mut_ptr(),
                    len: g.1.len(),
                },
            )
        })
        .collect();
    let mut bound: rustc_hash::FxHashMap<ChainKey, Bound<'_>> = bound_ctx;
    for b in bound.values_mut() {
        b.read = b
            .buffers
            .iter()
            .map(|buf| {
                let p = (*buf)? as *const Buffer;
                guards.iter().find(|g| g.0 == p).map(|g| g.1.as_slice())
            })
            .collect();
        b.written = b
            .buffers
            .iter()
            .map(|buf| {
                let p = (*buf)? as *const Buffer;
                written_views.iter().find(|g| g.0 == p).map(|g| g.1)
            })
            .collect();
        // A buffer is mapped for the launch for reading or for writing, never both, so one
        // view serves its loads or its stores.
        b.views = (0..b.buffers.len())
            .map(|i| {
                let mapped = match (b.read[i], b.written[i]) {
                    (Some(d), _) => Some((d.as_ptr(), d.len())),
                    (None, Some(w)) => Some((w.ptr as *const u8, w.len)),
                    _ => None,
                };
                match (b.buffers[i], mapped, &b.packed[i]) {
                    (Some(buf), Some((ptr, bytes)), None)
                        if buf.dimensions() <= 2 && buf.element_size() > 0 =>
                    {
                        let [w, h, _] = buf.size();
                        let elements = (bytes / buf.element_size()) as u64;
                        let stride = buf.element_size() as u32;
                        if buf.dimensions() == 1 {
                            // Never past the mapped contents, whatever the size says.
                            let w = w.min(elements.min(u32::MAX as u64) as u32);
                            BufView::new(ptr, [w, 1], stride)
                        } else if w as u64 * h as u64 <= elements.min(u32::MAX as u64) {
                            // Every element in range has a 32-bit index `x + y * w`.
                            BufView::new(ptr, [w, h], stride)
                        } else {
                            BufView::NONE
                        }
                    }
                    _ => BufView::NONE,
                }
            })
            .collect();
    }
    let constant_any_hit = programs
        .keys()
        .filter_map(|&p| {
            let m = verified.module();
            codegen::constant_any_hit(m, m.program(p)).map(|w| (p, w))
        })
        .collect();
    let occlusion = (0..ray_types)
        .map(|rt| occlusion_words(ctx_ref, &summary, &constant_any_hit, rt))
        .collect();
    let launch_start = Instant::now();
    let hit_transforms = summary.has_transforms && programs.values().any(|c| c.reads_xform);
    let result = ctx_ref.with_queries(|query, packet, rounds| {
        let tc = TraceCx {
            ctx: ctx_ref,
            query,
            packet,
            rounds,
            programs,
            max_depth: ctx_ref.config.interp.max_depth,
            attr_total: raygen.attr_total,
            triangle_slabs: TriangleSlabs::new(ctx_ref.module(), &raygen.attr_slabs),
            constant_any_hit,
            occlusion,
            triangle_only: summary.triangle_only,
            has_transforms: summary.has_transforms,
            hit_transforms,
            has_selectors: summary.has_selectors,
            filter_needed: (0..ray_types)
                .map(|rt| {
                    summary.any_hit_ray_types.contains(&rt) || materials_may_be_missing(ctx_ref)
                })
                .collect(),
            bound: &bound,
            records: crate::records::Records::new(ctx_ref, ray_types, &bound),
            error: Mutex::new(None),
            deadline: ctx_ref
                .config
                .interp
                .time_limit
                .and_then(|l| Some((launch_start.checked_add(l)?, l))),
            counts: Mutex::new(CallCounts::default()),
            identity: xform_slabs(&[None; LANES]),
        };
        let (f, t, mut st) = match opts.schedule {
            Schedule::Recursive => {
                let (f, t, groups, lanes) =
                    run_groups(ctx_ref, &raygen, e.raygen, &tc, dim, ranges, progress)?;
                let n = *tc.counts.lock().unwrap_or_else(|p| p.into_inner());
                let st = SchedStats {
                    steps: groups + n.hit_calls,
                    active_lanes: lanes + n.hit_lanes,
                    ..Default::default()
                };
                (f, t, st)
            }
            s => sched::run(ctx_ref, e.raygen, &tc, dim, ranges, s, progress)?,
        };
        if let (Some(exc), true) = (e.exception, ctx_ref.config.interp.exceptions) {
            run_exception_groups(ctx_ref, &tc, exc, &f, dim)?;
        }
        let n = *tc.counts.lock().unwrap_or_else(|p| p.into_inner());
        st.traversal_calls = n.traversal_calls;
        st.packet_traversals = n.packets;
        Ok::<_, JitError>((f, t, n.rays, st))
    });
    let (faults, _time, rays, sched) = result?;
    Ok((
        RunCounts {
            exceptions: faults.len() as u64,
            rays,
        },
        JitReport {
            compile: compile_time,
            sched,
        },
    ))
}

/// Runs the compiled exception program for the launch indices that raised an exception,
/// in groups of `LANES` in launch order, each lane with its code and detail. An exception
/// raised by the exception program itself ends the launch, naming the first such index, as
/// on the interpreter.
fn run_exception_groups(
    ctx: &Context,
    tc: &TraceCx,
    exc: ProgId,
    faults: &Faults,
    dim: [u32; 3],
) -> Result<(), JitError> {
    let Some(compiled) = tc.programs.get(&exc) else {
        return Err(JitError(format!(
            "internal error: the exception program @{} was not compiled",
            ctx.module().program(exc).name
        )));
    };
    let Some(bound) = tc.bound.get(&(exc, rtx_core::Scope::default())) else {
        return Err(JitError(
            "internal error: the exception program is not bound".into(),
        ));
    };
    let all = LaunchRange::full(dim);
    let fuel = ctx.config.interp.fuel;
    let run = |group: &[(u64, u32, [u32; 3])]| -> Result<(), JitError> {
        let mut frame = vec![0u128; (compiled.layout.size as usize).div_ceil(16)];
        let base = frame.as_mut_ptr() as *mut u8;
        let mut index = [0u32; 3 * LANES];
        let mut words = [0u32; 4 * LANES];
        for (lane, &(linear, code, detail)) in group.iter().enumerate() {
            let idx = all.index(linear);
            for k in 0..3 {
                index[k * LANES + lane] = idx[k];
                words[(k + 1) * LANES + lane] = detail[k];
            }
            words[lane] = code;
        }
        start_lanes(base, &compiled.layout, first_lanes(group.len() as u64));
        let mut counts = CallCounts::default();
        let mut hc = HostCx::new(
            &compiled.printfs,
            bound,
            Some(tc),
            rtx_core::Scope::default(),
        );
        let mut env = Env {
            vars: bound.vars.as_ptr(),
            views: bound.views.as_ptr(),
            host: (&mut hc as *mut HostCx).cast(),
            xforms: tc.identity.as_ptr(),
            counts: &mut counts,
            exception: words.as_ptr(),
            ..Env::new(index.as_ptr(), dim, fuel)
        };
        // SAFETY: the frame has the layout's size, `env` matches `codegen::env`.
        unsafe { (compiled.func)(base, &mut env) };
        counts.merge_into(&tc.counts);
        if env.status != 0 {
            return Err(JitError(stopped(tc, env.status, "the exception program")));
        }
        if let Some((_, e)) = tc.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            return Err(JitError(e));
        }
        if let Some((lane, Some((code, detail)))) =
            hc.faults.iter().enumerate().find(|(_, f)| f.is_some())
        {
            let [x, y, z] = all.index(group[lane].0);
            let trap = rtx_core::Trap::Exception {
                code: *code,
                detail: *detail,
            };
            return Err(JitError(format!("launch index ({x}, {y}, {z}): {trap}")));
        }
        Ok(())
    };
    // Groups in launch order, so that the first failing index is the one reported.
    faults.chunks(LANES).try_for_each(run)
}

pub(crate) fn run_groups<'a>(
    ctx: &'a Context,
    compiled: &Compiled,
    raygen: ProgId,
    tc: &'a TraceCx<'a>,
    dim: [u32; 3],
    ranges: &LaunchRanges,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(Faults, Duration, u64, u64), JitError> {
    let start = Instant::now();
    let Some(bound) = tc.bound.get(&(raygen, rtx_core::Scope::default())) else {
        return Err(JitError(
            "internal error: the ray generation program is not bound".into(),
        ));
    };
    let total = ranges.len();
    let done = std::sync::atomic::AtomicU64::new(0);
    let groups = total.div_ceil(LANES as u64);
    let fuel = ctx.config.interp.fuel;
    let faults: Mutex<Faults> = Mutex::new(Vec::new());
    // The status of the first group that stopped early (out of fuel, time limit), or 0.
    let starved = std::sync::atomic::AtomicU32::new(0);
    let words = (compiled.layout.size as usize).div_ceil(16);
    // Ray generation has no transform above it.
    let identity = xform_slabs(&[None; LANES]);
    // A lane group of a launch with two or more dimensions takes a 4x2 block of launch
    // indices rather than eight of a row: its rays (a packet) lie closer together.
    const _: () = assert!(LANES == 8);
    let tile = if ranges.has_rows() { [4, 2] } else { [1, 1] };
    let run_group = |g: u64, w: &mut Worker| {
        let frame = &mut w.frame;
        // The launch fails at the first group out of fuel, as the interpreter stops at the
        // first index out of fuel: the other groups would only run their fuel out too.
        if starved.load(std::sync::atomic::Ordering::Relaxed) != 0 {
            return;
        }
        // The frame is reused unchanged (see `trace::take_frame`).
        let mut cont = crate::slabs::ContWords::new(compiled.cont_size);
        let base = frame.as_mut_ptr() as *mut u8;
        let mut index = [0u32; 3 * LANES];
        let mut tiled = [[0u32; 3]; LANES];
        w.tiles.fill(g * LANES as u64, &mut tiled);
        for (lane, &idx) in tiled.iter().enumerate() {
            for (k, c) in idx.iter().enumerate() {
                index[k * LANES + lane] = *c;
            }
        }
        start_lanes(
            base,
            &compiled.layout,
            first_lanes(total - g * LANES as u64),
        );
        let mut hc = HostCx::new(
            &compiled.printfs,
            bound,
            Some(tc),
            rtx_core::Scope::default(),
        );
        let mut env = Env {
            vars: bound.vars.as_ptr(),
            views: bound.views.as_ptr(),
            host: (&mut hc as *mut HostCx).cast(),
            xforms: identity.as_ptr(),
            cont: cont.as_mut_ptr(),
            counts: &mut w.counts,
            ..Env::new(index.as_ptr(), dim, fuel)
        };
        // SAFETY: the frame has the layout's size, `env` matches `codegen::env`.
        unsafe { (compiled.func)(base, &mut env) };
        if env.status != 0 {
            starved.store(env.status, std::sync::atomic::Ordering::Relaxed);
        }
        cont.finish();
        if hc.faults.iter().any(|f| f.is_some()) {
            let mut f = faults.lock().unwrap_or_else(|p| p.into_inner());
            for (lane, fault) in hc.faults.iter().enumerate() {
                if let Some((code, detail)) = fault {
                    f.push((rtx_host::linear_index(tiled[lane], dim), *code, *detail));
                }
            }
        }
        w.groups += 1;
        if w.groups == Worker::FLUSH {
            w.flush();
        }
    };
    // The context's pool: its workers have large stacks for `trace` recursion.
    ctx.in_pool(|| {
        (0..groups).into_par_iter().for_each_init(
            || Worker {
                frame: vec![0u128; words],
                tiles: rtx_host::TileCursor::new(ranges, tile[0], tile[1]),
                counts: CallCounts::default(),
                groups: 0,
                shared: &tc.counts,
                done: &done,
                total,
                progress,
            },
            |w, g| run_group(g, w),
        )
    })?;
    if let Some((_, e)) = tc.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
        return Err(JitError(e));
    }
    let status = starved.into_inner();
    if status != 0 {
        return Err(JitError(stopped(tc, status, "a lane group")));
    }
    let mut faults = faults.into_inner().unwrap_or_else(|p| p.into_inner());
    faults.sort();
    // Every launch index ran in one lane of one group.
    Ok((faults, start.elapsed(), groups, total))
}

/// What one of the pool's workers keeps across the lane groups it runs: its frame, and the
/// counters and progress it reports every `FLUSH` groups and when it is done, so that the
/// threads do not meet on a shared lock or counter after every group.
struct Worker<'a> {
    frame: Vec<u128>,
    /// Where its last lane group's tile ended (`rtx_host::TileCursor`).
    tiles: rtx_host::TileCursor<'a>,
    counts: CallCounts,
    /// Groups run since the last report.
    groups: u64,
    shared: &'a Mutex<CallCounts>,
    done: &'a std::sync::atomic::AtomicU64,
    total: u64,
    progress: &'a (dyn Fn(u64, u64) + Sync),
}

impl Worker<'_> {
    const FLUSH: u64 = 64;

    fn flush(&mut self) {
        if self.groups == 0 {
            return;
        }
        self.counts.merge_into(self.shared);
        self.counts = CallCounts::default();
        let d = self
            .done
            .fetch_add(self.groups, std::sync::atomic::Ordering::Relaxed)
            + self.groups;
        self.groups = 0;
        (self.progress)((d * LANES as u64).min(self.total), self.total);
    }
}

impl Drop for Worker<'_> {
    fn drop(&mut self) {
        self.flush();
    }
}

/// Whether some instance's mesh names a material slot the instance lacks (then every
/// candidate is checked, as the interpreter reports MATERIAL_INDEX_OUT_OF_RANGE for any
/// candidate, not only the closest).
/// The payload words of ray type `rt` when its traces are occlusion tests: the scene has
/// triangles only and no selector, every material an instance uses has the same constant
/// any hit program for `rt` (stores of constants, then `terminate_ray`) and no closest hit
/// program, and no material slot is missing. Then a trace's only effect is those stores if
/// anything lies in [tmin, tmax], which the host's any-hit query answers without hooks; the
/// hit it reports runs nothing (no closest hit program), so which one it is does not matter.
pub(crate) fn occlusion_words(
    ctx: &Context,
    facts: &rtx_host::SceneFacts,
    constant: &rustc_hash::FxHashMap<ProgId, Vec<(usize, u32)>>,
    rt: u32,
) -> Option<Vec<(usize, u32)>> {
    if !facts.triangle_only || facts.has_selectors || materials_may_be_missing(ctx) {
        return None;
    }
    let mut words: Option<&Vec<(usize, u32)>> = None;
    for i in 0..ctx.instance_count() {
        for m in &ctx.instance(rtx_host::InstanceHandle(i as u32)).materials {
            let (ch, ah) = ctx.material(*m).hit_programs(rt);
            let w = constant.get(&ah?)?;
            if ch.is_some() || words.is_some_and(|x| x != w) {
                return None;
            }
            words = Some(w);
        }
    }
    words.cloned()
}

pub(crate) fn materials_may_be_missing(ctx: &Context) -> bool {
    (0..ctx.instance_count()).any(|i| {
        let inst = ctx.instance(rtx_host::InstanceHandle(i as u32));
        let slots = match &ctx.geometry(inst.geometry).kind {
            rtx_host::GeometryKind::Triangles(m) => m
                .material_indices
                .as_ref()
                .and_then(|mi| mi.iter().max().copied())
                .unwrap_or(0),
            _ => 0,
        };
        slots as usize >= inst.materials.len()
    })
}

/// Whether the JIT can run entry `entry` of this scene: its node graph and geometry are of
/// the kinds it handles and every program it would call compiles. The error says why not.
pub fn supports(ctx: &Context, entry: usize) -> Result<(), JitError> {
    supports_with(ctx, entry, &Cache::new())
}

/// [`supports`], keeping what it compiled in `cache` for the launches that follow.
pub fn supports_with(ctx: &Context, entry: usize, cache: &Cache) -> Result<(), JitError> {
    let plan = ctx.plan(Some(entry))?;
    let summary = &plan.facts;
    let v = ctx.verified();
    let fp = fingerprint(v);
    for p in programs_of(&plan) {
        cache.get(v, fp, p, !summary.has_transforms)?;
    }
    Ok(())
}
