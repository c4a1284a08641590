//! Accuracy at the extremes, measured: closed meshes made in code (icospheres, subdivided
//! cubes), scenes moved and scaled far from their own size, rays aimed at the shared edges
//! and vertices of a mesh, and the counts that say how a precision mode
//! (`rtx_host::Precision`) does there (leaks, double hits, self-intersection of spawned rays,
//! disagreement with an f64 reference). `rtxc bench --accuracy` and the extreme-value tests
//! (`tests/extremes.rs`) are built on it.
//!
//! Definitions, in one place:
//! - an **edge ray** aims from outside at a point of an edge that two triangles share (one
//!   that f32 represents exactly, the midpoint where it can) or at a vertex whose triangles close a fan
//!   around it, from a direction every one of them faces (it enters the solid there); its
//!   **owners** are those triangles, and `target` the distance to the point;
//! - a **leak**: the ray's closest hit is neither before the target (an occluder) nor
//!   within `TOLERANCE` of it, so it went through the surface (Embree's count in
//!   `../shared/peers` uses the same rule on its closest hits);
//! - a **double hit**: more than one owner reports a hit within `TOLERANCE` of the target
//!   (every hit of the ray enumerated, none accepted);
//! - **acne**: a ray spawned from a primary hit (towards the side the primary ray came
//!   from) whose closest hit is the triangle it left; with an epsilon from `o + t d`, with
//!   `offset_ray` from the point the barycentrics give.

use rtx_host::{
    AnyHit, Context, HostError, NodeHandle, ProgrammableCandidate, QueryHit, QueryHooks, Ray,
    Reported, SelectorCandidate, Transform, TriangleMesh, VisitChild,
};
use rtx_ir::ScalarType;
use std::collections::HashMap;

/// Uniform numbers in [0, 1) from `seed` (xorshift64): the rays of these measurements are
/// the same on every run and machine.
pub fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed | 1;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The relative distance within which a hit counts as at the aimed-at point.
pub const TOLERANCE: f64 = 1e-3;

/// An icosahedron subdivided `levels` times, its vertices pushed to the sphere of `radius`
/// around `centre` (computed in f64, rounded once to f32), wound outward.
pub fn icosphere(levels: u32, radius: f64, centre: [f64; 3]) -> TriangleMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = vec![
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(f.len() * 4);
        for tri in &f {
            let m: [u32; 3] = std::array::from_fn(|e| {
                let (a, b) = (tri[e], tri[(e + 1) % 3]);
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    let (p, q) = (v[a as usize], v[b as usize]);
                    v.push([0, 1, 2].map(|k| (p[k] + q[k]) / 2.0));
                    v.len() as u32 - 1
                })
            });
            next.extend([
                [tri[0], m[0], m[2]],
                [tri[1], m[1], m[0]],
                [tri[2], m[2], m[1]],
                m,
            ]);
        }
        f = next;
    }
    let vertices = v
        .iter()
        .map(|p| {
            let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            [0, 1, 2].map(|k| (centre[k] + radius * p[k] / l) as f32)
        })
        .collect();
    mesh(vertices, f)
}

/// A cube of half-width `half` around `centre`, each face an `n` x `n` grid of squares (two
/// triangles each) sharing its vertices with the neighbouring faces, wound outward.
pub fn cube(n: u32, half: f64, centre: [f64; 3]) -> TriangleMesh {
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut vertices = Vec::new();
    let mut indices = Vec::new();
    let n = n.max(1) as i64;
    // Each face: its axis, its side, and two in-plane axes ordered so that u x v points out.
    for (axis, side) in [(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)] {
        let (mut u, mut w) = ((axis + 1) % 3, (axis + 2) % 3);
        if side < 0 {
            std::mem::swap(&mut u, &mut w);
        }
        let mut vertex = |i: i64, j: i64| {
            let mut g = [0i64; 3];
            g[axis] = side * n;
            g[u] = 2 * i - n;
            g[w] = 2 * j - n;
            *index.entry(g).or_insert_with(|| {
                vertices
                    .push([0, 1, 2].map(|k| (centre[k] + half * g[k] as f64 / n as f64) as f32));
                vertices.len() as u32 - 1
            })
        };
        for i in 0..n {
            for j in 0..n {
                let q = [
                    vertex(i, j),
                    vertex(i + 1, j),
                    vertex(i + 1, j + 1),
                    vertex(i, j + 1),
                ];
                indices.push([q[0], q[1], q[2]]);
                indices.push([q[0], q[2], q[3]]);
            }
        }
    }
    mesh(vertices, indices)
}

fn mesh(vertices: Vec<[f32; 3]>, indices: Vec<[u32; 3]>) -> TriangleMesh {
    TriangleMesh {
        vertices,
        indices,
        material_indices: None,
        normals: None,
        uvs: None,
    }
}

/// `mesh` scaled by `scale` about the origin, then moved by `offset` (in f64, rounded once).
pub fn moved(mesh: &TriangleMesh, scale: f64, offset: [f64; 3]) -> TriangleMesh {
    let mut m = mesh.clone();
    for p in &mut m.vertices {
        *p = [0, 1, 2].map(|k| (p[k] as f64 * scale + offset[k]) as f32);
    }
    m.normals = None;
    m
}

/// A ray aimed at a shared edge or vertex (see the module comment).
#[derive(Clone, Debug)]
pub struct EdgeRay {
    pub ray: Ray,
    /// The distance along the ray to the aimed-at point.
    pub target: f64,
    /// The triangles that share the edge or vertex.
    pub owners: Vec<u32>,
}

/// Up to `count` edge rays into `mesh` (as many at vertices as at edges where it has both),
/// from `distance` away (in units of the mesh's extent) along the outward side of the
/// owners, spread over a cone so that they cross at every angle, and facing every owner (so
/// that they enter the solid there rather than graze a silhouette). Only edges shared by two
/// triangles of non-zero area that wind them in opposite directions, and vertices whose
/// every edge is such an edge, are aimed at: there a closed surface has neither gap nor
/// overlap to find.
pub fn edge_rays(mesh: &TriangleMesh, count: usize, distance: f64, seed: u64) -> Vec<EdgeRay> {
    let v = |i: u32| mesh.vertices[i as usize].map(|x| x as f64);
    // Directed edges: (from, to) -> triangle.
    let mut directed: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for (t, tri) in mesh.indices.iter().enumerate() {
        for e in 0..3 {
            directed
                .entry((tri[e], tri[(e + 1) % 3]))
                .or_default()
                .push(t as u32);
        }
    }
    // A triangle of zero area (its vertices collinear in f32, as far from the origin
    // small triangles become) is no surface: an edge it owns can let a ray through.
    let flat = |t: u32| {
        let [a, b, c] = mesh.indices[t as usize].map(v);
        cross(sub(b, a), sub(c, a)) == [0.0; 3]
    };
    let manifold = |a: u32, b: u32| {
        let (f, r) = (directed.get(&(a, b)), directed.get(&(b, a)));
        matches!((f, r), (Some(f), Some(r)) if f.len() == 1 && r.len() == 1 && !flat(f[0]) && !flat(r[0]))
    };
    let mut edges = Vec::new();
    let mut fans: HashMap<u32, Vec<u32>> = HashMap::new();
    let mut broken: std::collections::HashSet<u32> = Default::default();
    for (&(a, b), ts) in &directed {
        if manifold(a, b) {
            if a < b {
                edges.push((a, b, [ts[0], directed[&(b, a)][0]]));
            }
            fans.entry(a).or_default().push(ts[0]);
        } else {
            broken.extend([a, b]);
        }
    }
    edges.sort_unstable();
    let mut vertices: Vec<(u32, Vec<u32>)> = fans
        .into_iter()
        .filter(|(a, ts)| !broken.contains(a) && ts.len() >= 3)
        .collect();
    vertices.sort_unstable();
    let lo = mesh.vertices.iter().fold([f64::INFINITY; 3], |m, p| {
        [0, 1, 2].map(|k| m[k].min(p[k] as f64))
    });
    let hi = mesh.vertices.iter().fold([f64::NEG_INFINITY; 3], |m, p| {
        [0, 1, 2].map(|k| m[k].max(p[k] as f64))
    });
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let mut rnd = uniform(seed);
    let normal = |t: u32| {
        let [a, b, c] = mesh.indices[t as usize].map(v);
        let (e1, e2) = (sub(b, a), sub(c, a));
        unit(cross(e1, e2))
    };
    let mut out = Vec::with_capacity(count);
    let (nv, ne) = (vertices.len(), edges.len());
    // Attempts that find no exact point on an edge or face no owner are skipped.
    for k in 0..count * 4 {
        if out.len() == count {
            break;
        }
        let (point, owners) = if k % 2 == 0 && nv > 0 || ne == 0 {
            if nv == 0 {
                break;
            }
            let (a, ts) = &vertices[(rnd() * nv as f64) as usize % nv];
            (v(*a), ts.clone())
        } else {
            let (a, b, ts) = edges[(rnd() * ne as f64) as usize % ne];
            let Some(p) = on_edge(v(a), v(b)) else {
                continue;
            };
            (p, ts.to_vec())
        };
        let n = unit(owners.iter().fold([0.0; 3], |s, &t| add(s, normal(t))));
        // Within 60 degrees of the outward side, so that the point is seen from outside.
        let r = [rnd() * 2.0 - 1.0, rnd() * 2.0 - 1.0, rnd() * 2.0 - 1.0];
        let dir_out = unit(add(n, [r[0] * 0.8, r[1] * 0.8, r[2] * 0.8]));
        if dot(dir_out, n) < 0.3 {
            continue;
        }
        let target = point.map(|x| x as f32);
        let origin = [0, 1, 2].map(|i| (point[i] + distance * extent * dir_out[i]) as f32);
        let dir = [0, 1, 2].map(|i| target[i] - origin[i]);
        // Only rays that enter the solid there: every owner faces them, by more than
        // rounding (a ray that grazes a silhouette edge touches the surface without
        // passing through it, and one along an owner's plane, which far from the origin
        // happens exactly, sees that owner as a segment that covers nothing).
        let d64 = unit(dir.map(|x| x as f64));
        if dir.iter().all(|&d| d == 0.0) || owners.iter().any(|&t| dot(normal(t), d64) > -1e-9) {
            continue;
        }
        out.push(EdgeRay {
            ray: Ray {
                origin: origin.map(|x| x as f64),
                direction: dir.map(|x| x as f64),
                tmin: 0.0,
                tmax: f64::INFINITY,
                ray_type: 0,
                precision: ScalarType::F32,
            },
            target: 1.0,
            owners,
        });
    }
    out
}

/// A point strictly inside the segment from `a` to `b` (f32 points) that f32 represents
/// exactly, so that a ray aimed at it aims at the edge itself: the midpoint if f32 has it,
/// else the nearest to it of the points `a + (b - a) j / 2^m` (exact in f64) up to m = 8.
fn on_edge(a: [f64; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    for m in 1..=8u32 {
        let steps = 1u32 << m;
        // Odd numerators, nearest to the middle first.
        let mut js: Vec<u32> = (1..steps).step_by(2).collect();
        js.sort_by_key(|&j| (2 * j as i64 - steps as i64).abs());
        for j in js {
            let s = j as f64 / steps as f64;
            let p = [0, 1, 2].map(|k| a[k] + (b[k] - a[k]) * s);
            if p.iter().all(|&x| x as f32 as f64 == x) && p != a && p != b {
                return Some(p);
            }
        }
    }
    None
}

/// What the edge rays found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EdgeCounts {
    pub rays: usize,
    pub leaks: usize,
    pub doubles: usize,
    /// Rays whose closest hit came before the aimed-at point (neither leak nor hit there).
    pub occluded: usize,
}

/// Every hit of a ray, none accepted.
struct Every(Vec<(u32, f64)>);

impl QueryHooks for Every {
    fn triangle(&mut self, hit: &QueryHit, _: &Ray, _: Option<&Transform>, _: f64) -> AnyHit {
        self.0.push((hit.primitive, hit.t));
        AnyHit::Ignore
    }
    fn programmable(&mut self, _: &ProgrammableCandidate, _: f64) -> Result<Reported, String> {
        Err("edge rays count triangle meshes only".into())
    }
    fn selector(
        &mut self,
        _: &SelectorCandidate,
        _: &mut VisitChild<'_>,
    ) -> Result<rtx_host::Flow, String> {
        Err("edge rays count triangle meshes only".into())
    }
}

/// Counts leaks and double hits of `rays` into the mesh under `root`, in the context's
/// precision mode (`ctx.config.precision`): one closest-hit query and one enumeration of
/// every hit per ray.
pub fn count_edge_hits(
    ctx: &Context,
    root: NodeHandle,
    rays: &[EdgeRay],
) -> Result<EdgeCounts, HostError> {
    let plain: Vec<Ray> = rays.iter().map(|r| r.ray).collect();
    let closest = ctx.query_batch(root, &plain, false)?;
    let mut c = EdgeCounts {
        rays: rays.len(),
        ..Default::default()
    };
    let near = |t: f64, target: f64| (t - target).abs() <= TOLERANCE * target;
    ctx.with_queries(|q, _, _| -> Result<(), HostError> {
        for (r, hit) in rays.iter().zip(&closest) {
            match hit {
                Some(h) if near(h.t, r.target) => {}
                Some(h) if h.t < r.target => c.occluded += 1,
                _ => c.leaks += 1,
            }
            let mut every = Every(Vec::new());
            q(root, &r.ray, false, Some(&mut every))?;
            let owners_hit = every
                .0
                .iter()
                .filter(|(p, t)| r.owners.contains(p) && near(*t, r.target))
                .count();
            c.doubles += (owners_hit > 1) as usize;
        }
        Ok(())
    })?;
    Ok(c)
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn unit(a: [f64; 3]) -> [f64; 3] {
    let l = dot(a, a).sqrt();
    if l > 0.0 {
        a.map(|x| x / l)
    } else {
        a
    }
}

/// How closest hits agree with a reference (the same rays in f64).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Agreement {
    pub rays: usize,
    /// Rays that one hits and the other misses.
    pub disagree: usize,
    /// Over the rays both hit: the largest and the mean relative error of `t`.
    pub max_rel_t: f64,
    pub mean_rel_t: f64,
}

pub fn agreement(got: &[Option<QueryHit>], reference: &[Option<QueryHit>]) -> Agreement {
    let mut a = Agreement {
        rays: got.len(),
        ..Default::default()
    };
    let (mut sum, mut both) = (0.0, 0usize);
    for (g, r) in got.iter().zip(reference) {
        match (g, r) {
            (Some(g), Some(r)) => {
                let e = if r.t == 0.0 {
                    0.0
                } else {
                    ((g.t - r.t) / r.t).abs()
                };
                a.max_rel_t = a.max_rel_t.max(e);
                sum += e;
                both += 1;
            }
            (None, None) => {}
            _ => a.disagree += 1,
        }
    }
    a.mean_rel_t = if both > 0 { sum / both as f64 } else { 0.0 };
    a
}

/// How a secondary ray leaves a hit point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Spawn {
    /// From the computed hit point `o + t d`, with `tmin` this epsilon (the user's
    /// `scene_epsilon`).
    Epsilon(f64),
    /// From `offset_ray(p, n)` with `tmin` 0 (the IR's `offset_ray`, the same function),
    /// `p` interpolated from the hit's barycentrics.
    Offset,
}

impl Spawn {
    pub fn label(self) -> String {
        match self {
            Spawn::Epsilon(e) => format!("epsilon {e:.0e}"),
            Spawn::Offset => "offset_ray".into(),
        }
    }
}

/// The self-intersection (acne) count of rays spawned from the hits of `primary` on `mesh`
/// (the mesh under `root`), one per hit, to a random direction on the side of the surface
/// the primary ray came from: `(spawned, self hits)`. The hit point and its offset are
/// computed in the precision the context traces in (f64 for `RayPrecision::F64`), as a
/// program reading `hit_t` in that precision would.
pub fn acne(
    ctx: &Context,
    root: NodeHandle,
    mesh: &TriangleMesh,
    primary: &[Ray],
    hits: &[Option<QueryHit>],
    spawn: Spawn,
    seed: u64,
) -> Result<(usize, usize), HostError> {
    use rtx_core::value::{offset_ray_f32, offset_ray_f64};
    let f64s = ctx.config.precision.rays == rtx_host::RayPrecision::F64;
    let mut rnd = uniform(seed);
    let mut rays = Vec::new();
    let mut from = Vec::new();
    for (r, h) in primary.iter().zip(hits) {
        let Some(h) = h else { continue };
        let [a, b, c] =
            mesh.indices[h.primitive as usize].map(|i| mesh.vertices[i as usize].map(|x| x as f64));
        let mut n = unit(cross(sub(b, a), sub(c, a)));
        if dot(n, r.direction) > 0.0 {
            n = n.map(|x| -x);
        }
        // The hit point as each method's users compute it: `o + t d` for an epsilon, and
        // from the barycentrics (`p0 + b1 (p1 - p0) + b2 (p2 - p0)`) for `offset_ray`, as
        // Wächter and Binder prescribe: `o + t d` errs by ulps of the ray's length, which
        // 256 ulps of a coordinate near zero does not cover (a floor at y = -1.57 seen from
        // 1000 units away), while the barycentric point errs by ulps of the coordinates.
        let (b1, b2) = (h.barycentrics[0], h.barycentrics[1]);
        let p: [f64; 3] = match (spawn, f64s) {
            (Spawn::Epsilon(_), true) => [0, 1, 2].map(|k| r.origin[k] + h.t * r.direction[k]),
            (Spawn::Epsilon(_), false) => {
                let t = h.t as f32;
                [0, 1, 2].map(|k| (r.origin[k] as f32 + t * r.direction[k] as f32) as f64)
            }
            (Spawn::Offset, true) => {
                let (b1, b2) = (b1 as f64, b2 as f64);
                [0, 1, 2].map(|k| a[k] + b1 * (b[k] - a[k]) + b2 * (c[k] - a[k]))
            }
            (Spawn::Offset, false) => {
                let [a, b, c] = [a, b, c].map(|v| v.map(|x| x as f32));
                [0, 1, 2].map(|k| (a[k] + b1 * (b[k] - a[k]) + b2 * (c[k] - a[k])) as f64)
            }
        };
        let (origin, tmin) = match spawn {
            Spawn::Epsilon(e) => (p, e),
            Spawn::Offset if f64s => ([0, 1, 2].map(|k| offset_ray_f64(p[k], n[k])), 0.0),
            Spawn::Offset => (
                [0, 1, 2].map(|k| offset_ray_f32(p[k] as f32, n[k] as f32) as f64),
                0.0,
            ),
        };
        // A direction on the hemisphere around n (rejection sampling of the unit ball).
        let d = loop {
            let d = [rnd() * 2.0 - 1.0, rnd() * 2.0 - 1.0, rnd() * 2.0 - 1.0];
            let l = dot(d, d);
            if l > 1e-4 && l <= 1.0 {
                break if dot(d, n) < 0.0 { d.map(|x| -x) } else { d };
            }
        };
        let direction = if f64s { d } else { d.map(|x| x as f32 as f64) };
        rays.push(Ray {
            origin,
            direction,
            tmin,
            tmax: f64::INFINITY,
            ray_type: 0,
            precision: if f64s {
                ScalarType::F64
            } else {
                ScalarType::F32
            },
        });
        from.push(h.primitive);
    }
    let got = ctx.query_batch(root, &rays, false)?;
    let selfs = got
        .iter()
        .zip(&from)
        .filter(|(g, &p)| g.is_some_and(|g| g.primitive == p))
        .count();
    Ok((rays.len(), selfs))
}
