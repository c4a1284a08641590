//! The JIT's buffer access against the interpreter: compiled loads and stores (`BufView`)
//! of one- and two-dimensional buffers, elements holding predicates, and buffers that one
//! launch binds in more than one way. The rest of the differential tests are in
//! `differential.rs`.

use rtx_host::*;
use rtx_ir::{ScalarType, Type};

mod common;
use common::*;

/// Buffers whose elements hold predicates (one byte each in buffer layout, between words
/// of other types): loads, stores and a struct element round trip.
#[test]
fn buffers_of_predicates_match_the_interpreter() {
    let src = "struct F {\n    on: pred,\n    x: f32,\n    w: u64,\n    off: pred,\n}\n\
buffer flags: pred, 1d, read_write\nbuffer recs: F, 1d, read_write\n\
raygen @main {\n    reg %i: u32\n    reg %p: pred\n    reg %q: pred\n    reg %r: F\n    reg %x: f32\n    reg %w: u64\nentry:\n\
    %i = sreg.u32 launch_index\n    %p = ld.buf.pred flags, %i\n    %r = ld.buf.F recs, %i\n    %q = getfield.F %r, on\n\
    %q = xor.pred %q, %p\n    %p = not.pred %p\n    st.buf.pred flags, %i, %p\n    %x = getfield.F %r, x\n\
    %x = select.f32 %q, %x, -1.5\n    %r = setfield.F %r, x, %x\n    %w = getfield.F %r, w\n    %w = add.u64 %w, 3\n\
    %r = setfield.F %r, w, %w\n    %r = setfield.F %r, off, %q\n    %r = setfield.F %r, on, %p\n    st.buf.F recs, %i, %r\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let n = 11u32;
    let flags = ctx
        .create_buffer(Type::Scalar(ScalarType::Pred), &[n])
        .unwrap();
    let rec_ty = Type::Struct(ctx.module().find_struct("F").unwrap());
    let recs = ctx.create_buffer(rec_ty, &[n]).unwrap();
    for i in 0..n {
        ctx.buffer_set(flags, [i, 0, 0], &Value::S(Scalar::Pred(i % 3 == 0)))
            .unwrap();
        let rec = Value::Struct(vec![
            Value::S(Scalar::Pred(i % 2 == 0)),
            Value::S(Scalar::F32(i as f32 * 0.5)),
            Value::S(Scalar::U64(u64::MAX - 15 + i as u64)),
            Value::S(Scalar::Pred(true)),
        ]);
        ctx.buffer_set(recs, [i, 0, 0], &rec).unwrap();
    }
    ctx.set(Object::Context, "flags", flags).unwrap();
    ctx.set(Object::Context, "recs", recs).unwrap();
    compare(&mut ctx, &[flags, recs], &[n]);
    // Index 1: flag false, on false: the flag becomes true, x is -1.5, off false.
    let r = ctx.buffer_get(recs, [1, 0, 0]).unwrap();
    let Value::Struct(f) = r else { panic!("{r:?}") };
    assert_eq!(f[0], Value::S(Scalar::Pred(true)));
    assert_eq!(f[1], Value::S(Scalar::F32(-1.5)));
    assert_eq!(f[2], Value::S(Scalar::U64(u64::MAX - 11)));
    assert_eq!(f[3], Value::S(Scalar::Pred(false)));
}

/// Loads from buffers declared `read` and stores to buffers declared `write` that compiled
/// code makes itself, without a host call (one-dimensional buffers of 32-bit words): a lane
/// group whose active lanes all access in range, groups where some lanes go past the end
/// (those go to the host, whose exceptions the exception program records), a lane that
/// neither loads nor stores, struct elements of several words, an empty buffer, and a
/// two-dimensional buffer (always the host). Every buffer equals the interpreter's.
#[test]
fn direct_buffer_access_matches_the_interpreter() {
    let src = "struct S {\n    a: f32x3,\n    b: u32,\n}\n\
buffer xs: u32, 1d, read\nbuffer ss: S, 1d, read\nbuffer none: f32, 1d, read\nbuffer grid: f32, 2d, read\n\
buffer out: u32x4, 1d, write\nbuffer codes: u32x4, 1d, write\nbuffer spill: u32, 1d, write\n\
raygen @main {\n    reg %i: u32\n    reg %j: u32\n    reg %k: u32\n    reg %x: u32\n    reg %s: S\n    reg %a: f32x3\n    reg %f: f32\n    reg %g: f32\n    reg %p: pred\n    reg %ij: u32x2\n    reg %r: u32x4\n\
entry:\n    %i = sreg.u32 launch_index\n    %p = eq.u32 %i, 5\n    cbr %p, skip, load\n\
load:\n    %j = mul.u32 %i, 7\n    %j = rem.u32 %j, 48\n    %x = ld.buf.u32 xs, %j\n    %k = rem.u32 %i, 8\n    %s = ld.buf.S ss, %k\n\
    %a = getfield.S %s, a\n    %f = extract.f32x3 %a, 2\n    %k = and.u32 %i, 3\n    %ij = vec.u32x2 %k, 1\n    %g = ld.buf.f32 grid, %ij\n    %f = add.f32 %f, %g\n\
    %k = cvt.u32.f32 %f\n    %j = getfield.S %s, b\n    %r = vec.u32x4 %x, %k, %j, %i\n    st.buf.u32x4 out, %i, %r\n\
    %k = mul.u32 %i, 5\n    %k = rem.u32 %k, 44\n    st.buf.u32 spill, %k, %i\n\
    %p = eq.u32 %i, 30\n    cbr %p, empty, done\n\
empty:\n    %f = ld.buf.f32 none, %i\n    bra done\n\
skip:\n    %r = vec.u32x4 5, 5, 5, 5\n    st.buf.u32x4 out, %i, %r\n    bra done\n\
done:\n    ret\n}\n\
exception @record {\n    reg %i: u32\n    reg %c: u32\n    reg %d: u32x3\n    reg %x: u32\n    reg %r: u32x4\n\
entry:\n    %i = sreg.u32 launch_index\n    %c = sreg.u32 exception_code\n    %d = sreg.u32x3 exception_detail\n    %x = extract.u32x3 %d, 0\n    %r = vec.u32x4 %c, %x, 9, 9\n    st.buf.u32x4 codes, %i, %r\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, Some(ctx.program("record").unwrap()))
        .unwrap();
    let n = 40u32;
    // 40 of the 48 indices that `7 i mod 48` reaches are in range.
    let xs = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[40])
        .unwrap();
    for i in 0..40 {
        ctx.buffer_set(xs, [i, 0, 0], &Value::S(Scalar::U32(1000 + i)))
            .unwrap();
    }
    let s_ty = Type::Struct(ctx.module().find_struct("S").unwrap());
    let ss = ctx.create_buffer(s_ty, &[8]).unwrap();
    for i in 0..8u32 {
        let v = Value::Struct(vec![
            Value::V(
                [
                    Scalar::F32(i as f32),
                    Scalar::F32(-1.0),
                    Scalar::F32(10.0 * i as f32 + 0.5),
                    Scalar::F32(0.0),
                ],
                3,
            ),
            Value::S(Scalar::U32(77 * i)),
        ]);
        ctx.buffer_set(ss, [i, 0, 0], &v).unwrap();
    }
    let none = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[0])
        .unwrap();
    let grid = ctx
        .create_buffer(Type::Scalar(ScalarType::F32), &[4, 2])
        .unwrap();
    for i in 0..4u32 {
        for j in 0..2u32 {
            ctx.buffer_set(grid, [i, j, 0], &Value::S(Scalar::F32((i * 2 + j) as f32)))
                .unwrap();
        }
    }
    let out = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[n])
        .unwrap();
    let codes = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[n])
        .unwrap();
    let spill = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[40])
        .unwrap();
    for (name, b) in [
        ("xs", xs),
        ("ss", ss),
        ("none", none),
        ("grid", grid),
        ("out", out),
        ("codes", codes),
        ("spill", spill),
    ] {
        ctx.set(Object::Context, name, b).unwrap();
    }
    compare(&mut ctx, &[out, codes, spill], &[n]);
    let row = |ctx: &Context, b: BufferHandle, i: u32| -> Vec<u32> {
        let v = ctx.buffer_get(b, [i, 0, 0]).unwrap();
        v.lanes().iter().map(|s| s.bits() as u32).collect()
    };
    // Index 3: xs[21], ss[3] (z = 30.5, b = 231), grid[3, 1] = 7: 30.5 + 7 -> 37.
    assert_eq!(row(&ctx, out, 3), [1021, 37, 231, 3]);
    let oob = rtx_ir::opcodes::exception_codes::BUFFER_INDEX_OUT_OF_RANGE;
    // Index 6 reads xs[42]; index 30 reads xs[18], then the empty buffer.
    assert_eq!(row(&ctx, codes, 6)[..2], [oob, 42]);
    assert_eq!(row(&ctx, codes, 30)[..2], [oob, 30]);
    assert_eq!(row(&ctx, out, 5), [5, 5, 5, 5], "a lane that loads nothing");
    // Stores to spill at 5 i mod 44: index 9 writes element 1; index 8 writes at 40, past
    // the end; index 5 stores nothing (its element, 25, stays 0).
    assert_eq!(row(&ctx, spill, 1), [9]);
    assert_eq!(row(&ctx, codes, 8)[..2], [oob, 40]);
    assert_eq!(row(&ctx, spill, 25), [0]);
}

/// One buffer bound under a `read` and a `write` declaration at once (and another only
/// written): a launch must neither hold a lock for the launch that its own stores then wait
/// on, nor read the stores of other lane groups mid-launch differently from the
/// interpreter; each index reads its own element before writing it.
#[test]
fn a_buffer_bound_for_reading_and_writing_at_once_does_not_stall() {
    let src = "buffer src: u32, 1d, read\nbuffer dst: u32, 1d, write\nbuffer out: u32, 1d, write\n\
raygen @main {\n    reg %i: u32\n    reg %v: u32\nentry:\n    %i = sreg.u32 launch_index\n    %v = ld.buf.u32 src, %i\n\
    %v = add.u32 %v, 1\n    st.buf.u32 dst, %i, %v\n    %v = mul.u32 %v, 3\n    st.buf.u32 out, %i, %v\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let n = 100u32;
    let shared = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[n])
        .unwrap();
    for i in 0..n {
        ctx.buffer_set(shared, [i, 0, 0], &Value::S(Scalar::U32(10 * i)))
            .unwrap();
    }
    let out = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[n])
        .unwrap();
    ctx.set(Object::Context, "src", shared).unwrap();
    ctx.set(Object::Context, "dst", shared).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    compare(&mut ctx, &[shared, out], &[n]);
    assert_eq!(
        ctx.buffer_get(out, [7, 0, 0]).unwrap(),
        Value::S(Scalar::U32(213))
    );
}

/// A buffer that a texture samples and a `write` declaration binds: no write guard is
/// held for the launch (the sampling would wait on it forever), and the answers are the
/// interpreter's.
#[test]
fn a_buffer_sampled_and_written_in_one_launch_does_not_stall() {
    let src = "buffer dst: f32x4, 1d, write\nbuffer out: f32x4, 1d, write\ntexture image: f32x4, 1d\n\
raygen @main {\n    reg %i: u32\n    reg %x: f32\n    reg %c: f32x4\nentry:\n    %i = sreg.u32 launch_index\n\
    %x = cvt.f32.u32 %i\n    %x = mul.f32 %x, 0.04\n    %x = add.f32 %x, 0.1\n    %c = tex.f32x4 image, %x\n    st.buf.f32x4 out, %i, %c\n\
    %c = splat.f32x4 %x\n    st.buf.f32x4 dst, 7, %c\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let n = 8u32;
    // Lanes sample texels 0 to 3 and store to texel 7, so the order of the two does not
    // change the answers.
    let texels = ctx.create_buffer(f4(), &[8]).unwrap();
    let data: Vec<f32> = (0..32).map(|i| i as f32).collect();
    ctx.buffer(texels).write_f32s(&data).unwrap();
    let tex = ctx.create_texture(TextureSampler::new(texels)).unwrap();
    let out = ctx.create_buffer(f4(), &[n]).unwrap();
    ctx.set(Object::Context, "dst", texels).unwrap();
    ctx.set(Object::Context, "out", out).unwrap();
    ctx.set(Object::Context, "image", tex).unwrap();
    compare(&mut ctx, &[texels, out], &[n]);
}

/// One buffer bound `write` by two programs of a launch (ray generation and miss): it is
/// mapped for writing once, and both programs' stores land.
#[test]
fn a_buffer_written_by_two_programs_is_mapped_once() {
    let src = "struct P {\n    v: u32,\n}\nray_type primary = 0, P\nbuffer out: u32, 1d, write\nvariable top: node\n\
raygen @main {\n    reg %i: u32\n    reg %p: u32\n    reg %top: node\n    reg %q: P\nentry:\n\
    %i = sreg.u32 launch_index\n    %p = mul.u32 %i, 2\n    st.buf.u32 out, %p, %i\n    %top = ld.var.node top\n\
    %q = zero.P\n    trace.f32 %top, <0.0, 0.0, 0.0>, <0.0, 0.0, 1.0>, primary, 0.0, inf, %q\n    ret\n}\n\
miss @sky payload P {\n    reg %i: u32\n    reg %p: u32\nentry:\n    %i = sreg.u32 launch_index\n    %p = mul.u32 %i, 2\n\
    %p = add.u32 %p, 1\n    %i = add.u32 %i, 100\n    st.buf.u32 out, %p, %i\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    ctx.add_entry(main, None).unwrap();
    let sky = ctx.program("sky").unwrap();
    ctx.set_miss(0, Some(sky)).unwrap();
    let n = 16u32;
    let out = ctx
        .create_buffer(Type::Scalar(ScalarType::U32), &[2 * n])
        .unwrap();
    let a = ctx.create_acceleration(BuildQuality::None);
    let top = ctx.create_group("top", vec![], a).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    ctx.set(Object::Program(main), "out", out).unwrap();
    ctx.set(Object::Program(sky), "out", out).unwrap();
    compare(&mut ctx, &[out], &[n]);
    assert_eq!(
        ctx.buffer_get(out, [7, 0, 0]).unwrap(),
        Value::S(Scalar::U32(103))
    );
}

/// Two-dimensional buffers through compiled loads and stores (`BufView`): the element
/// `x + y * width`, and lanes whose index is out of range in either dimension (the launch
/// is a row and a column larger than the buffers) stop with BUFFER_INDEX_OUT_OF_RANGE and
/// its index, as on the interpreter.
#[test]
fn two_dimensional_buffers_load_and_store_in_compiled_code_and_fault_out_of_range() {
    let src = "buffer src: u32, 2d, read\nbuffer img: u32, 2d, write\nbuffer codes: u32x4, 2d, write\n\
raygen @main {\n    reg %idx: u32x2\n    reg %x: u32\n    reg %v: u32\nentry:\n\
    %idx = sreg.u32x2 launch_index\n    %x = extract.u32x2 %idx, 0\n    %v = ld.buf.u32 src, %idx\n\
    %v = add.u32 %v, %x\n    st.buf.u32 img, %idx, %v\n    ret\n}\n\
exception @record {\n    reg %idx: u32x2\n    reg %c: u32\n    reg %d: u32x3\n    reg %d0: u32\n    reg %d1: u32\n    reg %v: u32x4\nentry:\n\
    %idx = sreg.u32x2 launch_index\n    %c = sreg.u32 exception_code\n    %d = sreg.u32x3 exception_detail\n\
    %d0 = extract.u32x3 %d, 0\n    %d1 = extract.u32x3 %d, 1\n    %v = vec.u32x4 %c, %d0, %d1, 1\n\
    st.buf.u32x4 codes, %idx, %v\n    ret\n}\n";
    let module = rtx_reader::parse_and_verify(src).unwrap_or_else(|e| panic!("{e:?}"));
    let mut ctx = Context::new(module);
    let main = ctx.program("main").unwrap();
    let rec = ctx.program("record").unwrap();
    ctx.add_entry(main, Some(rec)).unwrap();
    let u32t = Type::Scalar(ScalarType::U32);
    let (w, h) = (13u32, 5u32);
    let src_buf = ctx.create_buffer(u32t, &[w, h]).unwrap();
    for y in 0..h {
        for x in 0..w {
            ctx.buffer_set(src_buf, [x, y, 0], &Value::S(Scalar::U32(1000 * y + 7 * x)))
                .unwrap();
        }
    }
    let img = ctx.create_buffer(u32t, &[w, h]).unwrap();
    let codes = ctx
        .create_buffer(Type::Vector(ScalarType::U32, 4), &[w + 1, h + 1])
        .unwrap();
    ctx.set(Object::Context, "src", src_buf).unwrap();
    ctx.set(Object::Context, "img", img).unwrap();
    ctx.set(Object::Context, "codes", codes).unwrap();
    compare(&mut ctx, &[img, codes], &[w + 1, h + 1]);
    // Each element is its own source's plus x; the lanes past either edge faulted with
    // their own index.
    let oob = rtx_ir::opcodes::exception_codes::BUFFER_INDEX_OUT_OF_RANGE;
    for y in 0..=h {
        for x in 0..=w {
            let c = ctx.buffer_get(codes, [x, y, 0]).unwrap().lanes().to_vec();
            if x < w && y < h {
                assert_eq!(c[0], Scalar::U32(0), "({x}, {y})");
                let v = ctx.buffer_get(img, [x, y, 0]).unwrap().lanes()[0];
                assert_eq!(v, Scalar::U32(1000 * y + 8 * x), "({x}, {y})");
            } else {
                assert_eq!(c[..3], [Scalar::U32(oob), Scalar::U32(x), Scalar::U32(y)]);
            }
        }
    }
    // Launches smaller than the buffers, and a single lane.
    compare(&mut ctx, &[img, codes], &[w - 3, h - 1]);
    compare(&mut ctx, &[img, codes], &[1]);
}
