//! Photon mapping over a mesh, embedded from Rust (the paper's section 8.3;
//! `rtx_apps::photons`): photons from a point light, then a gather image.
//!
//! ```sh
//! cargo run --release -p rtx-apps --example photons -- ../shared/scenes/cornell_box/cornell_box.obj \
//!     --camera ../shared/scenes/cornell_box/camera.json --light 278,540,279 --power 2e6 \
//!     --photons 1000000 --radius 12 --size 256x256 -o photons.png
//! ```
//!
//! Options: `--camera FILE` (a `camera.json`), `--light X,Y,Z`, `--power P` (watts of the
//! light, white), `--photons N` (1,000,000), `--radius R` (the gather radius, in scene units),
//! `--size WxH` (256x256), `--backend jit|interp` (jit), `-o FILE` (PNG or EXR).

use rtx_apps::photons::{Params, PhotonMap};
use rtx_interp::Launch;
use std::time::Instant;

fn main() {
    if let Err(e) = run(std::env::args().skip(1).collect()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn floats<const N: usize>(name: &str, v: &str) -> Result<[f32; N], String> {
    let parts: Vec<f32> = v
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{name}: expected {N} numbers separated by commas, found `{v}`"))?;
    parts
        .try_into()
        .map_err(|_| format!("{name}: expected {N} numbers, found `{v}`"))
}

fn run(args: Vec<String>) -> Result<(), String> {
    let mut args = args.into_iter();
    let (mut mesh, mut camera, mut out) = (None, None, None);
    let (mut light, mut power, mut photons, mut radius) =
        ([0.0f32; 3], 1.0f32, 1_000_000u32, 0.05f32);
    let (mut size, mut backend) = ([256u32, 256], "jit".to_string());
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--camera" => camera = Some(value()?),
            "--light" => light = floats::<3>("--light", &value()?)?,
            "--power" => power = floats::<1>("--power", &value()?)?[0],
            "--radius" => radius = floats::<1>("--radius", &value()?)?[0],
            "--photons" => {
                let v = value()?;
                photons = v
                    .parse()
                    .map_err(|_| format!("--photons: not a count: {v}"))?
            }
            "--size" => {
                let v = value()?;
                let (w, h) = v
                    .split_once('x')
                    .ok_or(format!("--size: expected WxH, found {v}"))?;
                size = [w, h].map(|s| s.parse::<u32>().unwrap_or(0));
                if size.contains(&0) {
                    return Err(format!("--size: expected WxH, found {v}"));
                }
            }
            "--backend" => backend = value()?,
            "-o" => out = Some(value()?),
            _ if a.starts_with('-') => return Err(format!("unknown option {a}")),
            _ => mesh = Some(a),
        }
    }
    let usage = "usage: photons MESH.obj --camera camera.json --light X,Y,Z [--power P] [--photons N] [--radius R] [--size WxH] [--backend jit|interp] -o OUT.png";
    let (mesh, camera, out) = match (mesh, camera, out) {
        (Some(m), Some(c), Some(o)) => (m, c, o),
        _ => return Err(usage.into()),
    };
    if backend != "jit" && backend != "interp" {
        return Err(format!("--backend: jit or interp, not {backend}"));
    }
    let cam = rtx_scene::read_camera(std::path::Path::new(&camera))?;
    let tris = rtx_scene::mesh::load(std::path::Path::new(&mesh))?;
    let params = Params {
        photons,
        capacity: photons.saturating_mul(4),
        radius,
        light_pos: light,
        light_power: [power; 3],
        kd: [0.7; 3],
    };
    let mut map = PhotonMap::new(tris, params).map_err(|e| e.message)?;
    let cache = rtx_jit::Cache::new();
    let mut launch = |ctx: &mut rtx_host::Context, entry: usize, dims: &[u32]| {
        if backend == "jit" {
            rtx_jit::launch_with(ctx, entry, dims, &cache)
                .map(|_| ())
                .map_err(|e| rtx_host::HostError::new(format!("{e:?}")))
        } else {
            ctx.launch(entry, dims).map(|_| ())
        }
    };
    let t = Instant::now();
    let p = map.emit(&mut launch).map_err(|e| e.message)?;
    println!(
        "{photons} photons emitted, {} stored ({} dropped) in {:.3} s, {backend} (with the BVH build and compilation)",
        p.pos.len(),
        p.dropped,
        t.elapsed().as_secs_f64()
    );
    let t = Instant::now();
    let img = map.gather(&mut launch, &cam, size).map_err(|e| e.message)?;
    println!(
        "gathered {}x{} in {:.3} s",
        size[0],
        size[1],
        t.elapsed().as_secs_f64()
    );
    let rgba: Vec<f32> = img.iter().flat_map(|c| [c[0], c[1], c[2], 1.0]).collect();
    rtx_scene::image::write(
        std::path::Path::new(&out),
        size[0],
        size[1],
        &rgba,
        Default::default(),
    )?;
    println!("wrote {out}");
    Ok(())
}

/// `cargo test` runs the example at a small size (`[[example]] test = true`): the
/// icosphere under a light inside it, on both executors, to the same image; bad options
/// are refused.
#[cfg(test)]
mod tests {
    fn run_to(backend: &str, dir: &std::path::Path) -> Vec<u8> {
        let mesh = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/meshes/icosphere.obj"
        );
        let cam = dir.join("camera.json");
        std::fs::write(
            &cam,
            r#"{"eye": [0.0, -0.2, 1.4], "look_at": [0.0, -0.2, 3.0], "up": [0.0, 1.0, 0.0], "fov_y_deg": 90.0}"#,
        )
        .unwrap();
        let out = dir.join(format!("{backend}.png"));
        let args = [
            mesh,
            "--camera",
            cam.to_str().unwrap(),
            "--light",
            "0,-0.2,1.4",
            "--power",
            "10",
            "--photons",
            "2000",
            "--radius",
            "0.2",
            "--size",
            "12x8",
            "--backend",
            backend,
            "-o",
            out.to_str().unwrap(),
        ];
        super::run(args.iter().map(|s| s.to_string()).collect()).unwrap();
        std::fs::read(&out).unwrap()
    }

    #[test]
    fn the_example_runs_small_on_both_executors() {
        let dir = std::env::temp_dir().join(format!("rtx-photons-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let jit = run_to("jit", &dir);
        assert_eq!(jit, run_to("interp", &dir));
        let _ = std::fs::remove_dir_all(&dir);
        let e = super::run(vec!["m.obj".into(), "--size".into(), "0x4".into()]).unwrap_err();
        assert!(e.contains("--size"), "{e}");
        let e = super::run(vec!["m.obj".into()]).unwrap_err();
        assert!(e.contains("usage"), "{e}");
    }
}
