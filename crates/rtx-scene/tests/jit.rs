//! Scenes rendered by the JIT (recursive mode) against the interpreter, bit for bit.

use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn both(path: &Path, size: [u32; 2]) -> (Vec<u32>, Vec<u32>, u64) {
    let mut scene = rtx_scene::load(path).unwrap();
    let opts = rtx_scene::RenderOptions {
        size: Some(size),
        ..Default::default()
    };
    let interp = scene.render(&opts).unwrap();
    let jit = |ctx: &mut rtx_host::Context, entry: usize, dims: &[u32]| {
        rtx_jit::launch(ctx, entry, dims)
            .map(|(s, _)| s)
            .map_err(|e| e.to_string())
    };
    let opts = rtx_scene::RenderOptions {
        size: Some(size),
        launch: Some(&jit),
        ..Default::default()
    };
    let jitted = scene.render(&opts).unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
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
    if !manifest("../../../shared/scenes/sibenik").is_dir() {
        eprintln!("skipping: ../shared/scenes/sibenik is absent");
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
