//! What a compiled program reads of its call: the pooled words and frames its calls take,
//! the ray and hit slabs `sreg` reads, the lanes' slabs gathered for a call (rays, hits,
//! primitives, attributes) and the built-in triangle attributes computed for them.

use super::*;

thread_local! {
    /// Buffers of earlier calls on this thread, so that a call (one per candidate of
    /// programmable geometry) allocates nothing. Calls nest, so this is a pool, not one
    /// buffer.
    static WORDS: std::cell::RefCell<Vec<Vec<u32>>> = const { std::cell::RefCell::new(Vec::new()) };
    static FRAMES: std::cell::RefCell<Vec<Vec<u128>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// `n` zeroed words from the pool.
pub(crate) fn take_words(n: usize) -> Vec<u32> {
    let mut v = pop_words();
    v.clear();
    v.resize(n, 0);
    v
}

fn pop_words() -> Vec<u32> {
    WORDS.with(|p| p.borrow_mut().pop()).unwrap_or_default()
}

/// `n` words from the pool, holding whatever an earlier call left.
pub(crate) fn take_dirty_words(n: usize) -> Vec<u32> {
    let mut v = pop_words();
    if v.len() < n {
        v.resize(n, 0);
    }
    v
}

pub(crate) fn give_words(v: Vec<u32>) {
    WORDS.with(|p| p.borrow_mut().push(v));
}

/// The continuation staging area of a program with `bytes` of continuation frame
/// (`env.cont`): pooled words, or for a program with none (so nothing reads it) a small
/// zeroed block of the caller's. Pooled words are not cleared (1,920 bytes for the AO
/// closest hit program, on every call): the verifier proves that a `cont.restore` follows
/// a `cont.save` of its slot on every path from the program's entry, so a lane reads only
/// what it wrote in this call, and a masked lane's words are never observed.
pub(crate) struct ContWords {
    pooled: Option<Vec<u32>>,
    none: [u32; LANES],
}

impl ContWords {
    pub(crate) fn new(bytes: u32) -> ContWords {
        ContWords {
            pooled: (bytes > 0).then(|| take_dirty_words(bytes as usize * LANES)),
            none: [0; LANES],
        }
    }

    pub(crate) fn as_mut_ptr(&mut self) -> *mut u32 {
        match &mut self.pooled {
            Some(w) => w.as_mut_ptr(),
            None => self.none.as_mut_ptr(),
        }
    }

    pub(crate) fn finish(self) {
        if let Some(w) = self.pooled {
            give_words(w);
        }
    }
}

/// A frame of at least `bytes` (16-byte aligned) from the pool. It is not cleared: a frame
/// holds registers, which the verifier proves written before they are read, the PCs, which
/// the caller sets, and scratch slabs, which each host call writes before it reads them;
/// what an earlier call left reaches only masked lanes, which nothing observes.
pub(crate) fn take_frame(bytes: u32) -> Vec<u128> {
    let mut v = FRAMES.with(|p| p.borrow_mut().pop()).unwrap_or_default();
    let n = (bytes as usize).div_ceil(16);
    if v.len() < n {
        v.resize(n, 0);
    }
    v
}

pub(crate) fn give_frame(v: Vec<u128>) {
    FRAMES.with(|p| p.borrow_mut().push(v));
}

/// What `sreg` reads of the ray and the hit, per lane, in the precision the read asks for
/// (`codegen::special`): the ray as 8 f32 slabs (origin, direction, tmin, tmax) and the hit
/// distance as one; for a program that reads them in f64, the same in f64 words (low words
/// first). The host rounds with `as f32`, as the interpreter's `sreg` does.
pub(crate) struct RaySlabs {
    pub(crate) ray: [u32; 8 * LANES],
    pub(crate) hit_t: [u32; LANES],
    /// The f64 words (16 slabs of the ray, then 2 of the hit distance), only for a program
    /// that reads them (`Compiled::reads_f64_ray`).
    pub(crate) wide: Option<Vec<u32>>,
}

impl RaySlabs {
    pub(crate) fn new(wide: bool) -> RaySlabs {
        RaySlabs {
            ray: [0; 8 * LANES],
            hit_t: [0; LANES],
            wide: wide.then(|| take_words(18 * LANES)),
        }
    }

    /// Where `sreg` finds the f64 ray and hit distance (null when no program reads them).
    pub(crate) fn wide_ptrs(&self) -> (*const u32, *const u32) {
        match &self.wide {
            Some(w) => (w.as_ptr(), w[16 * LANES..].as_ptr()),
            None => (std::ptr::null(), std::ptr::null()),
        }
    }

    /// Returns the f64 words to the pool.
    pub(crate) fn finish(self) {
        if let Some(w) = self.wide {
            give_words(w);
        }
    }

    /// Lane `lane`'s ray, with the `tmax` its program sees.
    pub(crate) fn set_ray(&mut self, lane: usize, r: &rtx_host::Ray, tmax: f64) {
        // In range by construction, which lets the compiler drop the bounds checks.
        let lane = lane % LANES;
        let vals = [
            r.origin[0],
            r.origin[1],
            r.origin[2],
            r.direction[0],
            r.direction[1],
            r.direction[2],
            r.tmin,
            tmax,
        ];
        for (k, x) in vals.into_iter().enumerate() {
            self.ray[k * LANES + lane] = (x as f32).to_bits();
        }
        if let Some(w) = &mut self.wide {
            for (k, x) in vals.into_iter().enumerate() {
                let bits = x.to_bits();
                w[2 * k * LANES + lane] = bits as u32;
                w[(2 * k + 1) * LANES + lane] = (bits >> 32) as u32;
            }
        }
    }

    pub(crate) fn set_hit_t(&mut self, lane: usize, t: f64) {
        let lane = lane % LANES;
        self.hit_t[lane] = (t as f32).to_bits();
        if let Some(w) = &mut self.wide {
            w[16 * LANES + lane] = t.to_bits() as u32;
            w[17 * LANES + lane] = (t.to_bits() >> 32) as u32;
        }
    }
}

/// The bits of f32 `w` after a round trip through f64, as the interpreter's f64 ray gives
/// them back: the same, except that a signalling NaN comes back quiet (its quiet bit set,
/// its payload kept, as the hardware's conversions do). Written with integers, because the
/// compiler folds `x as f64 as f32` to `x`, signalling NaNs included.
#[inline]
pub(crate) fn through_f64(w: u32) -> u32 {
    let nan = (w & 0x7fff_ffff) > 0x7f80_0000;
    w | (nan as u32) << 22
}

/// Where the rays of a `trace`'s lanes are.
#[derive(Clone, Copy)]
pub(crate) enum TracedRays<'r> {
    /// Each lane's ray, `None` for a lane whose query did not finish.
    Rays(&'r [Option<rtx_host::Ray>; LANES]),
    /// The trace's f32 argument slabs ([`traced_ray`]), for the lanes of `live`.
    Args {
        args: &'r [u32; 9 * LANES],
        code: u32,
        live: u32,
    },
}

impl TracedRays<'_> {
    /// The lanes whose queries finished.
    pub(crate) fn live(&self) -> u32 {
        match self {
            TracedRays::Rays(r) => (0..LANES)
                .filter(|&l| r[l].is_some())
                .fold(0, |m, l| m | bit(l)),
            TracedRays::Args { live, .. } => *live,
        }
    }

    fn ray(&self, lane: usize) -> Option<rtx_host::Ray> {
        match self {
            TracedRays::Rays(r) => r[lane],
            TracedRays::Args { args, code, live } => {
                lane_in(*live, lane).then(|| traced_ray(args.as_ptr(), lane, *code).1)
            }
        }
    }
}

/// What a program reads of its lanes' rays and hits, as slabs: the ray and hit distance,
/// each hit's primitive, and the attribute block (the module's, so the same for every
/// program).
pub(crate) struct LaneSlabs {
    pub(crate) ray: RaySlabs,
    pub(crate) prim: [u32; LANES],
    pub(crate) attrs: Vec<u32>,
}

impl LaneSlabs {
    /// The slabs of `mask`'s lanes of `rays` and `hits`, each lane's ray with its `tmax`, the
    /// ray in f64 words too when `wide`. A lane's attributes are those of its triangle hit,
    /// computed, or its column of `attrs` (programmable geometry's, as reported); zero
    /// otherwise.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn gather(
        tc: &TraceCx,
        mask: u32,
        rays: TracedRays,
        hits: &[Option<rtx_host::QueryHit>; LANES],
        tmax: &[f64; LANES],
        attrs: Option<&[u32]>,
        wide: bool,
    ) -> LaneSlabs {
        let mut s = LaneSlabs::empty(tc, wide);
        let words = match rays {
            TracedRays::Args { args, .. } if !wide => Some(args),
            _ => None,
        };
        if let Some(w) = words {
            // What `set_ray` writes of a ray read from these words: each word through f64
            // and back (which quiets a signalling NaN, as the reading did).
            for (d, &x) in s.ray.ray.iter_mut().zip(&w[LANES..]) {
                *d = through_f64(x);
            }
        }
        let mask = mask & rays.live();
        for lane in 0..LANES {
            if !lane_in(mask, lane) {
                continue;
            }
            match words {
                Some(_) => s.ray.ray[7 * LANES + lane % LANES] = (tmax[lane] as f32).to_bits(),
                None => {
                    let r = rays.ray(lane).expect("a live lane has a ray");
                    s.ray.set_ray(lane, &r, tmax[lane]);
                }
            }
            let Some(h) = &hits[lane] else { continue };
            s.ray.set_hit_t(lane, h.t);
            s.prim[lane] = h.primitive;
            let triangles = triangle_attrs(tc.ctx, &tc.triangle_slabs, h, |slab, w| {
                s.attrs[slab * LANES + lane] = w;
            });
            if let (false, Some(a)) = (triangles, attrs) {
                for (w, x) in s.attrs.iter_mut().zip(a).skip(lane).step_by(LANES) {
                    *w = *x;
                }
            }
        }
        s
    }

    /// Zeroed slabs for the module's attribute block, with the f64 ray words when `wide`.
    pub(crate) fn empty(tc: &TraceCx, wide: bool) -> LaneSlabs {
        LaneSlabs {
            ray: RaySlabs::new(wide),
            prim: [0; LANES],
            attrs: take_words(tc.attr_total.max(1) as usize * LANES),
        }
    }

    /// Returns the words to the pools.
    pub(crate) fn finish(self) {
        give_words(self.attrs);
        self.ray.finish();
    }
}

/// Where the built-in triangle attributes the module declares start in the attribute
/// block: barycentrics, normal, shading normal, uv.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct TriangleSlabs(pub(crate) [Option<usize>; 4]);

impl TriangleSlabs {
    pub(crate) fn new(m: &rtx_ir::Module, attr_slabs: &[Option<u32>]) -> TriangleSlabs {
        let names = [
            "triangle_barycentrics",
            "triangle_normal",
            "triangle_shading_normal",
            "triangle_uv",
        ];
        TriangleSlabs(names.map(|n| {
            m.attributes
                .iter()
                .position(|a| a.name == n)
                .and_then(|i| attr_slabs[i])
                .map(|s| s as usize)
        }))
    }
}

/// Writes the attribute words of a built-in triangle hit with `put(slab, word)`, computing
/// only the attributes the module declares; nothing for programmable geometry. Returns
/// whether the hit is on built-in triangles.
pub(crate) fn triangle_attrs(
    ctx: &Context,
    slabs: &TriangleSlabs,
    h: &rtx_host::QueryHit,
    put: impl FnMut(usize, u32),
) -> bool {
    let inst = ctx.instance(h.instance);
    let rtx_host::GeometryKind::Triangles(mesh) = &ctx.geometry(inst.geometry).kind else {
        return false;
    };
    mesh_triangle_attrs(mesh, slabs, h, put);
    true
}

/// [`triangle_attrs`] of a hit on `mesh`, its instance's mesh.
#[inline]
pub(crate) fn mesh_triangle_attrs(
    mesh: &rtx_host::TriangleMesh,
    slabs: &TriangleSlabs,
    h: &rtx_host::QueryHit,
    mut put: impl FnMut(usize, u32),
) {
    let [bary, normal, shading, uv] = slabs.0;
    if slabs.0.iter().all(Option::is_none) {
        return;
    }
    let mut write = |start: Option<usize>, vals: &[f32]| {
        if let Some(s) = start {
            for (k, v) in vals.iter().enumerate() {
                put(s + k, v.to_bits());
            }
        }
    };
    write(bary, &h.barycentrics);
    if shading.is_some() || uv.is_some() {
        let ta =
            rtx_host::triangle_attributes(mesh, h.primitive, h.barycentrics[0], h.barycentrics[1]);
        write(normal, &ta.normal);
        write(shading, &ta.shading_normal);
        write(uv, &ta.uv);
    } else if normal.is_some() {
        write(normal, &rtx_host::triangle_normal(mesh, h.primitive));
    }
}
