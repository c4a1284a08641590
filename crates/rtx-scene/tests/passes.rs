//! The passes through the real host: every scene renders bit-identically with its programs
//! as written and after the default pipeline specialised to the scene (variables resolved to
//! the scopes that bind them, transforms elided where there are none, continuations split),
//! and with every variable bound once folded to a constant.

mod shared;

use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn render(scene: &mut rtx_scene::Scene, size: [u32; 2]) -> Vec<u32> {
    let img = scene
        .render(&rtx_scene::RenderOptions {
            size: Some(size),
            ..Default::default()
        })
        .unwrap();
    img.rgba.iter().map(|x| x.to_bits()).collect()
}

fn check(path: &Path, size: [u32; 2], fold: &[&str]) -> String {
    let mut plain = rtx_scene::load(path).unwrap();
    let expected = render(&mut plain, size);
    let facts = plain.ctx.facts();
    let mut printed = String::new();
    let mut opt = rtx_scene::load_with(path, |v| {
        let o = rtx_passes::Options {
            scene: Some(facts),
            verify_each: true,
            fold_vars: fold.iter().map(|s| s.to_string()).collect(),
            ..Default::default()
        };
        let out = rtx_passes::run(&v, rtx_passes::DEFAULT_PIPELINE, &o, |_, _| {})
            .map_err(|e| e.to_string())?;
        printed = rtx_ir::print_module(out.module.module());
        Ok(out.module)
    })
    .unwrap();
    let got = render(&mut opt, size);
    assert!(
        got == expected,
        "{}: the optimised programs render differently",
        path.display()
    );
    printed
}

#[test]
fn figure4_renders_identically_after_the_passes() {
    let p = manifest("../../examples/figure4.toml");
    let ir = check(&p, [48, 36], &[]);
    assert!(ir.contains("ld.scoped.f32x3 Kd, instance.material"), "{ir}");
    assert!(
        ir.contains("closest_hit @diffuse payload Radiance continuation 16"),
        "{ir}"
    );
    // Folding everything bound once, at the default size's aspect ratio (the camera
    // variables are folded with the values the scene set for it).
    let ir = check(&p, [64, 48], &["*"]);
    assert!(
        !ir.contains("ld.var.f32x3 eye") && !ir.contains("ld.scoped.f32x3 eye"),
        "{ir}"
    );
}

#[test]
fn the_tetrahedron_scene_renders_identically_after_the_passes() {
    check(&manifest("tests/scenes/figure4_tetra.toml"), [8, 6], &[]);
    check(&manifest("tests/scenes/figure4_tetra.toml"), [8, 6], &["*"]);
}

#[test]
fn transforms_overrides_and_shared_structures_render_identically_after_the_passes() {
    let p = manifest("tests/scenes/instanced_quads.toml");
    let ir = check(&p, [40, 30], &[]);
    // There are transforms: xform stays.
    assert!(ir.contains("xform.f32x3 normal_to_world"), "{ir}");
    check(&p, [40, 30], &["*"]);
}

#[test]
fn sibenik_renders_identically_after_the_passes_when_present() {
    let p = manifest("../../examples/sibenik.toml");
    if shared::scene_dir("sibenik").is_none() {
        return;
    }
    let ir = check(&p, [24, 18], &[]);
    assert!(
        ir.contains("mov.f32x3 %n"),
        "no transforms: xform is a copy\n{ir}"
    );
}
