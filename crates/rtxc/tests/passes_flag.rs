//! The pass options of the launching commands: `rtxc run` runs the default pipeline unless
//! told otherwise, with the same output as the programs as written, and refuses a pass that
//! does not exist.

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
fn run_gives_the_same_output_with_and_without_the_passes() {
    for file in [
        "examples/trace_loop.rtx",
        "tests/filetests/interpret/callable.rtx",
        "tests/filetests/interpret/call-indirect.rtx",
    ] {
        let (code, with, _) = run(&["run", file]);
        let (code_none, without, _) = run(&["run", file, "--passes", "none"]);
        let (code_list, listed, _) = run(&["run", file, "--passes", "cleanup,licm"]);
        assert_eq!(
            (code, code_none, code_list),
            (Some(0), Some(0), Some(0)),
            "{file}"
        );
        assert!(!with.is_empty(), "{file}");
        assert_eq!(with, without, "{file}");
        assert_eq!(with, listed, "{file}");
    }
    let (code, _, err) = run(&["run", "examples/trace_loop.rtx", "--passes", "cleanup,nope"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no pass `nope`"), "{err}");
}
