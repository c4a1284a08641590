//! `rtxc opt`: run domain passes over an IR file and print the result.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct OptArgs {
    /// The IR file (not needed with --list).
    #[arg(required_unless_present = "list")]
    pub file: Option<PathBuf>,
    /// A scene file whose facts the scene-dependent passes may use (e.g. no Transform nodes).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Comma-separated passes (default: the backends' pipeline).
    #[arg(long, value_delimiter = ',')]
    pub passes: Option<Vec<String>>,
    /// Print the module after every pass.
    #[arg(long)]
    pub print_after_all: bool,
    /// Write the result here instead of standard output.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// List the passes and exit.
    #[arg(long)]
    pub list: bool,
    /// Print what each continuation saves around each trace and call, before and after.
    #[arg(long)]
    pub stats: bool,
    /// Print the decisions the passes made.
    #[arg(long)]
    pub explain: bool,
    /// Assume printing is disabled for the launch (printf is removed).
    #[arg(long)]
    pub no_printf: bool,
    /// Assume exceptions are disabled for the launch (exception programs never run).
    #[arg(long)]
    pub no_exceptions: bool,
    /// Variables to fold to the scene's value (`*`: all bound once); needs --scene.
    #[arg(long, value_delimiter = ',')]
    pub fold: Vec<String>,
}

pub fn run(a: OptArgs) -> ExitCode {
    if a.list {
        for p in rtx_passes::PASSES {
            println!("{:<18} {}", p.name, p.summary);
        }
        println!(
            "\ndefault pipeline: {}",
            rtx_passes::DEFAULT_PIPELINE.join(", ")
        );
        return ExitCode::SUCCESS;
    }
    let file = a.file.expect("clap requires a file without --list");
    let Some((_, verified)) = crate::load(&file) else {
        return ExitCode::FAILURE;
    };
    let mut o = rtx_passes::Options {
        printf: !a.no_printf,
        fold_vars: a.fold.clone(),
        exceptions: !a.no_exceptions,
        ..Default::default()
    };
    if let Some(scene) = &a.scene {
        match rtx_scene::load(scene) {
            Ok(s) => {
                o.scene = Some(s.ctx.facts());
                // The scene's own check: every binding its programs read, before anything runs.
                if let Err(e) = s.ctx.validate(None) {
                    eprintln!("error: {}: {e}", scene.display());
                    return ExitCode::FAILURE;
                }
            }
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    let names: Vec<String> = a.passes.unwrap_or_else(|| {
        rtx_passes::DEFAULT_PIPELINE
            .iter()
            .map(|s| s.to_string())
            .collect()
    });
    let names: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
    let print_after = a.print_after_all;
    let result = rtx_passes::run(&verified, &names, &o, |pass, m| {
        if print_after {
            println!("; after {pass}\n{}", rtx_ir::print_module(m));
        }
    });
    let out = match result {
        Ok(out) => out,
        Err(e) => {
            eprintln!("error: {}: pass {e}", file.display());
            return ExitCode::FAILURE;
        }
    };
    let text = rtx_ir::print_module(out.module.module());
    match &a.output {
        Some(path) => {
            if let Err(e) = rtx_scene::image::write_atomically(path, text.as_bytes()) {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
        None if !print_after => print!("{text}"),
        None => {}
    }
    if a.stats {
        eprint!(
            "; continuations before:\n{}; continuations after:\n{}",
            rtx_passes::liveness::report(verified.module()),
            rtx_passes::liveness::report(out.module.module())
        );
    }
    if a.explain {
        for n in &out.notes {
            eprintln!("; {n}");
        }
    }
    ExitCode::SUCCESS
}
