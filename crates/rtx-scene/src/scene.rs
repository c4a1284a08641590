//! Scene files: TOML that builds a whole [`Context`] (see `docs/scene-format.md`).
//!
//! Reading happens in two steps: serde checks the shape (`file.rs`: unknown keys, missing keys and
//! wrong TOML types are reported by the toml crate with the line, the column and the key),
//! then the builder checks the meaning (names that do not exist, values that do not fit the
//! IR declarations) and reports `file: key.path: what was expected`.

use crate::file::*;
use crate::{read_camera, Camera};
use rtx_host::*;
use rtx_ir::{ProgId, ScalarType, Type};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

mod nodes;
mod values;

/// A loaded scene: the context plus what a render needs.
pub struct Scene {
    pub ctx: Context,
    pub path: PathBuf,
    /// The buffer written to the image, and its default size.
    pub output: Option<(BufferHandle, [u32; 2])>,
    /// Buffers sized to the launch, re-created when the render size changes.
    pub(crate) launch_sized: Vec<String>,
    pub(crate) camera: Option<Camera>,
    pub nodes: HashMap<String, NodeHandle>,
    pub instances: HashMap<String, InstanceHandle>,
    pub geometries: HashMap<String, GeometryHandle>,
    pub materials: HashMap<String, MaterialHandle>,
    pub buffers: HashMap<String, BufferHandle>,
    /// SHA-256 (hex) of what the scene was built from: the scene file, the module's source,
    /// each mesh as loaded (with its OBJ materials) and the camera. Paths are not in it, so
    /// the same scene at another mount point has the same digest.
    pub digest: String,
}

/// An error naming the file and the key.
fn at(file: &Path, key: &str, msg: impl std::fmt::Display) -> String {
    format!("{}: {key}: {msg}", file.display())
}

fn digest_bytes(d: &mut Sha256, bytes: &[u8]) {
    d.update((bytes.len() as u64).to_le_bytes());
    d.update(bytes);
}

/// A mesh's triangles, slots, normals and texture coordinates, each with its length.
fn digest_mesh(d: &mut Sha256, name: &str, m: &TriangleMesh) {
    digest_bytes(d, name.as_bytes());
    let floats = |d: &mut Sha256, v: &mut dyn Iterator<Item = f32>| {
        let bytes: Vec<u8> = v.flat_map(|x| x.to_le_bytes()).collect();
        digest_bytes(d, &bytes);
    };
    let ints = |d: &mut Sha256, v: &mut dyn Iterator<Item = u32>| {
        let bytes: Vec<u8> = v.flat_map(|x| x.to_le_bytes()).collect();
        digest_bytes(d, &bytes);
    };
    floats(d, &mut m.vertices.iter().flatten().copied());
    ints(d, &mut m.indices.iter().flatten().copied());
    ints(d, &mut m.material_indices.iter().flatten().copied());
    floats(d, &mut m.normals.iter().flatten().flatten().copied());
    floats(d, &mut m.uvs.iter().flatten().flatten().copied());
}

/// Lower-case hex digits.
pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Loads a scene file.
pub fn load(path: &Path) -> Result<Scene, String> {
    load_with(path, Ok)
}

/// Loads a scene file, with `programs` (the verified module) passed through `transform`
/// first: how a caller runs passes on the programs of a scene. The transformed module must
/// keep the programs' and declarations' names.
pub fn load_with(
    path: &Path,
    transform: impl FnOnce(rtx_ir::Verified) -> Result<rtx_ir::Verified, String>,
) -> Result<Scene, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let def: SceneFile = toml::from_str(&text)
        .map_err(|e| format!("{}: {}", path.display(), e.to_string().trim_end()))?;
    let mut scene = Builder::new(path, &text, &def, transform)?.build(def)?;
    // Camera variables for the default image size, so that the scene is complete before a
    // render (which sets them again for its own size).
    if let Some((_, [w, h])) = scene.output {
        scene.set_camera(w as f64 / h.max(1) as f64)?;
    }
    Ok(scene)
}

struct Builder<'a> {
    file: &'a Path,
    dir: PathBuf,
    ctx: Context,
    ir_path: PathBuf,
    meshes: HashMap<String, TriangleMesh>,
    /// The OBJ materials of meshes with `mtl = true`, in slot order.
    mesh_materials: HashMap<String, Vec<crate::mesh::MtlMaterial>>,
    /// The mesh each geometry of built-in triangles was made from.
    geometry_mesh: HashMap<String, String>,
    buffers: HashMap<String, BufferHandle>,
    textures: HashMap<String, TextureHandle>,
    geometries: HashMap<String, GeometryHandle>,
    materials: HashMap<String, MaterialHandle>,
    instances: HashMap<String, InstanceHandle>,
    accels: HashMap<String, AccelHandle>,
    nodes: HashMap<String, NodeHandle>,
    /// Node-typed values and buffer names are resolved after the graph exists.
    deferred: Vec<(Object, String, toml::Value, String)>,
    digest: Sha256,
}

impl<'a> Builder<'a> {
    fn new(
        file: &'a Path,
        text: &str,
        def: &SceneFile,
        transform: impl FnOnce(rtx_ir::Verified) -> Result<rtx_ir::Verified, String>,
    ) -> Result<Builder<'a>, String> {
        let dir = file.parent().unwrap_or(Path::new(".")).to_path_buf();
        let ir_path = dir.join(&def.programs);
        let src = std::fs::read_to_string(&ir_path).map_err(|e| {
            at(
                file,
                "programs",
                format!("cannot read {}: {e}", ir_path.display()),
            )
        })?;
        let verified = rtx_reader::parse_and_verify(&src).map_err(|diags| {
            format!(
                "{}: programs: the IR module has errors:\n{}",
                file.display(),
                rtx_reader::render(&ir_path.display().to_string(), &src, &diags)
            )
        })?;
        let verified = transform(verified).map_err(|e| at(file, "programs", e))?;
        let mut digest = Sha256::new();
        digest_bytes(&mut digest, text.as_bytes());
        digest_bytes(&mut digest, src.as_bytes());
        Ok(Builder {
            file,
            dir,
            ctx: Context::new(verified),
            ir_path,
            meshes: HashMap::new(),
            mesh_materials: HashMap::new(),
            geometry_mesh: HashMap::new(),
            buffers: HashMap::new(),
            textures: HashMap::new(),
            geometries: HashMap::new(),
            materials: HashMap::new(),
            instances: HashMap::new(),
            accels: HashMap::new(),
            nodes: HashMap::new(),
            deferred: Vec::new(),
            digest,
        })
    }

    fn err(&self, key: &str, msg: impl std::fmt::Display) -> String {
        at(self.file, key, msg)
    }

    fn program(&self, key: &str, name: &str) -> Result<ProgId, String> {
        self.ctx.program(name).map_err(|_| {
            self.err(
                key,
                format!(
                    "expected a program of {}, found `{name}`",
                    self.ir_path.display()
                ),
            )
        })
    }

    fn ray_type(&self, key: &str, name: &str) -> Result<u32, String> {
        let m = self.ctx.module();
        if let Some(r) = m.find_ray_type(name) {
            return Ok(m.ray_types[r.index()].index);
        }
        match name.parse::<u32>() {
            Ok(i) if i < self.ctx.ray_type_count() => Ok(i),
            _ => Err(self.err(
                key,
                format!(
                    "expected a ray type ({}), found `{name}`",
                    m.ray_types
                        .iter()
                        .map(|r| r.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )),
        }
    }

    fn host<T>(&self, key: &str, r: Result<T, HostError>) -> Result<T, String> {
        r.map_err(|e| self.err(key, e))
    }

    fn build(mut self, def: SceneFile) -> Result<Scene, String> {
        if let Some(n) = def.ray_types {
            if n < self.ctx.ray_type_count() {
                return Err(self.err(
                    "ray_types",
                    format!("the module uses {} ray types", self.ctx.ray_type_count()),
                ));
            }
            let r = self.ctx.set_ray_type_count(n);
            self.host("ray_types", r)?;
        }
        if let Some(l) = &def.launch {
            if let Some(f) = l.fuel {
                self.ctx.config.interp.fuel = f;
            }
            if let Some(t) = l.time_limit {
                let limit = rtx_core::time_limit_from_secs(t).ok_or_else(|| {
                    self.err(
                        "launch.time_limit",
                        format!("expected a positive number of seconds, found {t}"),
                    )
                })?;
                self.ctx.config.interp.time_limit = Some(limit);
            }
            if let Some(d) = l.max_depth {
                if d > rtx_host::MAX_DEPTH {
                    return Err(self.err(
                        "launch.max_depth",
                        format!("expected at most {}, found {d}", rtx_host::MAX_DEPTH),
                    ));
                }
                self.ctx.config.interp.max_depth = d;
            }
            if let Some(p) = &l.precision {
                self.ctx.config.precision.rays =
                    rtx_host::RayPrecision::from_name(p).ok_or_else(|| {
                        self.err(
                            "launch.precision",
                            format!("expected \"f32\" or \"f64\", found \"{p}\""),
                        )
                    })?;
            }
            if let Some(t) = &l.triangle {
                self.ctx.config.precision.triangles = rtx_host::TriangleTest::from_name(t)
                    .ok_or_else(|| {
                        self.err(
                            "launch.triangle",
                            format!("expected \"watertight\" or \"fast\", found \"{t}\""),
                        )
                    })?;
            }
        }
        if def.entry.is_empty() {
            return Err(self.err(
                "entry",
                "expected at least one [[entry]] with a raygen program",
            ));
        }
        for (i, e) in def.entry.iter().enumerate() {
            let key = format!("entry[{i}]");
            let rg = self.program(&format!("{key}.raygen"), &e.raygen)?;
            let ex = match &e.exception {
                Some(x) => Some(self.program(&format!("{key}.exception"), x)?),
                None => None,
            };
            let r = self.ctx.add_entry(rg, ex);
            self.host(&key, r)?;
        }
        for (rt, p) in &def.miss {
            let key = format!("miss.{rt}");
            let t = self.ray_type(&key, rt)?;
            let prog = self.program(&key, p)?;
            let r = self.ctx.set_miss(t, Some(prog));
            self.host(&key, r)?;
        }
        // Meshes, then buffers (which may be filled from meshes), then textures.
        for (name, m) in &def.meshes {
            let key = format!("meshes.{name}");
            let mesh = match (&m.file, &m.vertices, &m.indices) {
                (Some(f), None, None) if m.mtl => {
                    let (mesh, mats) = crate::mesh::load_with_materials(&self.dir.join(f))
                        .map_err(|e| self.err(&format!("{key}.file"), e))?;
                    if mats.is_empty() {
                        return Err(self.err(
                            &format!("{key}.mtl"),
                            format!("`{f}` names no .mtl materials (an OBJ `mtllib` with `newmtl` entries)"),
                        ));
                    }
                    self.mesh_materials.insert(name.clone(), mats);
                    mesh
                }
                (Some(f), None, None) => crate::mesh::load(&self.dir.join(f))
                    .map_err(|e| self.err(&format!("{key}.file"), e))?,
                (None, Some(v), Some(i)) => TriangleMesh {
                    vertices: v.clone(),
                    indices: i.clone(),
                    material_indices: None,
                    normals: m.normals.clone(),
                    uvs: m.uvs.clone(),
                },
                _ => {
                    return Err(self.err(
                        &key,
                        "expected either `file` or both `vertices` and `indices`",
                    ))
                }
            };
            if mesh.indices.is_empty() {
                let what = if m.file.is_some() {
                    "the file"
                } else {
                    "`indices`"
                };
                return Err(self.err(&key, format!("{what} has no triangles")));
            }
            digest_mesh(&mut self.digest, name, &mesh);
            if let Some(mats) = self.mesh_materials.get(name) {
                digest_bytes(&mut self.digest, format!("{mats:?}").as_bytes());
            }
            self.meshes.insert(name.clone(), mesh);
        }
        let size = def
            .output
            .as_ref()
            .and_then(|o| o.size)
            .unwrap_or([512, 384]);
        let mut launch_sized = Vec::new();
        for (name, b) in &def.buffers {
            if b.size.as_ref().and_then(|s| s.as_str()) == Some("launch") {
                launch_sized.push(name.clone());
            }
            let h = self.buffer(name, b, size)?;
            self.buffers.insert(name.clone(), h);
        }
        for (name, t) in &def.textures {
            let key = format!("textures.{name}");
            let Some(&buf) = self.buffers.get(&t.buffer) else {
                return Err(self.err(
                    &format!("{key}.buffer"),
                    format!("expected a buffer of [buffers], found `{}`", t.buffer),
                ));
            };
            let mut s = TextureSampler::new(buf);
            if let Some(f) = &t.filter {
                s.filter = match f.as_str() {
                    "nearest" => Filter::Nearest,
                    "linear" => Filter::Linear,
                    _ => {
                        return Err(self.err(
                            &format!("{key}.filter"),
                            format!("expected `nearest` or `linear`, found `{f}`"),
                        ))
                    }
                };
            }
            if let Some(w) = &t.wrap {
                let one = |v: &toml::Value| -> Result<Wrap, String> {
                    match v.as_str() {
                        Some("repeat") => Ok(Wrap::Repeat),
                        Some("clamp") => Ok(Wrap::Clamp),
                        Some("mirror") => Ok(Wrap::Mirror),
                        _ => Err(self.err(
                            &format!("{key}.wrap"),
                            format!("expected `repeat`, `clamp` or `mirror`, found {v}"),
                        )),
                    }
                };
                s.wrap = match w {
                    toml::Value::Array(a) if !a.is_empty() && a.len() <= 3 => {
                        let mut out = [Wrap::Repeat; 3];
                        for (i, v) in a.iter().enumerate() {
                            out[i] = one(v)?;
                        }
                        out
                    }
                    v => [one(v)?; 3],
                };
            }
            if let Some(n) = t.normalized {
                s.normalized = n;
            }
            let r = self.ctx.create_texture(s);
            let h = self.host(&key, r)?;
            self.textures.insert(name.clone(), h);
        }
        for (name, g) in &def.geometry {
            let key = format!("geometry.{name}");
            let h = match (&g.triangles, &g.intersection, &g.bounds) {
                (Some(mesh), None, None) => {
                    let Some(m) = self.meshes.get(mesh) else {
                        return Err(self.err(&format!("{key}.triangles"), format!("expected a mesh of [meshes], found `{mesh}`")));
                    };
                    let r = self.ctx.create_triangles(name, m.clone());
                    self.geometry_mesh.insert(name.clone(), mesh.clone());
                    self.host(&key, r)?
                }
                (None, Some(isect), Some(bounds)) => {
                    let count = match &g.primitives {
                        Some(toml::Value::Integer(n)) if *n >= 0 && *n <= u32::MAX as i64 => *n as u32,
                        Some(toml::Value::String(mesh)) => match self.meshes.get(mesh) {
                            Some(m) => m.indices.len() as u32,
                            None => return Err(self.err(&format!("{key}.primitives"), format!("expected a count or a mesh of [meshes], found `{mesh}`"))),
                        },
                        Some(v) => return Err(self.err(&format!("{key}.primitives"), format!("expected a count or a mesh name, found {v}"))),
                        None => return Err(self.err(&key, "programmable geometry needs `primitives`")),
                    };
                    let i = self.program(&format!("{key}.intersection"), isect)?;
                    let b = self.program(&format!("{key}.bounds"), bounds)?;
                    let r = self.ctx.create_geometry(name, count, b, i);
                    self.host(&key, r)?
                }
                _ => {
                    return Err(self.err(
                        &key,
                        "expected `triangles = MESH`, or `primitives`, `bounds` and `intersection` programs",
                    ))
                }
            };
            self.geometries.insert(name.clone(), h);
            self.variables(
                &format!("{key}.variables"),
                Object::Geometry(h),
                &g.variables,
            )?;
        }
        for (name, m) in &def.materials {
            let h = self.material(&format!("materials.{name}"), name, m)?;
            self.materials.insert(name.clone(), h);
        }
        for (name, i) in &def.instances {
            let key = format!("instances.{name}");
            let Some(&g) = self.geometries.get(&i.geometry) else {
                return Err(self.err(
                    &format!("{key}.geometry"),
                    format!("expected a geometry of [geometry], found `{}`", i.geometry),
                ));
            };
            let mut mats = Vec::new();
            if let Some(template) = &i.mtl {
                mats = self.mtl_materials(&key, name, i, template, &def)?;
            }
            for (k, m) in i.materials.iter().enumerate() {
                match self.materials.get(m) {
                    Some(&h) => mats.push(h),
                    None => {
                        return Err(self.err(
                            &format!("{key}.materials[{k}]"),
                            format!("expected a material of [materials], found `{m}`"),
                        ))
                    }
                }
            }
            let r = self.ctx.create_instance(name, g, mats);
            let h = self.host(&key, r)?;
            if let Some(rts) = &i.ray_types {
                let mask = self.mask(&format!("{key}.ray_types"), rts)?;
                self.ctx.set_instance_ray_mask(h, mask);
            }
            self.instances.insert(name.clone(), h);
            self.variables(
                &format!("{key}.variables"),
                Object::Instance(h),
                &i.variables,
            )?;
        }
        for (name, a) in &def.accelerations {
            let q = self.quality(&format!("accelerations.{name}.quality"), &a.quality)?;
            let h = self.ctx.create_acceleration(q);
            self.accels.insert(name.clone(), h);
        }
        let names: Vec<String> = def.nodes.keys().cloned().collect();
        let mut open = Vec::new();
        for n in &names {
            self.node(&def.nodes, n, &mut open)?;
        }
        self.variables("variables", Object::Context, &def.variables)?;
        // A scene buffer or texture named like a module declaration is bound on the context,
        // unless [variables] binds that name itself.
        for (name, &h) in &self.buffers {
            if self.ctx.module().find_buffer(name).is_some() && !def.variables.contains_key(name) {
                let r = self.ctx.set(Object::Context, name, h);
                self.host("buffers", r)?;
            }
        }
        for (name, &h) in &self.textures {
            if self.ctx.module().find_texture(name).is_some() && !def.variables.contains_key(name) {
                let r = self.ctx.set(Object::Context, name, h);
                self.host("textures", r)?;
            }
        }
        // Values that name nodes, buffers and textures, now that all of them exist.
        for (o, name, v, key) in std::mem::take(&mut self.deferred) {
            let b = self.binding(&key, &name, &v, true)?;
            let r = self.ctx.set(o, &name, b);
            self.host(&key, r)?;
        }
        let output = match &def.output {
            Some(o) => match self.buffers.get(&o.buffer) {
                Some(&h) => Some((h, size)),
                None => {
                    return Err(self.err(
                        "output.buffer",
                        format!("expected a buffer of [buffers], found `{}`", o.buffer),
                    ))
                }
            },
            None => None,
        };
        let camera = match &def.camera {
            Some(c) => Some(self.camera(c)?),
            None => None,
        };
        digest_bytes(&mut self.digest, format!("{camera:?}").as_bytes());
        Ok(Scene {
            digest: hex(&self.digest.finalize()),
            ctx: self.ctx,
            path: self.file.to_path_buf(),
            output,
            launch_sized,
            camera,
            nodes: self.nodes,
            instances: self.instances,
            geometries: self.geometries,
            materials: self.materials,
            buffers: self.buffers,
        })
    }

    /// A material named `name` with the programs and variables of `m`.
    fn material(
        &mut self,
        key: &str,
        name: &str,
        m: &MaterialDef,
    ) -> Result<MaterialHandle, String> {
        let h = self.ctx.create_material(name);
        for (rt, p) in &m.closest_hit {
            let k = format!("{key}.closest_hit.{rt}");
            let t = self.ray_type(&k, rt)?;
            let prog = self.program(&k, p)?;
            let r = self.ctx.set_closest_hit(h, t, Some(prog));
            self.host(&k, r)?;
        }
        for (rt, p) in &m.any_hit {
            let k = format!("{key}.any_hit.{rt}");
            let t = self.ray_type(&k, rt)?;
            let prog = self.program(&k, p)?;
            let r = self.ctx.set_any_hit(h, t, Some(prog));
            self.host(&k, r)?;
        }
        self.variables(
            &format!("{key}.variables"),
            Object::Material(h),
            &m.variables,
        )?;
        Ok(h)
    }

    /// The materials of an instance with `mtl = "TEMPLATE"`: one copy of the template per
    /// OBJ material of its geometry's mesh, named `INSTANCE.MATERIAL`, with the variables of
    /// `mtl.rs` the module declares; then the template itself, the slot of triangles with
    /// no material.
    fn mtl_materials(
        &mut self,
        key: &str,
        name: &str,
        i: &InstanceDef,
        template: &str,
        def: &SceneFile,
    ) -> Result<Vec<MaterialHandle>, String> {
        if !i.materials.is_empty() {
            return Err(self.err(key, "give either `materials` or `mtl`, not both"));
        }
        let Some(t) = def.materials.get(template) else {
            return Err(self.err(
                &format!("{key}.mtl"),
                format!("expected a material of [materials], found `{template}`"),
            ));
        };
        let Some(mats) = self
            .geometry_mesh
            .get(&i.geometry)
            .and_then(|m| self.mesh_materials.get(m))
            .cloned()
        else {
            return Err(self.err(
                &format!("{key}.mtl"),
                format!(
                    "geometry `{}` is not built-in triangles of a mesh with `mtl = true`",
                    i.geometry
                ),
            ));
        };
        let mut out = Vec::new();
        for m in &mats {
            let mkey = format!("{key}.mtl.{}", m.name);
            let full = format!("{name}.{}", m.name);
            let h = self.material(&mkey, &full, t)?;
            self.materials.insert(full, h);
            for (var, ty, v) in crate::mtl::variables(m) {
                let module = self.ctx.module();
                let declared = module.find_var(var).map(|k| module.variables[k.index()].ty);
                if declared == Some(ty) {
                    let r = self.ctx.set(Object::Material(h), var, v);
                    self.host(&mkey, r)?;
                }
            }
            out.push(h);
        }
        out.push(self.materials[template]);
        Ok(out)
    }

    fn quality(&self, key: &str, q: &str) -> Result<BuildQuality, String> {
        BuildQuality::from_name(q).ok_or_else(|| {
            self.err(
                key,
                format!("expected `none`, `fast`, `sah` or `sah_splits`, found `{q}`"),
            )
        })
    }

    fn mask(&self, key: &str, rts: &[String]) -> Result<u32, String> {
        let mut mask = 0u32;
        for r in rts {
            let t = self.ray_type(key, r)?;
            if t < 32 {
                mask |= 1 << t;
            }
        }
        Ok(mask)
    }

    fn camera(&self, c: &CameraDef) -> Result<Camera, String> {
        let mut cam = Camera {
            eye: [0.0, 0.0, 0.0],
            look_at: [0.0, 0.0, -1.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 60.0,
        };
        if let Some(f) = &c.file {
            cam = read_camera(&self.dir.join(f)).map_err(|e| self.err("camera.file", e))?;
        }
        cam.eye = c.eye.unwrap_or(cam.eye);
        cam.look_at = c.look_at.unwrap_or(cam.look_at);
        cam.up = c.up.unwrap_or(cam.up);
        cam.fov_y_deg = c.fov_y_deg.unwrap_or(cam.fov_y_deg);
        if !(cam.fov_y_deg > 0.0 && cam.fov_y_deg < 180.0) {
            return Err(self.err(
                "camera.fov_y_deg",
                format!(
                    "expected an angle between 0 and 180, found {}",
                    cam.fov_y_deg
                ),
            ));
        }
        cam.check().map_err(|(key, msg)| self.err(key, msg))?;
        Ok(cam)
    }
}
