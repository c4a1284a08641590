//! Every filetest with a launch, on both executors: the launch its directives describe is
//! built as a host scene (`rtx_host::Context`) and run on the interpreter over the raw
//! module (no passes) and on the JIT after the default passes, with every JIT schedule.
//! Each written buffer's bytes, the number of launch indices that raised an exception, the
//! printed lines and any launch error must be identical; so an opcode, type or program kind
//! that the JIT cannot compile, or compiles differently, fails the filetest that uses it.
//!
//! The brute-force scene of the directives becomes: per instance, a programmable geometry
//! whose bounds program reports one box around everything (so traversal visits every
//! primitive, as brute force does, though in its own order), a material per slot, the
//! instance's transform above its own GeometryGroup; node 0 is a Group of all of them and
//! node `i + 1` the node of instance `i`.

use crate::interpret::Directives;
use rtx_host::{BuildQuality, Context, Matrix, NodeHandle, Object, Passes};
use rtx_interp::Launch;
use rtx_ir::{Module, Verified};
use std::sync::{Arc, Mutex};

/// The bounds program every instance's geometry gets: one box around everything.
const BOUNDS: &str = "\nbounds @rtx_filetest_everywhere {\nentry:\n    report_bounds.f32 <-1e18, -1e18, -1e18>, <1e18, 1e18, 1e18>\n    ret\n}\n";

/// What a launch left: each written buffer's bytes, the exception count, the printed lines,
/// or the launch's error.
#[derive(PartialEq, Debug)]
struct Outcome {
    buffers: Vec<(String, Vec<u8>)>,
    exceptions: u64,
    printed: Vec<String>,
    error: Option<String>,
}

/// Runs the file's launch on both executors and compares what they leave.
pub fn compare(src: &str) -> Result<(), String> {
    let with_bounds = format!("{src}{BOUNDS}");
    let v = rtx_reader::parse_and_verify(&with_bounds)
        .map_err(|d| rtx_reader::render("with a bounds program", &with_bounds, &d))?;
    let d = crate::interpret::directives(&v, src, None)?;
    let reference = outcome(&v, &d, None)?;
    for schedule in [
        rtx_jit::Schedule::Recursive,
        rtx_jit::Schedule::LaneGroups,
        rtx_jit::Schedule::Regroup { tile: 16 },
    ] {
        let got = outcome(&v, &d, Some(schedule))?;
        if got != reference {
            return Err(format!(
                "the JIT ({schedule:?}, after the passes) and the interpreter (raw module) differ:\n\
                 interpreter: {reference:?}\njit:         {got:?}"
            ));
        }
    }
    Ok(())
}

/// The launch of `d` on a fresh scene: the interpreter over the raw module (`jit` None), or
/// the JIT with `schedule` after the default passes.
fn outcome(
    v: &Verified,
    d: &Directives,
    jit: Option<rtx_jit::Schedule>,
) -> Result<Outcome, String> {
    let (mut ctx, written) = scene(v, d)?;
    let printed = Arc::new(Mutex::new(Vec::new()));
    let sink = printed.clone();
    ctx.config.interp = d.config.clone();
    ctx.config.print = Some(Arc::new(move |l: &str| {
        sink.lock().unwrap().push(l.to_string())
    }));
    // One thread and one tile order, so that the printed lines come in one order.
    ctx.config.threads = Some(1);
    let dims = &d.dim[..];
    let result = match jit {
        None => {
            ctx.config.passes.passes = Passes::None;
            ctx.launch(0, dims).map_err(|e| e.to_string())
        }
        Some(schedule) => rtx_jit::launch_opts(
            &mut ctx,
            0,
            dims,
            &rtx_jit::Cache::new(),
            &rtx_jit::LaunchOptions { schedule },
        )
        .map(|(stats, _)| stats)
        .map_err(|e| e.to_string()),
    };
    let (exceptions, error) = match result {
        Ok(s) => (s.exceptions, None),
        Err(e) => (0, Some(error_kind(e))),
    };
    // A stopped launch leaves what each executor had done by then, which may differ.
    let buffers = if error.is_some() {
        Vec::new()
    } else {
        written
            .into_iter()
            .map(|(name, h)| (name, ctx.buffer(h).map().clone()))
            .collect()
    };
    let printed = printed.lock().unwrap().clone();
    Ok(Outcome {
        buffers,
        exceptions,
        printed,
        error,
    })
}

/// The limit a stopped launch names. The executors count fuel in their own units (the
/// interpreter instructions per launch index, the JIT block steps per lane group), so the
/// messages differ; which limit stopped the launch must not.
fn error_kind(e: String) -> String {
    for kind in ["out of fuel", "time limit"] {
        if e.contains(kind) {
            return kind.to_string();
        }
    }
    e
}

/// The host scene of `d`, and the written buffers by name.
#[allow(clippy::type_complexity)]
fn scene(
    v: &Verified,
    d: &Directives,
) -> Result<(Context, Vec<(String, rtx_host::BufferHandle)>), String> {
    let m: &Module = v.module();
    let h = |e: rtx_host::HostError| e.to_string();
    let mut ctx = Context::new(v.clone());
    ctx.add_entry(d.raygen, d.exception).map_err(h)?;
    for (rt, p) in &d.host.miss {
        ctx.set_miss(*rt, Some(*p)).map_err(h)?;
    }
    let bounds = m
        .find_program("rtx_filetest_everywhere")
        .ok_or("the bounds program is missing")?;
    let mut nodes = Vec::new();
    for (i, inst) in d.host.instances.iter().enumerate() {
        let geo = ctx
            .create_geometry(&format!("g{i}"), inst.primitives, bounds, inst.intersection)
            .map_err(h)?;
        let mut mats = Vec::new();
        for (k, slot) in inst.materials.iter().enumerate() {
            let mat = ctx.create_material(&format!("m{i}.{k}"));
            for (rt, (ch, ah)) in slot {
                ctx.set_closest_hit(mat, *rt, *ch).map_err(h)?;
                ctx.set_any_hit(mat, *rt, *ah).map_err(h)?;
            }
            mats.push(mat);
        }
        let gi = ctx
            .create_instance(&format!("i{i}"), geo, mats)
            .map_err(h)?;
        for (name, val) in &inst.variables {
            ctx.set(Object::Instance(gi), name, val.clone())
                .map_err(h)?;
        }
        let acc = ctx.create_acceleration(BuildQuality::Sah);
        let mut node = ctx
            .create_geometry_group(&format!("gg{i}"), vec![gi], acc)
            .map_err(h)?;
        if let Some(t) = inst.transform {
            let matrix = Matrix {
                forward: t.object_to_world,
                inverse: t.world_to_object,
            };
            node = ctx
                .create_transform(&format!("t{i}"), matrix, Some(node))
                .map_err(h)?;
        }
        nodes.push(node);
    }
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_group("top", nodes.clone(), acc).map_err(h)?;
    let node_of = |n: u32| -> Result<NodeHandle, String> {
        match n {
            0 => Ok(top),
            n => nodes
                .get(n as usize - 1)
                .copied()
                .ok_or_else(|| format!("node {n}: there is no instance {}", n - 1)),
        }
    };
    for (name, val) in &d.host.variables {
        match val {
            rtx_core::Value::Node(n) => ctx.set(Object::Context, name, node_of(*n)?),
            v => ctx.set(Object::Context, name, v.clone()),
        }
        .map_err(h)?;
    }
    let mut written = Vec::new();
    for (name, buf) in &d.host.buffers {
        let buf = buf.borrow();
        let Some(decl) = m.buffers.iter().find(|b| &b.name == name) else {
            return Err(format!("`{name}`: textures have no host scene here"));
        };
        let handle = ctx
            .create_buffer(decl.elem, &buf.size[..decl.dims as usize])
            .map_err(h)?;
        let [w, hgt, _] = buf.size;
        for (k, val) in buf.data.iter().enumerate() {
            let k = k as u32;
            let at = [k % w, k / w % hgt, k / (w * hgt)];
            ctx.buffer_set(handle, at, val).map_err(h)?;
        }
        ctx.set(Object::Context, name, handle).map_err(h)?;
        if d.buffer_order.contains(name) {
            written.push((name.clone(), handle));
        }
    }
    written.sort_by_key(|(name, _)| d.buffer_order.iter().position(|n| n == name));
    Ok((ctx, written))
}
