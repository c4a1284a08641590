//! The limits every executor applies, and the messages they stop with.

use rtx_ir::opcodes::exception_codes as codes;

/// The largest recursion limit (`Config::max_depth`, `trace` and `call` nesting) an
/// interpreter accepts: the interpreter recurses natively, and [`STACK_BYTES`] holds this
/// many levels in a debug build.
pub const MAX_DEPTH: u32 = 256;

/// The stack a thread running the interpreter (or the JIT's recursive traces) needs for
/// [`MAX_DEPTH`] nested levels in a debug build.
pub const STACK_BYTES: usize = 64 << 20;

/// The message of a launch stopped by its time limit, the same from every executor.
pub fn time_limit_message(limit: std::time::Duration, program: &str) -> String {
    format!(
        "time limit of {} s exceeded while @{program} was running (a runaway loop? raise it with --time-limit)",
        limit.as_secs_f64()
    )
}

/// A time limit of `seconds`, if that is a positive, finite number of seconds: the one
/// reading of `--time-limit`, `[launch] time_limit` and `; config: time_limit=`.
pub fn time_limit_from_secs(seconds: f64) -> Option<std::time::Duration> {
    std::time::Duration::try_from_secs_f64(seconds)
        .ok()
        .filter(|d| !d.is_zero())
}

/// How often (in instructions, or in the JIT's block steps) an executor looks at the clock
/// for `Config::time_limit`: a power of two, so that the check is a mask of the fuel count.
pub const TIME_CHECK_INTERVAL: u64 = 1 << 12;

/// The low bits of the fuel count that are all zero every [`TIME_CHECK_INTERVAL`] steps.
pub const TIME_CHECK_MASK: u64 = TIME_CHECK_INTERVAL - 1;

pub fn exception_name(code: u32) -> String {
    match code {
        codes::STACK_OVERFLOW => "STACK_OVERFLOW".into(),
        codes::BUFFER_INDEX_OUT_OF_RANGE => "BUFFER_INDEX_OUT_OF_RANGE".into(),
        codes::INVALID_USER_CODE => "INVALID_USER_CODE".into(),
        codes::MATERIAL_INDEX_OUT_OF_RANGE => "MATERIAL_INDEX_OUT_OF_RANGE".into(),
        codes::INVALID_PROGRAM_ID => "INVALID_PROGRAM_ID".into(),
        c if c >= codes::USER_EXCEPTION_BASE => format!("USER({c})"),
        c => format!("{c}"),
    }
}
