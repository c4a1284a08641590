//! `trace` in recursive mode and the intersection protocol per lane: the host's traversal
//! calls back into compiled any hit and intersection programs, and closest hit and miss
//! programs run for the lanes that reached the same object.

use super::*;

thread_local! {
    /// Buffers of earlier calls on this thread, so that a call (one per candidate of
    /// programmable geometry) allocates nothing. Calls nest, so this is a pool, not one
    /// buffer.
    static WORDS: std::cell::RefCell<Vec<Vec<u32>>> = const { std::cell::RefCell::new(Vec::new()) };
    static FRAMES: std::cell::RefCell<Vec<Vec<u128>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// `n` zeroed words from the pool.
pub(crate) fn take_words(n: usize) -> Vec<u32> {
    let mut v = WORDS.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    v.clear();
    v.resize(n, 0);
    v
}

pub(crate) fn give_words(v: Vec<u32>) {
    WORDS.with(|p| p.borrow_mut().push(v));
}

/// A frame of at least `bytes` (16-byte aligned) from the pool. It is not cleared: a frame
/// holds registers, which the verifier proves written before they are read, the PCs, which
/// the caller sets, and scratch slabs, which each host call writes before it reads them;
/// what an earlier call left reaches only masked lanes, which nothing observes.
pub(crate) fn take_frame(bytes: u32) -> Vec<u128> {
    let mut v = FRAMES.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    let n = (bytes as usize).div_ceil(16);
    if v.len() < n {
        v.resize(n, 0);
    }
    v
}

pub(crate) fn give_frame(v: Vec<u128>) {
    FRAMES.with(|p| p.borrow_mut().push(v));
}

/// What `sreg` reads of the ray and the hit, per lane, in the precision the read asks for
/// (`codegen::special`): the ray as 8 f32 slabs (origin, direction, tmin, tmax) and the hit
/// distance as one; for a program that reads them in f64, the same in f64 words (low words
/// first). The host rounds with `as f32`, as the interpreter's `sreg` does.
pub(crate) struct RaySlabs {
    pub(crate) ray: [u32; 8 * LANES],
    pub(crate) hit_t: [u32; LANES],
    /// The f64 words (16 slabs of the ray, then 2 of the hit distance), only for a program
    /// that reads them (`Compiled::reads_f64_ray`).
    pub(crate) wide: Option<Vec<u32>>,
}

impl RaySlabs {
    pub(crate) fn new(wide: bool) -> RaySlabs {
        RaySlabs {
            ray: [0; 8 * LANES],
            hit_t: [0; LANES],
            wide: wide.then(|| take_words(18 * LANES)),
        }
    }

    /// Where `sreg` finds the f64 ray and hit distance (null when no program reads them).
    pub(crate) fn wide_ptrs(&self) -> (*const u32, *const u32) {
        match &self.wide {
            Some(w) => (w.as_ptr(), w[16 * LANES..].as_ptr()),
            None => (std::ptr::null(), std::ptr::null()),
        }
    }

    /// Returns the f64 words to the pool.
    pub(crate) fn finish(self) {
        if let Some(w) = self.wide {
            give_words(w);
        }
    }

    /// Lane `lane`'s ray, with the `tmax` its program sees.
    pub(crate) fn set_ray(&mut self, lane: usize, r: &rtx_host::Ray, tmax: f64) {
        // In range by construction, which lets the compiler drop the bounds checks.
        let lane = lane % LANES;
        let vals = [
            r.origin[0],
            r.origin[1],
            r.origin[2],
            r.direction[0],
            r.direction[1],
            r.direction[2],
            r.tmin,
            tmax,
        ];
        for (k, x) in vals.into_iter().enumerate() {
            self.ray[k * LANES + lane] = (x as f32).to_bits();
        }
        if let Some(w) = &mut self.wide {
            for (k, x) in vals.into_iter().enumerate() {
                let bits = x.to_bits();
                w[2 * k * LANES + lane] = bits as u32;
                w[(2 * k + 1) * LANES + lane] = (bits >> 32) as u32;
            }
        }
    }

    pub(crate) fn set_hit_t(&mut self, lane: usize, t: f64) {
        let lane = lane % LANES;
        self.hit_t[lane] = (t as f32).to_bits();
        if let Some(w) = &mut self.wide {
            w[16 * LANES + lane] = t.to_bits() as u32;
            w[17 * LANES + lane] = (t.to_bits() >> 32) as u32;
        }
    }
}

/// How a program is called: which lanes, with what ray, hit and attributes.
pub(crate) struct Call<'c> {
    pub(crate) program: ProgId,
    /// The instance and material or geometry the program runs with.
    pub(crate) with: rtx_core::Scope,
    pub(crate) mask: u32,
    pub(crate) rays: &'c [Option<rtx_host::Ray>; LANES],
    pub(crate) hits: &'c [Option<rtx_host::QueryHit>; LANES],
    /// The tmax each lane's program sees.
    pub(crate) tmax: &'c [f64; LANES],
    /// Attribute slabs to pass as they are (programmable hits and any hit programs run from
    /// a report); otherwise triangle hits' attributes are computed.
    pub(crate) attrs: Option<&'c [u32]>,
    /// What `xform` applies in each lane.
    pub(crate) transforms: &'c [Option<rtx_host::Transform>; LANES],
    pub(crate) payload: *mut u8,
    pub(crate) ray_type: u32,
    pub(crate) decision: *mut u32,
    pub(crate) isect: *mut IsectCx,
    /// Visit programs: what `visit` calls.
    pub(crate) visit: *mut VisitCx<'static>,
}

/// Runs a compiled program for the lanes of `call`, on a fresh frame. Returns the lanes'
/// exceptions.
pub(crate) fn call_program<'a>(
    tc: &'a TraceCx<'a>,
    hc: &HostCx<'a>,
    caller: &mut Env,
    call: &Call,
) -> Result<LaneFaults, String> {
    let Some(callee) = tc.programs.get(&call.program) else {
        return Err(format!("program {} was not compiled", call.program.0));
    };
    let Some(bound) = tc.bound.get(&(call.program, call.with)) else {
        return Err(format!(
            "internal error: @{} has no bindings with {:?}",
            tc.ctx.module().program(call.program).name,
            call.with
        ));
    };
    let mut ray_slabs = RaySlabs::new(callee.reads_f64_ray);
    let mut prim = [0u32; LANES];
    let mut attrs = take_words(callee.attr_total.max(1) as usize * LANES);
    if let Some(a) = call.attrs {
        let n = a.len().min(attrs.len());
        attrs[..n].copy_from_slice(&a[..n]);
    }
    for lane in 0..LANES {
        if !lane_in(call.mask, lane) {
            continue;
        }
        let Some(r) = call.rays[lane] else { continue };
        ray_slabs.set_ray(lane, &r, call.tmax[lane]);
        let Some(h) = call.hits[lane] else { continue };
        ray_slabs.set_hit_t(lane, h.t);
        prim[lane] = h.primitive;
        if call.attrs.is_some() {
            continue;
        }
        triangle_attrs(tc.ctx, &tc.triangle_slabs, &h, |slab, w| {
            attrs[slab * LANES + lane] = w;
        });
    }
    let mut frame = take_frame(callee.layout.size);
    let base = frame.as_mut_ptr() as *mut u8;
    start_lanes(base, &callee.layout, call.mask);
    let mut chc = HostCx::new(&callee.printfs, bound, hc.trace, call.with);
    let owned;
    let xforms: &[u32] = if call.transforms.iter().all(Option::is_none) {
        &tc.identity
    } else {
        owned = xform_slabs(call.transforms);
        &owned
    };
    let mut cont = take_words(callee.cont_size.max(1) as usize * LANES);
    if !call.isect.is_null() {
        // SAFETY: the caller's intersection state outlives the call.
        unsafe { (*call.isect).pending_attrs = attrs.as_ptr() };
    }
    let [dx, dy, dz, _] = caller.launch_dim;
    let mut cenv = Env {
        vars: bound.vars.as_ptr(),
        views: bound.views.as_ptr(),
        depth: caller.depth + 1,
        host: (&mut chc as *mut HostCx).cast(),
        ray: ray_slabs.ray.as_ptr(),
        hit_t: ray_slabs.hit_t.as_ptr(),
        ray64: ray_slabs.wide_ptrs().0,
        hit_t64: ray_slabs.wide_ptrs().1,
        prim: prim.as_ptr(),
        attrs: attrs.as_mut_ptr(),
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
    give_words(attrs);
    give_words(cont);
    give_frame(frame);
    ray_slabs.finish();
    Ok(chc.faults)
}

/// Where the built-in triangle attributes the module declares start in the attribute
/// block: barycentrics, normal, shading normal, uv.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct TriangleSlabs(pub(crate) [Option<usize>; 4]);

impl TriangleSlabs {
    pub(crate) fn new(m: &rtx_ir::Module, attr_slabs: &[Option<u32>]) -> TriangleSlabs {
        let names = [
            "triangle_barycentrics",
            "triangle_normal",
            "triangle_shading_normal",
            "triangle_uv",
        ];
        TriangleSlabs(names.map(|n| {
            m.attributes
                .iter()
                .position(|a| a.name == n)
                .and_then(|i| attr_slabs[i])
                .map(|s| s as usize)
        }))
    }
}

/// Writes the attribute words of a built-in triangle hit with `put(slab, word)`, computing
/// only the attributes the module declares; nothing for programmable geometry.
pub(crate) fn triangle_attrs(
    ctx: &Context,
    slabs: &TriangleSlabs,
    h: &rtx_host::QueryHit,
    mut put: impl FnMut(usize, u32),
) {
    let [bary, normal, shading, uv] = slabs.0;
    if slabs.0.iter().all(Option::is_none) {
        return;
    }
    let inst = ctx.instance(h.instance);
    let rtx_host::GeometryKind::Triangles(mesh) = &ctx.geometry(inst.geometry).kind else {
        return;
    };
    let mut write = |start: Option<usize>, vals: &[f32]| {
        if let Some(s) = start {
            for (k, v) in vals.iter().enumerate() {
                put(s + k, v.to_bits());
            }
        }
    };
    write(bary, &h.barycentrics);
    if shading.is_some() || uv.is_some() {
        let ta =
            rtx_host::triangle_attributes(mesh, h.primitive, h.barycentrics[0], h.barycentrics[1]);
        write(normal, &ta.normal);
        write(shading, &ta.shading_normal);
        write(uv, &ta.uv);
    } else if normal.is_some() {
        write(normal, &rtx_host::triangle_normal(mesh, h.primitive));
    }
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

/// What an any hit program decided for a lane's candidate, or the lane's exception.
pub(crate) type Decided = Result<rtx_host::AnyHit, (u32, [u32; 3])>;

/// Runs an any hit program for one lane's candidate `cand` (`ray` in its object space,
/// `attrs` the candidate's attribute slabs when they are not a triangle's). Returns the
/// decision, or the lane's exception.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_any_hit<'a>(
    tc: &'a TraceCx<'a>,
    hc: &HostCx<'a>,
    caller: &mut Env,
    lane: usize,
    cand: &rtx_host::QueryHit,
    ray: &rtx_host::Ray,
    transform: Option<&rtx_host::Transform>,
    tmax: f64,
    attrs: Option<&[u32]>,
    payload: *mut u8,
    ray_type: u32,
) -> Decided {
    let mut rays: [Option<rtx_host::Ray>; LANES] = [None; LANES];
    rays[lane] = Some(*ray);
    let mut hits: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
    hits[lane] = Some(*cand);
    let mut tm = [0f64; LANES];
    tm[lane] = tmax;
    let mut transforms = [None; LANES];
    transforms[lane] = transform.copied();
    let lanes = Lanes {
        mask: bit(lane),
        rays: &rays,
        hits: &hits,
        tmax: &tm,
        transforms: &transforms,
    };
    run_any_hits(tc, hc, caller, &lanes, attrs, payload, ray_type)[lane]
}

/// The candidates of a lane group that any hit programs decide together: the masked lanes'
/// candidates, each with its ray (in the candidate's object space), the closest distance
/// accepted so far and the transform above it.
pub(crate) struct Lanes<'l> {
    pub(crate) mask: u32,
    pub(crate) rays: &'l [Option<rtx_host::Ray>; LANES],
    pub(crate) hits: &'l [Option<rtx_host::QueryHit>; LANES],
    pub(crate) tmax: &'l [f64; LANES],
    pub(crate) transforms: &'l [Option<rtx_host::Transform>; LANES],
}

/// Runs the any hit programs of the masked lanes' candidates: one call per program and
/// scope (instance and material) among them, with those lanes' mask. Returns each masked
/// lane's decision or exception (an unmasked lane's entry means nothing).
pub(crate) fn run_any_hits<'a>(
    tc: &'a TraceCx<'a>,
    hc: &HostCx<'a>,
    caller: &mut Env,
    l: &Lanes,
    attrs: Option<&[u32]>,
    payload: *mut u8,
    ray_type: u32,
) -> [Decided; LANES] {
    use rtx_ir::opcodes::exception_codes as ec;
    let mut out: [Decided; LANES] = [Ok(rtx_host::AnyHit::Accept); LANES];
    let mut groups: [(ProgId, rtx_core::Scope, u32); LANES] =
        [(ProgId(0), rtx_core::Scope::default(), 0); LANES];
    let mut n_groups = 0;
    for lane in 0..LANES {
        let Some(cand) = l.hits[lane].filter(|_| lane_in(l.mask, lane)) else {
            continue;
        };
        let mat = match material_of(tc.ctx, &cand) {
            Ok(m) => m,
            Err(slot) => {
                out[lane] = Err((ec::MATERIAL_INDEX_OUT_OF_RANGE, [slot, cand.primitive, 0]));
                continue;
            }
        };
        let Some(ah) = tc.ctx.material(mat).hit_programs(ray_type).1 else {
            continue;
        };
        if let Some(words) = tc.constant_any_hit.get(&ah) {
            let p = payload as *mut u32;
            for &(slab, w) in words {
                // SAFETY: the payload block has a slab per payload component.
                unsafe { *p.add(slab * LANES + lane) = w };
            }
            out[lane] = Ok(rtx_host::AnyHit::Terminate);
            continue;
        }
        let with = hit_scope(tc.ctx, cand.instance, mat);
        match groups[..n_groups]
            .iter_mut()
            .find(|g| g.0 == ah && g.1 == with)
        {
            Some(g) => g.2 |= bit(lane),
            None => {
                groups[n_groups] = (ah, with, bit(lane));
                n_groups += 1;
            }
        }
    }
    for &(program, with, mask) in &groups[..n_groups] {
        let mut decision = [0u32; LANES];
        let call = Call {
            program,
            with,
            mask,
            rays: l.rays,
            hits: l.hits,
            tmax: l.tmax,
            attrs,
            transforms: l.transforms,
            payload,
            ray_type,
            decision: decision.as_mut_ptr(),
            isect: std::ptr::null_mut(),
            visit: std::ptr::null_mut(),
        };
        match call_program(tc, hc, caller, &call) {
            Ok(f) => {
                for lane in (0..LANES).filter(|&lane| lane_in(mask, lane)) {
                    out[lane] = match f[lane] {
                        Some(x) => Err(x),
                        None => Ok(match decision[lane] {
                            1 => rtx_host::AnyHit::Ignore,
                            2 => rtx_host::AnyHit::Terminate,
                            _ => rtx_host::AnyHit::Accept,
                        }),
                    };
                }
            }
            Err(e) => {
                for lane in (0..LANES).filter(|&lane| lane_in(mask, lane)) {
                    record_lane_error(tc, caller, lane, e.clone());
                    out[lane] = Err((0, [0; 3]));
                }
            }
        }
    }
    out
}

/// Decides the candidates of a lane group tracing in lockstep
/// ([`rtx_host::Context::with_queries`]'s round queries): each round's any hit programs run
/// once per program and scope for all the lanes that have a candidate.
pub(crate) struct RoundLanes<'t, 'a> {
    pub(crate) tc: &'a TraceCx<'a>,
    pub(crate) hc: &'t HostCx<'a>,
    pub(crate) caller: &'t mut Env,
    pub(crate) ray_type: u32,
    pub(crate) payload: *mut u8,
    /// The lane of each query, in the order the queries were asked.
    pub(crate) lanes: [usize; LANES],
    pub(crate) rays: [Option<rtx_host::Ray>; LANES],
    /// Each lane's exception: its query was told to terminate.
    pub(crate) faults: [Option<(u32, [u32; 3])>; LANES],
    /// The attribute slabs of each lane's closest programmable hit so far (its column).
    pub(crate) attrs: Vec<u32>,
}

impl rtx_host::RoundHooks for RoundLanes<'_, '_> {
    fn programmable(
        &mut self,
        cands: &[Option<(rtx_host::ProgrammableCandidate, f64)>; rtx_host::PACKET],
        out: &mut [rtx_host::Reported; rtx_host::PACKET],
    ) {
        // The lanes by intersection program and scope: one call for each.
        let mut groups: [(ProgId, rtx_core::Scope, u32); LANES] =
            [(ProgId(0), rtx_core::Scope::default(), 0); LANES];
        let mut n_groups = 0;
        let mut ix = IsectCx {
            rays: [None; LANES],
            instance: [rtx_host::InstanceHandle(0); LANES],
            primitive: [0; LANES],
            transform: [None; LANES],
            protocol: [rtx_core::Candidacy::new(0.0, 0.0); LANES],
            ray_type: self.ray_type,
            payload: self.payload,
            pending_attrs: std::ptr::null(),
            committed: std::mem::take(&mut self.attrs),
        };
        let mut hits: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
        let mut tmax = [0f64; LANES];
        for (n, c) in cands.iter().enumerate() {
            let Some((c, t)) = c else { continue };
            let lane = self.lanes[n];
            ix.rays[lane] = Some(c.ray);
            ix.instance[lane] = c.instance;
            ix.primitive[lane] = c.primitive;
            ix.protocol[lane] = rtx_core::Candidacy::new(c.ray.tmin, *t);
            hits[lane] = Some(rtx_host::QueryHit {
                t: 0.0,
                primitive: c.primitive,
                instance: c.instance,
                barycentrics: [0.0; 2],
                material: 0,
            });
            tmax[lane] = *t;
            let geometry = self.tc.ctx.instance(c.instance).geometry;
            let with = rtx_core::Scope::intersection(c.instance.0, geometry.0);
            match groups[..n_groups]
                .iter_mut()
                .find(|g| g.0 == c.intersection && g.1 == with)
            {
                Some(g) => g.2 |= bit(lane),
                None => {
                    groups[n_groups] = (c.intersection, with, bit(lane));
                    n_groups += 1;
                }
            }
        }
        let rays = ix.rays;
        let mut failed = 0u32;
        for &(program, with, mask) in &groups[..n_groups] {
            let call = Call {
                program,
                with,
                mask,
                rays: &rays,
                hits: &hits,
                tmax: &tmax,
                attrs: None,
                transforms: &[None; LANES],
                payload: std::ptr::null_mut(),
                ray_type: self.ray_type,
                decision: std::ptr::null_mut(),
                isect: &mut ix,
                visit: std::ptr::null_mut(),
            };
            match call_program(self.tc, self.hc, self.caller, &call) {
                Ok(f) => {
                    for lane in (0..LANES).filter(|&l| lane_in(mask, l)) {
                        if let Some(x) = f[lane] {
                            self.faults[lane] = Some(x);
                            failed |= bit(lane);
                        }
                    }
                }
                Err(e) => {
                    for lane in (0..LANES).filter(|&l| lane_in(mask, l)) {
                        record_lane_error(self.tc, self.caller, lane, e.clone());
                        self.faults[lane] = Some((0, [0; 3]));
                        failed |= bit(lane);
                    }
                }
            }
        }
        // The closest hits' attributes so far, replaced by the accepted reports'.
        self.attrs = std::mem::take(&mut ix.committed);
        for (n, c) in cands.iter().enumerate() {
            if c.is_none() {
                continue;
            }
            let lane = self.lanes[n];
            out[n] = if lane_in(failed, lane) {
                rtx_host::Reported {
                    hit: None,
                    terminate: true,
                }
            } else {
                rtx_host::Reported {
                    hit: ix.protocol[lane].accepted,
                    terminate: ix.protocol[lane].terminated,
                }
            };
        }
    }

    fn triangles(
        &mut self,
        cands: &[Option<(rtx_host::QueryHit, f64)>; rtx_host::PACKET],
        out: &mut [rtx_host::AnyHit; rtx_host::PACKET],
    ) {
        let mut hits = [None; LANES];
        let mut tmax = [0f64; LANES];
        let mut mask = 0;
        for (n, c) in cands.iter().enumerate() {
            if let Some((h, t)) = c {
                let lane = self.lanes[n];
                (hits[lane], tmax[lane]) = (Some(*h), *t);
                mask |= bit(lane);
            }
        }
        let lanes = Lanes {
            mask,
            rays: &self.rays,
            hits: &hits,
            tmax: &tmax,
            transforms: &[None; LANES],
        };
        let decided = run_any_hits(
            self.tc,
            self.hc,
            self.caller,
            &lanes,
            None,
            self.payload,
            self.ray_type,
        );
        for (n, c) in cands.iter().enumerate() {
            if c.is_none() {
                continue;
            }
            let lane = self.lanes[n];
            out[n] = match decided[lane] {
                Ok(d) => d,
                Err(f) => {
                    self.faults[lane] = Some(f);
                    rtx_host::AnyHit::Terminate
                }
            };
        }
    }
}

/// `potential_intersection`: opens each masked lane's candidate at its distance if it lies
/// in [tmin, tmax]; the answers go to the out slab. `words` is 1 for an f32 distance, 2 for
/// an f64 one (low word first).
pub(crate) extern "C" fn host_potential(
    env: *mut Env,
    words: u32,
    mask: u32,
    t: *const u32,
    out: *mut u32,
) -> u32 {
    // SAFETY: the intersection program's env and state outlive the call.
    let ix = unsafe { &mut *(*env).isect };
    for lane in 0..LANES {
        if !lane_in(mask, lane) {
            continue;
        }
        // SAFETY: the JIT wrote one slab of distances and reads one slab of answers.
        let t = if words == 2 {
            let w = |k: usize| unsafe { *t.add(k * LANES + lane) } as u64;
            f64::from_bits(w(0) | w(1) << 32)
        } else {
            f32::from_bits(unsafe { *t.add(lane) }) as f64
        };
        let ok = ix.protocol[lane].potential(t);
        // SAFETY: as above: `lane` < LANES, inside the answer slab.
        unsafe { *out.add(lane) = if ok { u32::MAX } else { 0 } };
    }
    0
}

/// `report_intersection`: runs the any hit program of the reported material for each lane
/// with a pending candidate, and keeps the candidate unless it was ignored. Lanes that
/// terminated or raised an exception stop (the returned mask).
pub(crate) extern "C" fn host_report(
    env: *mut Env,
    _: u32,
    mask: u32,
    slots: *const u32,
    out: *mut u32,
) -> u32 {
    // SAFETY: the intersection program's env, host context and state outlive the call.
    let env_ref = unsafe { &mut *env };
    let hc = unsafe { &mut *env_ref.host };
    let ix = unsafe { &mut *env_ref.isect };
    let Some(tc) = hc.trace else {
        return mask;
    };
    let words = ix.committed.len() / LANES;
    // The masked lanes' pending candidates, whose any hit programs run together.
    let mut cands: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
    let mut tmax = [0f64; LANES];
    let mut open = 0u32;
    for lane in 0..LANES {
        if !lane_in(mask, lane) {
            continue;
        }
        // SAFETY: one slab of material slots in, one slab of answers out.
        unsafe { *out.add(lane) = 0 };
        let Some(t) = ix.protocol[lane].take_pending() else {
            continue;
        };
        if ix.rays[lane].is_none() {
            continue;
        }
        cands[lane] = Some(rtx_host::QueryHit {
            t,
            primitive: ix.primitive[lane],
            instance: ix.instance[lane],
            barycentrics: [0.0; 2],
            // SAFETY: as above.
            material: unsafe { *slots.add(lane) },
        });
        tmax[lane] = ix.protocol[lane].tmax;
        open |= bit(lane);
    }
    if open == 0 {
        return 0;
    }
    // The any hit programs see the pending attributes of their lanes.
    // SAFETY: the pending block has `words` slabs.
    let pending = unsafe { std::slice::from_raw_parts(ix.pending_attrs, words * LANES) };
    let lanes = Lanes {
        mask: open,
        rays: &ix.rays,
        hits: &cands,
        tmax: &tmax,
        transforms: &ix.transform,
    };
    let decided = run_any_hits(
        tc,
        hc,
        env_ref,
        &lanes,
        Some(pending),
        ix.payload,
        ix.ray_type,
    );
    let mut stopped = 0u32;
    for lane in (0..LANES).filter(|&l| lane_in(open, l)) {
        let Some(cand) = cands[lane] else { continue };
        let decision = match decided[lane] {
            Ok(d) => d,
            Err(f) => {
                hc.faults[lane] = Some(f);
                stopped |= bit(lane);
                continue;
            }
        };
        if !ix.protocol[lane].decide(cand.t, cand.material, decision) {
            continue;
        }
        for w in 0..words {
            ix.committed[w * LANES + lane] = pending[w * LANES + lane];
        }
        // SAFETY: as above: one slab of answers, `lane` < LANES.
        unsafe { *out.add(lane) = u32::MAX };
        if ix.protocol[lane].terminated {
            stopped |= bit(lane);
        }
    }
    stopped
}

/// Runs the programs a host query of one lane meets: the any hit programs of triangle
/// candidates and the intersection programs of programmable ones, each compiled, for that
/// lane alone.
pub(crate) struct LaneHooks<'t, 'a> {
    pub(crate) tc: &'a TraceCx<'a>,
    pub(crate) hc: &'t HostCx<'a>,
    pub(crate) caller: &'t mut Env,
    pub(crate) lane: usize,
    pub(crate) ray_type: u32,
    pub(crate) payload: *mut u8,
    /// Whether triangle candidates need the any hit filter.
    pub(crate) filter: bool,
    pub(crate) fault: Option<(u32, [u32; 3])>,
    /// The attribute slabs of the closest programmable hit so far (this lane's words).
    pub(crate) attrs: Vec<u32>,
    /// The transform above the closest hit so far.
    pub(crate) transform: Option<rtx_host::Transform>,
}

impl rtx_host::QueryHooks for LaneHooks<'_, '_> {
    fn triangle(
        &mut self,
        cand: &rtx_host::QueryHit,
        ray: &rtx_host::Ray,
        transform: Option<&rtx_host::Transform>,
        tmax: f64,
    ) -> rtx_host::AnyHit {
        if self.fault.is_some() {
            return rtx_host::AnyHit::Terminate;
        }
        if !self.filter {
            self.transform = transform.copied();
            return rtx_host::AnyHit::Accept;
        }
        let d = match run_any_hit(
            self.tc,
            self.hc,
            self.caller,
            self.lane,
            cand,
            ray,
            transform,
            tmax,
            None,
            self.payload,
            self.ray_type,
        ) {
            Ok(d) => d,
            Err(f) => {
                self.fault = Some(f);
                rtx_host::AnyHit::Terminate
            }
        };
        if d != rtx_host::AnyHit::Ignore {
            self.transform = transform.copied();
        }
        d
    }

    fn programmable(
        &mut self,
        c: &rtx_host::ProgrammableCandidate,
        tmax: f64,
    ) -> Result<rtx_host::Reported, String> {
        let stop = rtx_host::Reported {
            hit: None,
            terminate: true,
        };
        if self.fault.is_some() {
            return Ok(stop);
        }
        let lane = self.lane;
        let mut ix = IsectCx {
            rays: [None; LANES],
            instance: [c.instance; LANES],
            primitive: [c.primitive; LANES],
            transform: [c.transform; LANES],
            protocol: [rtx_core::Candidacy::new(c.ray.tmin, tmax); LANES],
            ray_type: self.ray_type,
            payload: self.payload,
            pending_attrs: std::ptr::null(),
            committed: std::mem::take(&mut self.attrs),
        };
        ix.rays[lane] = Some(c.ray);
        let rays = ix.rays;
        let mut hits: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
        hits[lane] = Some(rtx_host::QueryHit {
            t: 0.0,
            primitive: c.primitive,
            instance: c.instance,
            barycentrics: [0.0; 2],
            material: 0,
        });
        let tm = [tmax; LANES];
        let geometry = self.tc.ctx.instance(c.instance).geometry;
        let call = Call {
            program: c.intersection,
            with: rtx_core::Scope::intersection(c.instance.0, geometry.0),
            mask: bit(lane),
            rays: &rays,
            hits: &hits,
            tmax: &tm,
            attrs: None,
            transforms: &[c.transform; LANES],
            payload: std::ptr::null_mut(),
            ray_type: self.ray_type,
            decision: std::ptr::null_mut(),
            isect: &mut ix,
            visit: std::ptr::null_mut(),
        };
        let faults = call_program(self.tc, self.hc, self.caller, &call);
        // The closest hit's attributes so far, replaced by an accepted report's.
        self.attrs = std::mem::take(&mut ix.committed);
        if let Some(f) = faults?[lane] {
            self.fault = Some(f);
            return Ok(stop);
        }
        if ix.protocol[lane].accepted.is_some() {
            self.transform = c.transform;
        }
        Ok(rtx_host::Reported {
            hit: ix.protocol[lane].accepted,
            terminate: ix.protocol[lane].terminated,
        })
    }

    fn selector(
        &mut self,
        s: &rtx_host::SelectorCandidate,
        child: &mut rtx_host::VisitChild<'_>,
    ) -> Result<rtx_host::Flow, String> {
        if self.fault.is_some() {
            return Ok(rtx_host::Flow::Terminate);
        }
        let (tc, hc, lane, ray_type, payload, filter) = (
            self.tc,
            self.hc,
            self.lane,
            self.ray_type,
            self.payload,
            self.filter,
        );
        // What the lane's traversal carries from candidate to candidate moves into the
        // hooks of each visited child and back.
        let state = std::cell::RefCell::new((
            self.fault.take(),
            std::mem::take(&mut self.attrs),
            self.transform,
        ));
        let (faults, vcx_error, vcx_terminated) = {
            let mut visit_child = |env: *mut Env, i: u32| -> Result<rtx_host::Flow, String> {
                let (fault, attrs, transform) = std::mem::take(&mut *state.borrow_mut());
                let mut nested = LaneHooks {
                    tc,
                    hc,
                    // SAFETY: the visit program's environment, live while it runs `visit`.
                    caller: unsafe { &mut *env },
                    lane,
                    ray_type,
                    payload,
                    filter,
                    fault,
                    attrs,
                    transform,
                };
                let r = child(&mut nested, i);
                let stop = nested.fault.is_some();
                *state.borrow_mut() = (nested.fault, nested.attrs, nested.transform);
                match r {
                    Ok(_) if stop => Ok(rtx_host::Flow::Terminate),
                    r => r,
                }
            };
            let mut vcx = VisitCx {
                child: &mut visit_child,
                terminated: false,
                error: None,
            };
            let mut rays = [None; LANES];
            rays[lane] = Some(s.ray);
            let hits = [None; LANES];
            let call = Call {
                program: s.visit,
                with: rtx_core::Scope::visit(s.node.0),
                mask: bit(lane),
                rays: &rays,
                hits: &hits,
                tmax: &[s.ray.tmax; LANES],
                attrs: None,
                transforms: &[s.transform; LANES],
                payload: std::ptr::null_mut(),
                ray_type,
                decision: std::ptr::null_mut(),
                isect: std::ptr::null_mut(),
                // SAFETY (of the lifetime erased here): the VisitCx outlives the call, and the
                // program's environment is its only holder.
                visit: (&mut vcx as *mut VisitCx<'_>).cast(),
            };
            let faults = call_program(tc, hc, self.caller, &call);
            (faults, vcx.error, vcx.terminated)
        };
        let (fault, attrs, transform) = state.into_inner();
        self.fault = fault;
        self.attrs = attrs;
        self.transform = transform;
        let faults = faults?;
        if let Some(e) = vcx_error {
            return Err(e);
        }
        if let Some(f) = faults[lane] {
            self.fault.get_or_insert(f);
        }
        Ok(if self.fault.is_some() || vcx_terminated {
            rtx_host::Flow::Terminate
        } else {
            rtx_host::Flow::Continue
        })
    }
}

/// The node and the ray a `trace` passed for `lane` in its argument slabs (node, origin,
/// direction, tmin, tmax: `rtx_lower::TRACE_F64`), for the ray type and precision of `code`.
pub(crate) fn traced_ray(args: *const u32, lane: usize, code: u32) -> (u32, rtx_host::Ray) {
    // SAFETY: the JIT wrote the argument slabs.
    let word = |k: usize| unsafe { *args.add(k * LANES + lane) };
    let f64s = code & rtx_lower::TRACE_F64 != 0;
    let f = |k: usize| {
        if f64s {
            f64::from_bits(word(2 * k - 1) as u64 | (word(2 * k) as u64) << 32)
        } else {
            f32::from_bits(word(k)) as f64
        }
    };
    (
        word(0),
        rtx_host::Ray {
            origin: [f(1), f(2), f(3)],
            direction: [f(4), f(5), f(6)],
            tmin: f(7),
            tmax: f(8),
            ray_type: code & !rtx_lower::TRACE_F64,
            precision: if f64s {
                ScalarType::F64
            } else {
                ScalarType::F32
            },
        },
    )
}

/// The answers of the masked lanes' queries without hooks from one packet traversal, by
/// lane; `None` when they must be asked one by one (the lanes trace from different nodes,
/// or the host cannot take them as a packet). `traced` is each lane's decoded node and ray.
fn plain_packet(
    tc: &TraceCx,
    traced: &[(u32, rtx_host::Ray); LANES],
    mask: u32,
    any: bool,
) -> Option<[Option<rtx_host::QueryHit>; LANES]> {
    const _: () = assert!(LANES == rtx_host::PACKET);
    let first = (0..LANES).find(|&l| lane_in(mask, l))?;
    let node = traced[first].0;
    let mut rays = [traced[first].1; LANES];
    let mut lanes = [0usize; LANES];
    let mut n = 0;
    for lane in (first..LANES).filter(|&l| lane_in(mask, l)) {
        let (nd, ray) = traced[lane];
        if nd != node {
            return None;
        }
        rays[n] = ray;
        lanes[n] = lane;
        n += 1;
    }
    let hits = (tc.packet)(rtx_host::NodeHandle(node), &rays[..n], any)?;
    let mut out = [None; LANES];
    for (i, &lane) in lanes[..n].iter().enumerate() {
        out[lane] = hits[i];
    }
    Some(out)
}

/// The masked lanes' closest-hit queries traced in lockstep ([`RoundLanes`]): their answers
/// and exceptions by lane and the attribute slabs of programmable hits, or `None` when they must be asked one by one (the lanes trace
/// from different nodes, or the host cannot take them so).
#[allow(clippy::type_complexity)]
fn lockstep_lanes<'a>(
    tc: &'a TraceCx<'a>,
    hc: &HostCx<'a>,
    caller: &mut Env,
    traced: &[(u32, rtx_host::Ray); LANES],
    mask: u32,
    ray_type: u32,
    payload: *mut u8,
) -> Option<(
    [Option<rtx_host::QueryHit>; LANES],
    [Option<(u32, [u32; 3])>; LANES],
    Vec<u32>,
)> {
    let first = (0..LANES).find(|&l| lane_in(mask, l))?;
    let node = traced[first].0;
    let mut queries = [traced[first].1; LANES];
    let mut hooks = RoundLanes {
        tc,
        hc,
        caller,
        ray_type,
        payload,
        lanes: [0; LANES],
        rays: [None; LANES],
        faults: [None; LANES],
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
    if !(tc.rounds)(
        rtx_host::NodeHandle(node),
        &queries[..n],
        &mut hooks,
        &mut answers[..n],
    ) {
        return None;
    }
    let mut hits = [None; LANES];
    for (k, &lane) in hooks.lanes[..n].iter().enumerate() {
        hits[lane] = answers[k];
    }
    Some((hits, hooks.faults, hooks.attrs))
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
    let payload = payload as *mut u8;
    use rtx_ir::opcodes::exception_codes as ec;
    // SAFETY: the caller's env and host context outlive the call.
    let env_ref = unsafe { &mut *env };
    let hc = unsafe { &mut *env_ref.host };
    let Some(tc) = hc.trace else {
        return mask;
    };
    let mut fault = 0u32;
    let mut rays: [Option<rtx_host::Ray>; LANES] = [None; LANES];
    let mut hits: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
    let words = tc.attr_total.max(1) as usize * LANES;
    let mut hit_attrs: Option<Vec<u32>> = None;
    let mut hit_xf: [Option<rtx_host::Transform>; LANES] = [None; LANES];
    let filter = tc
        .filter_needed
        .get(ray_type as usize)
        .copied()
        .unwrap_or(false);
    let occlusion = tc.occlusion.get(ray_type as usize).and_then(Option::as_ref);
    let hooked = filter || !tc.triangle_only || tc.has_transforms || tc.has_selectors;
    // Lanes whose queries need no hooks traverse as one packet, when the structure allows.
    // Each lane's node and ray, decoded once (an unmasked lane's words are never used).
    let traced: [(u32, rtx_host::Ray); LANES] =
        std::array::from_fn(|lane| traced_ray(args, lane, code));
    let packet = if (occlusion.is_some() || !hooked) && env_ref.depth < tc.max_depth {
        plain_packet(tc, &traced, mask, occlusion.is_some())
    } else {
        None
    };
    // Lanes whose queries need only the any hit filter or intersection programs trace in
    // lockstep instead.
    let lockstep = if packet.is_none()
        && occlusion.is_none()
        && (filter || !tc.triangle_only)
        && !tc.has_transforms
        && !tc.has_selectors
        && env_ref.depth < tc.max_depth
    {
        lockstep_lanes(tc, hc, env_ref, &traced, mask, ray_type, payload)
    } else {
        None
    };
    if packet.is_some() {
        // SAFETY: as below.
        if let Some(n) = unsafe { env_ref.counts.as_mut() } {
            n.packets += 1;
        }
    }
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
            let r = match &packet {
                Some(hits) => Ok(hits[lane]),
                None => (tc.query)(node, &ray, true, None),
            };
            if let Ok(Some(_)) = r {
                let p = payload as *mut u32;
                for &(slab, w) in words {
                    // SAFETY: the payload block has a slab per payload component.
                    unsafe { *p.add(slab * LANES + lane) = w };
                }
            }
            (r, None, None)
        } else if let Some((hits, faults, _)) = &lockstep {
            (Ok(hits[lane]), faults[lane], None)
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
            let r = match &packet {
                Some(hits) => Ok(hits[lane]),
                None => (tc.query)(node, &ray, false, None),
            };
            (r, None, None)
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
    if let Some((_, _, block)) = lockstep {
        if !tc.triangle_only {
            hit_attrs = Some(block);
        }
    }
    // An occlusion test runs no closest hit program; with no miss program either, nothing
    // is left to run.
    if occlusion.is_some() && tc.ctx.miss_program(ray_type).is_none() {
        return fault;
    }
    // Group the lanes by (instance, material), or miss: at most one group per lane.
    type Key = Option<(rtx_host::InstanceHandle, rtx_host::MaterialHandle)>;
    let mut groups: [(Key, u32); LANES] = [(None, 0); LANES];
    let mut n_groups = 0;
    for lane in 0..LANES {
        if rays[lane].is_none() {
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
    for &(key, gmask) in &groups[..n_groups] {
        let program = match key {
            Some((_, m)) => tc.ctx.material(m).hit_programs(ray_type).0,
            None => tc.ctx.miss_program(ray_type),
        };
        let Some(program) = program else {
            continue;
        };
        let (with, attrs) = match key {
            Some((i, m)) => {
                let inst = tc.ctx.instance(i);
                let programmable = !matches!(
                    tc.ctx.geometry(inst.geometry).kind,
                    rtx_host::GeometryKind::Triangles(_)
                );
                (
                    hit_scope(tc.ctx, i, m),
                    if programmable {
                        hit_attrs.as_deref()
                    } else {
                        None
                    },
                )
            }
            None => (rtx_core::Scope::default(), None),
        };
        // Closest hit programs see tmax = the hit's distance, miss programs the ray's own.
        let mut tm = [0f64; LANES];
        for lane in 0..LANES {
            if let Some(r) = rays[lane] {
                tm[lane] = hits[lane].map_or(r.tmax, |h| h.t);
            }
        }
        let call = Call {
            program,
            with,
            mask: gmask,
            rays: &rays,
            hits: &hits,
            tmax: &tm,
            attrs,
            transforms: &hit_xf,
            payload,
            ray_type,
            decision: std::ptr::null_mut(),
            isect: std::ptr::null_mut(),
            visit: std::ptr::null_mut(),
        };
        match call_program(tc, hc, env_ref, &call) {
            Ok(f) => {
                for lane in 0..LANES {
                    if let Some(x) = f[lane] {
                        hc.faults[lane] = Some(x);
                        fault |= bit(lane);
                    }
                }
            }
            Err(e) => {
                // An internal error: it names the group's launch index in lane 0.
                record_lane_error(tc, env_ref, 0, e);
                return mask;
            }
        }
    }
    fault
}
