//! The bad-input corpus (`tests/bad-input/`, see its README): every file goes through the
//! `rtxc` binary, which must finish within a time limit and a memory limit with exit code 1
//! and an `error:` message (or 0 for inputs marked `.ok.`), never a panic (101), a signal,
//! a hang or unbounded memory. Inputs too large to keep in the repository (10^6 registers,
//! blocks, programs, nested structs) are generated here.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Seconds a case may take, and the address space it may use (KiB for `ulimit -v`).
const TIME_LIMIT: Duration = Duration::from_secs(120);
const MEMORY_KIB: u64 = 8 << 20;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Outcome {
    code: Option<i32>,
    stderr: String,
    time: Duration,
}

/// Runs `rtxc ARGS` from the repository root under the memory limit; kills it at the time
/// limit (then `code` is None and `stderr` says so).
fn rtxc(args: &[&str]) -> Outcome {
    let start = Instant::now();
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {MEMORY_KIB}; exec \"$0\" \"$@\""))
        .arg(env!("CARGO_BIN_EXE_rtxc"))
        .args(args)
        .current_dir(root())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn rtxc");
    let mut pipe = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = pipe.read_to_string(&mut s);
        s
    });
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            use std::os::unix::process::ExitStatusExt;
            let mut stderr = reader.join().unwrap();
            if let Some(sig) = status.signal() {
                stderr.push_str(&format!("\n[killed by signal {sig}]"));
            }
            return Outcome {
                code: status.code(),
                stderr,
                time: start.elapsed(),
            };
        }
        if start.elapsed() > TIME_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            return Outcome {
                code: None,
                stderr: format!("[still running after {TIME_LIMIT:?}: a hang]"),
                time: start.elapsed(),
            };
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// What a case must do: fail cleanly with exit 1 and an `error:` line, or succeed.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Want {
    Error,
    Success,
}

fn check(label: &str, args: &[&str], want: Want, failures: &mut Vec<String>) {
    let o = rtxc(args);
    let ok = match want {
        Want::Error => o.code == Some(1) && o.stderr.contains("error"),
        Want::Success => o.code == Some(0),
    };
    let panicked = o.stderr.contains("panicked");
    eprintln!(
        "{label}: exit {:?} in {:.2} s{}",
        o.code,
        o.time.as_secs_f64(),
        o.stderr
            .lines()
            .find(|l| l.contains("error"))
            .map(|l| format!(": {}", l.chars().take(160).collect::<String>()))
            .unwrap_or_default()
    );
    if !ok || panicked {
        failures.push(format!(
            "{label} (rtxc {}): wanted {want:?}, got exit {:?}\n{}",
            args.join(" "),
            o.code,
            o.stderr.chars().take(2000).collect::<String>()
        ));
    }
}

fn files(dir: &str) -> Vec<String> {
    let mut out: Vec<String> = std::fs::read_dir(root().join(dir))
        .unwrap_or_else(|e| panic!("{dir}: {e}"))
        .filter_map(|e| e.ok())
        .map(|e| format!("{dir}/{}", e.file_name().to_string_lossy()))
        .collect();
    out.sort();
    out
}

fn want_of(path: &str) -> Want {
    if path.contains(".ok.") {
        Want::Success
    } else {
        Want::Error
    }
}

#[test]
fn every_bad_input_gives_a_clear_error_and_exit_code_1() {
    let mut failures = Vec::new();
    let mut cases = 0;
    // IR: `check` and `run` (with a time limit for runaway launches).
    for f in files("tests/bad-input/ir") {
        let want = want_of(&f);
        check(&f, &["run", &f, "--time-limit", "2"], want, &mut failures);
        // `check` succeeds on a file that is well formed but fails only when run.
        let o = rtxc(&["check", &f]);
        if !matches!(o.code, Some(0) | Some(1)) || o.stderr.contains("panicked") {
            failures.push(format!("{f}: rtxc check: exit {:?}\n{}", o.code, o.stderr));
        }
        cases += 2;
    }
    // Scene files: rendered on the default backend.
    let scratch = std::env::temp_dir().join(format!("rtx-bad-input-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let png = scratch.join("out.png");
    let png = png.to_str().unwrap();
    for f in files("tests/bad-input/scenes") {
        if !f.ends_with(".toml") {
            continue;
        }
        let args = ["render", &f, "-o", png, "--time-limit", "10"];
        check(&f, &args, want_of(&f), &mut failures);
        cases += 1;
    }
    // Ray files: traced on both backends.
    for f in files("tests/bad-input/rays") {
        for backend in ["host", "jit"] {
            let args = [
                "trace",
                "examples/meshes/icosphere.obj",
                "--rays",
                &f,
                "--backend",
                backend,
            ];
            check(
                &format!("{f} ({backend})"),
                &args,
                want_of(&f),
                &mut failures,
            );
            cases += 1;
        }
    }
    // Part files: merged alone (each is shard 0 of 1), into a scratch image.
    let merged = scratch.join("merged.exr");
    let merged = merged.to_str().unwrap();
    for f in files("tests/bad-input/parts") {
        let want = want_of(&f);
        check(&f, &["merge", &f, "-o", merged], want, &mut failures);
        let _ = std::fs::remove_file(merged);
        cases += 1;
    }
    // Nothing the user wrote is lost: failed renders leave no output or temporary file.
    let left: Vec<_> = std::fs::read_dir(&scratch)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert!(left.is_empty(), "failed renders left {left:?}");
    std::fs::remove_dir_all(&scratch).unwrap();
    assert!(cases >= 40, "{cases} cases");
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// Inputs of 10^6 registers, blocks and structs and 10^5 programs: each is checked in
/// linear time (a linear lookup per name made 200,000 blocks take over 15 s), and the
/// nested structs are refused by the verifier's depth limit rather than overflowing a stack.
#[test]
fn huge_generated_inputs_are_checked_in_linear_time() {
    let dir = std::env::temp_dir().join(format!("rtx-huge-input-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let n = 1_000_000;
    let mut cases: Vec<(&str, String, Want)> = Vec::new();
    let mut regs = String::from("buffer out: u32, 1d, write\n\nraygen @rg {\n");
    for i in 0..n {
        regs.push_str(&format!("    reg %r{i}: u32\n"));
    }
    regs.push_str(
        "entry:\n    %r999999 = mov.u32 7\n    st.buf.u32 out, 0, %r999999\n    ret\n}\n",
    );
    cases.push(("registers", regs, Want::Success));
    let mut blocks = String::from("raygen @rg {\nentry:\n    bra b0\n");
    for i in 0..n {
        blocks.push_str(&format!("b{i}:\n    bra b{}\n", i + 1));
    }
    blocks.push_str(&format!("b{n}:\n    ret\n}}\n"));
    cases.push(("blocks", blocks, Want::Success));
    let mut programs = String::new();
    for i in 0..100_000 {
        programs.push_str(&format!(
            "callable @f{i}(%x: u32) -> u32 {{\n    reg %y: u32\nentry:\n    %y = call.u32 @f{}, %x\n    ret.u32 %y\n}}\n",
            (i + 1) % 100_000
        ));
    }
    cases.push(("programs", programs, Want::Success));
    let mut structs = String::new();
    for i in 0..n {
        structs.push_str(&format!("struct S{i} {{\n    a: S{},\n}}\n", i + 1));
    }
    structs.push_str(&format!("struct S{n} {{\n    x: f32,\n}}\n"));
    cases.push(("nested structs", structs, Want::Error));
    let mut failures = Vec::new();
    for (label, text, want) in cases {
        let path = dir.join(format!("{}.rtx", label.replace(' ', "_")));
        std::fs::write(&path, text).unwrap();
        check(
            label,
            &["check", path.to_str().unwrap()],
            want,
            &mut failures,
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// Flags out of their range are refused before anything runs (`--spp 0` once rendered and
/// reported 1 spp; `--threads 0` said "0 threads").
#[test]
fn flags_out_of_range_are_refused() {
    let mut failures = Vec::new();
    let scene = "examples/figure4.toml";
    let out = std::env::temp_dir().join(format!("rtx-flags-{}.png", std::process::id()));
    let out = out.to_str().unwrap();
    for flags in [
        &["--spp", "0"][..],
        &["--threads", "0"],
        &["--time-limit", "0"],
        &["--time-limit", "-3"],
        &["--size", "0x10"],
        &["--size", "100000x100000"],
    ] {
        let mut args = vec!["render", scene, "-o", out];
        args.extend(flags);
        let o = rtxc(&args);
        // clap's usage errors exit with 2, the engine's with 1.
        if !matches!(o.code, Some(1) | Some(2)) || !o.stderr.contains("error") {
            failures.push(format!("{flags:?}: exit {:?}\n{}", o.code, o.stderr));
        }
    }
    assert!(!Path::new(out).exists(), "a refused render wrote {out}");
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}
