//! An oracle that shares no code with what it checks: the closest hit of each ray computed
//! here by the Möller-Trumbore test in f64 over every triangle, with a margin, against the
//! engine's traversal and watertight triangle test (f32 and f64 rays, every build quality).
//! Where the f64 answer is certain (every barycentric and `t` clear of zero by the margin,
//! no other candidate within the margin of the closest) the engine must agree: the same
//! hit or miss and `t` within rounding. Rays aimed exactly at shared edges and vertices of
//! a closed mesh have no certain answer triangle by triangle, but must hit something
//! (watertightness).

use rtx_host::*;
use rtx_ir::ScalarType;

/// Relative margin of the f64 oracle: far above its own rounding, far below the scenes' sizes.
const MARGIN: f64 = 1e-7;

enum Answer {
    /// t, the triangle, and the barycentric weights of its vertices 1 and 2.
    Hit(f64, u32, f64, f64),
    Miss,
    Unsure,
}

fn oracle(mesh: &TriangleMesh, o: [f64; 3], d: [f64; 3]) -> Answer {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (mut best, mut unsure_before) = (f64::INFINITY, f64::INFINITY);
    let mut best_hit = (0u32, 0.0, 0.0);
    for (k, tri) in mesh.indices.iter().enumerate() {
        let p = tri.map(|i| mesh.vertices[i as usize].map(|x| x as f64));
        let (e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]));
        let pv = cross(d, e2);
        let det = dot(e1, pv);
        let scale = (dot(e1, e1) * dot(e2, e2)).sqrt() * dot(d, d).sqrt();
        if det.abs() <= MARGIN * scale {
            // Parallel or nearly: the f32 test may go either way only on the plane itself.
            if det != 0.0 {
                unsure_before = 0.0;
            }
            continue;
        }
        let inv = 1.0 / det;
        let s = sub(o, p[0]);
        let u = dot(s, pv) * inv;
        let q = cross(s, e1);
        let v = dot(d, q) * inv;
        let t = dot(e2, q) * inv;
        let w = 1.0 - u - v;
        let inside = u > MARGIN && v > MARGIN && w > MARGIN;
        let outside = u < -MARGIN || v < -MARGIN || w < -MARGIN;
        let t_scale = MARGIN * (1.0 + t.abs());
        if outside || t < -t_scale {
            continue;
        }
        if inside && t > t_scale {
            if t < best {
                best = t;
                best_hit = (k as u32, u, v);
            }
        } else {
            unsure_before = unsure_before.min(t.max(0.0));
        }
    }
    if unsure_before.is_finite() && unsure_before <= best * (1.0 + 1e-5) + MARGIN {
        Answer::Unsure
    } else if best.is_finite() {
        Answer::Hit(best, best_hit.0, best_hit.1, best_hit.2)
    } else {
        Answer::Miss
    }
}

struct Rng(u64);
impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// A closed octahedron-like sphere (every edge shared by two triangles), a grid with shared
/// edges, and random triangles of every size and orientation.
fn scene() -> (TriangleMesh, Vec<[f64; 3]>) {
    let mut m = TriangleMesh::default();
    let mut rng = Rng(0x0dd_ba11);
    // A subdivided sphere from latitude/longitude bands: closed, shared edges and vertices.
    let (bands, segs) = (12u32, 24u32);
    let base = m.vertices.len() as u32;
    for i in 0..=bands {
        let th = std::f64::consts::PI * i as f64 / bands as f64;
        for j in 0..segs {
            let ph = 2.0 * std::f64::consts::PI * j as f64 / segs as f64;
            m.vertices.push([
                (2.0 + 1.5 * th.sin() * ph.cos()) as f32,
                (1.5 * th.cos()) as f32,
                (1.5 * th.sin() * ph.sin()) as f32,
            ]);
        }
    }
    let at = |i: u32, j: u32| base + i * segs + (j % segs);
    for i in 0..bands {
        for j in 0..segs {
            let (a, b, c, d) = (at(i, j), at(i, j + 1), at(i + 1, j), at(i + 1, j + 1));
            if i > 0 {
                m.indices.push([a, b, d]);
            }
            if i + 1 < bands {
                m.indices.push([a, d, c]);
            }
        }
    }
    // Points on shared edges and vertices of the sphere's interior bands, for watertightness.
    let mut seams = Vec::new();
    for i in 2..bands - 1 {
        for j in 0..segs {
            let p = m.vertices[at(i, j) as usize].map(|x| x as f64);
            let q = m.vertices[at(i, j + 1) as usize].map(|x| x as f64);
            let r = m.vertices[at(i + 1, j + 1) as usize].map(|x| x as f64);
            seams.push(p);
            seams.push([0, 1, 2].map(|k| 0.5 * (p[k] + q[k])));
            seams.push([0, 1, 2].map(|k| 0.5 * (p[k] + r[k])));
        }
    }
    // A flat grid with shared edges.
    let g = m.vertices.len() as u32;
    for y in 0..=8 {
        for x in 0..=8 {
            m.vertices
                .push([-6.0 + x as f32 * 0.5, -3.0, -2.0 + y as f32 * 0.5]);
        }
    }
    for y in 0..8 {
        for x in 0..8 {
            let a = g + y * 9 + x;
            m.indices.push([a, a + 1, a + 10]);
            m.indices.push([a, a + 10, a + 9]);
        }
    }
    // Random triangles: long, thin, tiny, far.
    for k in 0..150 {
        let c = [
            rng.range(-8.0, 8.0),
            rng.range(-8.0, 8.0),
            rng.range(-8.0, 8.0),
        ];
        let size = [0.01, 0.3, 1.0, 3.0][k % 4];
        let b = m.vertices.len() as u32;
        for _ in 0..3 {
            m.vertices
                .push([0, 1, 2].map(|a| (c[a] + rng.range(-size, size)) as f32));
        }
        m.indices.push([b, b + 1, b + 2]);
    }
    (m, seams)
}

#[test]
fn traversal_agrees_with_an_independent_f64_oracle_and_is_watertight() {
    let (mesh, seams) = scene();
    let mut rng = Rng(0x05ee_d0f0_ac1e);
    let mut rays = Vec::new();
    for _ in 0..6000 {
        let o = [
            rng.range(-12.0, 12.0),
            rng.range(-12.0, 12.0),
            rng.range(-12.0, 12.0),
        ];
        let target = [
            rng.range(-6.0, 6.0),
            rng.range(-6.0, 6.0),
            rng.range(-6.0, 6.0),
        ];
        rays.push((o, [0, 1, 2].map(|k| target[k] - o[k])));
    }
    // Axis-aligned rays: direction components exactly zero.
    for k in 0..1200 {
        let o = [
            rng.range(-7.0, 7.0),
            rng.range(-7.0, 7.0),
            rng.range(-7.0, 7.0),
        ];
        let mut d = [0.0; 3];
        d[k % 3] = if k % 2 == 0 { 1.0 } else { -1.0 };
        let mut o = o;
        o[k % 3] = -20.0 * d[k % 3];
        rays.push((o, d));
    }
    let mut seams = seams;
    // Straight down onto the grid through its edges, vertices and diagonals (every point of
    // this lattice lies on one), where the watertight test's edge functions are exactly zero.
    for y in 0..=16 {
        for x in 0..=16 {
            let (px, pz) = (-6.0 + x as f64 * 0.25, -2.0 + y as f64 * 0.25);
            if px > -6.0 && px < -2.0 && pz > -2.0 && pz < 2.0 {
                seams.push([px, -3.0, pz]);
            }
        }
    }
    let seam_rays: Vec<_> = seams
        .iter()
        .map(|p| {
            if p[1] == -3.0 {
                // Onto the grid from above, along -y.
                return ([p[0], 8.0, p[2]], [0.0, -1.0, 0.0]);
            }
            // From outside the sphere, through the seam point.
            let o = [p[0] + (p[0] - 2.0) * 3.0, p[1] * 4.0, p[2] * 4.0];
            (o, [0, 1, 2].map(|k| p[k] - o[k]))
        })
        .collect();
    for precision in [ScalarType::F32, ScalarType::F64] {
        let mk = |&(o, d): &([f64; 3], [f64; 3])| {
            let (o, d) = if precision == ScalarType::F32 {
                // The oracle sees the ray the engine sees: its f32 rounding.
                (o.map(|x| x as f32 as f64), d.map(|x| x as f32 as f64))
            } else {
                (o, d)
            };
            Ray {
                origin: o,
                direction: d,
                tmin: 0.0,
                tmax: f64::INFINITY,
                ray_type: 0,
                precision,
            }
        };
        let rs: Vec<Ray> = rays.iter().map(mk).collect();
        let seam_rs: Vec<Ray> = seam_rays.iter().map(mk).collect();
        for q in BuildQuality::ALL {
            let mut ctx = Context::new(rtx_reader::parse_and_verify("").unwrap());
            let g = ctx.create_triangles("m", mesh.clone()).unwrap();
            let i = ctx.create_instance("m", g, vec![]).unwrap();
            let a = ctx.create_acceleration(q);
            let gg = ctx.create_geometry_group("gg", vec![i], a).unwrap();
            ctx.build().unwrap();
            let got = ctx.query_batch(gg, &rs, false).unwrap();
            let (mut hits, mut misses, mut unsure) = (0, 0, 0);
            for (r, g) in rs.iter().zip(&got) {
                match (oracle(&mesh, r.origin, r.direction), g) {
                    (Answer::Hit(t, prim, u, v), Some(h)) => {
                        assert_eq!(h.primitive, prim, "{precision:?} {}: {r:?}", q.name());
                        let (b1, b2) = (h.barycentrics[0] as f64, h.barycentrics[1] as f64);
                        assert!(
                            (b1 - u).abs() < 1e-4 && (b2 - v).abs() < 1e-4,
                            "{precision:?} {}: barycentrics ({b1}, {b2}) for ({u}, {v}): {r:?}",
                            q.name()
                        );
                        let tol = 1e-5 * t.max(1.0);
                        assert!(
                            (h.t - t).abs() <= tol,
                            "{precision:?} {}: t {} for {t}: {r:?}",
                            q.name(),
                            h.t
                        );
                        hits += 1;
                    }
                    (Answer::Miss, None) => misses += 1,
                    (Answer::Unsure, _) => unsure += 1,
                    (Answer::Hit(t, ..), None) => {
                        panic!(
                            "{precision:?} {}: missed a certain hit at {t}: {r:?}",
                            q.name()
                        )
                    }
                    (Answer::Miss, Some(h)) => {
                        panic!(
                            "{precision:?} {}: hit {h:?} where nothing is: {r:?}",
                            q.name()
                        )
                    }
                }
            }
            assert!(
                hits > 1000 && misses > 1000,
                "{hits} hits, {misses} misses, {unsure} unsure"
            );
            assert!(unsure * 20 < rs.len(), "{unsure} unsure of {}", rs.len());
            // Watertight: a ray through a shared edge or vertex hits one of its triangles.
            let got = ctx.query_batch(gg, &seam_rs, false).unwrap();
            for (r, g) in seam_rs.iter().zip(&got) {
                assert!(
                    g.is_some(),
                    "{precision:?} {}: a seam ray leaked through: {r:?}",
                    q.name()
                );
            }
        }
    }
}
