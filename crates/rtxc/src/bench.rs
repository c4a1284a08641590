//! `rtxc bench`: build time, memory, and Mrays/s for primary and ambient-occlusion rays on a
//! scene folder of `../shared/scenes` (mesh + camera.json), by the peers' ray conventions;
//! then the cost of programmability (the paper's Table 1): the AO programs of
//! `examples/ao.rtx` on the JIT against a hand-written Rust renderer of the same rays.

use rtx_apps::rays;
use rtx_host::{BuildQuality, Context};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Scene folders (each with one .obj or .ply and a camera.json).
    #[arg(required_unless_present = "icosphere")]
    pub scenes: Vec<PathBuf>,
    #[arg(long, default_value_t = 1024)]
    pub width: u32,
    #[arg(long, default_value_t = 768)]
    pub height: u32,
    /// AO rays per primary hit.
    #[arg(long, default_value_t = 4)]
    pub ao: u32,
    #[arg(long, value_parser = crate::parse_threads)]
    pub threads: Option<usize>,
    /// Timed repetitions; the fastest counts.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeats: u32,
    #[arg(long, default_value = "sah")]
    pub quality: String,
    /// Skip the programmability-cost table.
    #[arg(long)]
    pub no_programs: bool,
    /// Traversal kernels to time, interleaved: a name (scalar, sse41, avx2, avx512), a
    /// comma-separated list, or `all` (every one this CPU has). Default: the one traversal
    /// uses (`RTX_KERNEL`, else the best).
    #[arg(long)]
    pub kernels: Option<String>,
    /// Whether the host's queries traverse as packets of eight coherent rays where they
    /// allow (`on`, the default), one ray at a time (`off`), or `both`, interleaved.
    #[arg(long, default_value = "on", value_parser = ["on", "off", "both"])]
    pub packets: String,
    /// Also write the host table as JSON (one object per scene, kernel and ray mode).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Instead of the speed tables: every precision mode on the same rays, for each scene
    /// as given and moved by --far, with their errors (`docs/precision.md`); writes --csv
    /// and --plot.
    #[arg(long)]
    pub accuracy: bool,
    /// With --accuracy: how far the scene's copy is moved from where it is (each axis).
    #[arg(long, default_value_t = 1e6)]
    pub far: f64,
    /// With --accuracy: rays aimed at shared edges and vertices per scene and placement.
    #[arg(long, default_value_t = 20_000)]
    pub edge_rays: usize,
    /// With --accuracy: also write each scene's mesh and edge rays at each placement to a
    /// folder of this one, for `scripts/embree_edge_leaks.c` (Embree on the same rays).
    #[arg(long)]
    pub dump_edge_rays: Option<PathBuf>,
    /// With --accuracy: also measure a generated scene, an icosphere of 20,480 triangles and
    /// this radius at the origin, seen from 3 radii away (at --far, a small sphere's
    /// vertices merge in f32: the hardest case for traversal far from the origin).
    #[arg(long)]
    pub icosphere: Option<f64>,
    /// With --accuracy: where the table goes as CSV.
    #[arg(long, default_value = "accuracy.csv")]
    pub csv: PathBuf,
    /// With --accuracy: where the plot of speed against error goes (SVG).
    #[arg(long, default_value = "accuracy.svg")]
    pub plot: PathBuf,
    #[command(flatten)]
    pub passes: crate::passes::PassArgs,
    #[command(flatten)]
    pub precision: crate::precision::PrecisionArgs,
}

/// A scene folder's name, mesh (its one .obj or .ply) and camera.json.
pub fn load_scene(
    dir: &std::path::Path,
) -> Result<(String, rtx_host::TriangleMesh, rtx_scene::Camera), String> {
    let mesh_path = std::fs::read_dir(dir).ok().and_then(|rd| {
        rd.flatten()
            .map(|e| e.path())
            .find(|p| p.extension().is_some_and(|x| x == "obj" || x == "ply"))
    });
    let Some(mesh_path) = mesh_path else {
        return Err(format!("{}: no .obj or .ply in the folder", dir.display()));
    };
    let mesh = rtx_scene::mesh::load(&mesh_path).map_err(|e| e.to_string())?;
    let cam = rtx_scene::read_camera(&dir.join("camera.json")).map_err(|e| e.to_string())?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok((name, mesh, cam))
}

pub fn run(a: BenchArgs) -> ExitCode {
    if a.accuracy {
        return crate::accuracy::run(&a);
    }
    let Some(quality) = BuildQuality::from_name(&a.quality) else {
        eprintln!("error: --quality: expected none, fast, sah or sah_splits");
        return ExitCode::FAILURE;
    };
    let kernels = match kernel_list(a.kernels.as_deref()) {
        Ok(k) => k,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let modes: &[bool] = match a.packets.as_str() {
        "off" => &[false],
        "both" => &[true, false],
        _ => &[true],
    };
    let runs: Vec<(rtx_host::Kernel, bool)> = kernels
        .iter()
        .flat_map(|&k| modes.iter().map(move |&p| (k, p)))
        .collect();
    let mut loaded = Vec::new();
    let mut json = Vec::new();
    println!("| scene | kernel | rays | triangles | build ms | bytes/triangle | primary Mrays/s | hits | AO Mrays/s | occluded |");
    println!("|---|---|---|---:|---:|---:|---:|---:|---:|---:|");
    for dir in &a.scenes {
        let (name, mesh, cam) = match load_scene(dir) {
            Ok(x) => x,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        loaded.push((name.clone(), mesh.clone(), cam));
        let mut ctx =
            Context::new(rtx_reader::parse_and_verify("").expect("the empty module verifies"));
        ctx.config.threads = a.threads;
        a.precision.apply(&mut ctx);
        let tris = mesh.indices.len();
        let built = (|| {
            let g = ctx.create_triangles("mesh", mesh.clone())?;
            let i = ctx.create_instance("mesh", g, vec![])?;
            let acc = ctx.create_acceleration(quality);
            let gg = ctx.create_geometry_group("mesh", vec![i], acc)?;
            let t = Instant::now();
            let s = ctx.build()?;
            Ok::<_, rtx_host::HostError>((gg, s, t.elapsed()))
        })();
        let (root, stats, build) = match built {
            Ok(x) => x,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        let primary = rays::primary_rays(&cam, a.width, a.height);
        // The AO rays come from the primary hits, which every kernel finds alike.
        let hits = ctx
            .query_batch(root, &primary, false)
            .expect("triangle-only queries");
        let h: Vec<Option<(f64, u32)>> =
            hits.iter().map(|x| x.map(|x| (x.t, x.primitive))).collect();
        let ao = rays::ao_rays(&mesh, &primary, &h, a.ao, 1234);
        // Per repeat, every kernel and ray mode in turn: the fastest time of each counts.
        let mut best = vec![(f64::INFINITY, f64::INFINITY, 0, 0); runs.len()];
        for _ in 0..a.repeats.max(1) {
            for (k, &(kernel, packets)) in runs.iter().enumerate() {
                ctx.set_kernel(Some(kernel)).expect("an available kernel");
                ctx.config.packets = packets;
                let t = Instant::now();
                let hits = ctx
                    .query_batch(root, &primary, false)
                    .expect("triangle-only queries");
                let tp = t.elapsed().as_secs_f64();
                let t = Instant::now();
                let occ = ctx
                    .query_batch(root, &ao, true)
                    .expect("triangle-only queries");
                let ta = t.elapsed().as_secs_f64();
                let b = &mut best[k];
                b.0 = b.0.min(tp);
                b.1 = b.1.min(ta);
                b.2 = hits.iter().filter(|x| x.is_some()).count();
                b.3 = occ.iter().filter(|x| x.is_some()).count();
            }
        }
        for (&(k, packets), &(tp, ta, hits, occluded)) in runs.iter().zip(&best) {
            let (pm, am) = (primary.len() as f64 / tp / 1e6, ao.len() as f64 / ta / 1e6);
            let mode = if packets { "packets" } else { "single" };
            println!(
                "| {name} | {} | {mode} | {tris} | {:.1} | {:.1} | {pm:.2} | {hits} | {am:.2} | {occluded} |",
                k.name(),
                build.as_secs_f64() * 1e3,
                stats[0].1.bytes_per_primitive(),
            );
            json.push(format!(
                "{{\"scene\": \"{name}\", \"kernel\": \"{}\", \"packets\": {packets}, \"triangles\": {tris}, \"build_ms\": {:.3}, \"bytes_per_triangle\": {:.2}, \"primary_rays\": {}, \"primary_mrays_s\": {pm:.4}, \"hits\": {hits}, \"ao_rays\": {}, \"ao_mrays_s\": {am:.4}, \"occluded\": {occluded}}}",
                k.name(),
                build.as_secs_f64() * 1e3,
                stats[0].1.bytes_per_primitive(),
                primary.len(),
                ao.len(),
            ));
        }
    }
    if let Some(path) = &a.json {
        let text = format!("[\n  {}\n]\n", json.join(",\n  "));
        if let Err(e) = rtx_scene::image::write_atomically(path, text.as_bytes()) {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    }
    eprintln!(
        "(host traversal, fixed-function queries, {} threads)",
        a.threads
            .map_or_else(|| "all".to_string(), |n| n.to_string())
    );
    if a.no_programs {
        return ExitCode::SUCCESS;
    }
    println!();
    println!("| scene | AO rays per hit | rays | hand-written s | JIT regroup s | cost | JIT recursive s | cost | JIT compile ms | identical |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|");
    for (name, mesh, cam) in loaded {
        for samples in [0, a.ao] {
            match programmability(&a, quality, mesh.clone(), &cam, samples) {
                Ok(row) => println!("| {name} | {samples} | {row} |"),
                Err(e) => {
                    eprintln!("error: {name}: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
    }
    eprintln!(
        "(times: the median of {} interleaved runs; cost: the median and range over the runs of programs / hand-written - 1, each run against its own hand-written time)",
        a.repeats.max(1)
    );
    ExitCode::SUCCESS
}

/// The kernels `--kernels` names (see [`BenchArgs::kernels`]).
fn kernel_list(arg: Option<&str>) -> Result<Vec<rtx_host::Kernel>, String> {
    match arg {
        None => Ok(vec![rtx_host::Kernel::selected()?]),
        Some("all") => Ok(rtx_host::Kernel::available()),
        Some(list) => list
            .split(',')
            .map(|n| rtx_host::Kernel::parse_available(n.trim()))
            .collect(),
    }
}

/// One row of the programmability table: the AO workload with `samples` occlusion rays
/// per hit, hand-written and on the JIT under two schedules, timed interleaved.
fn programmability(
    a: &BenchArgs,
    quality: BuildQuality,
    mesh: rtx_host::TriangleMesh,
    cam: &rtx_scene::Camera,
    samples: u32,
) -> Result<String, String> {
    let mut s = rtx_apps::ao::scene(mesh, cam, a.width, a.height, samples, quality)
        .map_err(|e| e.to_string())?;
    s.ctx.config.threads = a.threads;
    a.passes.apply(&mut s.ctx);
    a.precision.apply(&mut s.ctx);
    let cache = rtx_jit::Cache::new();
    let schedules = [
        rtx_jit::Schedule::Regroup { tile: 64 },
        rtx_jit::Schedule::Recursive,
    ];
    // Per run: the hand-written time, then each schedule's; runs interleave the three.
    let mut times: [Vec<f64>; 3] = Default::default();
    let mut rays = 0;
    let mut identical = true;
    for _ in 0..a.repeats.max(1) {
        let t = Instant::now();
        let (hand, n) = rtx_apps::ao::handwritten(&s).map_err(|e| e.to_string())?;
        times[0].push(t.elapsed().as_secs_f64());
        rays = n;
        for (k, schedule) in schedules.iter().enumerate() {
            s.ctx.buffer(s.out).map_mut().fill(0);
            let opts = rtx_jit::LaunchOptions {
                schedule: *schedule,
            };
            let t = Instant::now();
            let (stats, report) =
                rtx_jit::launch_opts(&mut s.ctx, 0, &[a.width, a.height], &cache, &opts)
                    .map_err(|e| e.to_string())?;
            times[k + 1].push(t.elapsed().as_secs_f64());
            let _ = report;
            let img = rtx_apps::ao::image(&s);
            identical &= stats.rays == n
                && img
                    .iter()
                    .zip(&hand)
                    .all(|(x, y)| x.to_bits() == y.to_bits());
        }
    }
    if !a.passes.report(&s.ctx) {
        return Err("the IR dump could not be written".into());
    }
    let compile_ms: f64 = cache
        .events()
        .iter()
        .map(|e| e.time.as_secs_f64())
        .sum::<f64>()
        * 1e3;
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    // The cost of each run against the hand-written time of the same run, so that a
    // machine slowing down between runs does not show as a cost.
    let cost = |k: usize| {
        let c: Vec<f64> = times[k]
            .iter()
            .zip(&times[0])
            .map(|(j, h)| (j / h - 1.0) * 100.0)
            .collect();
        let (lo, hi) = c
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                (l.min(*x), h.max(*x))
            });
        format!("{:+.0} % ({lo:+.0} to {hi:+.0})", median(&c))
    };
    Ok(format!(
        "{rays} | {:.3} | {:.3} | {} | {:.3} | {} | {compile_ms:.1} | {}",
        median(&times[0]),
        median(&times[1]),
        cost(1),
        median(&times[2]),
        cost(2),
        if identical { "yes" } else { "NO" }
    ))
}
