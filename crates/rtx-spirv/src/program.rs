//! One program as a SPIR-V function: its registers, its states and the loop that steps
//! them (see the crate's module comment in `emit.rs`). The instructions themselves are in
//! `inst.rs`.

use crate::emit::{internal, may_throw, Emit, EmitError, FnKey, Res, EXIT_STATE};
use crate::layout::*;
use rspirv::dr::Operand as SpvOperand;
use rspirv::spirv::{self, StorageClass, Word};
use rtx_ir::{Block, Opcode, Program, ProgramKind};

/// The function being emitted: its registers, program counter and states.
pub(crate) struct Func<'a, 'm> {
    pub e: &'a mut Emit<'m>,
    pub p: &'m Program,
    /// A function-local variable per register.
    pub regs: Vec<Word>,
    pub pc: Word,
    /// The function's parameter: which place's variable block it reads.
    pub place: Word,
    /// The state of each block's first instruction.
    pub block_state: Vec<u32>,
    /// Hit, miss, any hit and intersection programs: the trace's ray context and payload.
    pub rcx: Option<Word>,
    pub payload: Option<Word>,
    /// The trace depth this copy runs at, and (intersection programs) the ray type.
    pub depth: u32,
    pub ray_type: u32,
    /// A resumable program (ray generation, closest hit, miss): `trace` suspends it.
    pub sm: bool,
    /// What a call passes as the callee's ray context where this program has none.
    pub call_rcx: Option<Word>,
    /// A callable's return value, returned when its loop ends.
    pub retval: Option<Word>,
    /// The continuation frame of a program in continuation form: one word per byte offset
    /// of the packed layout (`cont.save` and `cont.restore` slots).
    pub frame: Option<Word>,
}

impl Func<'_, '_> {
    pub fn set_pc(&mut self, v: Word) -> Res<()> {
        self.e.b.store(self.pc, v, None, []).map_err(internal)
    }
    pub fn state_of(&self, b: Block) -> u32 {
        self.block_state[b.index()]
    }
    /// Names the program in a message about it.
    pub fn unsupported(&self, what: &str) -> EmitError {
        EmitError(format!(
            "the SPIR-V backend does not compile {what} yet (in @{})",
            self.p.name
        ))
    }
}

/// Emits the program of `key` as the function declared for it.
pub(crate) fn function(e: &mut Emit, key: FnKey) -> Res<()> {
    let FnKey::Program {
        prog: pid,
        depth,
        ray_type,
    } = key
    else {
        unreachable!("a program's key")
    };
    let m = e.m;
    let p = m.program(pid);
    let f = e.functions[&key];
    // The payload struct: the program's own, or for an intersection program its ray type's.
    let payload_struct = match p.kind {
        ProgramKind::Intersection => m
            .ray_types
            .iter()
            .find(|r| r.index == ray_type)
            .map(|r| r.payload),
        _ => p.payload,
    };
    let carries = matches!(
        p.kind,
        ProgramKind::ClosestHit
            | ProgramKind::AnyHit
            | ProgramKind::Miss
            | ProgramKind::Intersection
    );
    let callable = p.kind == ProgramKind::Callable;
    // Ray generation, closest hit and miss programs are resumable: the state machine's.
    let sm = matches!(
        p.kind,
        ProgramKind::RayGen | ProgramKind::ClosestHit | ProgramKind::Miss
    );
    let traces = p
        .blocks
        .iter()
        .flat_map(|b| &b.insts)
        .any(|i| i.opcode == Opcode::Trace);
    if traces && (!sm || p.continuation.is_none()) {
        return Err(EmitError(format!(
            "the SPIR-V backend resumes a program after `trace` in continuation form (the \
             default passes' split), and @{} is {}",
            p.name,
            if sm {
                "not in it"
            } else {
                "not a ray generation, closest hit or miss program"
            }
        )));
    }
    let ft = match (carries, payload_struct) {
        _ if callable => e.callable_fn_type(pid),
        _ if sm => e.sm_fn_type(if p.kind == ProgramKind::RayGen {
            None
        } else {
            payload_struct
        }),
        (true, Some(s)) => e.payload_fn_type(s),
        (false, _) => e.t_plain_fn,
        (true, None) => {
            return Err(EmitError(format!(
                "@{} has no payload type for ray type {ray_type}",
                p.name
            )))
        }
    };
    let ret = match p.ret {
        Some(t) if callable => e.ty(t),
        _ if sm => e.t_u32,
        _ => e.t_void,
    };
    e.b.begin_function(ret, Some(f), spirv::FunctionControl::NONE, ft)
        .map_err(internal)?;
    e.b.name(f, &p.name);
    let place = e.b.function_parameter(e.t_u32).map_err(internal)?;
    let start = if sm {
        Some(e.b.function_parameter(e.t_u32).map_err(internal)?)
    } else {
        None
    };
    let (mut rcx, mut payload) = (None, None);
    let mut params = Vec::new();
    if callable {
        let pr = e.ptr(StorageClass::Function, e.t_rcx);
        rcx = Some(e.b.function_parameter(pr).map_err(internal)?);
        for r in &p.params {
            let t = e.ty(p.reg_type(*r));
            params.push((*r, e.b.function_parameter(t).map_err(internal)?));
        }
    }
    if carries {
        let pr = e.ptr(StorageClass::Function, e.t_rcx);
        rcx = Some(e.b.function_parameter(pr).map_err(internal)?);
        let st = e.ty(rtx_ir::Type::Struct(payload_struct.unwrap()));
        let pp = e.ptr(StorageClass::Function, st);
        payload = Some(e.b.function_parameter(pp).map_err(internal)?);
    }
    e.b.begin_block(None).map_err(internal)?;
    let calls = p
        .blocks
        .iter()
        .flat_map(|b| &b.insts)
        .any(|i| matches!(i.opcode, Opcode::Call | Opcode::CallIndirect));
    let call_rcx = if calls && rcx.is_none() {
        let pr = e.ptr(StorageClass::Function, e.t_rcx);
        let init = e.null(e.t_rcx);
        Some(e.b.variable(pr, None, StorageClass::Function, Some(init)))
    } else {
        None
    };
    let retval = match p.ret {
        Some(t) if callable => {
            let tt = e.ty(t);
            let pt = e.ptr(StorageClass::Function, tt);
            let init = e.null(tt);
            Some((
                tt,
                e.b.variable(pt, None, StorageClass::Function, Some(init)),
            ))
        }
        _ => None,
    };
    let frame = match p.continuation {
        // A resumable program's frame is its level's, which outlives the call.
        Some(_) if sm => None,
        Some(bytes) => {
            let n = e.c_u32(bytes + 8);
            let arr = e.b.type_array(e.t_u32, n);
            let pa = e.ptr(StorageClass::Function, arr);
            Some(e.b.variable(pa, None, StorageClass::Function, None))
        }
        None => None,
    };
    // Registers start zeroed, as on the interpreter.
    let mut regs = Vec::new();
    for r in &p.regs {
        let t = e.ty(r.ty);
        let pt = e.ptr(StorageClass::Function, t);
        let init = e.null(t);
        let v = e.b.variable(pt, None, StorageClass::Function, Some(init));
        regs.push(v);
    }
    let pt = e.ptr(StorageClass::Function, e.t_u32);
    let zero = e.c_u32(0);
    let pc = e.b.variable(pt, None, StorageClass::Function, Some(zero));
    for (r, v) in &params {
        e.b.store(regs[r.index()], *v, None, []).map_err(internal)?;
    }
    if let Some(start) = start {
        e.b.store(pc, start, None, []).map_err(internal)?;
    }
    // States: each block, and the rest of a block after an instruction that may throw.
    let mut segments: Vec<(usize, usize, usize)> = Vec::new();
    // The payload register of the trace each state resumes after, if it does.
    let mut resumes: Vec<Option<rtx_ir::Reg>> = Vec::new();
    let mut block_state = Vec::new();
    for (bi, blk) in p.blocks.iter().enumerate() {
        block_state.push(segments.len() as u32);
        let (mut start, mut resume) = (0, None);
        for (i, inst) in blk.insts.iter().enumerate() {
            if may_throw(inst.opcode) && i + 1 < blk.insts.len() {
                segments.push((bi, start, i + 1));
                resumes.push(resume);
                start = i + 1;
                resume = match (inst.opcode, inst.args.last()) {
                    (Opcode::Trace, Some(rtx_ir::Operand::Reg(r))) => Some(*r),
                    _ => None,
                };
            }
        }
        segments.push((bi, start, blk.insts.len()));
        resumes.push(resume);
    }
    let (header, body, sw_merge, cont, merge) = (e.b.id(), e.b.id(), e.b.id(), e.b.id(), e.b.id());
    let labels: Vec<Word> = segments.iter().map(|_| e.b.id()).collect();
    e.b.branch(header).map_err(internal)?;
    e.b.begin_block(Some(header)).map_err(internal)?;
    e.b.loop_merge(merge, cont, spirv::LoopControl::NONE, [])
        .map_err(internal)?;
    e.b.branch(body).map_err(internal)?;
    e.b.begin_block(Some(body)).map_err(internal)?;
    let pcv = e.b.load(e.t_u32, None, pc, None, []).map_err(internal)?;
    e.b.selection_merge(sw_merge, spirv::SelectionControl::NONE)
        .map_err(internal)?;
    let cases: Vec<(SpvOperand, Word)> = labels
        .iter()
        .enumerate()
        .map(|(k, l)| (SpvOperand::LiteralBit32(k as u32), *l))
        .collect();
    e.b.switch(pcv, sw_merge, cases).map_err(internal)?;
    let mut func = Func {
        e,
        p,
        regs,
        pc,
        place,
        block_state,
        rcx,
        payload,
        depth,
        ray_type,
        sm,
        call_rcx,
        retval: retval.map(|r| r.1),
        frame,
    };
    for (k, &(bi, start, end)) in segments.iter().enumerate() {
        func.e.b.begin_block(Some(labels[k])).map_err(internal)?;
        if let Some(r) = resumes[k] {
            crate::hit::resume_payload(&mut func, r)?;
        }
        let insts = &p.blocks[bi].insts[start..end];
        for (i, inst) in insts.iter().enumerate() {
            let last = i + 1 == insts.len();
            // A state ending after a throwing instruction goes on to the next state.
            let next = (last && !inst.opcode.info().is_terminator()).then_some(k as u32 + 1);
            crate::inst::lower(&mut func, inst, next)?;
        }
        func.e.b.branch(sw_merge).map_err(internal)?;
    }
    let e = func.e;
    e.b.begin_block(Some(sw_merge)).map_err(internal)?;
    e.b.branch(cont).map_err(internal)?;
    // The step's fuel: at zero, the invocation stops as out of fuel.
    e.b.begin_block(Some(cont)).map_err(internal)?;
    let fuel =
        e.b.load(e.t_u32, None, e.p_fuel, None, [])
            .map_err(internal)?;
    let one = e.c_u32(1);
    let left = e.b.i_sub(e.t_u32, None, fuel, one).map_err(internal)?;
    e.b.store(e.p_fuel, left, None, []).map_err(internal)?;
    let empty = e.b.i_equal(e.t_bool, None, fuel, zero).map_err(internal)?;
    let st =
        e.b.load(e.t_u32, None, e.p_state, None, [])
            .map_err(internal)?;
    let oof = e.c_u32(STATE_OUT_OF_FUEL);
    let st2 =
        e.b.select(e.t_u32, None, empty, oof, st)
            .map_err(internal)?;
    e.b.store(e.p_state, st2, None, []).map_err(internal)?;
    let exit = e.c_u32(EXIT_STATE);
    let pcv = e.b.load(e.t_u32, None, pc, None, []).map_err(internal)?;
    let pc2 =
        e.b.select(e.t_u32, None, empty, exit, pcv)
            .map_err(internal)?;
    e.b.store(pc, pc2, None, []).map_err(internal)?;
    let mut done = e.b.i_equal(e.t_bool, None, pc2, exit).map_err(internal)?;
    if sm {
        let flag =
            e.b.load(e.t_u32, None, e.lv.trace_flag, None, [])
                .map_err(internal)?;
        let z = e.c_u32(0);
        let suspended = e.b.i_not_equal(e.t_bool, None, flag, z).map_err(internal)?;
        done =
            e.b.logical_or(e.t_bool, None, done, suspended)
                .map_err(internal)?;
    }
    e.b.branch_conditional(done, merge, header, [])
        .map_err(internal)?;
    e.b.begin_block(Some(merge)).map_err(internal)?;
    match retval {
        _ if sm => {
            let r = e.b.load(e.t_u32, None, pc, None, []).map_err(internal)?;
            e.b.ret_value(r).map_err(internal)?;
        }
        Some((tt, v)) => {
            let r = e.b.load(tt, None, v, None, []).map_err(internal)?;
            e.b.ret_value(r).map_err(internal)?;
        }
        None => e.b.ret().map_err(internal)?,
    }
    e.b.end_function().map_err(internal)?;
    Ok(())
}
