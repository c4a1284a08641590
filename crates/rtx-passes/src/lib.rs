//! The domain passes (paper section 6): verified IR in, verified IR out.
//!
//! Passes are named and run in a pipeline; the verifier runs after every pass in debug and
//! test builds (and when asked), so a pass that breaks the IR is caught at the pass that
//! broke it. `rtxc opt` drives this crate; the backends run [`DEFAULT_PIPELINE`].

// Dataflow over blocks reads several per-block tables at the same index: index loops are
// the clear form.
#![allow(clippy::needless_range_loop)]

mod analyze;
pub mod cfg;
mod cleanup;
mod elide;
mod licm;
pub mod liveness;
mod split;

use rtx_ir::{Module, Verified};

pub use rtx_core::{SceneFacts, VarBinding};

#[derive(Clone, Debug)]
pub struct Options {
    /// The scene, when known: scene-dependent passes do nothing without it.
    pub scene: Option<SceneFacts>,
    /// Whether `printf` is enabled for the launch.
    pub printf: bool,
    /// Whether exceptions run the exception program (when not, they end the launch index).
    pub exceptions: bool,
    /// Verify after every pass even in release builds.
    pub verify_each: bool,
    /// Variables `fold-variables` may turn into constants (`*` for every one the scene
    /// binds once).
    pub fold_vars: Vec<String>,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            scene: None,
            printf: true,
            exceptions: true,
            verify_each: false,
            fold_vars: Vec::new(),
        }
    }
}

/// A named pass.
pub struct Pass {
    pub name: &'static str,
    pub summary: &'static str,
    run: fn(&mut Module, &Options, &mut Vec<String>) -> bool,
}

pub const PASSES: &[Pass] = &[
    Pass {
        name: "analyze",
        summary: "record buffer use, attribute and payload exchange, and the traversal variant a scene needs (changes nothing)",
        run: analyze::analyze,
    },
    Pass {
        name: "elide-printf",
        summary: "remove printf when printing is disabled for the launch",
        run: elide::elide_printf,
    },
    Pass {
        name: "elide-exceptions",
        summary: "exception programs shrink to ret when exceptions are disabled for the launch",
        run: elide::elide_exceptions,
    },
    Pass {
        name: "elide-transforms",
        summary: "xform becomes a copy when the scene has no Transform node",
        run: elide::elide_transforms,
    },
    Pass {
        name: "elide-attributes",
        summary: "st.attr of attributes that no hit program reads is removed",
        run: elide::elide_attributes,
    },
    Pass {
        name: "fold-variables",
        summary: "ld.var of a variable the scene binds once becomes a constant (only the variables asked for)",
        run: elide::fold_variables,
    },
    Pass {
        name: "resolve-variables",
        summary: "ld.var becomes ld.scoped, searching only the scopes that bind the variable in the scene",
        run: elide::resolve_variables,
    },
    Pass {
        name: "licm",
        summary: "hoist loop-invariant pure instructions, ld.var and the launch index into the loop preheader",
        run: |m, _, n| licm::licm(m, n),
    },
    Pass {
        name: "const-fold",
        summary: "constant propagation and folding with the interpreter's arithmetic; cbr on a constant becomes bra",
        run: |m, _, n| cleanup::const_fold(m, n),
    },
    Pass {
        name: "copy-prop",
        summary: "reads of a copy read its source while neither is rewritten",
        run: |m, _, n| cleanup::copy_prop(m, n),
    },
    Pass {
        name: "simplify-cfg",
        summary: "thread jumps, merge straight-line blocks, drop unreachable blocks",
        run: |m, _, n| cleanup::simplify_cfg(m, n),
    },
    Pass {
        name: "dce",
        summary: "remove instructions whose results are unused and that have no effect, then unused registers",
        run: |m, _, n| cleanup::dce(m, n),
    },
    Pass {
        name: "split-continuations",
        summary: "split programs at trace/call/report/visit: save live registers, rematerialise what can be recomputed",
        run: |m, _, n| split::split_continuations(m, n),
    },
    Pass {
        name: "cleanup",
        summary: "const-fold, copy-prop, simplify-cfg, dce and elide-attributes repeated until nothing changes (at most 8 rounds)",
        run: cleanup_to_fixed_point,
    },
];

/// Each cleanup pass exposes work for the others (a dead copy frees its source for copy
/// propagation, a folded branch removes a block), so they run in rounds.
fn cleanup_to_fixed_point(m: &mut Module, o: &Options, notes: &mut Vec<String>) -> bool {
    let mut any = false;
    for _ in 0..8 {
        let mut changed = cleanup::const_fold(m, notes);
        changed |= cleanup::copy_prop(m, notes);
        changed |= cleanup::simplify_cfg(m, notes);
        changed |= cleanup::dce(m, notes);
        // dce may remove the last `ld.attr` of an attribute.
        changed |= elide::elide_attributes(m, o, notes);
        if !changed {
            break;
        }
        any = true;
    }
    any
}

/// The pipeline the backends use, in order: scene-driven elision first (printf, transforms,
/// variables folded on request), because it exposes dead code; then the cleanup rounds
/// (folding exposes constant branches, copy propagation dead copies, dce unread
/// attributes); then loop-invariant hoisting, and cleanup again for what it exposed.
/// Continuation splitting comes last: it works on the cleaned-up program, its cost (bytes
/// saved per trace) depends on how little is live, and what it produces is the backends'
/// input.
pub const DEFAULT_PIPELINE: &[&str] = &[
    "analyze",
    "elide-printf",
    "elide-exceptions",
    "elide-transforms",
    "fold-variables",
    "resolve-variables",
    "cleanup",
    "licm",
    "cleanup",
    "split-continuations",
];

pub fn find(name: &str) -> Option<&'static Pass> {
    PASSES.iter().find(|p| p.name == name)
}

#[derive(Debug)]
pub struct PassError {
    pub pass: String,
    pub message: String,
}

impl std::fmt::Display for PassError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}: {}", self.pass, self.message)
    }
}

/// The result of a pipeline: the module and a note of each decision a pass made.
pub struct Output {
    pub module: Verified,
    pub notes: Vec<String>,
}

/// Runs `pipeline` on `v`. `after(pass, module)` sees the module after each pass.
pub fn run(
    v: &Verified,
    pipeline: &[&str],
    o: &Options,
    mut after: impl FnMut(&str, &Module),
) -> Result<Output, PassError> {
    let original = v.module().clone();
    let mut m = original.clone();
    let mut notes = Vec::new();
    for name in pipeline {
        let pass = find(name).ok_or_else(|| PassError {
            pass: name.to_string(),
            message: format!(
                "no such pass (the passes are: {})",
                PASSES.iter().map(|p| p.name).collect::<Vec<_>>().join(", ")
            ),
        })?;
        (pass.run)(&mut m, o, &mut notes);
        keep_continuation_forms(&original, &mut m);
        if cfg!(debug_assertions) || o.verify_each {
            if let Err(errs) = rtx_ir::verify(&m) {
                return Err(PassError {
                    pass: name.to_string(),
                    message: format!(
                        "the pass produced invalid IR: {}\n{}",
                        errs.iter()
                            .map(|e| e.message.clone())
                            .collect::<Vec<_>>()
                            .join("; "),
                        rtx_ir::print_module(&m)
                    ),
                });
            }
        }
        after(name, &m);
    }
    drop_stale_comments(&original, &mut m);
    let module = Verified::new(m).map_err(|errs| PassError {
        pass: "verify".into(),
        message: errs
            .iter()
            .map(|e| e.message.clone())
            .collect::<Vec<_>>()
            .join("; "),
    })?;
    Ok(Output { module, notes })
}

/// A program already in continuation form (the pipeline's own output, run through it again)
/// is left as it is: the cleanup passes assume registers live across a suspension, which
/// continuation form forbids, so running them over it could read a clobbered register.
fn keep_continuation_forms(original: &Module, m: &mut Module) {
    for (p, o) in m.programs.iter_mut().zip(&original.programs) {
        if o.continuation.is_some() {
            *p = o.clone();
        }
    }
}

/// Comments inside a program's body are anchored to instruction and block positions; a
/// program the passes changed keeps only its leading comment.
fn drop_stale_comments(original: &Module, m: &mut Module) {
    use rtx_ir::Anchor;
    let changed: Vec<u32> = (0..m.programs.len())
        .filter(|&i| original.programs.get(i) != Some(&m.programs[i]))
        .map(|i| i as u32)
        .collect();
    let stale = |a: &Anchor| match *a {
        Anchor::Reg(p, _) | Anchor::Block(p, _) | Anchor::Inst(p, _, _) | Anchor::ProgramEnd(p) => {
            changed.contains(&p)
        }
        _ => false,
    };
    m.comments.leading.retain(|a, _| !stale(a));
    m.comments.trailing.retain(|a, _| !stale(a));
}
