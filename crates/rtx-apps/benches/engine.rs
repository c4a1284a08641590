//! Criterion benchmarks (`cargo bench -p rtx-apps`), run by hand; CI only builds them.
//! Each group measures things side by side in one run, so compare within a group:
//! - `jit_compile`: compiling the Figure 4 programs (the JIT latency target).
//! - `ao_icosphere`: the Table 1 workload on a small mesh, hand-written Rust against the AO
//!   programs on the JIT (regrouping scheduler and recursive mode) and the interpreter.
//! - `figure4`: the Figure 4 scene (programmable geometry, shadow rays) on the JIT and the
//!   interpreter.

use criterion::{criterion_group, criterion_main, Criterion};
use rtx_interp::Launch;
use std::path::Path;

fn examples(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(p)
}

fn jit_compile(c: &mut Criterion) {
    let src = std::fs::read_to_string(examples("figure4_diffuse.rtx")).unwrap();
    let v = rtx_reader::parse_and_verify(&src).unwrap();
    let m = v.module();
    let kinds = [
        rtx_ir::ProgramKind::RayGen,
        rtx_ir::ProgramKind::Intersection,
        rtx_ir::ProgramKind::ClosestHit,
        rtx_ir::ProgramKind::AnyHit,
        rtx_ir::ProgramKind::Miss,
    ];
    let progs: Vec<rtx_ir::ProgId> = (0..m.programs.len())
        .filter(|&i| kinds.contains(&m.programs[i].kind))
        .map(rtx_ir::ProgId::new)
        .collect();
    let mut g = c.benchmark_group("jit_compile");
    g.sample_size(20);
    g.bench_function("figure4_programs", |b| {
        b.iter(|| {
            for &p in &progs {
                rtx_jit::compile_with(&v, p, true).unwrap();
            }
        })
    });
    g.finish();
}

fn ao_icosphere(c: &mut Criterion) {
    let mesh = rtx_scene::mesh::load(&examples("meshes/icosphere.obj")).unwrap();
    let cam = rtx_scene::Camera {
        eye: [0.3, 0.8, -3.0],
        look_at: [0.0, 0.0, 0.0],
        up: [0.0, 1.0, 0.0],
        fov_y_deg: 45.0,
    };
    let (w, h) = (160, 120);
    let mut s = rtx_apps::ao::scene(mesh, &cam, w, h, 4, rtx_host::BuildQuality::Sah).unwrap();
    let cache = rtx_jit::Cache::new();
    let mut g = c.benchmark_group("ao_icosphere");
    g.sample_size(20);
    g.bench_function("hand_written", |b| {
        b.iter(|| rtx_apps::ao::handwritten(&s).unwrap())
    });
    for (name, schedule) in [
        ("jit_regroup", rtx_jit::Schedule::Regroup { tile: 64 }),
        ("jit_recursive", rtx_jit::Schedule::Recursive),
    ] {
        let opts = rtx_jit::LaunchOptions { schedule };
        g.bench_function(name, |b| {
            b.iter(|| rtx_jit::launch_opts(&mut s.ctx, 0, &[w, h], &cache, &opts).unwrap())
        });
    }
    g.bench_function("interpreter", |b| {
        b.iter(|| s.ctx.launch(0, &[w, h]).unwrap())
    });
    g.finish();
}

fn figure4(c: &mut Criterion) {
    let mut scene = rtx_scene::load(&examples("figure4.toml")).unwrap();
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let size = Some([160, 120]);
    let mut g = c.benchmark_group("figure4");
    g.sample_size(20);
    g.bench_function("jit", |b| {
        b.iter(|| {
            scene
                .render(&rtx_scene::RenderOptions {
                    size,
                    executor: Some(&jit),
                    ..Default::default()
                })
                .unwrap()
        })
    });
    g.bench_function("interpreter", |b| {
        b.iter(|| {
            scene
                .render(&rtx_scene::RenderOptions {
                    size,
                    ..Default::default()
                })
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, jit_compile, ao_icosphere, figure4);
criterion_main!(benches);
