//! Textures, struct buffers, atomics and exceptions through the host, and deeper
//! transform hierarchies.

use rtx_host::*;
use rtx_interp::Launch;
use rtx_ir::{ScalarType, Type};

fn u(x: u32) -> Value {
    Value::S(Scalar::U32(x))
}

/// The buffer bound to `name` on the context.
fn bound_buffer(ctx: &Context, name: &str) -> BufferHandle {
    match ctx.get(Object::Context, name) {
        Some(Binding::Buffer(b)) => *b,
        other => panic!("`{name}` is bound to {other:?}, not a buffer"),
    }
}

fn context() -> Context {
    let module = rtx_reader::parse_and_verify(include_str!("resources.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    let rec = ctx.program("record").unwrap();
    ctx.add_entry(main, Some(rec)).unwrap();
    ctx
}

/// A 4x2 texture whose texel (x, y) holds (x, y, 10x + y, 1).
fn setup(
    ctx: &mut Context,
    coords: &[[f32; 2]],
    filter: Filter,
    wrap: Wrap,
    normalized: bool,
) -> BufferHandle {
    let f32x4 = Type::Vector(ScalarType::F32, 4);
    let texels = ctx.create_buffer(f32x4, &[4, 2]).unwrap();
    let mut data = Vec::new();
    for y in 0..2 {
        for x in 0..4 {
            data.extend([x as f32, y as f32, (10 * x + y) as f32, 1.0]);
        }
    }
    ctx.buffer(texels).write_f32s(&data).unwrap();
    let mut s = TextureSampler::new(texels);
    s.filter = filter;
    s.wrap = [wrap; 3];
    s.normalized = normalized;
    let tex = ctx.create_texture(s).unwrap();
    let n = coords.len() as u32;
    let c = ctx
        .create_buffer(Type::Vector(ScalarType::F32, 2), &[n])
        .unwrap();
    ctx.buffer(c).write_f32s(&coords.concat()).unwrap();
    let out = ctx.create_buffer(f32x4, &[n]).unwrap();
    let cells = ctx
        .create_buffer(ctx.module().parse_type("Cell").unwrap(), &[4, 2, 3])
        .unwrap();
    let counter = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[1])
        .unwrap();
    let codes = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[n])
        .unwrap();
    for (name, b) in [
        ("coords", c),
        ("samples", out),
        ("cells", cells),
        ("counter", counter),
        ("codes", codes),
    ] {
        ctx.set(Object::Context, name, b).unwrap();
    }
    ctx.set(Object::Context, "image", tex).unwrap();
    ctx.set(Object::Context, "mode", u(0)).unwrap();
    out
}

fn samples(
    ctx: &mut Context,
    coords: &[[f32; 2]],
    filter: Filter,
    wrap: Wrap,
    normalized: bool,
) -> Vec<[f32; 4]> {
    let out = setup(ctx, coords, filter, wrap, normalized);
    ctx.launch(0, &[coords.len() as u32]).unwrap();
    ctx.buffer(out)
        .to_f32s()
        .chunks(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect()
}

#[test]
fn nearest_sampling_with_each_wrap_mode() {
    let coords = [[0.5, 0.5], [1.25, 0.25], [-0.125, 0.25], [0.125, 1.75]];
    // Normalized coordinates: u * 4 texels, v * 2 texels.
    let mut ctx = context();
    let r = samples(&mut ctx, &coords, Filter::Nearest, Wrap::Repeat, true);
    assert_eq!(r[0][..2], [2.0, 1.0]);
    assert_eq!(r[1][..2], [1.0, 0.0], "u = 1.25 repeats to texel 1");
    assert_eq!(r[2][..2], [3.0, 0.0], "u = -0.125 repeats to texel 3");
    assert_eq!(r[3][..2], [0.0, 1.0]);
    let mut ctx = context();
    let r = samples(&mut ctx, &coords, Filter::Nearest, Wrap::Clamp, true);
    assert_eq!(r[1][..2], [3.0, 0.0]);
    assert_eq!(r[2][..2], [0.0, 0.0]);
    assert_eq!(r[3][..2], [0.0, 1.0]);
    let mut ctx = context();
    let r = samples(&mut ctx, &coords, Filter::Nearest, Wrap::Mirror, true);
    // Texel 5 mirrors to 2; texel -1 mirrors to 0; v texel 3 mirrors to 0.
    assert_eq!(r[1][..2], [2.0, 0.0]);
    assert_eq!(r[2][..2], [0.0, 0.0]);
    assert_eq!(r[3][..2], [0.0, 0.0]);
}

#[test]
fn bilinear_sampling_in_texel_coordinates() {
    // Texel centres at half-integers: (1.5, 0.5) is exactly texel (1, 0); (2.0, 1.0) is the
    // average of texels 1..2 x 0..1.
    let mut ctx = context();
    let r = samples(
        &mut ctx,
        &[[1.5, 0.5], [2.0, 1.0], [2.25, 0.5]],
        Filter::Linear,
        Wrap::Clamp,
        false,
    );
    assert_eq!(r[0], [1.0, 0.0, 10.0, 1.0]);
    assert_eq!(r[1], [1.5, 0.5, 15.5, 1.0]);
    assert_eq!(r[2], [1.75, 0.0, 17.5, 1.0]);
}

#[test]
fn struct_buffers_in_three_dimensions_and_atomics() {
    let mut ctx = context();
    setup(
        &mut ctx,
        &[[0.0, 0.0]; 4],
        Filter::Nearest,
        Wrap::Clamp,
        true,
    );
    let cells = bound_buffer(&ctx, "cells");
    let cell = |count: u32, w: f64| {
        Value::Struct(vec![
            Value::f32x3([1.0, 2.0, 3.0]),
            u(count),
            Value::S(Scalar::F64(w)),
        ])
    };
    for x in 0..4 {
        ctx.buffer_set(cells, [x, 1, 2], &cell(x, 3.0)).unwrap();
    }
    ctx.set(Object::Context, "mode", u(1)).unwrap();
    let stats = ctx.launch(0, &[4]).unwrap();
    assert_eq!(stats.exceptions, 0);
    for x in 0..4 {
        assert_eq!(ctx.buffer_get(cells, [x, 1, 2]).unwrap(), cell(x + 1, 1.5));
        // Untouched cells stay zero (f32x3 zero, count 0, weight 0).
        let zero = Value::Struct(vec![
            Value::f32x3([0.0; 3]),
            u(0),
            Value::S(Scalar::F64(0.0)),
        ]);
        assert_eq!(ctx.buffer_get(cells, [x, 0, 2]).unwrap(), zero);
    }
    let counter = bound_buffer(&ctx, "counter");
    assert_eq!(ctx.buffer_get(counter, [0, 0, 0]).unwrap(), u(4));
}

#[test]
fn out_of_range_reads_run_the_exception_program_with_the_index() {
    let mut ctx = context();
    setup(
        &mut ctx,
        &[[0.0, 0.0]; 3],
        Filter::Nearest,
        Wrap::Clamp,
        true,
    );
    ctx.set(Object::Context, "mode", u(2)).unwrap();
    let stats = ctx.launch(0, &[3]).unwrap();
    assert_eq!(stats.exceptions, 3);
    let codes = bound_buffer(&ctx, "codes");
    for i in 0..3 {
        assert_eq!(
            ctx.buffer_get(codes, [i, 0, 0]).unwrap(),
            Value::from_lanes(&[
                Scalar::U32(2),
                Scalar::U32(i + 100),
                Scalar::U32(0),
                Scalar::U32(0)
            ])
        );
    }
}

/// Group -> Transform -> Group -> Transform -> GeometryGroup: the transforms compose, and
/// changing the outer one moves the hit after a launch (the groups above are refitted).
#[test]
fn deeper_hierarchies_compose_transforms_and_refit_when_they_change() {
    let module =
        rtx_reader::parse_and_verify("struct P {\n    x: f32,\n}\n\nray_type r = 0, P\n").unwrap();
    let mut ctx = Context::new(module);
    let quad = TriangleMesh {
        vertices: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        material_indices: None,
        ..Default::default()
    };
    let g = ctx.create_triangles("quad", quad).unwrap();
    let i = ctx.create_instance("quad", g, vec![]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
    // Inner: scale by 2. Outer: translate by (10, 0, -4).
    let scale = Matrix::new([
        [2.0, 0.0, 0.0, 0.0],
        [0.0, 2.0, 0.0, 0.0],
        [0.0, 0.0, 2.0, 0.0],
    ])
    .unwrap();
    let inner = ctx.create_transform("inner", scale, Some(gg)).unwrap();
    let ia = ctx.create_acceleration(BuildQuality::Sah);
    let mid = ctx.create_group("mid", vec![inner], ia).unwrap();
    let outer = ctx
        .create_transform("outer", Matrix::translation([10.0, 0.0, -4.0]), Some(mid))
        .unwrap();
    let ta = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_group("top", vec![outer], ta).unwrap();
    ctx.build().unwrap();
    let ray = |x: f64, y: f64| Ray {
        origin: [x, y, 1.0],
        direction: [0.0, 0.0, -1.0],
        tmin: 0.0,
        tmax: f64::INFINITY,
        ray_type: 0,
        precision: ScalarType::F32,
    };
    // The quad covers [10, 12] x [0, 2] at z = -4.
    assert_eq!(
        ctx.query(top, &ray(11.9, 1.9), false).unwrap().map(|h| h.t),
        Some(5.0)
    );
    assert_eq!(ctx.query(top, &ray(12.1, 1.0), false).unwrap(), None);
    assert_eq!(ctx.query(top, &ray(0.5, 0.5), false).unwrap(), None);
    // Move the outer transform: after a build the hit follows it.
    ctx.set_matrix(outer, Matrix::translation([-10.0, 0.0, 0.0]))
        .unwrap();
    let report = ctx.build().unwrap();
    assert!(report.iter().all(|(_, s)| s.refit), "{report:?}");
    assert_eq!(
        ctx.query(top, &ray(-9.0, 1.0), false).unwrap().map(|h| h.t),
        Some(1.0)
    );
    assert_eq!(ctx.query(top, &ray(11.0, 1.0), false).unwrap(), None);
    // f64 rays through the same hierarchy.
    let mut r = ray(-9.0, 1.0);
    r.precision = ScalarType::F64;
    r.origin = [-9.0 + 1e-12, 1.0, 1.0];
    assert_eq!(ctx.query(top, &r, false).unwrap().map(|h| h.t), Some(1.0));
}

/// A miss program that traces again without end: at the recursion limit the exception
/// program runs with STACK_OVERFLOW, even at the largest limit, in a debug build.
#[test]
fn unbounded_recursion_reaches_the_exception_program_at_the_limit() {
    let src = "struct P {\n    depth: u32,\n}\n\nray_type r = 0, P\nvariable top: node\nbuffer out: u32x2, 1d, write\n\n\
raygen @rg {\n    reg %top: node\n    reg %p: P\nentry:\n    %top = ld.var.node top\n    %p = zero.P\n    trace.f32 %top, <0.0, 0.0, 0.0>, <0.0, 0.0, 1.0>, r, 0.0, inf, %p\n    ret\n}\n\n\
miss @again payload P {\n    reg %top: node\n    reg %p: P\n    reg %d: u32\nentry:\n    %d = ld.payload.u32 depth\n    %d = add.u32 %d, 1\n    %p = zero.P\n    %p = setfield.P %p, depth, %d\n    %top = ld.var.node top\n    trace.f32 %top, <0.0, 0.0, 0.0>, <0.0, 0.0, 1.0>, r, 0.0, inf, %p\n    ret\n}\n\n\
exception @ex {\n    reg %c: u32\n    reg %v: u32x2\nentry:\n    %c = sreg.u32 exception_code\n    %v = vec.u32x2 %c, 7\n    st.buf.u32x2 out, 0, %v\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    let ex = ctx.program("ex").unwrap();
    let again = ctx.program("again").unwrap();
    ctx.add_entry(rg, Some(ex)).unwrap();
    ctx.set_miss(0, Some(again)).unwrap();
    let a = ctx.create_acceleration(BuildQuality::None);
    let empty = ctx.create_geometry_group("empty", vec![], a).unwrap();
    ctx.set(Object::Context, "top", empty).unwrap();
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 2), &[1])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.config.interp.max_depth = MAX_DEPTH;
    let stats = ctx.launch(0, &[2]).unwrap();
    assert_eq!(stats.exceptions, 2);
    assert_eq!(stats.rays, 2 * MAX_DEPTH as u64);
    assert_eq!(
        ctx.buffer_get(out, [0, 0, 0]).unwrap(),
        Value::from_lanes(&[Scalar::U32(1), Scalar::U32(7)])
    );
    ctx.config.interp.max_depth = MAX_DEPTH + 1;
    assert!(ctx
        .launch(0, &[1])
        .unwrap_err()
        .message
        .contains("above the maximum"));
}

/// Vertex normals and texture coordinates are interpolated with the barycentrics; without
/// them, the geometric normal and (b1, b2) stand in.
#[test]
fn triangle_uvs_and_shading_normals_are_interpolated() {
    let run = |mesh: TriangleMesh| -> (Vec<f32>, Vec<f32>) {
        let module = rtx_reader::parse_and_verify(include_str!("uv.rtx")).unwrap();
        let mut ctx = Context::new(module);
        let rg = ctx.program("rg").unwrap();
        let ch = ctx.program("ch").unwrap();
        ctx.add_entry(rg, None).unwrap();
        let g = ctx.create_triangles("quad", mesh).unwrap();
        let m = ctx.create_material("m");
        ctx.set_closest_hit(m, 0, Some(ch)).unwrap();
        let i = ctx.create_instance("quad", g, vec![m]).unwrap();
        let a = ctx.create_acceleration(BuildQuality::Sah);
        let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
        ctx.set(Object::Context, "top", gg).unwrap();
        let uvs = ctx
            .create_buffer(Type::Vector(ScalarType::F32, 2), &[4])
            .unwrap();
        let ns = ctx
            .create_buffer(Type::Vector(ScalarType::F32, 3), &[4])
            .unwrap();
        ctx.set(Object::Context, "uvs", uvs).unwrap();
        ctx.set(Object::Context, "normals", ns).unwrap();
        ctx.launch(0, &[4]).unwrap();
        (ctx.buffer(uvs).to_f32s(), ctx.buffer(ns).to_f32s())
    };
    // A unit quad at z = 0 with uv = (x, y) * 2 and normals tilting along x.
    let mut quad = TriangleMesh {
        vertices: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        material_indices: None,
        normals: Some(vec![
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [0.0, 0.0, 1.0],
        ]),
        uvs: Some(vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]),
    };
    let (uv, n) = run(quad.clone());
    for k in 0..4 {
        let x = k as f32 * 0.25 + 0.125;
        assert!(
            (uv[2 * k] - 2.0 * x).abs() < 1e-6 && (uv[2 * k + 1] - 1.2).abs() < 1e-6,
            "{uv:?}"
        );
        // The normal (x, 0, 1) normalised.
        let len = (x * x + 1.0).sqrt();
        assert!(
            (n[3 * k] - x / len).abs() < 1e-6 && (n[3 * k + 2] - 1.0 / len).abs() < 1e-6,
            "{n:?}"
        );
    }
    quad.normals = None;
    quad.uvs = None;
    let (uv, n) = run(quad);
    for k in 0..4 {
        assert_eq!(
            &n[3 * k..3 * k + 3],
            &[0.0, 0.0, 1.0],
            "the geometric normal"
        );
        let (b1, b2) = (uv[2 * k], uv[2 * k + 1]);
        assert!((0.0..=1.0).contains(&b1) && (0.0..=1.0).contains(&b2) && b1 + b2 <= 1.0 + 1e-6);
    }
}
