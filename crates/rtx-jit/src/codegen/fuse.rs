//! Instructions of a block that one host call can answer together: an f32 `sin` and a
//! later `cos` (or a `cos` and a later `sin`) of the same register's unchanged value (a
//! direction from an angle, as shading and sampling code computes it) take one call of
//! `HostCall::Math`, which computes both with the same functions as the interpreter; the
//! later one's result waits in the generated code until its own instruction.

use rtx_ir::{Inst, Opcode, Operand, ScalarType};

/// For each instruction of `body` (a block without its terminator): the index of the later
/// instruction that its call answers too, if any. A pair is an f32 `sin` (or `cos`) and the
/// first later `cos` (or `sin`) of the same type and register, where nothing in between
/// (the first included) writes the register and everything in between is an instruction
/// that writes only its destination.
pub(crate) fn sin_cos_pairs(body: &[Inst]) -> Vec<Option<usize>> {
    let mut pairs = vec![None; body.len()];
    let mut taken = vec![false; body.len()];
    for (i, first) in body.iter().enumerate() {
        let other = match first.opcode {
            Opcode::Sin => Opcode::Cos,
            Opcode::Cos => Opcode::Sin,
            _ => continue,
        };
        let Some(r) = f32_operand(first, first.opcode) else {
            continue;
        };
        if taken[i] || first.dst == Some(r) {
            continue;
        }
        for (j, later) in body.iter().enumerate().skip(i + 1) {
            if f32_operand(later, other) == Some(r) && later.ty == first.ty && !taken[j] {
                pairs[i] = Some(j);
                taken[j] = true;
                break;
            }
            if later.dst == Some(r) || !writes_only_its_destination(later.opcode) {
                break;
            }
        }
    }
    pairs
}

/// The register of a one-operand f32 `op` (scalar or vector).
fn f32_operand(inst: &Inst, op: Opcode) -> Option<rtx_ir::Reg> {
    let f32 = inst.ty.and_then(|t| t.elem()) == Some(ScalarType::F32);
    match (inst.opcode == op && f32, inst.args.as_slice()) {
        (true, [Operand::Reg(r)]) => Some(*r),
        _ => None,
    }
}

/// Instructions that change no register but their destination and do not leave the block's
/// code (a `trace` writes its payload register in place, a `call` may run anything, a
/// continuation restore rewrites registers).
fn writes_only_its_destination(op: Opcode) -> bool {
    use Opcode::*;
    !matches!(
        op,
        Trace
            | Call
            | CallIndirect
            | Visit
            | PotentialIntersection
            | ReportIntersection
            | ContSave
            | ContRestore
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs(body: &str) -> Vec<Option<usize>> {
        let src = format!(
            "ray_type r = 0, P\nstruct P {{\n    x: f32,\n}}\nvariable top: node\n\
             raygen @main {{\n    reg %a: f32\n    reg %b: f32\n    reg %c: f32\n    \
             reg %v: f32x2\n    reg %w: f32x2\n    reg %o: f32x3\n    reg %n: node\n    \
             reg %p: P\nentry:\n{body}    ret\n}}\n"
        );
        let v = rtx_reader::parse_and_verify(&src).unwrap_or_else(|e| panic!("{e:?}"));
        let m = v.module();
        let p = m.program(m.find_program("main").unwrap());
        let insts = &p.blocks[0].insts;
        sin_cos_pairs(&insts[..insts.len() - 1])
    }

    #[test]
    fn a_sin_pairs_with_the_first_later_cos_of_the_unchanged_register() {
        let both = "    %a = add.f32 1.0, 2.0\n    %b = sin.f32 %a\n    %c = mul.f32 %b, 2.0\n    \
                    %c = cos.f32 %a\n    %b = cos.f32 %a\n";
        assert_eq!(pairs(both), [None, Some(3), None, None, None]);
        let vectors = "    %v = vec.f32x2 1.0, 2.0\n    %w = sin.f32x2 %v\n    %w = cos.f32x2 %v\n";
        assert_eq!(pairs(vectors), [None, Some(2), None]);
        // A cos first pairs with a later sin; an instruction already paired starts none.
        let cos_first = "    %a = add.f32 1.0, 2.0\n    %c = cos.f32 %a\n    %b = sin.f32 %a\n    \
                         %b = cos.f32 %a\n";
        assert_eq!(pairs(cos_first), [None, Some(2), None, None]);
    }

    #[test]
    fn no_pair_when_the_register_changes_or_a_call_or_trace_lies_between() {
        let rewritten =
            "    %a = add.f32 1.0, 2.0\n    %b = sin.f32 %a\n    %a = add.f32 %a, 1.0\n    \
                         %c = cos.f32 %a\n";
        assert_eq!(pairs(rewritten), [None; 4]);
        let into_itself = "    %a = add.f32 1.0, 2.0\n    %a = sin.f32 %a\n    %c = cos.f32 %a\n";
        assert_eq!(pairs(into_itself), [None; 3]);
        let two_sins = "    %a = add.f32 1.0, 2.0\n    %b = sin.f32 %a\n    %c = sin.f32 %a\n";
        assert_eq!(pairs(two_sins), [None; 3]);
        // One cos answers one sin: the second sin has none left.
        let sin_sin_cos =
            "    %a = add.f32 1.0, 2.0\n    %b = sin.f32 %a\n    %c = sin.f32 %a\n    \
                           %c = cos.f32 %a\n";
        assert_eq!(pairs(sin_sin_cos), [None, Some(3), None, None]);
        let traced =
            "    %a = add.f32 1.0, 2.0\n    %b = sin.f32 %a\n    %n = ld.var.node top\n    \
                      %o = vec.f32x3 0.0, 0.0, 0.0\n    %p = zero.P\n    \
                      trace.f32 %n, %o, %o, r, 0.0, 1.0, %p\n    %c = cos.f32 %a\n";
        assert_eq!(pairs(traced), [None; 7]);
    }
}
