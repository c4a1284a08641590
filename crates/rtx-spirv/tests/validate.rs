//! Every module the backend emits passes `spirv-val` (SPIRV-Tools) for Vulkan 1.2.

use std::path::Path;

/// The programs the SPIR-V differential runs, from the JIT's differential tests.
pub const PROGRAMS: &[&str] = &[
    "arith",
    "intops",
    "control",
    "structs",
    "exceptions",
    "nan",
    "edges",
];

fn validate(words: &[u32]) -> Result<(), String> {
    let dir = std::env::temp_dir().join(format!("rtx-spirv-val-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("m{}.spv", words.len()));
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    std::fs::write(&path, bytes).unwrap();
    let out = match std::process::Command::new("spirv-val")
        .args(["--target-env", "vulkan1.2"])
        .arg(&path)
        .output()
    {
        Ok(out) => out,
        Err(e) if std::env::var("REQUIRE_VULKAN").is_ok_and(|v| v == "1") => {
            panic!("REQUIRE_VULKAN=1 and spirv-val does not run: {e}")
        }
        Err(e) => {
            eprintln!("skipped: spirv-val does not run ({e}; Debian: `spirv-tools`)");
            return Ok(());
        }
    };
    if out.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned()
            + &String::from_utf8_lossy(&out.stdout))
    }
}

#[test]
fn every_emitted_module_passes_spirv_val() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../rtx-jit/tests");
    for name in PROGRAMS {
        let src = std::fs::read_to_string(root.join(format!("{name}.rtx"))).unwrap();
        let v = rtx_reader::parse_and_verify(&src).unwrap();
        let m = v.module();
        let rg = m
            .programs
            .iter()
            .position(|p| p.kind == rtx_ir::ProgramKind::RayGen)
            .unwrap();
        let ex = m
            .programs
            .iter()
            .position(|p| p.kind == rtx_ir::ProgramKind::Exception);
        let s = rtx_spirv::emit(
            &v,
            rtx_ir::ProgId::new(rg),
            ex.map(rtx_ir::ProgId::new),
            &Default::default(),
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        if let Err(e) = validate(&s.words) {
            std::fs::write(
                format!("/tmp/{name}.spvasm"),
                rtx_spirv::disassemble(&s.words).unwrap(),
            )
            .ok();
            panic!("{name}: {e}");
        }
    }
}

/// The shaders of the examples the backend runs, after their scenes' passes, with f32 rays
/// and with f64 rays (`--precision f64`, the wide ray context and the f64 walks).
#[test]
fn the_examples_shaders_pass_spirv_val() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    for scene in [
        "figure4.toml",
        "whitted.toml",
        "ao.toml",
        "cornell.toml",
        "julia.toml",
    ] {
        for rays in [rtx_host::RayPrecision::F32, rtx_host::RayPrecision::F64] {
            let mut sc = rtx_scene::load(&root.join(scene)).unwrap();
            sc.ctx.config.precision.rays = rays;
            sc.ctx.specialise().unwrap();
            let s = rtx_spirv::emit_entry(&sc.ctx, 0)
                .unwrap_or_else(|e| panic!("{scene}, {rays:?}: {e}"));
            if let Err(e) = validate(&s.words) {
                panic!("{scene}, {rays:?}: {e}");
            }
        }
    }
}

/// A module that traces rays of both precisions in a launch of f32 rays (each ray keeps its
/// own, in the wide ray context).
#[test]
fn a_module_with_rays_of_both_precisions_passes_spirv_val() {
    let v = rtx_reader::parse_and_verify(include_str!("f64rays.rtx")).unwrap();
    let mut ctx = rtx_host::Context::new(v);
    let rg = ctx.program("rg").unwrap();
    ctx.add_entry(rg, None).unwrap();
    ctx.specialise().unwrap();
    let s = rtx_spirv::emit_entry(&ctx, 0).unwrap();
    validate(&s.words).unwrap();
}
