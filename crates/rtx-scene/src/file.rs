//! The shape of a scene file (`docs/scene-format.md`), as serde reads it: unknown keys,
//! missing keys and wrong TOML types are reported by the toml crate with the line, the
//! column and the key. What the values mean is `scene.rs`'s business.

use serde::Deserialize;
use std::collections::BTreeMap;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SceneFile {
    /// The IR module, relative to the scene file.
    pub(crate) programs: String,
    pub(crate) ray_types: Option<u32>,
    #[serde(default)]
    pub(crate) entry: Vec<EntryDef>,
    /// Ray type (name or index) to miss program.
    #[serde(default)]
    pub(crate) miss: BTreeMap<String, String>,
    #[serde(default)]
    pub(crate) variables: toml::Table,
    pub(crate) camera: Option<CameraDef>,
    pub(crate) output: Option<OutputDef>,
    pub(crate) launch: Option<LaunchDef>,
    #[serde(default)]
    pub(crate) buffers: BTreeMap<String, BufferDef>,
    #[serde(default)]
    pub(crate) textures: BTreeMap<String, TextureDef>,
    #[serde(default)]
    pub(crate) meshes: BTreeMap<String, MeshDef>,
    #[serde(default)]
    pub(crate) geometry: BTreeMap<String, GeometryDef>,
    #[serde(default)]
    pub(crate) materials: BTreeMap<String, MaterialDef>,
    #[serde(default)]
    pub(crate) instances: BTreeMap<String, InstanceDef>,
    #[serde(default)]
    pub(crate) accelerations: BTreeMap<String, AccelDef>,
    #[serde(default)]
    pub(crate) nodes: BTreeMap<String, NodeDef>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct EntryDef {
    pub(crate) raygen: String,
    pub(crate) exception: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct CameraDef {
    /// A `camera.json` (eye, look_at, up, fov_y_deg), relative to the scene file.
    pub(crate) file: Option<String>,
    pub(crate) eye: Option<[f64; 3]>,
    pub(crate) look_at: Option<[f64; 3]>,
    pub(crate) up: Option<[f64; 3]>,
    pub(crate) fov_y_deg: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct OutputDef {
    pub(crate) buffer: String,
    pub(crate) size: Option<[u32; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct LaunchDef {
    pub(crate) fuel: Option<u64>,
    pub(crate) max_depth: Option<u32>,
    /// Seconds a launch may run before it stops with an error.
    pub(crate) time_limit: Option<f64>,
    /// `f32` (each ray as its `trace` names it) or `f64` (every ray in f64).
    pub(crate) precision: Option<String>,
    /// The triangle test of f32 rays: `watertight` or `fast`.
    pub(crate) triangle: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct BufferDef {
    #[serde(rename = "type")]
    pub(crate) ty: Option<String>,
    /// Element counts per dimension, or "launch" for the launch size.
    pub(crate) size: Option<toml::Value>,
    /// Elements in order (x fastest).
    pub(crate) data: Option<Vec<toml::Value>>,
    /// Fill from a mesh: with `field` = "positions" (f32x3) or "indices" (u32x3).
    pub(crate) mesh: Option<String>,
    pub(crate) field: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct TextureDef {
    pub(crate) buffer: String,
    pub(crate) filter: Option<String>,
    /// One mode for all dimensions, or one per dimension.
    pub(crate) wrap: Option<toml::Value>,
    pub(crate) normalized: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct MeshDef {
    pub(crate) file: Option<String>,
    pub(crate) vertices: Option<Vec<[f32; 3]>>,
    pub(crate) indices: Option<Vec<[u32; 3]>>,
    /// Per-vertex normals and texture coordinates of an inline mesh.
    pub(crate) normals: Option<Vec<[f32; 3]>>,
    pub(crate) uvs: Option<Vec<[f32; 2]>>,
    /// Keep the OBJ file's materials: each triangle in its `.mtl` material's slot, for
    /// instances with `mtl`.
    #[serde(default)]
    pub(crate) mtl: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct GeometryDef {
    /// Built-in triangles from this mesh.
    pub(crate) triangles: Option<String>,
    /// Programmable: a primitive count, or the name of a mesh whose triangle count it is.
    pub(crate) primitives: Option<toml::Value>,
    pub(crate) bounds: Option<String>,
    pub(crate) intersection: Option<String>,
    #[serde(default)]
    pub(crate) variables: toml::Table,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct MaterialDef {
    #[serde(default)]
    pub(crate) closest_hit: BTreeMap<String, String>,
    #[serde(default)]
    pub(crate) any_hit: BTreeMap<String, String>,
    #[serde(default)]
    pub(crate) variables: toml::Table,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct InstanceDef {
    pub(crate) geometry: String,
    #[serde(default)]
    pub(crate) materials: Vec<String>,
    /// A material of [materials] to copy once per OBJ material of the geometry's mesh
    /// (which needs `mtl = true`), instead of `materials` (see `mtl.rs`).
    pub(crate) mtl: Option<String>,
    /// The ray types that see this instance (all when absent).
    pub(crate) ray_types: Option<Vec<String>>,
    #[serde(default)]
    pub(crate) variables: toml::Table,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct AccelDef {
    pub(crate) quality: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct NodeDef {
    #[serde(rename = "type")]
    pub(crate) kind: String,
    #[serde(default)]
    pub(crate) children: Vec<String>,
    pub(crate) child: Option<String>,
    /// A shared acceleration object from [accelerations].
    pub(crate) accel: Option<String>,
    /// Or the build quality of a structure of this node's own.
    pub(crate) quality: Option<String>,
    pub(crate) matrix: Option<[[f64; 4]; 3]>,
    pub(crate) translate: Option<[f64; 3]>,
    pub(crate) scale: Option<toml::Value>,
    /// (axis x, y, z, angle in degrees).
    pub(crate) rotate: Option<[f64; 4]>,
    pub(crate) visit: Option<String>,
    pub(crate) ray_types: Option<Vec<String>>,
    #[serde(default)]
    pub(crate) variables: toml::Table,
}
