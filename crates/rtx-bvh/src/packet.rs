//! Packets of eight coherent rays through a [`TriBvh`].
//!
//! A packet whose rays share the signs of their directions and the shear axes of the
//! triangle test (the same octant and dominant axis: primary rays of a tile, mostly) walks
//! the tree once for all of them:
//!
//! - an inner node's eight boxes are tested against the packet's interval bounds (the
//!   smallest and largest origin and reciprocal direction per axis), one test for the whole
//!   packet, which enters every box that any ray's own slab test would enter (rounding is
//!   monotone, so the bounds computed with the same operations bound each ray's);
//! - a leaf's box is tested per ray, exactly as the single-ray kernels do, giving the
//!   packet's active mask for that leaf;
//! - each triangle of a leaf's blocks is tested against the active rays at once, lane for
//!   lane the scalar watertight test (the same operations in the same order, no fused
//!   multiply-add), its f64 edge functions and ownership rule included, handing only a
//!   lane whose determinant overflows to it.
//!
//! A leaf that fewer than four of the packet's rays enter is tested ray by ray with the
//! single-ray kernels' four-triangle test. Other packets, and packets with fewer than
//! [`MIN_COHERENT`] valid rays, run each ray through the single-ray kernel; an occlusion
//! packet whose active rays drop below it finishes them one by one. The three packet tests
//! are methods of the kernel's `Isa`: AVX intrinsics in the AVX2 and AVX-512 kernels
//! (`kernel/simd.rs`), the portable Rust over arrays of eight here elsewhere; the loop is
//! compiled whole for each [`Kernel`]'s target features.
//!
//! A packet's rays meet their candidates in another order than the single-ray kernel's;
//! with candidates decided by the candidate alone (no any hit program) and ties at equal
//! distance going to the lowest primitive in every kernel (`kernel::ties_lose`), each ray
//! ends with the same closest hit either way, bit for bit.

// Lane loops index several arrays at once: that is the form the compiler vectorises.
#![allow(clippy::needless_range_loop)]

#[cfg(target_arch = "x86_64")]
use crate::kernel::simd::{packet_avx2, packet_avx512, packet_sse41};
use crate::kernel::{
    grown, leaf as single_leaf, order_children, ties_lose, traverse_in, Isa, Kernel, Portable,
    Setup,
};
use crate::node::{Node8, GAMMA3};
use crate::triangle::{
    intersect_fast, intersect_sheared, owned, shear_axes, ShearedRay, TriangleHit, TriangleTest,
};
use crate::tris::{Candidates, Ray32, TriBlock4, TriBvh, Verdict, BLOCK, EMPTY_LANE, WIDTH};
use std::mem::MaybeUninit;

/// Rays per packet.
pub const PACKET: usize = 8;

/// The fewest valid (or, for occlusion, still active) rays that traverse as a packet.
pub const MIN_COHERENT: u32 = 3;

/// A leaf that fewer of the packet's rays enter is tested ray by ray, four triangles at a
/// time: the packet's test costs the same for one ray as for eight.
pub(crate) const FEW_RAYS: u32 = 4;

pub(crate) type Lanes = [f32; PACKET];

/// Decides the candidates of a packet traversal: a triangle that the ray of `lane` hits
/// within its current interval (see [`Candidates`]).
pub trait PacketCandidates {
    fn hit(&mut self, lane: usize, prim: u32, h: &TriangleHit) -> Verdict;
    /// Whether each ray's first accepted hit ends its traversal.
    fn any(&self) -> bool;
}

/// One ray of a packet, traversed alone.
pub(crate) struct OneLane<'c, C> {
    pub c: &'c mut C,
    pub lane: usize,
}

impl<C: PacketCandidates> Candidates for OneLane<'_, C> {
    #[inline(always)]
    fn hit(&mut self, prim: u32, h: &TriangleHit) -> Verdict {
        self.c.hit(self.lane, prim, h)
    }
    fn any(&self) -> bool {
        self.c.any()
    }
}

impl TriBvh {
    /// Traverses the rays of `rays` whose bit is set in `active` with kernel `k` (which must
    /// be available), as a packet when they are coherent, reporting each ray's hits to `c`
    /// with its lane. Returns the lanes whose traversal `c` stopped.
    pub fn traverse_packet<C: PacketCandidates>(
        &self,
        k: Kernel,
        rays: &[Ray32; PACKET],
        active: u32,
        c: &mut C,
    ) -> u32 {
        self.traverse_packet_with(k, TriangleTest::Watertight, rays, active, c)
    }

    /// [`TriBvh::traverse_packet`] with the triangle test `test`.
    pub fn traverse_packet_with<C: PacketCandidates>(
        &self,
        k: Kernel,
        test: TriangleTest,
        rays: &[Ray32; PACKET],
        active: u32,
        c: &mut C,
    ) -> u32 {
        if self.nodes.is_empty() {
            return 0;
        }
        assert!(k.is_available(), "kernel {} is not available", k.name());
        // The packet is set up inside each kernel's function, compiled for its instruction
        // set (the reciprocals of eight rays at once).
        #[cfg(target_arch = "x86_64")]
        use crate::kernel::simd::{Avx, Sse};
        use crate::kernel::Fast;
        use TriangleTest::{Fast as F, Watertight as W};
        match (k, test) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the kernel is available, so the CPU has the features each is compiled for.
            (Kernel::Sse41, W) => unsafe { packet_sse41::<Sse, C>(self, rays, active, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Sse41, F) => unsafe { packet_sse41::<Fast<Sse>, C>(self, rays, active, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2, W) => unsafe { packet_avx2::<Avx, C>(self, rays, active, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2, F) => unsafe { packet_avx2::<Fast<Avx>, C>(self, rays, active, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx512, W) => unsafe { packet_avx512::<Avx, C>(self, rays, active, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx512, F) => unsafe { packet_avx512::<Fast<Avx>, C>(self, rays, active, c) },
            (_, W) => packet_rays::<Portable, C>(self, rays, active, c),
            (_, F) => packet_rays::<Fast<Portable>, C>(self, rays, active, c),
        }
    }
}

/// [`TriBvh::traverse_packet`] in one instruction set: the packet loop when the rays are
/// coherent, else each ray alone through the single-ray loop.
#[inline(always)]
pub(crate) fn packet_rays<I: Isa, C: PacketCandidates>(
    bvh: &TriBvh,
    rays: &[Ray32; PACKET],
    active: u32,
    c: &mut C,
) -> u32 {
    if let Some(mut p) = Packet::new(rays, active) {
        return packet_in::<I, C>(bvh, &mut p, c);
    }
    let mut stopped = 0;
    for (lane, r) in rays.iter().enumerate() {
        if active >> lane & 1 == 0 {
            continue;
        }
        let Some(s) = Setup::new(r) else { continue };
        if traverse_in::<I, _>(bvh, &s, &mut OneLane { c, lane }) {
            stopped |= 1 << lane;
        }
    }
    stopped
}

/// A coherent packet in SoA form, with its interval bounds.
#[repr(C, align(32))]
pub(crate) struct Packet {
    pub org: [Lanes; 3],
    /// The directions as given (the fast triangle test's).
    pub dir: [Lanes; 3],
    pub inv: [Lanes; 3],
    /// The shear of the triangle test per ray (its axes are the packet's `k`).
    pub s: [Lanes; 3],
    pub tmin: Lanes,
    pub tmax: Lanes,
    /// Per ray, the primitive of its closest hit so far (`u32::MAX`: none yet).
    pub best: [u32; PACKET],
    pub active: u32,
    pub neg: [bool; 3],
    pub k: [usize; 3],
    pub org_lo: [f32; 3],
    pub org_hi: [f32; 3],
    pub inv_lo: [f32; 3],
    pub inv_hi: [f32; 3],
    pub tmin_lo: f32,
}

impl Packet {
    /// The packet of the valid rays of `active` (those `Setup::new` accepts), if at least
    /// [`MIN_COHERENT`] of them share their direction signs and shear axes and have finite
    /// reciprocal directions (so that the bounds have no NaN). Computed in SoA form with the
    /// operations of `Setup::new` and `ShearedRay::new`, so each lane holds the same bits.
    #[inline(always)]
    pub(crate) fn new(rays: &[Ray32; PACKET], active: u32) -> Option<Packet> {
        let mut valid = 0u32;
        let mut first = None;
        let (mut k, mut neg) = ([0usize; 3], [false; 3]);
        for (l, r) in rays.iter().enumerate() {
            if active >> l & 1 == 0
                || r.org.iter().any(|x| x.is_nan())
                || r.tmin.is_nan()
                || r.tmax.is_nan()
            {
                continue;
            }
            let Some(kl) = shear_axes(r.dir) else {
                continue;
            };
            let nl = r.dir.map(|d| d.is_sign_negative());
            match first {
                None => (first, k, neg) = (Some(l), kl, nl),
                Some(_) if kl != k || nl != neg => return None,
                Some(_) => {}
            }
            valid |= 1 << l;
        }
        let first = &rays[first?];
        if valid.count_ones() < MIN_COHERENT {
            return None;
        }
        let [kx, ky, kz] = k;
        let mut p = Packet {
            org: [[0.0; PACKET]; 3],
            dir: [[0.0; PACKET]; 3],
            inv: [[0.0; PACKET]; 3],
            s: [[0.0; PACKET]; 3],
            tmin: [0.0; PACKET],
            tmax: [0.0; PACKET],
            best: [u32::MAX; PACKET],
            active: valid,
            neg,
            k,
            org_lo: first.org,
            org_hi: first.org,
            inv_lo: [f32::INFINITY; 3],
            inv_hi: [f32::NEG_INFINITY; 3],
            tmin_lo: first.tmin,
        };
        // The directions in SoA form first, so that the divisions below run eight at a time.
        let mut d = [[0f32; PACKET]; 3];
        for l in 0..PACKET {
            // Invalid lanes repeat the first valid ray, so their arithmetic stays tame; the
            // active mask keeps them out of every decision.
            let r = if valid >> l & 1 != 0 { &rays[l] } else { first };
            for a in 0..3 {
                p.org[a][l] = r.org[a];
                d[a][l] = r.dir[a];
            }
            p.tmin[l] = r.tmin;
            p.tmax[l] = r.tmax;
        }
        for a in 0..3 {
            for l in 0..PACKET {
                p.inv[a][l] = 1.0 / d[a][l];
            }
        }
        p.dir = d;
        let (dx, dy, dz) = (d[kx], d[ky], d[kz]);
        for l in 0..PACKET {
            p.s[0][l] = dx[l] / dz[l];
            p.s[1][l] = dy[l] / dz[l];
            p.s[2][l] = 1.0 / dz[l];
        }
        for l in 0..PACKET {
            for a in 0..3 {
                p.org_lo[a] = min(p.org_lo[a], p.org[a][l]);
                p.org_hi[a] = max(p.org_hi[a], p.org[a][l]);
                p.inv_lo[a] = min(p.inv_lo[a], p.inv[a][l]);
                p.inv_hi[a] = max(p.inv_hi[a], p.inv[a][l]);
            }
            p.tmin_lo = min(p.tmin_lo, p.tmin[l]);
        }
        // Every lane is a valid ray or a copy of one: a NaN or infinite reciprocal anywhere
        // (a zero or NaN component) would make the bounds meaningless.
        if p.inv.iter().flatten().any(|x| !x.is_finite()) {
            return None;
        }
        Some(p)
    }

    /// Lane `l`'s single-ray setup (what `Setup::new` gives its ray), with the interval as
    /// the packet left it.
    #[inline(always)]
    fn setup(&self, l: usize) -> Setup {
        let org = [0, 1, 2].map(|a| self.org[a][l]);
        Setup {
            org,
            dir: [0, 1, 2].map(|a| self.dir[a][l]),
            inv: [0, 1, 2].map(|a| self.inv[a][l]),
            neg: self.neg,
            near: [0, 1, 2].map(|a| a + 3 * self.neg[a] as usize),
            far: [0, 1, 2].map(|a| a + 3 * !self.neg[a] as usize),
            tmin: self.tmin[l],
            tmax: self.tmax[l],
            shear: ShearedRay {
                org,
                k: self.k,
                s: [0, 1, 2].map(|a| self.s[a][l]),
            },
        }
    }

    /// The largest `tmax` of the active rays: no box beyond it can hold a hit.
    #[inline(always)]
    fn tmax_hi(&self) -> f32 {
        let mut m = f32::NEG_INFINITY;
        for l in 0..PACKET {
            if self.active >> l & 1 != 0 && self.tmax[l] > m {
                m = self.tmax[l];
            }
        }
        m
    }
}

/// `max` and `min` as the SIMD slab tests take them: a NaN first operand gives the second.
#[inline(always)]
fn max(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}
#[inline(always)]
fn min(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// The packet's test of a node's eight boxes: lower bounds of the distances where its rays
/// enter them, and the boxes some ray may enter before `tmax_hi`.
#[inline(always)]
pub(crate) fn frustum(n: &Node8, p: &Packet, tmax_hi: f32) -> ([f32; WIDTH], u32) {
    let mut entry = [p.tmin_lo; WIDTH];
    let mut exit = [tmax_hi; WIDTH];
    for a in 0..3 {
        let (lo, hi) = (p.inv_lo[a], p.inv_hi[a]);
        if p.neg[a] {
            // Reciprocals below zero: a distance falls as the origin's offset grows.
            for k in 0..WIDTH {
                let near = n.hi[a][k] - p.org_lo[a];
                let far = n.lo[a][k] - p.org_hi[a];
                entry[k] = max(min(near * lo, near * hi), entry[k]);
                exit[k] = min(max(far * lo, far * hi), exit[k]);
            }
        } else {
            for k in 0..WIDTH {
                let near = n.lo[a][k] - p.org_hi[a];
                let far = n.hi[a][k] - p.org_lo[a];
                entry[k] = max(min(near * lo, near * hi), entry[k]);
                exit[k] = min(max(far * lo, far * hi), exit[k]);
            }
        }
    }
    let mut mask = 0;
    for k in 0..WIDTH {
        mask |= ((entry[k] <= exit[k] * (1.0 + 2.0 * GAMMA3)) as u32) << k;
    }
    (entry, mask)
}

/// Each active ray's own slab test of slot `k` of `n` (the single-ray kernels' test).
#[inline(always)]
pub(crate) fn rays_entering(n: &Node8, k: usize, p: &Packet) -> u32 {
    let mut entry = p.tmin;
    let mut exit = p.tmax;
    for a in 0..3 {
        let (near, far) = if p.neg[a] {
            (n.hi[a][k], n.lo[a][k])
        } else {
            (n.lo[a][k], n.hi[a][k])
        };
        for l in 0..PACKET {
            entry[l] = max((near - p.org[a][l]) * p.inv[a][l], entry[l]);
            exit[l] = min((far - p.org[a][l]) * p.inv[a][l], exit[l]);
        }
    }
    let mut mask = 0;
    for l in 0..PACKET {
        mask |= ((entry[l] <= exit[l] * (1.0 + 2.0 * GAMMA3)) as u32) << l;
    }
    mask & p.active
}

/// Vertex `v` of lane `j` of block `b` relative to each ray's origin, sheared: (x - sx z,
/// y - sy z, sz z) in the packet's shear axes.
#[inline(always)]
fn sheared(b: &TriBlock4, v: usize, j: usize, p: &Packet) -> [Lanes; 3] {
    let [kx, ky, kz] = p.k;
    let (vx, vy, vz) = (b.v[v][kx][j], b.v[v][ky][j], b.v[v][kz][j]);
    let mut out = [[0f32; PACKET]; 3];
    for l in 0..PACKET {
        let px = vx - p.org[kx][l];
        let py = vy - p.org[ky][l];
        let pz = vz - p.org[kz][l];
        out[0][l] = px - p.s[0][l] * pz;
        out[1][l] = py - p.s[1][l] * pz;
        out[2][l] = p.s[2][l] * pz;
    }
    out
}

/// The watertight test of lane `j` of block `b` against every ray of the packet (the
/// operations of `triangle::intersect_sheared` lane for lane): the rays of `rays` it hits
/// within their intervals, the rays the scalar test must decide, and the distances and
/// barycentrics.
#[inline(always)]
pub(crate) fn rays_hitting(
    b: &TriBlock4,
    j: usize,
    p: &Packet,
    rays: u32,
) -> (u32, u32, [Lanes; 3]) {
    let (a, bb, c) = (
        sheared(b, 0, j, p),
        sheared(b, 1, j, p),
        sheared(b, 2, j, p),
    );
    let mut tb = [[0f32; PACKET]; 3];
    let (mut hit, mut special) = (0u32, 0u32);
    for l in 0..PACKET {
        let (ax, ay, bx, by, cx, cy) = (a[0][l], a[1][l], bb[0][l], bb[1][l], c[0][l], c[1][l]);
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            let e =
                |p: f32, q: f32, r: f32, s: f32| (p as f64 * q as f64 - r as f64 * s as f64) as f32;
            (u, v, w) = (e(cx, by, cy, bx), e(ax, cy, ay, cx), e(bx, ay, by, ax));
        }
        let any_neg = u < 0.0 || v < 0.0 || w < 0.0;
        let any_pos = u > 0.0 || v > 0.0 || w > 0.0;
        let det = u + v + w;
        let finite = det.abs() < f32::INFINITY;
        let t_scaled = u * a[2][l] + v * bb[2][l] + w * c[2][l];
        let inv = 1.0 / det;
        let t = t_scaled * inv;
        let inside = !(any_neg && any_pos) && det != 0.0;
        let on_edge = u == 0.0 || v == 0.0 || w == 0.0;
        let owned = !on_edge || owned([u, v, w], [[ax, ay], [bx, by], [cx, cy]], det > 0.0);
        let in_range = t >= p.tmin[l] && t <= p.tmax[l];
        special |= (!finite as u32) << l;
        hit |= ((finite && inside && owned && in_range) as u32) << l;
        tb[0][l] = t;
        tb[1][l] = v * inv;
        tb[2][l] = w * inv;
    }
    (hit & rays, special & rays, tb)
}

/// The fast test ([`crate::triangle::intersect_fast`]) of lane `j` of block `b` against each
/// ray of `rays`, as [`rays_hitting`] gives the watertight one (no ray is handed on).
#[inline(always)]
pub(crate) fn rays_hitting_fast(
    b: &TriBlock4,
    j: usize,
    p: &Packet,
    rays: u32,
) -> (u32, u32, [Lanes; 3]) {
    let t = b.triangle(j);
    let mut tb = [[0f32; PACKET]; 3];
    let mut hit = 0u32;
    for l in 0..PACKET {
        if rays >> l & 1 == 0 {
            continue;
        }
        let org = [0, 1, 2].map(|a| p.org[a][l]);
        let dir = [0, 1, 2].map(|a| p.dir[a][l]);
        if let Some(h) = intersect_fast(org, dir, [&t[0], &t[1], &t[2]], p.tmin[l], p.tmax[l]) {
            hit |= 1 << l;
            (tb[0][l], tb[1][l], tb[2][l]) = (h.t as f32, h.b1, h.b2);
        }
    }
    (hit, 0, tb)
}

/// An entry of the packet's stack: a node (count 0) or a leaf's blocks, the lower bound of
/// the packet's entry distance, and (for a leaf) the rays that enter its box.
type Entry = (u32, u32, f32, u32);

/// The packet loop, its stack on the machine stack unless the tree is very deep.
#[inline(always)]
pub(crate) fn packet_in<I: Isa, C: PacketCandidates>(
    bvh: &TriBvh,
    p: &mut Packet,
    c: &mut C,
) -> u32 {
    const FIXED: usize = 192;
    let need = (WIDTH - 1) * bvh.depth as usize + 1;
    if need <= FIXED {
        let mut fixed = [const { MaybeUninit::<Entry>::uninit() }; FIXED];
        walk_packet::<I, C>(bvh, p, c, &mut fixed)
    } else {
        let mut heap = vec![MaybeUninit::<Entry>::uninit(); need];
        walk_packet::<I, C>(bvh, p, c, &mut heap)
    }
}

#[inline(always)]
fn walk_packet<I: Isa, C: PacketCandidates>(
    bvh: &TriBvh,
    p: &mut Packet,
    c: &mut C,
    stack: &mut [MaybeUninit<Entry>],
) -> u32 {
    let any = c.any();
    let mut stopped = 0u32;
    let mut tmax_hi = p.tmax_hi();
    let mut len = 0;
    let (mut child, mut count, mut rays) = (0u32, 0u32, p.active);
    loop {
        if count == 0 {
            let n = &bvh.nodes[child as usize];
            let (entries, mask) = I::frustum(n, p, tmax_hi);
            // A leaf's rays are its own slab test's; an inner node's, the packet's.
            let mut rays_of = [0u32; WIDTH];
            let mut m = mask;
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                rays_of[k] = if n.count[k] == 0 {
                    p.active
                } else {
                    I::rays_entering(n, k, p)
                };
            }
            let push = |k: usize| {
                stack[len].write((n.child[k], n.count[k], entries[k], rays_of[k]));
                len += 1;
            };
            if let Some(k) = order_children(n, &entries, mask, any, |k| rays_of[k] != 0, push) {
                (child, count, rays) = (n.child[k], n.count[k], rays_of[k]);
                continue;
            }
        } else {
            for b in &bvh.blocks[child as usize..(child + count) as usize] {
                rays &= p.active;
                if rays == 0 {
                    break;
                }
                stopped |= if rays.count_ones() < FEW_RAYS {
                    leaf_per_ray::<I, C>(b, p, rays, c)
                } else {
                    leaf::<I, C>(b, p, rays, c)
                };
            }
            if p.active == 0 {
                return stopped;
            }
            if any && p.active.count_ones() < MIN_COHERENT {
                return stopped | finish_alone::<I, C>(bvh, p, c);
            }
            tmax_hi = p.tmax_hi();
        }
        let reach = grown(tmax_hi);
        loop {
            if len == 0 {
                return stopped;
            }
            len -= 1;
            // SAFETY: entries below `len` were written by the push above.
            let (ch, co, entry, r) = unsafe { stack[len].assume_init() };
            if entry <= reach && r & p.active != 0 {
                (child, count, rays) = (ch, co, r & p.active);
                break;
            }
        }
    }
}

/// Tests one block against the packet's rays in `rays` and hands each ray's hits to `c`,
/// triangle by triangle. Returns the rays whose traversal `c` stopped (they leave the
/// active mask).
#[inline(always)]
fn leaf<I: Isa, C: PacketCandidates>(b: &TriBlock4, p: &mut Packet, rays: u32, c: &mut C) -> u32 {
    let mut stopped = 0;
    for j in 0..BLOCK {
        let prim = b.prim[j];
        let live = rays & p.active;
        if prim == EMPTY_LANE || live == 0 {
            break;
        }
        let (hit, special, tb) = I::rays_hitting(b, j, p, live);
        let mut lanes = hit | special;
        while lanes != 0 {
            let l = lanes.trailing_zeros() as usize;
            lanes &= lanes - 1;
            let h = if special & (1 << l) != 0 {
                let shear = p.setup(l).shear;
                let t = b.triangle(j);
                match intersect_sheared(&shear, [&t[0], &t[1], &t[2]], p.tmin[l], p.tmax[l]) {
                    Some(x) => x,
                    None => continue,
                }
            } else {
                TriangleHit {
                    t: tb[0][l] as f64,
                    b1: tb[1][l],
                    b2: tb[2][l],
                }
            };
            if ties_lose(h.t as f32 == p.tmax[l], prim, p.best[l]) {
                continue;
            }
            match c.hit(l, prim, &h) {
                Verdict::Ignore => {}
                Verdict::Accept => {
                    p.tmax[l] = h.t as f32;
                    p.best[l] = prim;
                }
                Verdict::AcceptStop | Verdict::Stop => {
                    stopped |= 1 << l;
                    p.active &= !(1 << l);
                }
            }
        }
    }
    stopped
}

/// Tests one block against each ray of `rays` alone (the single-ray kernels' test of four
/// triangles at once), for a leaf that few of the packet's rays enter. Returns the rays
/// whose traversal `c` stopped.
#[inline(always)]
fn leaf_per_ray<I: Isa, C: PacketCandidates>(
    b: &TriBlock4,
    p: &mut Packet,
    mut rays: u32,
    c: &mut C,
) -> u32 {
    let mut stopped = 0;
    while rays != 0 {
        let l = rays.trailing_zeros() as usize;
        rays &= rays - 1;
        let s = p.setup(l);
        let mut one = OneLane { c, lane: l };
        if single_leaf::<I, _>(b, &s, &mut p.tmax[l], &mut p.best[l], &mut one) {
            stopped |= 1 << l;
            p.active &= !(1 << l);
        }
    }
    stopped
}

/// Finishes the packet's active rays one at a time from the root (an occlusion packet
/// with few rays left, whose rays have accepted nothing yet). Returns those `c` stopped.
#[inline(always)]
fn finish_alone<I: Isa, C: PacketCandidates>(bvh: &TriBvh, p: &mut Packet, c: &mut C) -> u32 {
    let mut stopped = 0;
    for lane in (0..PACKET).filter(|&l| p.active >> l & 1 != 0) {
        if traverse_in::<I, _>(bvh, &p.setup(lane), &mut OneLane { c, lane }) {
            stopped |= 1 << lane;
        }
    }
    p.active = 0;
    stopped
}
