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

/// The triangles of an OBJ file's `v` and `f` lines (polygons fan triangulated), read
/// here rather than by the engine, for oracles that share no code with it.
#[allow(dead_code)]
pub fn obj_triangles(path: &Path) -> Vec<[[f64; 3]; 3]> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut v = Vec::new();
    let mut tris = Vec::new();
    for line in text.lines() {
        let mut w = line.split_whitespace();
        match w.next() {
            Some("v") => v.push([0, 1, 2].map(|_| w.next().unwrap().parse::<f64>().unwrap())),
            Some("f") => {
                let idx: Vec<usize> = w
                    .map(|s| s.split('/').next().unwrap().parse::<usize>().unwrap() - 1)
                    .collect();
                for k in 1..idx.len() - 1 {
                    tris.push([v[idx[0]], v[idx[k]], v[idx[k + 1]]]);
                }
            }
            _ => {}
        }
    }
    tris
}
