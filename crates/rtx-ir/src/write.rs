//! The printer: writes a module in its canonical text form, which the reader parses back
//! to an equal module (`parse(print(m)) == m`).

use crate::constant::write_const;
use crate::module::*;
use std::fmt::Write;

/// The canonical text of a module.
pub fn print_module(m: &Module) -> String {
    let mut out = String::new();
    for (i, s) in m.structs.iter().enumerate() {
        leading(&mut out, m, Anchor::Struct(i as u32), "");
        writeln!(out, "struct {} {{", s.name).unwrap();
        for f in &s.fields {
            writeln!(out, "    {}: {},", f.name, m.type_name(f.ty)).unwrap();
        }
        out.push_str("}\n\n");
    }
    let mut decls = false;
    for (i, r) in m.ray_types.iter().enumerate() {
        leading(&mut out, m, Anchor::RayType(i as u32), "");
        let payload = m.type_name(crate::types::Type::Struct(r.payload));
        write!(out, "ray_type {} = {}, {}", r.name, r.index, payload).unwrap();
        trailing(&mut out, m, Anchor::RayType(i as u32));
        out.push('\n');
        decls = true;
    }
    for (i, v) in m.variables.iter().enumerate() {
        leading(&mut out, m, Anchor::Var(i as u32), "");
        write!(out, "variable {}: {}", v.name, m.type_name(v.ty)).unwrap();
        trailing(&mut out, m, Anchor::Var(i as u32));
        out.push('\n');
        decls = true;
    }
    for (i, b) in m.buffers.iter().enumerate() {
        leading(&mut out, m, Anchor::Buffer(i as u32), "");
        let (name, ty) = (&b.name, m.type_name(b.elem));
        write!(
            out,
            "buffer {name}: {ty}, {}d, {}",
            b.dims,
            b.access.keyword()
        )
        .unwrap();
        trailing(&mut out, m, Anchor::Buffer(i as u32));
        out.push('\n');
        decls = true;
    }
    for (i, t) in m.textures.iter().enumerate() {
        leading(&mut out, m, Anchor::Texture(i as u32), "");
        write!(
            out,
            "texture {}: {}, {}d",
            t.name,
            m.type_name(t.elem),
            t.dims
        )
        .unwrap();
        trailing(&mut out, m, Anchor::Texture(i as u32));
        out.push('\n');
        decls = true;
    }
    for (i, a) in m.attributes.iter().enumerate() {
        leading(&mut out, m, Anchor::Attr(i as u32), "");
        write!(out, "attribute {}: {}", a.name, m.type_name(a.ty)).unwrap();
        trailing(&mut out, m, Anchor::Attr(i as u32));
        out.push('\n');
        decls = true;
    }
    if decls {
        out.push('\n');
    }
    for (i, p) in m.programs.iter().enumerate() {
        if i > 0 {
            out.push('\n');
        }
        leading(&mut out, m, Anchor::Program(i as u32), "");
        write_program(&mut out, m, i, p);
    }
    if m.comments.leading.contains_key(&Anchor::ModuleEnd) {
        out.push('\n');
        leading(&mut out, m, Anchor::ModuleEnd, "");
    }
    out
}

fn leading(out: &mut String, m: &Module, a: Anchor, indent: &str) {
    if let Some(lines) = m.comments.leading.get(&a) {
        for l in lines {
            writeln!(out, "{indent};{l}").unwrap();
        }
    }
}

fn trailing(out: &mut String, m: &Module, a: Anchor) {
    if let Some(t) = m.comments.trailing.get(&a) {
        write!(out, " ;{t}").unwrap();
    }
}

/// Writes the header line of a program, e.g. `closest_hit @diffuse payload Payload`.
pub fn write_program_header(out: &mut String, m: &Module, p: &Program) {
    write!(out, "{} @{}", p.kind.keyword(), p.name).unwrap();
    if p.kind == ProgramKind::Callable || !p.params.is_empty() {
        out.push('(');
        for (i, r) in p.params.iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            let d = &p.regs[r.index()];
            write!(out, "%{}: {}", d.name, m.type_name(d.ty)).unwrap();
        }
        out.push(')');
    }
    if let Some(ret) = p.ret {
        write!(out, " -> {}", m.type_name(ret)).unwrap();
    }
    if let Some(s) = p.payload {
        write!(
            out,
            " payload {}",
            m.type_name(crate::types::Type::Struct(s))
        )
        .unwrap();
    }
    if let Some(n) = p.continuation {
        write!(out, " continuation {n}").unwrap();
    }
}

/// Writes program `pi` of `m` (its index selects its comments).
pub fn write_program(out: &mut String, m: &Module, pi: usize, p: &Program) {
    let pi = pi as u32;
    write_program_header(out, m, p);
    out.push_str(" {");
    trailing(out, m, Anchor::Program(pi));
    out.push('\n');
    for (i, r) in p.regs.iter().enumerate() {
        if p.params.iter().any(|x| x.index() == i) {
            continue;
        }
        leading(out, m, Anchor::Reg(pi, i as u32), "    ");
        write!(out, "    reg %{}: {}", r.name, m.type_name(r.ty)).unwrap();
        trailing(out, m, Anchor::Reg(pi, i as u32));
        out.push('\n');
    }
    for (bi, b) in p.blocks.iter().enumerate() {
        let bi = bi as u32;
        leading(out, m, Anchor::Block(pi, bi), "");
        write!(out, "{}:", b.name).unwrap();
        trailing(out, m, Anchor::Block(pi, bi));
        out.push('\n');
        for (ii, inst) in b.insts.iter().enumerate() {
            let a = Anchor::Inst(pi, bi, ii as u32);
            leading(out, m, a, "    ");
            out.push_str("    ");
            write_inst(out, m, p, inst);
            trailing(out, m, a);
            out.push('\n');
        }
    }
    leading(out, m, Anchor::ProgramEnd(pi), "    ");
    out.push_str("}\n");
}

/// Writes one instruction without indentation or newline.
pub fn write_inst(out: &mut String, m: &Module, p: &Program, inst: &Inst) {
    if let Some(d) = inst.dst {
        write!(out, "%{} = ", reg_name(p, d)).unwrap();
    }
    out.push_str(inst.opcode.keyword());
    if let Some(t) = inst.ty {
        write!(out, ".{}", m.type_name(t)).unwrap();
    }
    if let Some(t) = inst.src_ty {
        write!(out, ".{}", m.type_name(t)).unwrap();
    }
    for (i, a) in inst.args.iter().enumerate() {
        out.push_str(if i == 0 { " " } else { ", " });
        write_operand(out, m, p, inst, a);
    }
}

fn reg_name(p: &Program, r: crate::entities::Reg) -> &str {
    p.regs
        .get(r.index())
        .map_or("<bad reg>", |d| d.name.as_str())
}

fn write_operand(out: &mut String, m: &Module, p: &Program, inst: &Inst, a: &Operand) {
    fn named<T>(v: &[T], i: usize, name: impl Fn(&T) -> &str) -> &str {
        v.get(i).map_or("<bad>", name)
    }
    match a {
        Operand::Reg(r) => write!(out, "%{}", reg_name(p, *r)).unwrap(),
        Operand::Imm(c) => write_const(out, c),
        Operand::Block(b) => out.push_str(named(&p.blocks, b.index(), |b| &b.name)),
        Operand::Var(v) => out.push_str(named(&m.variables, v.index(), |d| &d.name)),
        Operand::Buffer(v) => out.push_str(named(&m.buffers, v.index(), |d| &d.name)),
        Operand::Texture(v) => out.push_str(named(&m.textures, v.index(), |d| &d.name)),
        Operand::Attr(v) => out.push_str(named(&m.attributes, v.index(), |d| &d.name)),
        Operand::RayType(v) => out.push_str(named(&m.ray_types, v.index(), |d| &d.name)),
        Operand::Field(f) => {
            let name = crate::typing::field_struct(inst, p)
                .and_then(|s| m.structs.get(s.index()))
                .and_then(|s| s.fields.get(*f as usize))
                .map_or("<bad field>", |f| f.name.as_str());
            out.push_str(name)
        }
        Operand::Semantic(s) => out.push_str(s.name()),
        Operand::Xform(x) => out.push_str(x.name()),
        Operand::Swizzle(s) => {
            for l in s.lanes() {
                out.push(['x', 'y', 'z', 'w'][*l as usize & 3]);
            }
        }
        Operand::Lane(l) => write!(out, "{l}").unwrap(),
        Operand::Slot(s) => write!(out, "{s}").unwrap(),
        Operand::Scopes(s) => out.push_str(&s.name()),
        Operand::Str(s) => write_string(out, s),
        Operand::Callee(c) => {
            write!(out, "@{}", named(&m.programs, c.index(), |d| &d.name)).unwrap()
        }
    }
}

/// Writes a string literal with `\"`, `\\`, `\n`, `\t` and `\u{..}` escapes.
pub fn write_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            c if c.is_control() => write!(out, "\\u{{{:x}}}", c as u32).unwrap(),
            c => out.push(c),
        }
    }
    out.push('"');
}
