//! The megakernel's state scheduler (paper section 7.2) on CPU lane groups.
//!
//! Programs are compiled from their continuation form (`split-continuations`): a `trace`
//! suspends its lanes instead of calling the host. Each lane of a tile keeps its own state:
//! a stack of activations (program, the block to resume at, the staged continuation frame,
//! the payload, the ray and hit a hit or miss program sees) and at most one pending trace
//! request. Each step picks one state by a static priority (traversal first, then hit and
//! miss programs, then ray generation) and runs it for the lanes in that state, the others
//! masked. In [`Schedule::LaneGroups`] a tile is one lane group of [`LANES`] launch
//! indices; in [`Schedule::Regroup`] a tile holds several groups' worth of launch indices
//! and each step gathers up to [`LANES`] lanes in the chosen state from all of them (the
//! CPU counterpart of shader execution reordering).
//!
//! Traversal is a state run in Rust ([`traverse_step`]): lanes whose queries need no hooks
//! trace as packets, as the recursive `trace` does; otherwise each lane's ray walks the
//! host's structures, and the compiled any hit and intersection programs of its candidates
//! run for that lane ([`LaneHooks`]).

use super::*;

/// How a launch runs its programs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Schedule {
    /// `trace` calls the host, which calls the hit or miss programs by native recursion.
    Recursive,
    /// The state scheduler over fixed lane groups.
    LaneGroups,
    /// The state scheduler gathering lanes in the same state across a tile of `tile`
    /// launch indices.
    Regroup { tile: usize },
}

/// What the scheduler did: the paper's Figure 13 measures (SIMD utilisation and state
/// executions per ray).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SchedStats {
    /// Compiled program calls for ray generation, closest hit and miss states, and the
    /// lanes active in them.
    pub steps: u64,
    pub active_lanes: u64,
    /// Calls of any hit and intersection programs (one lane each, from traversal; counted
    /// over the whole launch).
    pub traversal_calls: u64,
    /// Traversal steps (each traverses every lane waiting for one).
    pub traversal_steps: u64,
    /// `trace`s of a lane group whose rays traversed as one packet (over the whole launch).
    pub packet_traversals: u64,
}

impl SchedStats {
    /// Active lanes per program step, as a fraction of [`LANES`].
    pub fn utilisation(&self) -> f64 {
        self.active_lanes as f64 / (self.steps.max(1) * LANES as u64) as f64
    }
    fn add(&mut self, o: &SchedStats) {
        self.steps += o.steps;
        self.active_lanes += o.active_lanes;
        self.traversal_calls += o.traversal_calls;
        self.traversal_steps += o.traversal_steps;
        self.packet_traversals += o.packet_traversals;
    }
}

/// A trace a lane asked for when it suspended.
#[derive(Clone, Debug)]
pub(crate) struct Request {
    node: u32,
    ray: rtx_host::Ray,
    site: u32,
    payload: Vec<u32>,
}

/// Where `rtx_suspend` leaves the requests of one call's lanes.
pub(crate) struct Suspended {
    lanes: [Option<Request>; LANES],
    /// Payload slab counts by trace site.
    /// The calling program's trace sites (`Compiled::sites`), whose payload slab counts
    /// these are.
    sites: *const codegen::TraceSite,
    n_sites: usize,
}

/// `trace` compiled for the scheduler: records each masked lane's ray and payload. `code`
/// is the trace site in the high 16 bits and the ray type in the low 16.
pub(crate) extern "C" fn host_suspend(
    env: *mut Env,
    code: u32,
    mask: u32,
    args: *const u32,
    payload: *mut u32,
) -> u32 {
    let payload = payload as *mut u8;
    // SAFETY: the scheduler's env and request area outlive the call.
    let out = unsafe { &mut *(*env).suspended };
    let (site, code) = (code >> 16, code & 0xFFFF);
    let words = if (site as usize) < out.n_sites {
        // SAFETY: `sites` holds `n_sites` entries for the duration of the call.
        unsafe { (*out.sites.add(site as usize)).payload_words as usize }
    } else {
        0
    };
    let payload = payload as *const u32;
    for lane in 0..LANES {
        if !lane_in(mask, lane) {
            continue;
        }
        let (node, ray) = traced_ray(args, lane, code);
        let mut words_of = take_words(words);
        for (w, x) in words_of.iter_mut().enumerate() {
            // SAFETY: the payload register has `words` slabs.
            *x = unsafe { *payload.add(w * LANES + lane) };
        }
        out.lanes[lane] = Some(Request {
            node,
            ray,
            site,
            payload: words_of,
        });
    }
    0
}

/// One activation of a program for one lane.
struct Activation {
    program: ProgId,
    with: rtx_core::Scope,
    ray_type: u32,
    /// The block to start (0) or resume at.
    resume: i32,
    /// The saved continuation frame: one word per staging slab of `Compiled::cont_slabs`.
    cont: Vec<u32>,
    /// Hit and miss programs: their payload, ray, hit, tmax, attributes and transform.
    payload: Vec<u32>,
    ray: Option<rtx_host::Ray>,
    hit: Option<rtx_host::QueryHit>,
    tmax: f64,
    attrs: Vec<u32>,
    transform: Option<rtx_host::Transform>,
    /// Suspended at this trace site; the callee's payload comes back in `returned`.
    waiting: Option<u32>,
    returned: Option<Vec<u32>>,
}

/// What a tile's steps produce: statistics, exceptions and counters.
#[derive(Default)]
struct TileOut {
    st: SchedStats,
    faults: Faults,
    counts: CallCounts,
    /// Lane lists that each traversal step reuses ([`traverse_step`]).
    packed: Vec<usize>,
    single: Vec<usize>,
}

struct Lane {
    linear: u64,
    index: [u32; 3],
    stack: Vec<Activation>,
    request: Option<Request>,
    fuel: u64,
    done: bool,
}

type StateKey = (ProgId, rtx_core::Scope, u32);

#[derive(Clone, Copy, PartialEq, Eq)]
enum State {
    Traverse,
    Run(StateKey),
}

fn state(l: &Lane) -> Option<State> {
    if l.done {
        return None;
    }
    if l.request.is_some() {
        return Some(State::Traverse);
    }
    l.stack
        .last()
        .map(|a| State::Run((a.program, a.with, a.ray_type)))
}

/// The static priority of a state (higher runs first): traversal, then hit and miss
/// programs, then ray generation; programs earlier in the module first.
fn priority(ray_gen: &[bool], s: &State) -> u64 {
    match s {
        State::Traverse => u64::MAX,
        State::Run((p, _, _)) => {
            let rank = if ray_gen[p.index()] { 1u64 } else { 2 };
            (rank << 32) | (u32::MAX - p.0) as u64
        }
    }
}

fn activation(
    tc: &TraceCx,
    program: ProgId,
    with: rtx_core::Scope,
    ray_type: u32,
) -> Result<Activation, String> {
    let c = tc
        .programs
        .get(&program)
        .ok_or_else(|| format!("program {} was not compiled", program.0))?;
    Ok(Activation {
        program,
        with,
        ray_type,
        resume: 0,
        cont: take_words(c.cont_slabs.len()),
        payload: Vec::new(),
        ray: None,
        hit: None,
        tmax: 0.0,
        attrs: take_words(tc.attr_total as usize),
        transform: None,
        waiting: None,
        returned: None,
    })
}

/// Returns a finished activation's words to the pool (activations come and go once per
/// ray, so their words are not allocated each time).
fn retire(a: Activation) {
    give_words(a.cont);
    give_words(a.attrs);
    give_words(a.payload);
    if let Some(r) = a.returned {
        give_words(r);
    }
}

/// Runs the launch over `dim` with the scheduler. Returns the lanes' exceptions, sorted by
/// launch index, and the scheduler's statistics.
pub(crate) fn run<'a>(
    ctx: &'a Context,
    raygen: ProgId,
    tc: &'a TraceCx<'a>,
    dim: [u32; 3],
    ranges: &LaunchRanges,
    schedule: Schedule,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(Faults, Duration, SchedStats), JitError> {
    let done = std::sync::atomic::AtomicU64::new(0);
    let start = Instant::now();
    let total = ranges.len();
    let tile = match schedule {
        Schedule::Regroup { tile } => tile.max(LANES) as u64,
        _ => LANES as u64,
    };
    let tiles = total.div_ceil(tile);
    let fuel = ctx.config.interp.fuel;
    let faults: Mutex<Faults> = Mutex::new(Vec::new());
    let stats: Mutex<SchedStats> = Mutex::new(SchedStats::default());
    let ray_gen: Vec<bool> = ctx
        .module()
        .programs
        .iter()
        .map(|p| p.kind == ProgramKind::RayGen)
        .collect();
    let run_tile = |t: u64| -> Result<(), String> {
        let mut lanes = Vec::with_capacity(tile as usize);
        for i in t * tile..((t + 1) * tile).min(total) {
            let index = ranges.index(i);
            // Room for ray generation and the hit programs of two nested traces without a
            // reallocation.
            let mut stack = Vec::with_capacity(3);
            stack.push(activation(tc, raygen, rtx_core::Scope::default(), 0)?);
            lanes.push(Lane {
                linear: rtx_host::linear_index(index, dim),
                index,
                stack,
                request: None,
                fuel,
                done: false,
            });
        }
        let mut out = TileOut::default();
        // Only the lanes a step ran change state, so only theirs are recomputed.
        let mut states: Vec<Option<State>> = lanes.iter().map(state).collect();
        let mut chosen: Vec<usize> = Vec::with_capacity(lanes.len());
        loop {
            for &i in &chosen {
                states[i] = state(&lanes[i]);
            }
            let Some(best) = states
                .iter()
                .flatten()
                .max_by_key(|s| priority(&ray_gen, s))
                .copied()
            else {
                break;
            };
            chosen.clear();
            chosen.extend((0..lanes.len()).filter(|&i| states[i] == Some(best)));
            match best {
                State::Traverse => {
                    out.st.traversal_steps += 1;
                    traverse_step(tc, &mut lanes, &chosen, dim, &mut out)?;
                }
                State::Run(key) => {
                    for group in chosen.chunks(LANES) {
                        run_step(tc, &mut lanes, group, key, dim, &mut out)?;
                    }
                }
            }
        }
        stats.lock().unwrap_or_else(|p| p.into_inner()).add(&out.st);
        out.counts.merge_into(&tc.counts);
        let n = lanes.len() as u64;
        let d = done.fetch_add(n, std::sync::atomic::Ordering::Relaxed) + n;
        progress(d, total);
        faults
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .extend(out.faults);
        Ok(())
    };
    let result: Result<(), String> = ctx
        .in_pool(|| (0..tiles).into_par_iter().try_for_each(run_tile))
        .map_err(|e| JitError(e.message))?;
    if let Some((_, e)) = tc.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
        return Err(JitError(e));
    }
    result.map_err(JitError)?;
    let mut faults = faults.into_inner().unwrap_or_else(|p| p.into_inner());
    faults.sort();
    Ok((
        faults,
        start.elapsed(),
        stats.into_inner().unwrap_or_else(|p| p.into_inner()),
    ))
}

/// A traversal step for the lanes of `chosen`, each waiting with a request. Lanes whose
/// ray type's queries need no hooks ([`query_mode`]) trace their f32 rays as packets of up
/// to [`LANES`] lanes from the same node, in lane order (the CPU counterpart of a GPU's
/// coherent rays); the others, and the lanes of a packet the host refuses, one by one.
/// Each lane then starts the hit or miss program its ray reached ([`reached`]).
fn traverse_step(
    tc: &TraceCx,
    lanes: &mut [Lane],
    chosen: &[usize],
    dim: [u32; 3],
    out: &mut TileOut,
) -> Result<(), String> {
    // The lanes that may go in a packet, in lane order, and the others.
    let (mut packed, mut single) = (
        std::mem::take(&mut out.packed),
        std::mem::take(&mut out.single),
    );
    packed.clear();
    single.clear();
    for &i in chosen {
        let Some(req) = &lanes[i].request else {
            continue;
        };
        let packet = query_mode(tc, req.ray.ray_type).packet
            && req.ray.precision == ScalarType::F32
            && lanes[i].stack.len() as u32 <= tc.max_depth;
        if packet {
            packed.push(i);
        } else {
            single.push(i);
        }
    }
    let key = |l: &Lane| l.request.as_ref().map(|r| (r.node, r.ray.ray_type));
    while let Some(&lead) = packed.first() {
        // The next packet: the first lanes from the same node with the same ray type.
        let k = key(&lanes[lead]);
        let (mut chunk, mut n, mut kept) = ([0usize; LANES], 0, 0);
        for j in 0..packed.len() {
            let i = packed[j];
            if n < LANES && key(&lanes[i]) == k {
                chunk[n] = i;
                n += 1;
            } else {
                packed[kept] = i;
                kept += 1;
            }
        }
        packed.truncate(kept);
        let chunk = &chunk[..n];
        let Some((node, ray_type)) = k else {
            continue;
        };
        let occlusion = query_mode(tc, ray_type).occlusion;
        {
            let ray_of = |i: usize| lanes[i].request.as_ref().map(|r| r.ray);
            let Some(first) = ray_of(chunk[0]) else {
                continue;
            };
            let mut rays = [first; LANES];
            for (r, &i) in rays.iter_mut().zip(chunk) {
                *r = ray_of(i).unwrap_or(first);
            }
            // The transforms above the hits, when a program applies them (`xform`).
            let mut xf = tc.hit_transforms.then_some([None; LANES]);
            let node = rtx_host::NodeHandle(node);
            let rays = &rays[..chunk.len()];
            let Some(answers) = (tc.packet)(node, rays, occlusion.is_some(), xf.as_mut()) else {
                single.extend_from_slice(chunk);
                continue;
            };
            out.counts.packets += 1;
            for (k, &i) in chunk.iter().enumerate() {
                let lane = &mut lanes[i];
                let Some(mut req) = lane.request.take() else {
                    continue;
                };
                out.counts.rays += 1;
                if let (Some(words), Some(_)) = (occlusion, answers[k]) {
                    for &(w, x) in words {
                        req.payload[w] = x;
                    }
                }
                let transform = xf.and_then(|x| x[k]);
                reached(tc, lane, req, answers[k], &[], transform, out)?;
            }
        }
    }
    lockstep_step(tc, lanes, &mut single, dim, out)?;
    for &i in &single {
        traverse(tc, &mut lanes[i], dim, out)?;
    }
    (out.packed, out.single) = (packed, single);
    Ok(())
}

/// The lanes of `single` whose queries run any hit or intersection programs, traced in
/// lockstep as the recursive `trace` traces a lane group's (`trace::lockstep_lanes`): up to
/// [`LANES`] lanes with the same node, ray type and depth at a time, each in its own slot
/// with its own launch index and payload, each program called once for the lanes whose
/// candidates it decides. Each lane then starts the program its ray reached. The lanes the
/// host does not take so (a Selector, quality `none`, f64 rays), and lone ones, stay in
/// `single`.
fn lockstep_step(
    tc: &TraceCx,
    lanes: &mut [Lane],
    single: &mut Vec<usize>,
    dim: [u32; 3],
    out: &mut TileOut,
) -> Result<(), String> {
    let key = |l: &Lane| {
        let r = l.request.as_ref()?;
        let mode = query_mode(tc, r.ray.ray_type);
        let locks = mode.occlusion.is_none()
            && (mode.filter || !tc.triangle_only)
            && r.ray.precision == ScalarType::F32
            && (l.stack.len() as u32) < tc.max_depth;
        locks.then_some((r.node, r.ray.ray_type, l.stack.len()))
    };
    let mut rest = Vec::new();
    let mut todo: Vec<usize> = std::mem::take(single);
    while let Some(&lead) = todo.first() {
        let Some(k) = key(&lanes[lead]) else {
            rest.push(lead);
            todo.remove(0);
            continue;
        };
        let (mut chunk, mut n) = ([0usize; LANES], 0);
        todo.retain(|&i| {
            if n < LANES && key(&lanes[i]) == Some(k) {
                chunk[n] = i;
                n += 1;
                false
            } else {
                true
            }
        });
        let chunk = &chunk[..n];
        if n < 2 || !lock_chunk(tc, lanes, chunk, k, dim, out)? {
            rest.extend_from_slice(chunk);
        }
    }
    *single = rest;
    Ok(())
}

/// [`lockstep_step`] for one chunk of lanes with key (node, ray type, depth); `false` when
/// the host does not take them so (nothing has run).
fn lock_chunk(
    tc: &TraceCx,
    lanes: &mut [Lane],
    chunk: &[usize],
    (node, ray_type, depth): (u32, u32, usize),
    dim: [u32; 3],
    out: &mut TileOut,
) -> Result<bool, String> {
    let mode = query_mode(tc, ray_type);
    let req = |i: usize| {
        lanes[i]
            .request
            .as_ref()
            .expect("keyed lanes have a request")
    };
    // Slot k holds chunk[k]: its ray, launch index and payload column.
    let words = req(chunk[0]).payload.len();
    let mut traced = [(node, req(chunk[0]).ray); LANES];
    let mut index = [0u32; 3 * LANES];
    let mut payload = take_words(words.max(1) * LANES);
    let mut mask = 0u32;
    for (k, &i) in chunk.iter().enumerate() {
        let r = req(i);
        traced[k] = (node, r.ray);
        for (w, x) in r.payload.iter().enumerate() {
            payload[w * LANES + k] = *x;
        }
        for d in 0..3 {
            index[d * LANES + k] = lanes[i].index[d];
        }
        mask |= bit(k);
    }
    // The chunk's programs run on one fuel count, the least of its lanes', which each lane
    // is then charged (as a lane group of the recursive schedule shares one).
    let fuel = chunk.iter().map(|&i| lanes[i].fuel).min().unwrap_or(0);
    let hc = HostCx::traversal(tc);
    let mut env = Env {
        depth: depth as u32,
        ray_type,
        counts: &mut out.counts,
        ..Env::new(index.as_ptr(), dim, fuel)
    };
    let p = payload.as_mut_ptr() as *mut u8;
    let Some(locked) = lockstep_lanes(tc, &hc, &mut env, &traced, mask, p, mode.filter) else {
        give_words(payload);
        return Ok(false);
    };
    let (left, status) = (env.fuel, env.status);
    if status != 0 {
        give_words(payload);
        return Err(crate::stopped(tc, status, "a lane"));
    }
    for (k, &i) in chunk.iter().enumerate() {
        let lane = &mut lanes[i];
        lane.fuel -= fuel - left;
        let Some(mut req) = lane.request.take() else {
            continue;
        };
        out.counts.rays += 1;
        for (w, x) in req.payload.iter_mut().enumerate() {
            *x = payload[w * LANES + k];
        }
        if let Some((code, detail)) = locked.faults[k] {
            lane.done = true;
            out.faults.push((lane.linear, code, detail));
            give_words(req.payload);
            continue;
        }
        let transform = locked.transforms.and_then(|t| t[k]);
        let attrs = locked.attrs.get(k..).unwrap_or(&[]);
        reached(tc, lane, req, locked.hits[k], attrs, transform, out)?;
    }
    give_words(payload);
    Ok(true)
}

/// Traverses one lane's pending ray, running the compiled programs of its candidates for
/// it, then [`reached`].
fn traverse(tc: &TraceCx, lane: &mut Lane, dim: [u32; 3], out: &mut TileOut) -> Result<(), String> {
    use rtx_ir::opcodes::exception_codes as ec;
    let Some(mut req) = lane.request.take() else {
        return Ok(());
    };
    if lane.stack.len() as u32 > tc.max_depth {
        lane.done = true;
        out.faults.push((lane.linear, ec::STACK_OVERFLOW, [0; 3]));
        give_words(req.payload);
        return Ok(());
    }
    out.counts.rays += 1;
    let ray_type = req.ray.ray_type;
    let words = tc.attr_total.max(1) as usize * LANES;
    let QueryMode { filter, hooked, .. } = query_mode(tc, ray_type);
    // The lane runs in slot 0 of any program traversal calls.
    let mut index = [0u32; 3 * LANES];
    for d in 0..3 {
        index[d * LANES] = lane.index[d];
    }
    let mut payload = take_words(req.payload.len().max(1) * LANES);
    for (w, x) in req.payload.iter().enumerate() {
        payload[w * LANES] = *x;
    }
    let hc = HostCx::traversal(tc);
    let mut env = Env {
        depth: lane.stack.len() as u32,
        ray_type,
        counts: &mut out.counts,
        ..Env::new(index.as_ptr(), dim, lane.fuel)
    };
    let node = rtx_host::NodeHandle(req.node);
    let mut hooks = LaneHooks {
        tc,
        hc: &hc,
        caller: &mut env,
        lane: 0,
        ray_type,
        payload: payload.as_mut_ptr() as *mut u8,
        filter,
        fault: None,
        attrs: if tc.triangle_only {
            Vec::new()
        } else {
            take_words(words)
        },
        transform: None,
    };
    let result = if hooked {
        (tc.query)(node, &req.ray, false, Some(&mut hooks))
    } else {
        (tc.query)(node, &req.ray, false, None)
    };
    let (fault, attrs, transform) = (hooks.fault, hooks.attrs, hooks.transform);
    lane.fuel = env.fuel;
    if env.status != 0 {
        return Err(crate::stopped(tc, env.status, "a lane"));
    }
    for (w, x) in req.payload.iter_mut().enumerate() {
        *x = payload[w * LANES];
    }
    give_words(payload);
    let outcome = match (fault, result) {
        (Some((code, detail)), _) => {
            lane.done = true;
            out.faults.push((lane.linear, code, detail));
            give_words(req.payload);
            Ok(())
        }
        (None, Err(e)) => {
            record_error(tc, lane.index, dim, e.message);
            lane.done = true;
            out.faults.push((lane.linear, 0, [0; 3]));
            give_words(req.payload);
            Ok(())
        }
        (None, Ok(hit)) => reached(tc, lane, req, hit, &attrs, transform, out),
    };
    give_words(attrs);
    outcome
}

/// What a lane's request reached: pushes the activation of the hit or miss program, with
/// the request's payload (as its query left it), or hands the payload straight back when
/// there is none. `attrs` is the query's attribute block (word `w` of the lane's in
/// `attrs[w * LANES]`), which a programmable hit's attributes come from.
fn reached(
    tc: &TraceCx,
    lane: &mut Lane,
    req: Request,
    hit: Option<rtx_host::QueryHit>,
    attrs: &[u32],
    transform: Option<rtx_host::Transform>,
    out: &mut TileOut,
) -> Result<(), String> {
    use rtx_ir::opcodes::exception_codes as ec;
    let ray_type = req.ray.ray_type;
    let (program, with) = match hit {
        None => (tc.ctx.miss_program(ray_type), rtx_core::Scope::default()),
        Some(h) => match material_of(tc.ctx, &h) {
            Ok(m) => (
                tc.ctx.material(m).hit_programs(ray_type).0,
                hit_scope(tc.ctx, h.instance, m),
            ),
            Err(slot) => {
                lane.done = true;
                out.faults.push((
                    lane.linear,
                    ec::MATERIAL_INDEX_OUT_OF_RANGE,
                    [slot, h.primitive, 0],
                ));
                give_words(req.payload);
                return Ok(());
            }
        },
    };
    let Some(program) = program else {
        if let Some(caller) = lane.stack.last_mut() {
            if let Some(old) = caller.returned.replace(req.payload) {
                give_words(old);
            }
        }
        return Ok(());
    };
    let mut a = activation(tc, program, with, ray_type)?;
    a.payload = req.payload;
    a.ray = Some(req.ray);
    a.hit = hit;
    a.tmax = hit.map_or(req.ray.tmax, |h| h.t);
    a.transform = transform;
    if let Some(h) = &hit {
        let inst = tc.ctx.instance(h.instance);
        if matches!(
            tc.ctx.geometry(inst.geometry).kind,
            rtx_host::GeometryKind::Triangles(_)
        ) {
            triangle_attrs(tc.ctx, &tc.triangle_slabs, h, |slab, w| a.attrs[slab] = w);
        } else {
            for (w, x) in a.attrs.iter_mut().enumerate() {
                *x = attrs[w * LANES];
            }
        }
    }
    lane.stack.push(a);
    Ok(())
}

/// Runs state `key` for the lanes `group` (at most [`LANES`]), one per slot.
fn run_step(
    tc: &TraceCx,
    lanes: &mut [Lane],
    group: &[usize],
    key: StateKey,
    dim: [u32; 3],
    out: &mut TileOut,
) -> Result<(), String> {
    let (program, with, ray_type) = key;
    let (st, faults, counts) = (&mut out.st, &mut out.faults, &mut out.counts);
    let (c, bound) = crate::trace::resolve(tc, program, with)?;
    let mut frame = take_frame(c.layout.size);
    let base = frame.as_mut_ptr() as *mut u8;
    let mut index = [0u32; 3 * LANES];
    let mut ray_slabs = crate::slabs::RaySlabs::new(c.reads_f64_ray);
    let mut prim = [0u32; LANES];
    let mut attrs = take_words(tc.attr_total.max(1) as usize * LANES);
    let mut transforms = [None; LANES];
    let pay_words = lanes[group[0]].stack.last().map_or(0, |a| a.payload.len());
    let mut payload = take_words(pay_words.max(1) * LANES);
    // Only the slabs of `cont_slabs` are read (a restore follows a save on every path).
    let mut cont = take_dirty_words(c.cont_size.max(1) as usize * LANES);
    let mut fuel = u64::MAX;
    for slot in 0..LANES {
        let pc = match group.get(slot) {
            Some(&i) => lanes[i].stack.last().map_or(EXIT, |a| a.resume),
            None => EXIT,
        };
        // SAFETY: the PC slab lies inside the frame.
        unsafe { *(base.add(c.layout.pcs as usize + 4 * slot) as *mut i32) = pc };
    }
    for (slot, &i) in group.iter().enumerate() {
        let lane = &lanes[i];
        fuel = fuel.min(lane.fuel);
        for d in 0..3 {
            index[d * LANES + slot] = lane.index[d];
        }
        let a = lane.stack.last().expect("a running lane has an activation");
        for (&w, x) in c.cont_slabs.iter().zip(&a.cont) {
            cont[w as usize * LANES + slot] = *x;
        }
        for (w, x) in a.payload.iter().enumerate() {
            payload[w * LANES + slot] = *x;
        }
        if let (Some(site), Some(ret)) = (a.waiting, &a.returned) {
            let s = c.sites[site as usize];
            for (w, x) in ret.iter().enumerate().take(s.payload_words as usize) {
                let at = s.payload_offset as usize + w * LANES * 4 + 4 * slot;
                // SAFETY: the payload register's slabs lie inside the frame.
                unsafe { *(base.add(at) as *mut u32) = *x };
            }
        }
        if let Some(r) = a.ray {
            ray_slabs.set_ray(slot, &r, a.tmax);
        }
        if let Some(h) = a.hit {
            ray_slabs.set_hit_t(slot, h.t);
            prim[slot] = h.primitive;
        }
        for (w, x) in a.attrs.iter().enumerate() {
            attrs[w * LANES + slot] = *x;
        }
        transforms[slot] = a.transform;
    }
    let owned;
    let xforms: &[u32] = if !c.reads_xform || transforms.iter().all(Option::is_none) {
        &tc.identity
    } else {
        owned = xform_slabs(&transforms);
        &owned
    };
    let mut suspended = Suspended {
        lanes: Default::default(),
        sites: c.sites.as_ptr(),
        n_sites: c.sites.len(),
    };
    let mut hc = HostCx::new(&c.printfs, bound, Some(tc), with);
    let mut env = Env {
        vars: bound.vars.as_ptr(),
        views: bound.views.as_ptr(),
        depth: lanes[group[0]].stack.len() as u32 - 1,
        host: (&mut hc as *mut HostCx).cast(),
        ray: ray_slabs.ray.as_ptr(),
        hit_t: ray_slabs.hit_t.as_ptr(),
        ray64: ray_slabs.wide_ptrs().0,
        hit_t64: ray_slabs.wide_ptrs().1,
        prim: prim.as_ptr(),
        attrs: attrs.as_mut_ptr(),
        payload: payload.as_mut_ptr() as *mut u8,
        ray_type,
        xforms: xforms.as_ptr(),
        cont: cont.as_mut_ptr(),
        suspended: &mut suspended,
        counts,
        ..Env::new(index.as_ptr(), dim, fuel)
    };
    // SAFETY: the frame has the program's layout size, `env` matches `codegen::env`.
    unsafe { (c.func)(base, &mut env) };
    st.steps += 1;
    st.active_lanes += group.len() as u64;
    if env.status != 0 {
        return Err(crate::stopped(tc, env.status, "a lane"));
    }
    let used = fuel - env.fuel;
    for (slot, &i) in group.iter().enumerate() {
        let lane = &mut lanes[i];
        lane.fuel = lane.fuel.saturating_sub(used);
        if let Some((code, detail)) = hc.faults[slot] {
            lane.done = true;
            faults.push((lane.linear, code, detail));
            continue;
        }
        if let Some(req) = suspended.lanes[slot].take() {
            let a = lane
                .stack
                .last_mut()
                .expect("a running lane has an activation");
            a.resume = c.sites[req.site as usize].resume;
            a.waiting = Some(req.site);
            if let Some(old) = a.returned.take() {
                give_words(old);
            }
            for (&w, x) in c.cont_slabs.iter().zip(a.cont.iter_mut()) {
                *x = cont[w as usize * LANES + slot];
            }
            lane.request = Some(req);
            continue;
        }
        // The activation finished: its payload goes back to the caller.
        let mut done = lane.stack.pop().expect("a running lane has an activation");
        let mut words = std::mem::take(&mut done.payload);
        words.resize(pay_words, 0);
        for (w, x) in words.iter_mut().enumerate() {
            *x = payload[w * LANES + slot];
        }
        retire(done);
        match lane.stack.last_mut() {
            Some(caller) => {
                if let Some(old) = caller.returned.replace(words) {
                    give_words(old);
                }
            }
            None => {
                lane.done = true;
                give_words(words);
            }
        }
    }
    give_frame(frame);
    give_words(attrs);
    give_words(payload);
    give_words(cont);
    Ok(())
}
