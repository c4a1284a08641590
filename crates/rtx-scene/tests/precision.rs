//! The precision modes (`rtx_host::Precision`) on both executors: each scene renders bit
//! for bit alike on the interpreter (programs as written) and on the JIT (after the passes)
//! in every mode, and the modes change what triangle scenes compute (the hit distance
//! comes from another test or precision), so a mode that was not applied would fail.

mod shared;

use rtx_host::{Precision, RayPrecision, TriangleTest};
use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

const MODES: [Precision; 3] = [
    Precision {
        rays: RayPrecision::F32,
        triangles: TriangleTest::Watertight,
    },
    Precision {
        rays: RayPrecision::F64,
        triangles: TriangleTest::Watertight,
    },
    Precision {
        rays: RayPrecision::F32,
        triangles: TriangleTest::Fast,
    },
];

/// The image of `path` in `mode` on the interpreter and on the JIT, as bits.
fn render(path: &Path, size: [u32; 2], mode: Precision) -> (Vec<u32>, Vec<u32>) {
    let mut scene = rtx_scene::load(path).unwrap();
    scene.ctx.config.precision = mode;
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    scene.ctx.config.passes.passes = rtx_host::Passes::None;
    let opts = rtx_scene::RenderOptions {
        size: Some(size),
        ..Default::default()
    };
    let interp = scene.render(&opts).unwrap();
    scene.ctx.config.passes.passes = rtx_host::Passes::Default;
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let opts = rtx_scene::RenderOptions {
        size: Some(size),
        executor: Some(&jit),
        ..Default::default()
    };
    let jitted = scene.render(&opts).unwrap();
    (bits(&interp.rgba), bits(&jitted.rgba))
}

/// Every mode on both executors; returns the interpreter's image per mode.
fn every_mode(scene: &str, size: [u32; 2]) -> Vec<Vec<u32>> {
    MODES
        .iter()
        .map(|&mode| {
            let (interp, jit) = render(&manifest(scene), size, mode);
            assert!(
                interp == jit,
                "{scene} in {}: the JIT's image differs from the interpreter's",
                mode.label()
            );
            interp
        })
        .collect()
}

/// Triangles under transforms, triangles alone, and a selector (lod): the f64 and the fast
/// mode each change the distances programs read (in their last bits).
#[test]
fn triangle_scenes_render_alike_on_both_executors_in_every_mode() {
    for (scene, size) in [
        ("tests/scenes/depth_quads.toml", [40, 30]),
        ("tests/scenes/depth_flat.toml", [40, 30]),
    ] {
        let images = every_mode(scene, size);
        // Green is what the f64 distance has beyond its f32 rounding: zero in f32.
        let green = |img: &[u32]| {
            img.chunks(4)
                .filter(|p| f32::from_bits(p[1]) != 0.0 && f32::from_bits(p[1]) != 0.05)
                .count()
        };
        assert_eq!(green(&images[0]), 0, "{scene}");
        assert!(green(&images[1]) > 100, "{scene}: f64 rays changed nothing");
        assert!(
            images[0] != images[2],
            "{scene}: the fast test changed nothing"
        );
    }
    every_mode("../../examples/lod.toml", [48, 36]);
}

/// Programmable geometry (intersection programs read the ray in the mode's precision) and
/// recursive rays (Whitted's reflections and refractions).
#[test]
fn programmable_and_recursive_scenes_render_alike_on_both_executors_in_every_mode() {
    for (scene, size) in [
        ("../../examples/figure4.toml", [40, 30]),
        ("../../examples/whitted.toml", [32, 24]),
    ] {
        every_mode(scene, size);
    }
}

#[test]
fn sibenik_renders_alike_on_both_executors_in_every_mode_when_present() {
    if shared::scene_dir("sibenik").is_none() {
        return;
    }
    every_mode("../../examples/ao.toml", [32, 24]);
}

/// The scene file's `[launch]` keys set the mode; a wrong name is an error naming the key.
#[test]
fn the_scene_file_sets_the_mode_and_names_a_wrong_one() {
    let dir = tempdir();
    let src = std::fs::read_to_string(manifest("tests/scenes/quads_flat.toml")).unwrap();
    let programs = manifest("tests/scenes").canonicalize().unwrap();
    let src = src.replace(
        "programs = \"",
        &format!("programs = \"{}/", programs.display()),
    );
    let with = |launch: &str| {
        let p = dir.join("s.toml");
        std::fs::write(&p, format!("{src}\n[launch]\n{launch}\n")).unwrap();
        rtx_scene::load(&p)
    };
    let s = with("precision = \"f64\"\ntriangle = \"fast\"").unwrap();
    assert_eq!(
        s.ctx.config.precision,
        Precision {
            rays: RayPrecision::F64,
            triangles: TriangleTest::Fast
        }
    );
    let e = with("precision = \"f16\"").err().unwrap().to_string();
    assert!(e.contains("launch.precision") && e.contains("f16"), "{e}");
    let e = with("triangle = \"robust\"").err().unwrap().to_string();
    assert!(e.contains("launch.triangle") && e.contains("robust"), "{e}");
}

fn tempdir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("rtx-precision-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}
