//! Where values live: the 32-bit components of each IR type, the SoA frame of a lane group
//! (one slab of `LANES` words per register component), the packed continuation layout, and
//! the variable block shared by every program of a module.

use rtx_ir::{Const, Inst, Module, Opcode, Operand, Program, ScalarType, ScopeSet, Type, VarId};

/// Rays per lane group: a register component is a slab of `LANES` 32-bit words.
pub const LANES: usize = 8;
/// The PC of a lane that has finished (or never started).
pub const EXIT: i32 = i32::MAX;

/// Where each register's components live in the frame.
pub struct Layout {
    /// Per register: (byte offset, scalar type) of each component.
    pub regs: Vec<Vec<(u32, ScalarType)>>,
    /// The per-lane PCs (`LANES` i32).
    pub pcs: u32,
    /// Scratch for host-call arguments and results (16 slabs).
    pub scratch: u32,
    pub size: u32,
}

pub const SLAB: u32 = (LANES * 4) as u32;

/// The 32-bit components a value of `ty` occupies: scalars and vectors lane by lane,
/// `node` as a u32 handle, structs field after field.
pub fn components(m: &Module, ty: Type) -> Option<Vec<ScalarType>> {
    let ok = |s: ScalarType| {
        matches!(
            s,
            ScalarType::F32 | ScalarType::I32 | ScalarType::U32 | ScalarType::Pred
        )
    };
    match ty {
        Type::Scalar(s) if ok(s) => Some(vec![s]),
        Type::Vector(s, n) if ok(s) && s != ScalarType::Pred => Some(vec![s; n as usize]),
        Type::Node => Some(vec![ScalarType::U32]),
        Type::Struct(id) => {
            let mut out = Vec::new();
            for f in &m.structs[id.index()].fields {
                out.extend(components(m, f.ty)?);
            }
            Some(out)
        }
        _ => None,
    }
}

/// The first component of field `f` of struct type `ty`, and its component count.
pub fn field_span(m: &Module, ty: Type, f: u32) -> Option<(usize, usize)> {
    let Type::Struct(id) = ty else { return None };
    let fields = &m.structs[id.index()].fields;
    let mut start = 0;
    for (k, fd) in fields.iter().enumerate() {
        let n = components(m, fd.ty)?.len();
        if k == f as usize {
            return Some((start, n));
        }
        start += n;
    }
    None
}

/// Scratch slabs a program needs: 16 for the host calls' arguments and answers, or more for
/// a `printf` or `call` whose arguments (and result) have more components.
fn scratch_slabs(m: &Module, p: &Program) -> u32 {
    let mut most = 16;
    for inst in p.blocks.iter().flat_map(|b| &b.insts) {
        if !matches!(
            inst.opcode,
            Opcode::Printf | Opcode::Call | Opcode::CallIndirect
        ) {
            continue;
        }
        let args: usize = inst.args.iter().map(|a| operand_components(m, p, a)).sum();
        let result = inst
            .ty
            .filter(|_| inst.opcode != Opcode::Printf)
            .and_then(|t| components(m, t))
            .map_or(0, |c| c.len());
        most = most.max((args + result) as u32);
    }
    most
}

/// Components of an argument: a register's, or a constant's (scalars and vectors); none for
/// a format string or a callee.
fn operand_components(m: &Module, p: &Program, a: &Operand) -> usize {
    match a {
        Operand::Reg(r) => components(m, p.regs[r.index()].ty).map_or(0, |c| c.len()),
        Operand::Imm(Const::Vector(v)) => v.len(),
        Operand::Imm(_) => 1,
        _ => 0,
    }
}

pub fn layout(m: &Module, p: &Program) -> Result<Layout, String> {
    let mut off = 0u32;
    let mut regs = Vec::new();
    for r in &p.regs {
        let comps = components(m, r.ty).ok_or_else(|| {
            format!(
                "register `%{}` has type {}, which the JIT does not handle yet (32-bit scalars, vectors, node and structs of them only)",
                r.name,
                m.type_name(r.ty)
            )
        })?;
        let mut v = Vec::new();
        for s in comps {
            v.push((off, s));
            off += SLAB;
        }
        regs.push(v);
    }
    let pcs = off;
    off += SLAB;
    let scratch = off;
    off += scratch_slabs(m, p) * SLAB;
    Ok(Layout {
        regs,
        pcs,
        scratch,
        size: off,
    })
}

/// The byte offset of each 32-bit component of a value of `ty` in the packed continuation
/// layout (`pred` one byte, the others four).
pub fn packed_offsets(m: &Module, ty: Type) -> Option<Vec<u32>> {
    let comps = components(m, ty)?;
    let mut at = 0;
    Some(
        comps
            .iter()
            .map(|s| {
                let o = at;
                at += if *s == ScalarType::Pred { 1 } else { 4 };
                o
            })
            .collect(),
    )
}

/// A variable read's place in the variables block: the variable, the scopes the read
/// searches, and the byte offset of its value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VarSlot {
    pub var: VarId,
    pub scopes: ScopeSet,
    pub offset: u32,
}

/// The variable an instruction reads, with the scopes it searches: `ld.var` all of them,
/// `ld.scoped` those it lists.
pub fn var_read(inst: &Inst) -> Option<(VarId, ScopeSet)> {
    match (inst.opcode, inst.args.first(), inst.args.get(1)) {
        (Opcode::LdVar, Some(&Operand::Var(v)), _) => Some((v, ScopeSet::ALL)),
        (Opcode::LdScoped, Some(&Operand::Var(v)), Some(&Operand::Scopes(s))) => Some((v, s)),
        _ => None,
    }
}

/// The 32-bit words a variable of type `ty` takes in the variable block, when the block can
/// hold it.
pub fn var_words(ty: Type) -> Option<usize> {
    match ty {
        Type::Scalar(ScalarType::F32 | ScalarType::I32 | ScalarType::U32 | ScalarType::Pred) => {
            Some(1)
        }
        Type::Vector(ScalarType::F32 | ScalarType::I32 | ScalarType::U32, n) => Some(n as usize),
        Type::Node => Some(1),
        _ => None,
    }
}

/// The variable block of every program of `m`: one slot per distinct read, a variable with
/// the scopes the read searches (`ld.var` searches all of them, `ld.scoped` those it lists),
/// so that each read finds what the plan resolves for exactly that search. The layout is
/// the module's, not a program's, so one block per place serves whichever program runs.
pub fn var_slots(m: &Module) -> (Vec<VarSlot>, usize) {
    let mut reads: Vec<(VarId, ScopeSet)> = Vec::new();
    for p in &m.programs {
        for inst in p.blocks.iter().flat_map(|b| &b.insts) {
            if let Some(r) = var_read(inst) {
                if !reads.contains(&r) {
                    reads.push(r);
                }
            }
        }
    }
    reads.sort_by_key(|(v, set)| (v.index(), set.0));
    let mut off = 0u32;
    let mut slots = Vec::new();
    for (v, set) in reads {
        if let Some(w) = var_words(m.variables[v.index()].ty) {
            slots.push(VarSlot {
                var: v,
                scopes: set,
                offset: off,
            });
            off += 4 * w as u32;
        }
    }
    (slots, off as usize)
}
