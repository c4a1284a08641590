//! Packets of eight rays against brute force and against the single-ray kernel, on every
//! kernel this CPU has: each ray's closest hit is the same bit for bit (ties at equal `t`
//! go to the lowest primitive), occlusion finds a hit exactly when there is one, and
//! packets that are not coherent, or hold invalid rays, still answer each ray.

mod common;

use common::*;
use rtx_bvh::{
    Kernel, PacketCandidates, Ray32, TriBvh, TriangleHit, TriangleTest, Verdict, PACKET,
};

/// Each lane's closest accepted hit (or first, with `any`), accepting what `keep` allows;
/// counts the candidates offered.
struct Lanes<F> {
    keep: F,
    any: bool,
    best: [Option<(u32, u32, u32, u32)>; PACKET],
    offered: usize,
}

impl<F: Fn(u32) -> bool> PacketCandidates for Lanes<F> {
    fn any(&self) -> bool {
        self.any
    }
    fn hit(&mut self, lane: usize, prim: u32, h: &TriangleHit) -> Verdict {
        self.offered += 1;
        if !(self.keep)(prim) {
            return Verdict::Ignore;
        }
        self.best[lane] = Some(((h.t as f32).to_bits(), prim, h.b1.to_bits(), h.b2.to_bits()));
        if self.any {
            Verdict::AcceptStop
        } else {
            Verdict::Accept
        }
    }
}

impl<F: Fn(u32) -> bool> Lanes<F> {
    fn new(keep: F, any: bool) -> Lanes<F> {
        Lanes {
            keep,
            any,
            best: [None; PACKET],
            offered: 0,
        }
    }
}

/// Checks a packet (the lanes of `active`) on every kernel against the single-ray kernel
/// and brute force. Returns how many of its rays hit.
fn check(
    tris: &[Tri],
    bvh: &TriBvh,
    rays: &[Ray32; PACKET],
    active: u32,
    keep: impl Fn(u32) -> bool + Copy,
) -> usize {
    let mut hits = 0;
    for (k, test) in Kernel::available()
        .into_iter()
        .flat_map(|k| TriangleTest::ALL.map(|t| (k, t)))
    {
        for any in [false, true] {
            let mut got = Lanes {
                keep,
                any,
                best: [None; PACKET],
                offered: 0,
            };
            let stopped = bvh.traverse_packet_with(k, test, rays, active, &mut got);
            for (l, ray) in rays.iter().enumerate() {
                if active >> l & 1 == 0 {
                    assert_eq!(got.best[l], None, "{k:?}: inactive lane {l} traversed");
                    continue;
                }
                let want = brute_with(tris, ray, keep, test);
                assert_eq!(
                    stopped >> l & 1 != 0,
                    any && want.is_some(),
                    "{k:?} any={any} lane {l} {ray:?}: stopped"
                );
                if any {
                    assert_eq!(
                        got.best[l].is_some(),
                        want.is_some(),
                        "{k:?} lane {l} {ray:?}"
                    );
                    continue;
                }
                let mut single = Lanes {
                    keep,
                    any,
                    best: [None; PACKET],
                    offered: 0,
                };
                let mut one = [*ray; PACKET];
                one[0] = *ray;
                bvh.traverse_packet_with(k, test, &one, 1, &mut single);
                assert_eq!(
                    got.best[l].map(|b| (b.0, b.1)),
                    want.map(|(t, p)| (t.to_bits(), p)),
                    "{k:?} lane {l} {ray:?}: against brute force"
                );
                assert_eq!(
                    got.best[l], single.best[0],
                    "{k:?} lane {l} {ray:?}: against the single ray"
                );
                hits += (k == Kernel::Scalar && test == TriangleTest::Watertight && want.is_some())
                    as usize;
            }
        }
    }
    hits
}

/// Eight rays from one eye through a small tile of a screen: a coherent packet.
fn tile(r: &mut Rng, eye: [f32; 3], centre: [f32; 3], spread: f32) -> [Ray32; PACKET] {
    std::array::from_fn(|l| {
        let (x, y) = ((l % 4) as f32, (l / 4) as f32);
        let to = [
            centre[0] + spread * (x + r.next() * 0.1),
            centre[1] + spread * (y + r.next() * 0.1),
            centre[2],
        ];
        Ray32 {
            org: eye,
            dir: [0, 1, 2].map(|a| to[a] - eye[a]),
            tmin: 0.0,
            tmax: f32::INFINITY,
        }
    })
}

#[test]
fn coherent_packets_into_a_soup_match_brute_force_and_single_rays() {
    for (seed, max_leaf) in [(11u64, 4u32), (12, 8), (13, 1)] {
        let tris = soup(1500, seed);
        let bvh = build(&tris, max_leaf);
        let mut r = Rng(seed * 31);
        let (mut hits, mut total) = (0, 0);
        for i in 0..250 {
            let eye = [r.range(-12.0, 12.0), r.range(-12.0, 12.0), -12.0];
            let centre = [r.range(-5.0, 5.0), r.range(-5.0, 5.0), 5.0];
            let mut rays = tile(&mut r, eye, centre, [0.01, 0.2, 1.5][i % 3]);
            if i % 4 == 1 {
                // A narrower interval on some lanes.
                for (l, ray) in rays.iter_mut().enumerate() {
                    ray.tmin = 0.2 * (l % 3) as f32;
                    ray.tmax = [f32::INFINITY, 1.1, 0.9][l % 3];
                }
            }
            let active = [0xff, 0xff, 0b1011_0111, 0b0000_0111][i % 4];
            hits += check(&tris, &bvh, &rays, active, |_| true);
            check(&tris, &bvh, &rays, active, |p| p % 3 != 0);
            total += active.count_ones() as usize;
        }
        assert!(hits > total / 5 && hits < total, "{hits} of {total} hit");
    }
}

#[test]
fn packets_through_shared_edges_and_vertices_take_the_lowest_primitive() {
    let tris = grid(8);
    let bvh = build(&tris, 4);
    let mut r = Rng(7);
    for i in 0..400 {
        let eye = [r.range(0.0, 8.0), r.range(0.0, 8.0), [5.0, -5.0][i % 2]];
        // Aim every lane at a grid point or an edge midpoint.
        let rays: [Ray32; PACKET] = std::array::from_fn(|_| {
            let g = [0, 1].map(|_| ((r.next() * 16.0).floor() / 2.0).clamp(0.5, 7.5));
            Ray32 {
                org: eye,
                dir: [g[0] - eye[0], g[1] - eye[1], -eye[2]],
                tmin: 0.0,
                tmax: f32::INFINITY,
            }
        });
        assert_eq!(check(&tris, &bvh, &rays, 0xff, |_| true), 8, "{rays:?}");
    }
}

/// Packets of rays from one vertex or edge point of a closed mesh (secondary rays spawned
/// on the surface, where edge functions are exactly zero for every triangle around it),
/// near and far from the origin: the packet tests decide them as the scalar test does.
#[test]
fn packets_starting_on_vertices_and_edges_match_brute_force() {
    for offset in [0.0, 1048576.0] {
        let (tris, points) = cube_surface(3, offset);
        let bvh = build(&tris, 4);
        let mut r = Rng(99);
        let mut hits = 0;
        for _ in 0..300 {
            let org = points[(r.next() * points.len() as f32) as usize % points.len()];
            let base = [0, 1, 2].map(|_| r.range(-1.0, 1.0));
            let rays: [Ray32; PACKET] = std::array::from_fn(|_| Ray32 {
                org,
                dir: base.map(|d| d * r.range(0.9, 1.1)),
                tmin: 0.0,
                tmax: f32::INFINITY,
            });
            hits += check(&tris, &bvh, &rays, 0xff, |_| true);
            check(&tris, &bvh, &rays, 0xff, |p| p % 2 == 1);
        }
        assert!(hits > 300, "{hits} of 2400 hit at {offset}");
    }
}

#[test]
fn incoherent_and_invalid_lanes_are_answered_one_by_one() {
    let tris = soup(800, 21);
    let bvh = build(&tris, 4);
    let mut r = Rng(5);
    for i in 0..200 {
        // Directions in every octant, some invalid lanes, some shared origins.
        let mut rays: [Ray32; PACKET] = std::array::from_fn(|_| {
            let org = [r.range(-9.0, 9.0), r.range(-9.0, 9.0), r.range(-9.0, 9.0)];
            let to = [r.range(-4.0, 4.0), r.range(-4.0, 4.0), r.range(-4.0, 4.0)];
            Ray32 {
                org,
                dir: [0, 1, 2].map(|a| to[a] - org[a]),
                tmin: 0.0,
                tmax: f32::INFINITY,
            }
        });
        match i % 4 {
            0 => rays[3].dir = [f32::NAN, 1.0, 0.0],
            1 => rays[5].dir = [0.0, 0.0, 0.0],
            2 => rays[0].org = [f32::INFINITY, 0.0, 0.0],
            _ => rays[6].tmax = f32::NAN,
        }
        check(&tris, &bvh, &rays, 0xff, |_| true);
        // The same rays made coherent: one origin, directions in one octant, one with a
        // zero component (an infinite reciprocal, which the packet bounds refuse).
        let eye = [-9.0, -9.0, -9.0];
        for ray in rays.iter_mut() {
            ray.org = eye;
            ray.dir = ray.dir.map(|d| d.abs().max(0.5));
        }
        rays[2].dir[1] = [0.0, 1.0][i % 2];
        check(&tris, &bvh, &rays, 0xff, |_| true);
        // A NaN in a component that is not the shear axis: the ray passes the shear's
        // checks but its reciprocal is NaN, which the packet bounds refuse too.
        rays[2].dir[1] = 1.0;
        rays[4].dir = [f32::NAN, 0.7, 9.0];
        check(&tris, &bvh, &rays, 0xff, |_| true);
    }
    let empty = TriBvh::default();
    let rays = [Ray32 {
        org: [0.0; 3],
        dir: [0.0, 0.0, 1.0],
        tmin: 0.0,
        tmax: f32::INFINITY,
    }; PACKET];
    for k in Kernel::available() {
        let mut c = Lanes::new(|_| true, false);
        assert_eq!(empty.traverse_packet(k, &rays, 0xff, &mut c), 0);
        assert_eq!(c.offered, 0);
    }
}

#[test]
fn an_occlusion_packet_offers_no_more_than_its_rays_need() {
    // A wall of triangles in front of the packet: each ray stops at its first hit, so at
    // most one accepted candidate per ray.
    let tris = grid(16)
        .into_iter()
        .map(|t| t.map(|p| [p[0] - 8.0, p[1] - 8.0, 2.0]))
        .collect::<Vec<_>>();
    let bvh = build(&tris, 4);
    let mut r = Rng(3);
    for k in Kernel::available() {
        let rays = tile(&mut r, [0.1, 0.2, 0.0], [0.3, 0.4, 2.0], 0.5);
        let mut c = Lanes::new(|_| true, true);
        assert_eq!(bvh.traverse_packet(k, &rays, 0xff, &mut c), 0xff, "{k:?}");
        assert_eq!(c.offered, 8, "{k:?}: one candidate per ray");
    }
}

#[test]
fn a_packet_visits_the_nearest_boxes_first() {
    // 256 parallel triangles one behind the other: a packet that tests boxes near to far
    // meets the nearest triangle first and culls the rest behind it.
    let tris = stacked(256);
    let bvh = build(&tris, 1);
    for dir in [1.0f32, -1.0] {
        let rays: [Ray32; PACKET] = std::array::from_fn(|l| Ray32 {
            org: [
                0.01 * (l % 4) as f32,
                0.01 * (l / 4) as f32,
                if dir > 0.0 { -1.0 } else { 200.0 },
            ],
            dir: [1e-3, 2e-3, dir],
            tmin: 0.0,
            tmax: f32::INFINITY,
        });
        for k in Kernel::available() {
            let mut c = Lanes::new(|_| true, false);
            bvh.traverse_packet(k, &rays, 0xff, &mut c);
            let want = if dir > 0.0 { 0 } else { 255 };
            assert!(c.best.iter().all(|b| b.map(|b| b.1) == Some(want)), "{k:?}");
            assert!(
                c.offered <= 2 * PACKET,
                "{k:?} dir {dir}: {} candidates",
                c.offered
            );
        }
    }
}
