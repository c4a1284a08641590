//! Variable resolution (the paper's dynamic inheritance, section 3.5) and the check that
//! runs before a launch: every name a program reads resolves, in every place the program
//! can run, to a binding of the declared type.

use crate::context::*;
use crate::plan::Place;
use crate::HostError;
use rtx_core::value_has_type;
use rtx_core::Scope;
use rtx_ir::{Operand, ProgId, Type};
use std::collections::BTreeSet;

/// A name the module declares: variables, buffers and textures share one namespace, so they
/// share one slot numbering (variables first, then buffers, then textures).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Slot {
    Var(usize),
    Buffer(usize),
    Texture(usize),
}

/// Every object's bindings, indexed by slot, so that a lookup at run time is an index.
pub(crate) struct Tables {
    nvars: usize,
    nbufs: usize,
    context: Vec<Option<Binding>>,
    programs: Vec<Vec<Option<Binding>>>,
    geometries: Vec<Vec<Option<Binding>>>,
    instances: Vec<Vec<Option<Binding>>>,
    materials: Vec<Vec<Option<Binding>>>,
    nodes: Vec<Vec<Option<Binding>>>,
}

/// The objects searched for a program running with `scope`, first to last: the program,
/// then the geometry instance, then the material (hit programs) or else the geometry
/// (intersection and bounds), then the node (visit programs), then the context. Callables
/// run with their caller's scope, so they search what their caller searches.
pub(crate) fn chain(program: ProgId, scope: &Scope) -> Vec<Object> {
    let mut c = vec![Object::Program(program)];
    if let Some(i) = scope.geometry_instance {
        c.push(Object::Instance(InstanceHandle(i)));
    }
    match (scope.material, scope.geometry) {
        (Some(m), _) => c.push(Object::Material(MaterialHandle(m))),
        (None, Some(g)) => c.push(Object::Geometry(GeometryHandle(g))),
        _ => {}
    }
    if let Some(n) = scope.node {
        c.push(Object::Node(NodeHandle(n)));
    }
    c.push(Object::Context);
    c
}

impl Tables {
    pub(crate) fn new(ctx: &Context) -> Tables {
        let m = ctx.module();
        let names: Vec<&str> = m
            .variables
            .iter()
            .map(|v| v.name.as_str())
            .chain(m.buffers.iter().map(|b| b.name.as_str()))
            .chain(m.textures.iter().map(|t| t.name.as_str()))
            .collect();
        let table = |vars: &Vars| -> Vec<Option<Binding>> {
            names.iter().map(|n| vars.get(*n).cloned()).collect()
        };
        Tables {
            nvars: m.variables.len(),
            nbufs: m.buffers.len(),
            context: table(&ctx.vars),
            programs: ctx.program_vars.iter().map(table).collect(),
            geometries: ctx.geometries.iter().map(|o| table(&o.vars)).collect(),
            instances: ctx.instances.iter().map(|o| table(&o.vars)).collect(),
            materials: ctx.materials.iter().map(|o| table(&o.vars)).collect(),
            nodes: ctx.nodes.iter().map(|o| table(&o.vars)).collect(),
        }
    }

    fn index(&self, s: Slot) -> usize {
        match s {
            Slot::Var(i) => i,
            Slot::Buffer(i) => self.nvars + i,
            Slot::Texture(i) => self.nvars + self.nbufs + i,
        }
    }

    fn table(&self, o: Object) -> Option<&Vec<Option<Binding>>> {
        match o {
            Object::Context => Some(&self.context),
            Object::Program(p) => self.programs.get(p.index()),
            Object::Geometry(g) => self.geometries.get(g.index()),
            Object::Instance(i) => self.instances.get(i.index()),
            Object::Material(m) => self.materials.get(m.index()),
            Object::Node(n) => self.nodes.get(n.index()),
        }
    }

    /// The binding a program sees, and the object it came from.
    pub(crate) fn lookup(
        &self,
        program: ProgId,
        scope: &Scope,
        s: Slot,
    ) -> Option<(&Binding, Object)> {
        self.lookup_in(program, scope, s, rtx_ir::ScopeSet::ALL)
    }

    /// As `lookup`, searching only the objects whose kind is in `set` (`ld.scoped`).
    pub(crate) fn lookup_in(
        &self,
        program: ProgId,
        scope: &Scope,
        s: Slot,
        set: rtx_ir::ScopeSet,
    ) -> Option<(&Binding, Object)> {
        let i = self.index(s);
        chain(program, scope)
            .into_iter()
            .filter(|o| set.contains(scope_bit(*o)))
            .find_map(|o| {
                self.table(o)
                    .and_then(|t| t.get(i))
                    .and_then(|b| b.as_ref())
                    .map(|b| (b, o))
            })
    }
}

/// The `ScopeSet` bit of an object's kind.
pub(crate) fn scope_bit(o: Object) -> u8 {
    use rtx_ir::ScopeSet as S;
    match o {
        Object::Program(_) => S::PROGRAM,
        Object::Instance(_) => S::INSTANCE,
        Object::Material(_) => S::MATERIAL,
        Object::Geometry(_) => S::GEOMETRY,
        Object::Node(_) => S::NODE,
        Object::Context => S::CONTEXT,
    }
}

/// The names a program reads, each with the scopes its read searches (all of them, or
/// those an `ld.scoped` lists).
fn slots_of(ctx: &Context, p: ProgId) -> BTreeSet<(Slot, u8)> {
    let prog = ctx.module().program(p);
    let mut out = BTreeSet::new();
    for b in &prog.blocks {
        for inst in &b.insts {
            let set = match inst.args.get(1) {
                Some(Operand::Scopes(s)) => s.0,
                _ => 63,
            };
            for a in &inst.args {
                match a {
                    Operand::Var(v) => out.insert((Slot::Var(v.index()), set)),
                    Operand::Buffer(b) => out.insert((Slot::Buffer(b.index()), 63)),
                    Operand::Texture(t) => out.insert((Slot::Texture(t.index()), 63)),
                    _ => false,
                };
            }
        }
    }
    out
}

/// Checks every binding the programs at `places` will read. The error lists each problem
/// once, at most 20.
pub(crate) fn validate(ctx: &Context, tables: &Tables, places: &[Place]) -> Result<(), HostError> {
    let m = ctx.module();
    let mut problems: Vec<String> = Vec::new();
    let mut seen = BTreeSet::new();
    for &Place { program: p, scope } in places {
        {
            let prog = m.program(p);
            for (slot, set) in slots_of(ctx, p) {
                let (what, name, ty_text) = match slot {
                    Slot::Var(i) => (
                        "variable",
                        &m.variables[i].name,
                        m.type_name(m.variables[i].ty),
                    ),
                    Slot::Buffer(i) => ("buffer", &m.buffers[i].name, {
                        let b = &m.buffers[i];
                        format!("{}d buffer of {}", b.dims, m.type_name(b.elem))
                    }),
                    Slot::Texture(i) => ("texture", &m.textures[i].name, {
                        let t = &m.textures[i];
                        format!("{}d texture of {}", t.dims, m.type_name(t.elem))
                    }),
                };
                let set = rtx_ir::ScopeSet(set);
                let objects: Vec<Object> = chain(p, &scope)
                    .into_iter()
                    .filter(|o| set.contains(scope_bit(*o)))
                    .collect();
                let problem = match tables.lookup_in(p, &scope, slot, set) {
                    None => Some(format!(
                        "{} @{} reads {what} `{name}` ({ty_text}), which is not set; searched {}",
                        prog.kind.keyword(),
                        prog.name,
                        objects
                            .iter()
                            .map(|o| ctx.describe(*o))
                            .collect::<Vec<_>>()
                            .join(", ")
                    )),
                    Some((b, from)) => mismatch(ctx, slot, b).map(|why| {
                        format!(
                            "{} @{} reads {what} `{name}` ({ty_text}), but {} sets it to {why}",
                            prog.kind.keyword(),
                            prog.name,
                            ctx.describe(from)
                        )
                    }),
                };
                if let Some(pr) = problem {
                    if seen.insert(pr.clone()) {
                        problems.push(pr);
                    }
                }
            }
        }
    }
    // Built-in triangles write these attributes when the module declares them.
    for (name, ty) in [
        (
            "triangle_barycentrics",
            Type::Vector(rtx_ir::ScalarType::F32, 2),
        ),
        ("triangle_normal", Type::Vector(rtx_ir::ScalarType::F32, 3)),
        (
            "triangle_shading_normal",
            Type::Vector(rtx_ir::ScalarType::F32, 3),
        ),
        ("triangle_uv", Type::Vector(rtx_ir::ScalarType::F32, 2)),
    ] {
        if let Some(a) = m.find_attr(name) {
            let decl = &m.attributes[a.index()];
            if decl.ty != ty {
                problems.push(format!(
                    "attribute `{name}` is written by built-in triangles as {}, but the module declares it {}",
                    m.type_name(ty),
                    m.type_name(decl.ty)
                ));
            }
        }
    }
    if problems.is_empty() {
        return Ok(());
    }
    let n = problems.len();
    problems.truncate(20);
    let mut msg = problems.join("\n");
    if n > 20 {
        msg.push_str(&format!("\n... and {} more", n - 20));
    }
    Err(HostError::new(msg))
}

/// Why a binding does not fit its declaration, if it does not.
fn mismatch(ctx: &Context, slot: Slot, b: &Binding) -> Option<String> {
    let m = ctx.module();
    match (slot, b) {
        (Slot::Var(i), Binding::Value(v)) => {
            let decl = &m.variables[i];
            if !value_has_type(v, decl.ty, m) {
                return Some(format!(
                    "{}, which is not {}",
                    rtx_core::value::display(v),
                    m.type_name(decl.ty)
                ));
            }
            if let rtx_core::Value::Node(n) = v {
                if *n as usize >= ctx.nodes.len() {
                    return Some(format!("node {n}, which does not exist"));
                }
            }
            None
        }
        (Slot::Buffer(i), Binding::Buffer(h)) => {
            let decl = &m.buffers[i];
            let buf = &ctx.buffers[h.index()];
            if buf.elem != decl.elem || buf.dims != decl.dims {
                Some(format!(
                    "a {}d buffer of {}",
                    buf.dims,
                    m.type_name(buf.elem)
                ))
            } else {
                None
            }
        }
        (Slot::Texture(i), Binding::Texture(h)) => {
            let decl = &m.textures[i];
            let buf = &ctx.buffers[ctx.textures[h.index()].buffer.index()];
            if buf.elem != decl.elem || buf.dims != decl.dims {
                Some(format!(
                    "a {}d texture of {}",
                    buf.dims,
                    m.type_name(buf.elem)
                ))
            } else {
                None
            }
        }
        (_, Binding::Value(v)) => Some(format!("the value {}", rtx_core::value::display(v))),
        (_, Binding::Buffer(h)) => Some(format!("buffer {}", h.0)),
        (_, Binding::Texture(h)) => Some(format!("texture {}", h.0)),
    }
}
