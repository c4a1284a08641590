//! What a host's traversal hands the programs of a `trace`: each candidate primitive of
//! programmable geometry, each hit it computed itself (built-in triangles), and the programs
//! of each material slot. The host (`rtx-host`) makes them; the interpreter consumes them.

use crate::{Scope, Transform, Value};
use rtx_ir::{AttrId, ProgId};

/// Programs of one material slot, for the ray type being traced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialBinding {
    /// The host's id of the material, for its variable scope.
    pub material: u32,
    pub closest_hit: Option<ProgId>,
    pub any_hit: Option<ProgId>,
}

/// A primitive the traversal found worth testing.
#[derive(Clone, Copy, Debug)]
pub struct Candidate<'a> {
    pub intersection: ProgId,
    pub primitive: u32,
    /// The geometry instance and geometry (the material is chosen by the report).
    pub scope: Scope,
    pub materials: &'a [MaterialBinding],
    /// The transform stack's product at this primitive, if any transform lies above it.
    pub transform: Option<Transform>,
}

/// A hit computed by the host's fixed-function code (a built-in triangle).
#[derive(Clone, Copy, Debug)]
pub struct FixedHit<'a> {
    pub t: f64,
    pub primitive: u32,
    pub scope: Scope,
    pub materials: &'a [MaterialBinding],
    pub transform: Option<Transform>,
    /// The material slot reported.
    pub material: u32,
    /// Attributes the hit writes (the others stay unset).
    pub attributes: &'a [(AttrId, Value)],
}
