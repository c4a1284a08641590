//! The filetest runner. Each `.rtx` file under `tests/filetests` starts with a header line
//! `; test <command>` and is checked against its `; check:` directives, or, after a line
//! `;; output:`, against a precise expected block of `; ` lines. Set `RTXC_TEST_BLESS=1` to
//! rewrite the expected blocks from the current output.
//!
//! Commands:
//! - `cat`: parse and print (comments dropped); the print must parse back to the same module.
//! - `verify`: parse and verify must succeed.
//! - `error`: parsing or verifying must fail; the output is the rendered diagnostics.
//! - `interpret`: run a launch described by `; launch:` and related directives (see
//!   [`interpret`]) and print what it wrote.
//! - `opt`: run the passes named by `; passes: a, b, c` (the default pipeline if absent),
//!   with `; scene: transforms|no-transforms` and `; printf: off` as the options, and print
//!   the result; `; stats` appends the continuation report and `; explain` the passes'
//!   notes. When the file also describes a launch, the interpreter's output before and after
//!   the passes must be identical.
//!
//! Every file that parses is also round-tripped through the printer, and every file that
//! describes a launch also runs it on both executors ([`executors`]), which must agree.

pub mod executors;
pub mod filecheck;
pub mod interpret;

use std::path::{Path, PathBuf};

pub const BLESS_VAR: &str = "RTXC_TEST_BLESS";
const OUTPUT_MARKER: &str = ";; output:";

/// Runs every filetest under `root`; returns one message per failure.
pub fn run_all(root: &Path) -> Result<usize, Vec<String>> {
    let mut files = Vec::new();
    collect(root, &mut files);
    files.sort();
    let bless = std::env::var_os(BLESS_VAR).is_some_and(|v| v != "0");
    let mut failures = Vec::new();
    for f in &files {
        let rel = f
            .strip_prefix(root)
            .unwrap_or(f)
            .to_string_lossy()
            .replace('\\', "/");
        if let Err(e) = run_one(f, &rel, bless) {
            failures.push(format!("FAIL {rel}: {e}"));
        }
    }
    if failures.is_empty() {
        Ok(files.len())
    } else {
        Err(failures)
    }
}

fn collect(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            collect(&p, out);
        } else if p.extension().is_some_and(|x| x == "rtx") {
            out.push(p);
        }
    }
}

/// The source without the expected-output block.
fn split_expected(src: &str) -> (&str, Option<String>) {
    match src.find(OUTPUT_MARKER) {
        Some(i) => {
            let expected: String = src[i + OUTPUT_MARKER.len()..]
                .lines()
                .skip(1)
                .map(|l| {
                    l.strip_prefix("; ")
                        .or_else(|| l.strip_prefix(';'))
                        .unwrap_or(l)
                })
                .map(|l| format!("{l}\n"))
                .collect();
            (&src[..i], Some(expected))
        }
        None => (src, None),
    }
}

pub fn run_one(path: &Path, name: &str, bless: bool) -> Result<(), String> {
    let src = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let header = src.lines().next().unwrap_or("");
    let command = header
        .strip_prefix("; test ")
        .map(str::trim)
        .ok_or("the first line must be `; test <command>`")?;
    let (input, expected) = split_expected(&src);
    let body = input.to_string();
    let output = match command {
        "cat" => {
            let mut m = parse(name, &body)?;
            m.comments = Default::default();
            rtx_ir::print_module(&m)
        }
        "verify" => {
            rtx_reader::parse_and_verify(&body).map_err(|d| rtx_reader::render(name, &body, &d))?;
            String::new()
        }
        "error" => match rtx_reader::parse_and_verify(&body) {
            Ok(_) => return Err("expected an error, but the file parsed and verified".into()),
            Err(d) => rtx_reader::render(name, &body, &d),
        },
        "interpret" => {
            let v = rtx_reader::parse_and_verify(&body)
                .map_err(|d| rtx_reader::render(name, &body, &d))?;
            let out = interpret::run(&v, &body)?;
            executors::compare(&body)?;
            out
        }
        "opt" => {
            let v = rtx_reader::parse_and_verify(&body)
                .map_err(|d| rtx_reader::render(name, &body, &d))?;
            opt(&v, &body)?
        }
        other => return Err(format!("unknown test command `{other}`")),
    };
    // Round trip for everything that parses.
    if let Ok(m) = rtx_reader::parse(&body) {
        let printed = rtx_ir::print_module(&m);
        let back = rtx_reader::parse(&printed).map_err(|d| {
            format!(
                "the printed module does not parse:\n{}",
                rtx_reader::render("printed", &printed, &d)
            )
        })?;
        if back != m {
            return Err(format!(
                "round trip changed the module; printed form:\n{printed}"
            ));
        }
    }
    match expected {
        Some(exp) => {
            if exp != output {
                if bless {
                    return write_blessed(path, input, &output);
                }
                let diff = similar::TextDiff::from_lines(&exp, &output)
                    .unified_diff()
                    .header("expected", "actual")
                    .to_string();
                return Err(format!(
                    "output differs (set {BLESS_VAR}=1 to accept):\n{diff}"
                ));
            }
        }
        None => {
            let dirs = filecheck::directives(input);
            if dirs.is_empty() && command != "verify" {
                if bless {
                    return write_blessed(path, input, &output);
                }
                return Err(format!("no `; check:` lines and no `{OUTPUT_MARKER}` block (set {BLESS_VAR}=1 to record the output)"));
            }
            filecheck::check(&output, &dirs).map_err(|e| format!("{e}\noutput was:\n{output}"))?;
        }
    }
    Ok(())
}

/// The `opt` command: passes, then the differential check when there is a launch.
fn opt(v: &rtx_ir::Verified, src: &str) -> Result<String, String> {
    let directive = |key: &str| {
        src.lines().find_map(|l| {
            l.strip_prefix(&format!("; {key}:"))
                .map(|r| r.trim().to_string())
        })
    };
    let names: Vec<String> = match directive("passes") {
        Some(list) => list
            .split(',')
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .collect(),
        None => rtx_passes::DEFAULT_PIPELINE
            .iter()
            .map(|s| s.to_string())
            .collect(),
    };
    let names: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
    let mut o = rtx_passes::Options {
        verify_each: true,
        ..Default::default()
    };
    match directive("scene").as_deref() {
        None => {}
        Some("transforms") => {
            o.scene = Some(rtx_passes::SceneFacts {
                has_transforms: true,
                ..Default::default()
            })
        }
        Some("no-transforms") => o.scene = Some(Default::default()),
        Some(other) => {
            return Err(format!(
                "`; scene: {other}`: expected transforms or no-transforms"
            ))
        }
    }
    // `; scene-var: NAME = CONST [xN] [in SCOPES]`: the scene binds NAME in N objects (1 by
    // default) of the kinds SCOPES (dot-joined, `context` by default).
    for l in src.lines() {
        let Some(rest) = l.strip_prefix("; scene-var:") else {
            continue;
        };
        let (name, value) = rest
            .split_once('=')
            .ok_or("`; scene-var: NAME = VALUE [xN] [in SCOPES]`")?;
        let name = name.trim();
        let (value, scopes) = match value.rsplit_once(" in ") {
            Some((v, s)) => (
                v.trim(),
                rtx_ir::ScopeSet::parse(s.trim())
                    .ok_or(format!("`; scene-var: {name}`: bad scopes `{s}`"))?,
            ),
            None => (value.trim(), rtx_ir::ScopeSet(rtx_ir::ScopeSet::CONTEXT)),
        };
        let (value, objects) = match value.rsplit_once(" x") {
            Some((v, n)) if n.parse::<usize>().is_ok() => (v.trim(), n.parse().unwrap()),
            _ => (value, 1),
        };
        let decl = v
            .module()
            .find_var(name)
            .ok_or(format!("`; scene-var: {name}`: no such variable"))?;
        let ty = v.module().variables[decl.index()].ty;
        let c = rtx_reader::parse_const(value, ty)
            .map_err(|e| format!("`; scene-var: {name}`: {e}"))?;
        let facts = o.scene.get_or_insert_with(Default::default);
        facts.bindings.push(rtx_passes::VarBinding {
            name: name.to_string(),
            objects,
            value: if objects == 1 { Some(c) } else { None },
            scopes: scopes.0,
            programs: Vec::new(),
        });
    }
    if let Some(list) = directive("fold") {
        o.fold_vars = list.split(',').map(|s| s.trim().to_string()).collect();
    }
    if directive("printf").as_deref() == Some("off") {
        o.printf = false;
    }
    if directive("exceptions").as_deref() == Some("off") {
        o.exceptions = false;
    }
    let out = rtx_passes::run(v, &names, &o, |_, _| {}).map_err(|e| e.to_string())?;
    let mut m = out.module.module().clone();
    m.comments = Default::default();
    let mut text = rtx_ir::print_module(&m);
    let has_line = |k: &str| src.lines().any(|l| l.trim() == k);
    if has_line("; stats") {
        text.push_str("\n; continuations before:\n");
        text.push_str(&rtx_passes::liveness::report(v.module()));
        text.push_str("; continuations after:\n");
        text.push_str(&rtx_passes::liveness::report(out.module.module()));
    }
    if has_line("; explain") {
        text.push_str("\n; notes:\n");
        for n in &out.notes {
            text.push_str(n);
            text.push('\n');
        }
    }
    if src.lines().any(|l| l.starts_with("; launch:")) {
        // The passes must not change what the launch computes.
        let before = interpret::run(v, src)?;
        let after = interpret::run(&out.module, src)?;
        executors::compare(src)?;
        if before != after {
            let diff = similar::TextDiff::from_lines(&before, &after)
                .unified_diff()
                .header("before the passes", "after the passes")
                .to_string();
            return Err(format!("the passes changed the launch's output:\n{diff}"));
        }
    }
    Ok(text)
}

/// Rewrites the file as its input followed by an `;; output:` block holding `output`.
fn write_blessed(path: &Path, input: &str, output: &str) -> Result<(), String> {
    let mut new = input.to_string();
    if !new.ends_with('\n') {
        new.push('\n');
    }
    new.push_str(OUTPUT_MARKER);
    new.push('\n');
    for l in output.lines() {
        new.push_str(if l.is_empty() { ";" } else { "; " });
        new.push_str(l);
        new.push('\n');
    }
    std::fs::write(path, new).map_err(|e| e.to_string())
}

fn parse(name: &str, body: &str) -> Result<rtx_ir::Module, String> {
    rtx_reader::parse(body).map_err(|d| rtx_reader::render(name, body, &d))
}
