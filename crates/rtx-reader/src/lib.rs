//! The text reader for the rtx IR, and the diagnostics that parse and verifier errors are
//! shown with. Backends never depend on this crate: it exists for tools and tests.

mod lexer;
mod names;
mod parser;

pub use parser::{parse, parse_const};

use codespan_reporting::diagnostic::{Diagnostic as CsDiagnostic, Label};
use codespan_reporting::files::SimpleFile;
use codespan_reporting::term::{self, Chars, Config};
use rtx_ir::Span;

/// A parse or verifier error with its place in the source.
#[derive(Clone, Debug, PartialEq)]
pub struct Diagnostic {
    pub span: Span,
    pub message: String,
    pub notes: Vec<String>,
}

impl Diagnostic {
    pub fn new(span: Span, message: impl Into<String>) -> Diagnostic {
        Diagnostic {
            span,
            message: message.into(),
            notes: Vec::new(),
        }
    }
}

impl From<&rtx_ir::VerifierError> for Diagnostic {
    fn from(e: &rtx_ir::VerifierError) -> Diagnostic {
        Diagnostic {
            span: e.span,
            message: e.message.clone(),
            notes: e.note.iter().cloned().collect(),
        }
    }
}

/// Renders diagnostics as `error: ...` with `file:line:col` and a caret excerpt. Plain ASCII
/// and no colour, so the text is stable for golden tests and every terminal.
pub fn render(file_name: &str, source: &str, diags: &[Diagnostic]) -> String {
    let file = SimpleFile::new(file_name, source);
    let mut config = Config {
        chars: Chars::ascii(),
        ..Config::default()
    };
    config.start_context_lines = 0;
    config.end_context_lines = 0;
    let mut out = String::new();
    for d in diags {
        let start = (d.span.start as usize).min(source.len());
        let end = (d.span.end as usize).clamp(start, source.len());
        let cs = CsDiagnostic::error()
            .with_message(&d.message)
            .with_labels(vec![Label::primary((), start..end)])
            .with_notes(d.notes.clone());
        let mut buf = codespan_reporting::term::termcolor::NoColor::new(Vec::new());
        if term::emit(&mut buf, &config, &file, &cs).is_ok() {
            out.push_str(&String::from_utf8_lossy(&buf.into_inner()));
        } else {
            out.push_str(&format!("error: {}\n", d.message));
        }
    }
    out
}

/// Parses and verifies, returning diagnostics for either stage.
pub fn parse_and_verify(source: &str) -> Result<rtx_ir::Verified, Vec<Diagnostic>> {
    let module = parse(source)?;
    rtx_ir::Verified::new(module).map_err(|errs| errs.iter().map(Diagnostic::from).collect())
}
