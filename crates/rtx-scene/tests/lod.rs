//! The level of detail example (`examples/lod.toml`): the interpreter and the JIT render it
//! bit for bit alike, and every pixel is what an independent f64 ray caster says: the
//! copy it sees, the level of detail that copy's distance from the camera selects (the
//! sphere, the icosphere or the octahedron), and that level's tint lit by the surface's
//! normal; the background where the ray misses all three.

mod shared;

use shared::v3::*;

use std::path::{Path, PathBuf};

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// A hit: distance, unit normal, and whether it is too close to call in f32 (near an
/// edge or a silhouette).
struct Hit {
    t: f64,
    n: V3,
    close: bool,
}

const MARGIN: f64 = 1e-4;

fn sphere_hit(o: V3, d: V3, c: V3, r: f64) -> Option<Hit> {
    let oc = sub(o, c);
    let b = dot(oc, d);
    let disc = b * b - (dot(oc, oc) - r * r);
    // Rays that pass within MARGIN of the silhouette are too close to call.
    let close = disc.abs() < 2.0 * r * MARGIN;
    if disc < 0.0 {
        return close.then_some(Hit {
            t: f64::INFINITY,
            n: [0.0; 3],
            close,
        });
    }
    let t = -b - disc.sqrt();
    Some(Hit {
        t,
        n: normalize(sub(add(o, scale(d, t)), c)),
        close,
    })
}

fn mesh_hit(o: V3, d: V3, tris: &[[V3; 3]], shift: V3) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let mut close = false;
    for tri in tris {
        let [p0, p1, p2] = tri.map(|p| add(p, shift));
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
        if t <= 0.0 {
            continue;
        }
        if u.abs() < MARGIN || v.abs() < MARGIN || w.abs() < MARGIN {
            close = true;
        }
        if u >= 0.0 && v >= 0.0 && w >= 0.0 && best.as_ref().is_none_or(|b| t < b.t) {
            best = Some(Hit {
                t,
                n: normalize(cross(e1, e2)),
                close: false,
            });
        }
    }
    match best {
        Some(mut h) => {
            h.close = close;
            Some(h)
        }
        None => close.then_some(Hit {
            t: f64::INFINITY,
            n: [0.0; 3],
            close,
        }),
    }
}

#[test]
fn the_selector_traces_each_copy_at_the_level_its_distance_selects() {
    let path = manifest("../../examples/lod.toml");
    let (w, h) = (160u32, 120u32);
    let mut scene = rtx_scene::load(&path).unwrap();
    let opts = rtx_scene::RenderOptions {
        size: Some([w, h]),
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
        "the JIT renders the LOD scene differently from the interpreter"
    );

    // The scene as lod.toml gives it, restated here.
    let cam = scene.camera().unwrap();
    let center = [0.0, -0.2, 1.4];
    let radius = 0.8;
    let shifts = [[-1.6, 0.0, 0.0], [0.6, 0.0, 5.0], [3.2, 0.6, 11.0]];
    let (near, far) = (7.0, 12.0);
    let tints = [[1.0, 0.3, 0.3], [0.3, 1.0, 0.3], [0.3, 0.3, 1.0]];
    let light = [-0.48, 0.64, -0.6];
    let bg = [0.1f32, 0.1, 0.12];
    let icosphere = shared::obj_triangles(&manifest("../../examples/meshes/icosphere.obj"));
    let octahedron: Vec<[V3; 3]> = {
        let v = [
            [0.8, -0.2, 1.4],
            [-0.8, -0.2, 1.4],
            [0.0, 0.6, 1.4],
            [0.0, -1.0, 1.4],
            [0.0, -0.2, 2.2],
            [0.0, -0.2, 0.6],
        ];
        let f = [
            [0, 2, 4],
            [4, 2, 1],
            [1, 2, 5],
            [5, 2, 0],
            [0, 4, 3],
            [4, 1, 3],
            [1, 5, 3],
            [5, 0, 3],
        ];
        f.iter().map(|t| t.map(|i| v[i])).collect()
    };
    // Each copy's level, by its distance from the eye (none within 0.5 of a threshold).
    let levels: Vec<usize> = shifts
        .iter()
        .map(|s| {
            let dist = dot(sub(cam.eye, add(center, *s)), sub(cam.eye, add(center, *s))).sqrt();
            assert!((dist - near).abs() > 0.5 && (dist - far).abs() > 0.5);
            if dist < near {
                0
            } else if dist < far {
                1
            } else {
                2
            }
        })
        .collect();
    assert_eq!(levels, [0, 1, 2], "the example means to show every level");

    let (fwd, right, up) = cam.frame();
    let th = (cam.fov_y_deg.to_radians() / 2.0).tan();
    let (mut seen, mut close) = ([0usize; 3], 0usize);
    for y in 0..h {
        for x in 0..w {
            let dx = 2.0 * (x as f64 + 0.5) / w as f64 - 1.0;
            let dy = 2.0 * (y as f64 + 0.5) / h as f64 - 1.0;
            let d = normalize(add(
                fwd,
                add(
                    scale(right, dx * th * w as f64 / h as f64),
                    scale(up, -dy * th),
                ),
            ));
            let o = cam.eye;
            let mut best: Option<(Hit, usize)> = None;
            let mut ambiguous = false;
            for (copy, s) in shifts.iter().enumerate() {
                let level = levels[copy];
                let hit = match level {
                    0 => sphere_hit(o, d, add(center, *s), radius),
                    1 => mesh_hit(o, d, &icosphere, *s),
                    _ => mesh_hit(o, d, &octahedron, *s),
                };
                if let Some(hit) = hit {
                    ambiguous |= hit.close;
                    if hit.t.is_finite() && best.as_ref().is_none_or(|(b, _)| hit.t < b.t) {
                        best = Some((hit, level));
                    }
                }
            }
            if ambiguous {
                close += 1;
                continue;
            }
            let px = &interp.rgba[4 * (y * w + x) as usize..][..3];
            match best {
                None => assert_eq!(px, bg, "pixel ({x}, {y}) should be background"),
                Some((hit, level)) => {
                    let n = if dot(hit.n, d) > 0.0 {
                        scale(hit.n, -1.0)
                    } else {
                        hit.n
                    };
                    let k = 0.3 + 0.7 * dot(n, light).max(0.0);
                    for c in 0..3 {
                        let want = tints[level][c] * k;
                        assert!(
                            (px[c] as f64 - want).abs() < 1e-3,
                            "pixel ({x}, {y}), level {level}: channel {c} is {}, not {want}",
                            px[c]
                        );
                    }
                    seen[level] += 1;
                }
            }
        }
    }
    assert!(seen.iter().all(|&n| n > 20), "pixels per level: {seen:?}");
    let pixels = (w * h) as usize;
    assert!(
        close * 50 < pixels,
        "{close} of {pixels} pixels too close to call"
    );
    eprintln!("pixels per level {seen:?}, {close} of {pixels} too close to call");
}
