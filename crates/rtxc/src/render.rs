//! `rtxc render`: load a scene file, launch it, and write the output buffer as an image.

use indicatif::{ProgressBar, ProgressStyle};
use rtx_scene::image::{PngOptions, ToneMap};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

#[derive(clap::Args)]
pub struct RenderArgs {
    /// A scene file (TOML; see docs/scene-format.md).
    pub scene: PathBuf,
    /// The image to write: .exr (linear f32) or .png (8-bit sRGB).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Image size WxH (default: the scene's output size).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<[u32; 2]>,
    /// Which entry point to launch.
    #[arg(long, default_value_t = 0)]
    pub entry: usize,
    /// Samples per pixel: launches averaged, with `sample_index` set for each.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub spp: u32,
    /// Worker threads (default: one per core).
    #[arg(long, value_parser = crate::parse_threads)]
    pub threads: Option<usize>,
    /// Stop a launch that runs longer than this many seconds, naming the program that was
    /// running (default: no limit but the fuel of each launch index).
    #[arg(long, value_parser = crate::parse_time_limit)]
    pub time_limit: Option<std::time::Duration>,
    /// PNG only: exposure in stops.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub exposure: f32,
    /// PNG only: clamp, reinhard or aces.
    #[arg(long, default_value = "clamp", value_parser = parse_tonemap)]
    pub tonemap: ToneMap,
    /// Print `printf` output: `all`, or only launch index `X,Y`.
    #[arg(long, value_parser = parse_printf)]
    pub printf: Option<rtx_interp::PrintFilter>,
    /// Which executor runs the launch: `jit` (every node and program kind, 32-bit types),
    /// `interp` (the reference interpreter), `spirv` (the Vulkan compute backend: ray
    /// generation and exception programs so far), or `auto`: the JIT when it can run the
    /// scene, else the interpreter, saying why.
    #[arg(long, default_value = "auto", value_parser = ["auto", "jit", "interp", "spirv"])]
    pub backend: String,
    /// Print build and launch statistics.
    #[arg(long)]
    pub stats: bool,
    /// Print each JIT compile: the program, why it was compiled, and how long it took.
    #[arg(long)]
    pub explain_recompile: bool,
    /// How the JIT runs `trace`: `recursive` (the host calls hit and miss programs by native
    /// recursion; the fastest so far), `regroup` (the state scheduler, gathering lanes in the
    /// same state across a tile of `--tile` launch indices) or `groups` (the state scheduler
    /// over fixed lane groups of 8).
    #[arg(long, default_value = "recursive", value_parser = ["recursive", "regroup", "groups"])]
    pub schedule: String,
    /// Launch indices per tile for `--schedule regroup`.
    #[arg(long, default_value_t = 64)]
    pub tile: usize,
    /// Render only shard K of N (from 0) to a part file (.exr) for `rtxc merge`, which
    /// assembles the image one render would write, bit for bit.
    #[arg(long, value_parser = rtx_scene::shard::Shard::parse)]
    pub shard: Option<rtx_scene::shard::Shard>,
    /// How `--shard` splits the render: `tiles` (the image's tiles, dealt so that shards
    /// take similar time) or `samples` (a block of the `--spp` samples, with the random
    /// numbers the whole render gives them).
    #[arg(long, default_value = "tiles", value_parser = parse_split, requires = "shard")]
    pub split: rtx_scene::shard::Split,
    #[command(flatten)]
    pub passes: crate::passes::PassArgs,
    #[command(flatten)]
    pub precision: crate::precision::PrecisionArgs,
}

fn parse_split(s: &str) -> Result<rtx_scene::shard::Split, String> {
    rtx_scene::shard::Split::from_name(s)
        .ok_or_else(|| format!("expected tiles or samples, found `{s}`"))
}

pub(crate) fn parse_size(s: &str) -> Result<[u32; 2], String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or("expected WxH, e.g. 640x480")?;
    let p = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("expected WxH, found `{s}`"))
    };
    let (w, h) = (p(w)?, p(h)?);
    if w == 0 || h == 0 || w as u64 * h as u64 > 1 << 28 {
        return Err(format!("{w}x{h}: expected a size with 1 to 2^28 pixels"));
    }
    Ok([w, h])
}

fn parse_printf(s: &str) -> Result<rtx_interp::PrintFilter, String> {
    if s == "all" {
        return Ok(rtx_interp::PrintFilter::All);
    }
    let v: Result<Vec<u32>, _> = s.split(',').map(|t| t.trim().parse::<u32>()).collect();
    match v {
        Ok(v) if !v.is_empty() && v.len() <= 3 => {
            let mut i = [0; 3];
            i[..v.len()].copy_from_slice(&v);
            Ok(rtx_interp::PrintFilter::Index(i))
        }
        _ => Err(format!(
            "expected `all` or a launch index like `12,34`, found `{s}`"
        )),
    }
}

fn parse_tonemap(s: &str) -> Result<ToneMap, String> {
    ToneMap::from_name(s).ok_or_else(|| format!("expected clamp, reinhard or aces, found `{s}`"))
}

pub fn run(a: RenderArgs) -> ExitCode {
    let start = Instant::now();
    let is_exr = a
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    if a.shard.is_some() && !is_exr {
        eprintln!(
            "error: {}: a shard writes a part file, which is an EXR image (give -o part-K.exr)",
            a.output.display()
        );
        return ExitCode::FAILURE;
    }
    let mut scene = match rtx_scene::load(&a.scene) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    scene.ctx.config.threads = a.threads;
    if a.time_limit.is_some() {
        scene.ctx.config.interp.time_limit = a.time_limit;
    }
    a.passes.apply(&mut scene.ctx);
    a.precision.apply(&mut scene.ctx);
    if let Some(p) = a.printf {
        scene.ctx.config.interp.printf = p;
    }
    // Specialised now, so that the support check compiles what the launches run.
    if let Err(e) = scene.ctx.specialise() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    // Programs compiled to check support are kept for the launches (one per sample).
    let cache = rtx_jit::Cache::new();
    let use_jit = match a.backend.as_str() {
        "jit" => true,
        "interp" | "spirv" => false,
        _ => match rtx_jit::supports_with(&scene.ctx, a.entry, &cache) {
            Ok(()) => true,
            Err(e) => {
                eprintln!("note: rendering with the interpreter: {e}");
                false
            }
        },
    };
    let load_time = start.elapsed();
    // The bar appears only when a launch has run for more than a second.
    let bar: Mutex<Option<ProgressBar>> = Mutex::new(None);
    let launch_start = Instant::now();
    let progress = |done: u64, total: u64| {
        if launch_start.elapsed().as_secs_f64() < 1.0 {
            return;
        }
        let mut b = bar.lock().unwrap_or_else(|p| p.into_inner());
        let pb = b.get_or_insert_with(|| {
            let pb = ProgressBar::new(total);
            pb.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:40}] {percent}% ({eta} left)",
                )
                .expect("a valid template")
                .progress_chars("=> "),
            );
            pb
        });
        pb.set_length(total);
        pb.set_position(done);
    };
    let schedule = match a.schedule.as_str() {
        "groups" => rtx_jit::Schedule::LaneGroups,
        "recursive" => rtx_jit::Schedule::Recursive,
        _ => rtx_jit::Schedule::Regroup { tile: a.tile },
    };
    let jit = rtx_jit::Jit::new(&cache, rtx_jit::LaunchOptions { schedule });
    #[cfg(feature = "spirv")]
    let spirv = rtx_spirv::Spirv::new();
    let executor: Option<&dyn rtx_host::Executor> = match a.backend.as_str() {
        #[cfg(feature = "spirv")]
        "spirv" => Some(&spirv),
        #[cfg(not(feature = "spirv"))]
        "spirv" => {
            eprintln!("error: rtxc was built without the `spirv` feature");
            return ExitCode::FAILURE;
        }
        _ if use_jit => Some(&jit),
        _ => None,
    };
    let executor_name = executor.map_or("interpreter", |e| e.name()).to_string();
    let opts = rtx_scene::RenderOptions {
        size: a.size,
        entry: a.entry,
        spp: a.spp,
        progress: &progress,
        executor,
        shard: a.shard.map(|s| (s, a.split)),
    };
    let result = scene.render(&opts);
    if let Some(pb) = bar.lock().unwrap_or_else(|p| p.into_inner()).take() {
        pb.finish_and_clear();
    }
    let reported = a.passes.report(&scene.ctx);
    let img = match result {
        Ok(i) => i,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if !reported {
        return ExitCode::FAILURE;
    }
    let png = PngOptions {
        exposure: a.exposure,
        tonemap: a.tonemap,
    };
    let written = match &img.part {
        Some(part) => rtx_scene::part::write_part(&a.output, part),
        None => rtx_scene::image::write(&a.output, img.width, img.height, &img.rgba, png),
    };
    if let Err(e) = written {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let launch: f64 = img.stats.iter().map(|s| s.time.as_secs_f64()).sum();
    let rays: u64 = img.stats.iter().map(|s| s.rays).sum();
    let exceptions: u64 = img.stats.iter().map(|s| s.exceptions).sum();
    let what = match &img.part {
        Some(p) => format!(
            "shard {} of {}x{}, {}",
            p.info.shard(),
            img.width,
            img.height,
            match p.info.split {
                rtx_scene::shard::Split::Tiles =>
                    format!("{} spp, tiles of {} pixels", a.spp, p.info.tile),
                rtx_scene::shard::Split::Samples => format!(
                    "samples {} to {} of {}",
                    p.info.samples[0],
                    p.info.samples[1] - 1,
                    a.spp
                ),
            }
        ),
        None => format!("{}x{}, {} spp", img.width, img.height, a.spp),
    };
    eprintln!(
        "wrote {} ({what}): {rays} rays in {launch:.3} s ({:.3} Mrays/s, {}){}",
        a.output.display(),
        rays as f64 / launch.max(1e-9) / 1e6,
        executor_name,
        if exceptions > 0 {
            format!(", {exceptions} launch indices raised exceptions")
        } else {
            String::new()
        }
    );
    if a.explain_recompile && use_jit {
        for e in cache.events() {
            eprintln!(
                "compiled @{} in {:.2} ms: {}",
                e.program,
                e.time.as_secs_f64() * 1e3,
                e.reason
            );
        }
        eprintln!("{} more requests answered from the cache", cache.hits());
    }
    if a.stats {
        if use_jit {
            let total: f64 = cache.events().iter().map(|e| e.time.as_secs_f64()).sum();
            eprintln!(
                "JIT: {} programs compiled in {:.2} ms",
                cache.events().len(),
                total * 1e3
            );
            let mut st = rtx_jit::SchedStats::default();
            for r in jit.reports().iter() {
                st.steps += r.sched.steps;
                st.active_lanes += r.sched.active_lanes;
                st.traversal_calls += r.sched.traversal_calls;
                st.traversal_steps += r.sched.traversal_steps;
            }
            let indices: u64 = img.stats.iter().map(|s| s.indices).sum();
            eprintln!(
                "schedule {}: {} program steps ({:.2} per launch index, {:.2} per ray), {:.1} of {} lanes active per step ({:.0} % SIMD utilisation); {} traversal steps, {} any hit and intersection calls",
                a.schedule,
                st.steps,
                st.steps as f64 / indices.max(1) as f64,
                st.steps as f64 / rays.max(1) as f64,
                st.active_lanes as f64 / st.steps.max(1) as f64,
                rtx_jit::LANES,
                st.utilisation() * 100.0,
                st.traversal_steps,
                st.traversal_calls
            );
        }
        eprintln!(
            "load (parse, verify, meshes{}): {:.1} ms",
            if use_jit { ", JIT compile" } else { "" },
            load_time.as_secs_f64() * 1e3
        );
        for s in &img.stats {
            for (h, b) in &s.builds {
                eprintln!(
                    "acceleration {}: {} {} primitives in {:.2} ms, {} nodes, {} bytes ({:.1} bytes/primitive)",
                    h.0,
                    if b.refit { "refitted" } else { "built over" },
                    b.primitives,
                    b.time.as_secs_f64() * 1e3,
                    b.nodes,
                    b.bytes,
                    b.bytes_per_primitive()
                );
            }
        }
    }
    ExitCode::SUCCESS
}
