//! The reference interpreter: runs a verified module one ray at a time.
//!
//! It is the oracle the JIT and the SPIR-V backend are compared with, so it implements the
//! whole semantics of `ir-spec/`: recursive `trace`, the candidate/report/any-hit protocol
//! with `ignore_intersection` and `terminate_ray`, attributes kept only for the closest hit,
//! exceptions that run the entry's exception program with their code, a recursion limit,
//! and fuel so that a runaway loop stops with an error instead of hanging.
//!
//! The scene is not the interpreter's business: a [`Host`] resolves variables, holds
//! buffers and textures, and enumerates candidate primitives for a ray. The intersection
//! protocol itself lives here so that every host gets the same semantics.

pub mod scene;
pub mod testing;
mod traversal;
mod values;

pub use rtx_core::config::{Config, PrintFilter};
use rtx_core::eval::{eval_pure, is_pure, value_has_type};
use rtx_core::geom::{transform_ray, Aabb, Ray, Transform};
use rtx_core::limits::{MAX_DEPTH, TIME_CHECK_MASK};
pub use rtx_core::traversal::{Candidate, FixedHit, MaterialBinding};
use rtx_core::value::{self, Scalar, Value};
pub use rtx_core::Scope;
use rtx_core::{AnyHit, Candidacy, Flow, Trap};
use rtx_ir::opcodes::exception_codes as codes;
use rtx_ir::*;
pub use scene::{Interp, Launch, SceneHost};
use value::*;
use values::{poison, xform_value};

/// What the interpreter needs from the world. Methods take `&self` so that one host can
/// serve a traversal that re-enters the interpreter, and many threads at once.
pub trait Host {
    /// The value of a variable as seen from `program` with the active objects `scope`.
    fn variable(&self, program: ProgId, scope: &Scope, var: VarId) -> Result<Value, String>;
    /// `ld.scoped`: the variable as `variable` finds it, searching only the scopes in
    /// `scopes` (a pass proved the others never bind it). A host without that structure may
    /// ignore the restriction.
    fn variable_in(
        &self,
        program: ProgId,
        scope: &Scope,
        var: VarId,
        scopes: ScopeSet,
    ) -> Result<Value, String> {
        let _ = scopes;
        self.variable(program, scope, var)
    }
    /// The size of a buffer in elements per dimension (unused dimensions are 1).
    fn buffer_size(
        &self,
        program: ProgId,
        scope: &Scope,
        buf: BufferId,
    ) -> Result<[u32; 3], String>;
    /// Loads an element; the index has been checked against `buffer_size`.
    fn buffer_load(
        &self,
        program: ProgId,
        scope: &Scope,
        buf: BufferId,
        index: [u32; 3],
    ) -> Result<Value, String>;
    /// Reads, modifies and writes an element atomically; returns the old value.
    fn buffer_update(
        &self,
        program: ProgId,
        scope: &Scope,
        buf: BufferId,
        index: [u32; 3],
        f: &mut dyn FnMut(&Value) -> Value,
    ) -> Result<Value, String>;
    /// Samples a texture at coordinates (unused ones zero).
    fn texture(
        &self,
        program: ProgId,
        scope: &Scope,
        tex: TextureId,
        coord: [f32; 3],
    ) -> Result<Value, String>;
    /// Calls `tr.candidate` for every primitive under `node` the ray may hit, in any order,
    /// until one returns [`Flow::Terminate`]. Selector nodes call `tr.visit`.
    fn traverse(&self, node: u32, ray: &Ray, tr: &mut Traversal) -> Result<Flow, Trap>;
    /// The miss program for a ray type, if any.
    fn miss_program(&self, ray_type: u32) -> Option<ProgId>;
    /// Receives a `printf` line.
    fn print(&self, line: &str);
}

/// What one launch index did.
#[derive(Clone, Debug, PartialEq)]
pub enum LaunchOutcome {
    Completed,
    /// An exception was raised and the exception program (if any) ran.
    Exception {
        code: u32,
    },
}

pub struct Interpreter<'m> {
    module: &'m Module,
    config: Config,
    /// When `config.time_limit` runs out, counted from `Interpreter::new`.
    deadline: Option<std::time::Instant>,
}

/// Per launch-index state shared by every program it runs.
struct Thread {
    launch_index: [u32; 3],
    launch_dim: [u32; 3],
    fuel: u64,
    depth: u32,
    printing: bool,
}

/// The ray-related context of a running program.
#[derive(Default)]
struct RayCx<'p> {
    /// The ray as the program sees it (object space in intersection and any hit).
    ray: Option<Ray>,
    transform: Option<Transform>,
    hit_t: f64,
    primitive: u32,
    attrs: Option<&'p [Option<Value>]>,
    exception: (u32, [u32; 3]),
}

/// The mutable role state of a running program.
enum Role<'p, 'c> {
    Plain,
    /// Closest hit, any hit, miss: the current payload.
    Payload(&'p mut Value),
    Intersection(&'p mut IsectState<'c>),
    Bounds(&'p mut Option<Aabb>),
    Visit(&'p mut dyn FnMut(&mut Thread, u32) -> Result<Flow, Trap>),
}

/// The closest hit found so far.
#[derive(Clone)]
struct Hit {
    t: f64,
    primitive: u32,
    scope: Scope,
    binding: MaterialBinding,
    attrs: Vec<Option<Value>>,
    transform: Option<Transform>,
}

/// State of one `trace`.
pub struct Traversal<'a> {
    interp: &'a Interpreter<'a>,
    host: &'a dyn Host,
    thread: &'a mut Thread,
    world_ray: Ray,
    payload: &'a mut Value,
    closest: Option<Hit>,
}

struct IsectState<'c> {
    tr_ray: Ray,
    candidate: Candidate<'c>,
    /// The protocol's state; its tmax is the traversal's, written back when a hit is kept.
    protocol: Candidacy,
    pending_attrs: Vec<Option<Value>>,
    closest: &'c mut Option<Hit>,
    payload: &'c mut Value,
    world_tmax: &'c mut f64,
}

enum Exit {
    Return(Option<Value>),
    /// `terminate_ray` or `ignore_intersection` ended an any hit program.
    AnyHit(AnyHit),
}

fn exception(code: u32) -> Trap {
    Trap::Exception {
        code,
        detail: [0; 3],
    }
}

fn host_err(program: &Program, e: String) -> Trap {
    Trap::Host(format!("in @{}: {e}", program.name))
}

impl<'m> Interpreter<'m> {
    pub fn new(module: &'m Verified, config: Config) -> Interpreter<'m> {
        let deadline = config
            .time_limit
            .and_then(|l| std::time::Instant::now().checked_add(l));
        Interpreter {
            module: module.module(),
            config,
            deadline,
        }
    }

    pub fn module(&self) -> &Module {
        self.module
    }

    /// An error unless `p` is a program of kind `kind` (a launch of an intersection program
    /// would have no protocol state to report to; a launched miss program no payload) and
    /// the recursion limit is one the launch threads' stacks can hold.
    fn check_entry(&self, p: ProgId, kind: ProgramKind) -> Result<(), Trap> {
        let Some(prog) = self.module.programs.get(p.index()) else {
            return Err(Trap::Host(format!("program {} does not exist", p.index())));
        };
        if prog.kind != kind {
            return Err(Trap::Host(format!(
                "@{} is {}; only {} can run here",
                prog.name,
                prog.kind.described(),
                kind.described()
            )));
        }
        if self.config.max_depth > MAX_DEPTH {
            return Err(Trap::Host(format!(
                "the recursion limit {} is above the maximum of {MAX_DEPTH}",
                self.config.max_depth
            )));
        }
        Ok(())
    }

    /// The per-launch-index state: full fuel, depth 0, printing per the filter.
    fn thread(&self, index: [u32; 3], dim: [u32; 3]) -> Thread {
        let printing = match self.config.printf {
            PrintFilter::Off => false,
            PrintFilter::All => true,
            PrintFilter::Index(i) => i == index,
        };
        Thread {
            launch_index: index,
            launch_dim: dim,
            fuel: self.config.fuel,
            depth: 0,
            printing,
        }
    }

    /// Runs ray generation program `raygen` for one launch index; on an exception runs
    /// `exception` (if given). Returns an error for fuel exhaustion and host failures.
    pub fn launch_index(
        &self,
        host: &dyn Host,
        raygen: ProgId,
        exception: Option<ProgId>,
        index: [u32; 3],
        dim: [u32; 3],
    ) -> Result<LaunchOutcome, Trap> {
        self.check_entry(raygen, ProgramKind::RayGen)?;
        if let Some(e) = exception {
            self.check_entry(e, ProgramKind::Exception)?;
        }
        let mut thread = self.thread(index, dim);
        let scope = Scope::default();
        match self.exec(
            host,
            &mut thread,
            raygen,
            &scope,
            &RayCx::default(),
            &mut Role::Plain,
            &[],
        ) {
            Ok(_) => Ok(LaunchOutcome::Completed),
            Err(Trap::Exception { code, detail }) => {
                if let (Some(exc), true) = (exception, self.config.exceptions) {
                    let rcx = RayCx {
                        exception: (code, detail),
                        ..Default::default()
                    };
                    thread.depth = 0;
                    self.exec(host, &mut thread, exc, &scope, &rcx, &mut Role::Plain, &[])?;
                }
                Ok(LaunchOutcome::Exception { code })
            }
            Err(e) => Err(e),
        }
    }

    /// Runs exception program `exception` for launch index `index` as if `code` had been
    /// raised there (for backends that detect exceptions themselves).
    pub fn run_exception(
        &self,
        host: &dyn Host,
        exception: ProgId,
        index: [u32; 3],
        dim: [u32; 3],
        code: u32,
        detail: [u32; 3],
    ) -> Result<(), Trap> {
        self.check_entry(exception, ProgramKind::Exception)?;
        if !self.config.exceptions {
            return Ok(());
        }
        let mut thread = self.thread(index, dim);
        let rcx = RayCx {
            exception: (code, detail),
            ..Default::default()
        };
        self.exec(
            host,
            &mut thread,
            exception,
            &Scope::default(),
            &rcx,
            &mut Role::Plain,
            &[],
        )?;
        Ok(())
    }

    /// Runs a bounds program for one primitive; returns the box it reported, if any.
    pub fn bounds(
        &self,
        host: &dyn Host,
        program: ProgId,
        scope: &Scope,
        primitive: u32,
    ) -> Result<Option<Aabb>, Trap> {
        self.check_entry(program, ProgramKind::Bounds)?;
        let mut thread = Thread {
            launch_index: [0; 3],
            launch_dim: [0; 3],
            fuel: self.config.fuel,
            depth: 0,
            printing: self.config.printf != PrintFilter::Off,
        };
        let mut out = None;
        let rcx = RayCx {
            primitive,
            ..Default::default()
        };
        self.exec(
            host,
            &mut thread,
            program,
            scope,
            &rcx,
            &mut Role::Bounds(&mut out),
            &[],
        )?;
        Ok(out)
    }

    fn trace(
        &self,
        host: &dyn Host,
        thread: &mut Thread,
        node: u32,
        ray: Ray,
        payload: &mut Value,
    ) -> Result<(), Trap> {
        if thread.depth >= self.config.max_depth {
            return Err(exception(codes::STACK_OVERFLOW));
        }
        thread.depth += 1;
        let mut tr = Traversal {
            interp: self,
            host,
            thread,
            world_ray: ray,
            payload,
            closest: None,
        };
        host.traverse(node, &ray, &mut tr)?;
        let closest = tr.closest.take();
        let Traversal {
            thread,
            payload,
            world_ray,
            ..
        } = tr;
        match closest {
            Some(hit) => {
                if let Some(ch) = hit.binding.closest_hit {
                    let mut r = ray;
                    r.tmax = world_ray.tmax;
                    let rcx = RayCx {
                        ray: Some(r),
                        transform: hit.transform,
                        hit_t: hit.t,
                        primitive: hit.primitive,
                        attrs: Some(&hit.attrs),
                        exception: (0, [0; 3]),
                    };
                    let scope = Scope {
                        material: Some(hit.binding.material),
                        ..hit.scope
                    };
                    self.exec(
                        host,
                        thread,
                        ch,
                        &scope,
                        &rcx,
                        &mut Role::Payload(payload),
                        &[],
                    )?;
                }
            }
            None => {
                if let Some(miss) = host.miss_program(ray.ray_type) {
                    let rcx = RayCx {
                        ray: Some(ray),
                        ..Default::default()
                    };
                    self.exec(
                        host,
                        thread,
                        miss,
                        &Scope::default(),
                        &rcx,
                        &mut Role::Payload(payload),
                        &[],
                    )?;
                }
            }
        }
        thread.depth -= 1;
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn exec(
        &self,
        host: &dyn Host,
        thread: &mut Thread,
        pid: ProgId,
        scope: &Scope,
        rcx: &RayCx,
        role: &mut Role,
        args: &[Value],
    ) -> Result<Exit, Trap> {
        let m = self.module;
        let prog = m.program(pid);
        let mut regs: Vec<Value> = prog
            .regs
            .iter()
            .map(|r| Value::zero(r.ty, &m.structs))
            .collect();
        for (p, a) in prog.params.iter().zip(args) {
            regs[p.index()] = a.clone();
        }
        let mut block = 0usize;
        // The continuation frame of a program in continuation form, by slot.
        let mut frame: std::collections::HashMap<u32, Value> = Default::default();
        loop {
            let insts = &prog.blocks[block].insts;
            for inst in insts {
                if thread.fuel == 0 {
                    return Err(Trap::OutOfFuel);
                }
                thread.fuel -= 1;
                if thread.fuel & TIME_CHECK_MASK == 0 {
                    if let Some(d) = self.deadline {
                        if std::time::Instant::now() >= d {
                            return Err(Trap::TimeLimit {
                                limit: self.config.time_limit.unwrap_or_default(),
                                program: prog.name.clone(),
                            });
                        }
                    }
                }
                match (inst.opcode, inst.args.first()) {
                    (Opcode::ContSave, Some(Operand::Slot(s))) => {
                        let v = match &inst.args[1] {
                            Operand::Reg(r) => regs[r.index()].clone(),
                            Operand::Imm(c) => Value::from_const(c),
                            _ => unreachable!("verified"),
                        };
                        frame.insert(*s, v);
                        continue;
                    }
                    (Opcode::ContRestore, Some(Operand::Slot(s))) => {
                        let v = frame.get(s).cloned().ok_or_else(|| {
                            Trap::Host(format!(
                                "in @{}: cont.restore of slot {s}, which was never saved",
                                prog.name
                            ))
                        })?;
                        if let Some(d) = inst.dst {
                            regs[d.index()] = v;
                        }
                        continue;
                    }
                    _ => {}
                }
                let step = self.step(host, thread, pid, prog, scope, rcx, role, &mut regs, inst)?;
                if prog.continuation.is_some() && inst.opcode.info().suspends() {
                    // A suspension forgets every register it does not write: poison them, so
                    // that a value the split failed to save cannot survive by accident.
                    let keep: std::vec::Vec<Reg> = inst.defs().collect();
                    for (i, r) in regs.iter_mut().enumerate() {
                        if !keep.contains(&Reg::new(i)) {
                            *r = poison(prog.regs[i].ty, &m.structs);
                        }
                    }
                }
                match step {
                    Step::Next => {}
                    Step::Jump(b) => {
                        block = b.index();
                        break;
                    }
                    Step::Exit(e) => return Ok(e),
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        host: &dyn Host,
        thread: &mut Thread,
        pid: ProgId,
        prog: &Program,
        scope: &Scope,
        rcx: &RayCx,
        role: &mut Role,
        regs: &mut [Value],
        inst: &Inst,
    ) -> Result<Step, Trap> {
        use Opcode::*;
        let m = self.module;
        let val = |i: usize| -> Value {
            match &inst.args[i] {
                Operand::Reg(r) => regs[r.index()].clone(),
                Operand::Imm(c) => Value::from_const(c),
                _ => unreachable!("verified: operand {i} is a value"),
            }
        };
        let ctrl = inst.ty;
        if is_pure(inst.opcode) {
            let v = eval_pure(inst, &val, &m.structs);
            if let Some(d) = inst.dst {
                regs[d.index()] = v;
            }
            return Ok(Step::Next);
        }
        let result: Value = match inst.opcode {
            Bra => {
                let Operand::Block(b) = inst.args[0] else {
                    unreachable!()
                };
                return Ok(Step::Jump(b));
            }
            Cbr => {
                let (Operand::Block(t), Operand::Block(f)) = (&inst.args[1], &inst.args[2]) else {
                    unreachable!()
                };
                return Ok(Step::Jump(if val(0).as_pred() { *t } else { *f }));
            }
            Ret => return Ok(Step::Exit(Exit::Return(inst.args.first().map(|_| val(0))))),
            LdBuf | StBuf | AtomAdd | AtomMin | AtomMax | AtomExch | AtomCas => {
                let Operand::Buffer(b) = inst.args[0] else {
                    unreachable!()
                };
                let index = val(1).as_index3();
                let size = host
                    .buffer_size(pid, scope, b)
                    .map_err(|e| host_err(prog, e))?;
                if index.iter().zip(&size).any(|(i, s)| i >= s) {
                    return Err(Trap::Exception {
                        code: codes::BUFFER_INDEX_OUT_OF_RANGE,
                        detail: index,
                    });
                }
                match inst.opcode {
                    LdBuf => host
                        .buffer_load(pid, scope, b, index)
                        .map_err(|e| host_err(prog, e))?,
                    StBuf => {
                        let v = val(2);
                        host.buffer_update(pid, scope, b, index, &mut |_| v.clone())
                            .map_err(|e| host_err(prog, e))?;
                        return Ok(Step::Next);
                    }
                    op => {
                        let a = val(2).scalar();
                        let c = if op == AtomCas {
                            Some(val(3).scalar())
                        } else {
                            None
                        };
                        let mut f = |old: &Value| -> Value {
                            let o = old.scalar();
                            Value::S(match op {
                                AtomAdd => binop(BinOp::Add, o, a),
                                AtomMin => binop(BinOp::Min, o, a),
                                AtomMax => binop(BinOp::Max, o, a),
                                AtomExch => a,
                                _ => {
                                    if o == a {
                                        c.unwrap()
                                    } else {
                                        o
                                    }
                                }
                            })
                        };
                        host.buffer_update(pid, scope, b, index, &mut f)
                            .map_err(|e| host_err(prog, e))?
                    }
                }
            }
            BufSize => {
                let Operand::Buffer(b) = inst.args[0] else {
                    unreachable!()
                };
                let size = host
                    .buffer_size(pid, scope, b)
                    .map_err(|e| host_err(prog, e))?;
                let n = m.buffers[b.index()].dims as usize;
                Value::from_lanes(
                    &size[..n]
                        .iter()
                        .map(|s| Scalar::U32(*s))
                        .collect::<std::vec::Vec<_>>(),
                )
            }
            Tex => {
                let Operand::Texture(t) = inst.args[0] else {
                    unreachable!()
                };
                let c = val(1);
                let mut coord = [0f32; 3];
                for (i, l) in c.lanes().iter().enumerate() {
                    coord[i] = l.as_f64() as f32;
                }
                host.texture(pid, scope, t, coord)
                    .map_err(|e| host_err(prog, e))?
            }
            LdVar | LdScoped => {
                let Operand::Var(v) = inst.args[0] else {
                    unreachable!()
                };
                let value = match inst.args.get(1) {
                    Some(Operand::Scopes(set)) => host.variable_in(pid, scope, v, *set),
                    _ => host.variable(pid, scope, v),
                }
                .map_err(|e| host_err(prog, e))?;
                if !value_has_type(&value, m.variables[v.index()].ty, m) {
                    let d = &m.variables[v.index()];
                    return Err(host_err(
                        prog,
                        format!(
                            "variable `{}` should be `{}` but the host gave {}",
                            d.name,
                            m.type_name(d.ty),
                            value::display(&value)
                        ),
                    ));
                }
                value
            }
            LdAttr => {
                let Operand::Attr(a) = inst.args[0] else {
                    unreachable!()
                };
                let attrs: &[Option<Value>] = match role {
                    Role::Intersection(st) => &st.pending_attrs,
                    _ => rcx.attrs.unwrap_or(&[]),
                };
                attrs
                    .get(a.index())
                    .cloned()
                    .flatten()
                    .unwrap_or_else(|| Value::zero(m.attributes[a.index()].ty, &m.structs))
            }
            StAttr => {
                let Operand::Attr(a) = inst.args[0] else {
                    unreachable!()
                };
                if let Role::Intersection(st) = role {
                    st.pending_attrs[a.index()] = Some(val(1));
                }
                return Ok(Step::Next);
            }
            LdPayload => {
                let Operand::Field(f) = inst.args[0] else {
                    unreachable!()
                };
                match role {
                    Role::Payload(Value::Struct(fields)) => fields[f as usize].clone(),
                    _ => unreachable!("verified: payload programs only"),
                }
            }
            StPayload => {
                let Operand::Field(f) = inst.args[0] else {
                    unreachable!()
                };
                if let Role::Payload(Value::Struct(fields)) = role {
                    fields[f as usize] = val(1);
                }
                return Ok(Step::Next);
            }
            Sreg => {
                let Operand::Semantic(s) = inst.args[0] else {
                    unreachable!()
                };
                self.semantic(thread, rcx, role, s, ctrl.unwrap())
            }
            Xform => {
                let Operand::Xform(k) = inst.args[0] else {
                    unreachable!()
                };
                // No transform above the primitive: the value itself (no arithmetic, so
                // -0.0, infinities and NaNs pass through), as `elide-transforms` assumes.
                match rcx.transform {
                    None => val(1),
                    Some(t) => xform_value(k, &t, &val(1)),
                }
            }
            Trace => {
                let node = match val(0) {
                    Value::Node(n) => n,
                    _ => unreachable!(),
                };
                let Operand::RayType(rt) = inst.args[3] else {
                    unreachable!()
                };
                let Operand::Reg(pr) = inst.args[6] else {
                    unreachable!()
                };
                let ray = Ray {
                    origin: val(1).as_f64x3(),
                    direction: val(2).as_f64x3(),
                    tmin: val(4).scalar().as_f64(),
                    tmax: val(5).scalar().as_f64(),
                    ray_type: m.ray_types[rt.index()].index,
                    precision: ctrl.unwrap().elem().unwrap(),
                };
                let mut payload = regs[pr.index()].clone();
                self.trace(host, thread, node, ray, &mut payload)?;
                regs[pr.index()] = payload;
                return Ok(Step::Next);
            }
            PotentialIntersection => {
                let t = val(0).scalar().as_f64();
                let Role::Intersection(st) = role else {
                    unreachable!()
                };
                Value::S(Scalar::Pred(st.protocol.potential(t)))
            }
            ReportIntersection => {
                let material = val(0).as_u32();
                let Role::Intersection(st) = role else {
                    unreachable!()
                };
                let accepted = self.report(host, thread, st, material)?;
                let stop = st.protocol.terminated;
                if stop {
                    // terminate_ray unwinds the intersection program too.
                    return Ok(Step::Exit(Exit::Return(None)));
                }
                Value::S(Scalar::Pred(accepted))
            }
            IgnoreIntersection => return Ok(Step::Exit(Exit::AnyHit(AnyHit::Ignore))),
            TerminateRay => return Ok(Step::Exit(Exit::AnyHit(AnyHit::Terminate))),
            Throw => {
                let code = val(0).as_u32();
                if code < codes::USER_EXCEPTION_BASE {
                    return Err(Trap::Exception {
                        code: codes::INVALID_USER_CODE,
                        detail: [code, 0, 0],
                    });
                }
                return Err(exception(code));
            }
            Printf => {
                if thread.printing {
                    let Operand::Str(fmt) = &inst.args[0] else {
                        unreachable!()
                    };
                    let values: std::vec::Vec<Value> = (1..inst.args.len()).map(&val).collect();
                    host.print(&value::format_printf(fmt, &values));
                }
                return Ok(Step::Next);
            }
            Visit => {
                let child = val(0).as_u32();
                if let Role::Visit(f) = role {
                    f(thread, child)?;
                }
                return Ok(Step::Next);
            }
            ReportBounds => {
                if let Role::Bounds(out) = role {
                    let (lo, hi) = (val(0), val(1));
                    let f = |v: &Value| {
                        let l = v.lanes();
                        [
                            l[0].as_f64() as f32,
                            l[1].as_f64() as f32,
                            l[2].as_f64() as f32,
                        ]
                    };
                    **out = Some((f(&lo), f(&hi)));
                }
                return Ok(Step::Next);
            }
            Call | CallIndirect => {
                let (c, first) = match (inst.opcode, &inst.args[0], inst.args.get(1)) {
                    (Call, &Operand::Callee(c), _) => (c, 1),
                    (_, _, Some(&Operand::Callee(proto))) => {
                        let Value::S(id) = val(0) else { unreachable!() };
                        let id = id.bits() as u32;
                        match m.indirect_target(proto, id) {
                            Some(c) => (c, 2),
                            None => {
                                return Err(Trap::Exception {
                                    code: codes::INVALID_PROGRAM_ID,
                                    detail: [id, 0, 0],
                                })
                            }
                        }
                    }
                    _ => unreachable!(),
                };
                let args: std::vec::Vec<Value> = (first..inst.args.len()).map(val).collect();
                if thread.depth >= self.config.max_depth {
                    return Err(exception(codes::STACK_OVERFLOW));
                }
                thread.depth += 1;
                let exit = self.exec(host, thread, c, scope, rcx, &mut Role::Plain, &args)?;
                thread.depth -= 1;
                match (exit, inst.dst) {
                    (Exit::Return(Some(v)), Some(_)) => v,
                    _ => return Ok(Step::Next),
                }
            }
            op => unreachable!("{op:?} is pure and handled above"),
        };
        if let Some(d) = inst.dst {
            regs[d.index()] = result;
        }
        Ok(Step::Next)
    }

    /// The candidate/report protocol: run the any hit program, then keep the hit if it is
    /// accepted. Returns whether it was accepted.
    fn report(
        &self,
        host: &dyn Host,
        thread: &mut Thread,
        st: &mut IsectState,
        material: u32,
    ) -> Result<bool, Trap> {
        let Some(t) = st.protocol.take_pending() else {
            return Ok(false);
        };
        let Some(binding) = st.candidate.materials.get(material as usize).copied() else {
            return Err(Trap::Exception {
                code: codes::MATERIAL_INDEX_OUT_OF_RANGE,
                detail: [material, st.candidate.primitive, 0],
            });
        };
        let mut result = AnyHit::Accept;
        if let Some(ah) = binding.any_hit {
            let mut r = st.tr_ray;
            r.tmax = *st.world_tmax;
            let rcx = RayCx {
                ray: Some(r),
                transform: st.candidate.transform,
                hit_t: t,
                primitive: st.candidate.primitive,
                attrs: Some(&st.pending_attrs),
                exception: (0, [0; 3]),
            };
            let scope = Scope {
                material: Some(binding.material),
                ..st.candidate.scope
            };
            match self.exec(
                host,
                thread,
                ah,
                &scope,
                &rcx,
                &mut Role::Payload(st.payload),
                &[],
            )? {
                Exit::AnyHit(r) => result = r,
                Exit::Return(_) => {}
            }
        }
        if !st.protocol.decide(t, material, result) {
            return Ok(false);
        }
        *st.closest = Some(Hit {
            t,
            primitive: st.candidate.primitive,
            scope: st.candidate.scope,
            binding,
            attrs: st.pending_attrs.clone(),
            transform: st.candidate.transform,
        });
        *st.world_tmax = st.protocol.tmax;
        Ok(true)
    }

    fn semantic(&self, thread: &Thread, rcx: &RayCx, role: &Role, s: Semantic, ty: Type) -> Value {
        let idx3 = |v: [u32; 3]| {
            let n = ty.lanes().unwrap_or(1) as usize;
            Value::from_lanes(&v[..n].iter().map(|x| Scalar::U32(*x)).collect::<Vec<_>>())
        };
        let float = |x: f64| match ty.elem() {
            Some(ScalarType::F32) => Scalar::F32(x as f32),
            _ => Scalar::F64(x),
        };
        let ray = rcx.ray.unwrap_or(Ray {
            origin: [0.0; 3],
            direction: [0.0; 3],
            tmin: 0.0,
            tmax: 0.0,
            ray_type: 0,
            precision: ScalarType::F32,
        });
        let tmax = match role {
            Role::Intersection(st) => *st.world_tmax,
            _ => ray.tmax,
        };
        match s {
            Semantic::LaunchIndex => idx3(thread.launch_index),
            Semantic::LaunchDim => idx3(thread.launch_dim),
            Semantic::RayOrigin => Value::from_lanes(&ray.origin.map(float)),
            Semantic::RayDirection => Value::from_lanes(&ray.direction.map(float)),
            Semantic::RayTmin => Value::S(float(ray.tmin)),
            Semantic::RayTmax => Value::S(float(tmax)),
            Semantic::RayType => Value::S(Scalar::U32(ray.ray_type)),
            Semantic::HitT => Value::S(float(rcx.hit_t)),
            Semantic::PrimitiveIndex => Value::S(Scalar::U32(rcx.primitive)),
            Semantic::ExceptionCode => Value::S(Scalar::U32(rcx.exception.0)),
            Semantic::ExceptionDetail => idx3(rcx.exception.1),
        }
    }
}

enum Step {
    Next,
    Jump(Block),
    Exit(Exit),
}
