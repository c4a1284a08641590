//! Buffer access: each buffer is a storage buffer of the host's packed words, its sizes in
//! the parameter block. An index out of range stops the program with exception
//! BUFFER_INDEX_OUT_OF_RANGE and the index as its detail, as on every executor.

use crate::emit::{internal, Emit, Res, EXIT_STATE};
use crate::inst::{def, from_words, to_words, value};
use crate::layout::*;
use crate::program::Func;
use rspirv::spirv::{self, Word};
use rtx_ir::opcodes::exception_codes as codes;
use rtx_ir::{BufferId, Inst, Opcode, Operand, ScalarType, Type};

fn buffer_of(inst: &Inst) -> BufferId {
    let Operand::Buffer(b) = inst.args[0] else {
        unreachable!("the verifier checked the operands")
    };
    b
}

/// Size word `k` of buffer `b` from the parameter block.
fn size_word(e: &mut Emit, b: BufferId, k: u32) -> Res<Word> {
    e.param(P_BUFFERS + 4 * b.index() as u32 + k)
}

/// `buf.size`: the buffer's size in as many dimensions as the result has lanes.
pub(crate) fn size(f: &mut Func, inst: &Inst) -> Res<()> {
    let b = buffer_of(inst);
    let t = inst.ty.unwrap();
    let n = t.lanes().unwrap_or(1);
    let parts: Vec<Word> = (0..n as u32)
        .map(|k| size_word(f.e, b, k))
        .collect::<Res<_>>()?;
    let v = if n == 1 {
        parts[0]
    } else {
        let tt = f.e.ty(t);
        f.e.b
            .composite_construct(tt, None, parts)
            .map_err(internal)?
    };
    def(f, inst, v)
}

/// Atomic `op` of scalar type `s` (a 32- or 64-bit integer, or f32 for exchange) on the
/// word at `ptr` (a pointer to an unsigned integer of `s`'s width), with operand `a` (and for
/// `atom.cas`, the new value `c`); returns the old value, as an `s`.
fn integer_atomic(
    e: &mut Emit,
    ptr: Word,
    op: Opcode,
    s: ScalarType,
    a: Word,
    c: Option<Word>,
) -> Res<Word> {
    let wide = matches!(s, ScalarType::I64 | ScalarType::U64);
    let unsigned = if wide {
        ScalarType::U64
    } else {
        ScalarType::U32
    };
    let u = e.scalar(unsigned);
    let st = e.scalar(s);
    let signed = matches!(s, ScalarType::I32 | ScalarType::I64);
    let as_u = |e: &mut Emit, x: Word| -> Res<Word> {
        if s == unsigned {
            Ok(x)
        } else {
            e.b.bitcast(u, None, x).map_err(internal)
        }
    };
    let aw = as_u(e, a)?;
    let scope = e.c_u32(spirv::Scope::Device as u32);
    let relaxed = e.c_u32(0);
    let old = match op {
        Opcode::AtomAdd => e.b.atomic_i_add(u, None, ptr, scope, relaxed, aw),
        Opcode::AtomMin if signed => e.b.atomic_s_min(u, None, ptr, scope, relaxed, aw),
        Opcode::AtomMin => e.b.atomic_u_min(u, None, ptr, scope, relaxed, aw),
        Opcode::AtomMax if signed => e.b.atomic_s_max(u, None, ptr, scope, relaxed, aw),
        Opcode::AtomMax => e.b.atomic_u_max(u, None, ptr, scope, relaxed, aw),
        Opcode::AtomExch => e.b.atomic_exchange(u, None, ptr, scope, relaxed, aw),
        _ => {
            // `atom.cas buf, i, compare, new`.
            let nw = as_u(e, c.expect("atom.cas has a new value"))?;
            e.b.atomic_compare_exchange(u, None, ptr, scope, relaxed, relaxed, nw, aw)
        }
    }
    .map_err(internal)?;
    if s == unsigned {
        Ok(old)
    } else {
        e.b.bitcast(st, None, old).map_err(internal)
    }
}

/// `atom.add.f32` on word `i` of buffer `buf`: a compare-and-swap loop over the word's bits,
/// adding `a` as `add.f32` does (one rounding, a NaN canonical), until no other invocation
/// changed the word in between. Returns the old value. (No device feature needed, where
/// `OpAtomicFAddEXT` would want `VK_EXT_shader_atomic_float`.)
fn f32_atomic_add(f: &mut Func, buf: Word, i: Word, a: Word) -> Res<Word> {
    let f32t = f.e.scalar(ScalarType::F32);
    let (u, scope, relaxed) = (
        f.e.t_u32,
        f.e.c_u32(spirv::Scope::Device as u32),
        f.e.c_u32(0),
    );
    let ptr = f.e.word_ptr(buf, i)?;
    let (pre, header, body, cont, done) =
        (f.e.b.id(), f.e.b.id(), f.e.b.id(), f.e.b.id(), f.e.b.id());
    f.e.b.branch(pre).map_err(internal)?;
    f.e.b.begin_block(Some(pre)).map_err(internal)?;
    let first =
        f.e.b
            .atomic_load(u, None, ptr, scope, relaxed)
            .map_err(internal)?;
    f.e.b.branch(header).map_err(internal)?;
    f.e.b.begin_block(Some(header)).map_err(internal)?;
    let seen = f.e.b.id();
    let got = f.e.b.id();
    f.e.b
        .phi(u, Some(seen), [(first, pre), (got, cont)])
        .map_err(internal)?;
    f.e.b
        .loop_merge(done, cont, spirv::LoopControl::NONE, [])
        .map_err(internal)?;
    f.e.b.branch(body).map_err(internal)?;
    f.e.b.begin_block(Some(body)).map_err(internal)?;
    let old = f.e.b.bitcast(f32t, None, seen).map_err(internal)?;
    let sum = crate::arith::binary(f, Opcode::Add, Type::Scalar(ScalarType::F32), old, a)?;
    let e = &mut *f.e;
    let bits = e.b.bitcast(u, None, sum).map_err(internal)?;
    e.b.atomic_compare_exchange(u, Some(got), ptr, scope, relaxed, relaxed, bits, seen)
        .map_err(internal)?;
    e.b.branch(cont).map_err(internal)?;
    e.b.begin_block(Some(cont)).map_err(internal)?;
    let swapped = e.b.i_equal(e.t_bool, None, got, seen).map_err(internal)?;
    e.b.branch_conditional(swapped, done, header, [])
        .map_err(internal)?;
    e.b.begin_block(Some(done)).map_err(internal)?;
    e.b.bitcast(f32t, None, seen).map_err(internal)
}

/// `ld.buf`, `st.buf` and the atomics: the access when the index is in range, else the
/// exception; the state ends either way (`next` goes on, the exception ends the program).
pub(crate) fn access(f: &mut Func, inst: &Inst, next: u32) -> Res<()> {
    let m = f.e.m;
    let b = buffer_of(inst);
    let elem = m.buffers[b.index()].elem;
    let comps = rtx_lower::components(m, elem).unwrap_or_default();
    if comps.contains(&ScalarType::Pred) {
        return Err(f.unsupported("buffers of elements holding `pred` (one byte each)"));
    }
    let ew = comps.len() as u32;
    // The index as three words, missing dimensions 0.
    let idx = value(f, &inst.args[1])?;
    let n = match &inst.args[1] {
        Operand::Reg(r) => f.p.regs[r.index()].ty.lanes().unwrap_or(1),
        Operand::Imm(c) => c.ty().lanes().unwrap_or(1),
        _ => 1,
    };
    let e = &mut *f.e;
    let mut ix = Vec::new();
    for k in 0..3 {
        ix.push(if k >= n as u32 {
            e.c_u32(0)
        } else if n == 1 {
            idx
        } else {
            e.extract(e.t_u32, idx, k)?
        });
    }
    let sizes: Vec<Word> = (0..3).map(|k| size_word(e, b, k)).collect::<Res<_>>()?;
    let mut ok = None;
    for k in 0..3 {
        let inside =
            e.b.u_less_than(e.t_bool, None, ix[k], sizes[k])
                .map_err(internal)?;
        ok = Some(match ok {
            None => inside,
            Some(o) => {
                e.b.logical_and(e.t_bool, None, o, inside)
                    .map_err(internal)?
            }
        });
    }
    let ok = ok.unwrap();
    let zy = e.imul(ix[2], sizes[1])?;
    let zy = e.iadd(zy, ix[1])?;
    let lin = e.imul(zy, sizes[0])?;
    let lin = e.iadd(lin, ix[0])?;
    let ewc = e.c_u32(ew);
    let word0 = e.imul(lin, ewc)?;
    let buf = e.g_buffers[b.index()];
    let (then, merge) = (e.b.id(), e.b.id());
    e.b.selection_merge(merge, spirv::SelectionControl::NONE)
        .map_err(internal)?;
    e.b.branch_conditional(ok, then, merge, [])
        .map_err(internal)?;
    e.b.begin_block(Some(then)).map_err(internal)?;
    let at = |e: &mut Emit, k: u32| -> Res<Word> {
        let kk = e.c_u32(k);
        e.iadd(word0, kk)
    };
    match inst.opcode {
        Opcode::LdBuf => {
            let mut words = Vec::new();
            for k in 0..ew {
                let i = at(f.e, k)?;
                words.push(f.e.load_word(buf, i)?);
            }
            let v = from_words(f.e, elem, &mut words.into_iter())?;
            def(f, inst, v)?;
        }
        Opcode::StBuf => {
            let v = value(f, &inst.args[2])?;
            let mut words = Vec::new();
            to_words(f.e, elem, v, &mut words)?;
            for (k, w) in words.into_iter().enumerate() {
                let i = at(f.e, k as u32)?;
                f.e.store_word(buf, i, w)?;
            }
        }
        op => {
            let t = inst.ty.unwrap();
            let Type::Scalar(s) = t else {
                unreachable!("atomics are on scalars")
            };
            let int32 = matches!(s, ScalarType::U32 | ScalarType::I32);
            let int64 = matches!(s, ScalarType::U64 | ScalarType::I64);
            let f32_op = s == ScalarType::F32 && matches!(op, Opcode::AtomExch | Opcode::AtomAdd);
            if !(int32 || int64 || f32_op) {
                return Err(f.unsupported(&format!(
                    "`{}.{}` (atomics on integers, and add and exchange of f32)",
                    op.keyword(),
                    s.name()
                )));
            }
            let a = value(f, &inst.args[2])?;
            let v = if s == ScalarType::F32 && op == Opcode::AtomAdd {
                let i = at(f.e, 0)?;
                f32_atomic_add(f, buf, i, a)?
            } else {
                let c = if op == Opcode::AtomCas {
                    Some(value(f, &inst.args[3])?)
                } else {
                    None
                };
                let e = &mut *f.e;
                let i = at(e, 0)?;
                let ptr = if int64 {
                    // An element of 64 bits starts at an even word (the buffer's elements
                    // are 8 bytes each): its index in the buffer's 64-bit view.
                    let view = e.g_buffers64[b.index()].expect("64-bit atomics have a 64-bit view");
                    let one = e.c_u32(1);
                    let half =
                        e.b.shift_right_logical(e.t_u32, None, i, one)
                            .map_err(internal)?;
                    let u64t = e.scalar(ScalarType::U64);
                    let p = e.ptr(spirv::StorageClass::StorageBuffer, u64t);
                    let zero = e.c_u32(0);
                    e.b.access_chain(p, None, view, [zero, half])
                        .map_err(internal)?
                } else {
                    e.word_ptr(buf, i)?
                };
                integer_atomic(e, ptr, op, s, a, c)?
            };
            def(f, inst, v)?;
        }
    }
    let e = &mut *f.e;
    e.b.branch(merge).map_err(internal)?;
    e.b.begin_block(Some(merge)).map_err(internal)?;
    finish_access(f, ok, ix, next)
}

/// After an access (`ok`: its index `ix` was in range): else the out-of-range exception with
/// the index as its detail; then the next state, or the end.
fn finish_access(f: &mut Func, ok: Word, ix: Vec<Word>, next: u32) -> Res<()> {
    let e = &mut *f.e;
    // Out of range: the exception, with the index as its detail.
    let st =
        e.b.load(e.t_u32, None, e.p_state, None, [])
            .map_err(internal)?;
    let exc = e.c_u32(STATE_EXCEPTION);
    let st = e.b.select(e.t_u32, None, ok, st, exc).map_err(internal)?;
    e.b.store(e.p_state, st, None, []).map_err(internal)?;
    let code =
        e.b.load(e.t_u32, None, e.p_code, None, [])
            .map_err(internal)?;
    let oob = e.c_u32(codes::BUFFER_INDEX_OUT_OF_RANGE);
    let code = e.b.select(e.t_u32, None, ok, code, oob).map_err(internal)?;
    e.b.store(e.p_code, code, None, []).map_err(internal)?;
    let uvec3 = e.uint_vec(32, 3);
    let det =
        e.b.load(uvec3, None, e.p_detail, None, [])
            .map_err(internal)?;
    let idx3 = e.b.composite_construct(uvec3, None, ix).map_err(internal)?;
    let det = e.b.select(uvec3, None, ok, det, idx3).map_err(internal)?;
    e.b.store(e.p_detail, det, None, []).map_err(internal)?;
    let (go, stop) = (e.c_u32(next), e.c_u32(EXIT_STATE));
    let pc = e.b.select(e.t_u32, None, ok, go, stop).map_err(internal)?;
    f.set_pc(pc)
}
