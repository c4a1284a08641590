//! Rays, boxes and affine transforms, and how a ray is carried into an object's space.

use rtx_ir::ScalarType;

/// A bounding box: (min, max) corners.
pub type Aabb = ([f32; 3], [f32; 3]);

/// An affine transform: object to world as a 3x4 row-major matrix, and its inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    pub object_to_world: [[f64; 4]; 3],
    pub world_to_object: [[f64; 4]; 3],
}

impl Transform {
    pub const IDENTITY: Transform = Transform {
        object_to_world: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ],
        world_to_object: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ],
    };
}

/// A ray. f32 rays keep f32-representable values and are transformed in f32.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: [f64; 3],
    pub direction: [f64; 3],
    pub tmin: f64,
    pub tmax: f64,
    pub ray_type: u32,
    pub precision: ScalarType,
}

impl Ray {
    /// Whether the ray can hit anything: a NaN in its origin, direction, `tmin` or `tmax`
    /// makes every distance NaN, so it hits nothing and its miss program runs (the rule of
    /// `ir-spec/README.md`, in one place for every traversal).
    pub fn can_hit(&self) -> bool {
        !(self
            .origin
            .iter()
            .chain(&self.direction)
            .any(|x| x.is_nan())
            || self.tmin.is_nan()
            || self.tmax.is_nan())
    }
}

/// The ray in the object space of `t`: f32 rays in f32, f64 rays in f64 (the host's
/// traversal and the interpreter must transform identically).
pub fn transform_ray(r: &Ray, t: &Transform) -> Ray {
    let m = &t.world_to_object;
    let mut out = *r;
    if r.precision == ScalarType::F32 {
        let o = r.origin.map(|x| x as f32);
        let d = r.direction.map(|x| x as f32);
        out.origin = apply_f32(m, o, true).map(|x| x as f64);
        out.direction = apply_f32(m, d, false).map(|x| x as f64);
    } else {
        out.origin = apply_f64(m, r.origin, true);
        out.direction = apply_f64(m, r.direction, false);
    }
    out
}

/// `m * (v, w)` for a 3x4 matrix, each row summed left to right with one rounding per step.
pub fn apply_f32(m: &[[f64; 4]; 3], v: [f32; 3], point: bool) -> [f32; 3] {
    let mut out = [0f32; 3];
    for (i, row) in m.iter().enumerate() {
        let r = row.map(|x| x as f32);
        let mut acc = r[0] * v[0] + r[1] * v[1] + r[2] * v[2];
        if point {
            acc += r[3];
        }
        out[i] = acc;
    }
    out
}

/// [`apply_f32`] in f64.
pub fn apply_f64(m: &[[f64; 4]; 3], v: [f64; 3], point: bool) -> [f64; 3] {
    let mut out = [0f64; 3];
    for (i, row) in m.iter().enumerate() {
        let mut acc = row[0] * v[0] + row[1] * v[1] + row[2] * v[2];
        if point {
            acc += row[3];
        }
        out[i] = acc;
    }
    out
}

/// The transpose of the linear (3x3) part, translation zero: normals transform by the
/// transpose of the inverse.
pub fn transpose_linear(m: &[[f64; 4]; 3]) -> [[f64; 4]; 3] {
    let mut t = [[0.0; 4]; 3];
    for (i, row) in t.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().take(3).enumerate() {
            *x = m[j][i];
        }
    }
    t
}
