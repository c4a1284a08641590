//! Continuation splitting (paper section 6.2, Figures 7 to 10): each suspension point
//! (`trace`, `call`, `report_intersection`, `visit`) ends a state. The registers live across
//! it are saved into a continuation frame before it and restored after it, except those
//! that can be recomputed (loaded from a read-only variable, a constant, the launch index),
//! which are rematerialised instead. Registers that are never saved at the same suspension
//! share frame bytes. The program is marked `continuation N` with its frame size, and from
//! then on every suspension clobbers every register it does not write: the verifier rejects
//! a read that is not restored, and the interpreter poisons what is not.

use crate::liveness::{self, Remat};
use rtx_ir::{BlockData, Inst, Module, Opcode, Operand, Reg, Type};

pub fn split_continuations(m: &mut Module, notes: &mut Vec<String>) -> bool {
    let mut changed = false;
    for pi in 0..m.programs.len() {
        if m.programs[pi].continuation.is_some() {
            continue;
        }
        let sus = liveness::suspensions(m, &m.programs[pi]);
        if sus.is_empty() {
            continue;
        }
        let p = &m.programs[pi];
        let size = |r: Reg| rtx_ir::typing::frame_size(m, p.regs[r.index()].ty);
        let saved: Vec<Vec<Reg>> = sus
            .iter()
            .map(|s| {
                s.live
                    .iter()
                    .copied()
                    .filter(|r| !s.remat.iter().any(|(x, _)| x == r))
                    .collect()
            })
            .collect();
        // Pack slots: largest first, at the lowest offset (aligned to the scalar size) that
        // overlaps no register saved at a common suspension.
        let mut regs: Vec<Reg> = saved.iter().flatten().copied().collect();
        regs.sort_by_key(|r| (std::cmp::Reverse(size(*r)), r.index()));
        regs.dedup();
        let mut offset: Vec<Option<u32>> = vec![None; p.regs.len()];
        for &r in &regs {
            let sz = size(r);
            let align = scalar_align(p.regs[r.index()].ty);
            let conflicts: Vec<(u32, u32)> = regs
                .iter()
                .filter(|q| **q != r && saved.iter().any(|s| s.contains(q) && s.contains(&r)))
                .filter_map(|q| offset[q.index()].map(|o| (o, o + size(*q))))
                .collect();
            let mut o = 0u32;
            while let Some(&(_, end)) = conflicts.iter().find(|(a, b)| o < *b && *a < o + sz) {
                o = end.div_ceil(align) * align;
            }
            offset[r.index()] = Some(o);
        }
        let frame = regs
            .iter()
            .map(|r| offset[r.index()].unwrap() + size(*r))
            .max()
            .unwrap_or(0);
        // Lay out the new blocks: block b becomes 1 + (its suspensions) pieces.
        let per_block: Vec<usize> = p
            .blocks
            .iter()
            .map(|b| sus.iter().filter(|s| s.block == b.name).count())
            .collect();
        let mut first = Vec::with_capacity(p.blocks.len());
        let mut n = 0;
        for k in &per_block {
            first.push(n);
            n += 1 + k;
        }
        let mut names: Vec<String> = p.blocks.iter().map(|b| b.name.clone()).collect();
        let fresh = |names: &mut Vec<String>, n: &mut usize| loop {
            let c = format!("state{n}");
            *n += 1;
            if !names.contains(&c) {
                names.push(c.clone());
                return c;
            }
        };
        let mut counter = 1usize;
        let mut blocks: Vec<BlockData> = Vec::with_capacity(n);
        let mut total_saved = 0usize;
        for (b, blk) in p.blocks.iter().enumerate() {
            let mut cur = BlockData {
                name: blk.name.clone(),
                insts: Vec::new(),
                span: blk.span,
            };
            let mut piece = 0;
            for (i, inst) in blk.insts.iter().enumerate() {
                let mut inst = inst.clone();
                for a in &mut inst.args {
                    if let Operand::Block(t) = a {
                        *t = rtx_ir::Block::new(first[t.index()]);
                    }
                }
                let Some(k) = sus.iter().position(|s| s.block == blk.name && s.index == i) else {
                    cur.insts.push(inst);
                    continue;
                };
                let ty_of = |r: Reg| p.regs[r.index()].ty;
                for &r in &saved[k] {
                    cur.insts.push(make(
                        Opcode::ContSave,
                        ty_of(r),
                        None,
                        vec![Operand::Slot(offset[r.index()].unwrap()), Operand::Reg(r)],
                        inst.span,
                    ));
                }
                total_saved += saved[k].len();
                let span = inst.span;
                cur.insts.push(inst);
                piece += 1;
                let next = first[b] + piece;
                cur.insts.push(make(
                    Opcode::Bra,
                    Type::Node,
                    None,
                    vec![Operand::Block(rtx_ir::Block::new(next))],
                    span,
                ));
                blocks.push(std::mem::replace(
                    &mut cur,
                    BlockData {
                        name: fresh(&mut names, &mut counter),
                        insts: Vec::new(),
                        span,
                    },
                ));
                for &r in &saved[k] {
                    cur.insts.push(make(
                        Opcode::ContRestore,
                        ty_of(r),
                        Some(r),
                        vec![Operand::Slot(offset[r.index()].unwrap())],
                        span,
                    ));
                }
                for (r, how) in &sus[k].remat {
                    let ty = ty_of(*r);
                    let inst = match how {
                        Remat::Variable(v, scopes) => {
                            let var = Operand::Var(m.find_var(v).expect("a declared variable"));
                            match scopes {
                                None => make(Opcode::LdVar, ty, Some(*r), vec![var], span),
                                Some(s) => make(
                                    Opcode::LdScoped,
                                    ty,
                                    Some(*r),
                                    vec![var, Operand::Scopes(*s)],
                                    span,
                                ),
                            }
                        }
                        Remat::Constant(c) => make(
                            Opcode::Mov,
                            ty,
                            Some(*r),
                            vec![Operand::Imm(c.clone())],
                            span,
                        ),
                        Remat::Semantic(s) => make(
                            Opcode::Sreg,
                            ty,
                            Some(*r),
                            vec![Operand::Semantic(*s)],
                            span,
                        ),
                    };
                    cur.insts.push(inst);
                }
            }
            blocks.push(cur);
        }
        let states = sus.len() + 1;
        let live: usize = sus.iter().map(|s| s.live_bytes).sum();
        let saved_bytes: usize = sus.iter().map(|s| s.saved_bytes).sum();
        notes.push(format!(
            "split-continuations: @{}: {states} states, {} registers saved, frame {frame} bytes (live across suspensions: {live} bytes in all, {saved_bytes} saved after rematerialisation)",
            p.name, total_saved
        ));
        let p = &mut m.programs[pi];
        p.blocks = blocks;
        p.continuation = Some(frame);
        changed = true;
    }
    changed
}

fn scalar_align(ty: Type) -> u32 {
    match ty.elem() {
        Some(rtx_ir::ScalarType::Pred) => 1,
        Some(rtx_ir::ScalarType::I64 | rtx_ir::ScalarType::U64 | rtx_ir::ScalarType::F64) => 8,
        _ => 4,
    }
}

fn make(
    opcode: Opcode,
    ty: Type,
    dst: Option<Reg>,
    args: Vec<Operand>,
    span: rtx_ir::Span,
) -> Inst {
    let has_ty = !matches!(opcode, Opcode::Bra);
    Inst {
        opcode,
        ty: if has_ty { Some(ty) } else { None },
        src_ty: None,
        dst,
        args,
        span,
    }
}
