//! Where values live: the 32-bit components of each IR type, the SoA frame of a lane group
//! (one slab of `LANES` words per register component), the packed continuation layout, and
//! the variable block shared by every program of a module.
//!
//! A component is a 32-bit word. A 64-bit scalar (`i64`, `u64`, `f64`) is two of them, its
//! low word first, so that a lane's two words in order are the value's little-endian bytes
//! (as buffers and the variable block hold it); both words carry the scalar's type, which
//! tells a backend that they form one value. Predicates are one word, all ones for true.

use rtx_core::{Scalar, Value};
use rtx_ir::{
    Const, Inst, Module, Opcode, Operand, Program, ScalarConst, ScalarType, ScopeSet, Type, VarId,
};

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

/// The 32-bit words a scalar of type `s` occupies: two for 64-bit types, one otherwise.
pub fn scalar_words(s: ScalarType) -> usize {
    if s.size() == 8 {
        2
    } else {
        1
    }
}

/// The 32-bit components a value of `ty` occupies: scalars and vectors lane by lane (a
/// 64-bit lane as two words, low first), `node` as a u32 handle, structs field after field.
pub fn components(m: &Module, ty: Type) -> Option<Vec<ScalarType>> {
    match ty {
        Type::Scalar(s) => Some(vec![s; scalar_words(s)]),
        Type::Vector(s, n) if s != ScalarType::Pred => Some(vec![s; scalar_words(s) * n as usize]),
        Type::Vector(..) => None,
        Type::Node => Some(vec![ScalarType::U32]),
        Type::Struct(id) => {
            let mut out = Vec::new();
            for f in &m.structs[id.index()].fields {
                out.extend(components(m, f.ty)?);
            }
            Some(out)
        }
    }
}

/// The words of a scalar constant as a lane holds them: a predicate as a mask (all ones
/// for true), a 64-bit value low word first.
pub fn const_words(c: &ScalarConst) -> Vec<u32> {
    match c.ty {
        ScalarType::Pred => vec![if c.bits != 0 { u32::MAX } else { 0 }],
        s if scalar_words(s) == 2 => vec![c.bits as u32, (c.bits >> 32) as u32],
        _ => vec![c.bits as u32],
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
/// an instruction whose operands and results have more components (a `printf`, a `call`,
/// a buffer of large elements, a `trace.f64`, f64 transcendental functions).
fn scratch_slabs(m: &Module, p: &Program) -> u32 {
    let mut most = 16;
    for inst in p.blocks.iter().flat_map(|b| &b.insts) {
        let args: usize = inst.args.iter().map(|a| operand_components(m, p, a)).sum();
        let result = || {
            inst.ty
                .and_then(|t| components(m, t))
                .map_or(0, |c| c.len())
        };
        let need = match inst.opcode {
            Opcode::Printf | Opcode::Trace => args,
            Opcode::Call | Opcode::CallIndirect => args + result(),
            // The index in three slabs, then the element.
            Opcode::LdBuf | Opcode::StBuf => 3 + result(),
            // Operands and results at fixed places: 3 x 8 slabs for f64 (`HostCall::Math`).
            Opcode::Sin | Opcode::Cos | Opcode::Exp | Opcode::Log | Opcode::Pow => {
                3 * 4 * result().div_ceil(inst.ty.and_then(|t| t.lanes()).unwrap_or(1) as usize)
            }
            _ => 0,
        };
        most = most.max(need as u32);
    }
    most
}

/// Components of an argument: a register's, or a constant's (scalars and vectors); none for
/// a format string or a callee.
fn operand_components(m: &Module, p: &Program, a: &Operand) -> usize {
    match a {
        Operand::Reg(r) => components(m, p.regs[r.index()].ty).map_or(0, |c| c.len()),
        Operand::Imm(Const::Vector(v)) => v.iter().map(|c| scalar_words(c.ty)).sum(),
        Operand::Imm(Const::Scalar(c)) => scalar_words(c.ty),
        _ => 0,
    }
}

pub fn layout(m: &Module, p: &Program) -> Result<Layout, String> {
    let mut off = 0u32;
    let mut regs = Vec::new();
    for r in &p.regs {
        let comps = components(m, r.ty).ok_or_else(|| {
            format!(
                "register `%{}` has type {}, which has no frame layout (a vector of pred?)",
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

/// The 32-bit words a variable of type `ty` takes in the variable block: its components.
pub fn var_words(m: &Module, ty: Type) -> Option<usize> {
    components(m, ty).map(|c| c.len())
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
        if let Some(w) = var_words(m, m.variables[v.index()].ty) {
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

/// The words of `v` in component order, as a lane holds them.
pub fn value_words(v: &Value, out: &mut Vec<u32>) {
    match v {
        Value::S(_) | Value::V(..) => {
            for s in v.lanes() {
                out.extend(const_words(&ScalarConst {
                    ty: s.ty(),
                    bits: s.bits(),
                }));
            }
        }
        Value::Node(n) => out.push(*n),
        Value::Struct(fields) => fields.iter().for_each(|f| value_words(f, out)),
    }
}

/// A value of type `ty` from its words in component order (`next` gives each in turn).
pub fn words_value(m: &Module, ty: Type, next: &mut impl FnMut() -> u32) -> Value {
    let mut scalar = |s: ScalarType| {
        let lo = next() as u64;
        let bits = match s {
            ScalarType::Pred => (lo != 0) as u64,
            s if scalar_words(s) == 2 => lo | (next() as u64) << 32,
            _ => lo,
        };
        Scalar::from_bits(s, bits)
    };
    match ty {
        Type::Scalar(s) => Value::S(scalar(s)),
        Type::Vector(s, n) => Value::from_lanes(&(0..n).map(|_| scalar(s)).collect::<Vec<_>>()),
        Type::Node => Value::Node(next()),
        Type::Struct(id) => Value::Struct(
            m.structs[id.index()]
                .fields
                .iter()
                .map(|f| words_value(m, f.ty, next))
                .collect(),
        ),
    }
}
