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

/// f64 vector arithmetic for the tests' own ray casters (oracles that share no code with
/// the engine).
#[allow(dead_code)]
pub mod v3 {
    pub type V3 = [f64; 3];

    pub fn add(a: V3, b: V3) -> V3 {
        [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
    }
    pub fn sub(a: V3, b: V3) -> V3 {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }
    pub fn scale(a: V3, s: f64) -> V3 {
        a.map(|x| x * s)
    }
    pub fn dot(a: V3, b: V3) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }
    pub fn cross(a: V3, b: V3) -> V3 {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }
    pub fn normalize(a: V3) -> V3 {
        scale(a, 1.0 / dot(a, a).sqrt())
    }
}
