//! f64 rays through a [`TriBvh`]: the same nodes and blocks, culled by the f64 slab test
//! (conservative over the grown f32 boxes) and decided by the f64 watertight test, one
//! triangle at a time. Slower than the f32 kernels, and exact to f64.

use crate::node::{Slab, EMPTY_SLOT};
use crate::triangle::intersect_f64;
use crate::tris::{Candidates, TriBlock4, TriBvh, Verdict, EMPTY_LANE, WIDTH};

/// An f64 ray: origin, direction and the interval [tmin, tmax].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray64 {
    pub org: [f64; 3],
    pub dir: [f64; 3],
    pub tmin: f64,
    pub tmax: f64,
}

impl TriBvh {
    /// Visits the blocks of the leaves whose boxes `ray` enters within its interval, nearest
    /// box first. `block` gets the interval's end so far and may narrow it; it returns
    /// whether to stop (then so does this, returning true).
    pub fn visit_f64(
        &self,
        ray: &Ray64,
        tmax: &mut f64,
        mut block: impl FnMut(&TriBlock4, &mut f64) -> bool,
    ) -> bool {
        let bad = |x: f64| x.is_nan();
        if self.nodes.is_empty()
            || ray.org.iter().chain(&ray.dir).any(|&x| bad(x))
            || bad(ray.tmin)
            || bad(*tmax)
        {
            return false;
        }
        let slab = Slab::new(ray.org, ray.dir);
        let mut stack: Vec<(u32, u32, f64)> = vec![(0, 0, ray.tmin)];
        while let Some((child, count, entry)) = stack.pop() {
            if entry > *tmax {
                continue;
            }
            if count > 0 {
                for b in &self.blocks[child as usize..(child + count) as usize] {
                    if block(b, tmax) {
                        return true;
                    }
                }
                continue;
            }
            let n = &self.nodes[child as usize];
            // Far first on the stack, so the nearest is popped next (ties: the later slot
            // first, as in the f32 kernels).
            let mut order = [(0f64, 0usize); WIDTH];
            let mut m = 0;
            for k in 0..WIDTH {
                if n.child[k] == EMPTY_SLOT {
                    continue;
                }
                let Some(e) = slab.enter_slot(n, k, ray.tmin, *tmax) else {
                    continue;
                };
                let mut j = m;
                while j > 0 && order[j - 1].0 < e {
                    order[j] = order[j - 1];
                    j -= 1;
                }
                order[j] = (e, k);
                m += 1;
            }
            stack.extend(order[..m].iter().map(|&(e, k)| (n.child[k], n.count[k], e)));
        }
        false
    }

    /// Traverses with an f64 ray, reporting each hit within its narrowing interval to `c`
    /// in the order [`TriBvh::visit_f64`] meets the blocks, lane by lane. Returns whether
    /// `c` stopped it.
    pub fn traverse_f64<C: Candidates>(&self, ray: &Ray64, c: &mut C) -> bool {
        let mut tmax = ray.tmax;
        let mut best = u32::MAX;
        self.visit_f64(ray, &mut tmax, |b, tmax| {
            for k in 0..4 {
                if b.prim[k] == EMPTY_LANE {
                    break;
                }
                let tri = b.triangle(k).map(|p| p.map(|x| x as f64));
                let Some(h) = intersect_f64(ray.org, ray.dir, tri, ray.tmin, *tmax) else {
                    continue;
                };
                if crate::kernel::ties_lose(h.t == *tmax, b.prim[k], best) {
                    continue;
                }
                match c.hit(b.prim[k], &h) {
                    Verdict::Ignore => {}
                    Verdict::Accept => {
                        *tmax = h.t;
                        best = b.prim[k];
                    }
                    Verdict::AcceptStop | Verdict::Stop => return true,
                }
            }
            false
        })
    }
}
