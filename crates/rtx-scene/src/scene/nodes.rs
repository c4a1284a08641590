//! The `[nodes]` table of a scene file: Group, GeometryGroup, Transform and Selector nodes
//! and their matrices.

use super::*;

impl Builder<'_> {
    pub(super) fn node(
        &mut self,
        defs: &BTreeMap<String, NodeDef>,
        name: &str,
        open: &mut Vec<String>,
    ) -> Result<NodeHandle, String> {
        if let Some(&h) = self.nodes.get(name) {
            return Ok(h);
        }
        let key = format!("nodes.{name}");
        if open.iter().any(|n| n == name) {
            return Err(self.err(
                &key,
                format!(
                    "the node graph has a cycle: {} -> {name}",
                    open.join(" -> ")
                ),
            ));
        }
        let n = &defs[name];
        open.push(name.to_string());
        let mut child_nodes =
            |b: &mut Builder, list: &[String], field: &str| -> Result<Vec<NodeHandle>, String> {
                let mut out = Vec::new();
                for (i, c) in list.iter().enumerate() {
                    if !defs.contains_key(c) {
                        return Err(b.err(
                            &format!("{key}.{field}[{i}]"),
                            format!("expected a node of [nodes], found `{c}`"),
                        ));
                    }
                    out.push(b.node(defs, c, open)?);
                }
                Ok(out)
            };
        let accel = |b: &mut Builder| -> Result<AccelHandle, String> {
            match (&n.accel, &n.quality) {
                (Some(a), None) => b.accels.get(a).copied().ok_or_else(|| {
                    b.err(
                        &format!("{key}.accel"),
                        format!("expected an acceleration of [accelerations], found `{a}`"),
                    )
                }),
                (None, q) => {
                    let q = b.quality(&format!("{key}.quality"), q.as_deref().unwrap_or("sah"))?;
                    Ok(b.ctx.create_acceleration(q))
                }
                (Some(_), Some(_)) => Err(b.err(&key, "expected `accel` or `quality`, not both")),
            }
        };
        let h = match n.kind.as_str() {
            "group" => {
                let kids = child_nodes(self, &n.children, "children")?;
                let a = accel(self)?;
                let r = self.ctx.create_group(name, kids, a);
                self.host(&key, r)?
            }
            "geometry_group" => {
                let mut kids = Vec::new();
                for (i, c) in n.children.iter().enumerate() {
                    match self.instances.get(c) {
                        Some(&h) => kids.push(h),
                        None => {
                            return Err(self.err(
                                &format!("{key}.children[{i}]"),
                                format!("expected an instance of [instances], found `{c}`"),
                            ))
                        }
                    }
                }
                let a = accel(self)?;
                let r = self.ctx.create_geometry_group(name, kids, a);
                self.host(&key, r)?
            }
            "transform" => {
                let Some(c) = &n.child else {
                    return Err(self.err(&format!("{key}.child"), "expected the transformed node"));
                };
                let kid = child_nodes(self, std::slice::from_ref(c), "child")?[0];
                let m = self.matrix(&key, n)?;
                let r = self.ctx.create_transform(name, m, Some(kid));
                self.host(&key, r)?
            }
            "selector" => {
                let kids = child_nodes(self, &n.children, "children")?;
                let Some(v) = &n.visit else {
                    return Err(self.err(&format!("{key}.visit"), "expected a visit program"));
                };
                let p = self.program(&format!("{key}.visit"), v)?;
                let r = self.ctx.create_selector(name, kids, p);
                self.host(&key, r)?
            }
            k => {
                return Err(self.err(
                    &format!("{key}.type"),
                    format!(
                    "expected `group`, `geometry_group`, `transform` or `selector`, found `{k}`"
                ),
                ))
            }
        };
        open.pop();
        if let Some(rts) = &n.ray_types {
            let mask = self.mask(&format!("{key}.ray_types"), rts)?;
            self.ctx.set_node_ray_mask(h, mask);
        }
        self.nodes.insert(name.to_string(), h);
        self.variables(&format!("{key}.variables"), Object::Node(h), &n.variables)?;
        Ok(h)
    }

    /// `matrix`, or `scale` then `rotate` then `translate`.
    pub(super) fn matrix(&self, key: &str, n: &NodeDef) -> Result<Matrix, String> {
        let m = if let Some(m) = n.matrix {
            if n.translate.is_some() || n.scale.is_some() || n.rotate.is_some() {
                return Err(self.err(
                    key,
                    "expected `matrix` or `translate`/`scale`/`rotate`, not both",
                ));
            }
            m
        } else {
            let s = match &n.scale {
                None => [1.0; 3],
                Some(v) => match (
                    v.as_float().or(v.as_integer().map(|i| i as f64)),
                    v.as_array(),
                ) {
                    (Some(f), _) => [f; 3],
                    (_, Some(a)) if a.len() == 3 => {
                        let f = |x: &toml::Value| x.as_float().or(x.as_integer().map(|i| i as f64));
                        match (f(&a[0]), f(&a[1]), f(&a[2])) {
                            (Some(x), Some(y), Some(z)) => [x, y, z],
                            _ => {
                                return Err(self.err(
                                    &format!("{key}.scale"),
                                    "expected a number or 3 numbers",
                                ))
                            }
                        }
                    }
                    _ => {
                        return Err(
                            self.err(&format!("{key}.scale"), "expected a number or 3 numbers")
                        )
                    }
                },
            };
            let mut m = [
                [s[0], 0.0, 0.0, 0.0],
                [0.0, s[1], 0.0, 0.0],
                [0.0, 0.0, s[2], 0.0],
            ];
            if let Some([x, y, z, deg]) = n.rotate {
                let len = (x * x + y * y + z * z).sqrt();
                if len == 0.0 {
                    return Err(self.err(&format!("{key}.rotate"), "expected a non-zero axis"));
                }
                let (x, y, z) = (x / len, y / len, z / len);
                let (s, c) = deg.to_radians().sin_cos();
                let t = 1.0 - c;
                let r = [
                    [t * x * x + c, t * x * y - s * z, t * x * z + s * y, 0.0],
                    [t * x * y + s * z, t * y * y + c, t * y * z - s * x, 0.0],
                    [t * x * z - s * y, t * y * z + s * x, t * z * z + c, 0.0],
                ];
                m = rtx_host::compose(&r, &m);
            }
            if let Some(t) = n.translate {
                for i in 0..3 {
                    m[i][3] += t[i];
                }
            }
            m
        };
        Matrix::new(m).map_err(|e| self.err(key, e))
    }
}
