//! The reader's name indexes (see [`Names`]).

use rtx_ir::Module;
use std::collections::HashMap;

/// Hash indexes of the names declared so far, so that resolving a name costs the same in
/// a module of 10 declarations and of 10^6 (a linear search per use made parsing
/// quadratic). The first declaration of a name wins, as `Module::find_*` would find it.
#[derive(Default)]
pub(crate) struct Names {
    pub structs: HashMap<String, u32>,
    /// Sweep 0's struct for each struct name token, by its byte offset.
    pub struct_at: HashMap<u32, u32>,
    module: HashMap<(NameKind, String), u32>,
    /// The current program's registers and blocks.
    pub regs: HashMap<String, u32>,
    pub blocks: HashMap<String, u32>,
}

#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum NameKind {
    Var,
    Buffer,
    Texture,
    Attr,
    RayType,
    Program,
}

impl Names {
    /// Indexes the module-level declarations of sweep 1.
    pub fn index_declarations(&mut self, m: &Module) {
        let kinds: [(NameKind, Vec<&str>); 6] = [
            (
                NameKind::Var,
                m.variables.iter().map(|d| d.name.as_str()).collect(),
            ),
            (
                NameKind::Buffer,
                m.buffers.iter().map(|d| d.name.as_str()).collect(),
            ),
            (
                NameKind::Texture,
                m.textures.iter().map(|d| d.name.as_str()).collect(),
            ),
            (
                NameKind::Attr,
                m.attributes.iter().map(|d| d.name.as_str()).collect(),
            ),
            (
                NameKind::RayType,
                m.ray_types.iter().map(|d| d.name.as_str()).collect(),
            ),
            (
                NameKind::Program,
                m.programs.iter().map(|d| d.name.as_str()).collect(),
            ),
        ];
        for (kind, names) in kinds {
            for (i, n) in names.into_iter().enumerate() {
                self.module.entry((kind, n.to_string())).or_insert(i as u32);
            }
        }
    }
    pub fn find(&self, kind: NameKind, name: &str) -> Option<u32> {
        // A tuple key needs an owned String; the index is built once, looked up often.
        self.module.get(&(kind, name.to_string())).copied()
    }
}
