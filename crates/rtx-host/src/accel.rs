//! Acceleration structures: binary BVHs built with obvhs over primitive boxes, and the
//! traversal loop every ray query shares.

use obvhs::aabb::Aabb;
use obvhs::bvh2::{builder::build_bvh2, Bvh2};
use obvhs::BvhBuildParams;
use rtx_bvh::node::{collapse, enter4, pad_box, pad_centre, pad_nodes, Node4, Slab, EMPTY_SLOT};
use rtx_bvh::{Ray64, Stack, TriBvh, EMPTY_LANE};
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
    /// Empty for quality `none`, when there are no valid boxes, and once the structure is a
    /// triangle BVH.
    bvh: Option<Bvh2>,
    /// The boxes built over (invalid boxes are kept but never entered); empty once the
    /// structure is a triangle BVH, which keeps `valid` and `bounds` instead.
    boxes: Vec<Aabb>,
    /// The BVH2 collapsed to 4-wide nodes, which f32 rays traverse (the BVH2 serves f64
    /// rays and refits).
    wide: Vec<Node4>,
    /// For a structure over triangles only ([`Bvh::set_triangles`]): the same 4-wide nodes
    /// with blocks of four triangles as leaves, which f32 rays traverse instead of `wide`.
    tris: Option<TriBvh>,
    /// A triangle BVH's primitive count, which of them are valid (one bit each: a refit
    /// that changes them rebuilds), and the exact box around the valid ones.
    count: usize,
    valid: Vec<u64>,
    exact: Aabb,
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
            tris: None,
            count: 0,
            valid: Vec::new(),
            exact: Aabb::INVALID,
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
        let nodes = nodes + self.tris.as_ref().map_or(0, |t| t.nodes.len());
        BuildStats {
            primitives: self.boxes.len().max(self.count),
            nodes,
            bytes: nodes * std::mem::size_of::<obvhs::bvh2::node::Bvh2Node>()
                + self.wide.len() * std::mem::size_of::<Node4>()
                + self.tris.as_ref().map_or(0, TriBvh::bytes)
                + indices * 4
                + self.boxes.len() * std::mem::size_of::<Aabb>()
                + self.valid.len() * 8,
            time,
            refit,
        }
    }

    /// Refits to new boxes (same count, same order): leaf boxes are recomputed and inner
    /// nodes grown bottom-up. The tree shape is kept, so quality degrades as things move.
    /// A triangle BVH is rebuilt over the boxes as a box structure (see
    /// [`Bvh::refit_triangles`]).
    pub fn refit(&mut self, boxes: Vec<Aabb>) -> bool {
        if self.tris.is_some()
            || boxes.len() != self.boxes.len()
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
            // The caller sets the triangles again (their vertices moved).
            self.tris = None;
        }
        self.stats = self.measure(start.elapsed(), true);
        true
    }

    /// Makes the structure a triangle BVH: the primitives are triangles whose vertices
    /// `tri` gives. Rays then traverse blocks of four triangles in place of the primitives'
    /// boxes, and the binary tree and the boxes are dropped. Nothing changes for quality
    /// `none`, which has no tree.
    pub fn set_triangles(&mut self, tri: impl Fn(u32) -> [[f32; 3]; 3]) {
        let Some(b) = self.bvh.take() else {
            return;
        };
        let start = Instant::now();
        self.exact = self.bounds();
        self.tris = Some(TriBvh::from_bvh2(&b, tri));
        self.count = self.boxes.len();
        self.valid = vec![0; self.count.div_ceil(64)];
        for (i, bx) in self.boxes.iter().enumerate() {
            if valid(bx) {
                self.valid[i / 64] |= 1 << (i % 64);
            }
        }
        self.boxes = Vec::new();
        self.wide = Vec::new();
        self.stats = self.measure(self.stats.time + start.elapsed(), self.stats.refit);
    }

    /// [`Bvh::refit`] for a triangle BVH: the triangles move to the vertices `tri` gives
    /// (their boxes are `boxes`) and the tree is kept; a primitive that appeared or became
    /// invalid, or spatial splits, rebuild it.
    pub fn refit_triangles(
        &mut self,
        boxes: Vec<Aabb>,
        tri: impl Fn(u32) -> [[f32; 3]; 3],
    ) -> bool {
        let same = self.tris.is_some()
            && self.quality != BuildQuality::SahSplits
            && boxes.len() == self.count
            && boxes
                .iter()
                .enumerate()
                .all(|(i, b)| valid(b) == (self.valid[i / 64] >> (i % 64) & 1 == 1));
        if !same {
            *self = Bvh::build(self.quality, boxes);
            self.set_triangles(tri);
            return false;
        }
        let start = Instant::now();
        if let Some(t) = &mut self.tris {
            t.refit(tri);
        }
        self.exact = boxes
            .iter()
            .filter(|b| valid(b))
            .fold(Aabb::INVALID, |a, b| a.union(b));
        self.stats = self.measure(start.elapsed(), true);
        true
    }

    /// The triangle BVH, if [`Bvh::set_triangles`] made one.
    pub fn triangles(&self) -> Option<&TriBvh> {
        self.tris.as_ref()
    }

    /// The box around every valid primitive box (invalid when there is none): exact, not
    /// grown as the nodes are (a parent structure grows its own nodes).
    pub fn bounds(&self) -> Aabb {
        if self.tris.is_some() {
            return self.exact;
        }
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
        if let Some(t) = &self.tris {
            // A triangle BVH's primitives are those of the leaves it enters, culled in f64.
            let r = Ray64 {
                org: ray.origin,
                dir: ray.direction,
                tmin: ray.tmin,
                tmax: ray.tmax,
            };
            let mut out = Ok(Flow::Continue);
            let mut t_end = tmax(cx);
            t.visit_f64(&r, &mut t_end, |b, t_end| {
                for &p in b.prim.iter().filter(|&&p| p != EMPTY_LANE) {
                    match leaf(cx, p) {
                        Ok(Flow::Continue) => {}
                        r => {
                            out = r;
                            return true;
                        }
                    }
                }
                *t_end = tmax(cx);
                false
            });
            return out;
        }
        if ray.precision == rtx_ir::ScalarType::F32 && !self.wide.is_empty() {
            return self.traverse_wide(ray, cx, tmax, &mut leaf);
        }
        let slab = Slab::new(ray.origin, ray.direction);
        let Some(bvh) = &self.bvh else {
            let about = pad_centre(&self.bounds());
            for (i, b) in self.boxes.iter().enumerate() {
                if valid(b)
                    && slab
                        .enter_box(&pad_box(b, about), ray.tmin, tmax(cx))
                        .is_some()
                    && leaf(cx, i as u32)? == Flow::Terminate
                {
                    return Ok(Flow::Terminate);
                }
            }
            return Ok(Flow::Continue);
        };
        let nodes = &bvh.nodes;
        let mut stack = Stack::new();
        if slab
            .enter_box(nodes[0].aabb(), ray.tmin, tmax(cx))
            .is_some()
        {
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
            let tl = slab.enter_box(nodes[l as usize].aabb(), ray.tmin, t);
            let tr = slab.enter_box(nodes[r as usize].aabb(), ray.tmin, t);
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

impl Bvh {
    /// [`Bvh::traverse`] for f32 rays over the 4-wide nodes.
    fn traverse_wide<C: ?Sized>(
        &self,
        ray: &Ray,
        cx: &mut C,
        tmax: fn(&C) -> f64,
        leaf: &mut impl FnMut(&mut C, u32) -> Result<Flow, Trap>,
    ) -> Result<Flow, Trap> {
        let mut w = BoxWalk::new(ray);
        while let Some(p) = w.next(self, tmax(cx)) {
            if leaf(cx, p)? == Flow::Terminate {
                return Ok(Flow::Terminate);
            }
        }
        Ok(Flow::Continue)
    }

    /// The 4-wide nodes f32 rays traverse over primitive boxes, when they do
    /// ([`Bvh::walks_boxes`]): an inner slot's child is a node, a leaf slot's a position in
    /// [`Bvh::leaf_order`].
    pub fn wide_nodes(&self) -> Option<&[Node4]> {
        self.walks_boxes().then_some(&self.wide[..])
    }

    /// The binary tree that f64 rays traverse over primitive boxes (its boxes grown as the
    /// 4-wide nodes' are), when f32 rays traverse [`Bvh::wide_nodes`]; its leaves index
    /// [`Bvh::leaf_order`] as theirs do.
    pub fn binary_nodes(&self) -> Option<&Bvh2> {
        self.walks_boxes().then_some(self.bvh.as_ref()).flatten()
    }

    /// The primitives of the leaves in order, which leaf slots of [`Bvh::wide_nodes`] index.
    pub fn leaf_order(&self) -> Option<&[u32]> {
        self.walks_boxes()
            .then(|| self.bvh.as_ref().map(|b| &b.primitive_indices[..]))
            .flatten()
    }

    /// Whether f32 rays traverse the 4-wide nodes over primitive boxes ([`BoxWalk`]).
    pub(crate) fn walks_boxes(&self) -> bool {
        self.tris.is_none() && !self.wide.is_empty() && self.bvh.is_some()
    }
}

/// An f32 ray's traversal of the 4-wide nodes over primitive boxes, resumable at each
/// primitive of the leaves it enters: [`Bvh::traverse`] runs it to the end, and lane
/// groups in lockstep run one per lane, deciding a round of candidates at once. Children
/// are taken near to far, each node entered against the interval's end as it stands.
pub(crate) struct BoxWalk {
    org: [f32; 3],
    inv: [f32; 3],
    neg: [bool; 3],
    tmin: f32,
    /// Entries: a node index, or a leaf (count > 0) with its first primitive.
    stack: Stack<(u32, u32)>,
    /// The leaf primitives left: positions `next..end` of the primitive list.
    next: u32,
    end: u32,
}

impl BoxWalk {
    /// Starts `ray`'s traversal (of a structure whose [`Bvh::walks_boxes`] holds).
    pub(crate) fn new(ray: &Ray) -> BoxWalk {
        let mut w = BoxWalk {
            org: [0.0; 3],
            inv: [0.0; 3],
            neg: [false; 3],
            tmin: 0.0,
            stack: Stack::new(),
            next: 0,
            end: 0,
        };
        w.restart(ray);
        w
    }

    /// Starts `ray`'s traversal in this walk's storage, as [`BoxWalk::new`] would.
    pub(crate) fn restart(&mut self, ray: &Ray) {
        let inv = ray.direction.map(|d| 1.0 / d as f32);
        self.org = ray.origin.map(|x| x as f32);
        self.inv = inv;
        self.neg = inv.map(|x| x.is_sign_negative());
        self.tmin = ray.tmin as f32;
        self.stack.clear();
        self.stack.push((0, 0));
        (self.next, self.end) = (0, 0);
    }

    /// The next primitive whose leaf the ray enters, with `tmax` the end of its interval
    /// so far; `None` at the end.
    pub(crate) fn next(&mut self, bvh: &Bvh, tmax: f64) -> Option<u32> {
        let prims = &bvh.bvh.as_ref()?.primitive_indices;
        loop {
            if self.next < self.end {
                self.next += 1;
                return Some(prims[self.next as usize - 1]);
            }
            let (child, count) = self.stack.pop()?;
            if count > 0 {
                (self.next, self.end) = (child, child + count);
                continue;
            }
            let n = &bvh.wide[child as usize];
            let (entry, mut mask) =
                enter4(n, &self.org, &self.inv, &self.neg, self.tmin, tmax as f32);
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
                    self.stack.push(e);
                }
            }
        }
    }
}

#[cfg(test)]
#[path = "accel_tests.rs"]
mod tests;
