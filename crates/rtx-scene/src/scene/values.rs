//! Values from a scene file: `[buffers]` (sizes, contents, files), `[variables]` tables
//! and the TOML values they bind, checked against the module's declared types.

use super::*;

impl Builder<'_> {
    pub(super) fn buffer(
        &mut self,
        name: &str,
        b: &BufferDef,
        launch: [u32; 2],
    ) -> Result<BufferHandle, String> {
        let key = format!("buffers.{name}");
        let m = self.ctx.module();
        let declared = m.find_buffer(name).map(|i| &m.buffers[i.index()]);
        let elem = match (&b.ty, declared, b.field.as_deref()) {
            (Some(t), _, _) => m.parse_type(t).ok_or_else(|| {
                self.err(
                    &format!("{key}.type"),
                    format!("expected an IR type, found `{t}`"),
                )
            })?,
            (None, Some(d), _) => d.elem,
            (None, None, Some("positions")) => Type::Vector(ScalarType::F32, 3),
            (None, None, Some("indices")) => Type::Vector(ScalarType::U32, 3),
            (None, None, _) => {
                return Err(self.err(
                    &format!("{key}.type"),
                    "expected an element type (the module declares no such buffer)",
                ))
            }
        };
        let dims = declared.map(|d| d.dims as usize);
        // Contents: from a mesh, from data, or zero.
        let mut elems: Option<Vec<rtx_core::Value>> = None;
        if let Some(mesh) = &b.mesh {
            let Some(mm) = self.meshes.get(mesh) else {
                return Err(self.err(
                    &format!("{key}.mesh"),
                    format!("expected a mesh of [meshes], found `{mesh}`"),
                ));
            };
            let vals: Vec<rtx_core::Value> = match b.field.as_deref() {
                Some("positions") if elem == Type::Vector(ScalarType::F32, 3) => {
                    mm.vertices.iter().map(|v| rtx_core::Value::f32x3(*v)).collect()
                }
                Some("indices") if elem == Type::Vector(ScalarType::U32, 3) => mm
                    .indices
                    .iter()
                    .map(|t| rtx_core::Value::from_lanes(&t.map(rtx_core::Scalar::U32)))
                    .collect(),
                f => {
                    return Err(self.err(
                        &format!("{key}.field"),
                        format!(
                            "expected `positions` (for f32x3) or `indices` (for u32x3) with a {} buffer, found {}",
                            m.type_name(elem),
                            f.map(|s| format!("`{s}`")).unwrap_or_else(|| "nothing".into())
                        ),
                    ))
                }
            };
            elems = Some(vals);
        } else if let Some(data) = &b.data {
            let mut vals = Vec::with_capacity(data.len());
            for (i, v) in data.iter().enumerate() {
                vals.push(self.value(&format!("{key}.data[{i}]"), elem, v)?);
            }
            elems = Some(vals);
        }
        let size: Vec<u32> = match &b.size {
            Some(toml::Value::String(s)) if s == "launch" => launch.to_vec(),
            Some(toml::Value::Array(a)) if !a.is_empty() && a.len() <= 3 => {
                let mut out = Vec::new();
                for v in a {
                    match v.as_integer() {
                        Some(n) if n >= 0 && n <= u32::MAX as i64 => out.push(n as u32),
                        _ => {
                            return Err(self.err(
                                &format!("{key}.size"),
                                format!("expected element counts, found {v}"),
                            ))
                        }
                    }
                }
                out
            }
            Some(toml::Value::Integer(n)) if *n >= 0 && *n <= u32::MAX as i64 => vec![*n as u32],
            Some(v) => {
                return Err(self.err(
                    &format!("{key}.size"),
                    format!("expected \"launch\" or 1 to 3 element counts, found {v}"),
                ))
            }
            None => match &elems {
                Some(e) => vec![e.len() as u32],
                None => {
                    return Err(self.err(
                        &format!("{key}.size"),
                        "expected a size (or `data` or `mesh` to take it from)",
                    ))
                }
            },
        };
        if let Some(d) = dims {
            if size.len() != d {
                return Err(self.err(
                    &format!("{key}.size"),
                    format!(
                        "the module declares `{name}` with {d} dimensions, the scene gives {}",
                        size.len()
                    ),
                ));
            }
        }
        let r = self.ctx.create_buffer(elem, &size);
        let h = self.host(&key, r)?;
        if let Some(e) = elems {
            let n = self.ctx.buffer(h).len();
            if e.len() != n {
                return Err(self.err(&key, format!("{} elements for a buffer of {n}", e.len())));
            }
            let sz = self.ctx.buffer(h).size();
            for (i, v) in e.iter().enumerate() {
                let i = i as u32;
                let idx = [i % sz[0], i / sz[0] % sz[1], i / (sz[0] * sz[1])];
                let r = self.ctx.buffer_set(h, idx, v);
                self.host(&key, r)?;
            }
        }
        Ok(h)
    }

    pub(super) fn variables(
        &mut self,
        key: &str,
        o: Object,
        vars: &toml::Table,
    ) -> Result<(), String> {
        for (name, v) in vars {
            let k = format!("{key}.{name}");
            let m = self.ctx.module();
            let is_node = m
                .find_var(name)
                .map(|i| m.variables[i.index()].ty == Type::Node);
            let is_ref = m.find_buffer(name).is_some() || m.find_texture(name).is_some();
            if is_node == Some(true) || is_ref {
                self.deferred.push((o, name.clone(), v.clone(), k));
                continue;
            }
            let b = self.binding(&k, name, v, false)?;
            let r = self.ctx.set(o, name, b);
            self.host(&k, r)?;
        }
        Ok(())
    }

    pub(super) fn binding(
        &self,
        key: &str,
        name: &str,
        v: &toml::Value,
        late: bool,
    ) -> Result<Binding, String> {
        let m = self.ctx.module();
        if let Some(i) = m.find_var(name) {
            let ty = m.variables[i.index()].ty;
            if ty == Type::Node {
                debug_assert!(late);
                return match v.as_str().and_then(|s| self.nodes.get(s)) {
                    Some(&h) => Ok(Binding::from(h)),
                    None => Err(self.err(
                        key,
                        format!("expected the name of a node of [nodes], found {v}"),
                    )),
                };
            }
            return Ok(Binding::Value(self.value(key, ty, v)?));
        }
        if m.find_buffer(name).is_some() {
            return match v.as_str().and_then(|s| self.buffers.get(s)) {
                Some(&h) => Ok(Binding::Buffer(h)),
                None => Err(self.err(
                    key,
                    format!("expected the name of a buffer of [buffers], found {v}"),
                )),
            };
        }
        if m.find_texture(name).is_some() {
            return match v.as_str().and_then(|s| self.textures.get(s)) {
                Some(&h) => Ok(Binding::Texture(h)),
                None => Err(self.err(
                    key,
                    format!("expected the name of a texture of [textures], found {v}"),
                )),
            };
        }
        Err(self.err(
            key,
            format!("the module declares no variable, buffer or texture named `{name}`"),
        ))
    }

    /// A TOML value as an IR value of type `ty`.
    pub(super) fn value(
        &self,
        key: &str,
        ty: Type,
        v: &toml::Value,
    ) -> Result<rtx_core::Value, String> {
        use rtx_core::{Scalar, Value};
        let m = self.ctx.module();
        let expected = || self.err(key, format!("expected {}, found {v}", describe_type(m, ty)));
        let scalar = |s: ScalarType, v: &toml::Value| -> Option<Scalar> {
            Some(match (s, v) {
                (ScalarType::Pred, toml::Value::Boolean(b)) => Scalar::Pred(*b),
                (ScalarType::F32, _) => Scalar::F32(num(v)? as f32),
                (ScalarType::F64, _) => Scalar::F64(num(v)?),
                (ScalarType::I32, toml::Value::Integer(i)) => Scalar::I32(i32::try_from(*i).ok()?),
                (ScalarType::U32, toml::Value::Integer(i)) => Scalar::U32(u32::try_from(*i).ok()?),
                (ScalarType::I64, toml::Value::Integer(i)) => Scalar::I64(*i),
                (ScalarType::U64, toml::Value::Integer(i)) => Scalar::U64(u64::try_from(*i).ok()?),
                _ => return None,
            })
        };
        match ty {
            Type::Scalar(s) => scalar(s, v).map(Value::S).ok_or_else(expected),
            Type::Vector(s, n) => {
                let a = v
                    .as_array()
                    .filter(|a| a.len() == n as usize)
                    .ok_or_else(expected)?;
                let lanes: Option<Vec<Scalar>> = a.iter().map(|x| scalar(s, x)).collect();
                Ok(Value::from_lanes(&lanes.ok_or_else(expected)?))
            }
            Type::Struct(id) => {
                let decl = &m.structs[id.index()];
                let t = v.as_table().ok_or_else(expected)?;
                if let Some(k) = t.keys().find(|k| decl.field(k).is_none()) {
                    return Err(self.err(
                        &format!("{key}.{k}"),
                        format!("struct {} has no field `{k}`", decl.name),
                    ));
                }
                let mut fields = Vec::new();
                for f in &decl.fields {
                    let fv = t.get(&f.name).ok_or_else(|| {
                        self.err(
                            key,
                            format!("expected field `{}` of struct {}", f.name, decl.name),
                        )
                    })?;
                    fields.push(self.value(&format!("{key}.{}", f.name), f.ty, fv)?);
                }
                Ok(Value::Struct(fields))
            }
            Type::Node => Err(expected()),
        }
    }
}

fn num(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::String(s) if s == "inf" => Some(f64::INFINITY),
        toml::Value::String(s) if s == "-inf" => Some(f64::NEG_INFINITY),
        _ => None,
    }
}

fn describe_type(m: &rtx_ir::Module, ty: Type) -> String {
    match ty {
        Type::Scalar(ScalarType::Pred) => "a boolean".into(),
        Type::Scalar(s) if s.is_float() => format!("a number ({})", s.name()),
        Type::Scalar(s) => format!("an integer ({})", s.name()),
        Type::Vector(s, n) => format!(
            "an array of {n} {}s ({})",
            if s.is_float() { "number" } else { "integer" },
            m.type_name(ty)
        ),
        Type::Struct(_) => format!("a table of the fields of {}", m.type_name(ty)),
        Type::Node => "the name of a node".into(),
    }
}
