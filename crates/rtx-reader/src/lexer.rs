//! The lexer. Newlines are tokens because an instruction is one line; `;` starts a comment.

use rtx_ir::Span;

#[derive(Clone, Debug, PartialEq)]
pub enum Tok {
    /// A word: keywords, names, opcodes with their dotted type suffixes, swizzles.
    Ident(String),
    /// A number-like word: `12`, `1e-4`, `0x1f`, `0f3f800000`, `2d`.
    Number(String),
    /// `%name`
    Reg(String),
    /// `@name`
    Global(String),
    Str(String),
    LBrace,
    RBrace,
    LParen,
    RParen,
    LAngle,
    RAngle,
    Comma,
    Colon,
    Equals,
    Minus,
    Arrow,
    Newline,
    Eof,
}

#[derive(Clone, Debug)]
pub struct Token {
    pub tok: Tok,
    pub span: Span,
}

/// A `;` comment: its byte offset, the text after the `;`, and whether it has a line of its own.
pub struct Comment {
    pub start: u32,
    pub text: String,
    pub own_line: bool,
}

pub struct LexError {
    pub span: Span,
    pub message: String,
}

pub fn describe(t: &Tok) -> String {
    match t {
        Tok::Ident(s) => format!("`{s}`"),
        Tok::Number(s) => format!("number `{s}`"),
        Tok::Reg(s) => format!("register `%{s}`"),
        Tok::Global(s) => format!("`@{s}`"),
        Tok::Str(_) => "a string".into(),
        Tok::LBrace => "`{`".into(),
        Tok::RBrace => "`}`".into(),
        Tok::LParen => "`(`".into(),
        Tok::RParen => "`)`".into(),
        Tok::LAngle => "`<`".into(),
        Tok::RAngle => "`>`".into(),
        Tok::Comma => "`,`".into(),
        Tok::Colon => "`:`".into(),
        Tok::Equals => "`=`".into(),
        Tok::Minus => "`-`".into(),
        Tok::Arrow => "`->`".into(),
        Tok::Newline => "end of line".into(),
        Tok::Eof => "end of file".into(),
    }
}

fn is_word(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_' || c == b'.'
}

/// Splits the source into tokens. Bad characters become errors and are skipped, so the
/// parser still sees the rest of the file.
pub fn lex(src: &str) -> (Vec<Token>, Vec<LexError>, Vec<Comment>) {
    let b = src.as_bytes();
    let mut toks = Vec::new();
    let mut errs = Vec::new();
    let mut comments = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let start = i;
        let mut push = |tok: Tok, end: usize| {
            toks.push(Token {
                tok,
                span: Span::new(start, end),
            })
        };
        match c {
            b'\n' => {
                push(Tok::Newline, i + 1);
                i += 1;
            }
            b' ' | b'\t' | b'\r' => i += 1,
            b';' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                let own_line = toks.last().is_none_or(|t: &Token| t.tok == Tok::Newline);
                comments.push(Comment {
                    start: start as u32,
                    text: src[start + 1..i].trim_end_matches('\r').to_string(),
                    own_line,
                });
            }
            b'{' | b'}' | b'(' | b')' | b'<' | b'>' | b',' | b':' | b'=' => {
                let tok = match c {
                    b'{' => Tok::LBrace,
                    b'}' => Tok::RBrace,
                    b'(' => Tok::LParen,
                    b')' => Tok::RParen,
                    b'<' => Tok::LAngle,
                    b'>' => Tok::RAngle,
                    b',' => Tok::Comma,
                    b':' => Tok::Colon,
                    _ => Tok::Equals,
                };
                push(tok, i + 1);
                i += 1;
            }
            b'-' => {
                if b.get(i + 1) == Some(&b'>') {
                    push(Tok::Arrow, i + 2);
                    i += 2;
                } else {
                    push(Tok::Minus, i + 1);
                    i += 1;
                }
            }
            b'%' | b'@' => {
                let mut j = i + 1;
                while j < b.len() && (b[j].is_ascii_alphanumeric() || b[j] == b'_') {
                    j += 1;
                }
                if j == i + 1 {
                    errs.push(LexError {
                        span: Span::new(i, i + 1),
                        message: format!("`{}` must be followed by a name", c as char),
                    });
                } else {
                    let name = src[i + 1..j].to_string();
                    push(
                        if c == b'%' {
                            Tok::Reg(name)
                        } else {
                            Tok::Global(name)
                        },
                        j,
                    );
                }
                i = j;
            }
            b'"' => {
                let mut j = i + 1;
                let mut s = String::new();
                let mut closed = false;
                while j < b.len() && b[j] != b'\n' {
                    match b[j] {
                        b'"' => {
                            closed = true;
                            j += 1;
                            break;
                        }
                        b'\\' => {
                            let esc = b.get(j + 1).copied();
                            match esc {
                                Some(b'n') => s.push('\n'),
                                Some(b't') => s.push('\t'),
                                Some(b'"') => s.push('"'),
                                Some(b'\\') => s.push('\\'),
                                Some(b'u') if b.get(j + 2) == Some(&b'{') => {
                                    let close = src[j + 3..].find('}').map(|k| j + 3 + k);
                                    let ch = close
                                        .and_then(|k| u32::from_str_radix(&src[j + 3..k], 16).ok())
                                        .and_then(char::from_u32);
                                    match (close, ch) {
                                        (Some(k), Some(ch)) => {
                                            s.push(ch);
                                            j = k + 1;
                                            continue;
                                        }
                                        _ => errs.push(LexError {
                                            span: Span::new(j, j + 2),
                                            message: "bad `\\u{...}` escape".into(),
                                        }),
                                    }
                                }
                                _ => errs.push(LexError {
                                    span: Span::new(j, (j + 2).min(b.len())),
                                    message: "unknown escape; use \\n, \\t, \\\", \\\\ or \\u{..}"
                                        .into(),
                                }),
                            }
                            j += 2;
                        }
                        _ => {
                            let ch = src[j..].chars().next().unwrap();
                            s.push(ch);
                            j += ch.len_utf8();
                        }
                    }
                }
                if !closed {
                    errs.push(LexError {
                        span: Span::new(i, j),
                        message: "unterminated string".into(),
                    });
                }
                push(Tok::Str(s), j);
                i = j;
            }
            c if c.is_ascii_digit() => {
                let mut j = i + 1;
                while j < b.len() {
                    let prev = b[j - 1];
                    let exp_sign = (b[j] == b'+' || b[j] == b'-')
                        && (prev == b'e' || prev == b'E')
                        && !src[i..j].starts_with("0x")
                        && !src[i..j].starts_with("0f")
                        && !src[i..j].starts_with("0d");
                    if is_word(b[j]) || exp_sign {
                        j += 1;
                    } else {
                        break;
                    }
                }
                push(Tok::Number(src[i..j].to_string()), j);
                i = j;
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let mut j = i;
                while j < b.len() && is_word(b[j]) {
                    j += 1;
                }
                push(Tok::Ident(src[i..j].to_string()), j);
                i = j;
            }
            _ => {
                let ch = src[i..].chars().next().unwrap();
                errs.push(LexError {
                    span: Span::new(i, i + ch.len_utf8()),
                    message: format!("unexpected character `{}`", ch.escape_debug()),
                });
                i += ch.len_utf8();
            }
        }
    }
    toks.push(Token {
        tok: Tok::Eof,
        span: Span::new(b.len(), b.len()),
    });
    (toks, errs, comments)
}
