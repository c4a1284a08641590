//! The launch plan: which programs can run for an entry and where, each place with the
//! objects its reads search, and the scene's bindings indexed by slot. The host computes it
//! once per launch and checks it; every executor reads it, so "which program runs where"
//! and "which binding a read finds" are decided here and nowhere else.

use crate::context::*;
use crate::scope::{validate, Slot, Tables};
use crate::HostError;
use rtx_core::{SceneFacts, Scope};
use rtx_ir::{BufferId, Operand, ProgId, ScopeSet, TextureId, VarId};
use std::collections::HashSet;

/// A program and the objects active when it runs there (which decide its variables).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Place {
    pub program: ProgId,
    pub scope: Scope,
}

/// What a launch runs: see the module comment.
pub struct LaunchPlan {
    /// Every place a program can run, each once: the entry's ray generation program first,
    /// then its exception program, the miss programs, for every geometry instance that a
    /// GeometryGroup holds its bounds and intersection programs (programmable geometry) and
    /// its materials' hit programs, each selector's visit program, and every callable
    /// reachable by `call` at its caller's place (for `call.indirect`, every callable of the
    /// prototype's signature).
    pub places: Vec<Place>,
    /// The facts the passes specialise to.
    pub facts: SceneFacts,
    pub(crate) tables: Tables,
}

impl LaunchPlan {
    /// The bindings alone, unchecked and with no places: what [`Context::build`] reads when
    /// no launch planned it.
    pub(crate) fn unchecked(ctx: &Context) -> LaunchPlan {
        LaunchPlan {
            places: Vec::new(),
            facts: ctx.facts(),
            tables: Tables::new(ctx),
        }
    }

    /// Each program of the plan once, in the order of its first place.
    pub fn programs(&self) -> Vec<ProgId> {
        let mut seen = HashSet::new();
        self.places
            .iter()
            .map(|p| p.program)
            .filter(|p| seen.insert(*p))
            .collect()
    }

    /// The binding a read of `var` at `place` finds, searching the scopes in `set` (all of
    /// them for `ld.var`), and the object it came from.
    pub fn variable(&self, place: &Place, var: VarId, set: ScopeSet) -> Option<(&Binding, Object)> {
        self.tables
            .lookup_in(place.program, &place.scope, Slot::Var(var.index()), set)
    }

    /// The buffer a program at `place` reads as `buf`.
    pub fn buffer(&self, place: &Place, buf: BufferId) -> Option<BufferHandle> {
        match self
            .tables
            .lookup(place.program, &place.scope, Slot::Buffer(buf.index()))
        {
            Some((Binding::Buffer(h), _)) => Some(*h),
            _ => None,
        }
    }

    /// The texture sampler a program at `place` reads as `tex`.
    pub fn texture(&self, place: &Place, tex: TextureId) -> Option<TextureHandle> {
        match self
            .tables
            .lookup(place.program, &place.scope, Slot::Texture(tex.index()))
        {
            Some((Binding::Texture(h), _)) => Some(*h),
            _ => None,
        }
    }
}

impl Context {
    /// The plan for a launch of entry `entry` (every entry when `None`), with every read its
    /// programs make checked against the bindings: a launch fails here, before any program
    /// runs, when a variable is missing or of the wrong type.
    pub fn plan(&self, entry: Option<usize>) -> Result<LaunchPlan, HostError> {
        if let Some(e) = entry {
            if e >= self.entries.len() {
                return Err(HostError::new(format!(
                    "entry point {e} does not exist ({} entries)",
                    self.entries.len()
                )));
            }
        }
        let tables = Tables::new(self);
        let places = places(self, entry);
        validate(self, &tables, &places)?;
        Ok(LaunchPlan {
            places,
            facts: self.facts(),
            tables,
        })
    }
}

/// The callables `p` may call: those a `call` names, and for a `call.indirect` every
/// callable of its prototype's signature.
fn callees(ctx: &Context, p: ProgId) -> Vec<ProgId> {
    let m = ctx.module();
    let mut out = Vec::new();
    for i in m.program(p).blocks.iter().flat_map(|b| &b.insts) {
        for a in &i.args {
            if let Operand::Callee(c) = a {
                if i.opcode == rtx_ir::Opcode::CallIndirect {
                    out.extend(m.indirect_targets(*c));
                } else {
                    out.push(*c);
                }
            }
        }
    }
    out
}

/// See [`LaunchPlan::places`].
fn places(ctx: &Context, entry: Option<usize>) -> Vec<Place> {
    let mut sites = Vec::new();
    let mut at = |program: ProgId, scope: Scope| sites.push(Place { program, scope });
    let entries: Vec<&Entry> = match entry {
        Some(e) => ctx.entries.get(e).into_iter().collect(),
        None => ctx.entries.iter().collect(),
    };
    for e in entries {
        at(e.raygen, Scope::default());
        if let Some(x) = e.exception {
            at(x, Scope::default());
        }
    }
    for p in ctx.miss.iter().flatten() {
        at(*p, Scope::default());
    }
    let mut used: Vec<u32> = ctx
        .nodes
        .iter()
        .flat_map(|n| match &n.kind {
            NodeKind::GeometryGroup { children, .. } => children.clone(),
            _ => Vec::new(),
        })
        .map(|i| i.0)
        .collect();
    used.sort();
    used.dedup();
    for &i in &used {
        let inst = &ctx.instances[i as usize];
        let g = inst.geometry;
        let scope = Scope::intersection(i, g.0);
        if let GeometryKind::Programmable {
            bounds,
            intersection,
            ..
        } = ctx.geometries[g.index()].kind
        {
            at(bounds, scope);
            at(intersection, scope);
        }
        for m in &inst.materials {
            for (ch, ah) in &ctx.materials[m.index()].programs {
                let s = Scope::hit(i, g.0, m.0);
                for p in [ch, ah].into_iter().flatten() {
                    at(*p, s);
                }
            }
        }
    }
    for (n, node) in ctx.nodes.iter().enumerate() {
        if let NodeKind::Selector { visit, .. } = node.kind {
            at(visit, Scope::visit(n as u32));
        }
    }
    // Each place once, then the callables each reaches, at the caller's scope.
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    let mut stack: Vec<Place> = sites.into_iter().rev().collect();
    while let Some(pl) = stack.pop() {
        if !seen.insert(pl) {
            continue;
        }
        out.push(pl);
        let mut called: Vec<Place> = callees(ctx, pl.program)
            .into_iter()
            .map(|program| Place { program, ..pl })
            .collect();
        called.reverse();
        stack.extend(called);
    }
    out
}
