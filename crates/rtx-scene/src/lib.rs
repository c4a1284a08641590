//! Scenes for `rtxc` and for tests: TOML scene files that build a whole
//! [`rtx_host::Context`] ([`scene`]), meshes from OBJ and PLY ([`mesh`]) with their OBJ
//! materials ([`mtl`]), EXR and PNG output ([`image`]), and renders split into shards
//! ([`shard`]) whose part files merge back bit for bit ([`part`]). The format is documented in `docs/scene-format.md`.

mod camera;
mod file;
pub mod image;
pub mod mesh;
pub mod mtl;
pub mod part;
mod render;
pub mod scene;
pub mod shard;

pub use camera::{read_camera, Camera};
pub use render::{RenderOptions, Rendered};
pub use scene::{load, load_with, Scene};
