//! The emitted SPIR-V of small programs as text (`tests/snapshots/*.spvasm`), so that a change
//! to the emitter shows up as a reviewed diff. `RTXC_TEST_BLESS=1` rewrites them.

use std::path::Path;

const PROGRAMS: &[(&str, &str)] = &[
    // A launch with a buffer store, an exception and an exception program.
    (
        "exceptions",
        "../../tests/filetests/interpret/exceptions.rtx",
    ),
    // Loops, branches and integer arithmetic.
    ("control", "../rtx-jit/tests/control.rtx"),
];

#[test]
fn emitted_modules_match_their_snapshots() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut stale = Vec::new();
    for (name, file) in PROGRAMS {
        let src = std::fs::read_to_string(dir.join(file)).unwrap();
        let v = rtx_reader::parse_and_verify(&src).unwrap();
        let m = v.module();
        let first = |k| {
            m.programs
                .iter()
                .position(|p| p.kind == k)
                .map(rtx_ir::ProgId::new)
        };
        let s = rtx_spirv::emit(
            &v,
            first(rtx_ir::ProgramKind::RayGen).unwrap(),
            first(rtx_ir::ProgramKind::Exception),
            &Default::default(),
        )
        .unwrap();
        let text = rtx_spirv::disassemble(&s.words).unwrap();
        let path = dir.join("tests/snapshots").join(format!("{name}.spvasm"));
        if std::env::var_os("RTXC_TEST_BLESS").is_some() {
            std::fs::write(&path, &text).unwrap();
        } else if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
            stale.push(path.display().to_string());
        }
    }
    assert!(
        stale.is_empty(),
        "out of date (review the diff, then RTXC_TEST_BLESS=1 cargo test -p rtx-spirv --test snapshots): {stale:?}"
    );
}
