//! The instructions lowered to host calls: buffer access, `trace`, atomics, textures, and
//! the call mechanism they share (the mask in, the faulted lanes out).

use super::*;

impl Gen<'_, '_> {
    /// `ld.buf` and `st.buf` through the host: the index (and value) go through the scratch
    /// area; lanes whose index is out of range stop with BUFFER_INDEX_OUT_OF_RANGE.
    pub(super) fn buffer(&mut self, inst: &Inst) -> Result<(), String> {
        let Operand::Buffer(buf) = inst.args[0] else {
            unreachable!()
        };
        let decl = &self.m.buffers[buf.index()];
        let elem = components(self.m, decl.elem).ok_or_else(|| {
            format!(
                "buffers of {} are not handled by the JIT yet",
                self.m.type_name(decl.elem)
            )
        })?;
        let index = self.operand(inst, 1)?;
        let scratch = self.l.scratch;
        for (k, c) in index.iter().enumerate() {
            self.store_comp(scratch + k as u32 * SLAB, *c);
        }
        let store = inst.opcode == Opcode::StBuf;
        if store {
            let v = self.operand(inst, 2)?;
            for (k, c) in v.iter().enumerate() {
                self.store_comp(scratch + (3 + k as u32) * SLAB, *c);
            }
        }
        let f = if store {
            self.imports.call(HostCall::StBuf)
        } else {
            self.imports.call(HostCall::LdBuf)
        };
        let direct = index.len() <= 2 && !elem.contains(&ScalarType::Pred);
        let fault = if direct {
            self.direct(buf.index(), index.len(), elem.len(), f, store)
        } else {
            self.host_call(f, buf.index() as i64, 3)
        };
        self.retire(fault);
        if !store {
            let vals: Vec<Comp> = elem
                .iter()
                .enumerate()
                .map(|(k, s)| self.load_comp(scratch + (3 + k as u32) * SLAB, *s))
                .collect();
            if let Some(d) = inst.dst {
                self.write(d, vals);
            }
        }
        Ok(())
    }

    /// `ld.buf` or `st.buf` of a buffer of `dims` (1 or 2) dimensions (its index in the
    /// first `dims` scratch slabs, a stored value in the slabs after the third) without a
    /// host call when the buffer has a view (`BufView`) and every active lane's index is in
    /// range (the element `x + y * width`, as `Buffer::offset` places it): a load
    /// copies each lane's words into the scratch slabs where `host_ld_buf` would leave them,
    /// a store writes each active lane's words in lane order, as `host_st_buf` does.
    /// Otherwise the host call `call` does it all, out-of-range lanes included. Returns the
    /// faulted lanes (none on the direct path).
    fn direct(
        &mut self,
        buf: usize,
        dims: usize,
        words: usize,
        call: cranelift_codegen::ir::FuncRef,
        store: bool,
    ) -> Value {
        let scratch = self.l.scratch;
        let heap = MemFlagsData::trusted();
        let (check, direct, host, join) = (
            self.b.create_block(),
            self.b.create_block(),
            self.b.create_block(),
            self.b.create_block(),
        );
        let fault = self.b.append_block_param(join, types::I32);
        let views = self.b.ins().load(types::I64, heap, self.env, env::VIEWS);
        self.b.ins().brif(views, check, &[], host, &[]);

        self.b.switch_to_block(check);
        let size = std::mem::size_of::<crate::BufView>() as i64;
        let view = self.b.ins().iadd_imm_s(views, size * buf as i64);
        let ptr = self.b.ins().load(types::I64, heap, view, 0);
        let width = self.b.ins().load(types::I32, heap, view, 8);
        let stride = self.b.ins().load(types::I32, heap, view, 12);
        let height = self.b.ins().load(types::I32, heap, view, 16);
        let mask = self.mask_bits();
        let mut idx = Vec::with_capacity(LANES);
        let mut ok = Vec::with_capacity(LANES);
        let mut good = self.b.ins().iconst(types::I32, 0);
        let slab0 = |lane: usize, d: u32| (scratch + d * SLAB + 4 * lane as u32) as i32;
        if dims == 1 {
            // One vector compare per half for the in-range lanes; each lane's element is its
            // index clamped below `width` (below), so an inactive lane out of range loads an
            // element that exists and is never used.
            let wv = self.b.ins().splat(types::I32X4, width);
            for h in 0..HALVES {
                let at = slab0(4 * h, 0);
                let xv = self.b.ins().load(types::I32X4, self.flags, self.frame, at);
                let o = self.b.ins().icmp(IntCC::UnsignedLessThan, xv, wv);
                let bits = self.b.ins().vhigh_bits(types::I32, o);
                let bits = self.b.ins().ishl_imm_s(bits, 4 * h as i64);
                good = self.b.ins().bor(good, bits);
            }
        }
        for lane in (0..LANES).filter(|_| dims == 1) {
            let x = self
                .b
                .ins()
                .load(types::I32, self.flags, self.frame, slab0(lane, 0));
            idx.push(x);
        }
        for lane in (0..LANES).filter(|_| dims != 1) {
            let x = self
                .b
                .ins()
                .load(types::I32, self.flags, self.frame, slab0(lane, 0));
            let mut o = self.b.ins().icmp(IntCC::UnsignedLessThan, x, width);
            // The element's index: x, or x + y * width (below width * height, which the
            // view's mapped contents hold, so it fits in 32 bits).
            let mut i = x;
            if dims == 2 {
                let y = self
                    .b
                    .ins()
                    .load(types::I32, self.flags, self.frame, slab0(lane, 1));
                let oy = self.b.ins().icmp(IntCC::UnsignedLessThan, y, height);
                o = self.b.ins().band(o, oy);
                let row = self.b.ins().imul(y, width);
                i = self.b.ins().iadd(row, x);
            }
            let bit = self.b.ins().uextend(types::I32, o);
            let bit = self.b.ins().ishl_imm_s(bit, lane as i64);
            good = self.b.ins().bor(good, bit);
            idx.push(i);
            ok.push(o);
        }
        // Any active lane out of range (an empty buffer has no lane in range) goes to the
        // host, which raises its exception.
        let bad = self.b.ins().band_not(mask, good);
        let zero = self.b.ins().iconst(types::I32, 0);
        let empty = self.b.ins().icmp_imm_u(IntCC::Equal, width, 0);
        let bad = self.b.ins().icmp_imm_u(IntCC::NotEqual, bad, 0);
        let slow = self.b.ins().bor(bad, empty);
        self.b.ins().brif(slow, host, &[], direct, &[]);

        self.b.switch_to_block(direct);
        let stride = self.b.ins().uextend(types::I64, stride);
        // In this block the buffer is not empty.
        let last = self.b.ins().iadd_imm_s(width, -1);
        let slab =
            |k: usize, lane: usize| (scratch + (3 + k as u32) * SLAB + 4 * lane as u32) as i32;
        for lane in 0..LANES {
            // An inactive lane loads element 0 (its value is never used) and stores nothing.
            let i = match ok.get(lane) {
                Some(&o) => self.b.ins().select(o, idx[lane], zero),
                None => self.b.ins().umin(idx[lane], last),
            };
            let i = self.b.ins().uextend(types::I64, i);
            let at = self.b.ins().imul(i, stride);
            let at = self.b.ins().iadd(ptr, at);
            if store {
                let (write, next) = (self.b.create_block(), self.b.create_block());
                let on = self.b.ins().band_imm_s(mask, 1 << lane);
                self.b.ins().brif(on, write, &[], next, &[]);
                self.b.switch_to_block(write);
                for k in 0..words {
                    let w = self
                        .b
                        .ins()
                        .load(types::I32, self.flags, self.frame, slab(k, lane));
                    self.b.ins().store(heap, w, at, 4 * k as i32);
                }
                self.b.ins().jump(next, &[]);
                self.b.switch_to_block(next);
            } else {
                for k in 0..words {
                    let w = self.b.ins().load(types::I32, heap, at, 4 * k as i32);
                    self.b.ins().store(self.flags, w, self.frame, slab(k, lane));
                }
            }
        }
        self.b.ins().jump(join, &[zero.into()]);

        self.b.switch_to_block(host);
        let f = self.host_call(call, buf as i64, 3);
        self.b.ins().jump(join, &[f.into()]);

        self.b.switch_to_block(join);
        fault
    }

    /// `trace`: the ray goes to the host in scratch slabs (node, origin, direction, tmin,
    /// tmax, as `rtx_lower::TRACE_F64` lays them out), with a pointer to the payload register's slabs, which the hit or miss
    /// program writes in place. Lanes whose trace raised an exception stop.
    pub(super) fn trace(&mut self, inst: &Inst) -> Result<(), String> {
        let precision = if inst.ty == Some(Type::Scalar(ScalarType::F64)) {
            rtx_lower::TRACE_F64 as i64
        } else {
            0
        };
        let Operand::RayType(rt) = inst.args[3] else {
            unreachable!()
        };
        let Operand::Reg(payload) = inst.args[6] else {
            unreachable!()
        };
        let scratch = self.l.scratch;
        let mut slab = 0u32;
        for i in [0usize, 1, 2, 4, 5] {
            for c in self.operand(inst, i)? {
                self.store_comp(scratch + slab * SLAB, c);
                slab += 1;
            }
        }
        let mask = self.mask_bits();
        let rtc = self.b.ins().iconst(
            types::I32,
            self.m.ray_types[rt.index()].index as i64 | precision,
        );
        let args_ptr = self.b.ins().iadd_imm_s(self.frame, scratch as i64);
        // A payload without components is never read or written: any address will do.
        let pay_off = self.l.regs[payload.index()]
            .first()
            .map(|c| c.0)
            .unwrap_or(scratch);
        let pay_ptr = self.b.ins().iadd_imm_s(self.frame, pay_off as i64);
        if self.imports.scheduled {
            // The lanes suspend: the host records each one's ray and payload, and the
            // scheduler resumes it at the block after the trace once its hit or miss
            // program has run.
            let Some(resume) = self.resume else {
                return Err(
                    "a `trace` compiled for the scheduler must be followed by `bra` (continuation form)"
                        .into(),
                );
            };
            let site = self.sites.len() as i64;
            self.sites.push(TraceSite {
                resume,
                payload_offset: pay_off,
                payload_words: self.l.regs[payload.index()].len() as u32,
            });
            let code = self.b.ins().iconst(
                types::I32,
                (site << 16) | self.m.ray_types[rt.index()].index as i64 | precision,
            );
            self.b.ins().call(
                self.imports.call(HostCall::Suspend),
                &[self.env, code, mask, args_ptr, pay_ptr],
            );
            let all = self.mask_bits();
            self.retire(all);
            return Ok(());
        }
        let call = self.b.ins().call(
            self.imports.call(HostCall::Trace),
            &[self.env, rtc, mask, args_ptr, pay_ptr],
        );
        // The hit or miss program wrote the payload register's slabs in place.
        self.cache[payload.index()] = None;
        let fault = self.b.inst_results(call)[0];
        self.retire(fault);
        Ok(())
    }

    /// Atomics through the host, one lane at a time in lane order, under the buffer's
    /// lock; the old values come back after the operands.
    pub(super) fn atomic(&mut self, inst: &Inst) -> Result<(), String> {
        let Operand::Buffer(buf) = inst.args[0] else {
            unreachable!()
        };
        let op = match inst.opcode {
            Opcode::AtomAdd => 0,
            Opcode::AtomMin => 1,
            Opcode::AtomMax => 2,
            Opcode::AtomExch => 3,
            _ => 4,
        };
        let index = self.operand(inst, 1)?;
        let scratch = self.l.scratch;
        for (k, c) in index.iter().enumerate() {
            self.store_comp(scratch + k as u32 * SLAB, *c);
        }
        // The operand's words from slab 3, the comparand's after them, the old value's
        // after those (one word each, two for 64-bit elements).
        let a = self.operand(inst, 2)?;
        let w = a.len() as u32;
        for (k, x) in a.iter().enumerate() {
            self.store_comp(scratch + (3 + k as u32) * SLAB, *x);
        }
        if inst.opcode == Opcode::AtomCas {
            let c = self.operand(inst, 3)?;
            for (k, x) in c.iter().enumerate() {
                self.store_comp(scratch + (3 + w + k as u32) * SLAB, *x);
            }
        }
        let fault = self.host_call(
            self.imports.call(HostCall::Atom),
            (buf.index() as i64) | (op << 24),
            3,
        );
        self.retire(fault);
        if let Some(d) = inst.dst {
            let s = inst.ty.and_then(|t| t.elem()).unwrap_or(ScalarType::U32);
            let old = (0..w)
                .map(|k| self.load_comp(scratch + (3 + 2 * w + k) * SLAB, s))
                .collect();
            self.write(d, old);
        }
        Ok(())
    }

    /// `tex` through the host's sampler; the texels come back in scratch slabs 3 to 6.
    pub(super) fn texture(&mut self, inst: &Inst) -> Result<(), String> {
        let Operand::Texture(t) = inst.args[0] else {
            unreachable!()
        };
        let coord = self.operand(inst, 1)?;
        let scratch = self.l.scratch;
        for (k, c) in coord.iter().enumerate() {
            self.store_comp(scratch + k as u32 * SLAB, *c);
        }
        self.host_call(self.imports.call(HostCall::Tex), t.index() as i64, 3);
        let n = inst.ty.and_then(|t| t.lanes()).unwrap_or(1) as u32;
        let vals: std::vec::Vec<Comp> = (0..n)
            .map(|k| self.load_comp(scratch + (3 + k) * SLAB, ScalarType::F32))
            .collect();
        if let Some(d) = inst.dst {
            self.write(d, vals);
        }
        Ok(())
    }

    /// Calls host function `f(env, code, mask, in, out)`, the signature every host call
    /// shares, with `in` pointing at the first scratch slab (every call's arguments start
    /// there) and `out` at scratch slab `out_slab`; returns its u32 result (for most calls,
    /// the lanes that stopped).
    pub(super) fn host_call(
        &mut self,
        f: cranelift_codegen::ir::FuncRef,
        code: i64,
        out_slab: u32,
    ) -> Value {
        let mask = self.mask_bits();
        let code = self.b.ins().iconst(types::I32, code);
        let scratch = self.l.scratch;
        let a = self.b.ins().iadd_imm_s(self.frame, scratch as i64);
        let b = self
            .b
            .ins()
            .iadd_imm_s(self.frame, (scratch + out_slab * SLAB) as i64);
        let call = self.b.ins().call(f, &[self.env, code, mask, a, b]);
        self.b.inst_results(call)[0]
    }

    /// The current mask as a lane bitmask (bit i = lane i active).
    pub(super) fn mask_bits(&mut self) -> Value {
        let mut acc = self.b.ins().iconst(types::I32, 0);
        for h in 0..HALVES {
            let bits = self.b.ins().vhigh_bits(types::I32, self.mask[h]);
            let bits = self.b.ins().ishl_imm_s(bits, 4 * h as i64);
            acc = self.b.ins().bor(acc, bits);
        }
        acc
    }

    /// Lanes set in `fault` stop: their PC becomes EXIT and they leave the mask.
    pub(super) fn retire(&mut self, fault: Value) {
        let pcs = self.l.pcs;
        let exit = self.b.ins().iconst(types::I32, EXIT as i64);
        let exit = self.b.ins().splat(types::I32X4, exit);
        let fv = self.b.ins().splat(types::I32X4, fault);
        for h in 0..HALVES {
            let lanes: [i64; 4] = std::array::from_fn(|k| 1 << (4 * h + k));
            let bits = {
                let c = self.b.ins().iconst(types::I32, 0);
                let mut v = self.b.ins().splat(types::I32X4, c);
                for (k, b) in lanes.iter().enumerate() {
                    let x = self.b.ins().iconst(types::I32, *b);
                    v = self.b.ins().insertlane(v, x, k as u8);
                }
                v
            };
            let hit = self.b.ins().band(fv, bits);
            let zero = self.b.ins().iconst(types::I32, 0);
            let zero = self.b.ins().splat(types::I32X4, zero);
            let faulted = self.b.ins().icmp(IntCC::NotEqual, hit, zero);
            let old = self.b.ins().load(
                types::I32X4,
                self.flags,
                self.frame,
                (pcs + 16 * h as u32) as i32,
            );
            let new = self.b.ins().bitselect(faulted, exit, old);
            self.b
                .ins()
                .store(self.flags, new, self.frame, (pcs + 16 * h as u32) as i32);
            let keep = self.b.ins().bnot(faulted);
            self.mask[h] = self.b.ins().band(self.mask[h], keep);
        }
    }
}
