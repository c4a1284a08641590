//! The module's declarations: structs (their shapes, and no struct inside itself), ray
//! types, variables, attributes, buffers and textures, and program headers.

use super::*;

impl Verifier<'_> {
    pub(super) fn declarations(&mut self) {
        let m = self.m;
        fn dups<'n>(
            names: impl Iterator<Item = (&'n str, Span)>,
            what: &str,
            errs: &mut Vec<VerifierError>,
        ) {
            let mut seen: HashMap<&str, ()> = HashMap::new();
            for (n, span) in names {
                if seen.insert(n, ()).is_some() {
                    errs.push(VerifierError {
                        span,
                        message: format!("{what} `{n}` is declared twice"),
                        note: None,
                    });
                }
            }
        }
        let mut errs = Vec::new();
        dups(
            m.structs.iter().map(|d| (d.name.as_str(), d.span)),
            "struct",
            &mut errs,
        );
        dups(
            m.ray_types.iter().map(|d| (d.name.as_str(), d.span)),
            "ray type",
            &mut errs,
        );
        dups(
            m.attributes.iter().map(|d| (d.name.as_str(), d.span)),
            "attribute",
            &mut errs,
        );
        dups(
            m.programs.iter().map(|d| (d.name.as_str(), d.span)),
            "program",
            &mut errs,
        );
        dups(
            m.variables
                .iter()
                .map(|d| (d.name.as_str(), d.span))
                .chain(m.buffers.iter().map(|d| (d.name.as_str(), d.span)))
                .chain(m.textures.iter().map(|d| (d.name.as_str(), d.span))),
            "variable",
            &mut errs,
        );
        self.errors.extend(errs);
        let mut indices = HashMap::new();
        for r in &m.ray_types {
            if let Some(other) = indices.insert(r.index, &r.name) {
                self.err(
                    r.span,
                    format!(
                        "ray type `{}` reuses index {} of `{other}`",
                        r.name, r.index
                    ),
                );
            }
            if r.payload.index() >= m.structs.len() {
                self.err(r.span, "ray type payload is not a struct");
            }
            if r.index >= crate::limits::MAX_RAY_TYPES {
                self.err(
                    r.span,
                    format!(
                        "ray type `{}` has index {}; indices are below {}",
                        r.name,
                        r.index,
                        crate::limits::MAX_RAY_TYPES
                    ),
                );
            }
        }
        for s in &m.structs {
            if s.fields.is_empty() {
                self.err(s.span, format!("struct `{}` has no fields", s.name));
            }
            let mut seen = HashMap::new();
            for f in &s.fields {
                if seen.insert(&f.name, ()).is_some() {
                    self.err(
                        s.span,
                        format!("struct `{}` has two fields named `{}`", s.name, f.name),
                    );
                }
                if !self.type_ok(f.ty) {
                    self.err(s.span, format!("field `{}` has an undeclared type", f.name));
                }
            }
        }
        self.structs_ok = self.struct_shapes();
        for b in &m.buffers {
            if !(1..=3).contains(&b.dims) {
                self.err(
                    b.span,
                    format!(
                        "buffer `{}` has {} dimensions; 1 to 3 are allowed",
                        b.name, b.dims
                    ),
                );
            }
            if b.elem == Type::Node || !self.type_ok(b.elem) {
                self.err(
                    b.span,
                    format!("buffer `{}` cannot hold `{}`", b.name, self.ty(b.elem)),
                );
            }
        }
        for t in &m.textures {
            if !(1..=3).contains(&t.dims) {
                self.err(
                    t.span,
                    format!(
                        "texture `{}` has {} dimensions; 1 to 3 are allowed",
                        t.name, t.dims
                    ),
                );
            }
            if !matches!(
                t.elem,
                Type::Scalar(ScalarType::F32) | Type::Vector(ScalarType::F32, 2 | 4)
            ) {
                self.err(
                    t.span,
                    format!(
                        "texture `{}` must hold f32, f32x2 or f32x4, not `{}`",
                        t.name,
                        self.ty(t.elem)
                    ),
                );
            }
        }
    }

    /// Checks that no struct contains itself and that each stays within the limits of
    /// `crate::limits` (fields, nesting depth, bytes), in time linear in the declarations:
    /// an iterative depth-first walk (no native recursion on a chain of 10^6 structs) that
    /// sizes each struct once (no exponential walk over a DAG of structs).
    pub(super) fn struct_shapes(&mut self) -> bool {
        use crate::limits::{MAX_STRUCT_BYTES, MAX_STRUCT_DEPTH, MAX_STRUCT_FIELDS};
        let m = self.m;
        let n = m.structs.len();
        // Per struct: 0 unvisited, 1 on the walk's path, 2 sized.
        let mut state = vec![0u8; n];
        let mut size = vec![0u64; n];
        let mut depth = vec![0usize; n];
        let mut cyclic = vec![false; n];
        let inner = |i: usize, f: usize| match m.structs[i].fields[f].ty {
            Type::Struct(id) if id.index() < n => Some(id.index()),
            _ => None,
        };
        for root in 0..n {
            if state[root] != 0 {
                continue;
            }
            // (struct, next field to look at)
            let mut path = vec![(root, 0usize)];
            state[root] = 1;
            while let Some(&(i, k)) = path.last() {
                if k < m.structs[i].fields.len() {
                    path.last_mut().unwrap().1 += 1;
                    if let Some(j) = inner(i, k) {
                        match state[j] {
                            0 => {
                                state[j] = 1;
                                path.push((j, 0));
                            }
                            1 => {
                                // A back edge: every struct on the path from `j` is on a cycle.
                                let from = path.iter().rposition(|&(p, _)| p == j).unwrap_or(0);
                                for &(p, _) in &path[from..] {
                                    cyclic[p] = true;
                                }
                            }
                            _ => {}
                        }
                    }
                    continue;
                }
                path.pop();
                state[i] = 2;
                let (mut bytes, mut d) = (0u64, 1usize);
                for f in &m.structs[i].fields {
                    match f.ty {
                        Type::Struct(id) if id.index() < n => {
                            bytes = bytes.saturating_add(size[id.index()]);
                            d = d.max(depth[id.index()].saturating_add(1));
                        }
                        ty => bytes = bytes.saturating_add(typing::frame_size(m, ty) as u64),
                    }
                }
                size[i] = bytes;
                depth[i] = d;
            }
        }
        let errors = self.errors.len();
        for (i, s) in m.structs.iter().enumerate() {
            let name = &s.name;
            if cyclic[i] {
                self.err(s.span, format!("struct `{name}` contains itself"));
            } else if s.fields.len() > MAX_STRUCT_FIELDS {
                self.err(
                    s.span,
                    format!(
                        "struct `{name}` has {} fields, more than the limit of {MAX_STRUCT_FIELDS}",
                        s.fields.len()
                    ),
                );
            } else if depth[i] > MAX_STRUCT_DEPTH {
                self.err(
                    s.span,
                    format!(
                        "struct `{name}` nests structs {} deep, deeper than the limit of {MAX_STRUCT_DEPTH}",
                        depth[i]
                    ),
                );
            } else if size[i] > MAX_STRUCT_BYTES as u64 {
                self.err(
                    s.span,
                    format!(
                        "struct `{name}` takes {} bytes, more than the limit of {MAX_STRUCT_BYTES}",
                        size[i]
                    ),
                );
            }
        }
        self.errors.len() == errors
    }
}
