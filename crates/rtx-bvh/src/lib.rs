//! Traversal at the ground floor of rtx: what the host, both executors and `rtxc trace` run
//! every ray through, with no IR or executor dependency.
//!
//! - [`node`]: the 4-wide node (child boxes in SoA form), its conservative slab test, and the
//!   collapse of obvhs's binary BVH into it.
//! - [`triangle`]: the watertight ray-triangle test, in f32 and f64.
//! - [`tris`]: the triangle BVH, whose leaves are blocks of four triangles in SoA form, and
//!   the [`Candidates`] interface through which a traversal's hits are decided.
//! - [`kernel`]: the traversal loop of f32 rays, compiled per instruction set ([`Kernel`]),
//!   chosen once at run time; [`packet`]: packets of eight coherent rays over the same
//!   tree; [`resume`]: a single ray's traversal that stops at each candidate, for lane
//!   groups that decide candidates together; [`kernel64`]: f64 rays (four box or triangle
//!   tests at a time with AVX2), and [`packet64`]: packets of eight coherent f64 rays.

pub mod kernel;
pub mod kernel64;
pub mod node;
pub mod packet;
pub mod packet64;
pub mod resume;
pub mod stack;
pub mod triangle;
pub mod tris;

pub use kernel::{Kernel, KERNEL_VAR};
pub use kernel64::Ray64;
pub use node::{collapse, Node, Node4, Node8, EMPTY_SLOT, GAMMA3};
pub use packet::{PacketCandidates, PACKET};
pub use resume::RayWalk;
pub use stack::Stack;
pub use triangle::{TriangleHit, TriangleTest};
pub use tris::{AcceptAll, Candidates, Ray32, TriBlock4, TriBvh, Verdict, EMPTY_LANE};
