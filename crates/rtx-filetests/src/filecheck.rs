//! A small FileCheck: `check:` matches a later line containing the text, `nextln:` the very
//! next line, `sameln:` the line of the previous match, `not:` asserts the text is absent
//! between the previous match and the next one. Matching is by substring.
//!
//! Written here rather than taken from the `filecheck` crate, which is unmaintained and pulls
//! in a regex engine for features these tests do not use.

#[derive(Clone, Debug, PartialEq)]
pub enum Directive {
    Check(String),
    NextLn(String),
    SameLn(String),
    Not(String),
}

/// Extracts directives from `; check: ...` style comment lines.
pub fn directives(src: &str) -> Vec<Directive> {
    let mut out = Vec::new();
    for line in src.lines() {
        let Some(rest) = line.trim_start().strip_prefix(';') else {
            continue;
        };
        let rest = rest.trim_start();
        for (k, make) in [
            ("check:", Directive::Check as fn(String) -> Directive),
            ("nextln:", Directive::NextLn),
            ("sameln:", Directive::SameLn),
            ("not:", Directive::Not),
        ] {
            if let Some(text) = rest.strip_prefix(k) {
                out.push(make(text.trim().to_string()));
            }
        }
    }
    out
}

/// Checks `output` against the directives; the error says which directive failed.
pub fn check(output: &str, dirs: &[Directive]) -> Result<(), String> {
    let lines: Vec<&str> = output.lines().collect();
    let mut pos = 0usize; // next line to search from
    let mut last: Option<usize> = None;
    let mut pending_not: Vec<&str> = Vec::new();
    for d in dirs {
        let found = match d {
            Directive::Not(t) => {
                pending_not.push(t);
                continue;
            }
            Directive::Check(t) => (pos..lines.len()).find(|i| lines[*i].contains(t.as_str())),
            Directive::NextLn(t) => {
                let i = last.map_or(0, |l| l + 1);
                (i < lines.len() && lines[i].contains(t.as_str())).then_some(i)
            }
            Directive::SameLn(t) => last.filter(|l| lines[*l].contains(t.as_str())),
        };
        let Some(i) = found else {
            return Err(format!(
                "directive {d:?} did not match after line {}",
                last.map_or(0, |l| l + 1)
            ));
        };
        for t in pending_not.drain(..) {
            if let Some(bad) = (pos..i).find(|k| lines[*k].contains(t)) {
                return Err(format!(
                    "`not: {t}` matched line {}: {}",
                    bad + 1,
                    lines[bad]
                ));
            }
        }
        last = Some(i);
        pos = i + 1;
    }
    for t in pending_not {
        if let Some(bad) = (pos..lines.len()).find(|k| lines[*k].contains(t)) {
            return Err(format!(
                "`not: {t}` matched line {}: {}",
                bad + 1,
                lines[bad]
            ));
        }
    }
    Ok(())
}
