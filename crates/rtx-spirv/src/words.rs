//! Values as 32-bit words (`rtx_lower::components`): the layout of the variable block,
//! of buffers of non-predicate elements, of payloads and of continuation frames.

use crate::emit::{internal, Emit, Res};
use rspirv::spirv::Word;
use rtx_ir::{ScalarType, Type};

type S = ScalarType;

/// A value of `t` from its 32-bit components in order (`rtx_lower::components`): the
/// layout of the variable block and of buffers of non-predicate elements.
pub(crate) fn from_words(e: &mut Emit, t: Type, w: &mut dyn Iterator<Item = Word>) -> Res<Word> {
    fn scalar(e: &mut Emit, s: ScalarType, w: &mut dyn Iterator<Item = Word>) -> Res<Word> {
        let mut next = || w.next().expect("as many words as components");
        let st = e.scalar(s);
        match s {
            S::Pred => {
                let z = e.c_u32(0);
                e.b.i_not_equal(e.t_bool, None, next(), z).map_err(internal)
            }
            S::U32 => Ok(next()),
            s if s.size() == 8 => {
                let (lo, hi) = (next(), next());
                let u2 = e.uint_vec(32, 2);
                let v =
                    e.b.composite_construct(u2, None, [lo, hi])
                        .map_err(internal)?;
                e.b.bitcast(st, None, v).map_err(internal)
            }
            _ => e.b.bitcast(st, None, next()).map_err(internal),
        }
    }
    match t {
        Type::Scalar(s) => scalar(e, s, w),
        Type::Node => Ok(w.next().expect("as many words as components")),
        Type::Vector(s, n) => {
            let parts: Vec<Word> = (0..n).map(|_| scalar(e, s, w)).collect::<Res<_>>()?;
            let tt = e.ty(t);
            e.b.composite_construct(tt, None, parts).map_err(internal)
        }
        Type::Struct(id) => {
            let fields: Vec<Type> = e.m.structs[id.index()]
                .fields
                .iter()
                .map(|f| f.ty)
                .collect();
            let mut parts = Vec::new();
            for ft in fields {
                parts.push(from_words(e, ft, w)?);
            }
            let tt = e.ty(t);
            e.b.composite_construct(tt, None, parts).map_err(internal)
        }
    }
}

/// The 32-bit components of `v` of type `t`, in order (the inverse of [`from_words`]).
pub(crate) fn to_words(e: &mut Emit, t: Type, v: Word, out: &mut Vec<Word>) -> Res<()> {
    let scalar = |e: &mut Emit, s: ScalarType, x: Word, out: &mut Vec<Word>| -> Res<()> {
        match s {
            S::Pred => {
                let (one, zero) = (e.c_u32(u32::MAX), e.c_u32(0));
                out.push(e.b.select(e.t_u32, None, x, one, zero).map_err(internal)?);
            }
            S::U32 => out.push(x),
            s if s.size() == 8 => {
                let u2 = e.uint_vec(32, 2);
                let p = e.b.bitcast(u2, None, x).map_err(internal)?;
                out.push(e.extract(e.t_u32, p, 0)?);
                out.push(e.extract(e.t_u32, p, 1)?);
            }
            _ => out.push(e.b.bitcast(e.t_u32, None, x).map_err(internal)?),
        }
        Ok(())
    };
    match t {
        Type::Scalar(s) => scalar(e, s, v, out),
        Type::Node => {
            out.push(v);
            Ok(())
        }
        Type::Vector(s, n) => {
            let st = e.scalar(s);
            for k in 0..n as u32 {
                let x = e.extract(st, v, k)?;
                scalar(e, s, x, out)?;
            }
            Ok(())
        }
        Type::Struct(id) => {
            let fields: Vec<Type> = e.m.structs[id.index()]
                .fields
                .iter()
                .map(|f| f.ty)
                .collect();
            for (k, ft) in fields.into_iter().enumerate() {
                let ftt = e.ty(ft);
                let x = e.extract(ftt, v, k as u32)?;
                to_words(e, ft, x, out)?;
            }
            Ok(())
        }
    }
}
