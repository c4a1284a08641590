//! Pure instructions evaluated on values: the definition the interpreter runs and the
//! passes fold with, so folding agrees with execution bit for bit.

use crate::value::*;
use rtx_ir::*;

/// Whether an opcode computes its result from its operands alone (no host, no ray state,
/// no memory), so that passes may fold it with [`eval_pure`].
pub fn is_pure(op: Opcode) -> bool {
    use Opcode::*;
    matches!(
        op,
        Mov | Zero
            | Select
            | Add
            | Sub
            | Mul
            | Div
            | Rem
            | Min
            | Max
            | And
            | Or
            | Xor
            | Shl
            | Shr
            | Pow
            | OffsetRay
            | Neg
            | Abs
            | Not
            | Sqrt
            | Rsqrt
            | Sin
            | Cos
            | Exp
            | Log
            | Floor
            | Ceil
            | Fma
            | Eq
            | Ne
            | Lt
            | Le
            | Gt
            | Ge
            | Cvt
            | Bitcast
            | Dot
            | Length
            | Normalize
            | Cross
            | Extract
            | Insert
            | Swizzle
            | Vec
            | Splat
            | GetField
            | SetField
    )
}

/// Evaluates a pure instruction ([`is_pure`]) on its operand values (`val(i)` is operand
/// `i`). This is the interpreter's own definition, so folding agrees with it bit for bit.
pub fn eval_pure(inst: &Inst, val: &dyn Fn(usize) -> Value, structs: &[StructDecl]) -> Value {
    use Opcode::*;
    let ctrl = inst.ty;
    match inst.opcode {
        Mov => val(0),
        Zero => Value::zero(ctrl.unwrap(), structs),
        Select => {
            if val(0).as_pred() {
                val(1)
            } else {
                val(2)
            }
        }
        Add | Sub | Mul | Div | Rem | Min | Max | And | Or | Xor | Shl | Shr | Pow | OffsetRay => {
            let op = match inst.opcode {
                Add => BinOp::Add,
                Sub => BinOp::Sub,
                Mul => BinOp::Mul,
                Div => BinOp::Div,
                Rem => BinOp::Rem,
                Min => BinOp::Min,
                Max => BinOp::Max,
                And => BinOp::And,
                Or => BinOp::Or,
                Xor => BinOp::Xor,
                Shl => BinOp::Shl,
                Shr => BinOp::Shr,
                Pow => BinOp::Pow,
                _ => BinOp::OffsetRay,
            };
            val(0).zip(&val(1), |a, b| binop(op, a, b))
        }
        Neg | Abs | Not | Sqrt | Rsqrt | Sin | Cos | Exp | Log | Floor | Ceil => {
            let op = match inst.opcode {
                Neg => UnOp::Neg,
                Abs => UnOp::Abs,
                Not => UnOp::Not,
                Sqrt => UnOp::Sqrt,
                Rsqrt => UnOp::Rsqrt,
                Sin => UnOp::Sin,
                Cos => UnOp::Cos,
                Exp => UnOp::Exp,
                Log => UnOp::Log,
                Floor => UnOp::Floor,
                _ => UnOp::Ceil,
            };
            val(0).map(|a| unop(op, a))
        }
        Fma => {
            let (a, b, c) = (val(0), val(1), val(2));
            let lanes: std::vec::Vec<Scalar> = (0..a.lanes().len())
                .map(|i| fma(a.lanes()[i], b.lanes()[i], c.lanes()[i]))
                .collect();
            Value::from_lanes(&lanes)
        }
        Eq | Ne | Lt | Le | Gt | Ge => {
            let op = match inst.opcode {
                Eq => CmpOp::Eq,
                Ne => CmpOp::Ne,
                Lt => CmpOp::Lt,
                Le => CmpOp::Le,
                Gt => CmpOp::Gt,
                _ => CmpOp::Ge,
            };
            Value::S(Scalar::Pred(compare(op, val(0).scalar(), val(1).scalar())))
        }
        Cvt => {
            let to = ctrl.unwrap().elem().unwrap();
            val(0).map(|a| convert(a, to))
        }
        Bitcast => {
            let to = ctrl.unwrap().elem().unwrap();
            val(0).map(|a| Scalar::from_bits(to, a.bits()))
        }
        Dot => Value::S(dot(&val(0), &val(1))),
        Length => {
            let v = val(0);
            Value::S(unop(UnOp::Sqrt, dot(&v, &v)))
        }
        Normalize => {
            let v = val(0);
            let len = unop(UnOp::Sqrt, dot(&v, &v));
            let one = convert(Scalar::F32(1.0), len.ty());
            let inv = binop(BinOp::Div, one, len);
            v.map(|x| binop(BinOp::Mul, x, inv))
        }
        Cross => {
            let (a, b) = (val(0), val(1));
            let (a, b) = (a.lanes(), b.lanes());
            let mul = |x, y| binop(BinOp::Mul, x, y);
            let sub = |x, y| binop(BinOp::Sub, x, y);
            Value::from_lanes(&[
                sub(mul(a[1], b[2]), mul(a[2], b[1])),
                sub(mul(a[2], b[0]), mul(a[0], b[2])),
                sub(mul(a[0], b[1]), mul(a[1], b[0])),
            ])
        }
        Extract => {
            let Operand::Lane(l) = inst.args[1] else {
                unreachable!()
            };
            Value::S(val(0).lanes()[l as usize])
        }
        Insert => {
            let Operand::Lane(l) = inst.args[1] else {
                unreachable!()
            };
            let mut lanes = val(0).lanes().to_vec();
            lanes[l as usize] = val(2).scalar();
            Value::from_lanes(&lanes)
        }
        Swizzle => {
            let Operand::Swizzle(s) = inst.args[1] else {
                unreachable!()
            };
            let v = val(0);
            let lanes: std::vec::Vec<Scalar> =
                s.lanes().iter().map(|l| v.lanes()[*l as usize]).collect();
            Value::from_lanes(&lanes)
        }
        Vec => {
            let lanes: std::vec::Vec<Scalar> =
                (0..inst.args.len()).map(|i| val(i).scalar()).collect();
            Value::from_lanes(&lanes)
        }
        Splat => {
            let n = ctrl.unwrap().lanes().unwrap() as usize;
            Value::from_lanes(&vec![val(0).scalar(); n])
        }
        GetField => {
            let Operand::Field(f) = inst.args[1] else {
                unreachable!()
            };
            match val(0) {
                Value::Struct(fields) => fields[f as usize].clone(),
                _ => unreachable!(),
            }
        }
        SetField => {
            let Operand::Field(f) = inst.args[1] else {
                unreachable!()
            };
            let mut s = val(0);
            if let Value::Struct(fields) = &mut s {
                fields[f as usize] = val(2);
            }
            s
        }
        op => unreachable!("eval_pure on {op:?}"),
    }
}

/// Whether a host-supplied value has the declared type.
pub fn value_has_type(v: &Value, ty: Type, m: &Module) -> bool {
    match (v, ty) {
        (Value::S(s), Type::Scalar(t)) => s.ty() == t,
        (Value::V(l, n), Type::Vector(t, k)) => {
            *n == k && l[..*n as usize].iter().all(|s| s.ty() == t)
        }
        (Value::Node(_), Type::Node) => true,
        (Value::Struct(f), Type::Struct(s)) => {
            let d = &m.structs[s.index()];
            f.len() == d.fields.len()
                && f.iter()
                    .zip(&d.fields)
                    .all(|(v, fd)| value_has_type(v, fd.ty, m))
        }
        _ => false,
    }
}
