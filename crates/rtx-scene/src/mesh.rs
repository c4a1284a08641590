//! Triangle meshes from OBJ (tobj) and PLY (ply-rs-bw) files. Polygons are fan
//! triangulated; every object of an OBJ file goes into one mesh, each triangle with the
//! slot of its object's `.mtl` material (one past the last for none).

use rtx_host::TriangleMesh;
use std::path::Path;

/// A material of an OBJ file's `.mtl` library, as far as the engine reads it.
#[derive(Clone, Debug, PartialEq)]
pub struct MtlMaterial {
    pub name: String,
    /// `Kd`, `Ks`, `Ka` and `Ke` (absent ones are zero), `Ni` (1 when absent), `illum`.
    pub diffuse: [f32; 3],
    pub specular: [f32; 3],
    pub ambient: [f32; 3],
    pub emissive: [f32; 3],
    pub ior: f32,
    pub illum: u8,
}

/// Loads a mesh by extension (`.obj` or `.ply`), its geometry only: every triangle in
/// material slot 0. Errors name the file.
pub fn load(path: &Path) -> Result<TriangleMesh, String> {
    load_with_materials(path).map(|(m, _)| TriangleMesh {
        material_indices: None,
        ..m
    })
}

/// [`load`], and the materials of an OBJ file's `.mtl` library in the order of the mesh's
/// material slots (none for PLY, or an OBJ without a library). Triangles of objects with no
/// material take slot `materials.len()`.
pub fn load_with_materials(path: &Path) -> Result<(TriangleMesh, Vec<MtlMaterial>), String> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    if let Err(e) = std::fs::metadata(path) {
        return Err(format!("{}: cannot read: {e}", path.display()));
    }
    let (mesh, materials) = match ext.as_deref() {
        Some("obj") => load_obj(path),
        Some("ply") => load_ply(path).map(|m| (m, Vec::new())),
        _ => Err("expected a mesh file ending in .obj or .ply".to_string()),
    }
    .map_err(|e| format!("{}: {e}", path.display()))?;
    let n = mesh.vertices.len();
    if let Some((i, t)) = mesh
        .indices
        .iter()
        .enumerate()
        .find(|(_, t)| t.iter().any(|&v| v as usize >= n))
    {
        return Err(format!(
            "{}: triangle {i} uses vertex {t:?}, but the file has {n} vertices",
            path.display()
        ));
    }
    if mesh.indices.is_empty() {
        return Err(format!("{}: the mesh has no triangles", path.display()));
    }
    Ok((mesh, materials))
}

fn load_obj(path: &Path) -> Result<(TriangleMesh, Vec<MtlMaterial>), String> {
    // One index per vertex for positions, normals and texture coordinates together.
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ignore_points: true,
        ignore_lines: true,
    };
    // A missing or broken .mtl leaves the triangles without materials; geometry alone is
    // still a mesh.
    let (models, materials) =
        tobj::load_obj(path, &opts).map_err(|e| format!("not a valid OBJ file: {e}"))?;
    let materials: Vec<MtlMaterial> = materials
        .unwrap_or_default()
        .into_iter()
        .map(|m| MtlMaterial {
            name: m.name,
            diffuse: m.diffuse.unwrap_or([0.0; 3]),
            specular: m.specular.unwrap_or([0.0; 3]),
            ambient: m.ambient.unwrap_or([0.0; 3]),
            emissive: m.emissive.unwrap_or([0.0; 3]),
            ior: m.optical_density.unwrap_or(1.0),
            illum: m.illumination_model.unwrap_or(2),
        })
        .collect();
    let mut slots = Vec::new();
    let mut mesh = TriangleMesh::default();
    for m in models {
        let base = mesh.vertices.len() as u32;
        let p = &m.mesh.positions;
        if p.len() % 3 != 0 {
            return Err(format!("object `{}` has a partial vertex", m.name));
        }
        let count = p.len() / 3;
        mesh.vertices
            .extend(p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        // Normals and texture coordinates are kept only if every object has them.
        let n = &m.mesh.normals;
        match (&mut mesh.normals, n.len() == 3 * count && count > 0) {
            (Some(all), true) => all.extend(n.chunks_exact(3).map(|c| [c[0], c[1], c[2]])),
            (None, true) if base == 0 => {
                mesh.normals = Some(n.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
            }
            _ => mesh.normals = None,
        }
        let t = &m.mesh.texcoords;
        match (&mut mesh.uvs, t.len() == 2 * count && count > 0) {
            (Some(all), true) => all.extend(t.chunks_exact(2).map(|c| [c[0], c[1]])),
            (None, true) if base == 0 => {
                mesh.uvs = Some(t.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
            }
            _ => mesh.uvs = None,
        }
        if m.mesh.indices.len() % 3 != 0 {
            return Err(format!("object `{}` has a partial triangle", m.name));
        }
        mesh.indices.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|c| [c[0] + base, c[1] + base, c[2] + base]),
        );
        let slot = match m.mesh.material_id {
            Some(k) if k < materials.len() => k as u32,
            _ => materials.len() as u32,
        };
        slots.resize(mesh.indices.len(), slot);
    }
    if !materials.is_empty() {
        mesh.material_indices = Some(slots);
    }
    if let Some(v) = mesh
        .vertices
        .iter()
        .position(|v| v.iter().any(|x| !x.is_finite()))
    {
        return Err(format!("vertex {v} is not finite"));
    }
    Ok((mesh, materials))
}

fn load_ply(path: &Path) -> Result<TriangleMesh, String> {
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Property};
    let f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut r = std::io::BufReader::new(f);
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut r)
        .map_err(|e| format!("not a valid PLY file: {e}"))?;
    let scalar = |p: &Property| -> Option<f64> {
        Some(match *p {
            Property::Char(v) => v as f64,
            Property::UChar(v) => v as f64,
            Property::Short(v) => v as f64,
            Property::UShort(v) => v as f64,
            Property::Int(v) => v as f64,
            Property::UInt(v) => v as f64,
            Property::Float(v) => v as f64,
            Property::Double(v) => v,
            _ => return None,
        })
    };
    let list = |p: &Property| -> Option<Vec<i64>> {
        Some(match p {
            Property::ListChar(v) => v.iter().map(|&x| x as i64).collect(),
            Property::ListUChar(v) => v.iter().map(|&x| x as i64).collect(),
            Property::ListShort(v) => v.iter().map(|&x| x as i64).collect(),
            Property::ListUShort(v) => v.iter().map(|&x| x as i64).collect(),
            Property::ListInt(v) => v.iter().map(|&x| x as i64).collect(),
            Property::ListUInt(v) => v.iter().map(|&x| x as i64).collect(),
            _ => return None,
        })
    };
    let mut mesh = TriangleMesh::default();
    let verts = ply
        .payload
        .get("vertex")
        .ok_or("the file has no `vertex` element")?;
    let mut normals = Vec::new();
    let mut uvs = Vec::new();
    let get = |v: &DefaultElement, names: &[&str]| -> Option<f32> {
        names
            .iter()
            .find_map(|n| v.get(*n).and_then(scalar))
            .map(|x| x as f32)
    };
    for (i, v) in verts.iter().enumerate() {
        let mut p = [0f32; 3];
        for (k, name) in ["x", "y", "z"].iter().enumerate() {
            let x = v
                .get(*name)
                .and_then(scalar)
                .ok_or_else(|| format!("vertex {i} has no numeric `{name}`"))?;
            p[k] = x as f32;
        }
        if p.iter().any(|x| !x.is_finite()) {
            return Err(format!("vertex {i} is not finite"));
        }
        mesh.vertices.push(p);
        if let (Some(x), Some(y), Some(z)) = (get(v, &["nx"]), get(v, &["ny"]), get(v, &["nz"])) {
            normals.push([x, y, z]);
        }
        let u = get(v, &["u", "s", "texture_u"]);
        let w = get(v, &["v", "t", "texture_v"]);
        if let (Some(u), Some(w)) = (u, w) {
            uvs.push([u, w]);
        }
    }
    // Kept only when every vertex has them.
    mesh.normals = (normals.len() == mesh.vertices.len()).then_some(normals);
    mesh.uvs = (uvs.len() == mesh.vertices.len()).then_some(uvs);
    let faces = ply
        .payload
        .get("face")
        .ok_or("the file has no `face` element")?;
    for (i, f) in faces.iter().enumerate() {
        let idx = f
            .get("vertex_indices")
            .or_else(|| f.get("vertex_index"))
            .and_then(list)
            .ok_or_else(|| format!("face {i} has no `vertex_indices` list"))?;
        if idx.len() < 3 {
            return Err(format!("face {i} has {} vertices", idx.len()));
        }
        let ok = |x: i64| u32::try_from(x).map_err(|_| format!("face {i} has vertex index {x}"));
        for k in 1..idx.len() - 1 {
            mesh.indices
                .push([ok(idx[0])?, ok(idx[k])?, ok(idx[k + 1])?]);
        }
    }
    Ok(mesh)
}
