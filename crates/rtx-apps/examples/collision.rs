//! Collision detection and line of sight over a static mesh, embedded from Rust with no
//! scene file (the paper's section 8.4; `rtx_apps::collision`).
//!
//! ```sh
//! cargo run --release -p rtx-apps --example collision -- ../shared/scenes/sibenik/sibenik.obj \
//!     --objects 4096 --probes 512 --steps 3 --out collisions.json
//! ```
//!
//! Options: `--objects N` (default 4096), `--probes P` (512), `--steps S` (1), `--backend
//! jit|interp` (jit), `--threads T` (all), `--seed K` (1), `--out FILE` (JSON: each step's
//! collisions and visibility matrix). Prints each step's rays, time and counts.

use rtx_apps::collision::{Params, World};
use rtx_interp::Launch;
use std::time::Instant;

fn main() {
    if let Err(e) = run(std::env::args().skip(1).collect()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run(args: Vec<String>) -> Result<(), String> {
    let mut args = args.into_iter();
    let mut mesh = None;
    let mut params = Params {
        objects: 4096,
        probes: 512,
        ..Params::default()
    };
    let (mut steps, mut backend, mut out, mut threads) = (1u32, "jit".to_string(), None, None);
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().ok_or(format!("{name} needs a value"));
        let num = |name: &str, v: String| {
            v.parse::<u64>()
                .map_err(|_| format!("{name}: not a number: {v}"))
        };
        match a.as_str() {
            "--objects" => params.objects = num("--objects", value("--objects")?)? as u32,
            "--probes" => params.probes = num("--probes", value("--probes")?)? as u32,
            "--steps" => steps = num("--steps", value("--steps")?)? as u32,
            "--seed" => params.seed = num("--seed", value("--seed")?)?,
            "--threads" => threads = Some(num("--threads", value("--threads")?)? as usize),
            "--backend" => backend = value("--backend")?,
            "--out" => out = Some(value("--out")?),
            _ if a.starts_with("--") => return Err(format!("unknown option {a}")),
            _ => mesh = Some(a),
        }
    }
    let mesh = mesh.ok_or("usage: collision MESH.obj [--objects N] [--probes P] [--steps S] [--backend jit|interp] [--threads T] [--out FILE.json]")?;
    if backend != "jit" && backend != "interp" {
        return Err(format!("--backend: jit or interp, not {backend}"));
    }
    let tris =
        rtx_scene::mesh::load(std::path::Path::new(&mesh)).map_err(|e| format!("{mesh}: {e}"))?;
    let n_tris = tris.indices.len();
    let t0 = Instant::now();
    let mut world = World::new(tris, params).map_err(|e| e.message)?;
    world.ctx.config.threads = threads;
    println!(
        "{mesh}: {n_tris} triangles, {} objects, {} probes each; set up in {:.1} ms (the first step also builds the BVH and compiles)",
        params.objects,
        params.probes,
        t0.elapsed().as_secs_f64() * 1e3
    );
    let cache = rtx_jit::Cache::new();
    let mut launch = |ctx: &mut rtx_host::Context, entry: usize, dims: &[u32]| {
        if backend == "jit" {
            rtx_jit::launch_with(ctx, entry, dims, &cache)
                .map(|_| ())
                .map_err(|e| rtx_host::HostError::new(format!("{e:?}")))
        } else {
            ctx.launch(entry, dims).map(|_| ())
        }
    };
    let n = params.objects as u64;
    let rays = n * params.probes as u64 + n * (n - 1) / 2;
    let mut all = Vec::new();
    for s in 0..steps {
        let t = Instant::now();
        let step = world.step(&mut launch).map_err(|e| e.message)?;
        let secs = t.elapsed().as_secs_f64();
        println!(
            "step {s}: {rays} rays in {secs:.3} s ({:.2} Mrays/s, {backend}): {} collisions, {} of {} pairs see each other",
            rays as f64 / secs / 1e6,
            step.collisions.len(),
            step.visible_pairs(params.objects),
            n * (n - 1) / 2
        );
        all.push(step);
    }
    if let Some(path) = out {
        // A temporary file, then a rename: an interrupted run leaves the old file whole.
        let tmp = format!("{path}.tmp{}", std::process::id());
        std::fs::write(&tmp, world.json(&all)).map_err(|e| format!("{tmp}: {e}"))?;
        std::fs::rename(&tmp, &path).map_err(|e| format!("{path}: {e}"))?;
        println!("wrote {path}");
    }
    Ok(())
}

/// `cargo test` runs the example at a small size on both executors (`[[example]] test =
/// true`): the same JSON from each, and bad options refused.
#[cfg(test)]
mod tests {
    fn run_to(backend: &str, out: &std::path::Path) -> String {
        let mesh = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/meshes/icosphere.obj"
        );
        let args = [
            mesh,
            "--objects",
            "9",
            "--probes",
            "16",
            "--steps",
            "2",
            "--backend",
            backend,
            "--out",
        ];
        let mut v: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        v.push(out.display().to_string());
        super::run(v).unwrap();
        std::fs::read_to_string(out).unwrap()
    }

    #[test]
    fn the_example_runs_small_on_both_executors() {
        let dir = std::env::temp_dir().join(format!("rtx-collision-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let jit = run_to("jit", &dir.join("jit.json"));
        let interp = run_to("interp", &dir.join("interp.json"));
        assert!(
            jit.starts_with("{\"objects\":9,\"probes\":16,\"steps\":[{\"collisions\":"),
            "{jit}"
        );
        assert_eq!(jit, interp);
        let _ = std::fs::remove_dir_all(&dir);
        let e = super::run(vec!["--objects".into()]).unwrap_err();
        assert!(e.contains("--objects needs a value"), "{e}");
        let e = super::run(vec!["x.obj".into(), "--backend".into(), "gpu".into()]).unwrap_err();
        assert!(e.contains("jit or interp"), "{e}");
    }
}
