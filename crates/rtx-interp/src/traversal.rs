//! The host's side of one `trace` ([`Traversal`]): a candidate primitive's intersection
//! program, a built-in triangle's hit offered through the same protocol, and a selector's
//! visit program, each run on the interpreter that traced the ray.

use super::*;

impl<'a> Traversal<'a> {
    /// The current closest distance (the ray's tmax shrinks as hits are accepted).
    pub fn tmax(&self) -> f64 {
        self.world_ray.tmax
    }

    /// Tests one candidate primitive: runs its intersection program, and the any hit
    /// programs of what it reports.
    pub fn candidate(&mut self, c: Candidate) -> Result<Flow, Trap> {
        let ray = match &c.transform {
            Some(t) => transform_ray(&self.world_ray, t),
            None => self.world_ray,
        };
        let mut st = IsectState {
            tr_ray: ray,
            candidate: c,
            protocol: Candidacy::new(ray.tmin, self.world_ray.tmax),
            pending_attrs: vec![None; self.interp.module.attributes.len()],
            closest: &mut self.closest,
            payload: self.payload,
            world_tmax: &mut self.world_ray.tmax,
        };
        let rcx = RayCx {
            ray: Some(ray),
            transform: c.transform,
            primitive: c.primitive,
            ..Default::default()
        };
        self.interp.exec(
            self.host,
            self.thread,
            c.intersection,
            &c.scope,
            &rcx,
            &mut Role::Intersection(&mut st),
            &[],
        )?;
        Ok(if st.protocol.terminated {
            Flow::Terminate
        } else {
            Flow::Continue
        })
    }

    /// Offers a hit the host computed itself (built-in triangles): the candidate protocol as
    /// if an intersection program had called `potential_intersection` with `hit.t`, stored
    /// `hit.attributes` and reported `hit.material`. Returns whether to go on, and whether
    /// the hit was kept as the closest.
    pub fn fixed_function_hit(&mut self, hit: FixedHit) -> Result<(Flow, bool), Trap> {
        let ray = match &hit.transform {
            Some(t) => transform_ray(&self.world_ray, t),
            None => self.world_ray,
        };
        let mut protocol = Candidacy::new(ray.tmin, self.world_ray.tmax);
        if !protocol.potential(hit.t) {
            return Ok((Flow::Continue, false));
        }
        let mut pending_attrs = vec![None; self.interp.module.attributes.len()];
        for (a, v) in hit.attributes {
            pending_attrs[a.index()] = Some(v.clone());
        }
        let mut st = IsectState {
            tr_ray: ray,
            candidate: Candidate {
                intersection: ProgId::new(0),
                primitive: hit.primitive,
                scope: hit.scope,
                materials: hit.materials,
                transform: hit.transform,
            },
            protocol,
            pending_attrs,
            closest: &mut self.closest,
            payload: self.payload,
            world_tmax: &mut self.world_ray.tmax,
        };
        let kept = self
            .interp
            .report(self.host, self.thread, &mut st, hit.material)?;
        let flow = if st.protocol.terminated {
            Flow::Terminate
        } else {
            Flow::Continue
        };
        Ok((flow, kept))
    }

    /// Runs a selector's visit program; each `visit` it executes calls `child`.
    pub fn visit(
        &mut self,
        program: ProgId,
        scope: Scope,
        transform: Option<Transform>,
        child: &mut dyn FnMut(&mut Traversal, u32) -> Result<Flow, Trap>,
    ) -> Result<Flow, Trap> {
        let ray = match &transform {
            Some(t) => transform_ray(&self.world_ray, t),
            None => self.world_ray,
        };
        let rcx = RayCx {
            ray: Some(ray),
            transform,
            ..Default::default()
        };
        let (interp, host) = (self.interp, self.host);
        let Traversal {
            thread,
            world_ray,
            payload,
            closest,
            ..
        } = self;
        let mut flow = Flow::Continue;
        // Each `visit` traverses the child with a traversal that shares this one's ray,
        // payload and closest hit, and the thread that the visit program runs on.
        let mut f = |th: &mut Thread, i: u32| -> Result<Flow, Trap> {
            if flow == Flow::Terminate {
                return Ok(Flow::Terminate);
            }
            let mut sub = Traversal {
                interp,
                host,
                thread: th,
                world_ray: *world_ray,
                payload,
                closest: closest.take(),
            };
            let r = child(&mut sub, i);
            *world_ray = sub.world_ray;
            *closest = sub.closest.take();
            flow = r?;
            Ok(flow)
        };
        interp.exec(
            host,
            thread,
            program,
            &scope,
            &rcx,
            &mut Role::Visit(&mut f),
            &[],
        )?;
        Ok(flow)
    }
}
