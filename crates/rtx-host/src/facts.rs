//! The scene facts the passes and backends specialise to, computed from the context alone
//! so that an application built on the host API gets what a scene file gets.

use crate::context::{Binding, Context, GeometryKind, NodeKind, Object};
use rtx_core::{SceneFacts, VarBinding};
use rtx_ir::ScopeSet;

impl Context {
    /// What the scene uses, for specialisation: node and geometry kinds, the ray types with
    /// an any hit program, and where each declared variable is bound. Cheap enough to
    /// recompute per launch (one pass over the objects and the module's variables).
    pub fn facts(&self) -> SceneFacts {
        let mut any_hit_ray_types: Vec<u32> = self
            .materials
            .iter()
            .flat_map(|m| {
                m.programs
                    .iter()
                    .enumerate()
                    .filter(|(_, (_, ah))| ah.is_some())
                    .map(|(rt, _)| rt as u32)
            })
            .collect();
        any_hit_ray_types.sort();
        any_hit_ray_types.dedup();
        let m = self.module();
        let bindings = m
            .variables
            .iter()
            .filter_map(|v| self.var_binding(&v.name))
            .collect();
        SceneFacts {
            has_transforms: self
                .nodes
                .iter()
                .any(|n| matches!(n.kind, NodeKind::Transform { .. })),
            has_selectors: self
                .nodes
                .iter()
                .any(|n| matches!(n.kind, NodeKind::Selector { .. })),
            triangle_only: self
                .geometries
                .iter()
                .all(|g| matches!(g.kind, GeometryKind::Triangles(_))),
            any_hit_ray_types,
            bindings,
        }
    }

    /// Where `name` is bound: how many objects bind it, at which kinds of scope, by which
    /// programs, and its value when a single object binds a constant.
    fn var_binding(&self, name: &str) -> Option<VarBinding> {
        let sites = self.bindings_of(name);
        if sites.is_empty() {
            return None;
        }
        let value = match sites.as_slice() {
            [(_, Binding::Value(val))] => val.to_const(),
            _ => None,
        };
        let mut scopes = 0u8;
        let mut programs = Vec::new();
        for (o, _) in &sites {
            scopes |= match o {
                Object::Context => ScopeSet::CONTEXT,
                Object::Geometry(_) => ScopeSet::GEOMETRY,
                Object::Instance(_) => ScopeSet::INSTANCE,
                Object::Material(_) => ScopeSet::MATERIAL,
                Object::Node(_) => ScopeSet::NODE,
                Object::Program(p) => {
                    programs.push(self.module().program(*p).name.clone());
                    0
                }
            };
        }
        Some(VarBinding {
            name: name.to_string(),
            objects: sites.len(),
            value,
            scopes,
            programs,
        })
    }
}
