//! Rule 7 of the verifier: definitions before uses, of registers and of continuation slots
//! (a forward must-be-defined dataflow over the blocks).

use super::*;

impl Verifier<'_> {
    pub(super) fn definite_assignment(&mut self, p: &Program, info: &ProgramInfo) {
        use crate::opcodes::Opcode::{self, ContRestore, ContSave};
        // Registers are bits 0.. of each set; after them, one bit per continuation slot that
        // a `cont.save` or `cont.restore` names (numbered densely, so a hostile frame size
        // costs nothing): a restore must follow a save of its slot on every path.
        let nregs = p.regs.len();
        let reg_words = nregs.div_ceil(64);
        let mut slots: HashMap<u32, usize> = HashMap::new();
        for inst in p.blocks.iter().flat_map(|b| &b.insts) {
            if let (ContSave | ContRestore, Some(Operand::Slot(s))) =
                (inst.opcode, inst.args.first())
            {
                let next = slots.len();
                slots.entry(*s).or_insert(next);
            }
        }
        let slot_bit = |inst: &Inst, op: Opcode| match (inst.opcode, inst.args.first()) {
            (o, Some(Operand::Slot(s))) if o == op => Some(reg_words * 64 + slots[s]),
            _ => None,
        };
        // In continuation form a suspension forgets every register (the instruction's own
        // result is added back by its defs), but not the frame.
        let split = p.continuation.is_some();
        let clobber = |cur: &mut Vec<u64>, inst: &Inst| {
            if split && inst.opcode.info().suspends() {
                cur[..reg_words].iter_mut().for_each(|w| *w = 0);
            }
        };
        let words = (reg_words + slots.len().div_ceil(64)).max(1);
        let nblocks = p.blocks.len();
        let full = vec![u64::MAX; words];
        let mut out: Vec<Vec<u64>> = vec![full.clone(); nblocks];
        let mut entry_in = vec![0u64; words];
        for r in &p.params {
            entry_in[r.index() / 64] |= 1 << (r.index() % 64);
        }
        let block_in = |b: usize, out: &Vec<Vec<u64>>| -> Vec<u64> {
            if b == 0 {
                return entry_in.clone();
            }
            let mut acc = full.clone();
            for pr in &info.preds[b] {
                if info.reachable[pr.index()] {
                    for (a, o) in acc.iter_mut().zip(&out[pr.index()]) {
                        *a &= *o;
                    }
                }
            }
            acc
        };
        let mut changed = true;
        while changed {
            changed = false;
            for b in 0..nblocks {
                if !info.reachable[b] {
                    continue;
                }
                let mut cur = block_in(b, &out);
                for inst in &p.blocks[b].insts {
                    clobber(&mut cur, inst);
                    for d in inst.defs() {
                        cur[d.index() / 64] |= 1 << (d.index() % 64);
                    }
                    if let Some(i) = slot_bit(inst, ContSave) {
                        cur[i / 64] |= 1 << (i % 64);
                    }
                }
                if cur != out[b] {
                    out[b] = cur;
                    changed = true;
                }
            }
        }
        let mut reported = vec![false; nregs];
        let mut slot_reported = vec![false; slots.len()];
        for b in 0..nblocks {
            if !info.reachable[b] {
                continue;
            }
            let mut cur = block_in(b, &out);
            for inst in &p.blocks[b].insts {
                if let Some(i) = slot_bit(inst, ContRestore) {
                    if cur[i / 64] & (1 << (i % 64)) == 0 && !slot_reported[i - reg_words * 64] {
                        slot_reported[i - reg_words * 64] = true;
                        let Some(Operand::Slot(slot)) = inst.args.first() else {
                            unreachable!("a restore's slot has a bit")
                        };
                        self.err(
                            inst.span,
                            format!(
                                "`cont.restore` of slot {slot} may read what no `cont.save` wrote (some path from the entry reaches it without saving slot {slot})"
                            ),
                        );
                    }
                }
                for r in inst.reg_args() {
                    let i = r.index();
                    if cur[i / 64] & (1 << (i % 64)) == 0 && !reported[i] {
                        reported[i] = true;
                        let why = if p.continuation.is_some() {
                            " or since a suspension (in continuation form a suspension clobbers every register it does not write: restore it with `cont.restore`)"
                        } else {
                            " (some path from the entry does not write it)"
                        };
                        self.err(
                            inst.span,
                            format!("`%{}` may be used before it is defined{why}", p.reg_name(r)),
                        );
                    }
                }
                clobber(&mut cur, inst);
                for d in inst.defs() {
                    cur[d.index() / 64] |= 1 << (d.index() % 64);
                }
                if let Some(i) = slot_bit(inst, ContSave) {
                    cur[i / 64] |= 1 << (i % 64);
                }
            }
        }
    }
}
