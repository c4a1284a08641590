//! The triangle test (see `rtx_bvh::triangle`) and the brute-force oracle that traversal is
//! tested against.

pub use rtx_bvh::triangle::*;

/// The closest hit of `ray` among all triangles of `mesh` by a linear scan: the oracle that
/// BVH traversal is tested against. Returns (t, triangle).
pub fn brute_force_closest(mesh: &crate::TriangleMesh, ray: &rtx_core::Ray) -> Option<(f64, u32)> {
    let mut best: Option<(f64, u32)> = None;
    let f64_ray = ray.precision == rtx_ir::ScalarType::F64;
    let (o32, d32) = (
        ray.origin.map(|x| x as f32),
        ray.direction.map(|x| x as f32),
    );
    for (p, t) in mesh.indices.iter().enumerate() {
        let tri = t.map(|i| mesh.vertices[i as usize]);
        let tmax = best.map(|b| b.0).unwrap_or(ray.tmax);
        let hit = if f64_ray {
            intersect_f64(
                ray.origin,
                ray.direction,
                tri.map(|q| q.map(|x| x as f64)),
                ray.tmin,
                tmax,
            )
        } else {
            intersect_f32(o32, d32, tri, ray.tmin as f32, tmax as f32)
        };
        if let Some(h) = hit {
            // Ties keep the lower index; traversal may report either, with the same t.
            if best.is_none_or(|b| h.t < b.0) {
                best = Some((h.t, p as u32));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brute_force_finds_the_closest_hit_and_keeps_the_lower_index_on_ties() {
        let mut mesh = crate::TriangleMesh::default();
        for z in [5.0f32, 2.0, 2.0, 3.0] {
            let b = mesh.vertices.len() as u32;
            mesh.vertices
                .extend([[-1.0, -1.0, z], [1.0, -1.0, z], [0.0, 1.0, z]]);
            mesh.indices.push([b, b + 1, b + 2]);
        }
        for precision in [rtx_ir::ScalarType::F32, rtx_ir::ScalarType::F64] {
            let ray = rtx_core::Ray {
                origin: [0.0; 3],
                direction: [0.0, 0.0, 1.0],
                tmin: 0.0,
                tmax: f64::INFINITY,
                ray_type: 0,
                precision,
            };
            assert_eq!(
                brute_force_closest(&mesh, &ray),
                Some((2.0, 1)),
                "{precision:?}"
            );
        }
    }
}
