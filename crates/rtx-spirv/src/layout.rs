//! The interface between the emitted shader and the runner: descriptor bindings, the
//! launch parameter block and the per-index status records. One copy, read by the emitter
//! when it writes the shader and by the runner when it fills and reads the buffers.

/// Binding 0: the launch parameters, u32 words at the offsets below.
pub const BINDING_PARAMS: u32 = 0;
/// Binding 1: the variable blocks of the launch's places, one after another
/// (`rtx_lower::var_slots` gives the layout of each), `block_words` words apiece.
pub const BINDING_VARS: u32 = 1;
/// Binding 2: one [`STATUS_WORDS`]-word record per index of the launch range.
pub const BINDING_STATUS: u32 = 2;
/// Bindings from 3: the module's buffers in declaration order, as packed u32 words.
pub const BINDING_FIRST_BUFFER: u32 = 3;

/// Parameter words: the launch grid (3), the range's offset (3) and size (3).
pub const P_GRID: u32 = 0;
pub const P_OFFSET: u32 = 3;
pub const P_SIZE: u32 = 6;
/// Which program the dispatch runs: [`MODE_RAYGEN`] or [`MODE_EXCEPTION`].
pub const P_MODE: u32 = 9;
/// Block steps each launch index may take (the launch's fuel, saturated to u32).
pub const P_FUEL: u32 = 10;
/// Indices in the range.
pub const P_COUNT: u32 = 11;
/// Invocations per row of the dispatch (a dispatch is at most 65,535 groups wide).
pub const P_ROW: u32 = 12;
/// From here, four words per module buffer: its size per dimension, then one unused.
pub const P_BUFFERS: u32 = 16;

pub const MODE_RAYGEN: u32 = 0;
pub const MODE_EXCEPTION: u32 = 1;

/// A status record: the state, the exception code and its three detail words.
pub const STATUS_WORDS: u32 = 5;
/// The index ran to its end.
pub const STATE_DONE: u32 = 0;
/// The index raised an exception (code and detail follow).
pub const STATE_EXCEPTION: u32 = 1;
/// The index ran out of fuel.
pub const STATE_OUT_OF_FUEL: u32 = 2;

/// Invocations per workgroup (`LocalSize`).
pub const WORKGROUP: u32 = 64;

/// The number of parameter words for a module with `buffers` buffers.
pub fn param_words(buffers: usize) -> usize {
    (P_BUFFERS as usize) + 4 * buffers
}

/// The bindings of a shader, for `rtxc` to print: what the runner fills each with.
pub fn describe(s: &crate::Shader) -> String {
    let mut parts = vec![
        format!("{BINDING_PARAMS} parameters"),
        format!(
            "{BINDING_VARS} variable blocks ({} words each)",
            s.block_words
        ),
        format!("{BINDING_STATUS} status records ({STATUS_WORDS} words per index)"),
    ];
    for (i, name) in s.buffers.iter().enumerate() {
        parts.push(format!(
            "{} buffer `{name}`",
            BINDING_FIRST_BUFFER + i as u32
        ));
    }
    parts.join(", ")
}
