//! What the traversal tests share: random numbers, triangle sets, a BVH builder and the
//! brute-force oracle (the scalar triangle test over every triangle, no traversal code).
#![allow(dead_code)]

use obvhs::aabb::Aabb;
use obvhs::bvh2::builder::build_bvh2;
use obvhs::BvhBuildParams;
use rtx_bvh::node::pad_nodes;
use rtx_bvh::triangle::{intersect_f32, intersect_f64, intersect_fast};
use rtx_bvh::TriangleTest;
use rtx_bvh::{Ray32, Ray64, TriBvh};

pub type Tri = [[f32; 3]; 3];

pub struct Rng(pub u64);
impl Rng {
    pub fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next()
    }
}

pub fn build(tris: &[Tri], max_leaf: u32) -> TriBvh {
    let boxes: Vec<Aabb> = tris
        .iter()
        .map(|t| {
            let v = t.map(glam::Vec3A::from);
            Aabb::new(v[0].min(v[1]).min(v[2]), v[0].max(v[1]).max(v[2]))
        })
        .collect();
    let mut params = BvhBuildParams::medium_build();
    params.pre_split = false;
    params.max_prims_per_leaf = max_leaf;
    let mut bvh = build_bvh2(&boxes, params, &mut Default::default());
    pad_nodes(&mut bvh);
    let t = TriBvh::from_bvh2(&bvh, |p| tris[p as usize]);
    t.validate(true).expect("a valid tree");
    t
}

/// A soup of small random triangles in a box, and a few large ones across it.
pub fn soup(n: usize, seed: u64) -> Vec<Tri> {
    let mut r = Rng(seed);
    let mut tris = Vec::new();
    for i in 0..n {
        let size = if i % 50 == 0 { 6.0 } else { 0.4 };
        let c = [r.range(-5.0, 5.0), r.range(-5.0, 5.0), r.range(-5.0, 5.0)];
        tris.push([0, 1, 2].map(|_| [0, 1, 2].map(|a| c[a] + r.range(-size, size))));
    }
    tris
}

/// A grid of unit squares in the plane z = 0, two triangles each, sharing every edge and
/// vertex: a ray through an edge or vertex must hit one of them.
pub fn grid(n: usize) -> Vec<Tri> {
    let mut tris = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let (x, y) = (i as f32, j as f32);
            let p = [
                [x, y, 0.0],
                [x + 1.0, y, 0.0],
                [x + 1.0, y + 1.0, 0.0],
                [x, y + 1.0, 0.0],
            ];
            tris.push([p[0], p[1], p[2]]);
            tris.push([p[0], p[2], p[3]]);
        }
    }
    tris
}

/// The surface of the cube `[0, n]^3` moved by `offset`, unit squares of two triangles each,
/// wound outward; and its points where rays start on the surface: every vertex and the
/// midpoint of every square's edges (exact in f32 for offsets up to 2^20).
pub fn cube_surface(n: usize, offset: f32) -> (Vec<Tri>, Vec<[f32; 3]>) {
    let (mut tris, mut points) = (Vec::new(), Vec::new());
    let n = n as f32;
    for axis in 0..3 {
        for side in [0.0, n] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            for i in 0..n as usize {
                for j in 0..n as usize {
                    let at = |du: f32, dv: f32| {
                        let mut p = [0.0; 3];
                        p[axis] = side + offset;
                        p[u] = i as f32 + du + offset;
                        p[v] = j as f32 + dv + offset;
                        p
                    };
                    let q = [at(0.0, 0.0), at(1.0, 0.0), at(1.0, 1.0), at(0.0, 1.0)];
                    if side == 0.0 {
                        tris.push([q[0], q[2], q[1]]);
                        tris.push([q[0], q[3], q[2]]);
                    } else {
                        tris.push([q[0], q[1], q[2]]);
                        tris.push([q[0], q[2], q[3]]);
                    }
                    points.extend([at(0.0, 0.0), at(0.5, 0.0), at(0.0, 0.5), at(0.5, 0.5)]);
                }
            }
        }
    }
    (tris, points)
}

/// The f64 closest hit by brute force (ties at equal `t`: the lowest primitive) among the
/// triangles `keep` allows.
pub fn brute64(tris: &[Tri], ray: &Ray64, keep: impl Fn(u32) -> bool) -> Option<(f64, u32)> {
    let mut best: Option<(f64, u32)> = None;
    for (p, t) in tris.iter().enumerate() {
        if !keep(p as u32) {
            continue;
        }
        let tmax = best.map_or(ray.tmax, |b| b.0);
        let t64 = t.map(|v| v.map(|x| x as f64));
        if let Some(h) = intersect_f64(ray.org, ray.dir, t64, ray.tmin, tmax) {
            if best.is_none_or(|b| h.t < b.0) {
                best = Some((h.t, p as u32));
            }
        }
    }
    best
}

pub fn brute(tris: &[Tri], ray: &Ray32, keep: impl Fn(u32) -> bool) -> Option<(f32, u32)> {
    brute_with(tris, ray, keep, TriangleTest::Watertight)
}

/// [`brute`] with the triangle test `test`.
pub fn brute_with(
    tris: &[Tri],
    ray: &Ray32,
    keep: impl Fn(u32) -> bool,
    test: TriangleTest,
) -> Option<(f32, u32)> {
    let mut best: Option<(f32, u32)> = None;
    for (p, t) in tris.iter().enumerate() {
        if !keep(p as u32) {
            continue;
        }
        let tmax = best.map_or(ray.tmax, |b| b.0);
        let h = match test {
            TriangleTest::Watertight => intersect_f32(ray.org, ray.dir, *t, ray.tmin, tmax),
            TriangleTest::Fast => {
                intersect_fast(ray.org, ray.dir, [&t[0], &t[1], &t[2]], ray.tmin, tmax)
            }
        };
        if let Some(h) = h {
            // Ties (equal `t`, -0 and +0 among them) go to the lowest primitive.
            if best.is_none_or(|b| (h.t as f32) < b.0) {
                best = Some((h.t as f32, p as u32));
            }
        }
    }
    best
}

/// `n` parallel triangles one behind the other along z, half a unit apart.
pub fn stacked(n: usize) -> Vec<Tri> {
    (0..n)
        .map(|i| {
            let z = i as f32 * 0.5;
            [[-1.0, -1.0, z], [1.0, -1.0, z], [0.0, 1.0, z]]
        })
        .collect()
}
