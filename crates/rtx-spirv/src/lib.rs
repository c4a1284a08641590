//! The SPIR-V backend: a launch's programs as one Vulkan compute shader (`emit`), and an
//! executor that runs it through `ash` on whatever Vulkan device is present (`runner`,
//! `exec`): Mesa's lavapipe on a CPU-only machine, a GPU's driver elsewhere.
//!
//! It compiles ray generation and exception programs with the IR's arithmetic, control
//! flow, variables, buffers and atomics; `trace`, hit programs, callables, textures and
//! `printf` are not compiled yet, and a launch that needs them fails with a message naming
//! the construct (never a silent fallback to another executor).

mod arith;
mod buffer;
mod call;
mod control;
mod emit;
mod entry;
mod exec;
mod hit;
mod inst;
pub mod layout;
mod print;
mod program;
mod runner;
mod trace;
mod tri_hit;
mod triangle;
mod words;

pub use emit::{emit, emit_bounds, EmitError, EmitOptions, Shader};
pub use exec::Spirv;
pub use runner::{Device, VulkanError};

/// The text form of a SPIR-V module (`rtxc compile --emit spvasm`), rspirv's disassembly.
pub fn disassemble(words: &[u32]) -> Result<String, EmitError> {
    use rspirv::binary::Disassemble;
    let module = rspirv::dr::load_words(words)
        .map_err(|e| EmitError(format!("the module does not parse: {e}")))?;
    Ok(module.disassemble())
}

/// The shader for entry `entry` of a context as it stands (after its passes).
pub fn emit_entry(ctx: &rtx_host::Context, entry: usize) -> Result<Shader, EmitError> {
    let Some(e) = ctx.entries().get(entry) else {
        return Err(EmitError(format!("the context has no entry {entry}")));
    };
    emit(ctx.verified(), e.raygen, e.exception, &EmitOptions::of(ctx))
}
