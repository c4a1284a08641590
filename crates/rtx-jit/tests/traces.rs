//! The JIT against the interpreter on launches that trace rays: nested traces and the
//! recursion limit, any hit and intersection programs (f32 and f64 rays), ray extents under
//! transforms, occlusion tests and `xform` without a transform. The other differential
//! tests are in `differential.rs` and `program_kinds.rs`.

use rtx_host::*;
use rtx_interp::Launch;
use rtx_ir::{ScalarType, Type};

mod common;
use common::*;

#[test]
fn nested_traces_match_the_interpreter() {
    let (mut ctx, bufs) = nested_context();
    compare(&mut ctx, &bufs, &[9]);
    // Lanes over x in [1, 2) see the roof above the floor: their up ray hit.
    let v = ctx.buffer_get(bufs[0], [3, 0, 0]).unwrap();
    assert_eq!(v.lanes()[0], Scalar::F32(0.75));
}

#[test]
fn endless_recursion_stops_with_stack_overflow_like_the_interpreter() {
    let (mut ctx, bufs) = nested_context();
    ctx.set(Object::Context, "mode", Value::S(Scalar::U32(1)))
        .unwrap();
    ctx.config.interp.max_depth = 12;
    compare(&mut ctx, &bufs, &[9]);
    assert_eq!(
        ctx.buffer_get(bufs[1], [4, 0, 0]).unwrap(),
        Value::S(Scalar::U32(1))
    );
}

/// Any hit programs: the roof lets `up` rays through (counting them in the payload) in one
/// run, and stops them at the first candidate in the other.
#[test]
fn any_hit_programs_ignore_and_terminate_like_the_interpreter() {
    for program in ["pass", "stop"] {
        let (mut ctx, bufs) = nested_context();
        let ah = ctx.program(program).unwrap();
        let shade = ctx.program("shade").unwrap();
        let m = ctx.create_material(program);
        for rt in 0..2 {
            ctx.set_closest_hit(m, rt, Some(shade)).unwrap();
        }
        ctx.set_any_hit(m, 1, Some(ah)).unwrap();
        ctx.set(Object::Material(m), "base", Value::f32x3([0.5, 0.5, 0.5]))
            .unwrap();
        // Rebuild the scene with the roof using this material.
        let roof = ctx
            .create_triangles(
                "roof2",
                TriangleMesh {
                    vertices: vec![
                        [1.0, 0.0, 2.0],
                        [3.0, 0.0, 2.0],
                        [3.0, 1.0, 2.0],
                        [1.0, 1.0, 2.0],
                    ],
                    indices: vec![[0, 1, 2], [0, 2, 3]],
                    ..Default::default()
                },
            )
            .unwrap();
        let floor = ctx
            .create_triangles(
                "floor2",
                TriangleMesh {
                    vertices: vec![
                        [0.0, 0.0, 0.0],
                        [2.0, 0.0, 0.0],
                        [2.0, 1.0, 0.0],
                        [0.0, 1.0, 0.0],
                    ],
                    indices: vec![[0, 1, 2], [0, 2, 3]],
                    ..Default::default()
                },
            )
            .unwrap();
        let fm = ctx.create_material("floor");
        ctx.set_closest_hit(fm, 0, Some(shade)).unwrap();
        ctx.set(
            Object::Material(fm),
            "base",
            Value::f32x3([0.25, 0.25, 0.25]),
        )
        .unwrap();
        let fi = ctx.create_instance("floor2", floor, vec![fm]).unwrap();
        let ri = ctx.create_instance("roof2", roof, vec![m]).unwrap();
        let a = ctx.create_acceleration(BuildQuality::Sah);
        let gg = ctx.create_geometry_group("gg2", vec![fi, ri], a).unwrap();
        ctx.set(Object::Context, "top", gg).unwrap();
        compare(&mut ctx, &bufs, &[9]);
        // Lane 3 (x = 1.5) hits the floor under the roof; its up ray meets the roof.
        let v = ctx.buffer_get(bufs[0], [3, 0, 0]).unwrap();
        match program {
            // Ignored (+10), then the sky (+1 for ray type 1), then the floor's hit (+1);
            // the raygen adds what it kept across the trace: 100 for an odd lane, x = 1.5.
            "pass" => assert_eq!(v.lanes()[3], Scalar::F32(113.5)),
            // Stopped at the roof, whose closest hit then writes (0.25, 0, 0), plus the
            // floor's base (0.25).
            _ => assert_eq!(v.lanes()[0], Scalar::F32(0.5)),
        }
    }
}

/// Programmable spheres and a triangle in one GeometryGroup under a transform: the
/// intersection protocol (two reports per candidate, any hit ignoring one), attributes from
/// intersection programs, `xform` under a transform, and exceptions raised inside
/// intersection programs (a material slot the instance lacks, an out-of-range load), with
/// the lanes of a group in lockstep.
#[test]
fn intersection_programs_match_the_interpreter() {
    spheres_match_the_interpreter(include_str!("spheres.rtx"), false);
}

/// The same scene with f64 rays and f64 programs (`spheres64.rtx`).
#[test]
fn f64_rays_and_programs_match_the_interpreter() {
    spheres_match_the_interpreter(include_str!("spheres64.rtx"), true);
}

/// The scene of `spheres.rtx` (or its f64 twin, `wide`) on both executors: the answers and
/// the exception codes, each checked against its expected value too.
fn spheres_match_the_interpreter(src: &str, wide: bool) {
    let module = rtx_reader::parse_and_verify(src).unwrap();
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
    let (rg, ex) = (p(&ctx, "rg"), p(&ctx, "ex"));
    ctx.add_entry(rg, Some(ex)).unwrap();
    ctx.set_miss(0, Some(p(&ctx, "sky"))).unwrap();
    let (sphere, bounds) = (p(&ctx, "sphere"), p(&ctx, "sphere_bounds"));
    let geo = ctx.create_geometry("spheres", 4, bounds, sphere).unwrap();
    let m = ctx.create_material("sphere");
    ctx.set_closest_hit(m, 0, Some(p(&ctx, "shade"))).unwrap();
    ctx.set_any_hit(m, 0, Some(p(&ctx, "count"))).unwrap();
    let flat = ctx.create_material("flat");
    ctx.set_closest_hit(flat, 0, Some(p(&ctx, "flat"))).unwrap();
    // The wall's triangle takes material slot 1; slot 0 runs no program.
    let bare = ctx.create_material("bare");
    let wall = ctx
        .create_triangles(
            "wall",
            TriangleMesh {
                vertices: vec![[-3.0, -3.0, -2.0], [3.0, -3.0, -2.5], [0.0, 3.0, -2.0]],
                indices: vec![[0, 1, 2]],
                material_indices: Some(vec![1]),
                ..Default::default()
            },
        )
        .unwrap();
    let si = ctx.create_instance("spheres", geo, vec![m]).unwrap();
    let wi = ctx.create_instance("wall", wall, vec![bare, flat]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![si, wi], a).unwrap();
    let xf = ctx
        .create_transform(
            "stretch",
            Matrix::new([
                [1.0, 0.0, 0.0, 0.25],
                [0.0, 1.5, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ])
            .unwrap(),
            Some(gg),
        )
        .unwrap();
    ctx.set(Object::Context, "top", xf).unwrap();
    let centers = ctx.create_buffer(f4(), &[3]).unwrap();
    for (k, c) in [
        [-1.8, 0.0, 0.0, 0.4],
        [-0.9, 0.0, 0.0, 0.3],
        [0.0, 0.0, -0.5, 0.3],
    ]
    .iter()
    .enumerate()
    {
        ctx.buffer_set(
            centers,
            [k as u32, 0, 0],
            &Value::from_lanes(&c.map(Scalar::F32)),
        )
        .unwrap();
    }
    ctx.set(Object::Context, "centers", centers).unwrap();
    let out_ty = Type::Vector(
        if wide {
            ScalarType::F64
        } else {
            ScalarType::F32
        },
        4,
    );
    let out = ctx.create_buffer(out_ty, &[16]).unwrap();
    let mut bufs = vec![out];
    if wide {
        let reports = ctx
            .create_buffer(Type::Scalar(ScalarType::U64), &[1])
            .unwrap();
        ctx.set(Object::Context, "reports", reports).unwrap();
        ctx.set(Object::Context, "lift", Value::S(Scalar::F64(0.1)))
            .unwrap();
        bufs.push(reports);
    }
    let codes = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[16])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    bufs.push(codes);
    compare(&mut ctx, &bufs, &[16]);
    // Lane i starts at object-space x = 0.25 i - 2.25 (the transform adds 0.25).
    let code = |i: u32| ctx.buffer_get(codes, [i, 0, 0]).unwrap();
    let out_of = |i: u32| ctx.buffer_get(out, [i, 0, 0]).unwrap().lanes().to_vec();
    let want_codes: Vec<u32> = (0..16)
        .map(|i| match i {
            8..=10 => 4,  // sphere 2 reports slot 1: MATERIAL_INDEX_OUT_OF_RANGE
            11..=14 => 2, // primitive 3 has no center: BUFFER_INDEX_OUT_OF_RANGE
            _ => 0,
        })
        .collect();
    let got_codes: Vec<u32> = (0..16).map(|i| code(i).as_u32()).collect();
    assert_eq!(got_codes, want_codes);
    // The f64 twin adds 3 x (0.25 i - 2) + 0.1 (its callable) to the report count.
    let reports: Vec<f32> = (0..16)
        .map(|i| match out_of(i)[3] {
            Scalar::F32(x) => x,
            Scalar::F64(x) => (x - (3.0 * (0.25 * i as f64 - 2.0) + 0.1)).round() as f32,
            _ => unreachable!(),
        })
        .collect();
    // Sphere 0: the near root is accepted and the far one lies beyond tmax (one report).
    // Sphere 1: the near root is ignored, the far root accepted (two reports, which = 1).
    assert_eq!(&reports[1..4], &[1.0, 1.0, 1.0]);
    assert_eq!(&reports[5..7], &[102.0, 102.0]);
    // Lane 4 passes between spheres 0 and 1 and hits the wall; lane 15 misses everything.
    assert_eq!(reports[4], 0.0);
    if wide {
        assert_ne!(out_of(4)[0], Scalar::F64(0.1));
        assert_eq!(out_of(15)[..3], [0.1, 0.2, 0.3].map(Scalar::F64));
        // f64 rays take the walk, whose boxes are culled in f64 (lockstep's box walks are
        // f32): one lane per call.
        let (_, report) = rtx_jit::launch(&mut ctx, 0, &[16]).unwrap();
        let calls = report.sched.traversal_calls;
        assert!(calls > 16, "{calls} program calls: f64 rays in lockstep");
    } else {
        assert_ne!(out_of(4)[0], Scalar::F32(0.1));
        assert_eq!(out_of(15)[..3], [0.1f32, 0.2, 0.3].map(Scalar::F32));
        // The spheres and the wall share a GeometryGroup under the Transform: f32 lanes
        // decide its candidates of both kinds in lockstep (f64 rays go one by one).
        let (_, report) = rtx_jit::launch(&mut ctx, 0, &[16]).unwrap();
        let calls = report.sched.traversal_calls;
        assert!(
            calls <= 8,
            "{calls} program calls: one lane per call would need 22"
        );
    }
}

/// Semantic values and transforms in a closest hit program under a Transform node, on both
/// executors, against the matrix (planted in review and not caught before: `ray_tmax`
/// reading tmin, `point_to_world` applying the inverse).
#[test]
fn ray_extents_and_transforms_match_the_matrix() {
    let module = rtx_reader::parse_and_verify(include_str!("semantics.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let seen = ctx.program("seen").unwrap();
    let quad = TriangleMesh {
        vertices: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    };
    let g = ctx.create_triangles("quad", quad).unwrap();
    let m = ctx.create_material("m");
    ctx.set_closest_hit(m, 0, Some(seen)).unwrap();
    let i = ctx.create_instance("quad", g, vec![m]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
    // x scaled by 2, then moved 5 along z: the quad covers [0, 2] x [0, 1] at z = 5.
    let matrix = Matrix::new([
        [2.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 5.0],
    ])
    .unwrap();
    let xf = ctx.create_transform("xf", matrix, Some(gg)).unwrap();
    let ta = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_group("top", vec![xf], ta).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    let n = 6u32;
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::F32, 3), &[n, 5])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[out], &[n]);
    let v = ctx.buffer(out).to_f32s();
    let row = |i: u32, k: u32| &v[((k * n + i) * 3) as usize..][..3];
    for i in 0..n {
        // Rays at x = 0.3 + 0.25 i, from z = -1 along +z: x < 2 hits the quad at t = 6.
        let [tmin, tmax, t] = [row(i, 0)[0], row(i, 0)[1], row(i, 0)[2]];
        assert_eq!(tmin, 0.25, "ray_tmin ({i})");
        assert!((t - 6.0).abs() < 1e-5, "hit_t {t} ({i})");
        assert_eq!(tmax, t, "ray_tmax is the closest hit so far ({i})");
        // p = M (1, 2, 3); v = L (1, 2, 3); n = L^-T (1, 2, 3); q = M^-1 (1, 2, 3).
        assert_eq!(row(i, 1), [2.0, 2.0, 8.0], "point_to_world");
        assert_eq!(row(i, 2), [2.0, 2.0, 3.0], "vector_to_world");
        assert_eq!(row(i, 3), [0.5, 2.0, 3.0], "normal_to_world");
        assert_eq!(row(i, 4), [0.5, 2.0, -2.0], "point_to_object");
    }
}

const OCCLUSION: &str = "struct S {\n    seen: f32,\n    n: u32,\n}\n\
ray_type shadow = 0, S\nvariable top: node\nbuffer out: f32x2, 1d, write\n\
raygen @rg {\n    reg %i: u32\n    reg %x: f32\n    reg %o: f32x3\n    reg %top: node\n    reg %p: S\n    reg %s: f32\n    reg %n: u32\n    reg %v: f32x2\nentry:\n\
    %i = sreg.u32 launch_index\n    %x = cvt.f32.u32 %i\n    %x = mul.f32 %x, 0.25\n    %o = vec.f32x3 %x, 0.5, 5.0\n    %top = ld.var.node top\n\
    %p = zero.S\n    trace.f32 %top, %o, <0.0, 0.0, -1.0>, shadow, 0.0, inf, %p\n    %s = getfield.S %p, seen\n    %n = getfield.S %p, n\n\
    %x = cvt.f32.u32 %n\n    %v = vec.f32x2 %s, %x\n    st.buf.f32x2 out, %i, %v\n    ret\n}\n\
any_hit @stop1 payload S {\nentry:\n    st.payload.f32 seen, 1.0\n    st.payload.u32 n, 3\n    terminate_ray\n}\n\
any_hit @stop2 payload S {\nentry:\n    st.payload.f32 seen, 2.0\n    terminate_ray\n}\n\
closest_hit @count payload S {\n    reg %n: u32\n    reg %w: f32x3\n    reg %z: f32\nentry:\n    %n = ld.payload.u32 n\n    %n = add.u32 %n, 1\n    st.payload.u32 n, %n\n\
    %w = xform.f32x3 point_to_world, <0.0, 0.0, 0.0>\n    %z = extract.f32x3 %w, 2\n    st.payload.f32 seen, %z\n    ret\n}\n\
miss @sky payload S {\nentry:\n    st.payload.u32 n, 7\n    ret\n}\n\
intersection @slab {\n    reg %ok: pred\nentry:\n    %ok = potential_intersection.f32 3.5\n    cbr %ok, hit, none\nhit:\n    %ok = report_intersection 0\n    ret\nnone:\n    ret\n}\n\
bounds @slab_box {\nentry:\n    report_bounds.f32 <1.0, 0.0, 0.5>, <3.0, 1.0, 1.5>\n    ret\n}\n";

/// Shadow rays whose any hit programs only store constants and terminate: when every
/// material has the same such program and no closest hit program, the JIT answers them
/// with the host's any-hit query; when one material stores other constants, has a closest
/// hit program or no any hit program, when the geometry is programmable or a material slot
/// is missing, it must not. Each case against the interpreter.
#[test]
fn occlusion_tests_match_the_interpreter_in_every_case() {
    for case in [
        "same",
        "other_constant",
        "closest_hit",
        "no_any_hit",
        "programmable",
        "missing_material",
    ] {
        let module = rtx_reader::parse_and_verify(OCCLUSION).unwrap();
        let mut ctx = Context::new(module);
        let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
        let rg = p(&ctx, "rg");
        ctx.add_entry(rg, None).unwrap();
        // Without a miss program an occlusion test returns right after traversal.
        if case != "missing_material" {
            ctx.set_miss(0, Some(p(&ctx, "sky"))).unwrap();
        }
        let quad = |x0: f32, x1: f32, z: f32| TriangleMesh {
            vertices: vec![[x0, 0.0, z], [x1, 0.0, z], [x1, 1.0, z], [x0, 1.0, z]],
            indices: vec![[0, 1, 2], [0, 2, 3]],
            ..Default::default()
        };
        let (a, b) = (ctx.create_material("a"), ctx.create_material("b"));
        ctx.set_any_hit(a, 0, Some(p(&ctx, "stop1"))).unwrap();
        let b_any = match case {
            "other_constant" => Some(p(&ctx, "stop2")),
            "no_any_hit" => None,
            _ => Some(p(&ctx, "stop1")),
        };
        ctx.set_any_hit(b, 0, b_any).unwrap();
        if case == "closest_hit" {
            ctx.set_closest_hit(b, 0, Some(p(&ctx, "count"))).unwrap();
        }
        let low = ctx.create_triangles("low", quad(0.0, 2.0, 0.0)).unwrap();
        let high = if case == "programmable" {
            // A slab at z = 1.5 (t = 3.5) over x in [1, 3], lifted by the transform below.
            let (is, bb) = (p(&ctx, "slab"), p(&ctx, "slab_box"));
            ctx.create_geometry("slab", 1, bb, is).unwrap()
        } else {
            ctx.create_triangles("high", quad(1.0, 3.0, 1.0)).unwrap()
        };
        let low_mats = if case == "missing_material" {
            vec![]
        } else {
            vec![a]
        };
        let li = ctx.create_instance("low", low, low_mats).unwrap();
        let hi = ctx.create_instance("high", high, vec![b]).unwrap();
        // The high quad sits under a transform (z + 0.5), which a closest hit program sees.
        let acc = ctx.create_acceleration(BuildQuality::Sah);
        let low_g = ctx.create_geometry_group("low", vec![li], acc).unwrap();
        let acc = ctx.create_acceleration(BuildQuality::Sah);
        let high_g = ctx.create_geometry_group("high", vec![hi], acc).unwrap();
        let lift = Matrix::new([
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.5],
        ])
        .unwrap();
        let up = ctx.create_transform("up", lift, Some(high_g)).unwrap();
        let acc = ctx.create_acceleration(BuildQuality::Sah);
        let top = ctx.create_group("top", vec![low_g, up], acc).unwrap();
        ctx.set(Object::Context, "top", top).unwrap();
        let out = ctx
            .create_buffer(Type::Vector(ScalarType::F32, 2), &[16])
            .unwrap();
        ctx.set(Object::Context, "out", out).unwrap();
        compare(&mut ctx, &[out], &[16]);
        let at = |i: u32| ctx.buffer_get(out, [i, 0, 0]).unwrap().lanes().to_vec();
        let f = |x: f32| Scalar::F32(x);
        // x = 0.25 i: the low quad alone for x < 1, the high one alone for x > 2, nothing
        // past 3.
        // (A missing material is MATERIAL_INDEX_OUT_OF_RANGE, so the lane writes nothing.)
        let low_alone = if case == "missing_material" {
            [f(0.0), f(0.0)]
        } else {
            [f(1.0), f(3.0)]
        };
        assert_eq!(at(1), low_alone, "{case}");
        let nothing = if case == "missing_material" { 0.0 } else { 7.0 };
        assert_eq!(at(13), [f(0.0), f(nothing)], "{case}");
        let high_alone = at(10);
        match case {
            "same" | "programmable" | "missing_material" => {
                assert_eq!(high_alone, [f(1.0), f(3.0)])
            }
            "other_constant" => assert_eq!(high_alone, [f(2.0), f(0.0)]),
            // The closest hit program ran for the terminating hit, under its transform.
            "closest_hit" => assert_eq!(high_alone, [f(0.5), f(4.0)]),
            _ => assert_eq!(high_alone, [f(0.0), f(0.0)]),
        }
    }
}

/// Occlusion tests of a lane group whose root is a triangle-only GeometryGroup trace as one
/// packet, and each lane's payload gets its own answer: rays at x = 0.25 i over a quad
/// covering x in [0.6, 2.1] give a run of occluded lanes inside each lane group, and the
/// lanes around it run the miss program.
#[test]
fn occlusion_packets_answer_each_lane_like_the_interpreter() {
    let module = rtx_reader::parse_and_verify(OCCLUSION).unwrap();
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
    let rg = p(&ctx, "rg");
    ctx.add_entry(rg, None).unwrap();
    ctx.set_miss(0, Some(p(&ctx, "sky"))).unwrap();
    let m = ctx.create_material("a");
    ctx.set_any_hit(m, 0, Some(p(&ctx, "stop1"))).unwrap();
    let quad = TriangleMesh {
        vertices: vec![
            [0.6, 0.0, 0.0],
            [2.1, 0.0, 0.0],
            [2.1, 1.0, 0.0],
            [0.6, 1.0, 0.0],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    };
    let g = ctx.create_triangles("quad", quad).unwrap();
    let i = ctx.create_instance("quad", g, vec![m]).unwrap();
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_geometry_group("top", vec![i], acc).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::F32, 2), &[16])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[out], &[16]);
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[16]).unwrap();
    assert_eq!(
        report.sched.packet_traversals, 2,
        "both lane groups trace as packets"
    );
    for k in 0..16u32 {
        let got = ctx.buffer_get(out, [k, 0, 0]).unwrap().lanes().to_vec();
        let x = 0.25 * k as f32;
        let want = if (0.6..=2.1).contains(&x) {
            [Scalar::F32(1.0), Scalar::F32(3.0)]
        } else {
            [Scalar::F32(0.0), Scalar::F32(7.0)]
        };
        assert_eq!(got, want, "lane {k} (x = {x})");
    }
}

const XFORMS: &str = "struct P {\n    v: f32x3,\n    w: f64x3,\n}\n\
ray_type r = 0, P\nvariable top: node\nbuffer out: f32x3, 1d, write\nbuffer out64: f64x3, 1d, write\n\
raygen @rg {\n    reg %i: u32\n    reg %x: f32\n    reg %o: f32x3\n    reg %top: node\n    reg %p: P\n    reg %v: f32x3\n    reg %w: f64x3\nentry:\n\
    %i = sreg.u32 launch_index\n    %x = cvt.f32.u32 %i\n    %x = mul.f32 %x, 0.25\n    %o = vec.f32x3 %x, 0.5, 5.0\n    %top = ld.var.node top\n\
    %p = zero.P\n    trace.f32 %top, %o, <0.0, 0.0, -1.0>, r, 0.0, inf, %p\n    %v = getfield.P %p, v\n    %w = getfield.P %p, w\n\
    st.buf.f32x3 out, %i, %v\n    st.buf.f64x3 out64, %i, %w\n    ret\n}\n\
closest_hit @ch payload P {\n    reg %a: f32x3\n    reg %b: f64x3\nentry:\n\
    %a = xform.f32x3 normal_to_world, <-0.0, inf, 1.0>\n    %b = xform.f64x3 vector_to_world, <-0.0, -inf, nan>\n\
    st.payload.f32x3 v, %a\n    st.payload.f64x3 w, %b\n    ret\n}\n";

/// `xform` where no transform lies above the primitive is the value itself, with no
/// arithmetic (-0.0, infinities and NaNs pass through), on the interpreter over the raw
/// module, after the passes and on the JIT; under a transform it is the product. Scenes
/// with and without a Transform node (the JIT's and the passes' identity shortcut).
#[test]
fn xform_without_a_transform_is_the_value_itself() {
    for with_transform in [false, true] {
        let module = rtx_reader::parse_and_verify(XFORMS).unwrap();
        let mut ctx = Context::new(module);
        let rg = ctx.program("rg").unwrap();
        ctx.add_entry(rg, None).unwrap();
        let m = ctx.create_material("m");
        ctx.set_closest_hit(m, 0, Some(ctx.program("ch").unwrap()))
            .unwrap();
        let quad = |x0: f32, x1: f32| TriangleMesh {
            vertices: vec![
                [x0, 0.0, 0.0],
                [x1, 0.0, 0.0],
                [x1, 1.0, 0.0],
                [x0, 1.0, 0.0],
            ],
            indices: vec![[0, 1, 2], [0, 2, 3]],
            ..Default::default()
        };
        let plain = ctx.create_triangles("plain", quad(0.0, 2.0)).unwrap();
        let pi = ctx.create_instance("plain", plain, vec![m]).unwrap();
        let acc = ctx.create_acceleration(BuildQuality::Sah);
        let plain_g = ctx.create_geometry_group("plain", vec![pi], acc).unwrap();
        let top = if with_transform {
            let moved = ctx.create_triangles("moved", quad(2.0, 4.0)).unwrap();
            let mi = ctx.create_instance("moved", moved, vec![m]).unwrap();
            let acc = ctx.create_acceleration(BuildQuality::Sah);
            let moved_g = ctx.create_geometry_group("moved", vec![mi], acc).unwrap();
            let scale = Matrix::new([
                [2.0, 0.0, 0.0, -2.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ])
            .unwrap();
            let t = ctx.create_transform("t", scale, Some(moved_g)).unwrap();
            let acc = ctx.create_acceleration(BuildQuality::Sah);
            ctx.create_group("top", vec![plain_g, t], acc).unwrap()
        } else {
            plain_g
        };
        ctx.set(Object::Context, "top", top).unwrap();
        let out = ctx
            .create_buffer(Type::Vector(ScalarType::F32, 3), &[24])
            .unwrap();
        let out64 = ctx
            .create_buffer(Type::Vector(ScalarType::F64, 3), &[24])
            .unwrap();
        ctx.set(Object::Context, "out", out).unwrap();
        ctx.set(Object::Context, "out64", out64).unwrap();
        compare(&mut ctx, &[out, out64], &[24]);
        let after = (
            ctx.buffer(out).map().clone(),
            ctx.buffer(out64).map().clone(),
        );
        ctx.config.passes.passes = Passes::None;
        ctx.launch(0, &[24]).unwrap();
        let raw = (
            ctx.buffer(out).map().clone(),
            ctx.buffer(out64).map().clone(),
        );
        assert!(
            raw == after,
            "the raw module differs from the passes' output"
        );
        // Lane 1 (x = 0.25) hits the plain quad: the constants themselves, bit for bit.
        let v = ctx.buffer_get(out, [1, 0, 0]).unwrap();
        let bits: Vec<u64> = v.lanes().iter().map(|s| s.bits()).collect();
        assert_eq!(bits, [0x8000_0000, 0x7f80_0000, 0x3f80_0000]);
        let w = ctx.buffer_get(out64, [1, 0, 0]).unwrap();
        assert_eq!(w.lanes()[0].bits(), 0x8000_0000_0000_0000);
        assert_eq!(w.lanes()[1], Scalar::F64(f64::NEG_INFINITY));
        if with_transform {
            // Lane 10 (x = 2.5) hits the moved quad: 0 x inf in the products makes the x
            // components NaN, canonical on every executor.
            let v = ctx.buffer_get(out, [10, 0, 0]).unwrap();
            assert_eq!(v.lanes()[0].bits(), 0x7fc0_0000);
            let w = ctx.buffer_get(out64, [10, 0, 0]).unwrap();
            assert_eq!(w.lanes()[0].bits(), 0x7ff8_0000_0000_0000);
        }
    }
}

/// Any hit programs of a lane group run round by round for all its lanes with a candidate
/// (the host's lockstep queries): each lane's payload hash, call count and closest hit are
/// still the interpreter's, over triangles that some lanes meet many of and others few or
/// none, with programs that ignore, accept and terminate; and there are several times fewer
/// program calls than candidates decided.
#[test]
fn any_hit_programs_of_a_lane_group_run_together_like_the_interpreter() {
    let mut ctx = stacks_in_one_group();
    launch_stacks(&mut ctx, 4, Decided::Together);
}

/// As above, with each stack in a GeometryGroup of its own under a Transform (or none),
/// all under a Group, and programs that read the object-space ray and the transform: each
/// lane walks the Group's boxes and the Transforms on its own, and the lanes that reach a
/// GeometryGroup together decide its candidates round by round.
#[test]
fn any_hit_programs_under_transforms_and_a_group_run_together_like_the_interpreter() {
    let (mut ctx, instances) = lockstep_stacks(true);
    let moves = [
        Some([
            [1.0, 0.0, 0.0, 0.05],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]),
        // Scaled along the ray: the same `t` in both spaces only by the rules.
        Some([
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.2, 0.0, -0.1],
            [0.0, 0.0, 0.8, 0.3],
        ]),
        None,
        Some([
            [1.0, 0.0, 0.0, -0.1],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.1],
        ]),
    ];
    let mut children = Vec::new();
    for (k, (inst, m)) in instances.into_iter().zip(moves).enumerate() {
        let a = ctx.create_acceleration(BuildQuality::Sah);
        let gg = ctx
            .create_geometry_group(&format!("gg{k}"), vec![inst], a)
            .unwrap();
        children.push(match m {
            Some(m) => ctx
                .create_transform(&format!("move{k}"), Matrix::new(m).unwrap(), Some(gg))
                .unwrap(),
            None => gg,
        });
    }
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_group("top", children, a).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    // Fewer candidates: a Group's boxes behind a closer hit are not entered.
    launch_stacks(&mut ctx, 2, Decided::Together);
}

/// A launch that traces every ray in f64 (`RayPrecision::F64`) widens the f32 rays of
/// `lockstep.rtx` and culls and intersects them in f64, which lockstep's f32 walks would
/// not: each lane's any hit programs run through its own hooks, with the interpreter's
/// hit distances and hashes.
#[test]
fn any_hit_programs_of_an_f64_launch_run_lane_by_lane_like_the_interpreter() {
    let mut ctx = stacks_in_one_group();
    ctx.config.precision.rays = RayPrecision::F64;
    launch_stacks(&mut ctx, 4, Decided::LaneByLane);
}

/// Under a Selector, whose visit program decides each lane's children, lockstep refuses the
/// root before any program runs, and each lane's any hit programs run through its own
/// hooks, a call per candidate: the answers are the interpreter's.
#[test]
fn any_hit_programs_under_a_selector_run_lane_by_lane_like_the_interpreter() {
    let (mut ctx, instances) = lockstep_stacks(true);
    let mut children = Vec::new();
    for (k, inst) in instances.into_iter().enumerate() {
        let a = ctx.create_acceleration(BuildQuality::Sah);
        children.push(
            ctx.create_geometry_group(&format!("gg{k}"), vec![inst], a)
                .unwrap(),
        );
    }
    let visit = ctx.program("backwards").unwrap();
    let top = ctx.create_selector("pick", children, visit).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    launch_stacks(&mut ctx, 2, Decided::LaneByLane);
}

/// `lockstep.rtx` and its four stacks of overlapping triangles, an instance each; with
/// `xf`, two of them run the programs that read the transform.
fn lockstep_stacks(xf: bool) -> (Context, Vec<InstanceHandle>) {
    let module = rtx_reader::parse_and_verify(include_str!("lockstep.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
    ctx.add_entry(p(&ctx, "rg"), None).unwrap();
    ctx.set_miss(0, Some(p(&ctx, "sky"))).unwrap();
    let planes = |z0: f32, n: usize| TriangleMesh {
        vertices: (0..n)
            .flat_map(|k| {
                let (k, z) = (k as f32, z0 + 0.1 * k as f32);
                [
                    [-2.0 + 0.12 * k, -1.0, z],
                    [2.2, -1.0, z + 0.02 * k],
                    [0.0, 3.0, z],
                ]
            })
            .collect(),
        indices: (0..n as u32)
            .map(|k| [3 * k, 3 * k + 1, 3 * k + 2])
            .collect(),
        ..Default::default()
    };
    let (mix, shade) = if xf {
        ("mix_xf", "shade_xf")
    } else {
        ("mix", "shade")
    };
    let mut instances = Vec::new();
    // Two instances share the `mix` program with different `salt` values: one call per
    // program and scope, never one per program.
    for (k, (name, z0, n, any_hit, closest)) in [
        ("mixed", 0.0, 7, Some(mix), shade),
        ("mixed2", 0.65, 7, Some("mix"), "shade"),
        ("stopping", 1.25, 6, Some("stopper"), shade),
        ("solid", 2.5, 2, None, "shade"),
    ]
    .into_iter()
    .enumerate()
    {
        let mesh = ctx.create_triangles(name, planes(z0, n)).unwrap();
        let m = ctx.create_material(name);
        ctx.set(
            Object::Material(m),
            "salt",
            Value::S(Scalar::U32(1000 * k as u32)),
        )
        .unwrap();
        ctx.set_closest_hit(m, 0, Some(p(&ctx, closest))).unwrap();
        if let Some(ah) = any_hit {
            ctx.set_any_hit(m, 0, Some(p(&ctx, ah))).unwrap();
        }
        instances.push(ctx.create_instance(name, mesh, vec![m]).unwrap());
    }
    (ctx, instances)
}

/// How the JIT's lane groups must decide the candidates of `lockstep.rtx`'s stacks.
enum Decided {
    /// In lockstep: several candidates to an any hit call.
    Together,
    /// Through each lane's hooks: a call (at least) per candidate.
    LaneByLane,
}

/// `lockstep_stacks` with no transforms, its instances in one GeometryGroup as the root.
fn stacks_in_one_group() -> Context {
    let (mut ctx, instances) = lockstep_stacks(false);
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("stack", instances, a).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    ctx
}

/// Launches `lockstep.rtx`'s 80 rays on both executors, which must agree, with more than
/// `least` candidates decided per ray, and checks the JIT's program calls against `how`.
fn launch_stacks(ctx: &mut Context, least: u32, how: Decided) {
    let n = 80u32;
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[n])
        .unwrap();
    let calls = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[1])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "calls", calls).unwrap();
    compare(ctx, &[out, calls], &[n]);
    let got = words(&ctx.buffer(out).map());
    let missed = (0..n as usize).filter(|&i| got[4 * i + 1] >= 10000).count();
    let decided = words(&ctx.buffer(calls).map())[0];
    assert!(
        missed > 0 && missed < n as usize / 2,
        "{missed} of {n} missed"
    );
    assert!(
        decided > least * n,
        "{decided} any hit calls: too few to test"
    );
    // One more launch for its counters (the buffers are as `compare` left them), in each
    // schedule: the scheduler's traversal step takes its waiting lanes in lockstep too.
    for schedule in [
        rtx_jit::Schedule::Recursive,
        rtx_jit::Schedule::LaneGroups,
        rtx_jit::Schedule::Regroup { tile: 16 },
    ] {
        ctx.buffer(calls).write_u32s(&[0]).unwrap();
        let opts = rtx_jit::LaunchOptions { schedule };
        let (_, report) = rtx_jit::launch_opts(ctx, 0, &[n], &rtx_jit::Cache::new(), &opts)
            .unwrap_or_else(|e| panic!("{schedule:?}: {e}"));
        assert_eq!(words(&ctx.buffer(calls).map())[0], decided);
        let program_calls = report.sched.traversal_calls;
        eprintln!("{schedule:?}: {decided} candidates decided in {program_calls} any hit calls");
        match how {
            Decided::Together => assert!(
                program_calls * 3 < decided as u64,
                "{schedule:?}: {program_calls} calls for {decided} candidates: not run together"
            ),
            Decided::LaneByLane => assert!(
                program_calls >= decided as u64,
                "{schedule:?}: {program_calls} calls for {decided} candidates: not one a candidate"
            ),
        }
    }
}

/// A GeometryGroup of programmable spheres alone (no transform, no triangles): the lanes of
/// a group run their intersection programs together, round by round (the host's lockstep
/// queries), with the same reports, any hit decisions, attributes and exceptions as the
/// interpreter; and far fewer program calls than lanes that meet a sphere's box.
#[test]
fn intersection_programs_of_a_lane_group_run_together_like_the_interpreter() {
    let module = rtx_reader::parse_and_verify(include_str!("spheres.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
    let (rg, ex) = (p(&ctx, "rg"), p(&ctx, "ex"));
    ctx.add_entry(rg, Some(ex)).unwrap();
    ctx.set_miss(0, Some(p(&ctx, "sky"))).unwrap();
    let (sphere, bounds) = (p(&ctx, "sphere"), p(&ctx, "sphere_bounds"));
    let geo = ctx.create_geometry("spheres", 4, bounds, sphere).unwrap();
    let m = ctx.create_material("sphere");
    ctx.set_closest_hit(m, 0, Some(p(&ctx, "shade"))).unwrap();
    ctx.set_any_hit(m, 0, Some(p(&ctx, "count"))).unwrap();
    let si = ctx.create_instance("spheres", geo, vec![m]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![si], a).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    let centers = ctx.create_buffer(f4(), &[3]).unwrap();
    let data = [
        -1.8, 0.0, 0.0, 0.4, -0.9, 0.0, 0.0, 0.3, 0.0, 0.0, -0.5, 0.3f32,
    ];
    ctx.buffer(centers).write_f32s(&data).unwrap();
    ctx.set(Object::Context, "centers", centers).unwrap();
    let out = ctx.create_buffer(f4(), &[16]).unwrap();
    let codes = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[16])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    compare(&mut ctx, &[out, codes], &[16]);
    // Lane i starts at x = 0.25 i - 2: lanes 0 to 13 lie over a sphere's box.
    let got: Vec<u32> = words(&ctx.buffer(codes).map());
    assert!(got.contains(&4) && got.contains(&2), "{got:?}: both faults");
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[16]).unwrap();
    let calls = report.sched.traversal_calls;
    assert!(
        calls <= 8,
        "{calls} program calls: one lane per call would need 14 intersection calls"
    );
}

/// A two-dimensional launch gives each lane group a 4x2 block of launch indices: here the
/// left half of the image traces one GeometryGroup and the right half another, so a group
/// of eight from a row would mix the two (and trace lane by lane), while each 4x2 block
/// traces one as a packet. The answers are the interpreter's either way.
#[test]
fn lane_groups_of_a_two_dimensional_launch_are_4x2_blocks() {
    let src = "struct P {\n    v: u32,\n}\nray_type primary = 0, P\nvariable left: node\nvariable right: node\n\
buffer out: u32, 2d, write\n\
raygen @rg {\n    reg %i: u32x2\n    reg %x: u32\n    reg %y: u32\n    reg %fx: f32\n    reg %o: f32x3\n    reg %top: node\n    reg %q: P\n    reg %v: u32\n    reg %l: pred\n\
entry:\n    %i = sreg.u32x2 launch_index\n    %x = extract.u32x2 %i, 0\n    %y = extract.u32x2 %i, 1\n    %fx = cvt.f32.u32 %x\n\
    %fx = mul.f32 %fx, 0.1\n    %o = vec.f32x3 %fx, 0.1, -1.0\n    %l = lt.u32 %x, 4\n    %top = ld.var.node left\n    cbr %l, go, other\n\
other:\n    %top = ld.var.node right\n    bra go\n\
go:\n    %q = zero.P\n    trace.f32 %top, %o, <0.0, 0.0, 1.0>, primary, 0.0, inf, %q\n    %v = getfield.P %q, v\n    st.buf.u32 out, %i, %v\n    ret\n}\n\
closest_hit @hit payload P {\n    reg %p: u32\nentry:\n    %p = sreg.u32 primitive_index\n    %p = add.u32 %p, 1\n    st.payload.u32 v, %p\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, None).unwrap();
    let m = ctx.create_material("m");
    ctx.set_closest_hit(m, 0, Some(ctx.program("hit").unwrap()))
        .unwrap();
    for (name, z) in [("left", 1.0f32), ("right", 2.0)] {
        let mesh = ctx
            .create_triangles(
                name,
                TriangleMesh {
                    vertices: vec![[-1.0, -1.0, z], [2.0, -1.0, z], [0.0, 2.0, z]],
                    indices: vec![[0, 1, 2]],
                    ..Default::default()
                },
            )
            .unwrap();
        let inst = ctx.create_instance(name, mesh, vec![m]).unwrap();
        let a = ctx.create_acceleration(BuildQuality::Sah);
        let gg = ctx.create_geometry_group(name, vec![inst], a).unwrap();
        ctx.set(Object::Context, name, gg).unwrap();
    }
    let out = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[8, 2])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[out], &[8, 2]);
    ctx.config.packets = true;
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[8, 2]).unwrap();
    assert_eq!(
        report.sched.packet_traversals, 2,
        "two lane groups, each a 4x2 block that traces one group as a packet"
    );
}

/// Lane groups trace as packets through Transforms and Groups too: the two 4x2 blocks of
/// the launch above, over triangles each under a Transform under a Group (with a Transform
/// above that Group on one side), one packet each; the closest hit program applies the
/// hit's transforms (`xform`), so the packet must bring them back. The answers are the
/// interpreter's.
#[test]
fn lane_groups_trace_as_packets_through_transforms_and_groups() {
    let src = "struct P {\n    v: f32x3,\n}\nray_type primary = 0, P\nvariable left: node\nvariable right: node\n\
buffer out: f32x3, 2d, write\n\
raygen @rg {\n    reg %i: u32x2\n    reg %x: u32\n    reg %fx: f32\n    reg %o: f32x3\n    reg %top: node\n    reg %q: P\n    reg %v: f32x3\n    reg %l: pred\n\
entry:\n    %i = sreg.u32x2 launch_index\n    %x = extract.u32x2 %i, 0\n    %fx = cvt.f32.u32 %x\n\
    %fx = mul.f32 %fx, 0.1\n    %o = vec.f32x3 %fx, 0.1, -1.0\n    %l = lt.u32 %x, 4\n    %top = ld.var.node left\n    cbr %l, go, other\n\
other:\n    %top = ld.var.node right\n    bra go\n\
go:\n    %q = zero.P\n    trace.f32 %top, %o, <0.0, 0.0, 1.0>, primary, 0.0, inf, %q\n    %v = getfield.P %q, v\n    st.buf.f32x3 out, %i, %v\n    ret\n}\n\
closest_hit @hit payload P {\n    reg %p: f32x3\nentry:\n    %p = xform.f32x3 point_to_world, <1.0, 2.0, 3.0>\n    st.payload.f32x3 v, %p\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, None).unwrap();
    let m = ctx.create_material("m");
    ctx.set_closest_hit(m, 0, Some(ctx.program("hit").unwrap()))
        .unwrap();
    for (name, z) in [("left", 1.0f64), ("right", 2.0)] {
        let mesh = ctx
            .create_triangles(
                name,
                TriangleMesh {
                    vertices: vec![[-1.0, -1.0, 0.0], [2.0, -1.0, 0.0], [0.0, 2.0, 0.0]],
                    indices: vec![[0, 1, 2]],
                    ..Default::default()
                },
            )
            .unwrap();
        let inst = ctx.create_instance(name, mesh, vec![m]).unwrap();
        let a = ctx.create_acceleration(BuildQuality::Sah);
        let gg = ctx.create_geometry_group(name, vec![inst], a).unwrap();
        let lift = Matrix::new([
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.5, 0.0, 0.0],
            [0.0, 0.0, 1.0, z],
        ]);
        let xf = ctx.create_transform(name, lift.unwrap(), Some(gg)).unwrap();
        let a = ctx.create_acceleration(BuildQuality::Sah);
        let mut top = ctx.create_group(name, vec![xf], a).unwrap();
        if name == "right" {
            let up = Matrix::translation([0.0, 0.0, 0.5]);
            top = ctx.create_transform("raised", up, Some(top)).unwrap();
        }
        ctx.set(Object::Context, name, top).unwrap();
    }
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::F32, 3), &[8, 2])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[out], &[8, 2]);
    ctx.config.packets = true;
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[8, 2]).unwrap();
    assert_eq!(
        report.sched.packet_traversals, 2,
        "two lane groups, each a 4x2 block that traces one group as a packet"
    );
    // Every lane hit, under its own side's transforms.
    let v = ctx.buffer(out).to_f32s();
    assert!(v.chunks(3).all(|p| p[2] == 4.0 || p[2] == 5.5), "{v:?}");
}

/// A lane whose intersection program raises an exception stops traversing at once, in
/// lockstep with lanes that go on (`isect_fault.rtx`): no program runs for it again, so
/// the call counter, the exceptions and the other lanes' hits are the interpreter's.
#[test]
fn a_lane_whose_intersection_program_fails_runs_no_more_programs() {
    let module = rtx_reader::parse_and_verify(include_str!("isect_fault.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
    ctx.add_entry(p(&ctx, "rg"), Some(p(&ctx, "ex"))).unwrap();
    let geo = ctx
        .create_geometry("slabs", 2, p(&ctx, "slab_bounds"), p(&ctx, "slab"))
        .unwrap();
    let m = ctx.create_material("slab");
    ctx.set_closest_hit(m, 0, Some(p(&ctx, "shade"))).unwrap();
    let inst = ctx.create_instance("slabs", geo, vec![m]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![inst], a).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    let n = 16u32;
    let u32s = |ctx: &mut Context, len| {
        ctx.create_buffer(Type::Scalar(ScalarType::U32), &[len])
            .unwrap()
    };
    let (calls, out, codes) = (u32s(&mut ctx, 1), u32s(&mut ctx, n), u32s(&mut ctx, n));
    ctx.set(Object::Context, "calls", calls).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    compare(&mut ctx, &[calls, out, codes], &[n]);
    assert_eq!(
        words(&ctx.buffer(calls).map())[0],
        3 * n / 2,
        "the far slab's call runs for the odd lanes alone"
    );
    let got = words(&ctx.buffer(codes).map());
    assert!(
        (0..n as usize).all(|i| (got[i] == 1100) == (i % 2 == 0)),
        "{got:?}: the even lanes fail"
    );
    let shaded = words(&ctx.buffer(out).map());
    assert!(
        (1..n as usize).step_by(2).all(|i| shaded[i] == 10),
        "{shaded:?}: the odd lanes hit the near slab"
    );
}

/// Programmable geometry under a Transform (which stretches it) and a Group, beside a
/// triangle under no Transform: the lanes of a group walk the Group's boxes and the
/// Transform on their own and run the spheres' intersection programs together, round by
/// round, in the spheres' object space. The answers, the normals the closest hit program
/// brings to world space, what the any hit program reads of the transform, and the
/// exceptions are the interpreter's, with far fewer program
/// calls than lanes that meet a sphere's box.
#[test]
fn intersection_programs_under_a_transform_and_a_group_run_together() {
    let module = rtx_reader::parse_and_verify(include_str!("spheres.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
    let (rg, ex) = (p(&ctx, "rg"), p(&ctx, "ex"));
    ctx.add_entry(rg, Some(ex)).unwrap();
    ctx.set_miss(0, Some(p(&ctx, "sky"))).unwrap();
    let (sphere, bounds) = (p(&ctx, "sphere"), p(&ctx, "sphere_bounds"));
    let geo = ctx.create_geometry("spheres", 4, bounds, sphere).unwrap();
    let m = ctx.create_material("sphere");
    ctx.set_closest_hit(m, 0, Some(p(&ctx, "shade"))).unwrap();
    ctx.set_any_hit(m, 0, Some(p(&ctx, "count_xf"))).unwrap();
    let si = ctx.create_instance("spheres", geo, vec![m]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![si], a).unwrap();
    let stretch = Matrix::new([
        [1.0, 0.0, 0.0, 0.25],
        [0.0, 1.5, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ])
    .unwrap();
    let moved = ctx.create_transform("stretch", stretch, Some(gg)).unwrap();
    let flat = ctx.create_material("flat");
    ctx.set_closest_hit(flat, 0, Some(p(&ctx, "flat"))).unwrap();
    let wall = TriangleMesh {
        vertices: vec![[-3.0, -3.0, -2.0], [3.0, -3.0, -2.5], [0.0, 3.0, -2.0]],
        indices: vec![[0, 1, 2]],
        ..Default::default()
    };
    let wall = ctx.create_triangles("wall", wall).unwrap();
    let wi = ctx.create_instance("wall", wall, vec![flat]).unwrap();
    let wa = ctx.create_acceleration(BuildQuality::Sah);
    let wg = ctx.create_geometry_group("walls", vec![wi], wa).unwrap();
    let ta = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_group("top", vec![moved, wg], ta).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    let centers = ctx.create_buffer(f4(), &[3]).unwrap();
    for (k, c) in [
        [-1.8, 0.0, 0.0, 0.4],
        [-0.9, 0.0, 0.0, 0.3],
        [0.0, 0.0, -0.5, 0.3],
    ]
    .iter()
    .enumerate()
    {
        let v = Value::from_lanes(&c.map(Scalar::F32));
        ctx.buffer_set(centers, [k as u32, 0, 0], &v).unwrap();
    }
    ctx.set(Object::Context, "centers", centers).unwrap();
    let out = ctx.create_buffer(f4(), &[16]).unwrap();
    let codes = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[16])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    compare(&mut ctx, &[out, codes], &[16]);
    // Some lanes hit a sphere (the shading writes its normal, not the sky's colour).
    let sky = [0.1f32, 0.2, 0.3].map(Scalar::F32);
    let hits = (0..16)
        .filter(|&i| ctx.buffer_get(out, [i, 0, 0]).unwrap().lanes()[..3] != sky)
        .count();
    assert!(hits >= 4, "{hits} lanes hit");
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[16]).unwrap();
    let calls = report.sched.traversal_calls;
    assert!(
        calls <= 8,
        "{calls} program calls: one lane per call would need at least 12"
    );
}

/// What hit and miss programs read of a packet's rays (`packet_reads.rtx`): each lane's own
/// origin, its tmax (the hit's distance for a closest hit program, the ray's own for a miss
/// program), hit distance and primitive, as the interpreter gives them; a signalling NaN in
/// an origin reads as the interpreter reads it (quieted, through its f64 ray). The first
/// lane group all hits (several primitives), the second all misses (the shapes a packet
/// shades as one group), the third mixes hits and misses. Hits store every built-in
/// triangle attribute, bit for bit as the interpreter computes them.
#[test]
fn hit_and_miss_programs_of_a_packet_read_each_lanes_ray_like_the_interpreter() {
    let (mut ctx, out, attrs) = packet_reads_scene();
    compare(&mut ctx, &[out, attrs], &[24]);
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[24]).unwrap();
    assert_eq!(
        report.sched.packet_traversals, 3,
        "every lane group is a packet"
    );
    let at = |k: u32| -> Vec<u32> {
        let v = ctx.buffer_get(out, [k, 0, 0]).unwrap();
        v.lanes()
            .iter()
            .map(|s| match s {
                Scalar::F32(x) => x.to_bits(),
                _ => unreachable!(),
            })
            .collect()
    };
    // Lane 2 hit triangle 0 at t = 5 (its tmax reads 5) and lane 6 triangle 3, each at its
    // own barycentrics, lane 9 missed with its own tmax, lane 11's signalling NaN reads
    // quiet and lane 13's quiet NaN as it was.
    assert_eq!(at(4)[3], 5f32.to_bits());
    assert_eq!(at(5)[0], 5f32.to_bits());
    let tag = |k: u32| f32::from_bits(at(k)[1]);
    assert!((1.0..2.0).contains(&tag(5)) && (4.0..5.0).contains(&tag(13)));
    assert_ne!(
        tag(3),
        tag(5),
        "lanes 1 and 2 hit at different barycentrics"
    );
    assert_eq!(at(19)[..2], [102.25f32.to_bits(), 2f32.to_bits()]);
    assert_eq!((at(22)[1], at(26)[1]), (0x7fc0_0001, 0x7fc0_0005));
    let inf = f32::INFINITY.to_bits();
    assert_eq!(
        (at(24)[0], at(25)[0]),
        (inf, inf),
        "lane 12's origin x and tmax"
    );
}
