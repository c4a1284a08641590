//! The paper's Figure 4 scene (`examples/figure4.toml`) against an f64 ray caster written
//! here: the icosphere's triangles and the floor parallelogram, Lambertian shading with an
//! ambient term and a shadow ray toward the point light, a white background. Pixels away
//! from every edge (of a triangle, of the floor, of a shadow) must match to 1e-3.

mod shared;

use shared::v3::*;

use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

const MARGIN: f64 = 1e-4;

/// The nearest hit in (tmin, tmax): distance, normal and whether it is the floor; `close`
/// is set when a decision was within MARGIN.
fn nearest(
    tris: &[[V3; 3]],
    o: V3,
    d: V3,
    tmin: f64,
    tmax: f64,
    close: &mut bool,
) -> Option<(f64, V3, bool)> {
    let mut best: Option<(f64, V3, bool)> = None;
    for tri in tris {
        let [p0, p1, p2] = *tri;
        let (e1, e2) = (sub(p1, p0), sub(p2, p0));
        let pv = cross(d, e2);
        let det = dot(e1, pv);
        if det.abs() < 1e-12 {
            continue;
        }
        let s = sub(o, p0);
        let u = dot(s, pv) / det;
        let q = cross(s, e1);
        let v = dot(d, q) / det;
        let t = dot(e2, q) / det;
        let w = 1.0 - u - v;
        if t <= tmin - MARGIN || t >= tmax + MARGIN {
            continue;
        }
        if u.abs() < MARGIN || v.abs() < MARGIN || w.abs() < MARGIN {
            *close = true;
        }
        if (t - tmin).abs() < MARGIN || (t - tmax).abs() < MARGIN {
            *close = true;
        }
        let inside = u >= 0.0 && v >= 0.0 && w >= 0.0 && t > tmin && t < tmax;
        if inside && best.is_none_or(|b| t < b.0) {
            best = Some((t, normalize(cross(e1, e2)), false));
        }
    }
    // The floor: y = -1, x in [-4, 4], z in [-2, 10].
    if d[1] != 0.0 {
        let t = (-1.0 - o[1]) / d[1];
        let p = add(o, scale(d, t));
        let (a1, a2) = ((p[0] + 4.0) / 8.0, (p[2] + 2.0) / 12.0);
        if t > tmin - MARGIN && t < tmax + MARGIN {
            let edge = |a: f64| a.abs() < MARGIN || (a - 1.0).abs() < MARGIN;
            *close |= edge(a1) || edge(a2) || (t - tmin).abs() < MARGIN;
            let on = (0.0..=1.0).contains(&a1) && (0.0..=1.0).contains(&a2);
            if on && t > tmin && t < tmax && best.is_none_or(|b| t < b.0) {
                best = Some((t, [0.0, 1.0, 0.0], true));
            }
        }
    }
    best
}

#[test]
fn figure4_matches_an_f64_ray_caster_away_from_edges() {
    let mut scene = rtx_scene::load(&manifest("../../examples/figure4.toml")).unwrap();
    let size = [80u32, 60];
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let img = scene
        .render(&rtx_scene::RenderOptions {
            size: Some(size),
            executor: Some(&jit),
            ..Default::default()
        })
        .unwrap()
        .rgba;
    // The scene as figure4.toml gives it.
    let tris = shared::obj_triangles(&manifest("../../examples/meshes/icosphere.obj"));
    let (eps, light, ambient) = (0.001, [-2.0, 4.0, -1.0], 0.2);
    let (kd_ball, kd_floor, bg) = ([0.8, 0.7, 0.6], [0.55, 0.7, 0.55], [1.0; 3]);
    let cam = scene.camera().unwrap();
    let (fwd, right, up) = cam.frame();
    let th = (cam.fov_y_deg.to_radians() / 2.0).tan();
    let [w, h] = size.map(f64::from);
    let (mut checked, mut shadowed, mut close_px) = (0, 0, 0);
    for y in 0..size[1] {
        for x in 0..size[0] {
            let dx = 2.0 * (x as f64 + 0.5) / w - 1.0;
            let dy = 2.0 * (y as f64 + 0.5) / h - 1.0;
            let d = normalize(add(
                fwd,
                add(scale(right, dx * th * w / h), scale(up, -dy * th)),
            ));
            let mut close = false;
            let want = match nearest(&tris, cam.eye, d, eps, f64::INFINITY, &mut close) {
                None => bg,
                Some((t, n, floor)) => {
                    let n = if dot(n, d) > 0.0 { scale(n, -1.0) } else { n };
                    let p = add(cam.eye, scale(d, t));
                    let l = sub(light, p);
                    let dist = dot(l, l).sqrt();
                    let l = normalize(l);
                    let kd = if floor { kd_floor } else { kd_ball };
                    let ndl = dot(n, l);
                    close |= ndl.abs() < MARGIN;
                    let mut c = scale(kd, ambient);
                    if ndl > 0.0 {
                        let blocked = nearest(&tris, p, l, eps, dist, &mut close).is_some();
                        shadowed += blocked as usize;
                        if !blocked {
                            c = add(c, scale(kd, ndl));
                        }
                    }
                    c
                }
            };
            if close {
                close_px += 1;
                continue;
            }
            let px = &img[4 * (y * size[0] + x) as usize..][..3];
            for c in 0..3 {
                assert!(
                    (px[c] as f64 - want[c]).abs() < 1e-3,
                    "pixel ({x}, {y}) channel {c}: {} against {} in f64",
                    px[c],
                    want[c]
                );
            }
            checked += 1;
        }
    }
    let pixels = (size[0] * size[1]) as usize;
    eprintln!(
        "{checked} of {pixels} pixels checked ({shadowed} in shadow), {close_px} too close to call"
    );
    assert!(
        checked * 10 > pixels * 9,
        "only {checked} of {pixels} pixels checked"
    );
    assert!(shadowed > 20, "{shadowed} shadowed pixels");
}
