//! The instructions of a trace's programs: `trace` itself, the payload, attributes and the
//! ray's semantics, and the intersection protocol (`potential_intersection`,
//! `report_intersection`, `ignore_intersection`, `terminate_ray`), as
//! `rtx_core::protocol::Candidacy` defines it for every executor.

use crate::emit::{internal, rcx, Emit, Res, EXIT_STATE};
use crate::inst::{def, from_words, to_words, value};
use crate::layout::*;
use crate::program::Func;
use rspirv::spirv::{StorageClass, Word};
use rtx_ir::opcodes::exception_codes as codes;
use rtx_ir::{Inst, Operand, ProgramKind, ScalarType, Semantic, Type};

/// Members of the ray context a semantic reads in a program of a trace.
pub(crate) fn semantic(f: &mut Func, s: Semantic, t: Type) -> Res<Option<Word>> {
    let Some(r) = f.rcx else { return Ok(None) };
    let e = &mut *f.e;
    let member = match s {
        Semantic::RayOrigin => rcx::ORIGIN,
        Semantic::RayDirection => rcx::DIR,
        Semantic::RayTmin => rcx::TMIN,
        Semantic::RayTmax => rcx::CLOSEST,
        Semantic::RayType => rcx::TYPE,
        Semantic::HitT => rcx::HIT_T,
        Semantic::PrimitiveIndex => rcx::PRIM,
        _ => return Ok(None),
    };
    let v = e.load_rcx(r, member)?;
    // The context holds the launch's ray precision: an f64 read of an f32 context widens
    // exactly, an f32 read of an f64 one rounds once (to nearest, as `as f32` does).
    match t.elem() {
        Some(f @ (ScalarType::F32 | ScalarType::F64)) if f != e.ray_f => {
            let tt = e.ty(t);
            Ok(Some(e.b.f_convert(tt, None, v).map_err(internal)?))
        }
        _ => Ok(Some(v)),
    }
}

pub(crate) fn payload(f: &mut Func, inst: &Inst, store: bool) -> Res<()> {
    let Some(p) = f.payload else {
        return Err(f.unsupported("payload access outside a program of a trace"));
    };
    let Operand::Field(k) = inst.args[0] else {
        unreachable!("the verifier checked the operands")
    };
    let st = match f.p.kind {
        ProgramKind::Intersection => None,
        _ => f.p.payload,
    }
    .ok_or_else(|| f.unsupported("payload access without a payload type"))?;
    let ft = f.e.m.structs[st.index()].fields[k as usize].ty;
    let ftt = f.e.ty(ft);
    let pt = f.e.ptr(StorageClass::Function, ftt);
    let kc = f.e.c_u32(k);
    let fp = f.e.b.access_chain(pt, None, p, [kc]).map_err(internal)?;
    if store {
        let v = value(f, &inst.args[1])?;
        f.e.b.store(fp, v, None, []).map_err(internal)
    } else {
        let v = f.e.b.load(ftt, None, fp, None, []).map_err(internal)?;
        def(f, inst, v)
    }
}

pub(crate) fn attribute(f: &mut Func, inst: &Inst, store: bool) -> Res<()> {
    let Some(r) = f.rcx else {
        return Err(f.unsupported("attributes outside a program of a trace"));
    };
    let Operand::Attr(a) = inst.args[0] else {
        unreachable!("the verifier checked the operands")
    };
    let ty = f.e.m.attributes[a.index()].ty;
    let first = f.e.attr_words[a.index()];
    // Closest hit reads the hit's attributes; intersection and any hit the candidate's.
    let member = if !store && f.p.kind == ProgramKind::ClosestHit {
        rcx::COMMITTED
    } else {
        rcx::CAND
    };
    let n = rtx_lower::components(f.e.m, ty).map_or(0, |c| c.len() as u32);
    if store {
        let v = value(f, &inst.args[1])?;
        let mut words = Vec::new();
        to_words(f.e, ty, v, &mut words)?;
        for (k, w) in words.into_iter().enumerate() {
            let i = f.e.c_u32(first + k as u32);
            let p = f.e.attr_word_ptr(r, member, i)?;
            f.e.b.store(p, w, None, []).map_err(internal)?;
        }
        Ok(())
    } else {
        let mut words = Vec::new();
        for k in 0..n {
            let i = f.e.c_u32(first + k);
            let p = f.e.attr_word_ptr(r, member, i)?;
            words.push(f.e.b.load(f.e.t_u32, None, p, None, []).map_err(internal)?);
        }
        let v = from_words(f.e, ty, &mut words.into_iter())?;
        def(f, inst, v)
    }
}

/// `potential_intersection.f32|f64 t`: opens the candidate if t lies in [tmin, closest]
/// (an f32 `t` of an f64 ray widened exactly).
pub(crate) fn potential(f: &mut Func, inst: &Inst) -> Res<()> {
    let prec = inst.ty.and_then(|t| t.elem()).unwrap_or(ScalarType::F32);
    let r = f.rcx.expect("an intersection program has a ray context");
    let t = value(f, &inst.args[0])?;
    let e = &mut *f.e;
    let t = e.widen_to_ray(t, prec, 1)?;
    let tmin = e.load_rcx(r, rcx::TMIN)?;
    let tmax = e.load_rcx(r, rcx::CLOSEST)?;
    let a =
        e.b.f_ord_greater_than_equal(e.t_bool, None, t, tmin)
            .map_err(internal)?;
    let b =
        e.b.f_ord_less_than_equal(e.t_bool, None, t, tmax)
            .map_err(internal)?;
    let ok = e.b.logical_and(e.t_bool, None, a, b).map_err(internal)?;
    let (one, zero) = (e.c_u32(1), e.c_u32(0));
    let w = e.b.select(e.t_u32, None, ok, one, zero).map_err(internal)?;
    e.store_rcx(r, rcx::PENDING, w)?;
    e.store_rcx(r, rcx::PENDING_T, t)?;
    def(f, inst, ok)
}

/// The any hit programs a report at ray type `ray_type` can run: every any hit program
/// whose payload is the ray type's.
fn any_hit_cases(e: &mut Emit, ray_type: u32) -> Vec<(u32, Word)> {
    let m = e.m;
    let payload = m
        .ray_types
        .iter()
        .find(|r| r.index == ray_type)
        .map(|r| r.payload);
    let mut out = Vec::new();
    for (i, p) in m.programs.iter().enumerate() {
        if p.kind == ProgramKind::AnyHit && p.payload.is_some() && p.payload == payload {
            let key = e.program_key(rtx_ir::ProgId::new(i), 0, 0);
            out.push((i as u32, e.func(key)));
        }
    }
    out
}

/// The word index of material entry (`instance`, the ray type, `slot`), and the count.
pub(crate) fn material_entry(
    e: &mut Emit,
    instance: Word,
    ray_type: u32,
    slot: Word,
) -> Res<(Word, Word)> {
    let rt = e.c_u32(ray_type);
    material_entry_dyn(e, instance, rt, slot)
}

/// [`material_entry`] for a ray type known only when the shader runs.
pub(crate) fn material_entry_dyn(
    e: &mut Emit,
    instance: Word,
    rt: Word,
    slot: Word,
) -> Res<(Word, Word)> {
    let rec = instance_record(e, instance)?;
    let k = e.c_u32(I_MATERIAL_COUNT);
    let ck = e.iadd(rec, k)?;
    let count = e.scene(ck)?;
    let k = e.c_u32(I_MATERIALS);
    let bk = e.iadd(rec, k)?;
    let base = e.scene(bk)?;
    let row = e.imul(rt, count)?;
    let idx = e.iadd(base, row)?;
    let idx = e.iadd(idx, slot)?;
    let mw = e.c_u32(MATERIAL_WORDS);
    let w = e.imul(idx, mw)?;
    let mats = e.scene_header(SCENE_MATERIALS)?;
    Ok((e.iadd(mats, w)?, count))
}

/// `report_intersection slot`: the open candidate, its any hit program, then the closest
/// hit kept (`Candidacy::decide`). Ends its state: an exception or `terminate_ray` ends the
/// intersection program.
pub(crate) fn report(f: &mut Func, inst: &Inst, next: u32) -> Res<()> {
    let r = f.rcx.expect("an intersection program has a ray context");
    let payload = f.payload.expect("and a payload");
    let slot = value(f, &inst.args[0])?;
    let dst = inst.dst.map(|d| f.regs[d.index()]);
    let ray_type = f.ray_type;
    let e = &mut *f.e;
    if let Some(d) = dst {
        let no = e.konst(e.t_bool, ScalarType::Pred, 0);
        e.b.store(d, no, None, []).map_err(internal)?;
    }
    let pending = e.load_rcx(r, rcx::PENDING)?;
    let zero = e.c_u32(0);
    let open =
        e.b.i_not_equal(e.t_bool, None, pending, zero)
            .map_err(internal)?;
    e.store_rcx(r, rcx::PENDING, zero)?;
    e.if_then(open, |e| {
        let t = e.load_rcx(r, rcx::PENDING_T)?;
        decide(e, r, payload, ray_type, slot, t, dst)
    })?;
    // Go on unless an exception or `terminate_ray` ended the program.
    let go = live(e, r)?;
    let (n, x) = (e.c_u32(next), e.c_u32(EXIT_STATE));
    let pc = e.b.select(e.t_u32, None, go, n, x).map_err(internal)?;
    f.set_pc(pc)
}

/// The report of the candidate at distance `t` (of the ray context's candidate instance and
/// primitive) with material `slot`: MATERIAL_INDEX_OUT_OF_RANGE past the instance's
/// materials, else the any hit program, then the hit kept unless it was ignored
/// (`Candidacy::decide`), with `dst` (if any) set to whether it was.
pub(crate) fn decide(
    e: &mut Emit,
    r: Word,
    payload: Word,
    ray_type: u32,
    slot: Word,
    t: Word,
    dst: Option<Word>,
) -> Res<()> {
    let cases = any_hit_cases(e, ray_type);
    let instance = e.load_rcx(r, rcx::INST)?;
    let (entry, count) = material_entry(e, instance, ray_type, slot)?;
    let bad =
        e.b.u_greater_than_equal(e.t_bool, None, slot, count)
            .map_err(internal)?;
    e.if_else(
        bad,
        |e| {
            let prim = e.load_rcx(r, rcx::PRIM)?;
            let z = e.c_u32(0);
            e.raise(
                STATE_EXCEPTION,
                codes::MATERIAL_INDEX_OUT_OF_RANGE,
                [slot, prim, z],
            )
        },
        |e| {
            e.store_rcx(r, rcx::HIT_T, t)?;
            let acc = e.c_u32(rcx::VERDICT_ACCEPT);
            e.store_rcx(r, rcx::VERDICT, acc)?;
            let two = e.c_u32(2);
            let ai = e.iadd(entry, two)?;
            let ah = e.scene(ai)?;
            let three = e.c_u32(3);
            let pi = e.iadd(entry, three)?;
            let ah_place = e.scene(pi)?;
            e.dispatch(ah, &cases, &[ah_place, r, payload])?;
            let ok = e.running()?;
            let verdict = e.load_rcx(r, rcx::VERDICT)?;
            let ign = e.c_u32(rcx::VERDICT_IGNORE);
            let kept =
                e.b.i_not_equal(e.t_bool, None, verdict, ign)
                    .map_err(internal)?;
            let keep =
                e.b.logical_and(e.t_bool, None, ok, kept)
                    .map_err(internal)?;
            e.if_then(keep, |e| {
                let one = e.c_u32(1);
                e.store_rcx(r, rcx::ACCEPTED, one)?;
                e.store_rcx(r, rcx::ACC_T, t)?;
                e.store_rcx(r, rcx::CLOSEST, t)?;
                let prim = e.load_rcx(r, rcx::PRIM)?;
                e.store_rcx(r, rcx::ACC_PRIM, prim)?;
                e.store_rcx(r, rcx::ACC_INST, instance)?;
                e.store_rcx(r, rcx::ACC_SLOT, slot)?;
                let cand = e.load_rcx(r, rcx::CAND)?;
                e.store_rcx(r, rcx::COMMITTED, cand)?;
                let term = e.c_u32(rcx::VERDICT_TERMINATE);
                let stop =
                    e.b.i_equal(e.t_bool, None, verdict, term)
                        .map_err(internal)?;
                let was = e.load_rcx(r, rcx::TERMINATED)?;
                let t1 = e.c_u32(1);
                let now = e.b.select(e.t_u32, None, stop, t1, was).map_err(internal)?;
                e.store_rcx(r, rcx::TERMINATED, now)?;
                if let Some(d) = dst {
                    let yes = e.konst(e.t_bool, ScalarType::Pred, 1);
                    e.b.store(d, yes, None, []).map_err(internal)?;
                }
                Ok(())
            })
        },
    )
}

/// Whether the trace of ray context `r` goes on: no exception, no `terminate_ray`.
pub(crate) fn live(e: &mut Emit, r: Word) -> Res<Word> {
    let ok = e.running()?;
    let term = e.load_rcx(r, rcx::TERMINATED)?;
    let zero = e.c_u32(0);
    let on = e.b.i_equal(e.t_bool, None, term, zero).map_err(internal)?;
    e.b.logical_and(e.t_bool, None, ok, on).map_err(internal)
}

/// The first word of instance `instance`'s record in the scene tables (`I_*`).
pub(crate) fn instance_record(e: &mut Emit, instance: Word) -> Res<Word> {
    let insts = e.scene_header(SCENE_INSTANCES)?;
    let iw = e.c_u32(INSTANCE_WORDS);
    let rec = e.imul(instance, iw)?;
    e.iadd(insts, rec)
}

/// `ignore_intersection` and `terminate_ray`: the any hit program's verdict, and its end.
pub(crate) fn verdict(f: &mut Func, v: u32) -> Res<()> {
    let r = f.rcx.expect("an any hit program has a ray context");
    let c = f.e.c_u32(v);
    f.e.store_rcx(r, rcx::VERDICT, c)?;
    let x = f.e.c_u32(EXIT_STATE);
    f.set_pc(x)
}

/// Stores member `k` of the ray context of level `level` (an id).
fn store_level_rcx(e: &mut Emit, level: Word, k: u32, v: Word) -> Res<()> {
    let t = e.rcx_member_type(k);
    let kk = e.c_u32(k);
    let p = e.level_ptr(e.lv.rcx, level, &[kk], t)?;
    e.b.store(p, v, None, []).map_err(internal)
}

/// `trace.f32 root, origin, direction, ray_type, tmin, tmax, payload`: the ray and the
/// payload go to the next level, and the program suspends; the entry point's loop traverses,
/// runs the hit or miss program, and resumes it at the next state. Past the depth limit:
/// STACK_OVERFLOW.
pub(crate) fn trace(f: &mut Func, inst: &Inst, next: u32) -> Res<()> {
    let prec = inst.ty.and_then(|t| t.elem()).unwrap_or(ScalarType::F32);
    let root = value(f, &inst.args[0])?;
    let origin = value(f, &inst.args[1])?;
    let dir = value(f, &inst.args[2])?;
    let Operand::RayType(rt) = inst.args[3] else {
        unreachable!("the verifier checked the operands")
    };
    let tmin = value(f, &inst.args[4])?;
    let tmax = value(f, &inst.args[5])?;
    let Some(Operand::Reg(p)) = inst.args.get(6) else {
        unreachable!("the verifier checked the operands")
    };
    let pty = f.p.regs[p.index()].ty;
    let payload = value(f, &inst.args[6])?;
    let ray_type = f.e.m.ray_types[rt.index()].index;
    let e = &mut *f.e;
    // The interpreter holds an f32 ray in f64: its signalling NaNs read back quiet.
    let (origin, dir, tmin, tmax) = if prec == ScalarType::F32 {
        let (v3, s) = (
            Type::Vector(ScalarType::F32, 3),
            Type::Scalar(ScalarType::F32),
        );
        (
            crate::arith::through_f64(e, v3, origin)?,
            crate::arith::through_f64(e, v3, dir)?,
            crate::arith::through_f64(e, s, tmin)?,
            crate::arith::through_f64(e, s, tmax)?,
        )
    } else {
        (origin, dir, tmin, tmax)
    };
    // An f32 ray of a launch of f64 rays is widened exactly where it starts.
    let origin = e.widen_to_ray(origin, prec, 3)?;
    let dir = e.widen_to_ray(dir, prec, 3)?;
    let tmin = e.widen_to_ray(tmin, prec, 1)?;
    let tmax = e.widen_to_ray(tmax, prec, 1)?;
    let level =
        e.b.load(e.t_u32, None, e.lv.depth, None, [])
            .map_err(internal)?;
    let max = e.c_u32(e.max_depth);
    let over =
        e.b.u_greater_than_equal(e.t_bool, None, level, max)
            .map_err(internal)?;
    e.if_else(
        over,
        |e| {
            let z = e.c_u32(0);
            e.raise(STATE_EXCEPTION, codes::STACK_OVERFLOW, [z, z, z])
        },
        |e| {
            let one = e.c_u32(1);
            let l1 = e.iadd(level, one)?;
            let slot = e.level_ptr(e.lv.rcx, l1, &[], e.t_rcx)?;
            let null = e.null(e.t_rcx);
            e.b.store(slot, null, None, []).map_err(internal)?;
            store_level_rcx(e, l1, rcx::ORIGIN, origin)?;
            store_level_rcx(e, l1, rcx::DIR, dir)?;
            store_level_rcx(e, l1, rcx::TMIN, tmin)?;
            store_level_rcx(e, l1, rcx::TMAX, tmax)?;
            store_level_rcx(e, l1, rcx::CLOSEST, tmax)?;
            let rtc = e.c_u32(ray_type);
            store_level_rcx(e, l1, rcx::TYPE, rtc)?;
            let wide = e.c_u32((e.all_f64 || prec == ScalarType::F64) as u32);
            store_level_rcx(e, l1, rcx::WIDE, wide)?;
            let mut words = Vec::new();
            to_words(e, pty, payload, &mut words)?;
            for (k, w) in words.into_iter().enumerate() {
                let kk = e.c_u32(k as u32);
                let p = e.level_ptr(e.lv.payload, l1, &[kk], e.t_u32)?;
                e.b.store(p, w, None, []).map_err(internal)?;
            }
            e.b.store(e.lv.trace_node, root, None, [])
                .map_err(internal)?;
            e.b.store(e.lv.trace_type, rtc, None, [])
                .map_err(internal)?;
            e.b.store(e.lv.trace_flag, one, None, [])
                .map_err(internal)?;
            let n =
                e.b.load(e.t_u32, None, e.lv.rays, None, [])
                    .map_err(internal)?;
            let n1 = e.iadd(n, one)?;
            e.b.store(e.lv.rays, n1, None, []).map_err(internal)
        },
    )?;
    let (n, x) = (e.c_u32(next), e.c_u32(EXIT_STATE));
    let pc = e.b.select(e.t_u32, None, over, x, n).map_err(internal)?;
    f.set_pc(pc)
}

/// The state after a trace: the payload register as the trace's programs left it.
pub(crate) fn resume_payload(f: &mut Func, r: rtx_ir::Reg) -> Res<()> {
    let ty = f.p.regs[r.index()].ty;
    let n = rtx_lower::components(f.e.m, ty).map_or(0, |c| c.len() as u32);
    let var = f.regs[r.index()];
    let e = &mut *f.e;
    let level =
        e.b.load(e.t_u32, None, e.lv.depth, None, [])
            .map_err(internal)?;
    let one = e.c_u32(1);
    let l1 = e.iadd(level, one)?;
    let mut words = Vec::new();
    for k in 0..n {
        let kk = e.c_u32(k);
        let p = e.level_ptr(e.lv.payload, l1, &[kk], e.t_u32)?;
        words.push(e.b.load(e.t_u32, None, p, None, []).map_err(internal)?);
    }
    let v = from_words(e, ty, &mut words.into_iter())?;
    e.b.store(var, v, None, []).map_err(internal)
}
