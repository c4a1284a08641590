//! Unit tests of the acceleration structure's bookkeeping: names, statistics, which boxes
//! are built over, and when a refit must rebuild (mutation testing found these unguarded:
//! the traversal tests pass whatever they say).

use super::*;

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
