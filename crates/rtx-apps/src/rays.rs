//! Ray batches in the layout of `../shared/peers` dumps, so that the engine answers the
//! exact rays Embree and Mitsuba were given: `primary_rays.f32` (6 f32 per ray: origin,
//! direction; tmin 0, tmax inf), `ao_rays.f32` (7: origin, direction, tmax); answers as
//! `*_t.f32` (inf for a miss) with `*_prim.i32` (-1 for a miss), or one occluded byte per ray.

use rtx_host::Ray;
use rtx_ir::ScalarType;
use rtx_scene::Camera;
use std::path::Path;

/// The peers' pinhole rays (`common.py`): pixel centres, y = 0 at the top, computed in f64
/// and rounded to f32, row-major.
pub fn primary_rays(c: &Camera, width: u32, height: u32) -> Vec<Ray> {
    let norm = |a: [f64; 3]| {
        let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        a.map(|x| x / l)
    };
    let (fwd, right, up) = c.frame();
    let th = (c.fov_y_deg.to_radians() * 0.5).tan();
    let aspect = width as f64 / height as f64;
    let mut out = Vec::with_capacity((width * height) as usize);
    for y in 0..height {
        let sy = (1.0 - 2.0 * (y as f64 + 0.5) / height as f64) * th;
        for x in 0..width {
            let sx = (2.0 * (x as f64 + 0.5) / width as f64 - 1.0) * th * aspect;
            let d = norm([0, 1, 2].map(|k| fwd[k] + sx * right[k] + sy * up[k]));
            out.push(Ray {
                origin: c.eye.map(|v| v as f32 as f64),
                direction: d.map(|v| v as f32 as f64),
                tmin: 0.0,
                tmax: f64::INFINITY,
                ray_type: 0,
                precision: ScalarType::F32,
            });
        }
    }
    out
}

/// The pixels of a `width` x `height` image (one ray each, in scanline order) in tile
/// order: square tiles of `tile` pixels a side, left to right and top to bottom, each in
/// scanline order, so that consecutive rays (a packet, a thread's run) lie close together
/// in the image and in the scene. Tiles cut by the image's edge keep their pixels in the
/// image. Returns the order as indices into the scanline order; `tile` 0 or 1 is the
/// scanline order itself.
pub fn tile_order(width: u32, height: u32, tile: u32) -> Vec<u32> {
    let t = tile.max(1);
    let mut out = Vec::with_capacity(width as usize * height as usize);
    for ty in (0..height).step_by(t as usize) {
        for tx in (0..width).step_by(t as usize) {
            for y in ty..(ty + t).min(height) {
                out.extend((tx..(tx + t).min(width)).map(|x| y * width + x));
            }
        }
    }
    out
}

/// The width and height of the image whose pixels a peer dump's rays are (its
/// `meta.json`, beside the ray file), when the file holds one ray per pixel.
pub fn dump_image(rays_file: &Path, rays: usize) -> Option<(u32, u32)> {
    let meta = std::fs::read_to_string(rays_file.parent()?.join("meta.json")).ok()?;
    let field = |k: &str| -> Option<u32> {
        let at = meta.find(&format!("\"{k}\""))? + k.len() + 2;
        let rest = meta[at..].trim_start().strip_prefix(':')?.trim_start();
        let end = rest
            .find(|c: char| !c.is_ascii_digit())
            .unwrap_or(rest.len());
        rest[..end].parse().ok()
    };
    let (w, h) = (field("width")?, field("height")?);
    (w as usize * h as usize == rays).then_some((w, h))
}

fn f32s(path: &Path) -> Result<Vec<f32>, String> {
    let b = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if b.len() % 4 != 0 {
        return Err(format!(
            "{}: {} bytes is not a whole number of f32",
            path.display(),
            b.len()
        ));
    }
    Ok(b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// The floats per ray of a ray file of `floats` f32 when none is given: the one of 6
/// (origin, direction) and 7 (and tmax) that divides it. A size both divide (a multiple of
/// 42) is ambiguous and an error, never a silent guess.
pub fn detect_stride(path: &Path, floats: usize) -> Result<usize, String> {
    if floats == 0 {
        return Err(format!("{}: the file holds no rays", path.display()));
    }
    match (floats.is_multiple_of(6), floats.is_multiple_of(7)) {
        (true, false) => Ok(6),
        (false, true) => Ok(7),
        (true, true) => Err(format!(
            "{}: {floats} floats could be rays of 6 or of 7 floats; pass --stride 6 or --stride 7",
            path.display()
        )),
        (false, false) => Err(format!(
            "{}: {floats} floats is not a whole number of rays of 6 or of 7 floats",
            path.display()
        )),
    }
}

/// Reads a ray file of `stride` (6 or 7, or detected by [`detect_stride`] when `None`) f32
/// per ray.
pub fn read_rays(path: &Path, stride: Option<usize>) -> Result<Vec<Ray>, String> {
    let v = f32s(path)?;
    let stride = match stride {
        Some(s) => s,
        None => detect_stride(path, v.len())?,
    };
    if v.len() % stride != 0 {
        return Err(format!(
            "{}: {} floats is not a whole number of rays of {stride}",
            path.display(),
            v.len()
        ));
    }
    Ok(v.chunks_exact(stride)
        .map(|r| Ray {
            origin: [r[0], r[1], r[2]].map(|x| x as f64),
            direction: [r[3], r[4], r[5]].map(|x| x as f64),
            tmin: 0.0,
            tmax: if stride == 7 {
                r[6] as f64
            } else {
                f64::INFINITY
            },
            ray_type: 0,
            precision: ScalarType::F32,
        })
        .collect())
}

pub fn write_rays(path: &Path, rays: &[Ray], stride: usize) -> Result<(), String> {
    let mut b = Vec::with_capacity(rays.len() * stride * 4);
    for r in rays {
        let mut v: Vec<f32> = r
            .origin
            .iter()
            .chain(&r.direction)
            .map(|x| *x as f32)
            .collect();
        if stride == 7 {
            v.push(r.tmax as f32);
        }
        for x in v {
            b.extend(x.to_le_bytes());
        }
    }
    std::fs::write(path, b).map_err(|e| format!("{}: {e}", path.display()))
}

/// Closest-hit answers: t (inf for a miss) and the primitive (-1 for a miss).
pub fn write_closest(dir: &Path, prefix: &str, hits: &[Option<(f32, i32)>]) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut t = Vec::with_capacity(hits.len() * 4);
    let mut p = Vec::with_capacity(hits.len() * 4);
    for h in hits {
        let (ht, hp) = h.unwrap_or((f32::INFINITY, -1));
        t.extend(ht.to_le_bytes());
        p.extend(hp.to_le_bytes());
    }
    let tp = dir.join(format!("{prefix}_t.f32"));
    let pp = dir.join(format!("{prefix}_prim.i32"));
    std::fs::write(&tp, t).map_err(|e| format!("{}: {e}", tp.display()))?;
    std::fs::write(&pp, p).map_err(|e| format!("{}: {e}", pp.display()))
}

pub fn read_closest(dir: &Path, prefix: &str) -> Result<Vec<Option<(f32, i32)>>, String> {
    let t = f32s(&dir.join(format!("{prefix}_t.f32")))?;
    let pp = dir.join(format!("{prefix}_prim.i32"));
    let p = std::fs::read(&pp).map_err(|e| format!("{}: {e}", pp.display()))?;
    if p.len() != t.len() * 4 {
        return Err(format!(
            "{}: {} primitives for {} distances",
            pp.display(),
            p.len() / 4,
            t.len()
        ));
    }
    Ok(t.iter()
        .zip(p.chunks_exact(4))
        .map(|(t, c)| {
            let prim = i32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if prim < 0 || t.is_infinite() {
                None
            } else {
                Some((*t, prim))
            }
        })
        .collect())
}

/// Disagreements of closest-hit answers with a reference: (hit or miss differs, primitive
/// differs, t differs by more than 1e-5 relative).
pub fn compare_closest(
    got: &[Option<(f32, i32)>],
    want: &[Option<(f32, i32)>],
) -> (usize, usize, usize) {
    let mut d = (0, 0, 0);
    for (g, w) in got.iter().zip(want) {
        match (g, w) {
            (Some((gt, gp)), Some((wt, wp))) => {
                if gp != wp {
                    d.1 += 1;
                }
                if (gt - wt).abs() > 1e-5 * wt.abs().max(1e-30) {
                    d.2 += 1;
                }
            }
            (None, None) => {}
            _ => d.0 += 1,
        }
    }
    d
}

/// The length of the mesh's bounding-box diagonal.
pub fn diagonal(mesh: &rtx_host::TriangleMesh) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for v in &mesh.vertices {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k] as f64);
            hi[k] = hi[k].max(v[k] as f64);
        }
    }
    (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt()
}

/// Ambient-occlusion rays by the peers' construction (`common.py`): for each primary hit,
/// `spp` cosine-weighted directions about the geometric normal turned toward the viewer
/// (Duff et al.'s basis), from `hit + 1e-4 diag n`, with tmax = 0.1 diag; sample-major.
/// The random numbers come from a fixed-seed generator of ours, so the rays are
/// statistically those of the peers, not bit for bit.
pub fn ao_rays(
    mesh: &rtx_host::TriangleMesh,
    primary: &[Ray],
    hits: &[Option<(f64, u32)>],
    spp: u32,
    seed: u64,
) -> Vec<Ray> {
    let diag = diagonal(mesh);
    let (eps, radius) = (1e-4 * diag, 0.1 * diag);
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f64 / (1u64 << 24) as f64
    };
    // Per hit: the origin, the normal and the tangent frame.
    type Frame = ([f64; 3], [f64; 3], [f64; 3], [f64; 3]);
    let frames: Vec<Frame> = primary
        .iter()
        .zip(hits)
        .filter_map(|(r, h)| {
            let (t, prim) = (*h)?;
            let tri =
                mesh.indices[prim as usize].map(|i| mesh.vertices[i as usize].map(|x| x as f64));
            let e1 = [0, 1, 2].map(|k| tri[1][k] - tri[0][k]);
            let e2 = [0, 1, 2].map(|k| tri[2][k] - tri[0][k]);
            let mut n = [
                e1[1] * e2[2] - e1[2] * e2[1],
                e1[2] * e2[0] - e1[0] * e2[2],
                e1[0] * e2[1] - e1[1] * e2[0],
            ];
            let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-30);
            n = n.map(|x| x / l);
            if n[0] * r.direction[0] + n[1] * r.direction[1] + n[2] * r.direction[2] > 0.0 {
                n = n.map(|x| -x);
            }
            let p = [0, 1, 2].map(|k| r.origin[k] + t * r.direction[k] + eps * n[k]);
            let sign = if n[2] >= 0.0 { 1.0 } else { -1.0 };
            let a = -1.0 / (sign + n[2]);
            let b = n[0] * n[1] * a;
            let tv = [1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]];
            let bv = [b, sign + n[1] * n[1] * a, -n[1]];
            Some((p, n, tv, bv))
        })
        .collect();
    let mut out = Vec::with_capacity(frames.len() * spp as usize);
    for _ in 0..spp {
        for (p, n, tv, bv) in &frames {
            let (u1, u2) = (next(), next());
            let r = u1.sqrt();
            let phi = 2.0 * std::f64::consts::PI * u2;
            let (x, y) = (r * phi.cos(), r * phi.sin());
            let z = (1.0 - u1).max(0.0).sqrt();
            let d = [0, 1, 2].map(|k| (x * tv[k] + y * bv[k] + z * n[k]) as f32 as f64);
            out.push(Ray {
                origin: p.map(|v| v as f32 as f64),
                direction: d,
                tmin: 0.0,
                tmax: radius as f32 as f64,
                ray_type: 0,
                precision: ScalarType::F32,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tile_order_visits_every_pixel_once_tile_by_tile() {
        assert_eq!(tile_order(3, 2, 0), vec![0, 1, 2, 3, 4, 5]);
        // 5x3 in tiles of 2: the right column and the bottom row are cut tiles.
        assert_eq!(
            tile_order(5, 3, 2),
            vec![0, 1, 5, 6, 2, 3, 7, 8, 4, 9, 10, 11, 12, 13, 14]
        );
        let mut o = tile_order(1024, 768, 4);
        // The first packet of eight is a 4x2 block.
        assert_eq!(&o[..8], &[0, 1, 2, 3, 1024, 1025, 1026, 1027]);
        o.sort_unstable();
        assert!(o.iter().enumerate().all(|(i, &p)| i as u32 == p));
    }

    #[test]
    fn a_dump_names_its_image_when_it_has_a_ray_per_pixel() {
        let dir = std::env::temp_dir().join(format!("rtx-dump-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("meta.json"),
            "{\n  \"engine\": \"embree\",\n  \"width\": 64,\n  \"height\": 48,\n  \"ao_spp\": 4\n}",
        )
        .unwrap();
        let rays = dir.join("primary_rays.f32");
        assert_eq!(dump_image(&rays, 64 * 48), Some((64, 48)));
        assert_eq!(dump_image(&rays, 64 * 48 * 4 - 3), None, "AO rays");
        assert_eq!(dump_image(&dir.join("none").join("x.f32"), 64 * 48), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
