//! Built-in triangles as a walk meets them: each lane of a leaf block of the triangle BVH,
//! or a mesh's triangle in a box-node leaf, tested with the watertight test against the
//! closest hit so far, and a hit's record, with the attributes the module declares computed
//! as `rtx_host::triangle_attributes` computes them.

use crate::emit::{internal, rcx, Emit, Res};
use crate::layout::*;
use crate::trace::{end_unless_live, load, pair, visible, Walk};
use rspirv::spirv::Word;
use rtx_bvh::TriangleTest;
use rtx_ir::{ScalarType, Type};

/// The triangle at leaf position `p` of a box-node walk (`SCENE_LEAF_TRI`, none for a
/// primitive past its mesh's end): its test against the closest hit so far, and its hit.
pub(crate) fn box_triangle(
    e: &mut Emit,
    w: &Walk,
    p: Word,
    sh: &crate::triangle::Sheared,
    tmin: Word,
) -> Res<()> {
    let table = e.scene_header(SCENE_LEAF_TRI)?;
    let i = e.iadd(table, p)?;
    let k = e.scene(i)?;
    let none = e.c_u32(NONE);
    let real = e.b.i_not_equal(e.t_bool, None, k, none).map_err(internal)?;
    e.if_then(real, |e| {
        let tris = e.scene_header(SCENE_BOX_TRIS)?;
        let tw = e.c_u32(BOX_TRI_WORDS);
        let at = e.imul(k, tw)?;
        let base = e.iadd(tris, at)?;
        let tri = e.scene(base)?;
        test_triangle(e, w, sh, tmin, base, |v, a| 1 + 3 * v + a, tri, false)
    })
}

/// The triangle whose vertex `v`, axis `a` lies at scene word `base + at(v, a)`, tested
/// against the closest hit so far; a hit goes to [`triangle_hit`] as entry `tri` of
/// `SCENE_TRI_PRIMS`. With `ties`, the triangle BVH kernels' tie rule applies: a hit at the
/// closest distance so far is offered only if its primitive is lower than that hit's.
#[allow(clippy::too_many_arguments)]
fn test_triangle(
    e: &mut Emit,
    w: &Walk,
    sh: &crate::triangle::Sheared,
    tmin: Word,
    base: Word,
    at: impl Fn(u32, u32) -> u32,
    tri: Word,
    ties: bool,
) -> Res<()> {
    let f32t = e.scalar(ScalarType::F32);
    // The vertices in the ray's precision (f32 widened exactly for f64 rays).
    let rf = w.prec;
    let ft = e.scalar(rf);
    let v3 = e.ty(Type::Vector(rf, 3));
    let mut p = [0; 3];
    for (v, pv) in p.iter_mut().enumerate() {
        let mut c = Vec::new();
        for a in 0..3u32 {
            let k = e.c_u32(at(v as u32, a));
            let i = e.iadd(base, k)?;
            let x = e.scene(i)?;
            let x = e.b.bitcast(f32t, None, x).map_err(internal)?;
            c.push(if rf == ScalarType::F32 {
                x
            } else {
                e.b.f_convert(ft, None, x).map_err(internal)?
            });
        }
        *pv = e.b.composite_construct(v3, None, c).map_err(internal)?;
    }
    let tmax = crate::trace::ray_member(e, w, rcx::CLOSEST)?;
    let [hit, t, b1, b2] = match (rf, e.triangles) {
        (ScalarType::F64, _) => crate::triangle::intersect64(e, sh, p, tmin, tmax)?,
        (_, TriangleTest::Watertight) => crate::triangle::intersect(e, sh, p, tmin, tmax)?,
        (_, TriangleTest::Fast) => {
            crate::triangle::intersect_fast(e, sh.org, sh.dir, p, tmin, tmax)?
        }
    };
    let hit = if ties {
        let at_tmax = e.b.f_ord_equal(e.t_bool, None, t, tmax).map_err(internal)?;
        let best = load(e, w.best)?;
        let above =
            e.b.u_greater_than(e.t_bool, None, tri, best)
                .map_err(internal)?;
        let lose =
            e.b.logical_and(e.t_bool, None, at_tmax, above)
                .map_err(internal)?;
        let offered = e.b.logical_not(e.t_bool, None, lose).map_err(internal)?;
        e.b.logical_and(e.t_bool, None, hit, offered)
            .map_err(internal)?
    } else {
        hit
    };
    // The distance as the ray context holds it (an f32 ray's widened exactly).
    let t = e.widen_to_ray(t, rf, 1)?;
    e.if_then(hit, |e| triangle_hit(e, w, tri, t, b1, b2, ties))
}

/// Block `b` of four triangles: each lane's test against the closest hit so far, and each
/// hit through the intersection protocol, until one ends the walk.
pub(crate) fn block(
    e: &mut Emit,
    w: &Walk,
    b: Word,
    sh: &crate::triangle::Sheared,
    tmin: Word,
) -> Res<()> {
    let blocks = e.scene_header(SCENE_TRI_BLOCKS)?;
    let bw = e.c_u32(BLOCK_WORDS);
    let at = e.imul(b, bw)?;
    let base = e.iadd(blocks, at)?;
    for lane in 0..4u32 {
        let d = load(e, w.done)?;
        let z = e.c_u32(0);
        let live = e.b.i_equal(e.t_bool, None, d, z).map_err(internal)?;
        e.if_then(live, |e| {
            let k = e.c_u32(36 + lane);
            let i = e.iadd(base, k)?;
            let prim = e.scene(i)?;
            let empty = e.c_u32(rtx_bvh::EMPTY_LANE);
            let real =
                e.b.i_not_equal(e.t_bool, None, prim, empty)
                    .map_err(internal)?;
            e.if_then(real, |e| {
                let at = |v, a| (v * 3 + a) * 4 + lane;
                test_triangle(e, w, sh, tmin, base, at, prim, true)
            })
        })?;
    }
    Ok(())
}

/// A triangle's hit as the host offers it (`fixed_function_hit`): its instance seen by the
/// ray type, the built-in attributes the module declares, then the report of its material.
/// With `ties`, a kept hit becomes the tie rule's closest (`Walk::best`).
fn triangle_hit(
    e: &mut Emit,
    w: &Walk,
    p: Word,
    t: Word,
    b1: Word,
    b2: Word,
    ties: bool,
) -> Res<()> {
    let m = e.m;
    let (inst, prim) = pair(e, SCENE_TRI_PRIMS, p)?;
    let none = e.c_u32(NONE);
    let real =
        e.b.i_not_equal(e.t_bool, None, inst, none)
            .map_err(internal)?;
    e.if_then(real, |e| {
        let rec = crate::hit::instance_record(e, inst)?;
        let mask = e.scene(rec)?;
        let vis = visible(e, mask, w.ray_type)?;
        e.if_then(vis, |e| {
            let info = e.scene_header(SCENE_TRI_INFO)?;
            let four = e.c_u32(4);
            let at = e.imul(p, four)?;
            let base = e.iadd(info, at)?;
            let slot = e.scene(base)?;
            e.store_rcx(w.r, rcx::PRIM, prim)?;
            e.store_rcx(w.r, rcx::INST, inst)?;
            let zw = e.null(e.t_attr_words);
            e.store_rcx(w.r, rcx::CAND, zw)?;
            let attr = |e: &mut Emit, name: &str, words: Vec<Word>| -> Res<()> {
                if let Some(a) = m.find_attr(name) {
                    let first = e.attr_words[a.index()];
                    for (k, x) in words.into_iter().enumerate() {
                        let i = e.c_u32(first + k as u32);
                        let ptr = e.attr_word_ptr(w.r, rcx::CAND, i)?;
                        e.b.store(ptr, x, None, []).map_err(internal)?;
                    }
                }
                Ok(())
            };
            let bits = |e: &mut Emit, x: Word| e.b.bitcast(e.t_u32, None, x).map_err(internal);
            let (w1, w2) = (bits(e, b1)?, bits(e, b2)?);
            attr(e, "triangle_barycentrics", vec![w1, w2])?;
            let mut n = Vec::new();
            for k in 1..4 {
                let kk = e.c_u32(k);
                let i = e.iadd(base, kk)?;
                n.push(e.scene(i)?);
            }
            if m.find_attr("triangle_shading_normal").is_some() {
                let sn = shading_normal(e, p, b1, b2, &n)?;
                attr(e, "triangle_shading_normal", sn)?;
            }
            if m.find_attr("triangle_uv").is_some() {
                let uv = uv(e, p, b1, b2)?;
                attr(e, "triangle_uv", uv)?;
            }
            attr(e, "triangle_normal", n)?;
            let no = e.konst(e.t_bool, ScalarType::Pred, 0);
            e.b.store(w.kept, no, None, []).map_err(internal)?;
            crate::hit::decide(e, w.r, w.payload, w.ray_type, slot, t, Some(w.kept))?;
            if ties {
                let kept =
                    e.b.load(e.t_bool, None, w.kept, None, [])
                        .map_err(internal)?;
                e.if_then(kept, |e| crate::trace::store(e, w.best, p))?;
            }
            end_unless_live(e, w)
        })
    })
}

/// Word `k` of triangle `p`'s record in `SCENE_TRI_ATTRS`, as an f32.
fn tri_attr(e: &mut Emit, p: Word, k: u32) -> Res<Word> {
    let table = e.scene_header(SCENE_TRI_ATTRS)?;
    let aw = e.c_u32(TRI_ATTR_WORDS);
    let at = e.imul(p, aw)?;
    let kk = e.c_u32(k);
    let at = e.iadd(at, kk)?;
    let i = e.iadd(table, at)?;
    let x = e.scene(i)?;
    let f32t = e.scalar(ScalarType::F32);
    e.b.bitcast(f32t, None, x).map_err(internal)
}

/// Whether triangle `p`'s mesh has what `flag` names (`rtx_host::device::HAS_*`).
fn tri_has(e: &mut Emit, p: Word, flag: u32) -> Res<Word> {
    let table = e.scene_header(SCENE_TRI_ATTRS)?;
    let aw = e.c_u32(TRI_ATTR_WORDS);
    let at = e.imul(p, aw)?;
    let i = e.iadd(table, at)?;
    let flags = e.scene(i)?;
    let f = e.c_u32(flag);
    let bit = e.b.bitwise_and(e.t_u32, None, flags, f).map_err(internal)?;
    let z = e.c_u32(0);
    e.b.i_not_equal(e.t_bool, None, bit, z).map_err(internal)
}

/// Component `k` of the vertex values at words `first`, `first + comps`, `first + 2 comps`
/// of triangle `p`'s record, weighted by (1 - b1 - b2, b1, b2) and summed in that order, one
/// rounding each (`traverse::interpolate`).
fn interpolate(e: &mut Emit, p: Word, b: [Word; 2], first: u32, comps: u32, k: u32) -> Res<Word> {
    use rtx_ir::Opcode::{Add, Mul, Sub};
    let s = Type::Scalar(ScalarType::F32);
    let one = crate::arith::float_const(e, s, 1.0, 1);
    let w0 = crate::inst::farith(e, Sub, s, one, b[0])?;
    let w0 = crate::inst::farith(e, Sub, s, w0, b[1])?;
    let mut sum = None;
    for (j, wj) in [w0, b[0], b[1]].into_iter().enumerate() {
        let v = tri_attr(e, p, first + j as u32 * comps + k)?;
        let term = crate::inst::farith(e, Mul, s, wj, v)?;
        sum = Some(match sum {
            None => term,
            Some(acc) => crate::inst::farith(e, Add, s, acc, term)?,
        });
    }
    Ok(sum.expect("three terms"))
}

/// `triangle_shading_normal` as `rtx_host::triangle_attributes` computes it: the vertex
/// normals interpolated and normalised (a zero length keeps them as they are), or the
/// geometric normal `n` (its f32 bits) for a mesh without normals. Returns f32 bits.
fn shading_normal(e: &mut Emit, p: Word, b1: Word, b2: Word, n: &[Word]) -> Res<Vec<Word>> {
    use rtx_ir::Opcode::{Add, Div, Mul};
    let s = Type::Scalar(ScalarType::F32);
    let f32t = e.scalar(ScalarType::F32);
    let v: Vec<Word> = (0..3)
        .map(|k| interpolate(e, p, [b1, b2], 1, 3, k))
        .collect::<Res<_>>()?;
    let mut sq = crate::inst::farith(e, Mul, s, v[0], v[0])?;
    for c in &v[1..] {
        let x = crate::inst::farith(e, Mul, s, *c, *c)?;
        sq = crate::inst::farith(e, Add, s, sq, x)?;
    }
    let len = e.ext(f32t, crate::emit::glsl::SQRT, &[sq])?;
    let zero = crate::arith::float_const(e, s, 0.0, 1);
    let pos =
        e.b.f_ord_greater_than(e.t_bool, None, len, zero)
            .map_err(internal)?;
    let has = tri_has(e, p, rtx_host::device::HAS_NORMALS)?;
    let mut out = Vec::new();
    for k in 0..3 {
        let q = crate::inst::farith(e, Div, s, v[k], len)?;
        let unit = e.b.select(f32t, None, pos, q, v[k]).map_err(internal)?;
        let bits = e.b.bitcast(e.t_u32, None, unit).map_err(internal)?;
        out.push(
            e.b.select(e.t_u32, None, has, bits, n[k])
                .map_err(internal)?,
        );
    }
    Ok(out)
}

/// `triangle_uv` as `rtx_host::triangle_attributes` computes it: the vertex uvs
/// interpolated, or (b1, b2) for a mesh without them. Returns f32 bits.
fn uv(e: &mut Emit, p: Word, b1: Word, b2: Word) -> Res<Vec<Word>> {
    let has = tri_has(e, p, rtx_host::device::HAS_UVS)?;
    let f32t = e.scalar(ScalarType::F32);
    let mut out = Vec::new();
    for (k, b) in [b1, b2].into_iter().enumerate() {
        let x = interpolate(e, p, [b1, b2], 10, 2, k as u32)?;
        let x = e.b.select(f32t, None, has, x, b).map_err(internal)?;
        out.push(e.b.bitcast(e.t_u32, None, x).map_err(internal)?);
    }
    Ok(out)
}
