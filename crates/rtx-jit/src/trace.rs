//! `trace` in recursive mode: how compiled programs are called (on the slabs of
//! `slabs.rs`), and the host side of a lane group's `trace`: its rays go to the host's
//! traversal (as a packet, in lockstep or lane by lane, running the programs of `hooks.rs`
//! for their candidates), then closest hit and miss programs run for the lanes that reached
//! the same object.

use super::*;

/// How a program is called: which lanes, with what ray, hit and attributes.
pub(crate) struct Call<'c> {
    pub(crate) program: ProgId,
    /// The instance and material or geometry the program runs with.
    pub(crate) with: rtx_core::Scope,
    pub(crate) mask: u32,
    pub(crate) lanes: CallLanes<'c>,
    /// What `xform` applies in each lane.
    pub(crate) transforms: &'c [Option<rtx_host::Transform>; LANES],
    pub(crate) payload: *mut u8,
    pub(crate) ray_type: u32,
    pub(crate) decision: *mut u32,
    pub(crate) isect: *mut IsectCx,
    /// Visit programs: what `visit` calls.
    pub(crate) visit: *mut VisitCx<'static>,
}

/// The rays, hits and attributes of a call's lanes.
pub(crate) enum CallLanes<'c> {
    /// To gather for the call ([`LaneSlabs::gather`]).
    Each {
        rays: &'c [Option<rtx_host::Ray>; LANES],
        hits: &'c [Option<rtx_host::QueryHit>; LANES],
        /// The tmax each lane's program sees.
        tmax: &'c [f64; LANES],
        /// Programmable hits' attribute slabs, a column per lane; triangle hits' attributes
        /// are computed.
        attrs: Option<&'c [u32]>,
    },
    /// Gathered once for every lane of a `trace` (its groups' lanes are disjoint), with the
    /// f64 words if any group's program reads them.
    Gathered(&'c LaneSlabs),
}

/// Runs a compiled program for the lanes of `call`, on a fresh frame. Returns the lanes'
/// exceptions.
pub(crate) fn call_program<'a>(
    tc: &'a TraceCx<'a>,
    hc: &HostCx<'a>,
    caller: &mut Env,
    call: &Call,
) -> Result<LaneFaults, String> {
    let (callee, bound) = resolve(tc, call.program, call.with)?;
    call_resolved(tc, hc, caller, call, callee, bound)
}

/// Records the lanes' exceptions of a call (`f`) in the caller's `faults`; returns their
/// lanes.
pub(crate) fn adopt_faults(faults: &mut LaneFaults, f: &LaneFaults) -> u32 {
    let mut lanes = 0;
    for (lane, x) in f.iter().enumerate() {
        if let Some(x) = x {
            faults[lane] = Some(*x);
            lanes |= bit(lane);
        }
    }
    lanes
}

/// The compiled code of `program` and its bindings in scope `with`.
pub(crate) fn resolve<'t>(
    tc: &'t TraceCx<'t>,
    program: ProgId,
    with: rtx_core::Scope,
) -> Result<(&'t Compiled, &'t Bound<'t>), String> {
    match tc.bound.get(&(program, with)) {
        Some(bound) => Ok((&bound.callee, bound)),
        None if !tc.programs.contains_key(&program) => {
            Err(format!("program {} was not compiled", program.0))
        }
        None => Err(format!(
            "internal error: @{} has no bindings with {:?}",
            tc.ctx.module().program(program).name,
            with
        )),
    }
}

/// [`call_program`] with the callee and its bindings resolved ([`resolve`]).
pub(crate) fn call_resolved<'a>(
    tc: &'a TraceCx<'a>,
    hc: &HostCx<'a>,
    caller: &mut Env,
    call: &Call,
    callee: &'a Compiled,
    bound: &'a Bound<'a>,
) -> Result<LaneFaults, String> {
    // Intersection programs write attributes (`st.attr`): their slabs are gathered here.
    let (mut owned, given) = match call.lanes {
        CallLanes::Each {
            rays,
            hits,
            tmax,
            attrs,
        } => {
            let s = LaneSlabs::gather(
                tc,
                call.mask,
                TracedRays::Rays(rays),
                hits,
                tmax,
                attrs,
                callee.reads_f64_ray,
            );
            (Some(s), None)
        }
        CallLanes::Gathered(g) => {
            if callee.reads_f64_ray && g.ray.wide.is_none() || !call.isect.is_null() {
                return Err("internal error: slabs gathered without what the callee reads".into());
            }
            (None, Some(g))
        }
    };
    let attrs_ptr = match (&mut owned, given) {
        (Some(o), _) => o.attrs.as_mut_ptr(),
        // Read only: no program but an intersection program stores attributes.
        (None, Some(g)) => g.attrs.as_ptr().cast_mut(),
        (None, None) => unreachable!("one of the two is set above"),
    };
    let slabs: &LaneSlabs = match (&owned, given) {
        (Some(o), _) => o,
        (None, g) => g.expect("one of the two is set above"),
    };
    let mut frame = take_frame(callee.layout.size);
    let base = frame.as_mut_ptr() as *mut u8;
    start_lanes(base, &callee.layout, call.mask);
    let mut chc = HostCx::new(&callee.printfs, bound, hc.trace, call.with);
    let xform_words;
    let xforms: &[u32] = if !callee.reads_xform || call.transforms.iter().all(Option::is_none) {
        &tc.identity
    } else {
        xform_words = xform_slabs(call.transforms);
        &xform_words
    };
    let mut cont = ContWords::new(callee.cont_size);
    if !call.isect.is_null() {
        // SAFETY: the caller's intersection state outlives the call.
        unsafe { (*call.isect).pending_attrs = attrs_ptr };
    }
    let [dx, dy, dz, _] = caller.launch_dim;
    let mut cenv = Env {
        vars: bound.vars.as_ptr(),
        views: bound.views.as_ptr(),
        depth: caller.depth + 1,
        host: (&mut chc as *mut HostCx).cast(),
        ray: slabs.ray.ray.as_ptr(),
        hit_t: slabs.ray.hit_t.as_ptr(),
        ray64: slabs.ray.wide_ptrs().0,
        hit_t64: slabs.ray.wide_ptrs().1,
        prim: slabs.prim.as_ptr(),
        attrs: attrs_ptr,
        payload: call.payload,
        ray_type: call.ray_type,
        decision: call.decision,
        isect: call.isect,
        visit: call.visit,
        xforms: xforms.as_ptr(),
        cont: cont.as_mut_ptr(),
        counts: caller.counts,
        ..Env::new(caller.launch_index, [dx, dy, dz], caller.fuel)
    };
    // SAFETY: the frame has the callee's layout size, `cenv` matches `codegen::env`.
    unsafe { (callee.func)(base, &mut cenv) };
    // SAFETY: the root of the call chain owns the counters.
    if let Some(n) = unsafe { caller.counts.as_mut() } {
        // Any hit, intersection and visit programs run from traversal.
        if call.decision.is_null() && call.isect.is_null() && call.visit.is_null() {
            n.hit_calls += 1;
            n.hit_lanes += call.mask.count_ones() as u64;
        } else {
            n.traversal_calls += 1;
        }
    }
    caller.fuel = cenv.fuel;
    if cenv.status != 0 {
        caller.status = cenv.status;
    }
    cont.finish();
    give_frame(frame);
    if let Some(s) = owned {
        s.finish();
    }
    Ok(chc.faults)
}

/// The material of a hit's slot, or the slot when the instance lacks it.
pub(crate) fn material_of(
    ctx: &Context,
    h: &rtx_host::QueryHit,
) -> Result<rtx_host::MaterialHandle, u32> {
    let inst = ctx.instance(h.instance);
    inst.materials
        .get(h.material as usize)
        .copied()
        .ok_or(h.material)
}

/// The scope of a hit program shading `instance` with material `m`.
pub(crate) fn hit_scope(
    ctx: &Context,
    instance: rtx_host::InstanceHandle,
    m: rtx_host::MaterialHandle,
) -> rtx_core::Scope {
    rtx_core::Scope::hit(instance.0, ctx.instance(instance).geometry.0, m.0)
}

/// The node and the ray a `trace` passed for `lane` in its argument slabs (node, origin,
/// direction, tmin, tmax: `rtx_lower::TRACE_F64`), for the ray type and precision of `code`.
pub(crate) fn traced_ray(args: *const u32, lane: usize, code: u32) -> (u32, rtx_host::Ray) {
    // SAFETY: the JIT wrote the argument slabs.
    let word = |k: usize| unsafe { *args.add(k * LANES + lane) };
    let ray_type = code & !rtx_lower::TRACE_F64;
    if code & rtx_lower::TRACE_F64 == 0 {
        return (word(0), traced_ray_f32(args, lane, ray_type));
    }
    let f = |k: usize| f64::from_bits(word(2 * k - 1) as u64 | (word(2 * k) as u64) << 32);
    (word(0), ray_of(f, ray_type, ScalarType::F64))
}

/// [`traced_ray`]'s ray of an f32 `trace`.
#[inline(always)]
fn traced_ray_f32(args: *const u32, lane: usize, ray_type: u32) -> rtx_host::Ray {
    // SAFETY: the JIT wrote the argument slabs.
    let f = |k: usize| f32::from_bits(unsafe { *args.add(k * LANES + lane) }) as f64;
    ray_of(f, ray_type, ScalarType::F32)
}

/// The ray whose values `f(1)` to `f(8)` give (origin, direction, tmin, tmax).
#[inline(always)]
fn ray_of(f: impl Fn(usize) -> f64, ray_type: u32, precision: ScalarType) -> rtx_host::Ray {
    rtx_host::Ray {
        origin: [f(1), f(2), f(3)],
        direction: [f(4), f(5), f(6)],
        tmin: f(7),
        tmax: f(8),
        ray_type,
        precision,
    }
}

/// The transforms of lanes under none.
pub(crate) const NO_TRANSFORMS: [Option<rtx_host::Transform>; LANES] = [None; LANES];

/// A lane group's `trace` whose queries need no hooks (closest hits with no any hit
/// filter in a triangle-only scene, or occlusion tests), as one packet traversal of the
/// f32 rays in the argument slabs, then the closest hit or miss programs ([`shade`]).
/// Returns the lanes that raised an exception, or `None` when it does not apply (f64
/// rays, lanes tracing from different nodes, a root the host cannot take as a packet):
/// then the lanes are asked one by one.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn packet_trace(
    tc: &TraceCx,
    hc: &mut HostCx,
    caller: &mut Env,
    args: *const u32,
    code: u32,
    mask: u32,
    payload: *mut u8,
    occlusion: Option<&[(usize, u32)]>,
) -> Option<u32> {
    const _: () = assert!(LANES == rtx_host::PACKET);
    if code & rtx_lower::TRACE_F64 != 0 {
        return None;
    }
    let ray_type = code & !rtx_lower::TRACE_F64;
    // SAFETY: the JIT wrote the argument slabs: the node, then the f32 ray.
    let args: &[u32; 9 * LANES] = unsafe { &*(args as *const [u32; 9 * LANES]) };
    let first = (0..LANES).find(|&l| lane_in(mask, l))?;
    let node = args[first];
    let mut lanes = [0usize; LANES];
    let mut n = 0;
    for lane in (first..LANES).filter(|&l| lane_in(mask, l)) {
        if args[lane] != node {
            return None;
        }
        lanes[n] = lane;
        n += 1;
    }
    let mut decoded = [std::mem::MaybeUninit::<rtx_host::Ray>::uninit(); LANES];
    for (d, &lane) in decoded.iter_mut().zip(&lanes[..n]) {
        d.write(traced_ray_f32(args.as_ptr(), lane, ray_type));
    }
    // SAFETY: the first `n` are written just above.
    let rays: &[rtx_host::Ray] =
        unsafe { std::slice::from_raw_parts(decoded.as_ptr().cast::<rtx_host::Ray>(), n) };
    // The transforms above the hits, when a program applies them (`xform`); not set up
    // otherwise (1.6 KB a packet).
    let mut transforms = if tc.hit_transforms {
        Some([None; LANES])
    } else {
        None
    };
    let answers = (tc.packet)(
        rtx_host::NodeHandle(node),
        rays,
        occlusion.is_some(),
        transforms.as_mut(),
    )?;
    // SAFETY: the root of the call chain owns the counters.
    if let Some(c) = unsafe { caller.counts.as_mut() } {
        c.packets += 1;
        c.rays += n as u64;
    }
    // An occlusion test's hits store its words; with no miss program nothing else runs.
    if let Some(words) = occlusion {
        let p = payload as *mut u32;
        for (&lane, answer) in lanes[..n].iter().zip(&answers) {
            if answer.is_some() {
                for &(slab, w) in words {
                    // SAFETY: the payload block has a slab per payload component.
                    unsafe { *p.add(slab * LANES + lane) = w };
                }
            }
        }
        if tc.ctx.miss_program(ray_type).is_none() {
            return Some(0);
        }
    }
    if occlusion.is_none() && !tc.hit_transforms {
        let lanes = &lanes[..n];
        let (ray, answers) = (ray_type, &answers);
        if let Some(f) = shade_uniform(tc, hc, caller, args, ray, lanes, answers, payload) {
            return Some(f);
        }
    }
    let mut hits = [None; LANES];
    let mut tmax = [0f64; LANES];
    for (k, &lane) in lanes[..n].iter().enumerate() {
        hits[lane] = answers[k];
        tmax[lane] = answers[k].map_or(rays[k].tmax, |h| h.t);
    }
    let by_lane;
    let hit_xf = match &transforms {
        None => &NO_TRANSFORMS,
        Some(t) => {
            let mut x = [None; LANES];
            for (k, &lane) in lanes[..n].iter().enumerate() {
                x[lane] = t[k];
            }
            by_lane = x;
            &by_lane
        }
    };
    let shaded = Shaded {
        ray_type,
        mask,
        rays: TracedRays::Args {
            args,
            code,
            live: mask,
        },
        hits: &hits,
        tmax: &tmax,
        attrs: None,
        transforms: hit_xf,
        payload,
    };
    Some(shade(tc, hc, caller, &shaded, 0))
}

/// [`shade`] for a packet's common case: every lane (`lanes`, answered by `answers` in that
/// order) hit the same instance of triangles with the same
/// material slot, or every lane missed, and the one program to run reads the ray in f32
/// only. Then the lanes are one group, and their slabs are built straight from the trace's
/// argument slabs and the answers: the same slabs [`LaneSlabs::gather`] builds, the same
/// call. `None` when it does not apply (nothing has run): the caller shades in general.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn shade_uniform(
    tc: &TraceCx,
    hc: &mut HostCx,
    caller: &mut Env,
    args: &[u32; 9 * LANES],
    ray_type: u32,
    lanes: &[usize],
    answers: &[Option<rtx_host::QueryHit>; LANES],
    payload: *mut u8,
) -> Option<u32> {
    let key = |h: &Option<rtx_host::QueryHit>| h.map(|h| (h.instance, h.material));
    let first = answers[0];
    if answers[1..lanes.len()]
        .iter()
        .any(|h| key(h) != key(&first))
    {
        return None;
    }
    // The call, from the launch's table (`records.rs`); what it lacks goes the general way.
    let record = match &first {
        None => tc.records.miss(ray_type)?,
        Some(h) => tc.records.hit(h.instance, h.material, ray_type)?,
    };
    let records::Record {
        program,
        with,
        callee,
        bound,
        mesh,
    } = *record;
    if first.is_some() && mesh.is_none() {
        return None;
    }
    if callee.reads_f64_ray {
        return None;
    }
    let mut s = LaneSlabs::empty(tc, false);
    // What `set_ray` writes of a ray read from these words: each word through f64 and back.
    for (d, &x) in s.ray.ray.iter_mut().zip(&args[LANES..]) {
        *d = through_f64(x);
    }
    let mut mask = 0;
    // The attributes to compute, worked out once for the packet: none (no mesh), the
    // geometric normal alone (its three slabs, in range by construction), or any others.
    let mesh = mesh.filter(|_| tc.triangle_slabs.0.iter().any(Option::is_some));
    let normal_only = match tc.triangle_slabs.0 {
        [None, Some(n), None, None] => Some(n * LANES),
        _ => None,
    };
    let mut attrs = match (mesh, normal_only) {
        (None, _) => Attrs::None,
        (Some(mesh), Some(n)) => match s.attrs.get_mut(n..n + 3 * LANES) {
            Some(col) => Attrs::Normal(mesh, col.try_into().ok()?),
            None => return None,
        },
        (Some(mesh), None) => Attrs::Any(mesh, &mut s.attrs),
    };
    for (&lane, answer) in lanes.iter().zip(answers) {
        let lane = lane % LANES;
        mask |= bit(lane);
        // A miss keeps its own tmax, already in the words.
        let Some(h) = answer else {
            continue;
        };
        // What `set_hit_t` writes with no f64 words (`empty(.., false)` above).
        let t = (h.t as f32).to_bits();
        s.ray.ray[7 * LANES + lane] = t;
        s.ray.hit_t[lane] = t;
        s.prim[lane] = h.primitive;
        match &mut attrs {
            Attrs::None => {}
            Attrs::Normal(mesh, col) => {
                let n = rtx_host::triangle_normal(mesh, h.primitive);
                for (k, v) in n.into_iter().enumerate() {
                    col[k * LANES + lane] = v.to_bits();
                }
            }
            Attrs::Any(mesh, words) => {
                mesh_triangle_attrs(mesh, &tc.triangle_slabs, h, |slab, w| {
                    words[slab * LANES + lane] = w;
                })
            }
        }
    }
    let call = Call {
        program,
        with,
        mask,
        lanes: CallLanes::Gathered(&s),
        transforms: &NO_TRANSFORMS,
        payload,
        ray_type,
        decision: std::ptr::null_mut(),
        isect: std::ptr::null_mut(),
        visit: std::ptr::null_mut(),
    };
    let fault = match call_resolved(tc, hc, caller, &call, callee, bound) {
        Ok(f) => adopt_faults(&mut hc.faults, &f),
        Err(e) => {
            // An internal error: it names the group's launch index in lane 0.
            record_lane_error(tc, caller, 0, e);
            mask
        }
    };
    s.finish();
    Some(fault)
}

/// Where [`shade_uniform`] writes its lanes' triangle attributes: nowhere (the module
/// declares none), the geometric normal's three slabs, or any of them.
enum Attrs<'s> {
    None,
    Normal(&'s rtx_host::TriangleMesh, &'s mut [u32; 3 * LANES]),
    Any(&'s rtx_host::TriangleMesh, &'s mut [u32]),
}

/// What the lanes of a group traced in lockstep found ([`lockstep_lanes`]), by lane.
pub(crate) struct Lockstepped {
    pub(crate) hits: [Option<rtx_host::QueryHit>; LANES],
    /// Each lane's exception.
    pub(crate) faults: [Option<(u32, [u32; 3])>; LANES],
    /// The attribute slabs of programmable hits (a column per lane).
    pub(crate) attrs: Vec<u32>,
    /// The product of the Transforms above each hit, when a program applies them.
    pub(crate) transforms: Option<[Option<rtx_host::Transform>; LANES]>,
}

/// The masked lanes' closest-hit queries traced in lockstep ([`RoundLanes`]), or `None`
/// when they must be asked one by one (the lanes trace from different nodes, or the host
/// cannot take them so), in which case no program has run.
pub(crate) fn lockstep_lanes<'a>(
    tc: &'a TraceCx<'a>,
    hc: &HostCx<'a>,
    caller: &mut Env,
    traced: &[(u32, rtx_host::Ray); LANES],
    mask: u32,
    payload: *mut u8,
    filter: bool,
) -> Option<Lockstepped> {
    let first = (0..LANES).find(|&l| lane_in(mask, l))?;
    let node = traced[first].0;
    let mut queries = [traced[first].1; LANES];
    let mut hooks = RoundLanes {
        tc,
        hc,
        caller,
        ray_type: traced[first].1.ray_type,
        payload,
        lanes: [0; LANES],
        rays: [None; LANES],
        faults: [None; LANES],
        filter,
        attrs: if tc.triangle_only {
            Vec::new()
        } else {
            vec![0; tc.attr_total.max(1) as usize * LANES]
        },
    };
    let mut n = 0;
    for lane in (first..LANES).filter(|&l| lane_in(mask, l)) {
        let (nd, ray) = traced[lane];
        if nd != node {
            return None;
        }
        queries[n] = ray;
        hooks.lanes[n] = lane;
        hooks.rays[lane] = Some(ray);
        n += 1;
    }
    let mut answers = [None; LANES];
    let mut above = tc.hit_transforms.then_some([None; LANES]);
    if !(tc.rounds)(
        rtx_host::NodeHandle(node),
        &queries[..n],
        &mut hooks,
        &mut answers[..n],
        above.as_mut().map(|a| &mut a[..n]),
    ) {
        return None;
    }
    let mut out = Lockstepped {
        hits: [None; LANES],
        faults: hooks.faults,
        attrs: hooks.attrs,
        transforms: above.map(|_| [None; LANES]),
    };
    for (k, &lane) in hooks.lanes[..n].iter().enumerate() {
        out.hits[lane] = answers[k];
        if let (Some(t), Some(a)) = (&mut out.transforms, &above) {
            t[lane] = a[k];
        }
    }
    Some(out)
}

/// `trace`: each masked lane's ray is traversed by the host, which runs the compiled any hit
/// and intersection programs of its candidates for that lane ([`LaneHooks`]). The lanes are
/// then grouped by what they reached (a geometry instance and material, or nothing); each
/// group runs its closest hit or miss program, compiled, on a fresh frame with the others
/// masked, writing the caller's payload slabs in place. Returns the lanes that raised an
/// exception.
pub(crate) extern "C" fn host_trace(
    env: *mut Env,
    code: u32,
    mask: u32,
    args: *const u32,
    payload: *mut u32,
) -> u32 {
    let ray_type = code & !rtx_lower::TRACE_F64;
    // SAFETY: the caller's env and host context outlive the call.
    let env_ref = unsafe { &mut *env };
    let hc = unsafe { &mut *env_ref.host };
    let Some(tc) = hc.trace else {
        return mask;
    };
    let QueryMode {
        filter,
        occlusion,
        hooked,
        packet,
    } = query_mode(tc, ray_type);
    if packet && env_ref.depth < tc.max_depth {
        let words = occlusion.map(Vec::as_slice);
        let payload = payload as *mut u8;
        if let Some(f) = packet_trace(tc, hc, env_ref, args, code, mask, payload, words) {
            return f;
        }
    }
    let needs = (filter, occlusion, hooked);
    lane_trace(tc, hc, env_ref, code, mask, args, payload as *mut u8, needs)
}

/// How the queries of a ray type's `trace`s traverse, in either schedule.
pub(crate) struct QueryMode<'t> {
    /// Candidates need the any hit filter (an any hit program, or a material slot some
    /// instance lacks).
    pub(crate) filter: bool,
    /// The payload words of an occlusion test (`launch::occlusion_words`): an any-hit query
    /// with no hooks, then those stores if it hit.
    pub(crate) occlusion: Option<&'t Vec<(usize, u32)>>,
    /// A lane's query runs compiled programs through hooks.
    pub(crate) hooked: bool,
    /// The lanes may traverse as one packet with no hooks, when the structure allows: the
    /// host's packets take Transforms and Groups above triangles and say what the
    /// transforms above the hits are, and refuse other roots (`WalkCx::packet_nodes`), so
    /// this only saves decoding a packet that would be refused.
    pub(crate) packet: bool,
}

pub(crate) fn query_mode<'t>(tc: &'t TraceCx<'_>, ray_type: u32) -> QueryMode<'t> {
    let filter = tc
        .filter_needed
        .get(ray_type as usize)
        .copied()
        .unwrap_or(false);
    let occlusion = tc.occlusion.get(ray_type as usize).and_then(Option::as_ref);
    QueryMode {
        filter,
        occlusion,
        hooked: filter || !tc.triangle_only || tc.has_transforms || tc.has_selectors,
        packet: occlusion.is_some() || !filter && tc.triangle_only && !tc.has_selectors,
    }
}

/// [`host_trace`] when the lanes cannot trace as a packet: in lockstep or lane by lane, with
/// what the ray type needs (the any hit filter, an occlusion test's payload words, hooks).
/// Kept out of line, so that a packet's trace does not set up this one's large frame.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
fn lane_trace(
    tc: &TraceCx,
    hc: &mut HostCx,
    env_ref: &mut Env,
    code: u32,
    mask: u32,
    args: *const u32,
    payload: *mut u8,
    (filter, occlusion, hooked): (bool, Option<&Vec<(usize, u32)>>, bool),
) -> u32 {
    let ray_type = code & !rtx_lower::TRACE_F64;
    use rtx_ir::opcodes::exception_codes as ec;
    let mut fault = 0u32;
    let mut rays: [Option<rtx_host::Ray>; LANES] = [None; LANES];
    let mut hits: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
    let words = tc.attr_total.max(1) as usize * LANES;
    let mut hit_attrs: Option<Vec<u32>> = None;
    let mut hit_xf: [Option<rtx_host::Transform>; LANES] = [None; LANES];
    let traced: [(u32, rtx_host::Ray); LANES] =
        std::array::from_fn(|lane| traced_ray(args, lane, code));
    // Lanes whose queries need only the any hit filter or intersection programs trace in
    // lockstep instead.
    let lockstep =
        if occlusion.is_none() && (filter || !tc.triangle_only) && env_ref.depth < tc.max_depth {
            lockstep_lanes(tc, hc, env_ref, &traced, mask, payload, filter)
        } else {
            None
        };
    for lane in 0..LANES {
        if !lane_in(mask, lane) {
            continue;
        }
        if env_ref.depth >= tc.max_depth {
            hc.faults[lane] = Some((ec::STACK_OVERFLOW, [0; 3]));
            fault |= bit(lane);
            continue;
        }
        let (node, ray) = traced[lane];
        // SAFETY: as above.
        if let Some(n) = unsafe { env_ref.counts.as_mut() } {
            n.rays += 1;
        }
        let node = rtx_host::NodeHandle(node);
        let (result, lane_fault, attrs) = if let Some(words) = occlusion {
            let r = (tc.query)(node, &ray, true, None);
            if let Ok(Some(_)) = r {
                let p = payload as *mut u32;
                for &(slab, w) in words {
                    // SAFETY: the payload block has a slab per payload component.
                    unsafe { *p.add(slab * LANES + lane) = w };
                }
            }
            (r, None, None)
        } else if let Some(l) = &lockstep {
            hit_xf[lane] = l.transforms.and_then(|t| t[lane]);
            (Ok(l.hits[lane]), l.faults[lane], None)
        } else if hooked {
            let mut hooks = LaneHooks {
                tc,
                hc,
                caller: env_ref,
                lane,
                ray_type,
                payload,
                filter,
                fault: None,
                // Only programmable geometry reports attributes through the hooks.
                attrs: if tc.triangle_only {
                    Vec::new()
                } else {
                    vec![0; words]
                },
                transform: None,
            };
            let r = (tc.query)(node, &ray, false, Some(&mut hooks));
            hit_xf[lane] = hooks.transform;
            (r, hooks.fault, Some(hooks.attrs))
        } else {
            ((tc.query)(node, &ray, false, None), None, None)
        };
        if let Some(lf) = lane_fault {
            hc.faults[lane] = Some(lf);
            fault |= bit(lane);
            continue;
        }
        match result {
            Ok(h) => hits[lane] = h,
            Err(e) => {
                record_lane_error(tc, env_ref, lane, e.message);
                hc.faults[lane] = Some((0, [0; 3]));
                fault |= bit(lane);
                continue;
            }
        }
        // A programmable hit's attributes: this lane's words of its hooks' block.
        if let (Some(h), Some(a)) = (hits[lane], attrs) {
            let inst = tc.ctx.instance(h.instance);
            if !matches!(
                tc.ctx.geometry(inst.geometry).kind,
                rtx_host::GeometryKind::Triangles(_)
            ) {
                let block = hit_attrs.get_or_insert_with(|| vec![0; words]);
                for w in 0..words / LANES {
                    block[w * LANES + lane] = a[w * LANES + lane];
                }
            }
        }
        rays[lane] = Some(ray);
    }
    // Lanes in lockstep keep their programmable hits' attributes in one block, a column
    // each.
    if let Some(l) = lockstep {
        if !tc.triangle_only {
            hit_attrs = Some(l.attrs);
        }
    }
    // An occlusion test runs no closest hit program; with no miss program either, nothing
    // is left to run.
    if occlusion.is_some() && tc.ctx.miss_program(ray_type).is_none() {
        return fault;
    }
    let mut tmax = [0f64; LANES];
    for lane in 0..LANES {
        if let Some(r) = rays[lane] {
            tmax[lane] = hits[lane].map_or(r.tmax, |h| h.t);
        }
    }
    let shaded = Shaded {
        ray_type,
        mask,
        rays: TracedRays::Rays(&rays),
        hits: &hits,
        tmax: &tmax,
        attrs: hit_attrs.as_deref(),
        transforms: &hit_xf,
        payload,
    };
    shade(tc, hc, env_ref, &shaded, fault)
}

/// What a `trace` reached, by lane, for [`shade`].
struct Shaded<'s> {
    ray_type: u32,
    /// The lanes that traced (all of them fail on an internal error).
    mask: u32,
    /// The rays of the lanes whose queries finished (the others faulted or were masked).
    rays: TracedRays<'s>,
    hits: &'s [Option<rtx_host::QueryHit>; LANES],
    /// What each finished lane's program sees as tmax: its hit's distance (closest hit
    /// programs) or its ray's own (miss programs).
    tmax: &'s [f64; LANES],
    /// Programmable hits' attribute slabs, a column per lane.
    attrs: Option<&'s [u32]>,
    transforms: &'s [Option<rtx_host::Transform>; LANES],
    payload: *mut u8,
}

/// Runs the closest hit or miss programs of a `trace`'s finished lanes, one call per group
/// of lanes that reached the same instance and material (or missed), writing the caller's
/// payload slabs in place. Returns `fault` with the lanes that raised an exception added.
fn shade(tc: &TraceCx, hc: &mut HostCx, env_ref: &mut Env, s: &Shaded, mut fault: u32) -> u32 {
    use rtx_ir::opcodes::exception_codes as ec;
    let Shaded {
        ray_type,
        mask,
        rays,
        hits,
        tmax,
        attrs: hit_attrs,
        transforms: hit_xf,
        payload,
    } = *s;
    let live = rays.live();
    // Group the lanes by (instance, material), or miss: at most one group per lane.
    type Key = Option<(rtx_host::InstanceHandle, rtx_host::MaterialHandle)>;
    let mut groups: [(Key, u32); LANES] = [(None, 0); LANES];
    let mut n_groups = 0;
    for lane in 0..LANES {
        if !lane_in(live, lane) {
            continue;
        }
        let key = match hits[lane] {
            None => None,
            Some(h) => match material_of(tc.ctx, &h) {
                Ok(m) => Some((h.instance, m)),
                Err(slot) => {
                    hc.faults[lane] =
                        Some((ec::MATERIAL_INDEX_OUT_OF_RANGE, [slot, h.primitive, 0]));
                    fault |= bit(lane);
                    continue;
                }
            },
        };
        match groups[..n_groups].iter_mut().find(|(k, _)| *k == key) {
            Some((_, m)) => *m |= bit(lane),
            None => {
                groups[n_groups] = (key, bit(lane));
                n_groups += 1;
            }
        }
    }
    // Each group's program, and whether any reads the ray in f64.
    let mut programs: [Option<ProgId>; LANES] = [None; LANES];
    let mut wide = false;
    let mut shaded = 0u32;
    for (&(key, gmask), slot) in groups[..n_groups].iter().zip(&mut programs) {
        *slot = match key {
            Some((_, m)) => tc.ctx.material(m).hit_programs(ray_type).0,
            None => tc.ctx.miss_program(ray_type),
        };
        if let Some(p) = *slot {
            shaded |= gmask;
            wide |= tc.programs.get(&p).is_some_and(|c| c.reads_f64_ray);
        }
    }
    if shaded == 0 {
        return fault;
    }
    // The groups' lanes are disjoint, so one gathering serves every group.
    let gathered = LaneSlabs::gather(tc, shaded, rays, hits, tmax, hit_attrs, wide);
    for (&(key, gmask), program) in groups[..n_groups].iter().zip(programs) {
        let Some(program) = program else {
            continue;
        };
        let with = match key {
            Some((i, m)) => hit_scope(tc.ctx, i, m),
            None => rtx_core::Scope::default(),
        };
        let call = Call {
            program,
            with,
            mask: gmask,
            lanes: CallLanes::Gathered(&gathered),
            transforms: hit_xf,
            payload,
            ray_type,
            decision: std::ptr::null_mut(),
            isect: std::ptr::null_mut(),
            visit: std::ptr::null_mut(),
        };
        match call_program(tc, hc, env_ref, &call) {
            Ok(f) => fault |= adopt_faults(&mut hc.faults, &f),
            Err(e) => {
                // An internal error: it names the group's launch index in lane 0.
                record_lane_error(tc, env_ref, 0, e);
                gathered.finish();
                return mask;
            }
        }
    }
    gathered.finish();
    fault
}
