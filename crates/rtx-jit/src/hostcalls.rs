//! The host calls generated code makes (buffers, atomics, textures, math, printf, throw,
//! the clock check), each over a lane group with its mask, and the lane helpers they share.

use super::*;

/// The transforms of a lane group as `xform` reads them: 24 slabs of f32, the 3x4
/// row-major object-to-world matrix then the world-to-object one (identity for `None`),
/// then the same 24 entries in f64, two word slabs each (low first) from slab 24, then
/// `XFORM_MASK`: all ones in the lanes that have a transform (`xform` leaves the others'
/// values as they are).
pub(crate) fn xform_slabs(xf: &[Option<rtx_host::Transform>; LANES]) -> Vec<u32> {
    let mut out = vec![0u32; XFORM_SLABS * LANES];
    for (lane, t) in xf.iter().enumerate() {
        if t.is_some() {
            out[XFORM_MASK * LANES + lane] = u32::MAX;
        }
        let t = t.unwrap_or(rtx_core::Transform::IDENTITY);
        for (m, mat) in [t.object_to_world, t.world_to_object].iter().enumerate() {
            for i in 0..3 {
                for j in 0..4 {
                    let e = m * 12 + i * 4 + j;
                    out[e * LANES + lane] = (mat[i][j] as f32).to_bits();
                    let bits = mat[i][j].to_bits();
                    out[(24 + 2 * e) * LANES + lane] = bits as u32;
                    out[(25 + 2 * e) * LANES + lane] = (bits >> 32) as u32;
                }
            }
        }
    }
    out
}

/// Slabs of `xform_slabs`: 24 f32 entries, 24 f64 ones, the mask.
pub(crate) const XFORM_SLABS: usize = 73;
pub(crate) const XFORM_MASK: usize = 72;

pub(crate) fn index_of(idx: *const u32, lane: usize, dims: u8) -> [u32; 3] {
    let mut i = [0u32; 3];
    for (d, x) in i.iter_mut().enumerate().take(dims as usize) {
        // SAFETY: the JIT wrote `dims` slabs of LANES u32 at `idx`.
        *x = unsafe { *idx.add(d * LANES + lane) };
    }
    i
}

/// Calls `f(lane, element byte offset)` for each lane in `mask` whose index is inside the
/// buffer, and records BUFFER_INDEX_OUT_OF_RANGE for the others; returns those lanes.
pub(crate) fn each_lane(
    hc: &mut HostCx,
    b: &Buffer,
    mask: u32,
    idx: *const u32,
    mut f: impl FnMut(usize, usize),
) -> u32 {
    let mut fault = 0;
    let (size, dims, elem) = (b.size(), b.dimensions(), b.element_size());
    for lane in 0..LANES {
        if !lane_in(mask, lane) {
            continue;
        }
        // SAFETY: the JIT wrote `dims` slabs of LANES u32 at `idx`.
        let x = unsafe { *idx.add(lane) };
        let offset = if dims == 1 {
            // The common case, without the general index's loop (unused dimensions are 1).
            (x < size[0]).then_some(x as usize)
        } else {
            b.offset(index_of(idx, lane, dims))
        };
        match offset {
            Some(o) => f(lane, o * elem),
            None => {
                fault |= bit(lane);
                hc.faults[lane] = Some((
                    rtx_ir::opcodes::exception_codes::BUFFER_INDEX_OUT_OF_RANGE,
                    index_of(idx, lane, dims),
                ));
            }
        }
    }
    fault
}

/// Every `TIME_CHECK_INTERVAL` block steps: whether the launch is past its time limit
/// (then the first program to notice records the message). `program` is the running
/// program's index.
pub(crate) extern "C" fn host_poll(
    env: *mut Env,
    program: u32,
    _: u32,
    _: *const u32,
    _: *mut u32,
) -> u32 {
    // SAFETY: `env` and its host context outlive the call (the driver owns both).
    let Some(tc) = (unsafe { (*env).host.as_ref() }).and_then(|hc| hc.trace) else {
        return 0;
    };
    let Some((deadline, limit)) = tc.deadline else {
        return 0;
    };
    if Instant::now() < deadline {
        return 0;
    }
    let mut e = tc.error.lock().unwrap_or_else(|p| p.into_inner());
    if e.is_none() {
        let name = tc
            .ctx
            .module()
            .programs
            .get(program as usize)
            .map_or("?", |p| p.name.as_str());
        *e = Some((0, rtx_core::time_limit_message(limit, name)));
    }
    1
}

/// The error of a program that stopped with `status` (non-zero): the time limit's message
/// when that stopped it, else running out of fuel.
pub(crate) fn stopped(tc: &TraceCx, status: u32, what: &str) -> String {
    if status == STATUS_TIME_LIMIT {
        if let Some((_, e)) = tc.error.lock().unwrap_or_else(|p| p.into_inner()).clone() {
            return e;
        }
    }
    format!(
        "out of fuel: {what} ran more than {} block steps (a runaway loop?)",
        tc.ctx.config.interp.fuel
    )
}

/// `buf.size`: the size per dimension of buffer `buf` as bound for the calling program, in
/// the first scratch slabs of every masked lane.
pub(crate) extern "C" fn host_buf_size(
    env: *mut Env,
    buf: u32,
    mask: u32,
    _: *const u32,
    out: *mut u32,
) -> u32 {
    // SAFETY: `env` and its host context outlive the call (the driver owns both).
    let hc = unsafe { &*(*env).host };
    let Some(b) = hc.buffers.get(buf as usize).copied().flatten() else {
        return mask;
    };
    let size = b.size();
    for lane in (0..LANES).filter(|&l| lane_in(mask, l)) {
        for (k, s) in size.iter().enumerate() {
            // SAFETY: the scratch area holds at least 3 slabs of LANES u32.
            unsafe { *out.add(k * LANES + lane) = *s };
        }
    }
    0
}

pub(crate) extern "C" fn host_ld_buf(
    env: *mut Env,
    buf: u32,
    mask: u32,
    idx: *const u32,
    out: *mut u32,
) -> u32 {
    // SAFETY: `env` and its host context outlive the call (the driver owns both).
    let hc = unsafe { &mut *(*env).host };
    let Some(b) = hc.buffers.get(buf as usize).copied().flatten() else {
        return mask;
    };
    let guard;
    let data: &[u8] = match hc.read.get(buf as usize).copied().flatten() {
        Some(d) => d,
        None => {
            guard = b.map();
            &guard
        }
    };
    // The table outlives `hc`'s borrow (it is the binding's), so it is read without a copy.
    let packed: &[Option<Vec<u8>>] = hc.packed;
    if let Some(Some(sizes)) = packed.get(buf as usize) {
        // An element with predicates: a pred is one byte, a lane's word a mask.
        return each_lane(hc, b, mask, idx, |lane, mut a| {
            for (c, size) in sizes.iter().enumerate() {
                let w = if *size == 1 {
                    if data[a] != 0 {
                        u32::MAX
                    } else {
                        0
                    }
                } else {
                    u32::from_le_bytes([data[a], data[a + 1], data[a + 2], data[a + 3]])
                };
                a += *size as usize;
                // SAFETY: the scratch area holds the element's slabs after the index.
                unsafe { *out.add(c * LANES + lane) = w };
            }
        });
    }
    let comps = b.element_size() / 4;
    each_lane(hc, b, mask, idx, |lane, at| {
        let element = &data[at..at + 4 * comps];
        for (c, w) in element.chunks_exact(4).enumerate() {
            let w = u32::from_le_bytes([w[0], w[1], w[2], w[3]]);
            // SAFETY: the scratch area holds the element's slabs after the index.
            unsafe { *out.add(c * LANES + lane) = w };
        }
    })
}

pub(crate) extern "C" fn host_st_buf(
    env: *mut Env,
    buf: u32,
    mask: u32,
    idx: *const u32,
    val: *mut u32,
) -> u32 {
    // SAFETY: as in `host_ld_buf`.
    let hc = unsafe { &mut *(*env).host };
    let Some(b) = hc.buffers.get(buf as usize).copied().flatten() else {
        return mask;
    };
    if let Some(v) = hc.written.get(buf as usize).copied().flatten() {
        // Only written in this launch: no lock, each word an atomic store.
        let comps = b.element_size() / 4;
        return each_lane(hc, b, mask, idx, |lane, at| {
            assert!(at + 4 * comps <= v.len, "store past the buffer's contents");
            for c in 0..comps {
                // SAFETY: the JIT wrote the value's slabs after the index; the view's words
                // are 4-byte aligned, in bounds (checked above) and only ever stored to
                // atomically while the launch holds the guard.
                unsafe {
                    let w = *val.add(c * LANES + lane);
                    std::sync::atomic::AtomicU32::from_ptr(v.ptr.add(at + 4 * c).cast())
                        .store(w.to_le(), std::sync::atomic::Ordering::Relaxed);
                }
            }
        });
    }
    let mut data = b.map_mut();
    let packed: &[Option<Vec<u8>>] = hc.packed;
    if let Some(Some(sizes)) = packed.get(buf as usize) {
        // An element with predicates: a pred is stored as one byte, 1 for true.
        return each_lane(hc, b, mask, idx, |lane, mut at| {
            for (c, size) in sizes.iter().enumerate() {
                // SAFETY: the JIT wrote the value's slabs after the index.
                let w = unsafe { *val.add(c * LANES + lane) };
                if *size == 1 {
                    data[at] = u8::from(w != 0);
                } else {
                    data[at..at + 4].copy_from_slice(&w.to_le_bytes());
                }
                at += *size as usize;
            }
        });
    }
    let comps = b.element_size() / 4;
    each_lane(hc, b, mask, idx, |lane, at| {
        let element = &mut data[at..at + 4 * comps];
        for (c, w) in element.chunks_exact_mut(4).enumerate() {
            // SAFETY: the JIT wrote the value's slabs after the index.
            let v = unsafe { *val.add(c * LANES + lane) };
            w.copy_from_slice(&v.to_le_bytes());
        }
    })
}

/// Atomics, lane by lane in lane order, with the interpreter's arithmetic; `bufop` is the
/// buffer id with the operation in its top byte (add, min, max, exch, cas).
pub(crate) extern "C" fn host_atom(
    env: *mut Env,
    bufop: u32,
    mask: u32,
    idx: *const u32,
    val: *mut u32,
) -> u32 {
    use rtx_core::value::{binop, BinOp};
    use rtx_core::Scalar;
    // SAFETY: as in `host_ld_buf`.
    let hc = unsafe { &mut *(*env).host };
    let (buf, op) = (bufop & 0xFF_FFFF, bufop >> 24);
    let Some(b) = hc.buffers.get(buf as usize).copied().flatten() else {
        return mask;
    };
    let elem = match b.element_type() {
        Type::Scalar(s) => s,
        _ => return mask,
    };
    let words = rtx_lower::scalar_words(elem);
    let size = 4 * words;
    let mut data = b.map_mut();
    each_lane(hc, b, mask, idx, |lane, at| {
        // SAFETY: `val` is scratch slab 3, where the JIT wrote the operand's words, the
        // comparand's after them; the old value's words go after those (`Gen::atomic`).
        let read = |first: usize| {
            (0..words).fold(0u64, |acc, k| {
                acc | (unsafe { *val.add((first + k) * LANES + lane) } as u64) << (32 * k)
            })
        };
        let (a, c) = (read(0), read(words));
        let mut old = [0u8; 8];
        old[..size].copy_from_slice(&data[at..at + size]);
        let old = u64::from_le_bytes(old);
        let (o, a, c) = (
            Scalar::from_bits(elem, old),
            Scalar::from_bits(elem, a),
            Scalar::from_bits(elem, c),
        );
        let new = match op {
            0 => binop(BinOp::Add, o, a),
            1 => binop(BinOp::Min, o, a),
            2 => binop(BinOp::Max, o, a),
            3 => a,
            _ => {
                if o == a {
                    c
                } else {
                    o
                }
            }
        };
        data[at..at + size].copy_from_slice(&new.bits().to_le_bytes()[..size]);
        for k in 0..words {
            // SAFETY: the scratch area holds 16 slabs; these are 3 + 2 * words onwards.
            unsafe { *val.add((2 * words + k) * LANES + lane) = (old >> (32 * k)) as u32 };
        }
    })
}

/// `tex`: samples the bound sampler for each masked lane.
pub(crate) extern "C" fn host_tex(
    env: *mut Env,
    tex: u32,
    mask: u32,
    coord: *const u32,
    out: *mut u32,
) -> u32 {
    // SAFETY: as in `host_ld_buf`.
    let hc = unsafe { &mut *(*env).host };
    let Some((s, b)) = hc.textures.get(tex as usize).copied().flatten() else {
        return 0;
    };
    let dims = b.dimensions() as usize;
    for lane in 0..LANES {
        if !lane_in(mask, lane) {
            continue;
        }
        let mut c = [0f32; 3];
        for (d, x) in c.iter_mut().enumerate().take(dims) {
            // SAFETY: the JIT wrote one slab per coordinate.
            *x = f32::from_bits(unsafe { *coord.add(d * LANES + lane) });
        }
        let v = rtx_host::buffer::sample(s, b, c);
        for (k, l) in v.lanes().iter().enumerate() {
            // SAFETY: four result slabs follow.
            unsafe { *out.add(k * LANES + lane) = l.bits() as u32 };
        }
    }
    0
}

/// `out = f(x)` in the masked lanes of `slabs` f32 slabs.
///
/// # Safety
/// `x` and `out` hold `slabs` slabs of [`LANES`] words.
#[inline(always)]
unsafe fn each_f32(slabs: usize, mask: u32, x: *const u32, out: *mut u32, f: impl Fn(f32) -> f32) {
    for k in 0..slabs {
        for lane in (0..LANES).filter(|&l| lane_in(mask, l)) {
            let i = k * LANES + lane;
            // SAFETY: in the slabs, by the caller's promise.
            unsafe { *out.add(i) = f(f32::from_bits(*x.add(i))).to_bits() };
        }
    }
}

/// `sin`, `cos`, `exp`, `log`, `pow` and `offset_ray`: `code` is the operation in its low 7
/// bits (in that order), `MATH_F64` for f64 operands, and the component count above. f32 operands are in
/// slabs 0 to 3 (and 4 to 7 for `pow`'s exponent), f64 ones in two slabs per component from
/// slab 0 (and from `MATH_SLABS_F64`); results go to `out` in the operands' layout.
pub(crate) extern "C" fn host_math(
    _: *mut Env,
    code: u32,
    mask: u32,
    x: *const u32,
    out: *mut u32,
) -> u32 {
    use crate::codegen::MATH_F64;
    use rtx_core::value::{unop_f32, UnOp};
    let (op, n) = (code & 0x7F, (code >> 8) as usize);
    let f64s = code & MATH_F64 as u32 != 0;
    if op == crate::codegen::MATH_SIN_COS as u32 && !f64s {
        // Both with the interpreter's functions; the cos's slabs follow the sin's.
        let slabs = n.min(4);
        // SAFETY: the JIT wrote the operand slabs and reads both results' slabs.
        unsafe {
            for k in 0..slabs {
                for lane in (0..LANES).filter(|&l| lane_in(mask, l)) {
                    let i = k * LANES + lane;
                    let a = f32::from_bits(*x.add(i));
                    let (s, c) = (unop_f32(UnOp::Sin, a), unop_f32(UnOp::Cos, a));
                    *out.add(i) = s.to_bits();
                    *out.add(slabs * LANES + i) = c.to_bits();
                }
            }
        }
        return 0;
    }
    let unary = [UnOp::Sin, UnOp::Cos, UnOp::Exp, UnOp::Log].get(op as usize);
    if let (Some(&u), false) = (unary, f64s) {
        // The common case (sin and cos of f32 in shading) without the scalar enum, with a
        // loop for each operation that calls its function with little around it.
        let slabs = n.min(4);
        // SAFETY (each): the JIT wrote the operand slabs and reads the result slabs.
        unsafe {
            match u {
                UnOp::Sin => each_f32(slabs, mask, x, out, |a| unop_f32(UnOp::Sin, a)),
                UnOp::Cos => each_f32(slabs, mask, x, out, |a| unop_f32(UnOp::Cos, a)),
                UnOp::Exp => each_f32(slabs, mask, x, out, |a| unop_f32(UnOp::Exp, a)),
                _ => each_f32(slabs, mask, x, out, |a| unop_f32(UnOp::Log, a)),
            }
        }
        return 0;
    }
    // SAFETY: as above, for every operation and precision.
    unsafe { scalar_math(op, f64s, n, mask, x, out) }
}

/// [`host_math`] through the scalar enum: f64 operands, `pow` and `offset_ray`. Kept out of
/// line, so that the f32 functions' calls take no frame for it.
///
/// # Safety
/// `x` and `out` are [`host_math`]'s operand and result slabs.
#[inline(never)]
unsafe fn scalar_math(
    op: u32,
    f64s: bool,
    n: usize,
    mask: u32,
    x: *const u32,
    out: *mut u32,
) -> u32 {
    use crate::codegen::MATH_SLABS_F64;
    use rtx_core::value::{binop, unop, BinOp, UnOp};
    use rtx_core::Scalar;
    let (ty, words, second) = if f64s {
        (ScalarType::F64, 2, MATH_SLABS_F64)
    } else {
        (ScalarType::F32, 1, 4)
    };
    // SAFETY: the JIT wrote the operand slabs; `lane` < LANES.
    let read = |slab: usize, lane: usize| {
        let w = |k: usize| unsafe { *x.add((slab + k) * LANES + lane) } as u64;
        let bits = if words == 2 { w(0) | w(1) << 32 } else { w(0) };
        Scalar::from_bits(ty, bits)
    };
    for lane in 0..LANES {
        if !lane_in(mask, lane) {
            continue;
        }
        for k in 0..n {
            let a = read(k * words, lane);
            let r = match op {
                0 => unop(UnOp::Sin, a),
                1 => unop(UnOp::Cos, a),
                2 => unop(UnOp::Exp, a),
                3 => unop(UnOp::Log, a),
                4 => binop(BinOp::Pow, a, read(second + k * words, lane)),
                _ => binop(BinOp::OffsetRay, a, read(second + k * words, lane)),
            };
            for w in 0..words {
                // SAFETY: the result slabs follow the operands' in the scratch area, written
                // for the masked lanes only.
                unsafe { *out.add((k * words + w) * LANES + lane) = (r.bits() >> (32 * w)) as u32 };
            }
        }
    }
    0
}

/// `printf`: for each masked lane that the launch's printf filter lets through, formats
/// the arguments (their components in slabs, one after another) as the interpreter does and
/// sends the line to the context's print sink.
pub(crate) extern "C" fn host_printf(
    env: *mut Env,
    site: u32,
    mask: u32,
    args: *const u32,
    _: *mut u32,
) -> u32 {
    use rtx_core::config::PrintFilter;
    // SAFETY: the env and host context outlive the call.
    let env_ref = unsafe { &*env };
    let hc = unsafe { &*env_ref.host };
    let (Some(tc), Some(p)) = (hc.trace, hc.printfs.get(site as usize)) else {
        return 0;
    };
    let filter = &tc.ctx.config.interp.printf;
    if *filter == PrintFilter::Off {
        return 0;
    }
    let m = tc.ctx.module();
    for lane in 0..LANES {
        if !lane_in(mask, lane) {
            continue;
        }
        let index = index_of(env_ref.launch_index, lane, 3);
        if let PrintFilter::Index(i) = filter {
            if *i != index {
                continue;
            }
        }
        let mut slab = 0usize;
        // SAFETY: the JIT wrote one slab per argument component.
        let mut word = || {
            let w = unsafe { *args.add(slab * LANES + lane) };
            slab += 1;
            w
        };
        let values: Vec<Value> = p
            .types
            .iter()
            .map(|ty| rtx_lower::words_value(m, *ty, &mut word))
            .collect();
        let out = rtx_core::value::format_printf(&p.format, &values);
        match &tc.ctx.config.print {
            Some(f) => f(&out),
            None => println!("{out}"),
        }
    }
    0
}

/// `throw`: every masked lane stops with its code (codes below 1024 are INVALID_USER_CODE,
/// with the code as the detail, as the interpreter defines).
pub(crate) extern "C" fn host_throw(
    env: *mut Env,
    _: u32,
    mask: u32,
    _: *const u32,
    codes: *mut u32,
) -> u32 {
    use rtx_ir::opcodes::exception_codes as ec;
    // SAFETY: as in `host_ld_buf`.
    let hc = unsafe { &mut *(*env).host };
    for lane in 0..LANES {
        if lane_in(mask, lane) {
            // SAFETY: the JIT wrote one slab of codes.
            let code = unsafe { *codes.add(lane) };
            hc.faults[lane] = Some(if code < ec::USER_EXCEPTION_BASE {
                (ec::INVALID_USER_CODE, [code, 0, 0])
            } else {
                (code, [0; 3])
            });
        }
    }
    mask
}

/// Records the launch error `e` of launch index `index` (of the grid `dim`), named as the
/// interpreter names it; the launch reports the first index's in launch order.
pub(crate) fn record_error(tc: &TraceCx, index: [u32; 3], dim: [u32; 3], e: String) {
    let key = rtx_host::linear_index(index, dim);
    let [x, y, z] = index;
    let mut err = tc.error.lock().unwrap_or_else(|p| p.into_inner());
    if err.as_ref().is_none_or(|(k, _)| key < *k) {
        *err = Some((key, format!("launch index ({x}, {y}, {z}): {e}")));
    }
}

/// [`record_error`] for `lane` of the lane group running with `env`.
pub(crate) fn record_lane_error(tc: &TraceCx, env: &Env, lane: usize, e: String) {
    let [dx, dy, dz, _] = env.launch_dim;
    record_error(tc, index_of(env.launch_index, lane, 3), [dx, dy, dz], e);
}
