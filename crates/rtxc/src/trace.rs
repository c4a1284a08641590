//! `rtxc trace`: batch ray queries against a mesh, for users who need hits rather than
//! images (collision, visibility, scientific ray casting), and to compare the engine with
//! Embree on identical rays (`../shared/peers` dumps).

use crate::ray_parts::{self, RayPart, RAY_CHUNK, RAY_PART_FORMAT};
use rtx_apps::rays;
use rtx_host::{BuildQuality, Ray};
use rtx_scene::shard::{sha256_hex, Shard};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Query {
    /// The closest hit: t and primitive.
    Closest,
    /// Whether anything is hit before tmax (occlusion).
    Any,
}

#[derive(clap::Args)]
pub struct TraceArgs {
    /// The mesh (.obj or .ply).
    pub mesh: PathBuf,
    /// Rays: 6 f32 per ray (origin, direction) or 7 (and tmax), little-endian.
    #[arg(long, conflicts_with = "camera")]
    pub rays: Option<PathBuf>,
    /// Floats per ray in --rays (default: detected from the file's size; an ambiguous size,
    /// a multiple of 42 floats, needs it).
    #[arg(long, value_parser = ["6", "7"])]
    pub stride: Option<String>,
    /// Instead of --rays: the primary rays of this camera.json at --size (the peers'
    /// convention).
    #[arg(long)]
    pub camera: Option<PathBuf>,
    #[arg(long, default_value = "1024x768")]
    pub size: String,
    #[arg(long, value_enum, default_value = "closest")]
    pub query: Query,
    /// Write the answers to this folder (primary_t.f32 and primary_prim.i32, or
    /// ao_occluded.u8).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Count disagreements with the answers in this folder (same file names).
    #[arg(long)]
    pub expect: Option<PathBuf>,
    /// BVH build quality: none, fast, sah, sah_splits.
    #[arg(long, default_value = "sah")]
    pub quality: String,
    #[arg(long, value_parser = crate::parse_threads)]
    pub threads: Option<usize>,
    /// Stop a launch that runs longer than this many seconds, naming the program that was
    /// running (default: no limit but the fuel of each launch index).
    #[arg(long, value_parser = crate::parse_time_limit)]
    pub time_limit: Option<std::time::Duration>,
    /// Timed repetitions (the fastest is reported).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeats: u32,
    /// `jit`: the built-in ray program (ray generation, closest hit, any hit) on the JIT;
    /// `host`: fixed-function queries on the host's traversal.
    #[arg(long, default_value = "jit", value_parser = ["jit", "host"])]
    pub backend: String,
    /// Whether queries with no hooks traverse as packets of eight coherent rays where they
    /// allow (the answers are the same either way).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub packets: String,
    /// Trace rays that are one per pixel of an image (--camera, or a peer dump's
    /// primary rays, whose meta.json gives the image) in square tiles of this many pixels
    /// a side, as the peers' C benchmark does; 0 keeps the order given. Answers are written
    /// and compared in the order given.
    #[arg(long, default_value_t = 4)]
    pub tile: u32,
    /// Trace only shard K of N (from 0): chunks of the batch dealt so that shards take
    /// similar time. `--out` then writes a part folder for `rtxc merge`, whose result is the
    /// folder one unsharded run writes, byte for byte.
    #[arg(long, value_parser = Shard::parse, requires = "out", conflicts_with = "expect")]
    pub shard: Option<Shard>,
    #[command(flatten)]
    pub passes: crate::passes::PassArgs,
    #[command(flatten)]
    pub precision: crate::precision::PrecisionArgs,
}

fn fail(e: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::FAILURE
}

pub fn run(a: TraceArgs) -> ExitCode {
    let Some(quality) = BuildQuality::from_name(&a.quality) else {
        return fail(format!(
            "--quality: expected none, fast, sah or sah_splits, found `{}`",
            a.quality
        ));
    };
    let t0 = Instant::now();
    let mesh = match rtx_scene::mesh::load(&a.mesh) {
        Ok(m) => m,
        Err(e) => return fail(e),
    };
    let load = t0.elapsed();
    let rays: Vec<Ray> = match (&a.rays, &a.camera) {
        (Some(p), _) => {
            let stride = match a.stride.as_deref() {
                Some("7") => Some(7),
                Some(_) => Some(6),
                None => None,
            };
            match rays::read_rays(p, stride) {
                Ok(r) => r,
                Err(e) => return fail(e),
            }
        }
        (None, Some(c)) => {
            let cam = match rtx_scene::read_camera(c) {
                Ok(c) => c,
                Err(e) => return fail(e),
            };
            let [w, h] = match crate::render::parse_size(&a.size) {
                Ok(s) => s,
                Err(e) => return fail(format!("--size: {e}")),
            };
            rays::primary_rays(&cam, w, h)
        }
        (None, None) => return fail("give --rays FILE or --camera camera.json"),
    };
    // The image the rays are the pixels of, for tile order.
    let image = match (&a.rays, &a.camera) {
        (Some(p), _) => rays::dump_image(p, rays.len()),
        (None, _) => crate::render::parse_size(&a.size).ok().map(|[w, h]| (w, h)),
    };
    let order = match image {
        Some((w, h)) if a.tile > 1 => Some(rays::tile_order(w, h, a.tile)),
        _ => None,
    };
    // The rays' indices in the order given, in the order they are traced.
    let traced: Vec<usize> = match a.shard {
        Some(s) => ray_parts::shard_rays(order.as_deref(), rays.len(), s),
        None => match &order {
            Some(o) => o.iter().map(|&i| i as usize).collect(),
            None => (0..rays.len()).collect(),
        },
    };
    let given_count = rays.len();
    let rays_digest = a.shard.map(|_| {
        let bytes: Vec<u8> = rays
            .iter()
            .flat_map(|r| {
                r.origin
                    .iter()
                    .chain(&r.direction)
                    .chain([&r.tmin, &r.tmax])
                    .flat_map(|x| x.to_le_bytes())
                    .collect::<Vec<_>>()
            })
            .collect();
        sha256_hex(&bytes)
    });
    let rays: Vec<Ray> = traced.iter().map(|&i| rays[i]).collect();
    let triangles = mesh.indices.len();
    let any = a.query == Query::Any;
    let jit = a.backend == "jit";
    let built = (|| {
        let mut q = rtx_apps::query::QueryScene::new(mesh, quality)?;
        q.ctx.config.threads = a.threads;
        q.ctx.config.interp.time_limit = a.time_limit;
        q.ctx.config.packets = a.packets == "on";
        a.passes.apply(&mut q.ctx);
        a.precision.apply(&mut q.ctx);
        if jit {
            q.set_rays(&rays, any)?;
        }
        let stats = q.ctx.build()?;
        Ok::<_, rtx_host::HostError>((q, stats))
    })();
    let (mut q, stats) = match built {
        Ok(x) => x,
        Err(e) => return fail(e),
    };
    let mut best = f64::INFINITY;
    // Per ray: the closest hit's (t, primitive), or for `any` a hit at t = 0.
    let mut answers: Vec<Option<(f32, i32)>> = Vec::new();
    // The host's answers, one allocation for every repeat (as a renderer would keep it).
    let mut hits = if jit {
        Vec::new()
    } else {
        vec![None; rays.len()]
    };
    let cache = rtx_jit::Cache::new();
    for _ in 0..a.repeats.max(1) {
        let t = Instant::now();
        if jit {
            let opts = rtx_jit::LaunchOptions::default();
            match rtx_jit::launch_opts(&mut q.ctx, 0, &[rays.len() as u32], &cache, &opts) {
                Ok(_) => {}
                Err(e) => return fail(e),
            }
            best = best.min(t.elapsed().as_secs_f64());
            answers = if any {
                q.occluded(rays.len())
                    .into_iter()
                    .map(|o| o.then_some((0.0, 0)))
                    .collect()
            } else {
                q.closest(rays.len())
            };
        } else {
            if let Err(e) = q.ctx.query_batch_into(q.root, &rays, any, &mut hits) {
                return fail(e);
            }
            best = best.min(t.elapsed().as_secs_f64());
        }
    }
    if !jit {
        answers = hits
            .iter()
            .map(|h| h.map(|h| (h.t as f32, h.primitive as i32)))
            .collect();
    }
    // Back to the order given (a shard's rays in the order given among themselves).
    if a.shard.is_some() {
        let mut pairs: Vec<(usize, Option<(f32, i32)>)> = traced
            .iter()
            .copied()
            .zip(answers.iter().copied())
            .collect();
        pairs.sort_unstable_by_key(|p| p.0);
        answers = pairs.into_iter().map(|p| p.1).collect();
    } else {
        let mut given = vec![None; answers.len()];
        for (a, &i) in answers.iter().zip(&traced) {
            given[i] = *a;
        }
        answers = given;
    }
    let hits = answers.iter().filter(|h| h.is_some()).count();
    let b = &stats[0].1;
    eprintln!(
        "{}: {triangles} triangles, loaded in {:.0} ms, {} build {:.1} ms ({:.1} bytes/triangle)",
        a.mesh.display(),
        load.as_secs_f64() * 1e3,
        quality.name(),
        b.time.as_secs_f64() * 1e3,
        b.bytes_per_primitive()
    );
    eprintln!(
        "{} {} rays: {hits} {} in {:.3} s, {:.2} Mrays/s ({}, {}, {} threads, {})",
        rays.len(),
        if any { "any-hit" } else { "closest-hit" },
        if any { "occluded" } else { "hits" },
        best,
        rays.len() as f64 / best / 1e6,
        if jit {
            format!("ray program on the JIT, {}", q.ctx.config.precision.label())
        } else {
            format!("host traversal, {}", q.ctx.config.precision.label())
        },
        if a.packets == "on" && q.ctx.config.precision.rays == rtx_host::RayPrecision::F32 {
            "packets where coherent"
        } else {
            "single rays"
        },
        a.threads
            .map_or_else(|| "all".to_string(), |n| n.to_string()),
        if order.is_some() {
            format!("tiles of {0}x{0}", a.tile)
        } else {
            "in the order given".to_string()
        }
    );
    if !a.passes.report(&q.ctx) {
        return ExitCode::FAILURE;
    }
    if jit {
        let ms: f64 = cache
            .events()
            .iter()
            .map(|e| e.time.as_secs_f64())
            .sum::<f64>()
            * 1e3;
        eprintln!(
            "JIT: {} programs compiled in {ms:.1} ms",
            cache.events().len()
        );
    }
    let closest = answers.clone();
    if let Some(dir) = &a.out {
        let r = match a.shard {
            Some(s) => {
                let mesh = match std::fs::read(&a.mesh) {
                    Ok(b) => sha256_hex(&b),
                    Err(e) => return fail(format!("{}: {e}", a.mesh.display())),
                };
                let part = RayPart {
                    format: RAY_PART_FORMAT.into(),
                    engine: format!("rtx {}", env!("CARGO_PKG_VERSION")),
                    mesh,
                    rays: rays_digest.clone().unwrap_or_default(),
                    count: given_count,
                    query: if any { "any" } else { "closest" }.into(),
                    backend: a.backend.clone(),
                    quality: quality.name().into(),
                    precision: q.ctx.config.precision.label(),
                    passes: format!("{:?}", q.ctx.config.passes.passes),
                    image: order.as_ref().and(image),
                    tile: if order.is_some() { a.tile } else { 0 },
                    chunk: RAY_CHUNK,
                    shard: s.index,
                    shards: s.count,
                };
                ray_parts::write_part(dir, &part, &answers)
            }
            None => ray_parts::write_answers(dir, any, &closest),
        };
        if let Err(e) = r {
            return fail(e);
        }
    }
    if let Some(dir) = &a.expect {
        if any {
            let p = dir.join("ao_occluded.u8");
            let want = match std::fs::read(&p) {
                Ok(w) => w,
                Err(e) => return fail(format!("{}: {e}", p.display())),
            };
            if want.len() != answers.len() {
                return fail(format!(
                    "{}: {} answers for {} rays",
                    p.display(),
                    want.len(),
                    answers.len()
                ));
            }
            let d = answers
                .iter()
                .zip(&want)
                .filter(|(h, w)| h.is_some() != (**w != 0))
                .count();
            eprintln!("against {}: {d} occlusion disagreements", p.display());
        } else {
            let want = match rays::read_closest(dir, "primary") {
                Ok(w) => w,
                Err(e) => return fail(e),
            };
            if want.len() != closest.len() {
                return fail(format!(
                    "{}: {} answers for {} rays",
                    dir.display(),
                    want.len(),
                    closest.len()
                ));
            }
            let (hm, prim, t) = rays::compare_closest(&closest, &want);
            eprintln!("against {}: {hm} hit/miss, {prim} primitive and {t} distance (> 1e-5 relative) disagreements", dir.display());
        }
    }
    ExitCode::SUCCESS
}
