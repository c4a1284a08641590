//! Photon mapping (the paper's section 8.3) on the host API: `examples/photons.rtx` emits
//! photons from a point light into a photon map through an atomic counter (entry 0), the
//! host sorts the map into a uniform grid, and a gather launch (entry 1) estimates each
//! pixel's radiance from the photons near its eye ray's hit. The caller passes the launch,
//! so any executor runs it.
//!
//! The appends arrive in whatever order the executor's threads make them; sorting by cell,
//! then by the photons' bits, gives the same map, and so the same image, every time.

use crate::Launcher;
use rtx_host::{BufferHandle, BuildQuality, Context, HostError, NodeHandle, Object, Value};
use rtx_ir::{ScalarType, Type};

/// The programs (`examples/photons.rtx`).
pub const PROGRAMS: &str = include_str!("../../../examples/photons.rtx");
pub const EMIT_ENTRY: usize = 0;
pub const GATHER_ENTRY: usize = 1;

/// The most grid cells the host builds (the cell size grows past the radius to keep to it).
const MAX_CELLS: u64 = 1 << 22;

/// What a photon map traces.
#[derive(Clone, Copy, Debug)]
pub struct Params {
    /// Photons emitted per emit launch (one launch index each).
    pub photons: u32,
    /// Photon hits the map holds; later appends are dropped (and counted).
    pub capacity: u32,
    /// The gather radius.
    pub radius: f32,
    pub light_pos: [f32; 3],
    /// The light's power, split evenly over the photons.
    pub light_power: [f32; 3],
    /// The surfaces' diffuse albedo (Russian roulette continues a photon with probability
    /// max(Kd)).
    pub kd: [f32; 3],
}

/// The scene, its photon map and the gather's camera.
pub struct PhotonMap {
    pub ctx: Context,
    pub root: NodeHandle,
    pub params: Params,
    count: BufferHandle,
    pos: BufferHandle,
    power: BufferHandle,
    output: Option<(BufferHandle, [u32; 2])>,
}

/// The photon map after an emit launch, sorted into the grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Photons {
    pub pos: Vec<[f32; 3]>,
    pub power: Vec<[f32; 3]>,
    /// Appends past the capacity.
    pub dropped: u64,
}

fn f32x3_words(b: &[u8]) -> Vec<[f32; 3]> {
    b.chunks_exact(12)
        .map(|c| {
            let f =
                |k: usize| f32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]]);
            [f(0), f(1), f(2)]
        })
        .collect()
}

impl PhotonMap {
    /// A photon map over `mesh`, every triangle diffuse with albedo `params.kd`.
    pub fn new(mesh: rtx_host::TriangleMesh, params: Params) -> Result<PhotonMap, HostError> {
        let radius_ok = params.radius.is_finite() && params.radius > 0.0;
        if params.photons == 0 || params.capacity == 0 || !radius_ok {
            return Err(HostError::new(format!(
                "a photon map needs photons, capacity and a positive radius (got {}, {}, {})",
                params.photons, params.capacity, params.radius
            )));
        }
        let module = rtx_reader::parse_and_verify(PROGRAMS)
            .map_err(|e| HostError::new(format!("photons.rtx: {e:?}")))?;
        let mut ctx = Context::new(module);
        let p = |ctx: &Context, n: &str| ctx.program(n);
        ctx.add_entry(p(&ctx, "emit")?, None)?;
        ctx.add_entry(p(&ctx, "gather")?, None)?;
        ctx.set_miss(1, Some(p(&ctx, "background")?))?;
        let m = ctx.create_material("diffuse");
        ctx.set_closest_hit(m, 0, Some(p(&ctx, "deposit")?))?;
        ctx.set_closest_hit(m, 1, Some(p(&ctx, "estimate")?))?;
        let g = ctx.create_triangles("scene", mesh)?;
        let i = ctx.create_instance("scene", g, vec![m])?;
        let acc = ctx.create_acceleration(BuildQuality::Sah);
        let root = ctx.create_geometry_group("scene", vec![i], acc)?;
        let v3 = Type::Vector(ScalarType::F32, 3);
        let count = ctx.create_buffer(Type::Scalar(ScalarType::U32), &[1])?;
        let pos = ctx.create_buffer(v3, &[params.capacity])?;
        let power = ctx.create_buffer(v3, &[params.capacity])?;
        let cells = ctx.create_buffer(Type::Scalar(ScalarType::U32), &[1])?;
        let c = Object::Context;
        let f32v = |x: f32| Value::S(rtx_host::Scalar::F32(x));
        ctx.set(c, "top", root)?;
        ctx.set(c, "photon_count", count)?;
        ctx.set(c, "photon_pos", pos)?;
        ctx.set(c, "photon_power", power)?;
        ctx.set(c, "cell_start", cells)?;
        ctx.set(c, "light_pos", Value::f32x3(params.light_pos))?;
        ctx.set(c, "light_power", Value::f32x3(params.light_power))?;
        ctx.set(c, "Kd", Value::f32x3(params.kd))?;
        ctx.set(c, "radius", f32v(params.radius))?;
        ctx.set(c, "scene_epsilon", f32v(1e-4))?;
        ctx.set(c, "bg_color", Value::f32x3([0.0; 3]))?;
        ctx.set(c, "grid_lo", Value::f32x3([0.0; 3]))?;
        ctx.set(c, "grid_cell", f32v(1.0))?;
        ctx.set(
            c,
            "grid_dims",
            Value::V([0, 0, 0, 0].map(rtx_host::Scalar::I32), 3),
        )?;
        Ok(PhotonMap {
            ctx,
            root,
            params,
            count,
            pos,
            power,
            output: None,
        })
    }

    /// Emits `params.photons` photons, then sorts the map into the gather's grid.
    pub fn emit(&mut self, launch: &mut Launcher) -> Result<Photons, HostError> {
        self.ctx.buffer(self.count).map_mut().fill(0);
        launch(&mut self.ctx, EMIT_ENTRY, &[self.params.photons])?;
        let appended = {
            let m = self.ctx.buffer(self.count).map();
            u32::from_le_bytes([m[0], m[1], m[2], m[3]]) as u64
        };
        let n = appended.min(self.params.capacity as u64) as usize;
        let pos = f32x3_words(&self.ctx.buffer(self.pos).map())[..n].to_vec();
        let power = f32x3_words(&self.ctx.buffer(self.power).map())[..n].to_vec();
        // The grid: cells of at least the radius over the photons' bounds.
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &pos {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if n == 0 {
            (lo, hi) = ([0.0; 3], [0.0; 3]);
        }
        let mut cell = self.params.radius;
        let dims = |cell: f32| {
            (0..3)
                .map(|k| (((hi[k] - lo[k]) / cell).floor() as u64 + 1).max(1))
                .collect::<Vec<u64>>()
        };
        while dims(cell).iter().product::<u64>() > MAX_CELLS {
            cell *= 2.0;
        }
        let d = dims(cell);
        let cell_of = |p: &[f32; 3]| {
            let c: Vec<u64> = (0..3)
                .map(|k| (((p[k] - lo[k]) / cell).floor().max(0.0) as u64).min(d[k] - 1))
                .collect();
            (c[2] * d[1] + c[1]) * d[0] + c[0]
        };
        let mut order: Vec<usize> = (0..n).collect();
        let key = |i: usize| {
            (
                cell_of(&pos[i]),
                pos[i].map(f32::to_bits),
                power[i].map(f32::to_bits),
            )
        };
        order.sort_by_key(|&i| key(i));
        let sorted = Photons {
            pos: order.iter().map(|&i| pos[i]).collect(),
            power: order.iter().map(|&i| power[i]).collect(),
            dropped: appended - n as u64,
        };
        let cells = d.iter().product::<u64>() as usize;
        let mut start = vec![0u32; cells + 1];
        for p in &sorted.pos {
            start[cell_of(p) as usize + 1] += 1;
        }
        for k in 0..cells {
            start[k + 1] += start[k];
        }
        {
            let mut m = self.ctx.buffer(self.pos).map_mut();
            for (k, p) in sorted.pos.iter().enumerate() {
                for (j, x) in p.iter().enumerate() {
                    m[12 * k + 4 * j..12 * k + 4 * j + 4].copy_from_slice(&x.to_le_bytes());
                }
            }
        }
        {
            let mut m = self.ctx.buffer(self.power).map_mut();
            for (k, p) in sorted.power.iter().enumerate() {
                for (j, x) in p.iter().enumerate() {
                    m[12 * k + 4 * j..12 * k + 4 * j + 4].copy_from_slice(&x.to_le_bytes());
                }
            }
        }
        let cb = self
            .ctx
            .create_buffer(Type::Scalar(ScalarType::U32), &[start.len() as u32])?;
        {
            let mut m = self.ctx.buffer(cb).map_mut();
            for (k, s) in start.iter().enumerate() {
                m[4 * k..4 * k + 4].copy_from_slice(&s.to_le_bytes());
            }
        }
        let c = Object::Context;
        self.ctx.set(c, "cell_start", cb)?;
        self.ctx.set(c, "grid_lo", Value::f32x3(lo))?;
        self.ctx
            .set(c, "grid_cell", Value::S(rtx_host::Scalar::F32(cell)))?;
        let di = [d[0] as i32, d[1] as i32, d[2] as i32, 0];
        self.ctx
            .set(c, "grid_dims", Value::V(di.map(rtx_host::Scalar::I32), 3))?;
        Ok(sorted)
    }

    /// The gather launch: a pinhole camera (the `../shared/scenes` convention) over a
    /// `width` x `height` image; returns the radiance per pixel, row by row.
    pub fn gather(
        &mut self,
        launch: &mut Launcher,
        camera: &rtx_scene::Camera,
        size: [u32; 2],
    ) -> Result<Vec<[f32; 3]>, HostError> {
        let out = match self.output {
            Some((b, s)) if s == size => b,
            _ => {
                let b = self
                    .ctx
                    .create_buffer(Type::Vector(ScalarType::F32, 4), &size)?;
                self.ctx.set(Object::Context, "output", b)?;
                self.output = Some((b, size));
                b
            }
        };
        let (fwd, right, up) = camera.frame();
        let h = (camera.fov_y_deg.to_radians() / 2.0).tan();
        let aspect = size[0] as f64 / size[1].max(1) as f64;
        let f = |v: [f64; 3], s: f64| Value::f32x3(v.map(|x| (x * s) as f32));
        let c = Object::Context;
        self.ctx.set(c, "eye", f(camera.eye, 1.0))?;
        self.ctx.set(c, "U", f(right, h * aspect))?;
        self.ctx.set(c, "V", f(up, -h))?;
        self.ctx.set(c, "W", f(fwd, 1.0))?;
        launch(&mut self.ctx, GATHER_ENTRY, &size)?;
        let m = self.ctx.buffer(out).map();
        Ok(m.chunks_exact(16)
            .map(|p| {
                let g = |k: usize| {
                    f32::from_le_bytes([p[4 * k], p[4 * k + 1], p[4 * k + 2], p[4 * k + 3]])
                };
                [g(0), g(1), g(2)]
            })
            .collect())
    }
}
