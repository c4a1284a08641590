//! Collision detection and line of sight (the paper's section 8.4), built in code on the
//! host API with no scene file, as a game or a simulator embeds the engine: objects move
//! through a static mesh; each step, probe rays from every object find the surfaces near
//! it (closest hit) and one ray per pair of objects tells whether they see each other (any
//! hit). The programs are `examples/collision.rtx`; any executor launches them (the caller
//! passes the launch, so this crate needs neither).
//!
//! Everything the host computes (starting positions, probe directions, the motion) is f32
//! arithmetic in a fixed order, so a run is the same on every executor and thread count.

use crate::Launcher;
use rtx_host::{BufferHandle, BuildQuality, Context, HostError, NodeHandle, Object, Value};
use rtx_ir::{ScalarType, Type};

/// The programs (`examples/collision.rtx`).
pub const PROGRAMS: &str = include_str!("../../../examples/collision.rtx");

/// The probe and line of sight entry points, in the order [`World::new`] adds them.
pub const PROBE_ENTRY: usize = 0;
pub const SIGHT_ENTRY: usize = 1;

/// What a world simulates.
#[derive(Clone, Copy, Debug)]
pub struct Params {
    pub objects: u32,
    /// Probe rays per object (the paper: 512).
    pub probes: u32,
    /// Object radius, as a fraction of the mesh's bounding box diagonal: a probe that
    /// meets a surface nearer than this is a collision.
    pub radius: f32,
    /// Probe ray length, as a fraction of the diagonal.
    pub reach: f32,
    /// Distance moved per step, as a fraction of the diagonal.
    pub speed: f32,
    /// Seeds the starting positions and velocities.
    pub seed: u64,
}

impl Default for Params {
    fn default() -> Params {
        Params {
            objects: 4096,
            probes: 512,
            radius: 0.01,
            reach: 0.05,
            speed: 0.005,
            seed: 1,
        }
    }
}

/// One step's answers.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Per object and probe (object-major): the distance to the closest surface within
    /// reach, or infinity.
    pub probe_t: Vec<f32>,
    /// The collisions: (object, probe, distance) of each object's nearest probe hit closer
    /// than its radius (the lowest probe on ties).
    pub collisions: Vec<(u32, u32, f32)>,
    /// Whether objects i and j see each other, row-major `objects` x `objects`
    /// (symmetric; an object sees itself).
    pub visible: Vec<bool>,
}

impl Step {
    /// Pairs that see each other, counted once.
    pub fn visible_pairs(&self, objects: u32) -> u64 {
        let n = objects as usize;
        (0..n)
            .map(|i| (i + 1..n).filter(|&j| self.visible[i * n + j]).count() as u64)
            .sum()
    }
}

/// The scene, the objects and the buffers the programs read and write.
pub struct World {
    pub ctx: Context,
    pub root: NodeHandle,
    pub params: Params,
    /// Object centres and velocities (per step).
    pub positions: Vec<[f32; 3]>,
    pub velocities: Vec<[f32; 3]>,
    /// The probe directions, unit length, the same for every object.
    pub directions: Vec<[f32; 3]>,
    /// The mesh's bounding box and its diagonal's length.
    pub lo: [f32; 3],
    pub hi: [f32; 3],
    pub diagonal: f32,
    centers: BufferHandle,
    probe_t: BufferHandle,
    blocked: BufferHandle,
}

/// SplitMix64: a small generator with a fixed sequence for a seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// `n` directions spread evenly over the sphere (a Fibonacci lattice), unit length.
pub fn probe_directions(n: u32) -> Vec<[f32; 3]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|k| {
            let y = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).max(0.0).sqrt();
            let a = golden * k as f64;
            [(r * a.cos()) as f32, y as f32, (r * a.sin()) as f32]
        })
        .collect()
}

fn f32_buffer(ctx: &mut Context, data: &[f32]) -> Result<BufferHandle, HostError> {
    let b = ctx.create_buffer(Type::Scalar(ScalarType::F32), &[data.len().max(1) as u32])?;
    write_f32(ctx, b, data);
    Ok(b)
}

fn write_f32(ctx: &Context, b: BufferHandle, data: &[f32]) {
    let mut m = ctx.buffer(b).map_mut();
    for (k, x) in data.iter().enumerate() {
        m[4 * k..4 * k + 4].copy_from_slice(&x.to_le_bytes());
    }
}

fn words(ctx: &Context, b: BufferHandle) -> Vec<u32> {
    ctx.buffer(b)
        .map()
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

impl World {
    /// A world over `mesh`: objects start at seeded random points inside the middle 80 % of
    /// its bounding box, each with a seeded random direction of motion.
    pub fn new(mesh: rtx_host::TriangleMesh, params: Params) -> Result<World, HostError> {
        if params.objects < 2 || params.probes == 0 {
            return Err(HostError::new(format!(
                "a collision world needs at least 2 objects and 1 probe (got {} and {})",
                params.objects, params.probes
            )));
        }
        let pairs_grid = params.objects as u64 * (params.objects / 2) as u64;
        if params.objects as u64 * params.probes as u64 > u32::MAX as u64
            || pairs_grid > u32::MAX as u64
        {
            return Err(HostError::new(format!(
                "{} objects with {} probes each are more rays than one launch holds",
                params.objects, params.probes
            )));
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in &mesh.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        if mesh.vertices.is_empty() || (0..3).any(|k| !(hi[k] - lo[k]).is_finite()) {
            return Err(HostError::new(
                "the collision mesh has no finite bounding box",
            ));
        }
        let diagonal = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f32>().sqrt();
        let module = rtx_reader::parse_and_verify(PROGRAMS)
            .map_err(|e| HostError::new(format!("collision.rtx: {e:?}")))?;
        let mut ctx = Context::new(module);
        let p = |ctx: &Context, n: &str| ctx.program(n);
        let probe = p(&ctx, "probe_rays")?;
        let sight = p(&ctx, "sight_rays")?;
        ctx.add_entry(probe, None)?;
        ctx.add_entry(sight, None)?;
        ctx.set_miss(0, Some(p(&ctx, "probe_miss")?))?;
        let m = ctx.create_material("surface");
        ctx.set_closest_hit(m, 0, Some(p(&ctx, "probe_hit")?))?;
        ctx.set_any_hit(m, 1, Some(p(&ctx, "sight_blocked")?))?;
        let g = ctx.create_triangles("static", mesh)?;
        let i = ctx.create_instance("static", g, vec![m])?;
        let acc = ctx.create_acceleration(BuildQuality::Sah);
        let root = ctx.create_geometry_group("static", vec![i], acc)?;

        let mut rng = Rng(params.seed);
        let n = params.objects as usize;
        let mut positions = Vec::with_capacity(n);
        let mut velocities = Vec::with_capacity(n);
        for _ in 0..n {
            let mut c = [0f32; 3];
            for k in 0..3 {
                c[k] = lo[k] + (hi[k] - lo[k]) * (0.1 + 0.8 * rng.unit());
            }
            positions.push(c);
            let d = probe_directions_one(rng.unit(), rng.unit());
            velocities.push(d.map(|x| x * params.speed * diagonal));
        }
        let directions = probe_directions(params.probes);
        let flat_dirs: Vec<f32> = directions.iter().flatten().copied().collect();
        let dirs = f32_buffer(&mut ctx, &flat_dirs)?;
        let centers = f32_buffer(&mut ctx, &vec![0.0; 3 * n])?;
        let probe_t = ctx.create_buffer(
            Type::Scalar(ScalarType::F32),
            &[params.objects * params.probes],
        )?;
        let blocked = ctx.create_buffer(Type::Scalar(ScalarType::U32), &[pairs_grid as u32])?;
        let c = Object::Context;
        ctx.set(c, "top", root)?;
        ctx.set(c, "centers", centers)?;
        ctx.set(c, "dirs", dirs)?;
        ctx.set(c, "probe_t", probe_t)?;
        ctx.set(c, "blocked", blocked)?;
        let u32v = |x: u32| Value::S(rtx_host::Scalar::U32(x));
        let f32v = |x: f32| Value::S(rtx_host::Scalar::F32(x));
        ctx.set(c, "objects", u32v(params.objects))?;
        ctx.set(c, "probes", u32v(params.probes))?;
        ctx.set(c, "reach", f32v(params.reach * diagonal))?;
        ctx.set(c, "eps", f32v(1e-4))?;
        Ok(World {
            ctx,
            root,
            params,
            positions,
            velocities,
            directions,
            lo,
            hi,
            diagonal,
            centers,
            probe_t,
            blocked,
        })
    }

    /// Runs the queries for the objects where they are now, then moves them: an object
    /// that collides turns away from its nearest surface (its velocity reflected about the
    /// probe direction that met it, if it was moving toward it); one that would leave the
    /// bounding box turns back along that axis.
    pub fn step(&mut self, launch: &mut Launcher) -> Result<Step, HostError> {
        let answers = self.query(launch)?;
        let radius = self.params.radius * self.diagonal;
        for &(o, k, _) in &answers.collisions {
            let d = self.directions[k as usize];
            let v = &mut self.velocities[o as usize];
            let toward = v[0] * d[0] + v[1] * d[1] + v[2] * d[2];
            if toward > 0.0 {
                for a in 0..3 {
                    v[a] -= 2.0 * toward * d[a];
                }
            }
        }
        for (p, v) in self.positions.iter_mut().zip(&mut self.velocities) {
            for a in 0..3 {
                let next = p[a] + v[a];
                if next < self.lo[a] + radius || next > self.hi[a] - radius {
                    v[a] = -v[a];
                } else {
                    p[a] = next;
                }
            }
        }
        Ok(answers)
    }

    /// The probe and line of sight answers for the objects where they are now.
    pub fn query(&mut self, launch: &mut Launcher) -> Result<Step, HostError> {
        let n = self.params.objects;
        let flat: Vec<f32> = self.positions.iter().flatten().copied().collect();
        write_f32(&self.ctx, self.centers, &flat);
        launch(&mut self.ctx, PROBE_ENTRY, &[n * self.params.probes])?;
        launch(&mut self.ctx, SIGHT_ENTRY, &[n, n / 2])?;
        let probe_t: Vec<f32> = words(&self.ctx, self.probe_t)
            .into_iter()
            .map(f32::from_bits)
            .collect();
        let radius = self.params.radius * self.diagonal;
        let p = self.params.probes as usize;
        let mut collisions = Vec::new();
        for o in 0..n as usize {
            let row = &probe_t[o * p..(o + 1) * p];
            let mut best: Option<(usize, f32)> = None;
            for (k, &t) in row.iter().enumerate() {
                if t < radius && best.is_none_or(|(_, b)| t < b) {
                    best = Some((k, t));
                }
            }
            if let Some((k, t)) = best {
                collisions.push((o as u32, k as u32, t));
            }
        }
        let blocked = words(&self.ctx, self.blocked);
        let nn = n as usize;
        let half = nn / 2;
        let mut visible = vec![false; nn * nn];
        for i in 0..nn {
            visible[i * nn + i] = true;
        }
        for r in 0..nn {
            for c in 0..half {
                let v = blocked[r * half + c];
                if v == 2 {
                    continue;
                }
                let j = (r + c + 1) % nn;
                let seen = v == 0;
                visible[r * nn + j] = seen;
                visible[j * nn + r] = seen;
            }
        }
        Ok(Step {
            probe_t,
            collisions,
            visible,
        })
    }

    /// Probe `k` of object `o` as the programs trace it: (origin, direction, tmin, tmax),
    /// for an oracle to check.
    pub fn probe_ray(&self, o: usize, k: usize) -> ([f32; 3], [f32; 3], f32, f32) {
        (
            self.positions[o],
            self.directions[k],
            0.0,
            self.params.reach * self.diagonal,
        )
    }

    /// The line of sight ray from object `i` to object `j`, as the programs make it.
    pub fn sight_ray(&self, i: usize, j: usize) -> ([f32; 3], [f32; 3], f32, f32) {
        let (a, e) = (self.positions[i], self.positions[j]);
        let eps = 1e-4f32;
        (
            [a[0], a[1], a[2]],
            [e[0] - a[0], e[1] - a[1], e[2] - a[2]],
            eps,
            1.0 - eps,
        )
    }

    /// The answers as JSON: the step's collisions and its visibility matrix as rows of 0
    /// and 1.
    pub fn json(&self, steps: &[Step]) -> String {
        use std::fmt::Write;
        let n = self.params.objects as usize;
        let mut s = String::new();
        let _ = write!(
            s,
            "{{\"objects\":{},\"probes\":{},\"steps\":[",
            self.params.objects, self.params.probes
        );
        for (k, st) in steps.iter().enumerate() {
            if k > 0 {
                s.push(',');
            }
            s.push_str("{\"collisions\":[");
            for (c, &(o, p, t)) in st.collisions.iter().enumerate() {
                if c > 0 {
                    s.push(',');
                }
                let _ = write!(s, "{{\"object\":{o},\"probe\":{p},\"distance\":{t}}}");
            }
            let _ = write!(
                s,
                "],\"visible_pairs\":{},\"visible\":[",
                st.visible_pairs(self.params.objects)
            );
            for i in 0..n {
                if i > 0 {
                    s.push(',');
                }
                s.push('"');
                for j in 0..n {
                    s.push(if st.visible[i * n + j] { '1' } else { '0' });
                }
                s.push('"');
            }
            s.push_str("]}");
        }
        s.push_str("]}\n");
        s
    }
}

/// A unit direction from two uniform numbers (uniform over the sphere).
fn probe_directions_one(u: f32, v: f32) -> [f32; 3] {
    let y = 1.0 - 2.0 * u;
    let r = (1.0 - y * y).max(0.0).sqrt();
    let a = 2.0 * std::f32::consts::PI * v;
    [r * a.cos(), y, r * a.sin()]
}
