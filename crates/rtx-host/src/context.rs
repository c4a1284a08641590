//! The context and its objects. Objects live in arenas owned by the context and are named
//! by small copyable handles; a node may have several parents (instancing) and one
//! acceleration object may serve several nodes (the paper's Figure 6).

use crate::accel::{BuildQuality, Bvh};
use crate::buffer::{Buffer, TextureSampler};
use crate::launch::LaunchConfig;
use crate::HostError;
use rtx_core::Value;
use rtx_ir::{Module, ProgId, ProgramKind, Type, Verified};
use std::collections::BTreeMap;
use std::sync::Arc;

mod graph;
mod matrix;
pub use matrix::{compose, Matrix};

macro_rules! handles {
    ($($(#[$m:meta])* $name:ident),*) => {$(
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub struct $name(pub u32);
        impl $name {
            pub fn index(self) -> usize {
                self.0 as usize
            }
        }
    )*};
}

handles!(
    /// A buffer owned by the context.
    BufferHandle,
    /// A texture sampler.
    TextureHandle,
    GeometryHandle,
    /// A geometry instance: a geometry plus its materials.
    InstanceHandle,
    MaterialHandle,
    /// A node of the graph: Group, GeometryGroup, Transform or Selector. A variable of IR
    /// type `node` holds `Value::Node(handle.0)`.
    NodeHandle,
    AccelHandle
);

/// What a variable name is bound to on an object.
#[derive(Clone, Debug, PartialEq)]
pub enum Binding {
    Value(Value),
    Buffer(BufferHandle),
    Texture(TextureHandle),
}

impl From<Value> for Binding {
    fn from(v: Value) -> Binding {
        Binding::Value(v)
    }
}
impl From<BufferHandle> for Binding {
    fn from(b: BufferHandle) -> Binding {
        Binding::Buffer(b)
    }
}
impl From<TextureHandle> for Binding {
    fn from(t: TextureHandle) -> Binding {
        Binding::Texture(t)
    }
}
impl From<NodeHandle> for Binding {
    fn from(n: NodeHandle) -> Binding {
        Binding::Value(Value::Node(n.0))
    }
}

/// The objects that carry variables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Object {
    Context,
    Program(ProgId),
    Geometry(GeometryHandle),
    Instance(InstanceHandle),
    Material(MaterialHandle),
    Node(NodeHandle),
}

pub(crate) type Vars = BTreeMap<String, Binding>;

/// Triangles given by vertex and index lists, intersected by the built-in watertight test.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangleMesh {
    pub vertices: Vec<[f32; 3]>,
    pub indices: Vec<[u32; 3]>,
    /// The material slot of each triangle; slot 0 for all when absent.
    pub material_indices: Option<Vec<u32>>,
    /// Per-vertex shading normals (interpolated into `triangle_shading_normal`).
    pub normals: Option<Vec<[f32; 3]>>,
    /// Per-vertex texture coordinates (interpolated into `triangle_uv`).
    pub uvs: Option<Vec<[f32; 2]>>,
}

impl TriangleMesh {
    /// The material slot of triangle `prim` (slot 0 without a material list).
    #[inline]
    pub fn material(&self, prim: u32) -> u32 {
        self.material_indices
            .as_ref()
            .and_then(|m| m.get(prim as usize).copied())
            .unwrap_or(0)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum GeometryKind {
    /// User primitives: a bounds program and an intersection program.
    Programmable {
        primitives: u32,
        bounds: ProgId,
        intersection: ProgId,
    },
    Triangles(TriangleMesh),
}

pub struct Geometry {
    pub name: String,
    pub kind: GeometryKind,
    pub(crate) vars: Vars,
}

impl Geometry {
    pub fn primitive_count(&self) -> u32 {
        match &self.kind {
            GeometryKind::Programmable { primitives, .. } => *primitives,
            GeometryKind::Triangles(m) => m.indices.len() as u32,
        }
    }
}

pub struct Material {
    pub name: String,
    /// (closest hit, any hit) per ray type index.
    pub(crate) programs: Vec<(Option<ProgId>, Option<ProgId>)>,
    pub(crate) vars: Vars,
}

impl Material {
    /// The (closest hit, any hit) programs for a ray type.
    pub fn hit_programs(&self, ray_type: u32) -> (Option<ProgId>, Option<ProgId>) {
        self.programs
            .get(ray_type as usize)
            .copied()
            .unwrap_or((None, None))
    }
}

pub struct GeometryInstance {
    pub name: String,
    pub geometry: GeometryHandle,
    pub materials: Vec<MaterialHandle>,
    /// Bit `i` set: rays of type `i` see this instance (types 32 and up always do).
    pub ray_mask: u32,
    pub(crate) vars: Vars,
}

#[derive(Clone, Debug, PartialEq)]
pub enum NodeKind {
    /// Child nodes under an acceleration structure over their boxes.
    Group {
        children: Vec<NodeHandle>,
        accel: AccelHandle,
    },
    /// Geometry instances under an acceleration structure over their primitives.
    GeometryGroup {
        children: Vec<InstanceHandle>,
        accel: AccelHandle,
    },
    /// One child seen through an affine transform.
    Transform {
        matrix: Matrix,
        child: Option<NodeHandle>,
    },
    /// Children chosen per ray by a visit program (`visit N` traverses child N).
    Selector {
        children: Vec<NodeHandle>,
        visit: ProgId,
    },
}

pub struct Node {
    pub name: String,
    pub kind: NodeKind,
    /// Bit `i` set: rays of type `i` enter this node (types 32 and up always do).
    pub ray_mask: u32,
    pub(crate) vars: Vars,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum AccelState {
    NeedsBuild,
    NeedsRefit,
    Clean,
}

pub struct Acceleration {
    pub quality: BuildQuality,
    pub(crate) state: AccelState,
    pub(crate) built: Option<Bvh>,
    /// For a GeometryGroup's structure: (child slot, primitive) of each box.
    pub(crate) prims: Vec<(u32, u32)>,
}

impl Acceleration {
    /// The last build's or refit's statistics.
    pub fn stats(&self) -> Option<crate::BuildStats> {
        self.built.as_ref().map(|b| b.stats)
    }
}

/// One launchable entry point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Entry {
    pub raygen: ProgId,
    pub exception: Option<ProgId>,
}

pub struct Context {
    /// What the executors run: `raw` after the passes (see `specialise.rs`).
    pub(crate) module: Arc<Verified>,
    /// The module as the application gave it.
    pub(crate) raw: Arc<Verified>,
    pub(crate) specialised: Option<crate::specialise::Specialisation>,
    pub(crate) entries: Vec<Entry>,
    pub(crate) miss: Vec<Option<ProgId>>,
    pub(crate) vars: Vars,
    pub(crate) program_vars: Vec<Vars>,
    pub(crate) buffers: Vec<Buffer>,
    pub(crate) textures: Vec<TextureSampler>,
    pub(crate) geometries: Vec<Geometry>,
    pub(crate) instances: Vec<GeometryInstance>,
    pub(crate) materials: Vec<Material>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) accels: Vec<Acceleration>,
    /// Something moved since the last build (a transform, a child list): group structures
    /// above it must be refitted.
    pub(crate) graph_changed: bool,
    pub config: LaunchConfig,
    /// The worker pool and its thread count (see `Context::in_pool`).
    pub(crate) pool: std::sync::Mutex<Option<(usize, Arc<rayon::ThreadPool>)>>,
}

fn err<T>(m: impl Into<String>) -> Result<T, HostError> {
    Err(HostError::new(m))
}

impl Context {
    /// A context over a verified module. The ray-type count is one past the largest ray-type
    /// index the module declares.
    pub fn new(module: Verified) -> Context {
        let m = module.module();
        let ray_types = m.ray_types.iter().map(|r| r.index + 1).max().unwrap_or(0) as usize;
        let programs = m.programs.len();
        let module = Arc::new(module);
        Context {
            raw: module.clone(),
            specialised: None,
            module,
            entries: Vec::new(),
            miss: vec![None; ray_types],
            vars: Vars::new(),
            program_vars: (0..programs).map(|_| Vars::new()).collect(),
            buffers: Vec::new(),
            textures: Vec::new(),
            geometries: Vec::new(),
            instances: Vec::new(),
            materials: Vec::new(),
            nodes: Vec::new(),
            accels: Vec::new(),
            graph_changed: true,
            config: LaunchConfig::default(),
            pool: Default::default(),
        }
    }

    pub fn module(&self) -> &Module {
        self.module.module()
    }
    /// The verified module a backend compiles: the raw module after the passes of the last
    /// [`Context::specialise`] (the raw module before the first launch).
    pub fn verified(&self) -> &Verified {
        &self.module
    }
    pub fn ray_type_count(&self) -> u32 {
        self.miss.len() as u32
    }
    /// Allows more ray types than the module declares (programs can be bound to them).
    pub fn set_ray_type_count(&mut self, n: u32) -> Result<(), HostError> {
        if n > rtx_ir::limits::MAX_RAY_TYPES {
            return Err(HostError::new(format!(
                "{n} ray types is more than the limit of {}",
                rtx_ir::limits::MAX_RAY_TYPES
            )));
        }
        self.miss.resize(n as usize, None);
        for m in &mut self.materials {
            m.programs.resize(n as usize, (None, None));
        }
        Ok(())
    }

    /// Finds a program by name (without the `@`).
    pub fn program(&self, name: &str) -> Result<ProgId, HostError> {
        let name = name.trim_start_matches('@');
        self.module()
            .find_program(name)
            .ok_or_else(|| HostError::new(format!("the module has no program named `@{name}`")))
    }

    fn program_of_kind(&self, p: ProgId, kind: ProgramKind, role: &str) -> Result<(), HostError> {
        let prog = self
            .module()
            .programs
            .get(p.index())
            .ok_or_else(|| HostError::new(format!("program {} does not exist", p.0)))?;
        if prog.kind != kind {
            return err(format!(
                "@{} is a {} program, but {role} must be a {} program",
                prog.name,
                prog.kind.keyword(),
                kind.keyword()
            ));
        }
        Ok(())
    }

    /// Checks that a hit or miss program's payload is the ray type's payload.
    fn payload_matches(&self, p: ProgId, ray_type: u32) -> Result<(), HostError> {
        if ray_type as usize >= self.miss.len() {
            return err(format!(
                "ray type {ray_type} is out of range (the context has {} ray types)",
                self.miss.len()
            ));
        }
        let m = self.module();
        let prog = m.program(p);
        if let Some(rt) = m.ray_types.iter().find(|r| r.index == ray_type) {
            if prog.payload != Some(rt.payload) {
                return err(format!(
                    "@{} takes payload {}, but ray type `{}` ({ray_type}) carries {}",
                    prog.name,
                    prog.payload
                        .map(|s| m.structs[s.index()].name.clone())
                        .unwrap_or_else(|| "none".into()),
                    rt.name,
                    m.structs[rt.payload.index()].name
                ));
            }
        }
        Ok(())
    }

    /// Adds an entry point; returns its index.
    pub fn add_entry(
        &mut self,
        raygen: ProgId,
        exception: Option<ProgId>,
    ) -> Result<usize, HostError> {
        self.program_of_kind(
            raygen,
            ProgramKind::RayGen,
            "an entry's ray generation program",
        )?;
        if let Some(e) = exception {
            self.program_of_kind(e, ProgramKind::Exception, "an entry's exception program")?;
        }
        self.entries.push(Entry { raygen, exception });
        Ok(self.entries.len() - 1)
    }
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    pub fn miss_program(&self, ray_type: u32) -> Option<ProgId> {
        self.miss.get(ray_type as usize).copied().flatten()
    }
    pub fn material(&self, m: MaterialHandle) -> &Material {
        &self.materials[m.index()]
    }
    pub fn instance_count(&self) -> usize {
        self.instances.len()
    }
    pub fn material_count(&self) -> usize {
        self.materials.len()
    }
    pub fn geometry_count(&self) -> usize {
        self.geometries.len()
    }

    pub fn set_miss(&mut self, ray_type: u32, program: Option<ProgId>) -> Result<(), HostError> {
        if let Some(p) = program {
            self.program_of_kind(p, ProgramKind::Miss, "a miss program")?;
            self.payload_matches(p, ray_type)?;
        } else if ray_type as usize >= self.miss.len() {
            return err(format!("ray type {ray_type} is out of range"));
        }
        self.miss[ray_type as usize] = program;
        Ok(())
    }

    fn vars_mut(&mut self, o: Object) -> Result<&mut Vars, HostError> {
        let bad = || HostError::new(format!("{o:?} does not exist"));
        Ok(match o {
            Object::Context => &mut self.vars,
            Object::Program(p) => self.program_vars.get_mut(p.index()).ok_or_else(bad)?,
            Object::Geometry(g) => &mut self.geometries.get_mut(g.index()).ok_or_else(bad)?.vars,
            Object::Instance(i) => &mut self.instances.get_mut(i.index()).ok_or_else(bad)?.vars,
            Object::Material(m) => &mut self.materials.get_mut(m.index()).ok_or_else(bad)?.vars,
            Object::Node(n) => &mut self.nodes.get_mut(n.index()).ok_or_else(bad)?.vars,
        })
    }

    /// Sets a variable (or binds a buffer or texture name) on an object. Types are checked
    /// against the programs' declarations when a launch starts. A program reads the
    /// binding of the most specific object in its scope (see `ir-spec/README.md`): here a
    /// material's value overrides the context's.
    ///
    /// ```
    /// use rtx_host::{Binding, Context, Object, Scalar, Value};
    /// let module = rtx_reader::parse_and_verify("variable gain: f32").unwrap();
    /// let mut ctx = Context::new(module);
    /// let m = ctx.create_material("bright");
    /// ctx.set(Object::Context, "gain", Value::S(Scalar::F32(1.0))).unwrap();
    /// ctx.set(Object::Material(m), "gain", Value::S(Scalar::F32(2.5))).unwrap();
    /// assert_eq!(
    ///     ctx.get(Object::Material(m), "gain"),
    ///     Some(&Binding::Value(Value::S(Scalar::F32(2.5))))
    /// );
    /// ```
    pub fn set(&mut self, o: Object, name: &str, b: impl Into<Binding>) -> Result<(), HostError> {
        let b = b.into();
        match &b {
            Binding::Buffer(h) if h.index() >= self.buffers.len() => {
                return err(format!("buffer {} does not exist", h.0))
            }
            Binding::Texture(h) if h.index() >= self.textures.len() => {
                return err(format!("texture {} does not exist", h.0))
            }
            _ => {}
        }
        self.vars_mut(o)?.insert(name.to_string(), b);
        Ok(())
    }
    pub fn unset(&mut self, o: Object, name: &str) -> Result<Option<Binding>, HostError> {
        Ok(self.vars_mut(o)?.remove(name))
    }
    pub fn get(&self, o: Object, name: &str) -> Option<&Binding> {
        let v = match o {
            Object::Context => &self.vars,
            Object::Program(p) => self.program_vars.get(p.index())?,
            Object::Geometry(g) => &self.geometries.get(g.index())?.vars,
            Object::Instance(i) => &self.instances.get(i.index())?.vars,
            Object::Material(m) => &self.materials.get(m.index())?.vars,
            Object::Node(n) => &self.nodes.get(n.index())?.vars,
        };
        v.get(name)
    }

    /// A zeroed buffer of `size` (1 to 3 dimensions) elements of `elem` (a module type).
    /// Its bytes are little-endian elements, x fastest, read and written through
    /// [`Buffer::map`] and [`Buffer::map_mut`]; a program sees it once it is bound by name.
    ///
    /// ```
    /// use rtx_host::{Context, Object};
    /// use rtx_ir::{ScalarType, Type};
    /// let module = rtx_reader::parse_and_verify("buffer weights: f32, 1d, read").unwrap();
    /// let mut ctx = Context::new(module);
    /// let b = ctx.create_buffer(Type::Scalar(ScalarType::F32), &[3]).unwrap();
    /// ctx.buffer(b).map_mut()[4..8].copy_from_slice(&0.5f32.to_le_bytes());
    /// ctx.set(Object::Context, "weights", b).unwrap();
    /// let bytes = ctx.buffer(b).map();
    /// assert_eq!(f32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]), 0.5);
    /// assert_eq!(ctx.buffer(b).size(), [3, 1, 1]);
    /// ```
    pub fn create_buffer(&mut self, elem: Type, size: &[u32]) -> Result<BufferHandle, HostError> {
        let b = Buffer::new(elem, size, &self.module().structs)?;
        self.buffers.push(b);
        Ok(BufferHandle(self.buffers.len() as u32 - 1))
    }
    pub fn buffer(&self, h: BufferHandle) -> &Buffer {
        &self.buffers[h.index()]
    }
    /// Reads element `index` of a buffer.
    pub fn buffer_get(&self, h: BufferHandle, index: [u32; 3]) -> Result<Value, HostError> {
        let b = &self.buffers[h.index()];
        let off = b.offset(index).ok_or_else(|| {
            HostError::new(format!(
                "index {index:?} is outside buffer {} of size {:?}",
                h.0, b.size
            ))
        })?;
        Ok(b.load(off, &self.module().structs))
    }
    /// Writes element `index` of a buffer; the value must have the element type.
    pub fn buffer_set(&self, h: BufferHandle, index: [u32; 3], v: &Value) -> Result<(), HostError> {
        let b = &self.buffers[h.index()];
        if !rtx_core::value_has_type(v, b.elem, self.module()) {
            return err(format!(
                "buffer {} holds {}, not {}",
                h.0,
                self.module().type_name(b.elem),
                rtx_core::value::display(v)
            ));
        }
        let off = b.offset(index).ok_or_else(|| {
            HostError::new(format!(
                "index {index:?} is outside buffer {} of size {:?}",
                h.0, b.size
            ))
        })?;
        b.store(off, v, &self.module().structs);
        Ok(())
    }

    pub fn create_texture(&mut self, s: TextureSampler) -> Result<TextureHandle, HostError> {
        let b = self.buffers.get(s.buffer.index()).ok_or_else(|| {
            HostError::new(format!(
                "texture over buffer {}, which does not exist",
                s.buffer.0
            ))
        })?;
        let f32_texels = matches!(
            b.elem,
            Type::Scalar(rtx_ir::ScalarType::F32) | Type::Vector(rtx_ir::ScalarType::F32, 2 | 4)
        );
        if !f32_texels {
            return err(format!(
                "a texture samples f32, f32x2 or f32x4 texels, not {}",
                self.module().type_name(b.elem)
            ));
        }
        self.textures.push(s);
        Ok(TextureHandle(self.textures.len() as u32 - 1))
    }
    pub fn texture(&self, h: TextureHandle) -> &TextureSampler {
        &self.textures[h.index()]
    }

    /// Programmable geometry: `primitives` primitives with a bounds and an intersection program.
    pub fn create_geometry(
        &mut self,
        name: &str,
        primitives: u32,
        bounds: ProgId,
        intersection: ProgId,
    ) -> Result<GeometryHandle, HostError> {
        self.program_of_kind(bounds, ProgramKind::Bounds, "a geometry's bounds program")?;
        self.program_of_kind(
            intersection,
            ProgramKind::Intersection,
            "a geometry's intersection program",
        )?;
        self.geometries.push(Geometry {
            name: name.to_string(),
            kind: GeometryKind::Programmable {
                primitives,
                bounds,
                intersection,
            },
            vars: Vars::new(),
        });
        Ok(GeometryHandle(self.geometries.len() as u32 - 1))
    }

    fn check_mesh(name: &str, m: &TriangleMesh) -> Result<(), HostError> {
        let n = m.vertices.len() as u64;
        if let Some((i, t)) = m
            .indices
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&v| v as u64 >= n))
        {
            return err(format!(
                "mesh `{name}`: triangle {i} uses vertex {t:?}, but there are {n} vertices"
            ));
        }
        if let Some(mi) = &m.material_indices {
            if mi.len() != m.indices.len() {
                return err(format!(
                    "mesh `{name}`: {} material indices for {} triangles",
                    mi.len(),
                    m.indices.len()
                ));
            }
        }
        if let Some(n) = &m.normals {
            if n.len() != m.vertices.len() {
                return err(format!(
                    "mesh `{name}`: {} normals for {} vertices",
                    n.len(),
                    m.vertices.len()
                ));
            }
        }
        if let Some(uv) = &m.uvs {
            if uv.len() != m.vertices.len() {
                return err(format!(
                    "mesh `{name}`: {} texture coordinates for {} vertices",
                    uv.len(),
                    m.vertices.len()
                ));
            }
        }
        if let Some(v) = m
            .vertices
            .iter()
            .position(|v| v.iter().any(|x| !x.is_finite()))
        {
            return err(format!(
                "mesh `{name}`: vertex {v} is not finite: {:?}",
                m.vertices[v]
            ));
        }
        Ok(())
    }

    /// Built-in triangle geometry.
    pub fn create_triangles(
        &mut self,
        name: &str,
        mesh: TriangleMesh,
    ) -> Result<GeometryHandle, HostError> {
        Self::check_mesh(name, &mesh)?;
        self.geometries.push(Geometry {
            name: name.to_string(),
            kind: GeometryKind::Triangles(mesh),
            vars: Vars::new(),
        });
        Ok(GeometryHandle(self.geometries.len() as u32 - 1))
    }
    pub fn geometry(&self, g: GeometryHandle) -> &Geometry {
        &self.geometries[g.index()]
    }

    /// The acceleration objects whose GeometryGroups contain `g`.
    fn accels_over(&self, g: GeometryHandle) -> Vec<AccelHandle> {
        self.nodes
            .iter()
            .filter_map(|n| match &n.kind {
                NodeKind::GeometryGroup { children, accel }
                    if children
                        .iter()
                        .any(|i| self.instances[i.index()].geometry == g) =>
                {
                    Some(*accel)
                }
                _ => None,
            })
            .collect()
    }

    /// Moves a triangle mesh's vertices (same count, same triangles): the structures over it
    /// are refitted at the next launch, not rebuilt.
    pub fn update_vertices(
        &mut self,
        g: GeometryHandle,
        vertices: Vec<[f32; 3]>,
    ) -> Result<(), HostError> {
        let geo = &mut self.geometries[g.index()];
        let GeometryKind::Triangles(m) = &mut geo.kind else {
            return err(format!("geometry `{}` is not a triangle mesh", geo.name));
        };
        if vertices.len() != m.vertices.len() {
            return err(format!(
                "geometry `{}`: {} new vertices for {} old ones (use set_triangles to change the mesh)",
                geo.name,
                vertices.len(),
                m.vertices.len()
            ));
        }
        let mut new = m.clone();
        new.vertices = vertices;
        Self::check_mesh(&geo.name, &new)?;
        *m = new;
        for a in self.accels_over(g) {
            let acc = &mut self.accels[a.index()];
            if acc.state == AccelState::Clean {
                acc.state = AccelState::NeedsRefit;
            }
        }
        Ok(())
    }

    /// Replaces a triangle mesh; the structures over it are rebuilt at the next launch.
    pub fn set_triangles(
        &mut self,
        g: GeometryHandle,
        mesh: TriangleMesh,
    ) -> Result<(), HostError> {
        let name = self.geometries[g.index()].name.clone();
        Self::check_mesh(&name, &mesh)?;
        self.geometries[g.index()].kind = GeometryKind::Triangles(mesh);
        for a in self.accels_over(g) {
            self.accels[a.index()].state = AccelState::NeedsBuild;
        }
        Ok(())
    }

    pub fn create_material(&mut self, name: &str) -> MaterialHandle {
        self.materials.push(Material {
            name: name.to_string(),
            programs: vec![(None, None); self.miss.len()],
            vars: Vars::new(),
        });
        MaterialHandle(self.materials.len() as u32 - 1)
    }
    pub fn set_closest_hit(
        &mut self,
        m: MaterialHandle,
        ray_type: u32,
        p: Option<ProgId>,
    ) -> Result<(), HostError> {
        self.set_hit_program(m, ray_type, p, ProgramKind::ClosestHit)
    }
    pub fn set_any_hit(
        &mut self,
        m: MaterialHandle,
        ray_type: u32,
        p: Option<ProgId>,
    ) -> Result<(), HostError> {
        self.set_hit_program(m, ray_type, p, ProgramKind::AnyHit)
    }
    fn set_hit_program(
        &mut self,
        m: MaterialHandle,
        ray_type: u32,
        p: Option<ProgId>,
        kind: ProgramKind,
    ) -> Result<(), HostError> {
        if let Some(p) = p {
            let role = if kind == ProgramKind::AnyHit {
                "an any hit program"
            } else {
                "a closest hit program"
            };
            self.program_of_kind(p, kind, role)?;
            self.payload_matches(p, ray_type)?;
        }
        let slot = self.material_slot(m, ray_type)?;
        match kind {
            ProgramKind::AnyHit => slot.1 = p,
            _ => slot.0 = p,
        }
        Ok(())
    }
    fn material_slot(
        &mut self,
        m: MaterialHandle,
        ray_type: u32,
    ) -> Result<&mut (Option<ProgId>, Option<ProgId>), HostError> {
        let n = self.miss.len();
        let mat = self
            .materials
            .get_mut(m.index())
            .ok_or_else(|| HostError::new(format!("material {} does not exist", m.0)))?;
        mat.programs.get_mut(ray_type as usize).ok_or_else(|| {
            HostError::new(format!(
                "ray type {ray_type} is out of range ({n} ray types)"
            ))
        })
    }

    pub fn create_instance(
        &mut self,
        name: &str,
        geometry: GeometryHandle,
        materials: Vec<MaterialHandle>,
    ) -> Result<InstanceHandle, HostError> {
        if geometry.index() >= self.geometries.len() {
            return err(format!("geometry {} does not exist", geometry.0));
        }
        if let Some(m) = materials.iter().find(|m| m.index() >= self.materials.len()) {
            return err(format!("material {} does not exist", m.0));
        }
        self.instances.push(GeometryInstance {
            name: name.to_string(),
            geometry,
            materials,
            ray_mask: u32::MAX,
            vars: Vars::new(),
        });
        Ok(InstanceHandle(self.instances.len() as u32 - 1))
    }
    pub fn instance(&self, i: InstanceHandle) -> &GeometryInstance {
        &self.instances[i.index()]
    }
    pub fn set_instance_ray_mask(&mut self, i: InstanceHandle, mask: u32) {
        self.instances[i.index()].ray_mask = mask;
        self.graph_changed = true;
    }

    pub fn create_acceleration(&mut self, quality: BuildQuality) -> AccelHandle {
        self.accels.push(Acceleration {
            quality,
            state: AccelState::NeedsBuild,
            built: None,
            prims: Vec::new(),
        });
        AccelHandle(self.accels.len() as u32 - 1)
    }
    pub fn acceleration(&self, a: AccelHandle) -> &Acceleration {
        &self.accels[a.index()]
    }
    /// Marks a structure for a full rebuild at the next launch.
    pub fn mark_dirty(&mut self, a: AccelHandle) {
        self.accels[a.index()].state = AccelState::NeedsBuild;
    }
    /// Asks for a refit (keep the tree, grow the boxes) at the next launch.
    pub fn mark_refit(&mut self, a: AccelHandle) {
        let acc = &mut self.accels[a.index()];
        if acc.state == AccelState::Clean {
            acc.state = AccelState::NeedsRefit;
        }
    }
    pub fn set_quality(&mut self, a: AccelHandle, q: BuildQuality) {
        let acc = &mut self.accels[a.index()];
        acc.quality = q;
        acc.state = AccelState::NeedsBuild;
    }

    /// Every object that binds `name`, with its binding (for the passes' scene facts).
    pub fn bindings_of(&self, name: &str) -> Vec<(Object, &Binding)> {
        let mut objects = vec![Object::Context];
        objects.extend((0..self.program_vars.len()).map(|i| Object::Program(ProgId::new(i))));
        objects
            .extend((0..self.geometries.len() as u32).map(|i| Object::Geometry(GeometryHandle(i))));
        objects
            .extend((0..self.instances.len() as u32).map(|i| Object::Instance(InstanceHandle(i))));
        objects
            .extend((0..self.materials.len() as u32).map(|i| Object::Material(MaterialHandle(i))));
        objects.extend((0..self.nodes.len() as u32).map(|i| Object::Node(NodeHandle(i))));
        objects
            .into_iter()
            .filter_map(|o| self.get(o, name).map(|b| (o, b)))
            .collect()
    }

    /// A readable name for an object, for error messages.
    pub fn describe(&self, o: Object) -> String {
        let named = |kind: &str, name: &str, i: u32| {
            if name.is_empty() {
                format!("{kind} {i}")
            } else {
                format!("{kind} `{name}`")
            }
        };
        match o {
            Object::Context => "the context".into(),
            Object::Program(p) => format!("program @{}", self.module().program(p).name),
            Object::Geometry(g) => named("geometry", &self.geometries[g.index()].name, g.0),
            Object::Instance(i) => named("geometry instance", &self.instances[i.index()].name, i.0),
            Object::Material(m) => named("material", &self.materials[m.index()].name, m.0),
            Object::Node(n) => named("node", &self.nodes[n.index()].name, n.0),
        }
    }
}
