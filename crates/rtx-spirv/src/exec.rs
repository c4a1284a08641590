//! The SPIR-V backend as an executor of the host's launches (`rtx_host::Executor`): the
//! specialised module's entry emitted as one shader, the plan's places bound (variable
//! blocks from `rtx_lower`'s layout, the host's buffers as they are), the range dispatched,
//! then the exception program for the indices that raised one, as every executor does.

use crate::emit::{emit, Shader};
use crate::layout::*;
use crate::runner::{Device, VulkanError};
use rtx_host::{Binding, Context, Executor, HostError, LaunchPlan, LaunchRange, Place, RunCounts};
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
}

fn host_err(e: impl std::fmt::Display) -> HostError {
    HostError::new(e.to_string())
}

impl Executor for Spirv {
    fn name(&self) -> &str {
        "SPIR-V"
    }

    fn run(
        &self,
        ctx: &Context,
        plan: &LaunchPlan,
        entry: usize,
        grid: [u32; 3],
        range: LaunchRange,
        progress: &(dyn Fn(u64, u64) + Sync),
    ) -> Result<RunCounts, HostError> {
        let e = ctx
            .entries()
            .get(entry)
            .ok_or_else(|| host_err(format!("the context has no entry {entry}")))?;
        let shader = emit(ctx.verified(), e.raygen, e.exception).map_err(host_err)?;
        let device = self.device().map_err(host_err)?;
        let places: Vec<Place> = std::iter::once(e.raygen)
            .chain(e.exception)
            .map(|p| place_of(plan, p))
            .collect::<Result<_, _>>()?;
        let mut bindings = vec![Vec::new(), variable_blocks(plan, &shader, &places)];
        let total = range.len();
        bindings.push(vec![0; (STATUS_WORDS as u64 * total.max(1)) as usize]);
        let m = ctx.module();
        let mut handles = Vec::new();
        let mut params = vec![0u32; param_words(m.buffers.len())];
        for (i, decl) in m.buffers.iter().enumerate() {
            let id = BufferId::new(i);
            let h = plan.buffer(&places[0], id);
            if let (Some(pl), Some(h)) = (places.get(1), h) {
                if plan.buffer(pl, id) != Some(h) {
                    return Err(host_err(format!(
                        "the SPIR-V backend binds one buffer per name for a launch, and \
                         `{}` is bound differently for the exception program",
                        decl.name
                    )));
                }
            }
            let words = match h {
                Some(h) => {
                    let b = ctx.buffer(h);
                    let size = b.size();
                    params[(P_BUFFERS as usize) + 4 * i..][..3].copy_from_slice(&size);
                    bytes_to_words(&b.map())
                }
                None => {
                    if let Some(p) = places.iter().find(|pl| uses_buffer(ctx, pl.program, id)) {
                        return Err(host_err(format!(
                            "buffer `{}` is not bound for @{}",
                            decl.name,
                            m.program(p.program).name
                        )));
                    }
                    Vec::new()
                }
            };
            handles.push(h);
            bindings.push(words);
        }
        let groups = total.div_ceil(WORKGROUP as u64);
        let gx = groups.clamp(1, 65_535);
        let gy = groups.div_ceil(gx).max(1);
        if gy > 65_535 {
            return Err(host_err(format!(
                "a launch range of {total} indices is more than one SPIR-V dispatch covers"
            )));
        }
        params[P_GRID as usize..][..3].copy_from_slice(&grid);
        params[P_OFFSET as usize..][..3].copy_from_slice(&range.offset);
        params[P_SIZE as usize..][..3].copy_from_slice(&range.size);
        params[P_FUEL as usize] = ctx.config.interp.fuel.min(u32::MAX as u64) as u32;
        params[P_COUNT as usize] = total as u32;
        params[P_ROW as usize] = (gx * WORKGROUP as u64) as u32;
        params[P_MODE as usize] = MODE_RAYGEN;
        bindings[BINDING_PARAMS as usize] = params;
        let dispatch = [gx as u32, gy as u32];
        device
            .run(&shader.words, &mut bindings, dispatch)
            .map_err(host_err)?;
        let status = |b: &[Vec<u32>], i: u64| {
            let r = &b[BINDING_STATUS as usize][(i * STATUS_WORDS as u64) as usize..];
            (r[0], r[1], [r[2], r[3], r[4]])
        };
        // Errors in launch order: the first index out of fuel ends the launch.
        let name = |p: ProgId| m.program(p).name.clone();
        for i in 0..total {
            if status(&bindings, i).0 == STATE_OUT_OF_FUEL {
                return Err(out_of_fuel(ctx, &name(e.raygen), range.index(i)));
            }
        }
        let exceptions = (0..total)
            .filter(|&i| status(&bindings, i).0 == STATE_EXCEPTION)
            .count() as u64;
        if let (Some(exc), true) = (e.exception, exceptions > 0 && ctx.config.interp.exceptions) {
            bindings[BINDING_PARAMS as usize][P_MODE as usize] = MODE_EXCEPTION;
            device
                .run(&shader.words, &mut bindings, dispatch)
                .map_err(host_err)?;
            for i in 0..total {
                let (state, code, detail) = status(&bindings, i);
                let [x, y, z] = range.index(i);
                if state == STATE_OUT_OF_FUEL {
                    return Err(out_of_fuel(ctx, &name(exc), [x, y, z]));
                }
                if state == STATE_EXCEPTION {
                    let trap = rtx_core::Trap::Exception { code, detail };
                    return Err(host_err(format!("launch index ({x}, {y}, {z}): {trap}")));
                }
            }
        }
        // The buffers back into the host's, as the shader left them.
        for (k, h) in handles.iter().enumerate() {
            if let Some(h) = h {
                let words = &bindings[BINDING_FIRST_BUFFER as usize + k];
                let mut dst = ctx.buffer(*h).map_mut();
                for (c, w) in dst.chunks_exact_mut(4).zip(words) {
                    c.copy_from_slice(&w.to_le_bytes());
                }
            }
        }
        progress(total, total);
        Ok(RunCounts {
            exceptions,
            rays: 0,
        })
    }

    fn bounds(
        &self,
        ctx: &Context,
        _: &LaunchPlan,
        place: &Place,
        _: u32,
    ) -> Result<Vec<rtx_host::ReportedBox>, (u32, String)> {
        Err((
            0,
            format!(
                "the SPIR-V backend does not run bounds programs yet (@{})",
                ctx.module().program(place.program).name
            ),
        ))
    }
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
