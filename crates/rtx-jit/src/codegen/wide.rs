//! Arithmetic on 64-bit values (`i64`, `u64`, `f64`).
//!
//! A 64-bit lane is two words in the frame, low first (`rtx_lower::components`), so that
//! moving, selecting, storing, saving and passing 64-bit values is the 32-bit code's. Only
//! arithmetic, comparisons and conversions come here: the operands' words are joined into
//! vectors of two 64-bit lanes (a `Quad` holds a lane group's eight), computed on there where
//! SSE has the operation (f64 arithmetic, bit operations, add and subtract), or lane by lane
//! in scalar code where it has not (integer multiply, divide, shifts, min and max and
//! comparisons, every conversion), and split into words again. Each operation keeps the
//! interpreter's rules (`rtx_core::value`): NaNs canonical (Cranelift's NaN
//! canonicalisation, as for f32), minNum's tie rule, integer division by zero giving 0.

use super::*;
use cranelift_codegen::ir::ConstantData;

/// 64-bit lanes per 128-bit vector, and vectors per lane group.
const PAIR: usize = 2;
const PAIRS: usize = LANES / PAIR;
type Quad = [Value; PAIRS];

/// One element of an operand (a scalar, or one lane of a vector) as computed on here.
#[derive(Clone, Copy)]
enum Elem {
    Narrow(Comp),
    Wide(Quad),
}

fn is_wide(s: ScalarType) -> bool {
    s.size() == 8
}

/// The vector type of two 64-bit lanes of `s`.
fn pair_ty(s: ScalarType) -> Cty {
    if s == ScalarType::F64 {
        types::F64X2
    } else {
        types::I64X2
    }
}

/// The scalar type one lane of `s` is computed in (predicates as i32 masks).
fn lane_ty(s: ScalarType) -> Cty {
    match s {
        ScalarType::F64 => types::F64,
        ScalarType::I64 | ScalarType::U64 => types::I64,
        ScalarType::F32 => types::F32,
        _ => types::I32,
    }
}

/// Whether `inst` is arithmetic with a 64-bit operand or result, which `Gen::wide` lowers.
pub(super) fn lowers(inst: &Inst) -> bool {
    use Opcode::*;
    let computes = matches!(
        inst.opcode,
        Add | Sub
            | Mul
            | Div
            | Rem
            | Min
            | Max
            | And
            | Or
            | Xor
            | Shl
            | Shr
            | Neg
            | Abs
            | Not
            | Sqrt
            | Rsqrt
            | Floor
            | Ceil
            | Sin
            | Cos
            | Exp
            | Log
            | Pow
            | OffsetRay
            | Fma
            | Eq
            | Ne
            | Lt
            | Le
            | Gt
            | Ge
            | Cvt
            | Bitcast
            | Dot
            | Cross
            | Length
            | Normalize
    );
    // The type suffix is the operands' type (a comparison's too), and `src_ty` the source
    // of a conversion: the verifier holds every operand to them.
    let wide_ty = |t: Option<Type>| t.and_then(|t| t.elem()).is_some_and(is_wide);
    computes && (wide_ty(inst.ty) || wide_ty(inst.src_ty))
}

impl Gen<'_, '_> {
    /// A byte shuffle of `a` and `b` (16 bytes each, `b`'s numbered 16 to 31).
    fn shuffle(&mut self, a: Value, b: Value, bytes: [u8; 16]) -> Value {
        let a = self.as_ty(a, types::I8X16);
        let b = self.as_ty(b, types::I8X16);
        let imm = self
            .b
            .func
            .dfg
            .immediates
            .push(ConstantData::from(&bytes[..]));
        self.b.ins().shuffle(a, b, imm)
    }

    /// The bytes of words `w` (0 to 3 of `a`, 4 to 7 of `b`) in order.
    fn words_shuffle(&mut self, a: Value, b: Value, w: [u8; 4]) -> Value {
        let bytes = std::array::from_fn(|i| w[i / 4] * 4 + (i % 4) as u8);
        self.shuffle(a, b, bytes)
    }

    /// An operand's elements of type `s`: 64-bit ones joined from their two word slabs.
    fn elems(&mut self, words: &[Comp], s: ScalarType) -> std::vec::Vec<Elem> {
        if !is_wide(s) {
            let ty = vec_ty(s);
            return words
                .iter()
                .map(|c| Elem::Narrow(std::array::from_fn(|h| self.as_ty(c[h], ty))))
                .collect();
        }
        words
            .chunks(2)
            .map(|w| {
                let (lo, hi) = (w[0], w[1]);
                Elem::Wide(std::array::from_fn(|j| {
                    // Lanes 2j and 2j+1: words j%2*2 and j%2*2+1 of half j/2, low then high.
                    let (h, q) = (j / 2, (j % 2) as u8 * 2);
                    let v = self.words_shuffle(lo[h], hi[h], [q, q + 4, q + 1, q + 5]);
                    self.as_ty(v, pair_ty(s))
                }))
            })
            .collect()
    }

    /// Elements back to word slabs (a 64-bit element to its low and high words).
    fn words(&mut self, elems: &[Elem]) -> std::vec::Vec<Comp> {
        let mut out = std::vec::Vec::new();
        for e in elems {
            match *e {
                Elem::Narrow(c) => out.push(c),
                Elem::Wide(q) => {
                    let lo = std::array::from_fn(|h| {
                        let v = self.words_shuffle(q[2 * h], q[2 * h + 1], [0, 2, 4, 6]);
                        self.as_ty(v, types::I32X4)
                    });
                    let hi = std::array::from_fn(|h| {
                        let v = self.words_shuffle(q[2 * h], q[2 * h + 1], [1, 3, 5, 7]);
                        self.as_ty(v, types::I32X4)
                    });
                    out.push(lo);
                    out.push(hi);
                }
            }
        }
        out
    }

    /// Lane `k` of an element, as a scalar.
    fn lane(&mut self, e: Elem, k: usize) -> Value {
        match e {
            Elem::Narrow(c) => self.b.ins().extractlane(c[k / 4], (k % 4) as u8),
            Elem::Wide(q) => self.b.ins().extractlane(q[k / PAIR], (k % PAIR) as u8),
        }
    }

    /// An element of type `s` from its lanes' scalars.
    fn gather_lanes(&mut self, v: [Value; LANES], s: ScalarType) -> Elem {
        let build = |g: &mut Self, ty: Cty, lanes: &[Value]| {
            let mut x = g.b.ins().splat(ty, lanes[0]);
            for (k, l) in lanes.iter().enumerate().skip(1) {
                x = g.b.ins().insertlane(x, *l, k as u8);
            }
            x
        };
        if is_wide(s) {
            Elem::Wide(std::array::from_fn(|j| {
                build(self, pair_ty(s), &v[PAIR * j..PAIR * (j + 1)])
            }))
        } else {
            Elem::Narrow(std::array::from_fn(|h| {
                build(self, vec_ty(s), &v[4 * h..4 * (h + 1)])
            }))
        }
    }

    /// `f` on each lane's scalars of `args`, giving an element of type `out`.
    fn per_lane(
        &mut self,
        args: &[Elem],
        out: ScalarType,
        f: &mut dyn FnMut(&mut Self, &[Value]) -> Value,
    ) -> Elem {
        let v = std::array::from_fn(|k| {
            let xs: std::vec::Vec<Value> = args.iter().map(|a| self.lane(*a, k)).collect();
            f(self, &xs)
        });
        self.gather_lanes(v, out)
    }

    /// `f` on each 2-lane vector of wide elements.
    fn per_pair(&mut self, args: &[Elem], f: &mut dyn FnMut(&mut Self, &[Value]) -> Value) -> Elem {
        Elem::Wide(std::array::from_fn(|j| {
            let xs: std::vec::Vec<Value> = args
                .iter()
                .map(|a| match a {
                    Elem::Wide(q) => q[j],
                    Elem::Narrow(_) => unreachable!("a 32-bit operand of a 64-bit operation"),
                })
                .collect();
            f(self, &xs)
        }))
    }

    /// minNum/maxNum with the interpreter's tie rule, on f64 pairs (see `Gen::fmin`).
    fn fmin2(&mut self, a: Value, b: Value, max: bool) -> Value {
        let cc = if max {
            FloatCC::GreaterThan
        } else {
            FloatCC::LessThan
        };
        let better = self.b.ins().fcmp(cc, b, a);
        let a_nan = self.b.ins().fcmp(FloatCC::Unordered, a, a);
        let take_b = self.b.ins().bor(better, a_nan);
        self.blend(take_b, b, a)
    }

    /// `1.0` in both lanes of an f64 pair.
    fn one2(&mut self) -> Value {
        let one = self.b.ins().f64const(1.0);
        self.b.ins().splat(types::F64X2, one)
    }

    /// `cvt` of one lane from `from` to `to` (Rust's `as`, the IR's rule; at least one of
    /// them 64-bit): floats round to nearest, float to integer truncates and saturates
    /// (NaN to 0), integers wrap or extend by the source's signedness.
    fn convert_lane(&mut self, a: Value, from: ScalarType, to: ScalarType) -> Value {
        use ScalarType::*;
        let i = self.b.ins();
        let (tt, signed_from) = (lane_ty(to), matches!(from, I32 | I64));
        match (from, to) {
            (F32, F64) => i.fpromote(types::F64, a),
            (F64, F32) => i.fdemote(types::F32, a),
            (F32 | F64, I32 | I64) => i.fcvt_to_sint_sat(tt, a),
            (F32 | F64, _) => i.fcvt_to_uint_sat(tt, a),
            (_, F32 | F64) if signed_from => i.fcvt_from_sint(tt, a),
            (_, F32 | F64) => i.fcvt_from_uint(tt, a),
            (I64 | U64, I32 | U32) => i.ireduce(types::I32, a),
            (I32, I64 | U64) => i.sextend(types::I64, a),
            (U32, I64 | U64) => i.uextend(types::I64, a),
            // i64 <-> u64 keeps the bits.
            _ => a,
        }
    }

    /// An arithmetic, comparison or conversion instruction with a 64-bit operand or result
    /// (`lowers`): its result's words.
    pub(super) fn wide(&mut self, inst: &Inst) -> Result<std::vec::Vec<Comp>, String> {
        use Opcode::*;
        let unsupported = || format!("`{}` is not handled by the JIT yet", inst.opcode.keyword());
        let s = inst.ty.and_then(|t| t.elem()).ok_or_else(unsupported)?;
        let op = inst.opcode;
        let signed = s == ScalarType::I64;
        let is_f = s == ScalarType::F64;
        let mut args = std::vec::Vec::new();
        for i in 0..inst.args.len() {
            if matches!(inst.args[i], Operand::Reg(_) | Operand::Imm(_)) {
                let src = match op {
                    Cvt | Bitcast => inst.src_ty.and_then(|t| t.elem()).ok_or_else(unsupported)?,
                    _ => s,
                };
                let w = self.operand(inst, i)?;
                args.push(self.elems(&w, src));
            }
        }
        let out: std::vec::Vec<Elem> = match op {
            Add | Sub | Mul | Div | Min | Max if is_f => {
                let (x, y) = (&args[0], &args[1]);
                (0..x.len())
                    .map(|k| {
                        self.per_pair(&[x[k], y[k]], &mut |g, v| {
                            let i = g.b.ins();
                            match op {
                                Add => i.fadd(v[0], v[1]),
                                Sub => i.fsub(v[0], v[1]),
                                Mul => i.fmul(v[0], v[1]),
                                Div => i.fdiv(v[0], v[1]),
                                Min => g.fmin2(v[0], v[1], false),
                                _ => g.fmin2(v[0], v[1], true),
                            }
                        })
                    })
                    .collect()
            }
            Add | Sub | And | Or | Xor => {
                let (x, y) = (&args[0], &args[1]);
                (0..x.len())
                    .map(|k| {
                        self.per_pair(&[x[k], y[k]], &mut |g, v| {
                            let i = g.b.ins();
                            match op {
                                Add => i.iadd(v[0], v[1]),
                                Sub => i.isub(v[0], v[1]),
                                And => i.band(v[0], v[1]),
                                Or => i.bor(v[0], v[1]),
                                _ => i.bxor(v[0], v[1]),
                            }
                        })
                    })
                    .collect()
            }
            Mul | Div | Rem | Min | Max | Shl | Shr => {
                let (x, y) = (&args[0], &args[1]);
                (0..x.len())
                    .map(|k| {
                        self.per_lane(&[x[k], y[k]], s, &mut |g, v| {
                            g.int_lane(op, signed, v[0], v[1])
                        })
                    })
                    .collect()
            }
            Neg | Abs | Not | Sqrt | Floor | Ceil | Rsqrt => args[0]
                .clone()
                .into_iter()
                .map(|e| {
                    if is_f {
                        self.per_pair(&[e], &mut |g, v| {
                            let i = g.b.ins();
                            match op {
                                Neg => i.fneg(v[0]),
                                Abs => i.fabs(v[0]),
                                Sqrt => i.sqrt(v[0]),
                                Floor => i.floor(v[0]),
                                Ceil => i.ceil(v[0]),
                                // 1 / sqrt(x), two roundings, as the interpreter's.
                                _ => {
                                    let r = i.sqrt(v[0]);
                                    let one = g.one2();
                                    g.b.ins().fdiv(one, r)
                                }
                            }
                        })
                    } else if op == Not {
                        self.per_pair(&[e], &mut |g, v| g.b.ins().bnot(v[0]))
                    } else {
                        // Integers wrap: abs(MIN) is MIN, as `wrapping_abs`.
                        self.per_lane(&[e], s, &mut |g, v| match op {
                            Neg => g.b.ins().ineg(v[0]),
                            _ => g.b.ins().iabs(v[0]),
                        })
                    }
                })
                .collect(),
            Fma => (0..args[0].len())
                .map(|k| {
                    let e = [args[0][k], args[1][k], args[2][k]];
                    self.per_pair(&e, &mut |g, v| g.b.ins().fma(v[0], v[1], v[2]))
                })
                .collect(),
            Sin | Cos | Exp | Log | Pow | OffsetRay => return self.wide_math(inst, &args),
            Eq | Ne | Lt | Le | Gt | Ge => {
                let (x, y) = (&args[0], &args[1]);
                (0..x.len())
                    .map(|k| {
                        self.per_lane(&[x[k], y[k]], ScalarType::Pred, &mut |g, v| {
                            let c = if is_f {
                                let cc = match op {
                                    Eq => FloatCC::Equal,
                                    Ne => FloatCC::NotEqual,
                                    Lt => FloatCC::LessThan,
                                    Le => FloatCC::LessThanOrEqual,
                                    Gt => FloatCC::GreaterThan,
                                    _ => FloatCC::GreaterThanOrEqual,
                                };
                                g.b.ins().fcmp(cc, v[0], v[1])
                            } else {
                                let cc = match (op, signed) {
                                    (Eq, _) => IntCC::Equal,
                                    (Ne, _) => IntCC::NotEqual,
                                    (Lt, true) => IntCC::SignedLessThan,
                                    (Le, true) => IntCC::SignedLessThanOrEqual,
                                    (Gt, true) => IntCC::SignedGreaterThan,
                                    (Ge, true) => IntCC::SignedGreaterThanOrEqual,
                                    (Lt, false) => IntCC::UnsignedLessThan,
                                    (Le, false) => IntCC::UnsignedLessThanOrEqual,
                                    (Gt, false) => IntCC::UnsignedGreaterThan,
                                    _ => IntCC::UnsignedGreaterThanOrEqual,
                                };
                                g.b.ins().icmp(cc, v[0], v[1])
                            };
                            // A predicate lane is a mask: 0 or all ones.
                            let c = g.b.ins().uextend(types::I32, c);
                            g.b.ins().ineg(c)
                        })
                    })
                    .collect()
            }
            Cvt => {
                let from = inst.src_ty.and_then(|t| t.elem()).ok_or_else(unsupported)?;
                args[0]
                    .clone()
                    .into_iter()
                    .map(|e| self.per_lane(&[e], s, &mut |g, v| g.convert_lane(v[0], from, s)))
                    .collect()
            }
            // Between two 64-bit types (the verifier keeps the size): the same words.
            Bitcast => return Ok(self.words(&args[0])),
            Dot | Length | Normalize => {
                let x = args[0].clone();
                let y = if op == Dot {
                    args[1].clone()
                } else {
                    x.clone()
                };
                let mut acc = self.per_pair(&[x[0], y[0]], &mut |g, v| g.b.ins().fmul(v[0], v[1]));
                for k in 1..x.len() {
                    acc = self.per_pair(&[acc, x[k], y[k]], &mut |g, v| {
                        let p = g.b.ins().fmul(v[1], v[2]);
                        g.b.ins().fadd(v[0], p)
                    });
                }
                match op {
                    Dot => vec![acc],
                    Length => vec![self.per_pair(&[acc], &mut |g, v| g.b.ins().sqrt(v[0]))],
                    _ => {
                        let inv = self.per_pair(&[acc], &mut |g, v| {
                            let len = g.b.ins().sqrt(v[0]);
                            let one = g.one2();
                            g.b.ins().fdiv(one, len)
                        });
                        x.iter()
                            .map(|c| {
                                self.per_pair(&[*c, inv], &mut |g, v| g.b.ins().fmul(v[0], v[1]))
                            })
                            .collect()
                    }
                }
            }
            Cross => {
                let (a, b) = (args[0].clone(), args[1].clone());
                let term = |g: &mut Self, i: usize, j: usize| {
                    g.per_pair(&[a[i], b[j], a[j], b[i]], &mut |g, v| {
                        let p = g.b.ins().fmul(v[0], v[1]);
                        let q = g.b.ins().fmul(v[2], v[3]);
                        g.b.ins().fsub(p, q)
                    })
                };
                vec![term(self, 1, 2), term(self, 2, 0), term(self, 0, 1)]
            }
            _ => return Err(unsupported()),
        };
        Ok(self.words(&out))
    }

    /// `xform.f64`: as the f32 `xform`, with each lane's matrix entries in f64 (the word
    /// slabs from slab 24 of `env.xforms`), sums left to right without FMA.
    pub(super) fn xform64(&mut self, inst: &Inst) -> Result<std::vec::Vec<Comp>, String> {
        let (first, point, transpose) = special::xform_matrix(inst)?;
        let w = self.operand(inst, 1)?;
        let v = self.elems(&w, ScalarType::F64);
        let base = self
            .b
            .ins()
            .load(types::I64, self.flags, self.env, env::XFORMS);
        let mut out = std::vec::Vec::new();
        for i in 0..3usize {
            let mut acc: Option<Elem> = None;
            for j in 0..if point { 4 } else { 3 } {
                let e = first + if transpose { j * 4 + i } else { i * 4 + j };
                let words: std::vec::Vec<Comp> = (0..2)
                    .map(|k| {
                        std::array::from_fn(|h| {
                            let off = ((24 + 2 * e + k) * LANES * 4 + 16 * h) as i32;
                            self.b.ins().load(types::I32X4, self.flags, base, off)
                        })
                    })
                    .collect();
                let r = self.elems(&words, ScalarType::F64)[0];
                let term = if j == 3 {
                    r
                } else {
                    self.per_pair(&[r, v[j]], &mut |g, x| g.b.ins().fmul(x[0], x[1]))
                };
                acc = Some(match acc {
                    None => term,
                    Some(a) => self.per_pair(&[a, term], &mut |g, x| g.b.ins().fadd(x[0], x[1])),
                });
            }
            out.push(acc.expect("a row has terms"));
        }
        let mut words = self.words(&out);
        self.keep_untransformed(&mut words, &w);
        Ok(words)
    }

    /// `sin`, `cos`, `exp`, `log` and `pow` of f64 through the host, lane by lane with
    /// Rust's f64 functions, so that the results are the interpreter's bit for bit.
    fn wide_math(
        &mut self,
        inst: &Inst,
        args: &[std::vec::Vec<Elem>],
    ) -> Result<std::vec::Vec<Comp>, String> {
        let scratch = self.l.scratch;
        let n = args[0].len();
        for (a, x) in args.iter().take(2).enumerate() {
            let words = self.words(x);
            for (k, c) in words.into_iter().enumerate() {
                let slab = (a * MATH_SLABS_F64) as u32 + k as u32;
                self.store_comp(scratch + slab * SLAB, c);
            }
        }
        let op = match inst.opcode {
            Opcode::Sin => 0,
            Opcode::Cos => 1,
            Opcode::Exp => 2,
            Opcode::Log => 3,
            Opcode::Pow => 4,
            _ => 5,
        };
        let out = 2 * MATH_SLABS_F64 as u32;
        self.host_call(
            self.imports.call(HostCall::Math),
            op | MATH_F64 | ((n as i64) << 8),
            out,
        );
        Ok((0..2 * n as u32)
            .map(|k| self.load_comp(scratch + (out + k) * SLAB, ScalarType::F64))
            .collect())
    }
}

/// `HostCall::Math`'s flag for f64 operands, and the slabs each f64 operand takes (a
/// vector of 4 lanes, 2 words each); results follow the second operand's slabs.
pub(crate) const MATH_F64: i64 = 0x80;
pub(crate) const MATH_SLABS_F64: usize = 8;
