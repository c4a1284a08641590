//! The watertight ray-triangle test of Woop, Benthin and Wald (JCGT 2013).
//!
//! The ray is sheared so that it runs along +z from the origin; the triangle's 2D edge
//! functions are then evaluated in a way that gives the same sign for a shared edge from
//! both of its triangles, so a ray through an edge or vertex never slips between them. When
//! an f32 edge function is exactly zero it is recomputed in f64, as the paper prescribes;
//! when the f32 determinant (their sum) overflows, the distance is computed in f64.
//! Backfaces are not culled.

/// A hit: the distance along the (unnormalised) direction and the barycentrics of vertices 1
/// and 2 (vertex 0 has `1 - b1 - b2`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleHit {
    pub t: f64,
    pub b1: f32,
    pub b2: f32,
}

#[derive(Clone, Copy, Debug)]
struct Shear {
    k: [usize; 3],
    s: [f64; 3],
}

/// A direction component, f32 or f64, for [`axes`].
trait Component: Copy + PartialOrd {
    fn abs(self) -> Self;
    fn usable(self) -> bool;
    fn negative(self) -> bool;
}

macro_rules! component {
    ($t:ty) => {
        impl Component for $t {
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn usable(self) -> bool {
                self != 0.0 && self.is_finite()
            }
            #[inline(always)]
            fn negative(self) -> bool {
                self.is_sign_negative()
            }
        }
    };
}
component!(f32);
component!(f64);

/// The axes of the shear: z along the largest component of the direction, x and y the
/// others, swapped when z points backwards to keep the winding. `None` for a zero or
/// non-finite direction. (Comparisons of f32 values and of their exact f64 conversions
/// agree, so both precisions choose the same axes.)
#[inline(always)]
fn axes<T: Component>(dir: [T; 3]) -> Option<[usize; 3]> {
    let a = dir.map(T::abs);
    let kz = if a[0] > a[1] {
        if a[0] > a[2] {
            0
        } else {
            2
        }
    } else if a[1] > a[2] {
        1
    } else {
        2
    };
    if !dir[kz].usable() {
        return None;
    }
    let (kx, ky) = ((kz + 1) % 3, (kz + 2) % 3);
    // dir[kz] is not zero here, so its sign bit is its sign.
    Some(if dir[kz].negative() {
        [ky, kx, kz]
    } else {
        [kx, ky, kz]
    })
}

fn shear(dir: [f64; 3]) -> Option<Shear> {
    let [kx, ky, kz] = axes(dir)?;
    Some(Shear {
        k: [kx, ky, kz],
        s: [dir[kx] / dir[kz], dir[ky] / dir[kz], 1.0 / dir[kz]],
    })
}

/// An f32 ray with its shear worked out once, for testing many triangles.
#[derive(Clone, Copy, Debug)]
pub struct ShearedRay {
    pub(crate) org: [f32; 3],
    pub(crate) k: [usize; 3],
    pub(crate) s: [f32; 3],
}

/// The shear axes of an f32 direction (see `axes`): what [`ShearedRay::new`] chooses.
#[inline]
pub(crate) fn shear_axes(dir: [f32; 3]) -> Option<[usize; 3]> {
    axes(dir)
}

impl ShearedRay {
    /// `None` for a zero or non-finite direction, which hits nothing.
    #[inline]
    pub fn new(org: [f32; 3], dir: [f32; 3]) -> Option<ShearedRay> {
        let [kx, ky, kz] = shear_axes(dir)?;
        Some(ShearedRay {
            org,
            k: [kx, ky, kz],
            s: [dir[kx] / dir[kz], dir[ky] / dir[kz], 1.0 / dir[kz]],
        })
    }
}

/// Single precision, for f32 rays: `org`, `dir`, the vertices and `[tmin, tmax]` are all f32
/// values. Returns the hit when `tmin <= t <= tmax`.
pub fn intersect_f32(
    org: [f32; 3],
    dir: [f32; 3],
    tri: [[f32; 3]; 3],
    tmin: f32,
    tmax: f32,
) -> Option<TriangleHit> {
    intersect_sheared(
        &ShearedRay::new(org, dir)?,
        [&tri[0], &tri[1], &tri[2]],
        tmin,
        tmax,
    )
}

/// [`intersect_f32`] for a ray sheared once (the same arithmetic, bit for bit).
#[inline]
pub fn intersect_sheared(
    r: &ShearedRay,
    tri: [&[f32; 3]; 3],
    tmin: f32,
    tmax: f32,
) -> Option<TriangleHit> {
    // The axes as constants, so that coordinates stay in registers instead of being
    // indexed through memory (the choice is the same for every triangle of a ray).
    match r.k {
        [1, 2, 0] => sheared_k::<1, 2, 0>(r, tri, tmin, tmax),
        [2, 1, 0] => sheared_k::<2, 1, 0>(r, tri, tmin, tmax),
        [2, 0, 1] => sheared_k::<2, 0, 1>(r, tri, tmin, tmax),
        [0, 2, 1] => sheared_k::<0, 2, 1>(r, tri, tmin, tmax),
        [0, 1, 2] => sheared_k::<0, 1, 2>(r, tri, tmin, tmax),
        _ => sheared_k::<1, 0, 2>(r, tri, tmin, tmax),
    }
}

#[inline(always)]
fn sheared_k<const KX: usize, const KY: usize, const KZ: usize>(
    r: &ShearedRay,
    tri: [&[f32; 3]; 3],
    tmin: f32,
    tmax: f32,
) -> Option<TriangleHit> {
    let (kx, ky, kz) = (KX, KY, KZ);
    let [sx, sy, sz] = r.s;
    let org = r.org;
    // The vertices are read where they lie (a copy of the triangle made the loads wait on
    // mismatched stores).
    let rel = |p: &[f32; 3]| [p[0] - org[0], p[1] - org[1], p[2] - org[2]];
    let (pa, pb, pc) = (rel(tri[0]), rel(tri[1]), rel(tri[2]));
    let ax = pa[kx] - sx * pa[kz];
    let ay = pa[ky] - sy * pa[kz];
    let bx = pb[kx] - sx * pb[kz];
    let by = pb[ky] - sy * pb[kz];
    let cx = pc[kx] - sx * pc[kz];
    let cy = pc[ky] - sy * pc[kz];
    let mut u = cx * by - cy * bx;
    let mut v = ax * cy - ay * cx;
    let mut w = bx * ay - by * ax;
    if u == 0.0 || v == 0.0 || w == 0.0 {
        let (ax, ay, bx, by, cx, cy) = (
            ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64,
        );
        u = (cx * by - cy * bx) as f32;
        v = (ax * cy - ay * cx) as f32;
        w = (bx * ay - by * ax) as f32;
    }
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + v + w;
    if det == 0.0 {
        return None;
    }
    if (u == 0.0 || v == 0.0 || w == 0.0)
        && !owned([u, v, w], [[ax, ay], [bx, by], [cx, cy]], det > 0.0)
    {
        return None;
    }
    let az = sz * pa[kz];
    let bz = sz * pb[kz];
    let cz = sz * pc[kz];
    if !det.is_finite() {
        // The edge functions are finite but their sum overflows (a triangle some 1e19 across
        // seen from near it): the distance and barycentrics in f64, rounded once.
        let (u, v, w) = (u as f64, v as f64, w as f64);
        let det = u + v + w;
        let t = ((u * az as f64 + v * bz as f64 + w * cz as f64) / det) as f32;
        if !(t >= tmin && t <= tmax) {
            return None;
        }
        return Some(TriangleHit {
            t: t as f64,
            b1: (v / det) as f32,
            b2: (w / det) as f32,
        });
    }
    let t_scaled = u * az + v * bz + w * cz;
    let inv = 1.0 / det;
    let t = t_scaled * inv;
    if !(t >= tmin && t <= tmax) {
        return None;
    }
    Some(TriangleHit {
        t: t as f64,
        b1: v * inv,
        b2: w * inv,
    })
}

/// Whether a ray whose sheared position makes some edge functions exactly zero (it passes
/// through an edge or a vertex) belongs to this triangle: the top-left rule of
/// rasterisation in the sheared plane. An edge function that is zero is owned when its edge,
/// followed in the order the triangle winds in that plane (`positive`: the sign of the
/// determinant), points up, or right along the horizontal. Two triangles that share an edge
/// and are wound alike (a closed mesh seen from one side) follow it in opposite directions
/// and compute the same coordinates and exactly negated edge functions, so exactly one of
/// them owns a ray through it; around a shared vertex exactly one triangle owns both of
/// its edges there. So a ray through an edge or vertex of a closed mesh hits it once.
#[inline(never)]
pub(crate) fn owned<T>(edge: [T; 3], p: [[T; 2]; 3], positive: bool) -> bool
where
    T: Copy + PartialOrd + From<i8> + std::ops::Sub<Output = T> + std::ops::Neg<Output = T>,
{
    let zero = T::from(0);
    // The edge of each function: u is B to C, v is C to A, w is A to B.
    let ends = [(1, 2), (2, 0), (0, 1)];
    edge.iter().zip(ends).all(|(&e, (i, j))| {
        if e != zero {
            return true;
        }
        let (mut dx, mut dy) = (p[j][0] - p[i][0], p[j][1] - p[i][1]);
        if !positive {
            (dx, dy) = (-dx, -dy);
        }
        dy > zero || (dy == zero && dx > zero)
    })
}

/// The triangle test of f32 rays, chosen per launch.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum TriangleTest {
    /// Woop, Benthin and Wald (2013), with the f64 corrections and the ownership rule: no
    /// ray leaks through a shared edge or vertex, or hits it twice.
    #[default]
    Watertight,
    /// Möller and Trumbore (1997) in f32: fewer operations, no guarantee at edges and
    /// vertices (a ray may slip between two triangles or hit both), where rounding decides.
    Fast,
}

impl TriangleTest {
    pub const ALL: [TriangleTest; 2] = [TriangleTest::Watertight, TriangleTest::Fast];

    pub fn name(self) -> &'static str {
        match self {
            TriangleTest::Watertight => "watertight",
            TriangleTest::Fast => "fast",
        }
    }

    pub fn from_name(s: &str) -> Option<TriangleTest> {
        TriangleTest::ALL.into_iter().find(|t| t.name() == s)
    }
}

/// The Möller-Trumbore test in f32 ([`TriangleTest::Fast`]): `dir` unnormalised, every
/// operation rounded once in this order (no fused multiply-add), so that the kernels' lanes
/// give the same bits. A triangle with two equal vertices (a segment) is never hit, as in
/// the watertight test.
#[inline(always)]
pub fn intersect_fast(
    org: [f32; 3],
    dir: [f32; 3],
    tri: [&[f32; 3]; 3],
    tmin: f32,
    tmax: f32,
) -> Option<TriangleHit> {
    let [p0, p1, p2] = tri;
    if p0 == p1 || p1 == p2 || p0 == p2 {
        return None;
    }
    let sub = |a: &[f32; 3], b: &[f32; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let e1 = sub(p1, p0);
    let e2 = sub(p2, p0);
    let pv = cross(dir, e2);
    let det = dot(e1, pv);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let tv = sub(&org, p0);
    let u = dot(tv, pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qv = cross(tv, e1);
    let v = dot(dir, qv) * inv;
    if !(v >= 0.0 && u + v <= 1.0) {
        return None;
    }
    let t = dot(e2, qv) * inv;
    if !(t >= tmin && t <= tmax) {
        return None;
    }
    Some(TriangleHit {
        t: t as f64,
        b1: u,
        b2: v,
    })
}

/// Double precision, for f64 rays.
pub fn intersect_f64(
    org: [f64; 3],
    dir: [f64; 3],
    tri: [[f64; 3]; 3],
    tmin: f64,
    tmax: f64,
) -> Option<TriangleHit> {
    intersect_sheared_f64(&Sheared64::new(org, dir)?, tri, tmin, tmax)
}

/// An f64 ray with its shear worked out once (what [`intersect_f64`] works out per call).
#[derive(Clone, Copy, Debug)]
pub struct Sheared64 {
    pub(crate) org: [f64; 3],
    shear: Shear,
}

impl Sheared64 {
    /// The shear axes (x, y, z of the sheared frame) and factors (sx, sy, sz).
    pub(crate) fn axes(&self) -> ([usize; 3], [f64; 3]) {
        (self.shear.k, self.shear.s)
    }

    /// `None` for a zero or non-finite direction, which hits nothing.
    #[inline]
    pub fn new(org: [f64; 3], dir: [f64; 3]) -> Option<Sheared64> {
        Some(Sheared64 {
            org,
            shear: shear(dir)?,
        })
    }
}

/// [`intersect_f64`] for a ray sheared once (the same arithmetic, bit for bit).
#[inline(always)]
pub fn intersect_sheared_f64(
    r: &Sheared64,
    tri: [[f64; 3]; 3],
    tmin: f64,
    tmax: f64,
) -> Option<TriangleHit> {
    let (org, Shear { k: [kx, ky, kz], s }) = (r.org, r.shear);
    let rel = |p: [f64; 3]| [p[0] - org[0], p[1] - org[1], p[2] - org[2]];
    let (pa, pb, pc) = (rel(tri[0]), rel(tri[1]), rel(tri[2]));
    let ax = pa[kx] - s[0] * pa[kz];
    let ay = pa[ky] - s[1] * pa[kz];
    let bx = pb[kx] - s[0] * pb[kz];
    let by = pb[ky] - s[1] * pb[kz];
    let cx = pc[kx] - s[0] * pc[kz];
    let cy = pc[ky] - s[1] * pc[kz];
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + v + w;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    if (u == 0.0 || v == 0.0 || w == 0.0)
        && !owned([u, v, w], [[ax, ay], [bx, by], [cx, cy]], det > 0.0)
    {
        return None;
    }
    let t = (u * s[2] * pa[kz] + v * s[2] * pb[kz] + w * s[2] * pc[kz]) / det;
    if !(t >= tmin && t <= tmax) {
        return None;
    }
    Some(TriangleHit {
        t,
        b1: (v / det) as f32,
        b2: (w / det) as f32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TRI: [[f32; 3]; 3] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];

    #[test]
    fn hits_inside_with_barycentrics() {
        let h = intersect_f32([0.25, 0.5, -2.0], [0.0, 0.0, 1.0], TRI, 0.0, f32::INFINITY).unwrap();
        assert_eq!(h.t, 2.0);
        assert_eq!((h.b1, h.b2), (0.25, 0.5));
        let h64 = intersect_f64(
            [0.25, 0.5, 2.0],
            [0.0, 0.0, -0.5],
            TRI.map(|p| p.map(|x| x as f64)),
            0.0,
            f64::INFINITY,
        )
        .unwrap();
        assert_eq!((h64.t, h64.b1, h64.b2), (4.0, 0.25, 0.5));
    }

    #[test]
    fn misses_outside_and_respects_the_interval() {
        assert!(intersect_f32([0.8, 0.8, -1.0], [0.0, 0.0, 1.0], TRI, 0.0, 9.0).is_none());
        assert!(intersect_f32([0.2, 0.2, -1.0], [0.0, 0.0, 1.0], TRI, 0.0, 0.5).is_none());
        assert!(intersect_f32([0.2, 0.2, -1.0], [0.0, 0.0, 1.0], TRI, 1.5, 9.0).is_none());
        // Parallel to the plane.
        assert!(intersect_f32([0.2, 0.2, -1.0], [1.0, 0.0, 0.0], TRI, 0.0, 9.0).is_none());
        assert!(intersect_f32([0.2, 0.2, -1.0], [0.0, 0.0, 0.0], TRI, 0.0, 9.0).is_none());
    }

    /// A ray through the shared edge of two triangles hits exactly one of them, from any
    /// direction: the watertightness property.
    #[test]
    fn shared_edges_are_watertight() {
        let quad = [
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ];
        let t1 = [quad[0], quad[1], quad[2]];
        let t2 = [quad[0], quad[2], quad[3]];
        let mut seed = 0x2545F4914F6CDD1Du64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        for _ in 0..20000 {
            // A point on the diagonal, and a random origin below the plane.
            let s = rnd();
            let p = [s, s, 0.0];
            let o = [rnd() * 4.0 - 2.0, rnd() * 4.0 - 2.0, -1.0 - rnd() * 3.0];
            let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
            let a = intersect_f32(o, d, t1, 0.0, f32::INFINITY);
            let b = intersect_f32(o, d, t2, 0.0, f32::INFINITY);
            assert!(
                a.is_some() != b.is_some(),
                "slipped through or hit twice at {p:?} from {o:?}"
            );
        }
    }

    /// Rays exactly through the shared edges and vertices of a grid of squares (straight
    /// down, and at 45 degrees, so that edge functions are exactly zero in both precisions)
    /// hit exactly one triangle: the ownership rule of `owned`.
    #[test]
    fn shared_edges_and_vertices_hit_exactly_once() {
        let mut tris = Vec::new();
        for i in -2..2 {
            for j in -2..2 {
                let (x, y) = (i as f32, j as f32);
                let p = [
                    [x, y, 0.0],
                    [x + 1.0, y, 0.0],
                    [x + 1.0, y + 1.0, 0.0],
                    [x, y + 1.0, 0.0],
                ];
                tris.push([p[0], p[1], p[2]]);
                tris.push([p[0], p[2], p[3]]);
            }
        }
        let dirs = [
            [0.0f32, 0.0, 1.0],
            [0.0, 0.0, -1.0],
            [1.0, 0.0, 1.0],
            [0.0, -1.0, 1.0],
            [1.0, 1.0, -1.0],
            [-1.0, 1.0, 2.0],
        ];
        let mut checked = 0;
        for xi in -3..=3 {
            for yi in -3..=3 {
                for (sx, sy) in [(0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5), (0.25, 0.25)] {
                    let p = [xi as f32 * 0.5 + sx, yi as f32 * 0.5 + sy, 0.0f32];
                    if p[0].abs() >= 2.0 || p[1].abs() >= 2.0 {
                        continue;
                    }
                    for d in dirs {
                        let o = [p[0] - 3.0 * d[0], p[1] - 3.0 * d[1], -3.0 * d[2]];
                        let n32 = tris
                            .iter()
                            .filter(|t| intersect_f32(o, d, **t, 0.0, f32::INFINITY).is_some())
                            .count();
                        let n64 = tris
                            .iter()
                            .filter(|t| {
                                let t = t.map(|v| v.map(|x| x as f64));
                                intersect_f64(
                                    o.map(|x| x as f64),
                                    d.map(|x| x as f64),
                                    t,
                                    0.0,
                                    f64::INFINITY,
                                )
                                .is_some()
                            })
                            .count();
                        assert_eq!((n32, n64), (1, 1), "through {p:?} along {d:?}");
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 300);
    }

    /// The shear's z axis is the direction's largest component; ties go to the later axis
    /// (z over y over x), a fixed rule so that every executor shears alike.
    #[test]
    fn axes_take_the_largest_component_and_refuse_zero_or_non_finite_directions() {
        assert_eq!(axes([3.0, -1.0, 2.0]), Some([1, 2, 0]));
        assert_eq!(axes([0.5, -4.0, 2.0]), Some([0, 2, 1]));
        assert_eq!(
            axes([0.5, 1.0, -2.0]),
            Some([1, 0, 2]),
            "z backwards swaps x and y"
        );
        assert_eq!(axes([1.0, 1.0, 0.0]), Some([2, 0, 1]));
        assert_eq!(axes([1.0, 0.0, 1.0]), Some([0, 1, 2]));
        assert_eq!(axes([0.0, 1.0, 1.0]), Some([0, 1, 2]));
        assert_eq!(axes([1.0, 1.0, 1.0]), Some([0, 1, 2]));
        assert_eq!(axes([0.0; 3]), None);
        assert_eq!(axes([f64::INFINITY, 0.0, 0.0]), None);
        assert_eq!(axes([0.0, 1.0, f64::NAN]), None);
        assert_eq!(axes([0.0, 0.0, -0.0]), None);
    }

    /// Rays just outside an edge or a vertex miss, whatever the winding, in both precisions;
    /// inside, they hit. (Rays exactly on an edge hit only the triangle that owns it:
    /// `shared_edges_and_vertices_hit_exactly_once`.)
    #[test]
    fn just_outside_misses_and_inside_hits() {
        let ccw = [[0.0f32, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]];
        let cw = [ccw[0], ccw[2], ccw[1]];
        let on = [[0.25, 0.25], [1e-3, 1e-3], [0.5 - 1e-3, 0.5 - 1e-3]];
        let off = [
            [0.5, -1e-3],
            [-1e-3, 0.5],
            [0.5, 0.5 + 1e-3],
            [1.0 + 1e-3, 0.0],
        ];
        for tri in [ccw, cw] {
            let t64 = tri.map(|p| p.map(|x| x as f64));
            for (points, hits) in [(&on[..], true), (&off[..], false)] {
                for &[x, y] in points {
                    let h = intersect_f32([x, y, 0.0], [0.0, 0.0, 1.0], tri, 0.0, 9.0);
                    assert_eq!(h.map(|h| h.t), hits.then_some(1.0), "f32 {x} {y} {tri:?}");
                    let o = [x as f64, y as f64, 2.0];
                    let h = intersect_f64(o, [0.0, 0.0, -1.0], t64, 0.0, 9.0);
                    assert_eq!(h.map(|h| h.t), hits.then_some(1.0), "f64 {x} {y} {tri:?}");
                }
            }
        }
    }

    /// An edge function whose two f32 products round to the same value, though they differ
    /// by 2^-46: f32 says the ray is on the edge, exact arithmetic says it passes just
    /// outside. The f64 recomputation decides, so only the triangle on the ray's side of
    /// the edge is hit, whichever edge function (u, v or w) it is.
    #[test]
    fn an_edge_function_rounded_to_zero_is_decided_in_f64() {
        let e = 2f32.powi(-23);
        let b = [1.0, 1.0 + e, 1.0];
        let c = [-(1.0 + e), -(1.0 + 2.0 * e), 1.0];
        let away = [-1.0, 1.0, 1.0]; // on the side of bc that the ray misses
        let near = [1.0, -1.0, 1.0]; // on the side it passes
        let (o, d) = ([0.0f32; 3], [0.0, 0.0, 1.0]);
        // The premise: in f32 both products are the same, exactly they are not.
        assert_eq!(c[0] * b[1], c[1] * b[0]);
        assert!((c[0] as f64) * (b[1] as f64) < (c[1] as f64) * (b[0] as f64));
        for tri in [[away, b, c], [b, c, away], [c, away, b]] {
            assert_eq!(intersect_f32(o, d, tri, 0.0, 9.0), None, "{tri:?}");
            let t64 = tri.map(|p| p.map(|x| x as f64));
            assert_eq!(
                intersect_f64([0.0; 3], [0.0, 0.0, 1.0], t64, 0.0, 9.0),
                None
            );
        }
        for tri in [[near, c, b], [c, b, near], [b, near, c]] {
            assert!(intersect_f32(o, d, tri, 0.0, 9.0).is_some(), "{tri:?}");
            let t64 = tri.map(|p| p.map(|x| x as f64));
            assert!(intersect_f64([0.0; 3], [0.0, 0.0, 1.0], t64, 0.0, 9.0).is_some());
        }
    }

    /// Edge functions near 1.2e38 each, whose f32 sum overflows: the hit is still found, at
    /// the right distance (it was a miss, and with the overflow unchecked a hit at t = 0).
    #[test]
    fn a_determinant_that_overflows_f32_is_summed_in_f64() {
        let s = 1.1e19f32;
        let z = 1e-10f32;
        let tri = [[-s, -s, z], [s, -s, z], [0.0, s, z]];
        let (o, d) = ([0.0f32, 0.0, 0.0], [0.0f32, 0.0, 1.0]);
        let h = intersect_f32(o, d, tri, 0.0, f32::INFINITY).expect("a hit");
        assert_eq!(h.t, z as f64);
        assert!(
            (h.b1 - 0.25).abs() < 1e-6 && (h.b2 - 0.5).abs() < 1e-6,
            "{h:?}"
        );
        assert_eq!(intersect_f32(o, d, tri, 2e-10, f32::INFINITY), None);
        let t64 = tri.map(|p| p.map(|x| x as f64));
        let h64 = intersect_f64([0.0; 3], [0.0, 0.0, 1.0], t64, 0.0, f64::INFINITY).unwrap();
        assert_eq!(h64.t as f32, h.t as f32);
    }
}
