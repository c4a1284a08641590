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
//!
//! Every file that parses is also round-tripped through the printer.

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
            interpret::run(&v, &body)?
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
