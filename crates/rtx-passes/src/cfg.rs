//! Control-flow and def-use facts the passes share.

use rtx_ir::opcodes::OperandKind;
use rtx_ir::{BlockData, Inst, Operand, Program, Reg};

/// The blocks a block's terminator may jump to.
pub fn successors(b: &BlockData) -> Vec<usize> {
    match b.insts.last() {
        Some(t) if t.opcode.info().is_terminator() => t
            .args
            .iter()
            .filter_map(|a| match a {
                Operand::Block(b) => Some(b.index()),
                _ => None,
            })
            .collect(),
        _ => Vec::new(),
    }
}

pub fn predecessors(p: &Program) -> Vec<Vec<usize>> {
    let mut preds = vec![Vec::new(); p.blocks.len()];
    for (i, b) in p.blocks.iter().enumerate() {
        for s in successors(b) {
            if !preds[s].contains(&i) {
                preds[s].push(i);
            }
        }
    }
    preds
}

pub fn reachable(p: &Program) -> Vec<bool> {
    let mut seen = vec![false; p.blocks.len()];
    let mut stack = vec![0usize];
    while let Some(b) = stack.pop() {
        if b >= seen.len() || seen[b] {
            continue;
        }
        seen[b] = true;
        stack.extend(successors(&p.blocks[b]));
    }
    seen
}

/// Whether operand `i` of `inst` is written in place (`trace`'s payload register).
pub fn is_in_out(inst: &Inst, i: usize) -> bool {
    inst.opcode.info().operands.get(i) == Some(&OperandKind::InOutReg)
}

/// The registers an instruction reads.
pub fn uses(inst: &Inst) -> impl Iterator<Item = Reg> + '_ {
    inst.args.iter().filter_map(|a| match a {
        Operand::Reg(r) => Some(*r),
        _ => None,
    })
}

/// The register an instruction writes, if any.
pub fn def(inst: &Inst) -> Option<Reg> {
    inst.dst.or_else(|| {
        inst.args.iter().enumerate().find_map(|(i, a)| match a {
            Operand::Reg(r) if is_in_out(inst, i) => Some(*r),
            _ => None,
        })
    })
}

/// Whether removing the instruction (when its result is unused) could change behaviour:
/// side effects, control flow, and loads that raise BUFFER_INDEX_OUT_OF_RANGE.
pub fn must_keep(inst: &Inst) -> bool {
    let info = inst.opcode.info();
    info.has_side_effect() || info.is_terminator() || inst.opcode == rtx_ir::Opcode::LdBuf
}

/// A fixed-size set of registers.
#[derive(Clone, PartialEq, Eq, Debug)]
pub struct RegSet(Vec<u64>);

impl RegSet {
    pub fn new(n: usize) -> RegSet {
        RegSet(vec![0; n.div_ceil(64)])
    }
    pub fn insert(&mut self, r: Reg) {
        self.0[r.index() / 64] |= 1 << (r.index() % 64);
    }
    pub fn remove(&mut self, r: Reg) {
        self.0[r.index() / 64] &= !(1 << (r.index() % 64));
    }
    pub fn contains(&self, r: Reg) -> bool {
        self.0[r.index() / 64] & (1 << (r.index() % 64)) != 0
    }
    /// Adds `other`; returns whether anything changed.
    pub fn union_with(&mut self, other: &RegSet) -> bool {
        let mut changed = false;
        for (a, b) in self.0.iter_mut().zip(&other.0) {
            let n = *a | *b;
            changed |= n != *a;
            *a = n;
        }
        changed
    }
    pub fn iter(&self) -> impl Iterator<Item = Reg> + '_ {
        self.0.iter().enumerate().flat_map(|(w, bits)| {
            (0..64)
                .filter(move |i| bits & (1u64 << i) != 0)
                .map(move |i| Reg::new(w * 64 + i))
        })
    }
}
