//! Rendering a loaded scene: one launch per sample, averaged, into the output buffer's
//! image.

use crate::part::{Part, PartInfo, PART_FORMAT};
use crate::scene::Scene;
use crate::shard::{self, SampleTree, Shard, Split};
use crate::Camera;
use rtx_host::*;
use rtx_ir::{ProgId, ScalarType, Type};

/// How to render.
pub struct RenderOptions<'a> {
    pub size: Option<[u32; 2]>,
    pub entry: usize,
    /// Launches averaged; the context variable `sample_index` (u32, when the module
    /// declares it) counts them from 0.
    pub spp: u32,
    pub progress: &'a (dyn Fn(u64, u64) + Sync),
    /// What runs the launches (the interpreter when `None`): how `rtxc render` plugs the JIT
    /// in without this crate depending on it.
    pub executor: Option<&'a dyn rtx_host::Executor>,
    /// Render one shard of the image (its tiles, or its block of samples) as a part file's
    /// contents ([`Rendered::part`]) instead of the whole image.
    pub shard: Option<(Shard, Split)>,
}

impl Default for RenderOptions<'_> {
    fn default() -> Self {
        RenderOptions {
            size: None,
            entry: 0,
            spp: 1,
            progress: &|_, _| {},
            executor: None,
            shard: None,
        }
    }
}

/// A rendered image: linear RGBA, row 0 at the top. For a shard, `rgba` is its preview
/// and `part` what a part file holds.
pub struct Rendered {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<f32>,
    pub stats: Vec<LaunchStats>,
    pub part: Option<Part>,
}

impl Scene {
    pub fn camera(&self) -> Option<Camera> {
        self.camera
    }

    /// Sets the camera variables the module declares (`eye`, `U`, `V`, `W`, all f32x3) for
    /// an image of `aspect` = width / height: the ray through pixel (x, y) is
    /// `W + dx U + dy V` with dx, dy in [-1, 1] across the image, y down.
    pub(crate) fn set_camera(&mut self, aspect: f64) -> Result<(), String> {
        let Some(c) = self.camera else { return Ok(()) };
        let (fwd, right, up) = c.frame();
        let h = (c.fov_y_deg.to_radians() / 2.0).tan();
        let f = |v: [f64; 3], s: f64| rtx_core::Value::f32x3(v.map(|x| (x * s) as f32));
        let vals = [
            ("eye", f(c.eye, 1.0)),
            ("U", f(right, h * aspect)),
            ("V", f(up, -h)),
            ("W", f(fwd, 1.0)),
        ];
        for (name, v) in vals {
            if self.ctx.module().find_var(name).is_some() {
                self.ctx
                    .set(Object::Context, name, v)
                    .map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    }

    /// Renders the output buffer: one launch per sample, averaged.
    pub fn render(&mut self, o: &RenderOptions) -> Result<Rendered, String> {
        let file = self.path.display().to_string();
        let Some((out, default_size)) = self.output else {
            return Err(format!("{file}: output: the scene names no output buffer"));
        };
        let [w, h] = o.size.unwrap_or(default_size);
        if w == 0 || h == 0 {
            let whence = if o.size.is_some() {
                "the requested image size"
            } else {
                "output.size"
            };
            return Err(format!("{file}: {whence}: {w}x{h} is empty"));
        }
        // Re-create launch-sized buffers at this size.
        if self.ctx.buffer(out).size() != [w, h, 1] {
            for name in self.launch_sized.clone() {
                let old = self.buffers[&name];
                let elem = self.ctx.buffer(old).element_type();
                let nb = self
                    .ctx
                    .create_buffer(elem, &[w, h])
                    .map_err(|e| e.to_string())?;
                self.rebind(old, nb);
                self.buffers.insert(name, nb);
                if old == out {
                    self.output = Some((nb, default_size));
                }
            }
        }
        let out = self.output.unwrap().0;
        let b = self.ctx.buffer(out);
        if b.size() != [w, h, 1] {
            return Err(format!("{file}: output: the output buffer is {:?}, not the image size {w}x{h} (give it size = \"launch\")", b.size()));
        }
        let lanes = match b.element_type() {
            Type::Scalar(ScalarType::F32) => 1,
            Type::Vector(ScalarType::F32, n) if n >= 3 => n as usize,
            t => {
                return Err(format!(
                    "{file}: output: an image needs an f32, f32x3 or f32x4 buffer, not {}",
                    self.ctx.module().type_name(t)
                ))
            }
        };
        self.set_camera(w as f64 / h as f64)?;
        let sample_var = self
            .ctx
            .module()
            .find_var("sample_index")
            .filter(|v| self.ctx.module().variables[v.index()].ty == Type::Scalar(ScalarType::U32))
            .is_some();
        let spp = o.spp.max(1);
        let (samples, tiles, side) = match o.shard {
            None => (0..spp, None, 0),
            Some((shard, Split::Tiles)) => {
                let side = shard::tile_side(w, h, shard.count);
                (0..spp, Some(shard::shard_tiles(w, h, side, shard)), side)
            }
            Some((shard, Split::Samples)) => (
                shard::sample_block(spp, shard).map_err(|e| format!("{file}: {e}"))?,
                None,
                0,
            ),
        };
        let mut tree = SampleTree::new(spp);
        let mut stats = Vec::new();
        let exec = o.executor.unwrap_or(&rtx_interp::Interp);
        for s in samples.clone() {
            if sample_var {
                self.ctx
                    .set(
                        Object::Context,
                        "sample_index",
                        rtx_core::Value::S(rtx_core::Scalar::U32(s)),
                    )
                    .map_err(|e| e.to_string())?;
            }
            let st = match &tiles {
                None => self.ctx.launch_on(exec, o.entry, &[w, h], None, o.progress),
                Some(t) => self
                    .ctx
                    .launch_ranges_on(exec, o.entry, &[w, h], t, o.progress),
            }
            .map_err(|e| format!("{file}: {e}"))?;
            stats.push(st);
            let px = self.ctx.buffer(out).to_f32s();
            let mut acc = vec![0f64; (w * h * 4) as usize];
            for (i, a) in acc.chunks_exact_mut(4).enumerate() {
                let p = &px[i * lanes..i * lanes + lanes];
                let rgba = match lanes {
                    1 => [p[0], p[0], p[0], 1.0],
                    3 => [p[0], p[1], p[2], 1.0],
                    _ => [p[0], p[1], p[2], p[3]],
                };
                for k in 0..4 {
                    a[k] = rgba[k] as f64;
                }
            }
            tree.push_sample(s, acc)
                .map_err(|e| format!("{file}: {e}"))?;
        }
        let Some((shard, split)) = o.shard else {
            return Ok(Rendered {
                width: w,
                height: h,
                rgba: shard::average(&tree.into_root()?, spp),
                stats,
                part: None,
            });
        };
        let mut info = PartInfo {
            format: PART_FORMAT.into(),
            engine: format!("rtx {}", env!("CARGO_PKG_VERSION")),
            scene: self.digest.clone(),
            program: shard::sha256_hex(rtx_ir::print_module(self.ctx.module()).as_bytes()),
            passes: format!("{:?}", self.ctx.config.passes.passes),
            precision: self.ctx.config.precision.label(),
            executor: exec.name().to_string(),
            entry: o.entry,
            width: w,
            height: h,
            spp,
            split,
            tile: side,
            shard: shard.index,
            shards: shard.count,
            samples: [samples.start, samples.end],
            nodes: Vec::new(),
        };
        let (rgba, sums) = match &tiles {
            Some(tiles) => {
                // Only the shard's own pixels: the rest of the buffer was never launched.
                let full = shard::average(&tree.into_root()?, spp);
                let mut rgba = vec![0f32; full.len()];
                shard::copy_tiles(&mut rgba, &full, w, tiles);
                (rgba, Vec::new())
            }
            None => {
                let nodes = tree.into_nodes();
                let mut own = vec![0f64; (w * h * 4) as usize];
                for (n, sums) in &nodes {
                    info.nodes.push(*n);
                    for (a, s) in own.iter_mut().zip(sums) {
                        *a += s;
                    }
                }
                let preview = shard::average(&own, samples.len() as u32);
                (preview, nodes.into_iter().map(|(_, s)| s).collect())
            }
        };
        Ok(Rendered {
            width: w,
            height: h,
            rgba: rgba.clone(),
            stats,
            part: Some(Part { info, rgba, sums }),
        })
    }

    /// Points every binding of buffer `old` at `new`.
    fn rebind(&mut self, old: BufferHandle, new: BufferHandle) {
        let m = self.ctx.module();
        let names: Vec<String> = m.buffers.iter().map(|b| b.name.clone()).collect();
        let mut objects = vec![Object::Context];
        objects.extend((0..m.programs.len()).map(|p| Object::Program(ProgId::new(p))));
        objects.extend(self.geometries.values().map(|g| Object::Geometry(*g)));
        objects.extend(self.instances.values().map(|i| Object::Instance(*i)));
        objects.extend(self.materials.values().map(|m| Object::Material(*m)));
        objects.extend(self.nodes.values().map(|n| Object::Node(*n)));
        for o in objects {
            for n in &names {
                if self.ctx.get(o, n) == Some(&Binding::Buffer(old)) {
                    let _ = self.ctx.set(o, n, new);
                }
            }
        }
    }
}
