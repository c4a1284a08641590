//! The JIT against the interpreter: the same launches through `Context::launch` and
//! `rtx_jit::launch` must leave every buffer bit-identical. Program kinds beyond plain ray
//! generation and closest hit are in `program_kinds.rs`, launches that trace through any hit
//! and intersection programs, transforms and occlusion tests in `traces.rs`, buffer access
//! (compiled loads and stores, predicates, buffers bound more than once) in `buffers.rs`.

use rtx_host::*;
use rtx_interp::{Interp, Launch};
use rtx_ir::{ScalarType, Type};

mod common;
use common::*;

#[test]
fn arithmetic_matches_the_interpreter_bit_for_bit() {
    let module = rtx_reader::parse_and_verify(include_str!("arith.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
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
    for (name, ty) in [
        ("fout", f4()),
        ("fout2", f4()),
        ("fout3", f4()),
        ("fout4", f4()),
        ("fout5", f4()),
        ("iout", Type::Vector(ScalarType::U32, 4)),
        ("sout", Type::Vector(ScalarType::I32, 4)),
    ] {
        let b = ctx.create_buffer(ty, &[n]).unwrap();
        ctx.set(Object::Context, name, b).unwrap();
        outs.push(b);
    }
    ctx.set(Object::Context, "src", src).unwrap();
    ctx.set(Object::Context, "scale", Value::f32x3([0.5, -2.0, 3.0]))
        .unwrap();
    ctx.set(Object::Context, "bias", Value::S(Scalar::U32(0xFFFF_FFF0)))
        .unwrap();
    ctx.set(Object::Context, "flip", Value::S(Scalar::Pred(true)))
        .unwrap();
    compare(&mut ctx, &outs, &[n]);
    ctx.set(Object::Context, "flip", Value::S(Scalar::Pred(false)))
        .unwrap();
    compare(&mut ctx, &outs, &[n]);
}

/// 64-bit arithmetic, comparisons and conversions on edge cases of each type: every
/// input pair is read as f64, i64 and u64 (`arith64.rtx`).
#[test]
fn arithmetic_of_64_bit_types_matches_the_interpreter_bit_for_bit() {
    let module = rtx_reader::parse_and_verify(include_str!("arith64.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let f = |x: f64| x.to_bits();
    let interesting: Vec<u64> = vec![
        0,
        1,
        u64::MAX,
        1 << 63,
        i64::MAX as u64,
        f(1.5),
        f(-2.25),
        f(0.1),
        f(-0.0),
        f(f64::NAN),
        0xfff8_0000_0000_0001,
        f(f64::INFINITY),
        f(f64::NEG_INFINITY),
        f(1e-310),
        f(1e300),
        f(9.3e18),
        f(-9.3e18),
        f(4294967296.5),
        f(-2147483648.7),
        f(2.0),
        63,
        64,
        65,
        0x8000_0000,
        0xffff_ffff,
        0x1_0000_0001,
        (-1i64) as u64 - 5,
    ];
    let mut pairs = Vec::new();
    for (k, a) in interesting.iter().enumerate() {
        for b in [
            interesting[(k * 7 + 3) % interesting.len()],
            *a,
            0,
            interesting[k / 2],
        ] {
            pairs.extend([*a, b]);
        }
    }
    let n = (pairs.len() / 2) as u32;
    let src = ctx
        .create_buffer(Type::Vector(ScalarType::U64, 2), &[n])
        .unwrap();
    let bytes: Vec<u8> = pairs.iter().flat_map(|w| w.to_le_bytes()).collect();
    ctx.buffer(src).map_mut().copy_from_slice(&bytes);
    let columns = 101;
    let out = ctx
        .create_buffer(Type::Scalar(ScalarType::U64), &[columns, n])
        .unwrap();
    ctx.set(Object::Context, "src", src).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "scale", Value::S(Scalar::F64(-3.75)))
        .unwrap();
    ctx.set(
        Object::Context,
        "offset",
        Value::S(Scalar::I64(i64::MIN + 3)),
    )
    .unwrap();
    compare(&mut ctx, &[src, out], &[n]);
    // Every column was written: the interpreter's result has no word left at its initial
    // zero in a column that can never be zero (columns 18 to 35, the comparisons' 1 or 2).
    let got = ctx.buffer(out).map().clone();
    let cmp_col = |c: usize, i: usize| {
        u64::from_le_bytes(
            got[8 * (i * columns as usize + c)..][..8]
                .try_into()
                .unwrap(),
        )
    };
    assert!((0..n as usize).all(|i| (18..36).all(|c| matches!(cmp_col(c, i), 1 | 2))));
}

#[test]
fn divergent_loops_and_branches_reconverge_and_exceptions_reach_the_program() {
    let module = rtx_reader::parse_and_verify(include_str!("control.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    let rec = ctx.program("record").unwrap();
    ctx.add_entry(main, Some(rec)).unwrap();
    let u2 = Type::Vector(ScalarType::U32, 2);
    let out = ctx.create_buffer(u2, &[7, 3]).unwrap();
    // `small` has 6 elements: lanes with x = 6 store out of range.
    let small = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[6])
        .unwrap();
    let codes = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[7, 3])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "small", small).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    compare(&mut ctx, &[out, small, codes], &[7, 3]);
    // The exception lanes are exactly x = 6: code 2, index 6.
    for y in 0..3 {
        let c = ctx.buffer_get(codes, [6, y, 0]).unwrap();
        assert_eq!(c.lanes()[0], Scalar::U32(2));
        assert_eq!(c.lanes()[1], Scalar::U32(6));
        assert_eq!(
            ctx.buffer_get(codes, [5, y, 0]).unwrap().lanes()[0],
            Scalar::U32(0)
        );
    }
    // Grids that are not a multiple of the lane group, and a single launch index.
    compare(&mut ctx, &[out, small, codes], &[7, 2]);
    compare(&mut ctx, &[out, small, codes], &[1]);
}

/// A million launch indices of divergent loops: the JIT's buffers equal the interpreter's
/// (the assertion); it also prints both times, which no test asserts (run with
/// `cargo test --release -p rtx-jit -- --ignored --nocapture`).
#[test]
#[ignore]
fn speed_of_the_jit_against_the_interpreter() {
    let module = rtx_reader::parse_and_verify(include_str!("control.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    let rec = ctx.program("record").unwrap();
    ctx.add_entry(main, Some(rec)).unwrap();
    let (w, h) = (5u32, 200_000u32);
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 2), &[w, h])
        .unwrap();
    let small = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[6])
        .unwrap();
    let codes = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[w, h])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "small", small).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    let t = std::time::Instant::now();
    ctx.launch(0, &[w, h]).unwrap();
    let interp = t.elapsed();
    let want: Vec<Vec<u8>> = [out, small, codes]
        .iter()
        .map(|b| std::mem::take(&mut *ctx.buffer(*b).map_mut()))
        .collect();
    for (b, w) in [out, small, codes].iter().zip(&want) {
        *ctx.buffer(*b).map_mut() = vec![0; w.len()];
    }
    let t = std::time::Instant::now();
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[w, h]).unwrap();
    let compile = report.compile;
    let jit = t.elapsed();
    for (k, (b, w)) in [out, small, codes].iter().zip(&want).enumerate() {
        assert!(*ctx.buffer(*b).map() == *w, "buffer {k} differs on the JIT");
    }
    eprintln!(
        "{} launch indices: interpreter {:.3} s, JIT {:.3} s including {:.2} ms compile: {:.1}x",
        w * h,
        interp.as_secs_f64(),
        jit.as_secs_f64(),
        compile.as_secs_f64() * 1e3,
        interp.as_secs_f64() / jit.as_secs_f64()
    );
}

#[test]
fn integer_edges_and_throw_match_the_interpreter() {
    let module = rtx_reader::parse_and_verify(include_str!("intops.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    let rec = ctx.program("record").unwrap();
    ctx.add_entry(main, Some(rec)).unwrap();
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
    let words: Vec<u32> = pairs.iter().flatten().map(|x| *x as u32).collect();
    ctx.buffer(src).write_u32s(&words).unwrap();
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
    let codes = bufs[3];
    assert_eq!(
        ctx.buffer_get(codes, [8, 0, 0]).unwrap().lanes()[0],
        Scalar::U32(1100)
    );
    assert_eq!(
        ctx.buffer_get(codes, [9, 0, 0]).unwrap().lanes(),
        &[Scalar::U32(3), Scalar::U32(7)]
    );
}

#[test]
fn structs_and_buffers_of_structs_match_the_interpreter() {
    let module = rtx_reader::parse_and_verify(include_str!("structs.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let elem = ctx.module().parse_type("Elem").unwrap();
    let n = 11;
    let cells = ctx.create_buffer(elem, &[n]).unwrap();
    let words: Vec<u32> = (0..n)
        .flat_map(|i| {
            [
                (i as f32 * 0.5).to_bits(),
                (1.0 - i as f32).to_bits(),
                100 + i,
            ]
        })
        .collect();
    ctx.buffer(cells).write_u32s(&words).unwrap();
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
fn atomics_and_textures_match_the_interpreter() {
    let module = rtx_reader::parse_and_verify(include_str!("atomics.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let n = 13;
    let u = Type::Scalar(ScalarType::U32);
    let counts = ctx.create_buffer(u, &[4]).unwrap();
    let lows = ctx
        .create_buffer(Type::Scalar(ScalarType::I32), &[3])
        .unwrap();
    let sums = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[3])
        .unwrap();
    let slots = ctx.create_buffer(u, &[n]).unwrap();
    ctx.buffer(slots)
        .write_u32s(&(0..n).map(|i| i * 10).collect::<Vec<_>>())
        .unwrap();
    let olds = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 2), &[n])
        .unwrap();
    let samples = ctx.create_buffer(f4(), &[n]).unwrap();
    let texels = ctx.create_buffer(f4(), &[4, 3]).unwrap();
    let data: Vec<f32> = (0..12)
        .flat_map(|i| [i as f32, (i * i) as f32 * 0.1, -(i as f32), 1.0])
        .collect();
    ctx.buffer(texels).write_f32s(&data).unwrap();
    let mut s = TextureSampler::new(texels);
    s.filter = Filter::Linear;
    s.wrap = [Wrap::Mirror; 3];
    let tex = ctx.create_texture(s).unwrap();
    for (name, b) in [
        ("counts", counts),
        ("lows", lows),
        ("sums", sums),
        ("slots", slots),
        ("olds", olds),
        ("samples", samples),
    ] {
        ctx.set(Object::Context, name, b).unwrap();
    }
    ctx.set(Object::Context, "image", tex).unwrap();
    ctx.set(Object::Context, "scale", Value::S(Scalar::F32(0.6)))
        .unwrap();
    compare(&mut ctx, &[counts, lows, sums, slots, olds, samples], &[n]);
}

/// The compile cache: a second launch compiles nothing, a new variable value neither (and
/// is seen), and a Transform node recompiles the programs whose `xform` it changes.
#[test]
fn the_cache_compiles_each_program_once_per_specialisation() {
    let (mut ctx, bufs) = nested_context();
    let cache = rtx_jit::Cache::new();
    rtx_jit::launch_with(&mut ctx, 0, &[9], &cache).unwrap();
    let first = cache.events();
    assert!(first.iter().all(|e| e.reason == "first use"), "{first:?}");
    let names: Vec<&str> = first.iter().map(|e| e.program.as_str()).collect();
    // In the plan's order: ray generation, its exception program, the miss programs,
    // then the hit programs.
    assert_eq!(names, ["rg", "ex", "sky", "forever", "shade"]);

    let m = rtx_host::MaterialHandle(0);
    ctx.set(Object::Material(m), "base", Value::f32x3([0.125, 0.5, 0.5]))
        .unwrap();
    rtx_jit::launch_with(&mut ctx, 0, &[9], &cache).unwrap();
    assert_eq!(cache.events().len(), first.len());
    assert_eq!(cache.hits(), first.len() as u64);
    let jit = ctx.buffer(bufs[0]).map().clone();
    ctx.launch(0, &[9]).unwrap();
    assert!(
        *ctx.buffer(bufs[0]).map() == jit,
        "the new value was not seen"
    );
    // Put the geometry under a transform: every program is compiled again, saying why.
    let gg = match ctx.get(Object::Context, "top") {
        Some(Binding::Value(Value::Node(n))) => NodeHandle(*n),
        other => panic!("{other:?}"),
    };
    let xf = ctx
        .create_transform("lift", Matrix::translation([0.0, 0.0, 0.0]), Some(gg))
        .unwrap();
    ctx.set(Object::Context, "top", xf).unwrap();
    rtx_jit::launch_with(&mut ctx, 0, &[9], &cache).unwrap();
    let again = &cache.events()[first.len()..];
    assert_eq!(again.len(), first.len());
    assert!(
        again
            .iter()
            .all(|e| e.reason.contains("now has Transform nodes")),
        "{again:?}"
    );
}

/// `sin`, `cos`, `exp`, `log`, `pow` (host calls into Rust's f32 functions) and `rsqrt` on
/// ordinary and special values, scalars and vectors; a sin and a cos of one register, in
/// either order, answered by one call (`codegen/fuse.rs`).
#[test]
fn transcendental_functions_match_the_interpreter() {
    let src = "buffer x: f32, 1d, read\nbuffer out: f32x4, 1d, write\n\
raygen @main {\n    reg %i: u32\n    reg %j: u32\n    reg %a: f32\n    reg %b: f32\n    reg %v: f32x2\n    reg %w: f32x2\n    reg %r: f32x4\n    reg %s: f32\n\
entry:\n    %i = sreg.u32 launch_index\n    %a = ld.buf.f32 x, %i\n    %j = add.u32 %i, 1\n    %j = rem.u32 %j, 12\n    %b = ld.buf.f32 x, %j\n\
    %s = sin.f32 %a\n    %r = splat.f32x4 %s\n    %s = cos.f32 %a\n    %r = insert.f32x4 %r, 1, %s\n    %s = exp.f32 %a\n    %r = insert.f32x4 %r, 2, %s\n    %s = log.f32 %a\n    %r = insert.f32x4 %r, 3, %s\n\
    st.buf.f32x4 out, %i, %r\n    %j = add.u32 %i, 12\n    %v = vec.f32x2 %a, %b\n    %w = vec.f32x2 %b, %a\n    %v = pow.f32x2 %v, %w\n    %s = rsqrt.f32 %a\n    %r = swizzle.f32x2 %v, xyxy\n    %r = insert.f32x4 %r, 2, %s\n\
    %w = vec.f32x2 %b, %a\n    %v = cos.f32x2 %w\n    %w = sin.f32x2 %w\n    %s = extract.f32x2 %w, 1\n    %r = insert.f32x4 %r, 3, %s\n    st.buf.f32x4 out, %j, %r\n\
    %j = add.u32 %i, 24\n    %r = swizzle.f32x2 %v, xyxy\n    %s = extract.f32x2 %w, 0\n    %r = insert.f32x4 %r, 2, %s\n    %b = add.f32 %b, 1.0\n    %s = cos.f32 %b\n    %r = insert.f32x4 %r, 3, %s\n    st.buf.f32x4 out, %j, %r\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let x = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[12])
        .unwrap();
    let vals = [
        0.0f32,
        -0.0,
        1.0,
        -1.5,
        std::f32::consts::PI,
        100.0,
        1e-30,
        -88.5,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        0.5,
    ];
    for (k, v) in vals.iter().enumerate() {
        ctx.buffer_set(x, [k as u32, 0, 0], &Value::S(Scalar::F32(*v)))
            .unwrap();
    }
    ctx.set(Object::Context, "x", x).unwrap();
    let out = ctx.create_buffer(f4(), &[36]).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[out], &[12]);
}

/// `printf` lines (scalars, vectors, predicates, nodes) are the interpreter's, for every
/// launch index and for the one the filter names.
#[test]
fn printf_prints_what_the_interpreter_prints() {
    let src = "variable top: node\nraygen @main {\n    reg %i: u32x2\n    reg %x: u32\n    reg %f: f32\n    reg %v: f32x3\n    reg %p: pred\n    reg %n: node\n\
entry:\n    %i = sreg.u32x2 launch_index\n    %x = extract.u32x2 %i, 0\n    %f = cvt.f32.u32 %x\n    %f = div.f32 %f, 3.0\n    %v = vec.f32x3 %f, -0.0, inf\n    %p = lt.u32 %x, 2\n    %n = ld.var.node top\n\
    printf \"lane {} f={} v={} p={} n={}\", %i, %f, %v, %p, %n\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let acc = ctx.create_acceleration(BuildQuality::None);
    let g = ctx.create_group("g", vec![], acc).unwrap();
    ctx.set(Object::Context, "top", g).unwrap();
    let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let sink = lines.clone();
    ctx.config.print = Some(std::sync::Arc::new(move |l: &str| {
        sink.lock().unwrap().push(l.to_string())
    }));
    for filter in [
        rtx_interp::PrintFilter::All,
        rtx_interp::PrintFilter::Index([3, 1, 0]),
        rtx_interp::PrintFilter::Off,
    ] {
        ctx.config.interp.printf = filter;
        let take = || {
            let mut v = std::mem::take(&mut *lines.lock().unwrap());
            v.sort();
            v
        };
        ctx.launch(0, &[5, 3]).unwrap();
        let want = take();
        for schedule in [
            rtx_jit::Schedule::Recursive,
            rtx_jit::Schedule::Regroup { tile: 16 },
        ] {
            let opts = rtx_jit::LaunchOptions { schedule };
            rtx_jit::launch_opts(&mut ctx, 0, &[5, 3], &rtx_jit::Cache::new(), &opts).unwrap();
            assert_eq!(take(), want, "{filter:?} {schedule:?}");
        }
        match filter {
            rtx_interp::PrintFilter::All => assert_eq!(want.len(), 15),
            rtx_interp::PrintFilter::Index(_) => {
                assert_eq!(
                    want,
                    ["lane <3, 1> f=1.0 v=<1.0, -0.0, inf> p=false n=node(0)"]
                )
            }
            rtx_interp::PrintFilter::Off => assert!(want.is_empty()),
        }
    }
}

/// A runaway loop fails the launch at the first lane group out of fuel, as the
/// interpreter fails at the first launch index: the other groups do not run theirs out
/// too (a 64x64 launch once took 15 s to fail instead of under one).
#[test]
fn a_runaway_loop_stops_the_launch_at_the_first_group_out_of_fuel() {
    let src = "buffer started: u32, 1d, read_write\n\nraygen @spin {\n    reg %o: u32\nentry:\n    %o = atom.add.u32 started, 0, 1\n    bra spin\nspin:\n    bra spin\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap();
    let mut ctx = Context::new(module);
    let spin = ctx.program("spin").unwrap();
    ctx.add_entry(spin, None).unwrap();
    let started = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[1])
        .unwrap();
    ctx.set(Object::Context, "started", started).unwrap();
    ctx.config.interp.fuel = 20_000;
    ctx.config.threads = Some(1);
    let count = |ctx: &Context| ctx.buffer_get(started, [0, 0, 0]).unwrap().lanes()[0];
    let Err(e) = ctx.launch(0, &[64, 64]) else {
        panic!("the interpreter ran out of fuel")
    };
    assert!(e.to_string().contains("out of fuel"), "{e}");
    assert_eq!(
        count(&ctx),
        Scalar::U32(1),
        "the interpreter stops at index 0"
    );
    for schedule in [rtx_jit::Schedule::Recursive, rtx_jit::Schedule::LaneGroups] {
        ctx.buffer(started).map_mut().fill(0);
        let Err(e) = rtx_jit::launch_opts(
            &mut ctx,
            0,
            &[64, 64],
            &rtx_jit::Cache::new(),
            &rtx_jit::LaunchOptions { schedule },
        ) else {
            panic!("{schedule:?}: the JIT ran out of fuel")
        };
        assert!(e.0.contains("out of fuel"), "{schedule:?}: {e:?}");
        // One thread: the first group of 8 lanes runs out, and no group after it starts.
        assert_eq!(count(&ctx), Scalar::U32(8), "{schedule:?}");
    }
}

/// With unbounded fuel a runaway loop still stops: at the launch's time limit, with the
/// same message from the interpreter and every JIT schedule, naming the program.
#[test]
fn a_launch_past_its_time_limit_stops_and_names_the_program() {
    let src = "struct P {\n    x: u32,\n}\n\nray_type r = 0, P\nvariable top: node\n\nraygen @cam {\n    reg %t: node\n    reg %p: P\nentry:\n    %t = ld.var.node top\n    %p = zero.P\n    trace.f32 %t, <0.0, 0.0, 0.0>, <0.0, 0.0, 1.0>, r, 0.0, inf, %p\n    ret\n}\n\nmiss @spin payload P {\nentry:\n    bra entry\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap();
    let mut ctx = Context::new(module);
    let cam = ctx.program("cam").unwrap();
    ctx.add_entry(cam, None).unwrap();
    let spin = ctx.program("spin").unwrap();
    ctx.set_miss(0, Some(spin)).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let g = ctx.create_group("empty", vec![], a).unwrap();
    ctx.set(Object::Context, "top", g).unwrap();
    ctx.config.interp.fuel = u64::MAX;
    ctx.config.interp.time_limit = Some(std::time::Duration::from_millis(200));
    let want = "time limit of 0.2 s exceeded while @spin was running";
    let Err(e) = ctx.launch(0, &[16, 4]) else {
        panic!("the interpreter stopped")
    };
    assert!(e.to_string().contains(want), "{e}");
    for schedule in [
        rtx_jit::Schedule::Recursive,
        rtx_jit::Schedule::LaneGroups,
        rtx_jit::Schedule::Regroup { tile: 16 },
    ] {
        let Err(e) = rtx_jit::launch_opts(
            &mut ctx,
            0,
            &[16, 4],
            &rtx_jit::Cache::new(),
            &rtx_jit::LaunchOptions { schedule },
        ) else {
            panic!("{schedule:?}: the JIT stopped")
        };
        assert!(e.0.contains(want), "{schedule:?}: {}", e.0);
    }
}

/// NaN bits are a rule, not an accident of operand order (found by the differential
/// fuzzer: `length` of a vector holding the NaN 0xffc00001 gave 0x7fc00000 on the
/// interpreter and 0xffc00001 on the JIT). Checked against the constants of
/// `ir-spec/semantics.md`, on every executor.
#[test]
fn nan_results_are_canonical_and_moves_keep_nan_bits() {
    let module = rtx_reader::parse_and_verify(include_str!("nan.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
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
    let words = |b| words(&ctx.buffer(b).map().clone());
    // add both ways, length, fma: the canonical NaN.
    assert!(
        words(out).iter().all(|&w| w == 0x7fc0_0000),
        "{:x?}",
        words(out)
    );
    let kept = words(kept);
    for (k, [a, b]) in pairs.iter().enumerate() {
        let b_nan = f32::from_bits(*b).is_nan();
        assert_eq!(kept[4 * k], a ^ 0x8000_0000, "neg flips the sign bit only");
        assert_eq!(kept[4 * k + 1], b & 0x7fff_ffff, "abs clears it");
        assert_eq!(
            kept[4 * k + 2],
            *b,
            "min of a NaN is the other operand {b_nan}"
        );
        assert_eq!(kept[4 * k + 3], 0x7fc0_0000, "sqrt computes");
    }
}

/// Comparisons, rounding, atomics' old values and the 3D launch index on both executors,
/// checked against Rust's operators (bugs planted in review passed the suite before: signed
/// `lt` as unsigned, `le` as `lt`, ordered `ne`, `ceil` as `floor`, atomics returning the
/// new value, the z launch index forced to 0).
#[test]
fn comparisons_rounding_atomics_and_the_launch_index_match_rust() {
    let module = rtx_reader::parse_and_verify(include_str!("edges.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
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
    let n = n as usize;
    let want: Vec<u32> = [vec![0; n], vec![5; n]].concat();
    assert_eq!(words(&ctx.buffer(tally).map().clone()), want, "tally");
    let n = n as u32;
    // What the last executor left, against Rust.
    let words = |b| words(&ctx.buffer(b).map().clone());
    let (c, r, o, k, ix, is) = (
        words(cmps),
        words(rounds),
        words(olds),
        words(counters),
        words(index),
        words(ints),
    );
    let bit = |p: bool| p as u32;
    for (x, &[a, b]) in pairs.iter().enumerate() {
        let (sa, sb) = (a as i32, b as i32);
        let (fa, fb) = (f32::from_bits(a), f32::from_bits(b));
        let row = |y: usize| &c[(y * n as usize + x) * 4..][..4];
        assert_eq!(
            row(0),
            [bit(a < b), bit(a <= b), bit(a > b), bit(a >= b)],
            "u32 {a:#x} {b:#x}"
        );
        assert_eq!(
            row(1),
            [bit(sa < sb), bit(sa <= sb), bit(sa > sb), bit(sa >= sb)],
            "i32 {sa} {sb}"
        );
        assert_eq!(
            row(2),
            [bit(fa < fb), bit(fa <= fb), bit(fa > fb), bit(fa >= fb)],
            "f32 {fa} {fb}"
        );
        assert_eq!(
            row(3),
            [bit(a == b), bit(a != b), bit(fa == fb), bit(fa != fb)],
            "eq/ne {fa} {fb}"
        );
        assert_eq!(
            row(4),
            [bit(sa == sb), bit(sa != sb), bit(sa != sb) * u32::MAX, a],
            "i32 eq/ne, pred constants {a:#x} {b:#x}"
        );
        let canon = |v: f32| if v.is_nan() { 0x7fc0_0000 } else { v.to_bits() };
        assert_eq!(
            &r[x * 4..][..4],
            [
                canon(fa.ceil()),
                canon(fa.floor()),
                canon(fb.ceil()),
                canon(fb.floor())
            ],
            "ceil/floor {fa} {fb}"
        );
        assert_eq!(&o[x * 4..][..3], [a, a, a], "atomics return the old value");
        assert_eq!(&k[x * 3..][..3], [a.wrapping_add(b), a.min(b), a.max(b)]);
        let int_row = |y: usize| &is[(y * n as usize + x) * 4..][..4];
        assert_eq!(
            int_row(0),
            [a.min(b), a.max(b), sa.min(sb) as u32, sa.max(sb) as u32],
            "min/max {a:#x} {b:#x}"
        );
        assert_eq!(
            int_row(1),
            [a | b, a & b, a ^ b, sa.wrapping_neg() as u32],
            "bitwise {a:#x} {b:#x}"
        );
    }
    for z in 0..2u32 {
        for x in 0..n {
            let at = ((z * n + x) * 4) as usize;
            assert_eq!(
                &ix[at..at + 4],
                [x, 0, z, n * 10000 + 102],
                "launch index ({x}, 0, {z}) and size"
            );
        }
    }
}

/// `ld.scoped` searches only the scopes it lists, on the JIT as on the host's interpreter:
/// one variable bound on the context, a program, a material and one instance reads
/// differently through each scope set, and each read has its own slot.
#[test]
fn scoped_reads_search_only_their_scopes() {
    let module = rtx_reader::parse_and_verify(include_str!("scoped.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, None).unwrap();
    ctx.set_miss(0, Some(ctx.program("sky").unwrap())).unwrap();
    let shade = ctx.program("shade").unwrap();
    let square = |x0: f32| TriangleMesh {
        vertices: vec![
            [x0, 0.0, 0.0],
            [x0 + 1.0, 0.0, 0.0],
            [x0 + 1.0, 1.0, 0.0],
            [x0, 1.0, 0.0],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    };
    let mat = ctx.create_material("m");
    ctx.set_closest_hit(mat, 0, Some(shade)).unwrap();
    let a = ctx.create_triangles("a", square(0.0)).unwrap();
    let b = ctx.create_triangles("b", square(2.0)).unwrap();
    let ia = ctx.create_instance("a", a, vec![mat]).unwrap();
    let ib = ctx.create_instance("b", b, vec![mat]).unwrap();
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![ia, ib], acc).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    let f = |x: f32| Value::S(Scalar::F32(x));
    ctx.set(Object::Context, "v", f(1.0)).unwrap();
    ctx.set(Object::Program(rg), "v", f(5.0)).unwrap();
    ctx.set(Object::Material(mat), "v", f(2.0)).unwrap();
    ctx.set(Object::Instance(ib), "v", f(3.0)).unwrap();
    let out = ctx.create_buffer(f4(), &[3]).unwrap();
    let gen = ctx.create_buffer(f4(), &[3]).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "gen", gen).unwrap();
    compare(&mut ctx, &[out, gen], &[3]);
    let row = |b, i| -> Vec<f32> {
        let v = ctx.buffer_get(b, [i, 0, 0]).unwrap();
        v.lanes().iter().map(|s| s.as_f64() as f32).collect()
    };
    assert_eq!(
        row(gen, 0),
        [5.0, 1.0, 5.0, 0.0],
        "raygen: program, context, program"
    );
    assert_eq!(
        row(out, 0),
        [2.0, 2.0, 1.0, 1.0],
        "instance a binds nothing"
    );
    assert_eq!(
        row(out, 1),
        [1.0, 1.0, -1.0, -1.0],
        "the miss sees the context"
    );
    assert_eq!(
        row(out, 2),
        [3.0, 2.0, 1.0, 3.0],
        "instance b wins over the material"
    );
}

/// A launch run as two ranges of its grid leaves what the whole launch leaves, on either
/// executor and schedule (exceptions and nested traces included), and a range outside the
/// grid is refused before anything runs.
#[test]
fn a_launch_split_into_ranges_matches_the_whole_launch() {
    let (mut ctx, bufs) = nested_context();
    let init: Vec<Vec<u8>> = bufs.iter().map(|b| ctx.buffer(*b).map().clone()).collect();
    ctx.launch(0, &[9]).unwrap();
    let want: Vec<Vec<u8>> = bufs.iter().map(|b| ctx.buffer(*b).map().clone()).collect();
    let cache = rtx_jit::Cache::new();
    let jit = rtx_jit::Jit::new(&cache, Default::default());
    let regroup = rtx_jit::Jit::new(
        &cache,
        rtx_jit::LaunchOptions {
            schedule: rtx_jit::Schedule::Regroup { tile: 16 },
        },
    );
    let executors: [&dyn Executor; 3] = [&Interp, &jit, &regroup];
    for exec in executors {
        for (b, i) in bufs.iter().zip(&init) {
            ctx.buffer(*b).map_mut().copy_from_slice(i);
        }
        let mut indices = 0;
        for (offset, size) in [(5, 4), (0, 5)] {
            let range = LaunchRange {
                offset: [offset, 0, 0],
                size: [size, 1, 1],
            };
            let st = ctx
                .launch_on(exec, 0, &[9], Some(range), &|_, _| {})
                .unwrap_or_else(|e| panic!("{}: {e}", exec.name()));
            assert_eq!(st.indices, size as u64);
            indices += st.indices;
        }
        assert_eq!(indices, 9);
        for (k, (b, w)) in bufs.iter().zip(&want).enumerate() {
            assert!(
                *ctx.buffer(*b).map() == *w,
                "{}: buffer {k} differs after the two ranges",
                exec.name()
            );
        }
        let outside = LaunchRange {
            offset: [6, 0, 0],
            size: [4, 1, 1],
        };
        let e = ctx
            .launch_on(exec, 0, &[9], Some(outside), &|_, _| {})
            .unwrap_err();
        assert!(e.message.contains("outside the grid [9, 1, 1]"), "{e}");
    }
}

/// Ranges index the whole grid: a 2d range's first index is its offset, x varies fastest,
/// and the position in launch order counts over the grid.
#[test]
fn launch_ranges_enumerate_their_indices_in_launch_order() {
    let r = LaunchRange {
        offset: [2, 1, 0],
        size: [3, 2, 1],
    };
    let all: Vec<[u32; 3]> = (0..r.len()).map(|i| r.index(i)).collect();
    assert_eq!(
        all,
        [
            [2, 1, 0],
            [3, 1, 0],
            [4, 1, 0],
            [2, 2, 0],
            [3, 2, 0],
            [4, 2, 0]
        ]
    );
    assert_eq!(linear_index([3, 2, 0], [5, 4, 1]), 13);
    assert_eq!(linear_index([1, 2, 3], [5, 4, 7]), 3 * 20 + 2 * 5 + 1);
    assert!(r.check([5, 3, 1]).is_ok());
    assert!(r.check([4, 3, 1]).is_err(), "x reaches 5");
    assert!(r.check([5, 2, 1]).is_err(), "y reaches 3");
    let empty = LaunchRange {
        offset: [0; 3],
        size: [0, 1, 1],
    };
    assert!(empty.is_empty() && empty.check([1, 1, 1]).is_err());
}
