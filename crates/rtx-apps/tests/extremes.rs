//! Stability at the extremes, in every precision mode: closed meshes moved far from the
//! origin and scaled far from unit size, rays aimed exactly at their shared edges and
//! vertices (no leak and no double hit in the default mode), answers against an f64
//! reference, the self-intersection of spawned rays, and hostile input (grazing and
//! parallel rays, degenerate triangles, NaN and infinity in rays and vertices) that must
//! give a defined answer on every kernel. `RTX_EXTREMES=full` runs the larger sizes.

use rtx_apps::accuracy::{self, EdgeCounts, Spawn};
use rtx_host::{
    BuildQuality, Context, Kernel, NodeHandle, Precision, Ray, RayPrecision, TriangleMesh,
    TriangleTest,
};
use rtx_ir::ScalarType;

const WATERTIGHT: Precision = Precision {
    rays: RayPrecision::F32,
    triangles: TriangleTest::Watertight,
};
const F64: Precision = Precision {
    rays: RayPrecision::F64,
    triangles: TriangleTest::Watertight,
};
const FAST: Precision = Precision {
    rays: RayPrecision::F32,
    triangles: TriangleTest::Fast,
};

fn full() -> bool {
    std::env::var("RTX_EXTREMES").is_ok_and(|v| v == "full")
}

fn scene(mesh: TriangleMesh) -> (Context, NodeHandle) {
    let mut ctx =
        Context::new(rtx_reader::parse_and_verify("").expect("the empty module verifies"));
    let g = ctx.create_triangles("mesh", mesh).unwrap();
    let i = ctx.create_instance("mesh", g, vec![]).unwrap();
    let acc = ctx.create_acceleration(BuildQuality::Sah);
    let root = ctx.create_geometry_group("mesh", vec![i], acc).unwrap();
    ctx.build().unwrap();
    (ctx, root)
}

fn edge_counts(mesh: &TriangleMesh, mode: Precision, kernel: Option<Kernel>) -> EdgeCounts {
    let rays = accuracy::edge_rays(mesh, if full() { 20_000 } else { 3_000 }, 3.0, 7);
    let (mut ctx, root) = scene(mesh.clone());
    ctx.config.precision = mode;
    ctx.set_kernel(kernel).unwrap();
    let c = accuracy::count_edge_hits(&ctx, root, &rays).unwrap();
    assert!(c.rays > rays.len() / 2);
    c
}

/// The targets of the issue: in the default mode, 0 leaks and 0 double hits on edge and
/// vertex rays into closed meshes at every translation up to 10^6 and every scale from
/// 10^-4 to 10^4; and the same in f64. (The meshes' vertices are distinct in f32 at each
/// placement: the sphere's radius grows with the offset, as a scene placed there would be
/// modelled.)
#[test]
fn closed_meshes_neither_leak_nor_double_hit_at_any_placement() {
    let shapes: [(&str, TriangleMesh); 2] = [
        ("icosphere", accuracy::icosphere(4, 1.0, [0.0; 3])),
        ("cube", accuracy::cube(6, 1.0, [0.0; 3])),
    ];
    let mut fast = EdgeCounts::default();
    for (name, base) in &shapes {
        for (scale, offset) in [
            (1.0, 0.0),
            (1.0, 1e3),
            (10.0, 1e5),
            (100.0, 1e6),
            (1e-4, 0.0),
            (1e4, 0.0),
            (1e-4, 1e-2),
            (1e4, 1e6),
        ] {
            let m = accuracy::moved(base, scale, [offset, -offset * 0.5, offset * 0.25]);
            for mode in [WATERTIGHT, F64] {
                let c = edge_counts(&m, mode, None);
                assert_eq!(
                    (c.leaks, c.doubles),
                    (0, 0),
                    "{name} scaled {scale} at {offset}, {}: {c:?}",
                    mode.label()
                );
            }
            let c = edge_counts(&m, FAST, None);
            eprintln!("{name} scaled {scale} at {offset}, fast: {c:?}");
            fast.leaks += c.leaks;
            fast.doubles += c.doubles;
        }
    }
    // The counts can find what they count: Möller-Trumbore leaks or hits twice somewhere.
    assert!(fast.leaks + fast.doubles > 0, "{fast:?}");
}

/// Every kernel this CPU has gives the default mode's counts (the ownership rule is in the
/// scalar corrections every kernel hands such rays to).
#[test]
fn every_kernel_is_watertight_on_edge_rays() {
    let m = accuracy::moved(
        &accuracy::icosphere(3, 1.0, [0.0; 3]),
        10.0,
        [1e5, 0.0, 0.0],
    );
    for k in Kernel::available() {
        let c = edge_counts(&m, WATERTIGHT, Some(k));
        assert_eq!((c.leaks, c.doubles), (0, 0), "{k:?}: {c:?}");
    }
}

/// Primary rays at a sphere placed from the origin to 10^8 and scaled from 10^-6 to 10^6:
/// the f32 answers against the f64 mode's (the same rays, widened), and rays spawned from
/// the hits with `offset_ray` never hit the triangle they left.
#[test]
fn far_and_scaled_scenes_agree_with_the_f64_reference() {
    let base = accuracy::icosphere(3, 1.0, [0.0; 3]);
    for (scale, offset) in [
        (1.0, 0.0),
        (1.0, 1e3),
        (1.0, 1e4),
        (100.0, 1e6),
        (1.0, 1e6),
        (1.0, 1e8),
        (1e-6, 0.0),
        (1e6, 0.0),
        (1e6, 1e8),
    ] {
        let centre = [offset, offset, -offset];
        let m = accuracy::moved(&base, scale, centre);
        let (mut ctx, root) = scene(m.clone());
        let eye = [centre[0], centre[1] + 0.5 * scale, centre[2] + 4.0 * scale];
        let rays: Vec<Ray> = (0..400)
            .map(|i| {
                let (x, y) = ((i % 20) as f64 / 19.0 - 0.5, (i / 20) as f64 / 19.0 - 0.5);
                let o = eye.map(|v| v as f32);
                let d = [x * 0.7, y * 0.7 - 0.12, -1.0].map(|v| v as f32);
                Ray {
                    origin: o.map(|v| v as f64),
                    direction: d.map(|v| v as f64),
                    tmin: 0.0,
                    tmax: f64::INFINITY,
                    ray_type: 0,
                    precision: ScalarType::F32,
                }
            })
            .collect();
        ctx.config.precision = F64;
        let reference = ctx.query_batch(root, &rays, false).unwrap();
        ctx.config.precision = WATERTIGHT;
        let got = ctx.query_batch(root, &rays, false).unwrap();
        let a = accuracy::agreement(&got, &reference);
        let hits = reference.iter().flatten().count();
        let (spawned, acne) =
            accuracy::acne(&ctx, root, &m, &rays, &got, Spawn::Offset, 3).unwrap();
        eprintln!("scale {scale:e} at {offset:e}: {hits} hits, {a:?}, offset_ray acne {acne} of {spawned}");
        // Where f32 resolves the sphere (a thousand ulps across at least), answers agree
        // with f64 but for rays within rounding of a silhouette. Elsewhere (a unit sphere
        // 10^8 away is one f32 point) the answers need only be defined, as they were.
        let ulps = scale / (offset.abs().max(scale) * f32::EPSILON as f64);
        if ulps > 1e3 {
            assert!(
                hits > 100,
                "scale {scale} at {offset}: the sphere is in view"
            );
            assert!(a.disagree <= 2, "scale {scale} at {offset}: {a:?}");
            assert!(a.max_rel_t < 1e-4, "scale {scale} at {offset}: {a:?}");
            assert_eq!(acne, 0, "scale {scale} at {offset}: offset_ray self-hits");
        }
    }
}

/// A real closed-ish mesh (the Stanford bunny of `../shared/scenes`): its manifold edges and
/// vertices, in the default and the f64 mode.
#[test]
fn a_real_mesh_neither_leaks_nor_double_hits_when_present() {
    let Some(dir) = rtx_scene_dir("bunny") else {
        return;
    };
    let path = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "obj" || x == "ply"))
        .unwrap();
    let mesh = rtx_scene::mesh::load(&path).unwrap();
    for mode in [WATERTIGHT, F64] {
        let c = edge_counts(&mesh, mode, None);
        eprintln!("bunny, {}: {c:?}", mode.label());
        assert_eq!((c.leaks, c.doubles), (0, 0), "{}: {c:?}", mode.label());
    }
}

fn rtx_scene_dir(name: &str) -> Option<std::path::PathBuf> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/scenes")
        .join(name);
    if p.is_dir() {
        return Some(p);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "{} is absent, and CI must have it",
        p.display()
    );
    eprintln!("skipping: {} is absent", p.display());
    None
}

/// Hostile input on every kernel, in every mode, with packets on and off: degenerate,
/// zero-area, huge and tiny triangles among ordinary ones (non-finite vertices are refused
/// with an error), and rays with
/// NaN, infinities, zero directions and components, grazing and parallel paths, and empty,
/// inverted, huge and tiny intervals. Every answer is defined: a miss, or a hit on an
/// ordinary triangle within the ray's interval.
#[test]
fn hostile_rays_and_triangles_get_defined_answers_everywhere() {
    let mut mesh = accuracy::icosphere(2, 1.0, [0.0; 3]);
    let ordinary = mesh.indices.len() as u32;
    let nan = f32::NAN;
    let inf = f32::INFINITY;
    // Non-finite vertices are refused when the mesh is made, naming the vertex.
    for bad in [nan, inf, -inf] {
        let mut m = mesh.clone();
        m.vertices[3][1] = bad;
        let mut ctx = Context::new(rtx_reader::parse_and_verify("").unwrap());
        let e = ctx
            .create_triangles("bad", m)
            .expect_err("refused")
            .to_string();
        assert!(e.contains("vertex 3") && e.contains("not finite"), "{e}");
    }
    // Three that no test can hit (degenerate), then huge, tiny and large ordinary ones.
    let extra: [[[f32; 3]; 3]; 6] = [
        [[2.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 1.0, 0.0]], // two equal vertices
        [[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [4.0, 0.0, 0.0]], // collinear
        [[5.0, 5.0, 5.0], [5.0, 5.0, 5.0], [5.0, 5.0, 5.0]], // a point
        [[1e38, 0.0, 0.0], [-1e38, 1e38, 0.0], [0.0, -1e38, 1e38]],
        [[0.0, 0.0, 1e-38], [1e-44, 0.0, 1e-38], [0.0, 1e-44, 1e-38]],
        [[-3.0, -3.0, -2.0], [3.0, -3.0, -2.0], [0.0, 3.0, -2.0]],
    ];
    for t in extra {
        let base = mesh.vertices.len() as u32;
        mesh.vertices.extend(t);
        mesh.indices.push([base, base + 1, base + 2]);
    }
    let r = |o: [f32; 3], d: [f32; 3], tmin: f32, tmax: f32| Ray {
        origin: o.map(|x| x as f64),
        direction: d.map(|x| x as f64),
        tmin: tmin as f64,
        tmax: tmax as f64,
        ray_type: 0,
        precision: ScalarType::F32,
    };
    let mut rays = vec![
        r([nan, 0.0, 5.0], [0.0, 0.0, -1.0], 0.0, inf),
        r([0.0, 0.0, 5.0], [nan, 0.0, -1.0], 0.0, inf),
        r([0.0, 0.0, 5.0], [0.0, 0.0, -1.0], nan, inf),
        r([0.0, 0.0, 5.0], [0.0, 0.0, -1.0], 0.0, nan),
        r([inf, 0.0, 5.0], [0.0, 0.0, -1.0], 0.0, inf),
        r([0.0, 0.0, 5.0], [inf, 0.0, -1.0], 0.0, inf),
        r([0.0, 0.0, 5.0], [0.0, 0.0, 0.0], 0.0, inf),
        r([0.0, 0.0, 5.0], [0.0, -0.0, -1.0], 0.0, inf),
        r([0.0, 0.0, 5.0], [0.0, 0.0, -1.0], 10.0, 1.0),
        r([0.0, 0.0, 5.0], [0.0, 0.0, -1.0], 4.0, 4.0),
        r([0.0, 0.0, 5.0], [0.0, 0.0, -1.0], -inf, inf),
        r([0.0, 0.0, 5.0], [0.0, 0.0, -1.0], 0.0, 1e-30),
        r([0.0, 0.0, 5.0], [0.0, 0.0, -1e-30], 0.0, inf),
        r([0.0, 0.0, 5.0], [0.0, 0.0, -1e30], 0.0, inf),
        r([0.0, 0.0, 5.0], [1e-45, 1e-45, -1.0], 0.0, inf),
        r([-5.0, 0.0, -2.0], [1.0, 0.0, 0.0], 0.0, inf), // in the big triangle's plane
        r([-5.0, -3.0, -2.0], [1.0, 0.0, 0.0], 0.0, inf), // along its edge
        r([0.0, 1.0, 0.0], [1.0, 0.0, 0.0], 0.0, inf),   // grazing the sphere's top
        r([1e38, 1e38, 1e38], [-1.0, -1.0, -1.0], 0.0, inf),
        r([2.5, 0.0, 1.0], [0.0, 0.0, -1.0], 0.0, inf), // through the collinear triangle
    ];
    let mut rng = accuracy::uniform(11);
    for _ in 0..200 {
        let o = [0, 1, 2].map(|_| (rng() * 8.0 - 4.0) as f32);
        let d = [0, 1, 2].map(|_| (rng() * 2.0 - 1.0) as f32);
        rays.push(r(o, d, 0.0, inf));
    }
    let (mut ctx, root) = scene(mesh);
    for mode in [WATERTIGHT, F64, FAST] {
        for k in Kernel::available() {
            for packets in [true, false] {
                ctx.config.precision = mode;
                ctx.config.packets = packets;
                ctx.set_kernel(Some(k)).unwrap();
                for any in [false, true] {
                    let got = ctx.query_batch(root, &rays, any).unwrap();
                    for (ray, h) in rays.iter().zip(&got) {
                        let Some(h) = h else { continue };
                        let at = format!(
                            "{} {k:?} packets={packets} any={any} {ray:?}: {h:?}",
                            mode.label()
                        );
                        assert!(ray.can_hit(), "{at}: a NaN ray hit");
                        assert!(h.primitive < ordinary + 6, "{at}");
                        assert!(
                            !(ordinary..ordinary + 3).contains(&h.primitive),
                            "{at}: a degenerate triangle was hit"
                        );
                        assert!(h.t >= ray.tmin && h.t <= ray.tmax && !h.t.is_nan(), "{at}");
                    }
                }
            }
        }
    }
}

/// Rays from the world origin to a scene 10^6 away (the pads are relative to the scene's
/// own extent, so these rays see the most rounding per pad): the closest hits are brute
/// force's, bit for bit, on every kernel.
#[test]
fn rays_from_the_origin_to_a_far_scene_hit_what_brute_force_hits() {
    use rtx_host::triangle::intersect_f32;
    for (radius, at) in [(100.0, 1e6), (10.0, 1e5), (1e4, 1e7)] {
        let m = accuracy::icosphere(4, radius, [at, at * 0.5, -at]);
        let (mut ctx, root) = scene(m.clone());
        let mut rays = Vec::new();
        let mut rng = accuracy::uniform(5);
        for _ in 0..3000 {
            let target = [0, 1, 2].map(|k| {
                let c = [at, at * 0.5, -at][k];
                (c + (rng() * 2.0 - 1.0) * radius * 1.2) as f32
            });
            rays.push(Ray {
                origin: [0.0; 3],
                direction: target.map(|x| x as f64),
                tmin: 0.0,
                tmax: f64::INFINITY,
                ray_type: 0,
                precision: ScalarType::F32,
            });
        }
        let brute: Vec<Option<(u32, u32)>> = rays
            .iter()
            .map(|r| {
                let d = r.direction.map(|x| x as f32);
                let mut best: Option<(f32, u32)> = None;
                for (p, t) in m.indices.iter().enumerate() {
                    let tri = t.map(|i| m.vertices[i as usize]);
                    let tmax = best.map_or(f32::INFINITY, |b| b.0);
                    if let Some(h) = intersect_f32([0.0; 3], d, tri, 0.0, tmax) {
                        if best.is_none_or(|b| (h.t as f32) < b.0) {
                            best = Some((h.t as f32, p as u32));
                        }
                    }
                }
                best.map(|(t, p)| (t.to_bits(), p))
            })
            .collect();
        let hits = brute.iter().flatten().count();
        assert!(hits > 500, "{hits}");
        for k in Kernel::available() {
            for packets in [true, false] {
                ctx.set_kernel(Some(k)).unwrap();
                ctx.config.packets = packets;
                let got = ctx.query_batch(root, &rays, false).unwrap();
                let missed = got
                    .iter()
                    .zip(&brute)
                    .filter(|(g, b)| g.map(|g| ((g.t as f32).to_bits(), g.primitive)) != **b)
                    .count();
                assert_eq!(
                    missed, 0,
                    "radius {radius} at {at}, {k:?} packets={packets}"
                );
            }
        }
    }
}
