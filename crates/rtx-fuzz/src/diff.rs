//! The differential oracle: a generated program runs on the reference interpreter and on
//! the JIT under every schedule, over the same triangle scene and input; every output
//! buffer must be bit-identical, and so must the count of launch indices that raised an
//! exception. A launch error (out of fuel, time limit, a host failure) on one executor and
//! not the other is a finding too.

use crate::gen::{Generated, OUT_WORDS};
use rtx_host::*;
use rtx_interp::Launch;
use rtx_ir::{ScalarType, Type};

fn u32s() -> Type {
    Type::Scalar(ScalarType::U32)
}

/// Triangles around the origin, facing every axis, some shared edges: rays from generated
/// origins and directions hit, graze and miss them.
fn scene_mesh() -> TriangleMesh {
    let mut m = TriangleMesh::default();
    let quads: [[[f32; 3]; 4]; 3] = [
        [
            [-1.0, -1.0, 2.0],
            [1.0, -1.0, 2.0],
            [1.0, 1.0, 2.0],
            [-1.0, 1.0, 2.0],
        ],
        [
            [-2.0, 0.0, -2.0],
            [2.0, 0.0, -2.0],
            [2.0, 0.0, 2.0],
            [-2.0, 0.0, 2.0],
        ],
        [
            [0.5, -3.0, -3.0],
            [0.5, 3.0, -3.0],
            [0.5, 3.0, 3.0],
            [0.5, -3.0, 3.0],
        ],
    ];
    for q in quads {
        let b = m.vertices.len() as u32;
        m.vertices.extend(q);
        m.indices.push([b, b + 1, b + 2]);
        m.indices.push([b, b + 2, b + 3]);
    }
    m
}

/// The context of a generated program: its buffers, a geometry group of `scene_mesh`
/// The context of a generated program's `module` (as generated, or what a pass pipeline
/// made of it): its buffers, a geometry group of `scene_mesh` with one material (closest
/// hit and any hit for ray type 0), the miss program, entry 0.
pub fn context_for(
    module: rtx_ir::Verified,
    g: &Generated,
) -> Result<(Context, Vec<BufferHandle>), String> {
    let mut ctx = Context::new(module);
    let h = |e: HostError| e.to_string();
    let rg = ctx.program("rg").map_err(h)?;
    let exc = ctx.program("exc").map_err(h)?;
    ctx.add_entry(rg, Some(exc)).map_err(h)?;
    let ms = ctx.program("ms").map_err(h)?;
    ctx.set_miss(0, Some(ms)).map_err(h)?;
    let mat = ctx.create_material("m");
    let ch = ctx.program("ch").map_err(h)?;
    let ah = ctx.program("ah").map_err(h)?;
    ctx.set_closest_hit(mat, 0, Some(ch)).map_err(h)?;
    ctx.set_any_hit(mat, 0, Some(ah)).map_err(h)?;
    let geo = ctx.create_triangles("tris", scene_mesh()).map_err(h)?;
    let inst = ctx.create_instance("tris", geo, vec![mat]).map_err(h)?;
    let accel = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx
        .create_geometry_group("top", vec![inst], accel)
        .map_err(h)?;
    ctx.set(Object::Context, "top", top).map_err(h)?;
    let w = g.width;
    let mut bufs = Vec::new();
    for (name, size) in [
        ("inp", crate::gen::INPUT_WORDS as u32),
        ("out", w * OUT_WORDS as u32),
        ("scratch", w * crate::gen::SCRATCH_WORDS as u32),
        ("acc", 4),
        ("codes", w),
    ] {
        let b = ctx.create_buffer(u32s(), &[size]).map_err(h)?;
        ctx.set(Object::Context, name, b).map_err(h)?;
        bufs.push(b);
    }
    ctx.buffer(bufs[0]).write_u32s(&g.input).map_err(h)?;
    // Generated loops are bounded: a small fuel is plenty, and a time limit guards the rest.
    ctx.config.interp.fuel = 1_000_000;
    ctx.config.interp.time_limit = Some(std::time::Duration::from_secs(20));
    Ok((ctx, bufs))
}

fn words(b: &[u8]) -> Vec<u32> {
    b.chunks(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Runs `g` on every executor; `Err` describes the first difference.
pub fn check(g: &Generated, module: rtx_ir::Verified) -> Result<(), String> {
    let (mut ctx, bufs) = context_for(module, g)?;
    let init: Vec<Vec<u8>> = bufs.iter().map(|b| ctx.buffer(*b).map().clone()).collect();
    let dims = [g.width];
    let interp = ctx.launch(0, &dims).map_err(|e| e.to_string());
    let want: Vec<Vec<u8>> = bufs.iter().map(|b| ctx.buffer(*b).map().clone()).collect();
    let names = ["inp", "out", "scratch", "acc", "codes"];
    let cache = rtx_jit::Cache::new();
    for schedule in [
        rtx_jit::Schedule::Recursive,
        rtx_jit::Schedule::LaneGroups,
        rtx_jit::Schedule::Regroup { tile: 16 },
    ] {
        for (b, i) in bufs.iter().zip(&init) {
            ctx.buffer(*b).map_mut().copy_from_slice(i);
        }
        let jit = rtx_jit::launch_opts(
            &mut ctx,
            0,
            &dims,
            &cache,
            &rtx_jit::LaunchOptions { schedule },
        );
        let jit = match jit {
            Ok((stats, _)) => Ok(stats),
            // What the JIT does not compile yet is a gap, not a difference: the generator
            // only writes what it compiles, so this is a finding as well.
            Err(e) => Err(e.0),
        };
        match (&interp, &jit) {
            (Ok(a), Ok(b)) => {
                if a.exceptions != b.exceptions {
                    return Err(format!(
                        "{schedule:?}: {} launch indices raised exceptions on the interpreter, {} on the JIT",
                        a.exceptions, b.exceptions
                    ));
                }
            }
            (Err(a), Err(b)) => {
                // Both stopped (out of fuel): only the kind of stop must agree.
                let kind = |s: &str| s.contains("out of fuel") || s.contains("time limit");
                if kind(a) != kind(b) {
                    return Err(format!("{schedule:?}: interpreter: {a}\nJIT: {b}"));
                }
                continue;
            }
            (a, b) => {
                return Err(format!(
                    "{schedule:?}: interpreter: {:?}\nJIT: {:?}",
                    a.as_ref().map(|_| "ok"),
                    b.as_ref().map(|_| "ok")
                ))
            }
        }
        for (k, (b, w)) in bufs.iter().zip(&want).enumerate() {
            let got = ctx.buffer(*b).map().clone();
            if got != *w {
                let (g32, w32) = (words(&got), words(w));
                let first = g32.iter().zip(&w32).position(|(a, b)| a != b).unwrap_or(0);
                return Err(format!(
                    "{schedule:?}: buffer `{}` differs first at word {first}: interpreter {:#010x}, JIT {:#010x}",
                    names[k], w32[first], g32[first]
                ));
            }
        }
    }
    Ok(())
}
