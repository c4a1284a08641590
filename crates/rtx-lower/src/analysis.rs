//! Analyses a backend specialises with: the any hit programs whose effect is a constant.

use crate::layout::{components, field_span};
use rtx_ir::{Const, Module, Opcode, Operand, Program, ScalarType, Type};

/// An any hit program that only stores constants into the payload and then calls
/// `terminate_ray` (a shadow or occlusion test): the payload words it writes, as (slab,
/// word) pairs, so that the host applies it without calling compiled code.
pub fn constant_any_hit(m: &Module, p: &Program) -> Option<Vec<(usize, u32)>> {
    if p.kind != rtx_ir::ProgramKind::AnyHit || p.blocks.len() != 1 {
        return None;
    }
    let ty = Type::Struct(p.payload?);
    let insts = &p.blocks[0].insts;
    let (term, body) = insts.split_last()?;
    if term.opcode != Opcode::TerminateRay {
        return None;
    }
    let mut out = Vec::new();
    for inst in body {
        let (Opcode::StPayload, Operand::Field(f), Operand::Imm(c)) =
            (inst.opcode, inst.args.first()?, inst.args.get(1)?)
        else {
            return None;
        };
        let (start, n) = field_span(m, ty, *f)?;
        let words: Vec<u32> = match c {
            Const::Scalar(s)
                if s.ty != ScalarType::Pred && components(m, Type::Scalar(s.ty)).is_some() =>
            {
                vec![s.bits as u32]
            }
            // No vector has pred lanes, and `field_span` has refused fields of 64-bit ones.
            Const::Vector(v) => v.iter().map(|s| s.bits as u32).collect(),
            _ => return None,
        };
        if words.len() != n {
            return None;
        }
        out.extend(words.into_iter().enumerate().map(|(k, w)| (start + k, w)));
    }
    Some(out)
}

/// Per register of `p`: whether it is local to blocks, that is, no block reads it before it
/// has written it (its old value is live into no block). Such a register's slabs need not
/// keep the values of the lanes a block does not run for: those lanes write it again before
/// they read it, wherever they are, so a backend may store it without blending.
pub fn block_local_registers(p: &Program) -> Vec<bool> {
    let mut local = vec![true; p.regs.len()];
    let mut written = vec![false; p.regs.len()];
    for b in &p.blocks {
        written.iter_mut().for_each(|w| *w = false);
        for inst in &b.insts {
            for a in &inst.args {
                if let Operand::Reg(r) = a {
                    if !written[r.index()] {
                        local[r.index()] = false;
                    }
                }
            }
            if let Some(d) = inst.dst {
                written[d.index()] = true;
            }
        }
    }
    local
}
