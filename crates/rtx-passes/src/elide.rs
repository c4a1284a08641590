//! Feature elision: a compiled scene pays only for what it uses (paper section 6.3).

use crate::Options;
use rtx_ir::{Inst, Module, Opcode};

/// With no Transform node in the scene, every `xform` is the identity: it becomes `mov`, so
/// the transform stack is never read (and a backend need not keep one).
pub fn elide_transforms(m: &mut Module, o: &Options, notes: &mut Vec<String>) -> bool {
    let Some(scene) = &o.scene else {
        notes.push("elide-transforms: no scene given: transforms kept".into());
        return false;
    };
    if scene.has_transforms {
        notes.push("elide-transforms: the scene has Transform nodes: transforms kept".into());
        return false;
    }
    let mut changed = false;
    for p in &mut m.programs {
        let mut n = 0;
        for b in &mut p.blocks {
            for inst in &mut b.insts {
                if inst.opcode == Opcode::Xform {
                    *inst = Inst {
                        opcode: Opcode::Mov,
                        ty: inst.ty,
                        src_ty: None,
                        dst: inst.dst,
                        args: vec![inst.args[1].clone()],
                        span: inst.span,
                    };
                    n += 1;
                }
            }
        }
        if n > 0 {
            notes.push(format!(
                "elide-transforms: @{}: {n} xform become copies (no Transform node in the scene)",
                p.name
            ));
            changed = true;
        }
    }
    changed
}

/// With printing disabled for the launch, `printf` is removed (its arguments may then die).
pub fn elide_printf(m: &mut Module, o: &Options, notes: &mut Vec<String>) -> bool {
    if o.printf {
        notes.push("elide-printf: printing is enabled: printf kept".into());
        return false;
    }
    let mut changed = false;
    for p in &mut m.programs {
        let mut n = 0;
        for b in &mut p.blocks {
            let before = b.insts.len();
            b.insts.retain(|i| i.opcode != Opcode::Printf);
            n += before - b.insts.len();
        }
        if n > 0 {
            notes.push(format!(
                "elide-printf: @{}: {n} printf removed (printing disabled)",
                p.name
            ));
            changed = true;
        }
    }
    changed
}
