//! `rtxc run`: interpret the launch a file describes in its `; launch:` directives.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct RunArgs {
    /// An IR file with `; launch:` (and optionally `; var:`, `; buffer:`, `; instance:`,
    /// `; miss:`) directives; see `rtx_filetests::interpret` for their syntax.
    pub file: PathBuf,
}

pub fn run(args: RunArgs) -> ExitCode {
    let Some((src, verified)) = crate::load(&args.file) else {
        return ExitCode::FAILURE;
    };
    match rtx_filetests::interpret::run(&verified, &src) {
        Ok(out) => {
            print!("{out}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {}: {e}", args.file.display());
            ExitCode::FAILURE
        }
    }
}
