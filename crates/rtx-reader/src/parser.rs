//! The parser: tokens to a [`Module`], with recovery to the next line after an error.
//!
//! It runs in three sweeps over the tokens so that names may be used before they are
//! declared: (0) struct names, (1) declarations and program headers, skipping bodies,
//! (2) program bodies. It checks syntax and resolves names; types are the verifier's job,
//! except that immediates take the type the opcode table gives their position.

use crate::lexer::{describe, lex, Tok, Token};
use crate::names::{NameKind, Names};
use crate::Diagnostic;
use rtx_ir::typing;
use rtx_ir::*;
use std::collections::HashMap;

/// Stop collecting after this many errors, so a binary file does not print a million lines.
const MAX_ERRORS: usize = 50;

type PResult<T> = Result<T, Diagnostic>;

mod comments;
mod consts;
use comments::attach_comments;

pub fn parse(src: &str) -> Result<Module, Vec<Diagnostic>> {
    let (toks, lex_errors, comments) = lex(src);
    let mut p = Parser {
        toks,
        pos: 0,
        errors: Vec::new(),
        m: Module::default(),
        ends: Vec::new(),
        names: Names::default(),
    };
    for e in lex_errors {
        p.errors.push(Diagnostic::new(e.span, e.message));
    }
    p.module();
    attach_comments(&mut p.m, &p.ends, comments, src.len());
    if p.errors.is_empty() {
        Ok(p.m)
    } else {
        p.errors.truncate(MAX_ERRORS);
        Err(p.errors)
    }
}

/// Parses a constant of type `ty` from text such as `1.5`, `<1, 2, 3>` or `-inf`.
pub fn parse_const(text: &str, ty: Type) -> Result<Const, String> {
    let (toks, errs, _) = lex(text);
    if let Some(e) = errs.first() {
        return Err(e.message.clone());
    }
    let mut p = Parser {
        toks,
        pos: 0,
        errors: Vec::new(),
        m: Module::default(),
        ends: Vec::new(),
        names: Names::default(),
    };
    let c = p.constant(ty).map_err(|d| d.message)?;
    if !matches!(p.peek(), Tok::Eof | Tok::Newline) {
        return Err(format!(
            "unexpected {} after the constant",
            describe(p.peek())
        ));
    }
    Ok(c)
}

struct Parser {
    toks: Vec<Token>,
    pos: usize,
    errors: Vec<Diagnostic>,
    m: Module,
    /// Byte offset of each program's closing brace, for comments before it.
    ends: Vec<u32>,
    names: Names,
}

struct Header {
    prog: ProgId,
    body_start: usize,
    body_end: usize,
}

impl Parser {
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].tok
    }
    fn peek_at(&self, k: usize) -> &Tok {
        &self.toks[(self.pos + k).min(self.toks.len() - 1)].tok
    }
    fn span(&self) -> Span {
        self.toks[self.pos].span
    }
    fn prev_end(&self) -> u32 {
        if self.pos == 0 {
            0
        } else {
            self.toks[self.pos - 1].span.end
        }
    }
    fn bump(&mut self) -> Token {
        let t = self.toks[self.pos].clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }
    fn error<T>(&self, msg: impl Into<String>) -> PResult<T> {
        Err(Diagnostic::new(self.span(), msg))
    }
    fn unexpected<T>(&self, what: &str) -> PResult<T> {
        self.error(format!("expected {what}, found {}", describe(self.peek())))
    }
    fn expect(&mut self, t: Tok, what: &str) -> PResult<Span> {
        if *self.peek() == t {
            Ok(self.bump().span)
        } else {
            self.unexpected(what)
        }
    }
    fn eat(&mut self, t: &Tok) -> bool {
        if self.peek() == t {
            self.bump();
            true
        } else {
            false
        }
    }
    fn ident(&mut self, what: &str) -> PResult<(String, Span)> {
        match self.peek().clone() {
            Tok::Ident(s) => {
                let span = self.bump().span;
                Ok((s, span))
            }
            _ => self.unexpected(what),
        }
    }
    /// A declared name: an identifier without dots.
    fn name(&mut self, what: &str) -> PResult<(String, Span)> {
        let (s, span) = self.ident(what)?;
        if s.contains('.') {
            return Err(Diagnostic::new(
                span,
                format!("`{s}` is not a valid name (names cannot contain `.`)"),
            ));
        }
        Ok((s, span))
    }
    fn skip_newlines(&mut self) {
        while *self.peek() == Tok::Newline {
            self.bump();
        }
    }
    fn end_of_line(&mut self) -> PResult<()> {
        match self.peek() {
            Tok::Newline => {
                self.bump();
                Ok(())
            }
            Tok::Eof | Tok::RBrace => Ok(()),
            _ => self.unexpected("end of line"),
        }
    }
    /// Error recovery: skip past the current line (never past a closing brace at depth 0).
    fn recover(&mut self, d: Diagnostic) {
        if self.errors.len() < MAX_ERRORS {
            self.errors.push(d);
        }
        let mut depth = 0i32;
        loop {
            match self.peek() {
                Tok::Eof => return,
                Tok::Newline if depth <= 0 => {
                    self.bump();
                    return;
                }
                Tok::LBrace => depth += 1,
                Tok::RBrace => {
                    if depth <= 0 {
                        return;
                    }
                    depth -= 1
                }
                _ => {}
            }
            self.bump();
        }
    }

    fn ty(&mut self) -> PResult<Type> {
        let (s, span) = self.ident("a type")?;
        self.parse_type(&s)
            .ok_or_else(|| Diagnostic::new(span, format!("unknown type `{s}`")))
    }

    /// A built-in type or a struct's name (`Module::parse_type` through the index).
    fn parse_type(&self, s: &str) -> Option<Type> {
        rtx_ir::types::parse_builtin_type(s).or_else(|| {
            self.names
                .structs
                .get(s)
                .map(|&i| Type::Struct(StructId::new(i as usize)))
        })
    }

    fn module(&mut self) {
        // Sweep 0: struct names, so that any declaration may use any struct.
        let mut depth = 0;
        for i in 0..self.toks.len() {
            match &self.toks[i].tok {
                Tok::LBrace => depth += 1,
                Tok::RBrace => depth -= 1,
                Tok::Ident(k) if k == "struct" && depth == 0 => {
                    if let Some(Tok::Ident(name)) = self.toks.get(i + 1).map(|t| &t.tok) {
                        let span = self.toks[i + 1].span;
                        let id = self.m.structs.len() as u32;
                        self.names.structs.entry(name.clone()).or_insert(id);
                        self.names.struct_at.insert(span.start, id);
                        self.m.structs.push(StructDecl {
                            name: name.clone(),
                            fields: Vec::new(),
                            span,
                        });
                    }
                }
                _ => {}
            }
        }
        // Sweep 1: declarations and program headers.
        let mut headers = Vec::new();
        loop {
            self.skip_newlines();
            let r = match self.peek().clone() {
                Tok::Eof => break,
                Tok::Ident(k) => match k.as_str() {
                    "struct" => self.struct_decl(),
                    "ray_type" => self.ray_type_decl(),
                    "variable" => self.variable_decl(),
                    "buffer" => self.buffer_decl(),
                    "texture" => self.texture_decl(),
                    "attribute" => self.attribute_decl(),
                    _ => match ProgramKind::from_keyword(&k) {
                        Some(kind) => match self.program_header(kind) {
                            Ok(h) => {
                                headers.push(h);
                                Ok(())
                            }
                            Err(e) => Err(e),
                        },
                        None => self.error(format!("expected a declaration or a program, found `{k}` (programs start with a kind: raygen, intersection, bounds, closest_hit, any_hit, miss, exception, visit, callable)")),
                    },
                },
                Tok::RBrace => {
                    let e = self.error("unmatched `}`");
                    self.bump();
                    e
                }
                _ => self.unexpected("a declaration or a program"),
            };
            if let Err(e) = r {
                self.recover(e);
            }
        }
        // Sweep 2: program bodies.
        self.names.index_declarations(&self.m);
        for h in headers {
            self.pos = h.body_start;
            self.program_body(&h);
        }
    }

    fn struct_decl(&mut self) -> PResult<()> {
        self.bump();
        let (name, nspan) = self.name("a struct name")?;
        // Sweep 0 registered the struct under this name token; find it by position.
        let index = match self.names.struct_at.get(&nspan.start) {
            Some(&i) => i as usize,
            None => {
                self.m.structs.push(StructDecl {
                    name,
                    fields: Vec::new(),
                    span: nspan,
                });
                self.m.structs.len() - 1
            }
        };
        self.expect(Tok::LBrace, "`{`")?;
        let mut fields = Vec::new();
        loop {
            self.skip_newlines();
            if self.eat(&Tok::RBrace) {
                break;
            }
            let (fname, _) = self.name("a field name or `}`")?;
            self.expect(Tok::Colon, "`:`")?;
            let ty = self.ty()?;
            fields.push(StructField { name: fname, ty });
            if !self.eat(&Tok::Comma) {
                self.skip_newlines();
                self.expect(Tok::RBrace, "`,` or `}`")?;
                break;
            }
        }
        self.m.structs[index].fields = fields;
        self.end_of_line()
    }

    fn ray_type_decl(&mut self) -> PResult<()> {
        let start = self.bump().span;
        let (name, _) = self.name("a ray type name")?;
        self.expect(Tok::Equals, "`=`")?;
        let index = match self.peek().clone() {
            Tok::Number(n) => {
                let span = self.bump().span;
                n.parse::<u32>().map_err(|_| {
                    Diagnostic::new(span, format!("ray type index `{n}` is not a u32"))
                })?
            }
            _ => return self.unexpected("a ray type index"),
        };
        self.expect(Tok::Comma, "`,`")?;
        let tspan = self.span();
        let payload = match self.ty()? {
            Type::Struct(s) => s,
            t => {
                return Err(Diagnostic::new(
                    tspan,
                    format!(
                        "a ray payload must be a struct, not `{}`",
                        self.m.type_name(t)
                    ),
                ))
            }
        };
        let span = Span {
            start: start.start,
            end: self.prev_end(),
        };
        self.m.ray_types.push(RayTypeDecl {
            name,
            index,
            payload,
            span,
        });
        self.end_of_line()
    }

    fn name_and_type(&mut self, what: &str) -> PResult<(String, Type, Span)> {
        let start = self.bump().span;
        let (name, _) = self.name(what)?;
        self.expect(Tok::Colon, "`:`")?;
        let ty = self.ty()?;
        Ok((
            name,
            ty,
            Span {
                start: start.start,
                end: self.prev_end(),
            },
        ))
    }

    fn variable_decl(&mut self) -> PResult<()> {
        let (name, ty, span) = self.name_and_type("a variable name")?;
        self.m.variables.push(VarDecl { name, ty, span });
        self.end_of_line()
    }

    fn attribute_decl(&mut self) -> PResult<()> {
        let (name, ty, span) = self.name_and_type("an attribute name")?;
        self.m.attributes.push(AttrDecl { name, ty, span });
        self.end_of_line()
    }

    fn dims(&mut self) -> PResult<u8> {
        match self.peek().clone() {
            Tok::Number(n) if n.ends_with('d') => {
                let span = self.bump().span;
                match n.as_str() {
                    "1d" => Ok(1),
                    "2d" => Ok(2),
                    "3d" => Ok(3),
                    _ => Err(Diagnostic::new(
                        span,
                        format!("`{n}`: buffers and textures have 1d, 2d or 3d"),
                    )),
                }
            }
            _ => self.unexpected("a dimensionality (1d, 2d or 3d)"),
        }
    }

    fn buffer_decl(&mut self) -> PResult<()> {
        let (name, elem, _) = self.name_and_type("a buffer name")?;
        self.expect(Tok::Comma, "`,`")?;
        let dims = self.dims()?;
        self.expect(Tok::Comma, "`,`")?;
        let (acc, aspan) = self.ident("an access mode (read, write or read_write)")?;
        let access = Access::from_keyword(&acc).ok_or_else(|| {
            Diagnostic::new(
                aspan,
                format!("unknown access mode `{acc}`; use read, write or read_write"),
            )
        })?;
        let span = self.line_span_of_decl();
        self.m.buffers.push(BufferDecl {
            name,
            elem,
            dims,
            access,
            span,
        });
        self.end_of_line()
    }

    fn texture_decl(&mut self) -> PResult<()> {
        let (name, elem, _) = self.name_and_type("a texture name")?;
        self.expect(Tok::Comma, "`,`")?;
        let dims = self.dims()?;
        let span = self.line_span_of_decl();
        self.m.textures.push(TextureDecl {
            name,
            elem,
            dims,
            span,
        });
        self.end_of_line()
    }

    /// The span from the start of the current line's first token to the last token read.
    fn line_span_of_decl(&self) -> Span {
        let mut i = self.pos.saturating_sub(1);
        while i > 0 && self.toks[i - 1].tok != Tok::Newline {
            i -= 1;
        }
        Span {
            start: self.toks[i].span.start,
            end: self.prev_end(),
        }
    }

    fn program_header(&mut self, kind: ProgramKind) -> PResult<Header> {
        let start = self.bump().span;
        let name = match self.peek().clone() {
            Tok::Global(n) => {
                self.bump();
                n
            }
            _ => return self.unexpected("a program name like `@name`"),
        };
        let mut prog = Program {
            name,
            kind,
            payload: None,
            params: Vec::new(),
            ret: None,
            continuation: None,
            regs: Vec::new(),
            blocks: Vec::new(),
            span: start,
        };
        if self.eat(&Tok::LParen) && !self.eat(&Tok::RParen) {
            let mut params = std::collections::HashSet::new();
            loop {
                let (r, rspan) = match self.peek().clone() {
                    Tok::Reg(r) => (r, self.bump().span),
                    _ => return self.unexpected("a parameter register like `%x`"),
                };
                self.expect(Tok::Colon, "`:`")?;
                let ty = self.ty()?;
                if !params.insert(r.clone()) {
                    return Err(Diagnostic::new(
                        rspan,
                        format!("parameter `%{r}` is declared twice"),
                    ));
                }
                prog.params.push(Reg::new(prog.regs.len()));
                prog.regs.push(RegDecl {
                    name: r,
                    ty,
                    span: rspan,
                });
                if self.eat(&Tok::RParen) {
                    break;
                }
                self.expect(Tok::Comma, "`,` or `)`")?;
            }
        }
        if self.eat(&Tok::Arrow) {
            prog.ret = Some(self.ty()?);
        }
        if let Tok::Ident(k) = self.peek() {
            if k == "payload" {
                self.bump();
                let tspan = self.span();
                match self.ty()? {
                    Type::Struct(s) => prog.payload = Some(s),
                    t => {
                        return Err(Diagnostic::new(
                            tspan,
                            format!("a payload must be a struct, not `{}`", self.m.type_name(t)),
                        ))
                    }
                }
            }
        }
        if let Tok::Ident(k) = self.peek() {
            if k == "continuation" {
                self.bump();
                match self.peek().clone() {
                    Tok::Number(n) => {
                        let span = self.bump().span;
                        prog.continuation = Some(n.parse::<u32>().map_err(|_| {
                            Diagnostic::new(
                                span,
                                format!("`{n}`: a continuation size is a byte count"),
                            )
                        })?);
                    }
                    _ => return self.unexpected("the continuation frame size in bytes"),
                }
            }
        }
        prog.span = Span {
            start: start.start,
            end: self.prev_end(),
        };
        if *self.peek() != Tok::LBrace {
            return self.unexpected("`{`");
        }
        let body_start = self.pos;
        // Skip the body; it is parsed once all headers are known.
        let mut depth = 0;
        loop {
            match self.peek() {
                Tok::LBrace => depth += 1,
                Tok::RBrace => {
                    depth -= 1;
                    if depth == 0 {
                        break;
                    }
                }
                Tok::Eof => {
                    return Err(Diagnostic::new(
                        self.toks[body_start].span,
                        format!("the body of `@{}` is not closed with `}}`", prog.name),
                    ));
                }
                _ => {}
            }
            self.bump();
        }
        let body_end = self.pos;
        self.ends.push(self.span().start);
        self.bump();
        let id = ProgId::new(self.m.programs.len());
        self.m.programs.push(prog);
        Ok(Header {
            prog: id,
            body_start,
            body_end,
        })
    }

    fn program_body(&mut self, h: &Header) {
        let pi = h.prog.index();
        let mut prog = std::mem::replace(&mut self.m.programs[pi], empty_program());
        self.names.regs.clear();
        for (i, r) in prog.regs.iter().enumerate() {
            self.names.regs.entry(r.name.clone()).or_insert(i as u32);
        }
        self.names.blocks.clear();
        // Pre-scan labels: `name :` at the start of a line; the token of each, to its block.
        let mut label_at: HashMap<usize, usize> = HashMap::new();
        for i in h.body_start + 1..h.body_end {
            if let (Tok::Ident(n), Some(Tok::Colon)) =
                (&self.toks[i].tok, self.toks.get(i + 1).map(|t| &t.tok))
            {
                let at_line_start = matches!(self.toks[i - 1].tok, Tok::Newline | Tok::LBrace);
                if at_line_start {
                    if self.names.blocks.contains_key(n) {
                        self.errors.push(Diagnostic::new(
                            self.toks[i].span,
                            format!("block `{n}` is defined twice"),
                        ));
                    } else {
                        self.names
                            .blocks
                            .insert(n.clone(), prog.blocks.len() as u32);
                    }
                    label_at.insert(i, prog.blocks.len());
                    prog.blocks.push(BlockData {
                        name: n.clone(),
                        insts: Vec::new(),
                        span: self.toks[i].span,
                    });
                }
            }
        }
        self.pos = h.body_start + 1;
        let mut current: Option<usize> = None;
        while self.pos < h.body_end {
            self.skip_newlines();
            if self.pos >= h.body_end {
                break;
            }
            let r = match self.peek().clone() {
                Tok::Ident(k) if k == "reg" => {
                    if current.is_some() {
                        self.error("`reg` declarations come before the first block")
                    } else {
                        self.reg_decl(&mut prog)
                    }
                }
                _ if label_at.contains_key(&self.pos) => {
                    current = label_at.get(&self.pos).copied();
                    self.bump();
                    self.bump();
                    Ok(())
                }
                _ => match current {
                    None => self.error("expected `reg` or a block label like `entry:` before the first instruction"),
                    Some(b) => self.instruction(&prog).map(|inst| prog.blocks[b].insts.push(inst)),
                },
            };
            if let Err(e) = r {
                self.recover(e);
            }
        }
        self.m.programs[pi] = prog;
    }

    fn reg_decl(&mut self, prog: &mut Program) -> PResult<()> {
        self.bump();
        loop {
            let (r, rspan) = match self.peek().clone() {
                Tok::Reg(r) => (r, self.bump().span),
                _ => return self.unexpected("a register like `%x`"),
            };
            self.expect(Tok::Colon, "`:`")?;
            let ty = self.ty()?;
            if self.names.regs.contains_key(&r) {
                return Err(Diagnostic::new(
                    rspan,
                    format!("register `%{r}` is declared twice"),
                ));
            }
            self.names.regs.insert(r.clone(), prog.regs.len() as u32);
            prog.regs.push(RegDecl {
                name: r,
                ty,
                span: rspan,
            });
            if !self.eat(&Tok::Comma) {
                break;
            }
        }
        self.end_of_line()
    }

    fn find_reg(&self, name: &str) -> Option<Reg> {
        self.names.regs.get(name).map(|&r| Reg::new(r as usize))
    }

    fn instruction(&mut self, prog: &Program) -> PResult<Inst> {
        let start = self.span();
        let mut dst = None;
        if let (Tok::Reg(r), Tok::Equals) = (self.peek().clone(), self.peek_at(1).clone()) {
            let span = self.span();
            dst = Some(self.find_reg(&r).ok_or_else(|| {
                Diagnostic::new(
                    span,
                    format!("register `%{r}` is not declared (add `reg %{r}: TYPE`)"),
                )
            })?);
            self.bump();
            self.bump();
        }
        let (word, wspan) = self.ident("an instruction")?;
        let parts: Vec<&str> = word.split('.').collect();
        let (opcode, nparts) = (1..=parts.len())
            .rev()
            .find_map(|k| Opcode::from_keyword(&parts[..k].join(".")).map(|o| (o, k)))
            .ok_or_else(|| Diagnostic::new(wspan, format!("unknown instruction `{}`", parts[0])))?;
        let suffixes = &parts[nparts..];
        if suffixes.len() > 2 || suffixes.iter().any(|s| s.is_empty()) {
            return Err(Diagnostic::new(
                wspan,
                format!("`{word}`: an instruction takes at most two type suffixes"),
            ));
        }
        let mut types = Vec::new();
        for s in suffixes {
            types.push(self.parse_type(s).ok_or_else(|| {
                Diagnostic::new(wspan, format!("unknown type `{s}` in `{word}`"))
            })?);
        }
        let mut inst = Inst {
            opcode,
            ty: types.first().copied(),
            src_ty: types.get(1).copied(),
            dst,
            args: Vec::new(),
            span: start,
        };
        let info = opcode.info();
        let mut i = 0;
        loop {
            let kind = if i < info.operands.len() {
                if i > 0 {
                    self.expect(Tok::Comma, "`,`")?;
                }
                info.operands[i]
            } else if let Some(v) = info.variadic {
                let more = if i == 0 {
                    !matches!(self.peek(), Tok::Newline | Tok::Eof | Tok::RBrace)
                } else {
                    self.eat(&Tok::Comma)
                };
                if !more {
                    break;
                }
                v
            } else {
                break;
            };
            if i >= 64 {
                return self.error("too many operands");
            }
            let a = self.operand(prog, &inst, i, kind)?;
            inst.args.push(a);
            i += 1;
        }
        inst.span = Span {
            start: start.start,
            end: self.prev_end(),
        };
        self.end_of_line()?;
        Ok(inst)
    }

    fn operand(
        &mut self,
        prog: &Program,
        inst: &Inst,
        i: usize,
        kind: rtx_ir::opcodes::OperandKind,
    ) -> PResult<Operand> {
        use rtx_ir::opcodes::OperandKind as K;
        match kind {
            K::Value(_) | K::InOutReg => {
                if let Tok::Reg(r) = self.peek().clone() {
                    let span = self.bump().span;
                    return self.find_reg(&r).map(Operand::Reg).ok_or_else(|| {
                        Diagnostic::new(
                            span,
                            format!("register `%{r}` is not declared (add `reg %{r}: TYPE`)"),
                        )
                    });
                }
                let K::Value(rule) = kind else {
                    return self.unexpected("a register");
                };
                if !matches!(
                    self.peek(),
                    Tok::Number(_) | Tok::Ident(_) | Tok::Minus | Tok::LAngle
                ) {
                    return self.unexpected("a register or a constant");
                }
                let span = self.span();
                let Some(ty) = typing::operand_type(rule, i, inst, &self.m, prog) else {
                    return Err(Diagnostic::new(
                        span,
                        "the type of a constant here is unknown; use a register",
                    ));
                };
                Ok(Operand::Imm(self.constant(ty)?))
            }
            K::Block => {
                let (n, span) = self.name("a block label")?;
                self.names
                    .blocks
                    .get(&n)
                    .map(|&b| Operand::Block(Block::new(b as usize)))
                    .ok_or_else(|| Diagnostic::new(span, format!("no block is labelled `{n}`")))
            }
            K::Var => self.lookup(NameKind::Var, |i| Operand::Var(VarId::new(i)), "variable"),
            K::Buffer => self.lookup(
                NameKind::Buffer,
                |i| Operand::Buffer(BufferId::new(i)),
                "buffer",
            ),
            K::Texture => self.lookup(
                NameKind::Texture,
                |i| Operand::Texture(TextureId::new(i)),
                "texture",
            ),
            K::Attr => self.lookup(
                NameKind::Attr,
                |i| Operand::Attr(AttrId::new(i)),
                "attribute",
            ),
            K::RayType => self.lookup(
                NameKind::RayType,
                |i| Operand::RayType(RayTypeId::new(i)),
                "ray type",
            ),
            K::PayloadField | K::StructField => {
                let (n, span) = self.name("a field name")?;
                let Some(s) = typing::field_struct(inst, prog) else {
                    let msg = if kind == K::PayloadField {
                        format!(
                            "`{}` needs a payload: declare the program with `payload NAME`",
                            inst.opcode.keyword()
                        )
                    } else {
                        format!("`{}` needs a struct type suffix", inst.opcode.keyword())
                    };
                    return Err(Diagnostic::new(span, msg));
                };
                let decl = &self.m.structs[s.index()];
                decl.field(&n).map(Operand::Field).ok_or_else(|| {
                    Diagnostic::new(span, format!("struct `{}` has no field `{n}`", decl.name))
                })
            }
            K::Semantic => {
                let (n, span) = self.ident("a semantic value")?;
                Semantic::from_name(&n)
                    .map(Operand::Semantic)
                    .ok_or_else(|| {
                        let all: Vec<&str> = Semantic::ALL.iter().map(|s| s.name()).collect();
                        Diagnostic::new(
                            span,
                            format!("unknown semantic value `{n}`; one of: {}", all.join(", ")),
                        )
                    })
            }
            K::Xform => {
                let (n, span) = self.ident("a transform kind")?;
                XformKind::from_name(&n).map(Operand::Xform).ok_or_else(|| {
                    let all: Vec<&str> = XformKind::ALL.iter().map(|s| s.name()).collect();
                    Diagnostic::new(
                        span,
                        format!("unknown transform kind `{n}`; one of: {}", all.join(", ")),
                    )
                })
            }
            K::Swizzle => {
                let (n, span) = self.ident("a swizzle pattern like `xyz`")?;
                let mut s = Swizzle {
                    lanes: [0; 4],
                    len: 0,
                };
                if n.is_empty() || n.len() > 4 {
                    return Err(Diagnostic::new(
                        span,
                        format!("`{n}`: a swizzle has 1 to 4 lanes"),
                    ));
                }
                for (k, c) in n.chars().enumerate() {
                    s.lanes[k] = match c {
                        'x' => 0,
                        'y' => 1,
                        'z' => 2,
                        'w' => 3,
                        _ => {
                            return Err(Diagnostic::new(
                                span,
                                format!("`{n}`: swizzles use only x, y, z and w"),
                            ))
                        }
                    };
                }
                s.len = n.len() as u8;
                Ok(Operand::Swizzle(s))
            }
            K::Lane => match self.peek().clone() {
                Tok::Number(n) => {
                    let span = self.bump().span;
                    n.parse::<u8>()
                        .ok()
                        .filter(|l| *l < 4)
                        .map(Operand::Lane)
                        .ok_or_else(|| Diagnostic::new(span, format!("lane `{n}` must be 0 to 3")))
                }
                _ => self.unexpected("a lane index"),
            },
            K::Scopes => match self.peek().clone() {
                Tok::Ident(n) => {
                    let span = self.bump().span;
                    ScopeSet::parse(&n).map(Operand::Scopes).ok_or_else(|| {
                        Diagnostic::new(
                            span,
                            format!("`{n}`: expected scopes joined by dots (program, instance, material, geometry, node, context)"),
                        )
                    })
                }
                _ => self.unexpected("a set of scopes like `instance.material.context`"),
            },
            K::Slot => match self.peek().clone() {
                Tok::Number(n) => {
                    let span = self.bump().span;
                    n.parse::<u32>().ok().map(Operand::Slot).ok_or_else(|| {
                        Diagnostic::new(span, format!("`{n}`: a slot is a byte offset"))
                    })
                }
                _ => self.unexpected("a continuation slot (a byte offset)"),
            },
            K::Str => match self.peek().clone() {
                Tok::Str(s) => {
                    self.bump();
                    Ok(Operand::Str(s))
                }
                _ => self.unexpected("a string"),
            },
            K::Callee => match self.peek().clone() {
                Tok::Global(n) => {
                    let span = self.bump().span;
                    // Through the index: while its body is parsed a program's slot in the
                    // module is empty, so a search of the module misses a self-recursive call.
                    self.names
                        .find(NameKind::Program, &n)
                        .map(|i| Operand::Callee(ProgId::new(i as usize)))
                        .ok_or_else(|| Diagnostic::new(span, format!("no program is named `@{n}`")))
                }
                _ => self.unexpected("a program like `@name`"),
            },
        }
    }

    fn lookup(
        &mut self,
        kind: NameKind,
        operand: impl Fn(usize) -> Operand,
        what: &str,
    ) -> PResult<Operand> {
        let (n, span) = self.name(&format!("a {what} name"))?;
        self.names
            .find(kind, &n)
            .map(|i| operand(i as usize))
            .ok_or_else(|| {
                Diagnostic::new(span, format!("no {what} is declared with the name `{n}`"))
            })
    }
}

fn empty_program() -> Program {
    Program {
        name: String::new(),
        kind: ProgramKind::RayGen,
        payload: None,
        params: Vec::new(),
        ret: None,
        continuation: None,
        regs: Vec::new(),
        blocks: Vec::new(),
        span: Span::default(),
    }
}
