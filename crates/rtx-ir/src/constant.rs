//! Immediate constants. Floats are kept as bits so that every value, NaN payloads included,
//! round-trips through the text form.

use crate::types::{ScalarType, Type};

#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub struct ScalarConst {
    pub ty: ScalarType,
    /// The value's bits, zero-extended: two's complement for integers, IEEE for floats, 0/1 for pred.
    pub bits: u64,
}

impl ScalarConst {
    pub fn f32(v: f32) -> Self {
        ScalarConst {
            ty: ScalarType::F32,
            bits: v.to_bits() as u64,
        }
    }
    pub fn f64(v: f64) -> Self {
        ScalarConst {
            ty: ScalarType::F64,
            bits: v.to_bits(),
        }
    }
    pub fn u32(v: u32) -> Self {
        ScalarConst {
            ty: ScalarType::U32,
            bits: v as u64,
        }
    }
    pub fn i32(v: i32) -> Self {
        ScalarConst {
            ty: ScalarType::I32,
            bits: v as u32 as u64,
        }
    }
    pub fn pred(v: bool) -> Self {
        ScalarConst {
            ty: ScalarType::Pred,
            bits: v as u64,
        }
    }
}

#[derive(Clone, PartialEq, Eq, Hash, Debug)]
pub enum Const {
    Scalar(ScalarConst),
    /// All lanes share one element type.
    Vector(Vec<ScalarConst>),
}

impl Const {
    pub fn ty(&self) -> Type {
        match self {
            Const::Scalar(s) => Type::Scalar(s.ty),
            Const::Vector(v) => Type::Vector(v[0].ty, v.len() as u8),
        }
    }
}

/// Writes a scalar constant in its canonical text form.
///
/// Floats print as the shortest decimal that reads back to the same bits; NaNs other than
/// the canonical quiet NaN print as PTX-style bit patterns (`0f7fc00001`, `0d...`).
pub fn write_scalar(out: &mut String, c: ScalarConst) {
    use std::fmt::Write;
    match c.ty {
        ScalarType::Pred => out.push_str(if c.bits != 0 { "true" } else { "false" }),
        ScalarType::I32 => write!(out, "{}", c.bits as u32 as i32).unwrap(),
        ScalarType::I64 => write!(out, "{}", c.bits as i64).unwrap(),
        ScalarType::U32 | ScalarType::U64 => write!(out, "{}", c.bits).unwrap(),
        ScalarType::F32 => {
            let v = f32::from_bits(c.bits as u32);
            if v.is_nan() {
                if c.bits as u32 == f32::NAN.to_bits() {
                    out.push_str("nan");
                } else {
                    write!(out, "0f{:08x}", c.bits as u32).unwrap();
                }
            } else {
                write_float(
                    out,
                    v.is_infinite(),
                    v.is_sign_negative(),
                    &format!("{v:?}"),
                );
            }
        }
        ScalarType::F64 => {
            let v = f64::from_bits(c.bits);
            if v.is_nan() {
                if c.bits == f64::NAN.to_bits() {
                    out.push_str("nan");
                } else {
                    write!(out, "0d{:016x}", c.bits).unwrap();
                }
            } else {
                write_float(
                    out,
                    v.is_infinite(),
                    v.is_sign_negative(),
                    &format!("{v:?}"),
                );
            }
        }
    }
}

fn write_float(out: &mut String, inf: bool, neg: bool, debug: &str) {
    if inf {
        out.push_str(if neg { "-inf" } else { "inf" });
    } else {
        // Rust's Debug form is the shortest round-trip representation ("1.0", "1e-5").
        out.push_str(debug);
    }
}

pub fn write_const(out: &mut String, c: &Const) {
    match c {
        Const::Scalar(s) => write_scalar(out, *s),
        Const::Vector(lanes) => {
            out.push('<');
            for (i, l) in lanes.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                write_scalar(out, *l);
            }
            out.push('>');
        }
    }
}
