//! The host API: what a Rust program uses the way an OptiX 2010 program uses its host API
//! (paper sections 3.2, 3.3, 3.5, 4 and 5).
//!
//! A [`Context`] owns a verified IR module, the entry points (ray generation plus exception
//! program), a miss program per ray type, typed variables on every object, buffers, texture
//! samplers, the node graph (Group, GeometryGroup, Transform, Selector over
//! GeometryInstances of Geometry and Materials) and its acceleration structures.
//! [`Context::launch_on`] specialises the programs with the domain passes, plans the launch
//! and checks every binding against the programs' declarations, builds what is dirty, and
//! runs a range of the launch grid on an [`Executor`]: the reference interpreter
//! (`rtx_interp::Interp`, which also gives `Context` a plain `launch`) or the JIT
//! (`rtx_jit::Jit`). The traversal, triangle test, variable resolution and launch plan here
//! serve both; values, rays, transforms and the intersection protocol come from `rtx-core`.
//! This crate depends on no executor.
//!
//! # Embedding the engine
//!
//! An application builds its scene in code: the programs (IR text, parsed and verified
//! once), a mesh, an instance with a material, a GeometryGroup with an acceleration
//! structure, variables and buffers on the context. A launch runs the ray generation
//! program over a grid on an executor; the results are in the buffers. Here, an
//! orthographic camera looks down -z at a square of two triangles covering the lower left
//! quarter of a 4 x 4 image, and each pixel records the distance it hit at, or infinity:
//!
//! ```
//! use rtx_host::{BuildQuality, Context, Object, Scalar, TriangleMesh, Value};
//! use rtx_ir::{ScalarType, Type};
//!
//! const PROGRAMS: &str = "
//! struct Hit { t: f32 }
//! ray_type primary = 0, Hit
//! variable top: node
//! variable height: f32
//! buffer depth: f32, 2d, write
//!
//! raygen @camera {
//!     reg %idx: u32x2
//!     reg %i: u32
//!     reg %x: f32
//!     reg %y: f32
//!     reg %z: f32
//!     reg %o: f32x3
//!     reg %top: node
//!     reg %h: Hit
//!     reg %t: f32
//! entry:
//!     %idx = sreg.u32x2 launch_index
//!     %i = extract.u32x2 %idx, 0
//!     %x = cvt.f32.u32 %i
//!     %x = add.f32 %x, 0.5
//!     %i = extract.u32x2 %idx, 1
//!     %y = cvt.f32.u32 %i
//!     %y = add.f32 %y, 0.5
//!     %z = ld.var.f32 height
//!     %o = vec.f32x3 %x, %y, %z
//!     %top = ld.var.node top
//!     %h = zero.Hit
//!     trace.f32 %top, %o, <0.0, 0.0, -1.0>, primary, 0.0, inf, %h
//!     %t = getfield.Hit %h, t
//!     st.buf.f32 depth, %idx, %t
//!     ret
//! }
//!
//! closest_hit @record payload Hit {
//!     reg %t: f32
//! entry:
//!     %t = sreg.f32 hit_t
//!     st.payload.f32 t, %t
//!     ret
//! }
//!
//! miss @nothing payload Hit {
//! entry:
//!     st.payload.f32 t, inf
//!     ret
//! }
//! ";
//!
//! # fn main() -> Result<(), rtx_host::HostError> {
//! let module = rtx_reader::parse_and_verify(PROGRAMS).expect("the programs are valid");
//! let mut ctx = Context::new(module);
//! let camera = ctx.program("camera")?;
//! ctx.add_entry(camera, None)?;
//! ctx.set_miss(0, Some(ctx.program("nothing")?))?;
//! let material = ctx.create_material("plain");
//! ctx.set_closest_hit(material, 0, Some(ctx.program("record")?))?;
//!
//! // A square from (0, 0) to (2, 2) in the plane z = 0.
//! let square = TriangleMesh {
//!     vertices: vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 2.0, 0.0], [0.0, 2.0, 0.0]],
//!     indices: vec![[0, 1, 2], [0, 2, 3]],
//!     ..TriangleMesh::default()
//! };
//! let geometry = ctx.create_triangles("square", square)?;
//! let instance = ctx.create_instance("square", geometry, vec![material])?;
//! let accel = ctx.create_acceleration(BuildQuality::Sah);
//! let root = ctx.create_geometry_group("scene", vec![instance], accel)?;
//!
//! let depth = ctx.create_buffer(Type::Scalar(ScalarType::F32), &[4, 4])?;
//! ctx.set(Object::Context, "top", root)?;
//! ctx.set(Object::Context, "depth", depth)?;
//! ctx.set(Object::Context, "height", Value::S(Scalar::F32(3.0)))?;
//!
//! // The JIT (`rtx_interp::Launch::launch` runs the same launch on the interpreter).
//! rtx_jit::launch(&mut ctx, 0, &[4, 4]).expect("the launch runs");
//!
//! let t: Vec<f32> = ctx
//!     .buffer(depth)
//!     .map()
//!     .chunks_exact(4)
//!     .map(|w| f32::from_le_bytes([w[0], w[1], w[2], w[3]]))
//!     .collect();
//! for y in 0..4 {
//!     for x in 0..4 {
//!         let want = if x < 2 && y < 2 { 3.0 } else { f32::INFINITY };
//!         assert_eq!(t[y * 4 + x], want, "pixel ({x}, {y})");
//!     }
//! }
//!
//! // The same structure answers fixed-function queries directly.
//! ctx.build()?;
//! let ray = rtx_host::Ray {
//!     origin: [1.0, 1.0, 3.0],
//!     direction: [0.0, 0.0, -1.0],
//!     tmin: 0.0,
//!     tmax: f64::INFINITY,
//!     ray_type: 0,
//!     precision: ScalarType::F32,
//! };
//! let hit = ctx.query(root, &ray, false)?.expect("the ray meets the square");
//! assert_eq!(hit.t, 3.0);
//! # Ok(())
//! # }
//! ```

pub mod accel;
pub mod buffer;
mod context;
pub mod device;
mod executor;
mod facts;
mod graph_packet;
mod launch;
mod lockstep;
mod plan;
mod scope;
mod specialise;
mod tiles;
mod traverse;
pub mod triangle;

pub use accel::{BuildQuality, BuildStats};
pub use buffer::{Buffer, Filter, TextureSampler, Wrap};
pub use context::*;
pub use executor::{linear_index, Executor, LaunchRange, LaunchRanges, ReportedBox, RunCounts};
pub use launch::{
    launch_grid, LaunchConfig, LaunchStats, PacketQueries, Precision, PrintSink, Queries,
    RayPrecision, RoundQueries, MAX_DEPTH, MAX_LAUNCH_INDICES,
};
pub use lockstep::RoundHooks;
pub use plan::{LaunchPlan, Place};
pub use rtx_bvh::{Kernel, TriangleTest, PACKET};
pub use rtx_core::{Flow, Ray, Scalar, SceneFacts, Scope, Transform, Value, VarBinding};
pub use specialise::{PassConfig, Passes, Specialisation};
pub use tiles::TileCursor;
pub use traverse::{
    triangle_attributes, triangle_normal, AnyHit, ProgrammableCandidate, QueryHit, QueryHooks,
    QueryState, Reported, SelectorCandidate, TriangleAttributes, VisitChild, Visitor, WalkCx,
};

/// An error from the host API or a launch. The message names the objects involved.
#[derive(Clone, Debug, PartialEq)]
pub struct HostError {
    pub message: String,
}

impl HostError {
    pub fn new(message: impl Into<String>) -> HostError {
        HostError {
            message: message.into(),
        }
    }
}

impl std::fmt::Display for HostError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for HostError {}
