//! OBJ materials (`.mtl`) as scene materials: an instance with `mtl = "TEMPLATE"` gets one
//! material per material of its mesh's library, each with the template's programs and
//! variables, and these variables from the library where the module declares them (with
//! the type it declares):
//!
//! | variable | type | from |
//! |---|---|---|
//! | `Kd` | f32x3 | `Kd` |
//! | `Ks` | f32x3 | `Ks` |
//! | `emission` | f32x3 | `Ke`; when a material has none, an `Ka` above 1 (no surface reflects more than it receives, so such an `Ka` marks an emitter, the convention of the Cornell box data) |
//! | `ior` | f32 | `Ni` (1 when absent) |
//! | `bsdf` | u32 | `illum`: 3 and 5 (mirror reflection) give 1, metal; 4, 6 and 7 (refraction) give 2, dielectric; the others 0, diffuse |

use crate::mesh::MtlMaterial;
use rtx_core::{Scalar, Value};
use rtx_ir::{ScalarType, Type};

/// The BSDF an `illum` model names: 0 diffuse, 1 metal, 2 dielectric.
pub fn bsdf(illum: u8) -> u32 {
    match illum {
        3 | 5 => 1,
        4 | 6 | 7 => 2,
        _ => 0,
    }
}

/// What the material emits: `Ke`, else an `Ka` with a component above 1.
pub fn emission(m: &MtlMaterial) -> [f32; 3] {
    if m.emissive.iter().any(|&x| x != 0.0) {
        m.emissive
    } else if m.ambient.iter().any(|&x| x > 1.0) {
        m.ambient
    } else {
        [0.0; 3]
    }
}

/// The variables of the table above: name, type, value.
pub fn variables(m: &MtlMaterial) -> [(&'static str, Type, Value); 5] {
    let v3 = Type::Vector(ScalarType::F32, 3);
    [
        ("Kd", v3, Value::f32x3(m.diffuse)),
        ("Ks", v3, Value::f32x3(m.specular)),
        ("emission", v3, Value::f32x3(emission(m))),
        (
            "ior",
            Type::Scalar(ScalarType::F32),
            Value::S(Scalar::F32(m.ior)),
        ),
        (
            "bsdf",
            Type::Scalar(ScalarType::U32),
            Value::S(Scalar::U32(bsdf(m.illum))),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(illum: u8, ka: [f32; 3], ke: [f32; 3]) -> MtlMaterial {
        MtlMaterial {
            name: "m".into(),
            diffuse: [0.5; 3],
            specular: [0.0; 3],
            ambient: ka,
            emissive: ke,
            ior: 1.5,
            illum,
        }
    }

    #[test]
    fn emission_is_ke_or_an_ambient_above_one() {
        assert_eq!(emission(&m(2, [0.2; 3], [0.0; 3])), [0.0; 3]);
        assert_eq!(emission(&m(2, [20.0; 3], [0.0; 3])), [20.0; 3]);
        assert_eq!(emission(&m(2, [20.0; 3], [1.0, 2.0, 3.0])), [1.0, 2.0, 3.0]);
        assert_eq!(emission(&m(2, [1.0; 3], [0.0; 3])), [0.0; 3]);
    }

    #[test]
    fn illumination_models_choose_the_bsdf() {
        let got: Vec<u32> = (0..=10).map(bsdf).collect();
        assert_eq!(got, [0, 0, 0, 1, 2, 1, 2, 2, 0, 0, 0]);
    }
}
