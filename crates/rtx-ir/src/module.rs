//! The in-memory IR: a module of declarations and programs, each program a list of
//! labelled basic blocks over typed, mutable virtual registers (PTX style, not SSA).

use crate::constant::Const;
use crate::entities::*;
use crate::opcodes::Opcode;
use crate::types::Type;

/// A byte range in the source text. Spans are debug information: they never take part in
/// equality, so `parse(print(m)) == m` compares structure only.
#[derive(Clone, Copy, Debug, Default)]
pub struct Span {
    pub start: u32,
    pub end: u32,
}

impl PartialEq for Span {
    fn eq(&self, _: &Span) -> bool {
        true
    }
}
impl Eq for Span {}

impl Span {
    pub fn new(start: usize, end: usize) -> Span {
        Span {
            start: start as u32,
            end: end as u32,
        }
    }
}

/// The nine program kinds: the paper's eight plus callable programs.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub enum ProgramKind {
    RayGen,
    Intersection,
    Bounds,
    ClosestHit,
    AnyHit,
    Miss,
    Exception,
    Visit,
    Callable,
}

impl ProgramKind {
    pub const ALL: [ProgramKind; 9] = [
        ProgramKind::RayGen,
        ProgramKind::Intersection,
        ProgramKind::Bounds,
        ProgramKind::ClosestHit,
        ProgramKind::AnyHit,
        ProgramKind::Miss,
        ProgramKind::Exception,
        ProgramKind::Visit,
        ProgramKind::Callable,
    ];
    pub fn keyword(self) -> &'static str {
        match self {
            ProgramKind::RayGen => "raygen",
            ProgramKind::Intersection => "intersection",
            ProgramKind::Bounds => "bounds",
            ProgramKind::ClosestHit => "closest_hit",
            ProgramKind::AnyHit => "any_hit",
            ProgramKind::Miss => "miss",
            ProgramKind::Exception => "exception",
            ProgramKind::Visit => "visit",
            ProgramKind::Callable => "callable",
        }
    }
    pub fn from_keyword(s: &str) -> Option<ProgramKind> {
        ProgramKind::ALL.into_iter().find(|k| k.keyword() == s)
    }
    /// "a raygen program", "an intersection program": for messages.
    pub fn described(self) -> String {
        let w = self.keyword();
        let article = if w.starts_with(['a', 'e', 'i', 'o', 'u']) {
            "an"
        } else {
            "a"
        };
        format!("{article} {w} program")
    }
    /// Kinds that run with a current ray payload and must declare its type.
    pub fn has_payload(self) -> bool {
        matches!(
            self,
            ProgramKind::ClosestHit | ProgramKind::AnyHit | ProgramKind::Miss
        )
    }
}

/// Semantic values read with `sreg`.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub enum Semantic {
    LaunchIndex,
    LaunchDim,
    RayOrigin,
    RayDirection,
    RayTmin,
    RayTmax,
    RayType,
    HitT,
    PrimitiveIndex,
    ExceptionCode,
    ExceptionDetail,
}

impl Semantic {
    pub const ALL: [Semantic; 11] = [
        Semantic::LaunchIndex,
        Semantic::LaunchDim,
        Semantic::RayOrigin,
        Semantic::RayDirection,
        Semantic::RayTmin,
        Semantic::RayTmax,
        Semantic::RayType,
        Semantic::HitT,
        Semantic::PrimitiveIndex,
        Semantic::ExceptionCode,
        Semantic::ExceptionDetail,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Semantic::LaunchIndex => "launch_index",
            Semantic::LaunchDim => "launch_dim",
            Semantic::RayOrigin => "ray_origin",
            Semantic::RayDirection => "ray_direction",
            Semantic::RayTmin => "ray_tmin",
            Semantic::RayTmax => "ray_tmax",
            Semantic::RayType => "ray_type",
            Semantic::HitT => "hit_t",
            Semantic::PrimitiveIndex => "primitive_index",
            Semantic::ExceptionCode => "exception_code",
            Semantic::ExceptionDetail => "exception_detail",
        }
    }
    pub fn from_name(s: &str) -> Option<Semantic> {
        Semantic::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// The direction and kind of a transform intrinsic.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub enum XformKind {
    PointToWorld,
    VectorToWorld,
    NormalToWorld,
    PointToObject,
    VectorToObject,
    NormalToObject,
}

impl XformKind {
    pub const ALL: [XformKind; 6] = [
        XformKind::PointToWorld,
        XformKind::VectorToWorld,
        XformKind::NormalToWorld,
        XformKind::PointToObject,
        XformKind::VectorToObject,
        XformKind::NormalToObject,
    ];
    pub fn name(self) -> &'static str {
        match self {
            XformKind::PointToWorld => "point_to_world",
            XformKind::VectorToWorld => "vector_to_world",
            XformKind::NormalToWorld => "normal_to_world",
            XformKind::PointToObject => "point_to_object",
            XformKind::VectorToObject => "vector_to_object",
            XformKind::NormalToObject => "normal_to_object",
        }
    }
    pub fn from_name(s: &str) -> Option<XformKind> {
        XformKind::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// A swizzle pattern: 1 to 4 lane indices.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub struct Swizzle {
    pub lanes: [u8; 4],
    pub len: u8,
}

impl Swizzle {
    pub fn lanes(&self) -> &[u8] {
        &self.lanes[..self.len as usize]
    }
}

#[derive(Clone, PartialEq, Debug)]
pub enum Operand {
    Reg(Reg),
    Imm(Const),
    Block(Block),
    Var(VarId),
    Buffer(BufferId),
    Texture(TextureId),
    Attr(AttrId),
    /// A field index of the relevant struct (payload or controlling struct type).
    Field(u32),
    RayType(RayTypeId),
    Semantic(Semantic),
    Xform(XformKind),
    Swizzle(Swizzle),
    Lane(u8),
    /// A byte offset in the program's continuation frame.
    Slot(u32),
    /// The scopes `ld.scoped` searches.
    Scopes(ScopeSet),
    Str(String),
    Callee(ProgId),
}

#[derive(Clone, PartialEq, Debug)]
pub struct Inst {
    pub opcode: Opcode,
    /// The controlling type (`.T` suffix).
    pub ty: Option<Type>,
    /// The source type of conversions (`cvt.DST.SRC`).
    pub src_ty: Option<Type>,
    pub dst: Option<Reg>,
    pub args: Vec<Operand>,
    pub span: Span,
}

impl Inst {
    pub fn reg_args(&self) -> impl Iterator<Item = Reg> + '_ {
        self.args.iter().filter_map(|a| match a {
            Operand::Reg(r) => Some(*r),
            _ => None,
        })
    }

    /// Registers this instruction writes: the destination, and `trace`'s in-out payload.
    pub fn defs(&self) -> impl Iterator<Item = Reg> + '_ {
        let inout = match self.opcode {
            Opcode::Trace => match self.args.last() {
                Some(Operand::Reg(r)) => Some(*r),
                _ => None,
            },
            _ => None,
        };
        self.dst.into_iter().chain(inout)
    }

    pub fn successors(&self) -> impl Iterator<Item = Block> + '_ {
        self.args.iter().filter_map(|a| match a {
            Operand::Block(b) => Some(*b),
            _ => None,
        })
    }
}

#[derive(Clone, PartialEq, Debug)]
pub struct BlockData {
    pub name: String,
    pub insts: Vec<Inst>,
    pub span: Span,
}

#[derive(Clone, PartialEq, Debug)]
pub struct RegDecl {
    pub name: String,
    pub ty: Type,
    pub span: Span,
}

#[derive(Clone, PartialEq, Debug)]
pub struct Program {
    pub name: String,
    pub kind: ProgramKind,
    /// The payload struct of hit and miss programs.
    pub payload: Option<StructId>,
    /// Parameter registers of callable programs, in order.
    pub params: Vec<Reg>,
    /// The return type of callable programs.
    pub ret: Option<Type>,
    /// Continuation form (`continuation N` in the header): the program was split at its
    /// suspension points, every suspension clobbers every register but the one it writes,
    /// and `cont.save`/`cont.restore` keep values in an N-byte frame across it.
    pub continuation: Option<u32>,
    pub regs: Vec<RegDecl>,
    /// Blocks in layout order; the first is the entry.
    pub blocks: Vec<BlockData>,
    pub span: Span,
}

impl Module {
    /// Whether callables `a` and `b` take the same parameter types and return the same type:
    /// the rule a `call.indirect` target must meet against its prototype.
    pub fn same_signature(&self, a: ProgId, b: ProgId) -> bool {
        let (p, q) = (self.program(a), self.program(b));
        let types = |x: &Program| x.params.iter().map(|r| x.reg_type(*r)).collect::<Vec<_>>();
        p.kind == ProgramKind::Callable
            && q.kind == ProgramKind::Callable
            && p.ret == q.ret
            && types(p) == types(q)
    }

    /// The callable a `call.indirect` of prototype `proto` reaches with program id `id`, if
    /// `id` names a callable of that signature.
    pub fn indirect_target(&self, proto: ProgId, id: u32) -> Option<ProgId> {
        let p = ProgId::new(id as usize);
        ((id as usize) < self.programs.len() && self.same_signature(proto, p)).then_some(p)
    }

    /// Every callable a `call.indirect` of prototype `proto` may reach.
    pub fn indirect_targets(&self, proto: ProgId) -> impl Iterator<Item = ProgId> + '_ {
        (0..self.programs.len())
            .map(ProgId::new)
            .filter(move |&p| self.same_signature(proto, p))
    }
}

impl Program {
    pub fn reg_type(&self, r: Reg) -> Type {
        self.regs[r.index()].ty
    }
    pub fn reg_name(&self, r: Reg) -> &str {
        &self.regs[r.index()].name
    }
    pub fn block(&self, b: Block) -> &BlockData {
        &self.blocks[b.index()]
    }
    pub fn entry(&self) -> Block {
        Block(0)
    }
    pub fn find_reg(&self, name: &str) -> Option<Reg> {
        self.regs.iter().position(|r| r.name == name).map(Reg::new)
    }
}

#[derive(Clone, PartialEq, Debug)]
pub struct StructField {
    pub name: String,
    pub ty: Type,
}

#[derive(Clone, PartialEq, Debug)]
pub struct StructDecl {
    pub name: String,
    pub fields: Vec<StructField>,
    pub span: Span,
}

impl StructDecl {
    pub fn field(&self, name: &str) -> Option<u32> {
        self.fields
            .iter()
            .position(|f| f.name == name)
            .map(|i| i as u32)
    }
}

#[derive(Clone, PartialEq, Debug)]
pub struct RayTypeDecl {
    pub name: String,
    /// The ray type index the host binds materials and miss programs to.
    pub index: u32,
    pub payload: StructId,
    pub span: Span,
}

#[derive(Clone, PartialEq, Debug)]
pub struct VarDecl {
    pub name: String,
    pub ty: Type,
    pub span: Span,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Access {
    Read,
    Write,
    ReadWrite,
}

impl Access {
    pub fn keyword(self) -> &'static str {
        match self {
            Access::Read => "read",
            Access::Write => "write",
            Access::ReadWrite => "read_write",
        }
    }
    pub fn from_keyword(s: &str) -> Option<Access> {
        [Access::Read, Access::Write, Access::ReadWrite]
            .into_iter()
            .find(|a| a.keyword() == s)
    }
    pub fn can_read(self) -> bool {
        self != Access::Write
    }
    pub fn can_write(self) -> bool {
        self != Access::Read
    }
}

#[derive(Clone, PartialEq, Debug)]
pub struct BufferDecl {
    pub name: String,
    pub elem: Type,
    /// 1, 2 or 3.
    pub dims: u8,
    pub access: Access,
    pub span: Span,
}

#[derive(Clone, PartialEq, Debug)]
pub struct TextureDecl {
    pub name: String,
    /// `f32`, `f32x2` or `f32x4`.
    pub elem: Type,
    /// 1, 2 or 3.
    pub dims: u8,
    pub span: Span,
}

#[derive(Clone, PartialEq, Debug)]
pub struct AttrDecl {
    pub name: String,
    pub ty: Type,
    pub span: Span,
}

#[derive(Clone, PartialEq, Debug, Default)]
pub struct Module {
    pub structs: Vec<StructDecl>,
    pub ray_types: Vec<RayTypeDecl>,
    pub variables: Vec<VarDecl>,
    pub buffers: Vec<BufferDecl>,
    pub textures: Vec<TextureDecl>,
    pub attributes: Vec<AttrDecl>,
    pub programs: Vec<Program>,
    /// Source comments, kept so that `rtxc fmt` loses nothing. Passes may leave them stale.
    pub comments: Comments,
}

impl Module {
    pub fn program(&self, p: ProgId) -> &Program {
        &self.programs[p.index()]
    }
    pub fn find_program(&self, name: &str) -> Option<ProgId> {
        self.programs
            .iter()
            .position(|p| p.name == name)
            .map(ProgId::new)
    }
    pub fn find_struct(&self, name: &str) -> Option<StructId> {
        self.structs
            .iter()
            .position(|p| p.name == name)
            .map(StructId::new)
    }
    pub fn find_var(&self, name: &str) -> Option<VarId> {
        self.variables
            .iter()
            .position(|p| p.name == name)
            .map(VarId::new)
    }
    pub fn find_buffer(&self, name: &str) -> Option<BufferId> {
        self.buffers
            .iter()
            .position(|p| p.name == name)
            .map(BufferId::new)
    }
    pub fn find_texture(&self, name: &str) -> Option<TextureId> {
        self.textures
            .iter()
            .position(|p| p.name == name)
            .map(TextureId::new)
    }
    pub fn find_attr(&self, name: &str) -> Option<AttrId> {
        self.attributes
            .iter()
            .position(|p| p.name == name)
            .map(AttrId::new)
    }
    pub fn find_ray_type(&self, name: &str) -> Option<RayTypeId> {
        self.ray_types
            .iter()
            .position(|p| p.name == name)
            .map(RayTypeId::new)
    }
    pub fn struct_decl(&self, s: StructId) -> &StructDecl {
        &self.structs[s.index()]
    }

    /// The text name of a type (`f32x3`, a struct's name, `node`).
    pub fn type_name(&self, ty: Type) -> String {
        match ty {
            Type::Scalar(s) => s.name().to_string(),
            Type::Vector(s, n) => format!("{}x{}", s.name(), n),
            Type::Node => "node".to_string(),
            Type::Struct(s) => match self.structs.get(s.index()) {
                Some(d) => d.name.clone(),
                None => format!("<bad struct {}>", s.0),
            },
        }
    }

    /// Parses a type name, looking up struct names in this module.
    pub fn parse_type(&self, s: &str) -> Option<Type> {
        crate::types::parse_builtin_type(s).or_else(|| self.find_struct(s).map(Type::Struct))
    }
}

/// What a comment is attached to, so that formatting keeps every comment the user wrote.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, PartialOrd, Ord)]
pub enum Anchor {
    Struct(u32),
    RayType(u32),
    Var(u32),
    Buffer(u32),
    Texture(u32),
    Attr(u32),
    Program(u32),
    /// A register declaration line: (program, register).
    Reg(u32, u32),
    /// A block label: (program, block).
    Block(u32, u32),
    /// An instruction: (program, block, index in block).
    Inst(u32, u32, u32),
    /// Before the closing brace of a program.
    ProgramEnd(u32),
    /// After everything else.
    ModuleEnd,
}

/// Comments of the source, attached to the entity that follows them (`leading`) or that
/// shares their line (`trailing`). The text is what followed the `;`, verbatim.
#[derive(Clone, PartialEq, Debug, Default)]
pub struct Comments {
    pub leading: std::collections::BTreeMap<Anchor, Vec<String>>,
    pub trailing: std::collections::BTreeMap<Anchor, String>,
}

/// A set of variable scopes, searched in the order of [`ScopeSet::ORDER`] (the scope chain of
/// `ir-spec/README.md`). Written as names joined by dots: `instance.material.context`.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub struct ScopeSet(pub u8);

impl ScopeSet {
    pub const PROGRAM: u8 = 1;
    pub const INSTANCE: u8 = 2;
    pub const MATERIAL: u8 = 4;
    pub const GEOMETRY: u8 = 8;
    pub const NODE: u8 = 16;
    pub const CONTEXT: u8 = 32;
    /// Every scope: what `ld.var` searches.
    pub const ALL: ScopeSet = ScopeSet(63);
    pub const ORDER: [(u8, &'static str); 6] = [
        (ScopeSet::PROGRAM, "program"),
        (ScopeSet::INSTANCE, "instance"),
        (ScopeSet::MATERIAL, "material"),
        (ScopeSet::GEOMETRY, "geometry"),
        (ScopeSet::NODE, "node"),
        (ScopeSet::CONTEXT, "context"),
    ];
    pub fn contains(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
    pub fn parse(s: &str) -> Option<ScopeSet> {
        let mut bits = 0u8;
        for part in s.split('.') {
            let (b, _) = ScopeSet::ORDER.iter().find(|(_, n)| *n == part)?;
            if bits & b != 0 {
                return None;
            }
            bits |= b;
        }
        Some(ScopeSet(bits))
    }
    pub fn name(self) -> String {
        ScopeSet::ORDER
            .iter()
            .filter(|(b, _)| self.contains(*b))
            .map(|(_, n)| *n)
            .collect::<Vec<_>>()
            .join(".")
    }
}
