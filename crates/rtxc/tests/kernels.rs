//! `rtxc bench --kernels` and `RTX_KERNEL`: every kernel this CPU has answers the same
//! queries alike, and a kernel that does not exist or that the CPU lacks is a clear error.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn every_kernel_finds_the_same_hits_in_the_bench() {
    let scene = root().join("../shared/scenes/cornell_box");
    if !scene.exists() {
        eprintln!("skipped: {} is not here", scene.display());
        return;
    }
    let json = std::env::temp_dir().join(format!("rtx-kernels-{}.json", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_rtxc"))
        .args([
            "bench",
            "--no-programs",
            "--kernels",
            "all",
            "--repeats",
            "1",
        ])
        .args(["--width", "48", "--height", "32", "--json"])
        .arg(&json)
        .arg(&scene)
        .output()
        .expect("run rtxc");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&json).expect("the JSON");
    let _ = std::fs::remove_file(&json);
    let rows: Vec<&str> = text.lines().filter(|l| l.contains("\"kernel\"")).collect();
    assert_eq!(rows.len(), rtx_host::Kernel::available().len(), "{text}");
    let answers = |row: &str| {
        let field = |k: &str| {
            let at = row.find(&format!("\"{k}\": ")).expect(k) + k.len() + 4;
            row[at..]
                .split([',', '}'])
                .next()
                .unwrap()
                .trim()
                .to_string()
        };
        (field("hits"), field("occluded"))
    };
    let first = answers(rows[0]);
    assert!(first.0.parse::<u32>().unwrap() > 0, "{text}");
    for r in &rows {
        assert_eq!(answers(r), first, "{text}");
    }
}

#[test]
fn an_unknown_kernel_is_an_error_that_names_the_choices() {
    let out = Command::new(env!("CARGO_BIN_EXE_rtxc"))
        .args(["bench", "--no-programs", "--kernels", "avx9", "."])
        .output()
        .expect("run rtxc");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("`avx9` is not a kernel") && err.contains("scalar"),
        "{err}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_rtxc"))
        .args(["bench", "--no-programs", "."])
        .env("RTX_KERNEL", "avx9")
        .output()
        .expect("run rtxc");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("RTX_KERNEL: `avx9`"), "{err}");
}

#[test]
fn f64_rays_hit_what_f32_rays_hit_on_a_real_scene() {
    let scene = root().join("../shared/scenes/cornell_box");
    if !scene.exists() {
        eprintln!("skipped: {} is not here", scene.display());
        return;
    }
    let hits = |backend: &str, precision: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_rtxc"))
            .arg("trace")
            .arg(scene.join("cornell_box.obj"))
            .arg("--camera")
            .arg(scene.join("camera.json"))
            .args([
                "--size",
                "64x48",
                "--backend",
                backend,
                "--precision",
                precision,
            ])
            .output()
            .expect("run rtxc");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{err}");
        assert!(err.contains(&format!("{precision}/watertight")), "{err}");
        let at = err.find("rays: ").expect("a summary") + 6;
        err[at..].split(' ').next().unwrap().parse::<u32>().unwrap()
    };
    let n = hits("host", "f32");
    assert!(n > 1000, "{n}");
    for backend in ["host", "jit"] {
        assert_eq!(hits(backend, "f64"), n, "{backend}");
    }
    assert_eq!(hits("jit", "f32"), n);
}
