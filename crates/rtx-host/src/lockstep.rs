//! Queries of a lane group whose candidates are decided together. Each lane's ray walks
//! the graph on its own: through Transforms, the boxes of Groups ([`BoxWalk`]), and the
//! structure of each GeometryGroup it enters (a triangle BVH with [`rtx_bvh::RayWalk`],
//! the box nodes over programmable primitives, triangles or both with [`BoxWalk`]). In a
//! Group the lanes that entered the same child go on into it together, and in a
//! GeometryGroup, round by round, every lane that has reached a candidate hands it to the
//! [`RoundHooks`] at once, so a compiled backend runs an any hit or intersection program
//! once per round for all those lanes (a lane mask) instead of once per lane and
//! candidate.
//!
//! Each lane meets the candidates that [`WalkCx::walk`] would hand its hooks, in the same
//! order, with the same ray and transform, and decides them by the same protocol
//! ([`QueryState::take`], [`QueryState::reported`]), so every answer and every program's
//! effect on a lane is the one its query alone would have. Roots whose subgraph holds a
//! Selector, or a structure built with quality `none` (no box nodes), are refused
//! ([`WalkCx::lockstep_nodes`]) before any program runs, and so are f64 rays (their boxes
//! are culled in f64, these walks' in f32).

use crate::accel::{BoxWalk, Bvh};
use crate::context::NodeKind;
use crate::graph_packet::{give_box_walks, subgraph_rule, take_box_walks};
use crate::traverse::{push, ray32, verdict, visible, GroupCx, QueryHit, QueryState, WalkCx};
use crate::triangle::ShearedRay;
use crate::{
    AnyHit, Flow, GeometryKind, NodeHandle, ProgrammableCandidate, Ray, Reported, Transform, PACKET,
};
use rtx_bvh::{RayWalk, TriBvh, Verdict};
use rtx_core::transform_ray;
use rtx_ir::ScalarType;

/// Decides a round of candidates of lanes in lockstep ([`WalkCx::lockstep_rays`]).
pub trait RoundHooks {
    /// `cands[l]` is lane `l`'s candidate this round (within its interval) and the closest
    /// distance it has accepted so far, `None` for a lane with none; writes each decision
    /// to `out[l]`. The round's candidates are all of one GeometryGroup: `rays[l]` is lane
    /// `l`'s ray in its space (as [`crate::QueryHooks::triangle`] is given it), which is
    /// the world-space ray itself when `transform` (the product of the Transforms above
    /// the group) is `None`.
    fn triangles(
        &mut self,
        cands: &[Option<(QueryHit, f64)>; PACKET],
        rays: &[Option<Ray>; PACKET],
        transform: Option<&Transform>,
        out: &mut [AnyHit; PACKET],
    );
    /// `cands[l]` is lane `l`'s programmable primitive this round (its ray in the
    /// primitive's object space) and the closest distance so far, `None` for a lane with
    /// none; writes what each lane's intersection program reported to `out[l]`. A lane
    /// whose program failed is the hooks' to record: it reports a termination.
    fn programmable(
        &mut self,
        cands: &[Option<(ProgrammableCandidate, f64)>; PACKET],
        out: &mut [Reported; PACKET],
    );
}

thread_local! {
    /// The triangle walks of a lane group, kept so that their stacks are allocated once per
    /// thread.
    static WALKS: std::cell::RefCell<Vec<RayWalk>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A lane group's queries in lockstep.
struct Lockstep<'h> {
    q: [QueryState; PACKET],
    /// The lanes whose query has ended (a termination).
    done: u32,
    /// The transform above each lane's closest hit so far, when the caller asked for them.
    xf: Option<[Option<Transform>; PACKET]>,
    hooks: &'h mut dyn RoundHooks,
}

impl Lockstep<'_> {
    /// Lane `l`'s closest hit so far lies under `xf`.
    fn hit_under(&mut self, l: usize, xf: &Option<Transform>) {
        if let Some(x) = &mut self.xf {
            x[l] = *xf;
        }
    }

    /// Lane `l`'s ray in the space under `xf`, with its interval's original end (as the
    /// walk hands it to hooks).
    fn object_ray(&self, l: usize, xf: &Option<Transform>) -> Ray {
        match xf {
            Some(t) => transform_ray(&self.q[l].ray, t),
            None => self.q[l].ray,
        }
    }
}

fn bit(l: usize) -> u32 {
    1 << l
}

impl WalkCx<'_> {
    /// Closest-hit queries for up to [`PACKET`] rays from `root`, their candidates decided
    /// round by round by `hooks` (see the module comment); `out_xf`, when given, receives
    /// the product of the Transforms above each lane's hit. `false` (and nothing run)
    /// unless the rays are f32 rays of one ray type and [`WalkCx::lockstep_nodes`] takes
    /// `root`; then ask [`WalkCx::walk`] with per-lane hooks.
    pub fn lockstep_rays(
        &self,
        root: u32,
        rays: &[Ray],
        hooks: &mut dyn RoundHooks,
        out: &mut [Option<QueryHit>],
        out_xf: Option<&mut [Option<Transform>]>,
    ) -> bool {
        let Some(first) = rays.first() else {
            return false;
        };
        if out.len() != rays.len()
            || rays.len() > PACKET
            || out_xf.as_ref().is_some_and(|t| t.len() != rays.len())
            || rays.iter().any(|r| r.ray_type != first.ray_type)
            || self.rays_f64
            || rays.iter().any(|r| r.precision == ScalarType::F64)
            || self.lockstep_nodes().get(root as usize) != Some(&true)
        {
            return false;
        }
        let n = rays.len();
        let mut st = Lockstep {
            q: [QueryState::new(first, false); PACKET],
            done: 0,
            xf: out_xf.is_some().then_some([None; PACKET]),
            hooks,
        };
        for (q, r) in st.q.iter_mut().zip(rays).skip(1) {
            *q = QueryState::new(r, false);
        }
        let lanes: [usize; PACKET] = std::array::from_fn(|l| l);
        self.lock_node(root, None, &lanes[..n], &mut st);
        for (o, q) in out.iter_mut().zip(&st.q) {
            *o = q.hit;
        }
        if let (Some(t), Some(xf)) = (out_xf, &st.xf) {
            for (l, t) in t.iter_mut().enumerate() {
                *t = st.q[l].hit.and(xf[l]);
            }
        }
        true
    }

    /// Per node, whether its subgraph takes lane groups in lockstep: Transforms, Groups
    /// with box nodes, and built GeometryGroups with a triangle BVH or box nodes. Worked
    /// out once per walk context.
    pub(crate) fn lockstep_nodes(&self) -> &[bool] {
        self.lockstep_nodes.get_or_init(|| {
            let ctx = self.ctx;
            subgraph_rule(ctx, false, true, true, |built, _| match built {
                Some(b) => b.triangles().is_some() || b.walks_boxes(),
                None => false,
            })
        })
    }

    /// The subgraph of `node` (under `xf`, the product of the Transforms above it) for the
    /// lanes of `lanes` whose queries go on, as the walk traverses it for each.
    fn lock_node(&self, node: u32, xf: Option<Transform>, lanes: &[usize], st: &mut Lockstep) {
        let mut live = [0usize; PACKET];
        let mut m = 0;
        for &l in lanes.iter().filter(|&&l| st.done & bit(l) == 0) {
            live[m] = l;
            m += 1;
        }
        let lanes = &live[..m];
        let Some(&first) = lanes.first() else {
            return;
        };
        let n = &self.ctx.nodes[node as usize];
        let ray_type = st.q[first].ray.ray_type;
        if !visible(n.ray_mask, ray_type) {
            return;
        }
        let built = |a: &crate::AccelHandle| self.ctx.accels[a.index()].built.as_ref();
        match &n.kind {
            NodeKind::Transform { matrix, child } => {
                if let Some(c) = child {
                    self.lock_node(c.0, Some(push(xf, matrix)), lanes, st);
                }
            }
            NodeKind::Group { children, accel } => {
                if let Some(bvh) = built(accel) {
                    self.lock_group(bvh, children, xf, lanes, st);
                }
            }
            NodeKind::GeometryGroup { children, accel } => {
                let Some(b) = built(accel) else { return };
                let g = GroupCx {
                    host: self,
                    children,
                    prims: &self.ctx.accels[accel.index()].prims,
                    ray_type,
                    xf,
                };
                match b.triangles() {
                    Some(tris) => self.lock_triangles(&g, tris, lanes, st),
                    None => self.lock_boxes(&g, b, lanes, st),
                }
            }
            NodeKind::Selector { .. } => unreachable!("lockstep_nodes takes no Selector"),
        }
    }

    /// A Group: each lane's box walk, with its ray in the Group's space, yields its next
    /// child against its closest hit so far, and the lanes that reached the same child go
    /// on into it together, until each lane's walk ends or its query does.
    fn lock_group(
        &self,
        bvh: &Bvh,
        children: &[NodeHandle],
        xf: Option<Transform>,
        lanes: &[usize],
        st: &mut Lockstep,
    ) {
        let mut walks = take_box_walks();
        let mut walking = 0u32;
        for &l in lanes {
            let r = st.object_ray(l, &xf);
            // A NaN ray enters nothing (as `Bvh::traverse` has it).
            if !r.can_hit() {
                continue;
            }
            if walks.len() <= l {
                walks.resize_with(l + 1, || BoxWalk::new(&r));
            }
            walks[l].restart(&r);
            walking |= bit(l);
        }
        while walking != 0 {
            let mut next = [0u32; PACKET];
            let mut live = 0u32;
            for &l in lanes {
                if walking & bit(l) == 0 {
                    continue;
                }
                match walks[l].next(bvh, st.q[l].tmax) {
                    Some(k) => {
                        next[l] = k;
                        live |= bit(l);
                    }
                    None => walking &= !bit(l),
                }
            }
            while live != 0 {
                let child = next[live.trailing_zeros() as usize];
                let mut sub = [0usize; PACKET];
                let mut m = 0;
                for &l in lanes {
                    if live & bit(l) != 0 && next[l] == child {
                        sub[m] = l;
                        m += 1;
                        live &= !bit(l);
                    }
                }
                if let Some(c) = children.get(child as usize) {
                    self.lock_node(c.0, xf, &sub[..m], st);
                }
            }
            walking &= !st.done;
        }
        give_box_walks(walks);
    }

    /// A triangle-only GeometryGroup: each lane's walk of its triangle BVH, round by round.
    fn lock_triangles(&self, g: &GroupCx, tris: &TriBvh, lanes: &[usize], st: &mut Lockstep) {
        // Taken out of the thread's pool for the call, so that a nested query (from a
        // program the hooks run) gets walks of its own.
        let mut walks = WALKS.with(|w| std::mem::take(&mut *w.borrow_mut()));
        walks.resize_with(PACKET, RayWalk::default);
        let mut rays = [None; PACKET];
        let mut walking = 0u32;
        for &l in lanes {
            let r = st.object_ray(l, &g.xf);
            let start = Ray {
                tmax: st.q[l].tmax,
                ..r
            };
            walks[l].start_with(tris, self.kernel, self.test, &ray32(&start), false);
            rays[l] = Some(r);
            walking |= bit(l);
        }
        let mut cands: [Option<(QueryHit, f64)>; PACKET] = [None; PACKET];
        let mut decisions = [AnyHit::Accept; PACKET];
        loop {
            // Each lane walks to its next candidate within its interval; the others (a ray
            // type that does not see the instance, a distance outside the interval) are
            // decided on the way, as `QueryState::take` would decide them.
            let mut round = 0u32;
            for &l in lanes {
                cands[l] = None;
                if walking & bit(l) == 0 {
                    continue;
                }
                let q = &st.q[l];
                loop {
                    let Some((p, h)) = walks[l].next(tris) else {
                        walking &= !bit(l);
                        break;
                    };
                    match g.candidate(p, &h) {
                        Some(c) if rtx_core::Candidacy::new(q.ray.tmin, q.tmax).potential(c.t) => {
                            cands[l] = Some((c, q.tmax));
                            round |= bit(l);
                            break;
                        }
                        _ => walks[l].decide(Verdict::Ignore),
                    }
                }
            }
            if round == 0 {
                break;
            }
            st.hooks
                .triangles(&cands, &rays, g.xf.as_ref(), &mut decisions);
            for &l in lanes {
                let Some((c, _)) = cands[l] else { continue };
                let d = decisions[l];
                let taken = st.q[l].take(c, |_| d);
                if taken.1 {
                    st.hit_under(l, &g.xf);
                }
                if taken.0 == Flow::Terminate {
                    st.done |= bit(l);
                }
                walks[l].decide(verdict(taken));
            }
            walking &= !st.done;
        }
        WALKS.with(|w| *w.borrow_mut() = walks);
    }

    /// A GeometryGroup over box nodes (programmable primitives, triangles, or both): each
    /// lane's walk of the boxes, round by round, as `Bvh::traverse` hands the walk its
    /// primitives. A round's triangle candidates go to [`RoundHooks::triangles`], its
    /// programmable ones to [`RoundHooks::programmable`].
    fn lock_boxes(&self, g: &GroupCx, built: &Bvh, lanes: &[usize], st: &mut Lockstep) {
        let mut walks = take_box_walks();
        let mut rays = [None; PACKET];
        // Each lane's sheared ray, set up at its first triangle in the group (it depends on
        // the ray alone), so that a group of programmable primitives sets up none.
        let mut sheared: [Option<Option<ShearedRay>>; PACKET] = [None; PACKET];
        let mut walking = 0u32;
        for &l in lanes {
            let r = st.object_ray(l, &g.xf);
            // As `Bvh::traverse`: a NaN ray would enter every box.
            if !r.can_hit() {
                continue;
            }
            if walks.len() <= l {
                walks.resize_with(l + 1, || BoxWalk::new(&r));
            }
            walks[l].restart(&r);
            rays[l] = Some(r);
            walking |= bit(l);
        }
        let mut tris: [Option<(QueryHit, f64)>; PACKET] = [None; PACKET];
        let mut progs: [Option<(ProgrammableCandidate, f64)>; PACKET] = [None; PACKET];
        let mut decisions = [AnyHit::Accept; PACKET];
        let mut reported = [Reported::default(); PACKET];
        loop {
            let (mut tri_round, mut prog_round) = (0u32, 0u32);
            for &l in lanes {
                (tris[l], progs[l]) = (None, None);
                if walking & bit(l) == 0 {
                    continue;
                }
                let Some(ray) = &rays[l] else { continue };
                let q = &st.q[l];
                loop {
                    let Some(p) = walks[l].next(built, q.tmax) else {
                        walking &= !bit(l);
                        break;
                    };
                    let (slot, primitive) = g.prims[p as usize];
                    let Some((instance, _, geo)) = g.instance(slot) else {
                        continue;
                    };
                    match &geo.kind {
                        GeometryKind::Programmable { intersection, .. } => {
                            let c = ProgrammableCandidate {
                                intersection: *intersection,
                                primitive,
                                instance,
                                ray: *ray,
                                transform: g.xf,
                            };
                            progs[l] = Some((c, q.tmax));
                            prog_round |= bit(l);
                            break;
                        }
                        GeometryKind::Triangles(mesh) => {
                            let Some(tri) = mesh.indices.get(primitive as usize) else {
                                continue;
                            };
                            let p = tri.map(|i| &mesh.vertices[i as usize]);
                            let shear = sheared[l].get_or_insert_with(|| {
                                let f = |v: [f64; 3]| v.map(|x| x as f32);
                                ShearedRay::new(f(ray.origin), f(ray.direction))
                            });
                            let Some(h) = self.box_triangle(ray, shear.as_ref(), p, q.tmax) else {
                                continue;
                            };
                            let c = QueryHit {
                                t: h.t,
                                primitive,
                                instance,
                                barycentrics: [h.b1, h.b2],
                                material: mesh.material(primitive),
                            };
                            // As `QueryState::take`: a hit outside the interval is no
                            // candidate.
                            if rtx_core::Candidacy::new(q.ray.tmin, q.tmax).potential(c.t) {
                                tris[l] = Some((c, q.tmax));
                                tri_round |= bit(l);
                                break;
                            }
                        }
                    }
                }
            }
            if tri_round == 0 && prog_round == 0 {
                break;
            }
            if tri_round != 0 {
                st.hooks
                    .triangles(&tris, &rays, g.xf.as_ref(), &mut decisions);
            }
            if prog_round != 0 {
                st.hooks.programmable(&progs, &mut reported);
            }
            for &l in lanes {
                let flow = if let Some((c, _)) = tris[l] {
                    let d = decisions[l];
                    let taken = st.q[l].take(c, |_| d);
                    if taken.1 {
                        st.hit_under(l, &g.xf);
                    }
                    taken.0
                } else if let Some((c, _)) = progs[l] {
                    if reported[l].hit.is_some() {
                        st.hit_under(l, &g.xf);
                    }
                    st.q[l].reported(c.primitive, c.instance, reported[l])
                } else {
                    continue;
                };
                if flow == Flow::Terminate {
                    st.done |= bit(l);
                }
            }
            walking &= !st.done;
        }
        give_box_walks(walks);
    }
}
