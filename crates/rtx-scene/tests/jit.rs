//! Scenes rendered by the JIT (recursive mode) against the interpreter, bit for bit: the
//! interpreter on the programs as written, the interpreter after the default passes, and
//! the JIT after the default passes (what every launch runs) must all agree.

mod shared;

use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// (interpreter on the raw programs, JIT after the passes, rays the JIT traced).
fn both(path: &Path, size: [u32; 2]) -> (Vec<u32>, Vec<u32>, u64) {
    let mut scene = rtx_scene::load(path).unwrap();
    let opts = rtx_scene::RenderOptions {
        size: Some(size),
        ..Default::default()
    };
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    scene.ctx.config.passes.passes = rtx_host::Passes::None;
    let interp = scene.render(&opts).unwrap();
    assert!(scene.ctx.module() == scene.ctx.raw_verified().module());
    scene.ctx.config.passes.passes = rtx_host::Passes::Default;
    let passed = scene.render(&opts).unwrap();
    assert!(
        bits(&passed.rgba) == bits(&interp.rgba),
        "{}: the interpreter renders differently after the passes",
        path.display()
    );
    assert!(scene.ctx.module() != scene.ctx.raw_verified().module());
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let opts = rtx_scene::RenderOptions {
        size: Some(size),
        executor: Some(&jit),
        ..Default::default()
    };
    let jitted = scene.render(&opts).unwrap();
    (bits(&interp.rgba), bits(&jitted.rgba), jitted.stats[0].rays)
}

#[test]
fn the_jit_renders_triangle_scenes_like_the_interpreter() {
    let (a, b, rays) = both(&manifest("tests/scenes/quads_flat.toml"), [40, 30]);
    assert!(a == b, "the JIT's image differs from the interpreter's");
    assert_eq!(rays, 40 * 30);
    // Something was hit and something missed.
    let bg = 0.05f32.to_bits();
    assert!(a.chunks(4).any(|p| p[0] == bg) && a.chunks(4).any(|p| p[0] != bg));
}

#[test]
fn the_jit_renders_sibenik_like_the_interpreter_when_present() {
    if shared::scene_dir("sibenik").is_none() {
        return;
    }
    let (a, b, _) = both(&manifest("../../examples/sibenik.toml"), [64, 48]);
    assert!(a == b, "the JIT's image differs from the interpreter's");
}

/// Programmable geometry: the intersection programs run compiled, called by the host's
/// traversal, and report through the any hit programs (figure4's shadow rays stop at the
/// first occluder).
#[test]
fn the_jit_renders_programmable_geometry_like_the_interpreter() {
    for (scene, size) in [
        ("../../examples/figure4.toml", [64, 48]),
        ("tests/scenes/figure4_tetra.toml", [40, 30]),
    ] {
        let (a, b, rays) = both(&manifest(scene), size);
        assert!(
            a == b,
            "{scene}: the JIT's image differs from the interpreter's"
        );
        assert!(rays > (size[0] * size[1]) as u64, "{scene}: no shadow rays");
    }
}

/// Transforms and a shared acceleration structure with an instance override.
#[test]
fn the_jit_renders_instanced_transformed_quads_like_the_interpreter() {
    let (a, b, _) = both(&manifest("tests/scenes/instanced_quads.toml"), [40, 30]);
    assert!(a == b, "the JIT's image differs from the interpreter's");
}

/// The scheduler's output does not depend on the schedule, the tile size (multiples of the
/// lane group or not) or the thread count.
#[test]
fn every_schedule_tile_size_and_thread_count_renders_the_same_image() {
    let path = manifest("../../examples/figure4.toml");
    let size = [48, 36];
    let mut scene = rtx_scene::load(&path).unwrap();
    let want = scene
        .render(&rtx_scene::RenderOptions {
            size: Some(size),
            ..Default::default()
        })
        .unwrap();
    use rtx_jit::Schedule as S;
    for (schedule, threads) in [
        (S::Recursive, 1),
        (S::LaneGroups, 2),
        (S::Regroup { tile: 8 }, 1),
        (S::Regroup { tile: 20 }, 2),
        (S::Regroup { tile: 64 }, 2),
        (S::Regroup { tile: 1000 }, 1),
    ] {
        scene.ctx.config.threads = Some(threads);
        let cache = rtx_jit::Cache::new();
        let jit = rtx_jit::Jit::new(&cache, rtx_jit::LaunchOptions { schedule });
        let got = scene
            .render(&rtx_scene::RenderOptions {
                size: Some(size),
                executor: Some(&jit),
                ..Default::default()
            })
            .unwrap();
        assert!(
            got.rgba
                .iter()
                .zip(&want.rgba)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{schedule:?} on {threads} threads differs from the interpreter"
        );
        assert_eq!(got.stats[0].rays, want.stats[0].rays);
    }
}

/// Figure 4 launched as four 2d tiles of uneven sizes, on the JIT and on the interpreter,
/// writes the bytes the whole launch writes.
#[test]
fn figure4_in_uneven_tiles_matches_the_whole_launch() {
    let mut scene = rtx_scene::load(&manifest("../../examples/figure4.toml")).unwrap();
    let size = [37u32, 23u32];
    let opts = rtx_scene::RenderOptions {
        size: Some(size),
        ..Default::default()
    };
    scene.render(&opts).unwrap();
    let out = scene.output.unwrap().0;
    let want = scene.ctx.buffer(out).map().clone();
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let executors: [&dyn rtx_host::Executor; 2] = [&rtx_interp::Interp, &jit];
    for exec in executors {
        scene.ctx.buffer(out).map_mut().fill(0);
        for (offset, tile) in [
            ([0, 0], [20, 9]),
            ([20, 0], [17, 9]),
            ([0, 9], [5, 14]),
            ([5, 9], [32, 14]),
        ] {
            let range = rtx_host::LaunchRange {
                offset: [offset[0], offset[1], 0],
                size: [tile[0], tile[1], 1],
            };
            scene
                .ctx
                .launch_on(exec, 0, &size, Some(range), &|_, _| {})
                .unwrap();
        }
        assert!(
            *scene.ctx.buffer(out).map() == want,
            "{}: the tiles differ from the whole launch",
            exec.name()
        );
    }
}

/// Bounds programs run compiled: every programmable geometry of the Figure 4 scenes gets
/// the same boxes, bit for bit, from the JIT as from the interpreter.
#[test]
fn bounds_programs_give_the_interpreters_boxes() {
    use rtx_host::Executor;
    for scene in [
        "../../examples/figure4.toml",
        "tests/scenes/figure4_tetra.toml",
    ] {
        let mut s = rtx_scene::load(&manifest(scene)).unwrap();
        s.ctx.specialise().unwrap();
        let plan = s.ctx.plan(Some(0)).unwrap();
        let cache = rtx_jit::Cache::new();
        let jit = rtx_jit::Jit::new(&cache, Default::default());
        let mut checked = 0;
        for place in &plan.places {
            if s.ctx.module().program(place.program).kind != rtx_ir::ProgramKind::Bounds {
                continue;
            }
            let g = rtx_host::GeometryHandle(place.scope.geometry.unwrap());
            let rtx_host::GeometryKind::Programmable { primitives, .. } = s.ctx.geometry(g).kind
            else {
                panic!("a bounds program on triangles");
            };
            let want = rtx_interp::Interp
                .bounds(&s.ctx, &plan, place, primitives)
                .unwrap();
            let got = jit.bounds(&s.ctx, &plan, place, primitives).unwrap();
            let bits = |v: &[rtx_host::ReportedBox]| {
                v.iter()
                    .map(|b| b.map(|(lo, hi)| (lo.map(f32::to_bits), hi.map(f32::to_bits))))
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&got), bits(&want), "{scene}");
            assert!(want.iter().all(|b| b.is_some()));
            checked += primitives;
        }
        assert!(checked >= 5, "{scene}: {checked} primitives");
    }
}

/// Every bundled scene file runs on the JIT after the passes, and renders (at a small
/// size) the image the interpreter renders from the programs as written: a construct the
/// JIT cannot compile in one of them fails here, naming it, instead of falling back to the
/// interpreter in `rtxc render --backend auto`.
#[test]
fn every_scene_file_runs_on_the_jit() {
    let mut files = Vec::new();
    for dir in ["../../examples", "tests/scenes"] {
        for e in std::fs::read_dir(manifest(dir)).unwrap().flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "toml") {
                files.push(p);
            }
        }
    }
    files.sort();
    assert!(files.len() >= 5, "{files:?}");
    for f in files {
        let mut scene = match rtx_scene::load(&f) {
            Ok(s) => s,
            // Scenes over ../shared/scenes are checked where it exists.
            Err(e) if e.contains("shared/scenes") && shared::scene_dir("sibenik").is_none() => {
                continue
            }
            Err(e) => panic!("{}: {e}", f.display()),
        };
        scene.ctx.specialise().unwrap();
        if let Err(e) = rtx_jit::supports(&scene.ctx, 0) {
            panic!("{}: the JIT cannot run it: {e}", f.display());
        }
        let (a, b, _) = both(&f, [24, 18]);
        assert!(a == b, "{}: the JIT's image differs", f.display());
    }
}
