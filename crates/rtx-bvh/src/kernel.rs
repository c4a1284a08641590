//! Single-ray traversal of a [`TriBvh`]: children near to far, a stack whose entries carry
//! their entry distance (so that boxes behind an accepted hit are skipped when popped), and
//! the near and far planes chosen once per ray by the signs of its direction.
//!
//! One loop, [`traverse_in`], is generic over the instruction set of its two tests (the
//! eight-box slab test and the four-triangle watertight test). Each [`Kernel`] instantiates
//! it, the SIMD ones inside a function compiled for their target features, so the whole
//! loop is compiled for them. Every kernel gives the same answers bit for bit: the
//! portable one runs the scalar triangle test lane by lane and is the oracle of the
//! others; the SIMD ones hand a lane to it whenever the f32 test would need its f64
//! corrections.

use crate::node::{enter_portable, Node8, EMPTY_SLOT, GAMMA3};
use crate::packet::{self, Lanes, Packet};
use crate::triangle::{intersect_fast, intersect_sheared, ShearedRay, TriangleHit, TriangleTest};
use crate::tris::{Candidates, Ray32, TriBlock4, TriBvh, Verdict, BLOCK, EMPTY_LANE, WIDTH};
use std::mem::MaybeUninit;
use std::sync::OnceLock;

/// A traversal kernel: which instruction set the loop is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    /// Plain Rust, one triangle at a time: the reference, and the path on other CPUs.
    Scalar,
    /// SSE4.1: four boxes (half a node) and four triangles per instruction.
    Sse41,
    /// AVX2: a node's eight boxes per instruction, four triangles (VEX encoding, BMI).
    Avx2,
    /// The AVX2 kernel compiled with AVX-512VL (EVEX encoding, 32 vector registers and
    /// mask registers, 256 bits at most, which keeps this CPU family at its full clock).
    Avx512,
}

/// The environment variable that forces a kernel (`scalar`, `sse41`, `avx2`, `avx512`).
pub const KERNEL_VAR: &str = "RTX_KERNEL";

impl Kernel {
    pub const ALL: [Kernel; 4] = [Kernel::Scalar, Kernel::Sse41, Kernel::Avx2, Kernel::Avx512];

    pub fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            Kernel::Sse41 => "sse41",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512 => "avx512",
        }
    }

    pub fn from_name(s: &str) -> Option<Kernel> {
        Kernel::ALL.into_iter().find(|k| k.name() == s)
    }

    /// Whether this CPU can run the kernel (detected once; every traversal asks).
    #[inline]
    pub fn is_available(self) -> bool {
        static AVAILABLE: OnceLock<u8> = OnceLock::new();
        let bits = AVAILABLE.get_or_init(|| {
            Kernel::ALL
                .iter()
                .enumerate()
                .filter(|(_, k)| k.detect())
                .fold(0, |m, (i, _)| m | 1 << i)
        });
        bits & (1 << self as u8) != 0
    }

    fn detect(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            match self {
                Kernel::Scalar => true,
                Kernel::Sse41 => is_x86_feature_detected!("sse4.1"),
                Kernel::Avx2 => {
                    is_x86_feature_detected!("avx2")
                        && is_x86_feature_detected!("fma")
                        && is_x86_feature_detected!("bmi1")
                        && is_x86_feature_detected!("bmi2")
                }
                Kernel::Avx512 => {
                    Kernel::Avx2.detect()
                        && is_x86_feature_detected!("avx512f")
                        && is_x86_feature_detected!("avx512vl")
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self == Kernel::Scalar
        }
    }

    /// The kernels this CPU has, slowest first.
    pub fn available() -> Vec<Kernel> {
        Kernel::ALL
            .into_iter()
            .filter(|k| k.is_available())
            .collect()
    }

    /// The fastest kernel this CPU has: AVX2 where it can run, since the AVX-512VL build of
    /// the same loop measured slower on this project's Xeon (BENCHMARKS.md, section 2);
    /// else the widest there is.
    pub fn best() -> Kernel {
        if Kernel::Avx2.is_available() {
            return Kernel::Avx2;
        }
        *Kernel::available().last().unwrap_or(&Kernel::Scalar)
    }

    /// The kernel traversal uses: [`KERNEL_VAR`] if set, else the best one. Decided once
    /// per process; an unknown or unavailable name is an error that names the choices.
    pub fn selected() -> Result<Kernel, String> {
        static SELECTED: OnceLock<Result<Kernel, String>> = OnceLock::new();
        SELECTED
            .get_or_init(|| match std::env::var(KERNEL_VAR) {
                Ok(name) => {
                    Kernel::parse_available(&name).map_err(|e| format!("{KERNEL_VAR}: {e}"))
                }
                Err(_) => Ok(Kernel::best()),
            })
            .clone()
    }

    /// A kernel by name, if this CPU has it.
    pub fn parse_available(name: &str) -> Result<Kernel, String> {
        let names = || {
            Kernel::available()
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join(", ")
        };
        match Kernel::from_name(name) {
            Some(k) if k.is_available() => Ok(k),
            Some(k) => Err(format!(
                "kernel `{}`: this CPU lacks it (it has {})",
                k.name(),
                names()
            )),
            None => Err(format!(
                "`{name}` is not a kernel (scalar, sse41, avx2 or avx512; this CPU has {})",
                names()
            )),
        }
    }
}

impl TriBvh {
    /// Traverses with kernel `k` (which must be available) and the watertight triangle test,
    /// reporting each hit within the ray's narrowing interval to `c`, nearest boxes first.
    /// Returns whether `c` stopped it.
    pub fn traverse<C: Candidates>(&self, k: Kernel, ray: &Ray32, c: &mut C) -> bool {
        self.traverse_with(k, TriangleTest::Watertight, ray, c)
    }

    /// [`TriBvh::traverse`] with the triangle test `test`.
    pub fn traverse_with<C: Candidates>(
        &self,
        k: Kernel,
        test: TriangleTest,
        ray: &Ray32,
        c: &mut C,
    ) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        assert!(k.is_available(), "kernel {} is not available", k.name());
        // The ray is set up inside each kernel's function, so that its arithmetic is
        // compiled for the same instruction set as the loop.
        use TriangleTest::{Fast as F, Watertight as W};
        match (k, test) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the kernel is available, so the CPU has the features each is compiled for.
            (Kernel::Sse41, W) => unsafe { simd::ray_sse41::<simd::Sse, C>(self, ray, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Sse41, F) => unsafe { simd::ray_sse41::<Fast<simd::Sse>, C>(self, ray, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2, W) => unsafe { simd::ray_avx2::<simd::Avx, C>(self, ray, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2, F) => unsafe { simd::ray_avx2::<Fast<simd::Avx>, C>(self, ray, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx512, W) => unsafe { simd::ray_avx512::<simd::Avx, C>(self, ray, c) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx512, F) => unsafe { simd::ray_avx512::<Fast<simd::Avx>, C>(self, ray, c) },
            (_, W) => traverse_ray::<Portable, C>(self, ray, c),
            (_, F) => traverse_ray::<Fast<Portable>, C>(self, ray, c),
        }
    }
}

/// What a ray's traversal works out once: the slab test's origin, reciprocal direction and
/// signs, and the triangle test's shear.
#[derive(Clone, Copy)]
pub(crate) struct Setup {
    pub org: [f32; 3],
    /// The direction as given (the fast triangle test's; the watertight one uses `shear`).
    pub dir: [f32; 3],
    pub inv: [f32; 3],
    pub neg: [bool; 3],
    /// Per axis, the plane (an index into a node's six arrays: lo x, y, z, then hi x, y,
    /// z) where the ray enters the slab, and where it leaves.
    pub near: [usize; 3],
    pub far: [usize; 3],
    pub tmin: f32,
    pub tmax: f32,
    pub shear: ShearedRay,
}

impl Setup {
    /// `None` for a ray that can hit nothing: a NaN origin or interval, or a zero or
    /// non-finite direction (which the triangle test refuses).
    #[inline(always)]
    pub(crate) fn new(r: &Ray32) -> Option<Setup> {
        if r.org.iter().any(|x| x.is_nan()) || r.tmin.is_nan() || r.tmax.is_nan() {
            return None;
        }
        let shear = ShearedRay::new(r.org, r.dir)?;
        let inv = r.dir.map(|d| 1.0 / d);
        let neg = inv.map(|x| x.is_sign_negative());
        Some(Setup {
            org: r.org,
            dir: r.dir,
            inv,
            neg,
            near: [0, 1, 2].map(|a| a + 3 * neg[a] as usize),
            far: [0, 1, 2].map(|a| a + 3 * !neg[a] as usize),
            tmin: r.tmin,
            tmax: r.tmax,
            shear,
        })
    }
}

/// A block's hits: a mask of lanes hit within [tmin, tmax], their distances and
/// barycentrics, and a mask of lanes that the scalar test must decide.
pub(crate) struct BlockHits {
    pub hit: u32,
    pub scalar: u32,
    pub t: [f32; 4],
    pub b1: [f32; 4],
    pub b2: [f32; 4],
}

/// The tests of the loops, in one instruction set: a single ray's two, and a packet's three
/// (portable Rust unless the instruction set has its own).
pub(crate) trait Isa {
    fn enter(n: &Node8, s: &Setup, tmax: f32) -> ([f32; WIDTH], u32);
    fn block(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits;
    #[inline(always)]
    fn frustum(n: &Node8, p: &Packet, tmax_hi: f32) -> ([f32; WIDTH], u32) {
        packet::frustum(n, p, tmax_hi)
    }
    #[inline(always)]
    fn rays_entering(n: &Node8, k: usize, p: &Packet) -> u32 {
        packet::rays_entering(n, k, p)
    }
    #[inline(always)]
    fn rays_hitting(b: &TriBlock4, j: usize, p: &Packet, rays: u32) -> (u32, u32, [Lanes; 3]) {
        packet::rays_hitting(b, j, p, rays)
    }
    /// The fast test ([`intersect_fast`]) of a block's four triangles, lane for lane.
    #[inline(always)]
    fn block_fast(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits {
        block_fast_portable(b, s, tmax)
    }
    /// The fast test of lane `j` of block `b` against each ray of `rays`.
    #[inline(always)]
    fn rays_hitting_fast(b: &TriBlock4, j: usize, p: &Packet, rays: u32) -> (u32, u32, [Lanes; 3]) {
        packet::rays_hitting_fast(b, j, p, rays)
    }
}

/// [`Isa::block_fast`] in plain Rust: [`intersect_fast`] per lane.
#[inline(always)]
fn block_fast_portable(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits {
    let mut h = BlockHits {
        hit: 0,
        scalar: 0,
        t: [0.0; 4],
        b1: [0.0; 4],
        b2: [0.0; 4],
    };
    for k in 0..BLOCK {
        if b.prim[k] == EMPTY_LANE {
            continue;
        }
        let t = b.triangle(k);
        if let Some(x) = intersect_fast(s.org, s.dir, [&t[0], &t[1], &t[2]], s.tmin, tmax) {
            h.hit |= 1 << k;
            (h.t[k], h.b1[k], h.b2[k]) = (x.t as f32, x.b1, x.b2);
        }
    }
    h
}

/// Plain Rust: the portable slab test, and every lane through the scalar triangle test.
pub(crate) struct Portable;

impl Isa for Portable {
    #[inline(always)]
    fn enter(n: &Node8, s: &Setup, tmax: f32) -> ([f32; WIDTH], u32) {
        enter_portable(n, &s.org, &s.inv, &s.neg, s.tmin, tmax)
    }
    #[inline(always)]
    fn block(b: &TriBlock4, _: &Setup, _: f32) -> BlockHits {
        let live = b
            .prim
            .iter()
            .enumerate()
            .filter(|(_, &p)| p != EMPTY_LANE)
            .fold(0, |m, (k, _)| m | 1 << k);
        BlockHits {
            hit: 0,
            scalar: live,
            t: [0.0; 4],
            b1: [0.0; 4],
            b2: [0.0; 4],
        }
    }
}

/// Instruction set `I` with the Möller-Trumbore test ([`TriangleTest::Fast`]) in place of
/// the watertight one: `I`'s box tests and its [`Isa::block_fast`] and
/// [`Isa::rays_hitting_fast`] (every lane decided there, none handed on).
pub(crate) struct Fast<I>(std::marker::PhantomData<I>);

impl<I: Isa> Isa for Fast<I> {
    #[inline(always)]
    fn enter(n: &Node8, s: &Setup, tmax: f32) -> ([f32; WIDTH], u32) {
        I::enter(n, s, tmax)
    }
    #[inline(always)]
    fn block(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits {
        I::block_fast(b, s, tmax)
    }
    #[inline(always)]
    fn frustum(n: &Node8, p: &Packet, tmax_hi: f32) -> ([f32; WIDTH], u32) {
        I::frustum(n, p, tmax_hi)
    }
    #[inline(always)]
    fn rays_entering(n: &Node8, k: usize, p: &Packet) -> u32 {
        I::rays_entering(n, k, p)
    }
    #[inline(always)]
    fn rays_hitting(b: &TriBlock4, j: usize, p: &Packet, rays: u32) -> (u32, u32, [Lanes; 3]) {
        I::rays_hitting_fast(b, j, p, rays)
    }
}

/// [`traverse_in`] of a ray not yet set up.
#[inline(always)]
pub(crate) fn traverse_ray<I: Isa, C: Candidates>(bvh: &TriBvh, ray: &Ray32, c: &mut C) -> bool {
    match Setup::new(ray) {
        Some(s) => traverse_in::<I, C>(bvh, &s, c),
        None => false,
    }
}

/// An entry of the traversal stack: a node (count 0) or a leaf's blocks, with the distance
/// at which the ray enters its box.
type Entry = (u32, u32, f32);

/// The traversal loop (see the module comment). Each level of the tree leaves at most
/// `WIDTH - 1` entries on the stack, so the depth bounds it: on the machine stack unless the tree is
/// very deep.
#[inline(always)]
pub(crate) fn traverse_in<I: Isa, C: Candidates>(bvh: &TriBvh, s: &Setup, c: &mut C) -> bool {
    const FIXED: usize = 192;
    let need = (WIDTH - 1) * bvh.depth as usize + 1;
    if need <= FIXED {
        let mut fixed = [const { MaybeUninit::<Entry>::uninit() }; FIXED];
        walk::<I, C>(bvh, s, c, &mut fixed)
    } else {
        deep::<I, C>(bvh, s, c, need)
    }
}

#[cold]
#[inline(never)]
fn deep<I: Isa, C: Candidates>(bvh: &TriBvh, s: &Setup, c: &mut C, need: usize) -> bool {
    let mut heap = vec![MaybeUninit::<Entry>::uninit(); need];
    walk::<I, C>(bvh, s, c, &mut heap)
}

/// The loop of [`traverse_in`] over a stack of at least `(WIDTH - 1) * depth + 1` entries. The node or
/// leaf in hand stays in registers; only the farther children go on the stack.
#[inline(always)]
fn walk<I: Isa, C: Candidates>(
    bvh: &TriBvh,
    s: &Setup,
    c: &mut C,
    stack: &mut [MaybeUninit<Entry>],
) -> bool {
    let mut tmax = s.tmax;
    // The primitive of the closest hit so far (see `ties_lose`).
    let mut best = u32::MAX;
    let any = c.any();
    let mut len = 0;
    let (mut child, mut count) = (0u32, 0u32);
    loop {
        if count == 0 {
            let n = &bvh.nodes[child as usize];
            let (entries, mask) = I::enter(n, s, tmax);
            let push = |k: usize| {
                stack[len].write((n.child[k], n.count[k], entries[k]));
                len += 1;
            };
            if let Some(k) = order_children(n, &entries, mask, any, |_| true, push) {
                (child, count) = (n.child[k], n.count[k]);
                continue;
            }
        } else {
            for b in &bvh.blocks[child as usize..(child + count) as usize] {
                if leaf::<I, C>(b, s, &mut tmax, &mut best, c) {
                    return true;
                }
            }
        }
        // Next: the nearest entry on the stack that is not behind the closest hit, by the
        // slab test's own rule (`grown`): a triangle's computed distance may fall a few
        // ulps short of its box's computed entry.
        let reach = grown(tmax);
        loop {
            if len == 0 {
                return false;
            }
            len -= 1;
            // SAFETY: entries below `len` were written by the push above.
            let (ch, co, entry) = unsafe { stack[len].assume_init() };
            if entry <= reach {
                (child, count) = (ch, co);
                break;
            }
        }
    }
}

/// Tests one block and hands its hits to `c` in lane order, each against the interval as
/// the lanes before it left it. Returns whether `c` stopped the traversal.
#[inline(always)]
pub(crate) fn leaf<I: Isa, C: Candidates>(
    b: &TriBlock4,
    s: &Setup,
    tmax: &mut f32,
    best: &mut u32,
    c: &mut C,
) -> bool {
    let h = I::block(b, s, *tmax);
    let mut lanes = h.hit | h.scalar;
    while lanes != 0 {
        let k = lanes.trailing_zeros() as usize;
        lanes &= lanes - 1;
        let hit = if h.scalar & (1 << k) != 0 {
            let t = b.triangle(k);
            match intersect_sheared(&s.shear, [&t[0], &t[1], &t[2]], s.tmin, *tmax) {
                Some(x) => x,
                None => continue,
            }
        } else {
            // Decided against the block's starting tmax: an earlier lane may have narrowed it.
            if h.t[k] > *tmax {
                continue;
            }
            TriangleHit {
                t: h.t[k] as f64,
                b1: h.b1[k],
                b2: h.b2[k],
            }
        };
        if ties_lose(hit.t as f32 == *tmax, b.prim[k], *best) {
            continue;
        }
        match c.hit(b.prim[k], &hit) {
            Verdict::Ignore => {}
            Verdict::Accept => {
                *tmax = hit.t as f32;
                *best = b.prim[k];
            }
            Verdict::AcceptStop | Verdict::Stop => return true,
        }
    }
    false
}

/// The end of a ray's interval as the slab tests compare entry distances with it: grown by
/// the relative error of the slab test, so that culling a box never loses a hit that the
/// same box's test would let through.
#[inline(always)]
pub(crate) fn grown(tmax: f32) -> f32 {
    tmax * (1.0 + 2.0 * GAMMA3)
}

/// The tie rule of every kernel: of hits at the same distance, the one with the lowest
/// primitive is the closest. A candidate at the distance of the closest hit so far (`tmax`,
/// with primitive `best`) is not offered unless its primitive is lower, so a traversal ends
/// with the same hit whatever order it meets the candidates in (single rays and packets
/// alike), provided each candidate is decided by itself alone.
#[inline(always)]
pub(crate) fn ties_lose(at_tmax: bool, prim: u32, best: u32) -> bool {
    at_tmax && prim > best
}

/// The entered children of `n` (the slots of `mask`, bar empty ones and those `keep`
/// refuses) in the order a traversal takes them: returns the first slot, and pushes the
/// others so that the next one is popped next. Closest-hit traversals take them near to far
/// by `entries` (ties: the lower slot first); an occlusion test (`any`) takes them in slot
/// order, unsorted, as no hit needs to be the nearest.
#[inline(always)]
pub(crate) fn order_children<T: Copy + Default + PartialOrd>(
    n: &Node8,
    entries: &[T; WIDTH],
    mut mask: u32,
    any: bool,
    keep: impl Fn(usize) -> bool,
    mut push: impl FnMut(usize),
) -> Option<usize> {
    let live = |k: usize| n.child[k] != EMPTY_SLOT && keep(k);
    if mask & (mask.wrapping_sub(1)) == 0 {
        // One child entered (the common case deep in the tree), or none.
        let k = mask.trailing_zeros() as usize;
        return (mask != 0 && live(k)).then_some(k);
    }
    if any {
        // The lowest slot first; the rest go on the stack, highest first.
        let mut first = None;
        while mask != 0 {
            let k = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            if live(k) {
                first = Some(k);
                break;
            }
        }
        while mask != 0 {
            let j = 31 - mask.leading_zeros() as usize;
            mask &= !(1 << j);
            if live(j) {
                push(j);
            }
        }
        return first;
    }
    // Sort near to far; push the rest far first so that the next nearest is popped next.
    let mut order = [(T::default(), 0usize); WIDTH];
    let mut m = 0;
    while mask != 0 {
        let k = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        if !live(k) {
            continue;
        }
        let mut j = m;
        while j > 0 && order[j - 1].0 < entries[k] {
            order[j] = order[j - 1];
            j -= 1;
        }
        order[j] = (entries[k], k);
        m += 1;
    }
    if m == 0 {
        return None;
    }
    for &(_, k) in &order[..m - 1] {
        push(k);
    }
    Some(order[m - 1].1)
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod simd;

const _: () = assert!(BLOCK == 4);
