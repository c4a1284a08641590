//! Building what is dirty, validating bindings, and running launches in parallel tiles.

use crate::accel::{BuildStats, Bvh};
use crate::context::*;
use crate::executor::Executor;
use crate::plan::{LaunchPlan, Place};
use crate::traverse::{QueryHit, QueryHooks, QueryState, QueryVisitor, WalkCx};
use crate::{HostError, Transform};
use glam::Vec3A;
use obvhs::aabb::Aabb;
use rayon::prelude::*;
use rtx_bvh::PACKET;
use rtx_core::Ray;
use rtx_core::Scope;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

/// Stack size of launch threads: enough for `MAX_DEPTH` nested traces in a debug build.
const WORKER_STACK: usize = rtx_core::STACK_BYTES;

/// The largest recursion limit a launch accepts (`trace` and `call` nesting).
pub use rtx_core::MAX_DEPTH;

/// The most launch indices one launch may have (all dimensions together).
pub const MAX_LAUNCH_INDICES: u64 = 1 << 40;

/// The launch grid of `dims` (1 to 3 sizes, each at least 1, at most `MAX_LAUNCH_INDICES`
/// in all), padded with 1s: the one check of a launch's size for every executor.
pub fn launch_grid(dims: &[u32]) -> Result<[u32; 3], HostError> {
    if dims.is_empty() || dims.len() > 3 {
        return Err(HostError::new("a launch has 1 to 3 dimensions"));
    }
    let mut dim = [1u32; 3];
    dim[..dims.len()].copy_from_slice(dims);
    let total = dim.iter().try_fold(1u64, |a, &d| a.checked_mul(d as u64));
    match total {
        Some(0) => Err(HostError::new(format!(
            "the launch {dims:?} has no launch index"
        ))),
        Some(n) if n <= MAX_LAUNCH_INDICES => Ok(dim),
        _ => Err(HostError::new(format!(
            "the launch {dims:?} has more than {MAX_LAUNCH_INDICES} launch indices"
        ))),
    }
}

/// Receives `printf` lines.
pub type PrintSink = Arc<dyn Fn(&str) + Send + Sync>;

/// A GeometryGroup's primitive table ((child slot, primitive) per box) and boxes.
type PrimBoxes = (Vec<(u32, u32)>, Vec<Aabb>);

/// A query function of [`Context::with_queries`].
pub type Queries<'q> = dyn Fn(NodeHandle, &Ray, bool, Option<&mut dyn QueryHooks>) -> Result<Option<QueryHit>, HostError>
    + Sync
    + 'q;

/// A packet query function of [`Context::with_queries`]: up to [`PACKET`] rays with no
/// hooks, or `None` when they must be asked one by one; the transforms above the hits go
/// to the last argument, when given ([`crate::traverse::WalkCx::plain_packet`]).
pub type PacketQueries<'q> = dyn Fn(
        NodeHandle,
        &[Ray],
        bool,
        Option<&mut [Option<Transform>; PACKET]>,
    ) -> Option<[Option<QueryHit>; PACKET]>
    + Sync
    + 'q;

/// A lockstep query function of [`Context::with_queries`]: closest-hit queries of up to
/// [`PACKET`] rays whose candidates are decided round by round, or `false` when they must
/// be asked one by one ([`WalkCx::lockstep_rays`]).
pub type RoundQueries<'q> = dyn Fn(
        NodeHandle,
        &[Ray],
        &mut dyn crate::RoundHooks,
        &mut [Option<QueryHit>],
        Option<&mut [Option<Transform>]>,
    ) -> bool
    + Sync
    + 'q;

/// How launches run.
#[derive(Clone)]
pub struct LaunchConfig {
    /// Fuel, recursion limit, printf filter, whether exceptions run the exception program.
    pub interp: rtx_core::config::Config,
    /// Worker threads; `None` uses rayon's global pool (one per core).
    pub threads: Option<usize>,
    /// Tile size in launch indices (x, y); tiles are the unit of parallel work.
    pub tile: [u32; 2],
    /// Where `printf` lines go; standard output when `None`.
    pub print: Option<PrintSink>,
    /// The passes every launch runs first (the default pipeline unless changed).
    pub passes: crate::PassConfig,
    /// The traversal kernel of f32 rays over triangles; `None` takes
    /// [`rtx_bvh::Kernel::selected`] (the `RTX_KERNEL` variable, else the best this CPU
    /// has). A kernel the CPU lacks is refused by [`Context::set_kernel`].
    pub kernel: Option<rtx_bvh::Kernel>,
    /// Whether queries with no hooks traverse eight at a time as packets where the rays
    /// allow (`rtx_bvh::packet`); the answers are the same either way.
    pub packets: bool,
    /// The precision of traversal: a host setting, so changing it recompiles nothing.
    pub precision: Precision,
}

/// How precisely a launch traces: the rays' precision and the triangle test of f32 rays
/// (`docs/precision.md` measures each choice).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Precision {
    pub rays: RayPrecision,
    pub triangles: rtx_bvh::TriangleTest,
}

/// The precision rays are traced in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum RayPrecision {
    /// Each ray in the precision its `trace` names: `trace.f32` in f32 (transform, boxes and
    /// the triangle test), `trace.f64` in f64.
    #[default]
    F32,
    /// Every ray in f64: an f32 ray is widened exactly, then transformed, culled and
    /// intersected in f64, and programs read its hit distance (`hit_t`, `ray_tmax`) from
    /// the f64 result, rounded once where they read it as f32.
    F64,
}

impl RayPrecision {
    pub fn name(self) -> &'static str {
        match self {
            RayPrecision::F32 => "f32",
            RayPrecision::F64 => "f64",
        }
    }

    pub fn from_name(s: &str) -> Option<RayPrecision> {
        [RayPrecision::F32, RayPrecision::F64]
            .into_iter()
            .find(|p| p.name() == s)
    }
}

impl Precision {
    /// The precision named by `rays` (`f32`, `f64`) and `triangles` (`watertight`, `fast`);
    /// an unknown name is an error that lists the choices.
    pub fn parse(rays: &str, triangles: &str) -> Result<Precision, String> {
        Ok(Precision {
            rays: RayPrecision::from_name(rays)
                .ok_or_else(|| format!("precision `{rays}`: expected `f32` or `f64`"))?,
            triangles: rtx_bvh::TriangleTest::from_name(triangles).ok_or_else(|| {
                format!("triangle test `{triangles}`: expected `watertight` or `fast`")
            })?,
        })
    }

    /// `f32/watertight`, `f64/watertight`, `f32/fast`.
    pub fn label(self) -> String {
        format!("{}/{}", self.rays.name(), self.triangles.name())
    }
}

impl Default for LaunchConfig {
    fn default() -> LaunchConfig {
        LaunchConfig {
            interp: rtx_core::config::Config {
                printf: rtx_core::config::PrintFilter::Off,
                ..Default::default()
            },
            threads: None,
            tile: [16, 16],
            print: None,
            passes: Default::default(),
            kernel: None,
            packets: true,
            precision: Precision::default(),
        }
    }
}

/// What a launch did.
#[derive(Clone, Debug, Default)]
pub struct LaunchStats {
    pub indices: u64,
    /// Launch indices that raised an exception (the exception program ran for each).
    pub exceptions: u64,
    /// Rays traced (every `trace`, all ray types).
    pub rays: u64,
    pub time: Duration,
    /// Structures built or refitted before the launch.
    pub builds: Vec<(AccelHandle, BuildStats)>,
}

type Built = (Vec<(u32, u32)>, Bvh);

struct Job {
    accel: AccelHandle,
    node: NodeHandle,
    refit: bool,
    old: Option<Bvh>,
    result: Option<Result<Built, HostError>>,
}

impl Context {
    /// Checks every variable, buffer and texture the scene's programs read (for entry
    /// `entry`'s programs, or all entries), without launching.
    pub fn validate(&self, entry: Option<usize>) -> Result<(), HostError> {
        self.plan(entry).map(|_| ())
    }

    /// Builds or refits every acceleration structure that needs it. Independent
    /// GeometryGroup structures build in parallel; Group structures follow, children first.
    /// Programmable geometry needs an executor for its bounds programs: use
    /// [`Context::build_with`] (a launch builds with its own executor).
    pub fn build(&mut self) -> Result<Vec<(AccelHandle, BuildStats)>, HostError> {
        self.build_on(None, None)
    }

    /// [`Context::build`] with the bounds programs run by `exec` (the bindings they read are
    /// not checked first; a launch checks them).
    pub fn build_with(
        &mut self,
        exec: &dyn Executor,
    ) -> Result<Vec<(AccelHandle, BuildStats)>, HostError> {
        self.build_on(Some(exec), None)
    }

    /// The build, with the bounds programs run by `exec` at the places of `plan` (without
    /// one, the bindings are read unchecked).
    pub(crate) fn build_on(
        &mut self,
        exec: Option<&dyn Executor>,
        plan: Option<&LaunchPlan>,
    ) -> Result<Vec<(AccelHandle, BuildStats)>, HostError> {
        // An RTX_KERNEL this CPU cannot run stops here, before anything traverses.
        self.kernel()?;
        let order = self.post_order()?;
        let mut report = Vec::new();
        // 1. GeometryGroups: one job per acceleration object (shared objects build once).
        let mut jobs: Vec<Job> = Vec::new();
        let mut first_user: HashMap<AccelHandle, NodeHandle> = HashMap::new();
        for &n in &order {
            if let NodeKind::GeometryGroup { accel, .. } = &self.nodes[n.index()].kind {
                match first_user.get(accel) {
                    Some(&other) => self.check_shared(*accel, other, n)?,
                    None => {
                        first_user.insert(*accel, n);
                        let acc = &mut self.accels[accel.index()];
                        if acc.state != AccelState::Clean || acc.built.is_none() {
                            jobs.push(Job {
                                accel: *accel,
                                node: n,
                                refit: acc.state == AccelState::NeedsRefit,
                                old: acc.built.take(),
                                result: None,
                            });
                        }
                    }
                }
            }
        }
        let changed = !jobs.is_empty() || self.graph_changed;
        if !jobs.is_empty() {
            let owned;
            let plan = match plan {
                Some(p) => p,
                None => {
                    owned = LaunchPlan::unchecked(self);
                    &owned
                }
            };
            let ctx: &Context = self;
            let run = |jobs: &mut Vec<Job>| {
                jobs.par_iter_mut().for_each(|job| {
                    job.result = Some(geometry_group_boxes(ctx, exec, plan, job.node).map(
                        |(prims, boxes)| {
                            let quality = ctx.accels[job.accel.index()].quality;
                            let meshes = triangle_meshes(ctx, job.node);
                            let tri = |p: u32| {
                                let (slot, prim) = prims[p as usize];
                                let m = meshes.as_ref().expect("a triangle group")[slot as usize];
                                m.indices[prim as usize].map(|i| m.vertices[i as usize])
                            };
                            let bvh = match (job.refit, job.old.take(), meshes.is_some()) {
                                (true, Some(mut old), true) => {
                                    old.refit_triangles(boxes, tri);
                                    old
                                }
                                (true, Some(mut old), false) => {
                                    old.refit(boxes);
                                    old
                                }
                                (_, _, triangles) => {
                                    let mut b = Bvh::build(quality, boxes);
                                    if triangles {
                                        b.set_triangles(tri);
                                    }
                                    b
                                }
                            };
                            (prims, bvh)
                        },
                    ));
                })
            };
            self.in_pool(|| run(&mut jobs))?;
        }
        for job in jobs {
            let (prims, bvh) = job.result.expect("every job ran")?;
            report.push((job.accel, bvh.stats));
            let acc = &mut self.accels[job.accel.index()];
            acc.prims = prims;
            acc.built = Some(bvh);
            acc.state = AccelState::Clean;
        }
        // 2. Groups, children before parents. A group is refitted when anything below it
        // may have moved, and rebuilt when it is dirty.
        let mut memo: HashMap<NodeHandle, Aabb> = HashMap::new();
        let mut done: Vec<AccelHandle> = Vec::new();
        for &n in &order {
            let NodeKind::Group { children, accel } = &self.nodes[n.index()].kind else {
                continue;
            };
            let acc = &self.accels[accel.index()];
            if done.contains(accel) {
                continue;
            }
            if acc.state == AccelState::Clean && acc.built.is_some() && !changed {
                continue;
            }
            let boxes: Vec<Aabb> = children
                .iter()
                .map(|c| self.node_bounds(*c, &mut memo))
                .collect();
            let (accel, quality) = (*accel, acc.quality);
            let acc = &mut self.accels[accel.index()];
            let bvh = match (acc.state, acc.built.take()) {
                (AccelState::NeedsBuild, _) | (_, None) => Bvh::build(quality, boxes),
                (_, Some(mut old)) => {
                    old.refit(boxes);
                    old
                }
            };
            report.push((accel, bvh.stats));
            acc.prims = (0..children.len() as u32).map(|i| (i, 0)).collect();
            acc.built = Some(bvh);
            acc.state = AccelState::Clean;
            done.push(accel);
        }
        self.graph_changed = false;
        Ok(report)
    }

    /// Forces the traversal kernel of f32 rays over triangles (`None`: the default, see
    /// [`LaunchConfig::kernel`]); a kernel this CPU lacks is an error naming the ones it has.
    pub fn set_kernel(&mut self, k: Option<rtx_bvh::Kernel>) -> Result<(), HostError> {
        if let Some(k) = k {
            rtx_bvh::Kernel::parse_available(k.name()).map_err(HostError::new)?;
        }
        self.config.kernel = k;
        Ok(())
    }

    /// The kernel that traversal uses now: the forced one, else [`rtx_bvh::Kernel::selected`]
    /// (a kernel or an `RTX_KERNEL` this CPU cannot run is an error).
    pub fn kernel(&self) -> Result<rtx_bvh::Kernel, HostError> {
        match self.config.kernel {
            // `config.kernel` is public: one set without `set_kernel` is checked here.
            Some(k) => rtx_bvh::Kernel::parse_available(k.name()).map_err(HostError::new),
            None => rtx_bvh::Kernel::selected().map_err(HostError::new),
        }
    }

    /// Runs `f` on this context's worker pool: `config.threads` threads (one per core by
    /// default) with large stacks, because `trace` recursion in the interpreter is native
    /// recursion. The pool is kept until the thread count changes. Compiled backends launch
    /// on it too.
    pub fn in_pool<R: Send>(&self, f: impl FnOnce() -> R + Send) -> Result<R, HostError> {
        let n = self
            .config
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
            .max(1);
        let pool = {
            let mut cached = self.pool.lock().unwrap_or_else(|p| p.into_inner());
            match &*cached {
                Some((k, p)) if *k == n => p.clone(),
                _ => {
                    let p = rayon::ThreadPoolBuilder::new()
                        .num_threads(n)
                        .stack_size(WORKER_STACK)
                        .build()
                        .map_err(|e| HostError::new(format!("cannot start {n} threads: {e}")))?;
                    let p = Arc::new(p);
                    *cached = Some((n, p.clone()));
                    p
                }
            }
        };
        Ok(pool.install(f))
    }

    /// Two GeometryGroups may share an acceleration object only if their children have
    /// the same primitive counts, slot by slot (Figure 6: same geometry, other materials).
    fn check_shared(
        &self,
        accel: AccelHandle,
        a: NodeHandle,
        b: NodeHandle,
    ) -> Result<(), HostError> {
        let counts = |n: NodeHandle| -> Vec<u32> {
            match &self.nodes[n.index()].kind {
                NodeKind::GeometryGroup { children, .. } => children
                    .iter()
                    .map(|i| {
                        self.geometries[self.instances[i.index()].geometry.index()]
                            .primitive_count()
                    })
                    .collect(),
                _ => Vec::new(),
            }
        };
        if counts(a) != counts(b) {
            return Err(HostError::new(format!(
                "acceleration {} is shared by {} and {}, whose children have different primitives",
                accel.0,
                self.describe(Object::Node(a)),
                self.describe(Object::Node(b))
            )));
        }
        Ok(())
    }

    /// Every node, children before parents; an error on a cycle.
    fn post_order(&self) -> Result<Vec<NodeHandle>, HostError> {
        #[derive(Clone, Copy, PartialEq)]
        enum Mark {
            New,
            Open,
            Done,
        }
        let mut mark = vec![Mark::New; self.nodes.len()];
        let mut out = Vec::with_capacity(self.nodes.len());
        for root in 0..self.nodes.len() {
            if mark[root] != Mark::New {
                continue;
            }
            let mut stack = vec![(root, 0usize)];
            mark[root] = Mark::Open;
            while let Some(&mut (n, ref mut next)) = stack.last_mut() {
                let kids: &[NodeHandle] = match &self.nodes[n].kind {
                    NodeKind::Group { children, .. } | NodeKind::Selector { children, .. } => {
                        children
                    }
                    NodeKind::Transform { child, .. } => child.as_slice(),
                    NodeKind::GeometryGroup { .. } => &[],
                };
                if let Some(c) = kids.get(*next) {
                    *next += 1;
                    match mark[c.index()] {
                        Mark::New => {
                            mark[c.index()] = Mark::Open;
                            stack.push((c.index(), 0));
                        }
                        Mark::Open => {
                            return Err(HostError::new(format!(
                                "the node graph has a cycle through {}",
                                self.describe(Object::Node(*c))
                            )))
                        }
                        Mark::Done => {}
                    }
                } else {
                    mark[n] = Mark::Done;
                    out.push(NodeHandle(n as u32));
                    stack.pop();
                }
            }
        }
        Ok(out)
    }

    /// The box of a node in its parent's space (children must be built).
    fn node_bounds(&self, n: NodeHandle, memo: &mut HashMap<NodeHandle, Aabb>) -> Aabb {
        if let Some(b) = memo.get(&n) {
            return *b;
        }
        let b = match &self.nodes[n.index()].kind {
            NodeKind::GeometryGroup { accel, .. } | NodeKind::Group { accel, .. } => self.accels
                [accel.index()]
            .built
            .as_ref()
            .map(|b| b.bounds())
            .unwrap_or(Aabb::INVALID),
            NodeKind::Selector { children, .. } => children
                .iter()
                .fold(Aabb::INVALID, |a, c| a.union(&self.node_bounds(*c, memo))),
            NodeKind::Transform { matrix, child } => match child {
                Some(c) => transform_box(&self.node_bounds(*c, memo), &matrix.forward),
                None => Aabb::INVALID,
            },
        };
        memo.insert(n, b);
        b
    }

    /// A fixed-function ray query against built-in triangles under `root`: the closest hit,
    /// or with `any` the first hit found. Structures must be built ([`Context::build`]).
    pub fn query(
        &self,
        root: NodeHandle,
        ray: &Ray,
        any: bool,
    ) -> Result<Option<QueryHit>, HostError> {
        let host = WalkCx::new(self);
        let mut out = [None];
        if host.plain_rays(root.0, std::slice::from_ref(ray), any, &mut out, None) {
            return Ok(out[0]);
        }
        self.query_with(&host, root, ray, any)
    }

    /// Runs `f` with query functions over the built structures, set up once: what a
    /// compiled backend's trace calls use. The first answers one ray: `any` stops at the
    /// first accepted hit; hooks, when given, decide each candidate as any hit and
    /// intersection programs would. The second answers a packet of rays with no hooks in
    /// one traversal, or `None` when they must be asked one by one
    /// ([`crate::traverse::WalkCx::plain_packet`]). The third answers closest-hit queries
    /// of a lane group whose candidates its hooks decide together ([`RoundQueries`]).
    pub fn with_queries<R>(
        &self,
        f: impl FnOnce(&Queries, &PacketQueries, &RoundQueries) -> R,
    ) -> R {
        let host = WalkCx::new(self);
        let q = |root: NodeHandle, ray: &Ray, any: bool, hooks: Option<&mut dyn QueryHooks>| {
            let mut out = [None];
            if hooks.is_none()
                && host.plain_rays(root.0, std::slice::from_ref(ray), any, &mut out, None)
            {
                return Ok(out[0]);
            }
            self.query_filtered(&host, root, ray, any, hooks)
        };
        let packet = |root: NodeHandle,
                      rays: &[Ray],
                      any: bool,
                      xf: Option<&mut [Option<Transform>; PACKET]>| {
            host.plain_packet(root.0, rays, any, xf)
        };
        let rounds = |root: NodeHandle,
                      rays: &[Ray],
                      hooks: &mut dyn crate::RoundHooks,
                      out: &mut [Option<QueryHit>],
                      xf: Option<&mut [Option<Transform>]>| {
            host.lockstep_rays(root.0, rays, hooks, out, xf)
        };
        f(&q, &packet, &rounds)
    }

    /// Many queries in parallel (one result per ray, in order), in packets where the
    /// structure allows.
    pub fn query_batch(
        &self,
        root: NodeHandle,
        rays: &[Ray],
        any: bool,
    ) -> Result<Vec<Option<QueryHit>>, HostError> {
        let mut out = vec![None; rays.len()];
        self.query_batch_into(root, rays, any, &mut out)?;
        Ok(out)
    }

    /// [`Context::query_batch`] into a caller's slice (as long as `rays`), so that a caller
    /// tracing batch after batch reuses one allocation.
    pub fn query_batch_into(
        &self,
        root: NodeHandle,
        rays: &[Ray],
        any: bool,
        out: &mut [Option<QueryHit>],
    ) -> Result<(), HostError> {
        if out.len() != rays.len() {
            return Err(HostError::new(format!(
                "query_batch_into: {} answers for {} rays",
                out.len(),
                rays.len()
            )));
        }
        let host = WalkCx::new(self);
        self.in_pool(|| {
            rays.par_chunks(PACKET)
                .zip(out.par_chunks_mut(PACKET))
                .try_for_each(|(chunk, out)| {
                    if host.plain_rays(root.0, chunk, any, out, None) {
                        return Ok(());
                    }
                    for (o, r) in out.iter_mut().zip(chunk) {
                        *o = self.query_with(&host, root, r, any)?;
                    }
                    Ok(())
                })
        })?
    }

    fn query_with(
        &self,
        host: &WalkCx,
        root: NodeHandle,
        ray: &Ray,
        any: bool,
    ) -> Result<Option<QueryHit>, HostError> {
        self.query_filtered(host, root, ray, any, None)
    }

    fn query_filtered(
        &self,
        host: &WalkCx,
        root: NodeHandle,
        ray: &Ray,
        any: bool,
        hooks: Option<&mut dyn QueryHooks>,
    ) -> Result<Option<QueryHit>, HostError> {
        let mut v = QueryVisitor {
            q: QueryState::new(ray, any),
            hooks,
        };
        host.walk(&mut v, root.0, ray)
            .map_err(|t| HostError::new(t.to_string()))?;
        Ok(v.hit)
    }
}

/// The meshes of a GeometryGroup's children, slot by slot, when every child is a triangle
/// mesh: then its structure is a triangle BVH.
fn triangle_meshes(ctx: &Context, node: NodeHandle) -> Option<Vec<&TriangleMesh>> {
    let NodeKind::GeometryGroup { children, .. } = &ctx.nodes[node.index()].kind else {
        return None;
    };
    children
        .iter()
        .map(
            |ih| match &ctx.geometries[ctx.instances[ih.index()].geometry.index()].kind {
                GeometryKind::Triangles(mesh) => Some(mesh),
                GeometryKind::Programmable { .. } => None,
            },
        )
        .collect()
}

/// The primitive table and boxes of a GeometryGroup: exact boxes for triangles, the bounds
/// program's boxes for programmable geometry.
fn geometry_group_boxes(
    ctx: &Context,
    exec: Option<&dyn Executor>,
    plan: &LaunchPlan,
    node: NodeHandle,
) -> Result<PrimBoxes, HostError> {
    let NodeKind::GeometryGroup { children, .. } = &ctx.nodes[node.index()].kind else {
        unreachable!()
    };
    let mut prims = Vec::new();
    let mut boxes = Vec::new();
    for (slot, ih) in children.iter().enumerate() {
        let inst = &ctx.instances[ih.index()];
        let geo = &ctx.geometries[inst.geometry.index()];
        match &geo.kind {
            GeometryKind::Triangles(mesh) => {
                for (p, t) in mesh.indices.iter().enumerate() {
                    let v = t.map(|i| Vec3A::from(mesh.vertices[i as usize]));
                    prims.push((slot as u32, p as u32));
                    // A triangle with two equal vertices is a segment that no triangle
                    // test hits (an edge function is exactly zero and the other two are
                    // exact negatives of each other), so it stays out of the tree: far from
                    // the origin, where f32 merges the vertices of small triangles, most of
                    // a mesh can be such segments piled on one another.
                    let segment = v[0] == v[1] || v[1] == v[2] || v[0] == v[2];
                    boxes.push(if segment {
                        Aabb::INVALID
                    } else {
                        Aabb::new(v[0].min(v[1]).min(v[2]), v[0].max(v[1]).max(v[2]))
                    });
                }
            }
            GeometryKind::Programmable {
                primitives, bounds, ..
            } => {
                let Some(exec) = exec else {
                    return Err(HostError::new(format!(
                        "{} is programmable geometry: its bounds program @{} needs an executor (build with Context::build_with, or launch)",
                        ctx.describe(Object::Instance(*ih)),
                        ctx.module().program(*bounds).name
                    )));
                };
                let place = Place {
                    program: *bounds,
                    scope: Scope::intersection(ih.0, inst.geometry.0),
                };
                let reported = exec
                    .bounds(ctx, plan, &place, *primitives)
                    .map_err(|(p, e)| {
                        HostError::new(format!(
                            "bounds program @{} for primitive {p} of {}: {e}",
                            ctx.module().program(*bounds).name,
                            ctx.describe(Object::Instance(*ih))
                        ))
                    })?;
                for (p, b) in reported.into_iter().enumerate() {
                    prims.push((slot as u32, p as u32));
                    // A primitive without a box can never be hit.
                    boxes.push(match b {
                        Some((lo, hi)) => Aabb::new(Vec3A::from(lo), Vec3A::from(hi)),
                        None => Aabb::INVALID,
                    });
                }
            }
        }
    }
    Ok((prims, boxes))
}

/// The box around a transformed box, widened so that f32 rounding never shrinks it.
fn transform_box(b: &Aabb, m: &[[f64; 4]; 3]) -> Aabb {
    if !(b.min.cmple(b.max).all()) {
        return Aabb::INVALID;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for c in 0..8 {
        let p = [
            if c & 1 == 0 { b.min.x } else { b.max.x } as f64,
            if c & 2 == 0 { b.min.y } else { b.max.y } as f64,
            if c & 4 == 0 { b.min.z } else { b.max.z } as f64,
        ];
        for i in 0..3 {
            let v = m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
            lo[i] = lo[i].min(v);
            hi[i] = hi[i].max(v);
        }
    }
    let pad = |x: f64| x.abs() * 1e-6 + 1e-30;
    Aabb::new(
        Vec3A::new(
            (lo[0] - pad(lo[0])) as f32,
            (lo[1] - pad(lo[1])) as f32,
            (lo[2] - pad(lo[2])) as f32,
        ),
        Vec3A::new(
            (hi[0] + pad(hi[0])) as f32,
            (hi[1] + pad(hi[1])) as f32,
            (hi[2] + pad(hi[2])) as f32,
        ),
    )
}
