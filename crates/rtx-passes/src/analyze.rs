//! `analyze`: facts the backends use, recorded as notes (it changes nothing).
//!
//! - each buffer's use: read-only, write-only or read-write by what the programs do (which
//!   may be narrower than its declared access), or unused;
//! - each attribute: the programs that write it and the hit programs that read it;
//! - each ray type: the programs that take its payload;
//! - with a scene: the traversal variant it needs (whether any hit programs exist per ray
//!   type, whether all geometry is built-in triangles, whether there are transforms and
//!   selectors).
//!
//! Whether every variable resolves with one type in every place a program runs is checked
//! against the scene itself by `rtx-host` (`Context::validate`, which `rtxc opt --scene`
//! runs): the check needs the node graph, not just these facts.

use crate::Options;
use rtx_ir::{Module, Opcode, Operand};

pub fn analyze(m: &mut Module, o: &Options, notes: &mut Vec<String>) -> bool {
    let Ok(info) = rtx_ir::verify(m) else {
        return false;
    };
    for (b, (r, w)) in m.buffers.iter().zip(&info.buffer_use) {
        let class = match (r, w) {
            (true, true) => "read-write",
            (true, false) => "read-only",
            (false, true) => "write-only",
            (false, false) => "unused",
        };
        notes.push(format!(
            "analyze: buffer `{}` is {class} (declared {})",
            b.name,
            b.access.keyword()
        ));
    }
    for (ai, a) in m.attributes.iter().enumerate() {
        let mut writers = Vec::new();
        let mut readers = Vec::new();
        for p in &m.programs {
            for i in p.blocks.iter().flat_map(|b| &b.insts) {
                let names_it = matches!(i.args.first(), Some(Operand::Attr(x)) if x.index() == ai);
                if names_it && i.opcode == Opcode::StAttr && !writers.contains(&p.name) {
                    writers.push(p.name.clone());
                }
                if names_it && i.opcode == Opcode::LdAttr && !readers.contains(&p.name) {
                    readers.push(p.name.clone());
                }
            }
        }
        let builtin = matches!(
            a.name.as_str(),
            "triangle_barycentrics" | "triangle_normal" | "triangle_shading_normal" | "triangle_uv"
        );
        let list = |v: &[String]| {
            if v.is_empty() {
                "nothing".to_string()
            } else {
                v.iter()
                    .map(|n| format!("@{n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        };
        let written = match (writers.is_empty(), builtin) {
            (true, true) => "built-in triangles".to_string(),
            (false, true) => format!("{} and built-in triangles", list(&writers)),
            _ => list(&writers),
        };
        notes.push(format!(
            "analyze: attribute `{}` ({}) written by {written}, read by {}",
            a.name,
            m.type_name(a.ty),
            list(&readers)
        ));
    }
    for rt in &m.ray_types {
        let users: Vec<String> = m
            .programs
            .iter()
            .filter(|p| p.payload == Some(rt.payload))
            .map(|p| format!("@{} ({})", p.name, p.kind.keyword()))
            .collect();
        notes.push(format!(
            "analyze: ray type `{}` ({}) carries {}, taken by {}",
            rt.name,
            rt.index,
            m.structs[rt.payload.index()].name,
            if users.is_empty() {
                "no program".to_string()
            } else {
                users.join(", ")
            }
        ));
    }
    if let Some(s) = &o.scene {
        for rt in &m.ray_types {
            let any = s.any_hit_ray_types.contains(&rt.index);
            notes.push(format!(
                "analyze: traversal for ray type `{}`: {}",
                rt.name,
                if any {
                    "calls any hit programs"
                } else {
                    "no material has an any hit program for it: traversal never calls one"
                }
            ));
        }
        notes.push(format!(
            "analyze: traversal variant: {}, {}, {}",
            if s.triangle_only {
                "triangle-only (no intersection programs)"
            } else {
                "programmable geometry present"
            },
            if s.has_transforms {
                "transform stack needed"
            } else {
                "no transforms"
            },
            if s.has_selectors {
                "selectors present"
            } else {
                "no selectors"
            }
        ));
    }
    false
}
