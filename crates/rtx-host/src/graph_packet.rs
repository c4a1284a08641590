//! Queries with no hooks straight from triangle BVHs, a packet at a time, from a root that
//! is a triangle-only GeometryGroup, a chain of Transforms above one, or a Group whose
//! children are such chains.
//!
//! Each ray's answer, and the transform above its hit, is what [`WalkCx::walk`] gives it
//! alone: a chain's rays are moved into object space by the walk's own `transform_ray`;
//! under a Group every lane runs its own walk of the Group's boxes ([`BoxWalk`]) against
//! its own closest hit so far, so it enters the same children in the same order as its
//! walk would, and each round the lanes that enter the same child traverse it as one
//! packet, which answers each lane as the single-ray kernel would. Lanes of a coherent
//! packet enter the same children, so instancing costs a box walk per lane and a
//! transform per child, not a walk with hooks per lane.

use crate::accel::BoxWalk;
use crate::context::NodeKind;
use crate::traverse::{
    push, ray32, traverse_triangles, visible, GroupCx, PlainCandidates, PlainPacket, QueryHit,
    QueryState, WalkCx,
};
use crate::{Ray, Transform, PACKET};
use rtx_bvh::{Ray32, Ray64, TriBvh};
use rtx_core::transform_ray;
use rtx_ir::ScalarType;

thread_local! {
    /// The box walks of a packet under a Group, kept so that their stacks are set up once
    /// per thread.
    static BOX_WALKS: std::cell::RefCell<Vec<BoxWalk>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Where a ray of one type entering a node reaches triangles with no hooks.
// Made once per child a packet enters and used at once: boxing it would allocate.
#[allow(clippy::large_enum_variant)]
pub(crate) enum Reach<'w, 'a> {
    /// Nothing under it (the ray type does not see a node on the way, or a Transform has
    /// no child).
    Nothing,
    /// A triangle-only GeometryGroup, with the product of the Transforms above it.
    Triangles {
        g: GroupCx<'w, 'a>,
        tris: &'w TriBvh,
    },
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
    /// f32 or all f64 (an f64 launch widens f32 rays), and `root` is a triangle-only
    /// GeometryGroup, Transforms above one, or (for f32 rays) a Group of such chains; then
    /// ask [`WalkCx::walk`], whose answers these are. `transforms` (as long as `out`),
    /// when given, receives the product of the Transforms above each lane's hit.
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
        let is_group = matches!(
            self.ctx.nodes.get(root as usize).map(|n| &n.kind),
            Some(NodeKind::Group { .. })
        );
        let mut transforms = transforms;
        if is_group {
            if wide || !self.group_rounds(root, &mut q[..n], transforms.as_deref_mut()) {
                return false;
            }
        } else {
            match self.reach(root, first.ray_type) {
                None => return false,
                Some(Reach::Nothing) => {
                    if let Some(t) = transforms {
                        t.fill(None);
                    }
                }
                Some(Reach::Triangles { g, tris }) => {
                    self.traverse_lanes(&g, tris, &mut q[..n], wide);
                    if let Some(t) = transforms {
                        for (x, q) in t.iter_mut().zip(&q[..n]) {
                            *x = if q.hit.is_some() { g.xf } else { None };
                        }
                    }
                }
            }
        }
        for (o, q) in out.iter_mut().zip(&q) {
            *o = q.hit;
        }
        true
    }

    /// Where rays of type `ray_type` entering `node` (at the root, under no Transform)
    /// reach triangles with no hooks; `None` unless `node` is a chain of Transforms into a
    /// built triangle-only GeometryGroup.
    pub(crate) fn reach(&self, mut node: u32, ray_type: u32) -> Option<Reach<'_, 'a>> {
        let mut xf = None;
        // A chain visits each node at most once; a longer one is a cycle, which the walk
        // reports.
        for _ in 0..=self.ctx.nodes.len() {
            let n = self.ctx.nodes.get(node as usize)?;
            if !visible(n.ray_mask, ray_type) {
                return Some(Reach::Nothing);
            }
            match &n.kind {
                NodeKind::Transform { matrix, child } => {
                    let Some(c) = child else {
                        return Some(Reach::Nothing);
                    };
                    xf = Some(push(xf, matrix));
                    node = c.0;
                }
                NodeKind::GeometryGroup { children, accel } => {
                    let acc = &self.ctx.accels[accel.index()];
                    let tris = acc.built.as_ref()?.triangles()?;
                    let g = GroupCx {
                        host: self,
                        children,
                        prims: &acc.prims,
                        ray_type,
                        xf,
                    };
                    return Some(Reach::Triangles { g, tris });
                }
                _ => return None,
            }
        }
        None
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

    /// The f32 queries `q` from the Group `root`, round by round: each live lane's box walk
    /// yields its next child against its closest hit so far, and the lanes that reached
    /// the same child traverse it together ([`WalkCx::traverse_lanes`]); `xf`, when given,
    /// receives the transforms above the lanes' hits. `false` (and nothing decided) when
    /// the Group is not built, walks no boxes, or has a child that is not a chain.
    fn group_rounds(
        &self,
        root: u32,
        q: &mut [QueryState],
        mut xf: Option<&mut [Option<Transform>]>,
    ) -> bool {
        let Some(NodeKind::Group { children, accel }) =
            self.ctx.nodes.get(root as usize).map(|n| &n.kind)
        else {
            return false;
        };
        let Some(bvh) = self.ctx.accels[accel.index()].built.as_ref() else {
            return false;
        };
        if !bvh.walks_boxes() || !self.chain_groups()[root as usize] {
            return false;
        }
        if let Some(t) = xf.as_deref_mut() {
            t.fill(None);
        }
        let ray_type = q[0].ray.ray_type;
        if !visible(self.ctx.nodes[root as usize].ray_mask, ray_type) {
            return true;
        }
        let mut walks = BOX_WALKS.with(|w| std::mem::take(&mut *w.borrow_mut()));
        // A NaN ray enters nothing (as `Bvh::traverse` has it).
        if walks.len() < q.len() {
            walks.resize_with(q.len(), || BoxWalk::new(&q[0].ray));
        }
        let mut walking = 0u32;
        for (l, (q, w)) in q.iter().zip(&mut walks).enumerate() {
            if q.ray.can_hit() {
                w.restart(&q.ray);
                walking |= 1 << l;
            }
        }
        self.rounds(bvh, children, q, xf, &mut walks, walking);
        BOX_WALKS.with(|w| *w.borrow_mut() = walks);
        true
    }

    /// [`WalkCx::group_rounds`]' rounds for the lanes of `walking`, whose walks have
    /// started.
    fn rounds(
        &self,
        bvh: &crate::accel::Bvh,
        children: &[crate::NodeHandle],
        q: &mut [QueryState],
        mut xf: Option<&mut [Option<Transform>]>,
        walks: &mut [BoxWalk],
        mut walking: u32,
    ) {
        let ray_type = q[0].ray.ray_type;
        while walking != 0 {
            let mut next = [0u32; PACKET];
            let mut live = 0u32;
            for l in 0..q.len() {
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
                let mut lanes = [0usize; PACKET];
                let mut m = 0;
                for (l, &k) in next.iter().enumerate().take(q.len()) {
                    if live >> l & 1 == 1 && k == child {
                        lanes[m] = l;
                        m += 1;
                        live &= !(1 << l);
                    }
                }
                let Some(c) = children.get(child as usize) else {
                    continue;
                };
                let Some(Reach::Triangles { g, tris }) = self.reach(c.0, ray_type) else {
                    continue;
                };
                // The lanes' states, with no hit, so that a hit afterwards is one this
                // child accepted.
                let mut sub: [QueryState; PACKET] = std::array::from_fn(|j| QueryState {
                    hit: None,
                    ..q[lanes[j.min(m - 1)]]
                });
                self.traverse_lanes(&g, tris, &mut sub[..m], false);
                for (s, &l) in sub[..m].iter().zip(&lanes[..m]) {
                    if s.hit.is_some() {
                        q[l].hit = s.hit;
                        q[l].tmax = s.tmax;
                        if let Some(t) = xf.as_deref_mut() {
                            t[l] = g.xf;
                        }
                        // An any-hit query ends at its first hit, as the walk's does.
                        if s.any {
                            walking &= !(1 << l);
                        }
                    }
                }
            }
        }
    }

    /// [`WalkCx::chain_groups`]: per node, whether it is a Group whose children are all
    /// chains ([`WalkCx::reach`] for a ray that every mask lets through).
    fn chain_groups(&self) -> &[bool] {
        self.chain_groups.get_or_init(|| {
            self.ctx
                .nodes
                .iter()
                .map(|n| match &n.kind {
                    NodeKind::Group { children, .. } => {
                        children.iter().all(|c| self.reach(c.0, u32::MAX).is_some())
                    }
                    _ => false,
                })
                .collect()
        })
    }
}
