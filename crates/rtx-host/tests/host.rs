//! Host API behaviour: scope resolution and overrides, instancing with a shared structure,
//! transforms, selectors, refits, and errors before a launch.

mod common;

use common::{context, grid_mesh};
use rtx_host::*;
use rtx_interp::Launch;
use rtx_ir::{ScalarType, Type};

/// A unit square at z = `z` spanning [x0, x0 + 1] x [0, 1]: two triangles.
fn square(x0: f32, z: f32) -> TriangleMesh {
    TriangleMesh {
        vertices: vec![
            [x0, 0.0, z],
            [x0 + 1.0, 0.0, z],
            [x0 + 1.0, 1.0, z],
            [x0, 1.0, z],
        ],
        indices: vec![[0, 1, 2], [0, 2, 3]],
        material_indices: None,
        ..Default::default()
    }
}

fn f32x3() -> Type {
    Type::Vector(ScalarType::F32, 3)
}

/// Runs one probe per (origin, direction); returns (t, primitive, id, b1) per ray.
fn probe(ctx: &mut Context, rays: &[([f32; 3], [f32; 3])]) -> Vec<[f32; 4]> {
    let n = rays.len() as u32;
    let o = ctx.create_buffer(f32x3(), &[n]).unwrap();
    let d = ctx.create_buffer(f32x3(), &[n]).unwrap();
    let h = ctx
        .create_buffer(Type::Vector(ScalarType::F32, 4), &[n])
        .unwrap();
    ctx.buffer(o)
        .write_f32s(&rays.iter().flat_map(|r| r.0).collect::<Vec<_>>())
        .unwrap();
    ctx.buffer(d)
        .write_f32s(&rays.iter().flat_map(|r| r.1).collect::<Vec<_>>())
        .unwrap();
    ctx.set(Object::Context, "origins", o).unwrap();
    ctx.set(Object::Context, "dirs", d).unwrap();
    ctx.set(Object::Context, "hits", h).unwrap();
    ctx.launch(0, &[n]).unwrap_or_else(|e| panic!("{e}"));
    ctx.buffer(h)
        .to_f32s()
        .chunks(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect()
}

const DOWN: [f32; 3] = [0.0, 0.0, -1.0];

/// A scene of one geometry group; returns (context, instance handles, material handles).
fn squares(
    xs: &[f32],
) -> (
    Context,
    Vec<InstanceHandle>,
    Vec<MaterialHandle>,
    NodeHandle,
) {
    let mut ctx = context();
    let ch = ctx.program("record").unwrap();
    let mut insts = Vec::new();
    let mut mats = Vec::new();
    for (i, &x) in xs.iter().enumerate() {
        let g = ctx
            .create_triangles(&format!("square{i}"), square(x, 0.0))
            .unwrap();
        let m = ctx.create_material(&format!("m{i}"));
        ctx.set_closest_hit(m, 0, Some(ch)).unwrap();
        insts.push(
            ctx.create_instance(&format!("inst{i}"), g, vec![m])
                .unwrap(),
        );
        mats.push(m);
    }
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", insts.clone(), a).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    (ctx, insts, mats, gg)
}

#[test]
fn variables_resolve_program_instance_material_context_in_order() {
    let (mut ctx, insts, mats, _) = squares(&[0.0, 2.0, 4.0]);
    ctx.set(Object::Context, "id", Value::S(Scalar::F32(1.0)))
        .unwrap();
    // Instance 1 overrides the context; material 2 overrides the context too.
    ctx.set(Object::Instance(insts[1]), "id", Value::S(Scalar::F32(2.0)))
        .unwrap();
    ctx.set(Object::Material(mats[2]), "id", Value::S(Scalar::F32(3.0)))
        .unwrap();
    let rays = [
        ([0.5, 0.5, 1.0], DOWN),
        ([2.5, 0.5, 1.0], DOWN),
        ([4.5, 0.5, 1.0], DOWN),
    ];
    let ids: Vec<f32> = probe(&mut ctx, &rays).iter().map(|h| h[2]).collect();
    assert_eq!(ids, [1.0, 2.0, 3.0]);
    // An instance wins over its material.
    ctx.set(Object::Instance(insts[2]), "id", Value::S(Scalar::F32(4.0)))
        .unwrap();
    let ids: Vec<f32> = probe(&mut ctx, &rays).iter().map(|h| h[2]).collect();
    assert_eq!(ids, [1.0, 2.0, 4.0]);
    // The program wins over everything.
    let ch = ctx.program("record").unwrap();
    ctx.set(Object::Program(ch), "id", Value::S(Scalar::F32(9.0)))
        .unwrap();
    let ids: Vec<f32> = probe(&mut ctx, &rays).iter().map(|h| h[2]).collect();
    assert_eq!(ids, [9.0, 9.0, 9.0]);
}

#[test]
fn a_missing_variable_fails_before_the_launch_and_names_the_search() {
    let (mut ctx, _, _, _) = squares(&[0.0]);
    let o = ctx.create_buffer(f32x3(), &[1]).unwrap();
    let h = ctx
        .create_buffer(Type::Vector(ScalarType::F32, 4), &[1])
        .unwrap();
    ctx.set(Object::Context, "origins", o).unwrap();
    ctx.set(Object::Context, "dirs", o).unwrap();
    ctx.set(Object::Context, "hits", h).unwrap();
    let e = ctx.launch(0, &[1]).unwrap_err().message;
    assert_eq!(
        e,
        "closest_hit @record reads variable `id` (f32), which is not set; searched program @record, geometry instance `inst0`, material `m0`, the context"
    );
    // Nothing ran: the output is untouched.
    assert!(ctx.buffer(h).to_f32s().iter().all(|&x| x == 0.0));
    // A value of the wrong type is named with the object that set it.
    ctx.set(Object::Context, "id", Value::S(Scalar::U32(1)))
        .unwrap();
    let e = ctx.launch(0, &[1]).unwrap_err().message;
    assert_eq!(
        e,
        "closest_hit @record reads variable `id` (f32), but the context sets it to 1, which is not f32"
    );
    // A buffer of the wrong element type.
    ctx.set(Object::Context, "id", Value::S(Scalar::F32(1.0)))
        .unwrap();
    ctx.set(Object::Context, "hits", o).unwrap();
    let e = ctx.launch(0, &[1]).unwrap_err().message;
    assert_eq!(
        e,
        "raygen @probe reads buffer `hits` (1d buffer of f32x4), but the context sets it to a 1d buffer of f32x3"
    );
}

/// Figure 6: two geometry groups share one geometry and one acceleration structure, with
/// different materials; the structure is built once.
#[test]
fn instancing_shares_the_structure_with_different_materials() {
    let mut ctx = context();
    let ch = ctx.program("record").unwrap();
    let g = ctx.create_triangles("square", square(0.0, 0.0)).unwrap();
    let red = ctx.create_material("red");
    let blue = ctx.create_material("blue");
    for m in [red, blue] {
        ctx.set_closest_hit(m, 0, Some(ch)).unwrap();
    }
    ctx.set(Object::Material(red), "id", Value::S(Scalar::F32(10.0)))
        .unwrap();
    ctx.set(Object::Material(blue), "id", Value::S(Scalar::F32(20.0)))
        .unwrap();
    let ia = ctx.create_instance("a", g, vec![red]).unwrap();
    let ib = ctx.create_instance("b", g, vec![blue]).unwrap();
    let shared = ctx.create_acceleration(BuildQuality::Sah);
    let gga = ctx.create_geometry_group("ga", vec![ia], shared).unwrap();
    let ggb = ctx.create_geometry_group("gb", vec![ib], shared).unwrap();
    // b is moved 3 along x by a transform.
    let xf = ctx
        .create_transform("right", Matrix::translation([3.0, 0.0, 0.0]), Some(ggb))
        .unwrap();
    let top_accel = ctx.create_acceleration(BuildQuality::None);
    let top = ctx.create_group("top", vec![gga, xf], top_accel).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    let report = ctx.build().unwrap();
    let builds_of_shared = report.iter().filter(|(a, _)| *a == shared).count();
    assert_eq!(builds_of_shared, 1, "{report:?}");
    let hits = probe(
        &mut ctx,
        &[
            ([0.5, 0.5, 1.0], DOWN),
            ([3.5, 0.5, 1.0], DOWN),
            ([2.0, 0.5, 1.0], DOWN),
        ],
    );
    assert_eq!(hits[0][2], 10.0);
    assert_eq!(hits[1][2], 20.0);
    assert_eq!(hits[2][2], -1.0, "nothing between the two squares");
}

/// A transformed instance is hit exactly where the matrix puts it: scaled by 2, rotated
/// 90 degrees about z, translated by (10, 0, -5).
#[test]
fn a_transformed_instance_is_hit_where_the_matrix_puts_it() {
    let mut ctx = context();
    let ch = ctx.program("record").unwrap();
    let g = ctx.create_triangles("square", square(0.0, 0.0)).unwrap();
    let m = ctx.create_material("m");
    ctx.set_closest_hit(m, 0, Some(ch)).unwrap();
    ctx.set(Object::Context, "id", Value::S(Scalar::F32(1.0)))
        .unwrap();
    let i = ctx.create_instance("i", g, vec![m]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
    // (x, y, z) -> (10 - 2y, 2x, 2z - 5): the square lands on [8, 10] x [0, 2] at z = -5.
    let matrix = Matrix::new([
        [0.0, -2.0, 0.0, 10.0],
        [2.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 2.0, -5.0],
    ])
    .unwrap();
    let xf = ctx.create_transform("xf", matrix, Some(gg)).unwrap();
    let top_accel = ctx.create_acceleration(BuildQuality::Sah);
    let top = ctx.create_group("top", vec![xf], top_accel).unwrap();
    ctx.set(Object::Context, "top", top).unwrap();
    let hits = probe(
        &mut ctx,
        &[
            ([9.0, 1.5, 0.0], DOWN), // inside: object point (0.75, 0.5)
            ([7.9, 1.0, 0.0], DOWN), // just outside in x
            ([9.0, 2.1, 0.0], DOWN), // just outside in y
            ([0.5, 0.5, 1.0], DOWN), // where the untransformed square would be
        ],
    );
    assert_eq!(
        hits[0][0], 5.0,
        "t is the world distance: from z = 0 down to z = -5"
    );
    assert_eq!(hits[1][2], -1.0);
    assert_eq!(hits[2][2], -1.0);
    assert_eq!(hits[3][2], -1.0);
    // Object point (0.75, 0.5) lies in triangle 0 ([0,0],[1,0],[1,1]): b1 = 0.25.
    assert_eq!(hits[0][1], 0.0);
    assert_eq!(hits[0][3], 0.25);
}

/// A selector picks the fine child for rays starting near `lod_center`, the coarse one
/// otherwise; the two children are told apart by their materials' ids.
#[test]
fn a_selector_chooses_a_level_of_detail_by_distance() {
    let mut ctx = context();
    let ch = ctx.program("record").unwrap();
    let mut kids = Vec::new();
    for (name, id) in [("fine", 1.0), ("coarse", 2.0)] {
        let g = ctx.create_triangles(name, square(0.0, 0.0)).unwrap();
        let m = ctx.create_material(name);
        ctx.set_closest_hit(m, 0, Some(ch)).unwrap();
        ctx.set(Object::Material(m), "id", Value::S(Scalar::F32(id)))
            .unwrap();
        let i = ctx.create_instance(name, g, vec![m]).unwrap();
        let a = ctx.create_acceleration(BuildQuality::Fast);
        kids.push(ctx.create_geometry_group(name, vec![i], a).unwrap());
    }
    let lod = ctx.program("lod").unwrap();
    let sel = ctx.create_selector("lod", kids, lod).unwrap();
    ctx.set(
        Object::Node(sel),
        "lod_center",
        Value::f32x3([0.5, 0.5, 0.0]),
    )
    .unwrap();
    ctx.set(
        Object::Node(sel),
        "lod_distance",
        Value::S(Scalar::F32(3.0)),
    )
    .unwrap();
    ctx.set(Object::Context, "top", sel).unwrap();
    let hits = probe(
        &mut ctx,
        &[([0.5, 0.5, 2.0], DOWN), ([0.5, 0.5, 10.0], DOWN)],
    );
    assert_eq!((hits[0][2], hits[0][0]), (1.0, 2.0));
    assert_eq!((hits[1][2], hits[1][0]), (2.0, 10.0));
}

fn grid_rays(n: u32) -> Vec<Ray> {
    let mut rays = Vec::new();
    let mut s = 12345u64;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    for _ in 0..4000 {
        let o = [rnd() * n as f32, rnd() * n as f32, 2.0];
        let d = [rnd() - 0.5, rnd() - 0.5, -1.0];
        rays.push(Ray {
            origin: o.map(|x| x as f64),
            direction: d.map(|x| x as f64),
            tmin: 0.0,
            tmax: f32::INFINITY as f64,
            ray_type: 0,
            precision: ScalarType::F32,
        });
    }
    rays
}

/// After moving vertices, a refitted structure gives exactly the hits of a rebuilt one.
#[test]
fn refit_after_moving_vertices_matches_a_rebuild() {
    let n = 24;
    let mut ctx = context();
    let g = ctx.create_triangles("grid", grid_mesh(n, 0.0)).unwrap();
    let i = ctx.create_instance("grid", g, vec![]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
    let first = ctx.build().unwrap();
    assert!(!first[0].1.refit);
    ctx.update_vertices(g, grid_mesh(n, 1.3).vertices).unwrap();
    let second = ctx.build().unwrap();
    assert_eq!(second.len(), 1);
    assert!(second[0].1.refit, "moving vertices refits: {second:?}");
    let rays = grid_rays(n);
    let refitted = ctx.query_batch(gg, &rays, false).unwrap();
    ctx.mark_dirty(a);
    let third = ctx.build().unwrap();
    assert!(!third[0].1.refit);
    let rebuilt = ctx.query_batch(gg, &rays, false).unwrap();
    let hits = refitted.iter().filter(|h| h.is_some()).count();
    assert!(hits > 3000, "most rays hit the field: {hits}");
    assert_eq!(refitted, rebuilt);
    // Nothing dirty: nothing is built.
    assert!(ctx.build().unwrap().is_empty());
}

/// Every build quality finds the same closest hits as a linear scan of the triangles.
#[test]
fn every_build_quality_matches_brute_force() {
    let n = 16;
    let mesh = grid_mesh(n, 0.4);
    let rays = grid_rays(n);
    let brute: Vec<Option<(f64, u32)>> = rays
        .iter()
        .map(|r| {
            let mut best: Option<(f64, u32)> = None;
            for (p, t) in mesh.indices.iter().enumerate() {
                let tri = t.map(|i| mesh.vertices[i as usize]);
                let tmax = best.map(|b| b.0 as f32).unwrap_or(f32::INFINITY);
                if let Some(h) = triangle::intersect_f32(
                    r.origin.map(|x| x as f32),
                    r.direction.map(|x| x as f32),
                    tri,
                    0.0,
                    tmax,
                ) {
                    if best.is_none_or(|b| h.t < b.0) {
                        best = Some((h.t, p as u32));
                    }
                }
            }
            best
        })
        .collect();
    for q in BuildQuality::ALL {
        let mut ctx = context();
        let g = ctx.create_triangles("grid", mesh.clone()).unwrap();
        let i = ctx.create_instance("grid", g, vec![]).unwrap();
        let a = ctx.create_acceleration(q);
        let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
        ctx.build().unwrap();
        let got = ctx.query_batch(gg, &rays, false).unwrap();
        for (k, (g, b)) in got.iter().zip(&brute).enumerate() {
            assert_eq!(
                g.map(|h| h.t),
                b.map(|b| b.0),
                "quality {} ray {k}",
                q.name()
            );
        }
        assert!(ctx.acceleration(a).stats().unwrap().bytes > 0 || q == BuildQuality::None);
    }
}

#[test]
fn ray_type_masks_hide_instances() {
    let (mut ctx, insts, _, _) = squares(&[0.0]);
    ctx.set(Object::Context, "id", Value::S(Scalar::F32(1.0)))
        .unwrap();
    assert_eq!(probe(&mut ctx, &[([0.5, 0.5, 1.0], DOWN)])[0][2], 1.0);
    ctx.set_instance_ray_mask(insts[0], !1);
    assert_eq!(probe(&mut ctx, &[([0.5, 0.5, 1.0], DOWN)])[0][2], -1.0);
}

#[test]
fn graph_errors_are_reported() {
    let mut ctx = context();
    let a = ctx.create_acceleration(BuildQuality::None);
    let g1 = ctx.create_group("g1", vec![], a).unwrap();
    let b = ctx.create_acceleration(BuildQuality::None);
    let g2 = ctx.create_group("g2", vec![g1], b).unwrap();
    ctx.set_children(g1, vec![g2]).unwrap();
    let e = ctx.build().unwrap_err().message;
    assert!(
        e.starts_with("the node graph has a cycle through node `g"),
        "{e}"
    );
    let m = Matrix::new([
        [1.0, 0.0, 0.0, 0.0],
        [2.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ]);
    assert!(m.unwrap_err().message.contains("singular"));
    let e = ctx
        .create_triangles(
            "bad",
            TriangleMesh {
                vertices: vec![[0.0; 3]],
                indices: vec![[0, 0, 1]],
                material_indices: None,
                ..Default::default()
            },
        )
        .unwrap_err()
        .message;
    assert_eq!(
        e,
        "mesh `bad`: triangle 0 uses vertex [0, 0, 1], but there are 1 vertices"
    );
    let rec = ctx.program("record").unwrap();
    let e = ctx.add_entry(rec, None).unwrap_err().message;
    assert_eq!(e, "@record is a closest_hit program, but an entry's ray generation program must be a raygen program");
}

#[test]
fn buffers_round_trip_and_check_types() {
    let mut ctx = context();
    let b = ctx.create_buffer(f32x3(), &[2, 3]).unwrap();
    assert_eq!(ctx.buffer(b).size(), [2, 3, 1]);
    ctx.buffer_set(b, [1, 2, 0], &Value::f32x3([1.0, 2.0, 3.0]))
        .unwrap();
    assert_eq!(
        ctx.buffer_get(b, [1, 2, 0]).unwrap(),
        Value::f32x3([1.0, 2.0, 3.0])
    );
    assert!(ctx.buffer_get(b, [2, 0, 0]).is_err());
    assert!(ctx
        .buffer_set(b, [0, 0, 0], &Value::S(Scalar::F32(1.0)))
        .is_err());
    assert!(ctx.create_buffer(f32x3(), &[1 << 20, 1 << 20]).is_err());
}

/// Huge, tiny and degenerate triangles build under every quality without a panic, and
/// traversal still agrees with brute force.
#[test]
fn extreme_and_degenerate_geometry_builds_and_traverses() {
    let mut mesh = TriangleMesh::default();
    let mut add = |p: [[f32; 3]; 3]| {
        let b = mesh.vertices.len() as u32;
        mesh.vertices.extend(p);
        mesh.indices.push([b, b + 1, b + 2]);
    };
    add([[1e30, 0.0, 0.0], [1e30, 1e30, 0.0], [-1e30, 0.0, 1.0]]);
    add([
        [0.0, 0.0, -1e-30],
        [1e-30, 0.0, -1e-30],
        [0.0, 1e-30, -1e-30],
    ]);
    add([[0.0, 0.0, 5.0], [0.0, 0.0, 5.0], [0.0, 0.0, 5.0]]); // a point
    add([[0.0, 0.0, 6.0], [1.0, 0.0, 6.0], [2.0, 0.0, 6.0]]); // a line
    add([[-3e38, -3e38, -2.0], [3e38, -3e38, -2.0], [0.0, 3e38, -2.0]]);
    for i in 0..50 {
        let x = i as f32;
        add([[x, 0.0, 3.0], [x + 0.5, 0.0, 3.0], [x, 0.5, 3.0]]);
    }
    let rays: Vec<Ray> = (0..200)
        .map(|i| Ray {
            origin: [(i % 50) as f64 + 0.1, 0.1, -10.0],
            direction: [0.0, 0.0, if i % 3 == 0 { -1.0 } else { 1.0 }],
            tmin: 0.0,
            tmax: f64::INFINITY,
            ray_type: 0,
            precision: ScalarType::F32,
        })
        .collect();
    for q in BuildQuality::ALL {
        let mut ctx = context();
        let g = ctx.create_triangles("extreme", mesh.clone()).unwrap();
        let i = ctx.create_instance("extreme", g, vec![]).unwrap();
        let a = ctx.create_acceleration(q);
        let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
        ctx.build().unwrap();
        let got = ctx.query_batch(gg, &rays, false).unwrap();
        for (r, g) in rays.iter().zip(&got) {
            let b = triangle::brute_force_closest(&mesh, r);
            assert_eq!(g.map(|h| h.t), b.map(|b| b.0), "{} {r:?}", q.name());
        }
    }
}

/// Built-in triangles and programmable geometry in one geometry group, and an any hit
/// program that ignores some hits: rays pass through ignored triangles to what lies behind.
#[test]
fn mixed_geometry_and_any_hit_ignore() {
    let mut ctx = context();
    let ch = ctx.program("record").unwrap();
    let skip = ctx.program("skip_first").unwrap();
    // Triangles at z = 0 over [0, 1]^2 (ids 1); a programmable square at z = -1 (id 2).
    let tri = ctx.create_triangles("tri", square(0.0, 0.0)).unwrap();
    let m1 = ctx.create_material("tri");
    ctx.set_closest_hit(m1, 0, Some(ch)).unwrap();
    ctx.set(Object::Material(m1), "id", Value::S(Scalar::F32(1.0)))
        .unwrap();
    let b = ctx.program("square_bounds").unwrap();
    let is = ctx.program("square_intersect").unwrap();
    let prog = ctx.create_geometry("prog", 1, b, is).unwrap();
    ctx.set(
        Object::Geometry(prog),
        "square_z",
        Value::S(Scalar::F32(-1.0)),
    )
    .unwrap();
    ctx.set(
        Object::Geometry(prog),
        "square_x",
        Value::S(Scalar::F32(0.0)),
    )
    .unwrap();
    let m2 = ctx.create_material("prog");
    ctx.set_closest_hit(m2, 0, Some(ch)).unwrap();
    ctx.set(Object::Material(m2), "id", Value::S(Scalar::F32(2.0)))
        .unwrap();
    let it = ctx.create_instance("tri", tri, vec![m1]).unwrap();
    let ip = ctx.create_instance("prog", prog, vec![m2]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("mixed", vec![it, ip], a).unwrap();
    ctx.set(Object::Context, "top", gg).unwrap();
    // Triangle 0 is ([0,0],[1,0],[1,1]): below the diagonal. Triangle 1 is above it.
    let rays = [
        ([0.75, 0.25, 1.0], DOWN),
        ([0.25, 0.75, 1.0], DOWN),
        ([0.5, 0.5, -0.5], DOWN),
    ];
    let h = probe(&mut ctx, &rays);
    assert_eq!((h[0][2], h[0][0], h[0][1]), (1.0, 1.0, 0.0));
    assert_eq!((h[1][2], h[1][0], h[1][1]), (1.0, 1.0, 1.0));
    assert_eq!(
        (h[2][2], h[2][0], h[2][1]),
        (2.0, 0.5, 0.0),
        "below the triangles only the programmable square"
    );
    // The triangles' any hit ignores primitive 0: that ray now reaches the square below.
    ctx.set_any_hit(m1, 0, Some(skip)).unwrap();
    let h = probe(&mut ctx, &rays);
    assert_eq!((h[0][2], h[0][0]), (2.0, 2.0));
    assert_eq!((h[1][2], h[1][0]), (1.0, 1.0));
}

/// A ray with NaN anywhere (origin, direction, tmin, tmax), in either precision, hits
/// nothing and finishes: the slab test ignores NaN distances, so before the rule a NaN ray
/// entered every box, the empty slots of 4-wide nodes included, and never finished.
#[test]
fn nan_rays_hit_nothing_and_finish() {
    let mut mesh = TriangleMesh::default();
    for i in 0..40 {
        let b = mesh.vertices.len() as u32;
        let x = i as f32;
        mesh.vertices
            .extend([[x, 0.0, 0.0], [x + 1.0, 0.0, 0.0], [x, 1.0, 0.0]]);
        mesh.indices.push([b, b + 1, b + 2]);
    }
    let good = Ray {
        origin: [0.2, 0.2, -1.0],
        direction: [0.0, 0.0, 1.0],
        tmin: 0.0,
        tmax: f64::INFINITY,
        ray_type: 0,
        precision: ScalarType::F32,
    };
    let nan = f64::NAN;
    let mut rays = Vec::new();
    for precision in [ScalarType::F32, ScalarType::F64] {
        let good = Ray { precision, ..good };
        rays.extend([
            Ray {
                origin: [nan; 3],
                direction: [nan; 3],
                ..good
            },
            Ray {
                origin: [0.2, nan, -1.0],
                ..good
            },
            Ray {
                direction: [0.0, 0.0, nan],
                ..good
            },
            Ray {
                direction: [0.0; 3],
                origin: [nan; 3],
                ..good
            },
            Ray { tmin: nan, ..good },
            Ray { tmax: nan, ..good },
        ]);
    }
    for q in BuildQuality::ALL {
        let mut ctx = context();
        let g = ctx.create_triangles("tris", mesh.clone()).unwrap();
        let i = ctx.create_instance("tris", g, vec![]).unwrap();
        let a = ctx.create_acceleration(q);
        let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
        ctx.build().unwrap();
        let hit = ctx.query_batch(gg, &[good], false).unwrap();
        assert!(hit[0].is_some(), "{}: the finite ray hits", q.name());
        for any in [false, true] {
            let got = ctx.query_batch(gg, &rays, any).unwrap();
            for (r, g) in rays.iter().zip(&got) {
                assert_eq!(*g, None, "{} any={any} {r:?}", q.name());
            }
        }
    }
}

/// A launch's size is checked once for every executor: no dimension, an empty grid or more
/// indices than `MAX_LAUNCH_INDICES` (u32::MAX cubed overflowed a u64 count) is an error.
#[test]
fn launch_sizes_are_checked() {
    for (dims, want) in [
        (&[][..], "1 to 3 dimensions"),
        (&[1, 2, 3, 4][..], "1 to 3 dimensions"),
        (&[4, 0][..], "no launch index"),
        (&[u32::MAX, u32::MAX, u32::MAX][..], "more than"),
        (&[1 << 20, 1 << 20, 2][..], "more than"),
    ] {
        let e = launch_grid(dims).expect_err("refused");
        assert!(e.to_string().contains(want), "{dims:?}: {e}");
        let (mut ctx, ..) = squares(&[0.0]);
        let e = ctx.launch(0, dims).expect_err("refused");
        assert!(e.to_string().contains(want), "{dims:?}: {e}");
    }
    assert_eq!(launch_grid(&[3, 2]).unwrap(), [3, 2, 1]);
}

/// The facts an embedding application's passes specialise to come from the context alone:
/// node and geometry kinds, the ray types with an any hit, and each variable's bindings.
#[test]
fn facts_describe_the_context() {
    let (mut ctx, insts, mats, gg) = squares(&[0.0, 2.0]);
    let f = ctx.facts();
    assert!(!f.has_transforms && !f.has_selectors && f.triangle_only);
    assert!(f.any_hit_ray_types.is_empty());
    let top = f.binding("top").expect("top is bound");
    assert_eq!(
        (top.objects, top.scopes, top.value.clone()),
        (1, rtx_ir::ScopeSet::CONTEXT, None)
    );
    assert!(
        f.binding("id").is_none(),
        "id is declared but bound nowhere yet"
    );

    ctx.set(Object::Context, "id", Value::S(Scalar::F32(1.5)))
        .unwrap();
    let f = ctx.facts();
    let id = f.binding("id").unwrap();
    assert_eq!(id.objects, 1);
    assert_eq!(
        id.value,
        Value::S(Scalar::F32(1.5)).to_const(),
        "bound once: a constant"
    );

    ctx.set(Object::Instance(insts[1]), "id", Value::S(Scalar::F32(2.0)))
        .unwrap();
    ctx.set(Object::Material(mats[0]), "id", Value::S(Scalar::F32(3.0)))
        .unwrap();
    let rec = ctx.program("record").unwrap();
    ctx.set(Object::Program(rec), "id", Value::S(Scalar::F32(4.0)))
        .unwrap();
    let f = ctx.facts();
    let id = f.binding("id").unwrap();
    use rtx_ir::ScopeSet as S;
    assert_eq!(id.objects, 4);
    assert_eq!(id.value, None, "bound four times: no single value");
    assert_eq!(id.scopes, S::CONTEXT | S::INSTANCE | S::MATERIAL);
    assert_eq!(id.programs, ["record"]);

    let skip = ctx.program("skip_first").unwrap();
    ctx.set_any_hit(mats[1], 0, Some(skip)).unwrap();
    let f = ctx.facts();
    assert_eq!(f.any_hit_ray_types, [0]);
    assert!(!f.has_transforms && f.triangle_only);
    ctx.create_transform("moved", Matrix::translation([1.0, 0.0, 0.0]), Some(gg))
        .unwrap();
    let f = ctx.facts();
    assert!(f.has_transforms && f.triangle_only && !f.has_selectors);
    let b = ctx.program("square_bounds").unwrap();
    let is = ctx.program("square_intersect").unwrap();
    ctx.create_geometry("prog", 1, b, is).unwrap();
    let f = ctx.facts();
    assert!(!f.triangle_only && !f.has_selectors);
    let lod = ctx.program("lod").unwrap();
    ctx.create_selector("pick", vec![gg], lod).unwrap();
    assert!(ctx.facts().has_selectors);
}

/// Every launch runs the default passes specialised to the context's facts, and runs them
/// again only when something they read changed.
#[test]
fn launches_specialise_the_programs_and_only_when_the_facts_change() {
    let (mut ctx, _, _, gg) = squares(&[0.0, 2.0]);
    ctx.set(Object::Context, "id", Value::S(Scalar::F32(1.0)))
        .unwrap();
    assert!(
        ctx.specialisation().is_none(),
        "nothing ran before a launch"
    );
    let rays = [([0.5, 0.5, 1.0], DOWN), ([2.5, 0.5, 1.0], DOWN)];
    let first = probe(&mut ctx, &rays);
    let s = ctx.specialisation().expect("the launch specialised");
    assert_eq!(s.runs, 1);
    let text = rtx_ir::print_module(ctx.module());
    assert!(text.contains("ld.scoped.f32 id, context"), "{text}");
    assert!(!rtx_ir::print_module(ctx.raw_verified().module()).contains("ld.scoped"));
    // A new value of a variable that is not folded changes nothing the passes read.
    ctx.set(Object::Context, "id", Value::S(Scalar::F32(2.0)))
        .unwrap();
    let again = probe(&mut ctx, &rays);
    assert_eq!(ctx.specialisation().unwrap().runs, 1);
    assert_eq!(again[0][2], 2.0, "the new value is read at the launch");
    assert_eq!((again[0][0], again[1][1]), (first[0][0], first[1][1]));
    // A binding on a new scope does: the read must search the instance too.
    let inst = InstanceHandle(1);
    ctx.set(Object::Instance(inst), "id", Value::S(Scalar::F32(7.0)))
        .unwrap();
    let h = probe(&mut ctx, &rays);
    assert_eq!(ctx.specialisation().unwrap().runs, 2);
    assert_eq!((h[0][2], h[1][2]), (2.0, 7.0));
    assert!(rtx_ir::print_module(ctx.module()).contains("ld.scoped.f32 id, instance.context"));
    // So does a Transform node (xform is elided only without one), and folding on request.
    let xf = ctx
        .create_transform("up", Matrix::translation([0.0, 0.0, 0.25]), Some(gg))
        .unwrap();
    ctx.set(Object::Context, "top", xf).unwrap();
    let h = probe(&mut ctx, &rays);
    assert_eq!(ctx.specialisation().unwrap().runs, 3);
    assert_eq!(h[0][0], 0.75, "the square moved up");
    // No passes: the programs run as written.
    ctx.config.passes.passes = Passes::None;
    let raw = probe(&mut ctx, &rays);
    assert_eq!(ctx.specialisation().unwrap().runs, 4);
    assert!(ctx.module() == ctx.raw_verified().module());
    assert_eq!(
        raw.iter()
            .flatten()
            .map(|x| x.to_bits())
            .collect::<Vec<_>>(),
        h.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert!(Passes::parse("cleanup,nonsense")
        .unwrap_err()
        .contains("no pass `nonsense`"));
    assert_eq!(
        Passes::parse("cleanup, licm").unwrap(),
        Passes::List(vec!["cleanup".into(), "licm".into()])
    );
}

/// A forced kernel runs the queries (every kernel the CPU has gives the same answers), a
/// kernel the CPU lacks is refused by `set_kernel` and, set directly in the config, by the
/// next build; f64 rays through the triangle BVH hit what f32 rays hit.
#[test]
fn every_kernel_and_f64_rays_agree_through_the_host() {
    let n = 16;
    let mut ctx = context();
    let g = ctx.create_triangles("grid", grid_mesh(n, 0.7)).unwrap();
    let i = ctx.create_instance("grid", g, vec![]).unwrap();
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
    ctx.build().unwrap();
    let rays = grid_rays(n);
    let reference = ctx.query_batch(gg, &rays, false).unwrap();
    assert!(reference.iter().filter(|h| h.is_some()).count() > 500);
    for k in Kernel::ALL {
        if k.is_available() {
            ctx.set_kernel(Some(k)).unwrap();
            assert_eq!(ctx.kernel().unwrap(), k);
            assert_eq!(
                ctx.query_batch(gg, &rays, false).unwrap(),
                reference,
                "{k:?}"
            );
        } else {
            assert!(ctx.set_kernel(Some(k)).is_err(), "{k:?}");
            ctx.config.kernel = Some(k);
            ctx.mark_dirty(a);
            let e = ctx.build().unwrap_err().to_string();
            assert!(e.contains("lacks"), "{e}");
            ctx.config.kernel = None;
            ctx.build().unwrap();
        }
    }
    ctx.set_kernel(None).unwrap();
    let f64_rays: Vec<Ray> = rays
        .iter()
        .map(|r| Ray {
            precision: ScalarType::F64,
            ..*r
        })
        .collect();
    let wide = ctx.query_batch(gg, &f64_rays, false).unwrap();
    for (k, (a, b)) in wide.iter().zip(&reference).enumerate() {
        assert_eq!(a.map(|h| h.primitive), b.map(|h| h.primitive), "ray {k}");
        if let (Some(a), Some(b)) = (a, b) {
            assert!(
                (a.t - b.t).abs() <= 1e-5 * b.t.abs().max(1.0),
                "ray {k}: {a:?} {b:?}"
            );
        }
    }
}

/// Queries on a triangle-only GeometryGroup take the direct path (`WalkCx::plain_rays`:
/// packets, or single rays straight from the triangle BVH), and so does the same group
/// under a Group, through the Group's box walk per lane (for f32 rays; f64 rays take the
/// general walk there). Their answers must be the same, closest and any hit, in packets
/// and single rays, one query and batches, for two instances, one hidden from ray type 1.
/// `tests/graph_packets.rs` checks both paths against the general walk.
#[test]
fn the_direct_query_path_answers_as_the_walk_does() {
    let n = 16;
    let mut ctx = context();
    let g = ctx.create_triangles("grid", grid_mesh(n, 0.7)).unwrap();
    let h = ctx.create_triangles("grid2", grid_mesh(n, 0.2)).unwrap();
    let i = ctx.create_instance("grid", g, vec![]).unwrap();
    let j = ctx.create_instance("grid2", h, vec![]).unwrap();
    ctx.set_instance_ray_mask(j, !2);
    let a = ctx.create_acceleration(BuildQuality::Sah);
    let gg = ctx.create_geometry_group("gg", vec![i, j], a).unwrap();
    let top = ctx.create_acceleration(BuildQuality::Sah);
    let group = ctx.create_group("top", vec![gg], top).unwrap();
    ctx.build().unwrap();
    let mut rays = grid_rays(n);
    for (k, r) in rays.iter_mut().enumerate() {
        r.ray_type = (k / 24 % 2) as u32;
    }
    let mut hits = 0;
    // f32 rays, and f64 rays (f64 packets and the single-ray f64 kernel on the direct path).
    for rays_f64 in [false, true] {
        ctx.config.precision.rays = if rays_f64 {
            RayPrecision::F64
        } else {
            RayPrecision::F32
        };
        for packets in [true, false] {
            ctx.config.packets = packets;
            for any in [false, true] {
                let direct = ctx.query_batch(gg, &rays, any).unwrap();
                let walked = ctx.query_batch(group, &rays, any).unwrap();
                assert_eq!(
                    direct, walked,
                    "f64 {rays_f64}, packets {packets}, any {any}"
                );
                for (k, r) in rays.iter().enumerate().step_by(7) {
                    assert_eq!(ctx.query(gg, r, any).unwrap(), direct[k], "ray {k}");
                }
                hits += direct.iter().filter(|h| h.is_some()).count();
            }
        }
    }
    assert!(hits > 4000, "{hits} hits");
}
