//! A lane group's values as `Gen` reads and writes them: registers' component slabs, the
//! mask's blend, constants splat across the lanes, and lanewise operations.

use super::*;

impl Gen<'_, '_> {
    /// The IR type of a register.
    pub(super) fn l_ty(&self, r: rtx_ir::Reg) -> Type {
        self.p.regs[r.index()].ty
    }
    pub(super) fn load_comp(&mut self, off: u32, s: ScalarType) -> Comp {
        let ty = vec_ty(s);
        std::array::from_fn(|h| {
            self.b
                .ins()
                .load(ty, self.flags, self.frame, (off + 16 * h as u32) as i32)
        })
    }
    pub(super) fn store_comp(&mut self, off: u32, v: Comp) {
        for (h, x) in v.into_iter().enumerate() {
            self.b
                .ins()
                .store(self.flags, x, self.frame, (off + 16 * h as u32) as i32);
        }
    }
    pub(super) fn as_ty(&mut self, v: Value, ty: Cty) -> Value {
        if self.b.func.dfg.value_type(v) == ty {
            v
        } else {
            self.b.ins().bitcast(ty, self.bits, v)
        }
    }
    /// `c ? x : y` lane-wise, c a mask (all ones or zero per lane).
    pub(super) fn blend(&mut self, c: Value, x: Value, y: Value) -> Value {
        let ty = self.b.func.dfg.value_type(x);
        let c = self.as_ty(c, ty);
        self.b.ins().bitselect(c, x, y)
    }
    /// One word in every lane, as a vector of `ty` (F32X4 or I32X4).
    pub(super) fn splat_word(&mut self, w: u32, ty: Cty) -> Comp {
        let v = if ty == types::F32X4 {
            let f = self.b.ins().f32const(f32::from_bits(w));
            self.b.ins().splat(types::F32X4, f)
        } else {
            let i = self.b.ins().iconst(types::I32, w as i32 as i64);
            self.b.ins().splat(types::I32X4, i)
        };
        [v; HALVES]
    }
    /// A 32-bit constant in every lane.
    pub(super) fn splat_const(&mut self, c: &rtx_ir::ScalarConst) -> Comp {
        self.const_comps(c)[0]
    }
    /// A constant's words (two for a 64-bit one) in every lane.
    pub(super) fn const_comps(&mut self, c: &rtx_ir::ScalarConst) -> std::vec::Vec<Comp> {
        rtx_lower::layout::const_words(c)
            .into_iter()
            .map(|w| self.splat_word(w, vec_ty(c.ty)))
            .collect()
    }
    pub(super) fn operand(&mut self, inst: &Inst, i: usize) -> Result<Vec<Comp>, String> {
        match &inst.args[i] {
            Operand::Reg(r) => {
                if let Some(v) = &self.cache[r.index()] {
                    return Ok(v.clone());
                }
                let comps = self.l.regs[r.index()].clone();
                let v: Vec<Comp> = comps
                    .into_iter()
                    .map(|(o, s)| self.load_comp(o, s))
                    .collect();
                self.cache[r.index()] = Some(v.clone());
                Ok(v)
            }
            Operand::Imm(Const::Scalar(c)) => Ok(self.const_comps(c)),
            Operand::Imm(Const::Vector(v)) => {
                Ok(v.iter().flat_map(|c| self.const_comps(c)).collect())
            }
            _ => Err("operand is not a value".into()),
        }
    }
    pub(super) fn write(&mut self, dst: rtx_ir::Reg, vals: Vec<Comp>) {
        let comps = self.l.regs[dst.index()].clone();
        let typed: Vec<Comp> = comps
            .iter()
            .zip(&vals)
            .map(|((_, s), v)| std::array::from_fn(|h| self.as_ty(v[h], vec_ty(*s))))
            .collect();
        self.cache[dst.index()] = Some(typed);
        if self.local[dst.index()] {
            // No lane reads this register before writing it: masked lanes need no old value.
            for ((off, s), v) in comps.into_iter().zip(vals) {
                let x = std::array::from_fn(|h| self.as_ty(v[h], vec_ty(s)));
                self.store_comp(off, x);
            }
            return;
        }
        for ((off, s), v) in comps.into_iter().zip(vals) {
            let old = self.load_comp(off, s);
            let mask = self.mask;
            let new: Comp = std::array::from_fn(|h| {
                let ty = vec_ty(s);
                let x = self.as_ty(v[h], ty);
                self.blend(mask[h], x, old[h])
            });
            self.store_comp(off, new);
        }
    }
    pub(super) fn lanewise(
        &mut self,
        a: &[Comp],
        f: &mut dyn FnMut(&mut Self, Value) -> Value,
    ) -> Vec<Comp> {
        a.iter()
            .map(|c| std::array::from_fn(|h| f(self, c[h])))
            .collect()
    }
    pub(super) fn zip(
        &mut self,
        a: &[Comp],
        b: &[Comp],
        f: &mut dyn FnMut(&mut Self, Value, Value) -> Value,
    ) -> Vec<Comp> {
        a.iter()
            .zip(b)
            .map(|(x, y)| std::array::from_fn(|h| f(self, x[h], y[h])))
            .collect()
    }
    /// Integer division, remainder and shifts, one lane at a time (SIMD has none of them):
    /// division and remainder by zero give 0, `MIN / -1` wraps, and shift amounts are taken
    /// modulo 32, as the interpreter defines them. Writes the destination itself.
    pub(super) fn int_lanewise(
        &mut self,
        inst: &Inst,
        x: std::vec::Vec<Comp>,
        y: std::vec::Vec<Comp>,
        signed: bool,
    ) -> Result<(), String> {
        let op = inst.opcode;
        let mut out = std::vec::Vec::new();
        for (cx, cy) in x.iter().zip(&y) {
            let comp: Comp = std::array::from_fn(|h| {
                let mut v = cx[h];
                for k in 0..4u8 {
                    let a = self.b.ins().extractlane(cx[h], k);
                    let b = self.b.ins().extractlane(cy[h], k);
                    let r = self.int_lane(op, signed, a, b);
                    v = self.b.ins().insertlane(v, r, k);
                }
                v
            });
            out.push(comp);
        }
        if let Some(d) = inst.dst {
            self.write(d, out);
        }
        Ok(())
    }

    /// Integer `op` on one lane's scalars (i32 or i64), as `rtx_core::value::binop`
    /// defines it; for the operations SIMD lacks (and, for 64-bit lanes, multiply, min and
    /// max). Shift amounts are taken modulo the width (Cranelift's rule and the IR's);
    /// division and remainder by zero give 0, `MIN / -1` wraps and `MIN % -1` is 0.
    pub(super) fn int_lane(&mut self, op: Opcode, signed: bool, a: Value, b: Value) -> Value {
        let ty = self.b.func.dfg.value_type(a);
        let i = self.b.ins();
        match op {
            Opcode::Mul => i.imul(a, b),
            Opcode::Min if signed => i.smin(a, b),
            Opcode::Min => i.umin(a, b),
            Opcode::Max if signed => i.smax(a, b),
            Opcode::Max => i.umax(a, b),
            Opcode::Shl => i.ishl(a, b),
            Opcode::Shr if signed => i.sshr(a, b),
            Opcode::Shr => i.ushr(a, b),
            _ => {
                // Guard the trapping cases: b = 0, and MIN / -1 when signed.
                let zero = self.b.ins().iconst(ty, 0);
                let one = self.b.ins().iconst(ty, 1);
                let b_zero = self.b.ins().icmp(IntCC::Equal, b, zero);
                let overflow = if signed {
                    let min = if ty == types::I64 {
                        i64::MIN
                    } else {
                        i32::MIN as i64
                    };
                    let a_min = self.b.ins().icmp_imm_s(IntCC::Equal, a, min);
                    let b_m1 = self.b.ins().icmp_imm_s(IntCC::Equal, b, -1);
                    self.b.ins().band(a_min, b_m1)
                } else {
                    self.b.ins().iconst(types::I8, 0)
                };
                let bad = self.b.ins().bor(b_zero, overflow);
                let safe_b = self.b.ins().select(bad, one, b);
                let q = match (op, signed) {
                    (Opcode::Div, true) => self.b.ins().sdiv(a, safe_b),
                    (Opcode::Div, false) => self.b.ins().udiv(a, safe_b),
                    (_, true) => self.b.ins().srem(a, safe_b),
                    (_, false) => self.b.ins().urem(a, safe_b),
                };
                let wrapped = if op == Opcode::Div { a } else { zero };
                let q = self.b.ins().select(overflow, wrapped, q);
                self.b.ins().select(b_zero, zero, q)
            }
        }
    }

    /// minNum with the interpreter's tie rule: `b` if `a` is NaN or `b < a`, else `a`.
    pub(super) fn fmin(&mut self, a: Value, b: Value, max: bool) -> Value {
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
}
