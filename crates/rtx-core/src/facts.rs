//! What specialisation may assume about a scene. The host computes it
//! (`rtx_host::Context::facts`), the passes and the backends read it: one summary, so an
//! application built on the host API is specialised exactly as a scene file is.

/// What the passes may assume about the scene the programs will run in.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneFacts {
    /// Some Transform node exists in the node graph.
    pub has_transforms: bool,
    /// Every variable name the scene binds, with how many objects bind it.
    pub bindings: Vec<VarBinding>,
    /// Ray type indices for which some material has an any hit program.
    pub any_hit_ray_types: Vec<u32>,
    /// All geometry is built-in triangles.
    pub triangle_only: bool,
    /// Some Selector node exists.
    pub has_selectors: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct VarBinding {
    pub name: String,
    /// How many objects (context, programs, geometry, instances, materials, nodes) bind it.
    pub objects: usize,
    /// The value when it has a constant form (scalars and vectors) and only one object
    /// binds it.
    pub value: Option<rtx_ir::Const>,
    /// The kinds of object other than programs that bind it, as `ScopeSet` bits.
    pub scopes: u8,
    /// The programs that bind it.
    pub programs: Vec<String>,
}

impl SceneFacts {
    /// Where `name` is bound, if the scene binds it anywhere.
    pub fn binding(&self, name: &str) -> Option<&VarBinding> {
        self.bindings.iter().find(|b| b.name == name)
    }
}
