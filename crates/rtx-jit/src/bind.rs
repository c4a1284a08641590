//! Each place of the host's launch plan that the JIT runs, bound: its variable block,
//! buffers and textures, resolved through the plan before the launch starts.

use super::*;

pub(crate) fn chain_key(place: &Place) -> ChainKey {
    (place.program, place.scope)
}

/// Every place of the plan whose program the JIT runs, bound.
pub(crate) fn bind_all<'c>(
    ctx: &'c Context,
    plan: &LaunchPlan,
    c: &Compiled,
    programs: &rustc_hash::FxHashMap<ProgId, std::sync::Arc<Compiled>>,
) -> rustc_hash::FxHashMap<ChainKey, Bound<'c>> {
    plan.places
        .iter()
        .filter_map(|pl| {
            let callee = programs.get(&pl.program)?.clone();
            Some((chain_key(pl), bind(ctx, plan, c, pl, callee)))
        })
        .collect()
}

/// The bindings a program at `place` reads, as the plan resolves them: each variable read
/// (a variable with the scopes its reads search) in its slot of the variable block.
pub(crate) fn bind<'c>(
    ctx: &'c Context,
    plan: &LaunchPlan,
    c: &Compiled,
    place: &Place,
    callee: std::sync::Arc<Compiled>,
) -> Bound<'c> {
    let m = ctx.module();
    let mut vars = vec![0u8; c.vars_size.max(4)];
    for slot in &c.var_slots {
        let off = slot.offset;
        if let Some((Binding::Value(val), _)) = plan.variable(place, slot.var, slot.scopes) {
            let mut words = Vec::new();
            rtx_lower::value_words(val, &mut words);
            for (k, w) in words.iter().enumerate() {
                let at = off as usize + 4 * k;
                vars[at..at + 4].copy_from_slice(&w.to_le_bytes());
            }
        }
    }
    let buffers: Vec<_> = (0..m.buffers.len())
        .map(|i| plan.buffer(place, BufferId::new(i)).map(|h| ctx.buffer(h)))
        .collect();
    let textures = (0..m.textures.len())
        .map(|i| {
            plan.texture(place, TextureId::new(i)).map(|h| {
                let s = ctx.texture(h);
                (s, ctx.buffer(s.buffer))
            })
        })
        .collect();
    let packed = m
        .buffers
        .iter()
        .map(|b| {
            let words = rtx_lower::components(m, b.elem)?;
            words.contains(&ScalarType::Pred).then(|| {
                words
                    .iter()
                    .map(|s| if *s == ScalarType::Pred { 1 } else { 4 })
                    .collect()
            })
        })
        .collect();
    Bound {
        callee,
        vars,
        views: vec![BufView::NONE; buffers.len()],
        written: vec![None; buffers.len()],
        buffers,
        read: Vec::new(),
        textures,
        packed,
    }
}
