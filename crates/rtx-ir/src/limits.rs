//! Limits on what a module may declare, checked by the verifier so that no size written in
//! the text is trusted further than this: a launch allocates per ray type and per byte of a
//! continuation frame, and a hostile header must be an error, not a 100 GB allocation.

/// Ray type indices are below this (`ray_type NAME = INDEX`). Hosts keep a table entry per
/// ray type and material; the JIT packs the index into 16 bits of a trace site.
pub const MAX_RAY_TYPES: u32 = 1024;

/// The largest continuation frame (`continuation N` in a program header), in bytes. The
/// scheduler stages a frame per lane and keeps one per activation on each lane's stack.
pub const MAX_CONTINUATION_BYTES: u32 = 1 << 16;

/// The most fields a struct may have, and the deepest struct nesting: values are copied
/// field by field, and printing, layout and flattening recurse through nested structs.
pub const MAX_STRUCT_FIELDS: usize = 4096;
pub const MAX_STRUCT_DEPTH: usize = 64;

/// The largest struct, in bytes of its packed layout (registers and payloads are zeroed
/// and copied whole; the JIT flattens one into 32-bit slabs).
pub const MAX_STRUCT_BYTES: u32 = 1 << 16;
