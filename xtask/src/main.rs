//! `cargo xtask <task>`: project chores that plain cargo commands do not cover.
//!
//! - `bless`: rerun the golden tests with RTXC_TEST_BLESS=1, rewriting expected outputs
//!   (filetests, examples and `ir-spec/instructions.md`). Review the diff afterwards.
//! - `ci`: what `.ci/run` does: tests, formatting, clippy.
//! - `mutants jit|traversal|interp [--shard K/N] [-- ARGS]`: mutation testing with
//!   cargo-mutants over one area's files, running the tests that guard it (the JIT's code
//!   generator and host calls; traversal and the triangle test; the interpreter's
//!   arithmetic). `--shard K/N` runs a bounded sample. Results in `mutants.out/`.
//! - `mutants changed [BASE] [--max N] [-- ARGS]`: the mutants on the lines of the areas'
//!   files that changed since BASE (default `HEAD~1`), at most N per area (default 40, an
//!   even sample beyond); what CI runs. Known equivalent mutants are excluded in
//!   `.cargo/mutants.toml`, each with its reason.
//! - `fuzz TARGET|all [--seconds N] [--stable] [--seed S]`: runs fuzz targets (the
//!   `rtx-fuzz` crate) for N seconds each: with libFuzzer (`cargo +nightly fuzz run`) where a
//!   nightly toolchain with cargo-fuzz is installed, else (or with `--stable`) with the
//!   stable driver over the same targets. It prints which mode ran.

use std::process::{Command, ExitCode};

fn cargo(args: &[&str], bless: bool) -> bool {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut c = Command::new(cargo);
    c.args(args);
    if bless {
        c.env("RTXC_TEST_BLESS", "1");
    }
    c.status().is_ok_and(|s| s.success())
}

fn main() -> ExitCode {
    let task = std::env::args().nth(1).unwrap_or_default();
    let ok = match task.as_str() {
        "bless" => cargo(&["test", "-p", "rtx-filetests", "-p", "rtx-ir"], true),
        "ci" => {
            cargo(&["test", "--workspace"], false)
                && cargo(&["fmt", "--all", "--", "--check"], false)
                && cargo(
                    &[
                        "clippy",
                        "--workspace",
                        "--all-targets",
                        "--",
                        "-D",
                        "warnings",
                    ],
                    false,
                )
        }
        "fuzz" => fuzz(&std::env::args().skip(2).collect::<Vec<_>>()),
        "mutants" => mutants(&std::env::args().skip(2).collect::<Vec<_>>()),
        // Ours and the peers side by side (scripts/peers.py): by hand, never in CI.
        "bench-peers" => {
            cargo(&["build", "--release", "-p", "rtxc"], false)
                && Command::new("python3")
                    .arg("scripts/peers.py")
                    .args(std::env::args().skip(2))
                    .status()
                    .is_ok_and(|s| s.success())
        }
        _ => {
            eprintln!(
                "usage: cargo xtask bless|ci|fuzz TARGET|all [--seconds N] [--stable] [--seed S]|mutants ...|bench-peers SCENE_DIR... [--rounds N]"
            );
            false
        }
    };
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

const FUZZ_TARGETS: &[&str] = &[
    "parse",
    "passes",
    "scene",
    "mesh",
    "part",
    "jit",
    "differential",
    "traversal",
];

/// Whether `cargo +nightly fuzz` works here.
fn libfuzzer_available() -> bool {
    Command::new("cargo")
        .args(["+nightly", "fuzz", "--version"])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn fuzz(args: &[String]) -> bool {
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
    };
    let seconds = flag("--seconds").map_or("60", |s| s.as_str()).to_string();
    let seed = flag("--seed").cloned();
    let Some(which) = args.first().filter(|a| !a.starts_with("--")) else {
        eprintln!(
            "usage: cargo xtask fuzz TARGET|all [--seconds N] [--stable [--dev]] [--seed S]; targets: {}",
            FUZZ_TARGETS.join(", ")
        );
        return false;
    };
    let targets: Vec<&str> = if which == "all" {
        FUZZ_TARGETS.to_vec()
    } else if FUZZ_TARGETS.contains(&which.as_str()) {
        vec![which.as_str()]
    } else {
        eprintln!(
            "no fuzz target `{which}` (targets: {})",
            FUZZ_TARGETS.join(", ")
        );
        return false;
    };
    let libfuzzer = !args.iter().any(|a| a == "--stable") && libfuzzer_available();
    if libfuzzer {
        println!("fuzz mode: libFuzzer (cargo +nightly fuzz), {seconds} s per target");
    } else if args.iter().any(|a| a == "--stable") {
        println!("fuzz mode: stable loop (--stable), {seconds} s per target");
    } else {
        println!(
            "fuzz mode: stable loop (no nightly toolchain with cargo-fuzz here: `rustup toolchain install nightly` and `cargo install cargo-fuzz` for libFuzzer), {seconds} s per target"
        );
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for t in targets {
        let ok = if libfuzzer {
            // New inputs go to a scratch corpus; fuzz/corpus/TARGET (the seeds kept in the
            // repository) is read only.
            let scratch = root.join("target/fuzz-corpus").join(t);
            let _ = std::fs::create_dir_all(&scratch);
            let mut c = Command::new("cargo");
            c.current_dir(&root)
                .args(["+nightly", "fuzz", "run", t])
                .arg(&scratch)
                .arg(root.join("fuzz/corpus").join(t))
                .arg("--")
                .arg(format!("-max_total_time={seconds}"))
                .arg("-rss_limit_mb=8192")
                .arg("-timeout=60");
            if let Some(s) = &seed {
                c.arg(format!("-seed={s}"));
            }
            c.status().is_ok_and(|s| s.success())
        } else {
            // `--dev`: the test build's profile, which a short run (CI's) spends less time
            // building than fuzzing in; the default is a release build, for long runs.
            let mut a = vec!["run"];
            if !args.iter().any(|a| a == "--dev") {
                a.push("--release");
            }
            a.extend([
                "-q",
                "-p",
                "rtx-fuzz",
                "--bin",
                "rtx-fuzz",
                "--",
                "run",
                t,
                "--seconds",
                &seconds,
            ]);
            if let Some(s) = &seed {
                a.extend(["--seed", s.as_str()]);
            }
            cargo(&a, false)
        };
        if !ok {
            eprintln!("fuzz target `{t}` found a problem (its input is under fuzz/artifacts/{t}/)");
            return false;
        }
    }
    true
}

/// The areas `cargo xtask mutants` covers: the files mutated and the packages whose tests
/// must catch the mutants.
const MUTANT_AREAS: &[(&str, &[&str], &[&str])] = &[
    (
        "jit",
        &[
            "crates/rtx-jit/src/codegen.rs",
            "crates/rtx-jit/src/lib.rs",
            "crates/rtx-jit/src/bind.rs",
            "crates/rtx-jit/src/cache.rs",
            "crates/rtx-jit/src/compile.rs",
            "crates/rtx-jit/src/hostcalls.rs",
            "crates/rtx-jit/src/launch.rs",
            "crates/rtx-jit/src/trace.rs",
            "crates/rtx-jit/src/slabs.rs",
            "crates/rtx-jit/src/hooks.rs",
            "crates/rtx-jit/src/calls.rs",
            "crates/rtx-jit/src/codegen/control.rs",
            "crates/rtx-jit/src/codegen/host.rs",
            "crates/rtx-jit/src/codegen/lanes.rs",
            "crates/rtx-jit/src/codegen/special.rs",
            "crates/rtx-jit/src/codegen/wide.rs",
            "crates/rtx-jit/src/codegen/fuse.rs",
            "crates/rtx-jit/src/records.rs",
            "crates/rtx-lower/src/abi.rs",
            "crates/rtx-lower/src/analysis.rs",
            // The host's lockstep queries, which only the JIT's lane groups call.
            "crates/rtx-host/src/lockstep.rs",
        ],
        &["rtx-jit"],
    ),
    (
        "traversal",
        &[
            "crates/rtx-bvh/src/node.rs",
            "crates/rtx-bvh/src/triangle.rs",
            "crates/rtx-bvh/src/tris.rs",
            "crates/rtx-bvh/src/kernel.rs",
            "crates/rtx-bvh/src/kernel/simd.rs",
            "crates/rtx-bvh/src/kernel64.rs",
            "crates/rtx-bvh/src/stack.rs",
            "crates/rtx-bvh/src/packet.rs",
            "crates/rtx-bvh/src/packet64.rs",
            "crates/rtx-bvh/src/resume.rs",
            "crates/rtx-host/src/accel.rs",
            "crates/rtx-host/src/triangle.rs",
            "crates/rtx-host/src/traverse.rs",
            "crates/rtx-host/src/graph_packet.rs",
            // The tile order lane groups take, stepped from group to group.
            "crates/rtx-host/src/tiles.rs",
        ],
        &["rtx-bvh", "rtx-host", "rtx-scene"],
    ),
    (
        "interp",
        &[
            "crates/rtx-core/src/value.rs",
            "crates/rtx-core/src/eval.rs",
        ],
        &["rtx-interp", "rtx-filetests", "rtx-jit"],
    ),
];

fn mutants(args: &[String]) -> bool {
    if args.first().is_some_and(|a| a == "changed") {
        return mutants_changed(&args[1..]);
    }
    let Some(area) = MUTANT_AREAS
        .iter()
        .find(|a| args.first().is_some_and(|x| x == a.0))
    else {
        eprintln!(
            "usage: cargo xtask mutants {}|changed [--shard K/N] [-- ARGS] (needs `cargo install cargo-mutants`)",
            MUTANT_AREAS.iter().map(|a| a.0).collect::<Vec<_>>().join("|")
        );
        return false;
    };
    let rest = &args[1..];
    let (ours, extra) = match rest.iter().position(|a| a == "--") {
        Some(i) => (&rest[..i], &rest[i + 1..]),
        None => (rest, &[][..]),
    };
    let mut c = mutants_command(area, extra.iter().any(|a| a == "--in-place"));
    if let Some(i) = ours.iter().position(|a| a == "--shard") {
        if let Some(k) = ours.get(i + 1) {
            c.args(["--shard", k]);
        }
    }
    c.args(extra);
    c.status().is_ok_and(|s| s.success())
}

/// `cargo mutants` over one area: its files, and the packages whose tests guard them. One
/// job at a time in a scratch copy, or in place (where cargo-mutants runs one anyway).
fn mutants_command(area: &(&str, &[&str], &[&str]), in_place: bool) -> Command {
    let mut c = Command::new("cargo");
    c.args(["mutants", "--no-shuffle"]);
    if !in_place {
        c.args(["-j", "1"]);
    }
    for f in area.1 {
        c.args(["-f", f]);
    }
    for p in area.2 {
        c.args(["--test-package", p]);
    }
    c
}

/// Mutants that no test can catch because they do not change behaviour, each with the
/// reason (full-area runs still count them, as missed). `mutants changed` excludes them so
/// that CI fails only on a mutant that a test could catch.
const EQUIVALENT_MUTANTS: &[(&str, &str)] = &[
    (
        r"replace <impl Candidates for OneLane<'_, C>>::any -> bool with (true|false)",
        "the order in which a packet's ray traversed alone takes children; the closest hit does not depend on it (ties go to the lowest primitive): time only",
    ),
    (
        r"replace & with \| in Packet::tmax_hi|replace > with >= in Packet::tmax_hi",
        "the largest tmax taken over inactive lanes too, or the later of equal ones, which only culls fewer boxes (leaves are tested per active ray): time only",
    ),
    (
        r"packet\.rs:.*(replace > with >= in max|replace < with <= in min)$",
        "the packet tests' max or min of two equal values (or +0 and -0, which every comparison after them treats alike)",
    ),
    (
        r"replace reads_f64_ray -> bool with true|replace && with \|\| in reads_f64_ray",
        "the f64 ray words filled for a program that does not read them: time only",
    ),
    (
        r"replace < with <= in take_frame|replace RaySlabs::finish with \(\)",
        "a pooled buffer resized to its own length, or not returned to the pool: allocation only",
    ),
    (
        r"replace WalkCx<'_>::triangle_root -> Option<\(GroupCx<'_, '_>, &rtx_bvh::TriBvh\)> with None",
        "lockstep refused for a triangle root: the JIT's lanes then ask their queries one by one with the same hooks, whose answers these are (the JIT's tests, outside this area, see it): time only",
    ),
    (
        r"replace occlusion_words -> Option<Vec<\(usize, u32\)>> with None",
        "occlusion traces then run with hooks, which give the same answers: time only",
    ),
    (
        r"replace & with \| in (RayWalk::next_in|leaf)$",
        "every lane of a block through the scalar triangle test, which the SIMD tests agree with lane for lane: time only",
    ),
    (
        r"replace > with >= in split_build",
        "a box exactly at the split bound: only the number of pieces changes",
    ),
    (
        r"replace < with <= in (BoxWalk::next|walk|TriBvh::visit_f64)",
        "children at equal entry distances in the other order (ties are unordered)",
    ),
    (
        r"replace (\+ with -|\+ with \*|\* with \+|\* with /|- with \+|- with /|<= with >) in traverse_in",
        "the stack bound only chooses the fixed or the heap stack, and either holds what the tree needs: time only",
    ),
    (
        r"codegen/host\.rs:\d+:\d+: delete - in Gen<'_, '_>::direct$",
        "an inactive lane's index clamped to the width rather than below it: a load one element past the view that no lane uses, which only a fault could show and no test can place",
    ),
    (
        r"replace shade_uniform -> Option<u32> with None",
        "the packet then shades through the general grouping and gathering, which make the same call with the same slabs: time only",
    ),
    (
        r"replace \| with \^ in Gen",
        "bit fields packed into disjoint ranges (ray type and trace site, buffer and op)",
    ),
    (
        r"delete match arm \(Bitcast",
        "a bitcast's result is retyped when it is written to its register",
    ),
    (
        r"replace \|\| with && in constant_any_hit",
        "only any hit programs may call terminate_ray, so the kind check is implied",
    ),
];

/// Mutation testing of what changed: for each area, the mutants on lines of its files that
/// differ from the base revision, capped by an even sample so that CI's time stays bounded.
fn mutants_changed(args: &[String]) -> bool {
    let (args, extra) = match args.iter().position(|a| a == "--") {
        Some(i) => (&args[..i], &args[i + 1..]),
        None => (args, &[][..]),
    };
    let max: usize = match args.iter().position(|a| a == "--max") {
        Some(i) => match args.get(i + 1).and_then(|n| n.parse().ok()) {
            Some(n) if n > 0 => n,
            _ => {
                eprintln!("--max takes a positive count");
                return false;
            }
        },
        None => 40,
    };
    let base = args
        .first()
        .filter(|a| !a.starts_with("--"))
        .map_or("HEAD~1", |s| s.as_str());
    let mut ok = true;
    for area in MUTANT_AREAS {
        let diff = Command::new("git")
            .args(["diff", "-U0", base, "--"])
            .args(area.1)
            .output();
        let diff = match diff {
            Ok(o) if o.status.success() => o.stdout,
            _ => {
                eprintln!("mutants: `git diff {base}` failed (a shallow clone?)");
                return false;
            }
        };
        if diff.is_empty() {
            println!("mutants {}: no change since {base}", area.0);
            continue;
        }
        let path = std::env::temp_dir().join(format!("rtx-mutants-{}.diff", area.0));
        if std::fs::write(&path, &diff).is_err() {
            eprintln!("mutants: cannot write {}", path.display());
            return false;
        }
        let in_place = extra.iter().any(|a| a == "--in-place");
        let mut list = mutants_command(area, in_place);
        list.arg("--in-diff").arg(&path).arg("--list");
        for (re, _) in EQUIVALENT_MUTANTS {
            list.args(["--exclude-re", re]);
        }
        let listed = list.output();
        let count = match listed {
            Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).lines().count(),
            _ => {
                eprintln!("mutants: `cargo mutants --list` failed (is cargo-mutants installed?)");
                return false;
            }
        };
        if count == 0 {
            println!(
                "mutants {}: the change since {base} makes no mutants",
                area.0
            );
            continue;
        }
        let shards = count.div_ceil(max);
        println!(
            "mutants {}: {count} mutants in the change since {base}; testing {}",
            area.0,
            if shards > 1 {
                format!("every {shards}th (shard 0/{shards})")
            } else {
                "all".into()
            }
        );
        let mut c = mutants_command(area, in_place);
        c.arg("--in-diff").arg(&path);
        c.args(["-o", &format!("mutants.out.{}", area.0)]);
        for (re, _) in EQUIVALENT_MUTANTS {
            c.args(["--exclude-re", re]);
        }
        c.args(extra);
        if shards > 1 {
            c.args([
                "--shard",
                &format!("0/{shards}"),
                "--sharding",
                "round-robin",
            ]);
        }
        ok &= c.status().is_ok_and(|s| s.success());
    }
    ok
}
