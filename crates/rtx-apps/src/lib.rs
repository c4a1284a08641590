//! Applications built on the engine, each through the host API as a user's would be:
//! [`ao`], the paper's Table 1 ambient occlusion workload (the IR programs of
//! `examples/ao.rtx` and a hand-written Rust renderer of the same rays); [`query`], the
//! built-in ray program behind `rtxc trace`; and [`rays`], the `../shared/peers` conventions
//! for cameras, ray files and answer dumps; [`collision`], the paper's collision detection
//! and line of sight, built in code with no scene file; and [`photons`], photon mapping with
//! an atomically appended photon map and a gather launch.

pub mod accuracy;
pub mod ao;
pub mod collision;
pub mod photons;
pub mod query;
pub mod rays;

/// A launch of a context's entry point over a grid, by whatever executor the caller chose:
/// how the applications here run on the JIT or the interpreter without depending on either.
pub type Launcher<'l> =
    dyn FnMut(&mut rtx_host::Context, usize, &[u32]) -> Result<(), rtx_host::HostError> + 'l;
