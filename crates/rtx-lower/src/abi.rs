//! The interface between generated code and the host: each call it makes into Rust, and the
//! sites a compiled program records for the driver (trace suspensions, printf formats).

use rtx_ir::Type;

/// Every call generated code makes into Rust. All take `(env, code, mask, in, out)` and
/// return a lane mask (`compile.rs` declares each from `HostCall::ALL`, with the function
/// `host_fn` gives it, so a call cannot be declared without an implementation).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HostCall {
    LdBuf,
    StBuf,
    Throw,
    Atom,
    Tex,
    Trace,
    Potential,
    Report,
    Suspend,
    Math,
    Printf,
    /// Looks at the clock for the launch's time limit.
    Poll,
    /// `visit`: traverses a selector's child for the lane.
    Visit,
    /// `call`: runs a callable program for the lanes.
    Call,
    /// `call.indirect`: runs the callable each lane's program id names.
    CallIndirect,
    /// `buf.size`: a buffer's size per dimension.
    BufSize,
}

impl HostCall {
    pub const ALL: [HostCall; 16] = [
        HostCall::LdBuf,
        HostCall::StBuf,
        HostCall::Throw,
        HostCall::Atom,
        HostCall::Tex,
        HostCall::Trace,
        HostCall::Potential,
        HostCall::Report,
        HostCall::Suspend,
        HostCall::Math,
        HostCall::Printf,
        HostCall::Poll,
        HostCall::Visit,
        HostCall::Call,
        HostCall::CallIndirect,
        HostCall::BufSize,
    ];

    /// The symbol the JIT module links it by.
    pub fn symbol(self) -> &'static str {
        match self {
            HostCall::LdBuf => "rtx_ld_buf",
            HostCall::StBuf => "rtx_st_buf",
            HostCall::Throw => "rtx_throw",
            HostCall::Atom => "rtx_atom",
            HostCall::Tex => "rtx_tex",
            HostCall::Trace => "rtx_trace",
            HostCall::Potential => "rtx_potential",
            HostCall::Report => "rtx_report",
            HostCall::Suspend => "rtx_suspend",
            HostCall::Math => "rtx_math",
            HostCall::Printf => "rtx_printf",
            HostCall::Poll => "rtx_poll",
            HostCall::Visit => "rtx_visit",
            HostCall::Call => "rtx_call",
            HostCall::CallIndirect => "rtx_call_indirect",
            HostCall::BufSize => "rtx_buf_size",
        }
    }
}

/// A `trace`'s code (`HostCall::Trace`'s, and the low 16 bits of `HostCall::Suspend`'s):
/// the ray type, with this flag for an f64 ray. Its arguments are in scratch slabs from
/// the first: the node, then origin, direction, tmin and tmax, one word each for f32 and
/// two (low first) for f64.
pub const TRACE_F64: u32 = 0x8000;

/// A `trace` of a program compiled for the scheduler: where the lane resumes and where its
/// payload register lives in the frame.
#[derive(Clone, Copy, Debug)]
pub struct TraceSite {
    /// The block after the suspension (the target of the `bra` that follows it).
    pub resume: i32,
    /// Frame offset of the payload register's first component slab, and its slab count.
    pub payload_offset: u32,
    pub payload_words: u32,
}

/// A `printf`: its format and the types of its arguments, whose components the host call
/// receives in scratch slabs, one after another.
#[derive(Clone, Debug)]
pub struct PrintfSite {
    pub format: String,
    pub types: Vec<Type>,
}
