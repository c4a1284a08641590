//! Batch ray queries through a built-in ray program (`query.rtx`), so that `rtxc trace`
//! runs the same pipeline as a render: a ray generation program reads each ray from a
//! buffer and traces it; a closest hit program records the distance and primitive, or a
//! constant any hit program marks the ray occluded.

use rtx_host::{BufferHandle, BuildQuality, Context, HostError, NodeHandle, Object, Ray, Value};
use rtx_ir::{ScalarType, Type};

/// The built-in ray program.
pub const PROGRAMS: &str = include_str!("query.rtx");

/// A context over one mesh with the query programs bound.
pub struct QueryScene {
    pub ctx: Context,
    pub root: NodeHandle,
    rays: Option<BufferHandle>,
    t: Option<BufferHandle>,
    prim: Option<BufferHandle>,
    occluded: Option<BufferHandle>,
}

impl QueryScene {
    pub fn new(
        mesh: rtx_host::TriangleMesh,
        quality: BuildQuality,
    ) -> Result<QueryScene, HostError> {
        let module = rtx_reader::parse_and_verify(PROGRAMS)
            .map_err(|e| HostError::new(format!("query.rtx: {e:?}")))?;
        let mut ctx = Context::new(module);
        let p = |ctx: &Context, n: &str| ctx.program(n);
        let raygen = p(&ctx, "query")?;
        ctx.add_entry(raygen, None)?;
        ctx.set_miss(0, Some(p(&ctx, "nothing")?))?;
        let m = ctx.create_material("query");
        ctx.set_closest_hit(m, 0, Some(p(&ctx, "record")?))?;
        ctx.set_any_hit(m, 1, Some(p(&ctx, "occluded")?))?;
        let g = ctx.create_triangles("mesh", mesh)?;
        let i = ctx.create_instance("mesh", g, vec![m])?;
        let acc = ctx.create_acceleration(quality);
        let root = ctx.create_geometry_group("mesh", vec![i], acc)?;
        ctx.set(Object::Context, "top", root)?;
        Ok(QueryScene {
            ctx,
            root,
            rays: None,
            t: None,
            prim: None,
            occluded: None,
        })
    }

    /// Loads `rays` (tmin 0) and the query kind; a launch over `rays.len()` then answers.
    pub fn set_rays(&mut self, rays: &[Ray], any: bool) -> Result<(), HostError> {
        let n = rays.len() as u32;
        if rays.len() > u32::MAX as usize / 7 {
            return Err(HostError::new(format!(
                "{} rays are more than one launch holds",
                rays.len()
            )));
        }
        let f32s = Type::Scalar(ScalarType::F32);
        let buf = self.ctx.create_buffer(f32s, &[7 * n.max(1)])?;
        {
            let mut data = self.ctx.buffer(buf).map_mut();
            for (k, r) in rays.iter().enumerate() {
                let v = [
                    r.origin[0],
                    r.origin[1],
                    r.origin[2],
                    r.direction[0],
                    r.direction[1],
                    r.direction[2],
                    r.tmax,
                ];
                for (j, x) in v.iter().enumerate() {
                    let at = 4 * (7 * k + j);
                    data[at..at + 4].copy_from_slice(&(*x as f32).to_le_bytes());
                }
            }
        }
        let t = self.ctx.create_buffer(f32s, &[n.max(1)])?;
        let prim = self
            .ctx
            .create_buffer(Type::Scalar(ScalarType::I32), &[n.max(1)])?;
        let occ = self
            .ctx
            .create_buffer(Type::Scalar(ScalarType::U32), &[n.max(1)])?;
        let c = Object::Context;
        self.ctx.set(c, "rays", buf)?;
        self.ctx.set(c, "t", t)?;
        self.ctx.set(c, "prim", prim)?;
        self.ctx.set(c, "occluded", occ)?;
        self.ctx
            .set(c, "mode", Value::S(rtx_host::Scalar::U32(any as u32)))?;
        (self.rays, self.t, self.prim, self.occluded) = (Some(buf), Some(t), Some(prim), Some(occ));
        Ok(())
    }

    fn words(&self, b: Option<BufferHandle>) -> Vec<[u8; 4]> {
        match b {
            Some(b) => self
                .ctx
                .buffer(b)
                .map()
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect(),
            None => Vec::new(),
        }
    }

    /// The closest-hit answers of the last launch: (t, primitive), `None` for a miss.
    pub fn closest(&self, n: usize) -> Vec<Option<(f32, i32)>> {
        let t = self.words(self.t);
        let p = self.words(self.prim);
        (0..n)
            .map(|k| {
                let pr = i32::from_le_bytes(p[k]);
                (pr >= 0).then(|| (f32::from_le_bytes(t[k]), pr))
            })
            .collect()
    }

    /// The any-hit answers of the last launch.
    pub fn occluded(&self, n: usize) -> Vec<bool> {
        let o = self.words(self.occluded);
        (0..n).map(|k| u32::from_le_bytes(o[k]) != 0).collect()
    }
}
