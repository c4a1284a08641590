//! `rtxc compile --emit spirv|spvasm`: an entry's programs as the SPIR-V backend's compute
//! shader, after the passes for the scene (or the file's first ray generation program and
//! its exception program, with no scene).

use std::path::Path;
use std::process::ExitCode;

pub fn compile(file: &Path, emit: &str, scene: Option<&Path>, output: Option<&Path>) -> ExitCode {
    let shader = match scene {
        Some(path) => {
            let mut sc = match rtx_scene::load(path) {
                Ok(sc) => sc,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            if let Err(e) = sc.ctx.specialise() {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
            rtx_spirv::emit_entry(&sc.ctx, 0)
        }
        None => {
            let Some((_, v)) = crate::load(file) else {
                return ExitCode::FAILURE;
            };
            let m = v.module();
            let first = |k: rtx_ir::ProgramKind| {
                m.programs
                    .iter()
                    .position(|p| p.kind == k)
                    .map(rtx_ir::ProgId::new)
            };
            let Some(rg) = first(rtx_ir::ProgramKind::RayGen) else {
                eprintln!("error: {}: no ray generation program", file.display());
                return ExitCode::FAILURE;
            };
            rtx_spirv::emit(
                &v,
                rg,
                first(rtx_ir::ProgramKind::Exception),
                &Default::default(),
            )
        }
    };
    let shader = match shader {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {}: {e}", file.display());
            return ExitCode::FAILURE;
        }
    };
    let bytes: Vec<u8> = if emit == "spirv" {
        shader.words.iter().flat_map(|w| w.to_le_bytes()).collect()
    } else {
        match rtx_spirv::disassemble(&shader.words) {
            Ok(t) => t.into_bytes(),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
    };
    eprintln!(
        "{} SPIR-V words; bindings: {}",
        shader.words.len(),
        rtx_spirv::layout::describe(&shader)
    );
    match output {
        Some(out) => {
            if let Err(e) = rtx_scene::image::write_atomically(out, &bytes) {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
        None if emit == "spirv" => {
            eprintln!("error: `--emit spirv` is binary: name a file with -o");
            return ExitCode::FAILURE;
        }
        None => {
            use std::io::Write;
            let _ = std::io::stdout().write_all(&bytes);
        }
    }
    ExitCode::SUCCESS
}
