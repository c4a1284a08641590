//! The domain passes on every launch: the context keeps the module as the application gave
//! it and, before each launch, runs the configured pass pipeline specialised to the
//! context's own facts (so an embedding application gets what a scene file gets). The
//! passes run again only when something they read changed: the facts (with bound values
//! only for the variables asked to be folded), the pipeline, or whether printf and
//! exceptions are on. Every executor runs the specialised module.

use crate::context::Context;
use crate::HostError;
use rtx_core::SceneFacts;
use rtx_ir::Verified;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Which passes run before a launch.
#[derive(Clone, Debug, PartialEq)]
pub enum Passes {
    /// None: the programs run as written.
    None,
    /// `rtx_passes::DEFAULT_PIPELINE`.
    Default,
    /// These passes, in order.
    List(Vec<String>),
}

impl Passes {
    /// `none`, `default`, or a comma-separated list of pass names (checked here).
    pub fn parse(s: &str) -> Result<Passes, String> {
        match s {
            "none" => Ok(Passes::None),
            "default" => Ok(Passes::Default),
            list => {
                let names: Vec<String> = list.split(',').map(|p| p.trim().to_string()).collect();
                for n in &names {
                    if rtx_passes::find(n).is_none() {
                        return Err(format!(
                            "no pass `{n}` (the passes are: {})",
                            rtx_passes::PASSES
                                .iter()
                                .map(|p| p.name)
                                .collect::<Vec<_>>()
                                .join(", ")
                        ));
                    }
                }
                Ok(Passes::List(names))
            }
        }
    }

    /// The pass names, in order.
    pub fn names(&self) -> Vec<&str> {
        match self {
            Passes::None => Vec::new(),
            Passes::Default => rtx_passes::DEFAULT_PIPELINE.to_vec(),
            Passes::List(l) => l.iter().map(|s| s.as_str()).collect(),
        }
    }
}

/// How the passes are configured for a context's launches.
#[derive(Clone, Debug, PartialEq)]
pub struct PassConfig {
    pub passes: Passes,
    /// Variables `fold-variables` may turn into constants (`*`: every one bound once).
    pub fold: Vec<String>,
}

impl Default for PassConfig {
    fn default() -> PassConfig {
        PassConfig {
            passes: Passes::Default,
            fold: Vec::new(),
        }
    }
}

/// What the last specialisation ran with and what it decided.
#[derive(Clone, Debug)]
pub struct Specialisation {
    key: Key,
    /// A note per decision a pass made (`rtxc --explain`).
    pub notes: Vec<String>,
    /// How long the passes took.
    pub time: Duration,
    /// How many times the passes have run for this context.
    pub runs: u32,
}

#[derive(Clone, Debug, PartialEq)]
struct Key {
    config: PassConfig,
    facts: SceneFacts,
    printf: bool,
    exceptions: bool,
}

impl Context {
    /// The module as the application gave it, before any pass.
    pub fn raw_verified(&self) -> &Verified {
        &self.raw
    }

    /// The last specialisation, if the passes have run.
    pub fn specialisation(&self) -> Option<&Specialisation> {
        self.specialised.as_ref()
    }

    /// Runs the configured passes over the raw module, specialised to the context's facts,
    /// unless the module is already specialised to what they read; every launch calls it.
    /// Returns whether the passes ran. The module keeps its declarations and programs (the
    /// passes change only program bodies), so handles and bindings stay valid.
    pub fn specialise(&mut self) -> Result<bool, HostError> {
        let mut facts = self.facts();
        let fold_all = self.config.passes.fold.iter().any(|f| f == "*");
        for b in &mut facts.bindings {
            if !fold_all && !self.config.passes.fold.contains(&b.name) {
                b.value = None;
            }
        }
        let key = Key {
            config: self.config.passes.clone(),
            facts,
            printf: self.config.interp.printf != rtx_core::config::PrintFilter::Off,
            exceptions: self.config.interp.exceptions,
        };
        if self.specialised.as_ref().is_some_and(|s| s.key == key) {
            return Ok(false);
        }
        let start = Instant::now();
        let names = key.config.passes.names();
        let (module, notes) = if names.is_empty() {
            (self.raw.clone(), Vec::new())
        } else {
            let o = rtx_passes::Options {
                scene: Some(key.facts.clone()),
                printf: key.printf,
                exceptions: key.exceptions,
                verify_each: false,
                fold_vars: key.config.fold.clone(),
            };
            let out = rtx_passes::run(&self.raw, &names, &o, |_, _| {})
                .map_err(|e| HostError::new(format!("pass {e}")))?;
            same_declarations(&self.raw, &out.module)?;
            (Arc::new(out.module), out.notes)
        };
        self.module = module;
        let runs = self.specialised.as_ref().map_or(0, |s| s.runs) + 1;
        self.specialised = Some(Specialisation {
            key,
            notes,
            time: start.elapsed(),
            runs,
        });
        Ok(true)
    }
}

/// The passes may change program bodies only: a handle or binding made against the raw
/// module must mean the same in the specialised one.
fn same_declarations(raw: &Verified, out: &Verified) -> Result<(), HostError> {
    let (a, b) = (raw.module(), out.module());
    let same = a.variables == b.variables
        && a.buffers == b.buffers
        && a.textures == b.textures
        && a.attributes == b.attributes
        && a.ray_types == b.ray_types
        && a.programs.len() == b.programs.len()
        && a.programs
            .iter()
            .zip(&b.programs)
            .all(|(p, q)| p.name == q.name && p.kind == q.kind);
    if same {
        Ok(())
    } else {
        Err(HostError::new(
            "internal error: a pass changed the module's declarations or programs",
        ))
    }
}
