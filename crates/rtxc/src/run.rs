//! `rtxc run`: interpret the launch a file describes in its `; launch:` directives.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct RunArgs {
    /// An IR file with `; launch:` (and optionally `; var:`, `; buffer:`, `; instance:`,
    /// `; miss:`) directives; see `rtx_filetests::interpret` for their syntax.
    pub file: PathBuf,
    /// Stop a launch that runs longer than this many seconds, naming the program that was
    /// running (default: no limit but the fuel of each launch index).
    #[arg(long, value_parser = crate::parse_time_limit)]
    pub time_limit: Option<std::time::Duration>,
    /// The passes run before the launch: `default`, `none` or a comma-separated list. The
    /// file's launch has no scene, so the passes that need one change nothing.
    #[arg(long, default_value = "default", value_parser = rtx_host::Passes::parse)]
    pub passes: rtx_host::Passes,
}

pub fn run(args: RunArgs) -> ExitCode {
    let Some((src, verified)) = crate::load(&args.file) else {
        return ExitCode::FAILURE;
    };
    let names = args.passes.names();
    let verified = if names.is_empty() {
        verified
    } else {
        match rtx_passes::run(
            &verified,
            &names,
            &rtx_passes::Options::default(),
            |_, _| {},
        ) {
            Ok(out) => out.module,
            Err(e) => {
                eprintln!("error: {}: pass {e}", args.file.display());
                return ExitCode::FAILURE;
            }
        }
    };
    match rtx_filetests::interpret::run_launch(&verified, &src, args.time_limit) {
        Ok(r) => {
            print!("{}", r.output);
            if r.failed_indices > 0 {
                eprintln!(
                    "error: {}: {} launch indices failed (see `error at` above)",
                    args.file.display(),
                    r.failed_indices
                );
                return ExitCode::FAILURE;
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {}: {e}", args.file.display());
            ExitCode::FAILURE
        }
    }
}
