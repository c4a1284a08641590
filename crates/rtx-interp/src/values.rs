//! Values the interpreter makes rather than computes: the poison a register holds after a
//! suspension, and `xform`'s transformed vectors.

use rtx_core::geom::{apply_f32, apply_f64, transpose_linear, Transform};
use rtx_core::value::{Scalar, Value};
use rtx_ir::{ScalarType, StructDecl, Type, XformKind};

/// A value no correct program reads: what a register holds after a suspension in
/// continuation form unless it is restored.
pub(crate) fn poison(ty: Type, structs: &[StructDecl]) -> Value {
    let s = |t: ScalarType| match t {
        ScalarType::Pred => Scalar::Pred(true),
        ScalarType::I32 => Scalar::I32(0x5EAD_BEEF),
        ScalarType::U32 => Scalar::U32(0xDEAD_BEEF),
        ScalarType::I64 => Scalar::I64(0x5EAD_BEEF_DEAD_BEEF),
        ScalarType::U64 => Scalar::U64(0xDEAD_BEEF_DEAD_BEEF),
        ScalarType::F32 => Scalar::F32(f32::from_bits(0x7FC0_DEAD)),
        ScalarType::F64 => Scalar::F64(f64::from_bits(0x7FF8_0000_DEAD_BEEF)),
    };
    match ty {
        Type::Scalar(t) => Value::S(s(t)),
        Type::Vector(t, n) => Value::from_lanes(&vec![s(t); n as usize]),
        Type::Node => Value::Node(u32::MAX),
        Type::Struct(id) => Value::Struct(
            structs[id.index()]
                .fields
                .iter()
                .map(|f| poison(f.ty, structs))
                .collect(),
        ),
    }
}

/// `xform` of `v` by transform `t`: f32 values in f32, f64 ones in f64 (`rtx_core::geom`),
/// a NaN result canonical as every arithmetic result is (`semantics.md`).
pub(crate) fn xform_value(k: XformKind, t: &Transform, v: &Value) -> Value {
    use rtx_core::value::{CANONICAL_NAN_F32, CANONICAL_NAN_F64};
    let (mat, point) = match k {
        XformKind::PointToWorld => (t.object_to_world, true),
        XformKind::VectorToWorld => (t.object_to_world, false),
        XformKind::NormalToWorld => (transpose_linear(&t.world_to_object), false),
        XformKind::PointToObject => (t.world_to_object, true),
        XformKind::VectorToObject => (t.world_to_object, false),
        XformKind::NormalToObject => (transpose_linear(&t.object_to_world), false),
    };
    match v.lanes()[0] {
        Scalar::F32(_) => {
            let l = v.lanes();
            let x = [l[0], l[1], l[2]].map(|s| s.as_f64() as f32);
            let r = apply_f32(&mat, x, point);
            Value::f32x3(r.map(|x| {
                if x.is_nan() {
                    f32::from_bits(CANONICAL_NAN_F32)
                } else {
                    x
                }
            }))
        }
        _ => {
            let r = apply_f64(&mat, v.as_f64x3(), point);
            Value::from_lanes(&r.map(|x| {
                Scalar::F64(if x.is_nan() {
                    f64::from_bits(CANONICAL_NAN_F64)
                } else {
                    x
                })
            }))
        }
    }
}
