//! Fuzz targets for every entry point, shared by the libFuzzer harness (`fuzz/`, nightly
//! `cargo fuzz`) and the stable driver (`cargo xtask fuzz`, the `rtx-fuzz` binary), so
//! that both run exactly the same code:
//!
//! - `parse`: the lexer and parser on raw bytes (any UTF-8 or not), then the verifier.
//! - `passes`: a generated, well-typed module through the default pass pipeline (verified
//!   after every pass), whose launch output must equal the original's on the interpreter.
//! - `scene`: a scene file (TOML) mutated from the bundled ones, loaded and rendered 4x4.
//! - `mesh`: raw bytes as an OBJ and as a PLY file.
//! - `part`: raw bytes as a shard's part file, read and merged alone.
//! - `jit`: a generated module compiled by the JIT (every program).
//! - `differential`: a generated module run on the interpreter and the JIT under every
//!   schedule; every buffer must be bit-identical ([`diff`]).
//! - `traversal`: a triangle soup and rays with extreme values through every kernel, in
//!   packets and single rays, against each other and brute force, and the soup instanced
//!   twice under Transforms and a Group against the walk ([`traversal`]).
//!
//! A target returns `Err` for a finding; a panic is a finding too. Bad input is not a
//! finding: a clear error is the right answer to it.

pub mod diff;
pub mod gen;
pub mod traversal;

pub use traversal::traversal;

use rtx_interp::Launch;
use std::path::{Path, PathBuf};

/// A fuzz target: `Ok` when the input was handled correctly (a clear error included).
pub type Target = fn(&[u8]) -> Result<(), String>;

pub const TARGETS: &[(&str, Target)] = &[
    ("parse", parse),
    ("passes", passes),
    ("scene", scene),
    ("mesh", mesh),
    ("part", part),
    ("jit", jit),
    ("differential", differential),
    ("traversal", traversal),
];

pub fn target(name: &str) -> Option<Target> {
    TARGETS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// The parser and the verifier on raw bytes. Any result is fine; a panic is not.
pub fn parse(data: &[u8]) -> Result<(), String> {
    let Ok(text) = std::str::from_utf8(data) else {
        return Ok(());
    };
    if let Ok(v) = rtx_reader::parse_and_verify(text) {
        // What verifies prints and parses back to the same module.
        let printed = rtx_ir::print_module(v.module());
        let again = rtx_reader::parse_and_verify(&printed)
            .map_err(|e| format!("the printed module does not verify: {e:?}\n{printed}"))?;
        if rtx_ir::print_module(again.module()) != printed {
            return Err(format!("printing is not a fixed point:\n{printed}"));
        }
    }
    Ok(())
}

/// A generated module through the default pipeline; the launch output must not change.
pub fn passes(data: &[u8]) -> Result<(), String> {
    let Some(r) = gen::generate_verified(data) else {
        return Ok(());
    };
    let (g, v) = r?;
    let opts = rtx_passes::Options {
        verify_each: true,
        ..Default::default()
    };
    let opt = rtx_passes::run(&v, rtx_passes::DEFAULT_PIPELINE, &opts, |_, _| {})
        .map_err(|e| format!("the pass pipeline failed: {e}\n{}", g.text))?
        .module;
    let launch = |m: &rtx_ir::Verified| -> Result<Vec<u8>, String> {
        let (mut ctx, bufs) = diff::context_for(m.clone(), &g).map_err(|e| e.to_string())?;
        ctx.launch(0, &[g.width]).map_err(|e| e.to_string())?;
        Ok(bufs
            .iter()
            .flat_map(|b| ctx.buffer(*b).map().clone())
            .collect())
    };
    match (launch(&v), launch(&opt)) {
        (Ok(a), Ok(b)) if a != b => Err(format!(
            "the default pipeline changed the output of:\n{}",
            g.text
        )),
        (Ok(_), Err(e)) => Err(format!("the optimised module failed: {e}\n{}", g.text)),
        _ => Ok(()),
    }
}

/// A scratch directory per process and thread, for targets that load files by path.
fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "rtx-fuzz-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    let _ = std::fs::create_dir_all(&d);
    d
}

const SCENE_SEEDS: &[&str] = &[
    include_str!("../../rtx-scene/tests/scenes/quads_flat.toml"),
    include_str!("../../rtx-scene/tests/scenes/instanced_quads.toml"),
    include_str!("../../../examples/figure4.toml"),
];

/// Mutates `text` with `data`: byte deletions, duplications and replacements by tokens of
/// the scene format, so that most inputs still parse as TOML and reach the loader's checks.
fn mutate(text: &str, data: &[u8]) -> String {
    const TOKENS: &[&str] = &[
        "nan",
        "inf",
        "-inf",
        "0",
        "-1",
        "1e999",
        "4294967296",
        "[]",
        "[[]]",
        "\"\"",
        "\"root\"",
        "\"launch\"",
        "[0, 0]",
        "[1e9, 1e9]",
        "true",
        "{}",
        "\n[nodes.x]\n",
        "\ntype = \"group\"\n",
        "children = [\"root\"]",
        "\n[launch]\nmax_depth = 100000\n",
    ];
    let mut s = text.as_bytes().to_vec();
    for chunk in data.chunks(3) {
        let (op, at, arg) = (
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        );
        if s.is_empty() {
            break;
        }
        let at = (at as usize * s.len()) / 256;
        match op % 4 {
            0 => {
                let n = (arg as usize % 16).min(s.len() - at);
                s.drain(at..at + n);
            }
            1 => {
                let t = TOKENS[arg as usize % TOKENS.len()];
                s.splice(at..at, t.bytes());
            }
            2 => {
                let end = (at + arg as usize % 32).min(s.len());
                let copy = s[at..end].to_vec();
                s.splice(at..at, copy);
            }
            _ => s[at] = arg,
        }
    }
    String::from_utf8_lossy(&s).into_owned()
}

/// A mutated scene file, loaded and rendered at 4x4 under a time limit.
pub fn scene(data: &[u8]) -> Result<(), String> {
    let Some((&pick, rest)) = data.split_first() else {
        return Ok(());
    };
    let seed = SCENE_SEEDS[pick as usize % SCENE_SEEDS.len()];
    let dir = scratch();
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    // Relative paths of the seeds resolve against the examples and the test scenes.
    let text = mutate(seed, rest)
        .replace(
            "\"figure4_diffuse.rtx\"",
            &format!("{:?}", examples.join("figure4_diffuse.rtx")),
        )
        .replace("\"meshes/", &format!("\"{}/meshes/", examples.display()))
        .replace(
            "\"../../../../examples/",
            &format!("\"{}/", examples.display()),
        );
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).map_err(|e| e.to_string())?;
    if let Ok(mut s) = rtx_scene::load(&path) {
        s.ctx.config.interp.time_limit = Some(std::time::Duration::from_secs(10));
        let _ = s.render(&rtx_scene::RenderOptions {
            size: Some([4, 4]),
            ..Default::default()
        });
    }
    Ok(())
}

/// Raw bytes as an OBJ and a PLY mesh: any error is fine, a panic or a mesh with indices
/// out of range is not.
pub fn mesh(data: &[u8]) -> Result<(), String> {
    let dir = scratch();
    for ext in ["obj", "ply"] {
        let path = dir.join(format!("mesh.{ext}"));
        std::fs::write(&path, data).map_err(|e| e.to_string())?;
        if let Ok(m) = rtx_scene::mesh::load(&path) {
            let n = m.vertices.len() as u32;
            if m.indices.iter().flatten().any(|&i| i >= n) {
                return Err(format!("{ext}: the loader returned an index out of range"));
            }
        }
    }
    Ok(())
}

/// Raw bytes as a part file of a sharded render, read and merged as the only part: any
/// error is fine; a panic is not, nor a merged image of another size than the part says.
pub fn part(data: &[u8]) -> Result<(), String> {
    let path = scratch().join("part.exr");
    std::fs::write(&path, data).map_err(|e| e.to_string())?;
    if let Ok(p) = rtx_scene::part::read_part(&path) {
        if p.rgba.len() != p.info.width as usize * p.info.height as usize * 4 {
            return Err("read_part returned pixels of another size than its description".into());
        }
    }
    if let Ok(m) = rtx_scene::part::merge(&[path]) {
        if m.rgba.len() != (m.width * m.height * 4) as usize {
            return Err("merge returned pixels of another size than the image".into());
        }
    }
    Ok(())
}

/// Every program of a generated module through the JIT's compiler.
pub fn jit(data: &[u8]) -> Result<(), String> {
    let Some(r) = gen::generate_verified(data) else {
        return Ok(());
    };
    let (g, v) = r?;
    for (i, p) in v.module().programs.iter().enumerate() {
        if p.kind == rtx_ir::ProgramKind::Exception {
            continue;
        }
        rtx_jit::compile(&v, rtx_ir::ProgId::new(i))
            .map_err(|e| format!("@{}: {}\n{}", p.name, e.0, g.text))?;
    }
    Ok(())
}

/// A generated module on the interpreter and the JIT: bit-identical output.
pub fn differential(data: &[u8]) -> Result<(), String> {
    let Some(r) = gen::generate_verified(data) else {
        return Ok(());
    };
    let (g, v) = r?;
    diff::check(&g, v).map_err(|e| format!("{e}\n--- program ---\n{}", g.text))
}
