//! The pass options every launching command shares: which passes run before the launch,
//! what they fold, and how to see what they did.

use rtx_host::{Context, Passes};
use std::path::PathBuf;

#[derive(clap::Args, Clone, Debug)]
pub struct PassArgs {
    /// The passes run before each launch, specialised to the scene: `default` (the
    /// pipeline of `rtxc opt --list`), `none` (the programs as written), or a
    /// comma-separated list.
    #[arg(long, default_value = "default", value_parser = Passes::parse)]
    pub passes: Passes,
    /// Variables the passes may fold to the scene's value (comma-separated; `*`: every
    /// variable bound once). A folded variable set to a new value specialises again.
    #[arg(long, value_delimiter = ',')]
    pub fold: Vec<String>,
    /// Write the programs as the launch ran them (after the passes) to this file.
    #[arg(long)]
    pub dump_ir: Option<PathBuf>,
    /// Print what the passes decided and how long they took.
    #[arg(long)]
    pub explain_passes: bool,
}

impl PassArgs {
    pub fn apply(&self, ctx: &mut Context) {
        ctx.config.passes.passes = self.passes.clone();
        ctx.config.passes.fold = self.fold.clone();
    }

    /// After the launches: the dump and the explanation asked for. Returns false when the
    /// dump could not be written.
    pub fn report(&self, ctx: &Context) -> bool {
        if self.explain_passes {
            match ctx.specialisation() {
                Some(s) => {
                    eprintln!(
                        "passes: ran {} time(s), the last in {:.2} ms",
                        s.runs,
                        s.time.as_secs_f64() * 1e3
                    );
                    for n in &s.notes {
                        eprintln!("  {n}");
                    }
                }
                None => eprintln!("passes: did not run (no launch)"),
            }
        }
        if let Some(path) = &self.dump_ir {
            let text = rtx_ir::print_module(ctx.module());
            if let Err(e) = rtx_scene::image::write_atomically(path, text.as_bytes()) {
                eprintln!("error: {e}");
                return false;
            }
        }
        true
    }
}
