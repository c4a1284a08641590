//! The Cranelift JIT (paper section 7 on CPUs): each program compiled to one function over a
//! lane group of [`LANES`] rays with a virtual program counter per lane (see [`codegen`]),
//! run as an [`rtx_host::Executor`] ([`Jit`]) over a launch range in parallel.
//!
//! What it compiles it runs bit-identically to the interpreter (the differential tests
//! check that); what it does not yet compile is a [`JitError`] naming the instruction.
//! Out-of-range buffer accesses stop their lane with BUFFER_INDEX_OUT_OF_RANGE, and the
//! entry's compiled exception program then runs for that launch index.
//!
//! This file holds the types the roles share (the `Env` the generated code receives, the
//! per-call host context, the per-launch trace context, a compiled program); the roles are
//! `compile` (one program), `cache` (across launches), `bind` (the plan's places bound),
//! `hostcalls` (what generated code calls), `trace` (recursive `trace` and the intersection
//! protocol per lane), `sched` (the state scheduler) and `launch` (the executor).

// Lane-group code indexes several per-half tables at once: index loops are clearer.
#![allow(clippy::needless_range_loop)]

mod bind;
mod cache;
mod calls;
pub mod codegen;
mod compile;
mod hooks;
mod hostcalls;
mod launch;
mod records;
mod sched;
mod slabs;
mod trace;

use bind::*;
use cache::*;
pub use cache::{Cache, CompileEvent};
use calls::*;
use compile::*;
pub use compile::{compile, compile_listing, compile_with};
use hooks::*;
use hostcalls::*;
pub use launch::{launch, launch_opts, launch_with, supports, supports_with, Jit};
use slabs::*;
use trace::*;

pub use codegen::LANES;
use codegen::{Imports, Layout, EXIT};
use cranelift_codegen::ir::{types, AbiParam, UserFuncName};
use cranelift_codegen::settings::{self, Configurable};
use cranelift_frontend::FunctionBuilderContext;
use cranelift_jit::{JITBuilder, JITModule};
use cranelift_module::{default_libcall_names, Linkage, Module as _};
use rayon::prelude::*;
use rtx_host::{
    Binding, Buffer, Context, Executor, HostError, LaunchPlan, LaunchRange, LaunchRanges,
    LaunchStats, Place, RunCounts, Value,
};
use rtx_ir::{BufferId, ProgId, ProgramKind, ScalarType, TextureId, Type, Verified};
pub use sched::{SchedStats, Schedule};
use std::sync::Mutex;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, PartialEq)]
pub struct JitError(pub String);

impl std::fmt::Display for JitError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl From<HostError> for JitError {
    fn from(e: HostError) -> JitError {
        JitError(e.message)
    }
}

/// The bit of `lane` in a lane mask (bit i = lane i).
fn bit(lane: usize) -> u32 {
    1 << lane
}

/// Whether `lane` is set in `mask`.
fn lane_in(mask: u32, lane: usize) -> bool {
    mask & bit(lane) != 0
}

/// The mask of lanes 0 to `n - 1` (all of them past `LANES`).
fn first_lanes(n: u64) -> u32 {
    ((1u64 << n.min(LANES as u64)) - 1) as u32
}

/// Starts the lanes of `mask` at the entry block of a fresh frame laid out by `layout`; the
/// others exit at once.
fn start_lanes(base: *mut u8, layout: &Layout, mask: u32) {
    for lane in 0..LANES {
        let pc = if lane_in(mask, lane) { 0 } else { EXIT };
        // SAFETY: the caller's frame has `layout`'s size, so its PC slab lies inside.
        unsafe { *(base.add(layout.pcs as usize + 4 * lane) as *mut i32) = pc };
    }
}

/// The environment of one lane group's call; `codegen::env` takes its field offsets.
#[repr(C)]
pub(crate) struct Env {
    launch_index: *const u32,
    launch_dim: [u32; 4],
    vars: *const u8,
    fuel: u64,
    status: u32,
    /// `trace` nesting: 0 in ray generation.
    depth: u32,
    host: *mut HostCx<'static>,
    /// Hit and miss programs: the ray (8 slabs: origin, direction, tmin, tmax).
    ray: *const u32,
    hit_t: *const u32,
    /// The same in f64 words, for programs that read them (`slabs::RaySlabs`).
    ray64: *const u32,
    hit_t64: *const u32,
    prim: *const u32,
    /// The attribute slabs (see `Compiled::attr_slabs`).
    attrs: *mut u32,
    /// The caller's payload register slabs.
    payload: *mut u8,
    ray_type: u32,
    _pad: u32,
    /// Any hit programs: per lane 0 accept, 1 ignore, 2 terminate.
    decision: *mut u32,
    /// Intersection programs: the candidates' protocol state.
    isect: *mut IsectCx,
    /// Each lane's transform for `xform` (see `xform_slabs`).
    xforms: *const u32,
    /// The continuation frame staging area: one slab per byte of the frame.
    cont: *mut u32,
    /// Scheduled mode: where suspended lanes leave their trace requests.
    suspended: *mut sched::Suspended,
    /// The lane group's counters (shared by every call it makes, so no atomics).
    counts: *mut CallCounts,
    /// Exception programs: the code and the three detail words (4 slabs).
    exception: *const u32,
    /// Visit programs: what `visit` calls (see `trace::VisitCx`).
    visit: *mut VisitCx<'static>,
    /// Callables: where `ret.T` leaves each lane's value (one slab per component).
    ret: *mut u32,
    /// The program's buffers as compiled loads read them (`BufView`, one per buffer), or
    /// null: then every load goes through the host.
    views: *const BufView,
}

/// A buffer as a compiled `ld.buf` or `st.buf` reaches it without a host call: the
/// contents and the size of a one- or two-dimensional buffer with 32-bit words only that the launch
/// maps for its whole run, for reading (declared `read` everywhere, so nothing writes it) or
/// for writing (declared `write` everywhere, so nothing reads it: [`WriteView`]). Any other
/// buffer has `len` 0, which sends every access to the host (`host_ld_buf`, `host_st_buf`),
/// as does a group with a lane whose index is out of range.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub(crate) struct BufView {
    pub(crate) ptr: *const u8,
    /// Elements along the first dimension (`width * height` never exceeds the mapped
    /// contents).
    pub(crate) width: u32,
    /// Bytes per element.
    pub(crate) stride: u32,
    /// Elements along the second dimension (1 for a one-dimensional buffer).
    pub(crate) height: u32,
    _pad: u32,
}

// Compiled code reads a view at these offsets (`codegen::host`, `Gen::direct`).
const _: () = assert!(std::mem::size_of::<BufView>() == 24);

/// The contents of a buffer that every binding of a launch declares `write` (so nothing
/// reads it during the launch) and no texture samples, with 32-bit words only: a write
/// guard held for the launch keeps them, and stores go in as relaxed atomic words (the
/// lanes of different threads may write the same element), with no lock per lane group.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WriteView {
    pub(crate) ptr: *mut u8,
    pub(crate) len: usize,
}

// SAFETY: as for `BufView`: the guard outlives the launch, and every access through the
// view is an atomic word store.
unsafe impl Send for WriteView {}
unsafe impl Sync for WriteView {}

impl BufView {
    pub(crate) const NONE: BufView = BufView {
        ptr: std::ptr::null(),
        width: 0,
        stride: 0,
        height: 0,
        _pad: 0,
    };

    /// The view of `width x height` elements of `stride` bytes at `ptr`. A launch refuses a
    /// buffer whose dimensions are not its declaration's, so an index has as many
    /// components as the view has dimensions.
    pub(crate) fn new(ptr: *const u8, [width, height]: [u32; 2], stride: u32) -> BufView {
        BufView {
            ptr,
            width,
            stride,
            height,
            _pad: 0,
        }
    }
}

// SAFETY: a view only reads contents that a read guard keeps mapped and unwritten for the
// launch that made it (`launch::launch_opts`), on whatever thread runs a lane group.
unsafe impl Send for BufView {}
unsafe impl Sync for BufView {}

impl Env {
    /// An environment for `launch_index` slabs in a launch of `dim` with `fuel`; every other
    /// field empty, for the caller to fill in what its program reads.
    fn new(launch_index: *const u32, dim: [u32; 3], fuel: u64) -> Env {
        Env {
            launch_index,
            launch_dim: [dim[0], dim[1], dim[2], 0],
            vars: std::ptr::null(),
            fuel,
            status: 0,
            depth: 0,
            host: std::ptr::null_mut(),
            ray: std::ptr::null(),
            hit_t: std::ptr::null(),
            ray64: std::ptr::null(),
            hit_t64: std::ptr::null(),
            prim: std::ptr::null(),
            attrs: std::ptr::null_mut(),
            payload: std::ptr::null_mut(),
            ray_type: 0,
            _pad: 0,
            decision: std::ptr::null_mut(),
            isect: std::ptr::null_mut(),
            xforms: std::ptr::null(),
            cont: std::ptr::null_mut(),
            suspended: std::ptr::null_mut(),
            counts: std::ptr::null_mut(),
            exception: std::ptr::null(),
            visit: std::ptr::null_mut(),
            ret: std::ptr::null_mut(),
            views: std::ptr::null(),
        }
    }
}

impl<'a> HostCx<'a> {
    /// The host context of a program running with `bound`'s bindings.
    fn new(
        printfs: &'a [codegen::PrintfSite],
        bound: &'a Bound<'a>,
        trace: Option<&'a TraceCx<'a>>,
        scope: rtx_core::Scope,
    ) -> HostCx<'a> {
        HostCx {
            printfs,
            buffers: &bound.buffers,
            read: &bound.read,
            written: &bound.written,
            textures: &bound.textures,
            packed: &bound.packed,
            faults: [None; LANES],
            trace,
            scope,
        }
    }

    /// The host context of a scheduled lane's traversal: it binds nothing and runs no
    /// callable; the programs traversal calls get their own.
    fn traversal(tc: &'a TraceCx<'a>) -> HostCx<'a> {
        HostCx {
            printfs: &[],
            buffers: &[],
            read: &[],
            written: &[],
            textures: &[],
            packed: &[],
            faults: [None; LANES],
            trace: Some(tc),
            scope: rtx_core::Scope::default(),
        }
    }
}

/// Rays traced and compiled program calls made from the host: hit and miss programs in
/// recursive mode (with their active lanes), any hit and intersection programs from
/// traversal.
#[derive(Clone, Copy, Debug, Default)]
struct CallCounts {
    rays: u64,
    hit_calls: u64,
    hit_lanes: u64,
    traversal_calls: u64,
    /// Lane groups whose rays traversed as one packet.
    packets: u64,
}

impl CallCounts {
    fn merge_into(&self, total: &Mutex<CallCounts>) {
        let mut t = total.lock().unwrap_or_else(|p| p.into_inner());
        t.rays += self.rays;
        t.hit_calls += self.hit_calls;
        t.hit_lanes += self.hit_lanes;
        t.traversal_calls += self.traversal_calls;
        t.packets += self.packets;
    }
}

/// The intersection protocol's state for the lanes of one intersection program's run
/// (see `ir-spec/README.md`, "The intersection protocol").
struct IsectCx {
    /// The object-space ray of each lane's candidate; its tmax is the closest distance at
    /// the candidate's start.
    rays: [Option<rtx_host::Ray>; LANES],
    instance: [rtx_host::InstanceHandle; LANES],
    primitive: [u32; LANES],
    transform: [Option<rtx_host::Transform>; LANES],
    /// Each lane's protocol state (the candidate's interval, the open distance, the last
    /// accepted report and whether it terminated), the interpreter's rule.
    protocol: [rtx_core::Candidacy; LANES],
    ray_type: u32,
    payload: *mut u8,
    /// The pending attribute slabs (the intersection program's `env.attrs`) and the
    /// accepted hit's copy of them.
    pending_attrs: *const u32,
    committed: Vec<u32>,
}

/// What host calls need: the buffers and textures bound for the program, where faults go,
/// and for `trace` the launch's tracing context.
struct HostCx<'a> {
    /// The calling program's `printf` sites.
    printfs: &'a [codegen::PrintfSite],
    buffers: &'a [Option<&'a Buffer>],
    read: &'a [Option<&'a [u8]>],
    written: &'a [Option<WriteView>],
    textures: &'a [Option<(&'a rtx_host::TextureSampler, &'a Buffer)>],
    packed: &'a [Option<Vec<u8>>],
    /// Per lane: (exception code, detail) when it faulted.
    faults: [Option<(u32, [u32; 3])>; LANES],
    trace: Option<&'a TraceCx<'a>>,
    /// The scope the program runs with: callables it calls run with it too.
    scope: rtx_core::Scope,
}

/// A closest-hit (false) or any-hit (true) query of the host's structures.
type Query<'q> = rtx_host::Queries<'q>;

/// What `trace` needs: the scene, its queries, and the compiled hit and miss programs.
struct TraceCx<'a> {
    ctx: &'a Context,
    query: &'a Query<'a>,
    /// Queries with no hooks for a lane group at once (one packet traversal).
    packet: &'a rtx_host::PacketQueries<'a>,
    /// Closest-hit queries of a lane group whose any hit programs run round by round.
    rounds: &'a rtx_host::RoundQueries<'a>,
    programs: rustc_hash::FxHashMap<ProgId, std::sync::Arc<Compiled>>,
    max_depth: u32,
    /// Slabs of the module's attribute block (the same in every program).
    attr_total: u32,
    triangle_slabs: TriangleSlabs,
    /// No programmable geometry: queries need no intersection hooks.
    triangle_only: bool,
    /// Some Transform node exists: queries record each hit's transform.
    has_transforms: bool,
    /// Some Transform node exists and some program applies a hit's transforms (`xform`):
    /// packet queries say what they are.
    hit_transforms: bool,
    /// Some Selector node exists: queries run its visit program through the hooks.
    has_selectors: bool,
    /// Per ray type: whether candidates need the any hit filter (an any hit program, or a
    /// material slot some instance lacks).
    filter_needed: Vec<bool>,
    /// Any hit programs that only store constants into the payload and terminate: the
    /// words they store (see `codegen::constant_any_hit`), applied without a call.
    constant_any_hit: rustc_hash::FxHashMap<ProgId, Vec<(usize, u32)>>,
    /// Per ray type: the payload words of an occlusion test (`launch::occlusion_words`),
    /// which then runs as the host's any-hit query with no hooks.
    occlusion: Vec<Option<Vec<(usize, u32)>>>,
    /// Bindings per scope chain, resolved before the launch (they cannot change during it),
    /// so that calls look them up without a lock.
    bound: &'a rustc_hash::FxHashMap<ChainKey, Bound<'a>>,
    /// The closest hit and miss calls of `bound`, by instance, slot and ray type.
    records: records::Records<'a>,
    /// The launch's error: the one of the first launch index in launch order (the key is
    /// its position; a time limit, which stops every lane, has key 0).
    error: Mutex<Option<(u64, String)>>,
    /// When the launch's time limit runs out (`Config::time_limit`), and the limit.
    deadline: Option<(Instant, Duration)>,
    /// What every lane group counted, merged when each finishes.
    counts: Mutex<CallCounts>,
    /// `xform_slabs` of lanes without a transform.
    identity: Vec<u32>,
}

type EntryFn = unsafe extern "C" fn(*mut u8, *mut Env);

/// A compiled program.
pub struct Compiled {
    _module: JITModule,
    func: EntryFn,
    layout: Layout,
    /// The variable block's layout: see [`rtx_lower::var_slots`].
    var_slots: Vec<codegen::VarSlot>,
    vars_size: usize,
    /// First slab of each attribute in the attribute block, and the block's slab count.
    attr_slabs: Vec<Option<u32>>,
    attr_total: u32,
    pub compile_time: Duration,
    /// Cranelift IR instructions in the function.
    pub clif_insts: usize,
    /// The function in Cranelift's text form (`rtxc compile --emit clif`).
    pub clif: String,
    /// The machine code's listing, when compiled by [`compile_listing`].
    pub asm: Option<String>,
    printfs: Vec<codegen::PrintfSite>,
    /// Compiled for the scheduler: its trace sites, by the index `rtx_suspend` receives.
    sites: Vec<codegen::TraceSite>,
    /// Bytes of the continuation frame (`continuation N`), so slabs of staging.
    cont_size: u32,
    /// The staging slabs its continuation saves and restores use, ascending (the
    /// scheduler keeps only these of a suspended lane's frame).
    cont_slabs: Vec<u32>,
    /// It reads the ray or the hit distance in f64 (`sreg.f64`).
    reads_f64_ray: bool,
    /// It applies a hit's transforms (`xform`), so its callers pass them.
    reads_xform: bool,
}

// SAFETY: the code and the module's memory are immutable once finalized.
unsafe impl Send for Compiled {}
unsafe impl Sync for Compiled {}

/// Status a compiled program leaves in `Env::status` when it stopped early.
pub(crate) const STATUS_OUT_OF_FUEL: u32 = 1;
pub(crate) const STATUS_TIME_LIMIT: u32 = 2;

/// A place as the JIT's calls name it: the program and its scope, as the plan has it.
type ChainKey = (ProgId, rtx_core::Scope);

/// A program's variables, buffers and textures for one scope chain.
struct Bound<'c> {
    /// The place's program, compiled: found with its bindings in one lookup.
    callee: std::sync::Arc<Compiled>,
    vars: Vec<u8>,
    buffers: Vec<Option<&'c Buffer>>,
    /// The contents of the buffers declared `read`, mapped once for the whole launch
    /// (nothing can write them during it), so loads take no lock.
    read: Vec<Option<&'c [u8]>>,
    /// What compiled loads read directly, one per buffer (see [`BufView`]).
    views: Vec<BufView>,
    /// The contents of the buffers that the launch only writes (see [`WriteView`]).
    written: Vec<Option<WriteView>>,
    textures: Vec<Option<(&'c rtx_host::TextureSampler, &'c Buffer)>>,
    /// Per buffer whose element holds a `pred` (one byte in buffer layout): the byte size
    /// of each of the element's words, which the host packs and unpacks.
    packed: Vec<Option<Vec<u8>>>,
}

type LaneFaults = [Option<(u32, [u32; 3])>; LANES];

/// What a JIT launch measured besides [`LaunchStats`].
#[derive(Clone, Debug, Default)]
pub struct JitReport {
    /// Time spent compiling (or fetching from the cache).
    pub compile: Duration,
    pub sched: SchedStats,
}

/// How [`launch_opts`] runs a launch.
#[derive(Clone, Copy, Debug)]
pub struct LaunchOptions {
    pub schedule: Schedule,
}

impl Default for LaunchOptions {
    fn default() -> LaunchOptions {
        // The fastest in every measurement so far (BENCHMARKS.md).
        LaunchOptions {
            schedule: Schedule::Recursive,
        }
    }
}

type Faults = Vec<(u64, u32, [u32; 3])>;
