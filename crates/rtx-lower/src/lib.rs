//! What every backend decides the same way, with no code generator in it: how IR values
//! split into 32-bit components and where they live in a lane group's SoA frame and in the
//! packed continuation frame (`layout`), the calls generated code makes into the host and
//! the sites it records (`abi`), and the analyses a backend specialises with (`analysis`).
//! The Cranelift JIT builds on it; a SPIR-V backend is meant to share it.

pub mod abi;
pub mod analysis;
pub mod layout;

pub use abi::{HostCall, PrintfSite, TraceSite, TRACE_F64};
pub use analysis::{block_local_registers, constant_any_hit};
pub use layout::{
    components, const_words, field_span, layout, packed_offsets, scalar_words, value_words,
    var_read, var_slots, var_words, words_value, Layout, VarSlot, EXIT, LANES, SLAB,
};
