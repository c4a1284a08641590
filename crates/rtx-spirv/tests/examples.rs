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

/// Renders `scene` at `size` on the JIT and on `exec`; the pixels must be identical.
fn same_image(exec: &rtx_spirv::Spirv, scene: &str, size: [u32; 2]) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(scene);
    let render = |executor: &dyn rtx_host::Executor| {
        let mut sc = rtx_scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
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
    let differ = want
        .rgba
        .iter()
        .zip(&got.rgba)
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(
        differ,
        0,
        "{scene}: {differ} of {} channels differ",
        want.rgba.len()
    );
}

#[test]
fn figure4_matches_the_jit_bit_for_bit() {
    if let Some(exec) = spirv() {
        same_image(&exec, "figure4.toml", [96, 72]);
    }
}
