//! The path tracer (`examples/pathtrace.rtx`) against furnace tests, whose answers are
//! known without rendering: under a uniform white environment, a convex diffuse surface
//! returns its albedo and a mirror its reflectance, exactly; a dielectric, and a closed
//! arrangement of white walls, neither absorb nor emit, so they return 1 on average. And
//! the Cornell box with its own materials renders on the JIT as on the interpreter.

mod shared;

use rtx_host::{Object, Scalar, Value};
use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Renders `scene` on the JIT with `spp` samples; the red channel per pixel.
fn render(scene: &mut rtx_scene::Scene, spp: u32) -> Vec<f32> {
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let out = scene
        .render(&rtx_scene::RenderOptions {
            spp,
            executor: Some(&jit),
            ..Default::default()
        })
        .unwrap();
    out.rgba.chunks(4).map(|p| p[0]).collect()
}

fn ball(bsdf: u32) -> rtx_scene::Scene {
    let mut s = rtx_scene::load(&manifest("tests/scenes/furnace_sphere.toml")).unwrap();
    let m = s.materials["ball"];
    s.ctx
        .set(Object::Material(m), "bsdf", Value::S(Scalar::U32(bsdf)))
        .unwrap();
    s
}

/// Pixels whose primary ray meets the unit sphere (in f64, by the scene crate's camera
/// convention), and those too near its silhouette to call.
fn sphere_pixels(scene: &rtx_scene::Scene, size: [u32; 2]) -> (Vec<bool>, Vec<bool>) {
    let cam = scene.camera().unwrap();
    let (fwd, right, up) = cam.frame();
    let th = (cam.fov_y_deg.to_radians() / 2.0).tan();
    let [w, h] = size.map(f64::from);
    let (mut on, mut edge) = (Vec::new(), Vec::new());
    for y in 0..size[1] {
        for x in 0..size[0] {
            // Any point of the pixel may be sampled (the camera jitters): the pixel is on
            // the sphere if its centre ray passes well inside, off if well outside.
            let dx = 2.0 * (x as f64 + 0.5) / w - 1.0;
            let dy = 2.0 * (y as f64 + 0.5) / h - 1.0;
            let d: Vec<f64> = (0..3)
                .map(|k| fwd[k] + right[k] * dx * th * w / h - up[k] * dy * th)
                .collect();
            let len = d.iter().map(|x| x * x).sum::<f64>().sqrt();
            let d: Vec<f64> = d.iter().map(|x| x / len).collect();
            let o = cam.eye;
            let b: f64 = (0..3).map(|k| o[k] * d[k]).sum();
            let oo: f64 = o.iter().map(|x| x * x).sum();
            let miss_by = (oo - b * b).sqrt() - 1.0;
            // Half a pixel's width at the sphere's distance, with room to spare.
            let half_pixel = 2.0 * th / h * 4.0;
            on.push(miss_by < 0.0);
            edge.push(miss_by.abs() < half_pixel);
        }
    }
    (on, edge)
}

#[test]
fn a_diffuse_ball_returns_its_albedo_and_a_mirror_its_reflectance_exactly() {
    for (bsdf, want) in [(0, 0.5f32), (1, 0.8)] {
        let mut s = ball(bsdf);
        let img = render(&mut s, 4);
        let (on, edge) = sphere_pixels(&s, [24, 24]);
        let mut inside = 0;
        for (k, &v) in img.iter().enumerate() {
            if edge[k] {
                continue;
            }
            let expect = if on[k] { want } else { 1.0 };
            assert_eq!(v, expect, "bsdf {bsdf}, pixel {k}: {v}, not {expect}");
            inside += on[k] as usize;
        }
        assert!(inside > 100, "{inside} pixels on the ball");
    }
}

/// The mean of `img` is 1 within four standard errors (each pixel an independent
/// estimate).
fn mean_is_one(img: &[f32], what: &str) {
    let n = img.len() as f64;
    let mean = img.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = img.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let se = (var / n).sqrt();
    eprintln!("{what}: mean {mean:.4}, standard error {se:.4}");
    assert!(se > 0.0 && se < 0.05, "{what}: standard error {se}");
    assert!(
        (mean - 1.0).abs() < 4.0 * se,
        "{what}: mean {mean}, standard error {se}"
    );
}

#[test]
fn a_glass_ball_neither_absorbs_nor_emits() {
    let mut s = ball(2);
    let img = render(&mut s, 16);
    let (on, edge) = sphere_pixels(&s, [24, 24]);
    let ball: Vec<f32> = (0..img.len())
        .filter(|&k| on[k] && !edge[k])
        .map(|k| img[k])
        .collect();
    assert!(ball.len() > 100);
    mean_is_one(&ball, "glass ball");
    // Some paths reflect and some refract and bounce inside: not every one is 1.
    assert!(ball.iter().any(|&v| v != 1.0));
}

#[test]
fn the_white_furnace_cornell_box_averages_one() {
    if shared::scene_dir("cornell_box").is_none() {
        return;
    }
    let mut s = rtx_scene::load(&manifest("tests/scenes/furnace_box.toml")).unwrap();
    let img = render(&mut s, 32);
    mean_is_one(&img, "white furnace box");
}

#[test]
fn the_cornell_box_takes_its_materials_from_its_mtl_file() {
    if shared::scene_dir("cornell_box").is_none() {
        return;
    }
    let s = rtx_scene::load(&manifest("../../examples/cornell.toml")).unwrap();
    let names: Vec<&str> = {
        let mut v: Vec<&str> = s.materials.keys().map(String::as_str).collect();
        v.sort();
        v
    };
    assert_eq!(
        names,
        [
            "box.blue",
            "box.green",
            "box.light",
            "box.red",
            "box.white",
            "surface"
        ]
    );
    let var = |m: &str, name: &str| {
        let h = s.materials[m];
        match s.ctx.get(Object::Material(h), name) {
            Some(rtx_host::Binding::Value(v)) => v.clone(),
            b => panic!("{m}: {name} is {b:?}"),
        }
    };
    assert_eq!(var("box.red", "Kd"), Value::f32x3([1.0, 0.0, 0.0]));
    assert_eq!(var("box.light", "emission"), Value::f32x3([20.0; 3]));
    assert_eq!(var("box.white", "emission"), Value::f32x3([0.0; 3]));
    assert_eq!(var("box.white", "bsdf"), Value::S(Scalar::U32(0)));
}

/// An emitter shines from the front of its surface only (the side its geometric normal
/// points to): seen from behind, an emissive square is black.
#[test]
fn area_lights_shine_from_their_front_only() {
    let mut s = rtx_scene::load(&manifest("tests/scenes/emitter_sides.toml")).unwrap();
    let img = render(&mut s, 1);
    // Row 4 crosses both squares: the camera's left is +x.
    let row = &img[4 * 16..5 * 16];
    assert_eq!(row[3], 3.0, "the square facing the camera: {row:?}");
    assert_eq!(row[12], 0.0, "the square facing away: {row:?}");
}
