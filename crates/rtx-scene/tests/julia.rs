//! The procedural surface example (`examples/julia.toml`): a quaternion Julia set ray
//! marched by its own intersection program. The JIT renders it as the interpreter does,
//! bit for bit; with c = 0 the set is the unit ball, so the image is checked against the
//! analytic sphere (silhouette, and the shading of its normal); with the example's c, every
//! pixel an independent f64 ray marcher calls clearly hit or clearly missed is so.

mod shared;

use shared::v3::*;

use rtx_host::{Object, Scalar, Value};
use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

const SIZE: [u32; 2] = [48, 36];
const BG: [f32; 3] = [0.08, 0.08, 0.1];
const TINT: [f64; 3] = [0.95, 0.75, 0.4];
const LIGHT: V3 = [-0.48, 0.64, -0.6];

/// The example rendered by the interpreter and by the JIT at `SIZE` with constant `c`,
/// checked equal bit for bit; the interpreter's image and the camera.
fn render(c: [f32; 4]) -> (Vec<f32>, rtx_scene::Camera) {
    let mut scene = rtx_scene::load(&manifest("../../examples/julia.toml")).unwrap();
    let g = scene.geometries["julia"];
    let v = Value::V(c.map(Scalar::F32), 4);
    scene.ctx.set(Object::Geometry(g), "julia_c", v).unwrap();
    let opts = rtx_scene::RenderOptions {
        size: Some(SIZE),
        ..Default::default()
    };
    let interp = scene.render(&opts).unwrap();
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let jitted = scene
        .render(&rtx_scene::RenderOptions {
            executor: Some(&jit),
            ..opts
        })
        .unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(
        bits(&interp.rgba) == bits(&jitted.rgba),
        "c = {c:?}: the JIT renders the Julia set differently from the interpreter"
    );
    (interp.rgba, scene.camera().unwrap())
}

/// The primary ray of pixel (x, y), in f64, by the scene crate's camera convention.
fn ray(cam: &rtx_scene::Camera, x: u32, y: u32) -> V3 {
    let (fwd, right, up) = cam.frame();
    let th = (cam.fov_y_deg.to_radians() / 2.0).tan();
    let [w, h] = SIZE.map(f64::from);
    let dx = 2.0 * (x as f64 + 0.5) / w - 1.0;
    let dy = 2.0 * (y as f64 + 0.5) / h - 1.0;
    normalize(add(
        fwd,
        add(scale(right, dx * th * w / h), scale(up, -dy * th)),
    ))
}

#[test]
fn with_c_zero_the_julia_set_is_the_unit_ball() {
    let (rgba, cam) = render([0.0; 4]);
    let (mut hits, mut close) = (0, 0);
    for y in 0..SIZE[1] {
        for x in 0..SIZE[0] {
            let px = &rgba[4 * (y * SIZE[0] + x) as usize..][..3];
            let (o, d) = (cam.eye, ray(&cam, x, y));
            // The ray's closest approach to the origin against the radius, 1.
            let b = dot(o, d);
            let miss_by = (dot(o, o) - b * b).sqrt() - 1.0;
            if miss_by.abs() < 0.02 {
                close += 1;
                continue;
            }
            if miss_by > 0.0 {
                assert_eq!(px, BG, "pixel ({x}, {y}) passes {miss_by} outside the ball");
                continue;
            }
            hits += 1;
            let t = -b - (b * b - dot(o, o) + 1.0).sqrt();
            let n = normalize(add(o, scale(d, t)));
            let k = 0.2 + 0.8 * dot(n, LIGHT).max(0.0);
            for c in 0..3 {
                let want = TINT[c] * k;
                assert!(
                    (px[c] as f64 - want).abs() < 0.02,
                    "pixel ({x}, {y}): channel {c} is {}, the sphere's shading {want}",
                    px[c]
                );
            }
        }
    }
    assert!(hits > 200, "{hits} pixels on the ball");
    assert!(
        close * 10 < hits,
        "{close} pixels too close to the silhouette to call"
    );
}

/// The distance estimate of `julia.rtx`'s `@estimate`, in f64.
fn estimate(p: V3, c: [f64; 4]) -> f64 {
    let mut q = [p[0], p[1], p[2], 0.0];
    let norm2 = |q: [f64; 4]| q.iter().map(|x| x * x).sum::<f64>();
    let mut zz = norm2(q);
    let mut md2 = 1.0;
    for _ in 0..12 {
        md2 *= 4.0 * zz;
        let (a, v) = (q[0], [q[1], q[2], q[3]]);
        q = [
            a * a - dot(v, v) + c[0],
            2.0 * a * v[0] + c[1],
            2.0 * a * v[1] + c[2],
            2.0 * a * v[2] + c[3],
        ];
        zz = norm2(q);
        if zz > 16.0 {
            break;
        }
    }
    0.25 * (zz / md2).sqrt() * zz.ln()
}

/// The march of `@julia_intersect` in f64 with threshold `eps`: the hit distance, or the
/// smallest estimate met on the way.
fn march(o: V3, d: V3, c: [f64; 4], eps: f64) -> Result<f64, f64> {
    let b = dot(o, d);
    let disc = b * b - (dot(o, o) - 4.0);
    if disc < 0.0 {
        return Err(f64::INFINITY);
    }
    let (mut t, t1) = ((-b - disc.sqrt()).max(0.0), -b + disc.sqrt());
    let mut least = f64::INFINITY;
    for _ in 0..4096 {
        let de = estimate(add(o, scale(d, t)), c);
        if de < eps {
            return Ok(t);
        }
        least = least.min(de);
        t += de;
        if t >= t1 {
            break;
        }
    }
    Err(least)
}

#[test]
fn the_julia_set_is_where_an_f64_ray_marcher_finds_it() {
    let c = [-0.291, -0.399, 0.339, 0.437];
    let (rgba, cam) = render(c.map(|x| x as f32));
    let c = c.map(|x| x as f32 as f64);
    let eps = 0.001;
    let (mut hits, mut misses, mut close) = (0, 0, 0);
    for y in 0..SIZE[1] {
        for x in 0..SIZE[0] {
            let px = &rgba[4 * (y * SIZE[0] + x) as usize..][..3];
            let (o, d) = (cam.eye, ray(&cam, x, y));
            // A clear hit converges with a third of the threshold too, at about the same
            // distance; a clear miss never comes within three times the threshold.
            match (march(o, d, c, eps), march(o, d, c, eps / 3.0)) {
                (Ok(t), Ok(t3)) if (t - t3).abs() < 0.01 => {
                    hits += 1;
                    assert_ne!(px, BG, "pixel ({x}, {y}) hits the set at {t} in f64");
                    // Lit tint: the three channels scale the tint by one factor.
                    let k = px[0] as f64 / TINT[0];
                    assert!(
                        (0.2 - 1e-4..=1.0 + 1e-4).contains(&k),
                        "pixel ({x}, {y}): {px:?}"
                    );
                    for ch in 1..3 {
                        assert!(
                            (px[ch] as f64 - TINT[ch] * k).abs() < 1e-4,
                            "pixel ({x}, {y}): {px:?}"
                        );
                    }
                }
                (Err(least), _) if least > 3.0 * eps => {
                    misses += 1;
                    assert_eq!(px, BG, "pixel ({x}, {y}) misses the set by {least} in f64");
                }
                _ => close += 1,
            }
        }
    }
    let pixels = (SIZE[0] * SIZE[1]) as usize;
    assert!(
        hits > 200 && misses > 200,
        "{hits} hits and {misses} misses"
    );
    // The set's boundary is rough at every scale, so some rays graze it; not many.
    assert!(
        close * 10 < pixels,
        "{close} of {pixels} pixels too close to call"
    );
    eprintln!("{hits} clear hits, {misses} clear misses, {close} of {pixels} too close to call");
}
