//! A generator of well-typed ray programs from unstructured bytes (`arbitrary`), for the
//! differential and pass-pipeline targets: a ray generation program over registers of
//! every type (u32, i32, f32, pred, f32x3 and the 64-bit u64, i64, f64, f64x3), with arithmetic,
//! comparisons, selects, conversions, bit casts, vector and transcendental operations,
//! nested branches, bounded loops (fixed and data-dependent trip counts, early exits),
//! buffer loads, stores that may run out of range, atomics, user exceptions, calls of
//! callables (direct, and `call.indirect` through program ids some of which are invalid),
//! an exception program that records each code, and `trace` (f32 and f64 rays) into a
//! triangle scene with closest hit, any hit and miss programs. Every register is
//! stored to the output buffer at the end, floats as their bits, so that any difference
//! between executors shows.
//!
//! Loops are bounded by construction (at most [`MAX_TRIPS`] iterations each, nesting at
//! most [`MAX_DEPTH`]), so a generated program never needs more than a small fuel.
//!
//! The generator grows with the JIT: each construct it learns to compile joins here.

use arbitrary::{Result, Unstructured};
use std::fmt::Write;

/// Registers of each type the body works on.
const REGS: usize = 4;
/// Words the input buffer holds (interesting bit patterns and random words).
pub const INPUT_WORDS: usize = 64;
/// Statement nesting (branches and loops) and a loop's largest trip count.
const MAX_DEPTH: usize = 3;
const MAX_TRIPS: u32 = 4;
/// Words of `scratch` each launch index owns (a power of two).
pub const SCRATCH_WORDS: usize = 4;
/// Words each launch index writes to `out`: every register, lane by lane (64-bit lanes as
/// two words, low first).
pub const OUT_WORDS: usize = REGS * 4 + REGS * 3 + REGS * 3 * 2 + REGS * 3 * 2;

#[derive(Clone, Copy, PartialEq, Debug)]
enum Ty {
    U32,
    I32,
    F32,
    Pred,
    V3,
    U64,
    I64,
    F64,
    D3,
}

impl Ty {
    fn name(self) -> &'static str {
        match self {
            Ty::U32 => "u32",
            Ty::I32 => "i32",
            Ty::F32 => "f32",
            Ty::Pred => "pred",
            Ty::V3 => "f32x3",
            Ty::U64 => "u64",
            Ty::I64 => "i64",
            Ty::F64 => "f64",
            Ty::D3 => "f64x3",
        }
    }
    fn prefix(self) -> &'static str {
        match self {
            Ty::U32 => "u",
            Ty::I32 => "s",
            Ty::F32 => "f",
            Ty::Pred => "p",
            Ty::V3 => "v",
            Ty::U64 => "lu",
            Ty::I64 => "ls",
            Ty::F64 => "d",
            Ty::D3 => "dv",
        }
    }
    fn wide(self) -> bool {
        matches!(self, Ty::U64 | Ty::I64 | Ty::F64 | Ty::D3)
    }
}

/// In the order the entry block fills them (a vector after its lanes' scalar type).
const TYPES: [Ty; 9] = [
    Ty::U32,
    Ty::I32,
    Ty::F32,
    Ty::Pred,
    Ty::V3,
    Ty::U64,
    Ty::I64,
    Ty::F64,
    Ty::D3,
];

/// Program ids 0 to `CALLABLE_IDS - 1` are `@rg`, `@cu`, `@cu2` and `@cf`, in the order the
/// module declares them.
const CALLABLE_IDS: u32 = 4;

/// A callable over two operands of `ty` with one operation from `ops`.
fn callable(u: &mut Unstructured, name: &str, ty: &str, ops: &[&str]) -> Result<String> {
    let op = u.choose(ops)?;
    Ok(format!(
        "callable @{name}(%a: {ty}, %b: {ty}) -> {ty} {{\n    reg %r: {ty}\nentry:\n    %r = {op}.{ty} %a, %b\n    ret.{ty} %r\n}}\n\n"
    ))
}

/// A generated module and the launch to run it with.
#[derive(Clone, Debug)]
pub struct Generated {
    pub text: String,
    /// Launch size (1D).
    pub width: u32,
    /// The input buffer's words.
    pub input: Vec<u32>,
    /// Whether the program traces rays (then the scene has geometry).
    pub traces: bool,
}

/// Words with edge-case bit patterns: NaNs, infinities, signed zeros, denormals, integer
/// extremes, values that saturate conversions.
const INTERESTING: [u32; 20] = [
    0,
    1,
    0xffff_ffff,
    0x8000_0000,
    0x7fff_ffff,
    0x7fc0_0000,
    0xffc0_0001,
    0x7f80_0000,
    0xff80_0000,
    0x8000_0000,
    0x0000_0001,
    0x3f80_0000,
    0xbf80_0000,
    0x4f00_0000,
    0xcf00_0001,
    0x3f00_0000,
    0x4b80_0000,
    0x0080_0000,
    31,
    32,
];

struct Gen<'u, 'a> {
    u: &'u mut Unstructured<'a>,
    out: String,
    labels: usize,
    /// Registers used as loop counters or temporaries, declared at the end.
    extra: Vec<(String, Ty)>,
    depth: usize,
    traces: bool,
    budget: usize,
}

fn reg(t: Ty, k: usize) -> String {
    format!("%{}{k}", t.prefix())
}

impl Gen<'_, '_> {
    fn pick<T: Copy>(&mut self, xs: &[T]) -> Result<T> {
        Ok(*self.u.choose(xs)?)
    }
    fn any_reg(&mut self, t: Ty) -> Result<String> {
        Ok(reg(t, self.u.choose_index(REGS)?))
    }
    fn label(&mut self, what: &str) -> String {
        self.labels += 1;
        format!("{what}{}", self.labels)
    }
    fn temp(&mut self, t: Ty) -> String {
        let name = format!("%t{}", self.extra.len());
        self.extra.push((name.clone(), t));
        name
    }
    fn line(&mut self, s: &str) {
        self.out.push_str("    ");
        self.out.push_str(s);
        self.out.push('\n');
    }
    fn block(&mut self, label: &str) {
        let _ = writeln!(self.out, "{label}:");
    }

    /// A register or an immediate of type `t` (immediates only for scalars).
    fn operand(&mut self, t: Ty) -> Result<String> {
        if matches!(t, Ty::V3 | Ty::D3 | Ty::Pred) || self.u.ratio(3, 4)? {
            return self.any_reg(t);
        }
        Ok(match t {
            Ty::U64 => format!(
                "{}",
                self.pick(&[0u64, 1, 63, 64, u64::MAX, 1 << 63, 1 << 32, 0xffff_ffff])?
            ),
            Ty::I64 => format!(
                "{}",
                self.pick(&[0i64, 1, -1, -7, 65, i64::MIN, i64::MAX, -(1 << 32)])?
            ),
            Ty::F64 => self
                .pick(&[
                    "0.0",
                    "-0.0",
                    "1.0",
                    "0.1",
                    "-2.5",
                    "inf",
                    "-inf",
                    "nan",
                    "1e-310",
                    "1e300",
                    "9.3e18",
                    "4294967296.5",
                    "3.4e39",
                ])?
                .to_string(),
            Ty::U32 => format!(
                "{}",
                self.pick(&[0u32, 1, 2, 7, 31, 32, 0xffff_ffff, 0x8000_0000])?
            ),
            Ty::I32 => format!("{}", self.pick(&[0i32, 1, -1, 3, -7, i32::MIN, i32::MAX])?),
            _ => self
                .pick(&[
                    "0.0",
                    "-0.0",
                    "1.0",
                    "-1.0",
                    "0.5",
                    "3.25",
                    "inf",
                    "-inf",
                    "nan",
                    "1e-40",
                    "16777217.0",
                    "3.4e38",
                ])?
                .to_string(),
        })
    }

    /// One instruction writing a register of a random type.
    fn op(&mut self) -> Result<()> {
        let t = self.pick(&TYPES)?;
        let d = self.any_reg(t)?;
        let n = t.name();
        let text = match t {
            Ty::U32 | Ty::I32 => match self.u.choose_index(8)? {
                0..=2 => {
                    let op = self.pick(&[
                        "add", "sub", "mul", "div", "rem", "min", "max", "and", "or", "xor", "shl",
                        "shr",
                    ])?;
                    let (a, b) = (self.operand(t)?, self.operand(t)?);
                    format!("{d} = {op}.{n} {a}, {b}")
                }
                3 => {
                    let op = if t == Ty::I32 {
                        self.pick(&["neg", "abs", "not"])?
                    } else {
                        "not"
                    };
                    let a = self.any_reg(t)?;
                    format!("{d} = {op}.{n} {a}")
                }
                4 => {
                    let s = self.pick(&[Ty::F32, Ty::F64, Ty::U64, Ty::I64])?;
                    let a = self.any_reg(s)?;
                    format!("{d} = cvt.{n}.{} {a}", s.name())
                }
                5 => {
                    let (s, a) = if t == Ty::U32 {
                        ("i32", self.any_reg(Ty::I32)?)
                    } else {
                        ("u32", self.any_reg(Ty::U32)?)
                    };
                    let op = self.pick(&["cvt", "bitcast"])?;
                    format!("{d} = {op}.{n}.{s} {a}")
                }
                6 => {
                    let (p, a, b) = (self.any_reg(Ty::Pred)?, self.operand(t)?, self.operand(t)?);
                    format!("{d} = select.{n} {p}, {a}, {b}")
                }
                _ if t == Ty::U32 => {
                    let a = self.any_reg(Ty::F32)?;
                    format!("{d} = bitcast.u32.f32 {a}")
                }
                _ => {
                    let a = self.operand(Ty::I32)?;
                    format!("{d} = mov.i32 {a}")
                }
            },
            Ty::F32 => match self.u.choose_index(8)? {
                0..=2 => {
                    let op = self.pick(&["add", "sub", "mul", "div", "min", "max"])?;
                    let (a, b) = (self.operand(t)?, self.operand(t)?);
                    format!("{d} = {op}.f32 {a}, {b}")
                }
                3 => {
                    let op = self.pick(&[
                        "neg", "abs", "sqrt", "rsqrt", "floor", "ceil", "sin", "cos", "exp", "log",
                    ])?;
                    let a = self.any_reg(t)?;
                    format!("{d} = {op}.f32 {a}")
                }
                4 => {
                    let (a, b, c) = (self.operand(t)?, self.operand(t)?, self.operand(t)?);
                    let op = self.pick(&["fma", "pow"])?;
                    if op == "fma" {
                        format!("{d} = fma.f32 {a}, {b}, {c}")
                    } else {
                        format!("{d} = pow.f32 {a}, {b}")
                    }
                }
                5 => {
                    let s = self.pick(&[Ty::U32, Ty::I32, Ty::F64, Ty::U64, Ty::I64])?;
                    let a = self.any_reg(s)?;
                    let op = if s.wide() {
                        "cvt"
                    } else {
                        self.pick(&["cvt", "bitcast"])?
                    };
                    format!("{d} = {op}.f32.{} {a}", s.name())
                }
                6 => {
                    let v = self.any_reg(Ty::V3)?;
                    match self.u.choose_index(3)? {
                        0 => format!("{d} = extract.f32x3 {v}, {}", self.u.choose_index(3)?),
                        1 => format!("{d} = length.f32x3 {v}"),
                        _ => {
                            let w = self.any_reg(Ty::V3)?;
                            format!("{d} = dot.f32x3 {v}, {w}")
                        }
                    }
                }
                _ => {
                    let (p, a, b) = (self.any_reg(Ty::Pred)?, self.operand(t)?, self.operand(t)?);
                    format!("{d} = select.f32 {p}, {a}, {b}")
                }
            },
            Ty::Pred => match self.u.choose_index(3)? {
                0 | 1 => {
                    let s = self.pick(&[Ty::U32, Ty::I32, Ty::F32, Ty::U64, Ty::I64, Ty::F64])?;
                    let op = self.pick(&["eq", "ne", "lt", "le", "gt", "ge"])?;
                    let (a, b) = (self.any_reg(s)?, self.operand(s)?);
                    format!("{d} = {op}.{} {a}, {b}", s.name())
                }
                _ => {
                    let op = self.pick(&["and", "or", "xor", "not"])?;
                    let a = self.any_reg(t)?;
                    if op == "not" {
                        format!("{d} = not.pred {a}")
                    } else {
                        let b = self.any_reg(t)?;
                        format!("{d} = {op}.pred {a}, {b}")
                    }
                }
            },
            Ty::V3 => match self.u.choose_index(5)? {
                0 => {
                    let op = self.pick(&["add", "sub", "mul", "min", "max", "cross"])?;
                    let (a, b) = (self.any_reg(t)?, self.any_reg(t)?);
                    format!("{d} = {op}.f32x3 {a}, {b}")
                }
                1 => {
                    let a = self.any_reg(t)?;
                    let op = self.pick(&["normalize", "neg", "abs", "floor"])?;
                    if self.u.ratio(1, 5)? {
                        let w = self.any_reg(Ty::D3)?;
                        format!("{d} = cvt.f32x3.f64x3 {w}")
                    } else {
                        format!("{d} = {op}.f32x3 {a}")
                    }
                }
                2 => {
                    let (a, b, c) = (
                        self.operand(Ty::F32)?,
                        self.operand(Ty::F32)?,
                        self.any_reg(Ty::F32)?,
                    );
                    format!("{d} = vec.f32x3 {a}, {b}, {c}")
                }
                3 => {
                    let a = self.any_reg(t)?;
                    let sw = self.pick(&["zyx", "xxy", "yzx", "zzz"])?;
                    format!("{d} = swizzle.f32x3 {a}, {sw}")
                }
                _ => {
                    let (a, k, x) = (
                        self.any_reg(t)?,
                        self.u.choose_index(3)?,
                        self.any_reg(Ty::F32)?,
                    );
                    format!("{d} = insert.f32x3 {a}, {k}, {x}")
                }
            },
            Ty::U64 | Ty::I64 | Ty::F64 | Ty::D3 => self.wide_op(t, &d)?,
        };
        self.line(&text);
        Ok(())
    }

    /// One instruction writing `d`, a register of 64-bit type `t`.
    fn wide_op(&mut self, t: Ty, d: &str) -> Result<String> {
        let n = t.name();
        Ok(match t {
            Ty::U64 | Ty::I64 => match self.u.choose_index(7)? {
                0..=2 => {
                    let op = self.pick(&[
                        "add", "sub", "mul", "div", "rem", "min", "max", "and", "or", "xor", "shl",
                        "shr",
                    ])?;
                    let (a, b) = (self.operand(t)?, self.operand(t)?);
                    format!("{d} = {op}.{n} {a}, {b}")
                }
                3 => {
                    let op = if t == Ty::I64 {
                        self.pick(&["neg", "abs", "not"])?
                    } else {
                        "not"
                    };
                    let a = self.any_reg(t)?;
                    format!("{d} = {op}.{n} {a}")
                }
                4 => {
                    let s = self.pick(&[Ty::F32, Ty::F64, Ty::U32, Ty::I32, Ty::U64, Ty::I64])?;
                    let s = if s == t { Ty::F64 } else { s };
                    let a = self.any_reg(s)?;
                    format!("{d} = cvt.{n}.{} {a}", s.name())
                }
                5 => {
                    let s = self.pick(&[Ty::F64, if t == Ty::U64 { Ty::I64 } else { Ty::U64 }])?;
                    let a = self.any_reg(s)?;
                    format!("{d} = bitcast.{n}.{} {a}", s.name())
                }
                _ => {
                    let (p, a, b) = (self.any_reg(Ty::Pred)?, self.operand(t)?, self.operand(t)?);
                    format!("{d} = select.{n} {p}, {a}, {b}")
                }
            },
            Ty::F64 => match self.u.choose_index(8)? {
                0..=2 => {
                    let op = self.pick(&["add", "sub", "mul", "div", "min", "max"])?;
                    let (a, b) = (self.operand(t)?, self.operand(t)?);
                    format!("{d} = {op}.f64 {a}, {b}")
                }
                3 => {
                    let op = self.pick(&[
                        "neg", "abs", "sqrt", "rsqrt", "floor", "ceil", "sin", "cos", "exp", "log",
                    ])?;
                    let a = self.any_reg(t)?;
                    format!("{d} = {op}.f64 {a}")
                }
                4 => {
                    let (a, b, c) = (self.operand(t)?, self.operand(t)?, self.operand(t)?);
                    if self.u.arbitrary()? {
                        format!("{d} = fma.f64 {a}, {b}, {c}")
                    } else {
                        format!("{d} = pow.f64 {a}, {b}")
                    }
                }
                5 => {
                    let s = self.pick(&[Ty::U32, Ty::I32, Ty::F32, Ty::U64, Ty::I64])?;
                    let a = self.any_reg(s)?;
                    let op = if s.wide() && self.u.arbitrary()? {
                        "bitcast"
                    } else {
                        "cvt"
                    };
                    format!("{d} = {op}.f64.{} {a}", s.name())
                }
                6 => {
                    let v = self.any_reg(Ty::D3)?;
                    match self.u.choose_index(3)? {
                        0 => format!("{d} = extract.f64x3 {v}, {}", self.u.choose_index(3)?),
                        1 => format!("{d} = length.f64x3 {v}"),
                        _ => {
                            let w = self.any_reg(Ty::D3)?;
                            format!("{d} = dot.f64x3 {v}, {w}")
                        }
                    }
                }
                _ => {
                    let (p, a, b) = (self.any_reg(Ty::Pred)?, self.operand(t)?, self.operand(t)?);
                    format!("{d} = select.f64 {p}, {a}, {b}")
                }
            },
            _ => match self.u.choose_index(6)? {
                0 => {
                    let op = self.pick(&["add", "sub", "mul", "min", "max", "cross"])?;
                    let (a, b) = (self.any_reg(t)?, self.any_reg(t)?);
                    format!("{d} = {op}.f64x3 {a}, {b}")
                }
                1 => {
                    let a = self.any_reg(t)?;
                    let op = self.pick(&["normalize", "neg", "abs", "floor"])?;
                    format!("{d} = {op}.f64x3 {a}")
                }
                2 => {
                    let (a, b, c) = (
                        self.operand(Ty::F64)?,
                        self.operand(Ty::F64)?,
                        self.any_reg(Ty::F64)?,
                    );
                    format!("{d} = vec.f64x3 {a}, {b}, {c}")
                }
                3 => {
                    let a = self.any_reg(t)?;
                    let sw = self.pick(&["zyx", "xxy", "yzx", "zzz"])?;
                    format!("{d} = swizzle.f64x3 {a}, {sw}")
                }
                4 => {
                    let a = self.any_reg(Ty::V3)?;
                    format!("{d} = cvt.f64x3.f32x3 {a}")
                }
                _ => {
                    let (a, k, x) = (
                        self.any_reg(t)?,
                        self.u.choose_index(3)?,
                        self.any_reg(Ty::F64)?,
                    );
                    format!("{d} = insert.f64x3 {a}, {k}, {x}")
                }
            },
        })
    }

    /// A store, atomic or exception that may fault (out of range) or raise.
    fn effect(&mut self) -> Result<()> {
        match self.u.choose_index(4)? {
            0 => {
                // Each launch index stores only to its own SCRATCH_WORDS slots (stores of
                // different indices to one slot would race: their order is no rule), or
                // out of range: BUFFER_INDEX_OUT_OF_RANGE.
                let (i, v) = (self.any_reg(Ty::U32)?, self.any_reg(Ty::U32)?);
                let (k, at, inside) = (self.temp(Ty::U32), self.temp(Ty::U32), self.temp(Ty::Pred));
                self.line(&format!("{k} = and.u32 {i}, {}", 2 * SCRATCH_WORDS - 1));
                self.line(&format!("{at} = mul.u32 %idx, {SCRATCH_WORDS}"));
                self.line(&format!("{at} = add.u32 {at}, {k}"));
                self.line(&format!("{inside} = lt.u32 {k}, {SCRATCH_WORDS}"));
                self.line(&format!("{at} = select.u32 {inside}, {at}, 4294967040"));
                self.line(&format!("st.buf.u32 scratch, {at}, {v}"));
            }
            1 => {
                let i = self.any_reg(Ty::U32)?;
                let d = self.any_reg(Ty::U32)?;
                self.line(&format!("{d} = ld.buf.u32 inp, {i}"));
            }
            2 => {
                // Shared counters, one operation per slot so that the final value does
                // not depend on the order of the lanes; the old value it returns does, so
                // it goes to a register that is not compared.
                let slot = self.u.choose_index(3)?;
                let op = ["add", "min", "max"][slot];
                let v = self.operand(Ty::U32)?;
                let t = self.temp(Ty::U32);
                self.line(&format!("{t} = atom.{op}.u32 acc, {slot}, {v}"));
            }
            _ => {
                let p = self.any_reg(Ty::Pred)?;
                let yes = self.label("throw");
                let no = self.label("nothrow");
                self.line(&format!("cbr {p}, {yes}, {no}"));
                self.block(&yes);
                let code = 1024 + self.u.choose_index(8)?;
                self.line(&format!("throw {code}"));
                self.block(&no);
            }
        }
        Ok(())
    }

    /// A `trace`, of an f32 or an f64 ray.
    fn trace(&mut self) -> Result<()> {
        self.traces = true;
        let (v, s) = if self.u.arbitrary()? {
            (Ty::D3, Ty::F64)
        } else {
            (Ty::V3, Ty::F32)
        };
        let (o, dir) = (self.any_reg(v)?, self.any_reg(v)?);
        let (tmin, tmax) = (self.operand(s)?, self.operand(s)?);
        self.line("%pay = zero.P");
        let seed = self.any_reg(Ty::U32)?;
        self.line(&format!("%pay = setfield.P %pay, b, {seed}"));
        self.line(&format!(
            "trace.{} %top, {o}, {dir}, r, {tmin}, {tmax}, %pay",
            s.name()
        ));
        let (f, u, v) = (
            self.any_reg(Ty::F32)?,
            self.any_reg(Ty::U32)?,
            self.any_reg(Ty::V3)?,
        );
        self.line(&format!("{f} = getfield.P %pay, a"));
        self.line(&format!("{u} = getfield.P %pay, b"));
        self.line(&format!("{v} = getfield.P %pay, c"));
        Ok(())
    }

    /// A call of a callable: direct (`@cu`, `@cf`), or `call.indirect` through a program id
    /// from a register, which names `@rg`, `@cu`, `@cu2` or `@cf` (see [`CALLABLE_IDS`]): the
    /// two that share `@cu`'s signature run, the others raise INVALID_PROGRAM_ID.
    fn call(&mut self) -> Result<()> {
        match self.u.choose_index(4)? {
            3 => {
                let (a, b, d) = (
                    self.operand(Ty::F64)?,
                    self.any_reg(Ty::F64)?,
                    self.any_reg(Ty::F64)?,
                );
                let ta = self.temp(Ty::F64);
                self.line(&format!("{ta} = mov.f64 {a}"));
                self.line(&format!("{d} = call.f64 @cd, {ta}, {b}"));
            }
            0 => {
                let (a, b, d) = (
                    self.operand(Ty::U32)?,
                    self.any_reg(Ty::U32)?,
                    self.any_reg(Ty::U32)?,
                );
                let (ta, tb) = (self.temp(Ty::U32), self.temp(Ty::U32));
                self.line(&format!("{ta} = mov.u32 {a}"));
                self.line(&format!("{tb} = mov.u32 {b}"));
                self.line(&format!("{d} = call.u32 @cu, {ta}, {tb}"));
            }
            1 => {
                let (a, b, d) = (
                    self.any_reg(Ty::F32)?,
                    self.any_reg(Ty::F32)?,
                    self.any_reg(Ty::F32)?,
                );
                self.line(&format!("{d} = call.f32 @cf, {a}, {b}"));
            }
            _ => {
                let (sel, a, b, d) = (
                    self.any_reg(Ty::U32)?,
                    self.any_reg(Ty::U32)?,
                    self.any_reg(Ty::U32)?,
                    self.any_reg(Ty::U32)?,
                );
                let id = self.temp(Ty::U32);
                self.line(&format!("{id} = and.u32 {sel}, {}", CALLABLE_IDS - 1));
                self.line(&format!("{d} = call.indirect.u32 {id}, @cu, {a}, {b}"));
            }
        }
        Ok(())
    }

    fn statements(&mut self) -> Result<()> {
        let n = self.u.int_in_range(1..=6)?;
        for _ in 0..n {
            if self.budget == 0 {
                return Ok(());
            }
            self.budget -= 1;
            let can_nest = self.depth < MAX_DEPTH;
            match self.u.choose_index(12)? {
                0 if can_nest => self.branch()?,
                1 if can_nest => self.repeat()?,
                2 => self.effect()?,
                3 => self.trace()?,
                4 => self.call()?,
                _ => self.op()?,
            }
        }
        Ok(())
    }

    fn branch(&mut self) -> Result<()> {
        let p = self.any_reg(Ty::Pred)?;
        let (then, other, join) = (self.label("then"), self.label("else"), self.label("join"));
        self.line(&format!("cbr {p}, {then}, {other}"));
        self.depth += 1;
        self.block(&then);
        self.statements()?;
        self.line(&format!("bra {join}"));
        self.block(&other);
        if self.u.arbitrary()? {
            self.statements()?;
        }
        self.line(&format!("bra {join}"));
        self.depth -= 1;
        self.block(&join);
        Ok(())
    }

    /// A loop of at most MAX_TRIPS iterations: a fixed count or one taken from the data
    /// (lanes diverge), with an optional early exit on a predicate.
    fn repeat(&mut self) -> Result<()> {
        let c = self.temp(Ty::U32);
        let n = self.temp(Ty::U32);
        let go = self.temp(Ty::Pred);
        let (head, body, after) = (self.label("head"), self.label("body"), self.label("after"));
        if self.u.arbitrary()? {
            let k = self.u.int_in_range(0..=MAX_TRIPS)?;
            self.line(&format!("{n} = mov.u32 {k}"));
        } else {
            let r = self.any_reg(Ty::U32)?;
            self.line(&format!("{n} = rem.u32 {r}, {}", MAX_TRIPS + 1));
        }
        self.line(&format!("{c} = mov.u32 0"));
        self.line(&format!("bra {head}"));
        self.block(&head);
        self.line(&format!("{go} = lt.u32 {c}, {n}"));
        self.line(&format!("cbr {go}, {body}, {after}"));
        self.block(&body);
        self.depth += 1;
        self.statements()?;
        self.depth -= 1;
        self.line(&format!("{c} = add.u32 {c}, 1"));
        if self.u.ratio(1, 3)? {
            let p = self.any_reg(Ty::Pred)?;
            self.line(&format!("cbr {p}, {after}, {head}"));
        } else {
            self.line(&format!("bra {head}"));
        }
        self.block(&after);
        Ok(())
    }
}

/// A hit or miss program body: reads what the kind may read and writes the payload.
fn hit_program(u: &mut Unstructured, kind: &str) -> Result<String> {
    let mut s = String::new();
    let _ = writeln!(s, "{kind} {{");
    s.push_str("    reg %t: f32\n    reg %q: u32\n    reg %d: f32x3\n    reg %x: f32\n    reg %e: f64\n    reg %e2: f64\n    reg %o: f64x3\nentry:\n");
    if kind.starts_with("closest_hit") || kind.starts_with("any_hit") {
        s.push_str(
            "    %t = sreg.f32 hit_t\n    %q = sreg.u32 primitive_index\n    %e = sreg.f64 hit_t\n",
        );
    } else {
        s.push_str(
            "    %t = sreg.f32 ray_tmax\n    %q = sreg.u32 ray_type\n    %e = sreg.f64 ray_tmin\n",
        );
    }
    // The ray in f64 too (an f32 ray's values exactly, an f64 ray's before rounding).
    s.push_str("    %o = sreg.f64x3 ray_origin\n    %e2 = extract.f64x3 %o, 1\n    %e = fma.f64 %e, 0.1, %e2\n");
    s.push_str("    %d = sreg.f32x3 ray_direction\n");
    let ops = ["add", "mul", "sub", "max"];
    let op = *u.choose(&ops)?;
    let _ = writeln!(s, "    %x = extract.f32x3 %d, {}", u.choose_index(3)?);
    let _ = writeln!(s, "    %x = {op}.f32 %x, %t");
    s.push_str("    %t = cvt.f32.f64 %e\n    %x = add.f32 %x, %t\n");
    s.push_str("    st.payload.f32 a, %x\n");
    s.push_str("    st.payload.f32x3 c, %d\n");
    if kind.starts_with("any_hit") {
        // Ignore some candidates (by primitive), so later ones must be tried.
        let k = u.int_in_range(2..=4u32)?;
        let _ = writeln!(s, "    %q = rem.u32 %q, {k}");
        s.push_str("    %d = splat.f32x3 %x\n    %x = cvt.f32.u32 %q\n");
        s.push_str("    st.payload.f32 a, %x\n");
        s.push_str("    %q = ld.payload.u32 b\n    %q = add.u32 %q, 1\n    st.payload.u32 b, %q\n");
        s.push_str("    ret\n}\n");
    } else {
        let _ = writeln!(s, "    %q = xor.u32 %q, {}", u.arbitrary::<u32>()?);
        s.push_str("    st.payload.u32 b, %q\n    ret\n}\n");
    }
    Ok(s)
}

/// Generates a module and its launch from `data`.
pub fn generate(data: &[u8]) -> Result<Generated> {
    let mut u = Unstructured::new(data);
    let width = u.int_in_range(1..=21)?;
    let mut input = Vec::with_capacity(INPUT_WORDS);
    for _ in 0..INPUT_WORDS {
        input.push(if u.ratio(1, 2)? {
            *u.choose(&INTERESTING)?
        } else {
            u.arbitrary()?
        });
    }
    let mut g = Gen {
        u: &mut u,
        out: String::new(),
        labels: 0,
        extra: Vec::new(),
        depth: 0,
        traces: false,
        budget: 40,
    };
    // Entry: every register from the input, by launch index.
    g.line("%idx = sreg.u32 launch_index");
    for t in TYPES {
        for k in 0..REGS {
            let r = reg(t, k);
            let slot = (k * 5 + t as usize * 17) % INPUT_WORDS;
            g.line(&format!("%w = mul.u32 %idx, {}", 3 + k));
            g.line(&format!("%w = add.u32 %w, {slot}"));
            g.line(&format!("%w = rem.u32 %w, {INPUT_WORDS}"));
            g.line("%w = ld.buf.u32 inp, %w");
            if t.wide() {
                // The next input word is the high one.
                g.line("%wl = cvt.u64.u32 %w");
                g.line(&format!("%w = mul.u32 %idx, {}", 3 + k));
                g.line(&format!("%w = add.u32 %w, {}", slot + 1));
                g.line(&format!("%w = rem.u32 %w, {INPUT_WORDS}"));
                g.line("%w = ld.buf.u32 inp, %w");
                g.line("%wh = cvt.u64.u32 %w");
                g.line("%wh = shl.u64 %wh, 32");
                g.line("%wl = or.u64 %wl, %wh");
            }
            let text = match t {
                Ty::U64 => format!("{r} = mov.u64 %wl"),
                Ty::I64 => format!("{r} = bitcast.i64.u64 %wl"),
                Ty::F64 => format!("{r} = bitcast.f64.u64 %wl"),
                Ty::D3 => {
                    g.line("%wd = bitcast.f64.u64 %wl");
                    format!(
                        "{r} = vec.f64x3 %wd, {}, {}",
                        reg(Ty::F64, k),
                        reg(Ty::F64, (k + 1) % REGS)
                    )
                }
                Ty::U32 => format!("{r} = mov.u32 %w"),
                Ty::I32 => format!("{r} = bitcast.i32.u32 %w"),
                Ty::F32 => format!("{r} = bitcast.f32.u32 %w"),
                Ty::Pred => format!("{r} = lt.u32 %w, {}", 0x8000_0000u32),
                Ty::V3 => {
                    g.line("%wf = bitcast.f32.u32 %w");
                    format!(
                        "{r} = vec.f32x3 %wf, {}, {}",
                        reg(Ty::F32, k),
                        reg(Ty::F32, (k + 1) % REGS)
                    )
                }
            };
            g.line(&text);
        }
    }
    g.line("%top = ld.var.node top");
    g.statements()?;
    // Exit: every register to out[idx * OUT_WORDS + k].
    g.line(&format!("%base = mul.u32 %idx, {OUT_WORDS}"));
    let mut slot = 0;
    for t in [Ty::U32, Ty::I32, Ty::F32, Ty::Pred] {
        for k in 0..REGS {
            let r = reg(t, k);
            let value = match t {
                Ty::U32 => r,
                Ty::I32 => {
                    g.line(&format!("%w = bitcast.u32.i32 {r}"));
                    "%w".into()
                }
                Ty::F32 => {
                    g.line(&format!("%w = bitcast.u32.f32 {r}"));
                    "%w".into()
                }
                _ => {
                    g.line(&format!("%w = select.u32 {r}, 1, 0"));
                    "%w".into()
                }
            };
            g.line(&format!("%at = add.u32 %base, {slot}"));
            g.line(&format!("st.buf.u32 out, %at, {value}"));
            slot += 1;
        }
    }
    for k in 0..REGS {
        for lane in 0..3 {
            g.line(&format!("%wf = extract.f32x3 {}, {lane}", reg(Ty::V3, k)));
            g.line("%w = bitcast.u32.f32 %wf");
            g.line(&format!("%at = add.u32 %base, {slot}"));
            g.line("st.buf.u32 out, %at, %w");
            slot += 1;
        }
    }
    // 64-bit registers as two words each, low first.
    let mut wide = Vec::new();
    for t in [Ty::U64, Ty::I64, Ty::F64] {
        for k in 0..REGS {
            wide.push(match t {
                Ty::U64 => format!("%wl = mov.u64 {}", reg(t, k)),
                _ => format!("%wl = bitcast.u64.{} {}", t.name(), reg(t, k)),
            });
        }
    }
    for k in 0..REGS {
        for lane in 0..3 {
            wide.push(format!(
                "%wd = extract.f64x3 {}, {lane}\n    %wl = bitcast.u64.f64 %wd",
                reg(Ty::D3, k)
            ));
        }
    }
    for to_bits in wide {
        g.line(&to_bits);
        for half in ["%wl", "%wh"] {
            if half == "%wh" {
                g.line("%wh = shr.u64 %wl, 32");
            }
            g.line(&format!("%w = cvt.u32.u64 {half}"));
            g.line(&format!("%at = add.u32 %base, {slot}"));
            g.line("st.buf.u32 out, %at, %w");
            slot += 1;
        }
    }
    g.line("ret");
    let body = std::mem::take(&mut g.out);
    let (extra, traces) = (std::mem::take(&mut g.extra), g.traces);
    let mut text = String::from(
        "struct P {\n    a: f32,\n    b: u32,\n    c: f32x3,\n}\n\nray_type r = 0, P\nvariable top: node\n",
    );
    let _ = writeln!(
        text,
        "buffer inp: u32, 1d, read\nbuffer out: u32, 1d, write\nbuffer scratch: u32, 1d, read_write\nbuffer acc: u32, 1d, read_write\nbuffer codes: u32, 1d, write\n"
    );
    text.push_str("raygen @rg {\n");
    for t in TYPES {
        for k in 0..REGS {
            let _ = writeln!(text, "    reg {}: {}", reg(t, k), t.name());
        }
    }
    text.push_str("    reg %idx: u32\n    reg %w: u32\n    reg %wf: f32\n    reg %wl: u64\n    reg %wh: u64\n    reg %wd: f64\n    reg %base: u32\n    reg %at: u32\n    reg %top: node\n    reg %pay: P\n");
    for (name, t) in &extra {
        let _ = writeln!(text, "    reg {name}: {}", t.name());
    }
    text.push_str("entry:\n");
    text.push_str(&body);
    text.push_str("}\n\n");
    let int_ops = [
        "add", "sub", "mul", "xor", "min", "max", "shl", "shr", "rem", "div",
    ];
    text.push_str(&callable(&mut u, "cu", "u32", &int_ops)?);
    text.push_str(&callable(&mut u, "cu2", "u32", &int_ops)?);
    text.push_str(&callable(
        &mut u,
        "cf",
        "f32",
        &["add", "sub", "mul", "div", "min", "max"],
    )?);
    text.push_str(&callable(
        &mut u,
        "cd",
        "f64",
        &["add", "sub", "mul", "div", "min", "max"],
    )?);
    text.push_str(&hit_program(&mut u, "closest_hit @ch payload P")?);
    text.push('\n');
    text.push_str(&hit_program(&mut u, "any_hit @ah payload P")?);
    text.push('\n');
    text.push_str(&hit_program(&mut u, "miss @ms payload P")?);
    text.push_str(
        "\nexception @exc {\n    reg %i: u32\n    reg %c: u32\nentry:\n    %i = sreg.u32 launch_index\n    %c = sreg.u32 exception_code\n    st.buf.u32 codes, %i, %c\n    ret\n}\n",
    );
    Ok(Generated {
        text,
        width,
        input,
        traces,
    })
}

/// [`generate`] and verify: `None` when `data` is too short for a module, `Err` when the
/// generated module does not verify (a generator or verifier bug: a finding).
pub fn generate_verified(data: &[u8]) -> Option<Result<(Generated, rtx_ir::Verified), String>> {
    let g = generate(data).ok()?;
    Some(match rtx_reader::parse_and_verify(&g.text) {
        Ok(v) => Ok((g, v)),
        Err(e) => Err(format!(
            "the generator wrote a module that does not verify: {e:?}\n{}",
            g.text
        )),
    })
}

#[cfg(test)]
mod tests;
