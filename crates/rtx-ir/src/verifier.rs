//! The verifier: the gate between text (or a pass) and every consumer of the IR.
//!
//! It checks, in order:
//! 1. **Declarations**: names are unique in their namespace (variables, buffers and textures
//!    share one, since all three are resolved through the object scopes); ray type indices
//!    are unique; structs have unique fields and do not contain themselves; buffer and
//!    texture dimensions are 1 to 3; texture elements are `f32`, `f32x2` or `f32x4`.
//! 2. **Program signatures**: hit and miss programs declare a payload struct and no others
//!    do; only callables have parameters and a return type.
//! 3. **Block integrity**: every block is non-empty and ends in its only terminator.
//! 4. **Instruction integrity**: every handle is in range; the controlling and source type
//!    suffixes are present exactly when the opcode table says and belong to its classes;
//!    operand shapes and types follow the table's signature; an instruction defines a
//!    register exactly when it has a result, and of the result's type.
//! 5. **Instruction semantics**: buffer, texture, variable, attribute and payload types match
//!    their declarations; buffer access modes allow the operation; lanes and swizzles are in
//!    range; conversions keep the lane count; `ret` and `call` match the callee signature;
//!    `throw` immediates are user codes; `printf` has one argument per `{}`.
//! 6. **Program kind rules**: each opcode and semantic value is used only in the kinds the
//!    table allows (`report_intersection` only in intersection, `trace` only in ray
//!    generation, closest hit and miss, ...).
//! 7. **Definitions before uses**: every register read is written on every path from the
//!    entry (a forward must-be-defined dataflow; unreachable blocks are not checked), and
//!    every `cont.restore` follows a `cont.save` of its slot on every path (the same
//!    dataflow over the slots the program names; a suspension clears registers, not slots).
//!
//! TODO: cross-module agreement of declarations is checked when modules are linked, not here.

use crate::entities::*;
use crate::module::*;
use crate::opcodes::{exception_codes, OperandKind, TyRule, TypeClass};
use crate::types::{ScalarType, Type};
use crate::typing;
use std::collections::HashMap;

mod assign;
mod decls;

#[derive(Clone, Debug, PartialEq)]
pub struct VerifierError {
    pub span: Span,
    pub message: String,
    /// Extra context: the printed instruction or the declaration involved.
    pub note: Option<String>,
}

/// Facts the verifier proved, which passes and backends may rely on.
#[derive(Clone, Debug, Default)]
pub struct ModuleInfo {
    pub programs: Vec<ProgramInfo>,
    /// For each buffer: (read by some program, written by some program).
    pub buffer_use: Vec<(bool, bool)>,
}

#[derive(Clone, Debug, Default)]
pub struct ProgramInfo {
    pub succs: Vec<Vec<Block>>,
    pub preds: Vec<Vec<Block>>,
    pub reachable: Vec<bool>,
    /// The program contains an instruction that may suspend (`trace`, `call`, ...).
    pub suspends: bool,
}

/// A module that passed the verifier, with what it proved. The only way to build one is
/// [`Verified::new`], so unverified IR cannot reach the interpreter or a backend.
#[derive(Clone, Debug)]
pub struct Verified {
    module: Module,
    info: ModuleInfo,
}

impl Verified {
    /// Verifies `module`; on failure returns the errors (and drops the module).
    pub fn new(module: Module) -> Result<Verified, Vec<VerifierError>> {
        let info = verify(&module)?;
        Ok(Verified { module, info })
    }
    pub fn module(&self) -> &Module {
        &self.module
    }
    pub fn info(&self) -> &ModuleInfo {
        &self.info
    }
    pub fn into_module(self) -> Module {
        self.module
    }
}

/// Checks a module; see the module documentation for the list of rules.
pub fn verify(m: &Module) -> Result<ModuleInfo, Vec<VerifierError>> {
    let mut v = Verifier {
        m,
        errors: Vec::new(),
        structs_ok: true,
    };
    v.declarations();
    if !v.structs_ok {
        // Sizes and layouts of the programs' types are undefined (a struct that contains
        // itself has none): report the declarations alone.
        return Err(v.errors);
    }
    let mut info = ModuleInfo {
        programs: Vec::new(),
        buffer_use: vec![(false, false); m.buffers.len()],
    };
    for p in &m.programs {
        info.programs.push(v.program(p, &mut info.buffer_use));
    }
    if v.errors.is_empty() {
        Ok(info)
    } else {
        Err(v.errors)
    }
}

struct Verifier<'a> {
    m: &'a Module,
    errors: Vec<VerifierError>,
    /// Every struct is acyclic and within the limits, so types have sizes.
    structs_ok: bool,
}

impl<'a> Verifier<'a> {
    fn err(&mut self, span: Span, message: impl Into<String>) {
        self.errors.push(VerifierError {
            span,
            message: message.into(),
            note: None,
        });
    }

    fn ty(&self, t: Type) -> String {
        self.m.type_name(t)
    }

    fn type_ok(&self, t: Type) -> bool {
        match t {
            Type::Struct(s) => s.index() < self.m.structs.len(),
            _ => true,
        }
    }

    fn program(&mut self, p: &Program, buffer_use: &mut [(bool, bool)]) -> ProgramInfo {
        let m = self.m;
        let n = p.blocks.len();
        let mut info = ProgramInfo {
            succs: vec![Vec::new(); n],
            preds: vec![Vec::new(); n],
            reachable: vec![false; n],
            suspends: false,
        };
        let kind = p.kind;
        if let Some(frame) = p.continuation {
            if frame > crate::limits::MAX_CONTINUATION_BYTES {
                self.err(
                    p.span,
                    format!(
                        "`@{}` has a {frame}-byte continuation frame, more than the limit of {} bytes",
                        p.name,
                        crate::limits::MAX_CONTINUATION_BYTES
                    ),
                );
            }
        }
        if kind.has_payload() && p.payload.is_none() {
            self.err(
                p.span,
                format!(
                    "{} program `@{}` must declare its payload type (`payload NAME`)",
                    kind.keyword(),
                    p.name
                ),
            );
        }
        if !kind.has_payload() && p.payload.is_some() {
            self.err(
                p.span,
                format!("{} programs have no ray payload", kind.keyword()),
            );
        }
        if let Some(s) = p.payload {
            if s.index() >= m.structs.len() {
                self.err(p.span, "payload is not a declared struct");
            }
        }
        if kind != ProgramKind::Callable && (!p.params.is_empty() || p.ret.is_some()) {
            self.err(
                p.span,
                "only callable programs take parameters or return values",
            );
        }
        for r in &p.regs {
            if !self.type_ok(r.ty) {
                self.err(
                    r.span,
                    format!("register `%{}` has an undeclared type", r.name),
                );
            }
        }
        if n == 0 {
            self.err(p.span, format!("program `@{}` has no blocks", p.name));
            return info;
        }
        let errors_before = self.errors.len();
        for (bi, b) in p.blocks.iter().enumerate() {
            if b.insts.is_empty() {
                self.err(
                    b.span,
                    format!(
                        "block `{}` is empty; every block ends with a terminator",
                        b.name
                    ),
                );
                continue;
            }
            for (ii, inst) in b.insts.iter().enumerate() {
                let last = ii + 1 == b.insts.len();
                let term = inst.opcode.info().is_terminator();
                if term && !last {
                    self.err(
                        inst.span,
                        format!(
                            "`{}` ends block `{}` but instructions follow it",
                            inst.opcode.keyword(),
                            b.name
                        ),
                    );
                }
                if last && !term {
                    self.err(
                        inst.span,
                        format!(
                            "block `{}` does not end with a terminator (bra, cbr, ret, ...)",
                            b.name
                        ),
                    );
                }
                info.suspends |= inst.opcode.info().suspends();
                self.inst(p, inst, buffer_use);
                for s in inst.successors() {
                    if s.index() < n && !info.succs[bi].contains(&s) {
                        info.succs[bi].push(s);
                        info.preds[s.index()].push(Block::new(bi));
                    }
                }
            }
        }
        // Reachability.
        let mut stack = vec![0usize];
        info.reachable[0] = true;
        while let Some(b) = stack.pop() {
            for s in &info.succs[b] {
                if !info.reachable[s.index()] {
                    info.reachable[s.index()] = true;
                    stack.push(s.index());
                }
            }
        }
        // Definitions before uses, only when the instructions are well-formed.
        if self.errors.len() == errors_before {
            self.definite_assignment(p, &info);
        }
        info
    }

    fn inst(&mut self, p: &Program, inst: &Inst, buffer_use: &mut [(bool, bool)]) {
        let m = self.m;
        let op = inst.opcode;
        let info = op.info();
        let kw = op.keyword();
        let before = self.errors.len();
        if !info.kinds.contains(p.kind) {
            let allowed: Vec<&str> = info.kinds.iter().map(|k| k.keyword()).collect();
            self.err(
                inst.span,
                format!(
                    "`{kw}` is not allowed in {} programs (only in: {})",
                    p.kind.keyword(),
                    allowed.join(", ")
                ),
            );
        }
        // Type suffixes.
        match (info.types, inst.ty) {
            (TypeClass::None, Some(t)) => self.err(
                inst.span,
                format!("`{kw}` takes no type suffix, found `.{}`", self.ty(t)),
            ),
            (TypeClass::None | TypeClass::OptAny, _) => {}
            (_, None) => self.err(
                inst.span,
                format!("`{kw}` needs a type suffix, e.g. `{kw}.f32`"),
            ),
            (class, Some(t)) => {
                if !self.type_ok(t) {
                    self.err(inst.span, "undeclared type");
                } else if !typing::class_accepts(class, t) {
                    self.err(
                        inst.span,
                        format!(
                            "`{kw}` does not accept type `{}` ({})",
                            self.ty(t),
                            class_desc(class)
                        ),
                    );
                }
            }
        }
        match (info.src_types, inst.src_ty) {
            (None, Some(_)) => self.err(inst.span, format!("`{kw}` takes one type suffix")),
            (Some(_), None) => self.err(
                inst.span,
                format!("`{kw}` needs two type suffixes, `{kw}.DST.SRC`"),
            ),
            (Some(class), Some(t)) if !typing::class_accepts(class, t) => self.err(
                inst.span,
                format!("`{kw}` does not accept source type `{}`", self.ty(t)),
            ),
            _ => {}
        }
        if self.errors.len() > before {
            return;
        }
        // Operand shapes and types.
        let fixed = info.operands.len();
        let count_ok = if info.variadic.is_some() {
            inst.args.len() >= fixed
        } else {
            inst.args.len() == fixed
        };
        if !count_ok {
            self.err(
                inst.span,
                format!(
                    "`{kw}` takes {}{} operands, found {}",
                    if info.variadic.is_some() {
                        "at least "
                    } else {
                        ""
                    },
                    fixed,
                    inst.args.len()
                ),
            );
            return;
        }
        for (i, a) in inst.args.iter().enumerate() {
            let kind = typing::operand_kind(inst, i).expect("count checked");
            self.operand(p, inst, i, kind, a);
        }
        if self.errors.len() > before {
            return;
        }
        // Result.
        let result = typing::result_type(inst, m, p);
        match (result, inst.dst) {
            (Some(_), None) => self.err(
                inst.span,
                format!("the result of `{kw}` must be assigned to a register"),
            ),
            (None, Some(_)) => self.err(inst.span, format!("`{kw}` has no result to assign")),
            (Some(t), Some(d)) => {
                if d.index() >= p.regs.len() {
                    self.err(inst.span, "destination register out of range");
                } else if p.reg_type(d) != t {
                    self.err(
                        inst.span,
                        format!(
                            "`%{}` has type `{}` but `{kw}` produces `{}`",
                            p.reg_name(d),
                            self.ty(p.reg_type(d)),
                            self.ty(t)
                        ),
                    );
                }
            }
            (None, None) => {}
        }
        self.semantics(p, inst, buffer_use);
    }

    fn operand(&mut self, p: &Program, inst: &Inst, i: usize, kind: OperandKind, a: &Operand) {
        let m = self.m;
        let kw = inst.opcode.keyword();
        let n = i + 1;
        let shape_ok = match (kind, a) {
            (OperandKind::Value(_), Operand::Reg(_) | Operand::Imm(_)) => true,
            (OperandKind::InOutReg, Operand::Reg(_)) => true,
            (OperandKind::Block, Operand::Block(b)) => b.index() < p.blocks.len(),
            (OperandKind::Var, Operand::Var(x)) => x.index() < m.variables.len(),
            (OperandKind::Buffer, Operand::Buffer(x)) => x.index() < m.buffers.len(),
            (OperandKind::Texture, Operand::Texture(x)) => x.index() < m.textures.len(),
            (OperandKind::Attr, Operand::Attr(x)) => x.index() < m.attributes.len(),
            (OperandKind::RayType, Operand::RayType(x)) => x.index() < m.ray_types.len(),
            (OperandKind::PayloadField | OperandKind::StructField, Operand::Field(f)) => {
                let s = typing::field_struct(inst, p).and_then(|s| m.structs.get(s.index()));
                match s {
                    Some(s) => (*f as usize) < s.fields.len(),
                    None => {
                        self.err(
                            inst.span,
                            format!(
                                "`{kw}` needs a payload; declare the program with `payload NAME`"
                            ),
                        );
                        return;
                    }
                }
            }
            (OperandKind::Semantic, Operand::Semantic(_)) => true,
            (OperandKind::Xform, Operand::Xform(_)) => true,
            (OperandKind::Swizzle, Operand::Swizzle(s)) => (1..=4).contains(&s.len),
            (OperandKind::Lane, Operand::Lane(_)) => true,
            (OperandKind::Slot, Operand::Slot(_)) => true,
            (OperandKind::Scopes, Operand::Scopes(s)) => s.0 != 0 && s.0 < 64,
            (OperandKind::Str, Operand::Str(_)) => true,
            (OperandKind::Callee, Operand::Callee(c)) => c.index() < m.programs.len(),
            _ => false,
        };
        if !shape_ok {
            self.err(
                inst.span,
                format!("operand {n} of `{kw}` should be {}", kind_desc(kind)),
            );
            return;
        }
        if let Operand::Reg(r) = a {
            if r.index() >= p.regs.len() {
                self.err(
                    inst.span,
                    format!("operand {n} of `{kw}` names a register out of range"),
                );
                return;
            }
        }
        let OperandKind::Value(rule) = kind else {
            return;
        };
        if rule == TyRule::AnyReg {
            if !matches!(a, Operand::Reg(_)) {
                self.err(
                    inst.span,
                    format!("operand {n} of `{kw}` must be a register"),
                );
            }
            return;
        }
        let Some(expected) = typing::operand_type(rule, i, inst, m, p) else {
            if rule == TyRule::Param {
                self.err(
                    inst.span,
                    format!("`{kw}` passes more arguments than the callee takes"),
                );
            }
            return;
        };
        let found = match a {
            Operand::Reg(r) => p.reg_type(*r),
            Operand::Imm(c) => c.ty(),
            _ => unreachable!(),
        };
        if found != expected {
            let what = match a {
                Operand::Reg(r) => format!("`%{}` has type `{}`", p.reg_name(*r), self.ty(found)),
                _ => format!("the constant has type `{}`", self.ty(found)),
            };
            self.err(
                inst.span,
                format!(
                    "operand {n} of `{kw}` should have type `{}`, but {what}",
                    self.ty(expected)
                ),
            );
        }
    }

    fn semantics(&mut self, p: &Program, inst: &Inst, buffer_use: &mut [(bool, bool)]) {
        use crate::opcodes::Opcode::*;
        let m = self.m;
        let kw = inst.opcode.keyword();
        let ctrl = inst.ty;
        let arg = |i: usize| &inst.args[i];
        match inst.opcode {
            Cvt | Bitcast => {
                let (d, s) = (ctrl.unwrap(), inst.src_ty.unwrap());
                if d.lanes() != s.lanes() {
                    self.err(
                        inst.span,
                        format!(
                            "`{kw}` keeps the lane count: `{}` and `{}` differ",
                            self.ty(d),
                            self.ty(s)
                        ),
                    );
                } else if inst.opcode == Bitcast
                    && d.elem().unwrap().size() != s.elem().unwrap().size()
                {
                    self.err(
                        inst.span,
                        format!(
                            "`bitcast` needs types of one size: `{}` and `{}` differ",
                            self.ty(d),
                            self.ty(s)
                        ),
                    );
                }
            }
            LdBuf | StBuf | AtomAdd | AtomMin | AtomMax | AtomExch | AtomCas | BufSize => {
                let Operand::Buffer(b) = arg(0) else { return };
                let decl = &m.buffers[b.index()];
                let (reads, writes) = match inst.opcode {
                    LdBuf => (true, false),
                    StBuf => (false, true),
                    BufSize => (false, false),
                    _ => (true, true),
                };
                if inst.opcode == BufSize {
                    if ctrl != Some(typing::index_type(decl.dims)) {
                        self.err(
                            inst.span,
                            format!(
                                "`buf.size` of {}-dimensional buffer `{}` has type `{}`",
                                decl.dims,
                                decl.name,
                                self.ty(typing::index_type(decl.dims))
                            ),
                        );
                    }
                    return;
                }
                if ctrl != Some(decl.elem) {
                    self.err(
                        inst.span,
                        format!(
                            "buffer `{}` holds `{}`, not `{}`",
                            decl.name,
                            self.ty(decl.elem),
                            self.ty(ctrl.unwrap())
                        ),
                    );
                }
                if reads && !decl.access.can_read() || writes && !decl.access.can_write() {
                    self.err(
                        inst.span,
                        format!(
                            "`{kw}` needs a {} buffer, but `{}` is declared `{}`",
                            if reads && writes {
                                "read_write"
                            } else if reads {
                                "readable"
                            } else {
                                "writable"
                            },
                            decl.name,
                            decl.access.keyword()
                        ),
                    );
                }
                let u = &mut buffer_use[b.index()];
                u.0 |= reads;
                u.1 |= writes;
            }
            Tex => {
                let Operand::Texture(t) = arg(0) else { return };
                let decl = &m.textures[t.index()];
                if ctrl != Some(decl.elem) {
                    self.err(
                        inst.span,
                        format!(
                            "texture `{}` holds `{}`, not `{}`",
                            decl.name,
                            self.ty(decl.elem),
                            self.ty(ctrl.unwrap())
                        ),
                    );
                }
            }
            LdVar | LdScoped => {
                let Operand::Var(v) = arg(0) else { return };
                let decl = &m.variables[v.index()];
                if ctrl != Some(decl.ty) {
                    self.err(
                        inst.span,
                        format!(
                            "variable `{}` is declared `{}`, not `{}`",
                            decl.name,
                            self.ty(decl.ty),
                            self.ty(ctrl.unwrap())
                        ),
                    );
                }
            }
            LdAttr | StAttr => {
                let Operand::Attr(a) = arg(0) else { return };
                let decl = &m.attributes[a.index()];
                if ctrl != Some(decl.ty) {
                    self.err(
                        inst.span,
                        format!(
                            "attribute `{}` is declared `{}`, not `{}`",
                            decl.name,
                            self.ty(decl.ty),
                            self.ty(ctrl.unwrap())
                        ),
                    );
                }
            }
            LdPayload | StPayload => {
                let field_ty = typing::operand_type(TyRule::FieldTy, 0, inst, m, p);
                if field_ty != ctrl {
                    self.err(
                        inst.span,
                        format!(
                            "the payload field has type `{}`, not `{}`",
                            field_ty.map_or("?".into(), |t| self.ty(t)),
                            self.ty(ctrl.unwrap())
                        ),
                    );
                }
            }
            Sreg => {
                let Operand::Semantic(s) = arg(0) else { return };
                let (class, kinds) = typing::semantic_rules(*s);
                let t = ctrl.unwrap();
                if !kinds.contains(p.kind) {
                    self.err(
                        inst.span,
                        format!(
                            "`{}` is not available in {} programs",
                            s.name(),
                            p.kind.keyword()
                        ),
                    );
                } else if !typing::class_accepts(class, t)
                    || typing::semantic_is_scalar(*s) && !t.is_scalar()
                {
                    self.err(
                        inst.span,
                        format!(
                            "`{}` cannot be read as `{}` ({})",
                            s.name(),
                            self.ty(t),
                            if typing::semantic_is_scalar(*s) {
                                "it is a u32"
                            } else {
                                class_desc(class)
                            }
                        ),
                    );
                }
            }
            ContSave | ContRestore => {
                let Operand::Slot(slot) = arg(0) else { return };
                let Some(frame) = p.continuation else {
                    self.err(
                        inst.span,
                        format!(
                            "`{}` needs a program in continuation form (`continuation N` in its header)",
                            inst.opcode.keyword()
                        ),
                    );
                    return;
                };
                let size = typing::frame_size(self.m, ctrl.unwrap());
                if *slot as u64 + size as u64 > frame as u64 {
                    self.err(
                        inst.span,
                        format!(
                            "slot {slot} holds {size} bytes, past the end of the {frame}-byte continuation frame"
                        ),
                    );
                }
            }
            Extract | Insert => {
                let Operand::Lane(l) = arg(1) else { return };
                let lanes = ctrl.unwrap().lanes().unwrap();
                if *l >= lanes {
                    self.err(
                        inst.span,
                        format!("lane {l} is out of range for `{}`", self.ty(ctrl.unwrap())),
                    );
                }
            }
            Swizzle => {
                let Operand::Swizzle(s) = arg(1) else { return };
                let lanes = ctrl.unwrap().lanes().unwrap();
                if s.lanes().iter().any(|l| *l >= lanes) {
                    self.err(
                        inst.span,
                        format!(
                            "the swizzle reads a lane that `{}` does not have",
                            self.ty(ctrl.unwrap())
                        ),
                    );
                }
            }
            Vec => {
                let lanes = ctrl.unwrap().lanes().unwrap() as usize;
                if inst.args.len() != lanes {
                    self.err(
                        inst.span,
                        format!(
                            "`vec.{}` takes {lanes} operands, found {}",
                            self.ty(ctrl.unwrap()),
                            inst.args.len()
                        ),
                    );
                }
            }
            Ret => match (p.ret, ctrl, inst.args.len()) {
                (None, None, 0) => {}
                (Some(r), Some(t), 1) if r == t => {}
                (Some(r), _, _) => self.err(
                    inst.span,
                    format!(
                        "`@{}` returns `{}`: write `ret.{} VALUE`",
                        p.name,
                        self.ty(r),
                        self.ty(r)
                    ),
                ),
                (None, _, _) => self.err(
                    inst.span,
                    format!("`@{}` returns nothing: write `ret`", p.name),
                ),
            },
            Call | CallIndirect => {
                // `call.indirect` is checked against its prototype: every callable it may
                // reach at run time has the prototype's signature.
                let at = usize::from(inst.opcode == CallIndirect);
                let Operand::Callee(c) = arg(at) else { return };
                let callee = &m.programs[c.index()];
                if callee.kind != ProgramKind::Callable {
                    self.err(
                        inst.span,
                        format!(
                            "`@{}` is a {} program; only callable programs can be called",
                            callee.name,
                            callee.kind.keyword()
                        ),
                    );
                    return;
                }
                if inst.args.len() - 1 - at != callee.params.len() {
                    self.err(
                        inst.span,
                        format!(
                            "`@{}` takes {} arguments, found {}",
                            callee.name,
                            callee.params.len(),
                            inst.args.len() - 1 - at
                        ),
                    );
                }
                if callee.ret != ctrl {
                    let want = callee
                        .ret
                        .map_or("no suffix".to_string(), |t| format!("`.{}`", self.ty(t)));
                    self.err(
                        inst.span,
                        format!(
                            "`@{}` returns {}: the call needs {want}",
                            callee.name,
                            callee
                                .ret
                                .map_or("nothing".to_string(), |t| format!("`{}`", self.ty(t)))
                        ),
                    );
                }
            }
            Throw => {
                if let Operand::Imm(crate::constant::Const::Scalar(c)) = arg(0) {
                    if (c.bits as u32) < exception_codes::USER_EXCEPTION_BASE {
                        self.err(
                            inst.span,
                            format!(
                                "user exception codes start at {}; {} is reserved",
                                exception_codes::USER_EXCEPTION_BASE,
                                c.bits
                            ),
                        );
                    }
                }
            }
            Printf => {
                let Operand::Str(s) = arg(0) else { return };
                let holes = s.matches("{}").count();
                if holes != inst.args.len() - 1 {
                    self.err(
                        inst.span,
                        format!(
                            "the format has {holes} `{{}}` but {} arguments follow",
                            inst.args.len() - 1
                        ),
                    );
                }
            }
            Trace => {
                let Operand::RayType(rt) = arg(3) else { return };
                let Operand::Reg(r) = arg(6) else { return };
                let decl = &m.ray_types[rt.index()];
                if p.reg_type(*r) != Type::Struct(decl.payload) {
                    self.err(
                        inst.span,
                        format!(
                            "ray type `{}` carries payload `{}`, but `%{}` has type `{}`",
                            decl.name,
                            self.ty(Type::Struct(decl.payload)),
                            p.reg_name(*r),
                            self.ty(p.reg_type(*r))
                        ),
                    );
                }
            }
            _ => {}
        }
    }
}

fn class_desc(c: TypeClass) -> &'static str {
    match c {
        TypeClass::None => "no type",
        TypeClass::OptAny | TypeClass::Any => "any type",
        TypeClass::Num => "an integer or float type",
        TypeClass::SignedNum => "a signed integer or float type",
        TypeClass::Int => "an integer type",
        TypeClass::IntOrPred => "an integer or predicate type",
        TypeClass::Float => "a float type",
        TypeClass::FloatVec => "a float vector type",
        TypeClass::Float3 => "f32x3 or f64x3",
        TypeClass::Vector => "a vector type",
        TypeClass::Scalar => "a scalar type",
        TypeClass::Convertible => "an integer or float type",
        TypeClass::RayPrecision => "f32 or f64",
        TypeClass::Struct => "a struct type",
        TypeClass::UIndex => "u32, u32x2 or u32x3",
        TypeClass::Storable => "any type but node",
        TypeClass::AtomicAdd | TypeClass::AtomicExch => "i32, u32, i64, u64 or f32",
        TypeClass::AtomicInt => "i32, u32, i64 or u64",
        TypeClass::F32Only => "f32",
    }
}

fn kind_desc(k: OperandKind) -> &'static str {
    match k {
        OperandKind::Value(_) => "a register or a constant",
        OperandKind::InOutReg => "a register",
        OperandKind::Block => "a block label",
        OperandKind::Var => "a variable",
        OperandKind::Buffer => "a buffer",
        OperandKind::Texture => "a texture",
        OperandKind::Attr => "an attribute",
        OperandKind::PayloadField => "a payload field",
        OperandKind::StructField => "a struct field",
        OperandKind::RayType => "a ray type",
        OperandKind::Semantic => "a semantic value",
        OperandKind::Xform => "a transform kind",
        OperandKind::Swizzle => "a swizzle pattern",
        OperandKind::Lane => "a lane index",
        OperandKind::Slot => "a continuation slot (a byte offset)",
        OperandKind::Scopes => "a set of scopes like `instance.material.context`",
        OperandKind::Str => "a string",
        OperandKind::Callee => "a program",
    }
}
