//! The `traversal` target: a small triangle soup and sixteen rays from bytes, with values
//! drawn from ordinary ranges and from the extremes (NaN, infinities, zeros, denormals,
//! huge and tiny magnitudes). With extreme values, every kernel in packets and single rays
//! must answer (no panic, no hang). With ordinary ones, every kernel the CPU has, in packets
//! and single rays, must give every ray brute force's answer (the same distance and
//! triangle, ties to the lowest index), and any hit queries must find a hit exactly when
//! there is one. The same soup twice under a Group, once as it is and once moved by a
//! Transform, must answer every ray through the graph's packets as the walk does (a query
//! with hooks that accept every candidate): the same closest hit, ties between the two
//! instances included, and an any hit exactly when there is one.
//!
//! Why not the same answer at the extremes too: the watertight test's distance loses its
//! precision on triangles some 1e14 across, and can fall outside the triangle's own box (a
//! hit at t = -0 on a triangle whose box the ray enters at t = 1.17), so the answer then
//! depends on whether that box is culled, that is on traversal order.

use arbitrary::{Result, Unstructured};
use rtx_host::{
    AnyHit, BuildQuality, Context, Flow, Kernel, Matrix, NodeHandle, ProgrammableCandidate,
    QueryHit, QueryHooks, Ray, Reported, SelectorCandidate, Transform, TriangleMesh, VisitChild,
};
use rtx_ir::ScalarType;

/// Accepts every triangle candidate: a query with these hooks takes the general walk.
struct AcceptAll;

impl QueryHooks for AcceptAll {
    fn triangle(&mut self, _: &QueryHit, _: &Ray, _: Option<&Transform>, _: f64) -> AnyHit {
        AnyHit::Accept
    }
    fn programmable(
        &mut self,
        _: &ProgrammableCandidate,
        _: f64,
    ) -> std::result::Result<Reported, String> {
        Err("no programmable geometry here".into())
    }
    fn selector(
        &mut self,
        _: &SelectorCandidate,
        _: &mut VisitChild<'_>,
    ) -> std::result::Result<Flow, String> {
        Err("no selector here".into())
    }
}

/// A float from the input: ordinary, or (when `ordinary` is false) sometimes extreme.
fn float(u: &mut Unstructured, ordinary: &mut bool) -> Result<f32> {
    const EXTREME: [f32; 10] = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.0,
        -0.0,
        1e-40,
        -1e-40,
        3e38,
        -3e38,
        1e-30,
    ];
    Ok(match u.int_in_range(0u8..=15)? {
        0 if !*ordinary => EXTREME[u.choose_index(EXTREME.len())?],
        1 if !*ordinary => f32::from_bits(u.arbitrary()?),
        // A grid value: shared edges, vertices and planes.
        2..=5 => u.int_in_range(-8i8..=8)? as f32 * 0.5,
        _ => (u.int_in_range(-4000i16..=4000)? as f32) * 0.0025,
    })
}

pub fn traversal(data: &[u8]) -> std::result::Result<(), String> {
    let mut u = Unstructured::new(data);
    let Ok((mesh, rays, ordinary, shift)) = input(&mut u) else {
        return Ok(());
    };
    let module = rtx_reader::parse_and_verify("").map_err(|e| format!("{e:?}"))?;
    let mut ctx = Context::new(module);
    let built = (|| {
        let g = ctx.create_triangles("soup", mesh.clone())?;
        let i = ctx.create_instance("soup", g, vec![])?;
        let a = ctx.create_acceleration(BuildQuality::Sah);
        let gg = ctx.create_geometry_group("soup", vec![i], a)?;
        let top = instanced(&mut ctx, g, shift)?;
        ctx.build()?;
        Ok::<_, rtx_host::HostError>((gg, top))
    })();
    // A mesh the host refuses (a non-finite vertex, say) is a clear error, not a finding.
    let Ok((gg, top)) = built else { return Ok(()) };
    let brute: Vec<Option<(u64, u32)>> = rays
        .iter()
        .map(|r| rtx_host::triangle::brute_force_closest(&mesh, r).map(|(t, p)| (t.to_bits(), p)))
        .collect();
    for kernel in Kernel::available() {
        for packets in [true, false] {
            ctx.set_kernel(Some(kernel)).map_err(|e| e.to_string())?;
            ctx.config.packets = packets;
            let closest = ctx
                .query_batch(gg, &rays, false)
                .map_err(|e| e.to_string())?;
            let any = ctx
                .query_batch(gg, &rays, true)
                .map_err(|e| e.to_string())?;
            let graph = [false, true].map(|any| ctx.query_batch(top, &rays, any));
            if !ordinary {
                continue;
            }
            for (any, got) in [false, true].into_iter().zip(graph) {
                let got = got.map_err(|e| e.to_string())?;
                let walked: Vec<Option<QueryHit>> = ctx.with_queries(|q, _, _| {
                    rays.iter()
                        .map(|r| q(top, r, any, Some(&mut AcceptAll)).map_err(|e| e.to_string()))
                        .collect::<std::result::Result<_, String>>()
                })?;
                // An any-hit query answers the first hit its traversal order meets, which
                // differs between packets and single rays: only whether there is one is
                // defined.
                let differ = |k: usize| match any {
                    false => got[k] != walked[k],
                    true => got[k].is_some() != walked[k].is_some(),
                };
                if let Some(k) = (0..rays.len()).find(|&k| differ(k)) {
                    return Err(format!(
                        "{} packets={packets} any={any}: ray {k} {:?} through the instanced graph (shift {shift:?}): {:?}, the walk {:?}\n{mesh:?}",
                        kernel.name(),
                        rays[k],
                        got[k],
                        walked[k],
                    ));
                }
            }
            for (k, r) in rays.iter().enumerate() {
                let got = closest[k].map(|h| (h.t.to_bits(), h.primitive));
                if got != brute[k] || any[k].is_some() != brute[k].is_some() {
                    return Err(format!(
                        "{} packets={packets}: ray {k} {r:?}: closest {got:?}, any {:?}, brute force {:?}\n{mesh:?}",
                        kernel.name(),
                        any[k].map(|h| h.t),
                        brute[k],
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Geometry `g` twice under a Group: as it is, and moved by `shift` (a translation by grid
/// values, so that the copies may overlap exactly, and a scale).
fn instanced(
    ctx: &mut Context,
    g: rtx_host::GeometryHandle,
    shift: [f32; 4],
) -> std::result::Result<NodeHandle, rtx_host::HostError> {
    let m = ctx.create_material("accept");
    let chain = |ctx: &mut Context, name: &str, matrix: Matrix| {
        let i = ctx.create_instance(name, g, vec![m])?;
        let a = ctx.create_acceleration(BuildQuality::Sah);
        let gg = ctx.create_geometry_group(name, vec![i], a)?;
        ctx.create_transform(name, matrix, Some(gg))
    };
    let here = chain(ctx, "here", Matrix::translation([0.0; 3]))?;
    let [x, y, z, s] = shift.map(|v| v as f64);
    let moved = Matrix::new([[s, 0.0, 0.0, x], [0.0, s, 0.0, y], [0.0, 0.0, s, z]])?;
    let there = chain(ctx, "there", moved)?;
    let a = ctx.create_acceleration(BuildQuality::Sah);
    ctx.create_group("instanced", vec![here, there], a)
}

/// Up to 24 triangles and 16 rays, half of them from one origin through a small patch (so
/// that packets form), and the second copy's shift. `ordinary`: no extreme value could be
/// drawn.
fn input(u: &mut Unstructured) -> Result<(TriangleMesh, Vec<Ray>, bool, [f32; 4])> {
    // A quarter of the inputs may draw extreme values.
    let mut ordinary = u.int_in_range(0u8..=3)? != 0;
    let n = u.int_in_range(1usize..=24)?;
    let mut vertices = Vec::with_capacity(3 * n);
    for _ in 0..3 * n {
        vertices.push([
            float(u, &mut ordinary)?,
            float(u, &mut ordinary)?,
            float(u, &mut ordinary)?,
        ]);
    }
    let mut indices: Vec<[u32; 3]> = (0..n as u32)
        .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
        .collect();
    // Half the inputs add a 4x4 grid of unit squares at a grid height and aim the coherent
    // rays at its vertices and edges: triangles that share them, hit at equal distances.
    let grid = u.arbitrary::<bool>()?;
    let gz = u.int_in_range(-4i8..=4)? as f32 * 0.5;
    if grid {
        let base = vertices.len() as u32;
        for j in 0..5 {
            for i in 0..5 {
                vertices.push([i as f32 - 2.0, j as f32 - 2.0, gz]);
            }
        }
        for j in 0..4 {
            for i in 0..4 {
                let v = |di: u32, dj: u32| base + (j + dj) * 5 + i + di;
                indices.push([v(0, 0), v(1, 0), v(1, 1)]);
                indices.push([v(0, 0), v(1, 1), v(0, 1)]);
            }
        }
    }
    let mut f = |u: &mut Unstructured| float(u, &mut ordinary);
    let eye = [f(u)?, f(u)?, f(u)? - 3.0];
    let (aim, step) = if grid {
        let g = |u: &mut Unstructured| {
            Ok::<f32, arbitrary::Error>(u.int_in_range(-4i8..=4)? as f32 * 0.5)
        };
        ([g(u)?, g(u)?, gz], u.int_in_range(0u8..=2)? as f32 * 0.5)
    } else {
        ([f(u)?, f(u)?, f(u)?], f(u)? * 0.01)
    };
    let mut rays = Vec::with_capacity(16);
    for k in 0..16 {
        let (org, dir) = if k < 8 {
            let to = [
                aim[0] + step * (k % 4) as f32,
                aim[1] + step * (k / 4) as f32,
                aim[2],
            ];
            (eye, [0, 1, 2].map(|a| to[a] - eye[a]))
        } else {
            ([f(u)?, f(u)?, f(u)?], [f(u)?, f(u)?, f(u)?])
        };
        let tmax = if u.arbitrary::<bool>()? {
            f32::INFINITY
        } else {
            f(u)?.abs() * 4.0
        };
        rays.push(Ray {
            origin: org.map(|x| x as f64),
            direction: dir.map(|x| x as f64),
            tmin: 0.0,
            tmax: tmax as f64,
            ray_type: 0,
            precision: ScalarType::F32,
        });
    }
    // Half the time the copies coincide (exact ties between the instances).
    let grid =
        |u: &mut Unstructured| Ok::<f32, arbitrary::Error>(u.int_in_range(-4i8..=4)? as f32 * 0.5);
    let shift = if u.arbitrary::<bool>()? {
        [0.0, 0.0, 0.0, 1.0]
    } else {
        [
            grid(u)?,
            grid(u)?,
            grid(u)?,
            [0.5, 1.0, 2.0][u.choose_index(3)?],
        ]
    };
    Ok((
        TriangleMesh {
            vertices,
            indices,
            ..Default::default()
        },
        rays,
        ordinary,
        shift,
    ))
}
