//! Cleanup passes: constant folding and propagation, copy propagation, CFG simplification
//! and dead-code elimination. Each respects side effects: nothing flagged SIDE_EFFECT or
//! TERMINATOR is removed or moved, and loads that can raise an exception stay.

use crate::cfg::{def, is_in_out, must_keep, predecessors, reachable, successors, uses};
use crate::liveness;
use rtx_core::{eval_pure, is_pure, Value};
use rtx_ir::opcodes::{OperandKind, TyRule};
use rtx_ir::{Block, Const, Inst, Module, Opcode, Operand, Program, Reg};

/// A register's value at a program point.
#[derive(Clone, Debug)]
enum Lat {
    /// No path has reached here yet.
    Unreached,
    Const(Value),
    Varying,
}

fn same_bits(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::S(x), Value::S(y)) => x.ty() == y.ty() && x.bits() == y.bits(),
        (Value::V(..), Value::V(..)) => {
            a.lanes().len() == b.lanes().len()
                && a.lanes()
                    .iter()
                    .zip(b.lanes())
                    .all(|(x, y)| x.ty() == y.ty() && x.bits() == y.bits())
        }
        (Value::Struct(x), Value::Struct(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same_bits(p, q))
        }
        _ => false,
    }
}

fn meet(a: &Lat, b: &Lat) -> Lat {
    match (a, b) {
        (Lat::Unreached, x) | (x, Lat::Unreached) => x.clone(),
        (Lat::Const(x), Lat::Const(y)) if same_bits(x, y) => Lat::Const(x.clone()),
        _ => Lat::Varying,
    }
}

/// Whether operand `i` may hold an immediate.
fn accepts_imm(inst: &Inst, i: usize) -> bool {
    let info = inst.opcode.info();
    let kind = info.operands.get(i).copied().or(info.variadic);
    matches!(kind, Some(OperandKind::Value(t)) if t != TyRule::AnyReg)
}

/// Whether the verifier accepts `c` written into `inst`: `throw` of an immediate below the
/// user code base is refused as a static error, while the same code from a register is the
/// run-time exception INVALID_USER_CODE, so such a register stays a register.
fn immediate_allowed(inst: &Inst, c: &Const) -> bool {
    match (inst.opcode, c) {
        (Opcode::Throw, Const::Scalar(s)) => {
            s.bits as u32 >= rtx_ir::opcodes::exception_codes::USER_EXCEPTION_BASE
        }
        _ => true,
    }
}

fn transfer(m: &Module, inst: &Inst, state: &mut [Lat]) -> Option<Value> {
    let d = def(inst)?;
    let folded = if is_pure(inst.opcode) {
        let mut vals = Vec::with_capacity(inst.args.len());
        let mut all = true;
        for a in &inst.args {
            match a {
                Operand::Reg(r) => match &state[r.index()] {
                    Lat::Const(v) => vals.push(Some(v.clone())),
                    _ => {
                        all = false;
                        break;
                    }
                },
                Operand::Imm(c) => vals.push(Some(Value::from_const(c))),
                _ => vals.push(None),
            }
        }
        if all {
            let get = |i: usize| vals[i].clone().expect("a value operand");
            Some(eval_pure(inst, &get, &m.structs))
        } else {
            None
        }
    } else {
        None
    };
    state[d.index()] = match &folded {
        Some(v) => Lat::Const(v.clone()),
        None => Lat::Varying,
    };
    folded
}

/// Constant propagation and folding with the interpreter's own arithmetic: a register known
/// to hold one constant on every path becomes an immediate where an immediate is allowed,
/// a pure instruction of constant operands becomes `mov` of its result, and `cbr` on a
/// constant becomes `bra`.
pub fn const_fold(m: &mut Module, notes: &mut Vec<String>) -> bool {
    let mut changed = false;
    for pi in 0..m.programs.len() {
        let p = &m.programs[pi];
        let n = p.regs.len();
        let nb = p.blocks.len();
        let mut entry: Vec<Vec<Lat>> = vec![vec![Lat::Unreached; n]; nb];
        // At the program entry every register is unknown (params, or not yet written).
        entry[0] = vec![Lat::Varying; n];
        let mut visited = vec![false; nb];
        let mut work: Vec<usize> = vec![0];
        while let Some(b) = work.pop() {
            visited[b] = true;
            let mut st = entry[b].clone();
            for inst in &p.blocks[b].insts {
                transfer(m, inst, &mut st);
            }
            for s in successors(&p.blocks[b]) {
                let merged: Vec<Lat> = entry[s].iter().zip(&st).map(|(x, y)| meet(x, y)).collect();
                let differs = merged.iter().zip(&entry[s]).any(|(x, y)| !same_lat(x, y));
                if differs || !visited[s] {
                    entry[s] = merged;
                    if !work.contains(&s) {
                        work.push(s);
                    }
                }
            }
        }
        // Rewrite with the fixed point.
        let mut folded = 0;
        let p = &m.programs[pi];
        let mut new_blocks = p.blocks.clone();
        for (b, blk) in new_blocks.iter_mut().enumerate() {
            if !visited[b] {
                continue;
            }
            let mut st = entry[b].clone();
            for inst in blk.insts.iter_mut() {
                for i in 0..inst.args.len() {
                    if let Operand::Reg(r) = inst.args[i] {
                        if is_in_out(inst, i) || !accepts_imm(inst, i) {
                            continue;
                        }
                        if let Lat::Const(v) = &st[r.index()] {
                            if let Some(c) = v.to_const().filter(|c| immediate_allowed(inst, c)) {
                                inst.args[i] = Operand::Imm(c);
                                changed = true;
                            }
                        }
                    }
                }
                let result = transfer(m, inst, &mut st);
                if let (Some(v), Some(_)) = (result, inst.dst) {
                    if inst.opcode != Opcode::Mov
                        || !matches!(inst.args.first(), Some(Operand::Imm(_)))
                    {
                        if let Some(c) = v.to_const() {
                            *inst = Inst {
                                opcode: Opcode::Mov,
                                ty: Some(c.ty()),
                                src_ty: None,
                                dst: inst.dst,
                                args: vec![Operand::Imm(c)],
                                span: inst.span,
                            };
                            folded += 1;
                            changed = true;
                        }
                    }
                }
                if inst.opcode == Opcode::Cbr {
                    if let Operand::Imm(Const::Scalar(c)) = &inst.args[0] {
                        let target = if c.bits != 0 {
                            inst.args[1].clone()
                        } else {
                            inst.args[2].clone()
                        };
                        *inst = Inst {
                            opcode: Opcode::Bra,
                            ty: None,
                            src_ty: None,
                            dst: None,
                            args: vec![target],
                            span: inst.span,
                        };
                        changed = true;
                    }
                }
            }
        }
        if folded > 0 {
            notes.push(format!(
                "const-fold: @{}: {folded} instructions folded to constants",
                m.programs[pi].name
            ));
        }
        m.programs[pi].blocks = new_blocks;
    }
    changed
}

fn same_lat(a: &Lat, b: &Lat) -> bool {
    match (a, b) {
        (Lat::Unreached, Lat::Unreached) | (Lat::Varying, Lat::Varying) => true,
        (Lat::Const(x), Lat::Const(y)) => same_bits(x, y),
        _ => false,
    }
}

/// Copy propagation: after `%a = mov %b`, reads of `%a` become reads of `%b` wherever the
/// copy holds on every path (neither register written since). `trace`'s in-place payload
/// operand is never renamed.
pub fn copy_prop(m: &mut Module, _notes: &mut Vec<String>) -> bool {
    let mut changed = false;
    for p in &mut m.programs {
        let nb = p.blocks.len();
        let preds = predecessors(p);
        // Available copies at block entry: None = not computed (top).
        let mut entry: Vec<Option<Vec<(Reg, Reg)>>> = vec![None; nb];
        entry[0] = Some(Vec::new());
        let kill = |set: &mut Vec<(Reg, Reg)>, d: Reg| set.retain(|(a, b)| *a != d && *b != d);
        let flow = |insts: &[Inst], mut set: Vec<(Reg, Reg)>| {
            for inst in insts {
                if let Some(d) = def(inst) {
                    kill(&mut set, d);
                    if let (Opcode::Mov, Some(Operand::Reg(src))) = (inst.opcode, inst.args.first())
                    {
                        if *src != d {
                            set.push((d, *src));
                        }
                    }
                }
            }
            set
        };
        let mut iter = true;
        while iter {
            iter = false;
            for b in 1..nb {
                let mut acc: Option<Vec<(Reg, Reg)>> = None;
                for &pr in &preds[b] {
                    let Some(e) = &entry[pr] else { continue };
                    let out = flow(&p.blocks[pr].insts, e.clone());
                    acc = Some(match acc {
                        None => out,
                        Some(a) => a.into_iter().filter(|c| out.contains(c)).collect(),
                    });
                }
                if acc.is_some() && acc != entry[b] {
                    entry[b] = acc;
                    iter = true;
                }
            }
        }
        for b in 0..nb {
            let Some(mut set) = entry[b].clone() else {
                continue;
            };
            for inst in p.blocks[b].insts.iter_mut() {
                for i in 0..inst.args.len() {
                    if is_in_out(inst, i) {
                        continue;
                    }
                    if let Operand::Reg(r) = inst.args[i] {
                        if let Some((_, src)) = set.iter().find(|(a, _)| *a == r) {
                            inst.args[i] = Operand::Reg(*src);
                            changed = true;
                        }
                    }
                }
                if let Some(d) = def(inst) {
                    kill(&mut set, d);
                    if let (Opcode::Mov, Some(Operand::Reg(src))) = (inst.opcode, inst.args.first())
                    {
                        if *src != d {
                            set.push((d, *src));
                        }
                    }
                }
            }
        }
    }
    changed
}

/// Dead-code elimination: instructions whose result is never read and that may be removed
/// (see `must_keep`), then register declarations nothing uses.
pub fn dce(m: &mut Module, notes: &mut Vec<String>) -> bool {
    let mut changed = false;
    for p in &mut m.programs {
        let mut removed = 0;
        loop {
            let lv = liveness::compute(p);
            let mut any = false;
            for b in 0..p.blocks.len() {
                let after = liveness::live_after(p, &lv, b);
                let mut keep = Vec::with_capacity(p.blocks[b].insts.len());
                for (i, inst) in p.blocks[b].insts.iter().enumerate() {
                    let dead = !must_keep(inst) && def(inst).is_some_and(|d| !after[i].contains(d));
                    keep.push(!dead);
                }
                if keep.iter().any(|k| !k) {
                    let mut it = keep.iter();
                    let before = p.blocks[b].insts.len();
                    p.blocks[b].insts.retain(|_| *it.next().unwrap());
                    removed += before - p.blocks[b].insts.len();
                    any = true;
                }
            }
            if !any {
                break;
            }
        }
        let regs = compact_regs(p);
        if removed > 0 || regs > 0 {
            notes.push(format!(
                "dce: @{}: {removed} instructions and {regs} registers removed",
                p.name
            ));
            changed = true;
        }
    }
    changed
}

/// Drops register declarations no instruction or parameter mentions; returns how many.
fn compact_regs(p: &mut Program) -> usize {
    let mut used = vec![false; p.regs.len()];
    for r in &p.params {
        used[r.index()] = true;
    }
    for b in &p.blocks {
        for inst in &b.insts {
            for u in uses(inst) {
                used[u.index()] = true;
            }
            if let Some(d) = inst.dst {
                used[d.index()] = true;
            }
        }
    }
    let removed = used.iter().filter(|u| !**u).count();
    if removed == 0 {
        return 0;
    }
    let mut map = vec![None; p.regs.len()];
    let mut next = 0;
    for (i, u) in used.iter().enumerate() {
        if *u {
            map[i] = Some(Reg::new(next));
            next += 1;
        }
    }
    let mut it = used.iter();
    p.regs.retain(|_| *it.next().unwrap());
    let remap = |r: &mut Reg| *r = map[r.index()].expect("used");
    for r in &mut p.params {
        remap(r);
    }
    for b in &mut p.blocks {
        for inst in &mut b.insts {
            if let Some(d) = &mut inst.dst {
                remap(d);
            }
            for a in &mut inst.args {
                if let Operand::Reg(r) = a {
                    remap(r);
                }
            }
        }
    }
    removed
}

/// CFG simplification: `cbr` with equal targets becomes `bra`, jumps to blocks that only
/// jump are threaded, unreachable blocks are removed, and a block is merged into its only
/// predecessor when that predecessor jumps straight to it.
pub fn simplify_cfg(m: &mut Module, notes: &mut Vec<String>) -> bool {
    let mut changed = false;
    for p in &mut m.programs {
        let before = p.blocks.len();
        loop {
            let mut step = false;
            // cbr with equal targets.
            for b in &mut p.blocks {
                if let Some(t) = b.insts.last_mut() {
                    if t.opcode == Opcode::Cbr && t.args[1] == t.args[2] {
                        *t = Inst {
                            opcode: Opcode::Bra,
                            ty: None,
                            src_ty: None,
                            dst: None,
                            args: vec![t.args[1].clone()],
                            span: t.span,
                        };
                        step = true;
                    }
                }
            }
            // Thread jumps through blocks that only jump (not to themselves).
            let forward: Vec<Option<usize>> = p
                .blocks
                .iter()
                .enumerate()
                .map(|(i, b)| match b.insts.as_slice() {
                    [only] if only.opcode == Opcode::Bra && i != 0 => match only.args[0] {
                        Operand::Block(t) if t.index() != i => Some(t.index()),
                        _ => None,
                    },
                    _ => None,
                })
                .collect();
            for b in &mut p.blocks {
                if let Some(t) = b.insts.last_mut() {
                    for a in &mut t.args {
                        if let Operand::Block(target) = a {
                            // Follow chains, bounded so a cycle of empty blocks terminates.
                            let mut cur = target.index();
                            for _ in 0..forward.len() {
                                match forward[cur] {
                                    Some(n) if n != cur => cur = n,
                                    _ => break,
                                }
                            }
                            if cur != target.index() {
                                *target = Block::new(cur);
                                step = true;
                            }
                        }
                    }
                }
            }
            // Merge a block into its only predecessor that jumps to it.
            let preds = predecessors(p);
            for b in 1..p.blocks.len() {
                if preds[b].len() != 1 {
                    continue;
                }
                let a = preds[b][0];
                if a == b {
                    continue;
                }
                let jumps_here = matches!(p.blocks[a].insts.last(), Some(t) if t.opcode == Opcode::Bra && t.args[0] == Operand::Block(Block::new(b)));
                // In continuation form the block after a suspension starts a state: keep it.
                let ends_state = p.continuation.is_some()
                    && p.blocks[a].insts.iter().any(|i| i.opcode.info().suspends());
                if ends_state {
                    continue;
                }
                if jumps_here && !p.blocks[b].insts.is_empty() {
                    let moved = std::mem::take(&mut p.blocks[b].insts);
                    p.blocks[a].insts.pop();
                    p.blocks[a].insts.extend(moved);
                    // Leave b empty and unreachable; it is removed below.
                    p.blocks[b].insts.push(Inst {
                        opcode: Opcode::Ret,
                        ty: None,
                        src_ty: None,
                        dst: None,
                        args: vec![],
                        span: Default::default(),
                    });
                    step = true;
                    break;
                }
            }
            // Remove unreachable blocks and renumber.
            let reach = reachable(p);
            if reach.iter().any(|r| !r) {
                let mut map = vec![None; p.blocks.len()];
                let mut next = 0;
                for (i, r) in reach.iter().enumerate() {
                    if *r {
                        map[i] = Some(next);
                        next += 1;
                    }
                }
                let mut it = reach.iter();
                p.blocks.retain(|_| *it.next().unwrap());
                for b in &mut p.blocks {
                    for inst in &mut b.insts {
                        for a in &mut inst.args {
                            if let Operand::Block(t) = a {
                                *t = Block::new(map[t.index()].expect("reachable target"));
                            }
                        }
                    }
                }
                step = true;
            }
            if !step {
                break;
            }
            changed = true;
        }
        if p.blocks.len() != before {
            notes.push(format!(
                "simplify-cfg: @{}: {} blocks to {}",
                p.name,
                before,
                p.blocks.len()
            ));
        }
    }
    changed
}
