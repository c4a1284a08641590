//! Helpers the JIT's differential tests share: the launch on the interpreter against every
//! JIT schedule, and scenes several tests use.
#![allow(dead_code)]

use rtx_host::*;
use rtx_interp::Launch;
use rtx_ir::{ScalarType, Type};

pub fn f4() -> Type {
    Type::Vector(ScalarType::F32, 4)
}

/// Runs the launch on the interpreter, then on the JIT with each schedule (recursive, lane
/// groups, regrouping over tiles of 16 and 64), each from the same initial buffers, and
/// compares every buffer's bytes.
pub fn compare(ctx: &mut Context, bufs: &[BufferHandle], dims: &[u32]) {
    let init: Vec<Vec<u8>> = bufs.iter().map(|b| ctx.buffer(*b).map().clone()).collect();
    let reset = |ctx: &mut Context| {
        for (b, i) in bufs.iter().zip(&init) {
            ctx.buffer(*b).map_mut().copy_from_slice(i);
        }
    };
    let interp = ctx.launch(0, dims).unwrap_or_else(|e| panic!("{e}"));
    let want: Vec<Vec<u8>> = bufs.iter().map(|b| ctx.buffer(*b).map().clone()).collect();
    // Each schedule, and lane groups with packets off (one ray at a time).
    for (schedule, packets) in [
        (rtx_jit::Schedule::Recursive, true),
        (rtx_jit::Schedule::LaneGroups, true),
        (rtx_jit::Schedule::LaneGroups, false),
        (rtx_jit::Schedule::Regroup { tile: 16 }, true),
        (rtx_jit::Schedule::Regroup { tile: 64 }, true),
    ] {
        reset(ctx);
        ctx.config.packets = packets;
        let (jit, report) = rtx_jit::launch_opts(
            ctx,
            0,
            dims,
            &rtx_jit::Cache::new(),
            &rtx_jit::LaunchOptions { schedule },
        )
        .unwrap_or_else(|e| panic!("{schedule:?} packets={packets}: {e}"));
        assert_eq!(
            interp.exceptions, jit.exceptions,
            "{schedule:?} packets={packets}"
        );
        assert_eq!(interp.rays, jit.rays, "{schedule:?} packets={packets}");
        for (k, (b, w)) in bufs.iter().zip(&want).enumerate() {
            let got = ctx.buffer(*b).map().clone();
            assert!(
                got == *w,
                "{schedule:?} packets={packets}: buffer {k} differs:\ninterp {:?}\njit    {:?}",
                words(w),
                words(&got)
            );
        }
        eprintln!(
            "{dims:?} {schedule:?} packets={packets}: identical, compiled in {:.2} ms, {:?}",
            report.compile.as_secs_f64() * 1e3,
            report.sched
        );
    }
    ctx.config.packets = true;
}

pub fn words(b: &[u8]) -> Vec<u32> {
    b.chunks(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Two quads: a floor at z = 0 over x in [0, 2] and a roof at z = 2 over x in [1, 3].
pub fn nested_context() -> (Context, Vec<BufferHandle>) {
    let module = rtx_reader::parse_and_verify(include_str!("../nested.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    let ex = ctx.program("ex").unwrap();
    ctx.add_entry(rg, Some(ex)).unwrap();
    let shade = ctx.program("shade").unwrap();
    ctx.set_miss(0, Some(ctx.program("sky").unwrap())).unwrap();
    ctx.set_miss(1, Some(ctx.program("sky").unwrap())).unwrap();
    ctx.set_miss(2, Some(ctx.program("forever").unwrap()))
        .unwrap();
    let quad = |x0: f32, x1: f32, z: f32| TriangleMesh {
        vertices: vec![[x0, 0.0, z], [x1, 0.0, z], [x1, 1.0, z], [x0, 1.0, z]],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    };
    let mat = ctx.create_material("m");
    for rt in 0..2 {
        ctx.set_closest_hit(mat, rt, Some(shade)).unwrap();
    }
    ctx.set(Object::Material(mat), "base", Value::f32x3([0.5, 0.5, 0.5]))
        .unwrap();
    let floor = ctx.create_triangles("floor", quad(0.0, 2.0, 0.0)).unwrap();
    let roof = ctx.create_triangles("roof", quad(1.0, 3.0, 2.0)).unwrap();
    let fi = ctx.create_instance("floor", floor, vec![mat]).unwrap();
    let ri = ctx.create_instance("roof", roof, vec![mat]).unwrap();
    // The roof overrides the material's base colour.
    ctx.set(Object::Instance(ri), "base", Value::f32x3([0.0, 1.0, 0.0]))
        .unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![fi, ri], a).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    ctx.set(Object::Context, "mode", Value::S(Scalar::U32(0)))
        .unwrap();
    let out = ctx.create_buffer(f4(), &[9]).unwrap();
    let codes = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[9])
        .unwrap();
    let twice = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[9])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    ctx.set(Object::Context, "twice", twice).unwrap();
    (ctx, vec![out, codes, twice])
}

/// The scene of `packet_reads.rtx`: two quads side by side in z = 0, split at x = 1 (four
/// triangles), one material with the closest hit program, the miss program, and the output
/// buffer of 48 f32x4 (two per launch index of a launch of 24).
pub fn packet_reads_scene() -> (Context, BufferHandle, BufferHandle) {
    let module = rtx_reader::parse_and_verify(include_str!("../packet_reads.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
    let rg = p(&ctx, "rg");
    ctx.add_entry(rg, None).unwrap();
    ctx.set_miss(0, Some(p(&ctx, "sky"))).unwrap();
    let m = ctx.create_material("m");
    ctx.set_closest_hit(m, 0, Some(p(&ctx, "hit"))).unwrap();
    let quads = TriangleMesh {
        vertices: vec![
            [-1.0, -1.0, 0.0],
            [1.0, -1.0, 0.0],
            [1.0, 2.0, 0.0],
            [-1.0, 2.0, 0.0],
            [10.0, -1.0, 0.0],
            [10.0, 2.0, 0.0],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]],
        // Vertex normals and uvs that differ per vertex: the interpolated ones differ
        // from the face normal and the barycentrics.
        normals: Some(vec![
            [0.0, 0.0, 1.0],
            [0.5, 0.0, 1.0],
            [0.0, 0.25, 1.0],
            [-0.5, 0.5, 0.75],
            [1.0, 1.0, 1.0],
            [0.0, -1.0, 2.0],
        ]),
        uvs: Some(vec![
            [0.0, 0.0],
            [1.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0],
            [3.0, 0.5],
            [0.25, 7.0],
        ]),
        ..Default::default()
    };
    let g = ctx.create_triangles("quads", quads).unwrap();
    let i = ctx.create_instance("quads", g, vec![m]).unwrap();
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_geometry_group("top", vec![i], acc).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    let out = ctx.create_buffer(f4(), &[48]).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    let attrs = ctx.create_buffer(f4(), &[72]).unwrap();
    ctx.set(Object::Context, "attrs", attrs).unwrap();
    (ctx, out, attrs)
}
