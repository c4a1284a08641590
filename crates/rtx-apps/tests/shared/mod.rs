//! `../shared/scenes` for the tests that read real scenes. CI has it, so there a missing
//! scene fails the test instead of letting it pass without checking anything; elsewhere
//! the test says that it skipped.

use std::path::{Path, PathBuf};

/// `../shared/scenes/NAME` (or the folder itself for ""), when it exists.
#[allow(dead_code)]
pub fn scene_dir(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/scenes")
        .join(name);
    if p.is_dir() {
        return Some(p);
    }
    if std::env::var_os("CI").is_some() {
        panic!("{} is absent, and CI must have it", p.display());
    }
    eprintln!("skipping: {} is absent", p.display());
    None
}
