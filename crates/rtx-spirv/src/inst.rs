//! Instructions, as `ir-spec/semantics.md` defines them (the interpreter's `rtx_core::eval`
//! is the oracle the tests compare with): lane-wise on vectors, floats rounded once per
//! operation and canonical when NaN, integers wrapping, conversions saturating.

use crate::arith::{binary, compare, convert, dot, float_const, unary};
pub(crate) use crate::arith::{canon, fabs, farith, fneg, is_nan};
use crate::emit::{glsl, internal, Emit, Res, EXIT_STATE};
use crate::layout::*;
use crate::program::Func;
pub(crate) use crate::words::{from_words, to_words};
use rspirv::spirv::Word;
use rtx_ir::opcodes::exception_codes as codes;
use rtx_ir::{Const, Inst, Opcode, Operand, Semantic, Type};

/// Lowers one instruction. `next` is the state that follows when the instruction ends its
/// state without being a terminator (after a buffer access that may throw).
pub(crate) fn lower(f: &mut Func, inst: &Inst, next: Option<u32>) -> Res<()> {
    use Opcode::*;
    let ctrl = inst.ty;
    match inst.opcode {
        Bra => {
            let s = block_state(f, &inst.args[0]);
            let c = f.e.c_u32(s);
            f.set_pc(c)?;
        }
        Cbr => {
            let c = value(f, &inst.args[0])?;
            let (t, e) = (block_state(f, &inst.args[1]), block_state(f, &inst.args[2]));
            let (t, e) = (f.e.c_u32(t), f.e.c_u32(e));
            let pc = f.e.b.select(f.e.t_u32, None, c, t, e).map_err(internal)?;
            f.set_pc(pc)?;
        }
        Ret => {
            if let (Some(a), Some(rv)) = (inst.args.first(), f.retval) {
                let v = value(f, a)?;
                f.e.b.store(rv, v, None, []).map_err(internal)?;
            }
            let c = f.e.c_u32(EXIT_STATE);
            f.set_pc(c)?;
        }
        Throw => {
            let code = value(f, &inst.args[0])?;
            let e = &mut *f.e;
            let base = e.c_u32(codes::USER_EXCEPTION_BASE);
            let invalid =
                e.b.u_less_than(e.t_bool, None, code, base)
                    .map_err(internal)?;
            let bad = e.c_u32(codes::INVALID_USER_CODE);
            let c =
                e.b.select(e.t_u32, None, invalid, bad, code)
                    .map_err(internal)?;
            let zero = e.c_u32(0);
            let d0 =
                e.b.select(e.t_u32, None, invalid, code, zero)
                    .map_err(internal)?;
            let uvec3 = e.uint_vec(32, 3);
            let det =
                e.b.composite_construct(uvec3, None, [d0, zero, zero])
                    .map_err(internal)?;
            let st = e.c_u32(STATE_EXCEPTION);
            e.b.store(e.p_state, st, None, []).map_err(internal)?;
            e.b.store(e.p_code, c, None, []).map_err(internal)?;
            e.b.store(e.p_detail, det, None, []).map_err(internal)?;
            let x = e.c_u32(EXIT_STATE);
            f.set_pc(x)?;
        }
        Mov => {
            let v = value(f, &inst.args[0])?;
            def(f, inst, v)?;
        }
        Zero => {
            let t = f.e.ty(ctrl.unwrap());
            let z = f.e.null(t);
            def(f, inst, z)?;
        }
        Select => {
            let c = value(f, &inst.args[0])?;
            let (a, b) = (value(f, &inst.args[1])?, value(f, &inst.args[2])?);
            let t = f.e.ty(ctrl.unwrap());
            let v = f.e.b.select(t, None, c, a, b).map_err(internal)?;
            def(f, inst, v)?;
        }
        Add | Sub | Mul | Div | Rem | Min | Max | And | Or | Xor | Shl | Shr | Pow | OffsetRay => {
            let t = ctrl.unwrap();
            let (a, b) = (value(f, &inst.args[0])?, value(f, &inst.args[1])?);
            let v = binary(f, inst.opcode, t, a, b)?;
            def(f, inst, v)?;
        }
        Neg | Abs | Not | Sqrt | Rsqrt | Sin | Cos | Exp | Log | Floor | Ceil => {
            let t = ctrl.unwrap();
            let a = value(f, &inst.args[0])?;
            let v = unary(f, inst.opcode, t, a)?;
            def(f, inst, v)?;
        }
        Fma => {
            let t = ctrl.unwrap();
            let a: std::vec::Vec<Word> = (0..3)
                .map(|k| value(f, &inst.args[k]))
                .collect::<Res<_>>()?;
            let tt = f.e.ty(t);
            // GLSL.std.450's Fma may be two roundings (llvmpipe splits it): an f32 fma is
            // the exact product and the sum in f64, rounded to f32 (a second rounding that
            // differs from a single one only when the f64 sum lies exactly halfway between
            // two f32 values). f64 fma has no wider type and stays the driver's.
            let r = if t.elem() == Some(rtx_ir::ScalarType::F32) {
                let n = t.lanes().unwrap_or(1);
                let wide = Type::with_lanes(rtx_ir::ScalarType::F64, n);
                let wt = f.e.ty(wide);
                let w: std::vec::Vec<Word> = a
                    .iter()
                    .map(|&x| f.e.b.f_convert(wt, None, x).map_err(internal))
                    .collect::<Res<_>>()?;
                let p = farith(f.e, Opcode::Mul, wide, w[0], w[1])?;
                let s = farith(f.e, Opcode::Add, wide, p, w[2])?;
                f.e.b.f_convert(tt, None, s).map_err(internal)?
            } else {
                f.e.ext(tt, glsl::FMA, &a)?
            };
            let v = canon(f.e, t, r)?;
            def(f, inst, v)?;
        }
        Eq | Ne | Lt | Le | Gt | Ge => {
            let t = ctrl.unwrap();
            let (a, b) = (value(f, &inst.args[0])?, value(f, &inst.args[1])?);
            let v = compare(f.e, inst.opcode, t.elem().unwrap(), 1, a, b)?;
            def(f, inst, v)?;
        }
        Cvt => {
            let (to, from) = (ctrl.unwrap(), inst.src_ty.unwrap());
            let a = value(f, &inst.args[0])?;
            let n = to.lanes().unwrap_or(1);
            let v = convert(f.e, from.elem().unwrap(), to.elem().unwrap(), n, a)?;
            def(f, inst, v)?;
        }
        Bitcast => {
            let (to, from) = (ctrl.unwrap(), inst.src_ty.unwrap());
            let a = value(f, &inst.args[0])?;
            let (tt, ft) = (f.e.ty(to), f.e.ty(from));
            let v = if tt == ft {
                a
            } else {
                f.e.b.bitcast(tt, None, a).map_err(internal)?
            };
            def(f, inst, v)?;
        }
        Dot | Length => {
            let t = ctrl.unwrap();
            let a = value(f, &inst.args[0])?;
            let b = if inst.opcode == Dot {
                value(f, &inst.args[1])?
            } else {
                a
            };
            let d = dot(f.e, t, a, b)?;
            let s = Type::Scalar(t.elem().unwrap());
            let v = if inst.opcode == Length {
                let st = f.e.ty(s);
                let r = f.e.ext(st, glsl::SQRT, &[d])?;
                canon(f.e, s, r)?
            } else {
                d
            };
            def(f, inst, v)?;
        }
        Normalize => {
            let t = ctrl.unwrap();
            let a = value(f, &inst.args[0])?;
            let d = dot(f.e, t, a, a)?;
            let s = Type::Scalar(t.elem().unwrap());
            let st = f.e.ty(s);
            let r = f.e.ext(st, glsl::SQRT, &[d])?;
            let len = canon(f.e, s, r)?;
            let one = float_const(f.e, s, 1.0, 1);
            let inv = farith(f.e, Opcode::Div, s, one, len)?;
            let inv = canon(f.e, s, inv)?;
            let n = t.lanes().unwrap();
            let tt = f.e.ty(t);
            let splat =
                f.e.b
                    .composite_construct(tt, None, vec![inv; n as usize])
                    .map_err(internal)?;
            let r = farith(f.e, Opcode::Mul, t, a, splat)?;
            let v = canon(f.e, t, r)?;
            def(f, inst, v)?;
        }
        Cross => {
            let t = ctrl.unwrap();
            let s = Type::Scalar(t.elem().unwrap());
            let (a, b) = (value(f, &inst.args[0])?, value(f, &inst.args[1])?);
            let st = f.e.ty(s);
            let x: std::vec::Vec<Word> =
                (0..3).map(|k| f.e.extract(st, a, k)).collect::<Res<_>>()?;
            let y: std::vec::Vec<Word> =
                (0..3).map(|k| f.e.extract(st, b, k)).collect::<Res<_>>()?;
            let mut lanes = std::vec::Vec::new();
            for (i, j) in [(1, 2), (2, 0), (0, 1)] {
                let p = farith(f.e, Opcode::Mul, s, x[i], y[j])?;
                let q = farith(f.e, Opcode::Mul, s, x[j], y[i])?;
                let d = farith(f.e, Opcode::Sub, s, p, q)?;
                lanes.push(canon(f.e, s, d)?);
            }
            let tt = f.e.ty(t);
            let v =
                f.e.b
                    .composite_construct(tt, None, lanes)
                    .map_err(internal)?;
            def(f, inst, v)?;
        }
        Extract => {
            let t = ctrl.unwrap();
            let a = value(f, &inst.args[0])?;
            let Operand::Lane(l) = inst.args[1] else {
                unreachable!("the verifier checked the operands")
            };
            let st = f.e.scalar(t.elem().unwrap());
            let v = f.e.extract(st, a, l as u32)?;
            def(f, inst, v)?;
        }
        Insert => {
            let t = ctrl.unwrap();
            let a = value(f, &inst.args[0])?;
            let Operand::Lane(l) = inst.args[1] else {
                unreachable!("the verifier checked the operands")
            };
            let x = value(f, &inst.args[2])?;
            let tt = f.e.ty(t);
            let v =
                f.e.b
                    .composite_insert(tt, None, x, a, [l as u32])
                    .map_err(internal)?;
            def(f, inst, v)?;
        }
        Swizzle => {
            let t = ctrl.unwrap();
            let a = value(f, &inst.args[0])?;
            let Operand::Swizzle(s) = inst.args[1] else {
                unreachable!("the verifier checked the operands")
            };
            let lanes: std::vec::Vec<u32> = s.lanes().iter().map(|l| *l as u32).collect();
            let elem = t.elem().unwrap();
            let v = if lanes.len() == 1 {
                let st = f.e.scalar(elem);
                f.e.extract(st, a, lanes[0])?
            } else {
                let rt = f.e.ty(Type::Vector(elem, lanes.len() as u8));
                f.e.b
                    .vector_shuffle(rt, None, a, a, lanes)
                    .map_err(internal)?
            };
            def(f, inst, v)?;
        }
        Vec | Splat => {
            let t = ctrl.unwrap();
            let parts: std::vec::Vec<Word> = if inst.opcode == Vec {
                inst.args.iter().map(|a| value(f, a)).collect::<Res<_>>()?
            } else {
                let x = value(f, &inst.args[0])?;
                vec![x; t.lanes().unwrap() as usize]
            };
            let tt = f.e.ty(t);
            let v =
                f.e.b
                    .composite_construct(tt, None, parts)
                    .map_err(internal)?;
            def(f, inst, v)?;
        }
        GetField => {
            let t = ctrl.unwrap();
            let a = value(f, &inst.args[0])?;
            let Operand::Field(k) = inst.args[1] else {
                unreachable!("the verifier checked the operands")
            };
            let Type::Struct(id) = t else {
                unreachable!("the verifier checked the type")
            };
            let ft = f.e.m.structs[id.index()].fields[k as usize].ty;
            let ftt = f.e.ty(ft);
            let v = f.e.extract(ftt, a, k)?;
            def(f, inst, v)?;
        }
        SetField => {
            let t = ctrl.unwrap();
            let a = value(f, &inst.args[0])?;
            let Operand::Field(k) = inst.args[1] else {
                unreachable!("the verifier checked the operands")
            };
            let x = value(f, &inst.args[2])?;
            let tt = f.e.ty(t);
            let v =
                f.e.b
                    .composite_insert(tt, None, x, a, [k])
                    .map_err(internal)?;
            def(f, inst, v)?;
        }
        LdVar | LdScoped => {
            let t = ctrl.unwrap();
            let Some((var, set)) = rtx_lower::var_read(inst) else {
                unreachable!("a variable read")
            };
            let Some(slot) =
                f.e.var_slots
                    .iter()
                    .find(|s| s.var == var && s.scopes == set)
                    .copied()
            else {
                return Err(f.unsupported("a variable with no frame layout"));
            };
            let bw = f.e.c_u32(f.e.block_words as u32);
            let base = f.e.imul(f.place, bw)?;
            let n = rtx_lower::components(f.e.m, t).map_or(0, |c| c.len());
            let mut words = std::vec::Vec::new();
            for k in 0..n as u32 {
                let o = f.e.c_u32(slot.offset / 4 + k);
                let i = f.e.iadd(base, o)?;
                words.push(f.e.load_word(f.e.g_vars, i)?);
            }
            let v = from_words(f.e, t, &mut words.into_iter())?;
            def(f, inst, v)?;
        }
        Sreg => {
            let t = ctrl.unwrap();
            let Operand::Semantic(s) = inst.args[0] else {
                unreachable!("the verifier checked the operands")
            };
            if let Some(v) = crate::hit::semantic(f, s, t)? {
                def(f, inst, v)?;
                return Ok(());
            }
            let e = &mut *f.e;
            let uvec3 = e.uint_vec(32, 3);
            let v = match s {
                Semantic::LaunchIndex | Semantic::LaunchDim | Semantic::ExceptionDetail => {
                    let g = match s {
                        Semantic::LaunchIndex => e.p_index,
                        Semantic::LaunchDim => e.p_dim,
                        _ => e.p_detail,
                    };
                    let v = e.b.load(uvec3, None, g, None, []).map_err(internal)?;
                    first_lanes(e, v, t.lanes().unwrap_or(1))?
                }
                Semantic::ExceptionCode => {
                    e.b.load(e.t_u32, None, e.p_code, None, [])
                        .map_err(internal)?
                }
                // A bounds program's primitive.
                Semantic::PrimitiveIndex => {
                    e.b.load(e.t_u32, None, e.p_prim, None, [])
                        .map_err(internal)?
                }
                // Ray generation and exception programs have no current ray or hit: the
                // interpreter reads zeros.
                _ => {
                    let tt = e.ty(t);
                    e.null(tt)
                }
            };
            def(f, inst, v)?;
        }
        LdBuf | StBuf | AtomAdd | AtomMin | AtomMax | AtomExch | AtomCas => {
            crate::buffer::access(f, inst, next.unwrap_or(EXIT_STATE))?;
        }
        Trace => crate::hit::trace(f, inst, next.unwrap_or(EXIT_STATE))?,
        Call | CallIndirect => crate::call::call(f, inst, next.unwrap_or(EXIT_STATE))?,
        ReportIntersection => crate::hit::report(f, inst, next.unwrap_or(EXIT_STATE))?,
        PotentialIntersection => crate::hit::potential(f, inst)?,
        IgnoreIntersection => crate::hit::verdict(f, crate::emit::rcx::VERDICT_IGNORE)?,
        TerminateRay => crate::hit::verdict(f, crate::emit::rcx::VERDICT_TERMINATE)?,
        LdPayload => crate::hit::payload(f, inst, false)?,
        StPayload => crate::hit::payload(f, inst, true)?,
        LdAttr => crate::hit::attribute(f, inst, false)?,
        StAttr => crate::hit::attribute(f, inst, true)?,
        BufSize => crate::buffer::size(f, inst)?,
        ContSave | ContRestore => continuation(f, inst)?,
        Printf => crate::print::printf(f, inst)?,
        ReportBounds => {
            let (lo, hi) = (value(f, &inst.args[0])?, value(f, &inst.args[1])?);
            let e = &mut *f.e;
            e.b.store(e.p_lo, lo, None, []).map_err(internal)?;
            e.b.store(e.p_hi, hi, None, []).map_err(internal)?;
            let one = e.c_u32(1);
            e.b.store(e.p_reported, one, None, []).map_err(internal)?;
        }
        op => return Err(f.unsupported(&format!("`{}`", op.keyword()))),
    }
    Ok(())
}

/// `cont.save.T slot, v` and `%r = cont.restore.T slot`: the value's words in the frame at
/// the packed layout's byte offsets from `slot`.
fn continuation(f: &mut Func, inst: &Inst) -> Res<()> {
    if f.frame.is_none() && !f.sm {
        return Err(f.unsupported("`cont.save` outside continuation form"));
    }
    let Operand::Slot(slot) = inst.args[0] else {
        unreachable!("the verifier checked the operands")
    };
    let t = inst.ty.unwrap();
    let offsets = rtx_lower::packed_offsets(f.e.m, t).unwrap_or_default();
    // A resumable program's frame is its level's; the others' a local array.
    let (frame, sm) = (f.frame, f.sm);
    let at = |e: &mut Emit, k: usize| -> Res<Word> {
        let i = e.c_u32(slot + offsets[k]);
        match frame {
            Some(fr) if !sm => {
                let pw = e.ptr(rspirv::spirv::StorageClass::Function, e.t_u32);
                e.b.access_chain(pw, None, fr, [i]).map_err(internal)
            }
            _ => {
                let level =
                    e.b.load(e.t_u32, None, e.lv.depth, None, [])
                        .map_err(internal)?;
                e.level_ptr(e.lv.frame, level, &[i], e.t_u32)
            }
        }
    };
    if inst.opcode == Opcode::ContSave {
        let v = value(f, &inst.args[1])?;
        let mut words = std::vec::Vec::new();
        to_words(f.e, t, v, &mut words)?;
        for (k, w) in words.into_iter().enumerate() {
            let p = at(f.e, k)?;
            f.e.b.store(p, w, None, []).map_err(internal)?;
        }
        Ok(())
    } else {
        let mut words = std::vec::Vec::new();
        for k in 0..offsets.len() {
            let p = at(f.e, k)?;
            words.push(f.e.b.load(f.e.t_u32, None, p, None, []).map_err(internal)?);
        }
        let v = from_words(f.e, t, &mut words.into_iter())?;
        def(f, inst, v)
    }
}

fn block_state(f: &Func, a: &Operand) -> u32 {
    let Operand::Block(b) = a else {
        unreachable!("the verifier checked the operands")
    };
    f.state_of(*b)
}

/// Stores `v` in the instruction's destination register.
pub(crate) fn def(f: &mut Func, inst: &Inst, v: Word) -> Res<()> {
    if let Some(d) = inst.dst {
        f.e.b
            .store(f.regs[d.index()], v, None, [])
            .map_err(internal)?;
    }
    Ok(())
}

/// An operand's value: a register's, or a constant.
pub(crate) fn value(f: &mut Func, a: &Operand) -> Res<Word> {
    match a {
        Operand::Reg(r) => {
            let t = f.e.ty(f.p.regs[r.index()].ty);
            f.e.b
                .load(t, None, f.regs[r.index()], None, [])
                .map_err(internal)
        }
        Operand::Imm(Const::Scalar(c)) => {
            let t = f.e.scalar(c.ty);
            Ok(f.e.konst(t, c.ty, c.bits))
        }
        Operand::Imm(Const::Vector(v)) => {
            let parts: Vec<Word> = v
                .iter()
                .map(|c| {
                    let t = f.e.scalar(c.ty);
                    f.e.konst(t, c.ty, c.bits)
                })
                .collect();
            let t = f.e.ty(Type::Vector(v[0].ty, v.len() as u8));
            Ok(f.e.composite_const(t, parts))
        }
        _ => Err(f.unsupported("this kind of operand")),
    }
}

/// The first `n` lanes of a uvec3 (a scalar for 1).
fn first_lanes(e: &mut Emit, v: Word, n: u8) -> Res<Word> {
    match n {
        1 => e.extract(e.t_u32, v, 0),
        2 => {
            let t = e.uint_vec(32, 2);
            e.b.vector_shuffle(t, None, v, v, [0, 1]).map_err(internal)
        }
        _ => Ok(v),
    }
}
