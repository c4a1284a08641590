//! Runs every filetest under `tests/filetests` and every example under `examples`
//! (set RTXC_TEST_BLESS=1 to update expected outputs).

use std::path::Path;

fn run(dir: &str, at_least: usize) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(dir);
    match rtx_filetests::run_all(&root) {
        Ok(n) => assert!(
            n >= at_least,
            "only {n} filetests found under {}",
            root.display()
        ),
        Err(failures) => panic!(
            "{} filetest(s) failed:\n{}",
            failures.len(),
            failures.join("\n\n")
        ),
    }
}

#[test]
fn filetests() {
    run("tests/filetests", 40);
}

#[test]
fn examples() {
    run("examples", 3);
}
