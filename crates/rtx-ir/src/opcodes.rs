//! The opcode table: the single source of truth for the instruction set.
//!
//! One row per instruction gives its text keyword, the controlling types it accepts, its
//! result, its operand signature, its flags and the program kinds that may use it. The
//! parser, the printer and the verifier are all driven by this table, and a test checks
//! that `ir-spec/instructions.md` documents every row.

use crate::module::ProgramKind;

/// Which controlling types (the `.T` suffix) an opcode accepts.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum TypeClass {
    /// No suffix.
    None,
    /// An optional suffix of any value type (`ret`, `call`).
    OptAny,
    /// Any value type, structs and `node` included.
    Any,
    /// Integer or float, scalar or vector.
    Num,
    /// Signed integer or float, scalar or vector.
    SignedNum,
    /// Integer, scalar or vector.
    Int,
    /// Integer or predicate, scalar or vector.
    IntOrPred,
    /// Float, scalar or vector.
    Float,
    /// Float vector.
    FloatVec,
    /// `f32x3` or `f64x3`.
    Float3,
    /// Any vector.
    Vector,
    /// Any scalar, predicates included.
    Scalar,
    /// Integer or float scalar or vector (conversions).
    Convertible,
    /// `f32` or `f64`: the precision of a ray or a hit distance.
    RayPrecision,
    /// A struct type.
    Struct,
    /// `u32`, `u32x2` or `u32x3`.
    UIndex,
    /// Element types a buffer may hold (anything but `node`).
    Storable,
    /// Atomic add: `i32 u32 i64 u64 f32`.
    AtomicAdd,
    /// Atomic min/max/cas: `i32 u32 i64 u64`.
    AtomicInt,
    /// Atomic exchange: `i32 u32 i64 u64 f32`.
    AtomicExch,
    /// `f32`, the only bounds precision.
    F32Only,
}

/// How an operand's type is derived.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum TyRule {
    /// The controlling type.
    Ctrl,
    /// The element (scalar) type of the controlling type.
    Elem,
    /// The source type suffix (`cvt.DST.SRC`).
    Src,
    Pred,
    U32,
    /// `node`.
    Node,
    /// A 3-vector of the controlling scalar type (ray origin and direction).
    Vec3OfCtrl,
    /// `f32x3` (bounds corners).
    F32x3,
    /// `u32`, `u32x2` or `u32x3` as the buffer operand's dimensionality says.
    BufIndex,
    /// `f32`, `f32x2` or `f32x3` as the texture operand's dimensionality says.
    TexCoord,
    /// The type of the struct field operand (`setfield`, `st.payload`).
    FieldTy,
    /// The type of the attribute operand.
    AttrTy,
    /// Any type; a register is required (`printf` arguments).
    AnyReg,
    /// The callee's parameter type at this position (`call`).
    Param,
}

/// The operand kinds of the signature.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum OperandKind {
    /// A register or an immediate of the given type.
    Value(TyRule),
    /// A register that is read and written in place (`trace`'s payload).
    InOutReg,
    Block,
    Var,
    Buffer,
    Texture,
    Attr,
    /// A field of the program's payload struct.
    PayloadField,
    /// A field of the controlling struct type.
    StructField,
    RayType,
    Semantic,
    Xform,
    Swizzle,
    /// A lane index `0..lanes`.
    Lane,
    /// A byte offset in the continuation frame (`cont.save`, `cont.restore`).
    Slot,
    /// A set of variable scopes (`ld.scoped`).
    Scopes,
    Str,
    Callee,
}

/// How the result type is derived; `None` means the instruction defines no register.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum ResultRule {
    None,
    Ctrl,
    /// `Ctrl` when a suffix is present, otherwise none (`call`).
    OptCtrl,
    Elem,
    Pred,
    /// The field type of the struct field operand.
    FieldTy,
    /// A vector (or scalar) of `Elem` with as many lanes as the swizzle pattern.
    Swizzled,
}

pub const TERMINATOR: u8 = 1;
/// Writes memory, changes traversal state, or talks to the host: never removed or reordered.
pub const SIDE_EFFECT: u8 = 2;
/// May suspend the program (continuations must save live registers around it).
pub const SUSPENDS: u8 = 4;

/// Set of program kinds, as a bit mask over `ProgramKind as u16`.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub struct KindSet(pub u16);

impl KindSet {
    pub const ALL: KindSet = KindSet(0x1ff);
    pub const fn of(kinds: &[ProgramKind]) -> KindSet {
        let mut m = 0u16;
        let mut i = 0;
        while i < kinds.len() {
            m |= 1 << kinds[i] as u16;
            i += 1;
        }
        KindSet(m)
    }
    pub fn contains(self, k: ProgramKind) -> bool {
        self.0 & (1 << k as u16) != 0
    }
    pub fn iter(self) -> impl Iterator<Item = ProgramKind> {
        ProgramKind::ALL
            .into_iter()
            .filter(move |k| self.contains(*k))
    }
}

/// One row of the table.
#[derive(Debug)]
pub struct OpInfo {
    pub keyword: &'static str,
    pub types: TypeClass,
    /// The class of the second suffix, for the two-type conversions.
    pub src_types: Option<TypeClass>,
    pub result: ResultRule,
    pub operands: &'static [OperandKind],
    /// Operands of this kind may follow the fixed ones, any number of times.
    pub variadic: Option<OperandKind>,
    pub flags: u8,
    pub kinds: KindSet,
    pub summary: &'static str,
}

impl OpInfo {
    pub fn is_terminator(&self) -> bool {
        self.flags & TERMINATOR != 0
    }
    pub fn has_side_effect(&self) -> bool {
        self.flags & SIDE_EFFECT != 0
    }
    pub fn suspends(&self) -> bool {
        self.flags & SUSPENDS != 0
    }
}

use OperandKind as O;
use ProgramKind as K;
use ResultRule as R;
use TyRule as T;
use TypeClass as C;

const ALL: KindSet = KindSet::ALL;
const TRACERS: KindSet = KindSet::of(&[K::RayGen, K::ClosestHit, K::Miss]);
const HITS: KindSet = KindSet::of(&[K::ClosestHit, K::AnyHit]);
const PAYLOAD_USERS: KindSet = KindSet::of(&[K::ClosestHit, K::AnyHit, K::Miss]);
const NOT_EXCEPTION: KindSet = KindSet(KindSet::ALL.0 & !(1 << K::Exception as u16));

macro_rules! opcodes {
    ($( $variant:ident = $kw:literal, $types:expr, $src:expr, $res:expr, [$($op:expr),*], $var:expr, $flags:expr, $kinds:expr, $summary:literal; )*) => {
        /// An instruction's operation. See [`OpInfo`] and `ir-spec/instructions.md`.
        #[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
        pub enum Opcode { $($variant),* }

        /// The table, indexed by `Opcode as usize`.
        pub static OPCODES: &[OpInfo] = &[
            $(OpInfo {
                keyword: $kw,
                types: $types,
                src_types: $src,
                result: $res,
                operands: &[$($op),*],
                variadic: $var,
                flags: $flags,
                kinds: $kinds,
                summary: $summary,
            }),*
        ];

        impl Opcode {
            pub const ALL: &'static [Opcode] = &[$(Opcode::$variant),*];
        }
    };
}

opcodes! {
    // Control flow.
    Bra = "bra", C::None, None, R::None, [O::Block], None, TERMINATOR, ALL,
        "Jump to a block.";
    Cbr = "cbr", C::None, None, R::None, [O::Value(T::Pred), O::Block, O::Block], None, TERMINATOR, ALL,
        "Jump to the first block if the predicate holds, else to the second.";
    Ret = "ret", C::OptAny, None, R::None, [], Some(O::Value(T::Ctrl)), TERMINATOR, ALL,
        "Return from the program (a callable returns a value of its declared type).";
    // Data movement.
    Mov = "mov", C::Any, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Copy a value.";
    Zero = "zero", C::Any, None, R::Ctrl, [], None, 0, ALL,
        "The all-zero value of a type (false, 0, 0.0, zeroed struct fields).";
    Select = "select", C::Any, None, R::Ctrl, [O::Value(T::Pred), O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "The second operand if the predicate holds, else the third.";
    // Arithmetic, lane-wise on vectors.
    Add = "add", C::Num, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Addition (integers wrap).";
    Sub = "sub", C::Num, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Subtraction (integers wrap).";
    Mul = "mul", C::Num, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Multiplication (integers wrap, low half).";
    Div = "div", C::Num, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Division; integer division rounds toward zero, and division by zero gives 0.";
    Rem = "rem", C::Int, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Integer remainder with the sign of the dividend; remainder by zero gives 0.";
    Neg = "neg", C::SignedNum, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Negation (integers wrap).";
    Abs = "abs", C::SignedNum, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Absolute value (integers wrap: abs of the minimum is the minimum).";
    Min = "min", C::Num, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Minimum; for floats, if either operand is NaN the other is returned (IEEE minNum).";
    Max = "max", C::Num, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Maximum; for floats, if either operand is NaN the other is returned (IEEE maxNum).";
    Fma = "fma", C::Float, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Fused multiply-add a*b+c with a single rounding.";
    // Bit operations.
    And = "and", C::IntOrPred, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Bitwise and.";
    Or = "or", C::IntOrPred, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Bitwise or.";
    Xor = "xor", C::IntOrPred, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Bitwise exclusive or.";
    Not = "not", C::IntOrPred, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Bitwise complement.";
    Shl = "shl", C::Int, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Shift left; the shift amount is taken modulo the bit width.";
    Shr = "shr", C::Int, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Shift right, arithmetic for signed and logical for unsigned types; amount modulo the bit width.";
    // Comparisons on scalars.
    Eq = "eq", C::Scalar, None, R::Pred, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Equal (false if either float is NaN).";
    Ne = "ne", C::Scalar, None, R::Pred, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Not equal (true if either float is NaN).";
    Lt = "lt", C::Scalar, None, R::Pred, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Less than (ordered: false on NaN).";
    Le = "le", C::Scalar, None, R::Pred, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Less than or equal (ordered).";
    Gt = "gt", C::Scalar, None, R::Pred, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Greater than (ordered).";
    Ge = "ge", C::Scalar, None, R::Pred, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Greater than or equal (ordered).";
    // Conversions.
    Cvt = "cvt", C::Convertible, Some(C::Convertible), R::Ctrl, [O::Value(T::Src)], None, 0, ALL,
        "Convert `cvt.DST.SRC`, lane-wise: floats round to nearest even, float to integer truncates toward zero and saturates (NaN gives 0).";
    Bitcast = "bitcast", C::Convertible, Some(C::Convertible), R::Ctrl, [O::Value(T::Src)], None, 0, ALL,
        "Reinterpret the bits of a value of the same size `bitcast.DST.SRC`.";
    // Math on floats, lane-wise.
    Sqrt = "sqrt", C::Float, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Square root, correctly rounded.";
    Rsqrt = "rsqrt", C::Float, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Reciprocal square root, defined as 1/sqrt(x) with two roundings.";
    Sin = "sin", C::Float, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Sine (radians).";
    Cos = "cos", C::Float, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Cosine (radians).";
    Exp = "exp", C::Float, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Natural exponential.";
    Log = "log", C::Float, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Natural logarithm.";
    Pow = "pow", C::Float, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "x raised to the power y.";
    Floor = "floor", C::Float, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Round toward negative infinity.";
    Ceil = "ceil", C::Float, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "Round toward positive infinity.";
    // Vectors.
    Dot = "dot", C::FloatVec, None, R::Elem, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Dot product, summed left to right from lane 0 with one rounding per step.";
    Cross = "cross", C::Float3, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "Cross product of 3-vectors.";
    Length = "length", C::FloatVec, None, R::Elem, [O::Value(T::Ctrl)], None, 0, ALL,
        "Euclidean length, sqrt(dot(v, v)).";
    OffsetRay = "offset_ray", C::Float3, None, R::Ctrl, [O::Value(T::Ctrl), O::Value(T::Ctrl)], None, 0, ALL,
        "A hit point `p` moved off its surface along the normal `n` (pointing to the side the new ray leaves by), for spawning secondary rays with `tmin` 0: each coordinate stepped by `trunc(256 n)` ulps (by `n / 65536` within 1/32 of zero; for f64 by `n * 2^-45`), the method of Wachter and Binder (Ray Tracing Gems, 2019). A coordinate that is not finite stays as it is.";
    Normalize = "normalize", C::FloatVec, None, R::Ctrl, [O::Value(T::Ctrl)], None, 0, ALL,
        "v * (1 / length(v)).";
    Extract = "extract", C::Vector, None, R::Elem, [O::Value(T::Ctrl), O::Lane], None, 0, ALL,
        "One lane of a vector.";
    Insert = "insert", C::Vector, None, R::Ctrl, [O::Value(T::Ctrl), O::Lane, O::Value(T::Elem)], None, 0, ALL,
        "A copy of a vector with one lane replaced.";
    Swizzle = "swizzle", C::Vector, None, R::Swizzled, [O::Value(T::Ctrl), O::Swizzle], None, 0, ALL,
        "Lanes picked by a pattern of 1 to 4 of x, y, z, w; one lane gives a scalar.";
    Vec = "vec", C::Vector, None, R::Ctrl, [], Some(O::Value(T::Elem)), 0, ALL,
        "A vector built from one scalar per lane.";
    Splat = "splat", C::Vector, None, R::Ctrl, [O::Value(T::Elem)], None, 0, ALL,
        "A vector with every lane equal to the scalar.";
    // Structs.
    GetField = "getfield", C::Struct, None, R::FieldTy, [O::Value(T::Ctrl), O::StructField], None, 0, ALL,
        "A field of a struct value.";
    SetField = "setfield", C::Struct, None, R::Ctrl, [O::Value(T::Ctrl), O::StructField, O::Value(T::FieldTy)], None, 0, ALL,
        "A copy of a struct value with one field replaced.";
    // Buffers and textures.
    LdBuf = "ld.buf", C::Storable, None, R::Ctrl, [O::Buffer, O::Value(T::BufIndex)], None, 0, ALL,
        "Load an element of a buffer; an index out of range raises exception BUFFER_INDEX_OUT_OF_RANGE.";
    StBuf = "st.buf", C::Storable, None, R::None, [O::Buffer, O::Value(T::BufIndex), O::Value(T::Ctrl)], None, SIDE_EFFECT, ALL,
        "Store an element of a buffer; an index out of range raises exception BUFFER_INDEX_OUT_OF_RANGE.";
    BufSize = "buf.size", C::UIndex, None, R::Ctrl, [O::Buffer], None, 0, ALL,
        "The size of a buffer in elements, one lane per dimension.";
    AtomAdd = "atom.add", C::AtomicAdd, None, R::Ctrl, [O::Buffer, O::Value(T::BufIndex), O::Value(T::Ctrl)], None, SIDE_EFFECT, ALL,
        "Atomically add to an element; the result is the old value.";
    AtomMin = "atom.min", C::AtomicInt, None, R::Ctrl, [O::Buffer, O::Value(T::BufIndex), O::Value(T::Ctrl)], None, SIDE_EFFECT, ALL,
        "Atomic minimum; the result is the old value.";
    AtomMax = "atom.max", C::AtomicInt, None, R::Ctrl, [O::Buffer, O::Value(T::BufIndex), O::Value(T::Ctrl)], None, SIDE_EFFECT, ALL,
        "Atomic maximum; the result is the old value.";
    AtomExch = "atom.exch", C::AtomicExch, None, R::Ctrl, [O::Buffer, O::Value(T::BufIndex), O::Value(T::Ctrl)], None, SIDE_EFFECT, ALL,
        "Atomic exchange; the result is the old value.";
    AtomCas = "atom.cas", C::AtomicInt, None, R::Ctrl, [O::Buffer, O::Value(T::BufIndex), O::Value(T::Ctrl), O::Value(T::Ctrl)], None, SIDE_EFFECT, ALL,
        "Atomic compare-and-swap (compare, new); the result is the old value.";
    Tex = "tex", C::Storable, None, R::Ctrl, [O::Texture, O::Value(T::TexCoord)], None, 0, ALL,
        "Sample a texture sampler at float coordinates with its filter and wrap modes.";
    // Variables, attributes, payload, semantic values.
    LdVar = "ld.var", C::Any, None, R::Ctrl, [O::Var], None, 0, ALL,
        "Read a variable, resolved by name through the object scopes of the program kind.";
    LdScoped = "ld.scoped", C::Any, None, R::Ctrl, [O::Var, O::Scopes], None, 0, ALL,
        "Read a variable searching only the listed scopes, in scope-chain order: ld.var specialised to a scene.";
    LdAttr = "ld.attr", C::Any, None, R::Ctrl, [O::Attr], None, 0, HITS,
        "Read an attribute of the current (any hit) or closest (closest hit) intersection.";
    StAttr = "st.attr", C::Any, None, R::None, [O::Attr, O::Value(T::AttrTy)], None, SIDE_EFFECT, KindSet::of(&[K::Intersection]),
        "Write an attribute of the candidate intersection; kept only if it becomes the closest.";
    LdPayload = "ld.payload", C::Any, None, R::FieldTy, [O::PayloadField], None, 0, PAYLOAD_USERS,
        "Read a field of the current ray's payload.";
    StPayload = "st.payload", C::Any, None, R::None, [O::PayloadField, O::Value(T::FieldTy)], None, SIDE_EFFECT, PAYLOAD_USERS,
        "Write a field of the current ray's payload.";
    Sreg = "sreg", C::Any, None, R::Ctrl, [O::Semantic], None, 0, ALL,
        "Read a semantic value (launch index, current ray, hit distance, ...).";
    Xform = "xform", C::Float3, None, R::Ctrl, [O::Xform, O::Value(T::Ctrl)], None, 0, KindSet::of(&[K::Intersection, K::AnyHit, K::ClosestHit, K::Visit]),
        "Transform a point, vector or normal between object and world space by the current transform stack.";
    // Ray tracing intrinsics.
    Trace = "trace", C::RayPrecision, None, R::None,
        [O::Value(T::Node), O::Value(T::Vec3OfCtrl), O::Value(T::Vec3OfCtrl), O::RayType, O::Value(T::Ctrl), O::Value(T::Ctrl), O::InOutReg],
        None, SIDE_EFFECT | SUSPENDS, TRACERS,
        "Trace a ray (root, origin, direction, ray type, tmin, tmax, payload register read and written in place).";
    PotentialIntersection = "potential_intersection", C::RayPrecision, None, R::Pred, [O::Value(T::Ctrl)], None, SIDE_EFFECT, KindSet::of(&[K::Intersection]),
        "Begin a candidate hit at distance t; true if t lies in [tmin, tmax].";
    ReportIntersection = "report_intersection", C::None, None, R::Pred, [O::Value(T::U32)], None, SIDE_EFFECT | SUSPENDS, KindSet::of(&[K::Intersection]),
        "Report the candidate with a material index; runs the any hit program; true if it was accepted.";
    IgnoreIntersection = "ignore_intersection", C::None, None, R::None, [], None, TERMINATOR | SIDE_EFFECT, KindSet::of(&[K::AnyHit]),
        "Reject the current candidate and end the any hit program.";
    TerminateRay = "terminate_ray", C::None, None, R::None, [], None, TERMINATOR | SIDE_EFFECT, KindSet::of(&[K::AnyHit]),
        "Accept the candidate, stop traversal, and continue with the closest hit program.";
    Throw = "throw", C::None, None, R::None, [O::Value(T::U32)], None, TERMINATOR | SIDE_EFFECT, NOT_EXCEPTION,
        "Raise a user exception; codes are at least USER_EXCEPTION_BASE (1024).";
    Printf = "printf", C::None, None, R::None, [O::Str], Some(O::Value(T::AnyReg)), SIDE_EFFECT, ALL,
        "Print a formatted line (`{}` per argument) when printing is enabled for the launch index.";
    Visit = "visit", C::None, None, R::None, [O::Value(T::U32)], None, SIDE_EFFECT | SUSPENDS, KindSet::of(&[K::Visit]),
        "Traverse a child of the selector node.";
    ReportBounds = "report_bounds", C::F32Only, None, R::None, [O::Value(T::F32x3), O::Value(T::F32x3)], None, SIDE_EFFECT, KindSet::of(&[K::Bounds]),
        "Report the bounding box (min, max) of the current primitive.";
    ContSave = "cont.save", C::Any, None, R::None, [O::Slot, O::Value(T::Ctrl)], None, SIDE_EFFECT, ALL,
        "Save a register into the continuation frame at a byte offset, before a suspension (continuation form only).";
    ContRestore = "cont.restore", C::Any, None, R::Ctrl, [O::Slot], None, 0, ALL,
        "Read a value saved in the continuation frame, after a suspension (continuation form only); every path from the entry must save its slot first.";
    Call = "call", C::OptAny, None, R::OptCtrl, [O::Callee], Some(O::Value(T::Param)), SIDE_EFFECT | SUSPENDS, ALL,
        "Call a callable program with arguments; the suffix is its return type, if any.";
    CallIndirect = "call.indirect", C::OptAny, None, R::OptCtrl, [O::Value(T::U32), O::Callee], Some(O::Value(T::Param)), SIDE_EFFECT | SUSPENDS, ALL,
        "Call the callable whose program id is the first operand (dynamic dispatch), which must have the signature of the named callable; arguments follow.";
}

impl Opcode {
    pub fn info(self) -> &'static OpInfo {
        &OPCODES[self as usize]
    }
    pub fn keyword(self) -> &'static str {
        self.info().keyword
    }
    pub fn from_keyword(s: &str) -> Option<Opcode> {
        Opcode::ALL.iter().copied().find(|o| o.keyword() == s)
    }
}

/// Exception codes raised by the system. User codes start at [`USER_EXCEPTION_BASE`].
pub mod exception_codes {
    pub const STACK_OVERFLOW: u32 = 1;
    pub const BUFFER_INDEX_OUT_OF_RANGE: u32 = 2;
    /// `throw` with a code below [`USER_EXCEPTION_BASE`].
    pub const INVALID_USER_CODE: u32 = 3;
    /// `report_intersection` with a material index the geometry instance does not have.
    pub const MATERIAL_INDEX_OUT_OF_RANGE: u32 = 4;
    /// `call.indirect` with an id that is not a callable of the prototype's signature.
    pub const INVALID_PROGRAM_ID: u32 = 5;
    pub const USER_EXCEPTION_BASE: u32 = 1024;
}
