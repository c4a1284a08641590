//! The interpreter's output is bit-identical before and after the passes, on every example
//! and every filetest that describes a launch: for the default pipeline and for each pass
//! alone.

use std::path::{Path, PathBuf};

fn launch_files() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut out = Vec::new();
    let mut stack = vec![root.join("examples"), root.join("tests/filetests")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rtx") {
                let src = std::fs::read_to_string(&p).unwrap();
                if src.lines().any(|l| l.starts_with("; launch:"))
                    && rtx_reader::parse_and_verify(&src).is_ok()
                {
                    out.push(p);
                }
            }
        }
    }
    out.sort();
    out
}

#[test]
fn passes_preserve_every_launch() {
    let files = launch_files();
    assert!(files.len() >= 12, "{} files with launches", files.len());
    let mut pipelines: Vec<Vec<&str>> = vec![rtx_passes::DEFAULT_PIPELINE.to_vec()];
    pipelines.extend(rtx_passes::PASSES.iter().map(|p| vec![p.name]));
    let mut failures = Vec::new();
    for f in &files {
        let src = std::fs::read_to_string(f).unwrap();
        let v = rtx_reader::parse_and_verify(&src).unwrap();
        let before = rtx_filetests::interpret::run(&v, &src);
        let transforms = src.lines().any(|l| l.starts_with("; transform:"));
        let opts = rtx_passes::Options {
            scene: Some(rtx_passes::SceneFacts {
                has_transforms: transforms,
                ..Default::default()
            }),
            verify_each: true,
            ..Default::default()
        };
        for pl in &pipelines {
            let out = match rtx_passes::run(&v, pl, &opts, |_, _| {}) {
                Ok(o) => o,
                Err(e) => {
                    failures.push(format!("{}: {pl:?}: {e}", f.display()));
                    continue;
                }
            };
            let after = rtx_filetests::interpret::run(&out.module, &src);
            if before != after {
                failures.push(format!(
                    "{}: {pl:?} changed the output:\n{before:?}\n{after:?}",
                    f.display()
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
    eprintln!(
        "{} launches x {} pipelines identical",
        files.len(),
        pipelines.len()
    );
}

/// The passes are idempotent on their own output (a second run changes nothing).
#[test]
fn the_default_pipeline_reaches_a_fixed_point() {
    for f in launch_files() {
        let src = std::fs::read_to_string(&f).unwrap();
        let v = rtx_reader::parse_and_verify(&src).unwrap();
        let o = rtx_passes::Options::default();
        let once = rtx_passes::run(&v, rtx_passes::DEFAULT_PIPELINE, &o, |_, _| {}).unwrap();
        let twice =
            rtx_passes::run(&once.module, rtx_passes::DEFAULT_PIPELINE, &o, |_, _| {}).unwrap();
        assert_eq!(
            rtx_ir::print_module(once.module.module()),
            rtx_ir::print_module(twice.module.module()),
            "{}",
            f.display()
        );
    }
}
