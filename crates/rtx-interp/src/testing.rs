//! A small in-memory [`Host`] for tests, filetests and `rtxc run`: variables by name (with
//! per-instance overrides), zero-initialised or preset buffers, a brute-force "scene" of
//! geometry instances that tests every primitive of every instance, and miss programs.
//!
//! Brute force is deliberate: it is the oracle that BVH traversal is compared with.
//! Node handles: `node(0)` is the whole scene, `node(i + 1)` is instance `i` alone.

use crate::*;
use std::cell::RefCell;
use std::collections::HashMap;

#[derive(Clone, Debug, PartialEq)]
pub struct TestBuffer {
    /// Size per dimension; unused dimensions are 1.
    pub size: [u32; 3],
    pub data: Vec<Value>,
}

impl TestBuffer {
    pub fn zeroed(size: [u32; 3], elem: Type, m: &Module) -> TestBuffer {
        let n = size.iter().map(|s| *s as usize).product();
        TestBuffer {
            size,
            data: vec![Value::zero(elem, &m.structs); n],
        }
    }
    fn offset(&self, i: [u32; 3]) -> usize {
        (i[2] as usize * self.size[1] as usize + i[1] as usize) * self.size[0] as usize
            + i[0] as usize
    }
}

/// (closest hit, any hit) programs of a material for one ray type.
pub type HitPrograms = (Option<ProgId>, Option<ProgId>);

#[derive(Clone, Debug)]
pub struct TestInstance {
    pub intersection: ProgId,
    pub primitives: u32,
    /// Material slots, each with its programs per ray type index.
    pub materials: Vec<HashMap<u32, HitPrograms>>,
    pub transform: Option<Transform>,
    /// Variables set on this instance, overriding the global ones.
    pub variables: HashMap<String, Value>,
}

pub struct TestHost {
    var_names: Vec<String>,
    buffer_names: Vec<String>,
    texture_names: Vec<String>,
    pub variables: HashMap<String, Value>,
    pub buffers: HashMap<String, RefCell<TestBuffer>>,
    pub instances: Vec<TestInstance>,
    pub miss: HashMap<u32, ProgId>,
    pub printed: RefCell<Vec<String>>,
    /// Material bindings per (instance, ray type), built by [`TestHost::finish`].
    bindings: HashMap<(usize, u32), Vec<MaterialBinding>>,
}

impl TestHost {
    pub fn new(m: &Module) -> TestHost {
        TestHost {
            var_names: m.variables.iter().map(|v| v.name.clone()).collect(),
            buffer_names: m.buffers.iter().map(|v| v.name.clone()).collect(),
            texture_names: m.textures.iter().map(|v| v.name.clone()).collect(),
            variables: HashMap::new(),
            buffers: HashMap::new(),
            instances: Vec::new(),
            miss: HashMap::new(),
            printed: RefCell::new(Vec::new()),
            bindings: HashMap::new(),
        }
    }

    /// Creates every declared buffer that was not given, zeroed with `default_size`.
    pub fn add_buffer(&mut self, name: &str, buf: TestBuffer) {
        self.buffers.insert(name.to_string(), RefCell::new(buf));
    }

    /// Resolves material bindings; call after the instances are complete.
    pub fn finish(&mut self) {
        self.bindings.clear();
        for (i, inst) in self.instances.iter().enumerate() {
            let mut types: Vec<u32> = inst
                .materials
                .iter()
                .flat_map(|m| m.keys().copied())
                .collect();
            types.sort();
            types.dedup();
            for rt in types {
                let b = inst
                    .materials
                    .iter()
                    .enumerate()
                    .map(|(mi, slots)| {
                        let (ch, ah) = slots.get(&rt).copied().unwrap_or((None, None));
                        MaterialBinding {
                            material: mi as u32,
                            closest_hit: ch,
                            any_hit: ah,
                        }
                    })
                    .collect();
                self.bindings.insert((i, rt), b);
            }
        }
    }

    fn buffer(&self, b: BufferId) -> Result<&RefCell<TestBuffer>, String> {
        let name = &self.buffer_names[b.index()];
        self.buffers
            .get(name)
            .ok_or_else(|| format!("buffer `{name}` is not bound"))
    }
}

const NO_MATERIALS: &[MaterialBinding] = &[];

impl Host for TestHost {
    fn variable(&self, _program: ProgId, scope: &Scope, var: VarId) -> Result<Value, String> {
        let name = &self.var_names[var.index()];
        if let Some(gi) = scope.geometry_instance {
            if let Some(v) = self
                .instances
                .get(gi as usize)
                .and_then(|i| i.variables.get(name))
            {
                return Ok(v.clone());
            }
        }
        self.variables.get(name).cloned().ok_or_else(|| {
            format!("variable `{name}` is not set (searched: geometry instance, context)")
        })
    }

    fn buffer_size(&self, _: ProgId, _: &Scope, b: BufferId) -> Result<[u32; 3], String> {
        Ok(self.buffer(b)?.borrow().size)
    }

    fn buffer_load(&self, _: ProgId, _: &Scope, b: BufferId, i: [u32; 3]) -> Result<Value, String> {
        let buf = self.buffer(b)?.borrow();
        Ok(buf.data[buf.offset(i)].clone())
    }

    fn buffer_update(
        &self,
        _: ProgId,
        _: &Scope,
        b: BufferId,
        i: [u32; 3],
        f: &mut dyn FnMut(&Value) -> Value,
    ) -> Result<Value, String> {
        let mut buf = self.buffer(b)?.borrow_mut();
        let o = buf.offset(i);
        let old = buf.data[o].clone();
        buf.data[o] = f(&old);
        Ok(old)
    }

    fn texture(
        &self,
        _: ProgId,
        _: &Scope,
        t: TextureId,
        coord: [f32; 3],
    ) -> Result<Value, String> {
        // Nearest sampling with wrap over a buffer of the texture's name, normalized coordinates.
        let name = &self.texture_names[t.index()];
        let buf = self
            .buffers
            .get(name)
            .ok_or_else(|| format!("texture `{name}` is not bound"))?
            .borrow();
        let mut idx = [0u32; 3];
        for d in 0..3 {
            let s = buf.size[d].max(1) as f32;
            let x = (coord[d] - coord[d].floor()) * s;
            idx[d] = (x as u32).min(buf.size[d] - 1);
        }
        Ok(buf.data[buf.offset(idx)].clone())
    }

    fn traverse(&self, node: u32, ray: &Ray, tr: &mut Traversal) -> Result<Flow, Trap> {
        if !ray.can_hit() {
            return Ok(Flow::Continue);
        }
        let ray_type = ray.ray_type;
        for (i, inst) in self.instances.iter().enumerate() {
            if node != 0 && node as usize != i + 1 {
                continue;
            }
            let materials = self
                .bindings
                .get(&(i, ray_type))
                .map_or(NO_MATERIALS, |v| v.as_slice());
            for p in 0..inst.primitives {
                let c = Candidate {
                    intersection: inst.intersection,
                    primitive: p,
                    scope: Scope {
                        geometry_instance: Some(i as u32),
                        geometry: Some(i as u32),
                        material: None,
                        node: Some(node),
                    },
                    materials,
                    transform: inst.transform,
                };
                if tr.candidate(c)? == Flow::Terminate {
                    return Ok(Flow::Terminate);
                }
            }
        }
        Ok(Flow::Continue)
    }

    fn miss_program(&self, ray_type: u32) -> Option<ProgId> {
        self.miss.get(&ray_type).copied()
    }

    fn print(&self, line: &str) {
        self.printed.borrow_mut().push(line.to_string());
    }
}
