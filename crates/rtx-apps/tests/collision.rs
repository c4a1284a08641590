//! The collision and line of sight application (`rtx_apps::collision`) against a brute
//! force that shares no code with the engine: every ray tested against every triangle in
//! f64 (Möller and Trumbore), and the JIT against the interpreter, bit for bit.

use rtx_apps::collision::{Params, Step, World};
use rtx_host::TriangleMesh;
use rtx_interp::Launch;

/// A room (a closed box) with pillars and a floating slab in it, so that some objects see
/// each other and some do not.
fn room() -> TriangleMesh {
    let mut vertices = Vec::new();
    let mut indices = Vec::new();
    let mut cuboid = |lo: [f32; 3], hi: [f32; 3]| {
        let base = vertices.len() as u32;
        for k in 0..8 {
            vertices.push([
                if k & 1 == 0 { lo[0] } else { hi[0] },
                if k & 2 == 0 { lo[1] } else { hi[1] },
                if k & 4 == 0 { lo[2] } else { hi[2] },
            ]);
        }
        for q in [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ] {
            indices.push([base + q[0], base + q[1], base + q[2]]);
            indices.push([base + q[0], base + q[2], base + q[3]]);
        }
    };
    cuboid([0.0, 0.0, 0.0], [10.0, 4.0, 10.0]);
    for (x, z) in [(2.5, 2.5), (7.0, 3.0), (3.0, 7.5), (6.5, 6.5)] {
        cuboid([x - 0.6, 0.0, z - 0.6], [x + 0.6, 4.0, z + 0.6]);
    }
    cuboid([4.0, 1.8, 1.0], [6.0, 2.2, 9.0]);
    TriangleMesh {
        vertices,
        indices,
        ..TriangleMesh::default()
    }
}

/// The nearest hit of a ray in (tmin, tmax) over all triangles, in f64, and whether the
/// answer is too close to call in f32 (a triangle met within `margin` of an edge, or of
/// either end of the interval).
fn brute(mesh: &TriangleMesh, ray: ([f32; 3], [f32; 3], f32, f32)) -> (Option<f64>, bool) {
    let (o, d, tmin, tmax) = ray;
    let o = o.map(f64::from);
    let d = d.map(f64::from);
    let (tmin, tmax) = (tmin as f64, tmax as f64);
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let margin = 1e-5;
    let mut best: Option<f64> = None;
    let mut close = false;
    for tri in &mesh.indices {
        let [p0, p1, p2] = tri.map(|i| mesh.vertices[i as usize].map(f64::from));
        let (e1, e2) = (sub(p1, p0), sub(p2, p0));
        let pv = cross(d, e2);
        let det = dot(e1, pv);
        if det.abs() < 1e-12 {
            continue;
        }
        let s = sub(o, p0);
        let u = dot(s, pv) / det;
        let qv = cross(s, e1);
        let v = dot(d, qv) / det;
        let t = dot(e2, qv) / det;
        let w = 1.0 - u - v;
        let inside = u >= 0.0 && v >= 0.0 && w >= 0.0;
        let near_edge = u.abs() < margin || v.abs() < margin || w.abs() < margin;
        let span = tmax.max(1.0);
        let near_end = (t - tmin).abs() < margin * span || (t - tmax).abs() < margin * span;
        if (inside || near_edge) && t > tmin - margin * span && t < tmax + margin * span {
            if near_edge || near_end {
                close = true;
            }
            if inside && t > tmin && t < tmax && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
    }
    (best, close)
}

fn interp(
    ctx: &mut rtx_host::Context,
    entry: usize,
    dims: &[u32],
) -> Result<(), rtx_host::HostError> {
    ctx.launch(entry, dims).map(|_| ())
}

fn jit(ctx: &mut rtx_host::Context, entry: usize, dims: &[u32]) -> Result<(), rtx_host::HostError> {
    rtx_jit::launch(ctx, entry, dims)
        .map(|_| ())
        .map_err(|e| rtx_host::HostError::new(format!("{e:?}")))
}

/// Checks one step's answers against the brute force; returns (rays checked, rays too
/// close to call).
fn check(world: &World, mesh: &TriangleMesh, step: &Step) -> (usize, usize) {
    let (n, p) = (world.params.objects as usize, world.params.probes as usize);
    let (mut checked, mut close) = (0, 0);
    for o in 0..n {
        for k in 0..p {
            let (want, ambiguous) = brute(mesh, world.probe_ray(o, k));
            let got = step.probe_t[o * p + k];
            if ambiguous {
                close += 1;
                continue;
            }
            checked += 1;
            match want {
                None => assert!(
                    got.is_infinite(),
                    "object {o} probe {k}: hit at {got}, none in f64"
                ),
                Some(t) => assert!(
                    (got as f64 - t).abs() <= 1e-5 * t.max(1.0),
                    "object {o} probe {k}: {got} against {t} in f64"
                ),
            }
        }
    }
    for i in 0..n {
        for j in i + 1..n {
            let (want, ambiguous) = brute(mesh, world.sight_ray(i, j));
            if ambiguous {
                close += 1;
                continue;
            }
            checked += 1;
            assert_eq!(
                step.visible[i * n + j],
                want.is_none(),
                "objects {i} and {j}: visibility differs from f64"
            );
            assert_eq!(step.visible[i * n + j], step.visible[j * n + i]);
        }
    }
    (checked, close)
}

fn worlds(objects: u32) -> (World, World) {
    let params = Params {
        objects,
        probes: 64,
        radius: 0.03,
        reach: 0.1,
        speed: 0.01,
        seed: 7,
    };
    (
        World::new(room(), params).unwrap(),
        World::new(room(), params).unwrap(),
    )
}

/// Three steps of 33 objects (an odd count: every pair in one column set) and of 32 (an
/// even count, whose last column's pairs come twice): probes, collisions and visibility
/// agree with the f64 brute force, and the JIT's run is the interpreter's bit for bit,
/// motion included.
#[test]
fn collisions_and_line_of_sight_match_a_brute_force() {
    for objects in [33, 32] {
        let (mut on_jit, mut on_interp) = worlds(objects);
        let (mut checked, mut close, mut collisions, mut hidden) = (0, 0, 0, 0u64);
        for s in 0..3 {
            let start = on_jit.positions.clone();
            let a = on_jit.step(&mut jit).unwrap();
            let b = on_interp.step(&mut interp).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&a.probe_t),
                bits(&b.probe_t),
                "{objects} objects, step {s}"
            );
            assert_eq!(a.visible, b.visible, "{objects} objects, step {s}");
            assert_eq!(a.collisions, b.collisions, "{objects} objects, step {s}");
            // The answers are for the positions before the step moved them.
            let moved = std::mem::replace(&mut on_jit.positions, start);
            let (c, k) = check(&on_jit, &room(), &a);
            on_jit.positions = moved;
            checked += c;
            close += k;
            collisions += a.collisions.len();
            let pairs = objects as u64 * (objects as u64 - 1) / 2;
            hidden += pairs - a.visible_pairs(objects);
        }
        assert_eq!(on_jit.positions, on_interp.positions);
        assert_eq!(on_jit.velocities, on_interp.velocities);
        // The scene is not trivial: some objects collide, some pairs are hidden, some seen.
        assert!(
            collisions > 0,
            "{objects} objects: no collision in three steps"
        );
        assert!(hidden > 0, "{objects} objects: every pair sees each other");
        eprintln!(
            "{objects} objects: {checked} rays checked against f64, {close} too close to call, \
             {collisions} collisions, {hidden} hidden pairs"
        );
        assert!(
            close * 100 < checked,
            "{close} of {checked} rays too close to call"
        );
    }
}

/// Bad sizes are refused with a message, not a panic.
#[test]
fn a_world_refuses_too_few_objects_and_too_many_rays() {
    let p = |objects, probes| Params {
        objects,
        probes,
        ..Params::default()
    };
    let e = World::new(room(), p(1, 8)).err().unwrap();
    assert!(e.message.contains("at least 2 objects"), "{}", e.message);
    let e = World::new(room(), p(100_000, 100_000)).err().unwrap();
    assert!(
        e.message.contains("more rays than one launch holds"),
        "{}",
        e.message
    );
    let empty = TriangleMesh::default();
    let e = World::new(empty, p(4, 4)).err().unwrap();
    assert!(e.message.contains("bounding box"), "{}", e.message);
}
