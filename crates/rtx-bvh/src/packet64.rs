//! Packets of eight coherent f64 rays through a [`TriBvh`]: the f32 packets' scheme
//! (`packet.rs`) over the f64 kernel's tests (`kernel64.rs`).
//!
//! - An inner node's eight boxes are tested once for the whole packet, against interval
//!   bounds of its rays' origins and reciprocal directions: rounding is monotone, so the
//!   bounds, computed with the same operations, enter every box that a ray's own f64 slab
//!   test enters.
//! - A leaf's box is tested per ray with the f64 kernel's slab test, giving the rays that
//!   enter it; each triangle of its blocks is then tested against those rays at once, lane
//!   for lane `triangle::intersect_sheared_f64` (the same operations in the same order, no
//!   fused multiply-add); a ray with an edge function of exactly zero goes to that test for
//!   its ownership rule. A leaf that fewer than four of the packet's rays enter is tested
//!   ray by ray with the single-ray f64 kernel's four-triangle test.
//!
//! Each ray ends with the closest hit the single-ray f64 kernel gives it, bit for bit, when
//! its candidates are decided by the candidate alone (ties at equal distance go to the
//! lowest primitive in both). Packets whose rays differ in direction signs or shear axes,
//! or have a zero direction component, run each ray through the single-ray kernel.

// Lane loops index several arrays at once: that is the form the compiler vectorises.
#![allow(clippy::needless_range_loop)]

use crate::kernel::{order_children, ties_lose};
use crate::kernel64::{Blocks, Decide, Ray64};
use crate::node::Node8;
use crate::packet::{OneLane, PacketCandidates, FEW_RAYS, MIN_COHERENT, PACKET};
use crate::triangle::{intersect_sheared_f64, Sheared64, TriangleHit};
use crate::tris::{TriBlock4, TriBvh, Verdict, BLOCK, EMPTY_LANE, WIDTH};
use crate::Kernel;
use std::mem::MaybeUninit;

type Lanes = [f64; PACKET];

/// A coherent packet of f64 rays in SoA form, with its interval bounds.
struct Packet64 {
    org: [Lanes; 3],
    inv: [Lanes; 3],
    /// The shear factors of each ray's triangle test (its axes are the packet's `k`).
    s: [Lanes; 3],
    sheared: [Sheared64; PACKET],
    tmin: Lanes,
    tmax: Lanes,
    best: [u32; PACKET],
    active: u32,
    neg: [bool; 3],
    k: [usize; 3],
    org_lo: [f64; 3],
    org_hi: [f64; 3],
    inv_lo: [f64; 3],
    inv_hi: [f64; 3],
    tmin_lo: f64,
}

impl Packet64 {
    /// The packet of the valid rays of `active` (those the single-ray kernel traverses), if
    /// at least [`MIN_COHERENT`] of them share their direction signs and shear axes and
    /// every reciprocal direction is finite.
    #[inline(always)]
    fn new(rays: &[Ray64; PACKET], active: u32) -> Option<Packet64> {
        let mut valid = 0u32;
        let mut first = None;
        let mut sheared = [None; PACKET];
        let (mut k, mut neg) = ([0usize; 3], [false; 3]);
        for (l, r) in rays.iter().enumerate() {
            let nan = r.org.iter().chain(&r.dir).any(|x| x.is_nan());
            if active >> l & 1 == 0 || nan || r.tmin.is_nan() || r.tmax.is_nan() {
                continue;
            }
            let Some(sh) = Sheared64::new(r.org, r.dir) else {
                continue;
            };
            let (kl, nl) = (sh.axes().0, r.dir.map(|d| d.is_sign_negative()));
            match first {
                None => (first, k, neg) = (Some(l), kl, nl),
                Some(_) if kl != k || nl != neg => return None,
                Some(_) => {}
            }
            sheared[l] = Some(sh);
            valid |= 1 << l;
        }
        let f = first?;
        if valid.count_ones() < MIN_COHERENT {
            return None;
        }
        let sheared = sheared.map(|s| s.or(sheared[f]).expect("the first valid ray's"));
        let ray = |l: usize| {
            if valid >> l & 1 != 0 {
                &rays[l]
            } else {
                &rays[f]
            }
        };
        let mut p = Packet64 {
            org: [[0.0; PACKET]; 3],
            inv: [[0.0; PACKET]; 3],
            s: [[0.0; PACKET]; 3],
            sheared,
            tmin: [0.0; PACKET],
            tmax: [0.0; PACKET],
            best: [u32::MAX; PACKET],
            active: valid,
            neg,
            k,
            org_lo: rays[f].org,
            org_hi: rays[f].org,
            inv_lo: [f64::INFINITY; 3],
            inv_hi: [f64::NEG_INFINITY; 3],
            tmin_lo: rays[f].tmin,
        };
        for l in 0..PACKET {
            // Invalid lanes repeat the first valid ray; the active mask keeps them out.
            let r = ray(l);
            let s = sheared[l].axes().1;
            for a in 0..3 {
                p.org[a][l] = r.org[a];
                p.inv[a][l] = 1.0 / r.dir[a];
                p.s[a][l] = s[a];
                p.org_lo[a] = p.org_lo[a].min(r.org[a]);
                p.org_hi[a] = p.org_hi[a].max(r.org[a]);
                p.inv_lo[a] = p.inv_lo[a].min(p.inv[a][l]);
                p.inv_hi[a] = p.inv_hi[a].max(p.inv[a][l]);
            }
            p.tmin[l] = r.tmin;
            p.tmax[l] = r.tmax;
            p.tmin_lo = p.tmin_lo.min(r.tmin);
        }
        // A zero component (an infinite reciprocal) needs the single-ray slab test's care
        // with 0 x infinity, which the bounds do not take.
        if p.inv.iter().flatten().any(|x| !x.is_finite()) {
            return None;
        }
        Some(p)
    }

    /// The largest `tmax` of the active rays: no box beyond it can hold a hit.
    fn tmax_hi(&self) -> f64 {
        let mut m = f64::NEG_INFINITY;
        for l in 0..PACKET {
            if self.active >> l & 1 != 0 && self.tmax[l] > m {
                m = self.tmax[l];
            }
        }
        m
    }
}

/// `a > b ? a : b` and `a < b ? a : b`, as the f64 kernel's slab test takes them.
#[inline(always)]
fn max(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}
#[inline(always)]
fn min(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

/// The packet's test of a node's eight boxes: lower bounds of the distances where its rays
/// enter them, and the boxes some ray may enter before `tmax_hi`.
#[inline(always)]
fn frustum(n: &Node8, p: &Packet64, tmax_hi: f64) -> ([f64; WIDTH], u32) {
    let mut entry = [p.tmin_lo; WIDTH];
    let mut exit = [tmax_hi; WIDTH];
    for a in 0..3 {
        let (lo, hi) = (p.inv_lo[a], p.inv_hi[a]);
        for k in 0..WIDTH {
            let (l, h) = (n.lo[a][k] as f64, n.hi[a][k] as f64);
            // Below-zero reciprocals: a distance falls as the origin's offset grows.
            let (near, far) = if p.neg[a] {
                (h - p.org_lo[a], l - p.org_hi[a])
            } else {
                (l - p.org_hi[a], h - p.org_lo[a])
            };
            entry[k] = max(min(near * lo, near * hi), entry[k]);
            exit[k] = min(max(far * lo, far * hi), exit[k]);
        }
    }
    let mut mask = 0;
    for k in 0..WIDTH {
        mask |= ((entry[k] <= exit[k]) as u32) << k;
    }
    (entry, mask)
}

/// Each active ray's own f64 slab test of slot `k` of `n` (`kernel64::enter8`, whose two
/// plane distances it orders by the direction's sign: the same values, as the reciprocal
/// is finite).
#[inline(always)]
fn rays_entering(n: &Node8, k: usize, p: &Packet64) -> u32 {
    let mut entry = p.tmin;
    let mut exit = p.tmax;
    for a in 0..3 {
        let (l, h) = (n.lo[a][k] as f64, n.hi[a][k] as f64);
        let (near, far) = if p.neg[a] { (h, l) } else { (l, h) };
        for r in 0..PACKET {
            entry[r] = max((near - p.org[a][r]) * p.inv[a][r], entry[r]);
            exit[r] = min((far - p.org[a][r]) * p.inv[a][r], exit[r]);
        }
    }
    let mut mask = 0;
    for r in 0..PACKET {
        mask |= ((entry[r] <= exit[r]) as u32) << r;
    }
    mask & p.active
}

/// Vertex `v` of lane `j` of block `b` relative to each ray's origin, sheared: (x - sx z,
/// y - sy z, z) in the packet's shear axes (the f64 test scales z by sz later).
#[inline(always)]
fn sheared(b: &TriBlock4, v: usize, j: usize, p: &Packet64) -> [Lanes; 3] {
    let [kx, ky, kz] = p.k;
    let (vx, vy, vz) = (
        b.v[v][kx][j] as f64,
        b.v[v][ky][j] as f64,
        b.v[v][kz][j] as f64,
    );
    let mut out = [[0f64; PACKET]; 3];
    for l in 0..PACKET {
        let px = vx - p.org[kx][l];
        let py = vy - p.org[ky][l];
        let pz = vz - p.org[kz][l];
        out[0][l] = px - p.s[0][l] * pz;
        out[1][l] = py - p.s[1][l] * pz;
        out[2][l] = pz;
    }
    out
}

/// The f64 watertight test of lane `j` of block `b` against every ray of the packet (the
/// operations of `triangle::intersect_sheared_f64`, ray for ray): the rays it hits within
/// their intervals, the rays with an edge function of zero (for the scalar test), and the
/// distances and the edge functions over the determinant.
#[inline(always)]
fn rays_hitting(b: &TriBlock4, j: usize, p: &Packet64) -> (u32, u32, [Lanes; 3]) {
    let (a, bb, c) = (
        sheared(b, 0, j, p),
        sheared(b, 1, j, p),
        sheared(b, 2, j, p),
    );
    let (mut hit, mut special) = (0u32, 0u32);
    let mut out = [[0f64; PACKET]; 3];
    for l in 0..PACKET {
        let u = c[0][l] * bb[1][l] - c[1][l] * bb[0][l];
        let v = a[0][l] * c[1][l] - a[1][l] * c[0][l];
        let w = bb[0][l] * a[1][l] - bb[1][l] * a[0][l];
        let sz = p.s[2][l];
        let inside = !((u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0));
        let det = u + v + w;
        let usable = inside && det != 0.0 && det.abs() < f64::INFINITY;
        let on_edge = u == 0.0 || v == 0.0 || w == 0.0;
        let t = (u * sz * a[2][l] + v * sz * bb[2][l] + w * sz * c[2][l]) / det;
        let in_range = t >= p.tmin[l] && t <= p.tmax[l];
        special |= ((usable && on_edge) as u32) << l;
        hit |= ((usable && !on_edge && in_range) as u32) << l;
        out[0][l] = t;
        out[1][l] = v / det;
        out[2][l] = w / det;
    }
    (hit, special, out)
}

/// Tests one block against the packet's rays in `rays` and hands each ray's hits to `c`,
/// triangle by triangle. Returns the rays whose traversal `c` stopped.
#[inline(always)]
fn leaf<C: PacketCandidates>(b: &TriBlock4, p: &mut Packet64, rays: u32, c: &mut C) -> u32 {
    let mut stopped = 0;
    for j in 0..BLOCK {
        let prim = b.prim[j];
        let live = rays & p.active;
        if prim == EMPTY_LANE || live == 0 {
            break;
        }
        let (hit, special, tb) = rays_hitting(b, j, p);
        let mut lanes = (hit | special) & live;
        while lanes != 0 {
            let l = lanes.trailing_zeros() as usize;
            lanes &= lanes - 1;
            let h = if special >> l & 1 != 0 {
                let tri = [0, 1, 2].map(|v| [0, 1, 2].map(|a| b.v[v][a][j] as f64));
                match intersect_sheared_f64(&p.sheared[l], tri, p.tmin[l], p.tmax[l]) {
                    Some(h) => h,
                    None => continue,
                }
            } else {
                TriangleHit {
                    t: tb[0][l],
                    b1: tb[1][l] as f32,
                    b2: tb[2][l] as f32,
                }
            };
            if ties_lose(h.t == p.tmax[l], prim, p.best[l]) {
                continue;
            }
            match c.hit(l, prim, &h) {
                Verdict::Ignore => {}
                Verdict::Accept => {
                    p.tmax[l] = h.t;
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

/// Tests one block against each ray of `rays` alone (the single-ray f64 kernel's test of
/// four triangles at once, four lanes at a time with `AVX`), for a leaf that few of the
/// packet's rays enter. Returns the rays whose traversal `c` stopped.
#[inline(always)]
fn leaf_per_ray<const AVX: bool, C: PacketCandidates>(
    b: &TriBlock4,
    p: &mut Packet64,
    mut rays: u32,
    c: &mut C,
) -> u32 {
    let mut stopped = 0;
    while rays != 0 {
        let l = rays.trailing_zeros() as usize;
        rays &= rays - 1;
        let mut one = Decide {
            sheared: p.sheared[l],
            tmin: p.tmin[l],
            best: p.best[l],
            c: &mut OneLane {
                c: &mut *c,
                lane: l,
            },
        };
        let stop = one.block::<AVX>(b, &mut p.tmax[l]);
        p.best[l] = one.best;
        if stop {
            stopped |= 1 << l;
            p.active &= !(1 << l);
        }
    }
    stopped
}

/// An entry of the stack: a node (count 0) or a leaf's blocks, its entry distance's lower
/// bound, and the rays that entered it.
type Entry = (u32, u32, f64, u32);

/// The packet loop, on the machine stack unless the tree is very deep.
#[inline(always)]
fn packet_in<const AVX: bool, C: PacketCandidates>(
    bvh: &TriBvh,
    p: &mut Packet64,
    c: &mut C,
) -> u32 {
    const FIXED: usize = 192;
    let need = (WIDTH - 1) * bvh.depth as usize + 1;
    if need <= FIXED {
        let mut fixed = [const { MaybeUninit::<Entry>::uninit() }; FIXED];
        walk::<AVX, C>(bvh, p, c, &mut fixed)
    } else {
        walk::<AVX, C>(bvh, p, c, &mut vec![MaybeUninit::uninit(); need])
    }
}

#[inline(always)]
fn walk<const AVX: bool, C: PacketCandidates>(
    bvh: &TriBvh,
    p: &mut Packet64,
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
            let (entries, mask) = frustum(n, p, tmax_hi);
            // A leaf's rays are its own slab test's; an inner node's, the packet's.
            let mut rays_of = [0u32; WIDTH];
            let mut m = mask;
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                rays_of[k] = if n.count[k] == 0 {
                    p.active
                } else {
                    rays_entering(n, k, p)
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
                    leaf_per_ray::<AVX, C>(b, p, rays, c)
                } else {
                    leaf(b, p, rays, c)
                };
            }
            if p.active == 0 {
                return stopped;
            }
            tmax_hi = p.tmax_hi();
        }
        loop {
            if len == 0 {
                return stopped;
            }
            len -= 1;
            // SAFETY: entries below `len` were written by the push above.
            let (ch, co, entry, r) = unsafe { stack[len].assume_init() };
            if entry <= tmax_hi && r & p.active != 0 {
                (child, count, rays) = (ch, co, r & p.active);
                break;
            }
        }
    }
}

/// [`TriBvh::traverse_packet_f64`]: the packet loop when the rays are coherent, else each
/// ray alone through the single-ray f64 kernel.
#[inline(always)]
fn packet_rays<const AVX: bool, C: PacketCandidates>(
    bvh: &TriBvh,
    rays: &[Ray64; PACKET],
    active: u32,
    c: &mut C,
) -> u32 {
    if let Some(mut p) = Packet64::new(rays, active) {
        return packet_in::<AVX, C>(bvh, &mut p, c);
    }
    let mut stopped = 0;
    for (lane, r) in rays.iter().enumerate() {
        if active >> lane & 1 != 0 && bvh.traverse_f64(r, &mut OneLane { c, lane }) {
            stopped |= 1 << lane;
        }
    }
    stopped
}

/// [`packet_rays`] compiled for AVX2 (the set-up's divisions and the lane loops eight at a
/// time).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn packet_avx2<C: PacketCandidates>(
    bvh: &TriBvh,
    rays: &[Ray64; PACKET],
    active: u32,
    c: &mut C,
) -> u32 {
    packet_rays::<true, C>(bvh, rays, active, c)
}

impl TriBvh {
    /// Traverses the f64 rays of `rays` whose bit is set in `active`, as a packet when they
    /// are coherent and one by one through [`TriBvh::traverse_f64`] otherwise, handing each
    /// hit to `c` with its lane. Returns the lanes whose traversal `c` stopped.
    pub fn traverse_packet_f64<C: PacketCandidates>(
        &self,
        rays: &[Ray64; PACKET],
        active: u32,
        c: &mut C,
    ) -> u32 {
        if self.nodes.is_empty() {
            return 0;
        }
        #[cfg(target_arch = "x86_64")]
        if Kernel::Avx2.is_available() {
            // SAFETY: the CPU has AVX2 and FMA.
            return unsafe { packet_avx2(self, rays, active, c) };
        }
        packet_rays::<false, C>(self, rays, active, c)
    }
}
