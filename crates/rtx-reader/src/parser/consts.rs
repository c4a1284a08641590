//! Immediates: constants of every scalar, vector and struct type, in the type the opcode
//! table gives their position.

use super::*;

impl Parser {
    pub(super) fn constant(&mut self, ty: Type) -> PResult<Const> {
        match ty {
            Type::Scalar(s) => Ok(Const::Scalar(self.scalar(s)?)),
            Type::Vector(s, n) => {
                if *self.peek() != Tok::LAngle {
                    return self.error(format!(
                        "expected a `{}` constant like `<{}>`",
                        self.m.type_name(ty),
                        vec!["0"; n as usize].join(", ")
                    ));
                }
                self.bump();
                let mut lanes = Vec::new();
                for k in 0..n {
                    if k > 0 {
                        self.expect(
                            Tok::Comma,
                            &format!("`,` ({} has {n} lanes)", self.m.type_name(ty)),
                        )?;
                    }
                    lanes.push(self.scalar(s)?);
                }
                self.expect(
                    Tok::RAngle,
                    &format!("`>` ({} has {n} lanes)", self.m.type_name(ty)),
                )?;
                Ok(Const::Vector(lanes))
            }
            _ => self.error(format!(
                "constants of type `{}` cannot be written; use `zero.{}`",
                self.m.type_name(ty),
                self.m.type_name(ty)
            )),
        }
    }

    pub(super) fn scalar(&mut self, ty: ScalarType) -> PResult<ScalarConst> {
        let start = self.span();
        let neg = self.eat(&Tok::Minus);
        let (text, end) = match self.peek().clone() {
            Tok::Number(n) | Tok::Ident(n) => (n, self.bump().span),
            _ => return self.unexpected(&format!("a `{}` constant", ty.name())),
        };
        let span = Span {
            start: start.start,
            end: end.end,
        };
        let bad = |why: &str| {
            Diagnostic::new(
                span,
                format!(
                    "`{}{text}` is not a valid `{}` constant{why}",
                    if neg { "-" } else { "" },
                    ty.name()
                ),
            )
        };
        let bits = match ty {
            ScalarType::Pred => match (neg, text.as_str()) {
                (false, "true") => 1,
                (false, "false") => 0,
                _ => return Err(bad(" (use true or false)")),
            },
            ScalarType::F32 | ScalarType::F64 => {
                let is32 = ty == ScalarType::F32;
                let hex_prefix = if is32 { "0f" } else { "0d" };
                let digits = if is32 { 8 } else { 16 };
                if let Some(h) = text.strip_prefix(hex_prefix) {
                    if neg || h.len() != digits {
                        return Err(bad(&format!(
                            " (bit patterns are `{hex_prefix}` and {digits} hex digits)"
                        )));
                    }
                    u64::from_str_radix(h, 16).map_err(|_| bad(""))?
                } else {
                    let t = if neg {
                        format!("-{text}")
                    } else {
                        text.clone()
                    };
                    let ok = text.starts_with(|c: char| c.is_ascii_digit())
                        || text == "inf"
                        || text == "nan";
                    if !ok || text.contains(['x', '_']) {
                        return Err(bad(""));
                    }
                    let (bits, finite) = if is32 {
                        let x = t.parse::<f32>().map_err(|_| bad(""))?;
                        (x.to_bits() as u64, x.is_finite())
                    } else {
                        let x = t.parse::<f64>().map_err(|_| bad(""))?;
                        (x.to_bits(), x.is_finite())
                    };
                    // Only `inf` means infinity: a number too large for the type is an
                    // error, as an integer out of range is, not a silent infinity.
                    if !finite && text != "inf" && text != "nan" {
                        let max = if is32 {
                            format!("{:e}", f32::MAX)
                        } else {
                            format!("{:e}", f64::MAX)
                        };
                        return Err(bad(&format!(
                            " (out of range: the largest finite `{}` is {max}; write `inf` for infinity)",
                            ty.name()
                        )));
                    }
                    bits
                }
            }
            _ => {
                let (mag, hex) = match text.strip_prefix("0x") {
                    Some(h) => (u64::from_str_radix(h, 16), true),
                    None => (text.parse::<u64>(), false),
                };
                let mag = mag.map_err(|_| bad(""))?;
                let width = ty.size() * 8;
                let max_unsigned = if width == 64 {
                    u64::MAX
                } else {
                    (1u64 << width) - 1
                };
                if ty.is_signed() && !hex {
                    let limit = 1u64 << (width - 1);
                    if neg {
                        if mag > limit {
                            return Err(bad(" (out of range)"));
                        }
                        (mag as i64).wrapping_neg() as u64 & max_unsigned
                    } else {
                        if mag >= limit {
                            return Err(bad(" (out of range)"));
                        }
                        mag
                    }
                } else {
                    if neg {
                        return Err(bad(if hex {
                            " (write negative bit patterns without `-`)"
                        } else {
                            " (unsigned)"
                        }));
                    }
                    if mag > max_unsigned {
                        return Err(bad(" (out of range)"));
                    }
                    mag
                }
            }
        };
        Ok(ScalarConst { ty, bits })
    }
}
