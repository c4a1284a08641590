//! The JIT against the interpreter for each program kind and construct beyond plain ray
//! generation: exception, visit, callable and bounds programs, dynamic dispatch, printf of
//! structs, buffer sizes, and how a launch reports and stops (progress, faulting lanes, a
//! new specialisation).

use rtx_host::*;
use rtx_interp::{Interp, Launch};
use rtx_ir::{ScalarType, Type};

mod common;
use common::*;

/// Exception programs run compiled, each lane with its own code and detail, and an
/// exception raised inside one ends the launch with the interpreter's message.
#[test]
fn exception_programs_run_compiled_with_their_code_and_detail() {
    let module = rtx_reader::parse_and_verify(include_str!("exceptions.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, Some(ctx.program("record").unwrap()))
        .unwrap();
    ctx.add_entry(main, Some(ctx.program("rethrow").unwrap()))
        .unwrap();
    let small = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[3])
        .unwrap();
    let codes = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[21])
        .unwrap();
    ctx.set(Object::Context, "small", small).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    compare(&mut ctx, &[codes], &[21]);
    let row = |ctx: &Context, i: u32| -> Vec<u32> {
        let v = ctx.buffer_get(codes, [i, 0, 0]).unwrap();
        v.lanes().iter().map(|s| s.bits() as u32).collect()
    };
    assert_eq!(row(&ctx, 3), [1027, 0, 0, 7], "a user code, no detail");
    let oob = rtx_ir::opcodes::exception_codes::BUFFER_INDEX_OUT_OF_RANGE;
    assert_eq!(
        row(&ctx, 8)[..2],
        [oob, 108],
        "the index read is the detail"
    );
    assert_eq!(row(&ctx, 2), [1, 0, 0, 0], "no exception");
    let (jit, _) = rtx_jit::launch(&mut ctx, 0, &[21]).unwrap();
    assert_eq!(jit.exceptions, 10 + 6);
    // The exception program raises one of its own (index 0's code is a valid index of
    // `small`, index 1's is not): the first such index in launch order ends the launch.
    let interp = ctx.launch(1, &[21]).unwrap_err().message;
    let jit = rtx_jit::launch_opts(
        &mut ctx,
        1,
        &[21],
        &rtx_jit::Cache::new(),
        &Default::default(),
    )
    .unwrap_err()
    .0;
    assert_eq!(jit, interp);
    assert_eq!(
        interp,
        "launch index (1, 0, 0): exception BUFFER_INDEX_OUT_OF_RANGE (detail [1025, 0, 0])"
    );
}

/// A unit square at height `z` over [0, 1]^2 in its own GeometryGroup, shaded with `id`
/// (and counted by `count` when `any_hit`).
fn square_group(ctx: &mut Context, name: &str, z: f32, id: f32, any_hit: bool) -> NodeHandle {
    let mesh = TriangleMesh {
        vertices: vec![[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    };
    let g = ctx.create_triangles(name, mesh).unwrap();
    let m = ctx.create_material(name);
    ctx.set_closest_hit(m, 0, Some(ctx.program("record").unwrap()))
        .unwrap();
    if any_hit {
        ctx.set_any_hit(m, 0, Some(ctx.program("count").unwrap()))
            .unwrap();
    }
    ctx.set(Object::Material(m), "id", Value::S(Scalar::F32(id)))
        .unwrap();
    let i = ctx.create_instance(name, g, vec![m]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Fast);
    ctx.create_geometry_group(name, vec![i], a).unwrap()
}

fn selector_context(rays: &[([f32; 3], [f32; 3])]) -> (Context, Vec<BufferHandle>) {
    let module = rtx_reader::parse_and_verify(include_str!("selectors.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, None).unwrap();
    ctx.set(Object::Context, "stop", Value::S(Scalar::U32(0)))
        .unwrap();
    let n = rays.len() as u32;
    let f3 = Type::Vector(ScalarType::F32, 3);
    let o = ctx.create_buffer(f3, &[n]).unwrap();
    let d = ctx.create_buffer(f3, &[n]).unwrap();
    let h = ctx.create_buffer(f4(), &[n]).unwrap();
    ctx.buffer(o)
        .write_f32s(&rays.iter().flat_map(|r| r.0).collect::<Vec<_>>())
        .unwrap();
    ctx.buffer(d)
        .write_f32s(&rays.iter().flat_map(|r| r.1).collect::<Vec<_>>())
        .unwrap();
    ctx.set(Object::Context, "origins", o).unwrap();
    ctx.set(Object::Context, "dirs", d).unwrap();
    ctx.set(Object::Context, "hits", h).unwrap();
    (ctx, vec![h])
}

fn hit_rows(ctx: &Context, h: BufferHandle) -> Vec<[f32; 3]> {
    ctx.buffer(h)
        .to_f32s()
        .chunks(4)
        .map(|c| [c[0], c[1], c[2]])
        .collect()
}

/// Visit programs run compiled: two selectors share @lod with their own node variables,
/// one under a transform (its ray in the selector's space), and pick a child per ray; and
/// in a scene of triangles alone, with no transform and no any hit program.
#[test]
fn selectors_choose_children_like_the_interpreter() {
    const DOWN: [f32; 3] = [0.0, 0.0, -1.0];
    let near_far = [([0.5, 0.5, 2.0], DOWN), ([0.5, 0.5, 10.0], DOWN)];
    let (mut ctx, bufs) = selector_context(&near_far);
    let fine = square_group(&mut ctx, "fine", 0.0, 1.0, false);
    let coarse = square_group(&mut ctx, "coarse", 0.0, 2.0, false);
    let lod = ctx.program("lod").unwrap();
    let a = ctx.create_selector("a", vec![fine, coarse], lod).unwrap();
    ctx.set(Object::Node(a), "lod_center", Value::f32x3([0.5, 0.5, 0.0]))
        .unwrap();
    ctx.set(Object::Node(a), "lod_distance", Value::S(Scalar::F32(3.0)))
        .unwrap();
    ctx.set(Object::Context, "top", a).unwrap();
    compare(&mut ctx, &bufs, &[2]);
    assert_eq!(hit_rows(&ctx, bufs[0]), [[2.0, 1.0, 0.0], [10.0, 2.0, 0.0]]);

    let rays = [
        ([0.5, 0.5, 2.0], DOWN),
        ([0.5, 0.5, 10.0], DOWN),
        ([3.5, 0.5, 10.0], DOWN),
        ([3.5, 0.5, 30.0], DOWN),
        ([9.0, 9.0, 1.0], DOWN),
    ];
    let (mut ctx, bufs) = selector_context(&rays);
    let fine = square_group(&mut ctx, "fine", 0.0, 1.0, false);
    let coarse = square_group(&mut ctx, "coarse", 0.0, 2.0, false);
    let lod = ctx.program("lod").unwrap();
    let a = ctx.create_selector("a", vec![fine, coarse], lod).unwrap();
    let b = ctx.create_selector("b", vec![fine, coarse], lod).unwrap();
    for (sel, dist) in [(a, 3.0), (b, 20.0)] {
        ctx.set(
            Object::Node(sel),
            "lod_center",
            Value::f32x3([0.5, 0.5, 0.0]),
        )
        .unwrap();
        ctx.set(
            Object::Node(sel),
            "lod_distance",
            Value::S(Scalar::F32(dist)),
        )
        .unwrap();
    }
    let moved = ctx
        .create_transform("moved", Matrix::translation([3.0, 0.0, 0.0]), Some(b))
        .unwrap();
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_group("top", vec![a, moved], acc).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    compare(&mut ctx, &bufs, &[rays.len() as u32]);
    assert_eq!(
        hit_rows(&ctx, bufs[0]),
        [
            [2.0, 1.0, 0.0],
            [10.0, 2.0, 0.0],
            [10.0, 1.0, 0.0],
            [30.0, 2.0, 0.0],
            [-1.0, 0.0, 0.0]
        ]
    );
}

/// A visit program that visits both children runs the any hit programs of each (the
/// farther child first, so that the nearer one's hit is a candidate too); after
/// `terminate_ray` in the first, the second visit does nothing; a visit of a child that
/// does not exist ends the launch with the interpreter's message.
#[test]
fn visits_run_in_order_stop_after_termination_and_check_the_child() {
    // Off the squares' diagonal, so that one triangle of each is hit.
    let rays = [([0.25, 0.5, 1.0], [0.0, 0.0, -1.0])];
    let (mut ctx, bufs) = selector_context(&rays);
    let upper = square_group(&mut ctx, "upper", 0.0, 1.0, true);
    let lower = square_group(&mut ctx, "lower", -1.0, 2.0, true);
    let both = ctx.program("both").unwrap();
    let sel = ctx
        .create_selector("both", vec![lower, upper], both)
        .unwrap();
    ctx.set(Object::Context, "top", sel).unwrap();
    compare(&mut ctx, &bufs, &[1]);
    assert_eq!(hit_rows(&ctx, bufs[0]), [[1.0, 1.0, 2.0]], "both visited");
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[1]).unwrap();
    assert_eq!(
        report.sched.traversal_calls, 3,
        "the visit program and two any hits"
    );
    ctx.set(Object::Context, "stop", Value::S(Scalar::U32(1)))
        .unwrap();
    compare(&mut ctx, &bufs, &[1]);
    assert_eq!(
        hit_rows(&ctx, bufs[0]),
        [[2.0, 2.0, 1.0]],
        "the second visit did nothing"
    );
    let bad = ctx.program("bad").unwrap();
    let sel = ctx.create_selector("bad", vec![upper], bad).unwrap();
    ctx.set(Object::Context, "top", sel).unwrap();
    let interp = ctx.launch(0, &[1]).unwrap_err().message;
    let jit = rtx_jit::launch(&mut ctx, 0, &[1]).unwrap_err().0;
    assert!(
        interp.contains("visits child 5, but it has 1 children"),
        "{interp}"
    );
    assert_eq!(jit, interp);
}

/// `printf` of structs (nested, with a predicate field) and of more components than the
/// host calls' 16 scratch slabs prints what the interpreter prints.
#[test]
fn printf_of_structs_and_many_components_prints_what_the_interpreter_prints() {
    let src = "struct Inner {\n    a: pred,\n    b: f32x2,\n    c: f64,\n    d: i64,\n}\n\nstruct Outer {\n    i: u32,\n    inner: Inner,\n    w: f32x4,\n}\n\n\
raygen @main {\n    reg %i: u32\n    reg %f: f32\n    reg %o: Outer\n    reg %in: Inner\n    reg %p: pred\n    reg %v: f32x2\n    reg %w: f32x4\n    reg %m: f32x4\n    reg %c: f64\n    reg %d: i64\n\
entry:\n    %i = sreg.u32 launch_index\n    %f = cvt.f32.u32 %i\n    %p = lt.u32 %i, 2\n    %v = vec.f32x2 %f, -0.0\n    %in = zero.Inner\n    %in = setfield.Inner %in, a, %p\n    %in = setfield.Inner %in, b, %v\n\
    %c = cvt.f64.u32 %i\n    %c = mul.f64 %c, 0.1\n    %in = setfield.Inner %in, c, %c\n    %d = cvt.i64.u32 %i\n    %d = sub.i64 -4294967296, %d\n    %in = setfield.Inner %in, d, %d\n\
    %o = zero.Outer\n    %o = setfield.Outer %o, i, %i\n    %o = setfield.Outer %o, inner, %in\n    %w = splat.f32x4 %f\n    %o = setfield.Outer %o, w, %w\n    %m = vec.f32x4 1.0, 2.0, 3.0, nan\n\
    printf \"{} {} | {} {} {} {} {}\", %o, %in, %w, %m, %w, %m, %f\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let sink = lines.clone();
    ctx.config.print = Some(std::sync::Arc::new(move |l: &str| {
        sink.lock().unwrap().push(l.to_string())
    }));
    ctx.config.interp.printf = rtx_interp::PrintFilter::All;
    let take = || {
        let mut v = std::mem::take(&mut *lines.lock().unwrap());
        v.sort();
        v
    };
    ctx.launch(0, &[11]).unwrap();
    let want = take();
    assert_eq!(want.len(), 11);
    assert!(
        want[0]
            .starts_with("{0, {true, <0.0, -0.0>, 0.0, -4294967296}, <0.0, 0.0, 0.0, 0.0>} {true,"),
        "{}",
        want[0]
    );
    for schedule in [
        rtx_jit::Schedule::Recursive,
        rtx_jit::Schedule::Regroup { tile: 16 },
    ] {
        let opts = rtx_jit::LaunchOptions { schedule };
        rtx_jit::launch_opts(&mut ctx, 0, &[11], &rtx_jit::Cache::new(), &opts).unwrap();
        assert_eq!(take(), want, "{schedule:?}");
    }
}

/// Callables run compiled: recursion to the recursion limit (STACK_OVERFLOW past it), a
/// struct argument and result, a variable resolved through the caller's scopes, and an
/// exception inside a callable that the caller's launch index takes.
#[test]
fn callables_match_the_interpreter() {
    let module = rtx_reader::parse_and_verify(include_str!("callables.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, Some(ctx.program("record").unwrap()))
        .unwrap();
    ctx.set_miss(0, Some(ctx.program("sky").unwrap())).unwrap();
    ctx.config.interp.max_depth = 8;
    let mesh = TriangleMesh {
        vertices: vec![
            [0.0, 0.0, 0.0],
            [3.0, 0.0, 0.0],
            [3.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    };
    let g = ctx.create_triangles("floor", mesh).unwrap();
    let m = ctx.create_material("m");
    ctx.set_closest_hit(m, 0, Some(ctx.program("shade").unwrap()))
        .unwrap();
    ctx.set(Object::Material(m), "tint", Value::S(Scalar::F32(0.25)))
        .unwrap();
    ctx.set(Object::Context, "tint", Value::S(Scalar::F32(2.0)))
        .unwrap();
    let i = ctx.create_instance("floor", g, vec![m]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[9])
        .unwrap();
    let small = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[2])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "small", small).unwrap();
    compare(&mut ctx, &[out], &[9]);
    let row = |ctx: &Context, i: u32| -> Vec<u32> {
        let v = ctx.buffer_get(out, [i, 0, 0]).unwrap();
        v.lanes().iter().map(|s| s.bits() as u32).collect()
    };
    assert_eq!(
        row(&ctx, 4),
        [24, 0, 12, 0.25f32.to_bits()],
        "hit: the material's tint"
    );
    assert_eq!(row(&ctx, 5)[..3], [120, 1, 15]);
    assert_eq!(
        row(&ctx, 7)[3],
        (-2.0f32).to_bits(),
        "miss: the context's tint"
    );
    let oob = rtx_ir::opcodes::exception_codes::BUFFER_INDEX_OUT_OF_RANGE;
    assert_eq!(row(&ctx, 6), [oob; 4], "the callable's exception");
    let overflow = rtx_ir::opcodes::exception_codes::STACK_OVERFLOW;
    assert_eq!(row(&ctx, 8), [overflow; 4], "past the recursion limit");
}

/// A bounds program's exception stops the build with the same message on both executors,
/// naming the program, the primitive and the instance.
#[test]
fn a_bounds_program_exception_stops_the_build_like_the_interpreter() {
    let src = "buffer small: f32, 1d, read\nstruct P {\n    x: f32,\n}\n\
raygen @rg {\n    reg %top: node\n    reg %p: P\nentry:\n    %top = ld.var.node top\n    %p = zero.P\n    trace.f32 %top, <0.0, 0.0, 1.0>, <0.0, 0.0, -1.0>, r, 0.0, inf, %p\n    ret\n}\n\
variable top: node\nray_type r = 0, P\n\
bounds @b {\n    reg %i: u32\n    reg %x: f32\n    reg %lo: f32x3\nentry:\n    %i = sreg.u32 primitive_index\n    %i = mul.u32 %i, 2\n    %x = ld.buf.f32 small, %i\n    %lo = splat.f32x3 %x\n    report_bounds.f32 %lo, %lo\n    ret\n}\n\
intersection @is {\nentry:\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, None).unwrap();
    let small = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[3])
        .unwrap();
    ctx.set(Object::Context, "small", small).unwrap();
    let g = ctx
        .create_geometry(
            "g",
            3,
            ctx.program("b").unwrap(),
            ctx.program("is").unwrap(),
        )
        .unwrap();
    let i = ctx.create_instance("one", g, vec![]).unwrap();
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i], acc).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    let interp = ctx.launch(0, &[1]).unwrap_err().message;
    let jit = rtx_jit::launch(&mut ctx, 0, &[1]).unwrap_err().0;
    assert_eq!(jit, interp);
    assert!(
        interp.starts_with("bounds program @b for primitive 2 of geometry instance `one`: exception BUFFER_INDEX_OUT_OF_RANGE"),
        "{interp}"
    );
}

/// `call.indirect` dispatches on each lane's program id: lanes of one group call different
/// callables, and an id of another signature or past the module is INVALID_PROGRAM_ID with
/// the id as the detail, on both executors.
#[test]
fn indirect_calls_dispatch_per_lane_like_the_interpreter() {
    let module = rtx_reader::parse_and_verify(include_str!("callables.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, None).unwrap();
    let dispatch = ctx.program("dispatch").unwrap();
    ctx.add_entry(dispatch, Some(ctx.program("bad_id").unwrap()))
        .unwrap();
    let id = |name: &str| ctx.program(name).unwrap().index() as u32;
    let ids = [id("fact"), id("is_odd"), id("is_even"), id("tinted"), 999];
    let table = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[5])
        .unwrap();
    ctx.buffer(table).write_u32s(&ids).unwrap();
    let ind = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 2), &[12])
        .unwrap();
    ctx.set(Object::Context, "table", table).unwrap();
    ctx.set(Object::Context, "ind", ind).unwrap();
    let want = {
        ctx.launch(1, &[12]).unwrap();
        ctx.buffer(ind).map().clone()
    };
    for schedule in [
        rtx_jit::Schedule::Recursive,
        rtx_jit::Schedule::Regroup { tile: 16 },
    ] {
        ctx.buffer(ind).map_mut().fill(0);
        let opts = rtx_jit::LaunchOptions { schedule };
        let (st, _) =
            rtx_jit::launch_opts(&mut ctx, 1, &[12], &rtx_jit::Cache::new(), &opts).unwrap();
        assert_eq!(st.exceptions, 4, "{schedule:?}");
        assert!(*ctx.buffer(ind).map() == want, "{schedule:?}");
    }
    let row = |i: u32| -> Vec<u32> {
        let v = ctx.buffer_get(ind, [i, 0, 0]).unwrap();
        v.lanes().iter().map(|s| s.bits() as u32).collect()
    };
    let bad = rtx_ir::opcodes::exception_codes::INVALID_PROGRAM_ID;
    assert_eq!(row(5), [120, ids[0]], "fact(5)");
    assert_eq!(row(6), [0, ids[1]], "is_odd(6)");
    assert_eq!(row(7), [0, ids[2]], "is_even(7)");
    assert_eq!(row(8), [bad, ids[3]], "@tinted takes no argument");
    assert_eq!(row(9), [bad, 999], "no program 999");
}

/// `buf.size` gives each dimension of the buffer bound for the program, on both executors.
#[test]
fn buffer_sizes_match_the_interpreter() {
    let src = "buffer grid: f32, 2d, read\nbuffer line: u32, 1d, read\nbuffer out: u32x4, 1d, write\n\
raygen @main {\n    reg %i: u32\n    reg %g: u32x2\n    reg %l: u32\n    reg %x: u32\n    reg %y: u32\n    reg %r: u32x4\n\
entry:\n    %i = sreg.u32 launch_index\n    %g = buf.size.u32x2 grid\n    %l = buf.size.u32 line\n    %x = extract.u32x2 %g, 0\n    %y = extract.u32x2 %g, 1\n\
    %r = vec.u32x4 %x, %y, %l, %i\n    st.buf.u32x4 out, %i, %r\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let grid = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[7, 3])
        .unwrap();
    let line = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[11])
        .unwrap();
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[10])
        .unwrap();
    ctx.set(Object::Context, "grid", grid).unwrap();
    ctx.set(Object::Context, "line", line).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[out], &[10]);
    let v = ctx.buffer_get(out, [9, 0, 0]).unwrap();
    let row: Vec<u32> = v.lanes().iter().map(|s| s.bits() as u32).collect();
    assert_eq!(row, [7, 3, 11, 9]);
}

/// A launch reports its progress on either executor: the last report is the whole range,
/// and the counts never go down.
#[test]
fn launches_report_progress_up_to_the_whole_range() {
    let src = "buffer out: u32, 1d, write\nraygen @main {\n    reg %i: u32\nentry:\n    %i = sreg.u32 launch_index\n    st.buf.u32 out, %i, %i\n    ret\n}\n";
    let mut ctx = Context::new(rtx_reader::parse_and_verify(src).unwrap());
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let out = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[2000])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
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
        for n in [9u32, 300, 2000] {
            let seen = std::sync::Mutex::new(Vec::new());
            let progress = |done: u64, total: u64| seen.lock().unwrap().push((done, total));
            let st = ctx
                .launch_on(exec, 0, &[n], None, &progress)
                .unwrap_or_else(|e| panic!("{}: {e}", exec.name()));
            let mut seen = seen.into_inner().unwrap();
            seen.sort();
            assert_eq!(st.indices, n as u64);
            assert_eq!(
                seen.last(),
                Some(&(n as u64, n as u64)),
                "{} over {n}",
                exec.name()
            );
            assert!(seen.iter().all(|&(d, t)| t == n as u64 && d <= t));
        }
    }
}

/// A lane stops at the access that raised its exception: its later stores never happen,
/// whichever lane of the group it is, as on the interpreter (no exception program here).
#[test]
fn a_lane_stops_at_its_out_of_range_access() {
    let src = "buffer small: u32, 1d, read\nbuffer after: u32, 1d, write\n\
raygen @main {\n    reg %i: u32\n    reg %v: u32\nentry:\n    %i = sreg.u32 launch_index\n    %v = ld.buf.u32 small, %i\n    %v = add.u32 %v, 7\n    st.buf.u32 after, %i, %v\n    ret\n}\n";
    let mut ctx = Context::new(rtx_reader::parse_and_verify(src).unwrap());
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let small = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[3])
        .unwrap();
    let after = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[13])
        .unwrap();
    ctx.set(Object::Context, "small", small).unwrap();
    ctx.set(Object::Context, "after", after).unwrap();
    compare(&mut ctx, &[after], &[13]);
    let got = words(&ctx.buffer(after).map().clone());
    assert_eq!(got, [7, 7, 7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
}

/// The cache keys compiled programs by the module they were compiled from: when the
/// passes specialise again (a binding on a new scope changes a read's scope set), the
/// launch compiles the new programs instead of reusing the old ones.
#[test]
fn a_new_specialisation_is_compiled_not_taken_from_the_cache() {
    let src = "variable v: f32\nbuffer out: f32, 1d, write\n\
raygen @main {\n    reg %i: u32\n    reg %x: f32\nentry:\n    %i = sreg.u32 launch_index\n    %x = ld.var.f32 v\n    st.buf.f32 out, %i, %x\n    ret\n}\n";
    let mut ctx = Context::new(rtx_reader::parse_and_verify(src).unwrap());
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let out = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[4])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "v", Value::S(Scalar::F32(1.0)))
        .unwrap();
    let cache = rtx_jit::Cache::new();
    rtx_jit::launch_with(&mut ctx, 0, &[4], &cache).unwrap();
    assert_eq!(ctx.buffer(out).to_f32s(), [1.0; 4]);
    // Bound on the program too: the read now searches the program first.
    ctx.set(Object::Program(main), "v", Value::S(Scalar::F32(2.0)))
        .unwrap();
    let (_, report) = rtx_jit::launch_with(&mut ctx, 0, &[4], &cache).unwrap();
    assert_eq!(ctx.buffer(out).to_f32s(), [2.0; 4]);
    assert_eq!(cache.events().len(), 2, "compiled again for the new module");
    assert!(report.sched.steps >= 1, "the launch counts its steps");
    assert_eq!(report.sched.active_lanes, 4);
}

/// Bounds programs give the same boxes compiled as interpreted, over more primitives than
/// a lane group, and a primitive whose program reports nothing has no box on either.
#[test]
fn bounds_programs_report_the_interpreters_boxes() {
    let src = "buffer pts: f32x3, 1d, read\nbuffer calls: u32, 1d, read_write\nstruct P {\n    x: f32,\n}\nray_type r = 0, P\n\
raygen @rg {\nentry:\n    ret\n}\n\
bounds @b {\n    reg %i: u32\n    reg %lo: f32x3\n    reg %hi: f32x3\n    reg %odd: u32\n    reg %p: pred\n    reg %c: u32\nentry:\n    %c = atom.add.u32 calls, 0, 1\n    %i = sreg.u32 primitive_index\n    %odd = and.u32 %i, 3\n    %p = eq.u32 %odd, 3\n    cbr %p, none, some\nsome:\n    %lo = ld.buf.f32x3 pts, %i\n    %hi = add.f32x3 %lo, <0.5, 0.25, 1.0>\n    report_bounds.f32 %lo, %hi\n    ret\nnone:\n    ret\n}\n\
intersection @is {\nentry:\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, None).unwrap();
    let n = 11u32;
    let pts = ctx
        .create_buffer(Type::Vector(ScalarType::F32, 3), &[n])
        .unwrap();
    let coords: Vec<f32> = (0..n * 3).map(|k| k as f32 * 0.75 - 3.0).collect();
    ctx.buffer(pts).write_f32s(&coords).unwrap();
    ctx.set(Object::Context, "pts", pts).unwrap();
    let calls = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[1])
        .unwrap();
    ctx.set(Object::Context, "calls", calls).unwrap();
    let g = ctx
        .create_geometry(
            "g",
            n,
            ctx.program("b").unwrap(),
            ctx.program("is").unwrap(),
        )
        .unwrap();
    let i = ctx.create_instance("one", g, vec![]).unwrap();
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i], acc).unwrap();
    let _ = gg;
    ctx.specialise().unwrap();
    let plan = ctx.plan(Some(0)).unwrap();
    let place = *plan
        .places
        .iter()
        .find(|p| p.program == ctx.program("b").unwrap())
        .unwrap();
    let want = Interp.bounds(&ctx, &plan, &place, n).unwrap();
    assert_eq!(
        words(&ctx.buffer(calls).map().clone()),
        [n],
        "once per primitive"
    );
    let cache = rtx_jit::Cache::new();
    let got = rtx_jit::Jit::new(&cache, Default::default())
        .bounds(&ctx, &plan, &place, n)
        .unwrap();
    assert_eq!(
        words(&ctx.buffer(calls).map().clone()),
        [2 * n],
        "once per primitive, compiled too"
    );
    let bits = |v: &[rtx_host::ReportedBox]| {
        v.iter()
            .map(|b| b.map(|(lo, hi)| (lo.map(f32::to_bits), hi.map(f32::to_bits))))
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&got), bits(&want));
    assert_eq!(
        want.iter().filter(|b| b.is_none()).count(),
        2,
        "primitives 3 and 7"
    );
    assert_eq!(want[1], Some(([-0.75, 0.0, 0.75], [-0.25, 0.25, 1.75])));
}

/// A `call.indirect` with a constant id and a struct argument of 16 components (more than
/// the 16 scratch slabs a program has at least, with the id) passes every component.
#[test]
fn an_indirect_call_with_a_constant_id_passes_every_component() {
    let src = "struct Big {\n    a: f32x4,\n    b: f32x4,\n    c: f32x4,\n    d: f32x4,\n}\n\
buffer out: f32, 1d, write\n\
callable @sum(%x: Big) -> f32 {\n    reg %v: f32x4\n    reg %w: f32x4\n    reg %s: f32\nentry:\n    %v = getfield.Big %x, a\n    %w = getfield.Big %x, d\n    %v = add.f32x4 %v, %w\n    %s = dot.f32x4 %v, <1.0, 10.0, 100.0, 1000.0>\n    ret.f32 %s\n}\n\
raygen @main {\n    reg %i: u32\n    reg %f: f32\n    reg %v: f32x4\n    reg %b: Big\n    reg %s: f32\nentry:\n    %i = sreg.u32 launch_index\n    %f = cvt.f32.u32 %i\n    %v = splat.f32x4 %f\n    %b = zero.Big\n    %b = setfield.Big %b, a, %v\n    %v = add.f32x4 %v, <1.0, 2.0, 3.0, 4.0>\n    %b = setfield.Big %b, d, %v\n    %s = call.indirect.f32 0, @sum, %b\n    st.buf.f32 out, %i, %s\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    assert_eq!(
        ctx.program("sum").unwrap().index(),
        0,
        "the constant id names @sum"
    );
    let out = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[10])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[out], &[10]);
    // Index 2: a = 2, d = <3, 4, 5, 6>; a + d dotted with <1, 10, 100, 1000>.
    assert_eq!(ctx.buffer(out).to_f32s()[2], 5.0 + 60.0 + 700.0 + 8000.0);
}

/// Each packet's closest hit call is the one its instance, material slot and ray type name
/// (the JIT takes it from a table resolved before the launch, `records.rs`): eight lane
/// groups, each on one quad of two instances with two material slots, under two ray types,
/// with the materials' and instances' variables and one material's own program for one ray
/// type; every group stores what the interpreter stores, and no two groups store the same.
#[test]
fn each_packet_runs_the_closest_hit_of_its_instance_slot_and_ray_type() {
    let module = rtx_reader::parse_and_verify(include_str!("hit_table.rtx")).unwrap();
    let mut ctx = Context::new(module);
    let p = |ctx: &Context, n: &str| ctx.program(n).unwrap();
    ctx.add_entry(p(&ctx, "rg"), None).unwrap();
    let f = |x: f32| Value::S(Scalar::F32(x));
    let quads = |x0: f32| TriangleMesh {
        vertices: vec![
            [x0, -1.0, 0.0],
            [x0 + 1.0, -1.0, 0.0],
            [x0 + 1.0, 1.0, 0.0],
            [x0, 1.0, 0.0],
            [x0 + 2.0, -1.0, 0.0],
            [x0 + 2.0, 1.0, 0.0],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]],
        material_indices: Some(vec![0, 0, 1, 1]),
        ..Default::default()
    };
    let mut instances = Vec::new();
    for (k, x0) in [0.0f32, 2.0].into_iter().enumerate() {
        let g = ctx
            .create_triangles(&format!("quads{k}"), quads(x0))
            .unwrap();
        let mut mats = Vec::new();
        for slot in 0..2 {
            let m = ctx.create_material(&format!("m{k}{slot}"));
            let first = if (k, slot) == (1, 0) {
                "other"
            } else {
                "tag_a"
            };
            ctx.set_closest_hit(m, 0, Some(p(&ctx, first))).unwrap();
            ctx.set_closest_hit(m, 1, Some(p(&ctx, "tag_b"))).unwrap();
            ctx.set(Object::Material(m), "m", f((2 * k + slot + 1) as f32))
                .unwrap();
            mats.push(m);
        }
        let inst = ctx.create_instance(&format!("q{k}"), g, mats).unwrap();
        ctx.set(Object::Instance(inst), "i", f(k as f32 + 5.0))
            .unwrap();
        instances.push(inst);
    }
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_geometry_group("top", instances, acc).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    let out = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[64])
        .unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[out], &[64]);
    let tag = |k: u32| match ctx.buffer_get(out, [k, 0, 0]).unwrap() {
        Value::S(Scalar::F32(x)) => x,
        v => panic!("{v:?}"),
    };
    let tags: Vec<f32> = (0..8).map(|g| tag(8 * g)).collect();
    assert_eq!(
        tags,
        [15.0, 25.0, -1.0, 46.0, 1015.0, 1025.0, 1036.0, 1046.0],
        "the groups' tags"
    );
    for g in 0..8 {
        assert!(
            (0..8).all(|l| tag(8 * g + l) == tags[g as usize]),
            "group {g}"
        );
    }
    let (_, report) = rtx_jit::launch(&mut ctx, 0, &[64]).unwrap();
    assert_eq!(
        report.sched.packet_traversals, 8,
        "every lane group is a packet"
    );
}
