//! IR program → one Cranelift function over a lane group.
//!
//! Every IR register lives in the lane group's frame, one SoA slab per 32-bit component
//! (`f32x3` is three slabs of `LANES` floats). Each lane has a virtual program counter (the
//! index of the block it is in, or `EXIT`). The function loops: it picks the smallest PC among
//! the live lanes (blocks are numbered in layout order, so lanes reconverge at joins, the
//! classic min-PC scheme), runs that block for the lanes at it with the others masked, and
//! updates their PCs from the block's terminator. Register writes are blended under the mask,
//! so masked lanes keep their values; host calls (buffer access) receive the mask and report
//! lanes that faulted, which stop with an exception.
//!
//! Every opcode has its arm in `Gen::inst` or `Gen::terminator` (no catch-all); what the JIT
//! does not lower is a compile error naming it, never a wrong result. 64-bit values are two
//! words per lane; their arithmetic is `wide`'s. The
//! layout decisions (components, frame, variable block) and the host-call interface come
//! from `rtx-lower`, which a SPIR-V backend can share.

use cranelift_codegen::ir::condcodes::{FloatCC, IntCC};
use cranelift_codegen::ir::{
    types, AbiParam, BlockCall, InstBuilder, JumpTableData, MemFlagsData, Type as Cty, Value,
};
use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext};
use rtx_ir::{Const, Inst, Module, Opcode, Operand, Program, ScalarType, Semantic, Type};
pub use rtx_lower::{
    components, constant_any_hit, field_span, layout, packed_offsets, var_read, HostCall, Layout,
    PrintfSite, TraceSite, VarSlot, EXIT, LANES, SLAB,
};
/// Cranelift's vectors are 128-bit: a slab of `LANES` 32-bit words is two of them.
const HALVES: usize = LANES / 4;

/// Byte offsets in `Env`, which the driver defines `#[repr(C)]` to match.
pub mod env {
    use crate::Env;
    use std::mem::offset_of;
    pub const LAUNCH_INDEX: i32 = offset_of!(Env, launch_index) as i32;
    pub const LAUNCH_DIM: i32 = offset_of!(Env, launch_dim) as i32;
    pub const VARS: i32 = offset_of!(Env, vars) as i32;
    pub const FUEL: i32 = offset_of!(Env, fuel) as i32;
    pub const STATUS: i32 = offset_of!(Env, status) as i32;
    pub const RAY: i32 = offset_of!(Env, ray) as i32;
    pub const HIT_T: i32 = offset_of!(Env, hit_t) as i32;
    pub const RAY64: i32 = offset_of!(Env, ray64) as i32;
    pub const HIT_T64: i32 = offset_of!(Env, hit_t64) as i32;
    pub const PRIM: i32 = offset_of!(Env, prim) as i32;
    pub const ATTRS: i32 = offset_of!(Env, attrs) as i32;
    pub const PAYLOAD: i32 = offset_of!(Env, payload) as i32;
    pub const RAY_TYPE: i32 = offset_of!(Env, ray_type) as i32;
    pub const DECISION: i32 = offset_of!(Env, decision) as i32;
    pub const XFORMS: i32 = offset_of!(Env, xforms) as i32;
    pub const CONT: i32 = offset_of!(Env, cont) as i32;
    pub const EXCEPTION: i32 = offset_of!(Env, exception) as i32;
    pub const VISIT: i32 = offset_of!(Env, visit) as i32;
    pub const RET: i32 = offset_of!(Env, ret) as i32;
    pub const VIEWS: i32 = offset_of!(Env, views) as i32;
}

/// What the function needs from the driver besides the frame and the environment.
pub struct Imports {
    /// Where each variable read's value lies in the variables block.
    pub var_slots: Vec<VarSlot>,
    /// The function reference of each host call, in the order of `HostCall::ALL`.
    pub calls: Vec<cranelift_codegen::ir::FuncRef>,
    /// Compiled for the scheduler: `trace` suspends the lane instead of calling the host
    /// traversal (the program must be in continuation form).
    pub scheduled: bool,
    /// First component slab of each attribute in the attribute block (by AttrId).
    pub attr_slabs: Vec<Option<u32>>,
    /// The scene has no Transform node: `xform` is the identity.
    pub no_transforms: bool,
}

impl Imports {
    pub fn call(&self, c: HostCall) -> cranelift_codegen::ir::FuncRef {
        self.calls[c as usize]
    }
}

fn vec_ty(s: ScalarType) -> Cty {
    match s {
        ScalarType::F32 => types::F32X4,
        _ => types::I32X4,
    }
}

type Comp = [Value; HALVES];

struct Gen<'a, 'b> {
    m: &'a Module,
    p: &'a Program,
    l: &'a Layout,
    b: FunctionBuilder<'b>,
    frame: Value,
    env: Value,
    flags: MemFlagsData,
    bits: MemFlagsData,
    mask: Comp,
    imports: &'a Imports,
    /// The block the current block's `bra` goes to, if it ends in one.
    resume: Option<i32>,
    /// The trace sites compiled so far (scheduled mode).
    sites: Vec<TraceSite>,
    printfs: Vec<PrintfSite>,
    /// Register values written or read earlier in the current block, so that later reads
    /// reuse them instead of loading the slabs again (only the active lanes matter).
    cache: Vec<Option<Vec<Comp>>>,
    /// Registers no block reads before writing (`rtx_lower::block_local_registers`).
    local: Vec<bool>,
    /// The instruction being lowered, if it is a `sin` or `cos` that answers a later `cos`
    /// or `sin` too: that one's index in the block ([`fuse::sin_cos_pairs`]).
    sin_cos: Option<usize>,
    /// The results of the block's answered instructions not yet reached, by index.
    fused: Vec<(usize, std::vec::Vec<Comp>)>,
}

impl Gen<'_, '_> {
    fn inst(&mut self, inst: &Inst) -> Result<(), String> {
        use Opcode::*;
        let unsupported = || format!("`{}` is not handled by the JIT yet", inst.opcode.keyword());
        let elem = inst.ty.and_then(|t| t.elem());
        let is_f = elem == Some(ScalarType::F32);
        let signed = elem == Some(ScalarType::I32);
        let words = elem.map_or(1, rtx_lower::layout::scalar_words);
        if wide::lowers(inst) {
            let result = self.wide(inst)?;
            if let Some(d) = inst.dst {
                self.write(d, result);
            }
            return Ok(());
        }
        let result: std::vec::Vec<Comp> = match inst.opcode {
            Mov => self.operand(inst, 0)?,
            Zero => {
                let ty = inst.ty.unwrap();
                let comps = components(self.m, ty).ok_or_else(unsupported)?;
                comps
                    .into_iter()
                    .map(|s| self.splat_word(0, vec_ty(s)))
                    .collect()
            }
            Select => {
                let c = self.operand(inst, 0)?[0];
                let (x, y) = (self.operand(inst, 1)?, self.operand(inst, 2)?);
                let mut out = std::vec::Vec::new();
                for (xa, ya) in x.iter().zip(&y) {
                    out.push(std::array::from_fn(|h| self.blend(c[h], xa[h], ya[h])));
                }
                out
            }
            Add | Sub | Mul | Div | Min | Max | And | Or | Xor => {
                let (x, y) = (self.operand(inst, 0)?, self.operand(inst, 1)?);
                let op = inst.opcode;
                if !is_f && matches!(op, Div) {
                    return self.int_lanewise(inst, x, y, signed);
                }
                self.zip(&x, &y, &mut |g, a, b| {
                    let i = g.b.ins();
                    match (op, is_f) {
                        (Add, true) => i.fadd(a, b),
                        (Sub, true) => i.fsub(a, b),
                        (Mul, true) => i.fmul(a, b),
                        (Div, true) => i.fdiv(a, b),
                        (Min, true) => g.fmin(a, b, false),
                        (Max, true) => g.fmin(a, b, true),
                        (Add, false) => i.iadd(a, b),
                        (Sub, false) => i.isub(a, b),
                        (Mul, false) => i.imul(a, b),
                        (Min, false) if signed => i.smin(a, b),
                        (Min, false) => i.umin(a, b),
                        (Max, false) if signed => i.smax(a, b),
                        (Max, false) => i.umax(a, b),
                        (And, _) => i.band(a, b),
                        (Or, _) => i.bor(a, b),
                        (Xor, _) => i.bxor(a, b),
                        _ => unreachable!(),
                    }
                })
            }
            Rem | Shl | Shr => {
                let (x, y) = (self.operand(inst, 0)?, self.operand(inst, 1)?);
                return self.int_lanewise(inst, x, y, signed);
            }
            Abs if !is_f => {
                let x = self.operand(inst, 0)?;
                self.lanewise(&x, &mut |g, a| g.b.ins().iabs(a))
            }
            Neg | Abs | Not | Sqrt | Floor | Ceil => {
                let x = self.operand(inst, 0)?;
                let op = inst.opcode;
                if !is_f && matches!(op, Sqrt | Floor | Ceil | Abs) {
                    return Err(unsupported());
                }
                self.lanewise(&x, &mut |g, a| {
                    let i = g.b.ins();
                    match (op, is_f) {
                        (Neg, true) => i.fneg(a),
                        (Neg, false) => i.ineg(a),
                        (Abs, true) => i.fabs(a),
                        (Not, _) => i.bnot(a),
                        (Sqrt, _) => i.sqrt(a),
                        (Floor, _) => i.floor(a),
                        (Ceil, _) => i.ceil(a),
                        _ => unreachable!(),
                    }
                })
            }
            // Float only (the verifier's rule), and f32 only (the layout refuses f64).
            Rsqrt => {
                // 1 / sqrt(x), two roundings, as the interpreter defines it.
                let x = self.operand(inst, 0)?;
                self.lanewise(&x, &mut |g, a| {
                    let s = g.b.ins().sqrt(a);
                    let one = g.b.ins().f32const(1.0);
                    let one = g.b.ins().splat(types::F32X4, one);
                    g.b.ins().fdiv(one, s)
                })
            }
            Sin | Cos | Exp | Log | Pow | OffsetRay => {
                // Rust's f32 functions through the host, lane by lane, so that the results
                // are the interpreter's bit for bit.
                let x = self.operand(inst, 0)?;
                let scratch = self.l.scratch;
                for (k, c) in x.iter().enumerate() {
                    self.store_comp(scratch + k as u32 * SLAB, *c);
                }
                if matches!(inst.opcode, Pow | OffsetRay) {
                    let y = self.operand(inst, 1)?;
                    for (k, c) in y.iter().enumerate() {
                        self.store_comp(scratch + (4 + k as u32) * SLAB, *c);
                    }
                }
                // A sin (or cos) whose register a later cos (or sin) reads unchanged
                // answers both (`fuse.rs`): the cos's results follow the sin's.
                let with_other = self.sin_cos.take();
                let op = match inst.opcode {
                    _ if with_other.is_some() => MATH_SIN_COS,
                    Sin => 0,
                    Cos => 1,
                    Exp => 2,
                    Log => 3,
                    Pow => 4,
                    _ => 5,
                };
                let n = x.len() as u32;
                self.host_call(self.imports.call(HostCall::Math), op | ((n as i64) << 8), 8);
                let results = |g: &mut Self, first: u32| -> std::vec::Vec<Comp> {
                    (0..n)
                        .map(|k| g.load_comp(scratch + (first + k) * SLAB, ScalarType::F32))
                        .collect()
                };
                let (own, other) = match inst.opcode {
                    Cos if with_other.is_some() => (8 + n, 8),
                    _ => (8, 8 + n),
                };
                if let Some(j) = with_other {
                    let later = results(self, other);
                    self.fused.push((j, later));
                }
                results(self, own)
            }
            Fma => {
                let (x, y, z) = (
                    self.operand(inst, 0)?,
                    self.operand(inst, 1)?,
                    self.operand(inst, 2)?,
                );
                let mut out = std::vec::Vec::new();
                for k in 0..x.len() {
                    out.push(std::array::from_fn(|h| {
                        self.b.ins().fma(x[k][h], y[k][h], z[k][h])
                    }));
                }
                out
            }
            Eq | Ne | Lt | Le | Gt | Ge => {
                let (x, y) = (self.operand(inst, 0)?, self.operand(inst, 1)?);
                let op = inst.opcode;
                let pred = elem == Some(ScalarType::Pred);
                self.zip(&x, &y, &mut |g, a, b| {
                    if is_f {
                        let cc = match op {
                            Eq => FloatCC::Equal,
                            Ne => FloatCC::NotEqual,
                            Lt => FloatCC::LessThan,
                            Le => FloatCC::LessThanOrEqual,
                            Gt => FloatCC::GreaterThan,
                            _ => FloatCC::GreaterThanOrEqual,
                        };
                        let r = g.b.ins().fcmp(cc, a, b);
                        g.as_ty(r, types::I32X4)
                    } else {
                        let cc = match (op, signed || pred) {
                            (Eq, _) => IntCC::Equal,
                            (Ne, _) => IntCC::NotEqual,
                            (Lt, true) => IntCC::SignedLessThan,
                            (Le, true) => IntCC::SignedLessThanOrEqual,
                            (Gt, true) => IntCC::SignedGreaterThan,
                            (Lt, false) => IntCC::UnsignedLessThan,
                            (Le, false) => IntCC::UnsignedLessThanOrEqual,
                            (Gt, false) => IntCC::UnsignedGreaterThan,
                            (_, true) => IntCC::SignedGreaterThanOrEqual,
                            (_, false) => IntCC::UnsignedGreaterThanOrEqual,
                        };
                        // Predicates are masks (true = -1): their order is reversed under
                        // signed comparison, so compare them as unsigned 0/1 instead.
                        if pred {
                            let one = g.b.ins().iconst(types::I32, 1);
                            let one = g.b.ins().splat(types::I32X4, one);
                            let (a, b) = (g.b.ins().band(a, one), g.b.ins().band(b, one));
                            g.b.ins().icmp(cc, a, b)
                        } else {
                            g.b.ins().icmp(cc, a, b)
                        }
                    }
                })
            }
            Cvt | Bitcast => {
                let to = elem.ok_or_else(unsupported)?;
                let from = inst.src_ty.and_then(|t| t.elem()).ok_or_else(unsupported)?;
                let x = self.operand(inst, 0)?;
                // The verifier refuses conversions from and to `pred`.
                let op = inst.opcode;
                self.lanewise(&x, &mut |g, a| {
                    let i = g.b.ins();
                    match (op, from, to) {
                        (Bitcast, _, ScalarType::F32) => g.as_ty(a, types::F32X4),
                        (Bitcast, _, _) => g.as_ty(a, types::I32X4),
                        (Cvt, ScalarType::F32, ScalarType::I32) => {
                            i.fcvt_to_sint_sat(types::I32X4, a)
                        }
                        (Cvt, ScalarType::F32, ScalarType::U32) => {
                            i.fcvt_to_uint_sat(types::I32X4, a)
                        }
                        (Cvt, ScalarType::I32, ScalarType::F32) => {
                            i.fcvt_from_sint(types::F32X4, a)
                        }
                        (Cvt, ScalarType::U32, ScalarType::F32) => {
                            i.fcvt_from_uint(types::F32X4, a)
                        }
                        // i32 <-> u32 keeps the bits (`as`).
                        _ => a,
                    }
                })
            }
            Dot | Length | Normalize => {
                let x = self.operand(inst, 0)?;
                let y = if inst.opcode == Dot {
                    self.operand(inst, 1)?
                } else {
                    x.clone()
                };
                let mut acc: Comp = std::array::from_fn(|h| self.b.ins().fmul(x[0][h], y[0][h]));
                for k in 1..x.len() {
                    acc = std::array::from_fn(|h| {
                        let p = self.b.ins().fmul(x[k][h], y[k][h]);
                        self.b.ins().fadd(acc[h], p)
                    });
                }
                match inst.opcode {
                    Dot => vec![acc],
                    Length => vec![std::array::from_fn(|h| self.b.ins().sqrt(acc[h]))],
                    _ => {
                        let one = self.splat_const(&rtx_ir::ScalarConst::f32(1.0));
                        let inv: Comp = std::array::from_fn(|h| {
                            let len = self.b.ins().sqrt(acc[h]);
                            self.b.ins().fdiv(one[h], len)
                        });
                        x.iter()
                            .map(|c| std::array::from_fn(|h| self.b.ins().fmul(c[h], inv[h])))
                            .collect()
                    }
                }
            }
            Cross => {
                let (a, b) = (self.operand(inst, 0)?, self.operand(inst, 1)?);
                let term = |g: &mut Self, i: usize, j: usize| -> Comp {
                    std::array::from_fn(|h| {
                        let p = g.b.ins().fmul(a[i][h], b[j][h]);
                        let q = g.b.ins().fmul(a[j][h], b[i][h]);
                        g.b.ins().fsub(p, q)
                    })
                };
                vec![term(self, 1, 2), term(self, 2, 0), term(self, 0, 1)]
            }
            // Lanes of 64-bit vectors are two words each (`scalar_words`).
            Extract => {
                let Operand::Lane(l) = inst.args[1] else {
                    return Err(unsupported());
                };
                let (w, l) = (words, l as usize);
                self.operand(inst, 0)?[l * w..(l + 1) * w].to_vec()
            }
            Insert => {
                let Operand::Lane(l) = inst.args[1] else {
                    return Err(unsupported());
                };
                let (w, l) = (words, l as usize);
                let mut v = self.operand(inst, 0)?;
                let x = self.operand(inst, 2)?;
                v.splice(l * w..(l + 1) * w, x);
                v
            }
            Swizzle => {
                let Operand::Swizzle(s) = inst.args[1] else {
                    return Err(unsupported());
                };
                let v = self.operand(inst, 0)?;
                s.lanes()
                    .iter()
                    .flat_map(|l| v[*l as usize * words..(*l as usize + 1) * words].to_vec())
                    .collect()
            }
            Vec => {
                let mut out = std::vec::Vec::new();
                for i in 0..inst.args.len() {
                    out.extend(self.operand(inst, i)?);
                }
                out
            }
            Splat => {
                let n = inst.ty.and_then(|t| t.lanes()).unwrap_or(1) as usize;
                self.operand(inst, 0)?.repeat(n)
            }
            LdPayload | LdAttr => {
                let (base_off, start, n, s_tys) = match (inst.opcode, inst.args[0].clone()) {
                    (LdPayload, Operand::Field(f)) => {
                        let ty = Type::Struct(self.p.payload.ok_or_else(unsupported)?);
                        let (start, n) = field_span(self.m, ty, f).ok_or_else(unsupported)?;
                        let comps = components(self.m, inst.ty.ok_or_else(unsupported)?)
                            .ok_or_else(unsupported)?;
                        (env::PAYLOAD, start as u32, n, comps)
                    }
                    (LdAttr, Operand::Attr(a)) => {
                        let start = self.imports.attr_slabs[a.index()].ok_or_else(unsupported)?;
                        let comps = components(self.m, inst.ty.ok_or_else(unsupported)?)
                            .ok_or_else(unsupported)?;
                        (env::ATTRS, start, comps.len(), comps)
                    }
                    _ => return Err(unsupported()),
                };
                let base = self
                    .b
                    .ins()
                    .load(types::I64, self.flags, self.env, base_off);
                (0..n)
                    .map(|k| {
                        let ty = vec_ty(s_tys[k]);
                        std::array::from_fn(|h| {
                            self.b.ins().load(
                                ty,
                                self.flags,
                                base,
                                ((start + k as u32) * SLAB + 16 * h as u32) as i32,
                            )
                        })
                    })
                    .collect()
            }
            StPayload => {
                let Operand::Field(f) = inst.args[0] else {
                    return Err(unsupported());
                };
                let ty = Type::Struct(self.p.payload.ok_or_else(unsupported)?);
                let (start, n) = field_span(self.m, ty, f).ok_or_else(unsupported)?;
                let v = self.operand(inst, 1)?;
                let comps =
                    components(self.m, inst.ty.ok_or_else(unsupported)?).ok_or_else(unsupported)?;
                let base = self
                    .b
                    .ins()
                    .load(types::I64, self.flags, self.env, env::PAYLOAD);
                for k in 0..n {
                    let ty = vec_ty(comps[k]);
                    for h in 0..HALVES {
                        let off = ((start + k) as u32 * SLAB + 16 * h as u32) as i32;
                        let old = self.b.ins().load(ty, self.flags, base, off);
                        let x = self.as_ty(v[k][h], ty);
                        let new = self.blend(self.mask[h], x, old);
                        self.b.ins().store(self.flags, new, base, off);
                    }
                }
                return Ok(());
            }
            StAttr => {
                // The candidate's pending attributes: the block `env.attrs` points to.
                let Operand::Attr(a) = inst.args[0] else {
                    return Err(unsupported());
                };
                let start = self.imports.attr_slabs[a.index()].ok_or_else(unsupported)?;
                let v = self.operand(inst, 1)?;
                let comps =
                    components(self.m, inst.ty.ok_or_else(unsupported)?).ok_or_else(unsupported)?;
                let base = self
                    .b
                    .ins()
                    .load(types::I64, self.flags, self.env, env::ATTRS);
                for (k, s) in comps.iter().enumerate() {
                    let ty = vec_ty(*s);
                    for h in 0..HALVES {
                        let off = ((start + k as u32) * SLAB + 16 * h as u32) as i32;
                        let old = self.b.ins().load(ty, self.flags, base, off);
                        let x = self.as_ty(v[k][h], ty);
                        let new = self.blend(self.mask[h], x, old);
                        self.b.ins().store(self.flags, new, base, off);
                    }
                }
                return Ok(());
            }
            ReportBounds => {
                // A bounds program's box, for the masked lanes: lo and hi in the first six
                // slabs of `env.ret`, all ones in the seventh (a box was reported). The last
                // report wins, as on the interpreter.
                let lo = self.operand(inst, 0)?;
                let hi = self.operand(inst, 1)?;
                let base = self
                    .b
                    .ins()
                    .load(types::I64, self.flags, self.env, env::RET);
                let one = self.b.ins().iconst(types::I32, -1);
                let ones = [self.b.ins().splat(types::I32X4, one); HALVES];
                for (k, c) in lo.iter().chain(hi.iter()).chain([&ones]).enumerate() {
                    for h in 0..HALVES {
                        let off = (k as u32 * SLAB + 16 * h as u32) as i32;
                        let ty = self.b.func.dfg.value_type(c[h]);
                        let old = self.b.ins().load(ty, self.flags, base, off);
                        let new = self.blend(self.mask[h], c[h], old);
                        self.b.ins().store(self.flags, new, base, off);
                    }
                }
                return Ok(());
            }
            Call | CallIndirect => {
                // Through the host, which runs the callable's compiled function for the
                // masked lanes: (for `call.indirect` each lane's program id, then) the
                // arguments' components in scratch slabs, the result's after them; lanes
                // whose callable raised an exception stop.
                let at = usize::from(inst.opcode == CallIndirect);
                let Operand::Callee(callee) = inst.args[at] else {
                    return Err(unsupported());
                };
                let mut slab = 0u32;
                for i in (0..inst.args.len()).filter(|&i| i != at) {
                    for c in self.operand(inst, i)? {
                        self.store_comp(self.l.scratch + slab * SLAB, c);
                        slab += 1;
                    }
                }
                let f = if at == 0 {
                    HostCall::Call
                } else {
                    HostCall::CallIndirect
                };
                let stopped = self.host_call(self.imports.call(f), callee.index() as i64, slab);
                self.retire(stopped);
                let Some(ty) = inst.ty else {
                    return Ok(());
                };
                let comps = components(self.m, ty).ok_or_else(unsupported)?;
                comps
                    .iter()
                    .enumerate()
                    .map(|(k, s)| self.load_comp(self.l.scratch + (slab + k as u32) * SLAB, *s))
                    .collect()
            }
            Visit => {
                // Through the host, which traverses the selector's child for the lane (and
                // runs the programs that traversal meets) before the program goes on.
                let x = self.operand(inst, 0)?;
                let scratch = self.l.scratch;
                self.store_comp(scratch, x[0]);
                let stopped = self.host_call(self.imports.call(HostCall::Visit), 0, 1);
                self.retire(stopped);
                return Ok(());
            }
            PotentialIntersection | ReportIntersection => {
                // Through the host, which keeps each lane's pending distance and closest
                // hit; a report also runs the any hit program and may retire lanes (faults,
                // or terminate_ray, which ends the intersection program too). The operand's
                // words (two for an f64 distance, the code says how many) come first, the
                // answer after them.
                let x = self.operand(inst, 0)?;
                let scratch = self.l.scratch;
                for (k, c) in x.iter().enumerate() {
                    self.store_comp(scratch + k as u32 * SLAB, *c);
                }
                let f = if inst.opcode == PotentialIntersection {
                    self.imports.call(HostCall::Potential)
                } else {
                    self.imports.call(HostCall::Report)
                };
                let n = x.len() as u32;
                let stopped = self.host_call(f, n as i64, n);
                self.retire(stopped);
                vec![self.load_comp(scratch + n * SLAB, ScalarType::Pred)]
            }
            ContSave | ContRestore => {
                // The continuation frame is staged in `env.cont` with one slab per byte
                // offset, so packed sub-word slots never share a slab; the driver moves
                // each lane's words to and from its own continuation stack.
                let Operand::Slot(slot) = inst.args[0] else {
                    return Err(unsupported());
                };
                let ty = inst.ty.ok_or_else(unsupported)?;
                let comps = components(self.m, ty).ok_or_else(unsupported)?;
                let offs = packed_offsets(self.m, ty).ok_or_else(unsupported)?;
                let base = self
                    .b
                    .ins()
                    .load(types::I64, self.flags, self.env, env::CONT);
                if inst.opcode == ContSave {
                    let v = self.operand(inst, 1)?;
                    for (k, s) in comps.iter().enumerate() {
                        let ty = vec_ty(*s);
                        for h in 0..HALVES {
                            let off = ((slot + offs[k]) * SLAB + 16 * h as u32) as i32;
                            let old = self.b.ins().load(ty, self.flags, base, off);
                            let x = self.as_ty(v[k][h], ty);
                            let new = self.blend(self.mask[h], x, old);
                            self.b.ins().store(self.flags, new, base, off);
                        }
                    }
                    return Ok(());
                }
                comps
                    .iter()
                    .enumerate()
                    .map(|(k, s)| {
                        let ty = vec_ty(*s);
                        std::array::from_fn(|h| {
                            self.b.ins().load(
                                ty,
                                self.flags,
                                base,
                                ((slot + offs[k]) * SLAB + 16 * h as u32) as i32,
                            )
                        })
                    })
                    .collect()
            }
            Printf => {
                // The arguments' components go to the host in scratch slabs; the host applies
                // the launch-index filter and formats each lane's line as the interpreter does.
                let Operand::Str(fmt) = &inst.args[0] else {
                    return Err(unsupported());
                };
                let mut types = std::vec::Vec::new();
                let mut slab = 0u32;
                for i in 1..inst.args.len() {
                    let ty = match &inst.args[i] {
                        // The reader refuses constants here (their type is unknown), and no
                        // pass makes one.
                        Operand::Reg(r) => self.l_ty(*r),
                        _ => return Err(unsupported()),
                    };
                    // The layout's scratch holds every component (`scratch_slabs`).
                    for c in self.operand(inst, i)? {
                        self.store_comp(self.l.scratch + slab * SLAB, c);
                        slab += 1;
                    }
                    types.push(ty);
                }
                let site = self.printfs.len() as i64;
                self.printfs.push(PrintfSite {
                    format: fmt.clone(),
                    types,
                });
                self.host_call(self.imports.call(HostCall::Printf), site, 0);
                return Ok(());
            }
            Xform if self.imports.no_transforms => self.operand(inst, 1)?,
            Xform if elem == Some(ScalarType::F32) => self.xform(inst)?,
            Trace => return self.trace(inst),
            GetField | SetField => {
                let Operand::Field(f) = inst.args[1] else {
                    return Err(unsupported());
                };
                let ty = match &inst.args[0] {
                    Operand::Reg(r) => self.l_ty(*r),
                    _ => return Err(unsupported()),
                };
                let (start, n) = field_span(self.m, ty, f).ok_or_else(unsupported)?;
                let mut v = self.operand(inst, 0)?;
                if inst.opcode == GetField {
                    v[start..start + n].to_vec()
                } else {
                    let new = self.operand(inst, 2)?;
                    v.splice(start..start + n, new);
                    v
                }
            }
            Sreg => self.sreg(inst)?,
            LdVar | LdScoped => {
                let (v, scopes) = var_read(inst).ok_or_else(unsupported)?;
                let off = self
                    .imports
                    .var_slots
                    .iter()
                    .find(|s| s.var == v && s.scopes == scopes)
                    .ok_or_else(unsupported)?
                    .offset;
                let comps =
                    components(self.m, self.m.variables[v.index()].ty).ok_or_else(unsupported)?;
                let base = self
                    .b
                    .ins()
                    .load(types::I64, self.flags, self.env, env::VARS);
                comps
                    .iter()
                    .enumerate()
                    .map(|(k, s)| {
                        let sty = if *s == ScalarType::F32 {
                            types::F32
                        } else {
                            types::I32
                        };
                        let x =
                            self.b
                                .ins()
                                .load(sty, self.flags, base, (off + 4 * k as u32) as i32);
                        [self.b.ins().splat(vec_ty(*s), x); HALVES]
                    })
                    .collect()
            }
            LdBuf | StBuf => return self.buffer(inst),
            AtomAdd | AtomMin | AtomMax | AtomExch | AtomCas => return self.atomic(inst),
            Tex => return self.texture(inst),
            Xform => self.xform64(inst)?,
            BufSize => {
                // Through the host, which knows the buffer bound at this place.
                let Operand::Buffer(b) = inst.args[0] else {
                    return Err(unsupported());
                };
                let n = self.m.buffers[b.index()].dims as u32;
                let stopped =
                    self.host_call(self.imports.call(HostCall::BufSize), b.index() as i64, 0);
                self.retire(stopped);
                (0..n)
                    .map(|k| self.load_comp(self.l.scratch + k * SLAB, ScalarType::U32))
                    .collect()
            }
            // Terminators end a block and are lowered by `terminator`.
            Bra | Cbr | Ret | IgnoreIntersection | TerminateRay | Throw => {
                return Err(format!(
                    "internal error: the terminator `{}` is not at the end of its block",
                    inst.opcode.keyword()
                ))
            }
        };
        let Some(d) = inst.dst else {
            return Ok(());
        };
        self.write(d, result);
        Ok(())
    }
}

/// Builds `fn(frame: *mut u8, env: *mut Env)` for program `p` into `func`; returns its
/// trace sites when compiled for the scheduler.
pub fn build(
    m: &Module,
    p: &Program,
    l: &Layout,
    func: &mut cranelift_codegen::ir::Function,
    fctx: &mut FunctionBuilderContext,
    imports: &Imports,
    target: cranelift_codegen::isa::TargetFrontendConfig,
) -> Result<(Vec<TraceSite>, Vec<PrintfSite>), String> {
    let ptr = types::I64;
    func.signature.params.push(AbiParam::new(ptr));
    func.signature.params.push(AbiParam::new(ptr));
    // For the time limit's message: which program was running.
    let prog_index = m
        .programs
        .iter()
        .position(|q| std::ptr::eq(q, p))
        .unwrap_or(u32::MAX as usize);
    let mut b = FunctionBuilder::new(func, fctx);
    let flags = MemFlagsData::trusted();
    let bits = MemFlagsData::new().with_endianness(cranelift_codegen::ir::Endianness::Little);
    let entry = b.create_block();
    let dispatch = b.create_block();
    let done = b.create_block();
    let blocks: Vec<_> = p.blocks.iter().map(|_| b.create_block()).collect();
    b.append_block_params_for_function_params(entry);
    b.switch_to_block(entry);
    let frame = b.block_params(entry)[0];
    let envp = b.block_params(entry)[1];
    b.ins().jump(dispatch, &[]);

    // dispatch: fuel, then the smallest PC among live lanes.
    b.switch_to_block(dispatch);
    let fuel = b.ins().load(types::I64, flags, envp, env::FUEL);
    let out = b.ins().icmp_imm_s(IntCC::Equal, fuel, 0);
    let go = b.create_block();
    let starve = b.create_block();
    b.ins().brif(out, starve, &[], go, &[]);
    b.switch_to_block(starve);
    let one = b.ins().iconst(types::I32, crate::STATUS_OUT_OF_FUEL as i64);
    b.ins().store(flags, one, envp, env::STATUS);
    b.ins().jump(done, &[]);
    b.switch_to_block(go);
    let fuel1 = b.ins().iadd_imm_s(fuel, -1);
    b.ins().store(flags, fuel1, envp, env::FUEL);
    // Every TIME_CHECK_INTERVAL steps the host looks at the clock (the time limit).
    let poll = b.create_block();
    let timeout = b.create_block();
    let run = b.create_block();
    let low = b.ins().band_imm_u(fuel1, rtx_core::TIME_CHECK_MASK as i64);
    b.ins().brif(low, run, &[], poll, &[]);
    b.switch_to_block(poll);
    let program = b.ins().iconst(types::I32, prog_index as i64);
    let zero = b.ins().iconst(types::I32, 0);
    let call = b.ins().call(
        imports.call(HostCall::Poll),
        &[envp, program, zero, frame, frame],
    );
    let late = b.inst_results(call)[0];
    b.ins().brif(late, timeout, &[], run, &[]);
    b.switch_to_block(timeout);
    let two = b.ins().iconst(types::I32, crate::STATUS_TIME_LIMIT as i64);
    b.ins().store(flags, two, envp, env::STATUS);
    b.ins().jump(done, &[]);
    b.switch_to_block(run);
    let mut min = b.ins().load(types::I32, flags, frame, l.pcs as i32);
    for k in 1..LANES {
        let x = b
            .ins()
            .load(types::I32, flags, frame, (l.pcs + 4 * k as u32) as i32);
        min = b.ins().smin(min, x);
    }
    let calls: Vec<BlockCall> = blocks
        .iter()
        .map(|blk| BlockCall::new(*blk, std::iter::empty(), &mut b.func.dfg.value_lists))
        .collect();
    let def = BlockCall::new(done, std::iter::empty(), &mut b.func.dfg.value_lists);
    let jt = b.create_jump_table(JumpTableData::new(def, &calls));
    // EXIT (i32::MAX) is out of the table's range and lands on `done`.
    b.ins().br_table(min, jt);

    b.switch_to_block(done);
    b.ins().return_(&[]);

    let mut g = Gen {
        m,
        p,
        l,
        b,
        frame,
        env: envp,
        flags,
        bits,
        // Every block recomputes the mask from the PCs before any instruction reads it.
        mask: [frame; HALVES],
        imports,
        resume: None,
        sites: Vec::new(),
        printfs: Vec::new(),
        cache: vec![None; p.regs.len()],
        local: rtx_lower::block_local_registers(p),
        sin_cos: None,
        fused: std::vec::Vec::new(),
    };
    for (k, blk) in p.blocks.iter().enumerate() {
        g.b.switch_to_block(blocks[k]);
        g.cache.iter_mut().for_each(|c| *c = None);
        let kk = g.b.ins().iconst(types::I32, k as i64);
        let kv = g.b.ins().splat(types::I32X4, kk);
        for h in 0..HALVES {
            let pcs =
                g.b.ins()
                    .load(types::I32X4, flags, frame, (l.pcs + 16 * h as u32) as i32);
            g.mask[h] = g.b.ins().icmp(IntCC::Equal, pcs, kv);
        }
        let (body, term) = blk.insts.split_at(blk.insts.len() - 1);
        g.resume = match (&term[0].opcode, term[0].args.first()) {
            (Opcode::Bra, Some(Operand::Block(b))) => Some(b.index() as i32),
            _ => None,
        };
        let pairs = fuse::sin_cos_pairs(body);
        g.fused.clear();
        for (i, inst) in body.iter().enumerate() {
            // A cos or sin answered with the one before it: its result is ready.
            if let Some(k) = g.fused.iter().position(|f| f.0 == i) {
                let (_, result) = g.fused.swap_remove(k);
                if let Some(d) = inst.dst {
                    g.write(d, result);
                }
                continue;
            }
            g.sin_cos = pairs[i];
            g.inst(inst)
                .map_err(|e| format!("@{} {}: {e}", p.name, blk.name))?;
        }
        g.terminator(&term[0])
            .map_err(|e| format!("@{} {}: {e}", p.name, blk.name))?;
        g.b.ins().jump(dispatch, &[]);
    }
    g.b.seal_all_blocks();
    g.b.finalize(target);
    Ok((g.sites, g.printfs))
}

mod control;
mod fuse;
mod host;
mod lanes;
mod special;
mod wide;
pub(crate) use wide::{MATH_F64, MATH_SLABS_F64};

/// `HostCall::Math`'s operation for f32 sin and cos of one operand: the sin's results, then
/// the cos's.
pub(crate) const MATH_SIN_COS: i64 = 6;

#[cfg(test)]
#[path = "codegen_tests.rs"]
mod tests;
