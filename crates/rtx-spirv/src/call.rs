//! `call` and `call.indirect`: a callable program run inside its caller, at the caller's
//! scope (the scene's table of callee places) and ray, one trace depth down, as on the
//! interpreter: past the depth limit STACK_OVERFLOW, an id naming no callable of the
//! prototype's signature INVALID_PROGRAM_ID.

use crate::emit::{internal, Emit, Res, EXIT_STATE};
use crate::inst::value;
use crate::layout::*;
use crate::program::Func;
use rspirv::spirv::Word;
use rtx_ir::opcodes::exception_codes as codes;
use rtx_ir::{Inst, Opcode, Operand, ProgId};

/// The variable block of callable `callee` called from the block `place`.
fn callee_place(e: &mut Emit, place: Word, callee: ProgId) -> Res<Word> {
    let n =
        e.m.programs
            .iter()
            .filter(|p| p.kind == rtx_ir::ProgramKind::Callable)
            .count() as u32;
    let table = e.scene_header(SCENE_CALL_PLACES)?;
    let nc = e.c_u32(n);
    let row = e.imul(place, nc)?;
    let col = e.c_u32(e.callable_ordinal(callee));
    let i = e.iadd(row, col)?;
    let i = e.iadd(table, i)?;
    e.scene(i)
}

pub(crate) fn call(f: &mut Func, inst: &Inst, next: u32) -> Res<()> {
    let m = f.e.m;
    let (targets, selector, first): (Vec<ProgId>, Option<Word>, usize) = match inst.opcode {
        Opcode::Call => {
            let Operand::Callee(c) = inst.args[0] else {
                unreachable!("the verifier checked the operands")
            };
            (vec![c], None, 1)
        }
        _ => {
            let Operand::Callee(proto) = inst.args[1] else {
                unreachable!("the verifier checked the operands")
            };
            let id = value(f, &inst.args[0])?;
            (m.indirect_targets(proto).collect(), Some(id), 2)
        }
    };
    let args: Vec<Word> = inst.args[first..]
        .iter()
        .map(|a| value(f, a))
        .collect::<Res<_>>()?;
    let rcx = f
        .rcx
        .or(f.call_rcx)
        .expect("a calling program has a ray context");
    let dst = inst.dst.map(|d| f.regs[d.index()]);
    // The interpreter's depth here: the trace level, one more inside a traversal, and the
    // calls nested since.
    let offset = f.depth
        + matches!(
            f.p.kind,
            rtx_ir::ProgramKind::Intersection | rtx_ir::ProgramKind::AnyHit
        ) as u32;
    let place = f.place;
    let e = &mut *f.e;
    let z = e.c_u32(0);
    let overflow = |e: &mut Emit| e.raise(STATE_EXCEPTION, codes::STACK_OVERFLOW, [z, z, z]);
    // One callee: the call, or STACK_OVERFLOW at the depth limit.
    let run = |e: &mut Emit, callee: ProgId| -> Res<()> {
        if offset >= e.max_depth {
            return overflow(e);
        }
        let level =
            e.b.load(e.t_u32, None, e.lv.depth, None, [])
                .map_err(internal)?;
        let off = e.c_u32(offset);
        let at = e.iadd(level, off)?;
        let max = e.c_u32(e.max_depth);
        let deep =
            e.b.u_greater_than_equal(e.t_bool, None, at, max)
                .map_err(internal)?;
        let key = e.program_key(callee, offset + 1, 0);
        let fun = e.func(key);
        let p = callee_place(e, place, callee)?;
        let ret = match m.program(callee).ret {
            Some(t) => e.ty(t),
            None => e.t_void,
        };
        let mut all = vec![p, rcx];
        all.extend(&args);
        e.if_else(deep, overflow, |e| {
            let r = e.b.function_call(ret, None, fun, all).map_err(internal)?;
            if let Some(d) = dst {
                e.b.store(d, r, None, []).map_err(internal)?;
            }
            Ok(())
        })
    };
    match selector {
        None => run(e, targets[0])?,
        Some(id) => {
            // A switch over the prototype's callables; any other id is INVALID_PROGRAM_ID.
            let merge = e.b.id();
            let default = e.b.id();
            let labels: Vec<Word> = targets.iter().map(|_| e.b.id()).collect();
            e.b.selection_merge(merge, rspirv::spirv::SelectionControl::NONE)
                .map_err(internal)?;
            let cases = targets
                .iter()
                .zip(&labels)
                .map(|(t, l)| (rspirv::dr::Operand::LiteralBit32(t.index() as u32), *l));
            e.b.switch(id, default, cases).map_err(internal)?;
            for (t, l) in targets.iter().zip(&labels) {
                e.b.begin_block(Some(*l)).map_err(internal)?;
                run(e, *t)?;
                e.b.branch(merge).map_err(internal)?;
            }
            e.b.begin_block(Some(default)).map_err(internal)?;
            e.raise(STATE_EXCEPTION, codes::INVALID_PROGRAM_ID, [id, z, z])?;
            e.b.branch(merge).map_err(internal)?;
            e.b.begin_block(Some(merge)).map_err(internal)?;
        }
    }
    let ok = e.running()?;
    let (n, x) = (e.c_u32(next), e.c_u32(EXIT_STATE));
    let pc = e.b.select(e.t_u32, None, ok, n, x).map_err(internal)?;
    f.set_pc(pc)
}
