//! `rtxc`: the rtx command line. The only crate that touches files and the environment.

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod accuracy;
mod bench;
mod merge;
mod opt;
mod passes;
mod precision;
mod ray_parts;
mod render;
mod run;
#[cfg(feature = "spirv")]
mod spirv;
mod trace;

// glibc's malloc serialised the interpreter's many small allocations across threads
// (futex waits: a render on 2 threads took longer than on 1); mimalloc keeps them per thread.
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

const EXAMPLES: &str = "\
Examples:
  rtxc check examples/*.rtx             check programs, print diagnostics
  rtxc fmt --check examples/*.rtx       fail if a file is not in canonical form
  rtxc fmt examples/pinhole_camera.rtx  rewrite a file in canonical form
  rtxc run examples/trace_loop.rtx      interpret the launch the file describes
                                        (its `; launch:` directives) and print its buffers
  rtxc opt examples/trace_loop.rtx --stats   optimise; print what each trace saves
  rtxc render examples/figure4.toml -o figure4.png
                                        render a scene file to PNG (or .exr)
  rtxc render examples/ao.toml --shard 1/4 -o part-1.exr
  rtxc merge part-*.exr -o ao.exr        render in 4 shards (any machines), then merge";

#[derive(Parser)]
#[command(name = "rtxc", version, about = "The rtx ray-program compiler and tools", after_help = EXAMPLES)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Parse and verify IR files; print diagnostics; exit 1 on any error.
    Check {
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Rewrite IR files in canonical form (or, with --check, report those that differ).
    Fmt {
        /// Do not write; exit 1 if a file is not in canonical form.
        #[arg(long)]
        check: bool,
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Interpret the launch a file describes (`; launch:` directives) and print what it wrote.
    Run(run::RunArgs),
    /// Run domain passes over an IR file and print the result (`--list` for the passes).
    Opt(opt::OptArgs),
    /// Compile the programs of an IR file with the JIT (every kind), with compile times; or
    /// with `--emit spirv|spvasm`, an entry's programs as one SPIR-V compute shader.
    Compile {
        file: PathBuf,
        /// Print the generated code: Cranelift IR (`clif`) or the machine code (`asm`); or
        /// write the SPIR-V shader of entry 0 (`spirv`, binary; `spvasm`, its text).
        #[arg(long, value_parser = ["clif", "asm", "spirv", "spvasm"])]
        emit: Option<String>,
        /// Where `--emit spirv|spvasm` writes (default: `spvasm` to standard output).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Compile for this scene, as its launches would (`xform` is the identity when the
        /// scene has no Transform node; otherwise it reads each hit's transform).
        #[arg(long)]
        scene: Option<PathBuf>,
    },
    /// Batch ray queries against a mesh (closest or any hit), with answers in the layout of
    /// `../shared/peers` dumps, and disagreement counts against a reference.
    Trace(trace::TraceArgs),
    /// Build time, memory and Mrays/s for primary and AO rays on scene folders (mesh +
    /// camera.json).
    Bench(bench::BenchArgs),
    /// Render a scene file to an EXR or PNG image (or, with --shard, one part of it).
    Render(render::RenderArgs),
    /// Merge the parts of a sharded render (`render --shard`) into the image one render
    /// would write, or of a sharded batch (`trace --shard`) into one answer folder.
    Merge(merge::MergeArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Check { files } => check(&files),
        Command::Fmt { check, files } => fmt(&files, check),
        Command::Run(args) => run::run(args),
        Command::Render(args) => render::run(args),
        Command::Merge(args) => merge::run(args),
        Command::Opt(args) => opt::run(args),
        Command::Trace(args) => trace::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Compile {
            file,
            emit: Some(emit),
            scene,
            output,
        } if emit.starts_with("sp") => {
            #[cfg(feature = "spirv")]
            return spirv::compile(&file, &emit, scene.as_deref(), output.as_deref());
            #[cfg(not(feature = "spirv"))]
            {
                let _ = (file, scene, output);
                eprintln!("error: rtxc was built without the `spirv` feature");
                ExitCode::FAILURE
            }
        }
        Command::Compile {
            file, emit, scene, ..
        } => compile(&file, emit.as_deref(), scene.as_deref()),
    }
}

/// Reads a file, or prints an error naming it.
pub fn read_source(path: &Path) -> Option<String> {
    match std::fs::read(path) {
        Ok(bytes) => match String::from_utf8(bytes) {
            Ok(s) => Some(s),
            Err(e) => {
                eprintln!(
                    "error: {}: not UTF-8 text (invalid byte at offset {})",
                    path.display(),
                    e.utf8_error().valid_up_to()
                );
                None
            }
        },
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            None
        }
    }
}

/// Parses and verifies a file, printing diagnostics on failure.
pub fn load(path: &Path) -> Option<(String, rtx_ir::Verified)> {
    let src = read_source(path)?;
    match rtx_reader::parse_and_verify(&src) {
        Ok(v) => Some((src, v)),
        Err(diags) => {
            eprint!(
                "{}",
                rtx_reader::render(&path.display().to_string(), &src, &diags)
            );
            None
        }
    }
}

fn compile(file: &Path, emit: Option<&str>, scene: Option<&Path>) -> ExitCode {
    let Some((_, v)) = load(file) else {
        return ExitCode::FAILURE;
    };
    // Without a scene nothing says there are no transforms, so `xform` reads them.
    let no_transforms = match scene {
        Some(path) => match rtx_scene::load(path) {
            Ok(sc) => {
                let t = sc.ctx.facts().has_transforms;
                eprintln!(
                    "for {}: {}",
                    path.display(),
                    if t {
                        "Transform nodes present, `xform` reads each hit's transform"
                    } else {
                        "no Transform node, `xform` is the identity"
                    }
                );
                !t
            }
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        },
        None => false,
    };
    let mut ok = true;
    let mut total = 0.0;
    for (i, p) in v.module().programs.iter().enumerate() {
        let id = rtx_ir::ProgId::new(i);
        let compiled = if emit == Some("asm") {
            rtx_jit::compile_listing(&v, id, no_transforms)
        } else {
            rtx_jit::compile_with(&v, id, no_transforms)
        };
        match compiled {
            Ok(c) => {
                // A closed pipe (`| head`) is not an error worth a panic.
                use std::io::Write;
                match emit {
                    Some("clif") => {
                        let _ = writeln!(std::io::stdout(), "{}", c.clif);
                    }
                    Some(_) => {
                        let _ = writeln!(
                            std::io::stdout(),
                            "@{}:\n{}",
                            p.name,
                            c.asm.as_deref().unwrap_or("")
                        );
                    }
                    None => {}
                }
                total += c.compile_time.as_secs_f64() * 1e3;
                eprintln!(
                    "@{}: {} Cranelift instructions, compiled in {:.2} ms",
                    p.name,
                    c.clif_insts,
                    c.compile_time.as_secs_f64() * 1e3
                );
            }
            Err(e) => {
                eprintln!("error: {}: {e}", file.display());
                ok = false;
            }
        }
    }
    eprintln!("compiled in {total:.2} ms in all");
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn check(files: &[PathBuf]) -> ExitCode {
    let mut ok = true;
    for f in files {
        ok &= load(f).is_some();
    }
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn fmt(files: &[PathBuf], check_only: bool) -> ExitCode {
    let mut ok = true;
    for f in files {
        let Some(src) = read_source(f) else {
            ok = false;
            continue;
        };
        let module = match rtx_reader::parse(&src) {
            Ok(m) => m,
            Err(diags) => {
                eprint!(
                    "{}",
                    rtx_reader::render(&f.display().to_string(), &src, &diags)
                );
                ok = false;
                continue;
            }
        };
        let canonical = rtx_ir::print_module(&module);
        if canonical == src {
            continue;
        }
        if check_only {
            eprintln!(
                "{}: not in canonical form (run `rtxc fmt {}`)",
                f.display(),
                f.display()
            );
            ok = false;
        } else if let Err(e) = rtx_scene::image::write_atomically(f, canonical.as_bytes()) {
            eprintln!("error: {e}");
            ok = false;
        }
    }
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// `--threads N`: 1 to 4096 worker threads (0 would mean no worker at all).
pub(crate) fn parse_threads(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=4096).contains(&n) => Ok(n),
        _ => Err(format!("expected 1 to 4096 threads, found `{s}`")),
    }
}

/// `--time-limit SECONDS`: how long a launch may run (a positive number).
pub(crate) fn parse_time_limit(s: &str) -> Result<std::time::Duration, String> {
    s.trim()
        .parse::<f64>()
        .ok()
        .and_then(rtx_core::time_limit_from_secs)
        .ok_or_else(|| format!("expected a positive number of seconds, found `{s}`"))
}
