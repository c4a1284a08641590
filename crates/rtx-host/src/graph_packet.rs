//! Queries with no hooks straight from triangle BVHs, a packet at a time, from any root
//! whose subgraph holds only triangle-only GeometryGroups, Transforms and (for f32 rays)
//! Groups.
//!
//! Each ray's closest hit, and the transform above it, is what [`WalkCx::walk`] gives it
//! alone (an any-hit query gets the first hit its packet meets, and has one exactly when
//! the walk finds one): rays are moved into a node's space by the walk's own
//! `transform_ray`; in a Group every lane runs its own walk of the Group's boxes
//! ([`BoxWalk`]) against its own closest hit so far, so it enters the same children in the
//! same order, with the same interval, as its walk would, and each round the lanes that
//! entered the same child go on into it together, down to the GeometryGroups, each
//! traversed as one packet that answers each lane as the single-ray kernel would. Lanes of a coherent packet enter the same
//! children, so instancing costs a box walk per lane and level and a transform per child,
//! not a walk with hooks per lane.

use crate::accel::{BoxWalk, Bvh};
use crate::context::NodeKind;
use crate::traverse::{
    push, ray32, traverse_triangles, visible, GroupCx, PlainCandidates, PlainPacket, QueryHit,
    QueryState, WalkCx,
};
use crate::{NodeHandle, Ray, Transform, PACKET};
use rtx_bvh::{Ray32, Ray64, TriBvh};
use rtx_core::transform_ray;
use rtx_ir::ScalarType;

thread_local! {
    /// Box walks of lanes under Groups, a set per Group level, kept so that their stacks
    /// are set up once per thread.
    static BOX_WALKS: std::cell::RefCell<Vec<Vec<BoxWalk>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A set of box walks for one Group level, from the thread's pool ([`give_box_walks`]).
pub(crate) fn take_box_walks() -> Vec<BoxWalk> {
    BOX_WALKS.with(|p| p.borrow_mut().pop()).unwrap_or_default()
}

pub(crate) fn give_box_walks(walks: Vec<BoxWalk>) {
    BOX_WALKS.with(|p| p.borrow_mut().push(walks));
}

/// Which rays a node's subgraph takes as packets ([`WalkCx::packet_nodes`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum PacketNode {
    /// None: something under it needs the walk (a Selector, programmable geometry, a
    /// structure not built or without box nodes, a cycle).
    Walk,
    /// f32 rays (a Group under it walks boxes in f32).
    F32,
    /// Rays of either precision (only Transforms and GeometryGroups).
    Any,
}

impl<'a> WalkCx<'a> {
    /// Queries with no hooks for up to [`PACKET`] rays from `root` in one traversal, when
    /// packets are on and [`WalkCx::plain_rays`] takes the rays; `None` otherwise (ask them
    /// one by one). `transforms`, when given, receives the product of the Transforms above
    /// each lane's hit (`None` for a miss or a hit under none).
    pub fn plain_packet(
        &self,
        root: u32,
        rays: &[Ray],
        any: bool,
        transforms: Option<&mut [Option<Transform>; PACKET]>,
    ) -> Option<[Option<QueryHit>; PACKET]> {
        if !self.packets {
            return None;
        }
        let mut out = [None; PACKET];
        let n = rays.len().min(PACKET);
        self.plain_rays(
            root,
            rays,
            any,
            &mut out[..n],
            transforms.map(|t| &mut t[..n]),
        )
        .then_some(out)
    }

    /// Queries with no hooks for up to [`PACKET`] rays straight from triangle BVHs, with
    /// none of the walk's lookups: as packets when packets are on, one ray at a time
    /// otherwise. `false` (and `out` untouched) unless the rays are of one ray type, all
    /// f32 or all f64 (an f64 launch widens f32 rays), and [`WalkCx::packet_nodes`] takes
    /// `root` for them; then ask [`WalkCx::walk`], whose answers these are. `transforms`
    /// (as long as `out`), when given, receives the product of the Transforms above each
    /// lane's hit.
    pub fn plain_rays(
        &self,
        root: u32,
        rays: &[Ray],
        any: bool,
        out: &mut [Option<QueryHit>],
        transforms: Option<&mut [Option<Transform>]>,
    ) -> bool {
        let Some(first) = rays.first() else {
            return false;
        };
        if out.len() != rays.len()
            || rays.len() > PACKET
            || transforms.as_ref().is_some_and(|t| t.len() != rays.len())
            || rays.iter().any(|r| r.ray_type != first.ray_type)
        {
            return false;
        }
        // f64 rays: every ray of an f64 launch (widened exactly, as `WalkCx::walk` widens
        // it), or rays that are all f64; a mix of precisions takes the walk.
        let wide = self.rays_f64 || rays.iter().any(|r| r.precision == ScalarType::F64);
        if wide && !self.rays_f64 && rays.iter().any(|r| r.precision != ScalarType::F64) {
            return false;
        }
        match self.packet_nodes().get(root as usize) {
            Some(PacketNode::Any) => {}
            Some(PacketNode::F32) if !wide => {}
            _ => return false,
        }
        let n = rays.len();
        let mut q: [QueryState; PACKET] = std::array::from_fn(|l| {
            let r = &rays[l.min(n - 1)];
            let r = if wide {
                Ray {
                    precision: ScalarType::F64,
                    ..*r
                }
            } else {
                *r
            };
            QueryState::new(&r, any)
        });
        let mut transforms = transforms;
        if let Some(t) = transforms.as_deref_mut() {
            t.fill(None);
        }
        let lanes: [usize; PACKET] = std::array::from_fn(|l| l);
        self.descend(root, None, &lanes[..n], &mut q[..n], transforms, wide);
        for (o, q) in out.iter_mut().zip(&q) {
            *o = q.hit;
        }
        true
    }

    /// Traverses the subgraph of `node` (under `xf`, the product of the Transforms above
    /// it) for the queries of `lanes` (ascending indices into `q`), each against its closest
    /// hit so far, as the walk does; `out_xf`, when given, receives the transform above
    /// each hit accepted in it. `node` is one that [`WalkCx::packet_nodes`] takes.
    fn descend(
        &self,
        node: u32,
        xf: Option<Transform>,
        lanes: &[usize],
        q: &mut [QueryState],
        out_xf: Option<&mut [Option<Transform>]>,
        wide: bool,
    ) {
        let n = &self.ctx.nodes[node as usize];
        let ray_type = q[lanes[0]].ray.ray_type;
        if !visible(n.ray_mask, ray_type) {
            return;
        }
        match &n.kind {
            NodeKind::Transform { matrix, child } => {
                if let Some(c) = child {
                    self.descend(c.0, Some(push(xf, matrix)), lanes, q, out_xf, wide);
                }
            }
            NodeKind::GeometryGroup { children, accel } => {
                let acc = &self.ctx.accels[accel.index()];
                let Some(tris) = acc.built.as_ref().and_then(|b| b.triangles()) else {
                    return;
                };
                let g = GroupCx {
                    host: self,
                    children,
                    prims: &acc.prims,
                    ray_type,
                    xf,
                };
                self.leaf_lanes(&g, tris, lanes, q, out_xf, wide);
            }
            NodeKind::Group { children, accel } => {
                if let Some(bvh) = self.ctx.accels[accel.index()].built.as_ref() {
                    self.group_rounds(bvh, children, xf, lanes, q, out_xf);
                }
            }
            NodeKind::Selector { .. } => {
                unreachable!("packet_nodes takes no Selector")
            }
        }
    }

    /// The GeometryGroup of `g` for the queries of `lanes`: in place when they are all of
    /// `q` and have no hit yet, else gathered, with their hits cleared so that a hit after
    /// the traversal is one this group accepted.
    fn leaf_lanes(
        &self,
        g: &GroupCx,
        tris: &TriBvh,
        lanes: &[usize],
        q: &mut [QueryState],
        out_xf: Option<&mut [Option<Transform>]>,
        wide: bool,
    ) {
        if lanes.len() == q.len() && q.iter().all(|q| q.hit.is_none()) {
            self.traverse_lanes(g, tris, q, wide);
            if let Some(t) = out_xf {
                for (x, q) in t.iter_mut().zip(q.iter()) {
                    if q.hit.is_some() {
                        *x = g.xf;
                    }
                }
            }
            return;
        }
        let m = lanes.len();
        let mut sub: [QueryState; PACKET] = std::array::from_fn(|j| QueryState {
            hit: None,
            ..q[lanes[j.min(m - 1)]]
        });
        self.traverse_lanes(g, tris, &mut sub[..m], wide);
        let mut out_xf = out_xf;
        for (s, &l) in sub[..m].iter().zip(lanes) {
            if s.hit.is_some() {
                q[l].hit = s.hit;
                q[l].tmax = s.tmax;
                if let Some(t) = out_xf.as_deref_mut() {
                    t[l] = g.xf;
                }
            }
        }
    }

    /// Traverses `tris` under `g`'s transforms for every lane of `q` (at most [`PACKET`]),
    /// each against its closest hit so far, as the walk's GeometryGroup does: one packet,
    /// or one ray at a time when packets are off or there is one lane.
    fn traverse_lanes(&self, g: &GroupCx, tris: &TriBvh, q: &mut [QueryState], wide: bool) {
        let object = |q: &QueryState| {
            let r = match &g.xf {
                Some(t) => transform_ray(&q.ray, t),
                None => q.ray,
            };
            Ray { tmax: q.tmax, ..r }
        };
        if !self.packets || q.len() == 1 {
            for q in q.iter_mut() {
                let r = object(q);
                let mut c = PlainCandidates {
                    g,
                    q,
                    stopped: false,
                };
                traverse_triangles(tris, self, &r, &mut c);
            }
            return;
        }
        let n = q.len();
        let rays: [Ray; PACKET] = std::array::from_fn(|l| object(&q[l.min(n - 1)]));
        let active = (1u32 << n) - 1;
        let mut c = PlainPacket { g, q };
        if wide {
            let r64: [Ray64; PACKET] = std::array::from_fn(|l| Ray64 {
                org: rays[l].origin,
                dir: rays[l].direction,
                tmin: rays[l].tmin,
                tmax: rays[l].tmax,
            });
            tris.traverse_packet_f64(&r64, active, &mut c);
        } else {
            let r32: [Ray32; PACKET] = std::array::from_fn(|l| ray32(&rays[l]));
            tris.traverse_packet_with(self.kernel, self.test, &r32, active, &mut c);
        }
    }

    /// A Group (of f32 rays) for the queries of `lanes`, round by round: each live lane's
    /// box walk, started with its ray in the Group's space, yields its next child against
    /// its closest hit so far, and the lanes that reached the same child go on into it
    /// together ([`WalkCx::descend`]). An any-hit query stops at its first hit.
    fn group_rounds(
        &self,
        bvh: &Bvh,
        children: &[NodeHandle],
        xf: Option<Transform>,
        lanes: &[usize],
        q: &mut [QueryState],
        mut out_xf: Option<&mut [Option<Transform>]>,
    ) {
        let mut walks = take_box_walks();
        let mut walking = 0u32;
        for &l in lanes {
            let r = match &xf {
                Some(t) => transform_ray(&q[l].ray, t),
                None => q[l].ray,
            };
            // A NaN ray enters nothing (as `Bvh::traverse` has it).
            if !r.can_hit() {
                continue;
            }
            if walks.len() <= l {
                walks.resize_with(l + 1, || BoxWalk::new(&r));
            }
            walks[l].restart(&r);
            walking |= 1 << l;
        }
        while walking != 0 {
            let mut next = [0u32; PACKET];
            let mut live = 0u32;
            for &l in lanes {
                if walking >> l & 1 == 0 {
                    continue;
                }
                match walks[l].next(bvh, q[l].tmax) {
                    Some(k) => {
                        next[l] = k;
                        live |= 1 << l;
                    }
                    None => walking &= !(1 << l),
                }
            }
            while live != 0 {
                let child = next[live.trailing_zeros() as usize];
                let mut sub = [0usize; PACKET];
                let mut m = 0;
                for &l in lanes {
                    if live >> l & 1 == 1 && next[l] == child {
                        sub[m] = l;
                        m += 1;
                        live &= !(1 << l);
                    }
                }
                let Some(c) = children.get(child as usize) else {
                    continue;
                };
                self.descend(c.0, xf, &sub[..m], q, out_xf.as_deref_mut(), false);
                for &l in &sub[..m] {
                    // An any-hit query ends at its first hit, as the walk's does.
                    if q[l].any && q[l].hit.is_some() {
                        walking &= !(1 << l);
                    }
                }
            }
        }
        give_box_walks(walks);
    }

    /// Per node, which rays its subgraph takes as packets, worked out once per walk
    /// context: a built triangle-only GeometryGroup takes any; a Transform what its child
    /// takes (any, with none); a built Group with box nodes f32 rays, if all its children
    /// take them; anything else (and a cycle) none.
    pub(crate) fn packet_nodes(&self) -> &[PacketNode] {
        self.packet_nodes.get_or_init(|| {
            subgraph_rule(
                self.ctx,
                PacketNode::Walk,
                PacketNode::Any,
                PacketNode::F32,
                |built, _| match built {
                    Some(b) if b.triangles().is_some() => PacketNode::Any,
                    _ => PacketNode::Walk,
                },
            )
        })
    }
}

/// Per node, a rule's verdict on its subgraph, children first: `leaf` gives a
/// GeometryGroup's (from its structure, `None` if not built, and its children); a
/// Transform takes its child's (`empty` with none); a built Group with box nodes the least
/// of `group` and its children's; anything else (a Selector, a Group without box nodes, a
/// node on a cycle) `walk`, the least of all.
pub(crate) fn subgraph_rule<T: Copy + Ord>(
    ctx: &crate::Context,
    walk: T,
    empty: T,
    group: T,
    leaf: impl Fn(Option<&Bvh>, &[crate::InstanceHandle]) -> T,
) -> Vec<T> {
    let nodes = &ctx.nodes;
    // None: not worked out yet; a node on the way down counts as `walk` until done.
    let mut memo: Vec<Option<T>> = vec![None; nodes.len()];
    for root in 0..nodes.len() {
        // Children first, with an explicit stack (graphs may be deep).
        let mut stack = vec![(root, false)];
        while let Some((i, expanded)) = stack.pop() {
            if memo[i].is_some() && !expanded {
                continue;
            }
            let kids: Vec<usize> = match &nodes[i].kind {
                NodeKind::Transform { child, .. } => child.iter().map(|c| c.index()).collect(),
                NodeKind::Group { children, .. } => children.iter().map(|c| c.index()).collect(),
                _ => Vec::new(),
            };
            if !expanded {
                memo[i] = Some(walk);
                stack.push((i, true));
                stack.extend(
                    kids.iter()
                        .filter(|&&k| memo.get(k) == Some(&None))
                        .map(|&k| (k, false)),
                );
                continue;
            }
            let of = |k: usize| memo.get(k).copied().flatten().unwrap_or(walk);
            memo[i] = Some(match &nodes[i].kind {
                NodeKind::GeometryGroup { accel, children } => {
                    leaf(ctx.accels[accel.index()].built.as_ref(), children)
                }
                NodeKind::Transform { child, .. } => child.map_or(empty, |c| of(c.index())),
                NodeKind::Group { accel, .. } => match ctx.accels[accel.index()].built.as_ref() {
                    Some(b) if b.walks_boxes() => kids.iter().map(|&k| of(k)).fold(group, Ord::min),
                    _ => walk,
                },
                NodeKind::Selector { .. } => walk,
            });
        }
    }
    memo.into_iter().map(|m| m.unwrap_or(walk)).collect()
}
