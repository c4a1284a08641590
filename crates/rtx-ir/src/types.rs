//! The type system: scalars, short vectors, user structs and scene node handles.

use crate::entities::StructId;

/// A scalar type. `Pred` is a one-bit predicate (PTX's `.pred`).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, PartialOrd, Ord)]
pub enum ScalarType {
    Pred,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl ScalarType {
    pub const ALL: [ScalarType; 7] = [
        ScalarType::Pred,
        ScalarType::I32,
        ScalarType::U32,
        ScalarType::I64,
        ScalarType::U64,
        ScalarType::F32,
        ScalarType::F64,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ScalarType::Pred => "pred",
            ScalarType::I32 => "i32",
            ScalarType::U32 => "u32",
            ScalarType::I64 => "i64",
            ScalarType::U64 => "u64",
            ScalarType::F32 => "f32",
            ScalarType::F64 => "f64",
        }
    }

    pub fn from_name(s: &str) -> Option<ScalarType> {
        ScalarType::ALL.into_iter().find(|t| t.name() == s)
    }

    pub fn is_float(self) -> bool {
        matches!(self, ScalarType::F32 | ScalarType::F64)
    }

    pub fn is_int(self) -> bool {
        matches!(
            self,
            ScalarType::I32 | ScalarType::U32 | ScalarType::I64 | ScalarType::U64
        )
    }

    pub fn is_signed(self) -> bool {
        matches!(self, ScalarType::I32 | ScalarType::I64)
    }

    /// Size in bytes as stored in buffers (a predicate takes one byte).
    pub fn size(self) -> u32 {
        match self {
            ScalarType::Pred => 1,
            ScalarType::I32 | ScalarType::U32 | ScalarType::F32 => 4,
            ScalarType::I64 | ScalarType::U64 | ScalarType::F64 => 8,
        }
    }
}

/// A value type. Vectors have 2 to 4 lanes of a non-predicate scalar.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub enum Type {
    Scalar(ScalarType),
    Vector(ScalarType, u8),
    Struct(StructId),
    /// An opaque handle to a node of the scene graph (`rtObject`), only useful as `trace`'s root.
    Node,
}

impl Type {
    pub const PRED: Type = Type::Scalar(ScalarType::Pred);
    pub const U32: Type = Type::Scalar(ScalarType::U32);
    pub const U64: Type = Type::Scalar(ScalarType::U64);
    pub const F32: Type = Type::Scalar(ScalarType::F32);
    pub const F64: Type = Type::Scalar(ScalarType::F64);

    /// The element type of a scalar or vector.
    pub fn elem(self) -> Option<ScalarType> {
        match self {
            Type::Scalar(s) | Type::Vector(s, _) => Some(s),
            _ => None,
        }
    }

    /// Number of lanes: 1 for scalars, 2..=4 for vectors, None otherwise.
    pub fn lanes(self) -> Option<u8> {
        match self {
            Type::Scalar(_) => Some(1),
            Type::Vector(_, n) => Some(n),
            _ => None,
        }
    }

    /// A scalar (lanes == 1) or vector type of `elem`.
    pub fn with_lanes(elem: ScalarType, lanes: u8) -> Type {
        if lanes == 1 {
            Type::Scalar(elem)
        } else {
            Type::Vector(elem, lanes)
        }
    }

    pub fn is_float(self) -> bool {
        self.elem().is_some_and(ScalarType::is_float)
    }
    pub fn is_int(self) -> bool {
        self.elem().is_some_and(ScalarType::is_int)
    }
    pub fn is_pred(self) -> bool {
        self.elem() == Some(ScalarType::Pred)
    }
    pub fn is_vector(self) -> bool {
        matches!(self, Type::Vector(..))
    }
    pub fn is_scalar(self) -> bool {
        matches!(self, Type::Scalar(_))
    }
}

/// Parses a built-in type name: a scalar, a vector like `f32x3`, or `node`.
pub fn parse_builtin_type(s: &str) -> Option<Type> {
    if s == "node" {
        return Some(Type::Node);
    }
    if let Some(t) = ScalarType::from_name(s) {
        return Some(Type::Scalar(t));
    }
    let (elem, lanes) = s.split_once('x')?;
    let elem = ScalarType::from_name(elem)?;
    let lanes: u8 = match lanes {
        "2" => 2,
        "3" => 3,
        "4" => 4,
        _ => return None,
    };
    if elem == ScalarType::Pred {
        return None;
    }
    Some(Type::Vector(elem, lanes))
}
