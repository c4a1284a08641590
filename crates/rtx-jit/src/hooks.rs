//! The programs that traversal runs for a lane group's candidates: any hit programs
//! (`run_any_hits`, one call per program and scope for the lanes that need it), the
//! intersection protocol's host calls (`potential_intersection`, `report_intersection`),
//! and the two ways a query meets them: a round of candidates for every lane at once
//! ([`RoundLanes`], the host's lockstep queries) or one lane's candidates as its walk meets
//! them ([`LaneHooks`]).

use super::*;

/// The lanes of a round grouped by the program they run and its scope: one call each, in
/// the order the groups first appear (at most one group per lane).
struct ProgramGroups {
    groups: [(ProgId, rtx_core::Scope, u32); LANES],
    len: usize,
}

impl Default for ProgramGroups {
    fn default() -> Self {
        ProgramGroups {
            groups: [(ProgId(0), rtx_core::Scope::default(), 0); LANES],
            len: 0,
        }
    }
}

impl ProgramGroups {
    fn add(&mut self, program: ProgId, with: rtx_core::Scope, lane: usize) {
        let groups = &mut self.groups[..self.len];
        match groups.iter_mut().find(|g| g.0 == program && g.1 == with) {
            Some(g) => g.2 |= bit(lane),
            None => {
                self.groups[self.len] = (program, with, bit(lane));
                self.len += 1;
            }
        }
    }

    /// Each group's program, scope and lane mask.
    fn all(&self) -> &[(ProgId, rtx_core::Scope, u32)] {
        &self.groups[..self.len]
    }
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
    let mut groups = ProgramGroups::default();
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
        groups.add(ah, with, lane);
    }
    for &(program, with, mask) in groups.all() {
        let mut decision = [0u32; LANES];
        let call = Call {
            program,
            with,
            mask,
            lanes: CallLanes::Each {
                rays: l.rays,
                hits: l.hits,
                tmax: l.tmax,
                attrs,
            },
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
    /// Each lane's world-space ray, by lane.
    pub(crate) rays: [Option<rtx_host::Ray>; LANES],
    /// Each lane's exception: its query was told to terminate.
    pub(crate) faults: [Option<(u32, [u32; 3])>; LANES],
    /// Whether triangle candidates need the any hit filter (as [`LaneHooks::filter`]).
    pub(crate) filter: bool,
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
        let mut groups = ProgramGroups::default();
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
            if c.transform.is_some() {
                ix.transform[lane] = c.transform;
            }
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
            groups.add(c.intersection, with, lane);
        }
        let rays = ix.rays;
        // Copied only when some candidate lies under a Transform (1.6 KB a round).
        let moved;
        let transforms = if cands.iter().flatten().any(|(c, _)| c.transform.is_some()) {
            moved = ix.transform;
            &moved
        } else {
            &NO_TRANSFORMS
        };
        let mut failed = 0u32;
        for &(program, with, mask) in groups.all() {
            let call = Call {
                program,
                with,
                mask,
                lanes: CallLanes::Each {
                    rays: &rays,
                    hits: &hits,
                    tmax: &tmax,
                    attrs: None,
                },
                transforms,
                payload: std::ptr::null_mut(),
                ray_type: self.ray_type,
                decision: std::ptr::null_mut(),
                isect: &mut ix,
                visit: std::ptr::null_mut(),
            };
            match call_program(self.tc, self.hc, self.caller, &call) {
                // Only the called lanes can fault.
                Ok(f) => failed |= adopt_faults(&mut self.faults, &f),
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
        object_rays: &[Option<rtx_host::Ray>; rtx_host::PACKET],
        transform: Option<&rtx_host::Transform>,
        out: &mut [rtx_host::AnyHit; rtx_host::PACKET],
    ) {
        if !self.filter {
            *out = [rtx_host::AnyHit::Accept; rtx_host::PACKET];
            return;
        }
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
        // Under no Transform the object-space rays are the world-space ones, by lane once.
        let moved;
        let (rays, transforms) = match transform {
            None => (&self.rays, &NO_TRANSFORMS),
            Some(t) => {
                let mut rays = [None; LANES];
                for (n, r) in object_rays.iter().enumerate() {
                    if lane_in(mask, self.lanes[n]) {
                        rays[self.lanes[n]] = *r;
                    }
                }
                moved = (rays, [Some(*t); LANES]);
                (&moved.0, &moved.1)
            }
        };
        let lanes = Lanes {
            mask,
            rays,
            hits: &hits,
            tmax: &tmax,
            transforms,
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
            lanes: CallLanes::Each {
                rays: &rays,
                hits: &hits,
                tmax: &tm,
                attrs: None,
            },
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
                lanes: CallLanes::Each {
                    rays: &rays,
                    hits: &hits,
                    tmax: &[s.ray.tmax; LANES],
                    attrs: None,
                },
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
