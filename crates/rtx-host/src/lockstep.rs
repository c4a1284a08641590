//! Queries of a lane group whose candidates are decided together: each lane's ray walks the
//! structure of a GeometryGroup on its own (the triangle BVH with [`rtx_bvh::RayWalk`],
//! the nodes over programmable primitives' boxes with [`BoxWalk`]), and in each round
//! every lane that has reached a candidate hands it to the [`RoundHooks`] at once, so a
//! compiled backend runs an any hit or intersection program once per round for all those
//! lanes (a lane mask) instead of once per lane and candidate.
//!
//! Each lane meets the candidates that [`WalkCx::walk`] would hand its hooks, in the same
//! order, and decides them by the same protocol ([`QueryState::take`]), so every answer and
//! every program's effect on a lane is the one its query alone would have.

use crate::accel::BoxWalk;
use crate::traverse::{ray32, verdict, QueryHit, QueryState, WalkCx};
use crate::{AnyHit, GeometryKind, ProgrammableCandidate, Ray, Reported, PACKET};
use rtx_bvh::{RayWalk, Verdict};

/// Decides a round of candidates of lanes in lockstep ([`WalkCx::lockstep_rays`]).
pub trait RoundHooks {
    /// `cands[l]` is lane `l`'s candidate this round (within its interval) and the closest
    /// distance it has accepted so far, `None` for a lane with none; writes each decision to
    /// `out[l]`. The rays are in world space, which is the group's object space.
    fn triangles(&mut self, cands: &[Option<(QueryHit, f64)>; PACKET], out: &mut [AnyHit; PACKET]);
    /// `cands[l]` is lane `l`'s programmable primitive this round and the closest distance
    /// so far, `None` for a lane with none; writes what each lane's intersection program
    /// reported to `out[l]`. A lane whose program failed is the hooks' to record: it
    /// reports a termination.
    fn programmable(
        &mut self,
        cands: &[Option<(ProgrammableCandidate, f64)>; PACKET],
        out: &mut [Reported; PACKET],
    );
}

thread_local! {
    /// The walks of a lane group, kept so that their stacks are allocated once per thread.
    static WALKS: std::cell::RefCell<Vec<RayWalk>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl WalkCx<'_> {
    /// Closest-hit queries for up to [`PACKET`] rays from `root`, their candidates decided
    /// round by round by `hooks` (see the module comment). `false` (and `out` untouched)
    /// unless `root` is a GeometryGroup of triangles only or of programmable primitives
    /// only, and the rays are f32 rays of one ray type that see it; then ask
    /// [`WalkCx::walk`] with per-lane hooks.
    pub fn lockstep_rays(
        &self,
        root: u32,
        rays: &[Ray],
        hooks: &mut dyn RoundHooks,
        out: &mut [Option<QueryHit>],
    ) -> bool {
        if out.len() != rays.len() {
            return false;
        }
        if self.lockstep_programmable(root, rays, hooks, out) {
            return true;
        }
        let Some((g, tris)) = self.triangle_root(root, rays) else {
            return false;
        };
        // Taken out of the thread's pool for the call, so that a nested query (from a
        // program the hooks run) gets walks of its own.
        let mut walks = WALKS.with(|w| std::mem::take(&mut *w.borrow_mut()));
        walks.resize_with(PACKET, RayWalk::default);
        let mut q: [Option<QueryState>; PACKET] = [const { None }; PACKET];
        for (l, r) in rays.iter().enumerate() {
            walks[l].start_with(tris, self.kernel, self.test, &ray32(r), false);
            q[l] = Some(QueryState::new(r, false));
        }
        let mut cands: [Option<(QueryHit, f64)>; PACKET] = [None; PACKET];
        let mut decisions = [AnyHit::Accept; PACKET];
        loop {
            // Each lane walks to its next candidate within its interval; the others (a ray
            // type that does not see the instance, a distance outside the interval) are
            // decided on the way, as `QueryState::take` would decide them.
            let mut round = 0u32;
            for (l, w) in walks[..rays.len()].iter_mut().enumerate() {
                cands[l] = None;
                let Some(q) = &q[l] else { continue };
                while let Some((p, h)) = w.next(tris) {
                    match g.candidate(p, &h) {
                        Some(c) if rtx_core::Candidacy::new(q.ray.tmin, q.tmax).potential(c.t) => {
                            cands[l] = Some((c, q.tmax));
                            round |= 1 << l;
                            break;
                        }
                        _ => w.decide(Verdict::Ignore),
                    }
                }
            }
            if round == 0 {
                break;
            }
            hooks.triangles(&cands, &mut decisions);
            for l in 0..rays.len() {
                let (Some((c, _)), Some(q)) = (cands[l], q[l].as_mut()) else {
                    continue;
                };
                let d = decisions[l];
                walks[l].decide(verdict(q.take(c, |_| d)));
            }
        }
        for (o, q) in out.iter_mut().zip(&q) {
            *o = q.as_ref().and_then(|q| q.hit);
        }
        WALKS.with(|w| *w.borrow_mut() = walks);
        true
    }

    /// [`WalkCx::lockstep_rays`] over a GeometryGroup of programmable primitives only.
    fn lockstep_programmable(
        &self,
        root: u32,
        rays: &[Ray],
        hooks: &mut dyn RoundHooks,
        out: &mut [Option<QueryHit>],
    ) -> bool {
        let Some((g, built)) = self.group_root(root, rays) else {
            return false;
        };
        let programmable = |slot: &crate::InstanceHandle| {
            let geo = self.ctx.instance(*slot).geometry;
            matches!(
                self.ctx.geometry(geo).kind,
                GeometryKind::Programmable { .. }
            )
        };
        if !built.walks_boxes() || !g.children.iter().all(programmable) {
            return false;
        }
        let mut walks: [Option<BoxWalk>; PACKET] = [const { None }; PACKET];
        let mut q: [Option<QueryState>; PACKET] = [const { None }; PACKET];
        for (l, r) in rays.iter().enumerate() {
            // As `Bvh::traverse`: a NaN ray would enter every box.
            if r.can_hit() {
                walks[l] = Some(BoxWalk::new(r));
            }
            q[l] = Some(QueryState::new(r, false));
        }
        let mut cands: [Option<(ProgrammableCandidate, f64)>; PACKET] = [None; PACKET];
        let mut reported = [Reported::default(); PACKET];
        loop {
            let mut round = 0u32;
            for l in 0..rays.len() {
                cands[l] = None;
                let (Some(w), Some(q)) = (walks[l].as_mut(), q[l].as_ref()) else {
                    continue;
                };
                while let Some(p) = w.next(built, q.tmax) {
                    let (slot, primitive) = g.prims[p as usize];
                    let Some((instance, _, geo)) = g.instance(slot) else {
                        continue;
                    };
                    if let GeometryKind::Programmable { intersection, .. } = &geo.kind {
                        let c = ProgrammableCandidate {
                            intersection: *intersection,
                            primitive,
                            instance,
                            ray: q.ray,
                            transform: None,
                        };
                        cands[l] = Some((c, q.tmax));
                        round |= 1 << l;
                        break;
                    }
                }
                if cands[l].is_none() {
                    walks[l] = None;
                }
            }
            if round == 0 {
                break;
            }
            hooks.programmable(&cands, &mut reported);
            for l in 0..rays.len() {
                let (Some((c, _)), Some(q)) = (cands[l], q[l].as_mut()) else {
                    continue;
                };
                if q.reported(c.primitive, c.instance, reported[l]) == crate::Flow::Terminate {
                    walks[l] = None;
                }
            }
        }
        for (o, q) in out.iter_mut().zip(&q) {
            *o = q.as_ref().and_then(|q| q.hit);
        }
        true
    }
}
