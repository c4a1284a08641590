//! Typed handles into the module's dense tables.
//!
//! Handles are `u32` newtypes, as in Cranelift: small, `Copy`, and impossible to mix up.
//! `Reg` and `Block` index a program's tables; the others index the module's.

macro_rules! entity {
    ($(#[$m:meta])* $name:ident) => {
        $(#[$m])*
        #[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, PartialOrd, Ord)]
        pub struct $name(pub u32);

        impl $name {
            pub fn new(index: usize) -> Self {
                $name(u32::try_from(index).expect("entity index fits in u32"))
            }
            pub fn index(self) -> usize {
                self.0 as usize
            }
        }
    };
}

entity!(
    /// A virtual register of a program.
    Reg
);
entity!(
    /// A basic block of a program.
    Block
);
entity!(
    /// A user struct declaration.
    StructId
);
entity!(
    /// A variable declaration (resolved through the object scopes at launch).
    VarId
);
entity!(
    /// A buffer declaration.
    BufferId
);
entity!(
    /// A texture sampler declaration.
    TextureId
);
entity!(
    /// An attribute declaration (written by intersection, read by hit programs).
    AttrId
);
entity!(
    /// A ray type declaration.
    RayTypeId
);
entity!(
    /// A program of the module.
    ProgId
);
