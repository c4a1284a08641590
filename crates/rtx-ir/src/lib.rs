//! The rtx ray-program IR.
//!
//! A [`Module`] holds declarations (structs, ray types, variables, buffers, textures,
//! attributes) and programs of the nine kinds. Programs are PTX-like: labelled basic
//! blocks over typed, mutable virtual registers. The instruction set is defined once, in
//! [`opcodes::OPCODES`]; the printer ([`write`]) and the verifier ([`verifier`]) are
//! driven by it, as is the text reader in `rtx-reader`.
//!
//! This crate does no I/O. Consumers take a [`Verified`] module, so unverified IR never
//! reaches the interpreter, the passes or a backend.

pub mod constant;
pub mod entities;
pub mod limits;
pub mod module;
pub mod opcodes;
pub mod types;
pub mod typing;
pub mod verifier;
pub mod write;

pub use constant::{Const, ScalarConst};
pub use entities::*;
pub use module::*;
pub use opcodes::{OpInfo, Opcode, OPCODES};
pub use types::{ScalarType, Type};
pub use verifier::{verify, ModuleInfo, Verified, VerifierError};
pub use write::print_module;
