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

pub use codegen::LANES;
use codegen::{Imports, Layout, EXIT};
use cranelift_codegen::ir::{types, AbiParam, UserFuncName};
use cranelift_codegen::settings::{self, Configurable};
use cranelift_frontend::FunctionBuilderContext;
use cranelift_jit::{JITBuilder, JITModule};
use cranelift_module::{default_libcall_names, Linkage, Module as _};
use rayon::prelude::*;
use rtx_host::{Binding, Buffer, Context, HostError, LaunchStats, Object, Value};
use rtx_ir::{ProgId, ProgramKind, ScalarType, Type, Verified};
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
    attrs: *const u32,
    /// The caller's payload register slabs.
    payload: *mut u8,
    ray_type: u32,
    _pad: u32,
    /// Any hit programs: per lane 0 accept, 1 ignore, 2 terminate.
    decision: *mut u32,
}

/// What host calls need: the buffers and textures bound for the program, where faults go,
/// and for `trace` the launch's tracing context.
struct HostCx<'a> {
    buffers: Vec<Option<&'a Buffer>>,
    textures: Vec<Option<(&'a rtx_host::TextureSampler, &'a Buffer)>>,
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
    programs: std::collections::HashMap<ProgId, Compiled>,
    max_depth: u32,
    /// Per ray type: whether candidates need the any hit filter (an any hit program, or a
    /// material slot some instance lacks).
    filter_needed: Vec<bool>,
    /// Bindings per scope chain, resolved once per launch (they cannot change during it).
    bound: Mutex<std::collections::HashMap<Vec<Object>, std::sync::Arc<Bound<'a>>>>,
    error: Mutex<Option<String>>,
    rays: std::sync::atomic::AtomicU64,
}

type EntryFn = unsafe extern "C" fn(*mut u8, *mut Env);

/// A compiled program.
pub struct Compiled {
    _module: JITModule,
    func: EntryFn,
    layout: Layout,
    var_offsets: Vec<Option<u32>>,
    vars_size: usize,
    /// First slab of each attribute in the attribute block, and the block's slab count.
    attr_slabs: Vec<Option<u32>>,
    attr_total: u32,
    pub compile_time: Duration,
    /// Cranelift IR instructions in the function.
    pub clif_insts: usize,
    /// The function in Cranelift's text form (`rtxc compile --emit clif`).
    pub clif: String,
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
    let data = b.map();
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
    use rtx_interp::value::{binop, BinOp};
    use rtx_interp::Scalar;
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

/// Compiles program `p` of `v` (ray generation, closest hit or miss), with `xform`
/// unsupported (no scene says there are no transforms).
pub fn compile(v: &Verified, p: ProgId) -> Result<Compiled, JitError> {
    compile_with(v, p, false)
}

/// Compiles program `p`; with `no_transforms`, `xform` is the identity.
pub fn compile_with(v: &Verified, p: ProgId, no_transforms: bool) -> Result<Compiled, JitError> {
    let start = Instant::now();
    let m = v.module();
    let prog = m.program(p);
    if !matches!(
        prog.kind,
        ProgramKind::RayGen | ProgramKind::ClosestHit | ProgramKind::AnyHit | ProgramKind::Miss
    ) {
        return Err(JitError(format!(
            "@{}: the JIT compiles ray generation, closest hit, any hit and miss programs only so far",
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
    let mut var_offsets = vec![None; m.variables.len()];
    let mut off = 0u32;
    for (i, d) in m.variables.iter().enumerate() {
        if let Some(w) = var_words(d.ty) {
            var_offsets[i] = Some(off);
            off += 4 * w as u32;
        }
    }
    let mut fb = settings::builder();
    let set = |fb: &mut settings::Builder, k: &str, v: &str| {
        fb.set(k, v)
            .map_err(|e| JitError(format!("cranelift setting {k}: {e}")))
    };
    set(&mut fb, "opt_level", "speed")?;
    set(&mut fb, "is_pic", "false")?;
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
    let imports = Imports {
        var_offsets: var_offsets.clone(),
        ld_buf: ld_ref,
        st_buf: st_ref,
        throw: th_ref,
        atom: at_ref,
        tex: tx_ref,
        trace: tr_ref,
        attr_slabs: attr_slabs.clone(),
        no_transforms,
    };
    let mut fctx = FunctionBuilderContext::new();
    let target = module.target_config();
    codegen::build(m, prog, &layout, &mut ctx.func, &mut fctx, &imports, target)
        .map_err(JitError)?;
    let clif_insts = ctx.func.dfg.num_insts();
    let clif = ctx.func.display().to_string();
    module.define_function(fid, &mut ctx).map_err(|e| {
        JitError(format!(
            "@{}: cranelift could not compile it: {e:?}",
            prog.name
        ))
    })?;
    module.finalize_definitions().map_err(err)?;
    let code = module.get_finalized_function(fid);
    // SAFETY: the function was built with exactly this signature.
    let func: EntryFn = unsafe { std::mem::transmute::<*const u8, EntryFn>(code) };
    Ok(Compiled {
        _module: module,
        func,
        layout,
        var_offsets,
        vars_size: off as usize,
        attr_slabs,
        attr_total,
        compile_time: start.elapsed(),
        clif_insts,
        clif,
    })
}

/// The binding `name` has for a program running with the objects `chain`, first to last.
fn binding_in<'c>(ctx: &'c Context, chain: &[Object], name: &str) -> Option<&'c Binding> {
    chain.iter().find_map(|o| ctx.get(*o, name))
}

/// A program's variables, buffers and textures for one scope chain.
struct Bound<'c> {
    vars: Vec<u8>,
    buffers: Vec<Option<&'c Buffer>>,
    textures: Vec<Option<(&'c rtx_host::TextureSampler, &'c Buffer)>>,
}

fn bind<'c>(ctx: &'c Context, c: &Compiled, chain: &[Object]) -> Bound<'c> {
    let m = ctx.module();
    let mut vars = vec![0u8; c.vars_size.max(4)];
    for (i, d) in m.variables.iter().enumerate() {
        let Some(off) = c.var_offsets[i] else {
            continue;
        };
        if let Some(Binding::Value(v)) = binding_in(ctx, chain, &d.name) {
            let lanes: Vec<u32> = match v {
                Value::S(s) if s.ty() == ScalarType::Pred => {
                    vec![if s.bits() != 0 { u32::MAX } else { 0 }]
                }
                Value::S(s) => vec![s.bits() as u32],
                Value::V(..) => v.lanes().iter().map(|s| s.bits() as u32).collect(),
                Value::Node(n) => vec![*n],
                _ => continue,
            };
            for (k, w) in lanes.iter().enumerate() {
                let at = off as usize + 4 * k;
                vars[at..at + 4].copy_from_slice(&w.to_le_bytes());
            }
        }
    }
    let buffers = m
        .buffers
        .iter()
        .map(|b| match binding_in(ctx, chain, &b.name) {
            Some(Binding::Buffer(h)) => Some(ctx.buffer(*h)),
            _ => None,
        })
        .collect();
    let textures = m
        .textures
        .iter()
        .map(|t| match binding_in(ctx, chain, &t.name) {
            Some(Binding::Texture(h)) => {
                let s = ctx.texture(*h);
                Some((s, ctx.buffer(s.buffer)))
            }
            _ => None,
        })
        .collect();
    Bound {
        vars,
        buffers,
        textures,
    }
}

type LaneFaults = [Option<(u32, [u32; 3])>; LANES];

/// Runs compiled `program` for the lanes in `gmask`: each lane's ray (with `tmax` as the
/// ray's tmax), hit (`None` for a miss) and the caller's payload slabs. Returns the lanes'
/// exceptions.
#[allow(clippy::too_many_arguments)]
fn call_program<'a>(
    tc: &'a TraceCx<'a>,
    hc: &HostCx<'a>,
    caller: &mut Env,
    program: ProgId,
    chain: &[Object],
    gmask: u32,
    rays: &[Option<rtx_host::Ray>; LANES],
    hits: &[Option<rtx_host::QueryHit>; LANES],
    tmax: &[f64; LANES],
    payload: *mut u8,
    ray_type: u32,
    decision: *mut u32,
) -> Result<LaneFaults, String> {
    let Some(callee) = tc.programs.get(&program) else {
        return Err(format!("program {} was not compiled", program.0));
    };
    let bound = {
        let mut cache = tc.bound.lock().unwrap_or_else(|p| p.into_inner());
        cache
            .entry(chain.to_vec())
            .or_insert_with(|| std::sync::Arc::new(bind(tc.ctx, callee, chain)))
            .clone()
    };
    let mut ray_slabs = [0u32; 8 * LANES];
    let mut hit_t = [0u32; LANES];
    let mut prim = [0u32; LANES];
    let mut attrs = vec![0u32; callee.attr_total.max(1) as usize * LANES];
    let m = tc.ctx.module();
    for lane in 0..LANES {
        if gmask & (1 << lane) == 0 {
            continue;
        }
        let Some(r) = rays[lane] else { continue };
        for k in 0..3 {
            ray_slabs[k * LANES + lane] = (r.origin[k] as f32).to_bits();
            ray_slabs[(3 + k) * LANES + lane] = (r.direction[k] as f32).to_bits();
        }
        ray_slabs[6 * LANES + lane] = (r.tmin as f32).to_bits();
        ray_slabs[7 * LANES + lane] = (tmax[lane] as f32).to_bits();
        let Some(h) = hits[lane] else { continue };
        hit_t[lane] = (h.t as f32).to_bits();
        prim[lane] = h.primitive;
        let inst = tc.ctx.instance(h.instance);
        if let rtx_host::GeometryKind::Triangles(mesh) = &tc.ctx.geometry(inst.geometry).kind {
            let ta = rtx_host::triangle_attributes(
                mesh,
                h.primitive,
                h.barycentrics[0],
                h.barycentrics[1],
            );
            for (ai, a) in m.attributes.iter().enumerate() {
                let Some(start) = callee.attr_slabs[ai] else {
                    continue;
                };
                let vals: Vec<f32> = match a.name.as_str() {
                    "triangle_barycentrics" => h.barycentrics.to_vec(),
                    "triangle_normal" => ta.normal.to_vec(),
                    "triangle_shading_normal" => ta.shading_normal.to_vec(),
                    "triangle_uv" => ta.uv.to_vec(),
                    _ => continue,
                };
                for (k, v) in vals.iter().enumerate() {
                    attrs[(start as usize + k) * LANES + lane] = v.to_bits();
                }
            }
        }
    }
    let mut frame = vec![0u128; (callee.layout.size as usize).div_ceil(16)];
    let base = frame.as_mut_ptr() as *mut u8;
    for lane in 0..LANES {
        let pc = if gmask & (1 << lane) != 0 { 0 } else { EXIT };
        // SAFETY: the PC slab lies inside the frame.
        unsafe { *(base.add(callee.layout.pcs as usize + 4 * lane) as *mut i32) = pc };
    }
    let mut chc = HostCx {
        buffers: bound.buffers.clone(),
        textures: bound.textures.clone(),
        faults: [None; LANES],
        trace: hc.trace,
    };
    let mut cenv = Env {
        launch_index: caller.launch_index,
        launch_dim: caller.launch_dim,
        vars: bound.vars.as_ptr(),
        fuel: caller.fuel,
        status: 0,
        depth: caller.depth + 1,
        host: (&mut chc as *mut HostCx).cast(),
        ray: ray_slabs.as_ptr(),
        hit_t: hit_t.as_ptr(),
        prim: prim.as_ptr(),
        attrs: attrs.as_ptr(),
        payload,
        ray_type,
        _pad: 0,
        decision,
    };
    // SAFETY: the frame has the callee's layout size, `cenv` matches `codegen::env`.
    unsafe { (callee.func)(base, &mut cenv) };
    caller.fuel = cenv.fuel;
    if cenv.status != 0 {
        caller.status = cenv.status;
    }
    Ok(chc.faults)
}

/// The material a hit reports: the instance's slot from the mesh's material list (slot 0
/// without one), or the slot when the instance lacks it.
fn material_of(ctx: &Context, h: &rtx_host::QueryHit) -> Result<rtx_host::MaterialHandle, u32> {
    let inst = ctx.instance(h.instance);
    let slot = match &ctx.geometry(inst.geometry).kind {
        rtx_host::GeometryKind::Triangles(m) => m
            .material_indices
            .as_ref()
            .and_then(|mi| mi.get(h.primitive as usize).copied())
            .unwrap_or(0),
        _ => 0,
    };
    inst.materials.get(slot as usize).copied().ok_or(slot)
}

/// `trace`: each masked lane's ray is traversed by the host (running the any hit program of
/// each candidate's material, for that lane alone, when there is one), and the lanes are
/// grouped by what they reached (a geometry instance and material, or nothing); each group
/// runs its closest hit or miss program, compiled, on a fresh frame with the others masked,
/// writing the caller's payload slabs in place. Returns the lanes that raised an exception.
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
    let word = |k: usize, lane: usize| unsafe { *args.add(k * LANES + lane) };
    let mut fault = 0u32;
    let mut rays: [Option<rtx_host::Ray>; LANES] = [None; LANES];
    let mut hits: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
    let record_error = |e: String| {
        let mut err = tc.error.lock().unwrap_or_else(|p| p.into_inner());
        err.get_or_insert(e);
    };
    for lane in 0..LANES {
        if mask & (1 << lane) == 0 {
            continue;
        }
        if env_ref.depth >= tc.max_depth {
            hc.faults[lane] = Some((ec::STACK_OVERFLOW, [0; 3]));
            fault |= 1 << lane;
            continue;
        }
        let f = |k| f32::from_bits(word(k, lane)) as f64;
        let ray = rtx_host::Ray {
            origin: [f(1), f(2), f(3)],
            direction: [f(4), f(5), f(6)],
            tmin: f(7),
            tmax: f(8),
            ray_type,
            precision: ScalarType::F32,
        };
        tc.rays.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut lane_fault: Option<(u32, [u32; 3])> = None;
        let result = if tc
            .filter_needed
            .get(ray_type as usize)
            .copied()
            .unwrap_or(false)
        {
            let mut one_ray: [Option<rtx_host::Ray>; LANES] = [None; LANES];
            one_ray[lane] = Some(ray);
            let mut filter = |cand: &rtx_host::QueryHit, tmax: f64| -> rtx_host::AnyHit {
                if lane_fault.is_some() {
                    return rtx_host::AnyHit::Terminate;
                }
                let mat = match material_of(tc.ctx, cand) {
                    Ok(m) => m,
                    Err(slot) => {
                        lane_fault =
                            Some((ec::MATERIAL_INDEX_OUT_OF_RANGE, [slot, cand.primitive, 0]));
                        return rtx_host::AnyHit::Terminate;
                    }
                };
                let Some(ah) = tc.ctx.material(mat).hit_programs(ray_type).1 else {
                    return rtx_host::AnyHit::Accept;
                };
                let mut one_hit: [Option<rtx_host::QueryHit>; LANES] = [None; LANES];
                one_hit[lane] = Some(*cand);
                let mut tm = [0f64; LANES];
                tm[lane] = tmax;
                let mut decision = [0u32; LANES];
                let chain = [
                    Object::Program(ah),
                    Object::Instance(cand.instance),
                    Object::Material(mat),
                    Object::Context,
                ];
                match call_program(
                    tc,
                    hc,
                    env_ref,
                    ah,
                    &chain,
                    1 << lane,
                    &one_ray,
                    &one_hit,
                    &tm,
                    payload,
                    ray_type,
                    decision.as_mut_ptr(),
                ) {
                    Ok(f) if f[lane].is_some() => {
                        lane_fault = f[lane];
                        rtx_host::AnyHit::Terminate
                    }
                    Ok(_) => match decision[lane] {
                        1 => rtx_host::AnyHit::Ignore,
                        2 => rtx_host::AnyHit::Terminate,
                        _ => rtx_host::AnyHit::Accept,
                    },
                    Err(e) => {
                        record_error(e);
                        lane_fault = Some((0, [0; 3]));
                        rtx_host::AnyHit::Terminate
                    }
                }
            };
            (tc.query)(
                rtx_host::NodeHandle(word(0, lane)),
                &ray,
                false,
                Some(&mut filter),
            )
        } else {
            (tc.query)(rtx_host::NodeHandle(word(0, lane)), &ray, false, None)
        };
        if let Some(lf) = lane_fault {
            hc.faults[lane] = Some(lf);
            fault |= 1 << lane;
            continue;
        }
        match result {
            Ok(h) => hits[lane] = h,
            Err(e) => {
                record_error(e.message);
                hc.faults[lane] = Some((0, [0; 3]));
                fault |= 1 << lane;
                continue;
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
        let chain: Vec<Object> = match key {
            Some((i, m)) => vec![
                Object::Program(program),
                Object::Instance(i),
                Object::Material(m),
                Object::Context,
            ],
            None => vec![Object::Program(program), Object::Context],
        };
        // Closest hit programs see tmax = the hit's distance, miss programs the ray's own.
        let mut tm = [0f64; LANES];
        for lane in 0..LANES {
            if let Some(r) = rays[lane] {
                tm[lane] = hits[lane].map_or(r.tmax, |h| h.t);
            }
        }
        match call_program(
            tc,
            hc,
            env_ref,
            program,
            &chain,
            gmask,
            &rays,
            &hits,
            &tm,
            payload,
            ray_type,
            std::ptr::null_mut(),
        ) {
            Ok(f) => {
                for lane in 0..LANES {
                    if let Some(x) = f[lane] {
                        hc.faults[lane] = Some(x);
                        fault |= 1 << lane;
                    }
                }
            }
            Err(e) => {
                record_error(e);
                return mask;
            }
        }
    }
    fault
}

/// Launches entry `entry` of `ctx` over `dims` with its programs compiled. Bindings are
/// checked first, as for an interpreted launch. `trace` runs in recursive mode: the host
/// traverses each lane's ray and calls the compiled closest hit or miss program for each
/// group of lanes that reached the same object (no continuations or state scheduler yet).
/// Exceptions run the entry's exception program on the interpreter for their launch indices.
pub fn launch(
    ctx: &mut Context,
    entry: usize,
    dims: &[u32],
) -> Result<(LaunchStats, Duration), JitError> {
    let Some(e) = ctx.entries().get(entry).copied() else {
        return Err(JitError(format!("entry point {entry} does not exist")));
    };
    if dims.is_empty() || dims.len() > 3 {
        return Err(JitError("a launch has 1 to 3 dimensions".into()));
    }
    let mut dim = [1u32; 3];
    dim[..dims.len()].copy_from_slice(dims);
    ctx.validate(Some(entry))?;
    ctx.build()?;
    let summary = ctx.summary();
    let verified = ctx.verified().clone();
    scene_supported(&summary)?;
    let no_transforms = !summary.has_transforms;
    let start_compile = Instant::now();
    let raygen = compile_with(&verified, e.raygen, no_transforms)?;
    let mut programs = std::collections::HashMap::new();
    let ray_types = ctx.ray_type_count();
    for rt in 0..ray_types {
        if let Some(p) = ctx.miss_program(rt) {
            if let std::collections::hash_map::Entry::Vacant(v) = programs.entry(p) {
                v.insert(compile_with(&verified, p, no_transforms)?);
            }
        }
        for mi in 0..ctx.material_count() {
            let (ch, ah) = ctx
                .material(rtx_host::MaterialHandle(mi as u32))
                .hit_programs(rt);
            for p in [ch, ah].into_iter().flatten() {
                if let std::collections::hash_map::Entry::Vacant(v) = programs.entry(p) {
                    v.insert(compile_with(&verified, p, no_transforms)?);
                }
            }
        }
    }
    let compile_time = start_compile.elapsed();
    let ctx_ref: &Context = ctx;
    let result = ctx_ref.with_queries(|query| {
        let tc = TraceCx {
            ctx: ctx_ref,
            query,
            programs,
            max_depth: ctx_ref.config.interp.max_depth,
            filter_needed: (0..ray_types)
                .map(|rt| {
                    summary.any_hit_ray_types.contains(&rt) || materials_may_be_missing(ctx_ref)
                })
                .collect(),
            bound: Mutex::new(Default::default()),
            error: Mutex::new(None),
            rays: std::sync::atomic::AtomicU64::new(0),
        };
        run_groups(ctx_ref, &raygen, e.raygen, &tc, dim)
            .map(|(f, t)| (f, t, tc.rays.load(std::sync::atomic::Ordering::Relaxed)))
    });
    let (faults, time, rays) = result?;
    for (linear, code, detail) in &faults {
        let x = (linear % dim[0] as u64) as u32;
        let y = (linear / dim[0] as u64 % dim[1] as u64) as u32;
        let z = (linear / (dim[0] as u64 * dim[1] as u64)) as u32;
        ctx.run_exception_program(entry, [x, y, z], dim, *code, *detail)?;
    }
    let total = dim.iter().map(|&d| d as u64).product::<u64>();
    Ok((
        LaunchStats {
            indices: total,
            exceptions: faults.len() as u64,
            rays,
            time,
            builds: Vec::new(),
        },
        compile_time,
    ))
}

type Faults = Vec<(u64, u32, [u32; 3])>;

fn run_groups<'a>(
    ctx: &'a Context,
    compiled: &Compiled,
    raygen: ProgId,
    tc: &'a TraceCx<'a>,
    dim: [u32; 3],
) -> Result<(Faults, Duration), JitError> {
    let start = Instant::now();
    let bound = bind(ctx, compiled, &[Object::Program(raygen), Object::Context]);
    let total = dim.iter().map(|&d| d as u64).product::<u64>();
    let groups = total.div_ceil(LANES as u64);
    let fuel = ctx.config.interp.fuel;
    let faults: Mutex<Faults> = Mutex::new(Vec::new());
    let starved = std::sync::atomic::AtomicBool::new(false);
    let words = (compiled.layout.size as usize).div_ceil(16);
    let run_group = |g: u64, frame: &mut Vec<u128>| {
        frame.iter_mut().for_each(|w| *w = 0);
        let base = frame.as_mut_ptr() as *mut u8;
        let mut index = [0u32; 3 * LANES];
        for lane in 0..LANES {
            let linear = g * LANES as u64 + lane as u64;
            let pc = if linear < total { 0 } else { EXIT };
            index[lane] = (linear % dim[0] as u64) as u32;
            index[LANES + lane] = (linear / dim[0] as u64 % dim[1] as u64) as u32;
            index[2 * LANES + lane] = (linear / (dim[0] as u64 * dim[1] as u64)) as u32;
            // SAFETY: the PC slab lies inside the frame.
            unsafe { *(base.add(compiled.layout.pcs as usize + 4 * lane) as *mut i32) = pc };
        }
        let mut hc = HostCx {
            buffers: bound.buffers.clone(),
            textures: bound.textures.clone(),
            faults: [None; LANES],
            trace: Some(tc),
        };
        let mut env = Env {
            launch_index: index.as_ptr(),
            launch_dim: [dim[0], dim[1], dim[2], 0],
            vars: bound.vars.as_ptr(),
            fuel,
            status: 0,
            depth: 0,
            host: (&mut hc as *mut HostCx).cast(),
            ray: std::ptr::null(),
            hit_t: std::ptr::null(),
            prim: std::ptr::null(),
            attrs: std::ptr::null(),
            payload: std::ptr::null_mut(),
            ray_type: 0,
            _pad: 0,
            decision: std::ptr::null_mut(),
        };
        // SAFETY: the frame has the layout's size, `env` matches `codegen::env`.
        unsafe { (compiled.func)(base, &mut env) };
        if env.status != 0 {
            starved.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        let mut f = faults.lock().unwrap_or_else(|p| p.into_inner());
        for (lane, fault) in hc.faults.iter().enumerate() {
            if let Some((code, detail)) = fault {
                f.push((g * LANES as u64 + lane as u64, *code, *detail));
            }
        }
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(ctx.config.threads.unwrap_or(0))
        .build()
        .map_err(|e| JitError(format!("threads: {e}")))?;
    pool.install(|| {
        (0..groups)
            .into_par_iter()
            .for_each_init(|| vec![0u128; words], |frame, g| run_group(g, frame))
    });
    if let Some(e) = tc.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
        return Err(JitError(e));
    }
    if starved.into_inner() {
        return Err(JitError(format!(
            "out of fuel: a lane group ran more than {fuel} block steps (a runaway loop?)"
        )));
    }
    let mut faults = faults.into_inner().unwrap_or_else(|p| p.into_inner());
    faults.sort();
    Ok((faults, start.elapsed()))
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

/// What the recursive mode handles: built-in triangles, closest hit, any hit and miss programs.
fn scene_supported(summary: &rtx_host::SceneSummary) -> Result<(), JitError> {
    if !summary.triangle_only {
        return Err(JitError(
            "programmable geometry (intersection programs) is not handled by the JIT yet".into(),
        ));
    }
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
    let Some(e) = ctx.entries().get(entry).copied() else {
        return Err(JitError(format!("entry point {entry} does not exist")));
    };
    let summary = ctx.summary();
    scene_supported(&summary)?;
    let v = ctx.verified();
    let no_transforms = !summary.has_transforms;
    compile_with(v, e.raygen, no_transforms)?;
    for rt in 0..ctx.ray_type_count() {
        if let Some(p) = ctx.miss_program(rt) {
            compile_with(v, p, no_transforms)?;
        }
        for mi in 0..ctx.material_count() {
            let (ch, ah) = ctx
                .material(rtx_host::MaterialHandle(mi as u32))
                .hit_programs(rt);
            for p in [ch, ah].into_iter().flatten() {
                compile_with(v, p, no_transforms)?;
            }
        }
    }
    Ok(())
}
