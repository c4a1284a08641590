//! The affine transforms of Transform nodes: a matrix with its inverse, and their product.

use crate::HostError;

/// An affine 3x4 row-major matrix (object to parent) and its inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Matrix {
    pub forward: [[f64; 4]; 3],
    pub inverse: [[f64; 4]; 3],
}

impl Matrix {
    pub const IDENTITY: Matrix = Matrix {
        forward: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ],
        inverse: [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ],
    };

    /// The matrix and its inverse; an error when it is singular or not finite.
    pub fn new(m: [[f64; 4]; 3]) -> Result<Matrix, HostError> {
        let inverse = invert(&m).ok_or_else(|| {
            HostError::new(format!(
                "the transform matrix {m:?} is singular or not finite"
            ))
        })?;
        Ok(Matrix {
            forward: m,
            inverse,
        })
    }
    pub fn translation(t: [f64; 3]) -> Matrix {
        Matrix::new([
            [1.0, 0.0, 0.0, t[0]],
            [0.0, 1.0, 0.0, t[1]],
            [0.0, 0.0, 1.0, t[2]],
        ])
        .unwrap()
    }
}

/// `a * b` for affine 3x4 matrices.
pub fn compose(a: &[[f64; 4]; 3], b: &[[f64; 4]; 3]) -> [[f64; 4]; 3] {
    let mut r = [[0.0; 4]; 3];
    for i in 0..3 {
        for j in 0..4 {
            let mut acc = if j == 3 { a[i][3] } else { 0.0 };
            for k in 0..3 {
                acc += a[i][k] * b[k][j];
            }
            r[i][j] = acc;
        }
    }
    r
}

fn invert(m: &[[f64; 4]; 3]) -> Option<[[f64; 4]; 3]> {
    let a = |i: usize, j: usize| m[i][j];
    let c00 = a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1);
    let c01 = a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2);
    let c02 = a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0);
    let det = a(0, 0) * c00 + a(0, 1) * c01 + a(0, 2) * c02;
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv_det = 1.0 / det;
    let mut l = [[0.0; 3]; 3];
    l[0][0] = c00 * inv_det;
    l[0][1] = (a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2)) * inv_det;
    l[0][2] = (a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1)) * inv_det;
    l[1][0] = c01 * inv_det;
    l[1][1] = (a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0)) * inv_det;
    l[1][2] = (a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2)) * inv_det;
    l[2][0] = c02 * inv_det;
    l[2][1] = (a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1)) * inv_det;
    l[2][2] = (a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0)) * inv_det;
    let mut r = [[0.0; 4]; 3];
    for i in 0..3 {
        r[i][..3].copy_from_slice(&l[i]);
        r[i][3] = -(l[i][0] * m[0][3] + l[i][1] * m[1][3] + l[i][2] * m[2][3]);
    }
    if r.iter().flatten().all(|x| x.is_finite()) {
        Some(r)
    } else {
        None
    }
}
