//! Queries with no hooks from Transform and Group roots (`WalkCx::plain_rays`: packets, or
//! single rays) against the general walk, which a query with hooks takes (hooks that
//! accept every candidate and record the transform above it): the same hit, bit for bit,
//! and the same transform above it, for closest and any hits, in f32 and f64, with exact
//! ties between instances, masked nodes, a Transform without a child, a chain of two
//! Transforms, NaN rays and rays parallel to an axis.

mod common;

use common::{context, grid_mesh};
use rtx_host::*;
use rtx_ir::ScalarType;

/// Rays from above the grids, in coherent runs of eight (a 4x2 tile of a camera, as lane
/// groups trace them) and scattered, of ray types 0 to 2, with some NaN and some parallel
/// to an axis.
fn rays(n: u32) -> Vec<Ray> {
    let mut s = 987654321u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut out = Vec::new();
    for k in 0..3000 {
        let tile = k / 8;
        let (o, d) = if tile % 3 == 2 {
            (
                [
                    rnd() * 2.0 * n as f32 - 0.5 * n as f32,
                    rnd() * n as f32,
                    3.0,
                ],
                [rnd() - 0.5, rnd() - 0.5, -1.0],
            )
        } else {
            let base = [(tile * 7 % 40) as f32 * 0.5, (tile * 3 % 17) as f32, 3.0];
            let (x, y) = ((k % 4) as f32 * 0.01, (k % 8 / 4) as f32 * 0.01);
            (base, [x - 0.1, y + 0.05, -1.0])
        };
        let mut r = Ray {
            origin: o.map(|x| x as f64),
            direction: d.map(|x| x as f64),
            tmin: 0.0,
            tmax: f32::INFINITY as f64,
            ray_type: (tile % 3) as u32,
            precision: ScalarType::F32,
        };
        match k % 97 {
            5 => r.origin[1] = f64::NAN,
            11 => r.direction = [0.0, 0.0, -1.0],
            13 => r.tmax = 2.9,
            _ => {}
        }
        out.push(r);
    }
    out
}

/// Accepts every triangle candidate, recording it and the transform above it.
#[derive(Default)]
struct Record(Vec<(QueryHit, Option<Transform>)>);

impl QueryHooks for Record {
    fn triangle(
        &mut self,
        hit: &QueryHit,
        _: &Ray,
        transform: Option<&Transform>,
        _: f64,
    ) -> AnyHit {
        self.0.push((*hit, transform.copied()));
        AnyHit::Accept
    }
    fn programmable(&mut self, _: &ProgrammableCandidate, _: f64) -> Result<Reported, String> {
        Err("no programmable geometry here".into())
    }
    fn selector(&mut self, _: &SelectorCandidate, _: &mut VisitChild<'_>) -> Result<Flow, String> {
        Err("no selector here".into())
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Holds {
    NoGroup,
    Group,
    FlatGroup,
}

struct Scene {
    ctx: Context,
    /// Each root, and whether its subgraph holds a Group (f32 packets only) or a Group
    /// without box nodes (no packets): a Group over chains (two of them tied exactly for
    /// ray types 0 and 2), a chain of two Transforms, a Transform above a rotated grid, a
    /// GeometryGroup, a Group over a Transform over the first Group and the rotated grid,
    /// a Transform above the first Group, a Group built with quality `none`, a Group made
    /// before its children (three of the first Group's). Ray type 1
    /// sees neither `a2`'s instance nor the turned grid, type 0 not the chain's inner
    /// Transform, type 2 not the first Group.
    roots: [(&'static str, NodeHandle, Holds); 8],
}

fn scene(n: u32) -> Scene {
    let mut ctx = context();
    // A Group made before its children (given them at the end): lower in the node list
    // than what it holds.
    let la = ctx.create_acceleration(BuildQuality::Sah);
    let late = ctx.create_group("late", vec![], la).unwrap();
    let m = ctx.create_material("plain");
    let group = |ctx: &mut Context, name: &str, mesh: TriangleMesh| {
        let g = ctx.create_triangles(name, mesh).unwrap();
        let i = ctx.create_instance(name, g, vec![m]).unwrap();
        let a = ctx.create_acceleration(BuildQuality::Sah);
        (ctx.create_geometry_group(name, vec![i], a).unwrap(), i)
    };
    let (a, _) = group(&mut ctx, "a", grid_mesh(n, 0.7));
    // The same surface as `a`, another instance: every hit on one ties with the other.
    let (a2, ia2) = group(&mut ctx, "a2", grid_mesh(n, 0.7));
    // Hidden from ray type 1, which then sees `a` alone.
    ctx.set_instance_ray_mask(ia2, !2);
    let (b, _) = group(&mut ctx, "b", grid_mesh(n, 0.2));
    let t1 = ctx
        .create_transform("t1", Matrix::translation([0.0, 0.0, 0.0]), Some(a))
        .unwrap();
    let t2 = ctx
        .create_transform("t2", Matrix::translation([0.0, 0.0, 0.0]), Some(a2))
        .unwrap();
    // A quarter turn about z, scaled by 0.75, moved beside the others and up a little.
    let turn = Matrix::new([
        [0.0, -0.75, 0.0, 1.5 * n as f64],
        [0.75, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.75, 0.3],
    ])
    .unwrap();
    let t3 = ctx.create_transform("t3", turn, Some(b)).unwrap();
    ctx.set_node_ray_mask(t3, !2);
    let half = Matrix::new([
        [0.5, 0.0, 0.0, 0.0],
        [0.0, 0.5, 0.1, 0.0],
        [0.0, 0.0, 0.5, 0.0],
    ])
    .unwrap();
    let inner = ctx.create_transform("inner", half, Some(b)).unwrap();
    ctx.set_node_ray_mask(inner, !1);
    let t4 = ctx
        .create_transform(
            "t4",
            Matrix::translation([-0.25 * n as f64, 0.1, 0.5]),
            Some(inner),
        )
        .unwrap();
    let empty = ctx
        .create_transform("empty", Matrix::translation([1.0, 0.0, 0.0]), None)
        .unwrap();
    let ta = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx
        .create_group("top", vec![t1, t2, t3, t4, empty, b], ta)
        .unwrap();
    ctx.set_node_ray_mask(top, !4);
    let lift = Matrix::new([
        [1.0, 0.0, 0.0, 0.5],
        [0.0, 1.0, 0.0, -0.25],
        [0.0, 0.0, 1.0, 0.2],
    ])
    .unwrap();
    let lifted = ctx.create_transform("lifted", lift, Some(top)).unwrap();
    let oa = ctx.create_acceleration(BuildQuality::Sah);
    let outer = ctx.create_group("outer", vec![lifted, t3], oa).unwrap();
    let fa = ctx.create_acceleration(BuildQuality::None);
    let flat = ctx.create_group("flat", vec![t1, t3], fa).unwrap();
    ctx.set_children(late, vec![t1, t2, t3]).unwrap();
    ctx.build().unwrap();
    Scene {
        ctx,
        roots: [
            ("group", top, Holds::Group),
            ("chain", t4, Holds::NoGroup),
            ("turned", t3, Holds::NoGroup),
            ("geometry group", a, Holds::NoGroup),
            ("nested groups", outer, Holds::Group),
            ("moved group", lifted, Holds::Group),
            ("flat group", flat, Holds::FlatGroup),
            ("group made first", late, Holds::Group),
        ],
    }
}

/// The walk's answer for `ray` from `root` and the transform above its hit.
fn walked(
    q: &Queries,
    root: NodeHandle,
    ray: &Ray,
    any: bool,
) -> (Option<QueryHit>, Option<Transform>) {
    let mut rec = Record::default();
    let hit = q(root, ray, any, Some(&mut rec)).unwrap();
    let xf = hit.and_then(|h| rec.0.iter().rev().find(|(c, _)| *c == h).and_then(|c| c.1));
    (hit, xf)
}

#[test]
fn packets_from_transform_and_group_roots_answer_as_the_walk_does() {
    let n = 12;
    let mut s = scene(n);
    let rays = rays(n);
    let mut hits = [0usize; 8];
    let mut ties = 0;
    for rays_f64 in [false, true] {
        s.ctx.config.precision.rays = if rays_f64 {
            RayPrecision::F64
        } else {
            RayPrecision::F32
        };
        for packets in [true, false] {
            s.ctx.config.packets = packets;
            for any in [false, true] {
                for (k, &(name, root, holds)) in s.roots.iter().enumerate() {
                    let what = format!("{name}: f64 {rays_f64}, packets {packets}, any {any}");
                    let batch = s.ctx.query_batch(root, &rays, any).unwrap();
                    s.ctx.with_queries(|q, packet, _| {
                        for (c, chunk) in rays.chunks(PACKET).enumerate() {
                            let mut xf = [None; PACKET];
                            let answers = packet(root, chunk, any, Some(&mut xf));
                            // Packets are taken from every root but the flat Group, and
                            // through Groups for f32 rays only.
                            let expected = packets
                                && holds != Holds::FlatGroup
                                && !(holds == Holds::Group && rays_f64);
                            assert_eq!(answers.is_some(), expected, "{what}");
                            for (l, ray) in chunk.iter().enumerate() {
                                let (hit, above) = walked(q, root, ray, any);
                                let r = c * PACKET + l;
                                if any {
                                    assert_eq!(batch[r].is_some(), hit.is_some(), "{what}: {r}");
                                } else {
                                    assert_eq!(batch[r], hit, "{what}: ray {r} in a batch");
                                }
                                // An any-hit query's hit is the first its traversal
                                // order meets, which packets do not keep: only whether
                                // there is one is defined.
                                match (&answers, any) {
                                    (Some(a), false) => {
                                        assert_eq!(a[l], hit, "{what}: ray {r} in a packet");
                                        assert_eq!(xf[l], above, "{what}: ray {r}'s transform");
                                    }
                                    (Some(a), true) => {
                                        assert_eq!(a[l].is_some(), hit.is_some(), "{what}: ray {r}")
                                    }
                                    (None, _) => {}
                                }
                                hits[k] += hit.is_some() as usize;
                                // Ties between `a` and `a2` (the walk takes the later).
                                ties += (k == 0
                                    && ray.ray_type == 0
                                    && hit.is_some_and(|h| h.instance.0 <= 1))
                                    as usize;
                            }
                        }
                    });
                }
            }
        }
    }
    // Rays of different types in one packet, or more rays than a packet holds, are
    // refused (then asked one by one); in a batch they get the walk's answers.
    s.ctx.config.precision.rays = RayPrecision::F32;
    s.ctx.config.packets = true;
    let mixed: Vec<Ray> = rays
        .iter()
        .enumerate()
        .map(|(k, r)| Ray {
            ray_type: (k % 3) as u32,
            ..*r
        })
        .collect();
    for (name, root, _) in s.roots {
        let walk = WalkCx::new(&s.ctx);
        let mut out = [None; PACKET + 1];
        let nine = [rays[0]; PACKET + 1];
        let too_many = walk.plain_rays(root.0, &nine, false, &mut out, None);
        assert!(!too_many, "{name}: {} rays", PACKET + 1);
        let mut short = [None; PACKET / 2];
        let eight = [rays[0]; PACKET];
        let xf_short = walk.plain_rays(root.0, &eight, false, &mut out[..PACKET], Some(&mut short));
        assert!(!xf_short, "{name}: fewer transforms than rays");
        let batch = s.ctx.query_batch(root, &mixed, false).unwrap();
        s.ctx.with_queries(|q, packet, _| {
            assert!(
                packet(root, &mixed[..PACKET], false, None).is_none(),
                "{name}"
            );
            assert!(packet(root, &nine, false, None).is_none(), "{name}");
            // f32 and f64 rays together, in an f32 launch.
            let mut precisions = rays[..PACKET].to_vec();
            precisions[3].precision = ScalarType::F64;
            assert!(packet(root, &precisions, false, None).is_none(), "{name}");
            for (r, ray) in mixed.iter().enumerate().step_by(5) {
                assert_eq!(
                    batch[r],
                    walked(q, root, ray, false).0,
                    "{name}: mixed ray {r}"
                );
            }
        });
    }
    // Every root is hit often, and the group's ties between `a` and `a2` are met.
    assert!(hits.iter().all(|&h| h > 1000), "{hits:?}");
    assert!(ties > 1000, "{ties}");
}
