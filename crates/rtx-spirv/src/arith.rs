//! The IR's arithmetic in SPIR-V, as `ir-spec/semantics.md` and `rtx_core::value` define it:
//! floats rounded once per operation (`NoContraction`) and canonical when NaN, `min`/`max`
//! selecting an operand, integers wrapping, division by zero 0, shifts modulo the width,
//! conversions saturating as Rust's `as`.

use crate::emit::{glsl, internal, Emit, Res};
use crate::program::Func;
use rspirv::spirv::{Decoration, Word};
use rtx_ir::{Opcode, ScalarType, Type};

type S = ScalarType;

pub(crate) fn lanes(t: Type) -> u8 {
    t.lanes().unwrap_or(1)
}

/// A float constant of type `t`'s element, splatted to `n` lanes.
pub(crate) fn float_const(e: &mut Emit, t: Type, x: f64, n: u8) -> Word {
    let s = t.elem().unwrap();
    let bits = if s == S::F64 {
        x.to_bits()
    } else {
        (x as f32).to_bits() as u64
    };
    e.splat_const(s, n, bits)
}

pub(crate) fn bits_of(s: ScalarType) -> u32 {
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

/// `x` (f32 lanes) as a round trip through f64 gives it back, as the interpreter's f64 ray
/// holds an f32 ray: the same bits, except that a signalling NaN comes back quiet (its
/// quiet bit set, its payload kept), in integers so that no compiler folds it away.
pub(crate) fn through_f64(e: &mut Emit, t: Type, x: Word) -> Res<Word> {
    let n = lanes(t);
    let nan = is_nan(e, t, x)?;
    let ut = e.uint_vec(32, n);
    let bits = e.b.bitcast(ut, None, x).map_err(internal)?;
    let q = e.uint_const(32, n, 0x0040_0000);
    let quiet = e.b.bitwise_or(ut, None, bits, q).map_err(internal)?;
    let r = e.b.select(ut, None, nan, quiet, bits).map_err(internal)?;
    let tt = e.ty(t);
    e.b.bitcast(tt, None, r).map_err(internal)
}

/// `x` with its sign bit cleared (`abs`) or flipped (`neg`): bits only, NaN payloads kept.
pub(crate) fn sign_op(e: &mut Emit, t: Type, x: Word, flip: bool) -> Res<Word> {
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

pub(crate) fn binary(f: &mut Func, op: Opcode, t: Type, a: Word, b: Word) -> Res<Word> {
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

pub(crate) fn unary(f: &mut Func, op: Opcode, t: Type, a: Word) -> Res<Word> {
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
pub(crate) fn compare(
    e: &mut Emit,
    op: Opcode,
    s: ScalarType,
    n: u8,
    a: Word,
    b: Word,
) -> Res<Word> {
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
pub(crate) fn dot(e: &mut Emit, t: Type, a: Word, b: Word) -> Res<Word> {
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
pub(crate) fn offset_ray(e: &mut Emit, t: Type, p: Word, nrm: Word) -> Res<Word> {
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

/// `abs` of a float: its sign bit cleared.
pub(crate) fn fabs(e: &mut Emit, t: Type, x: Word) -> Res<Word> {
    sign_op(e, t, x, false)
}

/// `neg` of a float: its sign bit flipped.
pub(crate) fn fneg(e: &mut Emit, t: Type, x: Word) -> Res<Word> {
    sign_op(e, t, x, true)
}
