//! The four-wide tests in SSE intrinsics, and the kernels that compile the loop around them
//! for SSE4.1, AVX2 and AVX-512VL.
//!
//! The triangle test is the scalar one (`triangle::intersect_sheared`) lane for lane: the
//! same operations in the same order, with no fused multiply-add (which would round
//! differently), so a lane it decides gets the scalar test's bits. Where an edge function
//! is exactly zero (a ray through an edge or a vertex, and every triangle around a ray's
//! origin when it starts on a vertex, as rays spawned far from the origin do), the lanes
//! recompute it in f64 and apply the ownership rule themselves; only lanes whose
//! determinant is not finite are handed to the scalar test for its f64 distance.

use super::{traverse_ray, BlockHits, Isa, Setup};
use crate::node::{Node8, GAMMA3};
use crate::packet::{packet_rays, Lanes, Packet, PacketCandidates, PACKET};
use crate::resume::RayWalk;
use crate::triangle::TriangleHit;
use crate::tris::{Candidates, Ray32, TriBlock4, TriBvh, EMPTY_LANE, WIDTH};
use std::arch::x86_64::*;

/// The cross and dot products of the fast triangle test over vectors of lanes, in the
/// order of `triangle::intersect_fast` (no fused multiply-add), for either vector width.
/// Macros, not closures: a closure is a function of its own, compiled without the kernel's
/// target features, so its intrinsics would be calls.
macro_rules! cross3 {
    ($mul:ident, $sub:ident, $a:expr, $b:expr) => {{
        let (a, b) = ($a, $b);
        [
            $sub($mul(a[1], b[2]), $mul(a[2], b[1])),
            $sub($mul(a[2], b[0]), $mul(a[0], b[2])),
            $sub($mul(a[0], b[1]), $mul(a[1], b[0])),
        ]
    }};
}
macro_rules! dot3 {
    ($mul:ident, $add:ident, $a:expr, $b:expr) => {{
        let (a, b) = ($a, $b);
        $add($add($mul(a[0], b[0]), $mul(a[1], b[1])), $mul(a[2], b[2]))
    }};
}

/// `cx by - cy bx`, `ax cy - ay cx` and `bx ay - by ax` of four lanes in f64, rounded to
/// f32: the recomputation `triangle::intersect_sheared` makes when an edge function is
/// exactly zero in f32 (each product is exact in f64, so only the difference rounds).
#[inline(always)]
fn edges_f64(
    ax: __m128,
    ay: __m128,
    bx: __m128,
    by: __m128,
    cx: __m128,
    cy: __m128,
) -> (__m128, __m128, __m128) {
    // SAFETY: SSE2 is part of x86-64.
    unsafe {
        let halves = |x: __m128| (_mm_cvtps_pd(x), _mm_cvtps_pd(_mm_movehl_ps(x, x)));
        let (ax, ay, bx, by, cx, cy) = (
            halves(ax),
            halves(ay),
            halves(bx),
            halves(by),
            halves(cx),
            halves(cy),
        );
        let edge = |p: (__m128d, __m128d),
                    q: (__m128d, __m128d),
                    r: (__m128d, __m128d),
                    s: (__m128d, __m128d)| {
            let lo = _mm_cvtpd_ps(_mm_sub_pd(_mm_mul_pd(p.0, q.0), _mm_mul_pd(r.0, s.0)));
            let hi = _mm_cvtpd_ps(_mm_sub_pd(_mm_mul_pd(p.1, q.1), _mm_mul_pd(r.1, s.1)));
            _mm_movelh_ps(lo, hi)
        };
        (
            edge(cx, by, cy, bx),
            edge(ax, cy, ay, cx),
            edge(bx, ay, by, ax),
        )
    }
}

pub(crate) struct Sse;

impl Isa for Sse {
    /// `node::enter_portable` in two halves of four, with the planes chosen once per ray:
    /// the same operations, without a branch per axis.
    #[inline(always)]
    fn enter(n: &Node8, s: &Setup, tmax: f32) -> ([f32; WIDTH], u32) {
        let planes = n as *const Node8 as *const f32;
        let mut e = [0f32; WIDTH];
        let mut mask = 0;
        for half in 0..2 {
            // SAFETY: a Node8 starts with six 32-byte-aligned arrays of eight f32 (lo x, y,
            // z, hi x, y, z), `near`/`far` index them (0..6), and each half is aligned.
            unsafe {
                let mut entry = _mm_set1_ps(s.tmin);
                let mut exit = _mm_set1_ps(tmax);
                for a in 0..3 {
                    let o = _mm_set1_ps(s.org[a]);
                    let iv = _mm_set1_ps(s.inv[a]);
                    let near = _mm_load_ps(planes.add(WIDTH * s.near[a] + 4 * half));
                    let far = _mm_load_ps(planes.add(WIDTH * s.far[a] + 4 * half));
                    entry = _mm_max_ps(_mm_mul_ps(_mm_sub_ps(near, o), iv), entry);
                    exit = _mm_min_ps(_mm_mul_ps(_mm_sub_ps(far, o), iv), exit);
                }
                let grown = _mm_mul_ps(exit, _mm_set1_ps(1.0 + 2.0 * GAMMA3));
                mask |= (_mm_movemask_ps(_mm_cmple_ps(entry, grown)) as u32) << (4 * half);
                _mm_storeu_ps(e.as_mut_ptr().add(4 * half), entry);
            }
        }
        (e, mask)
    }

    #[inline(always)]
    fn block(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits {
        let [kx, ky, kz] = s.shear.k;
        let [sx, sy, sz] = s.shear.s;
        let o = s.shear.org;
        // SAFETY: SSE2 is part of x86-64; the loads read the block's 16-byte-aligned arrays
        // of four.
        unsafe {
            let (ox, oy, oz) = (_mm_set1_ps(o[kx]), _mm_set1_ps(o[ky]), _mm_set1_ps(o[kz]));
            let (vsx, vsy, vsz) = (_mm_set1_ps(sx), _mm_set1_ps(sy), _mm_set1_ps(sz));
            // Each vertex relative to the origin, sheared: (x - sx z, y - sy z, sz z).
            let vert = |v: usize| {
                let p = &b.v[v];
                let px = _mm_sub_ps(_mm_load_ps(p[kx].as_ptr()), ox);
                let py = _mm_sub_ps(_mm_load_ps(p[ky].as_ptr()), oy);
                let pz = _mm_sub_ps(_mm_load_ps(p[kz].as_ptr()), oz);
                (
                    _mm_sub_ps(px, _mm_mul_ps(vsx, pz)),
                    _mm_sub_ps(py, _mm_mul_ps(vsy, pz)),
                    _mm_mul_ps(vsz, pz),
                )
            };
            let (ax, ay, az) = vert(0);
            let (bx, by, bz) = vert(1);
            let (cx, cy, cz) = vert(2);
            let mut u = _mm_sub_ps(_mm_mul_ps(cx, by), _mm_mul_ps(cy, bx));
            let mut v = _mm_sub_ps(_mm_mul_ps(ax, cy), _mm_mul_ps(ay, cx));
            let mut w = _mm_sub_ps(_mm_mul_ps(bx, ay), _mm_mul_ps(by, ax));
            let zero = _mm_setzero_ps();
            let live = _mm_castsi128_ps(_mm_xor_si128(
                _mm_cmpeq_epi32(
                    _mm_load_si128(b.prim.as_ptr() as *const __m128i),
                    _mm_set1_epi32(EMPTY_LANE as i32),
                ),
                _mm_set1_epi32(-1),
            ));
            let zeros = |u, v, w| {
                _mm_or_ps(
                    _mm_or_ps(_mm_cmpeq_ps(u, zero), _mm_cmpeq_ps(v, zero)),
                    _mm_cmpeq_ps(w, zero),
                )
            };
            let recompute = zeros(u, v, w);
            if _mm_movemask_ps(_mm_and_ps(recompute, live)) != 0 {
                // The scalar test's f64 edge functions where one is zero in f32.
                let (u64, v64, w64) = edges_f64(ax, ay, bx, by, cx, cy);
                let pick = |f64s, f32s| {
                    _mm_or_ps(_mm_and_ps(recompute, f64s), _mm_andnot_ps(recompute, f32s))
                };
                (u, v, w) = (pick(u64, u), pick(v64, v), pick(w64, w));
            }
            let any_neg = _mm_or_ps(
                _mm_or_ps(_mm_cmplt_ps(u, zero), _mm_cmplt_ps(v, zero)),
                _mm_cmplt_ps(w, zero),
            );
            let any_pos = _mm_or_ps(
                _mm_or_ps(_mm_cmpgt_ps(u, zero), _mm_cmpgt_ps(v, zero)),
                _mm_cmpgt_ps(w, zero),
            );
            let det = _mm_add_ps(_mm_add_ps(u, v), w);
            let abs_det = _mm_andnot_ps(_mm_set1_ps(-0.0), det);
            let finite = _mm_cmplt_ps(abs_det, _mm_set1_ps(f32::INFINITY));
            let t_scaled = _mm_add_ps(
                _mm_add_ps(_mm_mul_ps(u, az), _mm_mul_ps(v, bz)),
                _mm_mul_ps(w, cz),
            );
            let inv = _mm_div_ps(_mm_set1_ps(1.0), det);
            let t = _mm_mul_ps(t_scaled, inv);
            let inside = _mm_andnot_ps(_mm_and_ps(any_neg, any_pos), _mm_cmpneq_ps(det, zero));
            let in_range = _mm_and_ps(
                _mm_cmpge_ps(t, _mm_set1_ps(s.tmin)),
                _mm_cmple_ps(t, _mm_set1_ps(tmax)),
            );
            // The ownership rule (`triangle::owned`) where an edge function is still zero:
            // each zero one's edge, in the triangle's winding, points up or right.
            let owned = if _mm_movemask_ps(_mm_and_ps(zeros(u, v, w), live)) != 0 {
                let flip = _mm_and_ps(_mm_cmplt_ps(det, zero), _mm_set1_ps(-0.0));
                let rule = |e, (px, py): (__m128, __m128), (qx, qy): (__m128, __m128)| {
                    let dx = _mm_xor_ps(_mm_sub_ps(qx, px), flip);
                    let dy = _mm_xor_ps(_mm_sub_ps(qy, py), flip);
                    let up = _mm_or_ps(
                        _mm_cmpgt_ps(dy, zero),
                        _mm_and_ps(_mm_cmpeq_ps(dy, zero), _mm_cmpgt_ps(dx, zero)),
                    );
                    _mm_or_ps(_mm_cmpneq_ps(e, zero), up)
                };
                let (a, b, c) = ((ax, ay), (bx, by), (cx, cy));
                _mm_and_ps(_mm_and_ps(rule(u, b, c), rule(v, c, a)), rule(w, a, b))
            } else {
                live
            };
            // Lanes whose determinant overflows take the scalar test's f64 distance.
            let special = _mm_andnot_ps(finite, live);
            let plain = _mm_andnot_ps(special, live);
            let hit = _mm_and_ps(_mm_and_ps(plain, owned), _mm_and_ps(inside, in_range));
            let mut h = BlockHits {
                hit: _mm_movemask_ps(hit) as u32,
                scalar: _mm_movemask_ps(special) as u32,
                t: [0.0; 4],
                b1: [0.0; 4],
                b2: [0.0; 4],
            };
            if h.hit != 0 {
                _mm_storeu_ps(h.t.as_mut_ptr(), t);
                _mm_storeu_ps(h.b1.as_mut_ptr(), _mm_mul_ps(v, inv));
                _mm_storeu_ps(h.b2.as_mut_ptr(), _mm_mul_ps(w, inv));
            }
            h
        }
    }
    /// `triangle::intersect_fast` on a block's four triangles at once, operation for
    /// operation (no fused multiply-add), so each lane gets the scalar test's bits.
    #[inline(always)]
    fn block_fast(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits {
        macro_rules! cross {
            ($a:expr, $b:expr) => {
                cross3!(_mm_mul_ps, _mm_sub_ps, $a, $b)
            };
        }
        macro_rules! dot {
            ($a:expr, $b:expr) => {
                dot3!(_mm_mul_ps, _mm_add_ps, $a, $b)
            };
        }
        macro_rules! same {
            ($p:expr, $q:expr) => {{
                let (p, q) = (&$p, &$q);
                _mm_and_ps(
                    _mm_and_ps(_mm_cmpeq_ps(p[0], q[0]), _mm_cmpeq_ps(p[1], q[1])),
                    _mm_cmpeq_ps(p[2], q[2]),
                )
            }};
        }
        // SAFETY: SSE4.1 and AVX2 kernels only, which the CPU has (`Kernel::is_available`).
        unsafe {
            let v = &b.v;
            let p0 = [
                _mm_load_ps(v[0][0].as_ptr()),
                _mm_load_ps(v[0][1].as_ptr()),
                _mm_load_ps(v[0][2].as_ptr()),
            ];
            let p1 = [
                _mm_load_ps(v[1][0].as_ptr()),
                _mm_load_ps(v[1][1].as_ptr()),
                _mm_load_ps(v[1][2].as_ptr()),
            ];
            let p2 = [
                _mm_load_ps(v[2][0].as_ptr()),
                _mm_load_ps(v[2][1].as_ptr()),
                _mm_load_ps(v[2][2].as_ptr()),
            ];
            let segment = _mm_or_ps(_mm_or_ps(same!(p0, p1), same!(p1, p2)), same!(p0, p2));
            let e1 = [
                _mm_sub_ps(p1[0], p0[0]),
                _mm_sub_ps(p1[1], p0[1]),
                _mm_sub_ps(p1[2], p0[2]),
            ];
            let e2 = [
                _mm_sub_ps(p2[0], p0[0]),
                _mm_sub_ps(p2[1], p0[1]),
                _mm_sub_ps(p2[2], p0[2]),
            ];
            let d = [
                _mm_set1_ps(s.dir[0]),
                _mm_set1_ps(s.dir[1]),
                _mm_set1_ps(s.dir[2]),
            ];
            let pv = cross!(d, e2);
            let det = dot!(e1, pv);
            let zero = _mm_setzero_ps();
            let one = _mm_set1_ps(1.0);
            let finite = _mm_cmplt_ps(
                _mm_andnot_ps(_mm_set1_ps(-0.0), det),
                _mm_set1_ps(f32::INFINITY),
            );
            let inv = _mm_div_ps(one, det);
            let tv = [
                _mm_sub_ps(_mm_set1_ps(s.org[0]), p0[0]),
                _mm_sub_ps(_mm_set1_ps(s.org[1]), p0[1]),
                _mm_sub_ps(_mm_set1_ps(s.org[2]), p0[2]),
            ];
            let u = _mm_mul_ps(dot!(tv, pv), inv);
            let qv = cross!(tv, e1);
            let vv = _mm_mul_ps(dot!(d, qv), inv);
            let t = _mm_mul_ps(dot!(e2, qv), inv);
            let mut ok = _mm_and_ps(_mm_cmpneq_ps(det, zero), finite);
            ok = _mm_and_ps(ok, _mm_and_ps(_mm_cmpge_ps(u, zero), _mm_cmple_ps(u, one)));
            ok = _mm_and_ps(
                ok,
                _mm_and_ps(_mm_cmpge_ps(vv, zero), _mm_cmple_ps(_mm_add_ps(u, vv), one)),
            );
            ok = _mm_and_ps(
                ok,
                _mm_and_ps(
                    _mm_cmpge_ps(t, _mm_set1_ps(s.tmin)),
                    _mm_cmple_ps(t, _mm_set1_ps(tmax)),
                ),
            );
            let live = _mm_castsi128_ps(_mm_xor_si128(
                _mm_cmpeq_epi32(
                    _mm_load_si128(b.prim.as_ptr() as *const __m128i),
                    _mm_set1_epi32(EMPTY_LANE as i32),
                ),
                _mm_set1_epi32(-1),
            ));
            let hit = _mm_and_ps(_mm_andnot_ps(segment, ok), live);
            let mut h = BlockHits {
                hit: _mm_movemask_ps(hit) as u32,
                scalar: 0,
                t: [0.0; 4],
                b1: [0.0; 4],
                b2: [0.0; 4],
            };
            if h.hit != 0 {
                _mm_storeu_ps(h.t.as_mut_ptr(), t);
                _mm_storeu_ps(h.b1.as_mut_ptr(), u);
                _mm_storeu_ps(h.b2.as_mut_ptr(), vv);
            }
            h
        }
    }
}

/// The AVX tests: a node's eight boxes at once; the triangles as in [`Sse`].
pub(crate) struct Avx;

impl Isa for Avx {
    /// [`Sse::enter`] in one pass of eight. Only inlined into the AVX2 kernels, whose
    /// target features let the 256-bit intrinsics inline.
    #[inline(always)]
    fn enter(n: &Node8, s: &Setup, tmax: f32) -> ([f32; WIDTH], u32) {
        let planes = n as *const Node8 as *const f32;
        // SAFETY: as in `Sse::enter`; this runs only in the AVX2 kernels (see
        // `Kernel::is_available`).
        unsafe {
            let mut entry = _mm256_set1_ps(s.tmin);
            let mut exit = _mm256_set1_ps(tmax);
            for a in 0..3 {
                let o = _mm256_set1_ps(s.org[a]);
                let iv = _mm256_set1_ps(s.inv[a]);
                let near = _mm256_load_ps(planes.add(WIDTH * s.near[a]));
                let far = _mm256_load_ps(planes.add(WIDTH * s.far[a]));
                entry = _mm256_max_ps(_mm256_mul_ps(_mm256_sub_ps(near, o), iv), entry);
                exit = _mm256_min_ps(_mm256_mul_ps(_mm256_sub_ps(far, o), iv), exit);
            }
            let grown = _mm256_mul_ps(exit, _mm256_set1_ps(1.0 + 2.0 * GAMMA3));
            let mask = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(entry, grown)) as u32;
            let mut e = [0f32; WIDTH];
            _mm256_storeu_ps(e.as_mut_ptr(), entry);
            (e, mask)
        }
    }

    #[inline(always)]
    fn block(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits {
        Sse::block(b, s, tmax)
    }

    #[inline(always)]
    fn block_fast(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits {
        Sse::block_fast(b, s, tmax)
    }

    /// `packet::rays_hitting_fast` for eight rays at once, operation for operation.
    #[inline(always)]
    fn rays_hitting_fast(b: &TriBlock4, j: usize, p: &Packet, rays: u32) -> (u32, u32, [Lanes; 3]) {
        macro_rules! cross {
            ($a:expr, $b:expr) => {
                cross3!(_mm256_mul_ps, _mm256_sub_ps, $a, $b)
            };
        }
        macro_rules! dot {
            ($a:expr, $b:expr) => {
                dot3!(_mm256_mul_ps, _mm256_add_ps, $a, $b)
            };
        }
        let (p0, p1, p2) = (
            [b.v[0][0][j], b.v[0][1][j], b.v[0][2][j]],
            [b.v[1][0][j], b.v[1][1][j], b.v[1][2][j]],
            [b.v[2][0][j], b.v[2][1][j], b.v[2][2][j]],
        );
        if p0 == p1 || p1 == p2 || p0 == p2 {
            return (0, 0, [[0.0; 8]; 3]);
        }
        // SAFETY: AVX2 kernels only (see `enter`).
        unsafe {
            let e1 = [
                _mm256_set1_ps(p1[0] - p0[0]),
                _mm256_set1_ps(p1[1] - p0[1]),
                _mm256_set1_ps(p1[2] - p0[2]),
            ];
            let e2 = [
                _mm256_set1_ps(p2[0] - p0[0]),
                _mm256_set1_ps(p2[1] - p0[1]),
                _mm256_set1_ps(p2[2] - p0[2]),
            ];
            let d = [
                _mm256_loadu_ps(p.dir[0].as_ptr()),
                _mm256_loadu_ps(p.dir[1].as_ptr()),
                _mm256_loadu_ps(p.dir[2].as_ptr()),
            ];
            let pv = cross!(d, e2);
            let det = dot!(e1, pv);
            let (zero, one) = (_mm256_setzero_ps(), _mm256_set1_ps(1.0));
            let finite = _mm256_cmp_ps::<_CMP_LT_OQ>(
                _mm256_andnot_ps(_mm256_set1_ps(-0.0), det),
                _mm256_set1_ps(f32::INFINITY),
            );
            let inv = _mm256_div_ps(one, det);
            let tv = [
                _mm256_sub_ps(_mm256_loadu_ps(p.org[0].as_ptr()), _mm256_set1_ps(p0[0])),
                _mm256_sub_ps(_mm256_loadu_ps(p.org[1].as_ptr()), _mm256_set1_ps(p0[1])),
                _mm256_sub_ps(_mm256_loadu_ps(p.org[2].as_ptr()), _mm256_set1_ps(p0[2])),
            ];
            let u = _mm256_mul_ps(dot!(tv, pv), inv);
            let qv = cross!(tv, e1);
            let v = _mm256_mul_ps(dot!(d, qv), inv);
            let t = _mm256_mul_ps(dot!(e2, qv), inv);
            let mut ok = _mm256_and_ps(_mm256_cmp_ps::<_CMP_NEQ_UQ>(det, zero), finite);
            ok = _mm256_and_ps(
                ok,
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(u, zero),
                    _mm256_cmp_ps::<_CMP_LE_OQ>(u, one),
                ),
            );
            ok = _mm256_and_ps(
                ok,
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(v, zero),
                    _mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_add_ps(u, v), one),
                ),
            );
            ok = _mm256_and_ps(
                ok,
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(t, _mm256_loadu_ps(p.tmin.as_ptr())),
                    _mm256_cmp_ps::<_CMP_LE_OQ>(t, _mm256_loadu_ps(p.tmax.as_ptr())),
                ),
            );
            let hit = _mm256_movemask_ps(ok) as u32 & rays;
            let mut tb = [[0f32; 8]; 3];
            if hit != 0 {
                _mm256_storeu_ps(tb[0].as_mut_ptr(), t);
                _mm256_storeu_ps(tb[1].as_mut_ptr(), u);
                _mm256_storeu_ps(tb[2].as_mut_ptr(), v);
            }
            (hit, 0, tb)
        }
    }

    /// `packet::frustum` in one pass of eight boxes.
    #[inline(always)]
    fn frustum(n: &Node8, p: &Packet, tmax_hi: f32) -> ([f32; WIDTH], u32) {
        // SAFETY: AVX2 kernels only (see `enter`); the loads read a node's arrays of eight.
        unsafe {
            let mut entry = _mm256_set1_ps(p.tmin_lo);
            let mut exit = _mm256_set1_ps(tmax_hi);
            for a in 0..3 {
                let (lo, hi) = (_mm256_set1_ps(p.inv_lo[a]), _mm256_set1_ps(p.inv_hi[a]));
                let (near, far) = if p.neg[a] {
                    (
                        _mm256_sub_ps(
                            _mm256_load_ps(n.hi[a].as_ptr()),
                            _mm256_set1_ps(p.org_lo[a]),
                        ),
                        _mm256_sub_ps(
                            _mm256_load_ps(n.lo[a].as_ptr()),
                            _mm256_set1_ps(p.org_hi[a]),
                        ),
                    )
                } else {
                    (
                        _mm256_sub_ps(
                            _mm256_load_ps(n.lo[a].as_ptr()),
                            _mm256_set1_ps(p.org_hi[a]),
                        ),
                        _mm256_sub_ps(
                            _mm256_load_ps(n.hi[a].as_ptr()),
                            _mm256_set1_ps(p.org_lo[a]),
                        ),
                    )
                };
                let l = _mm256_min_ps(_mm256_mul_ps(near, lo), _mm256_mul_ps(near, hi));
                let u = _mm256_max_ps(_mm256_mul_ps(far, lo), _mm256_mul_ps(far, hi));
                entry = _mm256_max_ps(l, entry);
                exit = _mm256_min_ps(u, exit);
            }
            let grown = _mm256_mul_ps(exit, _mm256_set1_ps(1.0 + 2.0 * GAMMA3));
            let mask = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(entry, grown)) as u32;
            let mut e = [0f32; WIDTH];
            _mm256_storeu_ps(e.as_mut_ptr(), entry);
            (e, mask)
        }
    }

    /// `packet::rays_entering`, the eight rays at once.
    #[inline(always)]
    fn rays_entering(n: &Node8, k: usize, p: &Packet) -> u32 {
        // SAFETY: AVX2 kernels only; the loads read the packet's arrays of eight.
        unsafe {
            let mut entry = _mm256_loadu_ps(p.tmin.as_ptr());
            let mut exit = _mm256_loadu_ps(p.tmax.as_ptr());
            for a in 0..3 {
                let (near, far) = if p.neg[a] {
                    (n.hi[a][k], n.lo[a][k])
                } else {
                    (n.lo[a][k], n.hi[a][k])
                };
                let o = _mm256_loadu_ps(p.org[a].as_ptr());
                let iv = _mm256_loadu_ps(p.inv[a].as_ptr());
                let t0 = _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(near), o), iv);
                let t1 = _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(far), o), iv);
                entry = _mm256_max_ps(t0, entry);
                exit = _mm256_min_ps(t1, exit);
            }
            let grown = _mm256_mul_ps(exit, _mm256_set1_ps(1.0 + 2.0 * GAMMA3));
            _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(entry, grown)) as u32 & p.active
        }
    }

    /// `packet::rays_hitting`, the eight rays at once: the same operations in the same
    /// order, no fused multiply-add.
    #[inline(always)]
    fn rays_hitting(b: &TriBlock4, j: usize, p: &Packet, rays: u32) -> (u32, u32, [Lanes; 3]) {
        let [kx, ky, kz] = p.k;
        // SAFETY: AVX2 kernels only; the loads read the packet's arrays of eight.
        unsafe {
            // Macros, not closures: a closure is not compiled for the kernel's target
            // features, and its intrinsics would not inline.
            macro_rules! ld {
                ($x:expr) => {
                    _mm256_loadu_ps($x.as_ptr())
                };
            }
            let (ox, oy, oz) = (ld!(p.org[kx]), ld!(p.org[ky]), ld!(p.org[kz]));
            let (sx, sy, sz) = (ld!(p.s[0]), ld!(p.s[1]), ld!(p.s[2]));
            macro_rules! vert {
                ($v:expr) => {{
                    let px = _mm256_sub_ps(_mm256_set1_ps(b.v[$v][kx][j]), ox);
                    let py = _mm256_sub_ps(_mm256_set1_ps(b.v[$v][ky][j]), oy);
                    let pz = _mm256_sub_ps(_mm256_set1_ps(b.v[$v][kz][j]), oz);
                    (
                        _mm256_sub_ps(px, _mm256_mul_ps(sx, pz)),
                        _mm256_sub_ps(py, _mm256_mul_ps(sy, pz)),
                        _mm256_mul_ps(sz, pz),
                    )
                }};
            }
            let (ax, ay, az) = vert!(0);
            let (bx, by, bz) = vert!(1);
            let (cx, cy, cz) = vert!(2);
            let mut u = _mm256_sub_ps(_mm256_mul_ps(cx, by), _mm256_mul_ps(cy, bx));
            let mut v = _mm256_sub_ps(_mm256_mul_ps(ax, cy), _mm256_mul_ps(ay, cx));
            let mut w = _mm256_sub_ps(_mm256_mul_ps(bx, ay), _mm256_mul_ps(by, ax));
            let zero = _mm256_setzero_ps();
            macro_rules! eq {
                ($x:expr) => {
                    _mm256_cmp_ps::<_CMP_EQ_OQ>($x, zero)
                };
            }
            macro_rules! lt {
                ($x:expr) => {
                    _mm256_cmp_ps::<_CMP_LT_OQ>($x, zero)
                };
            }
            macro_rules! gt {
                ($x:expr) => {
                    _mm256_cmp_ps::<_CMP_GT_OQ>($x, zero)
                };
            }
            let recompute = _mm256_or_ps(_mm256_or_ps(eq!(u), eq!(v)), eq!(w));
            if _mm256_movemask_ps(recompute) as u32 & rays != 0 {
                // The scalar test's f64 edge functions where one is zero in f32: each
                // product is exact in f64, so only the difference rounds, then to f32.
                macro_rules! edge {
                    ($p:expr, $q:expr, $r:expr, $s:expr) => {{
                        let lo = _mm256_cvtpd_ps(_mm256_sub_pd(
                            _mm256_mul_pd(
                                _mm256_cvtps_pd(_mm256_castps256_ps128($p)),
                                _mm256_cvtps_pd(_mm256_castps256_ps128($q)),
                            ),
                            _mm256_mul_pd(
                                _mm256_cvtps_pd(_mm256_castps256_ps128($r)),
                                _mm256_cvtps_pd(_mm256_castps256_ps128($s)),
                            ),
                        ));
                        let hi = _mm256_cvtpd_ps(_mm256_sub_pd(
                            _mm256_mul_pd(
                                _mm256_cvtps_pd(_mm256_extractf128_ps::<1>($p)),
                                _mm256_cvtps_pd(_mm256_extractf128_ps::<1>($q)),
                            ),
                            _mm256_mul_pd(
                                _mm256_cvtps_pd(_mm256_extractf128_ps::<1>($r)),
                                _mm256_cvtps_pd(_mm256_extractf128_ps::<1>($s)),
                            ),
                        ));
                        _mm256_set_m128(hi, lo)
                    }};
                }
                u = _mm256_blendv_ps(u, edge!(cx, by, cy, bx), recompute);
                v = _mm256_blendv_ps(v, edge!(ax, cy, ay, cx), recompute);
                w = _mm256_blendv_ps(w, edge!(bx, ay, by, ax), recompute);
            }
            let any_neg = _mm256_or_ps(_mm256_or_ps(lt!(u), lt!(v)), lt!(w));
            let any_pos = _mm256_or_ps(_mm256_or_ps(gt!(u), gt!(v)), gt!(w));
            let det = _mm256_add_ps(_mm256_add_ps(u, v), w);
            let abs_det = _mm256_andnot_ps(_mm256_set1_ps(-0.0), det);
            let finite = _mm256_cmp_ps::<_CMP_LT_OQ>(abs_det, _mm256_set1_ps(f32::INFINITY));
            let t_scaled = _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(u, az), _mm256_mul_ps(v, bz)),
                _mm256_mul_ps(w, cz),
            );
            let inv = _mm256_div_ps(_mm256_set1_ps(1.0), det);
            let t = _mm256_mul_ps(t_scaled, inv);
            let inside = _mm256_andnot_ps(
                _mm256_and_ps(any_neg, any_pos),
                _mm256_cmp_ps::<_CMP_NEQ_UQ>(det, zero),
            );
            let in_range = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GE_OQ>(t, ld!(p.tmin)),
                _mm256_cmp_ps::<_CMP_LE_OQ>(t, ld!(p.tmax)),
            );
            let still_zero = _mm256_or_ps(_mm256_or_ps(eq!(u), eq!(v)), eq!(w));
            // The ownership rule (`triangle::owned`) where an edge function is still zero:
            // each zero one's edge, in the triangle's winding, points up or right.
            let owned = if _mm256_movemask_ps(still_zero) as u32 & rays != 0 {
                let flip = _mm256_and_ps(lt!(det), _mm256_set1_ps(-0.0));
                macro_rules! rule {
                    ($e:expr, $px:expr, $py:expr, $qx:expr, $qy:expr) => {{
                        let dx = _mm256_xor_ps(_mm256_sub_ps($qx, $px), flip);
                        let dy = _mm256_xor_ps(_mm256_sub_ps($qy, $py), flip);
                        let up = _mm256_or_ps(gt!(dy), _mm256_and_ps(eq!(dy), gt!(dx)));
                        _mm256_or_ps(_mm256_cmp_ps::<_CMP_NEQ_UQ>($e, zero), up)
                    }};
                }
                _mm256_and_ps(
                    _mm256_and_ps(rule!(u, bx, by, cx, cy), rule!(v, cx, cy, ax, ay)),
                    rule!(w, ax, ay, bx, by),
                )
            } else {
                _mm256_castsi256_ps(_mm256_set1_epi32(-1))
            };
            // Rays whose determinant overflows take the scalar test's f64 distance.
            let special = _mm256_movemask_ps(finite) as u32 ^ 0xff;
            let special = special & rays;
            let hit = _mm256_movemask_ps(_mm256_and_ps(owned, _mm256_and_ps(inside, in_range)))
                as u32
                & rays
                & !special;
            let mut tb = [[0f32; 8]; 3];
            if hit != 0 {
                _mm256_storeu_ps(tb[0].as_mut_ptr(), t);
                _mm256_storeu_ps(tb[1].as_mut_ptr(), _mm256_mul_ps(v, inv));
                _mm256_storeu_ps(tb[2].as_mut_ptr(), _mm256_mul_ps(w, inv));
            }
            (hit, special, tb)
        }
    }
}

#[target_feature(enable = "sse4.1")]
pub(super) unsafe fn ray_sse41<I: Isa, C: Candidates>(bvh: &TriBvh, r: &Ray32, c: &mut C) -> bool {
    traverse_ray::<I, C>(bvh, r, c)
}

#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
pub(super) unsafe fn ray_avx2<I: Isa, C: Candidates>(bvh: &TriBvh, r: &Ray32, c: &mut C) -> bool {
    traverse_ray::<I, C>(bvh, r, c)
}

#[target_feature(enable = "avx512f,avx512vl,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
pub(super) unsafe fn ray_avx512<I: Isa, C: Candidates>(bvh: &TriBvh, r: &Ray32, c: &mut C) -> bool {
    traverse_ray::<I, C>(bvh, r, c)
}

#[target_feature(enable = "sse4.1")]
pub(crate) unsafe fn next_sse41<I: Isa>(
    w: &mut RayWalk,
    bvh: &TriBvh,
) -> Option<(u32, TriangleHit)> {
    w.next_in::<I>(bvh)
}

#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
pub(crate) unsafe fn next_avx2<I: Isa>(
    w: &mut RayWalk,
    bvh: &TriBvh,
) -> Option<(u32, TriangleHit)> {
    w.next_in::<I>(bvh)
}

#[target_feature(enable = "avx512f,avx512vl,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
pub(crate) unsafe fn next_avx512<I: Isa>(
    w: &mut RayWalk,
    bvh: &TriBvh,
) -> Option<(u32, TriangleHit)> {
    w.next_in::<I>(bvh)
}

#[target_feature(enable = "sse4.1")]
pub(crate) unsafe fn packet_sse41<I: Isa, C: PacketCandidates>(
    bvh: &TriBvh,
    rays: &[Ray32; PACKET],
    active: u32,
    c: &mut C,
) -> u32 {
    packet_rays::<I, C>(bvh, rays, active, c)
}

#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
pub(crate) unsafe fn packet_avx2<I: Isa, C: PacketCandidates>(
    bvh: &TriBvh,
    rays: &[Ray32; PACKET],
    active: u32,
    c: &mut C,
) -> u32 {
    packet_rays::<I, C>(bvh, rays, active, c)
}

#[target_feature(enable = "avx512f,avx512vl,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
pub(crate) unsafe fn packet_avx512<I: Isa, C: PacketCandidates>(
    bvh: &TriBvh,
    rays: &[Ray32; PACKET],
    active: u32,
    c: &mut C,
) -> u32 {
    packet_rays::<I, C>(bvh, rays, active, c)
}

/// The AVX packet tests against the portable ones (`packet.rs`), written separately from
/// the same formulas: the same bits on random packets, nodes and triangles.
#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::{self, PACKET};
    use crate::tris::{Ray32, TriBlock4};

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
        fn range(&mut self, lo: f32, hi: f32) -> f32 {
            lo + (hi - lo) * self.next()
        }
    }

    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    unsafe fn avx(n: &Node8, b: &TriBlock4, p: &Packet, tmax: f32) -> ([f32; 8], u32, Vec<u32>) {
        let (e, m) = Avx::frustum(n, p, tmax);
        let mut out = vec![m];
        for k in 0..WIDTH {
            out.push(Avx::rays_entering(n, k, p));
        }
        for j in 0..4 {
            let (h, s, tb) = Avx::rays_hitting(b, j, p, 0xff);
            out.extend([h, s]);
            // Distances and barycentrics mean something for the lanes hit only.
            for l in (0..8).filter(|l| h >> l & 1 != 0) {
                out.extend(tb.iter().map(|x| x[l].to_bits()));
            }
        }
        (e, m, out)
    }

    fn portable(n: &Node8, b: &TriBlock4, p: &Packet, tmax: f32) -> ([f32; 8], u32, Vec<u32>) {
        let (e, m) = packet::frustum(n, p, tmax);
        let mut out = vec![m];
        for k in 0..WIDTH {
            out.push(packet::rays_entering(n, k, p));
        }
        for j in 0..4 {
            let (h, s, tb) = packet::rays_hitting(b, j, p, 0xff);
            out.extend([h, s]);
            // Distances and barycentrics mean something for the lanes hit only.
            for l in (0..8).filter(|l| h >> l & 1 != 0) {
                out.extend(tb.iter().map(|x| x[l].to_bits()));
            }
        }
        (e, m, out)
    }

    #[test]
    fn the_avx_packet_tests_match_the_portable_ones() {
        if !crate::Kernel::Avx2.is_available() {
            eprintln!("no AVX2 on this CPU: nothing to compare");
            return;
        }
        let mut r = Rng(77);
        let mut packets = 0;
        for i in 0..3000 {
            // One origin or eight nearby, directions in one octant, every sign pattern.
            let signs = [0, 1, 2].map(|a| if i >> a & 1 == 0 { 1.0 } else { -1.0 });
            let o = [0, 1, 2].map(|_| r.range(-3.0, 3.0));
            let rays: [Ray32; PACKET] = std::array::from_fn(|_| {
                let jitter = if i % 2 == 0 { 0.0 } else { 0.3 };
                Ray32 {
                    org: o.map(|x| x + r.range(-jitter, jitter)),
                    // The same dominant axis in every lane: the same shear.
                    dir: [0, 1, 2].map(|a| {
                        let m = if a == i / 8 % 3 {
                            r.range(0.8, 1.0)
                        } else {
                            r.range(0.05, 0.5)
                        };
                        signs[a] * m
                    }),
                    // From 0 where a triangle has a vertex at the origin (below).
                    tmin: if i % 4 == 0 { 0.0 } else { r.range(0.0, 0.5) },
                    tmax: if i % 3 == 0 {
                        f32::INFINITY
                    } else {
                        r.range(1.0, 9.0)
                    },
                }
            });
            let Some(p) = Packet::new(&rays, 0xff) else {
                continue;
            };
            packets += 1;
            let mut n = Node8::EMPTY;
            for k in 0..WIDTH - (i % 3) {
                let c = [0, 1, 2].map(|_| r.range(-6.0, 6.0));
                let h = [0, 1, 2].map(|_| r.range(0.0, 2.0));
                for a in 0..3 {
                    n.lo[a][k] = c[a] - h[a];
                    n.hi[a][k] = c[a] + h[a];
                }
                n.child[k] = k as u32;
            }
            let mut b = TriBlock4 {
                v: [[[0.0; 4]; 3]; 3],
                prim: [0, 1, 2, 3],
            };
            for v in 0..3 {
                for a in 0..3 {
                    for l in 0..4 {
                        b.v[v][a][l] = r.range(-4.0, 4.0);
                    }
                }
            }
            if i % 4 == 0 {
                // Triangles with a vertex at the rays' shared origin: edge functions of
                // exactly zero, recomputed in f64 and decided by the ownership rule.
                for (a, &x) in o.iter().enumerate() {
                    b.v[0][a][0] = x;
                    b.v[1][a][1] = x;
                    b.v[2][a][2] = x;
                }
            }
            let tmax = [f32::INFINITY, 5.0, 0.7][i % 3];
            // SAFETY: AVX2 is available (checked above).
            let (ea, ma, a) = unsafe { avx(&n, &b, &p, tmax) };
            let (ep, mp, q) = portable(&n, &b, &p, tmax);
            assert_eq!(ma, mp, "packet {i}: frustum mask");
            for k in 0..WIDTH {
                if ma >> k & 1 != 0 {
                    assert_eq!(ea[k].to_bits(), ep[k].to_bits(), "packet {i}: entry {k}");
                }
            }
            assert_eq!(a, q, "packet {i}");
        }
        assert!(packets > 2000, "{packets} coherent packets");
    }
}
