//! Special registers (`sreg`) and `xform`: values the program reads from its environment
//! rather than from its registers.

use super::*;

impl Gen<'_, '_> {
    /// `sreg`: the launch index and size, the ray, the hit, the ray type, the exception.
    pub(super) fn sreg(&mut self, inst: &Inst) -> Result<Vec<Comp>, String> {
        let unsupported = || format!("`{}` is not handled by the JIT yet", inst.opcode.keyword());
        let elem = inst.ty.and_then(|t| t.elem());
        Ok({
            let Operand::Semantic(s) = inst.args[0] else {
                return Err(unsupported());
            };
            let n = inst.ty.and_then(|t| t.lanes()).unwrap_or(1) as usize;
            match s {
                Semantic::LaunchIndex => self.env_slabs(env::LAUNCH_INDEX, 0, n, types::I32X4),
                Semantic::LaunchDim => (0..n)
                    .map(|k| {
                        let d = self.b.ins().load(
                            types::I32,
                            self.flags,
                            self.env,
                            env::LAUNCH_DIM + 4 * k as i32,
                        );
                        [self.b.ins().splat(types::I32X4, d); HALVES]
                    })
                    .collect(),
                Semantic::RayOrigin
                | Semantic::RayDirection
                | Semantic::RayTmin
                | Semantic::RayTmax
                | Semantic::HitT
                    if elem == Some(ScalarType::F64) =>
                {
                    // The f64 words (`slabs::RaySlabs`).
                    let (field, first) = match s {
                        Semantic::RayOrigin => (env::RAY64, 0),
                        Semantic::RayDirection => (env::RAY64, 6),
                        Semantic::RayTmin => (env::RAY64, 12),
                        Semantic::RayTmax => (env::RAY64, 14),
                        _ => (env::HIT_T64, 0),
                    };
                    self.env_slabs(field, first, 2 * n, types::I32X4)
                }
                Semantic::RayOrigin
                | Semantic::RayDirection
                | Semantic::RayTmin
                | Semantic::RayTmax
                | Semantic::HitT
                | Semantic::PrimitiveIndex => {
                    let (field, first) = match s {
                        Semantic::RayOrigin => (env::RAY, 0),
                        Semantic::RayDirection => (env::RAY, 3),
                        Semantic::RayTmin => (env::RAY, 6),
                        Semantic::RayTmax => (env::RAY, 7),
                        Semantic::HitT => (env::HIT_T, 0),
                        _ => (env::PRIM, 0),
                    };
                    let ty = if s == Semantic::PrimitiveIndex {
                        types::I32X4
                    } else {
                        types::F32X4
                    };
                    self.env_slabs(field, first, n, ty)
                }
                Semantic::RayType => {
                    let t = self
                        .b
                        .ins()
                        .load(types::I32, self.flags, self.env, env::RAY_TYPE);
                    vec![[self.b.ins().splat(types::I32X4, t); HALVES]]
                }
                Semantic::ExceptionCode | Semantic::ExceptionDetail => {
                    let first = if s == Semantic::ExceptionCode { 0 } else { 1 };
                    self.env_slabs(env::EXCEPTION, first, n, types::I32X4)
                }
            }
        })
    }

    /// Slabs `first..first + count` of the block the `Env` pointer at offset `field` points
    /// to, as vectors of `ty`.
    fn env_slabs(&mut self, field: i32, first: usize, count: usize, ty: Cty) -> Vec<Comp> {
        let base = self.b.ins().load(types::I64, self.flags, self.env, field);
        (first..first + count)
            .map(|k| {
                std::array::from_fn(|h| {
                    let off = (k * LANES * 4 + 16 * h) as i32;
                    self.b.ins().load(ty, self.flags, base, off)
                })
            })
            .collect()
    }

    /// `xform` of an f32 point, vector or normal by each lane's transform.
    pub(super) fn xform(&mut self, inst: &Inst) -> Result<Vec<Comp>, String> {
        Ok({
            // Each lane's matrices, rounded to f32, in 24 slabs: object to world then
            // world to object, 3x4 row-major. Normals use the other matrix's linear
            // part transposed. Sums run left to right without FMA, as the interpreter's.
            let (first, point, transpose) = xform_matrix(inst)?;
            let v = self.operand(inst, 1)?;
            let base = self
                .b
                .ins()
                .load(types::I64, self.flags, self.env, env::XFORMS);
            let mut out = std::vec::Vec::new();
            for i in 0..3usize {
                let acc: Comp = std::array::from_fn(|h| {
                    let mut acc = None;
                    for j in 0..4usize {
                        if j == 3 && !point {
                            break;
                        }
                        let e = if transpose { j * 4 + i } else { i * 4 + j };
                        let r = self.b.ins().load(
                            types::F32X4,
                            self.flags,
                            base,
                            ((first + e) * LANES * 4 + 16 * h) as i32,
                        );
                        let term = if j == 3 {
                            r
                        } else {
                            let x = self.as_ty(v[j][h], types::F32X4);
                            self.b.ins().fmul(r, x)
                        };
                        acc = Some(match acc {
                            None => term,
                            Some(a) => self.b.ins().fadd(a, term),
                        });
                    }
                    acc.unwrap()
                });
                out.push(acc);
            }
            self.keep_untransformed(&mut out, &v);
            out
        })
    }

    /// Lanes without a transform keep `v` itself (the `XFORM_MASK` slab of `env.xforms`),
    /// as the interpreter's `xform` does: no arithmetic, so -0.0, infinities and NaNs pass.
    pub(super) fn keep_untransformed(&mut self, out: &mut [Comp], v: &[Comp]) {
        let base = self
            .b
            .ins()
            .load(types::I64, self.flags, self.env, env::XFORMS);
        let has: Comp = std::array::from_fn(|h| {
            let off = (crate::hostcalls::XFORM_MASK * LANES * 4 + 16 * h) as i32;
            self.b.ins().load(types::I32X4, self.flags, base, off)
        });
        for (o, x) in out.iter_mut().zip(v) {
            *o = std::array::from_fn(|h| {
                let ty = self.b.func.dfg.value_type(o[h]);
                let x = self.as_ty(x[h], ty);
                self.blend(has[h], o[h], x)
            });
        }
    }
}

/// Which matrix `xform` applies (the first of its 12 entries in the transform slabs), to a
/// point or not, transposed (normals) or not.
pub(super) fn xform_matrix(inst: &Inst) -> Result<(usize, bool, bool), String> {
    use rtx_ir::XformKind as X;
    let Operand::Xform(k) = inst.args[0] else {
        return Err("`xform` without its kind".into());
    };
    Ok(match k {
        X::PointToWorld => (0, true, false),
        X::VectorToWorld => (0, false, false),
        X::NormalToWorld => (12, false, true),
        X::PointToObject => (12, true, false),
        X::VectorToObject => (12, false, false),
        X::NormalToObject => (0, false, true),
    })
}
