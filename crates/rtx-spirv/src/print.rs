//! `printf` through a bounded debug buffer: each call appends a record of its site, the
//! invocation's position and mode, its sequence number and its values' words; the host
//! sorts the records into launch order and prints them with the one formatting rule
//! (`rtx_core::value::format_printf`). A record that does not fit is counted, not written.

use crate::emit::{internal, Res};
use crate::inst::{to_words, value};
use crate::layout::*;
use crate::program::Func;
use rtx_ir::{Const, Inst, Operand};

pub(crate) fn printf(f: &mut Func, inst: &Inst) -> Res<()> {
    let Some(Operand::Str(format)) = inst.args.first() else {
        unreachable!("the verifier checked the operands")
    };
    let mut types = Vec::new();
    let mut words = Vec::new();
    for a in &inst.args[1..] {
        let ty = match a {
            Operand::Reg(r) => f.p.regs[r.index()].ty,
            Operand::Imm(c @ (Const::Scalar(_) | Const::Vector(_))) => c.ty(),
            _ => return Err(f.unsupported("a `printf` argument of this kind")),
        };
        let v = value(f, a)?;
        to_words(f.e, ty, v, &mut words)?;
        types.push(ty);
    }
    let e = &mut *f.e;
    let site = e.printfs.len() as u32;
    e.printfs.push(rtx_lower::PrintfSite {
        format: format.clone(),
        types,
    });
    let len = DEBUG_HEADER + words.len() as u32;
    let used = e.c_u32(DEBUG_USED);
    let ptr = e.word_ptr(e.g_debug, used)?;
    let scope = e.c_u32(rspirv::spirv::Scope::Device as u32);
    let relaxed = e.c_u32(0);
    let lc = e.c_u32(len);
    let at =
        e.b.atomic_i_add(e.t_u32, None, ptr, scope, relaxed, lc)
            .map_err(internal)?;
    let end = e.iadd(at, lc)?;
    let cap = e.param(P_DEBUG_WORDS)?;
    let fits =
        e.b.u_less_than_equal(e.t_bool, None, end, cap)
            .map_err(internal)?;
    let seq =
        e.b.load(e.t_u32, None, e.p_print_seq, None, [])
            .map_err(internal)?;
    let one = e.c_u32(1);
    let next = e.iadd(seq, one)?;
    e.b.store(e.p_print_seq, next, None, []).map_err(internal)?;
    let linear =
        e.b.load(e.t_u32, None, e.p_linear, None, [])
            .map_err(internal)?;
    let mode = e.param(P_MODE)?;
    let s31 = e.c_u32(31);
    let hi =
        e.b.shift_left_logical(e.t_u32, None, mode, s31)
            .map_err(internal)?;
    let tagged = e.b.bitwise_or(e.t_u32, None, hi, seq).map_err(internal)?;
    let n = e.c_u32(words.len() as u32);
    let sc = e.c_u32(site);
    e.if_else(
        fits,
        |e| {
            let base = e.c_u32(DEBUG_RECORDS);
            let start = e.iadd(base, at)?;
            for (k, w) in [sc, linear, tagged, n].into_iter().chain(words).enumerate() {
                let kk = e.c_u32(k as u32);
                let i = e.iadd(start, kk)?;
                e.store_word(e.g_debug, i, w)?;
            }
            Ok(())
        },
        |e| {
            let d = e.c_u32(DEBUG_DROPPED);
            let p = e.word_ptr(e.g_debug, d)?;
            let one = e.c_u32(1);
            e.b.atomic_i_add(e.t_u32, None, p, scope, relaxed, one)
                .map_err(internal)?;
            Ok(())
        },
    )
}
