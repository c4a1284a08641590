//! The closest hit and miss calls of a launch, resolved before it starts: for every
//! geometry instance, material slot and ray type, the program that shades a hit there, the
//! scope it runs with and its compiled code and bindings; for every ray type, the miss
//! program's. A packet's shading then indexes a table (as a GPU's shader binding table)
//! instead of following the instance to its material and hashing the scope chain.
//!
//! The table only caches what [`resolve`] gives for [`material_of`] and [`hit_scope`]: a
//! record that cannot be resolved (a slot the instance lacks, a material with no closest
//! hit program for the ray type, a program the launch did not bind) is absent, and the
//! caller takes the general path, which reports what is wrong.

use super::*;

/// One closest hit or miss call, resolved.
#[derive(Clone, Copy)]
pub(crate) struct Record<'a> {
    pub(crate) program: ProgId,
    pub(crate) with: rtx_core::Scope,
    pub(crate) callee: &'a Compiled,
    pub(crate) bound: &'a Bound<'a>,
    /// The instance's mesh, for a hit on built-in triangles.
    pub(crate) mesh: Option<&'a rtx_host::TriangleMesh>,
}

/// Every closest hit and miss call of a launch ([`Record`]), by instance, slot and ray type.
pub(crate) struct Records<'a> {
    ray_types: usize,
    /// Per instance: its first record; its slots follow, ray types fastest.
    first: Vec<usize>,
    hits: Vec<Option<Record<'a>>>,
    misses: Vec<Option<Record<'a>>>,
}

impl<'a> Records<'a> {
    /// No records: every packet takes the general path (a launch that shades nothing, such
    /// as a bounds program's).
    pub(crate) fn none() -> Records<'a> {
        Records {
            ray_types: 0,
            first: Vec::new(),
            hits: Vec::new(),
            misses: Vec::new(),
        }
    }

    /// The records of `ctx`'s instances, with the launch's compiled programs and bindings.
    pub(crate) fn new(
        ctx: &'a Context,
        ray_types: u32,
        bound: &'a rustc_hash::FxHashMap<ChainKey, Bound<'a>>,
    ) -> Records<'a> {
        let ray_types = ray_types as usize;
        let record = |program: ProgId, with, mesh| {
            let bound = bound.get(&(program, with))?;
            Some(Record {
                program,
                with,
                callee: &bound.callee,
                bound,
                mesh,
            })
        };
        let mut first = Vec::with_capacity(ctx.instance_count());
        let mut hits = Vec::new();
        for i in 0..ctx.instance_count() {
            let instance = rtx_host::InstanceHandle(i as u32);
            let inst = ctx.instance(instance);
            let mesh = match &ctx.geometry(inst.geometry).kind {
                rtx_host::GeometryKind::Triangles(mesh) => Some(mesh),
                _ => None,
            };
            first.push(hits.len());
            for &m in &inst.materials {
                for rt in 0..ray_types as u32 {
                    let program = ctx.material(m).hit_programs(rt).0;
                    let with = hit_scope(ctx, instance, m);
                    hits.push(program.and_then(|p| record(p, with, mesh)));
                }
            }
        }
        let misses = (0..ray_types as u32)
            .map(|rt| record(ctx.miss_program(rt)?, rtx_core::Scope::default(), None))
            .collect();
        Records {
            ray_types,
            first,
            hits,
            misses,
        }
    }

    /// The closest hit call of a hit on `instance`'s material `slot` by a ray of `ray_type`.
    /// A slot the instance lacks finds none, rather than another instance's record (no
    /// packet brings one today: a scene where a slot may be missing filters every
    /// candidate, so its packets are shaded the general way).
    #[inline]
    pub(crate) fn hit(
        &self,
        instance: rtx_host::InstanceHandle,
        slot: u32,
        ray_type: u32,
    ) -> Option<&Record<'a>> {
        let (slot, rt) = (slot as usize, ray_type as usize);
        let first = *self.first.get(instance.index())?;
        let end = self.first.get(instance.index() + 1).copied();
        let end = end.unwrap_or(self.hits.len());
        if rt >= self.ray_types || slot >= (end - first) / self.ray_types.max(1) {
            return None;
        }
        self.hits[first + slot * self.ray_types + rt].as_ref()
    }

    /// The miss call of a ray of `ray_type`.
    #[inline]
    pub(crate) fn miss(&self, ray_type: u32) -> Option<&Record<'a>> {
        self.misses.get(ray_type as usize)?.as_ref()
    }
}
