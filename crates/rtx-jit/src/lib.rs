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

/// The environment of one lane group's call. `codegen::env` has its field offsets.
#[repr(C)]
struct Env {
    launch_index: *const u32,
    launch_dim: [u32; 4],
    vars: *const u8,
    fuel: u64,
    status: u32,
    _pad: u32,
    host: *mut HostCx<'static>,
}

/// What host calls need: the buffers and textures bound for the program, and where faults go.
struct HostCx<'a> {
    buffers: Vec<Option<&'a Buffer>>,
    textures: Vec<Option<(&'a rtx_host::TextureSampler, &'a Buffer)>>,
    /// Per lane: (exception code, detail) when it faulted.
    faults: [Option<(u32, [u32; 3])>; LANES],
}

type EntryFn = unsafe extern "C" fn(*mut u8, *mut Env);

/// A compiled program.
pub struct Compiled {
    _module: JITModule,
    func: EntryFn,
    layout: Layout,
    var_offsets: Vec<Option<u32>>,
    vars_size: usize,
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

/// Compiles ray generation program `p` of `v`.
pub fn compile(v: &Verified, p: ProgId) -> Result<Compiled, JitError> {
    let start = Instant::now();
    let m = v.module();
    let prog = m.program(p);
    if prog.kind != ProgramKind::RayGen {
        return Err(JitError(format!(
            "@{}: the JIT compiles ray generation programs only so far",
            prog.name
        )));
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
    let imports = Imports {
        var_offsets: var_offsets.clone(),
        ld_buf: ld_ref,
        st_buf: st_ref,
        throw: th_ref,
        atom: at_ref,
        tex: tx_ref,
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
        compile_time: start.elapsed(),
        clif_insts,
        clif,
    })
}

/// The value a ray generation program sees for variable `name` (program, then context).
fn raygen_binding<'c>(ctx: &'c Context, p: ProgId, name: &str) -> Option<&'c Binding> {
    ctx.get(Object::Program(p), name)
        .or_else(|| ctx.get(Object::Context, name))
}

/// Launches entry `entry` of `ctx` over `dims` with its ray generation program compiled.
/// Bindings are checked first, as for an interpreted launch; exceptions run the entry's
/// exception program (on the interpreter) for the launch indices that raised them.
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
    let verified = ctx.verified().clone();
    let compiled = compile(&verified, e.raygen)?;
    let m = verified.module();
    let start = Instant::now();
    // Variables, encoded once per launch.
    let mut vars = vec![0u8; compiled.vars_size.max(4)];
    for (i, d) in m.variables.iter().enumerate() {
        let Some(off) = compiled.var_offsets[i] else {
            continue;
        };
        if let Some(Binding::Value(v)) = raygen_binding(ctx, e.raygen, &d.name) {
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
    let buffers: Vec<Option<&Buffer>> = m
        .buffers
        .iter()
        .map(|b| match raygen_binding(ctx, e.raygen, &b.name) {
            Some(Binding::Buffer(h)) => Some(ctx.buffer(*h)),
            _ => None,
        })
        .collect();
    let textures: Vec<Option<(&rtx_host::TextureSampler, &Buffer)>> = m
        .textures
        .iter()
        .map(|t| match raygen_binding(ctx, e.raygen, &t.name) {
            Some(Binding::Texture(h)) => {
                let s = ctx.texture(*h);
                Some((s, ctx.buffer(s.buffer)))
            }
            _ => None,
        })
        .collect();
    let total = dim.iter().map(|&d| d as u64).product::<u64>();
    let groups = total.div_ceil(LANES as u64);
    let fuel = ctx.config.interp.fuel;
    let faults: Mutex<Vec<(u64, u32, [u32; 3])>> = Mutex::new(Vec::new());
    let starved = std::sync::atomic::AtomicBool::new(false);
    let words = (compiled.layout.size as usize).div_ceil(16);
    let run_group = |g: u64, frame: &mut Vec<u128>| {
        frame.iter_mut().for_each(|w| *w = 0);
        let base = frame.as_mut_ptr() as *mut u8;
        let mut index = [0u32; 3 * LANES];
        for lane in 0..LANES {
            let linear = g * LANES as u64 + lane as u64;
            let pc = if linear < total { 0 } else { EXIT };
            let x = (linear % dim[0] as u64) as u32;
            let y = (linear / dim[0] as u64 % dim[1] as u64) as u32;
            let z = (linear / (dim[0] as u64 * dim[1] as u64)) as u32;
            index[lane] = x;
            index[LANES + lane] = y;
            index[2 * LANES + lane] = z;
            // SAFETY: the PC slab lies inside the frame.
            unsafe { *(base.add(compiled.layout.pcs as usize + 4 * lane) as *mut i32) = pc };
        }
        let mut hc = HostCx {
            buffers: buffers.clone(),
            textures: textures.clone(),
            faults: [None; LANES],
        };
        let mut env = Env {
            launch_index: index.as_ptr(),
            launch_dim: [dim[0], dim[1], dim[2], 0],
            vars: vars.as_ptr(),
            fuel,
            status: 0,
            _pad: 0,
            host: (&mut hc as *mut HostCx).cast(),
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
    if starved.into_inner() {
        return Err(JitError(format!(
            "out of fuel: a lane group ran more than {fuel} block steps (a runaway loop?)"
        )));
    }
    let mut faults = faults.into_inner().unwrap_or_else(|p| p.into_inner());
    faults.sort();
    let time = start.elapsed();
    for (linear, code, detail) in &faults {
        let x = (linear % dim[0] as u64) as u32;
        let y = (linear / dim[0] as u64 % dim[1] as u64) as u32;
        let z = (linear / (dim[0] as u64 * dim[1] as u64)) as u32;
        ctx.run_exception_program(entry, [x, y, z], dim, *code, *detail)?;
    }
    Ok((
        LaunchStats {
            indices: total,
            exceptions: faults.len() as u64,
            rays: 0,
            time,
            builds: Vec::new(),
        },
        compiled.compile_time,
    ))
}

/// Whether the JIT can compile every ray generation program the context's entries use.
pub fn supports(ctx: &Context) -> Result<(), JitError> {
    for e in ctx.entries() {
        compile(ctx.verified(), e.raygen)?;
    }
    Ok(())
}
