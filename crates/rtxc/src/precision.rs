//! The precision options every launching command shares (`rtx_host::Precision`).

use rtx_host::{Context, RayPrecision, TriangleTest};

#[derive(clap::Args, Clone, Debug, Default)]
pub struct PrecisionArgs {
    /// `f32`: each ray in the precision its `trace` names; `f64`: every ray traced in f64
    /// (transform, boxes and triangle test). Default: the scene file's `[launch]
    /// precision`, else f32.
    #[arg(long, value_parser = ["f32", "f64"])]
    pub precision: Option<String>,
    /// The triangle test of f32 rays: `watertight` (Woop, Benthin and Wald; no ray through
    /// a shared edge or vertex leaks or hits twice) or `fast` (Möller-Trumbore). Default:
    /// the scene file's `[launch] triangle`, else watertight.
    #[arg(long, value_parser = ["watertight", "fast"])]
    pub triangle: Option<String>,
}

impl PrecisionArgs {
    /// Sets what was given on the context (the names are checked by clap).
    pub fn apply(&self, ctx: &mut Context) {
        if let Some(p) = self.precision.as_deref().and_then(RayPrecision::from_name) {
            ctx.config.precision.rays = p;
        }
        if let Some(t) = self.triangle.as_deref().and_then(TriangleTest::from_name) {
            ctx.config.precision.triangles = t;
        }
    }
}
