//! Packets of eight f64 rays against the single-ray f64 kernel and f64 brute force: each
//! ray's closest hit is the same bit for bit (ties at equal `t` go to the lowest
//! primitive), occlusion finds a hit exactly when there is one, and packets that are not
//! coherent, or hold invalid rays, still answer each ray.

mod common;

use common::*;
use rtx_bvh::{Candidates, PacketCandidates, Ray64, TriBvh, TriangleHit, Verdict, PACKET};

type Answer = Option<(u64, u32, u32, u32)>;

fn answer(prim: u32, h: &TriangleHit) -> Answer {
    Some((h.t.to_bits(), prim, h.b1.to_bits(), h.b2.to_bits()))
}

/// Each lane's closest accepted hit (or first, with `any`), accepting what `keep` allows.
struct Lanes<F> {
    keep: F,
    any: bool,
    best: [Answer; PACKET],
}

impl<F: Fn(u32) -> bool> PacketCandidates for Lanes<F> {
    fn any(&self) -> bool {
        self.any
    }
    fn hit(&mut self, lane: usize, prim: u32, h: &TriangleHit) -> Verdict {
        if !(self.keep)(prim) {
            return Verdict::Ignore;
        }
        self.best[lane] = answer(prim, h);
        if self.any {
            Verdict::AcceptStop
        } else {
            Verdict::Accept
        }
    }
}

/// One ray through the single-ray kernel, with the same decisions.
struct One<F> {
    keep: F,
    any: bool,
    best: Answer,
}

impl<F: Fn(u32) -> bool> Candidates for One<F> {
    fn any(&self) -> bool {
        self.any
    }
    fn hit(&mut self, prim: u32, h: &TriangleHit) -> Verdict {
        if !(self.keep)(prim) {
            return Verdict::Ignore;
        }
        self.best = answer(prim, h);
        if self.any {
            Verdict::AcceptStop
        } else {
            Verdict::Accept
        }
    }
}

/// Checks a packet (the lanes of `active`) against the single-ray f64 kernel and brute
/// force. Returns how many of its rays hit.
fn check(
    tris: &[Tri],
    bvh: &TriBvh,
    rays: &[Ray64; PACKET],
    active: u32,
    keep: impl Fn(u32) -> bool + Copy,
) -> usize {
    let mut hits = 0;
    for any in [false, true] {
        let mut got = Lanes {
            keep,
            any,
            best: [None; PACKET],
        };
        let stopped = bvh.traverse_packet_f64(rays, active, &mut got);
        for (l, ray) in rays.iter().enumerate() {
            if active >> l & 1 == 0 {
                assert_eq!(got.best[l], None, "inactive lane {l} traversed");
                continue;
            }
            let want = brute64(tris, ray, keep);
            let mut single = One {
                keep,
                any,
                best: None,
            };
            let single_stopped = bvh.traverse_f64(ray, &mut single);
            assert_eq!(
                stopped >> l & 1 != 0,
                single_stopped,
                "any={any} lane {l} {ray:?}: stopped"
            );
            assert_eq!(
                got.best[l].is_some(),
                want.is_some(),
                "any={any} lane {l} {ray:?}: against brute force"
            );
            if any {
                continue;
            }
            assert_eq!(
                got.best[l].map(|b| (b.0, b.1)),
                want.map(|(t, p)| (t.to_bits(), p)),
                "lane {l} {ray:?}: against brute force"
            );
            assert_eq!(
                got.best[l], single.best,
                "lane {l} {ray:?}: the single ray's"
            );
            hits += want.is_some() as usize;
        }
    }
    hits
}

/// Eight rays from one eye through a small tile of a screen: a coherent packet.
fn tile(r: &mut Rng, eye: [f64; 3], centre: [f64; 3], spread: f64) -> [Ray64; PACKET] {
    std::array::from_fn(|l| {
        let (x, y) = ((l % 4) as f64, (l / 4) as f64);
        let to = [
            centre[0] + spread * (x + r.next() as f64 * 0.1),
            centre[1] + spread * (y + r.next() as f64 * 0.1),
            centre[2],
        ];
        Ray64 {
            org: eye,
            dir: [0, 1, 2].map(|a| to[a] - eye[a]),
            tmin: 0.0,
            tmax: f64::INFINITY,
        }
    })
}

#[test]
fn coherent_f64_packets_into_a_soup_match_brute_force_and_single_rays() {
    for (seed, max_leaf) in [(11u64, 4u32), (12, 8), (13, 1)] {
        let tris = soup(1500, seed);
        let bvh = build(&tris, max_leaf);
        let mut r = Rng(seed * 31);
        let (mut hits, mut total) = (0, 0);
        for i in 0..250 {
            let eye = [0, 1].map(|_| r.range(-12.0, 12.0) as f64);
            let eye = [eye[0] + 1e-9, eye[1], -12.0];
            let centre = [r.range(-5.0, 5.0) as f64, r.range(-5.0, 5.0) as f64, 5.0];
            let mut rays = tile(&mut r, eye, centre, [0.01, 0.2, 1.5][i % 3]);
            if i % 2 == 1 {
                // Eight origins nearby: the node test's bounds span them.
                for ray in rays.iter_mut() {
                    ray.org = ray.org.map(|x| x + r.range(-0.7, 0.7) as f64);
                }
            }
            if i % 4 == 1 {
                // A narrower interval on some lanes.
                for (l, ray) in rays.iter_mut().enumerate() {
                    ray.tmin = 0.2 * (l % 3) as f64;
                    ray.tmax = [f64::INFINITY, 1.1, 0.9][l % 3];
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

/// Rays through shared vertices and edge midpoints (ties at equal `t`, and edge functions
/// of zero for the scalar test's ownership rule), and rays starting on the vertices and
/// edges of a closed cube near and far from the origin.
#[test]
fn f64_packets_through_and_from_edges_and_vertices_match_brute_force() {
    let tris = grid(8);
    let bvh = build(&tris, 4);
    let mut r = Rng(7);
    for i in 0..300 {
        let eye = [
            r.range(0.0, 8.0) as f64,
            r.range(0.0, 8.0) as f64,
            [5.0, -5.0][i % 2],
        ];
        let rays: [Ray64; PACKET] = std::array::from_fn(|_| {
            let g = [0, 1].map(|_| ((r.next() * 16.0).floor() / 2.0).clamp(0.5, 7.5) as f64);
            Ray64 {
                org: eye,
                dir: [g[0] - eye[0], g[1] - eye[1], -eye[2]],
                tmin: 0.0,
                tmax: f64::INFINITY,
            }
        });
        assert_eq!(check(&tris, &bvh, &rays, 0xff, |_| true), 8, "{rays:?}");
    }
    // Three copies of a grid in leaves of one triangle: every hit is a tie at equal `t`
    // across leaves, which the lowest primitive wins whatever order they are met in, in
    // packets and in leaves few of a packet's rays enter.
    let copies: Vec<Tri> = (0..3).flat_map(|_| grid(4)).collect();
    let bvh = build(&copies, 1);
    for i in 0..200 {
        let eye = [
            r.range(0.5, 3.5) as f64,
            r.range(0.5, 3.5) as f64,
            [5.0, -5.0][i % 2],
        ];
        let rays = tile(&mut r, eye, [eye[0] - 0.2, eye[1] - 0.2, 0.0], 0.1);
        assert_eq!(check(&copies, &bvh, &rays, 0xff, |_| true), 8, "{rays:?}");
        assert_eq!(check(&copies, &bvh, &rays, 0b1011, |_| true), 3, "{rays:?}");
    }
    for offset in [0.0, 1048576.0] {
        let (tris, points) = cube_surface(3, offset);
        let bvh = build(&tris, 4);
        let mut hits = 0;
        for _ in 0..300 {
            let org = points[(r.next() * points.len() as f32) as usize % points.len()];
            let base = [0, 1, 2].map(|_| r.range(-1.0, 1.0));
            let rays: [Ray64; PACKET] = std::array::from_fn(|_| Ray64 {
                org: org.map(|x| x as f64),
                dir: base.map(|d| (d * r.range(0.9, 1.1)) as f64),
                tmin: 0.0,
                tmax: f64::INFINITY,
            });
            hits += check(&tris, &bvh, &rays, 0xff, |_| true);
            check(&tris, &bvh, &rays, 0xff, |p| p % 2 == 1);
        }
        assert!(hits > 300, "{hits} of 2400 hit at {offset}");
    }
}

#[test]
fn incoherent_and_invalid_f64_lanes_are_answered_one_by_one() {
    let tris = soup(800, 5);
    let bvh = build(&tris, 4);
    let mut r = Rng(5);
    let inf = f64::INFINITY;
    for i in 0..200 {
        let eye = [r.range(-3.0, 3.0) as f64, r.range(-3.0, 3.0) as f64, -12.0];
        let mut rays = tile(&mut r, eye, [0.0, 0.0, 5.0], 0.3);
        match i % 5 {
            // One lane in another octant: the packet is not coherent.
            0 => rays[3].dir[2] = -rays[3].dir[2],
            // Invalid lanes: NaN, a zero direction, a NaN interval.
            1 => rays[2].org[0] = f64::NAN,
            2 => rays[5].dir = [0.0; 3],
            3 => rays[6].tmax = f64::NAN,
            // A zero component (an infinite reciprocal): one by one.
            _ => rays[1].dir[0] = 0.0,
        }
        check(&tris, &bvh, &rays, 0xff, |_| true);
        // Mostly invalid: fewer valid rays than a packet needs.
        let mut few = rays;
        for ray in few.iter_mut().skip(2) {
            ray.dir = [inf, 0.0, 0.0];
        }
        check(&tris, &bvh, &few, 0xff, |_| true);
    }
}
