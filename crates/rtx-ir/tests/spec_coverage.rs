//! `ir-spec/README.md` documents every program kind, semantic value and transform kind.

use rtx_ir::{ProgramKind, Semantic, XformKind};

#[test]
fn readme_names_every_kind_semantic_and_transform() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../ir-spec/README.md");
    let spec = std::fs::read_to_string(path).unwrap();
    let mut missing = Vec::new();
    let names = ProgramKind::ALL
        .iter()
        .map(|k| k.keyword())
        .chain(Semantic::ALL.iter().map(|s| s.name()))
        .chain(XformKind::ALL.iter().map(|x| x.name()));
    for n in names {
        if !spec.contains(&format!("`{n}`")) {
            missing.push(n);
        }
    }
    assert!(
        missing.is_empty(),
        "ir-spec/README.md does not document: {missing:?}"
    );
}
