//! The stable fuzz driver, for machines without a nightly toolchain and cargo-fuzz: the
//! same targets as `fuzz/`, fed the corpus (`fuzz/corpus/TARGET`) and then random and
//! mutated inputs from a seeded generator until the time is up.
//!
//! ```text
//! rtx-fuzz run TARGET [--seconds N] [--seed S] [--max-len BYTES]
//! rtx-fuzz repro TARGET FILE...
//! rtx-fuzz list
//! ```
//!
//! A finding (an `Err` or a panic) is written to `fuzz/artifacts/TARGET/` and ends the run
//! with exit code 1; `repro` runs saved inputs again.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        // xorshift64*
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Runs one input; `Some(message)` for a finding.
fn run_one(target: rtx_fuzz::Target, data: &[u8]) -> Option<String> {
    match std::panic::catch_unwind(AssertUnwindSafe(|| target(data))) {
        Ok(Ok(())) => None,
        Ok(Err(e)) => Some(e),
        Err(p) => Some(format!(
            "panic: {}",
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        )),
    }
}

fn corpus(name: &str) -> Vec<Vec<u8>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo().join("fuzz/corpus").join(name))
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .collect();
    files.sort();
    files.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

fn save(name: &str, data: &[u8]) -> PathBuf {
    let dir = repo().join("fuzz/artifacts").join(name);
    let _ = std::fs::create_dir_all(&dir);
    let hash = data.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    });
    let path = dir.join(format!("finding-{hash:016x}"));
    let _ = std::fs::write(&path, data);
    path
}

fn arg<T: std::str::FromStr>(args: &[String], flag: &str, default: T) -> Result<T, String> {
    match args.iter().position(|a| a == flag) {
        None => Ok(default),
        Some(i) => args
            .get(i + 1)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| format!("{flag} needs a value")),
    }
}

fn fuzz(name: &str, target: rtx_fuzz::Target, args: &[String]) -> Result<bool, String> {
    let seconds: f64 = arg(args, "--seconds", 10.0)?;
    let seed: u64 = arg(args, "--seed", 0x5eed)?;
    let max_len: usize = arg(args, "--max-len", 4096)?;
    let mut rng = Rng(seed | 1);
    let start = Instant::now();
    let deadline = start + Duration::from_secs_f64(seconds);
    let seeds = corpus(name);
    let (mut execs, mut ok_generated) = (0u64, 0u64);
    let mut input = Vec::new();
    while Instant::now() < deadline {
        // The corpus first, then in turn: fresh random bytes, or a corpus entry mutated.
        input.clear();
        if (execs as usize) < seeds.len() {
            input.extend_from_slice(&seeds[execs as usize]);
        } else if seeds.is_empty() || rng.below(2) == 0 {
            let len = rng.below(max_len + 1);
            input.extend((0..len).map(|_| rng.next() as u8));
        } else {
            input.extend_from_slice(&seeds[rng.below(seeds.len())]);
            for _ in 0..=rng.below(8) {
                if input.is_empty() {
                    break;
                }
                let at = rng.below(input.len());
                match rng.below(3) {
                    0 => input[at] = rng.next() as u8,
                    1 => {
                        input.remove(at);
                    }
                    _ => input.insert(at, rng.next() as u8),
                }
            }
        }
        execs += 1;
        if let Some(e) = run_one(target, &input) {
            let path = save(name, &input);
            eprintln!(
                "FINDING in `{name}` after {execs} inputs (saved to {}):\n{e}",
                path.display()
            );
            return Ok(false);
        }
        if name == "differential" || name == "jit" || name == "passes" {
            ok_generated += rtx_fuzz::gen::generate(&input).is_ok() as u64;
        }
    }
    let t = start.elapsed().as_secs_f64();
    let generated = if ok_generated > 0 {
        format!(", {ok_generated} generated programs")
    } else {
        String::new()
    };
    println!(
        "fuzz `{name}` (stable loop, seed {seed:#x}): {execs} inputs in {t:.1} s ({:.0}/s){generated}, no finding",
        execs as f64 / t
    );
    Ok(true)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: rtx-fuzz run TARGET [--seconds N] [--seed S] [--max-len B] | repro TARGET FILE... | list";
    let names = || {
        rtx_fuzz::TARGETS
            .iter()
            .map(|t| t.0)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let target = |name: &str| {
        rtx_fuzz::target(name).ok_or_else(|| format!("no target `{name}` (targets: {})", names()))
    };
    let result = match args.first().map(String::as_str) {
        Some("list") => {
            println!("{}", names());
            Ok(true)
        }
        Some("run") => match args.get(1) {
            Some(name) => target(name).and_then(|t| fuzz(name, t, &args[2..])),
            None => Err(usage.to_string()),
        },
        Some("repro") => match args.get(1) {
            Some(name) => target(name).map(|t| {
                let mut all_ok = true;
                for f in &args[2..] {
                    let data = std::fs::read(f).unwrap_or_default();
                    match run_one(t, &data) {
                        Some(e) => {
                            all_ok = false;
                            println!("{f}: FINDING\n{e}");
                        }
                        None => println!("{f}: ok"),
                    }
                }
                all_ok
            }),
            None => Err(usage.to_string()),
        },
        _ => Err(usage.to_string()),
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
