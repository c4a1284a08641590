//! The SPIR-V backend against the interpreter: the launches of the JIT's differential tests
//! (their programs, the same inputs) on the interpreter over the raw module and on the
//! Vulkan device after the passes; every buffer must be bit-identical, and the exception
//! counts equal.
//!
//! Without a Vulkan device the tests say so and pass, unless `REQUIRE_VULKAN=1` (CI), which
//! makes a missing device a failure.

use rtx_host::*;
use rtx_interp::Launch;
use rtx_ir::{ScalarType, Type};
use std::path::Path;
use std::sync::OnceLock;

fn program(name: &str) -> rtx_ir::Verified {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../rtx-jit/tests");
    let src = std::fs::read_to_string(root.join(format!("{name}.rtx"))).unwrap();
    rtx_reader::parse_and_verify(&src).unwrap()
}

/// The executor, or `None` (with the reason printed) where no Vulkan device opens.
fn spirv() -> Option<&'static rtx_spirv::Spirv> {
    static EXEC: OnceLock<rtx_spirv::Spirv> = OnceLock::new();
    let exec = EXEC.get_or_init(rtx_spirv::Spirv::new);
    match exec.device() {
        Ok(d) => {
            eprintln!("Vulkan device: {} ({})", d.name, d.driver);
            Some(exec)
        }
        Err(e) if std::env::var("REQUIRE_VULKAN").is_ok_and(|v| v == "1") => {
            panic!("REQUIRE_VULKAN=1 and no Vulkan device: {e}")
        }
        Err(e) => {
            eprintln!("skipped: no Vulkan device ({e})");
            None
        }
    }
}

fn words(b: &[u8]) -> Vec<u32> {
    b.chunks(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// The launch on the interpreter (raw module), then on the SPIR-V backend (after the
/// default passes) from the same initial buffers: every buffer's bytes and the exception
/// count must agree.
fn compare(ctx: &mut Context, bufs: &[BufferHandle], dims: &[u32]) {
    let Some(exec) = spirv() else { return };
    let init: Vec<Vec<u8>> = bufs.iter().map(|b| ctx.buffer(*b).map().clone()).collect();
    ctx.config.passes.passes = Passes::None;
    let want = ctx.launch(0, dims).unwrap_or_else(|e| panic!("{e}"));
    let want_bufs: Vec<Vec<u8>> = bufs.iter().map(|b| ctx.buffer(*b).map().clone()).collect();
    for (b, i) in bufs.iter().zip(&init) {
        ctx.buffer(*b).map_mut().copy_from_slice(i);
    }
    ctx.config.passes.passes = Passes::Default;
    let got = ctx
        .launch_on(exec, 0, dims, None, &|_, _| {})
        .unwrap_or_else(|e| panic!("SPIR-V: {e}"));
    assert_eq!(want.exceptions, got.exceptions, "exception counts");
    for (k, (b, w)) in bufs.iter().zip(&want_bufs).enumerate() {
        let g = ctx.buffer(*b).map().clone();
        assert!(
            g == *w,
            "buffer {k} differs:\ninterp {:x?}\nspirv  {:x?}",
            words(w),
            words(&g)
        );
    }
}

// The JIT tests' scenes, for the launches that run here too.
#[path = "../../rtx-jit/tests/common/mod.rs"]
mod jit_common;

/// What hit and miss programs read of each lane's f32 ray (`packet_reads.rtx`): origins,
/// tmax, hit distances and primitives, a signalling NaN in an origin, which reads back
/// quiet (the interpreter's ray is f64), and every built-in triangle attribute.
#[test]
fn hit_and_miss_programs_read_each_lanes_ray_like_the_interpreter() {
    let (mut ctx, out, attrs) = jit_common::packet_reads_scene();
    compare(&mut ctx, &[out, attrs], &[24]);
}

fn f4() -> Type {
    Type::Vector(ScalarType::F32, 4)
}

fn entry(ctx: &mut Context, raygen: &str, exception: Option<&str>) {
    let rg = ctx.program(raygen).unwrap();
    let ex = exception.map(|e| ctx.program(e).unwrap());
    ctx.add_entry(rg, ex).unwrap();
}

#[test]
fn arithmetic_matches_the_interpreter_bit_for_bit() {
    let mut ctx = Context::new(program("arith"));
    entry(&mut ctx, "main", None);
    let inputs: Vec<[f32; 4]> = vec![
        [1.5, -2.25, 0.1, 4.0],
        [f32::NAN, 3.0, -0.0, 0.0],
        [3.0, f32::NAN, f32::INFINITY, -1.0],
        [-0.0, 0.0, 1e-40, 1e30],
        [1e10, -1e10, 2.5, 9.0],
        [-7.5, 7.5, -3.0, f32::NEG_INFINITY],
        [f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        [0.3, 0.7, -0.3, 16.0],
        [4294967296.0, -2147483904.0, 1.0, 2.0],
        [123.456, -654.321, 0.001, 1e-3],
        [2.0, 2.0, 2.0, 2.0],
    ];
    let n = inputs.len() as u32;
    let src = ctx.create_buffer(f4(), &[n]).unwrap();
    ctx.buffer(src).write_f32s(&inputs.concat()).unwrap();
    let mut outs = vec![src];
    // fout3 to fout5 hold the transcendental functions, which agree only to ulps.
    for (name, ty) in [
        ("fout", f4()),
        ("fout2", f4()),
        ("iout", Type::Vector(ScalarType::U32, 4)),
        ("sout", Type::Vector(ScalarType::I32, 4)),
    ] {
        let b = ctx.create_buffer(ty, &[n]).unwrap();
        ctx.set(Object::Context, name, b).unwrap();
        outs.push(b);
    }
    for name in ["fout3", "fout4", "fout5"] {
        let b = ctx.create_buffer(f4(), &[n]).unwrap();
        ctx.set(Object::Context, name, b).unwrap();
    }
    ctx.set(Object::Context, "src", src).unwrap();
    ctx.set(Object::Context, "scale", Value::f32x3([0.5, -2.0, 3.0]))
        .unwrap();
    ctx.set(Object::Context, "bias", Value::S(Scalar::U32(0xFFFF_FFF0)))
        .unwrap();
    for flip in [true, false] {
        ctx.set(Object::Context, "flip", Value::S(Scalar::Pred(flip)))
            .unwrap();
        compare(&mut ctx, &outs, &[n]);
    }
}

#[test]
fn integer_edges_and_throw_match_the_interpreter() {
    let mut ctx = Context::new(program("intops"));
    entry(&mut ctx, "main", Some("record"));
    let pairs: Vec<[i32; 2]> = vec![
        [7, 2],
        [-7, 2],
        [7, 0],
        [i32::MIN, -1],
        [i32::MIN, 1],
        [-1, 33],
        [12345, -3],
        [-5, 31],
        [13, 1],
        [14, 1],
        [i32::MAX, 32],
        [0, 0],
        [-2147483647, 7],
    ];
    let n = pairs.len() as u32;
    let src = ctx
        .create_buffer(Type::Vector(ScalarType::I32, 2), &[n])
        .unwrap();
    let w: Vec<u32> = pairs.iter().flatten().map(|x| *x as u32).collect();
    ctx.buffer(src).write_u32s(&w).unwrap();
    ctx.set(Object::Context, "src", src).unwrap();
    let mut bufs = vec![src];
    for (name, ty) in [
        ("sout", Type::Vector(ScalarType::I32, 4)),
        ("uout", Type::Vector(ScalarType::U32, 4)),
        ("codes", Type::Vector(ScalarType::U32, 2)),
    ] {
        let b = ctx.create_buffer(ty, &[n]).unwrap();
        ctx.set(Object::Context, name, b).unwrap();
        bufs.push(b);
    }
    compare(&mut ctx, &bufs, &[n]);
}

#[test]
fn divergent_loops_and_exceptions_reach_the_exception_program() {
    let mut ctx = Context::new(program("control"));
    entry(&mut ctx, "main", Some("record"));
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 2), &[7, 3])
        .unwrap();
    let small = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[6])
        .unwrap();
    let codes = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[7, 3])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "small", small).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    for dims in [&[7, 3][..], &[7, 2], &[1]] {
        compare(&mut ctx, &[out, small, codes], dims);
    }
}

#[test]
fn structs_and_buffers_of_structs_match_the_interpreter() {
    let mut ctx = Context::new(program("structs"));
    entry(&mut ctx, "main", None);
    let elem = ctx.module().parse_type("Elem").unwrap();
    let n = 11;
    let cells = ctx.create_buffer(elem, &[n]).unwrap();
    let w: Vec<u32> = (0..n)
        .flat_map(|i| {
            [
                (i as f32 * 0.5).to_bits(),
                (1.0 - i as f32).to_bits(),
                100 + i,
            ]
        })
        .collect();
    ctx.buffer(cells).write_u32s(&w).unwrap();
    let out = ctx.create_buffer(f4(), &[n]).unwrap();
    let nodes = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[n])
        .unwrap();
    let a = ctx.create_acceleration(BuildQuality::None);
    let top = ctx.create_group("top", vec![], a).unwrap();
    for (name, b) in [("cells", cells), ("out", out), ("nodes", nodes)] {
        ctx.set(Object::Context, name, b).unwrap();
    }
    ctx.set(Object::Context, "top", top).unwrap();
    compare(&mut ctx, &[cells, out, nodes], &[n]);
}

#[test]
fn nan_results_are_canonical_and_moves_keep_nan_bits() {
    let mut ctx = Context::new(program("nan"));
    entry(&mut ctx, "main", None);
    let pairs: [[u32; 2]; 4] = [
        [0xffc0_0001, 0x7fc0_0002],
        [0x7f80_0001, 0xffff_ffff],
        [0x7fc0_0000, 0xffc0_0000],
        [0xffc0_1234, 0x3f80_0000],
    ];
    let u2 = Type::Vector(ScalarType::U32, 2);
    let u4 = Type::Vector(ScalarType::U32, 4);
    let nans = ctx.create_buffer(u2, &[4]).unwrap();
    ctx.buffer(nans).write_u32s(&pairs.concat()).unwrap();
    ctx.set(Object::Context, "nans", nans).unwrap();
    let out = ctx.create_buffer(u4, &[4]).unwrap();
    let kept = ctx.create_buffer(u4, &[4]).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "kept", kept).unwrap();
    compare(&mut ctx, &[out, kept], &[4]);
}

#[test]
fn comparisons_rounding_atomics_and_the_launch_index_match() {
    let mut ctx = Context::new(program("edges"));
    entry(&mut ctx, "main", None);
    let f = |x: f32| x.to_bits();
    let pairs: Vec<[u32; 2]> = vec![
        [1, 2],
        [2, 1],
        [5, 5],
        [0xffff_ffff, 1],
        [1, 0xffff_ffff],
        [0x8000_0000, 0x7fff_ffff],
        [f(-1.5), f(2.5)],
        [f(2.5), f(-1.5)],
        [f(f32::NAN), f(1.0)],
        [f(1.0), f(f32::NAN)],
        [f(-0.0), f(0.0)],
        [f(-2.5), f(3.5)],
        [f(f32::INFINITY), f(-0.5)],
        [0x7fc0_0000, 0x7fc0_0000],
    ];
    let n = pairs.len() as u32;
    let u = |k| Type::Vector(ScalarType::U32, k);
    let pb = ctx.create_buffer(u(2), &[n]).unwrap();
    ctx.buffer(pb).write_u32s(&pairs.concat()).unwrap();
    ctx.set(Object::Context, "pairs", pb).unwrap();
    let cmps = ctx.create_buffer(u(4), &[n, 5]).unwrap();
    let rounds = ctx.create_buffer(f4(), &[n]).unwrap();
    let olds = ctx.create_buffer(u(4), &[n]).unwrap();
    let counters = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[3 * n])
        .unwrap();
    let init: Vec<u32> = pairs.iter().flat_map(|p| [p[0]; 3]).collect();
    ctx.buffer(counters).write_u32s(&init).unwrap();
    let index = ctx.create_buffer(u(4), &[n, 1, 2]).unwrap();
    let ints = ctx.create_buffer(u(4), &[n, 2]).unwrap();
    let tally = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[n, 2])
        .unwrap();
    for (name, b) in [
        ("ints", ints),
        ("tally", tally),
        ("cmps", cmps),
        ("rounds", rounds),
        ("olds", olds),
        ("counters", counters),
        ("index", index),
    ] {
        ctx.set(Object::Context, name, b).unwrap();
    }
    compare(
        &mut ctx,
        &[cmps, rounds, olds, counters, index, ints, tally],
        &[n, 1, 2],
    );
}

/// `printf` through the debug buffer: the interpreter's lines, in its order (one thread,
/// launch order), with every print filter; a ray generation program prints before the
/// exception program of the same index.
#[test]
fn printf_prints_what_the_interpreter_prints_in_launch_order() {
    let Some(exec) = spirv() else { return };
    let src = "variable top: node\nraygen @main {\n    reg %i: u32x2\n    reg %x: u32\n    reg %f: f32\n    reg %v: f32x3\n    reg %p: pred\n    reg %n: node\n\
entry:\n    %i = sreg.u32x2 launch_index\n    %x = extract.u32x2 %i, 0\n    %f = cvt.f32.u32 %x\n    %f = div.f32 %f, 3.0\n    %v = vec.f32x3 %f, -0.0, inf\n    %p = lt.u32 %x, 2\n    %n = ld.var.node top\n\
    printf \"lane {} f={} v={} p={} n={}\", %i, %f, %v, %p, %n\n    cbr %p, out, done\nout:\n    throw 2000\ndone:\n    ret\n}\n\
exception @ex {\n    reg %c: u32\nentry:\n    %c = sreg.u32 exception_code\n    printf \"caught {}\", %c\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    entry(&mut ctx, "main", Some("ex"));
    let acc = ctx.create_acceleration(BuildQuality::None);
    let g = ctx.create_group("g", vec![], acc).unwrap();
    ctx.set(Object::Context, "top", g).unwrap();
    let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let sink = lines.clone();
    ctx.config.print = Some(std::sync::Arc::new(move |l: &str| {
        sink.lock().unwrap().push(l.to_string())
    }));
    ctx.config.threads = Some(1);
    for filter in [
        rtx_interp::PrintFilter::All,
        rtx_interp::PrintFilter::Index([1, 2, 0]),
        rtx_interp::PrintFilter::Off,
    ] {
        ctx.config.interp.printf = filter;
        let take = || std::mem::take(&mut *lines.lock().unwrap());
        ctx.launch(0, &[5, 3]).unwrap();
        let want = take();
        ctx.launch_on(exec, 0, &[5, 3], None, &|_, _| {}).unwrap();
        assert_eq!(take(), want, "{filter:?}");
        if filter == rtx_interp::PrintFilter::All {
            assert_eq!(want.len(), 15 + 6, "every index, and the six that threw");
        }
    }
}

/// One host buffer under two names is one device buffer under two bindings (both
/// `Aliased`): a load through one name sees the store just made through the other, and a
/// third name bound elsewhere keeps its own buffer.
#[test]
fn one_host_buffer_under_two_names_is_one_device_buffer() {
    let src = "buffer a: u32, 1d, read_write\nbuffer b: u32, 1d, read_write\nbuffer c: u32, 1d, read_write\nraygen @main {\n    reg %i: u32\n    reg %v: u32\nentry:\n    %i = sreg.u32 launch_index\n    %v = mul.u32 %i, 3\n    %v = add.u32 %v, 1\n    st.buf.u32 a, %i, %v\n    %v = ld.buf.u32 b, %i\n    %v = add.u32 %v, 7\n    st.buf.u32 b, %i, %v\n    %v = ld.buf.u32 c, %i\n    %v = add.u32 %v, 100\n    st.buf.u32 a, %i, %v\n    %v = ld.buf.u32 a, %i\n    st.buf.u32 c, %i, %v\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    entry(&mut ctx, "main", None);
    let u32t = Type::Scalar(ScalarType::U32);
    let shared = ctx.create_buffer(u32t, &[64]).unwrap();
    let own = ctx.create_buffer(u32t, &[64]).unwrap();
    ctx.buffer(own).write_u32s(&[5; 64]).unwrap();
    ctx.set(Object::Context, "a", shared).unwrap();
    ctx.set(Object::Context, "b", shared).unwrap();
    ctx.set(Object::Context, "c", own).unwrap();
    compare(&mut ctx, &[shared, own], &[64]);
    if spirv().is_some() {
        assert_eq!(ctx.buffer(shared).map()[..4], 105u32.to_le_bytes());
    }
}

/// The time limit, checked when the dispatch ends, names the ray generation program; a
/// runaway loop stops on its fuel, naming the index.
#[test]
fn the_time_limit_and_fuel_stop_a_runaway_loop() {
    let Some(exec) = spirv() else { return };
    let src = "raygen @spin {\n    reg %k: u32\n    reg %go: pred\nentry:\n    %k = mov.u32 0\n    bra again\nagain:\n    %k = add.u32 %k, 1\n    %go = ne.u32 %k, 0\n    cbr %go, again, done\ndone:\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    entry(&mut ctx, "spin", None);
    ctx.config.interp.fuel = 100_000;
    let err = |ctx: &mut Context| {
        ctx.launch_on(exec, 0, &[4], None, &|_, _| {})
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let e = err(&mut ctx);
    assert!(
        e.contains("out of fuel: @spin at launch index (0, 0, 0)"),
        "{e}"
    );
    ctx.config.interp.fuel = 10_000;
    ctx.config.interp.time_limit = Some(std::time::Duration::from_nanos(1));
    let e = err(&mut ctx);
    assert!(e.contains("time limit") && e.contains("@spin"), "{e}");
}

/// Interpolated vertex normals and texture coordinates (`triangle_shading_normal`,
/// `triangle_uv`), and their stand-ins on a mesh without them (the geometric normal and the
/// barycentrics), bit for bit: a quad with tilted normals and uvs over a larger triangle
/// that has neither, both in one GeometryGroup, and both again in a group whose tree mixes
/// them with a programmable sphere (box nodes, the leaf triangle test).
#[test]
fn interpolated_normals_and_uvs_match_the_interpreter_bit_for_bit() {
    attributes_of_hits(TriangleTest::Watertight);
}

/// The fast (Moller-Trumbore) triangle test, chosen for the launch, in the triangle BVH and
/// among programmable geometry: the same launches bit for bit. Its distances and
/// barycentrics differ from the watertight test's in their last bits, which the uvs show.
#[test]
fn the_fast_triangle_test_matches_the_interpreter_bit_for_bit() {
    if spirv().is_none() {
        return;
    }
    let fast = attributes_of_hits(TriangleTest::Fast);
    let watertight = attributes_of_hits(TriangleTest::Watertight);
    assert_ne!(fast, watertight, "the two tests give the same barycentrics");
}

/// [`interpolated_normals_and_uvs_match_the_interpreter_bit_for_bit`]'s launches with
/// triangle test `test`, compared; returns the output buffers of both groups.
fn attributes_of_hits(test: TriangleTest) -> Vec<Vec<u8>> {
    let src = include_str!("attrs.rtx");
    let mut all = Vec::new();
    for mixed in [false, true] {
        let module = if mixed {
            // The plate's programs joined to the attribute writer's.
            let both = format!("{src}\n{}", include_str!("plate.rtx"));
            rtx_reader::parse_and_verify(&both).unwrap_or_else(|e| panic!("{e:?}"))
        } else {
            rtx_reader::parse_and_verify(src).unwrap()
        };
        let mut ctx = Context::new(module);
        ctx.config.precision.triangles = test;
        entry(&mut ctx, "rg", None);
        let ch = ctx.program("ch").unwrap();
        let m = ctx.create_material("m");
        ctx.set_closest_hit(m, 0, Some(ch)).unwrap();
        let quad = TriangleMesh {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.1],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, -0.1],
            ],
            indices: vec![[0, 1, 2], [0, 2, 3]],
            material_indices: None,
            normals: Some(vec![
                [0.0, 0.0, 1.0],
                [1.0, 0.0, 1.0],
                [0.3, -0.7, 1.0],
                [0.0, 0.0, 0.0],
            ]),
            uvs: Some(vec![[0.0, 0.0], [2.0, 0.1], [2.0, 2.0], [-0.3, 2.0]]),
        };
        let floor = TriangleMesh {
            vertices: vec![[-1.0, -1.0, -0.5], [3.0, -1.0, -0.4], [-1.0, 3.0, -0.6]],
            indices: vec![[0, 1, 2]],
            material_indices: None,
            normals: None,
            uvs: None,
        };
        let q = ctx.create_triangles("quad", quad).unwrap();
        let f = ctx.create_triangles("floor", floor).unwrap();
        let mut children = vec![
            ctx.create_instance("quad", q, vec![m]).unwrap(),
            ctx.create_instance("floor", f, vec![m]).unwrap(),
        ];
        if mixed {
            let bounds = ctx.program("plate_bounds").unwrap();
            let isect = ctx.program("plate_intersect").unwrap();
            let g = ctx.create_geometry("plate", 1, bounds, isect).unwrap();
            let plate_m = ctx.create_material("plate");
            let hit = ctx.program("plate_hit").unwrap();
            ctx.set_closest_hit(plate_m, 0, Some(hit)).unwrap();
            children.push(ctx.create_instance("plate", g, vec![plate_m]).unwrap());
        }
        let acc = ctx.create_acceleration(BuildQuality::Sah);
        let gg = ctx.create_geometry_group("gg", children, acc).unwrap();
        ctx.set(Object::Context, "top", gg).unwrap();
        let n = 64;
        let mut outs = Vec::new();
        for (name, comps) in [("uvs", 2), ("normals", 3), ("geometric", 3)] {
            let b = ctx
                .create_buffer(Type::Vector(ScalarType::F32, comps), &[n])
                .unwrap();
            ctx.set(Object::Context, name, b).unwrap();
            outs.push(b);
        }
        compare(&mut ctx, &outs, &[n]);
        all.extend(outs.iter().map(|b| ctx.buffer(*b).map().clone()));
    }
    all
}

/// f64 rays (`trace.f64`, and `trace.f32` in a launch of f64 rays) at the extremes, against
/// the interpreter bit for bit, and the same launch of f32 rays, where the `trace.f32` rays
/// stay f32 beside the f64 ones: a grid of squares 10^6 from the origin (so f64 distances differ from f32 ones), with
/// rays straight down and at 45 degrees exactly through its shared edges and vertices (the
/// ownership rule: one hit each), rays from origins that are not f32 values, rays parallel
/// to the grid in its plane and along box faces (0 x infinity in the slab test), zero and
/// infinite directions, NaN components, empty and one-point intervals, copies of triangles
/// (equal distances), and an any hit program that ignores every fifth primitive and records
/// the order it is offered them in. Once in a triangle group (the triangle BVH), once in a
/// group that mixes the grid with a programmable plate (box nodes, whose binary tree f64
/// rays walk, testing the grid's triangles in its leaves).
#[test]
fn f64_rays_at_the_extremes_match_the_interpreter_bit_for_bit() {
    if spirv().is_none() {
        return;
    }
    let mut triangles = Vec::new();
    for rays in [RayPrecision::F64, RayPrecision::F32] {
        triangles.push(f64_rays_at_the_extremes(false, rays));
        let mixed = f64_rays_at_the_extremes(true, rays);
        assert_ne!(triangles.last(), Some(&mixed), "the plate changed nothing");
    }
    assert_ne!(
        triangles[0], triangles[1],
        "the f32 rays of a launch of f32 rays were traced in f64"
    );
}

/// The launch of [`f64_rays_at_the_extremes_match_the_interpreter_bit_for_bit`], with the
/// plate among the triangles or not, compared; returns its output buffers.
fn f64_rays_at_the_extremes(mixed: bool, rays: RayPrecision) -> Vec<Vec<u8>> {
    let module = rtx_reader::parse_and_verify(include_str!("f64rays.rtx")).unwrap();
    let mut ctx = Context::new(module);
    ctx.config.precision.rays = rays;
    entry(&mut ctx, "rg", None);
    let m = ctx.create_material("m");
    let ch = ctx.program("ch").unwrap();
    let ah = ctx.program("ah").unwrap();
    ctx.set_closest_hit(m, 0, Some(ch)).unwrap();
    ctx.set_any_hit(m, 0, Some(ah)).unwrap();
    let miss = ctx.program("miss").unwrap();
    ctx.set_miss(0, Some(miss)).unwrap();
    let far = 1.0e6f32;
    let mut grid = TriangleMesh::default();
    for i in 0..6 {
        for j in 0..6 {
            let (x, y) = (far + i as f32 * 0.5, far + j as f32 * 0.5);
            let b = grid.vertices.len() as u32;
            let z = 0.125 * ((i + j) % 3) as f32;
            grid.vertices.extend([
                [x, y, z],
                [x + 0.5, y, z],
                [x + 0.5, y + 0.5, z],
                [x, y + 0.5, z],
            ]);
            grid.indices.extend([[b, b + 1, b + 2], [b, b + 2, b + 3]]);
        }
    }
    // Copies of some triangles: hits at exactly equal distances, which go to the lowest
    // primitive whatever order the traversal meets them in (the kernels' tie rule).
    for k in [3, 8, 16, 17, 29, 40, 41, 55, 63, 70] {
        let t = grid.indices[k];
        grid.indices.push(t);
        grid.indices.insert(k / 2, t);
    }
    let g = ctx.create_triangles("grid", grid).unwrap();
    let mut children = vec![ctx.create_instance("grid", g, vec![m]).unwrap()];
    if mixed {
        let bounds = ctx.program("plate64_bounds").unwrap();
        let isect = ctx.program("plate64").unwrap();
        let plate = ctx.create_geometry("plate", 1, bounds, isect).unwrap();
        children.push(ctx.create_instance("plate", plate, vec![m]).unwrap());
    }
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", children, acc).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();

    let f = far as f64;
    let inf = f64::INFINITY;
    // (origin, tmin, direction, tmax)
    let mut rays: Vec<([f64; 3], f64, [f64; 3], f64)> = Vec::new();
    for i in 0..=12 {
        for j in 0..=12 {
            let p = [f + i as f64 * 0.25, f + j as f64 * 0.25];
            rays.push(([p[0], p[1], 4.0], 0.0, [0.0, 0.0, -1.0], inf));
            rays.push(([p[0] - 4.0, p[1], 4.0], 0.0, [1.0, 0.0, -1.0], inf));
            rays.push(([p[0] + 3.0, p[1] - 3.0, 3.0], 0.0, [-1.0, 1.0, -1.0], inf));
        }
    }
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..200 {
        let o = [
            f + 3.0 * rnd() - 0.1,
            f + 3.0 * rnd() - 0.1,
            1.0 + 2.0 * rnd(),
        ];
        let d = [rnd() - 0.5, rnd() - 0.5, -0.2 - rnd()];
        rays.push((o, 1e-3 * rnd(), d, inf));
    }
    let nan = f64::NAN;
    let c = [f + 1.0, f + 1.0];
    rays.extend([
        // In the plane of the lowest squares, parallel to them, and along a box face.
        ([f - 1.0, c[1], 0.0], 0.0, [1.0, 0.0, 0.0], inf),
        ([f - 1.0, f, 0.125], 0.0, [1.0, 0.0, 0.0], inf),
        ([f, f - 1.0, 0.25], 0.0, [0.0, 1.0, 0.0], inf),
        // Zero, infinite and NaN directions; NaN origins and intervals.
        ([c[0], c[1], 1.0], 0.0, [0.0, 0.0, 0.0], inf),
        ([c[0], c[1], 1.0], 0.0, [0.0, 0.0, -inf], inf),
        ([c[0], c[1], 1.0], 0.0, [nan, 0.0, -1.0], inf),
        ([nan, c[1], 1.0], 0.0, [0.0, 0.0, -1.0], inf),
        ([c[0], c[1], 1.0], nan, [0.0, 0.0, -1.0], inf),
        ([c[0], c[1], 1.0], 0.0, [0.0, 0.0, -1.0], nan),
        // Empty, one-point and exactly-ending intervals.
        ([c[0], c[1], 1.0], 2.0, [0.0, 0.0, -1.0], 1.0),
        ([c[0] + 0.1, c[1] + 0.1, 1.0], 1.0, [0.0, 0.0, -1.0], 1.0),
        ([c[0] + 0.1, c[1] + 0.1, 1.0], 0.0, [0.0, 0.0, -1.0], 0.875),
        (
            [c[0] + 0.1, c[1] + 0.1, 1.0],
            0.0,
            [0.0, 0.0, -1.0],
            0.874_999_999_999,
        ),
        // Huge origins and directions.
        ([c[0], c[1], 1e300], 0.0, [0.0, 0.0, -1.0], inf),
        ([c[0], c[1], 1.0], 0.0, [1e-300, 1e-300, -1e-300], inf),
    ]);
    let n = rays.len() as u32;
    let words: Vec<f64> = rays
        .iter()
        .flat_map(|(o, tmin, d, tmax)| [o[0], o[1], o[2], *tmin, d[0], d[1], d[2], *tmax])
        .collect();
    let f64x4 = Type::Vector(ScalarType::F64, 4);
    let input = ctx.create_buffer(f64x4, &[2 * n]).unwrap();
    let bytes: Vec<u8> = words.iter().flat_map(|x| x.to_le_bytes()).collect();
    ctx.buffer(input).map_mut().copy_from_slice(&bytes);
    ctx.set(Object::Context, "rays", input).unwrap();
    let mut outs = Vec::new();
    for (name, ty) in [
        ("hits", f64x4),
        ("reads", f64x4),
        ("orders", Type::Scalar(ScalarType::U32)),
    ] {
        let b = ctx.create_buffer(ty, &[n]).unwrap();
        ctx.set(Object::Context, name, b).unwrap();
        outs.push(b);
    }
    compare(&mut ctx, &outs, &[n]);
    // What the launch found: hits at distances that are not f32 values, and misses.
    let hits: Vec<f64> = ctx
        .buffer(outs[0])
        .map()
        .chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let found = hits.chunks(4).filter(|h| h[0] >= 0.0).count();
    let fine = hits
        .chunks(4)
        .filter(|h| h[0] >= 0.0 && (h[0] as f32) as f64 != h[0])
        .count();
    eprintln!("{found} hits of {n} rays, {fine} at distances finer than f32");
    assert!(
        found > n as usize / 2 && fine > 40,
        "{found} hits, {fine} fine"
    );
    outs.iter().map(|b| ctx.buffer(*b).map().clone()).collect()
}

/// `atom.add.f32` (a compare-and-swap loop in the shader) from 64 launch indices at once:
/// exact sums, an infinity, a NaN (canonical), signed zeros, an exchange, and an index past
/// the end (the exception), against the interpreter bit for bit.
#[test]
fn f32_atomic_adds_match_the_interpreter() {
    let v = rtx_reader::parse_and_verify(include_str!("atomic_f32.rtx")).unwrap();
    let mut ctx = Context::new(v);
    entry(&mut ctx, "main", None);
    let sums = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[8])
        .unwrap();
    let init = [0.0f32, 0.5, -1.0, 1e6, 0.0, 0.0, -0.0, 7.0];
    ctx.buffer(sums).write_f32s(&init).unwrap();
    ctx.set(Object::Context, "sums", sums).unwrap();
    compare(&mut ctx, &[sums], &[64]);
    if spirv().is_some() {
        let got = ctx.buffer(sums).to_f32s();
        assert_eq!(
            got[0],
            (0..64)
                .filter(|i| i % 4 == 0)
                .map(|i| i as f32 * 0.25)
                .sum()
        );
        assert!(got[4].is_infinite() && got[5].is_nan(), "{got:?}");
    }
}

/// 64-bit atomics (`shaderBufferInt64Atomics`, through a 64-bit view of each buffer they
/// update): add, signed and unsigned min and max on shared counters past 32 bits, exch and
/// cas on per-index slots with their old values, and an index past the end, against the
/// interpreter bit for bit.
#[test]
fn sixty_four_bit_atomics_match_the_interpreter() {
    let v = rtx_reader::parse_and_verify(include_str!("atomic64.rtx")).unwrap();
    let mut ctx = Context::new(v);
    entry(&mut ctx, "main", None);
    let n = 48u32;
    let u64t = Type::Scalar(ScalarType::U64);
    let counts = ctx.create_buffer(u64t, &[5]).unwrap();
    let mut init = vec![0u8; 40];
    init[32..].copy_from_slice(&u64::MAX.to_le_bytes());
    ctx.buffer(counts).map_mut().copy_from_slice(&init);
    let lows = ctx
        .create_buffer(Type::Scalar(ScalarType::I64), &[4])
        .unwrap();
    let slots = ctx.create_buffer(u64t, &[n]).unwrap();
    let olds = ctx
        .create_buffer(Type::Vector(ScalarType::U64, 2), &[n])
        .unwrap();
    for (name, b) in [
        ("counts", counts),
        ("lows", lows),
        ("slots", slots),
        ("olds", olds),
    ] {
        ctx.set(Object::Context, name, b).unwrap();
    }
    compare(&mut ctx, &[counts, lows, slots, olds], &[n]);
}
