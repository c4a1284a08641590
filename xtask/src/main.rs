//! `cargo xtask <task>`: project chores that plain cargo commands do not cover.
//!
//! - `bless`: rerun the golden tests with RTXC_TEST_BLESS=1, rewriting expected outputs
//!   (filetests, examples and `ir-spec/instructions.md`). Review the diff afterwards.
//! - `ci`: what `.ci/run` does: tests, formatting, clippy.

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
        _ => {
            eprintln!("usage: cargo xtask bless|ci");
            false
        }
    };
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
