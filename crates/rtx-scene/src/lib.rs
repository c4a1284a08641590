//! Scenes for `rtxc` and for tests: TOML scene files that build a whole
//! [`rtx_host::Context`] ([`scene`]), meshes from OBJ and PLY ([`mesh`]) with their OBJ
//! materials ([`mtl`]), and EXR and PNG output ([`image`]). The format is documented in `docs/scene-format.md`.

pub mod image;
pub mod mesh;
pub mod mtl;
pub mod scene;

pub use scene::{load, load_with, read_camera, Camera, RenderOptions, Rendered, Scene};
