//! BVH traversal against brute force on real scenes from ../shared/scenes: closest hits
//! must be identical (same t; the same triangle unless two tie at that t).
//!
//! `RTXC_BRUTE_RAYS` sets the rays per scene (by default 4000, 1000 for conference, to
//! keep CI short; run with 100000 locally in release for the full check). Skips with a
//! message when ../shared is absent.

mod shared;

use rayon::prelude::*;
use rtx_host::*;
use rtx_ir::ScalarType;
use std::path::PathBuf;

fn shared_scenes() -> Option<PathBuf> {
    shared::scene_dir("")
}

fn rays_per_scene(default: usize) -> usize {
    std::env::var("RTXC_BRUTE_RAYS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// Rays from random points in the scene's box in random directions, rays from the camera
/// through random points of its view (so that many of them hit), and groups of eight from
/// the camera through a small patch around a random point (coherent packets).
fn random_rays(mesh: &TriangleMesh, eye: [f32; 3], n: usize, seed: u64) -> Vec<Ray> {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for v in &mesh.vertices {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    let mut s = seed;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let ray = |o: [f32; 3], d: [f32; 3]| Ray {
        origin: o.map(|x| x as f64),
        direction: d.map(|x| x as f64),
        tmin: 0.0,
        tmax: f32::INFINITY as f64,
        ray_type: 0,
        precision: ScalarType::F32,
    };
    let mut rays = Vec::with_capacity(n);
    while rays.len() < n {
        let p = [0, 1, 2].map(|k| lo[k] + rnd() * (hi[k] - lo[k]));
        match rays.len() / 8 % 3 {
            0 => {
                let d = loop {
                    let d = [rnd() * 2.0 - 1.0, rnd() * 2.0 - 1.0, rnd() * 2.0 - 1.0];
                    let l = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    if l > 0.01 && l <= 1.0 {
                        break d;
                    }
                };
                rays.push(ray(p, d));
            }
            1 => rays.push(ray(eye, [p[0] - eye[0], p[1] - eye[1], p[2] - eye[2]])),
            _ => {
                // A patch about a thousandth of the box across, around p.
                let w = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f32::max) * 1e-3;
                for j in 0..8 {
                    let q = [p[0] + w * (j % 4) as f32, p[1] + w * (j / 4) as f32, p[2]];
                    rays.push(ray(eye, [q[0] - eye[0], q[1] - eye[1], q[2] - eye[2]]));
                }
            }
        }
    }
    rays.truncate(n);
    rays
}

fn check_scene(name: &str, quality: BuildQuality, default_rays: usize) {
    let Some(dir) = shared_scenes() else { return };
    let obj = dir.join(name).join(format!("{name}.obj"));
    let mesh = rtx_scene::mesh::load(&obj).unwrap();
    let cam: serde_json_camera::Camera =
        serde_json_camera::read(&dir.join(name).join("camera.json"));
    let src = "struct P {\n    x: f32,\n}\n\nray_type r = 0, P\n";
    let module = rtx_reader::parse_and_verify(src).unwrap();
    let mut ctx = Context::new(module);
    let g = ctx.create_triangles(name, mesh.clone()).unwrap();
    let i = ctx.create_instance(name, g, vec![]).unwrap();
    let a = ctx.create_acceleration(quality);
    let gg = ctx.create_geometry_group(name, vec![i], a).unwrap();
    ctx.build().unwrap();
    let rays = random_rays(
        &mesh,
        cam.eye,
        rays_per_scene(default_rays),
        0x9E3779B97F4A7C15,
    );
    let brute: Vec<Option<(f64, u32)>> = rays
        .par_iter()
        .map(|r| triangle::brute_force_closest(&mesh, r))
        .collect();
    // Every traversal kernel this CPU has, in packets and single rays, against the same
    // brute-force answers.
    for kernel in rtx_host::Kernel::available() {
        for packets in [true, false] {
            ctx.set_kernel(Some(kernel)).unwrap();
            ctx.config.packets = packets;
            check_kernel(
                &ctx,
                gg,
                &rays,
                &brute,
                &format!("{name} {} packets={packets}", kernel.name()),
            );
        }
    }
    // f64 rays, in f64 packets and one at a time, against the f64 brute force.
    let rays64: Vec<Ray> = rays
        .iter()
        .map(|r| Ray {
            precision: ScalarType::F64,
            ..*r
        })
        .collect();
    let brute64: Vec<Option<(f64, u32)>> = rays64
        .par_iter()
        .map(|r| triangle::brute_force_closest(&mesh, r))
        .collect();
    ctx.set_kernel(None).unwrap();
    for packets in [true, false] {
        ctx.config.packets = packets;
        check_kernel(
            &ctx,
            gg,
            &rays64,
            &brute64,
            &format!("{name} f64 packets={packets}"),
        );
    }
}

fn check_kernel(
    ctx: &Context,
    gg: rtx_host::NodeHandle,
    rays: &[Ray],
    brute: &[Option<(f64, u32)>],
    name: &str,
) {
    let got = ctx.query_batch(gg, rays, false).unwrap();
    let mut hits = 0;
    for (k, (g, b)) in got.iter().zip(brute).enumerate() {
        // The same distance and triangle (ties at equal t go to the lowest index).
        assert_eq!(
            g.map(|h| (h.t, h.primitive)),
            *b,
            "{name} ray {k}: {:?}",
            rays[k]
        );
        hits += g.is_some() as usize;
    }
    // Any-hit queries agree on whether something is hit.
    let any = ctx.query_batch(gg, rays, true).unwrap();
    for (k, (a, b)) in any.iter().zip(brute).enumerate() {
        assert_eq!(a.is_some(), b.is_some(), "{name} any-hit ray {k}");
    }
    eprintln!(
        "{name}: {} rays, {hits} hits, all identical to brute force",
        rays.len()
    );
    assert!(
        hits > rays.len() / 4,
        "{name}: too few hits ({hits}) to mean anything"
    );
}

#[test]
fn sibenik_closest_hits_match_brute_force() {
    check_scene("sibenik", BuildQuality::Sah, 4000);
}

#[test]
fn bunny_closest_hits_match_brute_force() {
    check_scene("bunny", BuildQuality::Fast, 4000);
}

#[test]
fn conference_closest_hits_match_brute_force_with_spatial_splits() {
    // 331k triangles, many of them degenerate: fewer rays by default, the same exactness.
    check_scene("conference", BuildQuality::SahSplits, 1000);
}

mod serde_json_camera {
    use std::path::Path;
    pub struct Camera {
        pub eye: [f32; 3],
    }
    /// Reads only the eye position (the scene crate parses the whole file).
    pub fn read(p: &Path) -> Camera {
        let s = std::fs::read_to_string(p).unwrap();
        let i = s.find("\"eye\"").unwrap();
        let a = &s[s[i..].find('[').unwrap() + i + 1..];
        let a = &a[..a.find(']').unwrap()];
        let v: Vec<f32> = a.split(',').map(|x| x.trim().parse().unwrap()).collect();
        Camera {
            eye: [v[0], v[1], v[2]],
        }
    }
}
