//! Terminators: how each block's last instruction updates the PCs of its lanes.

use super::*;

impl Gen<'_, '_> {
    /// Updates the PCs of the masked lanes from the block's terminator.
    pub(super) fn terminator(&mut self, inst: &Inst) -> Result<(), String> {
        let target = |o: &Operand| match o {
            Operand::Block(b) => b.index() as i64,
            _ => EXIT as i64,
        };
        let splat = |g: &mut Self, x: i64| {
            let c = g.b.ins().iconst(types::I32, x);
            [g.b.ins().splat(types::I32X4, c); HALVES]
        };
        let next: Comp = match inst.opcode {
            Opcode::Bra => splat(self, target(&inst.args[0])),
            Opcode::Cbr => {
                let c = self.operand(inst, 0)?[0];
                let t = splat(self, target(&inst.args[1]));
                let f = splat(self, target(&inst.args[2]));
                std::array::from_fn(|h| self.b.ins().bitselect(c[h], t[h], f[h]))
            }
            Opcode::Ret if inst.args.is_empty() => splat(self, EXIT as i64),
            Opcode::Ret => {
                // A callable's value: its components, for the masked lanes, in the slabs the
                // caller's host call reads.
                let v = self.operand(inst, 0)?;
                let base = self
                    .b
                    .ins()
                    .load(types::I64, self.flags, self.env, env::RET);
                for (k, c) in v.iter().enumerate() {
                    for h in 0..HALVES {
                        let off = (k as u32 * SLAB + 16 * h as u32) as i32;
                        let ty = self.b.func.dfg.value_type(c[h]);
                        let old = self.b.ins().load(ty, self.flags, base, off);
                        let new = self.blend(self.mask[h], c[h], old);
                        self.b.ins().store(self.flags, new, base, off);
                    }
                }
                splat(self, EXIT as i64)
            }
            Opcode::IgnoreIntersection | Opcode::TerminateRay => {
                // An any hit program's decision per lane: 1 ignore, 2 terminate (0 accept).
                let d = if inst.opcode == Opcode::IgnoreIntersection {
                    1
                } else {
                    2
                };
                let base = self
                    .b
                    .ins()
                    .load(types::I64, self.flags, self.env, env::DECISION);
                let dv = splat(self, d);
                for h in 0..HALVES {
                    let off = (16 * h) as i32;
                    let old = self.b.ins().load(types::I32X4, self.flags, base, off);
                    let new = self.b.ins().bitselect(self.mask[h], dv[h], old);
                    self.b.ins().store(self.flags, new, base, off);
                }
                splat(self, EXIT as i64)
            }
            Opcode::Throw => {
                // The codes go to the host, which records each lane's exception.
                let codes = self.operand(inst, 0)?;
                let scratch = self.l.scratch;
                self.store_comp(scratch + 3 * SLAB, codes[0]);
                let stopped = self.host_call(self.imports.call(HostCall::Throw), 0, 3);
                self.retire(stopped);
                splat(self, EXIT as i64)
            }
            _ => {
                return Err(format!(
                    "`{}` is not handled by the JIT yet",
                    inst.opcode.keyword()
                ))
            }
        };
        let pcs = self.l.pcs;
        for h in 0..HALVES {
            let off = (pcs + 16 * h as u32) as i32;
            let old = self.b.ins().load(types::I32X4, self.flags, self.frame, off);
            let new = self.b.ins().bitselect(self.mask[h], next[h], old);
            self.b.ins().store(self.flags, new, self.frame, off);
        }
        Ok(())
    }
}
