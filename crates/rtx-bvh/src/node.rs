//! The wide nodes of every traversal (4 children for box structures, 8 for triangle BVHs):
//! child boxes in SoA form, the conservative slab tests over them, and the collapse of
//! obvhs's binary BVH into these nodes.

use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;

/// A node of a `W`-wide BVH: its children's boxes in SoA form (one array of `W` per axis
/// and side, so one pass tests them all), and for each child either a node index (`count`
/// 0) or a leaf's range. Empty slots have inverted infinite boxes, which no finite ray
/// enters, and the child `EMPTY_SLOT`, which traversal never follows whatever the slab test
/// says (a NaN or infinite ray).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
pub struct Node<const W: usize> {
    pub lo: [[f32; W]; 3],
    pub hi: [[f32; W]; 3],
    pub child: [u32; W],
    pub count: [u32; W],
}

/// The node of box structures (SSE-wide).
pub type Node4 = Node<4>;
/// The node of triangle BVHs (AVX-wide).
pub type Node8 = Node<8>;

/// The child of an empty slot of a [`Node`].
pub const EMPTY_SLOT: u32 = u32::MAX;

impl<const W: usize> Node<W> {
    pub const EMPTY: Node<W> = Node {
        lo: [[f32::INFINITY; W]; 3],
        hi: [[f32::NEG_INFINITY; W]; 3],
        child: [EMPTY_SLOT; W],
        count: [0; W],
    };
    pub fn set(&mut self, slot: usize, b: &Aabb, child: u32, count: u32) {
        for a in 0..3 {
            self.lo[a][slot] = b.min[a];
            self.hi[a][slot] = b.max[a];
        }
        self.child[slot] = child;
        self.count[slot] = count;
    }
}

/// Collapses a BVH2 (node boxes already grown) into `W`-wide nodes: each node takes its two
/// children and then repeatedly opens the inner child with the largest surface until it has
/// `W`. Node 0 is the root; children come after their parents.
pub fn collapse<const W: usize>(b: &Bvh2) -> Vec<Node<W>> {
    let mut out = Vec::with_capacity(b.nodes.len() / 2 + 1);
    if b.nodes.is_empty() {
        return out;
    }
    let root = &b.nodes[0];
    if root.is_leaf() {
        let mut n = Node::EMPTY;
        n.set(0, root.aabb(), root.first_index, root.prim_count);
        out.push(n);
        return out;
    }
    make_node(b, 0, &mut out);
    out
}

fn make_node<const W: usize>(b: &Bvh2, n: usize, out: &mut Vec<Node<W>>) -> u32 {
    let at = out.len();
    out.push(Node::EMPTY);
    let first = b.nodes[n].first_index as usize;
    let mut kids = vec![first, first + 1];
    while kids.len() < W {
        let open = kids
            .iter()
            .enumerate()
            .filter(|(_, &k)| !b.nodes[k].is_leaf())
            .max_by(|x, y| {
                let (ax, ay) = (
                    b.nodes[*x.1].aabb().half_area(),
                    b.nodes[*y.1].aabb().half_area(),
                );
                ax.total_cmp(&ay)
            })
            .map(|(i, _)| i);
        let Some(i) = open else { break };
        let k = kids.remove(i);
        let f = b.nodes[k].first_index as usize;
        kids.push(f);
        kids.push(f + 1);
    }
    for (slot, &k) in kids.iter().enumerate() {
        let node = &b.nodes[k];
        let (child, count) = if node.is_leaf() {
            (node.first_index, node.prim_count)
        } else {
            (make_node(b, k, out), 0)
        };
        out[at].set(slot, node.aabb(), child, count);
    }
    at as u32
}

/// The relative error bound of three f32 roundings (Pharr, Jakob and Humphreys' gamma(3),
/// 3u / (1 - 3u) for the unit roundoff u = 2^-24): the subtraction, the multiplication and
/// the reciprocal of the direction. A test checks the literal against the formula.
pub const GAMMA3: f32 = 1.788_139_6e-7;

/// The four-box slab test of an f32 ray, conservative by Ize's argument ("Robust BVH Ray
/// Traversal", JCGT 2013): each exit distance is grown by 1 + 2 gamma(3), so rounding can
/// only let a ray into a box it misses, never keep it out of one it enters. NaN (the ray in
/// a slab's plane, parallel to it) leaves the distances as they are, which counts the ray
/// inside that slab; `f32::max`/`min` ignore NaN. Returns each slot's entry distance, and a
/// bit mask of the slots entered within [tmin, tmax].
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub fn enter4(
    n: &Node4,
    org: &[f32; 3],
    inv: &[f32; 3],
    neg: &[bool; 3],
    tmin: f32,
    tmax: f32,
) -> ([f32; 4], u32) {
    // SSE is part of x86-64, so this needs no run-time detection. `maxps`/`minps` return
    // their second operand when the first is NaN, which ignores a NaN distance as
    // `f32::max`/`min` do in the portable version below.
    use std::arch::x86_64::*;
    // SAFETY: SSE is always present on x86-64; the loads read the node's 16-byte-aligned
    // arrays of four f32.
    unsafe {
        let mut entry = _mm_set1_ps(tmin);
        let mut exit = _mm_set1_ps(tmax);
        for a in 0..3 {
            let (near, far) = if neg[a] {
                (&n.hi[a], &n.lo[a])
            } else {
                (&n.lo[a], &n.hi[a])
            };
            let o = _mm_set1_ps(org[a]);
            let iv = _mm_set1_ps(inv[a]);
            let t0 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(near.as_ptr()), o), iv);
            let t1 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(far.as_ptr()), o), iv);
            entry = _mm_max_ps(t0, entry);
            exit = _mm_min_ps(t1, exit);
        }
        let grown = _mm_mul_ps(exit, _mm_set1_ps(1.0 + 2.0 * GAMMA3));
        let mask = _mm_movemask_ps(_mm_cmple_ps(entry, grown)) as u32;
        let mut e = [0f32; 4];
        _mm_storeu_ps(e.as_mut_ptr(), entry);
        (e, mask)
    }
}

/// [`enter4`] without intrinsics: the version for other targets, and on x86-64 the oracle
/// that the SSE version is tested against bit for bit.
#[cfg(not(target_arch = "x86_64"))]
pub use enter4_portable as enter4;

#[inline(always)]
pub fn enter4_portable(
    n: &Node4,
    org: &[f32; 3],
    inv: &[f32; 3],
    neg: &[bool; 3],
    tmin: f32,
    tmax: f32,
) -> ([f32; 4], u32) {
    enter_portable(n, org, inv, neg, tmin, tmax)
}

/// The slab test of any width without intrinsics (see [`enter4`]).
#[inline(always)]
pub fn enter_portable<const W: usize>(
    n: &Node<W>,
    org: &[f32; 3],
    inv: &[f32; 3],
    neg: &[bool; 3],
    tmin: f32,
    tmax: f32,
) -> ([f32; W], u32) {
    let mut entry = [tmin; W];
    let mut exit = [tmax; W];
    for a in 0..3 {
        let (near, far) = if neg[a] {
            (&n.hi[a], &n.lo[a])
        } else {
            (&n.lo[a], &n.hi[a])
        };
        for k in 0..W {
            let t0 = (near[k] - org[a]) * inv[a];
            let t1 = (far[k] - org[a]) * inv[a];
            entry[k] = t0.max(entry[k]);
            exit[k] = t1.min(exit[k]);
        }
    }
    let mut mask = 0;
    for k in 0..W {
        if entry[k] <= exit[k] * (1.0 + 2.0 * GAMMA3) {
            mask |= 1 << k;
        }
    }
    (entry, mask)
}

/// A box grown so that rounding in the geometry and the ray can never cull a primitive the
/// triangle test hits. The triangle test's rounding is relative to the vertices' distance
/// from the ray's origin, not to their distance from the world's origin (a ray near a
/// scene far from the origin subtracts coordinates exactly), so the pad is a few f32 ulps
/// of the box's distance from `about`, the centre of the structure it belongs to: the
/// same pad for the same scene wherever it lies (a scene 10^6 from the origin padded by
/// 4e-7 of its coordinates would pad each box by 0.4). Rays from within the structure's own
/// extent of its centre are covered, as before. Each side is rounded outward, by at least
/// one ulp where the pad is smaller than that. Node boxes are stored grown, which keeps the
/// slab test itself plain.
pub fn pad_box(b: &Aabb, about: glam::Vec3A) -> Aabb {
    let mut out = *b;
    for a in 0..3 {
        let (l, h, c) = (b.min[a] as f64, b.max[a] as f64, about[a] as f64);
        let reach = (l - c).abs().max((h - c).abs());
        if !reach.is_finite() {
            continue;
        }
        let pad = reach * 4e-7;
        out.min[a] = round_down(l - pad);
        out.max[a] = round_up(h + pad);
    }
    out
}

/// `x` as the largest f32 not above it.
fn round_down(x: f64) -> f32 {
    let f = x as f32;
    if f as f64 > x {
        f.next_down()
    } else {
        f
    }
}

/// `x` as the smallest f32 not below it.
fn round_up(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x {
        f.next_up()
    } else {
        f
    }
}

/// The centre that [`pad_box`] pads the boxes of a structure about: its root box's.
pub fn pad_centre(root: &Aabb) -> glam::Vec3A {
    let c = (root.min + root.max) * 0.5;
    if c.is_finite() {
        c
    } else {
        glam::Vec3A::ZERO
    }
}

/// Grows every node box of `bvh` by [`pad_box`], about its root's centre.
pub fn pad_nodes(bvh: &mut Bvh2) {
    let Some(root) = bvh.nodes.first() else {
        return;
    };
    let about = pad_centre(root.aabb());
    for n in bvh.nodes.iter_mut() {
        let b = pad_box(n.aabb(), about);
        n.set_aabb(b);
    }
}

/// The slab test in f64 against f32 boxes (grown by `pad_box`): what f64 rays are culled by.
pub struct Slab {
    org: [f64; 3],
    inv: [f64; 3],
}

impl Slab {
    pub fn new(org: [f64; 3], dir: [f64; 3]) -> Slab {
        Slab {
            org,
            inv: dir.map(|d| 1.0 / d),
        }
    }

    pub fn enter_box(&self, b: &Aabb, tmin: f64, tmax: f64) -> Option<f64> {
        self.enter(b.min.into(), b.max.into(), tmin, tmax)
    }

    /// The distance at which the ray enters the box `[lo, hi]` within `[tmin, tmax]`.
    pub fn enter(&self, lo: [f32; 3], hi: [f32; 3], tmin: f64, tmax: f64) -> Option<f64> {
        let mut t0 = tmin;
        let mut t1 = tmax;
        for a in 0..3 {
            // The box is already grown (see `pad_box`).
            let (l, h) = (lo[a] as f64, hi[a] as f64);
            let ta = (l - self.org[a]) * self.inv[a];
            let tb = (h - self.org[a]) * self.inv[a];
            if ta.is_nan() || tb.is_nan() {
                // 0 * inf: the ray runs parallel to the slab from an origin on its face, or
                // along an infinite direction from an infinite origin; inside it only if the
                // origin is.
                if self.org[a] < l || self.org[a] > h {
                    return None;
                }
                continue;
            }
            // Neither is NaN here: the near side is the smaller.
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
            if t0 > t1 {
                return None;
            }
        }
        Some(t0)
    }

    /// [`Slab::enter`] for slot `k` of a node.
    pub fn enter_slot<const W: usize>(
        &self,
        n: &Node<W>,
        k: usize,
        tmin: f64,
        tmax: f64,
    ) -> Option<f64> {
        let lo = [n.lo[0][k], n.lo[1][k], n.lo[2][k]];
        let hi = [n.hi[0][k], n.hi[1][k], n.hi[2][k]];
        self.enter(lo, hi, tmin, tmax)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bx(lo: [f32; 3], hi: [f32; 3]) -> Aabb {
        Aabb::new(lo.into(), hi.into())
    }

    #[test]
    fn the_sse_slab_test_matches_the_portable_one_bit_for_bit() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut f = move |scale: f32| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            ((seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        };
        let specials = [0.0, -0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN];
        for i in 0..20_000 {
            let mut n = Node4::EMPTY;
            for slot in 0..(i % 4 + 1) {
                let lo = [f(10.0), f(10.0), f(10.0)];
                let size = [f(3.0).abs(), f(3.0).abs(), f(3.0).abs()];
                let b = bx(lo, [0, 1, 2].map(|a| lo[a] + size[a]));
                n.set(slot, &b, slot as u32, 0);
            }
            let org = [f(20.0), f(20.0), f(20.0)];
            let mut dir = [f(1.0), f(1.0), f(1.0)];
            if i % 7 == 0 {
                dir[i % 3] = specials[i / 7 % specials.len()];
            }
            let inv = dir.map(|d| 1.0 / d);
            let neg = inv.map(|x| x.is_sign_negative());
            let (tmin, tmax) = (f(1.0).abs(), [f(50.0).abs(), f32::INFINITY][i % 2]);
            let (e0, m0) = enter4(&n, &org, &inv, &neg, tmin, tmax);
            let (e1, m1) = enter4_portable(&n, &org, &inv, &neg, tmin, tmax);
            assert_eq!(m0, m1, "{i}: mask");
            for k in 0..4 {
                assert_eq!(e0[k].to_bits(), e1[k].to_bits(), "{i}: slot {k} entry");
            }
        }
        // Rays through a slot's corner from far away, where entry and grown exit are within
        // a few ulps: the two must round alike at the boundary too.
        for i in 0..4000 {
            let mut n = Node4::EMPTY;
            let b = bx([0.25, 0.5, 1.0], [1.75, 1.5, 3.0]);
            n.set(i % 4, &b, 0, 1);
            let corner = [
                if i & 4 == 0 { b.min.x } else { b.max.x },
                if i & 8 == 0 { b.min.y } else { b.max.y },
                if i & 16 == 0 { b.min.z } else { b.max.z },
            ];
            let org = [
                f(1000.0).round(),
                f(1000.0).round(),
                -1000.0 - f(1000.0).abs().round(),
            ];
            let dir: [f32; 3] = [0, 1, 2].map(|a| corner[a] - org[a]);
            let inv = dir.map(|d| 1.0 / d);
            let neg = inv.map(|x| x.is_sign_negative());
            let (_, m0) = enter4(&n, &org, &inv, &neg, 0.0, f32::INFINITY);
            let (e1, m1) = enter4_portable(&n, &org, &inv, &neg, 0.0, 1.0);
            let (e2, m2) = enter4(&n, &org, &inv, &neg, 0.0, 1.0);
            assert_eq!(
                (m1, e1[i % 4].to_bits()),
                (m2, e2[i % 4].to_bits()),
                "{i}: at t = 1"
            );
            assert_eq!(m0 & (1 << (i % 4)), 1 << (i % 4), "{i}: entered");
        }
        // Some rays enter and some do not: the comparison is not of two constant answers.
        let mut n = Node4::EMPTY;
        n.set(0, &bx([0.0; 3], [1.0; 3]), 0, 1);
        n.set(2, &bx([0.0, 5.0, 0.0], [1.0, 6.0, 1.0]), 1, 1);
        let org = [-1.0, 0.5, 0.5];
        let inv = [1.0, f32::INFINITY, f32::INFINITY];
        let (e, m) = enter4_portable(&n, &org, &inv, &[false; 3], 0.0, 100.0);
        assert_eq!((m, e[0]), (0b0001, 1.0));
    }

    #[test]
    fn gamma3_is_the_textbook_bound() {
        let u = f32::EPSILON * 0.5;
        assert_eq!(GAMMA3, 3.0 * u / (1.0 - 3.0 * u));
    }
}
