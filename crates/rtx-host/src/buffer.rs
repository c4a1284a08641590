//! Buffers and texture samplers.
//!
//! A buffer holds elements of one IR type in a packed little-endian layout: scalars at their
//! natural size (`pred` as one byte, `node` as a u32 handle), vectors as consecutive lanes
//! and structs as consecutive fields, with no padding. The layout is what the host maps, so
//! it is the layout a Rust program writes with `to_le_bytes`, and what a backend reads.

use crate::HostError;
use rtx_core::{Scalar, Value};
use rtx_ir::{ScalarType, StructDecl, Type};
use std::sync::RwLock;

/// The size in bytes of one value of `ty` in buffer layout.
pub fn type_size(ty: Type, structs: &[StructDecl]) -> usize {
    match ty {
        Type::Scalar(s) => scalar_size(s),
        Type::Vector(s, n) => scalar_size(s) * n as usize,
        Type::Node => 4,
        Type::Struct(id) => structs[id.index()]
            .fields
            .iter()
            .map(|f| type_size(f.ty, structs))
            .sum(),
    }
}

fn scalar_size(s: ScalarType) -> usize {
    match s {
        ScalarType::Pred => 1,
        ScalarType::I32 | ScalarType::U32 | ScalarType::F32 => 4,
        ScalarType::I64 | ScalarType::U64 | ScalarType::F64 => 8,
    }
}

fn read_scalar(s: ScalarType, b: &[u8]) -> Scalar {
    let n = scalar_size(s);
    let mut w = [0u8; 8];
    w[..n].copy_from_slice(&b[..n]);
    Scalar::from_bits(s, u64::from_le_bytes(w))
}

/// Decodes one value of `ty` from the start of `b`.
pub fn decode(b: &[u8], ty: Type, structs: &[StructDecl]) -> Value {
    match ty {
        Type::Scalar(s) => Value::S(read_scalar(s, b)),
        Type::Vector(s, n) => {
            let k = scalar_size(s);
            let lanes: Vec<Scalar> = (0..n as usize)
                .map(|i| read_scalar(s, &b[i * k..]))
                .collect();
            Value::from_lanes(&lanes)
        }
        Type::Node => Value::Node(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        Type::Struct(id) => {
            let mut off = 0;
            let fields = structs[id.index()]
                .fields
                .iter()
                .map(|f| {
                    let v = decode(&b[off..], f.ty, structs);
                    off += type_size(f.ty, structs);
                    v
                })
                .collect();
            Value::Struct(fields)
        }
    }
}

/// Encodes `v` (which must have type `ty`) at the start of `out`.
pub fn encode(v: &Value, ty: Type, structs: &[StructDecl], out: &mut [u8]) {
    match (ty, v) {
        (Type::Scalar(_) | Type::Vector(..), _) => {
            let mut off = 0;
            for s in v.lanes() {
                let n = scalar_size(s.ty());
                out[off..off + n].copy_from_slice(&s.bits().to_le_bytes()[..n]);
                off += n;
            }
        }
        (Type::Node, Value::Node(n)) => out[..4].copy_from_slice(&n.to_le_bytes()),
        (Type::Struct(id), Value::Struct(fields)) => {
            let mut off = 0;
            for (f, fv) in structs[id.index()].fields.iter().zip(fields) {
                encode(fv, f.ty, structs, &mut out[off..]);
                off += type_size(f.ty, structs);
            }
        }
        _ => unreachable!("encode: the caller checked the value's type"),
    }
}

/// A buffer of 1 to 3 dimensions. The contents sit behind a lock so that a launch can write
/// while other launch indices read; the host maps it between launches.
pub struct Buffer {
    pub(crate) elem: Type,
    pub(crate) elem_size: usize,
    /// Size per dimension; unused dimensions are 1.
    pub(crate) size: [u32; 3],
    pub(crate) dims: u8,
    pub(crate) data: RwLock<Vec<u8>>,
}

impl Buffer {
    pub(crate) fn new(
        elem: Type,
        size: &[u32],
        structs: &[StructDecl],
    ) -> Result<Buffer, HostError> {
        if size.is_empty() || size.len() > 3 {
            return Err(HostError::new(format!(
                "a buffer has 1 to 3 dimensions, not {}",
                size.len()
            )));
        }
        let mut s = [1u32; 3];
        s[..size.len()].copy_from_slice(size);
        let elem_size = type_size(elem, structs);
        let count = s.iter().try_fold(1u64, |a, &d| a.checked_mul(d as u64));
        let bytes = count.and_then(|c| c.checked_mul(elem_size as u64));
        match bytes {
            Some(b) if b <= (1u64 << 34) => Ok(Buffer {
                elem,
                elem_size,
                size: s,
                dims: size.len() as u8,
                data: RwLock::new(vec![0; b as usize]),
            }),
            _ => Err(HostError::new(format!(
                "a buffer of {size:?} elements of {elem_size} bytes is larger than 16 GiB"
            ))),
        }
    }

    pub fn element_type(&self) -> Type {
        self.elem
    }
    pub fn size(&self) -> [u32; 3] {
        self.size
    }
    pub fn dimensions(&self) -> u8 {
        self.dims
    }
    pub fn len(&self) -> usize {
        self.size.iter().map(|&d| d as usize).product()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn element_size(&self) -> usize {
        self.elem_size
    }

    /// The linear element offset of an index, or `None` when it is out of range.
    pub fn offset(&self, i: [u32; 3]) -> Option<usize> {
        if (0..3).any(|d| i[d] >= self.size[d]) {
            return None;
        }
        Some(
            (i[2] as usize * self.size[1] as usize + i[1] as usize) * self.size[0] as usize
                + i[0] as usize,
        )
    }

    /// Maps the contents for reading (packed layout, see the module docs).
    pub fn map(&self) -> std::sync::RwLockReadGuard<'_, Vec<u8>> {
        self.data.read().unwrap_or_else(|e| e.into_inner())
    }
    /// Maps the contents for writing.
    pub fn map_mut(&self) -> std::sync::RwLockWriteGuard<'_, Vec<u8>> {
        self.data.write().unwrap_or_else(|e| e.into_inner())
    }

    /// Reads the whole buffer as f32 lanes (for buffers whose element is f32-only).
    pub fn to_f32s(&self) -> Vec<f32> {
        self.map()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }
    /// Replaces the contents with f32 lanes; the count must match the buffer's byte size.
    pub fn write_f32s(&self, v: &[f32]) -> Result<(), HostError> {
        self.write_words(v.iter().map(|x| x.to_le_bytes()), v.len())
    }
    /// Replaces the contents with u32 lanes; the count must match the buffer's byte size.
    pub fn write_u32s(&self, v: &[u32]) -> Result<(), HostError> {
        self.write_words(v.iter().map(|x| x.to_le_bytes()), v.len())
    }
    fn write_words(&self, words: impl Iterator<Item = [u8; 4]>, n: usize) -> Result<(), HostError> {
        let mut d = self.map_mut();
        if n * 4 != d.len() {
            return Err(HostError::new(format!(
                "the buffer holds {} bytes, the data {} bytes",
                d.len(),
                n * 4
            )));
        }
        for (c, w) in d.chunks_exact_mut(4).zip(words) {
            c.copy_from_slice(&w);
        }
        Ok(())
    }

    /// Element `i` (an offset from [`Buffer::offset`]).
    pub fn load(&self, i: usize, structs: &[StructDecl]) -> Value {
        let d = self.map();
        decode(&d[i * self.elem_size..], self.elem, structs)
    }
    /// Replaces element `i` with `f` of it under one write lock (so atomics are atomic);
    /// returns the old value.
    pub fn update(
        &self,
        i: usize,
        structs: &[StructDecl],
        f: &mut dyn FnMut(&Value) -> Value,
    ) -> Value {
        let mut d = self.map_mut();
        let at = i * self.elem_size;
        let old = decode(&d[at..], self.elem, structs);
        let new = f(&old);
        encode(&new, self.elem, structs, &mut d[at..]);
        old
    }
    pub(crate) fn store(&self, i: usize, v: &Value, structs: &[StructDecl]) {
        let mut d = self.map_mut();
        encode(v, self.elem, structs, &mut d[i * self.elem_size..]);
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filter {
    Nearest,
    Linear,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    Repeat,
    Clamp,
    Mirror,
}

/// A texture sampler over a buffer of `f32`, `f32x2` or `f32x4` texels.
#[derive(Clone, Debug)]
pub struct TextureSampler {
    pub buffer: crate::BufferHandle,
    pub filter: Filter,
    /// Per dimension.
    pub wrap: [Wrap; 3],
    /// Coordinates in [0, 1] across the texture (true) or in texels (false).
    pub normalized: bool,
}

impl TextureSampler {
    pub fn new(buffer: crate::BufferHandle) -> TextureSampler {
        TextureSampler {
            buffer,
            filter: Filter::Linear,
            wrap: [Wrap::Repeat; 3],
            normalized: true,
        }
    }
}

fn wrap_index(i: i64, n: u32, w: Wrap) -> u32 {
    let n = n as i64;
    let r = match w {
        Wrap::Clamp => i.clamp(0, n - 1),
        Wrap::Repeat => i.rem_euclid(n),
        Wrap::Mirror => {
            let p = i.rem_euclid(2 * n);
            if p < n {
                p
            } else {
                2 * n - 1 - p
            }
        }
    };
    r as u32
}

/// Samples `buf` through `s` at `coord` (unused dimensions ignored). Texel centres sit at
/// half-integer texel coordinates, as in OpenGL and Vulkan.
pub fn sample(s: &TextureSampler, buf: &Buffer, coord: [f32; 3]) -> Value {
    let lanes = match buf.elem {
        Type::Vector(_, n) => n as usize,
        _ => 1,
    };
    let data = buf.map();
    let texel = |idx: [u32; 3]| -> [f32; 4] {
        let off = buf.offset(idx).unwrap_or(0) * buf.elem_size;
        let mut out = [0f32; 4];
        for (l, o) in out.iter_mut().enumerate().take(lanes) {
            let b = &data[off + 4 * l..off + 4 * l + 4];
            *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        out
    };
    let dims = buf.dims as usize;
    let mut pos = [0f32; 3];
    for d in 0..dims {
        let c = if coord[d].is_finite() { coord[d] } else { 0.0 };
        pos[d] = if s.normalized {
            c * buf.size[d] as f32
        } else {
            c
        };
    }
    let result = match s.filter {
        Filter::Nearest => {
            let mut idx = [0u32; 3];
            for d in 0..dims {
                idx[d] = wrap_index(pos[d].floor() as i64, buf.size[d], s.wrap[d]);
            }
            texel(idx)
        }
        Filter::Linear => {
            // Blend the 2^dims texels around the point, weights by distance to centres.
            let mut base = [0i64; 3];
            let mut frac = [0f32; 3];
            for d in 0..dims {
                let p = pos[d] - 0.5;
                let f = p.floor();
                base[d] = f as i64;
                frac[d] = p - f;
            }
            let mut acc = [0f32; 4];
            for corner in 0..(1u32 << dims) {
                let mut w = 1.0f32;
                let mut idx = [0u32; 3];
                for d in 0..dims {
                    let hi = (corner >> d) & 1 == 1;
                    w *= if hi { frac[d] } else { 1.0 - frac[d] };
                    idx[d] = wrap_index(base[d] + hi as i64, buf.size[d], s.wrap[d]);
                }
                let t = texel(idx);
                for l in 0..lanes {
                    acc[l] += w * t[l];
                }
            }
            acc
        }
    };
    if lanes == 1 {
        Value::S(Scalar::F32(result[0]))
    } else {
        Value::from_lanes(
            &result[..lanes]
                .iter()
                .map(|x| Scalar::F32(*x))
                .collect::<Vec<_>>(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_modes() {
        assert_eq!(wrap_index(-1, 4, Wrap::Repeat), 3);
        assert_eq!(wrap_index(5, 4, Wrap::Repeat), 1);
        assert_eq!(wrap_index(-1, 4, Wrap::Clamp), 0);
        assert_eq!(wrap_index(9, 4, Wrap::Clamp), 3);
        assert_eq!(wrap_index(4, 4, Wrap::Mirror), 3);
        assert_eq!(wrap_index(-1, 4, Wrap::Mirror), 0);
        assert_eq!(wrap_index(7, 4, Wrap::Mirror), 0);
        assert_eq!(wrap_index(8, 4, Wrap::Mirror), 0);
    }

    #[test]
    fn round_trip_struct_layout() {
        use rtx_ir::{StructDecl, StructField, StructId};
        let structs = vec![StructDecl {
            name: "S".into(),
            fields: vec![
                StructField {
                    name: "a".into(),
                    ty: Type::Vector(ScalarType::F32, 3),
                },
                StructField {
                    name: "b".into(),
                    ty: Type::Scalar(ScalarType::U64),
                },
                StructField {
                    name: "c".into(),
                    ty: Type::Scalar(ScalarType::Pred),
                },
            ],
            span: Default::default(),
        }];
        let ty = Type::Struct(StructId::new(0));
        assert_eq!(type_size(ty, &structs), 21);
        let v = Value::Struct(vec![
            Value::f32x3([1.0, -2.5, 3.0]),
            Value::S(Scalar::U64(1 << 40)),
            Value::S(Scalar::Pred(true)),
        ]);
        let mut b = vec![0u8; 21];
        encode(&v, ty, &structs, &mut b);
        assert_eq!(decode(&b, ty, &structs), v);
        assert_eq!(&b[0..4], &1.0f32.to_le_bytes());
    }
}
