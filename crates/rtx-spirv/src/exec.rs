//! The SPIR-V backend as an executor of the host's launches (`rtx_host::Executor`): the
//! specialised module's entry emitted as one shader, the plan's places bound (variable
//! blocks from `rtx_lower`'s layout, the host's buffers as they are), the range dispatched,
//! then the exception program for the indices that raised one, as every executor does.

use crate::emit::{emit, EmitOptions, Shader};
use crate::layout::*;
use crate::runner::{Device, VulkanError};
use rtx_core::Scope;
use rtx_host::device::DeviceScene;
use rtx_host::{
    Binding, Context, Executor, HostError, LaunchPlan, LaunchRange, LaunchRanges, Place, RunCounts,
};
use rtx_ir::{BufferId, Operand, ProgId};
use std::sync::OnceLock;

/// The SPIR-V executor. The Vulkan device opens on the first launch and stays open.
pub struct Spirv {
    validation: bool,
    device: OnceLock<Result<Device, VulkanError>>,
}

impl Default for Spirv {
    fn default() -> Spirv {
        Spirv::new()
    }
}

impl Spirv {
    /// An executor on the first Vulkan device; with the Khronos validation layer when the
    /// environment sets `RTX_VULKAN_VALIDATION=1`.
    pub fn new() -> Spirv {
        Spirv::with_validation(std::env::var("RTX_VULKAN_VALIDATION").is_ok_and(|v| v == "1"))
    }

    /// An executor that runs with the validation layer on or off (`true` fails a launch
    /// where the layer is missing).
    pub fn with_validation(validation: bool) -> Spirv {
        Spirv {
            validation,
            device: OnceLock::new(),
        }
    }

    /// The device, opened on first use.
    pub fn device(&self) -> Result<&Device, VulkanError> {
        self.device
            .get_or_init(|| Device::open(self.validation))
            .as_ref()
            .map_err(|e| e.clone())
    }

    /// Runs one range: the launch indices of `range`, one dispatch (and one more for the
    /// exception program when an index raised one).
    fn run_range(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        entry: usize,
        grid: [u32; 3],
        range: LaunchRange,
    ) -> Result<RunCounts, HostError> {
        let e = ctx
            .entries()
            .get(entry)
            .ok_or_else(|| host_err(format!("the context has no entry {entry}")))?;
        // Variable blocks: the entry's two programs, then every place of the plan.
        let mut places: Vec<Place> = vec![place_of(plan, e.raygen)?];
        places.push(match e.exception {
            Some(x) => place_of(plan, x)?,
            None => places[0],
        });
        places.extend(plan.places.iter().copied());
        let handles = buffer_handles(ctx, plan, &places)?;
        let opts = EmitOptions {
            aliased_buffers: aliased(&handles),
            ..EmitOptions::of(ctx)
        };
        let shader = emit(ctx.verified(), e.raygen, e.exception, &opts).map_err(host_err)?;
        let device = self.device().map_err(host_err)?;
        if shader.int64_atomics && !device.int64_atomics {
            return Err(host_err(format!(
                "the launch updates buffers with 64-bit atomics, and the Vulkan device `{}` has \
                 no shaderBufferInt64Atomics",
                device.name
            )));
        }
        let scene = ctx.device_scene()?;
        let tables = scene_tables(ctx, &scene, &places)?;
        let mut bindings = vec![Vec::new(), variable_blocks(plan, &shader, &places)];
        let total = range.len();
        bindings.push(vec![0; (STATUS_WORDS as u64 * total.max(1)) as usize]);
        bindings.push(tables);
        let debug = debug_words(total);
        bindings.push(vec![0; (DEBUG_RECORDS + debug) as usize]);
        let m = ctx.module();
        let mut params = vec![0u32; param_words(m.buffers.len())];
        let shares = upload_buffers(ctx, &handles, &mut params, &mut bindings);
        let (dispatch, row) = dispatch_size(total)?;
        params[P_GRID as usize..][..3].copy_from_slice(&grid);
        params[P_OFFSET as usize..][..3].copy_from_slice(&range.offset);
        params[P_SIZE as usize..][..3].copy_from_slice(&range.size);
        params[P_FUEL as usize] = ctx.config.interp.fuel.min(u32::MAX as u64) as u32;
        params[P_COUNT as usize] = total as u32;
        params[P_ROW as usize] = row;
        params[P_MODE as usize] = MODE_RAYGEN;
        params[P_DEBUG_WORDS as usize] = debug;
        bindings[BINDING_PARAMS as usize] = params;
        // A dispatch cannot be stopped part way: the time limit is checked when it ends
        // (fuel bounds each launch index meanwhile).
        let start = std::time::Instant::now();
        let over_time = |program: ProgId| -> Result<(), HostError> {
            match ctx.config.interp.time_limit {
                Some(limit) if start.elapsed() > limit => Err(host_err(
                    rtx_core::limits::time_limit_message(limit, &m.program(program).name),
                )),
                _ => Ok(()),
            }
        };
        device
            .run(&shader.words, &mut bindings, &shares, dispatch)
            .map_err(host_err)?;
        over_time(e.raygen)?;
        let status = |b: &[Vec<u32>], i: u64| {
            let r = &b[BINDING_STATUS as usize][(i * STATUS_WORDS as u64) as usize..];
            (r[0], r[1], [r[2], r[3], r[4]])
        };
        // Errors in launch order: the first index out of fuel ends the launch.
        let name = |p: ProgId| m.program(p).name.clone();
        for i in 0..total {
            let (state, _, detail) = status(&bindings, i);
            if state == STATE_OUT_OF_FUEL {
                return Err(out_of_fuel(ctx, &name(e.raygen), range.index(i)));
            }
            stopped(ctx, state, detail, range.index(i))?;
        }
        let exceptions = (0..total)
            .filter(|&i| status(&bindings, i).0 == STATE_EXCEPTION)
            .count() as u64;
        let rays: u64 = (0..total)
            .map(|i| {
                bindings[BINDING_STATUS as usize][(i * STATUS_WORDS as u64 + 5) as usize] as u64
            })
            .sum();
        if let (Some(exc), true) = (e.exception, exceptions > 0 && ctx.config.interp.exceptions) {
            bindings[BINDING_PARAMS as usize][P_MODE as usize] = MODE_EXCEPTION;
            device
                .run(&shader.words, &mut bindings, &shares, dispatch)
                .map_err(host_err)?;
            over_time(exc)?;
            for i in 0..total {
                let (state, code, detail) = status(&bindings, i);
                let [x, y, z] = range.index(i);
                stopped(ctx, state, detail, [x, y, z])?;
                if state == STATE_OUT_OF_FUEL {
                    return Err(out_of_fuel(ctx, &name(exc), [x, y, z]));
                }
                if state == STATE_EXCEPTION {
                    let trap = rtx_core::Trap::Exception { code, detail };
                    return Err(host_err(format!("launch index ({x}, {y}, {z}): {trap}")));
                }
            }
        }
        write_back(ctx, &handles, &bindings);
        print(ctx, &shader, &bindings[BINDING_DEBUG as usize], |i| {
            range.index(i)
        })?;
        Ok(RunCounts { exceptions, rays })
    }
}

fn host_err(e: impl std::fmt::Display) -> HostError {
    HostError::new(e.to_string())
}

impl Executor for Spirv {
    fn name(&self) -> &str {
        "SPIR-V"
    }

    /// One dispatch per range (a shard's tiles are several), each emitted, uploaded and read
    /// back on its own; an error stops at the first range that has one.
    fn run(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        entry: usize,
        grid: [u32; 3],
        ranges: &LaunchRanges,
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<RunCounts, HostError> {
        let mut sum = RunCounts::default();
        let mut before = 0;
        for &range in ranges.ranges() {
            let counts = self.run_range(ctx, plan, entry, grid, range)?;
            before += range.len();
            progress(before, ranges.len());
            sum.exceptions += counts.exceptions;
            sum.rays += counts.rays;
        }
        Ok(sum)
    }

    fn bounds(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        place: &Place,
        primitives: u32,
    ) -> Result<Vec<rtx_host::ReportedBox>, (u32, String)> {
        let at0 = |e: String| (0, e);
        let places = vec![*place];
        let handles = buffer_handles(ctx, plan, &places).map_err(|e| at0(e.to_string()))?;
        let opts = EmitOptions {
            aliased_buffers: aliased(&handles),
            ..EmitOptions::of(ctx)
        };
        let shader =
            crate::emit::emit_bounds(ctx.verified(), place.program, &opts).map_err(|e| at0(e.0))?;
        let device = self.device().map_err(|e| at0(e.0))?;
        let n = primitives as u64;
        let mut bindings = vec![
            Vec::new(),
            variable_blocks(plan, &shader, &places),
            vec![0; (BOUNDS_WORDS as u64 * n.max(1)) as usize],
            vec![0; SCENE_HEADER as usize],
            vec![0; (DEBUG_RECORDS + debug_words(n)) as usize],
        ];
        let mut params = vec![0u32; param_words(ctx.module().buffers.len())];
        let shares = upload_buffers(ctx, &handles, &mut params, &mut bindings);
        let (dispatch, row) = dispatch_size(n).map_err(|e| at0(e.to_string()))?;
        params[P_GRID as usize] = primitives;
        params[P_SIZE as usize..][..3].copy_from_slice(&[primitives, 1, 1]);
        params[P_FUEL as usize] = ctx.config.interp.fuel.min(u32::MAX as u64) as u32;
        params[P_COUNT as usize] = primitives;
        params[P_ROW as usize] = row;
        params[P_DEBUG_WORDS as usize] = debug_words(n);
        bindings[BINDING_PARAMS as usize] = params;
        if primitives > 0 {
            device
                .run(&shader.words, &mut bindings, &shares, dispatch)
                .map_err(|e| at0(e.0))?;
        }
        write_back(ctx, &handles, &bindings);
        // A bounds program prints with launch index 0, as on the interpreter.
        print(ctx, &shader, &bindings[BINDING_DEBUG as usize], |_| [0; 3])
            .map_err(|e| at0(e.to_string()))?;
        let rec = &bindings[BINDING_STATUS as usize];
        let name = &ctx.module().program(place.program).name;
        (0..primitives)
            .map(|p| {
                let r = &rec[(p * BOUNDS_WORDS) as usize..][..BOUNDS_WORDS as usize];
                match r[0] {
                    STATE_EXCEPTION => Err((
                        p,
                        rtx_core::Trap::Exception {
                            code: r[1],
                            detail: [r[2], r[3], r[4]],
                        }
                        .to_string(),
                    )),
                    STATE_OUT_OF_FUEL => Err((
                        p,
                        format!(
                            "out of fuel: @{name} ran more than {} block steps (a runaway loop?)",
                            ctx.config.interp.fuel
                        ),
                    )),
                    _ if r[5] != 0 => {
                        let f = |k: usize| f32::from_bits(r[k]);
                        Ok(Some(([f(6), f(7), f(8)], [f(9), f(10), f(11)])))
                    }
                    _ => Ok(None),
                }
            })
            .collect()
    }
}

/// The `printf` records of a dispatch, in launch order (position, then the ray generation
/// program's before the exception program's, then program order), printed as the launch's
/// configuration says; an error if some did not fit the debug buffer.
fn print(
    ctx: &Context,
    shader: &Shader,
    debug: &[u32],
    index: impl Fn(u64) -> [u32; 3],
) -> Result<(), HostError> {
    use rtx_core::config::PrintFilter;
    let dropped = debug[DEBUG_DROPPED as usize];
    let used = (debug[DEBUG_USED as usize] as usize).min(debug.len() - DEBUG_RECORDS as usize);
    let words = &debug[DEBUG_RECORDS as usize..][..used];
    let mut records = Vec::new();
    let mut at = 0;
    while at + DEBUG_HEADER as usize <= words.len() {
        let (site, pos, seq, n) = (words[at], words[at + 1], words[at + 2], words[at + 3]);
        let end = at + DEBUG_HEADER as usize + n as usize;
        if end > words.len() {
            break;
        }
        records.push(((pos, seq), site, &words[at + DEBUG_HEADER as usize..end]));
        at = end;
    }
    records.sort_by_key(|r| r.0);
    let filter = &ctx.config.interp.printf;
    let m = ctx.module();
    for ((pos, _), site, w) in records {
        if *filter == PrintFilter::Off {
            break;
        }
        if let PrintFilter::Index(i) = filter {
            if *i != index(pos as u64) {
                continue;
            }
        }
        let Some(p) = shader.printfs.get(site as usize) else {
            continue;
        };
        let mut it = w.iter().copied();
        let mut next = || it.next().unwrap_or(0);
        let values: Vec<rtx_core::Value> = p
            .types
            .iter()
            .map(|t| rtx_lower::words_value(m, *t, &mut next))
            .collect();
        let line = rtx_core::value::format_printf(&p.format, &values);
        match &ctx.config.print {
            Some(f) => f(&line),
            None => println!("{line}"),
        }
    }
    if dropped > 0 {
        return Err(host_err(format!(
            "{dropped} printf lines did not fit the SPIR-V debug buffer ({} words); print \
             from fewer launch indices (--printf X,Y)",
            debug.len() - DEBUG_RECORDS as usize
        )));
    }
    Ok(())
}

/// Workgroups for `total` invocations (rows of at most 65,535 groups), and the
/// invocations per row.
fn dispatch_size(total: u64) -> Result<([u32; 2], u32), HostError> {
    let groups = total.div_ceil(WORKGROUP as u64);
    let gx = groups.clamp(1, 65_535);
    let gy = groups.div_ceil(gx).max(1);
    if gy > 65_535 {
        return Err(host_err(format!(
            "a launch range of {total} indices is more than one SPIR-V dispatch covers"
        )));
    }
    Ok(([gx as u32, gy as u32], (gx * WORKGROUP as u64) as u32))
}

/// The host buffer of each of the module's buffers as the programs at `places` read them
/// (`None` where none reads it). One host buffer per name: a name bound to two buffers at
/// places of one launch is an error here (not yet bound per place); one host buffer may
/// have several names.
fn buffer_handles(
    ctx: &Context,
    plan: &LaunchPlan,
    places: &[Place],
) -> Result<Vec<Option<rtx_host::BufferHandle>>, HostError> {
    let m = ctx.module();
    let mut handles = Vec::new();
    for (i, decl) in m.buffers.iter().enumerate() {
        let id = BufferId::new(i);
        let mut bound = None;
        for pl in places.iter().filter(|pl| uses_buffer(ctx, pl.program, id)) {
            match (plan.buffer(pl, id), bound) {
                (None, _) => {
                    return Err(host_err(format!(
                        "buffer `{}` is not bound for @{}",
                        decl.name,
                        m.program(pl.program).name
                    )))
                }
                (Some(h), Some(b)) if h != b => {
                    return Err(host_err(format!(
                        "the SPIR-V backend binds one buffer per name in a launch, and `{}` \
                         is bound to two",
                        decl.name
                    )))
                }
                (Some(h), _) => bound = Some(h),
            }
        }
        handles.push(bound);
    }
    Ok(handles)
}

/// Whether two of the module's buffers are one host buffer (then every buffer's variable is
/// `Aliased`, and both names bind one device buffer).
fn aliased(handles: &[Option<rtx_host::BufferHandle>]) -> bool {
    handles
        .iter()
        .enumerate()
        .any(|(k, h)| h.is_some() && handles[..k].contains(h))
}

/// The buffers' words appended to `bindings` (an empty placeholder for a second name of a
/// host buffer), with their sizes in `params`; returns, per binding, the earlier binding
/// whose device buffer it shares.
fn upload_buffers(
    ctx: &Context,
    handles: &[Option<rtx_host::BufferHandle>],
    params: &mut [u32],
    bindings: &mut Vec<Vec<u32>>,
) -> Vec<Option<usize>> {
    let mut shares = vec![None; bindings.len()];
    for (i, bound) in handles.iter().enumerate() {
        let first = handles[..i].iter().position(|h| h.is_some() && h == bound);
        let words = match (bound, first) {
            (Some(h), _) => {
                let b = ctx.buffer(*h);
                params[(P_BUFFERS as usize) + 4 * i..][..3].copy_from_slice(&b.size());
                match first {
                    Some(_) => Vec::new(),
                    None => bytes_to_words(&b.map()),
                }
            }
            (None, _) => Vec::new(),
        };
        shares.push(first.map(|k| BINDING_FIRST_BUFFER as usize + k));
        bindings.push(words);
    }
    shares
}

/// The buffers back into the host's, as the shader left them.
fn write_back(ctx: &Context, handles: &[Option<rtx_host::BufferHandle>], bindings: &[Vec<u32>]) {
    for (k, h) in handles.iter().enumerate() {
        // A second name of a host buffer shares the first one's device buffer.
        if handles[..k].contains(h) {
            continue;
        }
        if let Some(h) = h {
            let words = &bindings[BINDING_FIRST_BUFFER as usize + k];
            let mut dst = ctx.buffer(*h).map_mut();
            for (c, w) in dst.chunks_exact_mut(4).zip(words) {
                c.copy_from_slice(&w.to_le_bytes());
            }
        }
    }
}

/// The launch error of an index that stopped short of its end for a reason other than an
/// exception or fuel: a trace the backend does not handle yet, or a missing node.
fn stopped(
    ctx: &Context,
    state: u32,
    detail: [u32; 3],
    [x, y, z]: [u32; 3],
) -> Result<(), HostError> {
    let node = |n: u32| {
        if (n as usize) < ctx.node_count() {
            format!("`{}`", ctx.node(rtx_host::NodeHandle(n)).name)
        } else {
            format!("{n}")
        }
    };
    let why = match state {
        STATE_UNSUPPORTED => format!(
            "the SPIR-V backend traces only into GeometryGroup nodes yet, and node {} is not one",
            node(detail[0])
        ),
        STATE_NO_NODE => format!(
            "trace on node {}, which does not exist ({} nodes)",
            detail[0],
            ctx.node_count()
        ),
        STATE_STACK_FULL => format!(
            "the traversal stack ({TRAVERSAL_STACK} entries) overflowed under node {} \
             (at box node {}, {} entries)",
            node(detail[0]),
            detail[1],
            detail[2]
        ),
        _ => return Ok(()),
    };
    Err(host_err(format!("launch index ({x}, {y}, {z}): {why}")))
}

/// The scene tables of `layout.rs` (`SCENE_*`), with each program's place an index into
/// `places` (the variable blocks).
fn scene_tables(ctx: &Context, s: &DeviceScene, places: &[Place]) -> Result<Vec<u32>, HostError> {
    let place = |program: ProgId, scope: Scope| -> Result<u32, HostError> {
        places
            .iter()
            .skip(2)
            .position(|p| p.program == program && p.scope == scope)
            .map(|i| i as u32 + 2)
            .ok_or_else(|| {
                host_err(format!(
                    "internal error: @{} has no place in the launch plan for {scope:?}",
                    ctx.module().program(program).name
                ))
            })
    };
    let prog = |p: Option<ProgId>| p.map_or(NONE, |p| p.index() as u32);
    let mut node_group = Vec::new();
    let mut node_mask = Vec::new();
    for (n, g) in s.node_group.iter().enumerate() {
        node_group.push(*g);
        node_mask.push(ctx.node(rtx_host::NodeHandle(n as u32)).ray_mask);
    }
    let roots: Vec<u32> = s
        .groups
        .iter()
        .flat_map(|g| [g.root, g.triangles as u32, g.binary_root])
        .collect();
    let mut tri_nodes = Vec::with_capacity(s.tri_nodes.len() * 64);
    for n in &s.tri_nodes {
        for side in [&n.lo, &n.hi] {
            for axis in side {
                tri_nodes.extend(axis.iter().map(|x| x.to_bits()));
            }
        }
        tri_nodes.extend(n.child);
        tri_nodes.extend(n.count);
    }
    let mut tri_blocks = Vec::with_capacity(s.tri_blocks.len() * BLOCK_WORDS as usize);
    for b in &s.tri_blocks {
        for v in &b.v {
            for a in v {
                tri_blocks.extend(a.iter().map(|x| x.to_bits()));
            }
        }
        tri_blocks.extend(b.prim);
    }
    let tri_prims: Vec<u32> = s.tri_prims.iter().flatten().copied().collect();
    let tri_info: Vec<u32> = s.tri_info.iter().flatten().copied().collect();
    let mut boxes = Vec::with_capacity(s.box_nodes.len() * NODE_WORDS as usize);
    for n in &s.box_nodes {
        for side in [&n.lo, &n.hi] {
            for axis in side {
                boxes.extend(axis.iter().map(|x| x.to_bits()));
            }
        }
        boxes.extend(n.child);
        boxes.extend(n.count);
    }
    let leaves: Vec<u32> = s.leaf_prims.iter().flatten().copied().collect();
    const _: () = assert!(rtx_host::device::NO_TRIANGLE == NONE);
    let box_tris: Vec<u32> = s.box_tris.iter().flatten().copied().collect();
    let tri_attrs: Vec<u32> = s.tri_attrs.iter().flatten().copied().collect();
    let mut instances = Vec::new();
    let mut materials = Vec::new();
    for (i, inst) in s.instances.iter().enumerate() {
        let count = inst.materials.first().map_or(0, |m| m.len()) as u32;
        let isect_place = match inst.intersection {
            Some(p) => place(p, inst.scope)?,
            None => NONE,
        };
        instances.extend([
            inst.ray_mask,
            prog(inst.intersection),
            isect_place,
            (materials.len() / MATERIAL_WORDS as usize) as u32,
            count,
            0,
        ]);
        for per_type in &inst.materials {
            for slot in 0..count as usize {
                let b = per_type.get(slot).copied();
                let scope = |m: u32| Scope::hit(i as u32, inst.geometry, m);
                let (ch, ah) = b.map_or((None, None), |b| (b.closest_hit, b.any_hit));
                let material = b.map_or(0, |b| b.material);
                let chp = ch.map(|p| place(p, scope(material))).transpose()?;
                let ahp = ah.map(|p| place(p, scope(material))).transpose()?;
                materials.extend([prog(ch), chp.unwrap_or(NONE), prog(ah), ahp.unwrap_or(NONE)]);
            }
        }
    }
    let mut miss = Vec::new();
    for rt in 0..ctx.ray_type_count() {
        let m = ctx.miss_program(rt);
        let mp = m.map(|p| place(p, Scope::default())).transpose()?;
        miss.extend([prog(m), mp.unwrap_or(NONE)]);
    }
    // Callee places: per variable block, each callable at that block's scope.
    let m = ctx.module();
    let callables: Vec<ProgId> = (0..m.programs.len())
        .map(ProgId::new)
        .filter(|&p| m.program(p).kind == rtx_ir::ProgramKind::Callable)
        .collect();
    let mut call_places = Vec::new();
    for pl in places {
        for &c in &callables {
            call_places.push(
                places
                    .iter()
                    .skip(2)
                    .position(|q| q.program == c && q.scope == pl.scope)
                    .map_or(NONE, |i| i as u32 + 2),
            );
        }
    }
    let mut out = vec![0u32; SCENE_HEADER as usize];
    out[SCENE_NODES as usize] = s.node_group.len() as u32;
    for (k, table) in [
        (SCENE_NODE_GROUP, node_group),
        (SCENE_NODE_MASK, node_mask),
        (SCENE_GROUP_ROOT, roots),
        (SCENE_BOX_NODES, boxes),
        (SCENE_LEAVES, leaves),
        (SCENE_INSTANCES, instances),
        (SCENE_MATERIALS, materials),
        (SCENE_MISS, miss),
        (SCENE_CALL_PLACES, call_places),
        (SCENE_TRI_NODES, tri_nodes),
        (SCENE_TRI_BLOCKS, tri_blocks),
        (SCENE_TRI_PRIMS, tri_prims),
        (SCENE_TRI_INFO, tri_info),
        (SCENE_LEAF_TRI, s.leaf_tri.clone()),
        (SCENE_BOX_TRIS, box_tris),
        (SCENE_TRI_ATTRS, tri_attrs),
    ] {
        out[k as usize] = out.len() as u32;
        out.extend(table);
    }
    Ok(out)
}

fn out_of_fuel(ctx: &Context, program: &str, [x, y, z]: [u32; 3]) -> HostError {
    host_err(format!(
        "out of fuel: @{program} at launch index ({x}, {y}, {z}) ran more than {} block steps (a runaway loop?)",
        ctx.config.interp.fuel
    ))
}

/// The plan's place of `program` (the entry's programs run at the context's scope).
fn place_of(plan: &LaunchPlan, program: ProgId) -> Result<Place, HostError> {
    plan.places
        .iter()
        .find(|p| p.program == program)
        .copied()
        .ok_or_else(|| host_err("internal error: an entry program has no place in the plan"))
}

/// Whether `program` names buffer `id`.
fn uses_buffer(ctx: &Context, program: ProgId, id: BufferId) -> bool {
    ctx.module()
        .program(program)
        .blocks
        .iter()
        .flat_map(|b| &b.insts)
        .any(|i| i.args.contains(&Operand::Buffer(id)))
}

/// Each place's variable block, one after another: every slot of `rtx_lower`'s layout
/// holding what the plan resolves for that read at that place (zeros where unbound).
fn variable_blocks(plan: &LaunchPlan, shader: &Shader, places: &[Place]) -> Vec<u32> {
    let mut out = vec![0u32; shader.block_words * places.len()];
    for (k, place) in places.iter().enumerate() {
        for slot in &shader.var_slots {
            if let Some((Binding::Value(v), _)) = plan.variable(place, slot.var, slot.scopes) {
                let mut words = Vec::new();
                rtx_lower::value_words(v, &mut words);
                let at = k * shader.block_words + slot.offset as usize / 4;
                out[at..at + words.len()].copy_from_slice(&words);
            }
        }
    }
    out
}

fn bytes_to_words(b: &[u8]) -> Vec<u32> {
    b.chunks(4)
        .map(|c| {
            let mut w = [0u8; 4];
            w[..c.len()].copy_from_slice(c);
            u32::from_le_bytes(w)
        })
        .collect()
}
