//! A single-ray traversal that stops at each candidate and goes on once the candidate is
//! decided: [`RayWalk`]. A lane group runs one per lane in lockstep, so that the programs
//! deciding candidates (any hit programs) are called once per round for every lane that has
//! one, with a lane mask, instead of once per lane and candidate.
//!
//! It is the loop of `kernel::walk` and `kernel::leaf` turned inside out, with the same
//! tests, child order, culling and tie rule, so a walk meets exactly the candidates that
//! [`TriBvh::traverse`] with the same kernel would hand to [`Candidates`] given the same
//! verdicts, in the same order and bit for bit (`tests/kernels.rs` checks it on every ray
//! it traces).

use crate::kernel::{grown, order_children, ties_lose, BlockHits, Isa, Kernel, Portable, Setup};
use crate::triangle::{intersect_sheared, TriangleHit, TriangleTest};
use crate::tris::{Ray32, TriBvh, Verdict};

/// Where a walk stands between candidates.
#[derive(Clone, Copy, Debug, PartialEq)]
enum At {
    /// The node `child` is next.
    Node,
    /// In the leaf of blocks `block..end`: `lanes` of block `block`'s hits `hits` are left
    /// (`None`: the block is not tested yet).
    Leaf,
    /// The next entry comes off the stack.
    Pop,
    Done,
}

/// One ray's traversal, resumable at each candidate (see the module comment). The stack's
/// allocation is kept from ray to ray.
pub struct RayWalk {
    kernel: Kernel,
    test: TriangleTest,
    setup: Option<Setup>,
    tmax: f32,
    /// The primitive of the closest hit so far (the tie rule's `best`).
    best: u32,
    any: bool,
    stack: Vec<(u32, u32, f32)>,
    at: At,
    child: u32,
    block: u32,
    end: u32,
    hits: Option<BlockHits>,
    lanes: u32,
    /// The candidate handed out and not yet decided: its primitive and distance.
    pending: Option<(u32, f32)>,
}

impl Default for RayWalk {
    fn default() -> Self {
        RayWalk {
            kernel: Kernel::Scalar,
            test: TriangleTest::Watertight,
            setup: None,
            tmax: 0.0,
            best: u32::MAX,
            any: false,
            stack: Vec::new(),
            at: At::Done,
            child: 0,
            block: 0,
            end: 0,
            hits: None,
            lanes: 0,
            pending: None,
        }
    }
}

impl RayWalk {
    /// Starts `ray`'s traversal of `bvh` with kernel `k` (which must be available); `any`
    /// as [`Candidates::any`](crate::Candidates::any).
    pub fn start(&mut self, bvh: &TriBvh, k: Kernel, ray: &Ray32, any: bool) {
        self.start_with(bvh, k, TriangleTest::Watertight, ray, any)
    }

    /// [`RayWalk::start`] with the triangle test `test`.
    pub fn start_with(
        &mut self,
        bvh: &TriBvh,
        k: Kernel,
        test: TriangleTest,
        ray: &Ray32,
        any: bool,
    ) {
        assert!(k.is_available(), "kernel {} is not available", k.name());
        self.kernel = k;
        self.test = test;
        self.setup = Setup::new(ray);
        self.tmax = ray.tmax;
        self.best = u32::MAX;
        self.any = any;
        self.stack.clear();
        self.stack
            .reserve((crate::tris::WIDTH - 1) * bvh.depth as usize + 1);
        self.at = if self.setup.is_some() && !bvh.nodes.is_empty() {
            At::Node
        } else {
            At::Done
        };
        self.child = 0;
        self.hits = None;
        self.pending = None;
    }

    /// Whether the walk has ended (no candidate is left, or a verdict stopped it).
    pub fn done(&self) -> bool {
        self.at == At::Done
    }

    /// The next candidate: a primitive of `bvh` (the tree the walk started on) and its hit;
    /// `None` when the walk has ended. Each candidate must be [`decided`](Self::decide)
    /// before the next is asked for.
    pub fn next(&mut self, bvh: &TriBvh) -> Option<(u32, TriangleHit)> {
        assert!(self.pending.is_none(), "the last candidate is not decided");
        #[cfg(target_arch = "x86_64")]
        use crate::kernel::simd::{next_avx2, next_avx512, next_sse41, Avx, Sse};
        use crate::kernel::Fast;
        use TriangleTest::{Fast as F, Watertight as W};
        match (self.kernel, self.test) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `start` checked that the CPU has the kernel's features.
            (Kernel::Sse41, W) => unsafe { next_sse41::<Sse>(self, bvh) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Sse41, F) => unsafe { next_sse41::<Fast<Sse>>(self, bvh) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2, W) => unsafe { next_avx2::<Avx>(self, bvh) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2, F) => unsafe { next_avx2::<Fast<Avx>>(self, bvh) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx512, W) => unsafe { next_avx512::<Avx>(self, bvh) },
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx512, F) => unsafe { next_avx512::<Fast<Avx>>(self, bvh) },
            (_, W) => self.next_in::<Portable>(bvh),
            (_, F) => self.next_in::<crate::kernel::Fast<Portable>>(bvh),
        }
    }

    /// Decides the candidate [`next`](Self::next) handed out, as [`Candidates::hit`]
    /// (crate::Candidates::hit) would.
    pub fn decide(&mut self, v: Verdict) {
        let (prim, t) = self.pending.take().expect("no candidate to decide");
        match v {
            Verdict::Ignore => {}
            Verdict::Accept => {
                self.tmax = t;
                self.best = prim;
            }
            Verdict::AcceptStop | Verdict::Stop => self.at = At::Done,
        }
    }

    #[inline(always)]
    pub(crate) fn next_in<I: Isa>(&mut self, bvh: &TriBvh) -> Option<(u32, TriangleHit)> {
        let Some(s) = self.setup else {
            self.at = At::Done;
            return None;
        };
        loop {
            match self.at {
                At::Done => return None,
                At::Node => {
                    let n = &bvh.nodes[self.child as usize];
                    let (entries, mask) = I::enter(n, &s, self.tmax);
                    let stack = &mut self.stack;
                    let push = |k: usize| stack.push((n.child[k], n.count[k], entries[k]));
                    match order_children(n, &entries, mask, self.any, |_| true, push) {
                        Some(k) => self.enter(n.child[k], n.count[k]),
                        None => self.at = At::Pop,
                    }
                }
                At::Leaf => {
                    if self.block == self.end {
                        self.at = At::Pop;
                        continue;
                    }
                    let b = &bvh.blocks[self.block as usize];
                    let h = match &self.hits {
                        Some(h) => h,
                        None => {
                            let h = I::block(b, &s, self.tmax);
                            self.lanes = h.hit | h.scalar;
                            self.hits.insert(h)
                        }
                    };
                    while self.lanes != 0 {
                        let k = self.lanes.trailing_zeros() as usize;
                        self.lanes &= self.lanes - 1;
                        let hit = if h.scalar & (1 << k) != 0 {
                            let t = b.triangle(k);
                            match intersect_sheared(
                                &s.shear,
                                [&t[0], &t[1], &t[2]],
                                s.tmin,
                                self.tmax,
                            ) {
                                Some(x) => x,
                                None => continue,
                            }
                        } else {
                            if h.t[k] > self.tmax {
                                continue;
                            }
                            TriangleHit {
                                t: h.t[k] as f64,
                                b1: h.b1[k],
                                b2: h.b2[k],
                            }
                        };
                        if ties_lose(hit.t as f32 == self.tmax, b.prim[k], self.best) {
                            continue;
                        }
                        self.pending = Some((b.prim[k], hit.t as f32));
                        return Some((b.prim[k], hit));
                    }
                    self.block += 1;
                    self.hits = None;
                }
                At::Pop => {
                    let reach = grown(self.tmax);
                    loop {
                        let Some((ch, co, entry)) = self.stack.pop() else {
                            self.at = At::Done;
                            return None;
                        };
                        if entry <= reach {
                            self.enter(ch, co);
                            break;
                        }
                    }
                }
            }
        }
    }

    /// Takes the node `child` next, or the leaf of `count` blocks from `child`.
    #[inline(always)]
    fn enter(&mut self, child: u32, count: u32) {
        self.child = child;
        if count == 0 {
            self.at = At::Node;
        } else {
            (self.block, self.end) = (child, child + count);
            self.hits = None;
            self.at = At::Leaf;
        }
    }
}
