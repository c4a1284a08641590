//! Photon mapping (`rtx_apps::photons`) against the analytic irradiance of a point light
//! over a plane: a light of power 4 pi (intensity 1) at height h gives E = h / (h^2 +
//! r^2)^(3/2) at distance r from its foot, so a gather disc of radius R at p should hold
//! N / (4 pi) times the integral of E over the disc, photons of power 4 pi / N each, give
//! or take Poisson noise. And the JIT and the interpreter make the same map and image.

use rtx_apps::photons::{Params, PhotonMap};
use rtx_host::TriangleMesh;
use rtx_interp::Launch;

const H: f64 = 1.0;
const R: f32 = 0.1;
const N: u32 = 100_000;

fn floor() -> TriangleMesh {
    let s = 20.0;
    TriangleMesh {
        vertices: vec![[-s, 0.0, -s], [s, 0.0, -s], [s, 0.0, s], [-s, 0.0, s]],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        ..TriangleMesh::default()
    }
}

fn map() -> PhotonMap {
    let four_pi = (4.0 * std::f64::consts::PI) as f32;
    PhotonMap::new(
        floor(),
        Params {
            photons: N,
            capacity: N,
            radius: R,
            light_pos: [0.0, H as f32, 0.0],
            light_power: [four_pi; 3],
            kd: [0.5; 3],
        },
    )
    .unwrap()
}

fn interp(
    ctx: &mut rtx_host::Context,
    entry: usize,
    dims: &[u32],
) -> Result<(), rtx_host::HostError> {
    ctx.launch(entry, dims).map(|_| ())
}

fn jit(ctx: &mut rtx_host::Context, entry: usize, dims: &[u32]) -> Result<(), rtx_host::HostError> {
    rtx_jit::launch(ctx, entry, dims)
        .map(|_| ())
        .map_err(|e| rtx_host::HostError::new(format!("{e:?}")))
}

/// The irradiance integrated over the disc of radius R about (x, 0, z), by a 40 x 40 grid
/// of the disc's bounding square.
fn disc_power(x: f64, z: f64) -> f64 {
    let (n, r) = (40, R as f64);
    let mut sum = 0.0;
    for i in 0..n {
        for j in 0..n {
            let u = -r + 2.0 * r * (i as f64 + 0.5) / n as f64;
            let v = -r + 2.0 * r * (j as f64 + 0.5) / n as f64;
            if u * u + v * v < r * r {
                let d2 = (x + u).powi(2) + (z + v).powi(2);
                sum += H / (H * H + d2).powf(1.5);
            }
        }
    }
    sum * (2.0 * r / n as f64).powi(2)
}

#[test]
fn the_gathered_photons_follow_the_point_lights_irradiance() {
    let camera = rtx_scene::Camera {
        eye: [0.0, 3.0, 0.0],
        look_at: [0.0, 0.0, 0.0],
        up: [0.0, 0.0, 1.0],
        fov_y_deg: 60.0,
    };
    let size = [24, 24];
    let mut a = map();
    let pa = a.emit(&mut jit).unwrap();
    let ia = a.gather(&mut jit, &camera, size).unwrap();
    let mut b = map();
    let pb = b.emit(&mut interp).unwrap();
    let ib = b.gather(&mut interp, &camera, size).unwrap();
    let bits = |v: &[[f32; 3]]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&pa.pos), bits(&pb.pos), "the JIT's photon map differs");
    assert_eq!(bits(&pa.power), bits(&pb.power));
    assert_eq!(bits(&ia), bits(&ib), "the JIT's gather differs");
    // About half the photons go down onto the floor; the others escape, as do the
    // photons that bounce off it.
    let stored = pa.pos.len();
    assert_eq!(pa.dropped, 0);
    assert!(
        stored > (N as usize * 45) / 100 && stored <= N as usize / 2 + 500,
        "{stored} photons stored"
    );
    assert!(
        pa.pos.iter().all(|p| p[1].abs() < 1e-5),
        "a photon off the floor"
    );

    // Each pixel's gathered photon count against its expectation.
    let (fwd, right, up) = camera.frame();
    let th = (camera.fov_y_deg.to_radians() / 2.0).tan();
    let power = 4.0 * std::f64::consts::PI / N as f64;
    let kd = 0.5;
    let (mut zsum, mut zmax, mut pixels) = (0.0f64, 0.0f64, 0);
    for y in 0..size[1] {
        for x in 0..size[0] {
            let dx = 2.0 * (x as f64 + 0.5) / size[0] as f64 - 1.0;
            let dy = 2.0 * (y as f64 + 0.5) / size[1] as f64 - 1.0;
            let d: Vec<f64> = (0..3)
                .map(|k| fwd[k] + right[k] * dx * th - up[k] * dy * th)
                .collect();
            // The floor y = 0 from the eye at height 3.
            let t = -camera.eye[1] / d[1];
            let (px, pz) = (camera.eye[0] + t * d[0], camera.eye[2] + t * d[2]);
            let expected = N as f64 / (4.0 * std::f64::consts::PI) * disc_power(px, pz);
            // L = Kd / pi * (n power) / (pi R^2), so n = L pi^2 R^2 / (Kd power).
            let l = ia[(y * size[0] + x) as usize][0] as f64;
            let r = R as f64;
            let n = l * std::f64::consts::PI.powi(2) * r * r / (kd * power);
            assert!(
                (n - n.round()).abs() < 1e-2 * n.max(1.0),
                "pixel ({x}, {y}): {n} photons"
            );
            let z = (n - expected) / expected.sqrt();
            zsum += z;
            zmax = zmax.max(z.abs());
            pixels += 1;
        }
    }
    let zmean = zsum / pixels as f64;
    eprintln!("{stored} photons stored; per-pixel z-scores: mean {zmean:.3}, largest {zmax:.2}");
    assert!(
        zmax < 5.0,
        "a pixel's count is {zmax} standard deviations off"
    );
    assert!(
        zmean.abs() < 0.5,
        "the counts are off by {zmean} standard deviations on average"
    );
}

#[test]
fn bad_parameters_are_refused() {
    let mut p = Params {
        photons: 0,
        capacity: 10,
        radius: 0.1,
        light_pos: [0.0; 3],
        light_power: [1.0; 3],
        kd: [0.5; 3],
    };
    let e = PhotonMap::new(floor(), p).err().unwrap();
    assert!(e.message.contains("needs photons"), "{}", e.message);
    p.photons = 10;
    p.radius = f32::NAN;
    assert!(PhotonMap::new(floor(), p).is_err());
}
