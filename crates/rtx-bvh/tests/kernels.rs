//! Every traversal kernel this CPU has against brute force (the scalar triangle test over
//! every triangle, which shares no traversal code with them), and against each other: the
//! same candidates in the same order, bit for bit.

mod common;

use common::*;
use rtx_bvh::triangle::intersect_f32;
use rtx_bvh::{
    AcceptAll, Candidates, Kernel, Ray32, Ray64, RayWalk, TriBvh, TriangleHit, TriangleTest,
    Verdict,
};

/// Records every candidate and accepts those `keep` allows.
struct Record<F> {
    keep: F,
    any: bool,
    calls: Vec<(u32, u64, u32, u32)>,
    best: Option<(f32, u32)>,
}

impl<F: Fn(u32) -> bool> Candidates for Record<F> {
    fn any(&self) -> bool {
        self.any
    }
    fn hit(&mut self, prim: u32, h: &TriangleHit) -> Verdict {
        self.calls
            .push((prim, h.t.to_bits(), h.b1.to_bits(), h.b2.to_bits()));
        if !(self.keep)(prim) {
            return Verdict::Ignore;
        }
        self.best = Some((h.t as f32, prim));
        if self.any {
            Verdict::AcceptStop
        } else {
            Verdict::Accept
        }
    }
}

fn run<F: Fn(u32) -> bool + Copy>(
    bvh: &TriBvh,
    k: Kernel,
    ray: &Ray32,
    keep: F,
    any: bool,
) -> Record<F> {
    run_with(bvh, k, TriangleTest::Watertight, ray, keep, any)
}

fn run_with<F: Fn(u32) -> bool + Copy>(
    bvh: &TriBvh,
    k: Kernel,
    test: TriangleTest,
    ray: &Ray32,
    keep: F,
    any: bool,
) -> Record<F> {
    let mut rec = Record {
        keep,
        any,
        calls: Vec::new(),
        best: None,
    };
    let stopped = bvh.traverse_with(k, test, ray, &mut rec);
    assert_eq!(stopped, any && rec.best.is_some(), "{k:?} {ray:?}");
    rec
}

/// The same query through a [`RayWalk`] that is asked for each candidate and told each
/// verdict: it must make the same calls as [`run`].
fn run_resumed<F: Fn(u32) -> bool + Copy>(
    bvh: &TriBvh,
    k: Kernel,
    test: TriangleTest,
    ray: &Ray32,
    keep: F,
    any: bool,
) -> Record<F> {
    let mut rec = Record {
        keep,
        any,
        calls: Vec::new(),
        best: None,
    };
    let mut walk = RayWalk::default();
    walk.start_with(bvh, k, test, ray, any);
    while let Some((prim, h)) = walk.next(bvh) {
        walk.decide(rec.hit(prim, &h));
    }
    assert!(walk.done());
    assert!(walk.next(bvh).is_none(), "a walk that ended stays ended");
    rec
}

/// Checks one ray on every kernel: the closest hit is brute force's, bit for bit (a tie at
/// equal `t` goes to the lowest primitive), the any hit query finds a hit exactly when
/// there is one, and every kernel makes the same calls as the scalar one.
fn check(tris: &[Tri], bvh: &TriBvh, ray: &Ray32, keep: impl Fn(u32) -> bool + Copy) -> bool {
    let fast = check_with(tris, bvh, ray, keep, TriangleTest::Fast);
    let watertight = check_with(tris, bvh, ray, keep, TriangleTest::Watertight);
    // Away from edges the two tests agree on what is hit (rarely, rounding decides).
    FAST_DIFFERS.fetch_add(
        (fast != watertight) as usize,
        std::sync::atomic::Ordering::Relaxed,
    );
    watertight
}

/// How many rays the fast test answered differently (hit or miss) from the watertight one.
static FAST_DIFFERS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// [`check`] for one triangle test, against brute force with the same test.
fn check_with(
    tris: &[Tri],
    bvh: &TriBvh,
    ray: &Ray32,
    keep: impl Fn(u32) -> bool + Copy,
    test: TriangleTest,
) -> bool {
    let want = brute_with(tris, ray, keep, test);
    let reference = run_with(bvh, Kernel::Scalar, test, ray, keep, false);
    for k in Kernel::available() {
        let got = run_with(bvh, k, test, ray, keep, false);
        assert_eq!(got.calls, reference.calls, "{k:?} {test:?} {ray:?}: calls");
        assert_eq!(
            got.best.map(|(t, p)| (t.to_bits(), p)),
            want.map(|(t, p)| (t.to_bits(), p)),
            "{k:?} {test:?} {ray:?}: the closest hit"
        );
        let any = run_with(bvh, k, test, ray, keep, true);
        let any_reference = run_with(bvh, Kernel::Scalar, test, ray, keep, true);
        assert_eq!(
            any.calls, any_reference.calls,
            "{k:?} {test:?} {ray:?}: any hit calls"
        );
        assert_eq!(
            any.best.is_some(),
            want.is_some(),
            "{k:?} {test:?} {ray:?}: any hit"
        );
        for any in [false, true] {
            let resumed = run_resumed(bvh, k, test, ray, keep, any);
            let whole = if any { &any_reference } else { &reference };
            assert_eq!(
                resumed.calls, whole.calls,
                "{k:?} {test:?} {ray:?} any={any}: resumed"
            );
            assert_eq!(resumed.best, run_with(bvh, k, test, ray, keep, any).best);
        }
        let all = bvh.traverse_with(k, test, ray, &mut AcceptAll);
        assert!(!all, "accepting never stops");
    }
    want.is_some()
}

#[test]
fn every_kernel_this_cpu_has_is_tested() {
    let names: Vec<_> = Kernel::available().iter().map(|k| k.name()).collect();
    eprintln!("kernels: {names:?}");
    assert_eq!(Kernel::available()[0], Kernel::Scalar);
    #[cfg(target_arch = "x86_64")]
    assert!(Kernel::available().contains(&Kernel::Sse41), "{names:?}");
    for k in Kernel::ALL {
        assert_eq!(Kernel::from_name(k.name()), Some(k));
    }
    assert!(Kernel::parse_available("avx9")
        .unwrap_err()
        .contains("not a kernel"));
}

#[test]
fn random_rays_into_a_soup_match_brute_force() {
    for (seed, max_leaf) in [(1u64, 4u32), (2, 8), (3, 1), (4, 16)] {
        let tris = soup(1500, seed);
        let bvh = build(&tris, max_leaf);
        let mut r = Rng(seed * 7919);
        let mut hits = 0;
        for i in 0..1500 {
            let org = [r.range(-9.0, 9.0), r.range(-9.0, 9.0), r.range(-9.0, 9.0)];
            let to = [r.range(-4.0, 4.0), r.range(-4.0, 4.0), r.range(-4.0, 4.0)];
            let dir = [0, 1, 2].map(|a| to[a] - org[a]);
            let tmin = [0.0, 0.3][i % 2];
            let tmax = [f32::INFINITY, 0.8, 2.0][i % 3];
            let ray = Ray32 {
                org,
                dir,
                tmin,
                tmax,
            };
            hits += check(&tris, &bvh, &ray, |_| true) as usize;
            check(&tris, &bvh, &ray, |p| p % 3 != 0);
        }
        assert!(
            hits > 300 && hits < 1450,
            "{hits} of 1500 hit: a test of both answers"
        );
    }
}

#[test]
fn rays_through_shared_edges_and_vertices_hit_and_axis_rays_take_zero_components() {
    let tris = grid(8);
    let bvh = build(&tris, 4);
    let mut r = Rng(99);
    for i in 0..3000 {
        // Aim at a grid point or an edge midpoint (exactly representable), from above.
        let gx = (r.next() * 16.0).floor() / 2.0;
        let gy = (r.next() * 16.0).floor() / 2.0;
        let (gx, gy) = (gx.clamp(0.5, 7.5), gy.clamp(0.5, 7.5));
        let org = match i % 3 {
            0 => [gx, gy, 5.0],
            1 => [gx + r.range(-3.0, 3.0), gy + r.range(-3.0, 3.0), 4.0],
            _ => [gx + r.range(-3.0, 3.0), gy, -4.0],
        };
        let dir = [gx - org[0], gy - org[1], -org[2]];
        let ray = Ray32 {
            org,
            dir,
            tmin: 0.0,
            tmax: f32::INFINITY,
        };
        assert!(
            check(&tris, &bvh, &ray, |_| true),
            "{ray:?} slipped through"
        );
    }
}

/// Rays that start on a vertex, an edge or a face of a closed mesh, as secondary rays do
/// far from the origin where the spawn offset is below the spacing of f32: every
/// triangle around the origin has edge functions of exactly zero, which the SIMD kernels
/// recompute in f64 and decide by the ownership rule themselves. Each kernel must make
/// the scalar kernel's calls and find brute force's closest hit.
#[test]
fn rays_starting_on_vertices_and_edges_near_and_far_from_the_origin() {
    for offset in [0.0, 1048576.0] {
        let (tris, points) = cube_surface(3, offset);
        let bvh = build(&tris, 4);
        let mut r = Rng(4242);
        let mut hits = 0;
        for i in 0..1500 {
            let org = points[(r.next() * points.len() as f32) as usize % points.len()];
            let dir = [0, 1, 2].map(|a| {
                // Some rays along the faces (zero components), the rest anywhere.
                if i % 5 == a {
                    0.0
                } else {
                    r.range(-1.0, 1.0)
                }
            });
            let ray = Ray32 {
                org,
                dir,
                tmin: 0.0,
                tmax: f32::INFINITY,
            };
            hits += check(&tris, &bvh, &ray, |_| true) as usize;
            check(&tris, &bvh, &ray, |p| p % 2 == 0);
        }
        // Rays into the cube hit it; those leaving it from its surface mostly do not.
        assert!(hits > 300 && hits < 1500, "{hits} of 1500 hit at {offset}");
    }
}

#[test]
fn rays_in_slab_planes_and_degenerate_rays_miss_or_hit_and_never_hang() {
    let tris = grid(4);
    let bvh = build(&tris, 4);
    let specials = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.0,
        -0.0,
        1e-30,
        1e30,
    ];
    for (i, &x) in specials.iter().enumerate() {
        for a in 0..3 {
            for &(org, dir) in &[
                ([1.5f32, 1.5, 2.0], [0.0f32, 0.0, -1.0]),
                ([1.0, 1.0, 0.0], [1.0, 0.0, 0.0]),
                ([0.0, 2.0, 1.0], [0.5, 0.0, -1.0]),
            ] {
                let (mut o, mut d) = (org, dir);
                if i % 2 == 0 {
                    o[a] = x;
                } else {
                    d[a] = x;
                }
                for tmax in [f32::INFINITY, f32::NAN, 3.0] {
                    let ray = Ray32 {
                        org: o,
                        dir: d,
                        tmin: 0.0,
                        tmax,
                    };
                    check(&tris, &bvh, &ray, |_| true);
                }
            }
        }
    }
    // The ray in the grid's plane: the triangles are edge-on, and a hit is decided by the
    // scalar test's f64 path; every kernel must agree with it.
    let ray = Ray32 {
        org: [-1.0, 0.5, 0.0],
        dir: [1.0, 0.0, 0.0],
        tmin: 0.0,
        tmax: f32::INFINITY,
    };
    check(&tris, &bvh, &ray, |_| true);
}

#[test]
fn an_empty_tree_and_a_single_leaf_work() {
    let one = [[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]];
    let bvh = build(&one, 4);
    let ray = Ray32 {
        org: [0.2, 0.2, 0.0],
        dir: [0.0, 0.0, 1.0],
        tmin: 0.0,
        tmax: f32::INFINITY,
    };
    assert!(check(&one, &bvh, &ray, |_| true));
    for k in Kernel::available() {
        assert!(!TriBvh::default().traverse(k, &ray, &mut AcceptAll));
    }
}

#[test]
fn leaves_are_blocks_in_leaf_order_with_empty_lanes_at_the_end() {
    let tris = soup(103, 5);
    let bvh = build(&tris, 4);
    let mut prims: Vec<u32> = bvh
        .blocks
        .iter()
        .flat_map(|b| b.prim)
        .filter(|&p| p != rtx_bvh::EMPTY_LANE)
        .collect();
    prims.sort();
    assert_eq!(prims, (0..103).collect::<Vec<_>>());
    let mut broken = bvh.clone();
    broken.blocks[0].v[0][0][0] += 100.0;
    assert!(broken.validate(true).is_err());
    assert_eq!(broken.validate(false), Ok(()), "only the boxes are wrong");
}

#[test]
fn the_depth_bounds_the_stack() {
    let tris = soup(3000, 11);
    let bvh = build(&tris, 4);
    eprintln!("depth {} of {} nodes", bvh.depth, bvh.nodes.len());
    assert!(bvh.depth >= 4 && bvh.depth < 40, "{}", bvh.depth);
}

/// The f64 closest hit by a linear scan.
struct Closest(Option<(f64, u32)>, bool);
impl Candidates for Closest {
    fn hit(&mut self, prim: u32, h: &TriangleHit) -> Verdict {
        self.0 = Some((h.t, prim));
        if self.1 {
            Verdict::AcceptStop
        } else {
            Verdict::Accept
        }
    }
    fn any(&self) -> bool {
        self.1
    }
}

#[test]
fn f64_rays_match_the_f64_brute_force() {
    let tris = soup(1200, 21);
    let bvh = build(&tris, 8);
    let mut r = Rng(4242);
    let mut hits = 0;
    for i in 0..1500 {
        let org = [0, 1, 2].map(|_| r.range(-9.0, 9.0) as f64 + 1e-9);
        let to = [0, 1, 2].map(|_| r.range(-4.0, 4.0) as f64);
        let ray = Ray64 {
            org,
            dir: [0, 1, 2].map(|a| to[a] - org[a]),
            tmin: [0.0, 0.25][i % 2],
            tmax: [f64::INFINITY, 0.9][i % 3 / 2],
        };
        let want = brute64(&tris, &ray, |_| true);
        let mut c = Closest(None, false);
        bvh.traverse_f64(&ray, &mut c);
        assert_eq!(
            c.0.map(|(t, p)| (t.to_bits(), p)),
            want.map(|(t, p)| (t.to_bits(), p)),
            "{ray:?}"
        );
        hits += want.is_some() as usize;
        let mut any = Closest(None, true);
        assert_eq!(bvh.traverse_f64(&ray, &mut any), want.is_some(), "{ray:?}");
    }
    assert!(hits > 200 && hits < 1450, "{hits}");
    // Through the grid's inner vertices and edge midpoints (its outer edges are hit only
    // from the side that owns them): ties at equal `t` go to the lowest primitive in f64 too.
    let tris = grid(6);
    let bvh = build(&tris, 4);
    for i in 0..400 {
        let g = [
            (i % 11) as f64 / 2.0 + 0.5,
            (i / 11 % 11) as f64 / 2.0 + 0.5,
        ];
        let org = [
            g[0] + (i % 5) as f64 - 2.0,
            g[1] - (i % 3) as f64 + 1.0,
            3.0,
        ];
        let ray = Ray64 {
            org,
            dir: [g[0] - org[0], g[1] - org[1], -3.0],
            tmin: 0.0,
            tmax: f64::INFINITY,
        };
        let want = brute64(&tris, &ray, |_| true);
        let mut c = Closest(None, false);
        bvh.traverse_f64(&ray, &mut c);
        assert!(want.is_some(), "{ray:?}");
        assert_eq!(c.0, want, "{ray:?}");
    }
    let nan = Ray64 {
        org: [f64::NAN, 0.0, 0.0],
        dir: [1.0, 0.0, 0.0],
        tmin: 0.0,
        tmax: f64::INFINITY,
    };
    assert!(!bvh.traverse_f64(&nan, &mut Closest(None, true)));
}

#[test]
fn a_refit_moves_the_triangles_and_keeps_every_answer_right() {
    let mut tris = soup(800, 31);
    let mut bvh = build(&tris, 4);
    let nodes = bvh.nodes.len();
    // Move every triangle: a shear and a shift, so that boxes change shape.
    for t in tris.iter_mut() {
        for v in t.iter_mut() {
            v[0] += 0.3 * v[1] + 2.0;
            v[2] *= 1.5;
        }
    }
    bvh.refit(|p| tris[p as usize]);
    bvh.validate(true)
        .expect("the refitted boxes hold their triangles");
    assert_eq!(bvh.nodes.len(), nodes, "the tree is kept");
    let mut r = Rng(77);
    let mut hits = 0;
    for _ in 0..800 {
        let org = [
            r.range(-12.0, 12.0),
            r.range(-9.0, 9.0),
            r.range(-12.0, 12.0),
        ];
        let to = [r.range(-2.0, 6.0), r.range(-4.0, 4.0), r.range(-6.0, 6.0)];
        let ray = Ray32 {
            org,
            dir: [0, 1, 2].map(|a| to[a] - org[a]),
            tmin: 0.0,
            tmax: f32::INFINITY,
        };
        hits += check(&tris, &bvh, &ray, |_| true) as usize;
    }
    assert!(hits > 100, "{hits}");
}

/// Every triangle the ray hits within its interval, by brute force.
fn all_hits(tris: &[Tri], ray: &Ray32) -> Vec<u32> {
    (0..tris.len() as u32)
        .filter(|&p| {
            intersect_f32(ray.org, ray.dir, tris[p as usize], ray.tmin, ray.tmax).is_some()
        })
        .collect()
}

/// With every hit ignored, a traversal must meet each triangle the ray hits exactly once,
/// closest and occlusion queries alike: nothing missed, nothing visited twice.
fn check_each_hit_once(tris: &[Tri], bvh: &TriBvh, ray: &Ray32) -> usize {
    let want = all_hits(tris, ray);
    for k in Kernel::available() {
        for any in [false, true] {
            let rec = run(bvh, k, ray, |_| false, any);
            let mut got: Vec<u32> = rec.calls.iter().map(|c| c.0).collect();
            got.sort();
            assert_eq!(got, want, "{k:?} any={any} {ray:?}");
        }
    }
    want.len()
}

#[test]
fn ignoring_every_hit_meets_each_hit_triangle_once() {
    // Large triangles that all overlap one column, so that a ray down it enters nearly
    // every box at every level and the stack fills as far as it can.
    let mut r = Rng(555);
    let tris: Vec<Tri> = (0..700)
        .map(|_| {
            let z = r.range(-50.0, 50.0);
            let c = [r.range(-1.0, 1.0), r.range(-1.0, 1.0)];
            [
                [c[0] - 6.0, c[1] - 6.0, z],
                [c[0] + 6.0, c[1] - 5.0, z + r.range(-1.0, 1.0)],
                [c[0], c[1] + 6.0, z],
            ]
        })
        .collect();
    let bvh = build(&tris, 4);
    let mut most = 0;
    for i in 0..40 {
        let org = [r.range(-0.5, 0.5), r.range(-0.5, 0.5), 60.0];
        let ray = Ray32 {
            org,
            dir: [r.range(-0.01, 0.01), r.range(-0.01, 0.01), -1.0],
            tmin: 0.0,
            tmax: [f32::INFINITY, 70.0][i % 2],
        };
        most = most.max(check_each_hit_once(&tris, &bvh, &ray));
    }
    assert!(most > 300, "{most}: the rays must cross most triangles");
    let soup = soup(900, 8);
    let bvh = build(&soup, 8);
    for _ in 0..300 {
        let org = [r.range(-9.0, 9.0), r.range(-9.0, 9.0), r.range(-9.0, 9.0)];
        let ray = Ray32 {
            org,
            dir: [r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-1.0, 1.0)],
            tmin: 0.0,
            tmax: f32::INFINITY,
        };
        check_each_hit_once(&soup, &bvh, &ray);
    }
}

/// Children are visited near to far: along a stack of parallel triangles, the first hit
/// accepted is the nearest, and every box behind it is skipped, so a closest-hit query
/// meets one or two candidates where a far-first order would meet all of them.
#[test]
fn the_nearest_children_are_visited_first() {
    let tris = stacked(256);
    let bvh = build(&tris, 1);
    for dir in [1.0f32, -1.0] {
        let ray = Ray32 {
            org: [0.01, 0.02, if dir > 0.0 { -1.0 } else { 200.0 }],
            dir: [0.0, 0.0, dir],
            tmin: 0.0,
            tmax: f32::INFINITY,
        };
        for k in Kernel::available() {
            let rec = run(&bvh, k, &ray, |_| true, false);
            let want = if dir > 0.0 { 0 } else { 255 };
            assert_eq!(rec.best.map(|b| b.1), Some(want), "{k:?}");
            assert!(
                rec.calls.len() <= 2,
                "{k:?} dir {dir}: {} candidates",
                rec.calls.len()
            );
        }
    }
}

/// The stack that a tree too deep for the fixed one gets (on the heap): obvhs's PLOC builds
/// shallow trees even from nested triangles, so the tree here only claims to be deep, which
/// sends every traversal to that stack; the answers must not change.
#[test]
fn a_tree_claiming_great_depth_runs_on_the_heap_stack() {
    let tris = soup(600, 13);
    let mut bvh = build(&tris, 4);
    let real = bvh.depth;
    bvh.depth = 400;
    let mut r = Rng(9);
    let mut hits = 0;
    for i in 0..400 {
        let org = [r.range(-9.0, 9.0), r.range(-9.0, 9.0), r.range(-9.0, 9.0)];
        let to = [r.range(-4.0, 4.0), r.range(-4.0, 4.0), r.range(-4.0, 4.0)];
        let ray = Ray32 {
            org,
            dir: [0, 1, 2].map(|a| to[a] - org[a]),
            tmin: 0.0,
            tmax: [f32::INFINITY, 3.0][i % 2],
        };
        hits += check(&tris, &bvh, &ray, |_| true) as usize;
        check_each_hit_once(&tris, &bvh, &ray);
    }
    assert!(hits > 50, "{hits}");
    assert!(real < 40, "{real}");
}

#[test]
fn a_box_entered_a_few_ulps_past_the_closest_hit_is_still_visited() {
    // Through a vertex of the grid's plane z = 0: the box of the triangles there is flat
    // (no padding at 0), its computed entry is 1.0, and the two triangles' computed
    // distances fall one and two ulps short of it. Popping that box against the raw
    // closest distance would keep the farther of the two.
    let tris = grid(8);
    let bvh = build(&tris, 4);
    let ray = Ray32 {
        org: [0.270_720_48, 5.898_13, -5.0],
        dir: [5.729_279_5, -2.898_13, 5.0],
        tmin: 0.0,
        tmax: f32::INFINITY,
    };
    assert!(check(&tris, &bvh, &ray, |_| true));
}
