//! f64 rays through a [`TriBvh`]: the same nodes and blocks, culled by the f64 slab test
//! (conservative over the grown f32 boxes) and decided by the f64 watertight test. The
//! loop is the f32 kernels' shape (children near to far, a fixed stack of entries with
//! their distances, the ray's shear worked out once), compiled for AVX2 where the CPU has
//! it so that a node's eight f64 box tests run four at a time; every build gives the same
//! bits (no fused multiply-add, the same operations in the same order).

use crate::node::{Node8, EMPTY_SLOT};
use crate::triangle::{intersect_sheared_f64, Sheared64, TriangleHit};
use crate::tris::{Candidates, TriBlock4, TriBvh, Verdict, EMPTY_LANE, WIDTH};
use crate::Kernel;
use std::mem::MaybeUninit;

/// An f64 ray: origin, direction and the interval [tmin, tmax].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray64 {
    pub org: [f64; 3],
    pub dir: [f64; 3],
    pub tmin: f64,
    pub tmax: f64,
}

/// The f64 slab test of a node's eight boxes (as `node::Slab::enter`, box by box): each
/// box's entry distance within `[tmin, tmax]` and the mask of boxes entered. An axis along
/// which the ray runs parallel from an origin on a face (0 x infinity) constrains nothing
/// when the origin is inside the slab, and rules the box out when it is not.
#[inline(always)]
fn enter8(n: &Node8, org: &[f64; 3], inv: &[f64; 3], tmin: f64, tmax: f64) -> ([f64; WIDTH], u32) {
    let mut t0 = [tmin; WIDTH];
    let mut t1 = [tmax; WIDTH];
    let mut out = [false; WIDTH];
    for a in 0..3 {
        for k in 0..WIDTH {
            let (l, h) = (n.lo[a][k] as f64, n.hi[a][k] as f64);
            let ta = (l - org[a]) * inv[a];
            let tb = (h - org[a]) * inv[a];
            let nan = ta.is_nan() | tb.is_nan();
            out[k] |= nan & ((org[a] < l) | (org[a] > h));
            let near = if ta < tb { ta } else { tb };
            let far = if tb > ta { tb } else { ta };
            if !nan {
                t0[k] = if near > t0[k] { near } else { t0[k] };
                t1[k] = if far < t1[k] { far } else { t1[k] };
            }
        }
    }
    let mut mask = 0;
    for k in 0..WIDTH {
        mask |= ((!out[k] & (t0[k] <= t1[k]) & (n.child[k] != EMPTY_SLOT)) as u32) << k;
    }
    (t0, mask)
}

/// [`enter8`] in AVX2, four boxes per instruction: the same comparisons and selections
/// (`min_pd(a, b)` is `a < b ? a : b`, `max_pd(a, b)` is `a > b ? a : b`), so the same bits.
///
/// Not a `target_feature` function (which would not inline): it is only called from
/// [`visit_avx2`], into which it inlines, as the f32 kernels' `Isa` tests do.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn enter8_avx2(
    n: &Node8,
    org: &[f64; 3],
    inv: &[f64; 3],
    parallel: bool,
    tmin: f64,
    tmax: f64,
) -> ([f64; WIDTH], u32) {
    use std::arch::x86_64::*;
    let mut entries = [0f64; WIDTH];
    let mut mask = 0u32;
    for half in 0..2 {
        let at = 4 * half;
        let mut t0 = _mm256_set1_pd(tmin);
        let mut t1 = _mm256_set1_pd(tmax);
        let mut out = _mm256_setzero_pd();
        for a in 0..3 {
            let l = _mm256_cvtps_pd(_mm_loadu_ps(n.lo[a][at..].as_ptr()));
            let h = _mm256_cvtps_pd(_mm_loadu_ps(n.hi[a][at..].as_ptr()));
            let o = _mm256_set1_pd(org[a]);
            let i = _mm256_set1_pd(inv[a]);
            let ta = _mm256_mul_pd(_mm256_sub_pd(l, o), i);
            let tb = _mm256_mul_pd(_mm256_sub_pd(h, o), i);
            let near = _mm256_min_pd(ta, tb);
            let far = _mm256_max_pd(tb, ta);
            if !parallel {
                // No 0 x infinity: the general case's selections would keep these.
                t0 = _mm256_max_pd(near, t0);
                t1 = _mm256_min_pd(far, t1);
                continue;
            }
            let nan = _mm256_cmp_pd::<_CMP_UNORD_Q>(ta, tb);
            let outside = _mm256_or_pd(
                _mm256_cmp_pd::<_CMP_LT_OQ>(o, l),
                _mm256_cmp_pd::<_CMP_GT_OQ>(o, h),
            );
            out = _mm256_or_pd(out, _mm256_and_pd(nan, outside));
            t0 = _mm256_blendv_pd(_mm256_max_pd(near, t0), t0, nan);
            t1 = _mm256_blendv_pd(_mm256_min_pd(far, t1), t1, nan);
        }
        let enter = _mm256_andnot_pd(out, _mm256_cmp_pd::<_CMP_LE_OQ>(t0, t1));
        mask |= (_mm256_movemask_pd(enter) as u32) << at;
        _mm256_storeu_pd(entries[at..].as_mut_ptr(), t0);
    }
    for k in 0..WIDTH {
        if n.child[k] == EMPTY_SLOT {
            mask &= !(1 << k);
        }
    }
    (entries, mask)
}

/// A block's f64 hits: lanes hit within the interval, lanes the scalar test must decide,
/// and the distances and barycentrics of the hits.
struct Hits64 {
    hit: u32,
    scalar: u32,
    t: [f64; 4],
    b1: [f32; 4],
    b2: [f32; 4],
}

impl Hits64 {
    fn scalar(lanes: u32) -> Hits64 {
        Hits64 {
            hit: 0,
            scalar: lanes,
            t: [0.0; 4],
            b1: [0.0; 4],
            b2: [0.0; 4],
        }
    }
}

/// `triangle::intersect_sheared_f64` on a block's four triangles at once, operation for
/// operation (no fused multiply-add), so a lane it decides gets the scalar test's bits;
/// a lane with an edge function of exactly zero goes to the scalar test, which applies the
/// ownership rule.
///
/// Not a `target_feature` function (which would not inline): it is only called from the
/// AVX2 loop ([`visit_avx2`]), into which it inlines.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn block_avx2(b: &TriBlock4, r: &Sheared64, tmin: f64, tmax: f64) -> Hits64 {
    use std::arch::x86_64::*;
    let ([kx, ky, kz], s) = r.axes();
    let (sx, sy, sz) = (
        _mm256_set1_pd(s[0]),
        _mm256_set1_pd(s[1]),
        _mm256_set1_pd(s[2]),
    );
    let org = r.org;
    // Macros, not closures: a closure is compiled without the loop's target features, so
    // its intrinsics would be calls.
    macro_rules! rel {
        ($v:expr, $a:expr) => {
            _mm256_sub_pd(
                _mm256_cvtps_pd(_mm_loadu_ps(b.v[$v][$a].as_ptr())),
                _mm256_set1_pd(org[$a]),
            )
        };
    }
    macro_rules! sheared {
        ($v:expr) => {{
            let (px, py, pz) = (rel!($v, kx), rel!($v, ky), rel!($v, kz));
            (
                _mm256_sub_pd(px, _mm256_mul_pd(sx, pz)),
                _mm256_sub_pd(py, _mm256_mul_pd(sy, pz)),
                pz,
            )
        }};
    }
    macro_rules! any {
        ($x:expr, $y:expr, $z:expr) => {
            _mm256_or_pd(_mm256_or_pd($x, $y), $z)
        };
    }
    let (ax, ay, az) = sheared!(0);
    let (bx, by, bz) = sheared!(1);
    let (cx, cy, cz) = sheared!(2);
    let u = _mm256_sub_pd(_mm256_mul_pd(cx, by), _mm256_mul_pd(cy, bx));
    let v = _mm256_sub_pd(_mm256_mul_pd(ax, cy), _mm256_mul_pd(ay, cx));
    let w = _mm256_sub_pd(_mm256_mul_pd(bx, ay), _mm256_mul_pd(by, ax));
    let zero = _mm256_setzero_pd();
    let neg = any!(
        _mm256_cmp_pd::<_CMP_LT_OQ>(u, zero),
        _mm256_cmp_pd::<_CMP_LT_OQ>(v, zero),
        _mm256_cmp_pd::<_CMP_LT_OQ>(w, zero)
    );
    let pos = any!(
        _mm256_cmp_pd::<_CMP_GT_OQ>(u, zero),
        _mm256_cmp_pd::<_CMP_GT_OQ>(v, zero),
        _mm256_cmp_pd::<_CMP_GT_OQ>(w, zero)
    );
    let on_edge = any!(
        _mm256_cmp_pd::<_CMP_EQ_OQ>(u, zero),
        _mm256_cmp_pd::<_CMP_EQ_OQ>(v, zero),
        _mm256_cmp_pd::<_CMP_EQ_OQ>(w, zero)
    );
    let det = _mm256_add_pd(_mm256_add_pd(u, v), w);
    let finite = _mm256_cmp_pd::<_CMP_LT_OQ>(
        _mm256_andnot_pd(_mm256_set1_pd(-0.0), det),
        _mm256_set1_pd(f64::INFINITY),
    );
    let inside = _mm256_and_pd(
        _mm256_andnot_pd(_mm256_and_pd(neg, pos), finite),
        _mm256_cmp_pd::<_CMP_NEQ_OQ>(det, zero),
    );
    let t = _mm256_div_pd(
        _mm256_add_pd(
            _mm256_add_pd(
                _mm256_mul_pd(_mm256_mul_pd(u, sz), az),
                _mm256_mul_pd(_mm256_mul_pd(v, sz), bz),
            ),
            _mm256_mul_pd(_mm256_mul_pd(w, sz), cz),
        ),
        det,
    );
    let in_range = _mm256_and_pd(
        _mm256_cmp_pd::<_CMP_GE_OQ>(t, _mm256_set1_pd(tmin)),
        _mm256_cmp_pd::<_CMP_LE_OQ>(t, _mm256_set1_pd(tmax)),
    );
    let scalar = _mm256_movemask_pd(_mm256_and_pd(on_edge, inside)) as u32;
    let hit = _mm256_movemask_pd(_mm256_and_pd(inside, in_range)) as u32 & !scalar;
    let mut out = Hits64::scalar(scalar);
    out.hit = hit;
    _mm256_storeu_pd(out.t.as_mut_ptr(), t);
    // Rounded to nearest, as `as f32` rounds.
    _mm_storeu_ps(out.b1.as_mut_ptr(), _mm256_cvtpd_ps(_mm256_div_pd(v, det)));
    _mm_storeu_ps(out.b2.as_mut_ptr(), _mm256_cvtpd_ps(_mm256_div_pd(w, det)));
    out
}

/// An entry of the stack: a node (count 0) or a leaf's blocks, with its entry distance.
type Entry = (u32, u32, f64);

/// What the f64 loop does with each block it reaches, given the interval's end so far
/// (which it may narrow): whether to stop. A trait rather than a closure so that the
/// candidates' test inlines into the loop compiled for AVX2 (`AVX`).
pub(crate) trait Blocks {
    fn block<const AVX: bool>(&mut self, b: &TriBlock4, tmax: &mut f64) -> bool;
}

/// A caller's closure, as [`TriBvh::visit_f64`] takes it.
struct Visit<F>(F);

impl<F: FnMut(&TriBlock4, &mut f64) -> bool> Blocks for Visit<F> {
    #[inline(always)]
    fn block<const AVX: bool>(&mut self, b: &TriBlock4, tmax: &mut f64) -> bool {
        (self.0)(b, tmax)
    }
}

/// The f64 watertight test of each block's triangles, each hit handed to `c`
/// ([`TriBvh::traverse_f64`]).
pub(crate) struct Decide<'c, C> {
    pub sheared: Sheared64,
    pub tmin: f64,
    /// The primitive of the closest hit so far (see `kernel::ties_lose`).
    pub best: u32,
    pub c: &'c mut C,
}

impl<C: Candidates> Blocks for Decide<'_, C> {
    #[inline(always)]
    fn block<const AVX: bool>(&mut self, b: &TriBlock4, tmax: &mut f64) -> bool {
        // The block's four tests at once where AVX2 allows; lanes with an edge function of
        // zero go to the scalar test (the ownership rule), as do all without AVX2.
        let live = b.prim.iter().take_while(|&&p| p != EMPTY_LANE).count() as u32;
        let live = (1u32 << live) - 1;
        #[cfg(target_arch = "x86_64")]
        let h = if AVX {
            // SAFETY: `AVX` only inside `visit_avx2`, which the CPU's AVX2 let run.
            unsafe { block_avx2(b, &self.sheared, self.tmin, *tmax) }
        } else {
            Hits64::scalar(live)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let h = Hits64::scalar(live);
        let mut lanes = (h.hit | h.scalar) & live;
        while lanes != 0 {
            let k = lanes.trailing_zeros() as usize;
            lanes &= lanes - 1;
            let h = if h.scalar >> k & 1 != 0 {
                // Read in place (an array `map` here was a call per triangle).
                let mut tri = [[0f64; 3]; 3];
                for (v, p) in tri.iter_mut().enumerate() {
                    for (a, x) in p.iter_mut().enumerate() {
                        *x = b.v[v][a][k] as f64;
                    }
                }
                match intersect_sheared_f64(&self.sheared, tri, self.tmin, *tmax) {
                    Some(h) => h,
                    None => continue,
                }
            } else {
                // Decided against the block's starting tmax: an earlier lane may have
                // narrowed it.
                if h.t[k] > *tmax {
                    continue;
                }
                TriangleHit {
                    t: h.t[k],
                    b1: h.b1[k],
                    b2: h.b2[k],
                }
            };
            if crate::kernel::ties_lose(h.t == *tmax, b.prim[k], self.best) {
                continue;
            }
            match self.c.hit(b.prim[k], &h) {
                Verdict::Ignore => {}
                Verdict::Accept => {
                    *tmax = h.t;
                    self.best = b.prim[k];
                }
                Verdict::AcceptStop | Verdict::Stop => return true,
            }
        }
        false
    }
}

impl TriBvh {
    /// Visits the blocks of the leaves whose boxes `ray` enters within its interval, nearest
    /// box first (of boxes entered at the same distance, the later slot first). `block`
    /// gets the interval's end so far and may narrow it; it returns whether to stop (then
    /// so does this, returning true).
    pub fn visit_f64(
        &self,
        ray: &Ray64,
        tmax: &mut f64,
        block: impl FnMut(&TriBlock4, &mut f64) -> bool,
    ) -> bool {
        self.visit_with(ray, tmax, &mut Visit(block))
    }

    /// [`TriBvh::visit_f64`] for any [`Blocks`].
    fn visit_with<B: Blocks>(&self, ray: &Ray64, tmax: &mut f64, blocks: &mut B) -> bool {
        let bad = |x: f64| x.is_nan();
        if self.nodes.is_empty()
            || ray.org.iter().chain(&ray.dir).any(|&x| bad(x))
            || bad(ray.tmin)
            || bad(*tmax)
        {
            return false;
        }
        #[cfg(target_arch = "x86_64")]
        if Kernel::Avx2.is_available() {
            // SAFETY: the CPU has AVX2 and FMA.
            return unsafe { visit_avx2(self, ray, tmax, blocks) };
        }
        visit_in::<false, _>(self, ray, tmax, blocks)
    }

    /// Traverses with an f64 ray, reporting each hit within its narrowing interval to `c`
    /// in the order [`TriBvh::visit_f64`] meets the blocks, lane by lane. Returns whether
    /// `c` stopped it.
    pub fn traverse_f64<C: Candidates>(&self, ray: &Ray64, c: &mut C) -> bool {
        let Some(sheared) = Sheared64::new(ray.org, ray.dir) else {
            return false;
        };
        let mut tmax = ray.tmax;
        let mut decide = Decide {
            sheared,
            tmin: ray.tmin,
            best: u32::MAX,
            c,
        };
        self.visit_with(ray, &mut tmax, &mut decide)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn visit_avx2<B: Blocks>(bvh: &TriBvh, ray: &Ray64, tmax: &mut f64, blocks: &mut B) -> bool {
    visit_in::<true, B>(bvh, ray, tmax, blocks)
}

/// The loop of [`TriBvh::visit_f64`], on the machine stack unless the tree is very deep.
#[inline(always)]
fn visit_in<const AVX: bool, B: Blocks>(
    bvh: &TriBvh,
    ray: &Ray64,
    tmax: &mut f64,
    block: &mut B,
) -> bool {
    const FIXED: usize = 192;
    let need = WIDTH * bvh.depth as usize + 1;
    if need <= FIXED {
        let mut fixed = [const { MaybeUninit::<Entry>::uninit() }; FIXED];
        walk::<AVX, B>(bvh, ray, tmax, block, &mut fixed)
    } else {
        walk::<AVX, B>(
            bvh,
            ray,
            tmax,
            block,
            &mut vec![MaybeUninit::uninit(); need],
        )
    }
}

#[inline(always)]
fn walk<const AVX: bool, B: Blocks>(
    bvh: &TriBvh,
    ray: &Ray64,
    tmax: &mut f64,
    block: &mut B,
    stack: &mut [MaybeUninit<Entry>],
) -> bool {
    let inv = [1.0 / ray.dir[0], 1.0 / ray.dir[1], 1.0 / ray.dir[2]];
    // 0 x infinity needs an infinite reciprocal: without one the slab test skips its check.
    let parallel = inv.iter().any(|x| !x.is_finite());
    // The node or leaf in hand, and the stack of the farther ones.
    let (mut child, mut count, mut entry) = (0u32, 0u32, ray.tmin);
    let mut len = 0;
    loop {
        if entry <= *tmax {
            if count > 0 {
                for b in &bvh.blocks[child as usize..(child + count) as usize] {
                    if block.block::<AVX>(b, tmax) {
                        return true;
                    }
                }
            } else {
                let n = &bvh.nodes[child as usize];
                #[cfg(target_arch = "x86_64")]
                let (entries, mut mask) = if AVX {
                    // SAFETY: `AVX` only inside `visit_avx2`, which the CPU's AVX2 let run.
                    unsafe { enter8_avx2(n, &ray.org, &inv, parallel, ray.tmin, *tmax) }
                } else {
                    enter8(n, &ray.org, &inv, ray.tmin, *tmax)
                };
                #[cfg(not(target_arch = "x86_64"))]
                let (entries, mut mask) = enter8(n, &ray.org, &inv, ray.tmin, *tmax);
                if mask.count_ones() == 1 {
                    let k = mask.trailing_zeros() as usize;
                    (child, count, entry) = (n.child[k], n.count[k], entries[k]);
                    continue;
                }
                // Far first on the stack, so that the nearest is popped next: an insertion
                // sort by entry, the later slot first among equals.
                let base = len;
                while mask != 0 {
                    let k = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let e = entries[k];
                    let mut j = len;
                    // SAFETY: the stack holds `WIDTH * depth + 1` entries, more than a
                    // walk ever has (`WIDTH - 1` per level and the root's children), and
                    // entries from `base` to `len` were written by this loop.
                    unsafe {
                        while j > base && stack.get_unchecked(j - 1).assume_init_ref().2 < e {
                            *stack.get_unchecked_mut(j) = *stack.get_unchecked(j - 1);
                            j -= 1;
                        }
                        stack
                            .get_unchecked_mut(j)
                            .write((n.child[k], n.count[k], e));
                    }
                    len += 1;
                }
            }
        }
        if len == 0 {
            return false;
        }
        len -= 1;
        // SAFETY: entries below `len` were written.
        (child, count, entry) = unsafe { stack.get_unchecked(len).assume_init() };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 slab test against the portable one, bit for bit, on random nodes and rays
    /// (directions with zero components, origins on faces among them).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_slab_test_matches_the_portable_one_bit_for_bit() {
        if !Kernel::Avx2.is_available() {
            return;
        }
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            ((seed >> 40) as f32 / (1u64 << 24) as f32) * 8.0 - 4.0
        };
        for i in 0..20_000 {
            let mut n = Node8 {
                lo: [[0.0; WIDTH]; 3],
                hi: [[0.0; WIDTH]; 3],
                child: [0; WIDTH],
                count: [0; WIDTH],
            };
            for k in 0..WIDTH {
                for a in 0..3 {
                    let (x, y) = (rnd(), rnd());
                    (n.lo[a][k], n.hi[a][k]) = (x.min(y), x.max(y));
                }
                n.child[k] = if k == i % 9 { EMPTY_SLOT } else { k as u32 };
            }
            let mut org = [0, 1, 2].map(|_| rnd() as f64);
            let mut dir = [0, 1, 2].map(|_| rnd() as f64);
            if i % 3 == 0 {
                dir[i % 2] = if i % 4 == 0 { 0.0 } else { -0.0 };
                org[i % 2] = n.lo[i % 2][i % WIDTH] as f64;
            }
            let inv = dir.map(|d| 1.0 / d);
            let parallel = inv.iter().any(|x| !x.is_finite());
            let (tmin, tmax) = (0.0, [f64::INFINITY, 2.0][i % 2]);
            let (e, m) = enter8(&n, &org, &inv, tmin, tmax);
            // SAFETY: the CPU has AVX2.
            let (ea, ma) = unsafe { enter8_avx2(&n, &org, &inv, parallel, tmin, tmax) };
            assert_eq!(m, ma, "{org:?} {dir:?}");
            for k in (0..WIDTH).filter(|k| m >> k & 1 != 0) {
                assert_eq!(e[k].to_bits(), ea[k].to_bits(), "{org:?} {dir:?} slot {k}");
            }
        }
    }
}
