//! The examples on the SPIR-V backend against the JIT: each scene rendered small on both
//! (after the same passes) must give the same pixels, bit for bit.
//!
//! Without a Vulkan device the tests say so and pass, unless `REQUIRE_VULKAN=1`.

use std::path::Path;

fn spirv() -> Option<rtx_spirv::Spirv> {
    let exec = rtx_spirv::Spirv::new();
    match exec.device() {
        Ok(_) => Some(exec),
        Err(e) if std::env::var("REQUIRE_VULKAN").is_ok_and(|v| v == "1") => {
            panic!("REQUIRE_VULKAN=1 and no Vulkan device: {e}")
        }
        Err(e) => {
            eprintln!("skipped: no Vulkan device ({e})");
            None
        }
    }
}

/// Renders `scene` at `size` on the JIT and on `exec`: at most `allowed` of the channels may
/// differ, each by at most `tolerance` relative (both 0: identical).
fn same_image(exec: &rtx_spirv::Spirv, scene: &str, size: [u32; 2], allowed: f64, tolerance: f32) {
    same_image_in(
        exec,
        scene,
        size,
        allowed,
        tolerance,
        rtx_host::Precision::default(),
    );
}

/// [`same_image`] with the launches' `precision`.
fn same_image_in(
    exec: &rtx_spirv::Spirv,
    scene: &str,
    size: [u32; 2],
    allowed: f64,
    tolerance: f32,
    precision: rtx_host::Precision,
) -> Vec<f32> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(scene);
    let render = |executor: &dyn rtx_host::Executor| {
        let mut sc = rtx_scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
        sc.ctx.config.precision = precision;
        let opts = rtx_scene::RenderOptions {
            size: Some(size),
            executor: Some(executor),
            ..Default::default()
        };
        sc.render(&opts)
            .unwrap_or_else(|e| panic!("{scene} on {}: {e}", executor.name()))
    };
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, rtx_jit::LaunchOptions::default());
    let want = render(&jit);
    let got = render(exec);
    let differ: Vec<(f32, f32)> = want
        .rgba
        .iter()
        .zip(&got.rgba)
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .map(|(a, b)| (*a, *b))
        .collect();
    let worst = differ
        .iter()
        .map(|(a, b)| ((a - b) / a.abs().max(1e-30)).abs())
        .fold(0f32, f32::max);
    eprintln!(
        "{scene}: {} of {} channels differ, by up to {worst:e} relative: {:?}",
        differ.len(),
        want.rgba.len(),
        &differ[..differ.len().min(6)]
    );
    assert!(
        differ.len() as f64 <= allowed * want.rgba.len() as f64 && worst <= tolerance,
        "{scene}: {} channels differ (at most {allowed} of them may, by {tolerance:e})",
        differ.len()
    );
    got.rgba
}

#[test]
fn figure4_matches_the_jit_bit_for_bit() {
    if let Some(exec) = spirv() {
        same_image(&exec, "figure4.toml", [96, 72], 0.0, 0.0);
    }
}

/// Whitted's Phong highlight calls `pow.f32`, which the driver's `pow` (GLSL.std.450)
/// computes a few ulps away from the CPU's: those pixels may differ by that much.
#[test]
fn whitted_matches_the_jit_within_the_pow_tolerance() {
    if let Some(exec) = spirv() {
        same_image(&exec, "whitted.toml", [64, 48], 0.01, 1e-5);
    }
}

/// Built-in triangles (sibenik, 75,000 of them) through the triangle BVH and the watertight
/// test, with occlusion rays stopped by an any hit program.
#[test]
fn ao_matches_the_jit_bit_for_bit() {
    if let Some(exec) = spirv() {
        same_image(&exec, "ao.toml", [64, 48], 0.0, 0.0);
    }
}

/// The Cornell box's path tracer and sibenik's primary rays (`fma`, `normalize`).
#[test]
fn cornell_and_sibenik_match_the_jit_bit_for_bit() {
    if let Some(exec) = spirv() {
        for scene in ["cornell.toml", "sibenik.toml"] {
            same_image(&exec, scene, [48, 36], 0.0, 0.0);
        }
    }
}

/// The Sibenik path tracer: a GeometryGroup whose cathedral mesh and lamp sphere share one
/// tree of box nodes, so the walk meets triangles among programmable primitives and tests
/// them in its leaves, as the CPU's does.
#[test]
fn sibenik_path_with_triangles_among_programmable_geometry_matches_the_jit_bit_for_bit() {
    if let Some(exec) = spirv() {
        same_image(&exec, "sibenik_path.toml", [32, 24], 0.0, 0.0);
    }
}

/// The fast triangle test (`--triangle fast`) through the triangle BVH (AO over sibenik)
/// and in box-node leaves among programmable geometry (the Sibenik path tracer).
#[test]
fn the_fast_triangle_test_matches_the_jit_bit_for_bit() {
    if let Some(exec) = spirv() {
        let fast = rtx_host::Precision {
            triangles: rtx_bvh::TriangleTest::Fast,
            ..Default::default()
        };
        same_image_in(&exec, "ao.toml", [64, 48], 0.0, 0.0, fast);
        same_image_in(&exec, "sibenik_path.toml", [32, 24], 0.0, 0.0, fast);
    }
}

/// The Julia set's ray marcher takes a `log.f32` per step, which the driver computes a few
/// ulps away from the CPU's; the distance estimate carries it into the shading.
#[test]
fn julia_matches_the_jit_within_the_log_tolerance() {
    if let Some(exec) = spirv() {
        same_image(&exec, "julia.toml", [48, 36], 0.15, 1e-5);
    }
}

/// What the backend does not run yet fails the launch with a message naming it: here the
/// level-of-detail example's Selector node.
#[test]
fn a_scene_it_cannot_run_yet_fails_naming_why() {
    let Some(exec) = spirv() else { return };
    let err = render_error(&exec, "lod.toml", rtx_host::Precision::default());
    assert!(
        err.contains("traces only into GeometryGroup nodes yet"),
        "lod.toml: {err:?}"
    );
}

/// The recursion limit: Whitted's reflections and refractions with `max_depth` 2 raise
/// STACK_OVERFLOW where the JIT does, and the exception program paints the same pixels.
#[test]
fn the_recursion_limit_raises_stack_overflow_where_the_jit_does() {
    let Some(exec) = spirv() else { return };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/whitted.toml");
    let render = |executor: &dyn rtx_host::Executor| {
        let mut sc = rtx_scene::load(&path).unwrap();
        sc.ctx.config.interp.max_depth = 2;
        let opts = rtx_scene::RenderOptions {
            size: Some([32, 24]),
            executor: Some(executor),
            ..Default::default()
        };
        sc.render(&opts)
            .unwrap_or_else(|e| panic!("{}: {e}", executor.name()))
    };
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, rtx_jit::LaunchOptions::default());
    let (want, got) = (render(&jit), render(&exec));
    let count = |i: &rtx_scene::Rendered| i.stats.iter().map(|s| s.exceptions).sum::<u64>();
    assert!(count(&want) > 0, "the limit is reached");
    assert_eq!(count(&want), count(&got));
    let rays = |i: &rtx_scene::Rendered| i.stats.iter().map(|s| s.rays).sum::<u64>();
    assert_eq!(rays(&want), rays(&got));
}

/// f64 rays (`--precision f64`): the ray context, the f64 slab test over the triangle BVH's
/// boxes and the f64 watertight test, on AO over sibenik (occlusion rays with an any hit
/// program), the Cornell box's path tracer, and sibenik's primary rays coloured by their
/// distance, whose green channel is what the f64 distance has beyond its f32 rounding: a
/// shader that traced f32 rays in their place would leave it black. (Each scene is a new
/// shader for the driver to compile, tens of seconds on lavapipe: hence not every example.)
#[test]
fn f64_rays_match_the_jit_bit_for_bit() {
    let Some(exec) = spirv() else { return };
    let f64_rays = rtx_host::Precision {
        rays: rtx_host::RayPrecision::F64,
        ..Default::default()
    };
    for (scene, size) in [("ao.toml", [64, 48]), ("cornell.toml", [48, 36])] {
        same_image_in(&exec, scene, size, 0.0, 0.0, f64_rays);
    }
    let depth = "../crates/rtx-spirv/tests/scenes/depth_sibenik.toml";
    let image = same_image_in(&exec, depth, [48, 36], 0.0, 0.0, f64_rays);
    let green = image
        .chunks(4)
        .filter(|p| p[1] != 0.0 && p[1] != 0.05)
        .count();
    assert!(
        green > 500,
        "{depth}: only {green} pixels show f64 distances"
    );
}

/// f64 rays through programmable geometry: a box group walked by its binary tree (the
/// CPU's f64 walk), the lamp's intersection program reading the ray in f64, and the
/// cathedral's triangles tested in f64 in the tree's leaves (the Sibenik path tracer;
/// `tests/differential.rs` has an f64 intersection program at the extremes).
#[test]
fn f64_rays_through_programmable_geometry_match_the_jit() {
    let Some(exec) = spirv() else { return };
    let f64_rays = rtx_host::Precision {
        rays: rtx_host::RayPrecision::F64,
        ..Default::default()
    };
    same_image_in(&exec, "sibenik_path.toml", [32, 24], 0.0, 0.0, f64_rays);
}

/// The error of an 8x6 render of example `scene` on `exec` with `precision` ("" if none).
fn render_error(exec: &rtx_spirv::Spirv, scene: &str, precision: rtx_host::Precision) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(scene);
    let mut sc = rtx_scene::load(&path).unwrap();
    sc.ctx.config.precision = precision;
    let opts = rtx_scene::RenderOptions {
        size: Some([8, 6]),
        executor: Some(exec),
        ..Default::default()
    };
    sc.render(&opts)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default()
}
