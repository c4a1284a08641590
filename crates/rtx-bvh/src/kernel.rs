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

use crate::node::{enter_portable, Node8, EMPTY_SLOT};
use crate::triangle::{intersect_sheared, ShearedRay, TriangleHit};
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
    /// Traverses with kernel `k` (which must be available), reporting each hit within the
    /// ray's narrowing interval to `c`, nearest boxes first. Returns whether `c` stopped it.
    pub fn traverse<C: Candidates>(&self, k: Kernel, ray: &Ray32, c: &mut C) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let Some(setup) = Setup::new(ray) else {
            return false;
        };
        assert!(k.is_available(), "kernel {} is not available", k.name());
        match k {
            Kernel::Scalar => traverse_in::<Portable, C>(self, &setup, c),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the kernel is available, so the CPU has the features each is compiled for.
            Kernel::Sse41 => unsafe { simd::traverse_sse41(self, &setup, c) },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { simd::traverse_avx2(self, &setup, c) },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { simd::traverse_avx512(self, &setup, c) },
            #[cfg(not(target_arch = "x86_64"))]
            _ => traverse_in::<Portable, C>(self, &setup, c),
        }
    }
}

/// What a ray's traversal works out once: the slab test's origin, reciprocal direction and
/// signs, and the triangle test's shear.
pub(crate) struct Setup {
    pub org: [f32; 3],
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
    fn new(r: &Ray32) -> Option<Setup> {
        if r.org.iter().any(|x| x.is_nan()) || r.tmin.is_nan() || r.tmax.is_nan() {
            return None;
        }
        let shear = ShearedRay::new(r.org, r.dir)?;
        let inv = r.dir.map(|d| 1.0 / d);
        let neg = inv.map(|x| x.is_sign_negative());
        Some(Setup {
            org: r.org,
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

/// The two tests of the loop, in one instruction set.
pub(crate) trait Isa {
    fn enter(n: &Node8, s: &Setup, tmax: f32) -> ([f32; WIDTH], u32);
    fn block(b: &TriBlock4, s: &Setup, tmax: f32) -> BlockHits;
}

/// Plain Rust: the portable slab test, and every lane through the scalar triangle test.
struct Portable;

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
    let any = c.any();
    let mut len = 0;
    let (mut child, mut count) = (0u32, 0u32);
    loop {
        if count == 0 {
            let n = &bvh.nodes[child as usize];
            let (entries, mut mask) = I::enter(n, s, tmax);
            if mask & (mask.wrapping_sub(1)) == 0 {
                // One child entered (the common case deep in the tree), or none.
                if mask != 0 {
                    let k = mask.trailing_zeros() as usize;
                    if n.child[k] != EMPTY_SLOT {
                        (child, count) = (n.child[k], n.count[k]);
                        continue;
                    }
                }
            } else if any {
                // An occlusion test: any entered child will do, in slot order; the rest go
                // on the stack.
                let k = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                while mask != 0 {
                    let j = 31 - mask.leading_zeros() as usize;
                    mask &= !(1 << j);
                    if n.child[j] != EMPTY_SLOT {
                        stack[len].write((n.child[j], n.count[j], entries[j]));
                        len += 1;
                    }
                }
                if n.child[k] != EMPTY_SLOT {
                    (child, count) = (n.child[k], n.count[k]);
                    continue;
                }
            } else {
                // Sort the entered children near to far; take the nearest, push the rest
                // far first so that the next nearest is popped next.
                let mut order = [(0f32, 0usize); WIDTH];
                let mut m = 0;
                while mask != 0 {
                    let k = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    if n.child[k] == EMPTY_SLOT {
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
                if m > 0 {
                    for &(e, k) in &order[..m - 1] {
                        stack[len].write((n.child[k], n.count[k], e));
                        len += 1;
                    }
                    let k = order[m - 1].1;
                    (child, count) = (n.child[k], n.count[k]);
                    continue;
                }
            }
        } else {
            for b in &bvh.blocks[child as usize..(child + count) as usize] {
                if leaf::<I, C>(b, s, &mut tmax, c) {
                    return true;
                }
            }
        }
        // Next: the nearest entry on the stack that is not behind the closest hit.
        loop {
            if len == 0 {
                return false;
            }
            len -= 1;
            // SAFETY: entries below `len` were written by the push above.
            let (ch, co, entry) = unsafe { stack[len].assume_init() };
            if entry <= tmax {
                (child, count) = (ch, co);
                break;
            }
        }
    }
}

/// Tests one block and hands its hits to `c` in lane order, each against the interval as
/// the lanes before it left it. Returns whether `c` stopped the traversal.
#[inline(always)]
fn leaf<I: Isa, C: Candidates>(b: &TriBlock4, s: &Setup, tmax: &mut f32, c: &mut C) -> bool {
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
        match c.hit(b.prim[k], &hit) {
            Verdict::Ignore => {}
            Verdict::Accept => *tmax = hit.t as f32,
            Verdict::AcceptStop | Verdict::Stop => return true,
        }
    }
    false
}

#[cfg(target_arch = "x86_64")]
mod simd;

const _: () = assert!(BLOCK == 4);
