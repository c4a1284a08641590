//! `rtxc compile --emit spirv|spvasm` and `rtxc render --backend spirv`: the shader written
//! atomically (a binary needs `-o`), and a render on the Vulkan device where there is one
//! (`REQUIRE_VULKAN=1` makes its absence a failure).

use std::path::Path;
use std::process::Command;

fn run(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rtxc"))
        .args(args)
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .output()
        .expect("spawn rtxc");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn compile_emits_the_shader_as_text_or_binary() {
    let scene = ["--scene", "examples/figure4.toml"];
    let (code, text, err) = run(&[
        &[
            "compile",
            "examples/figure4_diffuse.rtx",
            "--emit",
            "spvasm",
        ][..],
        &scene,
    ]
    .concat());
    assert_eq!(code, Some(0), "{err}");
    assert!(text.contains("OpEntryPoint GLCompute"), "{text:.300}");
    assert!(
        err.contains("buffer `vertex_buffer`"),
        "the bindings are printed: {err}"
    );
    let (code, _, err) = run(&[
        &["compile", "examples/figure4_diffuse.rtx", "--emit", "spirv"][..],
        &scene,
    ]
    .concat());
    assert_eq!(code, Some(1));
    assert!(err.contains("name a file with -o"), "{err}");
    let dir = std::env::temp_dir().join(format!("rtxc-spirv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("f4.spv");
    let (code, _, err) = run(&[
        &[
            "compile",
            "examples/figure4_diffuse.rtx",
            "--emit",
            "spirv",
            "-o",
        ][..],
        &[out.to_str().unwrap()],
        &scene,
    ]
    .concat());
    assert_eq!(code, Some(0), "{err}");
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(
        &bytes[..4],
        &0x0723_0203u32.to_le_bytes(),
        "the SPIR-V magic number"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn render_on_the_spirv_backend_names_it() {
    let dir = std::env::temp_dir().join(format!("rtxc-spirv-r-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("f4.png");
    let (code, _, err) = run(&[
        "render",
        "examples/figure4.toml",
        "--backend",
        "spirv",
        "--size",
        "32x24",
        "-o",
        png.to_str().unwrap(),
    ]);
    if code != Some(0) && err.contains("no Vulkan") {
        assert!(
            std::env::var("REQUIRE_VULKAN").map_or(true, |v| v != "1"),
            "REQUIRE_VULKAN=1 and: {err}"
        );
        eprintln!("skipped: {err}");
        return;
    }
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("SPIR-V"), "{err}");
    assert!(std::fs::metadata(&png).unwrap().len() > 0);
    std::fs::remove_dir_all(&dir).ok();
}
