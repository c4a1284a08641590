//! Traversal of the node graph with its transform stack, ray masks and selectors.
//!
//! One walk serves every visitor: the interpreter's (in `rtx-interp`, which runs
//! intersection, any hit and visit programs) and the query visitor of fixed-function and
//! compiled traces (whose hooks run a compiled backend's programs).

use crate::context::*;
use crate::launch::RayPrecision;
use crate::triangle::{intersect_f64, intersect_sheared, ShearedRay, TriangleHit};
use rtx_bvh::triangle::intersect_fast;
use rtx_bvh::{Candidates, Kernel, PacketCandidates, Ray32, Ray64, TriBvh, TriangleTest, Verdict};
use rtx_core::traversal::{Candidate, FixedHit, MaterialBinding};
use rtx_core::Scope;
use rtx_core::{transform_ray, Flow, Ray, Scalar, Transform, Trap, Value};
use rtx_ir::{AttrId, ProgId, ScalarType};

/// What a walk of the node graph needs besides the graph: the programs of each material slot
/// per instance and ray type, and where the module wants the built-in triangle attributes.
/// Made once per launch (or batch of queries); every visitor walks through one.
pub struct WalkCx<'a> {
    pub ctx: &'a Context,
    /// Material bindings per instance, per ray type.
    bindings: Vec<Vec<Vec<MaterialBinding>>>,
    barycentrics: Option<AttrId>,
    normal: Option<AttrId>,
    shading_normal: Option<AttrId>,
    uv: Option<AttrId>,
    /// The traversal kernel of f32 rays over triangles.
    pub(crate) kernel: Kernel,
    /// Whether plain queries may traverse as packets (`LaunchConfig::packets`).
    pub(crate) packets: bool,
    /// Per node, which rays its subgraph takes as packets (`graph_packet`), worked out
    /// when first asked.
    pub(crate) packet_nodes: std::sync::OnceLock<Vec<crate::graph_packet::PacketNode>>,
    /// Per node, whether its subgraph takes lane groups in lockstep (`lockstep`), worked
    /// out when first asked.
    pub(crate) lockstep_nodes: std::sync::OnceLock<Vec<bool>>,
    /// `LaunchConfig::precision`: every ray traced in f64, and the test of f32 rays.
    pub(crate) rays_f64: bool,
    pub(crate) test: TriangleTest,
}

impl<'a> WalkCx<'a> {
    pub fn new(ctx: &'a Context) -> WalkCx<'a> {
        let m = ctx.module();
        let bindings = ctx
            .instances
            .iter()
            .map(|inst| {
                (0..ctx.miss.len())
                    .map(|rt| {
                        inst.materials
                            .iter()
                            .map(|mh| {
                                let (ch, ah) = ctx.materials[mh.index()].programs[rt];
                                MaterialBinding {
                                    material: mh.0,
                                    closest_hit: ch,
                                    any_hit: ah,
                                }
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        WalkCx {
            ctx,
            bindings,
            barycentrics: m.find_attr("triangle_barycentrics"),
            normal: m.find_attr("triangle_normal"),
            shading_normal: m.find_attr("triangle_shading_normal"),
            uv: m.find_attr("triangle_uv"),
            // An unusable RTX_KERNEL is an error of every build, which a walk needs first.
            kernel: ctx.kernel().unwrap_or_else(|_| Kernel::best()),
            packets: ctx.config.packets,
            rays_f64: ctx.config.precision.rays == RayPrecision::F64,
            test: ctx.config.precision.triangles,
            packet_nodes: std::sync::OnceLock::new(),
            lockstep_nodes: std::sync::OnceLock::new(),
        }
    }

    /// The programs of each material slot of instance `ih` for rays of type `ray_type`.
    pub fn materials_of(&self, ih: InstanceHandle, ray_type: u32) -> &[MaterialBinding] {
        self.bindings
            .get(ih.index())
            .and_then(|b| b.get(ray_type as usize))
            .map_or(&[], |b| b.as_slice())
    }

    /// The hit of a triangle (vertices `p`) of a GeometryGroup that is not a triangle BVH,
    /// for `oray` in its space within (`oray.tmin`, `tmax`): in f64 for an f64 ray, else by
    /// the launch's triangle test, the watertight one through `sheared` (`oray`'s shear, set
    /// up once per group).
    pub(crate) fn box_triangle(
        &self,
        oray: &Ray,
        sheared: Option<&ShearedRay>,
        p: [&[f32; 3]; 3],
        tmax: f64,
    ) -> Option<TriangleHit> {
        if oray.precision == ScalarType::F64 {
            intersect_f64(
                oray.origin,
                oray.direction,
                p.map(|q| q.map(|x| x as f64)),
                oray.tmin,
                tmax,
            )
        } else if self.test == TriangleTest::Fast {
            intersect_fast(
                oray.origin.map(|x| x as f32),
                oray.direction.map(|x| x as f32),
                p,
                oray.tmin as f32,
                tmax as f32,
            )
        } else {
            sheared.and_then(|r| intersect_sheared(r, p, oray.tmin as f32, tmax as f32))
        }
    }

    /// Walks the graph under `node` for `world_ray`, reporting to `v`. In a launch whose
    /// rays are all f64 (`RayPrecision::F64`) an f32 ray is widened first (exactly), so it
    /// is transformed, culled and intersected in f64, and its hit distance is the f64 one.
    pub fn walk(&self, v: &mut dyn Visitor, node: u32, world_ray: &Ray) -> Result<Flow, Trap> {
        if self.rays_f64 && world_ray.precision != ScalarType::F64 {
            let wide = Ray {
                precision: ScalarType::F64,
                ..*world_ray
            };
            return walk(self, v, node, &wide, None);
        }
        walk(self, v, node, world_ray, None)
    }
}

pub(crate) fn visible(mask: u32, ray_type: u32) -> bool {
    ray_type >= 32 || (mask >> ray_type) & 1 == 1
}

/// The transform stack's product after entering a Transform node.
pub(crate) fn push(xf: Option<Transform>, m: &Matrix) -> Transform {
    match xf {
        None => Transform {
            object_to_world: m.forward,
            world_to_object: m.inverse,
        },
        Some(p) => Transform {
            object_to_world: compose(&p.object_to_world, &m.forward),
            world_to_object: compose(&m.inverse, &p.world_to_object),
        },
    }
}

/// What a walk reports to: the interpreter's visitor runs the programs, the query's answers
/// fixed-function queries (with hooks for a compiled backend's programs).
pub trait Visitor {
    fn tmax(&self) -> f64;
    /// A fixed-function query with no hooks: its hits need no attributes, scope or program,
    /// so a triangle-only group decides them in place (see [`PlainCandidates`]).
    fn plain_query(&mut self) -> Option<&mut QueryState> {
        None
    }
    /// A built-in triangle's hit: whether to go on, and whether it was kept as the closest.
    fn triangle(
        &mut self,
        hit: FixedHit,
        instance: InstanceHandle,
        bary: [f32; 2],
    ) -> Result<(Flow, bool), Trap>;
    fn programmable(&mut self, c: Candidate, geometry: &str) -> Result<Flow, Trap>;
    fn selector(
        &mut self,
        visit: ProgId,
        scope: Scope,
        xf: Option<Transform>,
        children: usize,
        child: &mut dyn FnMut(&mut dyn Visitor, u32) -> Result<Flow, Trap>,
    ) -> Result<Flow, Trap>;
}

/// The closest (or any) hit of a query: a built-in triangle, or a primitive of programmable
/// geometry whose intersection program reported it (through [`QueryHooks`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QueryHit {
    pub t: f64,
    pub primitive: u32,
    pub instance: InstanceHandle,
    /// Built-in triangles only (zero for programmable geometry).
    pub barycentrics: [f32; 2],
    /// The material slot of the instance that the hit reports: the mesh's per-triangle
    /// material, or what `report_intersection` named.
    pub material: u32,
}

pub use rtx_core::AnyHit;

/// A primitive of programmable geometry that traversal reached, for
/// [`QueryHooks::programmable`].
#[derive(Clone, Copy, Debug)]
pub struct ProgrammableCandidate {
    pub intersection: ProgId,
    pub primitive: u32,
    pub instance: InstanceHandle,
    /// The ray in the primitive's object space (the transforms above it applied).
    pub ray: Ray,
    /// The product of the transforms above the primitive, if any.
    pub transform: Option<Transform>,
}

/// What an intersection program did with one candidate: the hit it accepted last (its
/// distance and material slot), if any, and whether the ray terminates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reported {
    pub hit: Option<(f64, u32)>,
    pub terminate: bool,
}

/// What a query calls for each candidate, so that a compiled backend can run the any hit
/// and intersection programs of a programmed `trace` on the host's traversal.
pub trait QueryHooks {
    /// Decides a built-in triangle hit within the ray's interval; `ray` is in the
    /// triangle's object space (under `transform`) and `tmax` is the closest distance
    /// accepted so far.
    fn triangle(
        &mut self,
        hit: &QueryHit,
        ray: &Ray,
        transform: Option<&Transform>,
        tmax: f64,
    ) -> AnyHit;
    /// Runs the intersection program of a candidate, with `tmax` the closest distance so
    /// far. An error stops the query.
    fn programmable(&mut self, c: &ProgrammableCandidate, tmax: f64) -> Result<Reported, String>;
    /// Runs the visit program of a selector the ray reached. Each `visit i` the program
    /// executes calls `child(hooks, i)` with the hooks to traverse child `i` with (these
    /// hooks, or a view of them), which says whether the ray terminated; after a
    /// termination the program's further visits do nothing. Returns whether the ray
    /// terminated; an error stops the query.
    fn selector(
        &mut self,
        s: &SelectorCandidate,
        child: &mut VisitChild<'_>,
    ) -> Result<Flow, String>;
}

/// What a selector's visit program calls for each `visit` (see [`QueryHooks::selector`]).
pub type VisitChild<'v> = dyn FnMut(&mut dyn QueryHooks, u32) -> Result<Flow, String> + 'v;

/// A selector that traversal reached, for [`QueryHooks::selector`].
#[derive(Clone, Copy, Debug)]
pub struct SelectorCandidate {
    pub visit: ProgId,
    pub node: NodeHandle,
    pub children: u32,
    /// The ray in the selector's space (the transforms above it applied).
    pub ray: Ray,
    /// The product of the transforms above the selector, if any.
    pub transform: Option<Transform>,
}

/// Where a query stands: its ray, the closest distance accepted so far and that hit.
#[derive(Clone, Copy)]
pub struct QueryState {
    /// The world-space ray (its tmax is not updated; `tmax` is).
    pub(crate) ray: Ray,
    pub(crate) tmax: f64,
    /// Whether the first accepted hit ends the query.
    pub(crate) any: bool,
    pub(crate) hit: Option<QueryHit>,
}

pub(crate) struct QueryVisitor<'f> {
    pub q: QueryState,
    pub hooks: Option<&'f mut dyn QueryHooks>,
}

impl std::ops::Deref for QueryVisitor<'_> {
    type Target = QueryState;
    fn deref(&self) -> &QueryState {
        &self.q
    }
}

impl std::ops::DerefMut for QueryVisitor<'_> {
    fn deref_mut(&mut self) -> &mut QueryState {
        &mut self.q
    }
}

impl QueryState {
    /// A query of `ray` with nothing accepted yet; `any` stops it at the first accepted hit.
    pub(crate) fn new(ray: &Ray, any: bool) -> QueryState {
        QueryState {
            ray: *ray,
            tmax: ray.tmax,
            any,
            hit: None,
        }
    }

    /// The intersection protocol for a triangle hit: a candidate within the interval is
    /// decided by `decide` (the any hit hook, if any) and kept unless ignored. Returns
    /// whether to go on, and whether the candidate was kept.
    #[inline]
    pub(crate) fn take(
        &mut self,
        candidate: QueryHit,
        decide: impl FnOnce(&Self) -> AnyHit,
    ) -> (Flow, bool) {
        let mut protocol = rtx_core::Candidacy::new(self.ray.tmin, self.tmax);
        if !protocol.potential(candidate.t) {
            return (Flow::Continue, false);
        }
        let decision = decide(self);
        protocol.take_pending();
        if !protocol.decide(candidate.t, candidate.material, decision) {
            return (Flow::Continue, false);
        }
        self.tmax = protocol.tmax;
        self.hit = Some(candidate);
        if self.any || protocol.terminated {
            (Flow::Terminate, true)
        } else {
            (Flow::Continue, true)
        }
    }

    /// What an intersection program reported for primitive `primitive` of `instance`
    /// becomes the closest hit if it accepted one; returns whether to go on.
    pub(crate) fn reported(
        &mut self,
        primitive: u32,
        instance: InstanceHandle,
        r: Reported,
    ) -> Flow {
        if let Some((t, material)) = r.hit {
            self.tmax = t;
            self.hit = Some(QueryHit {
                t,
                primitive,
                instance,
                barycentrics: [0.0; 2],
                material,
            });
        }
        if r.terminate || (self.any && r.hit.is_some()) {
            Flow::Terminate
        } else {
            Flow::Continue
        }
    }

    fn object_ray(&self, xf: &Option<Transform>) -> Ray {
        match xf {
            Some(t) => transform_ray(&self.ray, t),
            None => self.ray,
        }
    }
}

impl Visitor for QueryVisitor<'_> {
    fn tmax(&self) -> f64 {
        self.tmax
    }
    fn triangle(
        &mut self,
        hit: FixedHit,
        instance: InstanceHandle,
        bary: [f32; 2],
    ) -> Result<(Flow, bool), Trap> {
        let candidate = QueryHit {
            t: hit.t,
            primitive: hit.primitive,
            instance,
            barycentrics: bary,
            material: hit.material,
        };
        let xf = hit.transform;
        let hooks = &mut self.hooks;
        Ok(self.q.take(candidate, |q| match hooks.as_mut() {
            Some(h) => {
                let ray = match &xf {
                    Some(t) => transform_ray(&q.ray, t),
                    None => q.ray,
                };
                h.triangle(&candidate, &ray, xf.as_ref(), q.tmax)
            }
            None => AnyHit::Accept,
        }))
    }
    fn plain_query(&mut self) -> Option<&mut QueryState> {
        match self.hooks {
            None => Some(&mut self.q),
            Some(_) => None,
        }
    }
    fn programmable(&mut self, c: Candidate, geometry: &str) -> Result<Flow, Trap> {
        let ray = self.object_ray(&c.transform);
        let tmax = self.tmax;
        let Some(hooks) = self.hooks.as_mut() else {
            return Err(Trap::Host(format!(
                "a fixed-function query can only intersect built-in triangles; geometry `{geometry}` is programmable (launch a ray program instead)"
            )));
        };
        let instance = InstanceHandle(c.scope.geometry_instance.unwrap_or(0));
        let r = hooks
            .programmable(
                &ProgrammableCandidate {
                    intersection: c.intersection,
                    primitive: c.primitive,
                    instance,
                    ray,
                    transform: c.transform,
                },
                tmax,
            )
            .map_err(Trap::Host)?;
        Ok(self.q.reported(c.primitive, instance, r))
    }
    fn selector(
        &mut self,
        visit: ProgId,
        scope: Scope,
        xf: Option<Transform>,
        children: usize,
        child: &mut dyn FnMut(&mut dyn Visitor, u32) -> Result<Flow, Trap>,
    ) -> Result<Flow, Trap> {
        let Some(hooks) = self.hooks.take() else {
            // Without programs a selector is a group: every child is traversed.
            for i in 0..children as u32 {
                if child(self, i)? == Flow::Terminate {
                    return Ok(Flow::Terminate);
                }
            }
            return Ok(Flow::Continue);
        };
        let s = SelectorCandidate {
            visit,
            node: NodeHandle(scope.node.unwrap_or(0)),
            children: children as u32,
            ray: self.object_ray(&xf),
            transform: xf,
        };
        // Each visited child is traversed by a visitor that shares this one's ray, interval
        // and closest hit, with the hooks the visit program hands back.
        let mut visit_child = |h: &mut dyn QueryHooks, i: u32| -> Result<Flow, String> {
            let mut sub = QueryVisitor {
                q: QueryState {
                    ray: self.ray,
                    tmax: self.tmax,
                    any: self.any,
                    hit: self.hit,
                },
                hooks: Some(h),
            };
            let r = child(&mut sub, i);
            self.tmax = sub.tmax;
            self.hit = sub.hit;
            r.map_err(|t| t.to_string())
        };
        let r = hooks.selector(&s, &mut visit_child);
        self.hooks = Some(hooks);
        r.map_err(Trap::Host)
    }
}

fn tmax_of(v: &dyn Visitor) -> f64 {
    v.tmax()
}

/// Walks the graph under `node` for `world_ray`, with the transform stack's product `xf`.
fn walk(
    host: &WalkCx,
    v: &mut dyn Visitor,
    node: u32,
    world_ray: &Ray,
    xf: Option<Transform>,
) -> Result<Flow, Trap> {
    let ctx = host.ctx;
    let Some(n) = ctx.nodes.get(node as usize) else {
        return Err(Trap::Host(format!(
            "trace on node {node}, which does not exist ({} nodes)",
            ctx.nodes.len()
        )));
    };
    if !visible(n.ray_mask, world_ray.ray_type) {
        return Ok(Flow::Continue);
    }
    let object_ray = || match &xf {
        Some(t) => transform_ray(world_ray, t),
        None => *world_ray,
    };
    let built = |a: &AccelHandle| {
        ctx.accels[a.index()].built.as_ref().ok_or_else(|| {
            Trap::Host(format!(
                "the acceleration structure of node `{}` is not built (launch or call build() first)",
                n.name
            ))
        })
    };
    match &n.kind {
        NodeKind::Transform { matrix, child } => match child {
            Some(c) => walk(host, v, c.0, world_ray, Some(push(xf, matrix))),
            None => Ok(Flow::Continue),
        },
        NodeKind::Group { children, accel } => {
            let bvh = built(accel)?;
            let oray = object_ray();
            bvh.traverse(&oray, v, tmax_of, |v, k| match children.get(k as usize) {
                Some(c) => walk(host, v, c.0, world_ray, xf),
                None => Ok(Flow::Continue),
            })
        }
        NodeKind::GeometryGroup { children, accel } => {
            let acc = &ctx.accels[accel.index()];
            let bvh = built(accel)?;
            let oray = object_ray();
            let g = GroupCx {
                host,
                children,
                prims: &acc.prims,
                ray_type: world_ray.ray_type,
                xf,
            };
            if let Some(tris) = bvh.triangles() {
                // Triangles only: the kernel tests blocks of them, and the lookups run
                // for its hits alone.
                let ray = Ray {
                    tmax: v.tmax(),
                    ..oray
                };
                if let Some(q) = v.plain_query() {
                    let mut c = PlainCandidates {
                        g: &g,
                        q,
                        stopped: false,
                    };
                    traverse_triangles(tris, host, &ray, &mut c);
                    return Ok(if c.stopped {
                        Flow::Terminate
                    } else {
                        Flow::Continue
                    });
                }
                let mut c = TriangleCandidates {
                    g: &g,
                    v,
                    result: Ok(Flow::Continue),
                };
                traverse_triangles(tris, host, &ray, &mut c);
                return c.result;
            }
            // The triangle test's shear depends on the ray alone: once per group.
            let sheared = ShearedRay::new(
                oray.origin.map(|x| x as f32),
                oray.direction.map(|x| x as f32),
            );
            bvh.traverse(&oray, v, tmax_of, |v, p| {
                let (slot, prim) = acc.prims[p as usize];
                let Some((ih, inst, geo)) = g.instance(slot) else {
                    return Ok(Flow::Continue);
                };
                match &geo.kind {
                    GeometryKind::Programmable { intersection, .. } => v.programmable(
                        Candidate {
                            intersection: *intersection,
                            primitive: prim,
                            scope: g.scope(ih, inst),
                            materials: g.materials(ih),
                            transform: xf,
                        },
                        &geo.name,
                    ),
                    GeometryKind::Triangles(mesh) => {
                        let Some(tri) = mesh.indices.get(prim as usize) else {
                            return Ok(Flow::Continue);
                        };
                        let p = tri.map(|i| &mesh.vertices[i as usize]);
                        let hit = host.box_triangle(&oray, sheared.as_ref(), p, v.tmax());
                        match hit {
                            Some(h) => g.triangle_hit(v, ih, inst, mesh, prim, &h).map(|r| r.0),
                            None => Ok(Flow::Continue),
                        }
                    }
                }
            })
        }
        NodeKind::Selector { children, visit } => {
            let scope = Scope {
                node: Some(node),
                ..Scope::default()
            };
            let name = &n.name;
            v.selector(*visit, scope, xf, children.len(), &mut |v, i| match children.get(i as usize) {
                Some(c) => walk(host, v, c.0, world_ray, xf),
                None => Err(Trap::Host(format!(
                    "the visit program of selector `{name}` visits child {i}, but it has {} children",
                    children.len()
                ))),
            })
        }
    }
}

/// Runs the kernel of `ray`'s precision over a triangle BVH (the ray's `tmax` is the end of
/// its interval so far), with the launch's kernel and triangle test for f32 rays.
pub(crate) fn traverse_triangles(
    tris: &TriBvh,
    host: &WalkCx,
    ray: &Ray,
    c: &mut impl Candidates,
) -> bool {
    match ray.precision {
        ScalarType::F64 => tris.traverse_f64(
            &Ray64 {
                org: ray.origin,
                dir: ray.direction,
                tmin: ray.tmin,
                tmax: ray.tmax,
            },
            c,
        ),
        _ => tris.traverse_with(host.kernel, host.test, &ray32(ray), c),
    }
}

/// An f32 ray for the kernels (its components are f32 values).
pub(crate) fn ray32(ray: &Ray) -> Ray32 {
    Ray32 {
        org: ray.origin.map(|x| x as f32),
        dir: ray.direction.map(|x| x as f32),
        tmin: ray.tmin as f32,
        tmax: ray.tmax as f32,
    }
}

/// What the primitives of one GeometryGroup share in a walk: its children, its primitive
/// table, the ray type and the transform above it.
pub(crate) struct GroupCx<'g, 'a> {
    pub(crate) host: &'g WalkCx<'a>,
    pub(crate) children: &'g [InstanceHandle],
    pub(crate) prims: &'g [(u32, u32)],
    pub(crate) ray_type: u32,
    pub(crate) xf: Option<Transform>,
}

impl<'a> GroupCx<'_, 'a> {
    /// The instance in child slot `slot`, if it exists and the ray type sees it.
    #[inline]
    pub(crate) fn instance(
        &self,
        slot: u32,
    ) -> Option<(InstanceHandle, &'a GeometryInstance, &'a Geometry)> {
        let ctx = self.host.ctx;
        let &ih = self.children.get(slot as usize)?;
        let inst = &ctx.instances[ih.index()];
        if !visible(inst.ray_mask, self.ray_type) {
            return None;
        }
        Some((ih, inst, &ctx.geometries[inst.geometry.index()]))
    }

    fn scope(&self, ih: InstanceHandle, inst: &GeometryInstance) -> Scope {
        Scope {
            geometry_instance: Some(ih.0),
            geometry: Some(inst.geometry.0),
            material: None,
            node: None,
        }
    }

    fn materials(&self, ih: InstanceHandle) -> &[MaterialBinding] {
        self.host.materials_of(ih, self.ray_type)
    }

    /// Decides a kernel's hit on the group's primitive `p` for a query with no hooks: the
    /// instance's mask and the triangle's material, then the protocol of every query.
    #[inline]
    fn plain_hit(&self, q: &mut QueryState, p: u32, h: &TriangleHit) -> Verdict {
        match self.candidate(p, h) {
            Some(c) => verdict(q.take(c, |_| AnyHit::Accept)),
            None => Verdict::Ignore,
        }
    }

    /// A kernel's hit on the group's primitive `p` as a query's candidate: `None` when the
    /// ray type does not see its instance.
    #[inline]
    pub(crate) fn candidate(&self, p: u32, h: &TriangleHit) -> Option<QueryHit> {
        let (slot, prim) = self.prims[p as usize];
        let (ih, _, geo) = self.instance(slot)?;
        let GeometryKind::Triangles(mesh) = &geo.kind else {
            return None;
        };
        Some(QueryHit {
            t: h.t,
            primitive: prim,
            instance: ih,
            barycentrics: [h.b1, h.b2],
            material: mesh.material(prim),
        })
    }

    /// Reports a hit on triangle `prim` of `mesh` to the visitor, with the triangle
    /// attributes the module declares.
    fn triangle_hit(
        &self,
        v: &mut dyn Visitor,
        ih: InstanceHandle,
        inst: &GeometryInstance,
        mesh: &TriangleMesh,
        prim: u32,
        h: &TriangleHit,
    ) -> Result<(Flow, bool), Trap> {
        let host = self.host;
        // No allocation unless the module declares triangle attributes.
        let mut attrs: Vec<(AttrId, Value)> = Vec::new();
        if let Some(a) = host.barycentrics {
            attrs.push((
                a,
                Value::from_lanes(&[Scalar::F32(h.b1), Scalar::F32(h.b2)]),
            ));
        }
        if let Some(a) = host.normal {
            attrs.push((a, Value::f32x3(triangle_normal(mesh, prim))));
        }
        if host.shading_normal.is_some() || host.uv.is_some() {
            let ta = triangle_attributes(mesh, prim, h.b1, h.b2);
            if let Some(a) = host.shading_normal {
                attrs.push((a, Value::f32x3(ta.shading_normal)));
            }
            if let Some(a) = host.uv {
                attrs.push((a, Value::from_lanes(&ta.uv.map(Scalar::F32))));
            }
        }
        let material = mesh.material(prim);
        v.triangle(
            FixedHit {
                t: h.t,
                primitive: prim,
                scope: self.scope(ih, inst),
                materials: self.materials(ih),
                transform: self.xf,
                material,
                attributes: &attrs,
            },
            ih,
            [h.b1, h.b2],
        )
    }
}

/// What the kernel does with a candidate that [`QueryState::take`] answered.
#[inline]
pub(crate) fn verdict(taken: (Flow, bool)) -> Verdict {
    match taken {
        (Flow::Terminate, _) => Verdict::AcceptStop,
        (_, true) => Verdict::Accept,
        (_, false) => Verdict::Ignore,
    }
}

/// The kernel's hits in a triangle-only GeometryGroup, decided by the walk's visitor.
struct TriangleCandidates<'c, 'g, 'a> {
    g: &'c GroupCx<'g, 'a>,
    v: &'c mut dyn Visitor,
    /// What the walk returns: a termination or an error ends the traversal.
    result: Result<Flow, Trap>,
}

impl Candidates for TriangleCandidates<'_, '_, '_> {
    fn hit(&mut self, p: u32, h: &TriangleHit) -> Verdict {
        let (slot, prim) = self.g.prims[p as usize];
        let Some((ih, inst, geo)) = self.g.instance(slot) else {
            return Verdict::Ignore;
        };
        let GeometryKind::Triangles(mesh) = &geo.kind else {
            return Verdict::Ignore;
        };
        match self.g.triangle_hit(self.v, ih, inst, mesh, prim, h) {
            Ok((Flow::Continue, true)) => Verdict::Accept,
            Ok((Flow::Continue, false)) => Verdict::Ignore,
            Ok((flow, _)) => {
                self.result = Ok(flow);
                Verdict::Stop
            }
            Err(e) => {
                self.result = Err(e);
                Verdict::Stop
            }
        }
    }
}

/// The kernel's hits in a triangle-only GeometryGroup for a query with no hooks: the
/// instance's mask and the triangle's material, then the protocol of every query.
pub(crate) struct PlainCandidates<'c, 'g, 'a> {
    pub(crate) g: &'c GroupCx<'g, 'a>,
    pub(crate) q: &'c mut QueryState,
    pub(crate) stopped: bool,
}

impl Candidates for PlainCandidates<'_, '_, '_> {
    fn any(&self) -> bool {
        self.q.any
    }
    #[inline]
    fn hit(&mut self, p: u32, h: &TriangleHit) -> Verdict {
        let v = self.g.plain_hit(self.q, p, h);
        self.stopped |= v == Verdict::AcceptStop;
        v
    }
}

/// A packet of queries with no hooks in a triangle-only GeometryGroup: each ray's hits go
/// through [`GroupCx::plain_hit`], as a single ray's would.
pub(crate) struct PlainPacket<'c, 'g, 'a> {
    pub(crate) g: &'c GroupCx<'g, 'a>,
    pub(crate) q: &'c mut [QueryState],
}

impl PacketCandidates for PlainPacket<'_, '_, '_> {
    fn any(&self) -> bool {
        self.q.first().is_some_and(|q| q.any)
    }
    #[inline]
    fn hit(&mut self, lane: usize, p: u32, h: &TriangleHit) -> Verdict {
        self.g.plain_hit(&mut self.q[lane], p, h)
    }
}

/// The attributes a built-in triangle hit writes (see `ir-spec/README.md`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleAttributes {
    pub normal: [f32; 3],
    pub shading_normal: [f32; 3],
    pub uv: [f32; 2],
}

/// The attributes of a hit on triangle `prim` of `mesh` at barycentrics (b1, b2); the one
/// definition every backend uses.
pub fn triangle_attributes(mesh: &TriangleMesh, prim: u32, b1: f32, b2: f32) -> TriangleAttributes {
    let tri = mesh.indices[prim as usize];
    let p = tri.map(|i| mesh.vertices[i as usize]);
    let normal = face_normal(p);
    let w = [1.0 - b1 - b2, b1, b2];
    let shading_normal = match &mesh.normals {
        Some(ns) => normalize(interpolate(tri.map(|i| ns[i as usize]), w)),
        None => normal,
    };
    let uv = match &mesh.uvs {
        Some(uvs) => {
            let t = tri.map(|i| {
                let [u, v] = uvs[i as usize];
                [u, v, 0.0]
            });
            let r = interpolate(t, w);
            [r[0], r[1]]
        }
        None => [b1, b2],
    };
    TriangleAttributes {
        normal,
        shading_normal,
        uv,
    }
}

/// The `triangle_normal` attribute alone (what [`triangle_attributes`] gives as `normal`).
pub fn triangle_normal(mesh: &TriangleMesh, prim: u32) -> [f32; 3] {
    let tri = mesh.indices[prim as usize];
    face_normal(tri.map(|i| mesh.vertices[i as usize]))
}

/// `w0 v0 + w1 v1 + w2 v2` in f32, summed in that order.
fn interpolate(v: [[f32; 3]; 3], w: [f32; 3]) -> [f32; 3] {
    [0, 1, 2].map(|k| w[0] * v[0][k] + w[1] * v[1][k] + w[2] * v[2][k])
}

fn normalize(n: [f32; 3]) -> [f32; 3] {
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len > 0.0 {
        n.map(|x| x / len)
    } else {
        n
    }
}

/// The unit geometric normal (p1 - p0) x (p2 - p0) in object space, in f32.
fn face_normal(p: [[f32; 3]; 3]) -> [f32; 3] {
    let e1 = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
    let e2 = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
    let n = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len > 0.0 {
        n.map(|x| x / len)
    } else {
        n
    }
}
