//! The module's programs as one SPIR-V compute shader.
//!
//! Every program becomes a function over its own registers (function-local variables of
//! their IR types). The IR's control flow is unstructured, so a function is a state machine
//! in structured form: a loop around a switch on a per-invocation program counter, one case
//! per state. A state is a block, or the rest of a block after an instruction that may raise
//! an exception (a buffer access), so that an exception ends its state and the program.
//! Each step of the loop takes one unit of fuel, so a runaway loop ends the invocation
//! instead of hanging the device. The entry point maps the invocation to a launch index
//! and runs the ray generation or the exception program (the parameter block's mode).
//!
//! Arithmetic follows `ir-spec/semantics.md` exactly, not the looser rules of shading
//! languages: float operations carry `NoContraction` (no fusing), the float controls ask
//! for round-to-nearest-even and preserved signed zeros, infinities and NaN, NaN results
//! are canonicalised with integer operations, and conversions saturate as the IR's do.

use crate::layout::*;
use rspirv::dr::{Builder, Operand as SpvOperand};
use rspirv::spirv::{self, Capability, Decoration, StorageClass, Word};
use rtx_bvh::TriangleTest;
use rtx_ir::{Module, Opcode, ProgId, ProgramKind, ScalarType, Type, Verified};
use std::collections::HashMap;

/// An error of emission: a construct the backend does not compile, named with its program.
#[derive(Debug, Clone, PartialEq)]
pub struct EmitError(pub String);

impl std::fmt::Display for EmitError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for EmitError {}

pub(crate) type Res<T> = Result<T, EmitError>;

/// What a launch needs beside the shader: the programs it compiled, and the variable
/// block's layout (shared with the JIT through `rtx_lower`).
pub struct Shader {
    /// The SPIR-V words.
    pub words: Vec<u32>,
    pub raygen: ProgId,
    pub exception: Option<ProgId>,
    /// Words of one place's variable block.
    pub block_words: usize,
    pub var_slots: Vec<rtx_lower::VarSlot>,
    /// The module's buffers in binding order.
    pub buffers: Vec<String>,
    /// The `printf` sites the debug buffer's records name.
    pub printfs: Vec<rtx_lower::PrintfSite>,
    /// It updates buffers with 64-bit atomics (`shaderBufferInt64Atomics`).
    pub int64_atomics: bool,
}

/// A pointer's storage class and pointee, for the pointer type cache.
type PtrKey = (u32, Word);

/// Module-wide ids: types, constants, the globals every function reads.
pub(crate) struct Emit<'m> {
    pub b: Builder,
    pub m: &'m Module,
    pub glsl: Word,
    pub t_void: Word,
    pub t_bool: Word,
    pub t_u32: Word,
    types: HashMap<Type, Word>,
    vectors: HashMap<(ScalarType, u8), Word>,
    bool_vectors: HashMap<u8, Word>,
    uint_vectors: HashMap<(u32, u8), Word>,
    ptrs: HashMap<PtrKey, Word>,
    consts: HashMap<(Word, u64), Word>,
    composites: HashMap<(Word, Vec<Word>), Word>,
    nulls: HashMap<Word, Word>,
    pub uses_int64: bool,
    pub uses_float64: bool,
    /// The storage buffers: params, variable blocks, status, then the module's buffers.
    pub g_params: Word,
    pub g_vars: Word,
    pub g_status: Word,
    pub g_buffers: Vec<Word>,
    /// Per buffer with 64-bit atomics: a view of the same binding as 64-bit words (both
    /// views `Aliased`), which the atomics address.
    pub g_buffers64: Vec<Option<Word>>,
    /// Private per-invocation state: the launch index and grid, the exception state, fuel.
    pub p_index: Word,
    pub p_dim: Word,
    pub p_state: Word,
    pub p_code: Word,
    pub p_detail: Word,
    pub p_fuel: Word,
    /// A bounds program's primitive, and what its `report_bounds` left.
    pub p_prim: Word,
    pub p_lo: Word,
    pub p_hi: Word,
    pub p_reported: Word,
    pub var_slots: Vec<rtx_lower::VarSlot>,
    pub block_words: usize,
    pub g_scene: Word,
    pub g_debug: Word,
    /// The `printf` sites, in the order their site numbers give.
    pub printfs: Vec<rtx_lower::PrintfSite>,
    /// The invocation's position in the range, and its `printf` count so far.
    pub p_linear: Word,
    pub p_print_seq: Word,
    /// Functions by what they run, each given an id when first called and emitted from
    /// the worklist.
    pub functions: HashMap<FnKey, Word>,
    pub worklist: Vec<FnKey>,
    /// `void(place)`: ray generation and exception programs.
    pub t_plain_fn: Word,
    /// Per payload struct: `void(place, ray, payload)` (hit, miss, any hit and
    /// intersection programs) and `void(node, ray, payload)` (a trace).
    pub t_payload_fns: HashMap<u32, Word>,
    /// The ray context every function of a trace shares (`R_*` members).
    pub t_rcx: Word,
    /// The ray context's attribute word arrays.
    pub t_attr_words: Word,
    /// Per attribute: its first word in the ray context's attribute arrays.
    pub attr_words: Vec<u32>,
    pub attr_total: u32,
    pub max_depth: u32,
    /// The launch's test of built-in triangles (`EmitOptions::triangles`).
    pub triangles: TriangleTest,
    /// The float type of the ray context's distances, origin and direction: f32, or f64
    /// for a launch whose rays are all f64 (`EmitOptions::f64_rays`) or a module that
    /// traces f64 rays or opens f64 candidates (then each ray keeps its precision in
    /// `rcx::WIDE`, and f32 rays hold f32 values).
    pub ray_f: ScalarType,
    /// Every ray in f64 (`EmitOptions::f64_rays`).
    pub all_f64: bool,
    /// The per-level state of the trace state machine (see `Levels`).
    pub lv: Levels,
    /// The entry point's local variables for the state machine.
    pub main_vars: Option<crate::trace::MainVars>,
    /// Private variables made after the fixed ones (all go in the entry point's interface).
    pub privates: Vec<Word>,
    /// The entry point and its invocation id input, registered when the module is done.
    pub(crate) main: Option<(Word, Word)>,
}

/// The state machine's storage, per invocation and per trace level (0 is the ray generation
/// program, level d + 1 the hit or miss program of a trace at level d): which program runs
/// there, its place and its program counter to resume at, its ray context, payload words and
/// continuation frame. A trace suspends its program (which returns the state to resume at)
/// and the entry point's loop traverses, runs the next level, and resumes: each program is
/// one function, however deep the recursion (SPIR-V has none, and drivers inline every call).
#[derive(Default)]
pub struct Levels {
    pub prog: Word,
    pub place: Word,
    pub pc: Word,
    pub rcx: Word,
    pub payload: Word,
    pub frame: Word,
    /// The current level.
    pub depth: Word,
    /// The trace a program suspended at: its root, ray type, and whether there is one.
    pub trace_node: Word,
    pub trace_type: Word,
    pub trace_flag: Word,
    /// Rays traced by the invocation (for the launch's statistics).
    pub rays: Word,
}

/// What a function of the shader runs.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub enum FnKey {
    /// A program at a trace depth (0 for programs that do not trace), and for intersection
    /// programs the ray type whose any hit programs their reports run.
    Program {
        prog: ProgId,
        depth: u32,
        ray_type: u32,
    },
    /// The traversal of rays of type `ray_type` (their any hit programs' payload type).
    Traverse { ray_type: u32 },
}

pub mod rcx;

/// What emission needs to know of the launch beside the module.
#[derive(Clone, Copy, Debug)]
pub struct EmitOptions {
    /// Nested traces allowed (`Config::max_depth`): a trace deeper raises STACK_OVERFLOW.
    pub max_depth: u32,
    /// The test of built-in triangles (`Precision::triangles`).
    pub triangles: TriangleTest,
    /// Every ray in f64 (`RayPrecision::F64`): the ray context, the slab and triangle
    /// tests and the protocol's distances are f64, as the CPU's f64 traversal has them.
    pub f64_rays: bool,
    /// Two of the module's buffers are one host buffer (one device buffer under two
    /// bindings): every buffer's variable is `Aliased`, so the driver orders their accesses.
    pub aliased_buffers: bool,
}

impl Default for EmitOptions {
    fn default() -> EmitOptions {
        EmitOptions {
            max_depth: rtx_core::config::Config::default().max_depth,
            triangles: TriangleTest::default(),
            f64_rays: false,
            aliased_buffers: false,
        }
    }
}

impl EmitOptions {
    /// The options of a launch of `ctx` as it is configured.
    pub fn of(ctx: &rtx_host::Context) -> EmitOptions {
        EmitOptions {
            max_depth: ctx.config.interp.max_depth,
            triangles: ctx.config.precision.triangles,
            f64_rays: ctx.config.precision.rays == rtx_host::RayPrecision::F64,
            aliased_buffers: false,
        }
    }
}

/// The buffers that 64-bit atomics update.
fn buffers_with_atomics64(m: &Module) -> Vec<usize> {
    let mut out: Vec<usize> = m
        .programs
        .iter()
        .flat_map(|p| &p.blocks)
        .flat_map(|b| &b.insts)
        .filter(|i| {
            matches!(
                i.opcode,
                Opcode::AtomAdd
                    | Opcode::AtomMin
                    | Opcode::AtomMax
                    | Opcode::AtomExch
                    | Opcode::AtomCas
            ) && matches!(
                i.ty.and_then(|t| t.elem()),
                Some(ScalarType::I64 | ScalarType::U64)
            )
        })
        .filter_map(|i| match i.args.first() {
            Some(rtx_ir::Operand::Buffer(b)) => Some(b.index()),
            _ => None,
        })
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

/// Whether any program of `m` traces an f64 ray or opens an f64 candidate.
fn uses_f64_rays(m: &Module) -> bool {
    m.programs
        .iter()
        .flat_map(|p| &p.blocks)
        .flat_map(|b| &b.insts)
        .any(|i| {
            matches!(i.opcode, Opcode::Trace | Opcode::PotentialIntersection)
                && i.ty.and_then(|t| t.elem()) == Some(ScalarType::F64)
        })
}

/// The state that ends a function's loop.
pub const EXIT_STATE: u32 = u32::MAX;

pub fn emit(
    v: &Verified,
    raygen: ProgId,
    exception: Option<ProgId>,
    opts: &EmitOptions,
) -> Res<Shader> {
    let m = v.module();
    for p in std::iter::once(raygen).chain(exception) {
        let kind = m.program(p).kind;
        let want = if p == raygen {
            ProgramKind::RayGen
        } else {
            ProgramKind::Exception
        };
        if kind != want {
            return Err(EmitError(format!(
                "@{} is {}, not {}",
                m.program(p).name,
                kind.described(),
                want.described()
            )));
        }
    }
    let mut e = Emit::new(m, opts);
    e.init_levels();
    e.entry_point(raygen, exception)?;
    e.into_shader(raygen, exception)
}

/// The shader of a bounds program: one invocation per primitive.
pub fn emit_bounds(v: &Verified, prog: ProgId, opts: &EmitOptions) -> Res<Shader> {
    let m = v.module();
    if m.program(prog).kind != ProgramKind::Bounds {
        return Err(EmitError(format!(
            "@{} is {}, not a bounds program",
            m.program(prog).name,
            m.program(prog).kind.described()
        )));
    }
    let mut e = Emit::new(m, opts);
    e.init_levels();
    e.bounds_entry_point(prog)?;
    e.into_shader(prog, None)
}

impl<'m> Emit<'m> {
    /// Every function called so far (each may call more), then the finished shader.
    fn into_shader(mut self, raygen: ProgId, exception: Option<ProgId>) -> Res<Shader> {
        while let Some(key) = self.worklist.pop() {
            match key {
                FnKey::Program { .. } => crate::program::function(&mut self, key)?,
                FnKey::Traverse { ray_type } => {
                    crate::trace::traverse_function(&mut self, ray_type)?
                }
            }
        }
        let (block_words, var_slots) = (self.block_words, self.var_slots.clone());
        let printfs = std::mem::take(&mut self.printfs);
        let buffers = self.m.buffers.iter().map(|b| b.name.clone()).collect();
        let int64_atomics = self.g_buffers64.iter().any(Option::is_some);
        Ok(Shader {
            int64_atomics,
            words: self.finish(),
            raygen,
            exception,
            block_words,
            var_slots,
            buffers,
            printfs,
        })
    }

    fn new(m: &'m Module, opts: &EmitOptions) -> Emit<'m> {
        let mut b = Builder::new();
        b.set_version(1, 5);
        b.capability(Capability::Shader);
        b.memory_model(spirv::AddressingModel::Logical, spirv::MemoryModel::GLSL450);
        let glsl = b.ext_inst_import("GLSL.std.450");
        let t_void = b.type_void();
        let t_bool = b.type_bool();
        let t_u32 = b.type_int(32, 0);
        let (slots, bytes) = rtx_lower::var_slots(m);
        let mut e = Emit {
            b,
            m,
            glsl,
            t_void,
            t_bool,
            t_u32,
            types: HashMap::new(),
            vectors: HashMap::new(),
            bool_vectors: HashMap::new(),
            uint_vectors: HashMap::new(),
            ptrs: HashMap::new(),
            consts: HashMap::new(),
            composites: HashMap::new(),
            nulls: HashMap::new(),
            uses_int64: false,
            uses_float64: false,
            g_params: 0,
            g_vars: 0,
            g_status: 0,
            g_buffers: Vec::new(),
            g_buffers64: Vec::new(),
            p_index: 0,
            p_dim: 0,
            p_state: 0,
            p_code: 0,
            p_detail: 0,
            p_fuel: 0,
            p_prim: 0,
            p_lo: 0,
            p_hi: 0,
            p_reported: 0,
            var_slots: slots,
            block_words: bytes / 4,
            g_scene: 0,
            g_debug: 0,
            printfs: Vec::new(),
            p_linear: 0,
            p_print_seq: 0,
            functions: HashMap::new(),
            worklist: Vec::new(),
            t_plain_fn: 0,
            t_payload_fns: HashMap::new(),
            t_rcx: 0,
            t_attr_words: 0,
            attr_words: Vec::new(),
            attr_total: 0,
            max_depth: opts.max_depth,
            triangles: opts.triangles,
            ray_f: if opts.f64_rays || uses_f64_rays(m) {
                ScalarType::F64
            } else {
                ScalarType::F32
            },
            all_f64: opts.f64_rays,
            lv: Levels::default(),
            privates: Vec::new(),
            main_vars: None,
            main: None,
        };
        // Every storage buffer is a runtime array of words.
        let arr = e.b.type_runtime_array(t_u32);
        e.b.decorate(arr, Decoration::ArrayStride, [SpvOperand::LiteralBit32(4)]);
        let st = e.b.type_struct([arr]);
        e.b.decorate(st, Decoration::Block, []);
        e.b.member_decorate(st, 0, Decoration::Offset, [SpvOperand::LiteralBit32(0)]);
        let pst = e.ptr(StorageClass::StorageBuffer, st);
        let binding = |e: &mut Emit, n: u32, name: &str| {
            let v = e.b.variable(pst, None, StorageClass::StorageBuffer, None);
            e.b.decorate(v, Decoration::DescriptorSet, [SpvOperand::LiteralBit32(0)]);
            e.b.decorate(v, Decoration::Binding, [SpvOperand::LiteralBit32(n)]);
            e.b.name(v, name);
            v
        };
        e.g_params = binding(&mut e, BINDING_PARAMS, "params");
        e.g_vars = binding(&mut e, BINDING_VARS, "variables");
        e.g_status = binding(&mut e, BINDING_STATUS, "status");
        e.g_scene = binding(&mut e, BINDING_SCENE, "scene");
        e.g_debug = binding(&mut e, BINDING_DEBUG, "printf");
        let atomic64 = buffers_with_atomics64(m);
        let mut pst64 = None;
        for (i, buf) in m.buffers.iter().enumerate() {
            let n = BINDING_FIRST_BUFFER + i as u32;
            let v = binding(&mut e, n, &buf.name);
            if opts.aliased_buffers {
                e.b.decorate(v, Decoration::Aliased, []);
            }
            e.g_buffers.push(v);
            if !atomic64.contains(&i) {
                e.g_buffers64.push(None);
                continue;
            }
            let p64 = *pst64.get_or_insert_with(|| {
                let u64t = e.scalar(ScalarType::U64);
                let arr = e.b.type_runtime_array(u64t);
                e.b.decorate(arr, Decoration::ArrayStride, [SpvOperand::LiteralBit32(8)]);
                let st = e.b.type_struct([arr]);
                e.b.decorate(st, Decoration::Block, []);
                e.b.member_decorate(st, 0, Decoration::Offset, [SpvOperand::LiteralBit32(0)]);
                e.ptr(StorageClass::StorageBuffer, st)
            });
            let w = e.b.variable(p64, None, StorageClass::StorageBuffer, None);
            e.b.decorate(w, Decoration::DescriptorSet, [SpvOperand::LiteralBit32(0)]);
            e.b.decorate(w, Decoration::Binding, [SpvOperand::LiteralBit32(n)]);
            e.b.name(w, format!("{}_u64", buf.name));
            if !opts.aliased_buffers {
                e.b.decorate(v, Decoration::Aliased, []);
            }
            e.b.decorate(w, Decoration::Aliased, []);
            e.g_buffers64.push(Some(w));
        }
        let uvec3 = e.uint_vec(32, 3);
        // Private variables start zeroed (without an initializer they would be undefined).
        let private = |e: &mut Emit, ty: Word, name: &str| {
            let p = e.ptr(StorageClass::Private, ty);
            let init = e.null(ty);
            let v = e.b.variable(p, None, StorageClass::Private, Some(init));
            e.b.name(v, name);
            v
        };
        e.p_index = private(&mut e, uvec3, "launch_index");
        e.p_dim = private(&mut e, uvec3, "launch_dim");
        e.p_state = private(&mut e, t_u32, "state");
        e.p_code = private(&mut e, t_u32, "exception_code");
        e.p_detail = private(&mut e, uvec3, "exception_detail");
        e.p_fuel = private(&mut e, t_u32, "fuel");
        e.p_prim = private(&mut e, t_u32, "primitive");
        let f3 = e.ty(Type::Vector(ScalarType::F32, 3));
        e.p_lo = private(&mut e, f3, "bounds_lo");
        e.p_hi = private(&mut e, f3, "bounds_hi");
        e.p_reported = private(&mut e, t_u32, "bounds_reported");
        e.p_linear = private(&mut e, t_u32, "position");
        e.p_print_seq = private(&mut e, t_u32, "printf_sequence");
        e.t_plain_fn = e.b.type_function(t_void, [t_u32]);
        let mut at = 0;
        for a in &m.attributes {
            e.attr_words.push(at);
            at += rtx_lower::components(m, a.ty).map_or(0, |c| c.len() as u32);
        }
        e.attr_total = at;
        e.t_rcx = e.rcx_type();
        e
    }

    /// The state machine's per-level storage, for `max_depth` nested traces.
    pub fn init_levels(&mut self) {
        let m = self.m;
        let n1 = self.c_u32(self.max_depth + 1);
        let n2 = self.c_u32(self.max_depth + 2);
        let pw = m
            .ray_types
            .iter()
            .filter_map(|r| rtx_lower::components(m, Type::Struct(r.payload)))
            .map(|c| c.len() as u32)
            .max()
            .unwrap_or(0)
            .max(1);
        let fw = m
            .programs
            .iter()
            .filter_map(|p| p.continuation)
            .max()
            .unwrap_or(0)
            + 8;
        let cpw = self.c_u32(pw);
        let t_payload = self.b.type_array(self.t_u32, cpw);
        let cfw = self.c_u32(fw);
        let t_frame = self.b.type_array(self.t_u32, cfw);
        let arr = |e: &mut Emit, elem: Word, n: Word, name: &str| {
            let t = e.b.type_array(elem, n);
            let pt = e.ptr(StorageClass::Private, t);
            let v = e.b.variable(pt, None, StorageClass::Private, None);
            e.b.name(v, name);
            e.privates.push(v);
            v
        };
        let u = self.t_u32;
        let prog = arr(self, u, n1, "level_program");
        let place = arr(self, u, n1, "level_place");
        let pc = arr(self, u, n1, "level_pc");
        let rcx = arr(self, self.t_rcx, n2, "level_ray");
        let payload = arr(self, t_payload, n2, "level_payload");
        let frame = arr(self, t_frame, n1, "level_frame");
        let scalar = |e: &mut Emit, name: &str| {
            let pt = e.ptr(StorageClass::Private, u);
            let init = e.null(u);
            let v = e.b.variable(pt, None, StorageClass::Private, Some(init));
            e.b.name(v, name);
            e.privates.push(v);
            v
        };
        let depth = scalar(self, "level");
        let trace_node = scalar(self, "trace_node");
        let trace_type = scalar(self, "trace_type");
        let trace_flag = scalar(self, "trace_pending");
        let rays = scalar(self, "rays");
        self.lv = Levels {
            prog,
            place,
            pc,
            rcx,
            payload,
            frame,
            depth,
            trace_node,
            trace_type,
            trace_flag,
            rays,
        };
    }

    /// A pointer into level storage `array` at level `level` (an id), then `rest` indices.
    pub fn level_ptr(&mut self, array: Word, level: Word, rest: &[Word], ty: Word) -> Res<Word> {
        let p = self.ptr(StorageClass::Private, ty);
        let mut idx = vec![level];
        idx.extend(rest);
        self.b.access_chain(p, None, array, idx).map_err(internal)
    }

    /// The function type of a state-machine program: `pc(place, pc)` for ray generation,
    /// `pc(place, pc, ray, payload)` for closest hit and miss programs of payload `payload`.
    pub fn sm_fn_type(&mut self, payload: Option<rtx_ir::StructId>) -> Word {
        let key = u32::MAX / 2 - payload.map_or(0, |s| s.index() as u32 + 1);
        if let Some(&t) = self.t_payload_fns.get(&key) {
            return t;
        }
        let mut args = vec![self.t_u32, self.t_u32];
        if let Some(s) = payload {
            let st = self.ty(Type::Struct(s));
            let pp = self.ptr(StorageClass::Function, st);
            let pr = self.ptr(StorageClass::Function, self.t_rcx);
            args.extend([pr, pp]);
        }
        let t = self.b.type_function(self.t_u32, args);
        self.t_payload_fns.insert(key, t);
        t
    }

    /// The function type of programs and traces that carry a payload of struct `payload`.
    pub fn payload_fn_type(&mut self, payload: rtx_ir::StructId) -> Word {
        let key = payload.index() as u32;
        if let Some(&t) = self.t_payload_fns.get(&key) {
            return t;
        }
        let st = self.ty(Type::Struct(payload));
        let pp = self.ptr(StorageClass::Function, st);
        let pr = self.ptr(StorageClass::Function, self.t_rcx);
        let t = self.b.type_function(self.t_void, [self.t_u32, pr, pp]);
        self.t_payload_fns.insert(key, t);
        t
    }

    /// The function type of callable `prog`: `ret(place, ray, params...)`.
    pub fn callable_fn_type(&mut self, prog: ProgId) -> Word {
        let k = u32::MAX - prog.index() as u32;
        if let Some(&t) = self.t_payload_fns.get(&k) {
            return t;
        }
        let p = self.m.program(prog);
        let ret = match p.ret {
            Some(t) => self.ty(t),
            None => self.t_void,
        };
        let pr = self.ptr(StorageClass::Function, self.t_rcx);
        let mut args = vec![self.t_u32, pr];
        for r in &p.params {
            args.push(self.ty(p.reg_type(*r)));
        }
        let t = self.b.type_function(ret, args);
        self.t_payload_fns.insert(k, t);
        t
    }

    /// The position of callable `prog` among the module's callables (its column in the
    /// scene's table of callee places).
    pub fn callable_ordinal(&self, prog: ProgId) -> u32 {
        self.m.programs[..prog.index()]
            .iter()
            .filter(|p| p.kind == ProgramKind::Callable)
            .count() as u32
    }

    /// The function of `key`, emitted later if this is its first call.
    pub fn func(&mut self, key: FnKey) -> Word {
        if let Some(&f) = self.functions.get(&key) {
            return f;
        }
        let f = self.b.id();
        self.functions.insert(key, f);
        self.worklist.push(key);
        f
    }

    /// The key of program `prog` run at trace depth `depth` (programs that cannot trace run
    /// at one depth whatever the caller's).
    pub fn program_key(&self, prog: ProgId, depth: u32, ray_type: u32) -> FnKey {
        let p = self.m.program(prog);
        // A callable that calls runs one copy per nesting level below its caller (SPIR-V
        // has no recursion); `depth` is that level counted from the trace level. Programs
        // that trace are one function each: the state machine resumes them.
        let calls = p
            .blocks
            .iter()
            .flat_map(|b| &b.insts)
            .any(|i| matches!(i.opcode, Opcode::Call | Opcode::CallIndirect));
        let per_level = matches!(
            p.kind,
            ProgramKind::Callable | ProgramKind::Intersection | ProgramKind::AnyHit
        ) && calls;
        FnKey::Program {
            prog,
            depth: if per_level { depth } else { 0 },
            ray_type: if p.kind == ProgramKind::Intersection {
                ray_type
            } else {
                0
            },
        }
    }

    /// The words of the finished module, with the capabilities its types needed.
    fn finish(mut self) -> Vec<u32> {
        if let Some((main, gid)) = self.main {
            self.b.entry_point(
                spirv::ExecutionModel::GLCompute,
                main,
                "main",
                self.interface(gid),
            );
            self.b
                .execution_mode(main, spirv::ExecutionMode::LocalSize, [WORKGROUP, 1, 1]);
            // Exact IEEE behaviour (the float controls of SPIR-V 1.4).
            self.b.capability(Capability::SignedZeroInfNanPreserve);
            self.b.capability(Capability::RoundingModeRTE);
            let mut widths = vec![32];
            if self.uses_float64 {
                widths.push(64);
            }
            for w in widths {
                self.b
                    .execution_mode(main, spirv::ExecutionMode::SignedZeroInfNanPreserve, [w]);
                self.b
                    .execution_mode(main, spirv::ExecutionMode::RoundingModeRTE, [w]);
            }
        }
        if self.uses_int64 {
            self.b.capability(Capability::Int64);
        }
        if self.g_buffers64.iter().any(Option::is_some) {
            self.b.capability(Capability::Int64Atomics);
        }
        if self.uses_float64 {
            self.b.capability(Capability::Float64);
        }
        use rspirv::binary::Assemble;
        self.b.module().assemble()
    }

    pub fn ptr(&mut self, sc: StorageClass, to: Word) -> Word {
        if let Some(&p) = self.ptrs.get(&(sc as u32, to)) {
            return p;
        }
        let p = self.b.type_pointer(None, sc, to);
        self.ptrs.insert((sc as u32, to), p);
        p
    }

    pub fn scalar(&mut self, s: ScalarType) -> Word {
        self.ty(Type::Scalar(s))
    }

    /// The SPIR-V type of an IR type: `pred` is `bool`, `node` a u32 handle, structs are
    /// structs of their fields.
    pub fn ty(&mut self, t: Type) -> Word {
        if let Some(&w) = self.types.get(&t) {
            return w;
        }
        let w = match t {
            Type::Scalar(s) => match s {
                ScalarType::Pred => self.t_bool,
                ScalarType::U32 => self.t_u32,
                ScalarType::I32 => self.b.type_int(32, 1),
                ScalarType::U64 => {
                    self.uses_int64 = true;
                    self.b.type_int(64, 0)
                }
                ScalarType::I64 => {
                    self.uses_int64 = true;
                    self.b.type_int(64, 1)
                }
                ScalarType::F32 => self.b.type_float(32, None),
                ScalarType::F64 => {
                    self.uses_float64 = true;
                    self.b.type_float(64, None)
                }
            },
            Type::Vector(s, n) => {
                let e = self.scalar(s);
                if let Some(&v) = self.vectors.get(&(s, n)) {
                    v
                } else {
                    let v = self.b.type_vector(e, n as u32);
                    self.vectors.insert((s, n), v);
                    v
                }
            }
            Type::Node => self.t_u32,
            Type::Struct(id) => {
                let fields: Vec<Type> = self.m.structs[id.index()]
                    .fields
                    .iter()
                    .map(|f| f.ty)
                    .collect();
                let ids: Vec<Word> = fields.into_iter().map(|f| self.ty(f)).collect();
                // Not deduplicated: two IR structs with the same fields stay two types.
                let id_ = self.b.id();
                self.b.type_struct_id(Some(id_), ids)
            }
        };
        self.types.insert(t, w);
        w
    }

    /// A bool vector of `n` lanes (a scalar bool for 1): comparison results lane by lane.
    pub fn bool_vec(&mut self, n: u8) -> Word {
        if n <= 1 {
            return self.t_bool;
        }
        if let Some(&v) = self.bool_vectors.get(&n) {
            return v;
        }
        let v = self.b.type_vector(self.t_bool, n as u32);
        self.bool_vectors.insert(n, v);
        v
    }

    /// An unsigned integer type of `bits` with `n` lanes (a scalar for 1): the bits of a float.
    pub fn uint_vec(&mut self, bits: u32, n: u8) -> Word {
        if let Some(&v) = self.uint_vectors.get(&(bits, n)) {
            return v;
        }
        let s = if bits == 64 {
            self.uses_int64 = true;
            self.b.type_int(64, 0)
        } else {
            self.t_u32
        };
        let v = if n <= 1 {
            s
        } else {
            self.b.type_vector(s, n as u32)
        };
        self.uint_vectors.insert((bits, n), v);
        v
    }

    /// A scalar constant of SPIR-V type `ty` (a scalar type) with `bits`.
    pub fn konst(&mut self, ty: Word, s: ScalarType, bits: u64) -> Word {
        if let Some(&c) = self.consts.get(&(ty, bits)) {
            return c;
        }
        let c = match s {
            ScalarType::Pred => {
                if bits != 0 {
                    self.b.constant_true(ty)
                } else {
                    self.b.constant_false(ty)
                }
            }
            s if s.size() == 8 => self.b.constant_bit64(ty, bits),
            _ => self.b.constant_bit32(ty, bits as u32),
        };
        self.consts.insert((ty, bits), c);
        c
    }

    pub fn c_u32(&mut self, v: u32) -> Word {
        self.konst(self.t_u32, ScalarType::U32, v as u64)
    }

    /// A constant of IR scalar type `s` with `bits`, splatted to `n` lanes.
    pub fn splat_const(&mut self, s: ScalarType, n: u8, bits: u64) -> Word {
        let st = self.scalar(s);
        let c = self.konst(st, s, bits);
        if n <= 1 {
            return c;
        }
        let vt = self.ty(Type::Vector(s, n));
        self.composite_const(vt, vec![c; n as usize])
    }

    /// An unsigned constant of `bits` width splatted to `n` lanes (for float bit tricks).
    pub fn uint_const(&mut self, bits: u32, n: u8, v: u64) -> Word {
        let st = self.uint_vec(bits, 1);
        let c = self.konst(
            st,
            if bits == 64 {
                ScalarType::U64
            } else {
                ScalarType::U32
            },
            v,
        );
        if n <= 1 {
            return c;
        }
        let vt = self.uint_vec(bits, n);
        self.composite_const(vt, vec![c; n as usize])
    }

    pub fn composite_const(&mut self, ty: Word, parts: Vec<Word>) -> Word {
        if let Some(&c) = self.composites.get(&(ty, parts.clone())) {
            return c;
        }
        let c = self.b.constant_composite(ty, parts.clone());
        self.composites.insert((ty, parts), c);
        c
    }

    pub fn null(&mut self, ty: Word) -> Word {
        if let Some(&c) = self.nulls.get(&ty) {
            return c;
        }
        let c = self.b.constant_null(ty);
        self.nulls.insert(ty, c);
        c
    }

    /// A pointer to word `index` of storage buffer `var`.
    pub fn word_ptr(&mut self, var: Word, index: Word) -> Res<Word> {
        let p = self.ptr(StorageClass::StorageBuffer, self.t_u32);
        let zero = self.c_u32(0);
        self.b
            .access_chain(p, None, var, [zero, index])
            .map_err(internal)
    }

    pub fn load_word(&mut self, var: Word, index: Word) -> Res<Word> {
        let p = self.word_ptr(var, index)?;
        self.b.load(self.t_u32, None, p, None, []).map_err(internal)
    }

    pub fn store_word(&mut self, var: Word, index: Word, value: Word) -> Res<()> {
        let p = self.word_ptr(var, index)?;
        self.b.store(p, value, None, []).map_err(internal)
    }

    /// Word `k` of the parameter block.
    pub fn param(&mut self, k: u32) -> Res<Word> {
        let i = self.c_u32(k);
        self.load_word(self.g_params, i)
    }

    pub fn iadd(&mut self, a: Word, b: Word) -> Res<Word> {
        self.b.i_add(self.t_u32, None, a, b).map_err(internal)
    }
    pub fn imul(&mut self, a: Word, b: Word) -> Res<Word> {
        self.b.i_mul(self.t_u32, None, a, b).map_err(internal)
    }

    /// Word `i` (an id) of the scene tables.
    pub fn scene(&mut self, i: Word) -> Res<Word> {
        self.load_word(self.g_scene, i)
    }

    /// Word `k` of the scene header (a table's offset).
    pub fn scene_header(&mut self, k: u32) -> Res<Word> {
        let i = self.c_u32(k);
        self.scene(i)
    }

    /// A GLSL.std.450 extended instruction.
    pub fn ext(&mut self, ty: Word, inst: u32, args: &[Word]) -> Res<Word> {
        let ops: Vec<SpvOperand> = args.iter().map(|a| SpvOperand::IdRef(*a)).collect();
        self.b
            .ext_inst(ty, None, self.glsl, inst, ops)
            .map_err(internal)
    }

    pub fn extract(&mut self, ty: Word, v: Word, k: u32) -> Res<Word> {
        self.b.composite_extract(ty, None, v, [k]).map_err(internal)
    }
}

/// GLSL.std.450 instruction numbers the emitter uses.
pub mod glsl {
    pub const FLOOR: u32 = 8;
    pub const CEIL: u32 = 9;
    pub const SIN: u32 = 13;
    pub const COS: u32 = 14;
    pub const POW: u32 = 26;
    pub const EXP: u32 = 27;
    pub const LOG: u32 = 28;
    pub const SQRT: u32 = 31;
    pub const FMIN: u32 = 37;
    pub const FMAX: u32 = 40;
    pub const UMAX: u32 = 41;
    pub const FMA: u32 = 50;
}

pub(crate) fn internal(e: rspirv::dr::Error) -> EmitError {
    EmitError(format!("internal error in the SPIR-V emitter: {e:?}"))
}

/// Whether an opcode may raise an exception and so ends its state.
pub(crate) fn may_throw(op: Opcode) -> bool {
    matches!(
        op,
        Opcode::Trace
            | Opcode::Call
            | Opcode::CallIndirect
            | Opcode::ReportIntersection
            | Opcode::LdBuf
            | Opcode::StBuf
            | Opcode::AtomAdd
            | Opcode::AtomMin
            | Opcode::AtomMax
            | Opcode::AtomExch
            | Opcode::AtomCas
    )
}
