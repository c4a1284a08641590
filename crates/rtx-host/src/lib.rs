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

pub mod accel;
pub mod buffer;
mod context;
mod executor;
mod facts;
mod launch;
mod lockstep;
mod plan;
mod scope;
mod specialise;
mod traverse;
pub mod triangle;

pub use accel::{BuildQuality, BuildStats};
pub use buffer::{Buffer, Filter, TextureSampler, Wrap};
pub use context::*;
pub use executor::{linear_index, Executor, LaunchRange, ReportedBox, RunCounts};
pub use launch::{
    launch_grid, LaunchConfig, LaunchStats, PacketQueries, PrintSink, Queries, RoundQueries,
    MAX_DEPTH, MAX_LAUNCH_INDICES,
};
pub use lockstep::RoundHooks;
pub use plan::{LaunchPlan, Place};
pub use rtx_bvh::{Kernel, PACKET};
pub use rtx_core::{Flow, Ray, Scalar, SceneFacts, Scope, Transform, Value, VarBinding};
pub use specialise::{PassConfig, Passes, Specialisation};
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
