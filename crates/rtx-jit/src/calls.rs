//! Host calls that run another compiled program inside the caller's: `call` and
//! `call.indirect` (callables, on a fresh frame with the caller's scope), and `visit` (a
//! selector's child, traversed while its visit program runs).

use super::*;

/// `call`: runs callable `callee` for the lanes in `mask` on a fresh frame, with the
/// caller's scope (callables search what their caller searches) and the arguments' components from `args` in the parameter registers; leaves the result's
/// components in `out`. Returns the lanes that stop: those whose callable raised an
/// exception (the caller's lane takes it) or that are past the recursion limit
/// (STACK_OVERFLOW, as on the interpreter).
pub(crate) extern "C" fn host_callable(
    env: *mut Env,
    callee: u32,
    mask: u32,
    args: *const u32,
    out: *mut u32,
) -> u32 {
    run_callable(env, ProgId::new(callee as usize), mask, args, out)
}

/// `call.indirect`: each lane's program id in the first scratch slab, the arguments after
/// it; `proto` is the prototype. Lanes are grouped by the callable their id names and each
/// group runs as a `call`; an id that names no callable of the prototype's signature is the
/// lane's INVALID_PROGRAM_ID (detail: the id), as on the interpreter.
pub(crate) extern "C" fn host_call_indirect(
    env: *mut Env,
    proto: u32,
    mask: u32,
    args: *const u32,
    out: *mut u32,
) -> u32 {
    use rtx_ir::opcodes::exception_codes as ec;
    // SAFETY: the caller's environment and host context outlive the call.
    let (m, hc) = unsafe {
        let hc = &mut *(*env).host;
        let Some(tc) = hc.trace else {
            return mask;
        };
        (tc.ctx.module(), hc)
    };
    let proto = ProgId::new(proto as usize);
    let mut stopped = 0;
    let mut groups: Vec<(ProgId, u32)> = Vec::new();
    for lane in (0..LANES).filter(|&l| lane_in(mask, l)) {
        // SAFETY: the JIT wrote one slab of ids before the arguments.
        let id = unsafe { *args.add(lane) };
        match m.indirect_target(proto, id) {
            Some(p) => match groups.iter_mut().find(|g| g.0 == p) {
                Some(g) => g.1 |= bit(lane),
                None => groups.push((p, bit(lane))),
            },
            None => {
                hc.faults[lane] = Some((ec::INVALID_PROGRAM_ID, [id, 0, 0]));
                stopped |= bit(lane);
            }
        }
    }
    for (p, lanes) in groups {
        // SAFETY: the arguments start one slab after the ids.
        stopped |= run_callable(env, p, lanes, unsafe { args.add(LANES) }, out);
    }
    stopped
}

/// Runs callable `program` for the lanes in `mask` (see [`host_callable`]).
fn run_callable(env: *mut Env, program: ProgId, mask: u32, args: *const u32, out: *mut u32) -> u32 {
    use rtx_ir::opcodes::exception_codes as ec;
    // SAFETY: the caller's environment and host context outlive the call.
    let caller = unsafe { &mut *env };
    let hc = unsafe { &mut *caller.host };
    let Some(tc) = hc.trace else {
        return mask;
    };
    if caller.depth >= tc.max_depth {
        for lane in (0..LANES).filter(|&l| lane_in(mask, l)) {
            hc.faults[lane] = Some((ec::STACK_OVERFLOW, [0; 3]));
        }
        return mask;
    }
    let (Some(c), Some(bound)) = (
        tc.programs.get(&program),
        tc.bound.get(&(program, hc.scope)),
    ) else {
        // An internal error: it names the call's launch index in lane 0.
        let first = 0;
        record_lane_error(
            tc,
            caller,
            first,
            format!(
                "internal error: the callable @{} was not compiled or bound",
                tc.ctx.module().program(program).name
            ),
        );
        return mask;
    };
    let m = tc.ctx.module();
    let mut frame = take_frame(c.layout.size);
    let base = frame.as_mut_ptr() as *mut u8;
    let params = &m.program(program).params;
    let mut slab = 0usize;
    for p in params {
        for &(off, _) in &c.layout.regs[p.index()] {
            for lane in 0..LANES {
                // SAFETY: the caller wrote one scratch slab per argument component, and the
                // parameter's slab lies inside the callee's frame.
                unsafe {
                    *(base.add(off as usize + 4 * lane) as *mut u32) =
                        *args.add(slab * LANES + lane)
                };
            }
            slab += 1;
        }
    }
    start_lanes(base, &c.layout, mask);
    let ret_words = m
        .program(program)
        .ret
        .and_then(|t| codegen::components(m, t))
        .map_or(0, |v| v.len());
    let mut ret = take_words(ret_words.max(1) * LANES);
    let mut cont = crate::slabs::ContWords::new(c.cont_size);
    let mut chc = HostCx::new(&c.printfs, bound, hc.trace, hc.scope);
    let [dx, dy, dz, _] = caller.launch_dim;
    let mut cenv = Env {
        vars: bound.vars.as_ptr(),
        views: bound.views.as_ptr(),
        depth: caller.depth + 1,
        // Callables read no ray, hit, attribute or transform (the verifier refuses those
        // in them), so those fields stay empty.
        host: (&mut chc as *mut HostCx).cast(),
        cont: cont.as_mut_ptr(),
        counts: caller.counts,
        ret: ret.as_mut_ptr(),
        ..Env::new(caller.launch_index, [dx, dy, dz], caller.fuel)
    };
    // SAFETY: the frame has the callee's layout size, `cenv` matches `codegen::env`.
    unsafe { (c.func)(base, &mut cenv) };
    caller.fuel = cenv.fuel;
    if cenv.status != 0 {
        caller.status = cenv.status;
    }
    let mut stopped = 0;
    for lane in (0..LANES).filter(|&l| lane_in(mask, l)) {
        if let Some(f) = chc.faults[lane] {
            hc.faults[lane] = Some(f);
            stopped |= bit(lane);
            continue;
        }
        for k in 0..ret_words {
            // SAFETY: `out` has a slab per result component after the arguments'.
            unsafe { *out.add(k * LANES + lane) = ret[k * LANES + lane] };
        }
    }
    give_words(ret);
    cont.finish();
    give_frame(frame);
    stopped
}

/// What a running visit program's `visit` calls: `child(visit_env, i)` traverses child `i`
/// of the selector for the lane, with the visit program as the caller of the programs the
/// traversal runs; after a termination further visits do nothing.
pub(crate) struct VisitCx<'v> {
    pub(crate) child: &'v mut dyn FnMut(*mut Env, u32) -> Result<rtx_host::Flow, String>,
    pub(crate) terminated: bool,
    pub(crate) error: Option<String>,
}

/// `visit`: the child index of each lane in `mask` in the first scratch slab. Returns the
/// lanes that must stop: all of them on an error (kept in the `VisitCx`; it stops the
/// query), else none.
pub(crate) extern "C" fn host_visit(
    env: *mut Env,
    _: u32,
    mask: u32,
    args: *const u32,
    _: *mut u32,
) -> u32 {
    // SAFETY: `env` is the visit program's environment; `visit` points at the live VisitCx
    // of the selector hook that runs the program, or is null outside one.
    let Some(vcx) = (unsafe { (*env).visit.as_mut() }) else {
        return mask;
    };
    for lane in 0..LANES {
        if !lane_in(mask, lane) || vcx.terminated {
            continue;
        }
        // SAFETY: the JIT wrote one slab of child indices.
        let i = unsafe { *args.add(lane) };
        match (vcx.child)(env, i) {
            Ok(rtx_host::Flow::Terminate) => vcx.terminated = true,
            Ok(rtx_host::Flow::Continue) => {}
            Err(e) => {
                // The error ends the query, so the lanes stop with it.
                vcx.error.get_or_insert(e);
                return mask;
            }
        }
    }
    0
}
