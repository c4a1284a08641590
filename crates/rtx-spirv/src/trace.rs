//! A trace function: one ray's traversal of a GeometryGroup's 4-wide box nodes (the CPU's
//! `BoxWalk`, step for step: the same slab test, children taken near to far with the same
//! order among equal distances, each node entered against the closest hit so far), the
//! intersection program of each candidate primitive, then the closest hit or miss program
//! one depth down.

use crate::emit::{internal, rcx, Emit, FnKey, Res};
use crate::hit::material_entry_dyn;
use crate::layout::*;
use rspirv::spirv::{self, StorageClass, Word};
use rtx_ir::{ProgId, ProgramKind, ScalarType, Type};

/// The slab test's growth of each exit distance (`rtx_bvh::node::enter4`).
fn grow() -> f32 {
    1.0 + 2.0 * rtx_bvh::GAMMA3
}

/// The payload struct of rays of type `ray_type`.
fn payload_of(e: &Emit, ray_type: u32) -> Res<rtx_ir::StructId> {
    e.m.ray_types
        .iter()
        .find(|r| r.index == ray_type)
        .map(|r| r.payload)
        .ok_or_else(|| {
            crate::EmitError(format!(
                "a trace of ray type {ray_type}, which the module does not declare"
            ))
        })
}

/// Starts function `key` of the trace signature `void(node, ray, payload)`.
fn begin(e: &mut Emit, key: FnKey, ray_type: u32, name: String) -> Res<[Word; 3]> {
    let payload_struct = payload_of(e, ray_type)?;
    let f = e.functions[&key];
    let ft = e.payload_fn_type(payload_struct);
    e.b.begin_function(e.t_void, Some(f), spirv::FunctionControl::NONE, ft)
        .map_err(internal)?;
    e.b.name(f, name);
    let node = e.b.function_parameter(e.t_u32).map_err(internal)?;
    let pr = e.ptr(StorageClass::Function, e.t_rcx);
    let r = e.b.function_parameter(pr).map_err(internal)?;
    let st = e.ty(Type::Struct(payload_struct));
    let pp = e.ptr(StorageClass::Function, st);
    let payload = e.b.function_parameter(pp).map_err(internal)?;
    e.b.begin_block(None).map_err(internal)?;
    Ok([node, r, payload])
}

/// The entry point's locals for the state machine: the program counter a level's program
/// returned, whether the loop is over, and the context and payload a call takes by pointer
/// (a pointer into level storage cannot be passed), one payload per payload struct.
pub struct MainVars {
    pub ret: Word,
    pub done: Word,
    pub rcx: Word,
    pub payloads: Vec<(rtx_ir::StructId, Word)>,
}

impl MainVars {
    pub fn declare(e: &mut Emit) -> MainVars {
        let pu = e.ptr(StorageClass::Function, e.t_u32);
        let z = e.c_u32(0);
        let ret = e.b.variable(pu, None, StorageClass::Function, Some(z));
        let done = e.b.variable(pu, None, StorageClass::Function, Some(z));
        let pr = e.ptr(StorageClass::Function, e.t_rcx);
        let rcx = e.b.variable(pr, None, StorageClass::Function, None);
        let mut payloads: Vec<(rtx_ir::StructId, Word)> = Vec::new();
        for r in &e.m.ray_types {
            if payloads.iter().any(|(s, _)| *s == r.payload) {
                continue;
            }
            let st = e.ty(Type::Struct(r.payload));
            let pp = e.ptr(StorageClass::Function, st);
            payloads.push((
                r.payload,
                e.b.variable(pp, None, StorageClass::Function, None),
            ));
        }
        MainVars {
            ret,
            done,
            rcx,
            payloads,
        }
    }
}

/// Level `level`'s ray context and payload (of struct `s`) into the main's locals.
fn enter_level(e: &mut Emit, mv: &MainVars, level: Word, s: rtx_ir::StructId) -> Res<Word> {
    let p = e.level_ptr(e.lv.rcx, level, &[], e.t_rcx)?;
    let r = e.b.load(e.t_rcx, None, p, None, []).map_err(internal)?;
    e.b.store(mv.rcx, r, None, []).map_err(internal)?;
    let local = mv.payloads.iter().find(|(x, _)| *x == s).unwrap().1;
    let t = Type::Struct(s);
    let n = rtx_lower::components(e.m, t).map_or(0, |c| c.len() as u32);
    let mut words = Vec::new();
    for k in 0..n {
        let kk = e.c_u32(k);
        let q = e.level_ptr(e.lv.payload, level, &[kk], e.t_u32)?;
        words.push(e.b.load(e.t_u32, None, q, None, []).map_err(internal)?);
    }
    let v = crate::inst::from_words(e, t, &mut words.into_iter())?;
    e.b.store(local, v, None, []).map_err(internal)?;
    Ok(local)
}

/// The main's locals back into level `level`.
fn leave_level(e: &mut Emit, mv: &MainVars, level: Word, s: rtx_ir::StructId) -> Res<()> {
    let r =
        e.b.load(e.t_rcx, None, mv.rcx, None, [])
            .map_err(internal)?;
    let p = e.level_ptr(e.lv.rcx, level, &[], e.t_rcx)?;
    e.b.store(p, r, None, []).map_err(internal)?;
    let local = mv.payloads.iter().find(|(x, _)| *x == s).unwrap().1;
    let t = Type::Struct(s);
    let st = e.ty(t);
    let v = e.b.load(st, None, local, None, []).map_err(internal)?;
    let mut words = Vec::new();
    crate::inst::to_words(e, t, v, &mut words)?;
    for (k, w) in words.into_iter().enumerate() {
        let kk = e.c_u32(k as u32);
        let q = e.level_ptr(e.lv.payload, level, &[kk], e.t_u32)?;
        e.b.store(q, w, None, []).map_err(internal)?;
    }
    Ok(())
}

fn level_word(e: &mut Emit, array: Word, level: Word) -> Res<Word> {
    let p = e.level_ptr(array, level, &[], e.t_u32)?;
    e.b.load(e.t_u32, None, p, None, []).map_err(internal)
}

fn set_level_word(e: &mut Emit, array: Word, level: Word, v: Word) -> Res<()> {
    let p = e.level_ptr(array, level, &[], e.t_u32)?;
    e.b.store(p, v, None, []).map_err(internal)
}

/// The state machine of a launch index: level 0 runs the ray generation program; a program
/// that suspends at a trace is resumed once the ray's traversal and its closest hit or miss
/// program (one level down) have run; a program that returns hands back to the level above.
pub(crate) fn run_levels(e: &mut Emit, raygen: ProgId) -> Res<()> {
    let mv = e.main_vars.take().expect("main declared its locals");
    let m = e.m;
    let z = e.c_u32(0);
    let rg = e.c_u32(raygen.index() as u32);
    let pl = e.c_u32(PLACE_RAYGEN);
    set_level_word(e, e.lv.prog, z, rg)?;
    set_level_word(e, e.lv.place, z, pl)?;
    set_level_word(e, e.lv.pc, z, z)?;
    // The programs a level can run: the ray generation program, every closest hit and miss.
    let mut programs = vec![(raygen, None)];
    for (i, p) in m.programs.iter().enumerate() {
        if matches!(p.kind, ProgramKind::ClosestHit | ProgramKind::Miss)
            && p.payload
                .is_some_and(|s| mv.payloads.iter().any(|(x, _)| *x == s))
        {
            programs.push((ProgId::new(i), p.payload));
        }
    }
    let (header, body, cont, merge) = (e.b.id(), e.b.id(), e.b.id(), e.b.id());
    e.b.branch(header).map_err(internal)?;
    e.b.begin_block(Some(header)).map_err(internal)?;
    e.b.loop_merge(merge, cont, spirv::LoopControl::NONE, [])
        .map_err(internal)?;
    e.b.branch(body).map_err(internal)?;
    e.b.begin_block(Some(body)).map_err(internal)?;
    let d =
        e.b.load(e.t_u32, None, e.lv.depth, None, [])
            .map_err(internal)?;
    let prog = level_word(e, e.lv.prog, d)?;
    let place = level_word(e, e.lv.place, d)?;
    let pc = level_word(e, e.lv.pc, d)?;
    e.b.store(e.lv.trace_flag, z, None, []).map_err(internal)?;
    // The level's program, resumed at its state.
    let sw_merge = e.b.id();
    let labels: Vec<Word> = programs.iter().map(|_| e.b.id()).collect();
    e.b.selection_merge(sw_merge, spirv::SelectionControl::NONE)
        .map_err(internal)?;
    let cases = programs
        .iter()
        .zip(&labels)
        .map(|((p, _), l)| (rspirv::dr::Operand::LiteralBit32(p.index() as u32), *l));
    e.b.switch(prog, sw_merge, cases).map_err(internal)?;
    for ((p, payload), l) in programs.iter().zip(&labels) {
        e.b.begin_block(Some(*l)).map_err(internal)?;
        let key = e.program_key(*p, 0, 0);
        let fun = e.func(key);
        let r = match payload {
            None => {
                e.b.function_call(e.t_u32, None, fun, [place, pc])
                    .map_err(internal)?
            }
            Some(s) => {
                let local = enter_level(e, &mv, d, *s)?;
                let r =
                    e.b.function_call(e.t_u32, None, fun, [place, pc, mv.rcx, local])
                        .map_err(internal)?;
                leave_level(e, &mv, d, *s)?;
                r
            }
        };
        e.b.store(mv.ret, r, None, []).map_err(internal)?;
        e.b.branch(sw_merge).map_err(internal)?;
    }
    e.b.begin_block(Some(sw_merge)).map_err(internal)?;
    let ok = e.running()?;
    let one = e.c_u32(1);
    e.if_else(
        ok,
        |e| {
            let flag =
                e.b.load(e.t_u32, None, e.lv.trace_flag, None, [])
                    .map_err(internal)?;
            let z = e.c_u32(0);
            let traced = e.b.i_not_equal(e.t_bool, None, flag, z).map_err(internal)?;
            e.if_else(
                traced,
                |e| {
                    let r =
                        e.b.load(e.t_u32, None, mv.ret, None, [])
                            .map_err(internal)?;
                    set_level_word(e, e.lv.pc, d, r)?;
                    descend(e, &mv, d)
                },
                |e| {
                    // Returned: the level above resumes, or the launch index is done.
                    let z = e.c_u32(0);
                    let top = e.b.i_equal(e.t_bool, None, d, z).map_err(internal)?;
                    e.if_else(
                        top,
                        |e| e.b.store(mv.done, one, None, []).map_err(internal),
                        |e| {
                            let up = e.b.i_sub(e.t_u32, None, d, one).map_err(internal)?;
                            e.b.store(e.lv.depth, up, None, []).map_err(internal)
                        },
                    )
                },
            )
        },
        |e| e.b.store(mv.done, one, None, []).map_err(internal),
    )?;
    e.b.branch(cont).map_err(internal)?;
    e.b.begin_block(Some(cont)).map_err(internal)?;
    let dn =
        e.b.load(e.t_u32, None, mv.done, None, [])
            .map_err(internal)?;
    let over = e.b.i_not_equal(e.t_bool, None, dn, z).map_err(internal)?;
    e.b.branch_conditional(over, merge, header, [])
        .map_err(internal)?;
    e.b.begin_block(Some(merge)).map_err(internal)?;
    e.main_vars = Some(mv);
    Ok(())
}

/// The suspended trace of level `d`: the ray (at level d + 1) traversed, then its closest
/// hit or miss program made level d + 1's (or, with none, level d resumes).
fn descend(e: &mut Emit, mv: &MainVars, d: Word) -> Res<()> {
    let m = e.m;
    let one = e.c_u32(1);
    let l1 = e.iadd(d, one)?;
    let node =
        e.b.load(e.t_u32, None, e.lv.trace_node, None, [])
            .map_err(internal)?;
    let rt =
        e.b.load(e.t_u32, None, e.lv.trace_type, None, [])
            .map_err(internal)?;
    let mut types: Vec<(u32, rtx_ir::StructId)> =
        m.ray_types.iter().map(|r| (r.index, r.payload)).collect();
    types.sort_by_key(|t| t.0);
    types.dedup_by_key(|t| t.0);
    let sw_merge = e.b.id();
    let labels: Vec<Word> = types.iter().map(|_| e.b.id()).collect();
    e.b.selection_merge(sw_merge, spirv::SelectionControl::NONE)
        .map_err(internal)?;
    let cases = types
        .iter()
        .zip(&labels)
        .map(|((t, _), l)| (rspirv::dr::Operand::LiteralBit32(*t), *l));
    e.b.switch(rt, sw_merge, cases).map_err(internal)?;
    for ((t, s), l) in types.iter().zip(&labels) {
        e.b.begin_block(Some(*l)).map_err(internal)?;
        let local = enter_level(e, mv, l1, *s)?;
        let walker = e.func(FnKey::Traverse { ray_type: *t });
        e.b.function_call(e.t_void, None, walker, [node, mv.rcx, local])
            .map_err(internal)?;
        leave_level(e, mv, l1, *s)?;
        e.b.branch(sw_merge).map_err(internal)?;
    }
    e.b.begin_block(Some(sw_merge)).map_err(internal)?;
    let ok = e.running()?;
    e.if_then(ok, |e| {
        let k = e.c_u32(rcx::ACCEPTED);
        let ap = e.level_ptr(e.lv.rcx, l1, &[k], e.t_u32)?;
        let accepted = e.b.load(e.t_u32, None, ap, None, []).map_err(internal)?;
        let z = e.c_u32(0);
        let hit =
            e.b.i_not_equal(e.t_bool, None, accepted, z)
                .map_err(internal)?;
        // The program to run and its place: the hit's closest hit program, or the miss
        // program of the ray type.
        let member = |e: &mut Emit, k: u32| -> Res<Word> {
            let t = e.rcx_member_type(k);
            let kk = e.c_u32(k);
            let p = e.level_ptr(e.lv.rcx, l1, &[kk], t)?;
            e.b.load(t, None, p, None, []).map_err(internal)
        };
        let inst = member(e, rcx::ACC_INST)?;
        let slot = member(e, rcx::ACC_SLOT)?;
        let (entry, _) = material_entry_dyn(e, inst, rt, slot)?;
        let off = e.scene_header(SCENE_MISS)?;
        let two = e.c_u32(2);
        let mi = e.imul(rt, two)?;
        let miss_at = e.iadd(off, mi)?;
        let at =
            e.b.select(e.t_u32, None, hit, entry, miss_at)
                .map_err(internal)?;
        let prog = e.scene(at)?;
        let one = e.c_u32(1);
        let pi = e.iadd(at, one)?;
        let place = e.scene(pi)?;
        // A hit's distance and primitive, for the closest hit program.
        e.if_then(hit, |e| {
            let t = member(e, rcx::ACC_T)?;
            let prim = member(e, rcx::ACC_PRIM)?;
            for (k, v) in [(rcx::HIT_T, t), (rcx::PRIM, prim)] {
                let ty = e.rcx_member_type(k);
                let kk = e.c_u32(k);
                let p = e.level_ptr(e.lv.rcx, l1, &[kk], ty)?;
                e.b.store(p, v, None, []).map_err(internal)?;
            }
            Ok(())
        })?;
        let none = e.c_u32(NONE);
        let runs =
            e.b.i_not_equal(e.t_bool, None, prog, none)
                .map_err(internal)?;
        e.if_then(runs, |e| {
            set_level_word(e, e.lv.prog, l1, prog)?;
            set_level_word(e, e.lv.place, l1, place)?;
            let z = e.c_u32(0);
            set_level_word(e, e.lv.pc, l1, z)?;
            e.b.store(e.lv.depth, l1, None, []).map_err(internal)
        })
    })
}

/// The traversal of a ray of type `ray_type` under `node`: the candidates it finds through
/// their intersection programs, the closest accepted left in the ray context.
pub(crate) fn traverse_function(e: &mut Emit, ray_type: u32) -> Res<()> {
    let key = FnKey::Traverse { ray_type };
    let [node, r, payload] = begin(e, key, ray_type, format!("traverse_{ray_type}"))?;
    // Locals: the traversal stack of (child, count) pairs, its height, the leaf range left,
    // and whether the walk is over.
    let uvec2 = e.uint_vec(32, 2);
    let n = e.c_u32(TRAVERSAL_STACK);
    let arr = e.b.type_array(uvec2, n);
    let parr = e.ptr(StorageClass::Function, arr);
    let stack = e.b.variable(parr, None, StorageClass::Function, None);
    let pu = e.ptr(StorageClass::Function, e.t_u32);
    let zero = e.c_u32(0);
    let local = |e: &mut Emit| e.b.variable(pu, None, StorageClass::Function, Some(zero));
    let sp = local(e);
    let next = local(e);
    let end = local(e);
    let done = local(e);
    let best = local(e);
    let pb = e.ptr(StorageClass::Function, e.t_bool);
    let kept = e.b.variable(pb, None, StorageClass::Function, None);

    let nodes = e.scene_header(SCENE_NODES)?;
    let exists =
        e.b.u_less_than(e.t_bool, None, node, nodes)
            .map_err(internal)?;
    let rt = ray_type;
    e.if_else(
        exists,
        |e| {
            let off = e.scene_header(SCENE_NODE_GROUP)?;
            let i = e.iadd(off, node)?;
            let group = e.scene(i)?;
            let off = e.scene_header(SCENE_NODE_MASK)?;
            let i = e.iadd(off, node)?;
            let mask = e.scene(i)?;
            let none = e.c_u32(NONE);
            let no_group = e.b.i_equal(e.t_bool, None, group, none).map_err(internal)?;
            e.if_else(
                no_group,
                |e| {
                    let why = e.c_u32(WHY_NOT_A_GROUP);
                    let z = e.c_u32(0);
                    e.raise(STATE_UNSUPPORTED, 0, [node, why, z])
                },
                |e| {
                    let vis = visible(e, mask, rt)?;
                    let hit = can_hit(e, r)?;
                    let go =
                        e.b.logical_and(e.t_bool, None, vis, hit)
                            .map_err(internal)?;
                    e.if_then(go, |e| {
                        let off = e.scene_header(SCENE_GROUP_ROOT)?;
                        let gw = e.c_u32(GROUP_WORDS);
                        let gi = e.imul(group, gw)?;
                        let i = e.iadd(off, gi)?;
                        let one = e.c_u32(1);
                        let ki = e.iadd(i, one)?;
                        let kind = e.scene(ki)?;
                        let z = e.c_u32(0);
                        let tris = e.b.i_not_equal(e.t_bool, None, kind, z).map_err(internal)?;
                        // f64 rays walk a box group's binary tree, as the CPU's do.
                        let wide_root = e.scene(i)?;
                        let two = e.c_u32(2);
                        let bi = e.iadd(i, two)?;
                        let binary_root = e.scene(bi)?;
                        let w = |triangles, prec| Walk {
                            triangles,
                            prec,
                            binary: prec == ScalarType::F64 && !triangles,
                            root: if triangles || prec == ScalarType::F32 {
                                wide_root
                            } else {
                                binary_root
                            },
                            r,
                            payload,
                            node,
                            ray_type: rt,
                            stack,
                            sp,
                            next,
                            end,
                            done,
                            best,
                            kept,
                        };
                        let walks = |e: &mut Emit, prec| {
                            let (wt, wb) = (w(true, prec), w(false, prec));
                            e.if_else(tris, |e| walk(e, wt), |e| walk(e, wb))
                        };
                        if e.ray_f == ScalarType::F32 || e.all_f64 {
                            return walks(e, e.ray_f);
                        }
                        // Rays of both precisions: each keeps its own.
                        let wide = e.load_rcx(r, rcx::WIDE)?;
                        let z = e.c_u32(0);
                        let f64_ray = e.b.i_not_equal(e.t_bool, None, wide, z).map_err(internal)?;
                        e.if_else(
                            f64_ray,
                            |e| walks(e, ScalarType::F64),
                            |e| walks(e, ScalarType::F32),
                        )
                    })
                },
            )
        },
        |e| {
            let z = e.c_u32(0);
            e.raise(STATE_NO_NODE, 0, [node, z, z])
        },
    )?;
    e.b.ret().map_err(internal)?;
    e.b.end_function().map_err(internal)?;
    Ok(())
}
/// Whether rays of type `rt` see something with ray mask `mask` (types 32 and up always).
pub(crate) fn visible(e: &mut Emit, mask: Word, rt: u32) -> Res<Word> {
    if rt >= 32 {
        return Ok(e.konst(e.t_bool, ScalarType::Pred, 1));
    }
    let k = e.c_u32(rt);
    let sh =
        e.b.shift_right_logical(e.t_u32, None, mask, k)
            .map_err(internal)?;
    let one = e.c_u32(1);
    let bit = e.b.bitwise_and(e.t_u32, None, sh, one).map_err(internal)?;
    e.b.i_equal(e.t_bool, None, bit, one).map_err(internal)
}

/// `Ray::can_hit`: no NaN in the origin, direction, tmin or tmax.
fn can_hit(e: &mut Emit, r: Word) -> Res<Word> {
    let mut any = None;
    for k in [rcx::ORIGIN, rcx::DIR, rcx::TMIN, rcx::TMAX] {
        let v = e.load_rcx(r, k)?;
        let n = if k == rcx::ORIGIN || k == rcx::DIR {
            3
        } else {
            1
        };
        let t = Type::with_lanes(e.ray_f, n);
        let nan = crate::inst::is_nan(e, t, v)?;
        let nan = if n > 1 {
            e.b.any(e.t_bool, None, nan).map_err(internal)?
        } else {
            nan
        };
        any = Some(match any {
            None => nan,
            Some(a) => e.b.logical_or(e.t_bool, None, a, nan).map_err(internal)?,
        });
    }
    e.b.logical_not(e.t_bool, None, any.unwrap())
        .map_err(internal)
}

pub(crate) struct Walk {
    /// A triangle group (8-wide nodes over blocks of triangles), else box nodes.
    pub(crate) triangles: bool,
    /// The ray's precision, which the walk's tests work in (the ray context holds it in
    /// `Emit::ray_f`, which may be wider).
    pub(crate) prec: ScalarType,
    /// Box nodes holding a binary tree (`DeviceGroup::binary_root`), which f64 rays walk
    /// as `rtx_host::Bvh::traverse` does: of two children entered at the same distance,
    /// the left one first.
    pub(crate) binary: bool,
    pub(crate) r: Word,
    pub(crate) payload: Word,
    pub(crate) node: Word,
    pub(crate) root: Word,
    pub(crate) ray_type: u32,
    pub(crate) stack: Word,
    pub(crate) sp: Word,
    pub(crate) next: Word,
    pub(crate) end: Word,
    pub(crate) done: Word,
    /// The triangle BVH's primitive of the closest hit so far (`rtx_bvh::kernel::ties_lose`),
    /// and whether the last report was kept.
    pub(crate) best: Word,
    pub(crate) kept: Word,
}

pub(crate) fn load(e: &mut Emit, v: Word) -> Res<Word> {
    e.b.load(e.t_u32, None, v, None, []).map_err(internal)
}
pub(crate) fn store(e: &mut Emit, v: Word, x: Word) -> Res<()> {
    e.b.store(v, x, None, []).map_err(internal)
}

/// A pointer to stack entry `i`.
fn entry_ptr(e: &mut Emit, w: &Walk, i: Word) -> Res<Word> {
    let uvec2 = e.uint_vec(32, 2);
    let p = e.ptr(StorageClass::Function, uvec2);
    e.b.access_chain(p, None, w.stack, [i]).map_err(internal)
}

/// Float member `k` of the walk's ray context in the walk's precision: an f32 ray's values
/// in a wider context are f32 values, and its closest distance rounds to nearest (`as f32`)
/// where an f64 candidate set it.
pub(crate) fn ray_member(e: &mut Emit, w: &Walk, k: u32) -> Res<Word> {
    let v = e.load_rcx(w.r, k)?;
    if w.prec == e.ray_f {
        return Ok(v);
    }
    let lanes = if k == rcx::ORIGIN || k == rcx::DIR {
        3
    } else {
        1
    };
    let t = e.ty(Type::with_lanes(w.prec, lanes));
    e.b.f_convert(t, None, v).map_err(internal)
}

fn walk(e: &mut Emit, w: Walk) -> Res<()> {
    let wide = w.prec == ScalarType::F64;
    let rf = w.prec;
    let ft = e.scalar(rf);
    let org = ray_member(e, &w, rcx::ORIGIN)?;
    let dir = ray_member(e, &w, rcx::DIR)?;
    let tmin = ray_member(e, &w, rcx::TMIN)?;
    let one_bits = if wide {
        1f64.to_bits()
    } else {
        1f32.to_bits() as u64
    };
    let one = e.splat_const(rf, 3, one_bits);
    let inv = crate::inst::farith(e, rtx_ir::Opcode::Div, Type::Vector(rf, 3), one, dir)?;
    let mut o = Vec::new();
    let mut iv = Vec::new();
    let mut neg = Vec::new();
    for a in 0..3 {
        o.push(e.extract(ft, org, a)?);
        let x = e.extract(ft, inv, a)?;
        iv.push(x);
        if !wide {
            let bits = e.b.bitcast(e.t_u32, None, x).map_err(internal)?;
            let s31 = e.c_u32(31);
            let sign =
                e.b.shift_right_logical(e.t_u32, None, bits, s31)
                    .map_err(internal)?;
            let one_u = e.c_u32(1);
            neg.push(e.b.i_equal(e.t_bool, None, sign, one_u).map_err(internal)?);
        }
    }
    // Box-node leaves may hold triangles too (a group that mixes them with programmable
    // geometry), so every walk shears the ray, as the CPU's walk does once per group.
    let sheared = if wide {
        crate::triangle::shear64(e, org, dir)?
    } else {
        crate::triangle::shear(e, org, dir)?
    };
    let none = e.c_u32(NONE);
    store(e, w.best, none)?;
    // The root on the stack.
    let uvec2 = e.uint_vec(32, 2);
    let z = e.c_u32(0);
    let first =
        e.b.composite_construct(uvec2, None, [w.root, z])
            .map_err(internal)?;
    let p0 = entry_ptr(e, &w, z)?;
    e.b.store(p0, first, None, []).map_err(internal)?;
    let one_u = e.c_u32(1);
    store(e, w.sp, one_u)?;
    let (header, body, cont, merge) = (e.b.id(), e.b.id(), e.b.id(), e.b.id());
    e.b.branch(header).map_err(internal)?;
    e.b.begin_block(Some(header)).map_err(internal)?;
    e.b.loop_merge(merge, cont, spirv::LoopControl::NONE, [])
        .map_err(internal)?;
    e.b.branch(body).map_err(internal)?;
    e.b.begin_block(Some(body)).map_err(internal)?;
    let nx = load(e, w.next)?;
    let en = load(e, w.end)?;
    let in_leaf = e.b.u_less_than(e.t_bool, None, nx, en).map_err(internal)?;
    e.if_else(
        in_leaf,
        |e| {
            let one = e.c_u32(1);
            let n2 = e.iadd(nx, one)?;
            store(e, w.next, n2)?;
            if w.triangles {
                crate::tri_hit::block(e, &w, nx, &sheared, tmin)
            } else {
                candidate(e, &w, nx, &sheared, tmin)
            }
        },
        |e| {
            let h = load(e, w.sp)?;
            let z = e.c_u32(0);
            let empty = e.b.i_equal(e.t_bool, None, h, z).map_err(internal)?;
            e.if_else(
                empty,
                |e| {
                    let one = e.c_u32(1);
                    store(e, w.done, one)
                },
                |e| {
                    let one = e.c_u32(1);
                    let h1 = e.b.i_sub(e.t_u32, None, h, one).map_err(internal)?;
                    store(e, w.sp, h1)?;
                    let p = entry_ptr(e, &w, h1)?;
                    let uvec2 = e.uint_vec(32, 2);
                    let top = e.b.load(uvec2, None, p, None, []).map_err(internal)?;
                    let child = e.extract(e.t_u32, top, 0)?;
                    let count = e.extract(e.t_u32, top, 1)?;
                    let z = e.c_u32(0);
                    let leaf =
                        e.b.u_greater_than(e.t_bool, None, count, z)
                            .map_err(internal)?;
                    e.if_else(
                        leaf,
                        |e| {
                            store(e, w.next, child)?;
                            let e2 = e.iadd(child, count)?;
                            store(e, w.end, e2)
                        },
                        |e| enter(e, &w, child, h1, &o, &iv, &neg, tmin),
                    )
                },
            )
        },
    )?;
    e.b.branch(cont).map_err(internal)?;
    e.b.begin_block(Some(cont)).map_err(internal)?;
    let d = load(e, w.done)?;
    let z = e.c_u32(0);
    let over = e.b.i_not_equal(e.t_bool, None, d, z).map_err(internal)?;
    e.b.branch_conditional(over, merge, header, [])
        .map_err(internal)?;
    e.b.begin_block(Some(merge)).map_err(internal)?;
    Ok(())
}

/// The slab test of node `child` (`enter4`), and its entered children pushed far to near.
#[allow(clippy::too_many_arguments)]
fn enter(
    e: &mut Emit,
    w: &Walk,
    child: Word,
    height: Word,
    o: &[Word],
    iv: &[Word],
    neg: &[Word],
    tmin: Word,
) -> Res<()> {
    let f32t = e.scalar(ScalarType::F32);
    let s = Type::Scalar(ScalarType::F32);
    let width: u32 = if w.triangles { 8 } else { 4 };
    let boxes = e.scene_header(if w.triangles {
        SCENE_TRI_NODES
    } else {
        SCENE_BOX_NODES
    })?;
    let nw = e.c_u32(8 * width);
    let at = e.imul(child, nw)?;
    let base = e.iadd(boxes, at)?;
    let word = |e: &mut Emit, k: u32| -> Res<Word> {
        let kk = e.c_u32(k);
        let i = e.iadd(base, kk)?;
        e.scene(i)
    };
    let tmax = ray_member(e, w, rcx::CLOSEST)?;
    let mut entry = Vec::new();
    let mut entered = Vec::new();
    let mut kids = Vec::new();
    let grown_k = e.konst(f32t, ScalarType::F32, grow().to_bits() as u64);
    for k in 0..width {
        let c = word(e, 6 * width + k)?;
        let n = word(e, 7 * width + k)?;
        let empty = e.c_u32(rtx_bvh::EMPTY_SLOT);
        let real =
            e.b.i_not_equal(e.t_bool, None, c, empty)
                .map_err(internal)?;
        kids.push((c, n));
        if w.prec == ScalarType::F64 {
            let (en, inside) = slab64(e, &word, width, k, o, iv, tmin, tmax)?;
            let take =
                e.b.logical_and(e.t_bool, None, inside, real)
                    .map_err(internal)?;
            entry.push(en);
            entered.push(take);
            continue;
        }
        let mut en = tmin;
        let mut ex = tmax;
        for a in 0..3u32 {
            let lo = word(e, a * width + k)?;
            let hi = word(e, 3 * width + a * width + k)?;
            let lo = e.b.bitcast(f32t, None, lo).map_err(internal)?;
            let hi = e.b.bitcast(f32t, None, hi).map_err(internal)?;
            let near =
                e.b.select(f32t, None, neg[a as usize], hi, lo)
                    .map_err(internal)?;
            let far =
                e.b.select(f32t, None, neg[a as usize], lo, hi)
                    .map_err(internal)?;
            let d0 = crate::inst::farith(e, rtx_ir::Opcode::Sub, s, near, o[a as usize])?;
            let t0 = crate::inst::farith(e, rtx_ir::Opcode::Mul, s, d0, iv[a as usize])?;
            let d1 = crate::inst::farith(e, rtx_ir::Opcode::Sub, s, far, o[a as usize])?;
            let t1 = crate::inst::farith(e, rtx_ir::Opcode::Mul, s, d1, iv[a as usize])?;
            // `maxps(t0, entry)`: t0 only where it is greater (a NaN keeps the entry).
            let gt =
                e.b.f_ord_greater_than(e.t_bool, None, t0, en)
                    .map_err(internal)?;
            en = e.b.select(f32t, None, gt, t0, en).map_err(internal)?;
            let lt =
                e.b.f_ord_less_than(e.t_bool, None, t1, ex)
                    .map_err(internal)?;
            ex = e.b.select(f32t, None, lt, t1, ex).map_err(internal)?;
        }
        let grown = crate::inst::farith(e, rtx_ir::Opcode::Mul, s, ex, grown_k)?;
        let inside =
            e.b.f_ord_less_than_equal(e.t_bool, None, en, grown)
                .map_err(internal)?;
        let take =
            e.b.logical_and(e.t_bool, None, inside, real)
                .map_err(internal)?;
        entry.push(en);
        entered.push(take);
    }
    // Each entered child's place in the far-to-near order: after those entered farther,
    // and after those as far in an earlier slot (the CPU's stable insertion sort).
    let (one, zero) = (e.c_u32(1), e.c_u32(0));
    let mut count = zero;
    let mut ranks = Vec::new();
    let width = width as usize;
    for k in 0..width {
        let mut rank = zero;
        for j in 0..width {
            if j == k {
                continue;
            }
            // Popped later (lower on the stack): farther, or as far and (for the binary
            // tree, whose left child goes first) in a later slot, (else) an earlier one.
            let as_far_goes_below = if w.binary { j > k } else { j < k };
            let before = if as_far_goes_below {
                e.b.f_ord_greater_than_equal(e.t_bool, None, entry[j], entry[k])
            } else {
                e.b.f_ord_greater_than(e.t_bool, None, entry[j], entry[k])
            }
            .map_err(internal)?;
            let counts =
                e.b.logical_and(e.t_bool, None, before, entered[j])
                    .map_err(internal)?;
            let add =
                e.b.select(e.t_u32, None, counts, one, zero)
                    .map_err(internal)?;
            rank = e.iadd(rank, add)?;
        }
        ranks.push(rank);
        let add =
            e.b.select(e.t_u32, None, entered[k], one, zero)
                .map_err(internal)?;
        count = e.iadd(count, add)?;
    }
    let room = e.c_u32(TRAVERSAL_STACK - 1 - width as u32);
    let full =
        e.b.u_greater_than(e.t_bool, None, height, room)
            .map_err(internal)?;
    e.if_else(
        full,
        |e| {
            e.raise(STATE_STACK_FULL, 0, [w.node, child, height])?;
            let one = e.c_u32(1);
            store(e, w.done, one)
        },
        |e| {
            // Slots not entered write the scratch entry at the top, never read.
            let scratch = e.c_u32(TRAVERSAL_STACK - 1);
            let uvec2 = e.uint_vec(32, 2);
            for k in 0..width {
                let at = e.iadd(height, ranks[k])?;
                let i =
                    e.b.select(e.t_u32, None, entered[k], at, scratch)
                        .map_err(internal)?;
                let v =
                    e.b.composite_construct(uvec2, None, [kids[k].0, kids[k].1])
                        .map_err(internal)?;
                let p = entry_ptr(e, w, i)?;
                e.b.store(p, v, None, []).map_err(internal)?;
            }
            let h2 = e.iadd(height, count)?;
            store(e, w.sp, h2)
        },
    )
}

/// Slot `k` of a node's f64 slab test (`rtx_bvh::kernel64::enter8`, box by box): its entry
/// distance, and whether the ray enters it within [`tmin`, `tmax`]. The f32 boxes widen
/// exactly; an axis whose distances are NaN (0 x infinity: the ray parallel to the slab,
/// from a face) constrains nothing when the origin lies within the slab, and rules the box
/// out when it does not.
#[allow(clippy::too_many_arguments)]
fn slab64(
    e: &mut Emit,
    word: &dyn Fn(&mut Emit, u32) -> Res<Word>,
    width: u32,
    k: u32,
    o: &[Word],
    iv: &[Word],
    tmin: Word,
    tmax: Word,
) -> Res<(Word, Word)> {
    use rtx_ir::Opcode::{Mul, Sub};
    let (f32t, dt) = (e.scalar(ScalarType::F32), e.scalar(ScalarType::F64));
    let d = Type::Scalar(ScalarType::F64);
    let (mut t0, mut t1) = (tmin, tmax);
    let mut out = e.konst(e.t_bool, ScalarType::Pred, 0);
    for a in 0..3u32 {
        let widen = |e: &mut Emit, at: u32| -> Res<Word> {
            let x = word(e, at)?;
            let x = e.b.bitcast(f32t, None, x).map_err(internal)?;
            e.b.f_convert(dt, None, x).map_err(internal)
        };
        let l = widen(e, a * width + k)?;
        let h = widen(e, 3 * width + a * width + k)?;
        let (oa, ia) = (o[a as usize], iv[a as usize]);
        let dl = crate::inst::farith(e, Sub, d, l, oa)?;
        let ta = crate::inst::farith(e, Mul, d, dl, ia)?;
        let dh = crate::inst::farith(e, Sub, d, h, oa)?;
        let tb = crate::inst::farith(e, Mul, d, dh, ia)?;
        let na = crate::inst::is_nan(e, d, ta)?;
        let nb = crate::inst::is_nan(e, d, tb)?;
        let nan = e.b.logical_or(e.t_bool, None, na, nb).map_err(internal)?;
        let below =
            e.b.f_ord_less_than(e.t_bool, None, oa, l)
                .map_err(internal)?;
        let above =
            e.b.f_ord_greater_than(e.t_bool, None, oa, h)
                .map_err(internal)?;
        let outside =
            e.b.logical_or(e.t_bool, None, below, above)
                .map_err(internal)?;
        let gone =
            e.b.logical_and(e.t_bool, None, nan, outside)
                .map_err(internal)?;
        out =
            e.b.logical_or(e.t_bool, None, out, gone)
                .map_err(internal)?;
        // near = ta < tb ? ta : tb; far = tb > ta ? tb : ta.
        let ab =
            e.b.f_ord_less_than(e.t_bool, None, ta, tb)
                .map_err(internal)?;
        let near = e.b.select(dt, None, ab, ta, tb).map_err(internal)?;
        let ba =
            e.b.f_ord_greater_than(e.t_bool, None, tb, ta)
                .map_err(internal)?;
        let far = e.b.select(dt, None, ba, tb, ta).map_err(internal)?;
        // Unless NaN: t0 = near > t0 ? near : t0; t1 = far < t1 ? far : t1.
        let g =
            e.b.f_ord_greater_than(e.t_bool, None, near, t0)
                .map_err(internal)?;
        let n0 = e.b.select(dt, None, g, near, t0).map_err(internal)?;
        let l1 =
            e.b.f_ord_less_than(e.t_bool, None, far, t1)
                .map_err(internal)?;
        let n1 = e.b.select(dt, None, l1, far, t1).map_err(internal)?;
        t0 = e.b.select(dt, None, nan, t0, n0).map_err(internal)?;
        t1 = e.b.select(dt, None, nan, t1, n1).map_err(internal)?;
    }
    let within =
        e.b.f_ord_less_than_equal(e.t_bool, None, t0, t1)
            .map_err(internal)?;
    let kept = e.b.logical_not(e.t_bool, None, out).map_err(internal)?;
    let inside =
        e.b.logical_and(e.t_bool, None, kept, within)
            .map_err(internal)?;
    Ok((t0, inside))
}

/// Entry `p` of a table of (instance, primitive) pairs (`SCENE_LEAVES`, `SCENE_TRI_PRIMS`).
pub(crate) fn pair(e: &mut Emit, table: u32, p: Word) -> Res<(Word, Word)> {
    let base = e.scene_header(table)?;
    let two = e.c_u32(2);
    let at = e.imul(p, two)?;
    let at = e.iadd(base, at)?;
    let inst = e.scene(at)?;
    let one = e.c_u32(1);
    let at1 = e.iadd(at, one)?;
    Ok((inst, e.scene(at1)?))
}

/// An exception, or `terminate_ray`, ends the walk.
pub(crate) fn end_unless_live(e: &mut Emit, w: &Walk) -> Res<()> {
    let go = crate::hit::live(e, w.r)?;
    let stop = e.b.logical_not(e.t_bool, None, go).map_err(internal)?;
    e.if_then(stop, |e| {
        let one = e.c_u32(1);
        store(e, w.done, one)
    })
}

/// Leaf position `p`: its primitive, if the ray type sees its instance, through the
/// instance's intersection program, or for a triangle the triangle test (as
/// `traverse::walk` does for a GeometryGroup's mesh among programmable geometry).
fn candidate(
    e: &mut Emit,
    w: &Walk,
    p: Word,
    sh: &crate::triangle::Sheared,
    tmin: Word,
) -> Res<()> {
    let (inst, prim) = pair(e, SCENE_LEAVES, p)?;
    let none = e.c_u32(NONE);
    let real =
        e.b.i_not_equal(e.t_bool, None, inst, none)
            .map_err(internal)?;
    let m = e.m;
    let isect_cases: Vec<(u32, Word)> = (0..m.programs.len())
        .filter(|&i| m.programs[i].kind == ProgramKind::Intersection)
        .map(|i| {
            let key = e.program_key(ProgId::new(i), 0, w.ray_type);
            (i as u32, e.func(key))
        })
        .collect();
    e.if_then(real, |e| {
        let rec = crate::hit::instance_record(e, inst)?;
        let mask = e.scene(rec)?;
        let vis = visible(e, mask, w.ray_type)?;
        e.if_then(vis, |e| {
            let k = e.c_u32(I_ISECT);
            let i = e.iadd(rec, k)?;
            let isect = e.scene(i)?;
            let k = e.c_u32(I_ISECT_PLACE);
            let i = e.iadd(rec, k)?;
            let place = e.scene(i)?;
            let none = e.c_u32(NONE);
            let triangles = e.b.i_equal(e.t_bool, None, isect, none).map_err(internal)?;
            e.if_else(
                triangles,
                |e| crate::tri_hit::box_triangle(e, w, p, sh, tmin),
                |e| {
                    e.store_rcx(w.r, rcx::PRIM, prim)?;
                    e.store_rcx(w.r, rcx::INST, inst)?;
                    let z = e.c_u32(0);
                    e.store_rcx(w.r, rcx::PENDING, z)?;
                    let zw = e.null(e.t_attr_words);
                    e.store_rcx(w.r, rcx::CAND, zw)?;
                    e.dispatch(isect, &isect_cases, &[place, w.r, w.payload])?;
                    end_unless_live(e, w)
                },
            )
        })
    })
}
