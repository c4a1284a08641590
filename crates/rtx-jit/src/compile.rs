//! Compiling one program: the variable block's layout, the ISA and Cranelift settings,
//! the host-call imports, and the finished function.

use super::*;

/// The Rust function behind each host call.
fn host_fn(c: codegen::HostCall) -> HostFn {
    use codegen::HostCall as H;
    match c {
        H::LdBuf => host_ld_buf,
        H::StBuf => host_st_buf,
        H::Throw => host_throw,
        H::Atom => host_atom,
        H::Tex => host_tex,
        H::Trace => host_trace,
        H::Potential => host_potential,
        H::Report => host_report,
        H::Suspend => sched::host_suspend,
        H::Math => host_math,
        H::Printf => host_printf,
        H::Poll => host_poll,
        H::Visit => host_visit,
        H::Call => host_callable,
        H::CallIndirect => host_call_indirect,
        H::BufSize => host_buf_size,
    }
}

/// The signature every host call has (see `codegen::HostCall`).
type HostFn = extern "C" fn(*mut Env, u32, u32, *const u32, *mut u32) -> u32;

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
pub(crate) fn compile_for(
    v: &Verified,
    p: ProgId,
    no_transforms: bool,
    scheduled: bool,
    disasm: bool,
) -> Result<Compiled, JitError> {
    let start = Instant::now();
    let m = v.module();
    let prog = m.program(p);
    let mut attr_slabs = vec![None; m.attributes.len()];
    let mut attr_total = 0u32;
    for (i, a) in m.attributes.iter().enumerate() {
        if let Some(w) = rtx_lower::var_words(m, a.ty) {
            attr_slabs[i] = Some(attr_total);
            attr_total += w as u32;
        }
    }
    let layout = codegen::layout(m, prog).map_err(|e| JitError(format!("@{}: {e}", prog.name)))?;
    let (var_slots, vars_size) = rtx_lower::var_slots(m);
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
    for c in codegen::HostCall::ALL {
        jb.symbol(c.symbol(), host_fn(c) as *const u8);
    }
    let mut module = JITModule::new(jb);
    let ptr = types::I64;
    let mut host_sig = module.make_signature();
    for t in [ptr, types::I32, types::I32, ptr, ptr] {
        host_sig.params.push(AbiParam::new(t));
    }
    host_sig.returns.push(AbiParam::new(types::I32));
    let err = |e: cranelift_module::ModuleError| JitError(format!("cranelift: {e}"));
    let mut declared = Vec::new();
    for c in codegen::HostCall::ALL {
        declared.push(
            module
                .declare_function(c.symbol(), Linkage::Import, &host_sig)
                .map_err(err)?,
        );
    }
    let mut sig = module.make_signature();
    sig.params.push(AbiParam::new(ptr));
    sig.params.push(AbiParam::new(ptr));
    let fid = module
        .declare_function(&prog.name, Linkage::Local, &sig)
        .map_err(err)?;
    let mut ctx = module.make_context();
    ctx.func.name = UserFuncName::user(0, fid.as_u32());
    let calls = declared
        .iter()
        .map(|f| module.declare_func_in_func(*f, &mut ctx.func))
        .collect();
    let imports = Imports {
        var_slots: var_slots.clone(),
        calls,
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
        cont_slabs: cont_slabs(v.module(), prog),
        reads_f64_ray: reads_f64_ray(prog),
        reads_xform: prog
            .blocks
            .iter()
            .flat_map(|b| &b.insts)
            .any(|i| i.opcode == rtx_ir::Opcode::Xform),
    })
}

/// The staging slabs of `p`'s continuation frame that its `cont.save`s and `cont.restore`s
/// use (a slot's component `k` at slab `slot + packed_offsets[k]`, as `codegen` places it),
/// ascending: the rest of the one-slab-per-byte staging area is never read.
fn cont_slabs(m: &rtx_ir::Module, p: &rtx_ir::Program) -> Vec<u32> {
    use rtx_ir::{Opcode, Operand};
    let mut slabs: Vec<u32> = p
        .blocks
        .iter()
        .flat_map(|b| &b.insts)
        .filter(|i| matches!(i.opcode, Opcode::ContSave | Opcode::ContRestore))
        .filter_map(|i| match (i.args.first(), i.ty) {
            (Some(Operand::Slot(slot)), Some(ty)) => {
                Some((*slot, rtx_lower::packed_offsets(m, ty)?))
            }
            _ => None,
        })
        .flat_map(|(slot, offs)| offs.into_iter().map(move |o| slot + o))
        .collect();
    slabs.sort_unstable();
    slabs.dedup();
    slabs
}

/// Whether `p` reads the ray or the hit distance in f64, so that its callers pass them.
fn reads_f64_ray(p: &rtx_ir::Program) -> bool {
    use rtx_ir::{Opcode, Operand, ScalarType, Semantic};
    p.blocks.iter().flat_map(|b| &b.insts).any(|i| {
        i.opcode == Opcode::Sreg
            && i.ty.and_then(|t| t.elem()) == Some(ScalarType::F64)
            && matches!(
                i.args.first(),
                Some(Operand::Semantic(
                    Semantic::RayOrigin
                        | Semantic::RayDirection
                        | Semantic::RayTmin
                        | Semantic::RayTmax
                        | Semantic::HitT
                ))
            )
    })
}
