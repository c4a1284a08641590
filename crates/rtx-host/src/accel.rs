//! Acceleration structures: binary BVHs built with obvhs over primitive boxes, and the
//! traversal loop every ray query shares.

use glam::Vec3A;
use obvhs::aabb::Aabb;
use obvhs::bvh2::{builder::build_bvh2, Bvh2};
use obvhs::BvhBuildParams;
use rtx_core::{Flow, Ray, Trap};
use std::time::{Duration, Instant};

/// How an acceleration structure is built (chosen per acceleration object).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BuildQuality {
    /// No structure: every primitive's box is tested. For groups of a few children.
    None,
    /// PLOC with a small search radius and little reinsertion: quick to build.
    Fast,
    /// PLOC with a wide search and parallel reinsertion: the high-quality SAH build.
    Sah,
    /// `Sah` with spatial pre-splits of large boxes. A primitive may then sit in several
    /// leaves, so an any hit program can run more than once for it.
    SahSplits,
}

impl BuildQuality {
    pub const ALL: [BuildQuality; 4] = [
        BuildQuality::None,
        BuildQuality::Fast,
        BuildQuality::Sah,
        BuildQuality::SahSplits,
    ];
    pub fn name(self) -> &'static str {
        match self {
            BuildQuality::None => "none",
            BuildQuality::Fast => "fast",
            BuildQuality::Sah => "sah",
            BuildQuality::SahSplits => "sah_splits",
        }
    }
    pub fn from_name(s: &str) -> Option<BuildQuality> {
        BuildQuality::ALL.into_iter().find(|q| q.name() == s)
    }
    fn params(self) -> BvhBuildParams {
        match self {
            BuildQuality::Fast => BvhBuildParams::fast_build(),
            BuildQuality::Sah | BuildQuality::None => BvhBuildParams::slow_build(),
            BuildQuality::SahSplits => BvhBuildParams::slow_build(),
        }
    }
}

/// What a build cost.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BuildStats {
    pub primitives: usize,
    pub nodes: usize,
    /// Bytes of the structure: nodes, the primitive index list and the primitive table.
    pub bytes: usize,
    pub time: Duration,
    /// Whether this was a refit rather than a build.
    pub refit: bool,
}

impl BuildStats {
    pub fn bytes_per_primitive(&self) -> f64 {
        if self.primitives == 0 {
            0.0
        } else {
            self.bytes as f64 / self.primitives as f64
        }
    }
}

/// A built structure over primitive boxes. Leaves refer to primitives by their position in
/// the box list given to [`Bvh::build`].
#[derive(Clone)]
pub struct Bvh {
    quality: BuildQuality,
    /// Empty for quality `none`, and when there are no valid boxes.
    bvh: Option<Bvh2>,
    /// The boxes built over (invalid boxes are kept but never entered).
    boxes: Vec<Aabb>,
    /// The BVH2 collapsed to 4-wide nodes, which f32 rays traverse (the BVH2 serves f64
    /// rays and refits).
    wide: Vec<Node4>,
    pub stats: BuildStats,
}

fn valid(b: &Aabb) -> bool {
    b.min.cmple(b.max).all() && b.min.is_finite() && b.max.is_finite()
}

impl Bvh {
    pub fn build(quality: BuildQuality, boxes: Vec<Aabb>) -> Bvh {
        let start = Instant::now();
        let valid_ids: Vec<u32> = (0..boxes.len() as u32)
            .filter(|&i| valid(&boxes[i as usize]))
            .collect();
        let bvh = if quality == BuildQuality::None || valid_ids.is_empty() {
            None
        } else {
            let vb: Vec<Aabb> = valid_ids.iter().map(|&i| boxes[i as usize]).collect();
            let mut params = quality.params();
            params.pre_split = false;
            let mut t = Duration::default();
            let mut bvh = if quality == BuildQuality::SahSplits {
                split_build(&vb, params)
            } else {
                build_bvh2(&vb, params, &mut t)
            };
            // Map leaves back to the caller's primitive numbering.
            for p in bvh.primitive_indices.iter_mut() {
                *p = valid_ids[*p as usize];
            }
            pad_nodes(&mut bvh);
            Some(bvh)
        };
        let wide = bvh.as_ref().map(collapse).unwrap_or_default();
        let mut b = Bvh {
            quality,
            bvh,
            boxes,
            wide,
            stats: BuildStats::default(),
        };
        b.stats = b.measure(start.elapsed(), false);
        b
    }

    fn measure(&self, time: Duration, refit: bool) -> BuildStats {
        let (nodes, indices) = match &self.bvh {
            Some(b) => (b.nodes.len(), b.primitive_indices.len()),
            None => (0, 0),
        };
        BuildStats {
            primitives: self.boxes.len(),
            nodes,
            bytes: nodes * std::mem::size_of::<obvhs::bvh2::node::Bvh2Node>()
                + self.wide.len() * std::mem::size_of::<Node4>()
                + indices * 4
                + self.boxes.len() * std::mem::size_of::<Aabb>(),
            time,
            refit,
        }
    }

    /// Refits to new boxes (same count, same order): leaf boxes are recomputed and inner
    /// nodes grown bottom-up. The tree shape is kept, so quality degrades as things move.
    pub fn refit(&mut self, boxes: Vec<Aabb>) -> bool {
        if boxes.len() != self.boxes.len()
            || boxes
                .iter()
                .zip(&self.boxes)
                .any(|(a, b)| valid(a) != valid(b))
            || self.quality == BuildQuality::SahSplits
        {
            // A primitive appeared or vanished, or splits would need recomputing: rebuild.
            *self = Bvh::build(self.quality, boxes);
            return false;
        }
        let start = Instant::now();
        self.boxes = boxes;
        if let Some(bvh) = &mut self.bvh {
            for n in 0..bvh.nodes.len() {
                let node = bvh.nodes[n];
                if node.is_leaf() {
                    let mut b = Aabb::INVALID;
                    for k in node.first_index..node.first_index + node.prim_count {
                        b = b.union(&self.boxes[bvh.primitive_indices[k as usize] as usize]);
                    }
                    bvh.nodes[n].set_aabb(b);
                }
            }
            bvh.refit_all();
            pad_nodes(bvh);
            self.wide = collapse(bvh);
        }
        self.stats = self.measure(start.elapsed(), true);
        true
    }

    /// The box around every valid primitive box (invalid when there is none): exact, not
    /// grown as the nodes are (a parent structure grows its own nodes).
    pub fn bounds(&self) -> Aabb {
        self.boxes
            .iter()
            .filter(|b| valid(b))
            .fold(Aabb::INVALID, |a, b| a.union(b))
    }

    /// Visits the primitives whose boxes `ray` enters before `tmax(cx)`, nearest box first,
    /// until `leaf` returns [`Flow::Terminate`]. `tmax` is read again at every node, so the
    /// search narrows as hits are accepted.
    pub fn traverse<C: ?Sized>(
        &self,
        ray: &Ray,
        cx: &mut C,
        tmax: fn(&C) -> f64,
        mut leaf: impl FnMut(&mut C, u32) -> Result<Flow, Trap>,
    ) -> Result<Flow, Trap> {
        // A NaN ray would enter every box (a NaN distance is ignored by the slab test).
        if !ray.can_hit() {
            return Ok(Flow::Continue);
        }
        if ray.precision == rtx_ir::ScalarType::F32 && !self.wide.is_empty() {
            return self.traverse_wide(ray, cx, tmax, &mut leaf);
        }
        let slab = Slab::new(ray);
        let Some(bvh) = &self.bvh else {
            for (i, b) in self.boxes.iter().enumerate() {
                if valid(b)
                    && slab.enter(&pad_box(b), ray.tmin, tmax(cx)).is_some()
                    && leaf(cx, i as u32)? == Flow::Terminate
                {
                    return Ok(Flow::Terminate);
                }
            }
            return Ok(Flow::Continue);
        };
        let nodes = &bvh.nodes;
        let mut stack = Stack::new();
        if slab.enter(nodes[0].aabb(), ray.tmin, tmax(cx)).is_some() {
            stack.push(0);
        }
        while let Some(n) = stack.pop() {
            let node = &nodes[n as usize];
            if node.is_leaf() {
                for k in node.first_index..node.first_index + node.prim_count {
                    if leaf(cx, bvh.primitive_indices[k as usize])? == Flow::Terminate {
                        return Ok(Flow::Terminate);
                    }
                }
                continue;
            }
            let t = tmax(cx);
            let (l, r) = (node.first_index, node.first_index + 1);
            let tl = slab.enter(nodes[l as usize].aabb(), ray.tmin, t);
            let tr = slab.enter(nodes[r as usize].aabb(), ray.tmin, t);
            match (tl, tr) {
                (Some(a), Some(b)) => {
                    // Push the far child first so the near one is popped next.
                    if a <= b {
                        stack.push(r);
                        stack.push(l);
                    } else {
                        stack.push(l);
                        stack.push(r);
                    }
                }
                (Some(_), None) => stack.push(l),
                (None, Some(_)) => stack.push(r),
                (None, None) => {}
            }
        }
        Ok(Flow::Continue)
    }
}

/// A traversal stack on the machine stack, spilling to the heap only for very deep trees.
/// Entries in `spill` always lie above those in `fixed` (it fills only once `fixed` is
/// full, and empties before `fixed` is popped), so the order is last in, first out.
struct Stack<T> {
    fixed: [T; 64],
    len: usize,
    spill: Vec<T>,
}

impl<T: Copy + Default> Stack<T> {
    fn new() -> Stack<T> {
        Stack {
            fixed: [T::default(); 64],
            len: 0,
            spill: Vec::new(),
        }
    }
    #[inline]
    fn push(&mut self, x: T) {
        if self.len < self.fixed.len() {
            self.fixed[self.len] = x;
            self.len += 1;
        } else {
            self.spill.push(x);
        }
    }
    #[inline]
    fn pop(&mut self) -> Option<T> {
        if let Some(x) = self.spill.pop() {
            return Some(x);
        }
        if self.len == 0 {
            return None;
        }
        self.len -= 1;
        Some(self.fixed[self.len])
    }
}

/// A box grown by a few f32 ulps of its own coordinates, so that rounding in the geometry
/// and the ray can never cull a primitive the exact test hits. Node boxes are stored grown,
/// which keeps the slab test itself plain.
fn pad_box(b: &Aabb) -> Aabb {
    let mut out = *b;
    for a in 0..3 {
        let (l, h) = (b.min[a] as f64, b.max[a] as f64);
        let pad = l.abs().max(h.abs()) * 4e-7;
        out.min[a] = (l - pad) as f32;
        out.max[a] = (h + pad) as f32;
    }
    out
}

fn pad_nodes(bvh: &mut Bvh2) {
    for n in bvh.nodes.iter_mut() {
        let b = pad_box(n.aabb());
        n.set_aabb(b);
    }
}

fn split_build(boxes: &[Aabb], params: BvhBuildParams) -> Bvh2 {
    // obvhs splits triangles, not boxes: split each large box into halves along its longest
    // axis until it is no larger than a few times the average, then build over the pieces.
    let avg = boxes.iter().map(|b| b.half_area()).sum::<f32>() / boxes.len() as f32;
    let mut pieces = Vec::with_capacity(boxes.len());
    let mut ids = Vec::with_capacity(boxes.len());
    for (i, b) in boxes.iter().enumerate() {
        let mut work = vec![(*b, 0)];
        while let Some((b, depth)) = work.pop() {
            if depth < 4 && b.half_area() > 8.0 * avg {
                let axis = b.largest_axis();
                let mid = b.center_axis(axis);
                let (mut lo, mut hi) = (b, b);
                lo.max[axis] = mid;
                hi.min[axis] = mid;
                work.push((lo, depth + 1));
                work.push((hi, depth + 1));
            } else {
                pieces.push(b);
                ids.push(i as u32);
            }
        }
    }
    let mut t = Duration::default();
    let mut bvh = build_bvh2(&pieces, params, &mut t);
    for p in bvh.primitive_indices.iter_mut() {
        *p = ids[*p as usize];
    }
    bvh.uses_spatial_splits = true;
    bvh
}

/// The slab test in f64 against f32 boxes (grown by `pad_box`).
struct Slab {
    org: [f64; 3],
    inv: [f64; 3],
}

impl Slab {
    fn new(r: &Ray) -> Slab {
        Slab {
            org: r.origin,
            inv: r.direction.map(|d| 1.0 / d),
        }
    }
    fn enter(&self, b: &Aabb, tmin: f64, tmax: f64) -> Option<f64> {
        let (lo, hi): (Vec3A, Vec3A) = (b.min, b.max);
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
}

/// A node of the 4-wide BVH that f32 rays traverse: its children's boxes in SoA form (one
/// array of four per axis and side, so one pass tests all four), and for each child either
/// a node index (`count` 0) or a leaf's range in the primitive index list. Empty slots have
/// inverted infinite boxes, which no finite ray enters, and the child `EMPTY_SLOT`, which
/// traversal never follows whatever the slab test says (a NaN or infinite ray).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
pub(crate) struct Node4 {
    lo: [[f32; 4]; 3],
    hi: [[f32; 4]; 3],
    child: [u32; 4],
    count: [u32; 4],
}

/// The child of an empty slot of a [`Node4`].
const EMPTY_SLOT: u32 = u32::MAX;

impl Node4 {
    const EMPTY: Node4 = Node4 {
        lo: [[f32::INFINITY; 4]; 3],
        hi: [[f32::NEG_INFINITY; 4]; 3],
        child: [EMPTY_SLOT; 4],
        count: [0; 4],
    };
    fn set(&mut self, slot: usize, b: &Aabb, child: u32, count: u32) {
        for a in 0..3 {
            self.lo[a][slot] = b.min[a];
            self.hi[a][slot] = b.max[a];
        }
        self.child[slot] = child;
        self.count[slot] = count;
    }
}

/// Collapses a BVH2 (node boxes already grown) into 4-wide nodes: each node takes its two
/// children and then repeatedly opens the inner child with the largest surface until it has
/// four. Node 0 is the root.
pub(crate) fn collapse(b: &Bvh2) -> Vec<Node4> {
    let mut out = Vec::with_capacity(b.nodes.len() / 2 + 1);
    if b.nodes.is_empty() {
        return out;
    }
    let root = &b.nodes[0];
    if root.is_leaf() {
        let mut n = Node4::EMPTY;
        n.set(0, root.aabb(), root.first_index, root.prim_count);
        out.push(n);
        return out;
    }
    make_node4(b, 0, &mut out);
    out
}

fn make_node4(b: &Bvh2, n: usize, out: &mut Vec<Node4>) -> u32 {
    let at = out.len();
    out.push(Node4::EMPTY);
    let first = b.nodes[n].first_index as usize;
    let mut kids = vec![first, first + 1];
    while kids.len() < 4 {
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
            (make_node4(b, k, out), 0)
        };
        out[at].set(slot, node.aabb(), child, count);
    }
    at as u32
}

/// The relative error bound of three f32 roundings (Pharr, Jakob and Humphreys' gamma(3),
/// 3u / (1 - 3u) for the unit roundoff u = 2^-24): the subtraction, the multiplication and
/// the reciprocal of the direction. A test checks the literal against the formula.
const GAMMA3: f32 = 1.788_139_6e-7;

/// The four-box slab test of an f32 ray, conservative by Ize's argument ("Robust BVH Ray
/// Traversal", JCGT 2013): each exit distance is grown by 1 + 2 gamma(3), so rounding can
/// only let a ray into a box it misses, never keep it out of one it enters. NaN (the ray in
/// a slab's plane, parallel to it) leaves the distances as they are, which counts the ray
/// inside that slab; `f32::max`/`min` ignore NaN. Returns each slot's entry distance, and a
/// bit mask of the slots entered within [tmin, tmax].
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn enter4(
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
use enter4_portable as enter4;

#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn enter4_portable(
    n: &Node4,
    org: &[f32; 3],
    inv: &[f32; 3],
    neg: &[bool; 3],
    tmin: f32,
    tmax: f32,
) -> ([f32; 4], u32) {
    let mut entry = [tmin; 4];
    let mut exit = [tmax; 4];
    for a in 0..3 {
        let (near, far) = if neg[a] {
            (&n.hi[a], &n.lo[a])
        } else {
            (&n.lo[a], &n.hi[a])
        };
        for k in 0..4 {
            let t0 = (near[k] - org[a]) * inv[a];
            let t1 = (far[k] - org[a]) * inv[a];
            entry[k] = t0.max(entry[k]);
            exit[k] = t1.min(exit[k]);
        }
    }
    let mut mask = 0;
    for k in 0..4 {
        if entry[k] <= exit[k] * (1.0 + 2.0 * GAMMA3) {
            mask |= 1 << k;
        }
    }
    (entry, mask)
}

impl Bvh {
    /// [`Bvh::traverse`] for f32 rays over the 4-wide nodes.
    fn traverse_wide<C: ?Sized>(
        &self,
        ray: &Ray,
        cx: &mut C,
        tmax: fn(&C) -> f64,
        leaf: &mut impl FnMut(&mut C, u32) -> Result<Flow, Trap>,
    ) -> Result<Flow, Trap> {
        let Some(bvh) = &self.bvh else {
            return Ok(Flow::Continue);
        };
        let nodes = &self.wide;
        let org = ray.origin.map(|x| x as f32);
        let inv = ray.direction.map(|d| 1.0 / d as f32);
        let neg = inv.map(|x| x.is_sign_negative());
        let tmin = ray.tmin as f32;
        // Entries: a node index, or a leaf (count > 0) with its first primitive.
        let mut stack: Stack<(u32, u32)> = Stack::new();
        stack.push((0, 0));
        loop {
            let Some((child, count)) = stack.pop() else {
                return Ok(Flow::Continue);
            };
            if count > 0 {
                for k in child..child + count {
                    if leaf(cx, bvh.primitive_indices[k as usize])? == Flow::Terminate {
                        return Ok(Flow::Terminate);
                    }
                }
                continue;
            }
            let n = &nodes[child as usize];
            let (entry, mut mask) = enter4(n, &org, &inv, &neg, tmin, tmax(cx) as f32);
            // Push the entered children far to near, so the nearest is popped next.
            let mut order = [(0f32, 0usize); 4];
            let mut m = 0;
            while mask != 0 {
                let k = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                let mut j = m;
                while j > 0 && order[j - 1].0 < entry[k] {
                    order[j] = order[j - 1];
                    j -= 1;
                }
                order[j] = (entry[k], k);
                m += 1;
            }
            for &(_, k) in &order[..m] {
                let e = (n.child[k], n.count[k]);
                if e.0 != EMPTY_SLOT {
                    stack.push(e);
                }
            }
        }
    }
}

#[cfg(test)]
#[path = "accel_tests.rs"]
mod tests;
