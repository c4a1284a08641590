//! Instructions, as `ir-spec/semantics.md` defines them (the interpreter's `rtx_core::eval`
//! is the oracle the tests compare with): lane-wise on vectors, floats rounded once per
//! operation and canonical when NaN, integers wrapping, conversions saturating.

use crate::emit::{glsl, internal, Emit, Res, EXIT_STATE};
use crate::layout::*;
use crate::program::Func;
use rspirv::spirv::{Decoration, Word};
use rtx_ir::opcodes::exception_codes as codes;
use rtx_ir::{Const, Inst, Opcode, Operand, ScalarType, Semantic, Type};

type S = ScalarType;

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
            let r = f.e.ext(tt, glsl::FMA, &a)?;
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

fn lanes(t: Type) -> u8 {
    t.lanes().unwrap_or(1)
}

/// A float constant of type `t`'s element, splatted to `n` lanes.
fn float_const(e: &mut Emit, t: Type, x: f64, n: u8) -> Word {
    let s = t.elem().unwrap();
    let bits = if s == S::F64 {
        x.to_bits()
    } else {
        (x as f32).to_bits() as u64
    };
    e.splat_const(s, n, bits)
}

fn bits_of(s: ScalarType) -> u32 {
    8 * s.size()
}

/// A float operation with one rounding: `NoContraction`, so no driver fuses it.
pub(crate) fn farith(e: &mut Emit, op: Opcode, t: Type, a: Word, b: Word) -> Res<Word> {
    let tt = e.ty(t);
    let r = match op {
        Opcode::Add => e.b.f_add(tt, None, a, b),
        Opcode::Sub => e.b.f_sub(tt, None, a, b),
        Opcode::Mul => e.b.f_mul(tt, None, a, b),
        _ => e.b.f_div(tt, None, a, b),
    }
    .map_err(internal)?;
    e.b.decorate(r, Decoration::NoContraction, []);
    Ok(r)
}

/// Whether each lane of float `x` is a NaN, by its bits (no float compare a driver could
/// fold away).
pub(crate) fn is_nan(e: &mut Emit, t: Type, x: Word) -> Res<Word> {
    let (s, n) = (t.elem().unwrap(), lanes(t));
    let w = bits_of(s);
    let ut = e.uint_vec(w, n);
    let bits = e.b.bitcast(ut, None, x).map_err(internal)?;
    let (mask, inf) = if w == 64 {
        (0x7fff_ffff_ffff_ffffu64, 0x7ff0_0000_0000_0000u64)
    } else {
        (0x7fff_ffff, 0x7f80_0000)
    };
    let m = e.uint_const(w, n, mask);
    let mag = e.b.bitwise_and(ut, None, bits, m).map_err(internal)?;
    let i = e.uint_const(w, n, inf);
    let bt = e.bool_vec(n);
    e.b.u_greater_than(bt, None, mag, i).map_err(internal)
}

/// `x` with every NaN lane replaced by the canonical quiet NaN (`rtx_core::value`).
pub(crate) fn canon(e: &mut Emit, t: Type, x: Word) -> Res<Word> {
    let (s, n) = (t.elem().unwrap(), lanes(t));
    let w = bits_of(s);
    let nan = is_nan(e, t, x)?;
    let ut = e.uint_vec(w, n);
    let bits = e.b.bitcast(ut, None, x).map_err(internal)?;
    let q = if w == 64 {
        rtx_core::value::CANONICAL_NAN_F64
    } else {
        rtx_core::value::CANONICAL_NAN_F32 as u64
    };
    let qc = e.uint_const(w, n, q);
    let r = e.b.select(ut, None, nan, qc, bits).map_err(internal)?;
    let tt = e.ty(t);
    e.b.bitcast(tt, None, r).map_err(internal)
}

/// `x` with its sign bit cleared (`abs`) or flipped (`neg`): bits only, NaN payloads kept.
fn sign_op(e: &mut Emit, t: Type, x: Word, flip: bool) -> Res<Word> {
    let (s, n) = (t.elem().unwrap(), lanes(t));
    let w = bits_of(s);
    let ut = e.uint_vec(w, n);
    let bits = e.b.bitcast(ut, None, x).map_err(internal)?;
    let sign = 1u64 << (w - 1);
    let r = if flip {
        let c = e.uint_const(w, n, sign);
        e.b.bitwise_xor(ut, None, bits, c).map_err(internal)?
    } else {
        let c = e.uint_const(w, n, sign - 1);
        e.b.bitwise_and(ut, None, bits, c).map_err(internal)?
    };
    let tt = e.ty(t);
    e.b.bitcast(tt, None, r).map_err(internal)
}

fn binary(f: &mut Func, op: Opcode, t: Type, a: Word, b: Word) -> Res<Word> {
    use Opcode::*;
    let s = t.elem().unwrap();
    let n = lanes(t);
    let tt = f.e.ty(t);
    let e = &mut *f.e;
    if s.is_float() {
        return match op {
            Add | Sub | Mul | Div => {
                let r = farith(e, op, t, a, b)?;
                canon(e, t, r)
            }
            // IEEE minNum with the first operand on ties: b if a is NaN or b beats a.
            Min | Max => {
                let an = is_nan(e, t, a)?;
                let bt = e.bool_vec(n);
                let beats = if op == Min {
                    e.b.f_ord_less_than(bt, None, b, a)
                } else {
                    e.b.f_ord_greater_than(bt, None, b, a)
                }
                .map_err(internal)?;
                let pick = e.b.logical_or(bt, None, an, beats).map_err(internal)?;
                e.b.select(tt, None, pick, b, a).map_err(internal)
            }
            Pow => {
                if s == S::F64 {
                    return Err(f.unsupported("`pow.f64` (GLSL.std.450 has no 64-bit pow)"));
                }
                let r = e.ext(tt, glsl::POW, &[a, b])?;
                canon(e, t, r)
            }
            OffsetRay => offset_ray(e, t, a, b),
            _ => Err(f.unsupported(&format!("`{}` on floats", op.keyword()))),
        };
    }
    if s == S::Pred {
        return match op {
            And => e.b.logical_and(tt, None, a, b),
            Or => e.b.logical_or(tt, None, a, b),
            _ => e.b.logical_not_equal(tt, None, a, b),
        }
        .map_err(internal);
    }
    let signed = s.is_signed();
    let w = bits_of(s);
    let bt = e.bool_vec(n);
    match op {
        Add => e.b.i_add(tt, None, a, b).map_err(internal),
        Sub => e.b.i_sub(tt, None, a, b).map_err(internal),
        Mul => e.b.i_mul(tt, None, a, b).map_err(internal),
        And => e.b.bitwise_and(tt, None, a, b).map_err(internal),
        Or => e.b.bitwise_or(tt, None, a, b).map_err(internal),
        Xor => e.b.bitwise_xor(tt, None, a, b).map_err(internal),
        Shl | Shr => {
            let mask = e.splat_const(s, n, (w - 1) as u64);
            let k = e.b.bitwise_and(tt, None, b, mask).map_err(internal)?;
            match (op, signed) {
                (Shl, _) => e.b.shift_left_logical(tt, None, a, k),
                (_, true) => e.b.shift_right_arithmetic(tt, None, a, k),
                _ => e.b.shift_right_logical(tt, None, a, k),
            }
            .map_err(internal)
        }
        Min | Max => {
            let beats = match (op, signed) {
                (Min, true) => e.b.s_less_than(bt, None, b, a),
                (Min, false) => e.b.u_less_than(bt, None, b, a),
                (_, true) => e.b.s_greater_than(bt, None, b, a),
                _ => e.b.u_greater_than(bt, None, b, a),
            }
            .map_err(internal)?;
            e.b.select(tt, None, beats, b, a).map_err(internal)
        }
        Div | Rem => {
            // Division by zero gives 0, and MIN / -1 wraps (to MIN, remainder 0): divide by
            // 1 instead where the hardware's answer is undefined.
            let zero = e.splat_const(s, n, 0);
            let one = e.splat_const(s, n, 1);
            let by_zero = e.b.i_equal(bt, None, b, zero).map_err(internal)?;
            let mut unsafe_ = by_zero;
            if signed {
                let min = e.splat_const(s, n, 1u64 << (w - 1));
                let m1 = e.splat_const(s, n, u64::MAX >> (64 - w));
                let am = e.b.i_equal(bt, None, a, min).map_err(internal)?;
                let bm = e.b.i_equal(bt, None, b, m1).map_err(internal)?;
                let ov = e.b.logical_and(bt, None, am, bm).map_err(internal)?;
                unsafe_ = e.b.logical_or(bt, None, by_zero, ov).map_err(internal)?;
            }
            let d = e.b.select(tt, None, unsafe_, one, b).map_err(internal)?;
            let r = match (op, signed) {
                (Div, true) => e.b.s_div(tt, None, a, d),
                (Div, false) => e.b.u_div(tt, None, a, d),
                (_, true) => e.b.s_rem(tt, None, a, d),
                _ => e.b.u_mod(tt, None, a, d),
            }
            .map_err(internal)?;
            e.b.select(tt, None, by_zero, zero, r).map_err(internal)
        }
        _ => Err(f.unsupported(&format!("`{}` on integers", op.keyword()))),
    }
}

fn unary(f: &mut Func, op: Opcode, t: Type, a: Word) -> Res<Word> {
    use Opcode::*;
    let s = t.elem().unwrap();
    let tt = f.e.ty(t);
    let e = &mut *f.e;
    if s.is_float() {
        let ext = |e: &mut Emit, inst: u32| -> Res<Word> {
            let r = e.ext(tt, inst, &[a])?;
            canon(e, t, r)
        };
        return match op {
            Neg => sign_op(e, t, a, true),
            Abs => sign_op(e, t, a, false),
            Sqrt => ext(e, glsl::SQRT),
            Rsqrt => {
                let r = ext(e, glsl::SQRT)?;
                let one = float_const(e, t, 1.0, lanes(t));
                let q = farith(e, Div, t, one, r)?;
                canon(e, t, q)
            }
            Floor => ext(e, glsl::FLOOR),
            Ceil => ext(e, glsl::CEIL),
            Sin | Cos | Exp | Log if s == S::F64 => Err(f.unsupported(&format!(
                "`{}.f64` (GLSL.std.450 has no 64-bit transcendental functions)",
                op.keyword()
            ))),
            Sin => ext(e, glsl::SIN),
            Cos => ext(e, glsl::COS),
            Exp => ext(e, glsl::EXP),
            Log => ext(e, glsl::LOG),
            _ => Err(f.unsupported(&format!("`{}` on floats", op.keyword()))),
        };
    }
    match (op, s) {
        (Not, S::Pred) => e.b.logical_not(tt, None, a),
        (Not, _) => e.b.not(tt, None, a),
        (Neg, _) => e.b.s_negate(tt, None, a),
        (Abs, _) => {
            let n = lanes(t);
            let zero = e.splat_const(s, n, 0);
            let bt = e.bool_vec(n);
            let neg = e.b.s_less_than(bt, None, a, zero).map_err(internal)?;
            let m = e.b.s_negate(tt, None, a).map_err(internal)?;
            e.b.select(tt, None, neg, m, a)
        }
        _ => return Err(f.unsupported(&format!("`{}` on integers", op.keyword()))),
    }
    .map_err(internal)
}

/// A comparison of scalars (or lane by lane, `n` lanes), ordered for floats but `ne`.
fn compare(e: &mut Emit, op: Opcode, s: ScalarType, n: u8, a: Word, b: Word) -> Res<Word> {
    use Opcode::*;
    let bt = e.bool_vec(n);
    let r = if s.is_float() {
        match op {
            Eq => e.b.f_ord_equal(bt, None, a, b),
            Ne => e.b.f_unord_not_equal(bt, None, a, b),
            Lt => e.b.f_ord_less_than(bt, None, a, b),
            Le => e.b.f_ord_less_than_equal(bt, None, a, b),
            Gt => e.b.f_ord_greater_than(bt, None, a, b),
            _ => e.b.f_ord_greater_than_equal(bt, None, a, b),
        }
    } else if s == S::Pred {
        // false < true.
        match op {
            Eq => e.b.logical_equal(bt, None, a, b),
            Ne => e.b.logical_not_equal(bt, None, a, b),
            Lt | Ge => {
                let (x, y) = if op == Lt { (a, b) } else { (b, a) };
                let nx = e.b.logical_not(bt, None, x).map_err(internal)?;
                if op == Lt {
                    e.b.logical_and(bt, None, nx, y)
                } else {
                    e.b.logical_or(bt, None, a, nx)
                }
            }
            Le => {
                let na = e.b.logical_not(bt, None, a).map_err(internal)?;
                e.b.logical_or(bt, None, na, b)
            }
            _ => {
                let nb = e.b.logical_not(bt, None, b).map_err(internal)?;
                e.b.logical_and(bt, None, a, nb)
            }
        }
    } else if s.is_signed() {
        match op {
            Eq => e.b.i_equal(bt, None, a, b),
            Ne => e.b.i_not_equal(bt, None, a, b),
            Lt => e.b.s_less_than(bt, None, a, b),
            Le => e.b.s_less_than_equal(bt, None, a, b),
            Gt => e.b.s_greater_than(bt, None, a, b),
            _ => e.b.s_greater_than_equal(bt, None, a, b),
        }
    } else {
        match op {
            Eq => e.b.i_equal(bt, None, a, b),
            Ne => e.b.i_not_equal(bt, None, a, b),
            Lt => e.b.u_less_than(bt, None, a, b),
            Le => e.b.u_less_than_equal(bt, None, a, b),
            Gt => e.b.u_greater_than(bt, None, a, b),
            _ => e.b.u_greater_than_equal(bt, None, a, b),
        }
    };
    r.map_err(internal)
}

/// `cvt`, lane by lane over `n` lanes: Rust's `as` (`rtx_core::value::convert`).
pub(crate) fn convert(e: &mut Emit, from: ScalarType, to: ScalarType, n: u8, x: Word) -> Res<Word> {
    let tt = e.ty(Type::with_lanes(to, n));
    let bt = e.bool_vec(n);
    if from == S::Pred {
        let (one, zero) = if to.is_float() {
            let t = Type::with_lanes(to, n);
            (float_const(e, t, 1.0, n), float_const(e, t, 0.0, n))
        } else {
            (e.splat_const(to, n, 1), e.splat_const(to, n, 0))
        };
        return e.b.select(tt, None, x, one, zero).map_err(internal);
    }
    if to == S::Pred {
        let ft = Type::with_lanes(from, n);
        return if from.is_float() {
            let z = float_const(e, ft, 0.0, n);
            e.b.f_unord_not_equal(bt, None, x, z)
        } else {
            let z = e.splat_const(from, n, 0);
            e.b.i_not_equal(bt, None, x, z)
        }
        .map_err(internal);
    }
    let ft = Type::with_lanes(from, n);
    let t = Type::with_lanes(to, n);
    match (from.is_float(), to.is_float()) {
        (true, true) => {
            let r = if from == to {
                x
            } else {
                e.b.f_convert(tt, None, x).map_err(internal)?
            };
            canon(e, t, r)
        }
        (false, true) => if from.is_signed() {
            e.b.convert_s_to_f(tt, None, x)
        } else {
            e.b.convert_u_to_f(tt, None, x)
        }
        .map_err(internal),
        (true, false) => {
            // Saturate: NaN to 0, clamp into range, the top of the range to MAX.
            let w = bits_of(to);
            let (lo, hi) = if to.is_signed() {
                (-(2f64.powi(w as i32 - 1)), 2f64.powi(w as i32 - 1))
            } else {
                (0.0, 2f64.powi(w as i32))
            };
            let below_hi = |x: f64| -> f64 {
                if from == S::F64 {
                    f64::from_bits(x.to_bits() - 1)
                } else {
                    f32::from_bits((x as f32).to_bits() - 1) as f64
                }
            };
            let nan = is_nan(e, ft, x)?;
            let z = float_const(e, ft, 0.0, n);
            let ftt = e.ty(ft);
            let x0 = e.b.select(ftt, None, nan, z, x).map_err(internal)?;
            let lo_c = float_const(e, ft, lo, n);
            let top_c = float_const(e, ft, below_hi(hi), n);
            let hi_c = float_const(e, ft, hi, n);
            let x1 = e.ext(ftt, glsl::FMAX, &[x0, lo_c])?;
            let x2 = e.ext(ftt, glsl::FMIN, &[x1, top_c])?;
            let conv = if to.is_signed() {
                e.b.convert_f_to_s(tt, None, x2)
            } else {
                e.b.convert_f_to_u(tt, None, x2)
            }
            .map_err(internal)?;
            let over =
                e.b.f_ord_greater_than_equal(bt, None, x0, hi_c)
                    .map_err(internal)?;
            let max = if to.is_signed() {
                u64::MAX >> (65 - w)
            } else {
                u64::MAX >> (64 - w)
            };
            let maxc = e.splat_const(to, n, max);
            e.b.select(tt, None, over, maxc, conv).map_err(internal)
        }
        (false, false) => {
            if from.size() == to.size() {
                if from == to {
                    return Ok(x);
                }
                return e.b.bitcast(tt, None, x).map_err(internal);
            }
            if from.is_signed() {
                e.b.s_convert(tt, None, x).map_err(internal)
            } else {
                let ut = e.uint_vec(bits_of(to), n);
                let r = e.b.u_convert(ut, None, x).map_err(internal)?;
                if ut == tt {
                    Ok(r)
                } else {
                    e.b.bitcast(tt, None, r).map_err(internal)
                }
            }
        }
    }
}

/// Dot product of vectors of type `t`: lane 0's product, then each lane's added in order.
fn dot(e: &mut Emit, t: Type, a: Word, b: Word) -> Res<Word> {
    let s = Type::Scalar(t.elem().unwrap());
    let st = e.ty(s);
    let mut acc = None;
    for k in 0..lanes(t) as u32 {
        let x = e.extract(st, a, k)?;
        let y = e.extract(st, b, k)?;
        let p = farith(e, Opcode::Mul, s, x, y)?;
        acc = Some(match acc {
            None => p,
            Some(q) => farith(e, Opcode::Add, s, q, p)?,
        });
    }
    canon(e, s, acc.unwrap())
}

/// `offset_ray`, lane by lane (`rtx_core::value::offset_ray_f32`/`_f64`).
fn offset_ray(e: &mut Emit, t: Type, p: Word, nrm: Word) -> Res<Word> {
    let s = t.elem().unwrap();
    let n = lanes(t);
    let tt = e.ty(t);
    let bt = e.bool_vec(n);
    let w = bits_of(s);
    let is64 = w == 64;
    let m1 = float_const(e, t, -1.0, n);
    let p1 = float_const(e, t, 1.0, n);
    // Clamped to [-1, 1]; a NaN stays NaN (GLSL's min and max would drop it).
    let c1 = e.ext(tt, glsl::FMAX, &[nrm, m1])?;
    let c2 = e.ext(tt, glsl::FMIN, &[c1, p1])?;
    let nan = is_nan(e, t, nrm)?;
    let nc = e.b.select(tt, None, nan, nrm, c2).map_err(internal)?;
    // Near zero: p + n * scale.
    let scale = float_const(
        e,
        t,
        if is64 {
            1.0 / 35_184_372_088_832.0
        } else {
            1.0 / 65536.0
        },
        n,
    );
    let ns = farith(e, Opcode::Mul, t, nc, scale)?;
    let near = farith(e, Opcode::Add, t, p, ns)?;
    // Elsewhere: p's bits stepped by trunc(256 n), negated for negative p.
    let k256 = float_const(e, t, 256.0, n);
    let steps = farith(e, Opcode::Mul, t, nc, k256)?;
    let is = if is64 { S::I64 } else { S::I32 };
    let step = convert(e, s, is, n, steps)?;
    let ist = e.ty(Type::with_lanes(is, n));
    let zero = float_const(e, t, 0.0, n);
    let negp = e.b.f_ord_less_than(bt, None, p, zero).map_err(internal)?;
    let ns_ = e.b.s_negate(ist, None, step).map_err(internal)?;
    let step = e.b.select(ist, None, negp, ns_, step).map_err(internal)?;
    let pb = e.b.bitcast(ist, None, p).map_err(internal)?;
    let moved = e.b.i_add(ist, None, pb, step).map_err(internal)?;
    let far = e.b.bitcast(tt, None, moved).map_err(internal)?;
    let ap = sign_op(e, t, p, false)?;
    let small_c = float_const(e, t, 1.0 / 32.0, n);
    let small =
        e.b.f_ord_less_than(bt, None, ap, small_c)
            .map_err(internal)?;
    let r = e.b.select(tt, None, small, near, far).map_err(internal)?;
    // A coordinate that is not finite stays as it is.
    let inf = float_const(e, t, f64::INFINITY, n);
    let finite = e.b.f_ord_less_than(bt, None, ap, inf).map_err(internal)?;
    let r = e.b.select(tt, None, finite, r, p).map_err(internal)?;
    canon(e, t, r)
}

/// A value of `t` from its 32-bit components in order (`rtx_lower::components`): the
/// layout of the variable block and of buffers of non-predicate elements.
pub(crate) fn from_words(e: &mut Emit, t: Type, w: &mut dyn Iterator<Item = Word>) -> Res<Word> {
    fn scalar(e: &mut Emit, s: ScalarType, w: &mut dyn Iterator<Item = Word>) -> Res<Word> {
        let mut next = || w.next().expect("as many words as components");
        let st = e.scalar(s);
        match s {
            S::Pred => {
                let z = e.c_u32(0);
                e.b.i_not_equal(e.t_bool, None, next(), z).map_err(internal)
            }
            S::U32 => Ok(next()),
            s if s.size() == 8 => {
                let (lo, hi) = (next(), next());
                let u2 = e.uint_vec(32, 2);
                let v =
                    e.b.composite_construct(u2, None, [lo, hi])
                        .map_err(internal)?;
                e.b.bitcast(st, None, v).map_err(internal)
            }
            _ => e.b.bitcast(st, None, next()).map_err(internal),
        }
    }
    match t {
        Type::Scalar(s) => scalar(e, s, w),
        Type::Node => Ok(w.next().expect("as many words as components")),
        Type::Vector(s, n) => {
            let parts: Vec<Word> = (0..n).map(|_| scalar(e, s, w)).collect::<Res<_>>()?;
            let tt = e.ty(t);
            e.b.composite_construct(tt, None, parts).map_err(internal)
        }
        Type::Struct(id) => {
            let fields: Vec<Type> = e.m.structs[id.index()]
                .fields
                .iter()
                .map(|f| f.ty)
                .collect();
            let mut parts = Vec::new();
            for ft in fields {
                parts.push(from_words(e, ft, w)?);
            }
            let tt = e.ty(t);
            e.b.composite_construct(tt, None, parts).map_err(internal)
        }
    }
}

/// The 32-bit components of `v` of type `t`, in order (the inverse of [`from_words`]).
pub(crate) fn to_words(e: &mut Emit, t: Type, v: Word, out: &mut Vec<Word>) -> Res<()> {
    let scalar = |e: &mut Emit, s: ScalarType, x: Word, out: &mut Vec<Word>| -> Res<()> {
        match s {
            S::Pred => {
                let (one, zero) = (e.c_u32(u32::MAX), e.c_u32(0));
                out.push(e.b.select(e.t_u32, None, x, one, zero).map_err(internal)?);
            }
            S::U32 => out.push(x),
            s if s.size() == 8 => {
                let u2 = e.uint_vec(32, 2);
                let p = e.b.bitcast(u2, None, x).map_err(internal)?;
                out.push(e.extract(e.t_u32, p, 0)?);
                out.push(e.extract(e.t_u32, p, 1)?);
            }
            _ => out.push(e.b.bitcast(e.t_u32, None, x).map_err(internal)?),
        }
        Ok(())
    };
    match t {
        Type::Scalar(s) => scalar(e, s, v, out),
        Type::Node => {
            out.push(v);
            Ok(())
        }
        Type::Vector(s, n) => {
            let st = e.scalar(s);
            for k in 0..n as u32 {
                let x = e.extract(st, v, k)?;
                scalar(e, s, x, out)?;
            }
            Ok(())
        }
        Type::Struct(id) => {
            let fields: Vec<Type> = e.m.structs[id.index()]
                .fields
                .iter()
                .map(|f| f.ty)
                .collect();
            for (k, ft) in fields.into_iter().enumerate() {
                let ftt = e.ty(ft);
                let x = e.extract(ftt, v, k as u32)?;
                to_words(e, ft, x, out)?;
            }
            Ok(())
        }
    }
}

/// `abs` of a float: its sign bit cleared.
pub(crate) fn fabs(e: &mut Emit, t: Type, x: Word) -> Res<Word> {
    sign_op(e, t, x, false)
}

/// `neg` of a float: its sign bit flipped.
pub(crate) fn fneg(e: &mut Emit, t: Type, x: Word) -> Res<Word> {
    sign_op(e, t, x, true)
}
