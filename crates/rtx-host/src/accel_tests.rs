//! Unit tests of the acceleration structure's bookkeeping: names, statistics, which boxes
//! are built over, and when a refit must rebuild (mutation testing found these unguarded:
//! the traversal tests pass whatever they say).

use super::*;
use glam::Vec3A;
use rtx_bvh::node::Node4;

fn bx(lo: [f32; 3], hi: [f32; 3]) -> Aabb {
    Aabb::new(Vec3A::from(lo), Vec3A::from(hi))
}

fn unit_boxes(n: usize) -> Vec<Aabb> {
    (0..n)
        .map(|i| {
            let x = i as f32 * 2.0;
            bx([x, 0.0, 0.0], [x + 1.0, 1.0, 1.0])
        })
        .collect()
}

/// Every primitive `ray` visits, in any order, deduplicated.
fn visited(b: &Bvh, ray: &Ray) -> Vec<u32> {
    let mut out: Vec<u32> = Vec::new();
    let tmax = |_: &Vec<u32>| f64::INFINITY;
    b.traverse(ray, &mut out, tmax, |v, p| {
        v.push(p);
        Ok(Flow::Continue)
    })
    .unwrap();
    out.sort();
    out.dedup();
    out
}

fn along_x(precision: rtx_ir::ScalarType) -> Ray {
    Ray {
        origin: [-5.0, 0.5, 0.5],
        direction: [1.0, 0.0, 0.0],
        tmin: 0.0,
        tmax: f64::INFINITY,
        ray_type: 0,
        precision,
    }
}

#[test]
fn quality_names_round_trip() {
    for q in BuildQuality::ALL {
        assert_eq!(BuildQuality::from_name(q.name()), Some(q));
        assert!(!q.name().is_empty());
    }
    let names: Vec<&str> = BuildQuality::ALL.iter().map(|q| q.name()).collect();
    assert_eq!(names, ["none", "fast", "sah", "sah_splits"]);
    assert_eq!(BuildQuality::from_name("best"), None);
}

#[test]
fn statistics_count_every_array() {
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, unit_boxes(37));
        let s = &b.stats;
        assert_eq!(s.primitives, 37, "{}", q.name());
        assert!(!s.refit);
        let (nodes, indices) = b
            .bvh
            .as_ref()
            .map_or((0, 0), |t| (t.nodes.len(), t.primitive_indices.len()));
        assert_eq!(s.nodes, nodes);
        let want = nodes * std::mem::size_of::<obvhs::bvh2::node::Bvh2Node>()
            + b.wide.len() * std::mem::size_of::<Node4>()
            + indices * 4
            + 37 * std::mem::size_of::<Aabb>();
        assert_eq!(s.bytes, want, "{}", q.name());
        assert_eq!(s.bytes_per_primitive(), want as f64 / 37.0);
        if let Some(t) = &b.bvh {
            // Only `sah_splits` builds with spatial splits (which allow duplicate references).
            assert_eq!(
                t.uses_spatial_splits,
                q == BuildQuality::SahSplits,
                "{}",
                q.name()
            );
        }
        if q == BuildQuality::None {
            assert_eq!((nodes, b.wide.len()), (0, 0));
        } else {
            assert!(nodes > 1 && !b.wide.is_empty(), "{}", q.name());
        }
    }
    let empty = Bvh::build(BuildQuality::Sah, Vec::new());
    assert_eq!(empty.stats.bytes_per_primitive(), 0.0);
    assert!(empty.bvh.is_none());
}

#[test]
fn invalid_boxes_are_never_built_over_or_visited() {
    let mut boxes = unit_boxes(8);
    let nan = f32::NAN;
    boxes[1] = bx([nan, 0.0, 0.0], [1.0, 1.0, 1.0]); // NaN
    boxes[3] = bx([5.0, 0.0, 0.0], [4.0, 1.0, 1.0]); // inverted
    boxes[6] = bx([f32::NEG_INFINITY, 0.0, 0.0], [13.0, 1.0, 1.0]); // infinite
    let good: Vec<u32> = vec![0, 2, 4, 5, 7];
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, boxes.clone());
        if let Some(t) = &b.bvh {
            let mut ids = t.primitive_indices.clone();
            ids.sort();
            ids.dedup();
            assert_eq!(ids, good, "{}: the tree holds only valid boxes", q.name());
        }
        for p in [rtx_ir::ScalarType::F32, rtx_ir::ScalarType::F64] {
            assert_eq!(visited(&b, &along_x(p)), good, "{} {p:?}", q.name());
        }
    }
    let none = Bvh::build(BuildQuality::Sah, vec![boxes[1], boxes[3]]);
    assert!(none.bvh.is_none(), "no valid box: no tree");
    assert!(visited(&none, &along_x(rtx_ir::ScalarType::F32)).is_empty());
}

#[test]
fn a_refit_rebuilds_when_it_cannot_keep_the_tree() {
    let boxes = unit_boxes(10);
    let mut b = Bvh::build(BuildQuality::Sah, boxes.clone());
    // Moved boxes, same validity: a refit.
    let moved: Vec<Aabb> = boxes
        .iter()
        .map(|a| bx((a.min + 0.5).into(), (a.max + 0.5).into()))
        .collect();
    assert!(b.refit(moved.clone()), "moved boxes refit");
    assert!(b.stats.refit);
    let r = Ray {
        origin: [-5.0, 1.2, 1.2],
        ..along_x(rtx_ir::ScalarType::F64)
    };
    assert_eq!(
        visited(&b, &r).len(),
        10,
        "the refit tree holds the moved boxes"
    );
    // One box becomes invalid: a rebuild.
    let mut gone = moved.clone();
    gone[4] = bx([1.0, 1.0, 1.0], [0.0, 0.0, 0.0]);
    assert!(!b.refit(gone), "a vanished box rebuilds");
    assert!(!b.stats.refit);
    // A different count: a rebuild.
    assert!(!b.refit(unit_boxes(11)));
    assert_eq!(b.stats.primitives, 11);
    // Spatial splits are recomputed, never refitted.
    let mut s = Bvh::build(BuildQuality::SahSplits, boxes.clone());
    assert!(!s.refit(boxes));
}

/// Traversal culls: a ray visits the primitives whose boxes it enters before `tmax`, and
/// no others (a slab test that let every box in would still give right answers, only slowly,
/// so the answer tests cannot see it).
#[test]
fn traversal_visits_only_the_boxes_the_ray_enters() {
    let boxes = unit_boxes(64);
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, boxes.clone());
        for p in [rtx_ir::ScalarType::F32, rtx_ir::ScalarType::F64] {
            let miss = Ray {
                origin: [-5.0, 5.0, 0.5],
                ..along_x(p)
            };
            assert!(
                visited(&b, &miss).is_empty(),
                "{} {p:?}: above every box",
                q.name()
            );
            // Down through box 9 only (x in [18, 19]).
            let down = Ray {
                origin: [18.5, 10.0, 0.5],
                direction: [0.0, -1.0, 0.0],
                ..along_x(p)
            };
            // Leaves hold a few primitives each: box 9 and at most its leaf's neighbours.
            let v = visited(&b, &down);
            assert!(v.contains(&9) && v.len() <= 8, "{} {p:?}: {v:?}", q.name());
            // Along x but ending before box 3 (x = 6): boxes 0, 1 and 2.
            let short = Ray {
                tmax: 10.5,
                ..along_x(p)
            };
            let mut out: Vec<u32> = Vec::new();
            b.traverse(
                &short,
                &mut out,
                |_| 10.5,
                |v, k| {
                    v.push(k);
                    Ok(Flow::Continue)
                },
            )
            .unwrap();
            out.sort();
            assert!(
                out.starts_with(&[0, 1, 2]) && out.iter().all(|&k| k < 10),
                "{} {p:?}: tmax ends the search: {out:?}",
                q.name()
            );
            // Starting past box 61 (x = 122): only 62 and 63 lie ahead.
            let late = Ray {
                tmin: 128.5,
                ..along_x(p)
            };
            let v = visited(&b, &late);
            assert!(
                v.ends_with(&[62, 63]) && v.iter().all(|&k| k >= 54),
                "{} {p:?}: tmin: {v:?}",
                q.name()
            );
            // Parallel to the slabs' planes, inside one box's y and z range: every box.
            assert_eq!(visited(&b, &along_x(p)).len(), 64, "{} {p:?}", q.name());
            // Terminate stops at once.
            let mut n = 0;
            let flow = b
                .traverse(
                    &along_x(p),
                    &mut n,
                    |_| f64::INFINITY,
                    |n, _| {
                        *n += 1;
                        Ok(Flow::Terminate)
                    },
                )
                .unwrap();
            assert_eq!((flow, n), (Flow::Terminate, 1));
        }
    }
}

/// A tree deeper than the traversal stack's fixed part (64 entries): nested boxes, each
/// 0.9 the size of the one around it, so each level splits about one box off. Every box is
/// visited. (The stack itself stays shallow here: near children are popped first, so this
/// does not reach the stack's spill to the heap; mutation testing shows that path unguarded.)
#[test]
fn deep_trees_visit_every_box() {
    let boxes: Vec<Aabb> = (0..150)
        .map(|i| {
            let s = 1000.0 * 0.9f32.powi(i);
            bx([0.0, 0.0, 0.0], [s, s, s])
        })
        .collect();
    for q in [BuildQuality::Fast, BuildQuality::Sah] {
        let b = Bvh::build(q, boxes.clone());
        let t = b.bvh.as_ref().unwrap();
        let mut depth = vec![0usize; t.nodes.len()];
        for (n, node) in t.nodes.iter().enumerate() {
            if !node.is_leaf() {
                let f = node.first_index as usize;
                depth[f] = depth[n] + 1;
                depth[f + 1] = depth[n] + 1;
            }
        }
        let deepest = *depth.iter().max().unwrap();
        assert!(
            deepest > 64,
            "{}: the tree is only {deepest} deep",
            q.name()
        );
        let r = Ray {
            origin: [-1.0, 1e-6, 1e-6],
            ..along_x(rtx_ir::ScalarType::F64)
        };
        assert_eq!(visited(&b, &r).len(), 150, "{}", q.name());
        let r32 = Ray {
            precision: rtx_ir::ScalarType::F32,
            ..r
        };
        assert_eq!(visited(&b, &r32).len(), 150, "{}", q.name());
    }
}

/// A closest-hit search that accepts every primitive at its box's entry distance along
/// +x or -x: visiting near boxes first, it narrows `tmax` at once and skips the rest.
fn closest_search_visits(b: &Bvh, ray: &Ray) -> (usize, f64) {
    struct Search {
        tmax: f64,
        visits: usize,
        x0: f64,
        dx: f64,
    }
    let mut s = Search {
        tmax: ray.tmax,
        visits: 0,
        x0: ray.origin[0],
        dx: ray.direction[0],
    };
    let boxes = &b.boxes;
    b.traverse(
        ray,
        &mut s,
        |s| s.tmax,
        |s, p| {
            s.visits += 1;
            let bx = &boxes[p as usize];
            let face = if s.dx > 0.0 { bx.min.x } else { bx.max.x };
            let t = (face as f64 - s.x0) / s.dx;
            if t < s.tmax {
                s.tmax = t;
            }
            Ok(Flow::Continue)
        },
    )
    .unwrap();
    (s.visits, s.tmax)
}

#[test]
fn the_nearest_boxes_are_visited_first() {
    let boxes = unit_boxes(256);
    for q in [
        BuildQuality::Fast,
        BuildQuality::Sah,
        BuildQuality::SahSplits,
    ] {
        let b = Bvh::build(q, boxes.clone());
        for p in [rtx_ir::ScalarType::F32, rtx_ir::ScalarType::F64] {
            let fwd = along_x(p);
            let (n, t) = closest_search_visits(&b, &fwd);
            assert_eq!(t, 5.0, "{} {p:?}", q.name());
            assert!(n <= 16, "{} {p:?}: {n} visits forwards", q.name());
            let back = Ray {
                origin: [600.0, 0.5, 0.5],
                direction: [-1.0, 0.0, 0.0],
                ..fwd
            };
            let (n, t) = closest_search_visits(&b, &back);
            assert_eq!(t, 600.0 - 511.0, "{} {p:?}", q.name());
            assert!(n <= 16, "{} {p:?}: {n} visits backwards", q.name());
        }
    }
}

/// Boxes flat in x at x = 0 (the only coordinate whose padding is zero) and rays in their
/// plane or through them at a single distance.
#[test]
fn flat_boxes_are_entered_by_rays_in_their_plane_and_across_it() {
    let boxes = vec![
        bx([0.0, 0.0, 0.0], [0.0, 1.0, 1.0]),
        bx([0.0, 3.0, 0.0], [0.0, 4.0, 1.0]),
    ];
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, boxes.clone());
        for p in [rtx_ir::ScalarType::F32, rtx_ir::ScalarType::F64] {
            let in_plane = Ray {
                origin: [0.0, 0.5, -5.0],
                direction: [0.0, 0.0, 1.0],
                ..along_x(p)
            };
            assert_eq!(
                visited(&b, &in_plane),
                [0],
                "{} {p:?}: in the plane",
                q.name()
            );
            let beside = Ray {
                origin: [1e-3, 0.5, -5.0],
                ..in_plane
            };
            assert!(
                visited(&b, &beside).is_empty(),
                "{} {p:?}: beside",
                q.name()
            );
            let across = Ray {
                origin: [-5.0, 0.5, 0.5],
                direction: [1.0, 0.0, 0.0],
                ..in_plane
            };
            assert_eq!(visited(&b, &across), [0], "{} {p:?}: across", q.name());
        }
    }
}

/// A ray with a zero (or negative zero) direction component whose origin lies exactly on a
/// box's face: the slab test sees 0 x infinity there, and the ray is inside that slab.
#[test]
fn rays_along_a_face_are_inside_its_slab() {
    let boxes = vec![bx([1.0, 0.0, 0.0], [2.0, 1.0, 1.0])];
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, boxes.clone());
        let grown = pad_box(&boxes[0], pad_centre(&boxes[0]));
        for face in [grown.min.x, grown.max.x] {
            for dx in [0.0, -0.0] {
                for p in [rtx_ir::ScalarType::F32, rtx_ir::ScalarType::F64] {
                    let r = Ray {
                        origin: [face as f64, 0.5, -5.0],
                        direction: [dx, 0.0, 1.0],
                        ..along_x(p)
                    };
                    assert_eq!(
                        visited(&b, &r),
                        [0],
                        "{} {p:?} x = {face} dx = {dx}",
                        q.name()
                    );
                }
            }
        }
    }
}

/// Rays that pass a box closely enter it only when they touch it: through a corner (which
/// rounding in the slab test could miss without the boxes' padding) and not beside it.
#[test]
fn rays_through_corners_enter_and_rays_beside_do_not() {
    let boxes = vec![bx([0.25, 0.5, 1.0], [1.75, 1.5, 3.0])];
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut unit = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, boxes.clone());
        let bb = boxes[0];
        for i in 0..2000 {
            let corner = [
                if i & 1 == 0 { bb.min.x } else { bb.max.x } as f64,
                if i & 2 == 0 { bb.min.y } else { bb.max.y } as f64,
                if i & 4 == 0 { bb.min.z } else { bb.max.z } as f64,
            ];
            // Near origins anywhere; far ones on whole numbers, so that the ray is the same
            // in f32 and passes exactly through the corner, and the slab test's rounding
            // (relative to the distance) dwarfs the boxes' padding (relative to their
            // coordinates): only Ize's bound keeps these rays in.
            let origin = if i % 16 < 8 {
                [
                    unit() * 20.0 - 10.0,
                    unit() * 20.0 - 10.0,
                    -10.0 - unit() * 10.0,
                ]
            } else {
                [
                    (unit() * 2000.0 - 1000.0).round(),
                    (unit() * 2000.0 - 1000.0).round(),
                    (-1000.0 - unit() * 1000.0).round(),
                ]
            };
            let direction = [0, 1, 2].map(|a| corner[a] - origin[a]);
            for p in [rtx_ir::ScalarType::F32, rtx_ir::ScalarType::F64] {
                let r = Ray {
                    origin,
                    direction,
                    ..along_x(p)
                };
                assert_eq!(
                    visited(&b, &r),
                    [0],
                    "{} {p:?}: through corner {r:?}",
                    q.name()
                );
            }
        }
        // Diagonally over the box's top (y = 1.5), at least 0.125 above it: it never enters.
        for p in [rtx_ir::ScalarType::F32, rtx_ir::ScalarType::F64] {
            let past = Ray {
                origin: [-1.0, 1.9, 2.0],
                direction: [1.0, -0.1, 0.0],
                ..along_x(p)
            };
            assert!(visited(&b, &past).is_empty(), "{} {p:?}", q.name());
        }
    }
}

/// Pre-splitting: a box far larger than the average is halved along its longest axis at
/// most four times (16 pieces), and stops once a piece is within 8x the average area.
#[test]
fn spatial_splits_halve_large_boxes_up_to_four_times() {
    let count = |small: usize, long: f32| {
        let mut boxes = unit_boxes(small);
        boxes.push(bx([0.0, 5.0, 0.0], [long, 6.0, 1.0]));
        let b = Bvh::build(BuildQuality::SahSplits, boxes);
        let t = b.bvh.as_ref().unwrap();
        let pieces = t
            .primitive_indices
            .iter()
            .filter(|&&p| p as usize == small)
            .count();
        let total = t.primitive_indices.len();
        (pieces, total - pieces)
    };
    // Unit cubes have half area 3; a 100 x 1 x 1 box 201, over 8x the average (4.96) until
    // it is 12.5 long (26): three halvings.
    assert_eq!(count(100, 100.0), (8, 100));
    // 1e5 long among 1,000 cubes: still over 8x the average after four halvings.
    assert_eq!(count(1000, 1e5), (16, 1000));
    // A box within the bound is not split.
    assert_eq!(count(100, 10.0), (1, 100));
}

#[test]
fn wide_nodes_take_four_children() {
    let b = Bvh::build(BuildQuality::Sah, unit_boxes(64));
    let root = &b.wide[0];
    assert!(
        root.child.iter().all(|&c| c != EMPTY_SLOT),
        "{:?}",
        root.child
    );
    let full = b
        .wide
        .iter()
        .filter(|n| n.child.iter().all(|&c| c != EMPTY_SLOT))
        .count();
    assert!(
        full * 2 > b.wide.len(),
        "{full} of {} nodes are full",
        b.wide.len()
    );
}

/// f64 rays are culled in f64: a ray from 1e7 away (direction components of 1e7) aimed at
/// a box 1e-3 wide. f32's conservative slab test grows each exit by about 2e-7 of the
/// distance, 5 units here, so an f32 ray also visits the box 2 units along; in f64 only
/// the one it hits is visited.
#[test]
fn f64_rays_are_culled_in_f64() {
    let boxes: Vec<Aabb> = (0..8)
        .map(|i| {
            let x = i as f32 * 2.0;
            bx([x, 0.0, 0.0], [x + 1e-3, 1e-3, 1e-3])
        })
        .collect();
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, boxes.clone());
        let target = [5e-4; 3];
        let origin = [1e7 + 0.3, -1e7 + 0.3, 0.7];
        let r = Ray {
            origin,
            direction: [0, 1, 2].map(|a| target[a] - origin[a]),
            ..along_x(rtx_ir::ScalarType::F64)
        };
        assert_eq!(visited(&b, &r), [0], "{}", q.name());
        let r32 = Ray {
            precision: rtx_ir::ScalarType::F32,
            ..r
        };
        assert!(visited(&b, &r32).contains(&0), "{}", q.name());
    }
}

#[test]
fn bounds_are_the_exact_union_of_the_valid_boxes() {
    let mut boxes = unit_boxes(5);
    boxes.push(bx([1.0, 1.0, 1.0], [0.0, 0.0, 0.0]));
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, boxes.clone());
        let u = b.bounds();
        assert_eq!(
            (u.min, u.max),
            (Vec3A::ZERO, Vec3A::new(9.0, 1.0, 1.0)),
            "{}",
            q.name()
        );
    }
    assert!(!valid(&Bvh::build(BuildQuality::Sah, Vec::new()).bounds()));
}

/// An origin at infinity moving further out along the same axis: the slab test sees
/// infinity x 0 there (NaN) and must find the origin outside the slab, not inside it.
#[test]
fn rays_from_infinity_enter_no_box() {
    let boxes = unit_boxes(4);
    for q in BuildQuality::ALL {
        let b = Bvh::build(q, boxes.clone());
        for x in [f64::INFINITY, f64::NEG_INFINITY] {
            let r = Ray {
                origin: [x, 0.5, 0.5],
                direction: [x, 0.0, 0.0],
                ..along_x(rtx_ir::ScalarType::F64)
            };
            assert!(visited(&b, &r).is_empty(), "{} from {x}", q.name());
        }
    }
}

/// A box walk restarted in place, after a walk stopped part way (an any-hit query's), yields
/// what a fresh walk of the new ray does: nothing of the old walk's stack is left.
#[test]
fn a_restarted_box_walk_is_a_fresh_one() {
    let b = Bvh::build(BuildQuality::Sah, unit_boxes(37));
    assert!(b.walks_boxes());
    let all =
        |w: &mut BoxWalk| std::iter::from_fn(|| w.next(&b, f64::INFINITY)).collect::<Vec<_>>();
    let ray = along_x(rtx_ir::ScalarType::F32);
    let fresh = all(&mut BoxWalk::new(&ray));
    assert_eq!(fresh.len(), 37, "the ray along x passes every box");
    // Stopped after two primitives, then restarted with a ray that enters one leaf only.
    let mut w = BoxWalk::new(&ray);
    assert!(w.next(&b, f64::INFINITY).is_some() && w.next(&b, f64::INFINITY).is_some());
    let down = Ray {
        origin: [4.5, 0.5, 5.0],
        direction: [0.0, 0.0, -1.0],
        ..ray
    };
    w.restart(&down);
    assert_eq!(all(&mut w), all(&mut BoxWalk::new(&down)));
    assert!(all(&mut BoxWalk::new(&down)).len() < fresh.len());
    w.restart(&ray);
    assert_eq!(all(&mut w), fresh);
}
