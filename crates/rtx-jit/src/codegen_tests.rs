//! Unit tests of the code generator's static decisions (mutation testing found these
//! unguarded: a wrong answer there only costs speed, or is applied by a path the
//! differential tests do not reach).

use super::*;

const MODULE: &str = r#"
struct P {
    c: f32x3,
    n: u32,
    hit: pred,
    far: f64,
}

ray_type shadow = 0, P

any_hit @shadow payload P {
entry:
    st.payload.f32x3 c, <0.0, 0.125, -2.0>
    st.payload.u32 n, 7
    terminate_ray
}

any_hit @only_terminates payload P {
entry:
    terminate_ray
}

any_hit @ignores payload P {
entry:
    st.payload.u32 n, 7
    ignore_intersection
}

any_hit @stores_a_register payload P {
    reg %x: u32
entry:
    %x = add.u32 3, 4
    st.payload.u32 n, %x
    terminate_ray
}

any_hit @stores_a_pred payload P {
entry:
    st.payload.pred hit, true
    terminate_ray
}

any_hit @stores_an_f64 payload P {
entry:
    st.payload.f64 far, 1.0
    terminate_ray
}

any_hit @two_blocks payload P {
entry:
    bra next
next:
    st.payload.u32 n, 7
    terminate_ray
}

closest_hit @not_any_hit payload P {
entry:
    st.payload.u32 n, 7
    ret
}
"#;

fn module() -> Module {
    rtx_reader::parse_and_verify(MODULE)
        .unwrap_or_else(|e| panic!("{e:?}"))
        .module()
        .clone()
}

fn constant(m: &Module, name: &str) -> Option<Vec<(usize, u32)>> {
    let p = m.programs.iter().find(|p| p.name == name).unwrap();
    constant_any_hit(m, p)
}

#[test]
fn a_constant_any_hit_program_is_the_payload_words_it_stores() {
    let m = module();
    assert_eq!(
        constant(&m, "shadow"),
        Some(vec![
            (0, 0.0f32.to_bits()),
            (1, 0.125f32.to_bits()),
            (2, (-2.0f32).to_bits()),
            (3, 7),
        ])
    );
    assert_eq!(constant(&m, "only_terminates"), Some(vec![]));
    for name in [
        "ignores",
        "stores_a_register",
        "stores_a_pred",
        "stores_an_f64",
        "two_blocks",
        "not_any_hit",
    ] {
        assert_eq!(constant(&m, name), None, "{name}");
    }
}

#[test]
fn components_are_the_32_bit_words_of_a_type() {
    let m = module();
    let f32x3 = Type::Vector(ScalarType::F32, 3);
    assert_eq!(components(&m, f32x3), Some(vec![ScalarType::F32; 3]));
    assert_eq!(
        components(&m, Type::Scalar(ScalarType::Pred)),
        Some(vec![ScalarType::Pred])
    );
    // A 64-bit lane is two words, both of its type.
    assert_eq!(
        components(&m, Type::Vector(ScalarType::F64, 2)),
        Some(vec![ScalarType::F64; 4])
    );
    assert_eq!(
        components(&m, Type::Scalar(ScalarType::U64)),
        Some(vec![ScalarType::U64; 2])
    );
    assert_eq!(components(&m, Type::Node), Some(vec![ScalarType::U32]));
    assert_eq!(components(&m, Type::Vector(ScalarType::Pred, 2)), None);
    // P is { f32x3, u32, pred, f64 }: field after field.
    use ScalarType::*;
    assert_eq!(
        components(&m, Type::Struct(m.programs[0].payload.unwrap())),
        Some(vec![F32, F32, F32, U32, Pred, F64, F64])
    );
}

/// Constants' words: predicates as masks, 64-bit values low word first.
#[test]
fn constant_words_are_masks_and_low_words_first() {
    use rtx_ir::ScalarConst;
    let c = |ty, bits| rtx_lower::const_words(&ScalarConst { ty, bits });
    assert_eq!(c(ScalarType::Pred, 1), vec![u32::MAX]);
    assert_eq!(c(ScalarType::Pred, 0), vec![0]);
    assert_eq!(c(ScalarType::U32, 7), vec![7]);
    assert_eq!(
        c(ScalarType::F64, 0x1122_3344_5566_7788),
        vec![0x5566_7788, 0x1122_3344]
    );
    assert_eq!(c(ScalarType::I64, u64::MAX), vec![u32::MAX, u32::MAX]);
}

/// The frame: one slab per register component, then the PCs, then 16 scratch slabs, packed
/// without overlap or gaps (the frame is allocated per lane group, so its size is the
/// cache footprint of a group).
#[test]
fn the_frame_packs_registers_pcs_and_scratch() {
    let m = module();
    let prog = |name: &str| m.programs.iter().find(|p| p.name == name).unwrap();
    let l = layout(&m, prog("shadow")).unwrap();
    assert!(l.regs.is_empty());
    assert_eq!((l.pcs, l.scratch, l.size), (0, SLAB, 17 * SLAB));
    let l = layout(&m, prog("stores_a_register")).unwrap();
    assert_eq!(l.regs, vec![vec![(0, ScalarType::U32)]]);
    assert_eq!((l.pcs, l.scratch, l.size), (SLAB, 2 * SLAB, 18 * SLAB));
}

/// Without Transform nodes in the scene, `xform` is compiled as a copy: the matrices are
/// never loaded (the transform elision of the paper's section 6, done in the backend).
#[test]
fn xform_is_a_copy_when_the_scene_has_no_transforms() {
    let v = rtx_reader::parse_and_verify(
        r#"
struct P { c: f32x3 }
ray_type r = 0, P
closest_hit @ch payload P {
    reg %v: f32x3
entry:
    %v = xform.f32x3 point_to_world, <1.0, 2.0, 3.0>
    st.payload.f32x3 c, %v
    ret
}
"#,
    )
    .unwrap_or_else(|e| panic!("{e:?}"));
    let p = v
        .module()
        .programs
        .iter()
        .position(|p| p.name == "ch")
        .unwrap();
    let p = rtx_ir::ProgId::new(p);
    let with = crate::compile_with(&v, p, false).unwrap();
    let without = crate::compile_with(&v, p, true).unwrap();
    assert!(
        without.clif_insts + 24 <= with.clif_insts,
        "{} instructions without transforms, {} with",
        without.clif_insts,
        with.clif_insts
    );
}

/// Registers local to blocks: written before read in every block that reads them. `%a` is
/// read in `join` before it is written there, `%b` is never read, `%t`, `%u` and `%p`
/// are temporaries of the blocks that use them.
#[test]
fn block_local_registers_are_those_no_block_reads_first() {
    let src = "raygen @g {\n    reg %a: u32\n    reg %b: u32\n    reg %t: u32\n    reg %u: u32\n    reg %p: pred\n\
entry:\n    %a = sreg.u32 launch_index\n    %t = add.u32 %a, 1\n    %p = lt.u32 %t, 3\n    cbr %p, join, other\n\
other:\n    %u = mul.u32 %a, 2\n    %a = add.u32 %u, %u\n    bra join\n\
join:\n    %t = add.u32 %a, 5\n    %u = mov.u32 %t\n    ret\n}\n";
    let v = rtx_reader::parse_and_verify(src).unwrap();
    let p = &v.module().programs[0];
    let local = rtx_lower::block_local_registers(p);
    let names: Vec<(&str, bool)> = p.regs.iter().map(|r| r.name.as_str()).zip(local).collect();
    assert_eq!(
        names,
        [
            ("a", false),
            ("b", true),
            ("t", true),
            ("u", true),
            ("p", true)
        ]
    );
}
