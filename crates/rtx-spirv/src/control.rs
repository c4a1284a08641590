//! Structured control flow for the emitter: selections, switches that call a function per
//! case, and the invocation's state (an exception or a stop ends every program on the way).

use crate::emit::{internal, Emit, Res};
use crate::layout::*;
use rspirv::dr::Operand as SpvOperand;
use rspirv::spirv::{self, Word};

impl Emit<'_> {
    /// `if cond { body }` as a structured selection; emission goes on after it.
    pub fn if_then(&mut self, cond: Word, body: impl FnOnce(&mut Self) -> Res<()>) -> Res<()> {
        let (then, merge) = (self.b.id(), self.b.id());
        self.b
            .selection_merge(merge, spirv::SelectionControl::NONE)
            .map_err(internal)?;
        self.b
            .branch_conditional(cond, then, merge, [])
            .map_err(internal)?;
        self.b.begin_block(Some(then)).map_err(internal)?;
        body(self)?;
        self.b.branch(merge).map_err(internal)?;
        self.b.begin_block(Some(merge)).map_err(internal)?;
        Ok(())
    }

    /// `if cond { a } else { b }` as a structured selection.
    pub fn if_else(
        &mut self,
        cond: Word,
        a: impl FnOnce(&mut Self) -> Res<()>,
        b: impl FnOnce(&mut Self) -> Res<()>,
    ) -> Res<()> {
        let (then, other, merge) = (self.b.id(), self.b.id(), self.b.id());
        self.b
            .selection_merge(merge, spirv::SelectionControl::NONE)
            .map_err(internal)?;
        self.b
            .branch_conditional(cond, then, other, [])
            .map_err(internal)?;
        self.b.begin_block(Some(then)).map_err(internal)?;
        a(self)?;
        self.b.branch(merge).map_err(internal)?;
        self.b.begin_block(Some(other)).map_err(internal)?;
        b(self)?;
        self.b.branch(merge).map_err(internal)?;
        self.b.begin_block(Some(merge)).map_err(internal)?;
        Ok(())
    }

    /// Calls the function of the case `sel` equals, with `args`; none where no case does.
    pub fn dispatch(&mut self, sel: Word, cases: &[(u32, Word)], args: &[Word]) -> Res<()> {
        if cases.is_empty() {
            return Ok(());
        }
        let merge = self.b.id();
        let labels: Vec<Word> = cases.iter().map(|_| self.b.id()).collect();
        self.b
            .selection_merge(merge, spirv::SelectionControl::NONE)
            .map_err(internal)?;
        let targets: Vec<(SpvOperand, Word)> = cases
            .iter()
            .zip(&labels)
            .map(|((v, _), l)| (SpvOperand::LiteralBit32(*v), *l))
            .collect();
        self.b.switch(sel, merge, targets).map_err(internal)?;
        for ((_, f), l) in cases.iter().zip(&labels) {
            self.b.begin_block(Some(*l)).map_err(internal)?;
            self.b
                .function_call(self.t_void, None, *f, args.iter().copied())
                .map_err(internal)?;
            self.b.branch(merge).map_err(internal)?;
        }
        self.b.begin_block(Some(merge)).map_err(internal)?;
        Ok(())
    }

    /// Sets the invocation's state (`STATE_*`) with a code and detail.
    pub fn raise(&mut self, state: u32, code: u32, detail: [Word; 3]) -> Res<()> {
        let s = self.c_u32(state);
        self.b.store(self.p_state, s, None, []).map_err(internal)?;
        let c = self.c_u32(code);
        self.b.store(self.p_code, c, None, []).map_err(internal)?;
        let uvec3 = self.uint_vec(32, 3);
        let d = self
            .b
            .composite_construct(uvec3, None, detail)
            .map_err(internal)?;
        self.b.store(self.p_detail, d, None, []).map_err(internal)
    }

    /// Whether the invocation is still running normally (no exception or stop).
    pub fn running(&mut self) -> Res<Word> {
        let st = self
            .b
            .load(self.t_u32, None, self.p_state, None, [])
            .map_err(internal)?;
        let done = self.c_u32(STATE_DONE);
        self.b
            .i_equal(self.t_bool, None, st, done)
            .map_err(internal)
    }
}
