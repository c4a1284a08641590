//! Backward liveness over registers, and what a continuation must save around each
//! instruction that may suspend (`trace`, `call`, and the other SUSPENDS intrinsics).
//!
//! Registers are mutable (PTX style), so the analysis is the classic one: a register is live
//! at a point if some path from there reads it before writing it. `trace`'s payload register
//! is read and written in place, so it is the call's argument and result, not part of the
//! saved state.

use crate::cfg::{def, predecessors, reachable, successors, uses, RegSet};
use rtx_ir::{Inst, Module, Opcode, Operand, Program, Reg, Semantic, Type};

pub struct Liveness {
    pub live_in: Vec<RegSet>,
    pub live_out: Vec<RegSet>,
}

pub fn compute(p: &Program) -> Liveness {
    let n = p.regs.len();
    let nb = p.blocks.len();
    let mut live_in = vec![RegSet::new(n); nb];
    let mut live_out = vec![RegSet::new(n); nb];
    let preds = predecessors(p);
    let mut work: Vec<usize> = (0..nb).collect();
    while let Some(b) = work.pop() {
        let mut out = RegSet::new(n);
        for s in successors(&p.blocks[b]) {
            out.union_with(&live_in[s]);
        }
        let inn = transfer(&p.blocks[b].insts, out.clone());
        live_out[b] = out;
        if inn != live_in[b] {
            live_in[b] = inn;
            for &pr in &preds[b] {
                if !work.contains(&pr) {
                    work.push(pr);
                }
            }
        }
    }
    Liveness { live_in, live_out }
}

fn step_back(inst: &Inst, live: &mut RegSet) {
    if let Some(d) = def(inst) {
        live.remove(d);
    }
    for u in uses(inst) {
        live.insert(u);
    }
}

fn transfer(insts: &[Inst], mut live: RegSet) -> RegSet {
    for inst in insts.iter().rev() {
        step_back(inst, &mut live);
    }
    live
}

/// The registers live after each instruction of block `b`.
pub fn live_after(p: &Program, lv: &Liveness, b: usize) -> Vec<RegSet> {
    let insts = &p.blocks[b].insts;
    let mut live = lv.live_out[b].clone();
    let mut out = vec![RegSet::new(p.regs.len()); insts.len()];
    for (i, inst) in insts.iter().enumerate().rev() {
        out[i] = live.clone();
        step_back(inst, &mut live);
    }
    out
}

/// The size of a register of type `ty` in a continuation: scalars at their natural size
/// (`pred` one byte), vectors packed, `node` as a 4-byte handle, structs field by field.
pub fn type_size(m: &Module, ty: Type) -> usize {
    rtx_ir::typing::frame_size(m, ty) as usize
}

/// How a register's value can be recomputed after a suspension instead of being saved.
#[derive(Clone, Debug, PartialEq)]
pub enum Remat {
    /// Every definition reaching the point is `ld.var` (or `ld.scoped` with these scopes)
    /// of this variable, which is read-only during a launch.
    Variable(String, Option<rtx_ir::ScopeSet>),
    /// Every reaching definition is `mov` of this same immediate.
    Constant(rtx_ir::Const),
    /// Every reaching definition reads this launch-constant semantic value.
    Semantic(Semantic),
}

/// One suspension point and what its continuation holds.
#[derive(Clone, Debug)]
pub struct Suspension {
    pub block: String,
    /// Index of the instruction in its block.
    pub index: usize,
    pub opcode: Opcode,
    /// Live across the suspension (excluding what the instruction itself writes).
    pub live: Vec<Reg>,
    pub live_bytes: usize,
    /// Of those, the ones recomputed instead of saved.
    pub remat: Vec<(Reg, Remat)>,
    pub saved_bytes: usize,
}

/// The definitions of each register that reach each instruction, as (block, index) pairs.
struct ReachingDefs {
    /// Per block: the set of definition sites reaching its entry, per register.
    at_entry: Vec<Vec<Vec<(usize, usize)>>>,
}

fn reaching_defs(p: &Program) -> ReachingDefs {
    let n = p.regs.len();
    let nb = p.blocks.len();
    let preds = predecessors(p);
    let mut at_entry: Vec<Vec<Vec<(usize, usize)>>> = vec![vec![Vec::new(); n]; nb];
    // Parameters are defined at a virtual site before the entry.
    for r in &p.params {
        at_entry[0][r.index()].push((usize::MAX, 0));
    }
    let out_of = |b: usize, entry: &Vec<Vec<(usize, usize)>>| {
        let mut cur = entry.clone();
        for (i, inst) in p.blocks[b].insts.iter().enumerate() {
            if let Some(d) = def(inst) {
                cur[d.index()] = vec![(b, i)];
            }
        }
        cur
    };
    let mut changed = true;
    while changed {
        changed = false;
        for b in 0..nb {
            if b == 0 && preds[b].is_empty() {
                continue;
            }
            let mut new: Vec<Vec<(usize, usize)>> = if b == 0 {
                at_entry[0].clone()
            } else {
                vec![Vec::new(); n]
            };
            for &pr in &preds[b] {
                let out = out_of(pr, &at_entry[pr]);
                for r in 0..n {
                    for d in &out[r] {
                        if !new[r].contains(d) {
                            new[r].push(*d);
                        }
                    }
                }
            }
            for v in &mut new {
                v.sort();
            }
            if new != at_entry[b] {
                at_entry[b] = new;
                changed = true;
            }
        }
    }
    ReachingDefs { at_entry }
}

fn remat_of(m: &Module, inst: &Inst) -> Option<Remat> {
    match (inst.opcode, inst.args.first()) {
        (Opcode::LdVar | Opcode::LdScoped, Some(Operand::Var(v))) => Some(Remat::Variable(
            m.variables[v.index()].name.clone(),
            match inst.args.get(1) {
                Some(Operand::Scopes(s)) => Some(*s),
                _ => None,
            },
        )),
        (Opcode::Mov, Some(Operand::Imm(c))) => Some(Remat::Constant(c.clone())),
        (
            Opcode::Sreg,
            Some(Operand::Semantic(s @ (Semantic::LaunchIndex | Semantic::LaunchDim))),
        ) => Some(Remat::Semantic(*s)),
        _ => None,
    }
}

/// Every suspension point of a program with its live set, with and without
/// rematerialisation.
pub fn suspensions(m: &Module, p: &Program) -> Vec<Suspension> {
    let lv = compute(p);
    let rd = reaching_defs(p);
    let reach = reachable(p);
    let mut out = Vec::new();
    for b in 0..p.blocks.len() {
        if !reach[b] {
            continue;
        }
        let after = live_after(p, &lv, b);
        let mut defs = rd.at_entry[b].clone();
        for (i, inst) in p.blocks[b].insts.iter().enumerate() {
            if inst.opcode.info().suspends() {
                let mut live: Vec<Reg> = after[i].iter().collect();
                if let Some(d) = def(inst) {
                    live.retain(|r| *r != d);
                }
                let mut remat = Vec::new();
                for &r in &live {
                    let sites = &defs[r.index()];
                    let kinds: Vec<Option<Remat>> = sites
                        .iter()
                        .map(|&(db, di)| {
                            if db == usize::MAX {
                                None
                            } else {
                                remat_of(m, &p.blocks[db].insts[di])
                            }
                        })
                        .collect();
                    if let Some(Some(first)) = kinds.first() {
                        if kinds.iter().all(|k| k.as_ref() == Some(first)) {
                            remat.push((r, first.clone()));
                        }
                    }
                }
                let size = |rs: &mut dyn Iterator<Item = Reg>| {
                    rs.map(|r| type_size(m, p.regs[r.index()].ty))
                        .sum::<usize>()
                };
                let live_bytes = size(&mut live.iter().copied());
                let saved_bytes = size(
                    &mut live
                        .iter()
                        .copied()
                        .filter(|r| !remat.iter().any(|(x, _)| x == r)),
                );
                out.push(Suspension {
                    block: p.blocks[b].name.clone(),
                    index: i,
                    opcode: inst.opcode,
                    live,
                    live_bytes,
                    remat,
                    saved_bytes,
                });
            }
            if let Some(d) = def(inst) {
                defs[d.index()] = vec![(b, i)];
            }
        }
    }
    out
}

/// `rtxc opt --stats`: one line per suspension point.
pub fn report(m: &Module) -> String {
    let mut s = String::new();
    for p in &m.programs {
        if let Some(frame) = p.continuation {
            s.push_str(&split_report(p, frame));
            continue;
        }
        for sp in suspensions(m, p) {
            let names = |rs: &mut dyn Iterator<Item = Reg>| {
                rs.map(|r| format!("%{}", p.regs[r.index()].name))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let saved = names(
                &mut sp
                    .live
                    .iter()
                    .copied()
                    .filter(|r| !sp.remat.iter().any(|(x, _)| x == r)),
            );
            let remat = sp
                .remat
                .iter()
                .map(|(r, k)| {
                    let how = match k {
                        Remat::Variable(v, None) => format!("ld.var {v}"),
                        Remat::Variable(v, Some(s)) => format!("ld.scoped {v}, {}", s.name()),
                        Remat::Constant(c) => {
                            let mut s = String::new();
                            rtx_ir::constant::write_const(&mut s, c);
                            format!("mov {s}")
                        }
                        Remat::Semantic(s) => format!("sreg {}", s.name()),
                    };
                    format!("%{} ({how})", p.regs[r.index()].name)
                })
                .collect::<Vec<_>>()
                .join(", ");
            s.push_str(&format!(
                "@{} {}:{} {}: live across {} bytes [{}], saved {} bytes [{}]{}\n",
                p.name,
                sp.block,
                sp.index,
                sp.opcode.keyword(),
                sp.live_bytes,
                names(&mut sp.live.iter().copied()),
                sp.saved_bytes,
                saved,
                if remat.is_empty() {
                    String::new()
                } else {
                    format!(", rematerialised {remat}")
                }
            ));
        }
    }
    s
}

/// For a program in continuation form: what each suspension saves (the `cont.save`s just
/// before it) and its states, each the blocks run from a state's entry up to the next
/// suspension. A block in several states is cloned into each by a backend, so every state
/// has its own reducible control flow (the paper's Figure 10).
fn split_report(p: &Program, frame: u32) -> String {
    let mut s = String::new();
    let mut entries = vec![0usize];
    for blk in &p.blocks {
        for (i, inst) in blk.insts.iter().enumerate() {
            if !inst.opcode.info().suspends() {
                continue;
            }
            let saves: Vec<String> = blk.insts[..i]
                .iter()
                .rev()
                .take_while(|x| x.opcode == Opcode::ContSave)
                .filter_map(|x| match x.args.get(1) {
                    Some(Operand::Reg(r)) => Some(format!("%{}", p.regs[r.index()].name)),
                    _ => None,
                })
                .collect();
            s.push_str(&format!(
                "@{} {}:{} {}: saves [{}] in a {frame}-byte frame\n",
                p.name,
                blk.name,
                i,
                inst.opcode.keyword(),
                saves.into_iter().rev().collect::<Vec<_>>().join(" ")
            ));
            for t in successors(blk) {
                if !entries.contains(&t) {
                    entries.push(t);
                }
            }
        }
    }
    let ends_state = |b: usize| p.blocks[b].insts.iter().any(|i| i.opcode.info().suspends());
    for (k, &e) in entries.iter().enumerate() {
        let mut seen = vec![e];
        let mut stack = vec![e];
        while let Some(b) = stack.pop() {
            if ends_state(b) {
                continue;
            }
            for t in successors(&p.blocks[b]) {
                if !seen.contains(&t) {
                    seen.push(t);
                    stack.push(t);
                }
            }
        }
        let names: Vec<&str> = seen.iter().map(|b| p.blocks[*b].name.as_str()).collect();
        s.push_str(&format!("@{} state {k}: {}\n", p.name, names.join(" ")));
    }
    s
}
