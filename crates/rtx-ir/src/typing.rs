//! Type rules shared by the parser (to type immediates) and the verifier (to check).
//! Everything here reads the opcode table; nothing here reports errors.

use crate::entities::*;
use crate::module::*;
use crate::opcodes::{OperandKind, ResultRule, TyRule, TypeClass};
use crate::types::{ScalarType, Type};

/// Whether a controlling type belongs to a class.
pub fn class_accepts(class: TypeClass, ty: Type) -> bool {
    use ScalarType::*;
    let elem = ty.elem();
    let num = elem.is_some_and(|e| e != Pred);
    match class {
        TypeClass::None => false,
        TypeClass::OptAny | TypeClass::Any => true,
        TypeClass::Num | TypeClass::Convertible => num,
        TypeClass::SignedNum => elem.is_some_and(|e| e.is_float() || e.is_signed()),
        TypeClass::Int => ty.is_int(),
        TypeClass::IntOrPred => ty.is_int() || ty.is_pred(),
        TypeClass::Float => ty.is_float(),
        TypeClass::FloatVec => ty.is_float() && ty.is_vector(),
        TypeClass::Float3 => matches!(ty, Type::Vector(F32 | F64, 3)),
        TypeClass::Vector => ty.is_vector(),
        TypeClass::Scalar => ty.is_scalar(),
        TypeClass::RayPrecision => matches!(ty, Type::Scalar(F32 | F64)),
        TypeClass::Struct => matches!(ty, Type::Struct(_)),
        TypeClass::UIndex => matches!(ty, Type::Scalar(U32) | Type::Vector(U32, 2 | 3)),
        TypeClass::Storable => ty != Type::Node,
        TypeClass::AtomicAdd | TypeClass::AtomicExch => {
            matches!(ty, Type::Scalar(I32 | U32 | I64 | U64 | F32))
        }
        TypeClass::AtomicInt => ty.is_int() && ty.is_scalar(),
        TypeClass::F32Only => ty == Type::F32,
    }
}

/// `u32`, `u32x2` or `u32x3` for 1 to 3 dimensions.
pub fn index_type(dims: u8) -> Type {
    Type::with_lanes(ScalarType::U32, dims)
}

/// `f32`, `f32x2` or `f32x3` for 1 to 3 dimensions.
pub fn coord_type(dims: u8) -> Type {
    Type::with_lanes(ScalarType::F32, dims)
}

/// The struct whose fields a `Field` operand of `inst` names.
pub fn field_struct(inst: &crate::module::Inst, program: &Program) -> Option<StructId> {
    use crate::opcodes::Opcode::*;
    match inst.opcode {
        LdPayload | StPayload => program.payload,
        GetField | SetField => match inst.ty {
            Some(Type::Struct(s)) => Some(s),
            _ => None,
        },
        _ => None,
    }
}

fn field_type(inst: &Inst, module: &Module, program: &Program) -> Option<Type> {
    let s = field_struct(inst, program)?;
    let decl = module.structs.get(s.index())?;
    inst.args.iter().find_map(|a| match a {
        Operand::Field(f) => decl.fields.get(*f as usize).map(|f| f.ty),
        _ => None,
    })
}

/// The expected type of the value operand at `index` (of the operand list) with `rule`.
/// `None` when it cannot be known (a bad earlier operand, or `AnyReg`).
pub fn operand_type(
    rule: TyRule,
    index: usize,
    inst: &Inst,
    module: &Module,
    program: &Program,
) -> Option<Type> {
    let ctrl = inst.ty;
    match rule {
        TyRule::Ctrl => ctrl,
        TyRule::Elem => ctrl.and_then(|t| t.elem()).map(Type::Scalar),
        TyRule::Src => inst.src_ty,
        TyRule::Pred => Some(Type::PRED),
        TyRule::U32 => Some(Type::U32),
        TyRule::Node => Some(Type::Node),
        TyRule::F32x3 => Some(Type::Vector(ScalarType::F32, 3)),
        TyRule::Vec3OfCtrl => match ctrl {
            Some(Type::Scalar(s)) => Some(Type::Vector(s, 3)),
            _ => None,
        },
        TyRule::BufIndex => inst.args.iter().find_map(|a| match a {
            Operand::Buffer(b) => module.buffers.get(b.index()).map(|d| index_type(d.dims)),
            _ => None,
        }),
        TyRule::TexCoord => inst.args.iter().find_map(|a| match a {
            Operand::Texture(t) => module.textures.get(t.index()).map(|d| coord_type(d.dims)),
            _ => None,
        }),
        TyRule::FieldTy => field_type(inst, module, program),
        TyRule::AttrTy => inst.args.iter().find_map(|a| match a {
            Operand::Attr(t) => module.attributes.get(t.index()).map(|d| d.ty),
            _ => None,
        }),
        TyRule::AnyReg => None,
        TyRule::Param => {
            // The parameters follow the callee (`call`) or the prototype (`call.indirect`).
            let (at, callee) = inst.args.iter().enumerate().find_map(|(k, a)| match a {
                Operand::Callee(p) => Some((k, *p)),
                _ => None,
            })?;
            let callee = module.programs.get(callee.index())?;
            let param = *callee.params.get(index.checked_sub(at + 1)?)?;
            callee.regs.get(param.index()).map(|r| r.ty)
        }
    }
}

/// The rule of the operand at `index`, from the fixed signature or the variadic tail.
pub fn operand_kind(inst: &Inst, index: usize) -> Option<OperandKind> {
    let info = inst.opcode.info();
    info.operands
        .get(index)
        .copied()
        .or(if index >= info.operands.len() {
            info.variadic
        } else {
            None
        })
}

/// The type of the register the instruction defines, if any.
pub fn result_type(inst: &Inst, module: &Module, program: &Program) -> Option<Type> {
    let ctrl = inst.ty;
    match inst.opcode.info().result {
        ResultRule::None => None,
        ResultRule::Ctrl | ResultRule::OptCtrl => ctrl,
        ResultRule::Elem => ctrl.and_then(|t| t.elem()).map(Type::Scalar),
        ResultRule::Pred => Some(Type::PRED),
        ResultRule::FieldTy => field_type(inst, module, program),
        ResultRule::Swizzled => {
            let elem = ctrl?.elem()?;
            inst.args.iter().find_map(|a| match a {
                Operand::Swizzle(s) => Some(Type::with_lanes(elem, s.len)),
                _ => None,
            })
        }
    }
}

/// The class of types a semantic value may be read as, and the kinds that may read it.
pub fn semantic_rules(s: Semantic) -> (TypeClass, crate::opcodes::KindSet) {
    use crate::opcodes::KindSet;
    use ProgramKind::*;
    const RAY_KINDS: KindSet = KindSet::of(&[Intersection, AnyHit, ClosestHit, Miss, Visit]);
    match s {
        Semantic::LaunchIndex | Semantic::LaunchDim => (
            TypeClass::UIndex,
            KindSet(KindSet::ALL.0 & !(1 << Bounds as u16)),
        ),
        Semantic::RayOrigin | Semantic::RayDirection => (TypeClass::Float3, RAY_KINDS),
        Semantic::RayTmin | Semantic::RayTmax => (TypeClass::RayPrecision, RAY_KINDS),
        Semantic::RayType => (TypeClass::UIndex, RAY_KINDS),
        Semantic::HitT => (TypeClass::RayPrecision, KindSet::of(&[AnyHit, ClosestHit])),
        Semantic::PrimitiveIndex => (
            TypeClass::UIndex,
            KindSet::of(&[Intersection, Bounds, AnyHit, ClosestHit]),
        ),
        Semantic::ExceptionCode | Semantic::ExceptionDetail => {
            (TypeClass::UIndex, KindSet::of(&[Exception]))
        }
    }
}

/// Scalar-only semantics (a u32 read as u32x2 would be meaningless).
pub fn semantic_is_scalar(s: Semantic) -> bool {
    matches!(
        s,
        Semantic::RayType | Semantic::PrimitiveIndex | Semantic::ExceptionCode
    )
}

/// The bytes a value of `ty` takes in a continuation frame and in buffer layout: scalars at
/// their natural size (`pred` one byte), vectors packed, `node` as a 4-byte handle, structs
/// field after field without padding.
pub fn frame_size(m: &crate::Module, ty: Type) -> u32 {
    use crate::ScalarType as S;
    let scalar = |s: S| match s {
        S::Pred => 1,
        S::I32 | S::U32 | S::F32 => 4,
        S::I64 | S::U64 | S::F64 => 8,
    };
    match ty {
        Type::Scalar(s) => scalar(s),
        Type::Vector(s, n) => scalar(s) * n as u32,
        Type::Node => 4,
        Type::Struct(id) => m
            .structs
            .get(id.index())
            .map(|d| d.fields.iter().map(|f| frame_size(m, f.ty)).sum())
            .unwrap_or(0),
    }
}
