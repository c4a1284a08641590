//! The watertight ray-triangle test in the shader: `rtx_bvh::triangle::intersect_sheared`
//! operation for operation (the shear of Woop, Benthin and Wald, the f64 recomputation of
//! edge functions that are exactly zero, the ownership rule at shared edges and vertices,
//! the f64 distance when the determinant overflows), so the device hits what the CPU hits.

use crate::emit::{internal, Emit, Res};
use crate::inst::farith;
use rspirv::spirv::Word;
use rtx_ir::{Opcode, ScalarType, Type};

const S: Type = Type::Scalar(ScalarType::F32);
const D: Type = Type::Scalar(ScalarType::F64);

/// A ray sheared once for all its triangles: the origin, the axes as ids (kx, ky, kz), the
/// shear factors, and whether the direction can hit anything; and its direction, for the
/// fast test.
pub(crate) struct Sheared {
    pub org: Word,
    pub dir: Word,
    pub k: [Word; 3],
    pub s: [Word; 3],
    pub usable: Word,
}

fn f32t(e: &mut Emit) -> Word {
    e.scalar(ScalarType::F32)
}

fn lt(e: &mut Emit, a: Word, b: Word) -> Res<Word> {
    e.b.f_ord_less_than(e.t_bool, None, a, b).map_err(internal)
}
fn gt(e: &mut Emit, a: Word, b: Word) -> Res<Word> {
    e.b.f_ord_greater_than(e.t_bool, None, a, b)
        .map_err(internal)
}
fn feq(e: &mut Emit, a: Word, b: Word) -> Res<Word> {
    e.b.f_ord_equal(e.t_bool, None, a, b).map_err(internal)
}
fn or(e: &mut Emit, a: Word, b: Word) -> Res<Word> {
    e.b.logical_or(e.t_bool, None, a, b).map_err(internal)
}
fn and(e: &mut Emit, a: Word, b: Word) -> Res<Word> {
    e.b.logical_and(e.t_bool, None, a, b).map_err(internal)
}
fn sel(e: &mut Emit, ty: Word, c: Word, a: Word, b: Word) -> Res<Word> {
    e.b.select(ty, None, c, a, b).map_err(internal)
}
fn mul(e: &mut Emit, a: Word, b: Word) -> Res<Word> {
    farith(e, Opcode::Mul, S, a, b)
}
fn sub(e: &mut Emit, a: Word, b: Word) -> Res<Word> {
    farith(e, Opcode::Sub, S, a, b)
}
fn add(e: &mut Emit, a: Word, b: Word) -> Res<Word> {
    farith(e, Opcode::Add, S, a, b)
}

/// A float constant `x` of type `f` (f32 or f64).
fn fconst(e: &mut Emit, f: ScalarType, x: f64) -> Word {
    let ty = e.scalar(f);
    let bits = match f {
        ScalarType::F32 => (x as f32).to_bits() as u64,
        _ => x.to_bits(),
    };
    e.konst(ty, f, bits)
}

/// `ShearedRay::new`: z along the largest direction component, x and y the others (swapped
/// when z points backwards).
pub(crate) fn shear(e: &mut Emit, org: Word, dir: Word) -> Res<Sheared> {
    shear_in(e, ScalarType::F32, org, dir)
}

/// `Sheared64::new` for an f64 ray (origin and direction f64x3): the axes chosen as
/// [`shear`] chooses them, the factors in f64.
pub(crate) fn shear64(e: &mut Emit, org: Word, dir: Word) -> Res<Sheared> {
    shear_in(e, ScalarType::F64, org, dir)
}

/// The shear of a ray whose origin and direction are vectors of float type `f`.
fn shear_in(e: &mut Emit, f: ScalarType, org: Word, dir: Word) -> Res<Sheared> {
    let (ft, st) = (e.scalar(f), Type::Scalar(f));
    let d: Vec<Word> = (0..3).map(|k| e.extract(ft, dir, k)).collect::<Res<_>>()?;
    let a: Vec<Word> = d
        .iter()
        .map(|&x| crate::inst::fabs(e, st, x))
        .collect::<Res<_>>()?;
    let (c0, c1, c2) = (e.c_u32(0), e.c_u32(1), e.c_u32(2));
    // kz = a0 > a1 ? (a0 > a2 ? 0 : 2) : (a1 > a2 ? 1 : 2)
    let g01 = gt(e, a[0], a[1])?;
    let g02 = gt(e, a[0], a[2])?;
    let g12 = gt(e, a[1], a[2])?;
    let first = sel(e, e.t_u32, g02, c0, c2)?;
    let second = sel(e, e.t_u32, g12, c1, c2)?;
    let kz = sel(e, e.t_u32, g01, first, second)?;
    let comp = |e: &mut Emit, k: Word| {
        e.b.vector_extract_dynamic(ft, None, dir, k)
            .map_err(internal)
    };
    let dz = comp(e, kz)?;
    let zero = fconst(e, f, 0.0);
    let nonzero =
        e.b.f_unord_not_equal(e.t_bool, None, dz, zero)
            .map_err(internal)?;
    let adz = crate::inst::fabs(e, st, dz)?;
    let inf = fconst(e, f, f64::INFINITY);
    let finite = lt(e, adz, inf)?;
    let usable = and(e, nonzero, finite)?;
    let one = e.c_u32(1);
    let three = e.c_u32(3);
    let k1 = e.iadd(kz, one)?;
    let kx0 = e.b.u_mod(e.t_u32, None, k1, three).map_err(internal)?;
    let k2 = e.iadd(kz, c2)?;
    let ky0 = e.b.u_mod(e.t_u32, None, k2, three).map_err(internal)?;
    let back = if f == ScalarType::F32 {
        let bits = e.b.bitcast(e.t_u32, None, dz).map_err(internal)?;
        let s31 = e.c_u32(31);
        let sign =
            e.b.shift_right_logical(e.t_u32, None, bits, s31)
                .map_err(internal)?;
        e.b.i_equal(e.t_bool, None, sign, one).map_err(internal)?
    } else {
        // dz is not zero where the shear is usable, so its sign is its sign bit.
        lt(e, dz, zero)?
    };
    let kx = sel(e, e.t_u32, back, ky0, kx0)?;
    let ky = sel(e, e.t_u32, back, kx0, ky0)?;
    let dx = comp(e, kx)?;
    let dy = comp(e, ky)?;
    let sx = farith(e, Opcode::Div, st, dx, dz)?;
    let sy = farith(e, Opcode::Div, st, dy, dz)?;
    let onef = fconst(e, f, 1.0);
    let sz = farith(e, Opcode::Div, st, onef, dz)?;
    Ok(Sheared {
        org,
        dir,
        k: [kx, ky, kz],
        s: [sx, sy, sz],
        usable,
    })
}

/// Triangle `p` (vectors of float type `f`) in the frame of the sheared ray `r`: each
/// vertex's sheared (x, y) and its z relative to the origin, and the edge functions
/// u = cx by - cy bx, v = ax cy - ay cx, w = bx ay - by ax, all in `f`.
#[allow(clippy::type_complexity)]
fn sheared_edges(
    e: &mut Emit,
    f: ScalarType,
    r: &Sheared,
    p: [Word; 3],
) -> Res<([(Word, Word); 3], [Word; 3], [Word; 3])> {
    let (ft, st) = (e.scalar(f), Type::Scalar(f));
    let [kx, ky, kz] = r.k;
    let [sx, sy, _] = r.s;
    let mut xy = [(0, 0); 3];
    let mut zs = [0; 3];
    for (k, q) in p.into_iter().enumerate() {
        let rel = farith(e, Opcode::Sub, Type::Vector(f, 3), q, r.org)?;
        let c = |e: &mut Emit, k| {
            e.b.vector_extract_dynamic(ft, None, rel, k)
                .map_err(internal)
        };
        let (qx, qy, qz) = (c(e, kx)?, c(e, ky)?, c(e, kz)?);
        let tx = farith(e, Opcode::Mul, st, sx, qz)?;
        let x = farith(e, Opcode::Sub, st, qx, tx)?;
        let ty = farith(e, Opcode::Mul, st, sy, qz)?;
        let y = farith(e, Opcode::Sub, st, qy, ty)?;
        xy[k] = (x, y);
        zs[k] = qz;
    }
    let [(ax, ay), (bx, by), (cx, cy)] = xy;
    let mut edge = |a: Word, b: Word, c: Word, d: Word| -> Res<Word> {
        let p = farith(e, Opcode::Mul, st, a, b)?;
        let q = farith(e, Opcode::Mul, st, c, d)?;
        farith(e, Opcode::Sub, st, p, q)
    };
    let uvw = [
        edge(cx, by, cy, bx)?,
        edge(ax, cy, ay, cx)?,
        edge(bx, ay, by, ax)?,
    ];
    Ok((xy, zs, uvw))
}

/// Whether a triangle whose edge functions `uvw` (of float type `f`) have one exactly zero
/// is refused by the ownership rule (`rtx_bvh::triangle::owned`) at its sheared vertices
/// `pts`, given the determinant's sign: false when none is zero.
fn refused_by_ownership(
    e: &mut Emit,
    f: ScalarType,
    uvw: [Word; 3],
    pts: [(Word, Word); 3],
    det: Word,
) -> Res<Word> {
    let (ty, st) = (e.scalar(f), Type::Scalar(f));
    let zero = e.konst(ty, f, 0);
    let positive = gt(e, det, zero)?;
    let mut owned = e.konst(e.t_bool, ScalarType::Pred, 1);
    let mut any_zero = e.konst(e.t_bool, ScalarType::Pred, 0);
    for (x, (i, j)) in uvw.into_iter().zip([(1, 2), (2, 0), (0, 1)]) {
        let is_zero = feq(e, x, zero)?;
        any_zero = or(e, any_zero, is_zero)?;
        let dx0 = farith(e, Opcode::Sub, st, pts[j].0, pts[i].0)?;
        let dy0 = farith(e, Opcode::Sub, st, pts[j].1, pts[i].1)?;
        let ndx = crate::inst::fneg(e, st, dx0)?;
        let ndy = crate::inst::fneg(e, st, dy0)?;
        let dx = sel(e, ty, positive, dx0, ndx)?;
        let dy = sel(e, ty, positive, dy0, ndy)?;
        let up = gt(e, dy, zero)?;
        let flat = feq(e, dy, zero)?;
        let right = gt(e, dx, zero)?;
        let fr = and(e, flat, right)?;
        let ok = or(e, up, fr)?;
        let not_zero = e.b.logical_not(e.t_bool, None, is_zero).map_err(internal)?;
        let this = or(e, not_zero, ok)?;
        owned = and(e, owned, this)?;
    }
    let not_owned = e.b.logical_not(e.t_bool, None, owned).map_err(internal)?;
    and(e, any_zero, not_owned)
}

/// An f32 product difference `a*b - c*d`, recomputed in f64 and rounded once.
fn diff64(e: &mut Emit, a: Word, b: Word, c: Word, d: Word) -> Res<Word> {
    let dt = e.scalar(ScalarType::F64);
    let w = |e: &mut Emit, x: Word| e.b.f_convert(dt, None, x).map_err(internal);
    let (a, b, c, d) = (w(e, a)?, w(e, b)?, w(e, c)?, w(e, d)?);
    let p = farith(e, Opcode::Mul, D, a, b)?;
    let q = farith(e, Opcode::Mul, D, c, d)?;
    let r = farith(e, Opcode::Sub, D, p, q)?;
    let ft = f32t(e);
    e.b.f_convert(ft, None, r).map_err(internal)
}

/// The test of triangle (`p0`, `p1`, `p2`: vec3 f32) against the sheared ray over
/// [`tmin`, `tmax`]: (hit, t, b1, b2).
pub(crate) fn intersect(
    e: &mut Emit,
    r: &Sheared,
    p: [Word; 3],
    tmin: Word,
    tmax: Word,
) -> Res<[Word; 4]> {
    let ft = f32t(e);
    let sz = r.s[2];
    let (xy, zs, [u0, v0, w0]) = sheared_edges(e, ScalarType::F32, r, p)?;
    let [(ax, ay), (bx, by), (cx, cy)] = xy;
    let zero = e.konst(ft, ScalarType::F32, 0);
    let zu = feq(e, u0, zero)?;
    let zv = feq(e, v0, zero)?;
    let zw = feq(e, w0, zero)?;
    let z1 = or(e, zu, zv)?;
    let any_zero = or(e, z1, zw)?;
    let u64_ = diff64(e, cx, by, cy, bx)?;
    let v64_ = diff64(e, ax, cy, ay, cx)?;
    let w64_ = diff64(e, bx, ay, by, ax)?;
    let u = sel(e, ft, any_zero, u64_, u0)?;
    let v = sel(e, ft, any_zero, v64_, v0)?;
    let w = sel(e, ft, any_zero, w64_, w0)?;
    let neg = {
        let a = lt(e, u, zero)?;
        let b = lt(e, v, zero)?;
        let c = lt(e, w, zero)?;
        let ab = or(e, a, b)?;
        or(e, ab, c)?
    };
    let pos = {
        let a = gt(e, u, zero)?;
        let b = gt(e, v, zero)?;
        let c = gt(e, w, zero)?;
        let ab = or(e, a, b)?;
        or(e, ab, c)?
    };
    let mixed = and(e, neg, pos)?;
    let uv = add(e, u, v)?;
    let det = add(e, uv, w)?;
    let det_zero = feq(e, det, zero)?;
    // The ownership rule where an edge function is still zero.
    let refused = refused_by_ownership(
        e,
        ScalarType::F32,
        [u, v, w],
        [(ax, ay), (bx, by), (cx, cy)],
        det,
    )?;
    let az = mul(e, sz, zs[0])?;
    let bz = mul(e, sz, zs[1])?;
    let cz = mul(e, sz, zs[2])?;
    // The distance: in f32, or in f64 where the determinant overflows.
    let p1 = mul(e, u, az)?;
    let p2 = mul(e, v, bz)?;
    let p3 = mul(e, w, cz)?;
    let s12 = add(e, p1, p2)?;
    let t_scaled = add(e, s12, p3)?;
    let onef = e.konst(ft, ScalarType::F32, 1f32.to_bits() as u64);
    let inv = farith(e, Opcode::Div, S, onef, det)?;
    let t32 = mul(e, t_scaled, inv)?;
    let b1_32 = mul(e, v, inv)?;
    let b2_32 = mul(e, w, inv)?;
    let dt = e.scalar(ScalarType::F64);
    let wd = |e: &mut Emit, x: Word| e.b.f_convert(dt, None, x).map_err(internal);
    let (ud, vd, wdd) = (wd(e, u)?, wd(e, v)?, wd(e, w)?);
    let (azd, bzd, czd) = (wd(e, az)?, wd(e, bz)?, wd(e, cz)?);
    let s = farith(e, Opcode::Add, D, ud, vd)?;
    let det64 = farith(e, Opcode::Add, D, s, wdd)?;
    let q1 = farith(e, Opcode::Mul, D, ud, azd)?;
    let q2 = farith(e, Opcode::Mul, D, vd, bzd)?;
    let q3 = farith(e, Opcode::Mul, D, wdd, czd)?;
    let q12 = farith(e, Opcode::Add, D, q1, q2)?;
    let num = farith(e, Opcode::Add, D, q12, q3)?;
    let t64 = farith(e, Opcode::Div, D, num, det64)?;
    let b1_64 = farith(e, Opcode::Div, D, vd, det64)?;
    let b2_64 = farith(e, Opcode::Div, D, wdd, det64)?;
    let cv = |e: &mut Emit, x: Word| {
        let ft = f32t(e);
        e.b.f_convert(ft, None, x).map_err(internal)
    };
    let (t64, b1_64, b2_64) = (cv(e, t64)?, cv(e, b1_64)?, cv(e, b2_64)?);
    let adet = crate::inst::fabs(e, S, det)?;
    let inf = e.konst(ft, ScalarType::F32, f32::INFINITY.to_bits() as u64);
    let finite = lt(e, adet, inf)?;
    let t = sel(e, ft, finite, t32, t64)?;
    let b1 = sel(e, ft, finite, b1_32, b1_64)?;
    let b2 = sel(e, ft, finite, b2_32, b2_64)?;
    let ge =
        e.b.f_ord_greater_than_equal(e.t_bool, None, t, tmin)
            .map_err(internal)?;
    let le =
        e.b.f_ord_less_than_equal(e.t_bool, None, t, tmax)
            .map_err(internal)?;
    let inside = and(e, ge, le)?;
    let miss1 = or(e, mixed, det_zero)?;
    let miss = or(e, miss1, refused)?;
    let nm = e.b.logical_not(e.t_bool, None, miss).map_err(internal)?;
    let h1 = and(e, nm, inside)?;
    let hit = and(e, h1, r.usable)?;
    Ok([hit, t, b1, b2])
}

/// The Möller-Trumbore test: `rtx_bvh::triangle::intersect_fast` operation for operation
/// (its early returns become one conjunction, which NaN fails as they do). `org`, `dir`
/// and the vertices `p` are f32x3; returns whether it hits, and t, b1, b2.
pub(crate) fn intersect_fast(
    e: &mut Emit,
    org: Word,
    dir: Word,
    p: [Word; 3],
    tmin: Word,
    tmax: Word,
) -> Res<[Word; 4]> {
    let ft = f32t(e);
    let v3 = Type::Vector(ScalarType::F32, 3);
    let xyz = |e: &mut Emit, v: Word| -> Res<[Word; 3]> {
        Ok([
            e.extract(ft, v, 0)?,
            e.extract(ft, v, 1)?,
            e.extract(ft, v, 2)?,
        ])
    };
    let [p0, p1, p2] = p;
    // Two equal vertices (every component `==`): degenerate, no hit.
    let same = |e: &mut Emit, a: Word, b: Word| -> Res<Word> {
        let bv3 = e.ty(Type::Vector(ScalarType::Pred, 3));
        let eq = e.b.f_ord_equal(bv3, None, a, b).map_err(internal)?;
        e.b.all(e.t_bool, None, eq).map_err(internal)
    };
    let s01 = same(e, p0, p1)?;
    let s12 = same(e, p1, p2)?;
    let s02 = same(e, p0, p2)?;
    let s = or(e, s01, s12)?;
    let degenerate = or(e, s, s02)?;
    let cross = |e: &mut Emit, a: [Word; 3], b: [Word; 3]| -> Res<[Word; 3]> {
        let mut out = [0; 3];
        for (k, (i, j)) in [(1, 2), (2, 0), (0, 1)].into_iter().enumerate() {
            let x = mul(e, a[i], b[j])?;
            let y = mul(e, a[j], b[i])?;
            out[k] = sub(e, x, y)?;
        }
        Ok(out)
    };
    let dot = |e: &mut Emit, a: [Word; 3], b: [Word; 3]| -> Res<Word> {
        let x = mul(e, a[0], b[0])?;
        let y = mul(e, a[1], b[1])?;
        let z = mul(e, a[2], b[2])?;
        let xy = add(e, x, y)?;
        add(e, xy, z)
    };
    let e1 = farith(e, Opcode::Sub, v3, p1, p0)?;
    let e2 = farith(e, Opcode::Sub, v3, p2, p0)?;
    let tv = farith(e, Opcode::Sub, v3, org, p0)?;
    let (e1, e2, tv, d) = (xyz(e, e1)?, xyz(e, e2)?, xyz(e, tv)?, xyz(e, dir)?);
    let pv = cross(e, d, e2)?;
    let det = dot(e, e1, pv)?;
    let zero = e.konst(ft, ScalarType::F32, 0);
    let one = e.konst(ft, ScalarType::F32, 1f32.to_bits() as u64);
    let det_zero = feq(e, det, zero)?;
    let adet = crate::inst::fabs(e, S, det)?;
    let inf = e.konst(ft, ScalarType::F32, f32::INFINITY.to_bits() as u64);
    let finite = lt(e, adet, inf)?;
    let inv = farith(e, Opcode::Div, S, one, det)?;
    let du = dot(e, tv, pv)?;
    let u = mul(e, du, inv)?;
    let qv = cross(e, tv, e1)?;
    let dv = dot(e, d, qv)?;
    let v = mul(e, dv, inv)?;
    let dt = dot(e, e2, qv)?;
    let t = mul(e, dt, inv)?;
    let ge = |e: &mut Emit, a: Word, b: Word| -> Res<Word> {
        e.b.f_ord_greater_than_equal(e.t_bool, None, a, b)
            .map_err(internal)
    };
    let le = |e: &mut Emit, a: Word, b: Word| -> Res<Word> {
        e.b.f_ord_less_than_equal(e.t_bool, None, a, b)
            .map_err(internal)
    };
    let uv = add(e, u, v)?;
    let conds = [
        ge(e, u, zero)?,
        le(e, u, one)?,
        ge(e, v, zero)?,
        le(e, uv, one)?,
        ge(e, t, tmin)?,
        le(e, t, tmax)?,
        finite,
    ];
    let not_zero =
        e.b.logical_not(e.t_bool, None, det_zero)
            .map_err(internal)?;
    let not_degenerate =
        e.b.logical_not(e.t_bool, None, degenerate)
            .map_err(internal)?;
    let mut hit = and(e, not_zero, not_degenerate)?;
    for c in conds {
        hit = and(e, hit, c)?;
    }
    Ok([hit, t, u, v])
}

/// The f64 watertight test, `rtx_bvh::triangle::intersect_sheared_f64` operation for
/// operation, of triangle `p` (f64x3 vertices) against the ray of [`shear64`] over
/// [`tmin`, `tmax`] (f64): (hit, t as f64, b1 and b2 rounded to f32).
pub(crate) fn intersect64(
    e: &mut Emit,
    r: &Sheared,
    p: [Word; 3],
    tmin: Word,
    tmax: Word,
) -> Res<[Word; 4]> {
    let dt = e.scalar(ScalarType::F64);
    let sz = r.s[2];
    let (mul, add) = (
        |e: &mut Emit, a, b| farith(e, Opcode::Mul, D, a, b),
        |e: &mut Emit, a, b| farith(e, Opcode::Add, D, a, b),
    );
    let (xy, zs, [u, v, w]) = sheared_edges(e, ScalarType::F64, r, p)?;
    let [(ax, ay), (bx, by), (cx, cy)] = xy;
    let zero = e.konst(dt, ScalarType::F64, 0);
    let any = |e: &mut Emit, f: fn(&mut Emit, Word, Word) -> Res<Word>| -> Res<Word> {
        let a = f(e, u, zero)?;
        let b = f(e, v, zero)?;
        let c = f(e, w, zero)?;
        let ab = or(e, a, b)?;
        or(e, ab, c)
    };
    let neg = any(e, lt)?;
    let pos = any(e, gt)?;
    let mixed = and(e, neg, pos)?;
    let uv = add(e, u, v)?;
    let det = add(e, uv, w)?;
    let det_zero = feq(e, det, zero)?;
    let adet = crate::inst::fabs(e, D, det)?;
    let inf = e.konst(dt, ScalarType::F64, f64::INFINITY.to_bits());
    let finite = lt(e, adet, inf)?;
    let refused = refused_by_ownership(
        e,
        ScalarType::F64,
        [u, v, w],
        [(ax, ay), (bx, by), (cx, cy)],
        det,
    )?;
    // (u * sz) * az + (v * sz) * bz + (w * sz) * cz, over det.
    let mut num = None;
    for (f, z) in [u, v, w].into_iter().zip(zs) {
        let fs = mul(e, f, sz)?;
        let term = mul(e, fs, z)?;
        num = Some(match num {
            None => term,
            Some(n) => add(e, n, term)?,
        });
    }
    let t = farith(e, Opcode::Div, D, num.unwrap(), det)?;
    let ft = f32t(e);
    let b1d = farith(e, Opcode::Div, D, v, det)?;
    let b2d = farith(e, Opcode::Div, D, w, det)?;
    let b1 = e.b.f_convert(ft, None, b1d).map_err(internal)?;
    let b2 = e.b.f_convert(ft, None, b2d).map_err(internal)?;
    let ge =
        e.b.f_ord_greater_than_equal(e.t_bool, None, t, tmin)
            .map_err(internal)?;
    let le =
        e.b.f_ord_less_than_equal(e.t_bool, None, t, tmax)
            .map_err(internal)?;
    let inside = and(e, ge, le)?;
    let miss1 = or(e, mixed, det_zero)?;
    let miss2 = or(e, miss1, refused)?;
    let not_finite = e.b.logical_not(e.t_bool, None, finite).map_err(internal)?;
    let miss = or(e, miss2, not_finite)?;
    let nm = e.b.logical_not(e.t_bool, None, miss).map_err(internal)?;
    let h1 = and(e, nm, inside)?;
    let hit = and(e, h1, r.usable)?;
    Ok([hit, t, b1, b2])
}
