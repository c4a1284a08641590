//! Runtime values and the exact arithmetic the IR specifies. Every executor must agree with
//! these definitions bit for bit, so each operation is written out rather than left to
//! whatever the host libm or instruction selection happens to do (except the transcendental
//! functions, which are Rust's `std` and documented as such).

use rtx_ir::{Const, ScalarConst, ScalarType, Type};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scalar {
    Pred(bool),
    I32(i32),
    U32(u32),
    I64(i64),
    U64(u64),
    F32(f32),
    F64(f64),
}

#[derive(Clone, Debug)]
pub enum Value {
    S(Scalar),
    /// 2 to 4 lanes of one scalar type.
    V([Scalar; 4], u8),
    Struct(Vec<Value>),
    /// A scene node handle, meaningful to the host.
    Node(u32),
}

/// Values compare by their active lanes (the padding of short vectors is not part of them).
impl PartialEq for Value {
    fn eq(&self, other: &Value) -> bool {
        match (self, other) {
            (Value::S(a), Value::S(b)) => a == b,
            (Value::V(a, n), Value::V(b, k)) => n == k && a[..*n as usize] == b[..*k as usize],
            (Value::Struct(a), Value::Struct(b)) => a == b,
            (Value::Node(a), Value::Node(b)) => a == b,
            _ => false,
        }
    }
}

impl Scalar {
    pub fn ty(self) -> ScalarType {
        match self {
            Scalar::Pred(_) => ScalarType::Pred,
            Scalar::I32(_) => ScalarType::I32,
            Scalar::U32(_) => ScalarType::U32,
            Scalar::I64(_) => ScalarType::I64,
            Scalar::U64(_) => ScalarType::U64,
            Scalar::F32(_) => ScalarType::F32,
            Scalar::F64(_) => ScalarType::F64,
        }
    }
    pub fn zero(t: ScalarType) -> Scalar {
        Scalar::from_bits(t, 0)
    }
    pub fn from_bits(t: ScalarType, bits: u64) -> Scalar {
        match t {
            ScalarType::Pred => Scalar::Pred(bits != 0),
            ScalarType::I32 => Scalar::I32(bits as u32 as i32),
            ScalarType::U32 => Scalar::U32(bits as u32),
            ScalarType::I64 => Scalar::I64(bits as i64),
            ScalarType::U64 => Scalar::U64(bits),
            ScalarType::F32 => Scalar::F32(f32::from_bits(bits as u32)),
            ScalarType::F64 => Scalar::F64(f64::from_bits(bits)),
        }
    }
    pub fn bits(self) -> u64 {
        match self {
            Scalar::Pred(b) => b as u64,
            Scalar::I32(v) => v as u32 as u64,
            Scalar::U32(v) => v as u64,
            Scalar::I64(v) => v as u64,
            Scalar::U64(v) => v,
            Scalar::F32(v) => v.to_bits() as u64,
            Scalar::F64(v) => v.to_bits(),
        }
    }
    /// As f64 (exact for f32 and for integers up to 2^53).
    pub fn as_f64(self) -> f64 {
        match self {
            Scalar::Pred(b) => b as u8 as f64,
            Scalar::I32(v) => v as f64,
            Scalar::U32(v) => v as f64,
            Scalar::I64(v) => v as f64,
            Scalar::U64(v) => v as f64,
            Scalar::F32(v) => v as f64,
            Scalar::F64(v) => v,
        }
    }
    pub fn as_u32(self) -> u32 {
        match self {
            Scalar::U32(v) => v,
            other => other.bits() as u32,
        }
    }
}

impl Value {
    pub fn zero(ty: Type, structs: &[rtx_ir::StructDecl]) -> Value {
        match ty {
            Type::Scalar(s) => Value::S(Scalar::zero(s)),
            Type::Vector(s, n) => Value::V([Scalar::zero(s); 4], n),
            Type::Struct(id) => Value::Struct(
                structs[id.index()]
                    .fields
                    .iter()
                    .map(|f| Value::zero(f.ty, structs))
                    .collect(),
            ),
            Type::Node => Value::Node(0),
        }
    }
    pub fn from_const(c: &Const) -> Value {
        let s = |c: &ScalarConst| Scalar::from_bits(c.ty, c.bits);
        match c {
            Const::Scalar(c) => Value::S(s(c)),
            Const::Vector(v) => {
                let mut lanes = [s(&v[0]); 4];
                for (i, c) in v.iter().enumerate() {
                    lanes[i] = s(c);
                }
                Value::V(lanes, v.len() as u8)
            }
        }
    }
    /// The immediate for a value, when the text form has one (scalars and vectors); the
    /// inverse of [`Value::from_const`].
    pub fn to_const(&self) -> Option<Const> {
        let sc = |s: &Scalar| ScalarConst {
            ty: s.ty(),
            bits: s.bits(),
        };
        match self {
            Value::S(s) => Some(Const::Scalar(sc(s))),
            Value::V(..) => Some(Const::Vector(self.lanes().iter().map(sc).collect())),
            _ => None,
        }
    }
    pub fn f32x3(v: [f32; 3]) -> Value {
        Value::V(
            [
                Scalar::F32(v[0]),
                Scalar::F32(v[1]),
                Scalar::F32(v[2]),
                Scalar::F32(0.0),
            ],
            3,
        )
    }
    /// The lanes of a scalar (one) or vector.
    pub fn lanes(&self) -> &[Scalar] {
        match self {
            Value::S(s) => std::slice::from_ref(s),
            Value::V(l, n) => &l[..*n as usize],
            _ => &[],
        }
    }
    pub fn scalar(&self) -> Scalar {
        match self {
            Value::S(s) => *s,
            Value::V(l, _) => l[0],
            _ => Scalar::U32(0),
        }
    }
    pub fn from_lanes(lanes: &[Scalar]) -> Value {
        if lanes.len() == 1 {
            return Value::S(lanes[0]);
        }
        // Unused lanes are zero, so that equal vectors compare equal.
        let mut l = [Scalar::zero(lanes[0].ty()); 4];
        l[..lanes.len()].copy_from_slice(lanes);
        Value::V(l, lanes.len() as u8)
    }
    pub fn map(&self, f: impl Fn(Scalar) -> Scalar) -> Value {
        match self {
            Value::S(s) => Value::S(f(*s)),
            Value::V(l, n) => {
                let mut out = *l;
                for x in out.iter_mut().take(*n as usize) {
                    *x = f(*x);
                }
                Value::V(out, *n)
            }
            other => other.clone(),
        }
    }
    pub fn zip(&self, b: &Value, f: impl Fn(Scalar, Scalar) -> Scalar) -> Value {
        match (self, b) {
            (Value::S(x), Value::S(y)) => Value::S(f(*x, *y)),
            (Value::V(x, n), Value::V(y, _)) => {
                let mut out = *x;
                for i in 0..*n as usize {
                    out[i] = f(x[i], y[i]);
                }
                Value::V(out, *n)
            }
            (other, _) => other.clone(),
        }
    }
    pub fn as_pred(&self) -> bool {
        matches!(self, Value::S(Scalar::Pred(true)))
    }
    pub fn as_u32(&self) -> u32 {
        self.scalar().as_u32()
    }
    /// A buffer or launch index as three coordinates (unused ones zero).
    pub fn as_index3(&self) -> [u32; 3] {
        let mut out = [0; 3];
        for (i, l) in self.lanes().iter().enumerate().take(3) {
            out[i] = l.as_u32();
        }
        out
    }
    pub fn as_f64x3(&self) -> [f64; 3] {
        let l = self.lanes();
        [l[0].as_f64(), l[1].as_f64(), l[2].as_f64()]
    }
}

/// A `printf` line: `format` with each `{}` replaced by the next value's [`display`] (the
/// one rule every executor prints by).
pub fn format_printf(format: &str, values: &[Value]) -> String {
    let mut out = String::new();
    let mut parts = format.split("{}");
    out.push_str(parts.next().unwrap_or(""));
    for (k, part) in parts.enumerate() {
        if let Some(v) = values.get(k) {
            out.push_str(&display(v));
        }
        out.push_str(part);
    }
    out
}

/// Writes a value for `printf` and buffer dumps: scalars plainly, vectors as `<a, b>`,
/// structs as `{a, b}`. Floats use the shortest round-trip form.
pub fn display(v: &Value) -> String {
    fn scalar(s: Scalar) -> String {
        match s {
            Scalar::Pred(b) => b.to_string(),
            Scalar::I32(v) => v.to_string(),
            Scalar::U32(v) => v.to_string(),
            Scalar::I64(v) => v.to_string(),
            Scalar::U64(v) => v.to_string(),
            Scalar::F32(v) => format!("{v:?}"),
            Scalar::F64(v) => format!("{v:?}"),
        }
    }
    match v {
        Value::S(s) => scalar(*s),
        Value::V(..) => format!(
            "<{}>",
            v.lanes()
                .iter()
                .map(|s| scalar(*s))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        Value::Struct(f) => format!(
            "{{{}}}",
            f.iter().map(display).collect::<Vec<_>>().join(", ")
        ),
        Value::Node(n) => format!("node({n})"),
    }
}

macro_rules! int_arm {
    ($a:expr, $b:expr, $f:ident) => {
        match ($a, $b) {
            (Scalar::I32(x), Scalar::I32(y)) => Scalar::I32($f!(x, y)),
            (Scalar::U32(x), Scalar::U32(y)) => Scalar::U32($f!(x, y)),
            (Scalar::I64(x), Scalar::I64(y)) => Scalar::I64($f!(x, y)),
            (Scalar::U64(x), Scalar::U64(y)) => Scalar::U64($f!(x, y)),
            (x, _) => x,
        }
    };
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Rem,
    Min,
    Max,
    And,
    Or,
    Xor,
    Shl,
    Shr,
    Pow,
    /// `offset_ray`, one coordinate: the point coordinate moved along the normal's.
    OffsetRay,
}

/// One coordinate of `offset_ray` in f32 (Wächter and Binder, Ray Tracing Gems, 2019): `p`
/// stepped by `trunc(256 n)` units in the last place, away from zero when `n` points away
/// from zero; within 1/32 of zero, where ulps are too fine, by `n / 65536`. The normal's
/// coordinate is clamped to [-1, 1] (a unit normal's are), so no step exceeds 256 ulps; a
/// point coordinate that is not finite is returned as it is (canonical if NaN).
pub fn offset_ray_f32(p: f32, n: f32) -> f32 {
    let n = n.clamp(-1.0, 1.0);
    if !p.is_finite() {
        return canon32(p);
    }
    if p.abs() < 1.0 / 32.0 {
        return canon32(p + n * (1.0 / 65536.0));
    }
    // Saturating, and 0 for a NaN normal (Rust's `as`, which the JIT calls too).
    let step = (256.0 * n) as i32;
    let step = if p < 0.0 { step.wrapping_neg() } else { step };
    canon32(f32::from_bits(
        (p.to_bits() as i32).wrapping_add(step) as u32
    ))
}

/// [`offset_ray_f32`] for f64 coordinates: the same step in f64 ulps, and `n * 2^-45`
/// near zero (the f32 scale shifted by the 29 extra bits of the significand).
pub fn offset_ray_f64(p: f64, n: f64) -> f64 {
    let n = n.clamp(-1.0, 1.0);
    if !p.is_finite() {
        return canon64(p);
    }
    if p.abs() < 1.0 / 32.0 {
        return canon64(p + n * (1.0 / 35_184_372_088_832.0));
    }
    let step = (256.0 * n) as i64;
    let step = if p < 0.0 { step.wrapping_neg() } else { step };
    canon64(f64::from_bits(
        (p.to_bits() as i64).wrapping_add(step) as u64
    ))
}

/// The canonical quiet NaN of each float type: what every arithmetic operation that computes
/// a NaN returns (`ir-spec/semantics.md`), so that NaN bits do not depend on which operand
/// the hardware or a compiler's operand order happened to propagate.
pub const CANONICAL_NAN_F32: u32 = 0x7fc0_0000;
pub const CANONICAL_NAN_F64: u64 = 0x7ff8_0000_0000_0000;

// On the bits: LLVM treats NaN payloads as unspecified and may fold a float-typed
// `if x.is_nan() { NAN } else { x }` into `x`.
fn canon32(x: f32) -> f32 {
    if x.to_bits() & 0x7fff_ffff > 0x7f80_0000 {
        f32::from_bits(CANONICAL_NAN_F32)
    } else {
        x
    }
}
fn canon64(x: f64) -> f64 {
    if x.to_bits() & 0x7fff_ffff_ffff_ffff > 0x7ff0_0000_0000_0000 {
        f64::from_bits(CANONICAL_NAN_F64)
    } else {
        x
    }
}

/// IEEE minNum with a fixed answer for equal operands (the first), so zeros are deterministic.
fn fmin<T: PartialOrd + Copy>(a: T, b: T, a_nan: bool, b_nan: bool) -> T {
    if a_nan || !b_nan && b < a {
        b
    } else {
        a
    }
}
fn fmax<T: PartialOrd + Copy>(a: T, b: T, a_nan: bool, b_nan: bool) -> T {
    if a_nan || !b_nan && b > a {
        b
    } else {
        a
    }
}

pub fn binop(op: BinOp, a: Scalar, b: Scalar) -> Scalar {
    use BinOp::*;
    macro_rules! add {
        ($x:expr, $y:expr) => {
            $x.wrapping_add($y)
        };
    }
    macro_rules! sub {
        ($x:expr, $y:expr) => {
            $x.wrapping_sub($y)
        };
    }
    macro_rules! mul {
        ($x:expr, $y:expr) => {
            $x.wrapping_mul($y)
        };
    }
    macro_rules! div {
        ($x:expr, $y:expr) => {
            if $y == 0 {
                0
            } else {
                $x.wrapping_div($y)
            }
        };
    }
    macro_rules! rem {
        ($x:expr, $y:expr) => {
            if $y == 0 {
                0
            } else {
                $x.wrapping_rem($y)
            }
        };
    }
    macro_rules! min {
        ($x:expr, $y:expr) => {
            $x.min($y)
        };
    }
    macro_rules! max {
        ($x:expr, $y:expr) => {
            $x.max($y)
        };
    }
    macro_rules! and {
        ($x:expr, $y:expr) => {
            $x & $y
        };
    }
    macro_rules! or {
        ($x:expr, $y:expr) => {
            $x | $y
        };
    }
    macro_rules! xor {
        ($x:expr, $y:expr) => {
            $x ^ $y
        };
    }
    macro_rules! shl {
        ($x:expr, $y:expr) => {
            $x.wrapping_shl($y as u32)
        };
    }
    macro_rules! shr {
        ($x:expr, $y:expr) => {
            $x.wrapping_shr($y as u32)
        };
    }
    match (a, b) {
        // Min and max select an operand, so they keep its bits; arithmetic canonicalises.
        (Scalar::F32(x), Scalar::F32(y)) => Scalar::F32(match op {
            Add => canon32(x + y),
            Sub => canon32(x - y),
            Mul => canon32(x * y),
            Div => canon32(x / y),
            Min => fmin(x, y, x.is_nan(), y.is_nan()),
            Max => fmax(x, y, x.is_nan(), y.is_nan()),
            Pow => canon32(x.powf(y)),
            OffsetRay => offset_ray_f32(x, y),
            _ => x,
        }),
        (Scalar::F64(x), Scalar::F64(y)) => Scalar::F64(match op {
            Add => canon64(x + y),
            Sub => canon64(x - y),
            Mul => canon64(x * y),
            Div => canon64(x / y),
            Min => fmin(x, y, x.is_nan(), y.is_nan()),
            Max => fmax(x, y, x.is_nan(), y.is_nan()),
            Pow => canon64(x.powf(y)),
            OffsetRay => offset_ray_f64(x, y),
            _ => x,
        }),
        (Scalar::Pred(x), Scalar::Pred(y)) => Scalar::Pred(match op {
            And => x & y,
            Or => x | y,
            Xor => x ^ y,
            _ => x,
        }),
        _ => match op {
            Add => int_arm!(a, b, add),
            Sub => int_arm!(a, b, sub),
            Mul => int_arm!(a, b, mul),
            Div => int_arm!(a, b, div),
            Rem => int_arm!(a, b, rem),
            Min => int_arm!(a, b, min),
            Max => int_arm!(a, b, max),
            And => int_arm!(a, b, and),
            Or => int_arm!(a, b, or),
            Xor => int_arm!(a, b, xor),
            Shl => int_arm!(a, b, shl),
            Shr => int_arm!(a, b, shr),
            Pow | OffsetRay => a,
        },
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum UnOp {
    Neg,
    Abs,
    Not,
    Sqrt,
    Rsqrt,
    Sin,
    Cos,
    Exp,
    Log,
    Floor,
    Ceil,
}

// Neg and abs change the sign bit only (a NaN keeps its payload); the rest canonicalise.
macro_rules! float_unop {
    ($name:ident, $t:ty, $canon:ident) => {
        /// [`unop`] on a float of this type, for callers that hold one (the JIT's host
        /// calls for transcendental functions).
        pub fn $name(op: UnOp, x: $t) -> $t {
            use UnOp::*;
            match op {
                Neg => -x,
                Abs => x.abs(),
                Sqrt => $canon(x.sqrt()),
                Rsqrt => $canon(1.0 / $canon(x.sqrt())),
                Sin => $canon(x.sin()),
                Cos => $canon(x.cos()),
                Exp => $canon(x.exp()),
                Log => $canon(x.ln()),
                Floor => $canon(x.floor()),
                Ceil => $canon(x.ceil()),
                Not => x,
            }
        }
    };
}
float_unop!(unop_f32, f32, canon32);
float_unop!(unop_f64, f64, canon64);

pub fn unop(op: UnOp, a: Scalar) -> Scalar {
    use UnOp::*;
    match a {
        Scalar::F32(x) => Scalar::F32(unop_f32(op, x)),
        Scalar::F64(x) => Scalar::F64(unop_f64(op, x)),
        Scalar::Pred(x) => Scalar::Pred(if op == Not { !x } else { x }),
        Scalar::I32(x) => Scalar::I32(match op {
            Neg => x.wrapping_neg(),
            Abs => x.wrapping_abs(),
            Not => !x,
            _ => x,
        }),
        Scalar::I64(x) => Scalar::I64(match op {
            Neg => x.wrapping_neg(),
            Abs => x.wrapping_abs(),
            Not => !x,
            _ => x,
        }),
        Scalar::U32(x) => Scalar::U32(if op == Not { !x } else { x }),
        Scalar::U64(x) => Scalar::U64(if op == Not { !x } else { x }),
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum CmpOp {
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
}

pub fn compare(op: CmpOp, a: Scalar, b: Scalar) -> bool {
    fn cmp<T: PartialOrd>(op: CmpOp, x: T, y: T) -> bool {
        match op {
            CmpOp::Eq => x == y,
            CmpOp::Ne => x != y,
            CmpOp::Lt => x < y,
            CmpOp::Le => x <= y,
            CmpOp::Gt => x > y,
            CmpOp::Ge => x >= y,
        }
    }
    match (a, b) {
        (Scalar::Pred(x), Scalar::Pred(y)) => cmp(op, x, y),
        (Scalar::I32(x), Scalar::I32(y)) => cmp(op, x, y),
        (Scalar::U32(x), Scalar::U32(y)) => cmp(op, x, y),
        (Scalar::I64(x), Scalar::I64(y)) => cmp(op, x, y),
        (Scalar::U64(x), Scalar::U64(y)) => cmp(op, x, y),
        (Scalar::F32(x), Scalar::F32(y)) => cmp(op, x, y),
        (Scalar::F64(x), Scalar::F64(y)) => cmp(op, x, y),
        _ => false,
    }
}

pub fn fma(a: Scalar, b: Scalar, c: Scalar) -> Scalar {
    match (a, b, c) {
        (Scalar::F32(x), Scalar::F32(y), Scalar::F32(z)) => Scalar::F32(canon32(x.mul_add(y, z))),
        (Scalar::F64(x), Scalar::F64(y), Scalar::F64(z)) => Scalar::F64(canon64(x.mul_add(y, z))),
        (x, _, _) => x,
    }
}

/// `cvt`: Rust `as` semantics, which are the IR's: round to nearest even between floats and
/// from integers, truncate and saturate from float to integer (NaN to 0), wrap between integers.
pub fn convert(a: Scalar, to: ScalarType) -> Scalar {
    macro_rules! to {
        ($v:expr) => {
            match to {
                ScalarType::I32 => Scalar::I32($v as i32),
                ScalarType::U32 => Scalar::U32($v as u32),
                ScalarType::I64 => Scalar::I64($v as i64),
                ScalarType::U64 => Scalar::U64($v as u64),
                ScalarType::F32 => Scalar::F32(canon32($v as f32)),
                ScalarType::F64 => Scalar::F64(canon64($v as f64)),
                ScalarType::Pred => Scalar::Pred(($v as f64) != 0.0),
            }
        };
    }
    match a {
        Scalar::Pred(b) => to!(b as u8),
        Scalar::I32(v) => to!(v),
        Scalar::U32(v) => to!(v),
        Scalar::I64(v) => to!(v),
        Scalar::U64(v) => to!(v),
        Scalar::F32(v) => to!(v),
        Scalar::F64(v) => to!(v),
    }
}

/// Dot product summed from lane 0, one rounding per operation.
pub fn dot(a: &Value, b: &Value) -> Scalar {
    let (x, y) = (a.lanes(), b.lanes());
    let mut acc = binop(BinOp::Mul, x[0], y[0]);
    for i in 1..x.len() {
        acc = binop(BinOp::Add, acc, binop(BinOp::Mul, x[i], y[i]));
    }
    acc
}

#[cfg(test)]
mod offset_tests {
    use super::*;

    /// `x` moved `k` representable values up (or down for negative `k`): the oracle, by
    /// counting rather than by bits.
    fn steps32(mut x: f32, k: i32) -> f32 {
        for _ in 0..k.abs() {
            x = if k > 0 { x.next_up() } else { x.next_down() };
        }
        x
    }

    #[test]
    fn offset_ray_steps_ulps_along_the_normal_and_adds_near_zero() {
        assert_eq!(offset_ray_f32(1.0, 1.0), steps32(1.0, 256));
        assert_eq!(offset_ray_f32(1.0, -0.5), steps32(1.0, -128));
        // Negative coordinates: a positive normal moves toward +infinity.
        assert_eq!(offset_ray_f32(-2.0, 0.5), steps32(-2.0, 128));
        assert_eq!(offset_ray_f32(-2.0, -1.0), steps32(-2.0, -256));
        assert_eq!(offset_ray_f32(1e6, 0.999), steps32(1e6, 255));
        // A normal beyond unit length is clamped: no more than 256 ulps.
        assert_eq!(offset_ray_f32(3.0, 1e30), steps32(3.0, 256));
        // Near zero a fixed scale of the normal.
        assert_eq!(offset_ray_f32(0.01, -1.0), 0.01 - 1.0 / 65536.0);
        assert_eq!(offset_ray_f32(-0.0, 0.5), 0.5 / 65536.0);
        // Not finite: the point as it is; a NaN normal takes no step away from zero.
        assert_eq!(offset_ray_f32(f32::INFINITY, 1.0), f32::INFINITY);
        assert_eq!(offset_ray_f32(f32::NAN, 1.0).to_bits(), CANONICAL_NAN_F32);
        assert_eq!(offset_ray_f32(5.0, f32::NAN), 5.0);
        assert_eq!(offset_ray_f32(0.0, f32::NAN).to_bits(), CANONICAL_NAN_F32);
        let mut x = 1.0f64;
        for _ in 0..256 {
            x = x.next_up();
        }
        assert_eq!(offset_ray_f64(1.0, 1.0), x);
        assert_eq!(offset_ray_f64(0.0, 1.0), 2f64.powi(-45));
        assert_eq!(offset_ray_f64(f64::NEG_INFINITY, 1.0), f64::NEG_INFINITY);
    }
}
