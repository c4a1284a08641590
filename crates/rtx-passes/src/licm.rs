//! Loop-invariant code motion: pure instructions whose operands no loop instruction writes
//! move to the loop's preheader.
//!
//! Registers are mutable, so an instruction may move only when its destination is written
//! nowhere else in the loop, is not live at the loop header (so no use sees an older value)
//! and is not live where the loop exits (so no use after the loop depends on whether the
//! instruction ran). Pure instructions cannot fail, so running one that the loop might have
//! skipped is harmless. `ld.var` moves too (variables are read-only during a launch), and so
//! does `sreg` of the launch index and size.

use crate::cfg::{def, predecessors, reachable, successors, uses};
use crate::liveness;
use rtx_ir::{Block, BlockData, Inst, Module, Opcode, Operand, Program, Semantic};

fn dominators(p: &Program) -> Vec<Vec<bool>> {
    let n = p.blocks.len();
    let preds = predecessors(p);
    let reach = reachable(p);
    let mut dom = vec![vec![true; n]; n];
    dom[0] = vec![false; n];
    dom[0][0] = true;
    let mut changed = true;
    while changed {
        changed = false;
        for b in 1..n {
            if !reach[b] {
                continue;
            }
            let mut new = vec![true; n];
            for &pr in preds[b].iter().filter(|p| reach[**p]) {
                for i in 0..n {
                    new[i] &= dom[pr][i];
                }
            }
            new[b] = true;
            if new != dom[b] {
                dom[b] = new;
                changed = true;
            }
        }
    }
    dom
}

/// Natural loops: (header, blocks), innermost (smallest) first.
fn loops(p: &Program) -> Vec<(usize, Vec<usize>)> {
    let dom = dominators(p);
    let preds = predecessors(p);
    let reach = reachable(p);
    let mut out: Vec<(usize, Vec<usize>)> = Vec::new();
    for b in 0..p.blocks.len() {
        if !reach[b] {
            continue;
        }
        for h in successors(&p.blocks[b]) {
            if !dom[b][h] {
                continue;
            }
            // Back edge b -> h: the body is h plus everything reaching b without h.
            let mut body = vec![h];
            let mut stack = vec![b];
            while let Some(x) = stack.pop() {
                if body.contains(&x) {
                    continue;
                }
                body.push(x);
                stack.extend(preds[x].iter().copied());
            }
            match out.iter_mut().find(|(hh, _)| *hh == h) {
                Some((_, blocks)) => {
                    for x in body {
                        if !blocks.contains(&x) {
                            blocks.push(x);
                        }
                    }
                }
                None => out.push((h, body)),
            }
        }
    }
    out.sort_by_key(|(_, b)| b.len());
    out
}

fn movable(inst: &Inst) -> bool {
    if rtx_core::is_pure(inst.opcode) {
        return true;
    }
    matches!(
        (inst.opcode, inst.args.first()),
        (Opcode::LdVar | Opcode::LdScoped, _)
            | (
                Opcode::Sreg,
                Some(Operand::Semantic(
                    Semantic::LaunchIndex | Semantic::LaunchDim
                ))
            )
    )
}

pub fn licm(m: &mut Module, notes: &mut Vec<String>) -> bool {
    let mut changed = false;
    for p in &mut m.programs {
        let mut moved = 0;
        // One hoist at a time, recomputing the analyses: simple, and programs are small.
        'outer: for _round in 0..256 {
            let lv = liveness::compute(p);
            for (h, body) in loops(p) {
                let in_loop = |b: usize| body.contains(&b);
                // Registers written in the loop, with how many instructions write each.
                let mut writes = vec![0usize; p.regs.len()];
                for &b in &body {
                    for i in &p.blocks[b].insts {
                        if let Some(d) = def(i) {
                            writes[d.index()] += 1;
                        }
                    }
                }
                let exits: Vec<usize> = body
                    .iter()
                    .flat_map(|&b| successors(&p.blocks[b]))
                    .filter(|s| !in_loop(*s))
                    .collect();
                for &b in &body {
                    for (k, inst) in p.blocks[b].insts.iter().enumerate() {
                        if !movable(inst) {
                            continue;
                        }
                        let Some(d) = inst.dst else { continue };
                        let invariant_operands = uses(inst).all(|u| writes[u.index()] == 0);
                        let ok = invariant_operands
                            && writes[d.index()] == 1
                            && !lv.live_in[h].contains(d)
                            && exits.iter().all(|e| !lv.live_in[*e].contains(d));
                        if !ok {
                            continue;
                        }
                        let inst = p.blocks[b].insts.remove(k);
                        let pre = preheader(p, h, &body);
                        let t = p.blocks[pre].insts.len() - 1;
                        p.blocks[pre].insts.insert(t, inst);
                        moved += 1;
                        continue 'outer;
                    }
                }
            }
            break;
        }
        if moved > 0 {
            notes.push(format!(
                "licm: @{}: {moved} loop-invariant instructions hoisted",
                p.name
            ));
            changed = true;
        }
    }
    changed
}

/// The block before loop header `h` that every entry into the loop passes through, made if
/// there is none: one predecessor outside the loop that jumps only to `h`.
fn preheader(p: &mut Program, h: usize, body: &[usize]) -> usize {
    let preds = predecessors(p);
    let outside: Vec<usize> = preds[h]
        .iter()
        .copied()
        .filter(|b| !body.contains(b))
        .collect();
    if let [only] = outside.as_slice() {
        let t = p.blocks[*only].insts.last();
        if matches!(t, Some(t) if t.opcode == Opcode::Bra) {
            return *only;
        }
    }
    let names: Vec<&str> = p.blocks.iter().map(|b| b.name.as_str()).collect();
    let mut name = format!("{}.pre", p.blocks[h].name).replace('.', "_");
    while names.contains(&name.as_str()) {
        name.push('_');
    }
    let new = p.blocks.len();
    let span = p.blocks[h].span;
    p.blocks.push(BlockData {
        name,
        insts: vec![Inst {
            opcode: Opcode::Bra,
            ty: None,
            src_ty: None,
            dst: None,
            args: vec![Operand::Block(Block::new(h))],
            span,
        }],
        span,
    });
    for o in outside {
        if let Some(t) = p.blocks[o].insts.last_mut() {
            for a in &mut t.args {
                if *a == Operand::Block(Block::new(h)) {
                    *a = Operand::Block(Block::new(new));
                }
            }
        }
    }
    new
}
