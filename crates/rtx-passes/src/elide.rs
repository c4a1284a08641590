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

/// Attributes no hit program reads are never computed: their `st.attr` goes (and then, by
/// dce, whatever only fed it).
pub fn elide_attributes(m: &mut Module, _: &Options, notes: &mut Vec<String>) -> bool {
    let mut read = vec![false; m.attributes.len()];
    for p in &m.programs {
        for b in &p.blocks {
            for i in &b.insts {
                if i.opcode == Opcode::LdAttr {
                    if let Some(rtx_ir::Operand::Attr(a)) = i.args.first() {
                        read[a.index()] = true;
                    }
                }
            }
        }
    }
    let mut changed = false;
    for p in &mut m.programs {
        let mut n = 0;
        for b in &mut p.blocks {
            let before = b.insts.len();
            b.insts.retain(|i| {
                !(i.opcode == Opcode::StAttr
                    && matches!(i.args.first(), Some(rtx_ir::Operand::Attr(a)) if !read[a.index()]))
            });
            n += before - b.insts.len();
        }
        if n > 0 {
            notes.push(format!(
                "elide-attributes: @{}: {n} st.attr of attributes no program reads removed",
                p.name
            ));
            changed = true;
        }
    }
    changed
}

/// Variables the scene binds in exactly one object, and that the user asked to fold, become
/// constants: `ld.var` turns into `mov` of the value. Folding means a change of the value
/// needs a recompile, which is why it is opt-in.
pub fn fold_variables(m: &mut Module, o: &Options, notes: &mut Vec<String>) -> bool {
    if o.fold_vars.is_empty() {
        return false;
    }
    let Some(scene) = &o.scene else {
        notes.push("fold-variables: no scene given: nothing folded".into());
        return false;
    };
    let all = o.fold_vars.iter().any(|v| v == "*");
    let mut fold: Vec<(rtx_ir::VarId, rtx_ir::Const)> = Vec::new();
    for (i, decl) in m.variables.iter().enumerate() {
        if !all && !o.fold_vars.contains(&decl.name) {
            continue;
        }
        match scene.bindings.iter().find(|b| b.name == decl.name) {
            Some(VarBinding {
                objects: 1,
                value: Some(c),
                ..
            }) => fold.push((rtx_ir::VarId::new(i), c.clone())),
            Some(VarBinding {
                objects: 1,
                value: None,
                ..
            }) => notes.push(format!(
                "fold-variables: `{}` kept: its value has no constant form",
                decl.name
            )),
            Some(b) => notes.push(format!(
                "fold-variables: `{}` kept: the scene binds it in {} objects",
                decl.name, b.objects
            )),
            None => notes.push(format!(
                "fold-variables: `{}` kept: the scene does not bind it",
                decl.name
            )),
        }
    }
    let mut changed = false;
    for p in &mut m.programs {
        let mut n = 0;
        for b in &mut p.blocks {
            for inst in &mut b.insts {
                if !matches!(inst.opcode, Opcode::LdVar | Opcode::LdScoped) {
                    continue;
                }
                let Some(rtx_ir::Operand::Var(v)) = inst.args.first() else {
                    continue;
                };
                if let Some((_, c)) = fold.iter().find(|(f, _)| f == v) {
                    inst.opcode = Opcode::Mov;
                    inst.args = vec![rtx_ir::Operand::Imm(c.clone())];
                    n += 1;
                }
            }
        }
        if n > 0 {
            notes.push(format!(
                "fold-variables: @{}: {n} ld.var folded to constants",
                p.name
            ));
            changed = true;
        }
    }
    changed
}

use crate::VarBinding;

/// The scene-specialised form of variable access (the paper's "shader variable object
/// model"): each `ld.var` becomes `ld.scoped` listing only the scopes that can bind the
/// variable for this program in this scene, so the run-time search skips objects that never
/// hold it (a variable bound only on the context becomes a single table lookup).
pub fn resolve_variables(m: &mut Module, o: &Options, notes: &mut Vec<String>) -> bool {
    use rtx_ir::{ProgramKind as K, ScopeSet as S};
    let Some(scene) = &o.scene else {
        notes
            .push("resolve-variables: no scene given: variables keep the full scope search".into());
        return false;
    };
    let mut changed = false;
    for p in &mut m.programs {
        let searched = match p.kind {
            K::RayGen | K::Miss | K::Exception => S::PROGRAM | S::CONTEXT,
            K::ClosestHit | K::AnyHit => S::PROGRAM | S::INSTANCE | S::MATERIAL | S::CONTEXT,
            K::Intersection | K::Bounds => S::PROGRAM | S::INSTANCE | S::GEOMETRY | S::CONTEXT,
            K::Visit => S::PROGRAM | S::NODE | S::CONTEXT,
            // A callable searches its caller's scopes, whichever they are.
            K::Callable => 63,
        };
        let (mut n, mut direct) = (0, 0);
        for b in &mut p.blocks {
            for inst in &mut b.insts {
                if inst.opcode != Opcode::LdVar {
                    continue;
                }
                let Some(rtx_ir::Operand::Var(v)) = inst.args.first().cloned() else {
                    continue;
                };
                let name = &m.variables[v.index()].name;
                let Some(bind) = scene.bindings.iter().find(|b| &b.name == name) else {
                    continue;
                };
                let on_program = if bind.programs.contains(&p.name) {
                    S::PROGRAM
                } else {
                    0
                };
                let set = searched & (bind.scopes | on_program);
                if set == 0 {
                    // Nothing this program can see binds it: the launch check reports that.
                    continue;
                }
                if set == S::CONTEXT {
                    direct += 1;
                }
                inst.opcode = Opcode::LdScoped;
                inst.args = vec![rtx_ir::Operand::Var(v), rtx_ir::Operand::Scopes(S(set))];
                n += 1;
            }
        }
        if n > 0 {
            notes.push(format!(
                "resolve-variables: @{}: {n} ld.var specialised to the scopes that bind them ({direct} to the context alone)",
                p.name
            ));
            changed = true;
        }
    }
    changed
}

/// With exceptions disabled for the launch the exception programs never run (an exception
/// ends its launch index quietly): their bodies shrink to `ret`, so nothing is compiled for
/// them. The exceptions themselves (`throw`, out-of-range accesses) still end the index.
pub fn elide_exceptions(m: &mut Module, o: &Options, notes: &mut Vec<String>) -> bool {
    if o.exceptions {
        notes.push("elide-exceptions: exceptions are enabled: exception programs kept".into());
        return false;
    }
    let mut changed = false;
    for p in &mut m.programs {
        if p.kind != rtx_ir::ProgramKind::Exception {
            continue;
        }
        let trivial = p.blocks.len() == 1 && p.blocks[0].insts.len() == 1 && p.regs.is_empty();
        if trivial {
            continue;
        }
        let span = p.span;
        p.regs.clear();
        p.blocks = vec![rtx_ir::BlockData {
            name: "entry".into(),
            insts: vec![Inst {
                opcode: Opcode::Ret,
                ty: None,
                src_ty: None,
                dst: None,
                args: vec![],
                span,
            }],
            span,
        }];
        notes.push(format!(
            "elide-exceptions: @{}: body removed (exceptions are disabled for the launch)",
            p.name
        ));
        changed = true;
    }
    changed
}
