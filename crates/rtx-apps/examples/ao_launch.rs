//! One side of the paper's Table 1 at a time, for profilers that count instructions
//! (callgrind), which the interleaved timing of `rtxc bench` cannot serve:
//!
//! ```sh
//! cargo build --release -p rtx-apps --example ao_launch
//! valgrind --tool=callgrind --smc-check=all target/release/examples/ao_launch \
//!     ../shared/scenes/conference jit 1 --ao 4 --size 512x384
//! ```
//!
//! Runs the AO workload on one thread, `hand` (the hand-written renderer) or `jit` (the
//! programs on the JIT, recursive schedule unless `--schedule` says another), N times after the scene is built and the
//! programs compiled; a run with N = 0 measures that set-up alone, to subtract.

use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: ao_launch SCENE_DIR hand|jit N [--ao K] [--size WxH] [--schedule recursive|groups|TILE]";
    let (Some(dir), Some(mode), Some(n)) = (args.first(), args.get(1), args.get(2)) else {
        eprintln!("{usage}");
        std::process::exit(2);
    };
    let n: usize = n.parse().expect("N is a count");
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
    };
    let samples: u32 = flag("--ao").map_or(4, |s| s.parse().expect("--ao takes a count"));
    let (w, h) = flag("--size").map_or((1024, 768), |s| {
        let (w, h) = s.split_once('x').expect("--size is WxH");
        (w.parse().unwrap(), h.parse().unwrap())
    });
    let dir = std::path::Path::new(dir);
    let mesh_path = std::fs::read_dir(dir)
        .expect("a scene folder")
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "obj" || x == "ply"))
        .expect("a mesh in the folder");
    let mesh = rtx_scene::mesh::load(&mesh_path).unwrap();
    let cam = rtx_scene::read_camera(&dir.join("camera.json")).unwrap();
    let mut s =
        rtx_apps::ao::scene(mesh, &cam, w, h, samples, rtx_host::BuildQuality::Sah).unwrap();
    s.ctx.config.threads = Some(1);
    let cache = rtx_jit::Cache::new();
    let opts = rtx_jit::LaunchOptions {
        schedule: match flag("--schedule").map(String::as_str) {
            None | Some("recursive") => rtx_jit::Schedule::Recursive,
            Some("groups") => rtx_jit::Schedule::LaneGroups,
            Some(tile) => rtx_jit::Schedule::Regroup {
                tile: tile.parse().expect("--schedule recursive|groups|TILE"),
            },
        },
    };
    // Compiles the programs and builds the structures outside the runs.
    rtx_jit::launch_opts(&mut s.ctx, 0, &[8, 8], &cache, &opts).unwrap();
    let t = Instant::now();
    for _ in 0..n {
        match mode.as_str() {
            "hand" => {
                rtx_apps::ao::handwritten(&s).unwrap();
            }
            "jit" => {
                rtx_jit::launch_opts(&mut s.ctx, 0, &[w, h], &cache, &opts).unwrap();
            }
            _ => {
                eprintln!("{usage}");
                std::process::exit(2);
            }
        }
    }
    eprintln!(
        "{mode}: {:.4} s per run",
        t.elapsed().as_secs_f64() / n.max(1) as f64
    );
}
