//! Runs every filetest under `tests/filetests` (set RTXC_TEST_BLESS=1 to update outputs).

#[test]
fn filetests() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/filetests");
    match rtx_filetests::run_all(&root) {
        Ok(n) => assert!(n >= 40, "only {n} filetests found under {}", root.display()),
        Err(failures) => panic!("{} filetest(s) failed:\n{}", failures.len(), failures.join("\n\n")),
    }
}
