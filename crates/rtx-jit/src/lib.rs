//! The Cranelift JIT (paper section 7 on CPUs), first slice: ray generation programs without
//! `trace`, compiled to one function over a lane group of [`LANES`] rays with a virtual
//! program counter per lane (see [`codegen`]), launched over the grid in parallel.
//!
//! What it compiles it runs bit-identically to the interpreter (the differential tests
//! check that); what it does not yet compile is a [`JitError`] naming the instruction.
//! Out-of-range buffer accesses stop their lane with BUFFER_INDEX_OUT_OF_RANGE, and the
//! entry's exception program then runs for that launch index on the interpreter.

// Lane-group code indexes several per-half tables at once: index loops are clearer.
#![allow(clippy::needless_range_loop)]

pub mod codegen;
mod sched;

pub use codegen::LANES;
use codegen::{Imports, Layout, EXIT};
use cranelift_codegen::ir::{types, AbiParam, UserFuncName};
use cranelift_codegen::settings::{self, Configurable};
use cranelift_frontend::FunctionBuilderContext;
use cranelift_jit::{JITBuilder, JITModule};
use cranelift_module::{default_libcall_names, Linkage, Module as _};
use rayon::prelude::*;
use rtx_host::{
    Binding, Buffer, Context, Executor, HostError, LaunchPlan, LaunchRange, LaunchStats, Object,
    Place, RunCounts, Value,
};
use rtx_ir::{BufferId, ProgId, ProgramKind, ScalarType, TextureId, Type, Verified};
pub use sched::{SchedStats, Schedule};
use std::sync::Mutex;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq)]
pub struct JitError(pub String);

impl std::fmt::Display for JitError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl From<HostError> for JitError {
    fn from(e: HostError) -> JitError {
        JitError(e.message)
    }
}

/// The environment of one lane group's call; `codegen::env` takes its field offsets.
#[repr(C)]
pub(crate) struct Env {
    launch_index: *const u32,
    launch_dim: [u32; 4],
    vars: *const u8,
    fuel: u64,
    status: u32,
    /// `trace` nesting: 0 in ray generation.
    depth: u32,
    host: *mut HostCx<'static>,
    /// Hit and miss programs: the ray (8 slabs: origin, direction, tmin, tmax).
    ray: *const u32,
    hit_t: *const u32,
    prim: *const u32,
    /// The attribute slabs (see `Compiled::attr_slabs`).
    attrs: *mut u32,
    /// The caller's payload register slabs.
    payload: *mut u8,
    ray_type: u32,
    _pad: u32,
    /// Any hit programs: per lane 0 accept, 1 ignore, 2 terminate.
    decision: *mut u32,
    /// Intersection programs: the candidates' protocol state.
    isect: *mut IsectCx,
    /// Each lane's transform for `xform` (see `xform_slabs`).
    xforms: *const u32,
    /// The continuation frame staging area: one slab per byte of the frame.
    cont: *mut u32,
    /// Scheduled mode: where suspended lanes leave their trace requests.
    suspended: *mut sched::Suspended,
    /// The lane group's counters (shared by every call it makes, so no atomics).
    counts: *mut CallCounts,
}

impl Env {
    /// An environment for `launch_index` slabs in a launch of `dim` with `fuel`; every other
    /// field empty, for the caller to fill in what its program reads.
    fn new(launch_index: *const u32, dim: [u32; 3], fuel: u64) -> Env {
        Env {
            launch_index,
            launch_dim: [dim[0], dim[1], dim[2], 0],
            vars: std::ptr::null(),
            fuel,
            status: 0,
            depth: 0,
            host: std::ptr::null_mut(),
            ray: std::ptr::null(),
            hit_t: std::ptr::null(),
            prim: std::ptr::null(),
            attrs: std::ptr::null_mut(),
            payload: std::ptr::null_mut(),
            ray_type: 0,
            _pad: 0,
            decision: std::ptr::null_mut(),
            isect: std::ptr::null_mut(),
            xforms: std::ptr::null(),
            cont: std::ptr::null_mut(),
            suspended: std::ptr::null_mut(),
            counts: std::ptr::null_mut(),
        }
    }
}

impl<'a> HostCx<'a> {
    /// The host context of a program running with `bound`'s bindings.
    fn new(
        printfs: &'a [codegen::PrintfSite],
        bound: &'a Bound<'a>,
        trace: Option<&'a TraceCx<'a>>,
    ) -> HostCx<'a> {
        HostCx {
            printfs,
            buffers: &bound.buffers,
            read: &bound.read,
            textures: &bound.textures,
            faults: [None; LANES],
            trace,
        }
    }
}

/// Rays traced and compiled program calls made from the host: hit and miss programs in
/// recursive mode (with their active lanes), any hit and intersection programs from
/// traversal.
#[derive(Clone, Copy, Debug, Default)]
struct CallCounts {
    rays: u64,
    hit_calls: u64,
    hit_lanes: u64,
    traversal_calls: u64,
}

impl CallCounts {
    fn merge_into(&self, total: &Mutex<CallCounts>) {
        let mut t = total.lock().unwrap_or_else(|p| p.into_inner());
        t.rays += self.rays;
        t.hit_calls += self.hit_calls;
        t.hit_lanes += self.hit_lanes;
        t.traversal_calls += self.traversal_calls;
    }
}

/// The transforms of a lane group as `xform` reads them: 24 slabs of f32, the 3x4
/// row-major object-to-world matrix then the world-to-object one (identity for `None`).
fn xform_slabs(xf: &[Option<rtx_host::Transform>; LANES]) -> Vec<u32> {
    let mut out = vec![0u32; 24 * LANES];
    for (lane, t) in xf.iter().enumerate() {
        let t = t.unwrap_or(rtx_core::Transform::IDENTITY);
        for (m, mat) in [t.object_to_world, t.world_to_object].iter().enumerate() {
            for i in 0..3 {
                for j in 0..4 {
                    out[(m * 12 + i * 4 + j) * LANES + lane] = (mat[i][j] as f32).to_bits();
                }
            }
        }
    }
    out
}

/// The intersection protocol's state for the lanes of one intersection program's run
/// (see `ir-spec/README.md`, "The intersection protocol").
struct IsectCx {
    /// The object-space ray of each lane's candidate; its tmax is the closest distance at
    /// the candidate's start.
    rays: [Option<rtx_host::Ray>; LANES],
    instance: [rtx_host::InstanceHandle; LANES],
    primitive: [u32; LANES],
    transform: [Option<rtx_host::Transform>; LANES],
    /// The closest distance accepted so far (shrinks as reports are accepted).
    tmax: [f64; LANES],
    /// What `potential_intersection` opened and no report has consumed yet.
    pending: [Option<f64>; LANES],
    /// The last accepted report: distance and material slot.
    accepted: [Option<(f64, u32)>; LANES],
    terminated: u32,
    ray_type: u32,
    payload: *mut u8,
    /// The pending attribute slabs (the intersection program's `env.attrs`) and the
    /// accepted hit's copy of them.
    pending_attrs: *const u32,
    committed: Vec<u32>,
}

/// What host calls need: the buffers and textures bound for the program, where faults go,
/// and for `trace` the launch's tracing context.
struct HostCx<'a> {
    /// The calling program's `printf` sites.
    printfs: &'a [codegen::PrintfSite],
    buffers: &'a [Option<&'a Buffer>],
    read: &'a [Option<&'a [u8]>],
    textures: &'a [Option<(&'a rtx_host::TextureSampler, &'a Buffer)>],
    /// Per lane: (exception code, detail) when it faulted.
    faults: [Option<(u32, [u32; 3])>; LANES],
    trace: Option<&'a TraceCx<'a>>,
}

/// A closest-hit (false) or any-hit (true) query of the host's structures.
type Query<'q> = rtx_host::Queries<'q>;

/// What `trace` needs: the scene, its queries, and the compiled hit and miss programs.
struct TraceCx<'a> {
    ctx: &'a Context,
    query: &'a Query<'a>,
    programs: rustc_hash::FxHashMap<ProgId, std::sync::Arc<Compiled>>,
    max_depth: u32,
    /// Slabs of the module's attribute block (the same in every program).
    attr_total: u32,
    triangle_slabs: TriangleSlabs,
    /// No programmable geometry: queries need no intersection hooks.
    triangle_only: bool,
    /// Some Transform node exists: queries record each hit's transform.
    has_transforms: bool,
    /// Per ray type: whether candidates need the any hit filter (an any hit program, or a
    /// material slot some instance lacks).
    filter_needed: Vec<bool>,
    /// Any hit programs that only store constants into the payload and terminate: the
    /// words they store (see `codegen::constant_any_hit`), applied without a call.
    constant_any_hit: rustc_hash::FxHashMap<ProgId, Vec<(usize, u32)>>,
    /// Bindings per scope chain, resolved before the launch (they cannot change during it),
    /// so that calls look them up without a lock.
    bound: rustc_hash::FxHashMap<ChainKey, Bound<'a>>,
    error: Mutex<Option<String>>,
    /// When the launch's time limit runs out (`Config::time_limit`), and the limit.
    deadline: Option<(Instant, Duration)>,
    /// What every lane group counted, merged when each finishes.
    counts: Mutex<CallCounts>,
    /// `xform_slabs` of lanes without a transform.
    identity: Vec<u32>,
}

type EntryFn = unsafe extern "C" fn(*mut u8, *mut Env);

/// A compiled program.
pub struct Compiled {
    _module: JITModule,
    func: EntryFn,
    layout: Layout,
    /// The variable block's layout: see [`var_slots`].
    var_slots: Vec<codegen::VarSlot>,
    vars_size: usize,
    /// First slab of each attribute in the attribute block, and the block's slab count.
    attr_slabs: Vec<Option<u32>>,
    attr_total: u32,
    pub compile_time: Duration,
    /// Cranelift IR instructions in the function.
    pub clif_insts: usize,
    /// The function in Cranelift's text form (`rtxc compile --emit clif`).
    pub clif: String,
    /// The machine code's listing, when compiled by [`compile_listing`].
    pub asm: Option<String>,
    printfs: Vec<codegen::PrintfSite>,
    /// Compiled for the scheduler: its trace sites, by the index `rtx_suspend` receives.
    sites: Vec<codegen::TraceSite>,
    /// Bytes of the continuation frame (`continuation N`), so slabs of staging.
    cont_size: u32,
}

// SAFETY: the code and the module's memory are immutable once finalized.
unsafe impl Send for Compiled {}
unsafe impl Sync for Compiled {}

fn index_of(idx: *const u32, lane: usize, dims: u8) -> [u32; 3] {
    let mut i = [0u32; 3];
    for (d, x) in i.iter_mut().enumerate().take(dims as usize) {
        // SAFETY: the JIT wrote `dims` slabs of LANES u32 at `idx`.
        *x = unsafe { *idx.add(d * LANES + lane) };
    }
    i
}

/// Calls `f(lane, element byte offset)` for each lane in `mask` whose index is inside the
/// buffer, and records BUFFER_INDEX_OUT_OF_RANGE for the others; returns those lanes.
fn each_lane(
    hc: &mut HostCx,
    b: &Buffer,
    mask: u32,
    idx: *const u32,
    mut f: impl FnMut(usize, usize),
) -> u32 {
    let mut fault = 0;
    for lane in 0..LANES {
        if mask & (1 << lane) == 0 {
            continue;
        }
        let i = index_of(idx, lane, b.dimensions());
        match b.offset(i) {
            Some(o) => f(lane, o * b.element_size()),
            None => {
                fault |= 1 << lane;
                hc.faults[lane] = Some((
                    rtx_ir::opcodes::exception_codes::BUFFER_INDEX_OUT_OF_RANGE,
                    i,
                ));
            }
        }
    }
    fault
}

/// Status a compiled program leaves in `Env::status` when it stopped early.
pub(crate) const STATUS_OUT_OF_FUEL: u32 = 1;
pub(crate) const STATUS_TIME_LIMIT: u32 = 2;

/// Every `TIME_CHECK_INTERVAL` block steps: whether the launch is past its time limit
/// (then the first program to notice records the message). `program` is the running
/// program's index.
extern "C" fn host_poll(env: *mut Env, program: u32, _: u32, _: *const u32, _: *mut u32) -> u32 {
    // SAFETY: `env` and its host context outlive the call (the driver owns both).
    let Some(tc) = (unsafe { (*env).host.as_ref() }).and_then(|hc| hc.trace) else {
        return 0;
    };
    let Some((deadline, limit)) = tc.deadline else {
        return 0;
    };
    if Instant::now() < deadline {
        return 0;
    }
    let mut e = tc.error.lock().unwrap_or_else(|p| p.into_inner());
    if e.is_none() {
        let name = tc
            .ctx
            .module()
            .programs
            .get(program as usize)
            .map_or("?", |p| p.name.as_str());
        *e = Some(rtx_core::time_limit_message(limit, name));
    }
    1
}

/// The error of a program that stopped with `status` (non-zero): the time limit's message
/// when that stopped it, else running out of fuel.
fn stopped(tc: &TraceCx, status: u32, what: &str) -> String {
    if status == STATUS_TIME_LIMIT {
        if let Some(e) = tc.error.lock().unwrap_or_else(|p| p.into_inner()).clone() {
            return e;
        }
    }
    format!(
        "out of fuel: {what} ran more than {} block steps (a runaway loop?)",
        tc.ctx.config.interp.fuel
    )
}

extern "C" fn host_ld_buf(
    env: *mut Env,
    buf: u32,
    mask: u32,
    idx: *const u32,
    out: *mut u32,
) -> u32 {
    // SAFETY: `env` and its host context outlive the call (the driver owns both).
    let hc = unsafe { &mut *(*env).host };
    let Some(b) = hc.buffers.get(buf as usize).copied().flatten() else {
        return mask;
    };
    let guard;
    let data: &[u8] = match hc.read.get(buf as usize).copied().flatten() {
        Some(d) => d,
        None => {
            guard = b.map();
            &guard
        }
    };
    let comps = b.element_size() / 4;
    each_lane(hc, b, mask, idx, |lane, at| {
        for c in 0..comps {
            let a = at + 4 * c;
            let w = u32::from_le_bytes([data[a], data[a + 1], data[a + 2], data[a + 3]]);
            // SAFETY: the scratch area holds 4 slabs of LANES u32 after the index.
            unsafe { *out.add(c * LANES + lane) = w };
        }
    })
}

extern "C" fn host_st_buf(
    env: *mut Env,
    buf: u32,
    mask: u32,
    idx: *const u32,
    val: *const u32,
) -> u32 {
    // SAFETY: as in `host_ld_buf`.
    let hc = unsafe { &mut *(*env).host };
    let Some(b) = hc.buffers.get(buf as usize).copied().flatten() else {
        return mask;
    };
    let mut data = b.map_mut();
    let comps = b.element_size() / 4;
    each_lane(hc, b, mask, idx, |lane, at| {
        for c in 0..comps {
            // SAFETY: the JIT wrote the value's slabs after the index.
            let w = unsafe { *val.add(c * LANES + lane) };
            data[at + 4 * c..at + 4 * c + 4].copy_from_slice(&w.to_le_bytes());
        }
    })
}

/// Atomics, lane by lane in lane order, with the interpreter's arithmetic; `bufop` is the
/// buffer id with the operation in its top byte (add, min, max, exch, cas).
extern "C" fn host_atom(
    env: *mut Env,
    bufop: u32,
    mask: u32,
    idx: *const u32,
    val: *mut u32,
) -> u32 {
    use rtx_core::value::{binop, BinOp};
    use rtx_core::Scalar;
    // SAFETY: as in `host_ld_buf`.
    let hc = unsafe { &mut *(*env).host };
    let (buf, op) = (bufop & 0xFF_FFFF, bufop >> 24);
    let Some(b) = hc.buffers.get(buf as usize).copied().flatten() else {
        return mask;
    };
    let elem = match b.element_type() {
        Type::Scalar(s) => s,
        _ => return mask,
    };
    let mut data = b.map_mut();
    each_lane(hc, b, mask, idx, |lane, at| {
        // SAFETY: the JIT wrote the operand slabs after the index; slab 5 takes the result.
        let (a, c) = unsafe { (*val.add(lane), *val.add(LANES + lane)) };
        let w = u32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]);
        let (o, a, c) = (
            Scalar::from_bits(elem, w as u64),
            Scalar::from_bits(elem, a as u64),
            Scalar::from_bits(elem, c as u64),
        );
        let new = match op {
            0 => binop(BinOp::Add, o, a),
            1 => binop(BinOp::Min, o, a),
            2 => binop(BinOp::Max, o, a),
            3 => a,
            _ => {
                if o == a {
                    c
                } else {
                    o
                }
            }
        };
        data[at..at + 4].copy_from_slice(&(new.bits() as u32).to_le_bytes());
        // SAFETY: the scratch area holds 4 slabs of LANES u32 after the index; slab 2 takes the old values.
        unsafe { *val.add(2 * LANES + lane) = w };
    })
}

/// `tex`: samples the bound sampler for each masked lane.
extern "C" fn host_tex(
    env: *mut Env,
    tex: u32,
    mask: u32,
    coord: *const u32,
    out: *mut u32,
) -> u32 {
    // SAFETY: as in `host_ld_buf`.
    let hc = unsafe { &mut *(*env).host };
    let Some((s, b)) = hc.textures.get(tex as usize).copied().flatten() else {
        return 0;
    };
    let dims = b.dimensions() as usize;
    for lane in 0..LANES {
        if mask & (1 << lane) == 0 {
            continue;
        }
        let mut c = [0f32; 3];
        for (d, x) in c.iter_mut().enumerate().take(dims) {
            // SAFETY: the JIT wrote one slab per coordinate.
            *x = f32::from_bits(unsafe { *coord.add(d * LANES + lane) });
        }
        let v = rtx_host::buffer::sample(s, b, c);
        for (k, l) in v.lanes().iter().enumerate() {
            // SAFETY: four result slabs follow.
            unsafe { *out.add(k * LANES + lane) = l.bits() as u32 };
        }
    }
    0
}

/// `sin`, `cos`, `exp`, `log` and `pow` on f32: `code` is the operation in its low byte
/// (in that order) and the component count above; operands in slabs 0 to 3 (and 4 to 7 for
/// `pow`'s exponent), results to `out`.
extern "C" fn host_math(_: *mut Env, code: u32, mask: u32, x: *const u32, out: *mut u32) -> u32 {
    use rtx_core::value::{binop, unop, BinOp, UnOp};
    use rtx_core::Scalar;
    let (op, n) = (code & 0xFF, (code >> 8) as usize);
    for lane in 0..LANES {
        if mask & (1 << lane) == 0 {
            continue;
        }
        for k in 0..n {
            // SAFETY: the JIT wrote the operand slabs and reads the result slabs.
            let a = Scalar::F32(f32::from_bits(unsafe { *x.add(k * LANES + lane) }));
            let r = match op {
                0 => unop(UnOp::Sin, a),
                1 => unop(UnOp::Cos, a),
                2 => unop(UnOp::Exp, a),
                3 => unop(UnOp::Log, a),
                _ => {
                    // SAFETY: the JIT wrote the second operand's slabs 4 slabs after the first's.
                    let b = f32::from_bits(unsafe { *x.add((4 + k) * LANES + lane) });
                    binop(BinOp::Pow, a, Scalar::F32(b))
                }
            };
            // SAFETY: one result slab per component, written for the masked lanes only.
            unsafe { *out.add(k * LANES + lane) = r.bits() as u32 };
        }
    }
    0
}

/// `printf`: for each masked lane that the launch's printf filter lets through, formats
/// the arguments (their components in slabs, one after another) as the interpreter does and
/// sends the line to the context's print sink.
extern "C" fn host_printf(
    env: *mut Env,
    site: u32,
    mask: u32,
    args: *const u32,
    _: *mut u32,
) -> u32 {
    use rtx_core::Scalar;
    use rtx_interp::PrintFilter;
    // SAFETY: the env and host context outlive the call.
    let env_ref = unsafe { &*env };
    let hc = unsafe { &*env_ref.host };
    let (Some(tc), Some(p)) = (hc.trace, hc.printfs.get(site as usize)) else {
        return 0;
    };
    let filter = &tc.ctx.config.interp.printf;
    if *filter == PrintFilter::Off {
        return 0;
    }
    let m = tc.ctx.module();
    for lane in 0..LANES {
        if mask & (1 << lane) == 0 {
            continue;
        }
        let index = index_of(env_ref.launch_index, lane, 3);
        if let PrintFilter::Index(i) = filter {
            if *i != index {
                continue;
            }
        }
        let mut slab = 0usize;
        // SAFETY: the JIT wrote one slab per argument component.
        let mut word = || {
            let w = unsafe { *args.add(slab * LANES + lane) };
            slab += 1;
            w
        };
        let mut scalar = |s: ScalarType| {
            let w = word();
            match s {
                ScalarType::Pred => Scalar::Pred(w != 0),
                s => Scalar::from_bits(s, w as u64),
            }
        };
        let values: Vec<Value> = p
            .types
            .iter()
            .map(|ty| match *ty {
                Type::Scalar(s) => Value::S(scalar(s)),
                Type::Vector(s, n) => {
                    Value::from_lanes(&(0..n).map(|_| scalar(s)).collect::<Vec<_>>())
                }
                Type::Node => Value::Node(scalar(ScalarType::U32).bits() as u32),
                Type::Struct(_) => Value::zero(*ty, &m.structs),
            })
            .collect();
        let mut out = String::new();
        let mut parts = p.format.split("{}");
        out.push_str(parts.next().unwrap_or(""));
        for (k, part) in parts.enumerate() {
            if let Some(v) = values.get(k) {
                out.push_str(&rtx_core::value::display(v));
            }
            out.push_str(part);
        }
        match &tc.ctx.config.print {
            Some(f) => f(&out),
            None => println!("{out}"),
        }
    }
    0
}

/// `throw`: every masked lane stops with its code (codes below 1024 are INVALID_USER_CODE,
/// with the code as the detail, as the interpreter defines).
extern "C" fn host_throw(
    env: *mut Env,
    _: u32,
    mask: u32,
    _: *const u32,
    codes: *const u32,
) -> u32 {
    use rtx_ir::opcodes::exception_codes as ec;
    // SAFETY: as in `host_ld_buf`.
    let hc = unsafe { &mut *(*env).host };
    for lane in 0..LANES {
        if mask & (1 << lane) != 0 {
            // SAFETY: the JIT wrote one slab of codes.
            let code = unsafe { *codes.add(lane) };
            hc.faults[lane] = Some(if code < ec::USER_EXCEPTION_BASE {
                (ec::INVALID_USER_CODE, [code, 0, 0])
            } else {
                (code, [0; 3])
            });
        }
    }
    mask
}

fn var_words(ty: Type) -> Option<usize> {
    match ty {
        Type::Scalar(ScalarType::F32 | ScalarType::I32 | ScalarType::U32 | ScalarType::Pred) => {
            Some(1)
        }
        Type::Vector(ScalarType::F32 | ScalarType::I32 | ScalarType::U32, n) => Some(n as usize),
        Type::Node => Some(1),
        _ => None,
    }
}

/// The variable block of every program of `m`: one slot per distinct read, a variable with
/// the scopes the read searches (`ld.var` searches all of them, `ld.scoped` those it lists),
/// so that each read finds what the plan resolves for exactly that search. The layout is
/// the module's, not a program's, so one block per place serves whichever program runs.
fn var_slots(m: &rtx_ir::Module) -> (Vec<codegen::VarSlot>, usize) {
    let mut reads: Vec<(rtx_ir::VarId, rtx_ir::ScopeSet)> = Vec::new();
    for p in &m.programs {
        for inst in p.blocks.iter().flat_map(|b| &b.insts) {
            if let Some(r) = codegen::var_read(inst) {
                if !reads.contains(&r) {
                    reads.push(r);
                }
            }
        }
    }
    reads.sort_by_key(|(v, set)| (v.index(), set.0));
    let mut off = 0u32;
    let mut slots = Vec::new();
    for (v, set) in reads {
        if let Some(w) = var_words(m.variables[v.index()].ty) {
            slots.push(codegen::VarSlot {
                var: v,
                scopes: set,
                offset: off,
            });
            off += 4 * w as u32;
        }
    }
    (slots, off as usize)
}

/// Compiles program `p` of `v` (ray generation, closest hit or miss), with `xform`
/// unsupported (no scene says there are no transforms).
pub fn compile(v: &Verified, p: ProgId) -> Result<Compiled, JitError> {
    compile_with(v, p, false)
}

/// Compiles program `p`; with `no_transforms`, `xform` is the identity.
pub fn compile_with(v: &Verified, p: ProgId, no_transforms: bool) -> Result<Compiled, JitError> {
    compile_for(v, p, no_transforms, false, false)
}

/// [`compile_with`], also keeping the machine code's listing (`Compiled::asm`).
pub fn compile_listing(v: &Verified, p: ProgId, no_transforms: bool) -> Result<Compiled, JitError> {
    compile_for(v, p, no_transforms, false, true)
}

/// Compiles program `p`; with `scheduled`, `trace` suspends the lane for the scheduler
/// (the program must be in continuation form).
fn compile_for(
    v: &Verified,
    p: ProgId,
    no_transforms: bool,
    scheduled: bool,
    disasm: bool,
) -> Result<Compiled, JitError> {
    let start = Instant::now();
    let m = v.module();
    let prog = m.program(p);
    if !matches!(
        prog.kind,
        ProgramKind::RayGen
            | ProgramKind::ClosestHit
            | ProgramKind::AnyHit
            | ProgramKind::Miss
            | ProgramKind::Intersection
    ) {
        return Err(JitError(format!(
            "@{}: the JIT compiles ray generation, intersection, closest hit, any hit and miss programs only so far",
            prog.name
        )));
    }
    let mut attr_slabs = vec![None; m.attributes.len()];
    let mut attr_total = 0u32;
    for (i, a) in m.attributes.iter().enumerate() {
        if let Some(w) = var_words(a.ty) {
            attr_slabs[i] = Some(attr_total);
            attr_total += w as u32;
        }
    }
    let layout = codegen::layout(m, prog).map_err(|e| JitError(format!("@{}: {e}", prog.name)))?;
    let (var_slots, vars_size) = var_slots(m);
    let mut fb = settings::builder();
    let set = |fb: &mut settings::Builder, k: &str, v: &str| {
        fb.set(k, v)
            .map_err(|e| JitError(format!("cranelift setting {k}: {e}")))
    };
    set(&mut fb, "opt_level", "speed")?;
    set(&mut fb, "is_pic", "false")?;
    // Every float operation that computes a NaN gives the canonical NaN, as the interpreter
    // does (`ir-spec/semantics.md`): which operand's NaN an x86 instruction propagates
    // depends on the operand order Cranelift chose, which is no rule.
    set(&mut fb, "enable_nan_canonicalization", "true")?;
    set(
        &mut fb,
        "enable_verifier",
        if cfg!(debug_assertions) {
            "true"
        } else {
            "false"
        },
    )?;
    let isa = cranelift_native::builder()
        .map_err(|e| JitError(format!("this CPU is not supported by Cranelift: {e}")))?
        .finish(settings::Flags::new(fb))
        .map_err(|e| JitError(format!("cranelift ISA: {e}")))?;
    let mut jb = JITBuilder::with_isa(isa, default_libcall_names());
    jb.symbol("rtx_ld_buf", host_ld_buf as *const u8);
    jb.symbol("rtx_st_buf", host_st_buf as *const u8);
    jb.symbol("rtx_throw", host_throw as *const u8);
    jb.symbol("rtx_atom", host_atom as *const u8);
    jb.symbol("rtx_tex", host_tex as *const u8);
    jb.symbol("rtx_trace", host_trace as *const u8);
    jb.symbol("rtx_potential", host_potential as *const u8);
    jb.symbol("rtx_report", host_report as *const u8);
    jb.symbol("rtx_suspend", sched::host_suspend as *const u8);
    jb.symbol("rtx_math", host_math as *const u8);
    jb.symbol("rtx_printf", host_printf as *const u8);
    jb.symbol("rtx_poll", host_poll as *const u8);
    let mut module = JITModule::new(jb);
    let ptr = types::I64;
    let mut host_sig = module.make_signature();
    for t in [ptr, types::I32, types::I32, ptr, ptr] {
        host_sig.params.push(AbiParam::new(t));
    }
    host_sig.returns.push(AbiParam::new(types::I32));
    let err = |e: cranelift_module::ModuleError| JitError(format!("cranelift: {e}"));
    let ld = module
        .declare_function("rtx_ld_buf", Linkage::Import, &host_sig)
        .map_err(err)?;
    let st = module
        .declare_function("rtx_st_buf", Linkage::Import, &host_sig)
        .map_err(err)?;
    let th = module
        .declare_function("rtx_throw", Linkage::Import, &host_sig)
        .map_err(err)?;
    let at = module
        .declare_function("rtx_atom", Linkage::Import, &host_sig)
        .map_err(err)?;
    let tx = module
        .declare_function("rtx_tex", Linkage::Import, &host_sig)
        .map_err(err)?;
    let tr = module
        .declare_function("rtx_trace", Linkage::Import, &host_sig)
        .map_err(err)?;
    let po = module
        .declare_function("rtx_potential", Linkage::Import, &host_sig)
        .map_err(err)?;
    let rp = module
        .declare_function("rtx_report", Linkage::Import, &host_sig)
        .map_err(err)?;
    let su = module
        .declare_function("rtx_suspend", Linkage::Import, &host_sig)
        .map_err(err)?;
    let ma = module
        .declare_function("rtx_math", Linkage::Import, &host_sig)
        .map_err(err)?;
    let pf = module
        .declare_function("rtx_printf", Linkage::Import, &host_sig)
        .map_err(err)?;
    let pl = module
        .declare_function("rtx_poll", Linkage::Import, &host_sig)
        .map_err(err)?;
    let mut sig = module.make_signature();
    sig.params.push(AbiParam::new(ptr));
    sig.params.push(AbiParam::new(ptr));
    let fid = module
        .declare_function(&prog.name, Linkage::Local, &sig)
        .map_err(err)?;
    let mut ctx = module.make_context();
    ctx.func.name = UserFuncName::user(0, fid.as_u32());
    let ld_ref = module.declare_func_in_func(ld, &mut ctx.func);
    let st_ref = module.declare_func_in_func(st, &mut ctx.func);
    let th_ref = module.declare_func_in_func(th, &mut ctx.func);
    let at_ref = module.declare_func_in_func(at, &mut ctx.func);
    let tx_ref = module.declare_func_in_func(tx, &mut ctx.func);
    let tr_ref = module.declare_func_in_func(tr, &mut ctx.func);
    let po_ref = module.declare_func_in_func(po, &mut ctx.func);
    let rp_ref = module.declare_func_in_func(rp, &mut ctx.func);
    let su_ref = module.declare_func_in_func(su, &mut ctx.func);
    let ma_ref = module.declare_func_in_func(ma, &mut ctx.func);
    let pf_ref = module.declare_func_in_func(pf, &mut ctx.func);
    let pl_ref = module.declare_func_in_func(pl, &mut ctx.func);
    let imports = Imports {
        var_slots: var_slots.clone(),
        ld_buf: ld_ref,
        st_buf: st_ref,
        throw: th_ref,
        atom: at_ref,
        tex: tx_ref,
        trace: tr_ref,
        potential: po_ref,
        report: rp_ref,
        suspend: su_ref,
        math: ma_ref,
        printf: pf_ref,
        poll: pl_ref,
        scheduled,
        attr_slabs: attr_slabs.clone(),
        no_transforms,
    };
    let mut fctx = FunctionBuilderContext::new();
    let target = module.target_config();
    let (sites, printfs) =
        codegen::build(m, prog, &layout, &mut ctx.func, &mut fctx, &imports, target)
            .map_err(JitError)?;
    let clif_insts = ctx.func.dfg.num_insts();
    let clif = ctx.func.display().to_string();
    ctx.set_disasm(disasm);
    module.define_function(fid, &mut ctx).map_err(|e| {
        JitError(format!(
            "@{}: cranelift could not compile it: {e:?}",
            prog.name
        ))
    })?;
    let asm = ctx.compiled_code().and_then(|c| c.vcode.clone());
    module.finalize_definitions().map_err(err)?;
    let code = module.get_finalized_function(fid);
    // SAFETY: the function was built with exactly this signature.
    let func: EntryFn = unsafe { std::mem::transmute::<*const u8, EntryFn>(code) };
    Ok(Compiled {
        _module: module,
        func,
        layout,
        var_slots,
        vars_size,
        attr_slabs,
        attr_total,
        compile_time: start.elapsed(),
        clif_insts,
        clif,
        asm,
        printfs,
        sites,
        cont_size: prog.continuation.unwrap_or(0),
    })
}

/// Why a program was compiled, and what it cost (`rtxc render --explain-recompile`).
#[derive(Clone, Debug)]
pub struct CompileEvent {
    pub program: String,
    pub reason: String,
    pub time: Duration,
}

/// (module fingerprint, program, `xform` is the identity, compiled for the scheduler).
type CacheKey = (u64, ProgId, bool, bool);

/// Compiled programs kept across launches, keyed by the module's text and the
/// specialisation key (whether `xform` is the identity because the scene has no Transform
/// node). Variable values are not part of the key: changing one never recompiles.
#[derive(Default)]
pub struct Cache {
    entries: Mutex<std::collections::HashMap<CacheKey, std::sync::Arc<Compiled>>>,
    /// The continuation form of each module (by the original's fingerprint), with its own
    /// fingerprint.
    split: Mutex<std::collections::HashMap<u64, (Verified, u64)>>,
    events: Mutex<Vec<CompileEvent>>,
    hits: std::sync::atomic::AtomicU64,
}

/// The module's fingerprint: a hash of its printed text.
fn fingerprint(v: &Verified) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    rtx_ir::print_module(v.module()).hash(&mut h);
    h.finish()
}

impl Cache {
    pub fn new() -> Cache {
        Cache::default()
    }

    /// Program `p` compiled for this specialisation, from the cache when it is there.
    pub fn get(
        &self,
        v: &Verified,
        fp: u64,
        p: ProgId,
        no_transforms: bool,
    ) -> Result<std::sync::Arc<Compiled>, JitError> {
        self.get_for(v, fp, p, no_transforms, false)
    }

    /// `v` after `split-continuations`, which the scheduler runs, and its fingerprint.
    fn continuation_form(&self, v: &Verified) -> Result<(Verified, u64), JitError> {
        let fp = fingerprint(v);
        if let Some(x) = self
            .split
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&fp)
        {
            return Ok(x.clone());
        }
        let out = rtx_passes::run(
            v,
            &["split-continuations"],
            &rtx_passes::Options::default(),
            |_, _| {},
        )
        .map_err(|e| JitError(format!("splitting continuations: {e}")))?;
        let sfp = fingerprint(&out.module);
        let x = (out.module, sfp);
        self.split
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(fp, x.clone());
        Ok(x)
    }

    fn get_for(
        &self,
        v: &Verified,
        fp: u64,
        p: ProgId,
        no_transforms: bool,
        scheduled: bool,
    ) -> Result<std::sync::Arc<Compiled>, JitError> {
        let key = (fp, p, no_transforms, scheduled);
        let reason = {
            let entries = self.entries.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(c) = entries.get(&key) {
                self.hits.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                return Ok(c.clone());
            }
            let name = &v.module().program(p).name;
            if entries.contains_key(&(fp, p, !no_transforms, scheduled)) {
                if no_transforms {
                    "the scene no longer has Transform nodes, so `xform` becomes the identity"
                        .to_string()
                } else {
                    "the scene now has Transform nodes, so `xform` reads each hit's transform"
                        .to_string()
                }
            } else if entries.keys().any(|k| k.0 != fp) && !entries.is_empty() {
                format!("the module changed (@{name} is not cached for its new text)")
            } else {
                "first use".to_string()
            }
        };
        let c = std::sync::Arc::new(compile_for(v, p, no_transforms, scheduled, false)?);
        self.events
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(CompileEvent {
                program: v.module().program(p).name.clone(),
                reason,
                time: c.compile_time,
            });
        self.entries
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key, c.clone());
        Ok(c)
    }

    /// Every compile so far, in order.
    pub fn events(&self) -> Vec<CompileEvent> {
        self.events
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// How many requests the cache answered without compiling.
    pub fn hits(&self) -> u64 {
        self.hits.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// A place as the JIT's calls name it: the program, and for hit and intersection programs
/// the geometry instance with the material or the geometry it runs with.
type ChainKey = (ProgId, Option<(rtx_host::InstanceHandle, Object)>);

fn chain_key(place: &Place) -> ChainKey {
    let s = &place.scope;
    let with = s.geometry_instance.map(|i| {
        let o = match (s.material, s.geometry) {
            (Some(m), _) => Object::Material(rtx_host::MaterialHandle(m)),
            (None, g) => Object::Geometry(rtx_host::GeometryHandle(g.unwrap_or(0))),
        };
        (rtx_host::InstanceHandle(i), o)
    });
    (place.program, with)
}

/// Every place of the plan whose program the JIT runs, bound.
fn bind_all<'c>(
    ctx: &'c Context,
    plan: &LaunchPlan,
    c: &Compiled,
    programs: &rustc_hash::FxHashMap<ProgId, std::sync::Arc<Compiled>>,
) -> rustc_hash::FxHashMap<ChainKey, Bound<'c>> {
    plan.places
        .iter()
        .filter(|pl| programs.contains_key(&pl.program))
        .map(|pl| (chain_key(pl), bind(ctx, plan, c, pl)))
        .collect()
}

/// A program's variables, buffers and textures for one scope chain.
struct Bound<'c> {
    vars: Vec<u8>,
    buffers: Vec<Option<&'c Buffer>>,
    /// The contents of the buffers declared `read`, mapped once for the whole launch
    /// (nothing can write them during it), so loads take no lock.
    read: Vec<Option<&'c [u8]>>,
    textures: Vec<Option<(&'c rtx_host::TextureSampler, &'c Buffer)>>,
}

/// The bindings a program at `place` reads, as the plan resolves them: each variable read
/// (a variable with the scopes its reads search) in its slot of the variable block.
fn bind<'c>(ctx: &'c Context, plan: &LaunchPlan, c: &Compiled, place: &Place) -> Bound<'c> {
    let m = ctx.module();
    let mut vars = vec![0u8; c.vars_size.max(4)];
    for slot in &c.var_slots {
        let off = slot.offset;
        if let Some((Binding::Value(val), _)) = plan.variable(place, slot.var, slot.scopes) {
            let lanes: Vec<u32> = match val {
                Value::S(s) if s.ty() == ScalarType::Pred => {
                    vec![if s.bits() != 0 { u32::MAX } else { 0 }]
                }
                Value::S(s) => vec![s.bits() as u32],
                Value::V(..) => val.lanes().iter().map(|s| s.bits() as u32).collect(),
                Value::Node(n) => vec![*n],
                _ => continue,
            };
            for (k, w) in lanes.iter().enumerate() {
                let at = off as usize + 4 * k;
                vars[at..at + 4].copy_from_slice(&w.to_le_bytes());
            }
        }
    }
    let buffers = (0..m.buffers.len())
        .map(|i| plan.buffer(place, BufferId::new(i)).map(|h| ctx.buffer(h)))
        .collect();
    let textures = (0..m.textures.len())
        .map(|i| {
            plan.texture(place, TextureId::new(i)).map(|h| {
                let s = ctx.texture(h);
                (s, ctx.buffer(s.buffer))
            })
        })
        .collect();
    Bound {
        vars,
        buffers,
        read: Vec::new(),
        textures,
    }
}

type LaneFaults = [Option<(u32, [u32; 3])>; LANES];

thread_local! {
    /// Buffers of earlier calls on this thread, so that a call (one per candidate of
    /// programmable geometry) allocates nothing. Calls nest, so this is a pool, not one
    /// buffer.
    static WORDS: std::cell::RefCell<Vec<Vec<u32>>> = const { std::cell::RefCell::new(Vec::new()) };
    static FRAMES: std::cell::RefCell<Vec<Vec<u128>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// `n` zeroed words from the pool.
fn take_words(n: usize) -> Vec<u32> {
    let mut v = WORDS.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    v.clear();
    v.resize(n, 0);
    v
}

fn give_words(v: Vec<u32>) {
    WORDS.with(|p| p.borrow_mut().push(v));
}

/// A zeroed frame of `bytes` (16-byte aligned) from the pool.
fn take_frame(bytes: u32) -> Vec<u128> {
    let mut v = FRAMES.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    v.clear();
    v.resize((bytes as usize).div_ceil(16), 0);
    v
}

fn give_frame(v: Vec<u128>) {
    FRAMES.with(|p| p.borrow_mut().push(v));
}

/// How a program is called: which lanes, with what ray, hit and attributes.
struct Call<'c> {
    program: ProgId,
    /// The instance and material or geometry the program runs with.
    with: Option<(rtx_host::InstanceHandle, Object)>,
    mask: u32,
    rays: &'c [Option<rtx_host::Ray>; LANES],
    hits: &'c [Option<rtx_host::QueryHit>; LANES],
    /// The tmax each lane's program sees.
    tmax: &'c [f64; LANES],
    /// Attribute slabs to pass as they are (programmable hits and any hit programs run from
    /// a report); otherwise triangle hits' attributes are computed.
    attrs: Option<&'c [u32]>,
    /// What `xform` applies in each lane.
    transforms: &'c [Option<rtx_host::Transform>; LANES],
    payload: *mut u8,
    ray_type: u32,
    decision: *mut u32,
    isect: *mut IsectCx,
}

/// Runs a compiled program for the lanes of `call`, on a fresh frame. Returns the lanes'
/// exceptions.
fn call_program<'a>(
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
    let mut ray_slabs = [0u32; 8 * LANES];
    let mut hit_t = [0u32; LANES];
    let mut prim = [0u32; LANES];
    let mut attrs = take_words(callee.attr_total.max(1) as usize * LANES);
    if let Some(a) = call.attrs {
        let n = a.len().min(attrs.len());
        attrs[..n].copy_from_slice(&a[..n]);
    }
    for lane in 0..LANES {
        if call.mask & (1 << lane) == 0 {
            continue;
        }
        let Some(r) = call.rays[lane] else { continue };
        for k in 0..3 {
            ray_slabs[k * LANES + lane] = (r.origin[k] as f32).to_bits();
            ray_slabs[(3 + k) * LANES + lane] = (r.direction[k] as f32).to_bits();
        }
        ray_slabs[6 * LANES + lane] = (r.tmin as f32).to_bits();
        ray_slabs[7 * LANES + lane] = (call.tmax[lane] as f32).to_bits();
        let Some(h) = call.hits[lane] else { continue };
        hit_t[lane] = (h.t as f32).to_bits();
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
    for lane in 0..LANES {
        let pc = if call.mask & (1 << lane) != 0 {
            0
        } else {
            EXIT
        };
        // SAFETY: the PC slab lies inside the frame.
        unsafe { *(base.add(callee.layout.pcs as usize + 4 * lane) as *mut i32) = pc };
    }
    let mut chc = HostCx::new(&callee.printfs, bound, hc.trace);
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
        depth: caller.depth + 1,
        host: (&mut chc as *mut HostCx).cast(),
        ray: ray_slabs.as_ptr(),
        hit_t: hit_t.as_ptr(),
        prim: prim.as_ptr(),
        attrs: attrs.as_mut_ptr(),
        payload: call.payload,
        ray_type: call.ray_type,
        decision: call.decision,
        isect: call.isect,
        xforms: xforms.as_ptr(),
        cont: cont.as_mut_ptr(),
        counts: caller.counts,
        ..Env::new(caller.launch_index, [dx, dy, dz], caller.fuel)
    };
    // SAFETY: the frame has the callee's layout size, `cenv` matches `codegen::env`.
    unsafe { (callee.func)(base, &mut cenv) };
    // SAFETY: the root of the call chain owns the counters.
    if let Some(n) = unsafe { caller.counts.as_mut() } {
        if call.decision.is_null() && call.isect.is_null() {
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
    Ok(chc.faults)
}

/// Where the built-in triangle attributes the module declares start in the attribute
/// block: barycentrics, normal, shading normal, uv.
#[derive(Clone, Copy, Debug, Default)]
struct TriangleSlabs([Option<usize>; 4]);

impl TriangleSlabs {
    fn new(m: &rtx_ir::Module, attr_slabs: &[Option<u32>]) -> TriangleSlabs {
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
fn triangle_attrs(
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
fn material_of(ctx: &Context, h: &rtx_host::QueryHit) -> Result<rtx_host::MaterialHandle, u32> {
    let inst = ctx.instance(h.instance);
    inst.materials
        .get(h.material as usize)
        .copied()
        .ok_or(h.material)
}

/// Runs an any hit program for one lane's candidate `cand` (`ray` in its object space,
/// `attrs` the candidate's attribute slabs when they are not a triangle's). Returns the
/// decision, or the lane's exception.
#[allow(clippy::too_many_arguments)]
fn run_any_hit<'a>(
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
) -> Result<rtx_host::AnyHit, (u32, [u32; 3])> {
    use rtx_ir::opcodes::exception_codes as ec;
    let mat = material_of(tc.ctx, cand)
        .map_err(|slot| (ec::MATERIAL_INDEX_OUT_OF_RANGE, [slot, cand.primitive, 0]))?;
    let Some(ah) = tc.ctx.material(mat).hit_programs(ray_type).1 else {
        return Ok(rtx_host::AnyHit::Accept);
    };
    if let Some(words) = tc.constant_any_hit.get(&ah) {
        let p = payload as *mut u32;
        for &(slab, w) in words {
            // SAFETY: the payload block has a slab per payload component.
            unsafe { *p.add(slab * LANES + lane) = w };
        }
        return Ok(rtx_host::AnyHit::Terminate);
    }
    let mut rays: [Option<rtx_host::Ray>; LANES] = [None; LANES];
    rays[lane] = Some(*ray);
    let mut hits: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
    hits[lane] = Some(*cand);
    let mut tm = [0f64; LANES];
    tm[lane] = tmax;
    let mut decision = [0u32; LANES];
    let mut transforms = [None; LANES];
    transforms[lane] = transform.copied();
    let call = Call {
        program: ah,
        with: Some((cand.instance, Object::Material(mat))),
        mask: 1 << lane,
        rays: &rays,
        hits: &hits,
        tmax: &tm,
        attrs,
        transforms: &transforms,
        payload,
        ray_type,
        decision: decision.as_mut_ptr(),
        isect: std::ptr::null_mut(),
    };
    match call_program(tc, hc, caller, &call) {
        Ok(f) => match f[lane] {
            Some(x) => Err(x),
            None => Ok(match decision[lane] {
                1 => rtx_host::AnyHit::Ignore,
                2 => rtx_host::AnyHit::Terminate,
                _ => rtx_host::AnyHit::Accept,
            }),
        },
        Err(e) => {
            record_error(tc, e);
            Err((0, [0; 3]))
        }
    }
}

fn record_error(tc: &TraceCx, e: String) {
    let mut err = tc.error.lock().unwrap_or_else(|p| p.into_inner());
    err.get_or_insert(e);
}

/// `potential_intersection`: opens each masked lane's candidate at its distance if it lies
/// in [tmin, tmax]; the answers go to the out slab.
extern "C" fn host_potential(
    env: *mut Env,
    _: u32,
    mask: u32,
    t: *const u32,
    out: *mut u32,
) -> u32 {
    // SAFETY: the intersection program's env and state outlive the call.
    let ix = unsafe { &mut *(*env).isect };
    for lane in 0..LANES {
        if mask & (1 << lane) == 0 {
            continue;
        }
        // SAFETY: the JIT wrote one slab of distances and reads one slab of answers.
        let t = f32::from_bits(unsafe { *t.add(lane) }) as f64;
        let tmin = ix.rays[lane].map_or(0.0, |r| r.tmin);
        let ok = t >= tmin && t <= ix.tmax[lane];
        ix.pending[lane] = ok.then_some(t);
        // SAFETY: as above: `lane` < LANES, inside the answer slab.
        unsafe { *out.add(lane) = if ok { u32::MAX } else { 0 } };
    }
    0
}

/// `report_intersection`: runs the any hit program of the reported material for each lane
/// with a pending candidate, and keeps the candidate unless it was ignored. Lanes that
/// terminated or raised an exception stop (the returned mask).
extern "C" fn host_report(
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
    let mut stopped = 0u32;
    for lane in 0..LANES {
        if mask & (1 << lane) == 0 {
            continue;
        }
        // SAFETY: one slab of material slots in, one slab of answers out.
        unsafe { *out.add(lane) = 0 };
        let Some(t) = ix.pending[lane].take() else {
            continue;
        };
        let (Some(ray), slot) = (ix.rays[lane], unsafe { *slots.add(lane) }) else {
            continue;
        };
        let cand = rtx_host::QueryHit {
            t,
            primitive: ix.primitive[lane],
            instance: ix.instance[lane],
            barycentrics: [0.0; 2],
            material: slot,
        };
        // The any hit program sees the pending attributes of this lane.
        let pending: Vec<u32> = (0..words * LANES)
            // SAFETY: the pending block has `words` slabs.
            .map(|i| unsafe { *ix.pending_attrs.add(i) })
            .collect();
        let decision = run_any_hit(
            tc,
            hc,
            env_ref,
            lane,
            &cand,
            &ray,
            ix.transform[lane].as_ref(),
            ix.tmax[lane],
            Some(&pending),
            ix.payload,
            ix.ray_type,
        );
        let decision = match decision {
            Ok(d) => d,
            Err(f) => {
                hc.faults[lane] = Some(f);
                stopped |= 1 << lane;
                continue;
            }
        };
        if decision == rtx_host::AnyHit::Ignore {
            continue;
        }
        ix.accepted[lane] = Some((t, slot));
        ix.tmax[lane] = t;
        for w in 0..words {
            ix.committed[w * LANES + lane] = pending[w * LANES + lane];
        }
        // SAFETY: as above: one slab of answers, `lane` < LANES.
        unsafe { *out.add(lane) = u32::MAX };
        if decision == rtx_host::AnyHit::Terminate {
            ix.terminated |= 1 << lane;
            stopped |= 1 << lane;
        }
    }
    stopped
}

/// Runs the programs a host query of one lane meets: the any hit programs of triangle
/// candidates and the intersection programs of programmable ones, each compiled, for that
/// lane alone.
struct LaneHooks<'t, 'a> {
    tc: &'a TraceCx<'a>,
    hc: &'t HostCx<'a>,
    caller: &'t mut Env,
    lane: usize,
    ray_type: u32,
    payload: *mut u8,
    /// Whether triangle candidates need the any hit filter.
    filter: bool,
    fault: Option<(u32, [u32; 3])>,
    /// The attribute slabs of the closest programmable hit so far (this lane's words).
    attrs: Vec<u32>,
    /// The transform above the closest hit so far.
    transform: Option<rtx_host::Transform>,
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
            tmax: [tmax; LANES],
            pending: [None; LANES],
            accepted: [None; LANES],
            terminated: 0,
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
            with: Some((c.instance, Object::Geometry(geometry))),
            mask: 1 << lane,
            rays: &rays,
            hits: &hits,
            tmax: &tm,
            attrs: None,
            transforms: &[c.transform; LANES],
            payload: std::ptr::null_mut(),
            ray_type: self.ray_type,
            decision: std::ptr::null_mut(),
            isect: &mut ix,
        };
        let faults = call_program(self.tc, self.hc, self.caller, &call);
        // The closest hit's attributes so far, replaced by an accepted report's.
        self.attrs = std::mem::take(&mut ix.committed);
        if let Some(f) = faults?[lane] {
            self.fault = Some(f);
            return Ok(stop);
        }
        if ix.accepted[lane].is_some() {
            self.transform = c.transform;
        }
        Ok(rtx_host::Reported {
            hit: ix.accepted[lane],
            terminate: ix.terminated & (1 << lane) != 0,
        })
    }
}

/// The node and the f32 ray a `trace` passed for `lane` in its 9 argument slabs (node,
/// origin, direction, tmin, tmax).
fn traced_ray(args: *const u32, lane: usize, ray_type: u32) -> (u32, rtx_host::Ray) {
    // SAFETY: the JIT wrote the 9 argument slabs.
    let word = |k: usize| unsafe { *args.add(k * LANES + lane) };
    let f = |k| f32::from_bits(word(k)) as f64;
    (
        word(0),
        rtx_host::Ray {
            origin: [f(1), f(2), f(3)],
            direction: [f(4), f(5), f(6)],
            tmin: f(7),
            tmax: f(8),
            ray_type,
            precision: ScalarType::F32,
        },
    )
}

/// `trace`: each masked lane's ray is traversed by the host, which runs the compiled any hit
/// and intersection programs of its candidates for that lane ([`LaneHooks`]). The lanes are
/// then grouped by what they reached (a geometry instance and material, or nothing); each
/// group runs its closest hit or miss program, compiled, on a fresh frame with the others
/// masked, writing the caller's payload slabs in place. Returns the lanes that raised an
/// exception.
extern "C" fn host_trace(
    env: *mut Env,
    ray_type: u32,
    mask: u32,
    args: *const u32,
    payload: *mut u8,
) -> u32 {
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
    for lane in 0..LANES {
        if mask & (1 << lane) == 0 {
            continue;
        }
        if env_ref.depth >= tc.max_depth {
            hc.faults[lane] = Some((ec::STACK_OVERFLOW, [0; 3]));
            fault |= 1 << lane;
            continue;
        }
        let (node, ray) = traced_ray(args, lane, ray_type);
        // SAFETY: as above.
        if let Some(n) = unsafe { env_ref.counts.as_mut() } {
            n.rays += 1;
        }
        let node = rtx_host::NodeHandle(node);
        let (result, lane_fault, attrs) = if filter || !tc.triangle_only || tc.has_transforms {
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
            fault |= 1 << lane;
            continue;
        }
        match result {
            Ok(h) => hits[lane] = h,
            Err(e) => {
                record_error(tc, e.message);
                hc.faults[lane] = Some((0, [0; 3]));
                fault |= 1 << lane;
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
    // Group the lanes by (instance, material), or miss.
    let mut groups: Vec<(
        Option<(rtx_host::InstanceHandle, rtx_host::MaterialHandle)>,
        u32,
    )> = Vec::new();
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
                    fault |= 1 << lane;
                    continue;
                }
            },
        };
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, m)) => *m |= 1 << lane,
            None => groups.push((key, 1 << lane)),
        }
    }
    for (key, gmask) in groups {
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
                    Some((i, Object::Material(m))),
                    if programmable {
                        hit_attrs.as_deref()
                    } else {
                        None
                    },
                )
            }
            None => (None, None),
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
        };
        match call_program(tc, hc, env_ref, &call) {
            Ok(f) => {
                for lane in 0..LANES {
                    if let Some(x) = f[lane] {
                        hc.faults[lane] = Some(x);
                        fault |= 1 << lane;
                    }
                }
            }
            Err(e) => {
                record_error(tc, e);
                return mask;
            }
        }
    }
    fault
}

/// Launches entry `entry` of `ctx` over `dims` with its programs compiled (see
/// [`launch_with`]); nothing is kept for the next launch.
pub fn launch(
    ctx: &mut Context,
    entry: usize,
    dims: &[u32],
) -> Result<(LaunchStats, JitReport), JitError> {
    launch_with(ctx, entry, dims, &Cache::new())
}

/// The programs of `plan` that the JIT compiles: every place's but the exception program
/// (run on the interpreter for the indices that raised one), bounds programs (run when a
/// structure is built) and callables (a program that calls one does not compile yet), each
/// once, the ray generation program first.
fn programs_of(ctx: &Context, plan: &LaunchPlan) -> Vec<ProgId> {
    plan.programs()
        .into_iter()
        .filter(|&p| {
            !matches!(
                ctx.module().program(p).kind,
                ProgramKind::Exception | ProgramKind::Bounds | ProgramKind::Callable
            )
        })
        .collect()
}

/// Launches entry `entry` of `ctx` over `dims` with its programs compiled, taking them from
/// `cache` when they are there. Bindings are checked first, as for an interpreted launch.
/// `trace` runs in recursive mode: the host traverses each lane's ray, running compiled any
/// hit and intersection programs, and calls the compiled closest hit or miss program for
/// each group of lanes that reached the same object (no continuations or state scheduler
/// yet). Exceptions run the entry's exception program on the interpreter for their launch
/// indices. Returns the launch's statistics and the time spent compiling.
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
        range: LaunchRange,
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<RunCounts, HostError> {
        let (counts, report) = run_jit(ctx, plan, entry, grid, range, self, progress)
            .map_err(|e| HostError::new(e.0))?;
        self.reports
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(report);
        Ok(counts)
    }
}

fn run_jit(
    ctx: &Context,
    plan: &LaunchPlan,
    entry: usize,
    dim: [u32; 3],
    range: LaunchRange,
    jit: &Jit,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(RunCounts, JitReport), JitError> {
    let (cache, opts) = (jit.cache, &jit.options);
    let e = ctx.entries()[entry];
    let summary = plan.facts.clone();
    scene_supported(&summary)?;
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
    for p in programs_of(ctx, plan) {
        programs.insert(
            p,
            cache.get_for(&verified, fp, p, no_transforms, scheduled)?,
        );
    }
    let raygen = programs[&e.raygen].clone();
    let ray_types = ctx.ray_type_count();
    let compile_time = start_compile.elapsed();
    let ctx_ref: &Context = ctx;
    // Read guards on every buffer bound under a `read` declaration, held for the launch
    // (declared first, so that they outlive the bindings that borrow them).
    let mut guards: Vec<(*const Buffer, std::sync::RwLockReadGuard<'_, Vec<u8>>)> = Vec::new();
    let bound_ctx = bind_all(ctx_ref, plan, &raygen, &programs);
    let m = ctx_ref.module();
    for b in bound_ctx.values() {
        for (i, buf) in b.buffers.iter().enumerate() {
            if let Some(buf) = buf {
                let p = *buf as *const Buffer;
                if m.buffers[i].access == rtx_ir::Access::Read && !guards.iter().any(|g| g.0 == p) {
                    guards.push((p, buf.map()));
                }
            }
        }
    }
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
    }
    let constant_any_hit = programs
        .keys()
        .filter_map(|&p| {
            let m = verified.module();
            codegen::constant_any_hit(m, m.program(p)).map(|w| (p, w))
        })
        .collect();
    let launch_start = Instant::now();
    let result = ctx_ref.with_queries(|query| {
        let tc = TraceCx {
            ctx: ctx_ref,
            query,
            programs,
            max_depth: ctx_ref.config.interp.max_depth,
            attr_total: raygen.attr_total,
            triangle_slabs: TriangleSlabs::new(ctx_ref.module(), &raygen.attr_slabs),
            constant_any_hit,
            triangle_only: summary.triangle_only,
            has_transforms: summary.has_transforms,
            filter_needed: (0..ray_types)
                .map(|rt| {
                    summary.any_hit_ray_types.contains(&rt) || materials_may_be_missing(ctx_ref)
                })
                .collect(),
            bound,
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
                    run_groups(ctx_ref, &raygen, e.raygen, &tc, dim, range, progress)?;
                let n = *tc.counts.lock().unwrap_or_else(|p| p.into_inner());
                let st = SchedStats {
                    steps: groups + n.hit_calls,
                    active_lanes: lanes + n.hit_lanes,
                    ..Default::default()
                };
                (f, t, st)
            }
            s => sched::run(ctx_ref, e.raygen, &tc, dim, range, s, progress)?,
        };
        let n = *tc.counts.lock().unwrap_or_else(|p| p.into_inner());
        st.traversal_calls = n.traversal_calls;
        Ok::<_, JitError>((f, t, n.rays, st))
    });
    let (faults, _time, rays, sched) = result?;
    let all = LaunchRange::full(dim);
    for (linear, code, detail) in &faults {
        ctx.run_exception_program(entry, all.index(*linear), dim, *code, *detail)?;
    }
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

/// What a JIT launch measured besides [`LaunchStats`].
#[derive(Clone, Debug, Default)]
pub struct JitReport {
    /// Time spent compiling (or fetching from the cache).
    pub compile: Duration,
    pub sched: SchedStats,
}

/// How [`launch_opts`] runs a launch.
#[derive(Clone, Copy, Debug)]
pub struct LaunchOptions {
    pub schedule: Schedule,
}

impl Default for LaunchOptions {
    fn default() -> LaunchOptions {
        // The fastest in every measurement so far (BENCHMARKS.md).
        LaunchOptions {
            schedule: Schedule::Recursive,
        }
    }
}

type Faults = Vec<(u64, u32, [u32; 3])>;

fn run_groups<'a>(
    ctx: &'a Context,
    compiled: &Compiled,
    raygen: ProgId,
    tc: &'a TraceCx<'a>,
    dim: [u32; 3],
    range: LaunchRange,
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<(Faults, Duration, u64, u64), JitError> {
    let start = Instant::now();
    let Some(bound) = tc.bound.get(&(raygen, None)) else {
        return Err(JitError(
            "internal error: the ray generation program is not bound".into(),
        ));
    };
    let total = range.len();
    let done = std::sync::atomic::AtomicU64::new(0);
    let groups = total.div_ceil(LANES as u64);
    let fuel = ctx.config.interp.fuel;
    let faults: Mutex<Faults> = Mutex::new(Vec::new());
    // The status of the first group that stopped early (out of fuel, time limit), or 0.
    let starved = std::sync::atomic::AtomicU32::new(0);
    let words = (compiled.layout.size as usize).div_ceil(16);
    // Ray generation has no transform above it.
    let identity = xform_slabs(&[None; LANES]);
    let run_group = |g: u64, frame: &mut Vec<u128>| {
        // The launch fails at the first group out of fuel, as the interpreter stops at the
        // first index out of fuel: the other groups would only run their fuel out too.
        if starved.load(std::sync::atomic::Ordering::Relaxed) != 0 {
            return;
        }
        frame.iter_mut().for_each(|w| *w = 0);
        let mut cont = vec![0u32; compiled.cont_size.max(1) as usize * LANES];
        let mut counts = CallCounts::default();
        let base = frame.as_mut_ptr() as *mut u8;
        let mut index = [0u32; 3 * LANES];
        let mut linear = [0u64; LANES];
        for lane in 0..LANES {
            let i = g * LANES as u64 + lane as u64;
            let pc = if i < total { 0 } else { EXIT };
            let idx = range.index(i.min(total - 1));
            linear[lane] = rtx_host::linear_index(idx, dim);
            for (k, c) in idx.iter().enumerate() {
                index[k * LANES + lane] = *c;
            }
            // SAFETY: the PC slab lies inside the frame.
            unsafe { *(base.add(compiled.layout.pcs as usize + 4 * lane) as *mut i32) = pc };
        }
        let mut hc = HostCx::new(&compiled.printfs, bound, Some(tc));
        let mut env = Env {
            vars: bound.vars.as_ptr(),
            host: (&mut hc as *mut HostCx).cast(),
            xforms: identity.as_ptr(),
            cont: cont.as_mut_ptr(),
            counts: &mut counts,
            ..Env::new(index.as_ptr(), dim, fuel)
        };
        // SAFETY: the frame has the layout's size, `env` matches `codegen::env`.
        unsafe { (compiled.func)(base, &mut env) };
        if env.status != 0 {
            starved.store(env.status, std::sync::atomic::Ordering::Relaxed);
        }
        counts.merge_into(&tc.counts);
        if hc.faults.iter().any(|f| f.is_some()) {
            let mut f = faults.lock().unwrap_or_else(|p| p.into_inner());
            for (lane, fault) in hc.faults.iter().enumerate() {
                if let Some((code, detail)) = fault {
                    f.push((linear[lane], *code, *detail));
                }
            }
        }
        // Progress in steps of 32 groups (256 launch indices, the interpreter's tile).
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        if d & 31 == 0 || d == groups {
            progress((d * LANES as u64).min(total), total);
        }
    };
    // The context's pool: its workers have large stacks for `trace` recursion.
    ctx.in_pool(|| {
        (0..groups)
            .into_par_iter()
            .for_each_init(|| vec![0u128; words], |frame, g| run_group(g, frame))
    })?;
    if let Some(e) = tc.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
        return Err(JitError(e));
    }
    let status = starved.into_inner();
    if status != 0 {
        return Err(JitError(stopped(tc, status, "a lane group")));
    }
    let mut faults = faults.into_inner().unwrap_or_else(|p| p.into_inner());
    faults.sort();
    let lanes = total.min(groups * LANES as u64);
    Ok((faults, start.elapsed(), groups, lanes))
}

/// Whether some instance's mesh names a material slot the instance lacks (then every
/// candidate is checked, as the interpreter reports MATERIAL_INDEX_OUT_OF_RANGE for any
/// candidate, not only the closest).
fn materials_may_be_missing(ctx: &Context) -> bool {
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

/// What the recursive mode handles: every node kind but selectors.
fn scene_supported(summary: &rtx_host::SceneFacts) -> Result<(), JitError> {
    if summary.has_selectors {
        return Err(JitError(
            "selector nodes are not handled by the JIT yet".into(),
        ));
    }
    Ok(())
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
    scene_supported(summary)?;
    let v = ctx.verified();
    let fp = fingerprint(v);
    for p in programs_of(ctx, &plan) {
        cache.get(v, fp, p, !summary.has_transforms)?;
    }
    Ok(())
}
