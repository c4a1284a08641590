//! The paper's Table 1 workload, ambient occlusion, in two forms over the same context:
//! the IR programs of `examples/ao.rtx` (launched by any backend) and [`handwritten`], a
//! Rust renderer with the shading hard-coded that makes the same rays with the same f32
//! operations and queries the same BVH through the same traversal. Both give the same image
//! bit for bit, so their time difference is the cost of programmability.

use rayon::prelude::*;
use rtx_host::PACKET;
use rtx_host::{BufferHandle, BuildQuality, Context, HostError, NodeHandle, Object, Ray, Value};
use rtx_ir::{ScalarType, Type};
use rtx_scene::Camera;

/// The AO programs (`examples/ao.rtx`).
pub const PROGRAMS: &str = include_str!("../../../examples/ao.rtx");

/// What both renderers need: the context (built), its root, the output buffer and the
/// camera and AO parameters as the programs read them.
pub struct AoScene {
    pub ctx: Context,
    pub root: NodeHandle,
    pub out: BufferHandle,
    pub params: AoParams,
}

#[derive(Clone, Copy, Debug)]
pub struct AoParams {
    pub width: u32,
    pub height: u32,
    pub eye: [f32; 3],
    pub u: [f32; 3],
    pub v: [f32; 3],
    pub w: [f32; 3],
    pub eps: f32,
    pub radius: f32,
    pub samples: u32,
}

/// Builds the AO context over `mesh` seen by `cam` at `width` x `height`, with `samples`
/// occlusion rays per hit, offset 1e-4 and reach 0.1 of the mesh's diagonal (the peers'
/// conventions).
pub fn scene(
    mesh: rtx_host::TriangleMesh,
    cam: &Camera,
    width: u32,
    height: u32,
    samples: u32,
    quality: BuildQuality,
) -> Result<AoScene, HostError> {
    let module = rtx_reader::parse_and_verify(PROGRAMS)
        .map_err(|e| HostError::new(format!("examples/ao.rtx: {e:?}")))?;
    let diag = crate::rays::diagonal(&mesh);
    let (fwd, right, up) = cam.frame();
    let th = (cam.fov_y_deg.to_radians() * 0.5).tan();
    let aspect = width as f64 / height as f64;
    let f3 = |a: [f64; 3], s: f64| a.map(|x| (x * s) as f32);
    let params = AoParams {
        width,
        height,
        eye: f3(cam.eye, 1.0),
        u: f3(right, th * aspect),
        v: f3(up, th),
        w: f3(fwd, 1.0),
        eps: (1e-4 * diag) as f32,
        radius: (0.1 * diag) as f32,
        samples,
    };
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n);
    let camera = p(&ctx, "ao_camera")?;
    ctx.add_entry(camera, None)?;
    ctx.set_miss(0, Some(p(&ctx, "ao_background")?))?;
    let m = ctx.create_material("ao");
    ctx.set_closest_hit(m, 0, Some(p(&ctx, "ao_shade")?))?;
    ctx.set_any_hit(m, 1, Some(p(&ctx, "ao_occluded")?))?;
    let g = ctx.create_triangles("mesh", mesh)?;
    let i = ctx.create_instance("mesh", g, vec![m])?;
    let acc = ctx.create_acceleration(quality);
    let root = ctx.create_geometry_group("mesh", vec![i], acc)?;
    let c = Object::Context;
    ctx.set(c, "top", root)?;
    ctx.set(c, "eye", Value::f32x3(params.eye))?;
    ctx.set(c, "U", Value::f32x3(params.u))?;
    ctx.set(c, "V", Value::f32x3(params.v))?;
    ctx.set(c, "W", Value::f32x3(params.w))?;
    ctx.set(c, "eps", Value::S(rtx_host::Scalar::F32(params.eps)))?;
    ctx.set(c, "radius", Value::S(rtx_host::Scalar::F32(params.radius)))?;
    ctx.set(c, "samples", Value::S(rtx_host::Scalar::U32(samples)))?;
    let out = ctx.create_buffer(Type::Scalar(ScalarType::F32), &[width, height])?;
    ctx.set(c, "out", out)?;
    ctx.build()?;
    Ok(AoScene {
        ctx,
        root,
        out,
        params,
    })
}

fn ray(o: [f32; 3], d: [f32; 3], tmax: f32) -> Ray {
    Ray {
        origin: o.map(|x| x as f64),
        direction: d.map(|x| x as f64),
        tmin: 0.0,
        tmax: tmax as f64,
        ray_type: 0,
        precision: ScalarType::F32,
    }
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    a.map(|x| x * s)
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// One xorshift32 step and the 24-bit uniform it gives (as `examples/ao.rtx`).
fn next(seed: &mut u32) -> f32 {
    *seed ^= *seed << 13;
    *seed ^= *seed >> 17;
    *seed ^= *seed << 5;
    (*seed >> 8) as f32 * 5.960_464_5e-8
}

/// The hand-written renderer: the AO image (row-major, `width` x `height`) and the number
/// of rays it traced. Queries run on the host's traversal in parallel bands of two rows,
/// a 4x2 tile of pixels at a time as the JIT's lane groups take them: their primary rays as
/// one packet, then their AO rays sample by sample as one packet each (where the host can
/// take them as packets).
pub fn handwritten(s: &AoScene) -> Result<(Vec<f32>, u64), HostError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(s.ctx.config.threads.unwrap_or(0))
        .build()
        .map_err(|e| HostError::new(format!("threads: {e}")))?;
    s.ctx
        .with_queries(|q, packet, _| pool.install(|| render_tiles(s, q, packet)))
}

/// The answers for `rays` (at most [`PACKET`]): one packet traversal, or one query each.
fn trace_all(
    query: &rtx_host::Queries,
    packet: &rtx_host::PacketQueries,
    root: rtx_host::NodeHandle,
    rays: &[rtx_host::Ray],
    any: bool,
) -> Result<[Option<rtx_host::QueryHit>; PACKET], HostError> {
    if let Some(h) = packet(root, rays, any, None) {
        return Ok(h);
    }
    let mut out = [None; PACKET];
    for (o, r) in out.iter_mut().zip(rays) {
        *o = query(root, r, any, None)?;
    }
    Ok(out)
}

/// What a pixel's AO rays start from: the hit point, the normal and its tangent frame, and
/// the pixel's random sequence.
#[derive(Clone, Copy, Default)]
struct Frame {
    pt: [f32; 3],
    n: [f32; 3],
    tv: [f32; 3],
    bv: [f32; 3],
    seed: u32,
}

fn render_tiles(
    s: &AoScene,
    query: &rtx_host::Queries,
    packet: &rtx_host::PacketQueries,
) -> Result<(Vec<f32>, u64), HostError> {
    let p = s.params;
    let (ctx, root) = (&s.ctx, s.root);
    // The JIT's tile (`rtx_host::LaunchRange::tiled_indices`): 4x2, clipped at the edges.
    const TILE: [u32; 2] = [4, 2];
    const _: () = assert!((TILE[0] * TILE[1]) as usize == PACKET);
    let bands: Vec<Result<(Vec<f32>, u64), HostError>> = (0..p.height.div_ceil(TILE[1]))
        .into_par_iter()
        .map(|band| {
            let y0 = band * TILE[1];
            let rows = TILE[1].min(p.height - y0);
            let mut out = vec![0f32; (p.width * rows) as usize];
            let mut rays = 0u64;
            for x0 in (0..p.width).step_by(TILE[0] as usize) {
                let cols = TILE[0].min(p.width - x0);
                let count = (cols * rows) as usize;
                // The tile's pixels in the JIT's lane order, row by row.
                let mut pixels = [(0u32, 0u32); PACKET];
                for (i, px) in (y0..y0 + rows)
                    .flat_map(|y| (x0..x0 + cols).map(move |x| (x, y)))
                    .enumerate()
                {
                    pixels[i] = px;
                }
                let pixel = |i: usize| pixels[i];
                let mut dirs = [[0f32; 3]; PACKET];
                let mut primary = [ray([0.0; 3], [0.0; 3], 0.0); PACKET];
                for i in 0..count {
                    let (x, y) = pixel(i);
                    let sx = (x as f32 + 0.5) / p.width as f32 * 2.0 - 1.0;
                    let sy = 1.0 - (y as f32 + 0.5) / p.height as f32 * 2.0;
                    let d = add(add(p.w, scale(p.u, sx)), scale(p.v, sy));
                    let inv = 1.0 / dot(d, d).sqrt();
                    dirs[i] = scale(d, inv);
                    primary[i] = ray(p.eye, dirs[i], f32::INFINITY);
                }
                rays += count as u64;
                let hits = trace_all(query, packet, root, &primary[..count], false)?;
                let mut frames = [None; PACKET];
                for i in 0..count {
                    let Some(h) = hits[i] else { continue };
                    let ((x, y), d, t) = (pixel(i), dirs[i], h.t as f32);
                    let mesh = match &ctx.geometry(ctx.instance(h.instance).geometry).kind {
                        rtx_host::GeometryKind::Triangles(m) => m,
                        _ => unreachable!("the AO scene is one triangle mesh"),
                    };
                    // The geometric normal alone, as the programs declare only it.
                    let mut n = rtx_host::triangle_normal(mesh, h.primitive);
                    if dot(n, d) > 0.0 {
                        n = n.map(|c| -c);
                    }
                    let sign = if n[2] >= 0.0 { 1.0f32 } else { -1.0 };
                    let a = -1.0 / (sign + n[2]);
                    let b = n[0] * n[1] * a;
                    frames[i] = Some(Frame {
                        pt: add(add(p.eye, scale(d, t)), scale(n, p.eps)),
                        n,
                        tv: [1.0 + sign * n[0] * n[0] * a, sign * b, -(sign * n[0])],
                        bv: [b, sign + n[1] * n[1] * a, -n[1]],
                        seed: (y.wrapping_mul(9277).wrapping_add(x.wrapping_mul(1973))
                            ^ 0x9E37_79B9)
                            | 1,
                    });
                }
                let mut visible = [0f32; PACKET];
                for _ in 0..p.samples {
                    let mut ao = [primary[0]; PACKET];
                    let mut lanes = [0usize; PACKET];
                    let mut m = 0;
                    for (i, f) in frames.iter_mut().enumerate() {
                        let Some(f) = f else { continue };
                        let u1 = next(&mut f.seed);
                        let u2 = next(&mut f.seed);
                        let r = u1.sqrt();
                        let phi = u2 * 6.283_185_5;
                        let (cx, cy) = (r * phi.cos(), r * phi.sin());
                        let z = (1.0 - u1).max(0.0).sqrt();
                        let dir = add(add(scale(f.tv, cx), scale(f.bv, cy)), scale(f.n, z));
                        ao[m] = ray(f.pt, dir, p.radius);
                        lanes[m] = i;
                        m += 1;
                    }
                    if m == 0 {
                        break;
                    }
                    rays += m as u64;
                    let occluded = trace_all(query, packet, root, &ao[..m], true)?;
                    for (k, &i) in lanes[..m].iter().enumerate() {
                        visible[i] += 1.0 - if occluded[k].is_some() { 1.0 } else { 0.0 };
                    }
                }
                for i in 0..count {
                    let (x, y) = pixel(i);
                    out[((y - y0) * p.width + x) as usize] = match frames[i] {
                        Some(_) => visible[i] / (p.samples as f32).max(1.0),
                        None => 0.0,
                    };
                }
            }
            Ok((out, rays))
        })
        .collect();
    let mut img = Vec::with_capacity((p.width * p.height) as usize);
    let mut rays = 0;
    for b in bands {
        let (band, n) = b?;
        img.extend(band);
        rays += n;
    }
    Ok((img, rays))
}

/// The output buffer as an image (row-major).
pub fn image(s: &AoScene) -> Vec<f32> {
    s.ctx
        .buffer(s.out)
        .map()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}
