//! The shader's entry point: the invocation's launch index, then the mode's work (the
//! state machine of the ray generation program, the exception program for the indices
//! that raised one, or a bounds program per primitive) and the status record.

use crate::emit::{glsl, internal, Emit, Res};
use crate::layout::*;
use rspirv::dr::Operand as SpvOperand;
use rspirv::spirv::{self, Decoration, StorageClass, Word};
use rtx_ir::{ProgId, ScalarType, Type};

impl Emit<'_> {
    /// The entry point: the invocation's place in the range, its launch index, then the
    /// mode's program; the status record written at the end.
    /// The entry point's start: its function, the invocation id input, the invocation's
    /// position in the range (`linear`), and the label that ends it; emission continues in
    /// the block that runs for positions inside the range.
    fn main_prologue(&mut self) -> Res<(Word, Word, Word, Word)> {
        let uvec3 = self.uint_vec(32, 3);
        let p_in = self.ptr(StorageClass::Input, uvec3);
        let gid = self.b.variable(p_in, None, StorageClass::Input, None);
        self.b.decorate(
            gid,
            Decoration::BuiltIn,
            [SpvOperand::BuiltIn(spirv::BuiltIn::GlobalInvocationId)],
        );
        let t_main = self.b.type_function(self.t_void, []);
        let main = self
            .b
            .begin_function(self.t_void, None, spirv::FunctionControl::NONE, t_main)
            .map_err(internal)?;
        self.b.begin_block(None).map_err(internal)?;
        self.main_vars = Some(crate::trace::MainVars::declare(self));
        let g = self.b.load(uvec3, None, gid, None, []).map_err(internal)?;
        let gx = self.extract(self.t_u32, g, 0)?;
        let gy = self.extract(self.t_u32, g, 1)?;
        let row = self.param(P_ROW)?;
        let at = self.imul(gy, row)?;
        let linear = self.iadd(at, gx)?;
        self.b
            .store(self.p_linear, linear, None, [])
            .map_err(internal)?;
        let count = self.param(P_COUNT)?;
        let inside = self
            .b
            .u_less_than(self.t_bool, None, linear, count)
            .map_err(internal)?;
        let (body, done) = (self.b.id(), self.b.id());
        self.b
            .selection_merge(done, spirv::SelectionControl::NONE)
            .map_err(internal)?;
        self.b
            .branch_conditional(inside, body, done, [])
            .map_err(internal)?;
        self.b.begin_block(Some(body)).map_err(internal)?;
        Ok((main, gid, linear, done))
    }

    /// The entry point of a bounds shader: the program for primitive `linear`, and its
    /// record of [`BOUNDS_WORDS`] words (state, code, detail, reported, lo, hi).
    pub(crate) fn bounds_entry_point(&mut self, prog: ProgId) -> Res<()> {
        let (main, gid, linear, done) = self.main_prologue()?;
        self.b
            .store(self.p_prim, linear, None, [])
            .map_err(internal)?;
        let fuel = self.param(P_FUEL)?;
        self.b
            .store(self.p_fuel, fuel, None, [])
            .map_err(internal)?;
        let key = self.program_key(prog, 0, 0);
        let f = self.func(key);
        let place = self.c_u32(0);
        self.b
            .function_call(self.t_void, None, f, [place])
            .map_err(internal)?;
        let f3 = self.ty(Type::Vector(ScalarType::F32, 3));
        let f32t = self.scalar(ScalarType::F32);
        let mut words = self.state_words()?;
        let rep = self
            .b
            .load(self.t_u32, None, self.p_reported, None, [])
            .map_err(internal)?;
        let lo = self
            .b
            .load(f3, None, self.p_lo, None, [])
            .map_err(internal)?;
        let hi = self
            .b
            .load(f3, None, self.p_hi, None, [])
            .map_err(internal)?;
        words.push(rep);
        for v in [lo, hi] {
            for k in 0..3 {
                let x = self.extract(f32t, v, k)?;
                words.push(self.b.bitcast(self.t_u32, None, x).map_err(internal)?);
            }
        }
        let bw = self.c_u32(BOUNDS_WORDS);
        let rec = self.imul(linear, bw)?;
        for (k, w) in words.into_iter().enumerate() {
            let kk = self.c_u32(k as u32);
            let i = self.iadd(rec, kk)?;
            self.store_word(self.g_status, i, w)?;
        }
        self.b.branch(done).map_err(internal)?;
        self.b.begin_block(Some(done)).map_err(internal)?;
        self.b.ret().map_err(internal)?;
        self.b.end_function().map_err(internal)?;
        self.main = Some((main, gid));
        Ok(())
    }

    pub(crate) fn entry_point(&mut self, raygen: ProgId, exception: Option<ProgId>) -> Res<()> {
        let uvec3 = self.uint_vec(32, 3);
        let (main, gid, linear, done) = self.main_prologue()?;
        // The launch index of the range's `linear`-th index, x fastest (`LaunchRange::index`).
        let mut size = [0; 3];
        let mut off = [0; 3];
        for k in 0..3 {
            let s = self.param(P_SIZE + k)?;
            let one = self.c_u32(1);
            size[k as usize] = self.ext(self.t_u32, glsl::UMAX, &[s, one])?;
            off[k as usize] = self.param(P_OFFSET + k)?;
        }
        let x = self
            .b
            .u_mod(self.t_u32, None, linear, size[0])
            .map_err(internal)?;
        let q = self
            .b
            .u_div(self.t_u32, None, linear, size[0])
            .map_err(internal)?;
        let y = self
            .b
            .u_mod(self.t_u32, None, q, size[1])
            .map_err(internal)?;
        let z = self
            .b
            .u_div(self.t_u32, None, q, size[1])
            .map_err(internal)?;
        let ix = self.iadd(off[0], x)?;
        let iy = self.iadd(off[1], y)?;
        let iz = self.iadd(off[2], z)?;
        let idx = self
            .b
            .composite_construct(uvec3, None, [ix, iy, iz])
            .map_err(internal)?;
        self.b
            .store(self.p_index, idx, None, [])
            .map_err(internal)?;
        let dims: Vec<Word> = (0..3).map(|k| self.param(P_GRID + k)).collect::<Res<_>>()?;
        let dim = self
            .b
            .composite_construct(uvec3, None, dims)
            .map_err(internal)?;
        self.b.store(self.p_dim, dim, None, []).map_err(internal)?;
        let fuel = self.param(P_FUEL)?;
        self.b
            .store(self.p_fuel, fuel, None, [])
            .map_err(internal)?;
        let base = self.c_u32(STATUS_WORDS);
        let rec = self.imul(linear, base)?;
        let mode = self.param(P_MODE)?;
        let c_exc = self.c_u32(MODE_EXCEPTION);
        let is_exc = self
            .b
            .i_equal(self.t_bool, None, mode, c_exc)
            .map_err(internal)?;
        let (run_exc, run_rg, ran) = (self.b.id(), self.b.id(), self.b.id());
        self.b
            .selection_merge(ran, spirv::SelectionControl::NONE)
            .map_err(internal)?;
        self.b
            .branch_conditional(is_exc, run_exc, run_rg, [])
            .map_err(internal)?;
        // Exception mode: the record holds what the ray generation left. Indices that
        // raised an exception run the exception program with its code and detail (their
        // record then says how that ended); the others write their record back unchanged.
        self.b.begin_block(Some(run_exc)).map_err(internal)?;
        let rec_word = |e: &mut Emit, k: u32| -> Res<Word> {
            let kk = e.c_u32(k);
            let i = e.iadd(rec, kk)?;
            e.load_word(e.g_status, i)
        };
        let state = rec_word(self, 0)?;
        let code = rec_word(self, 1)?;
        let d: Vec<Word> = (2..5).map(|k| rec_word(self, k)).collect::<Res<_>>()?;
        self.b
            .store(self.p_state, state, None, [])
            .map_err(internal)?;
        self.b
            .store(self.p_code, code, None, [])
            .map_err(internal)?;
        let det = self
            .b
            .composite_construct(uvec3, None, d)
            .map_err(internal)?;
        self.b
            .store(self.p_detail, det, None, [])
            .map_err(internal)?;
        if let Some(exc) = exception {
            let c_raised = self.c_u32(STATE_EXCEPTION);
            let raised = self
                .b
                .i_equal(self.t_bool, None, state, c_raised)
                .map_err(internal)?;
            let (call, called) = (self.b.id(), self.b.id());
            self.b
                .selection_merge(called, spirv::SelectionControl::NONE)
                .map_err(internal)?;
            self.b
                .branch_conditional(raised, call, called, [])
                .map_err(internal)?;
            self.b.begin_block(Some(call)).map_err(internal)?;
            let done_state = self.c_u32(STATE_DONE);
            self.b
                .store(self.p_state, done_state, None, [])
                .map_err(internal)?;
            let key = self.program_key(exc, 0, 0);
            let f = self.func(key);
            let place = self.c_u32(PLACE_EXCEPTION);
            self.b
                .function_call(self.t_void, None, f, [place])
                .map_err(internal)?;
            self.b.branch(called).map_err(internal)?;
            self.b.begin_block(Some(called)).map_err(internal)?;
        }
        self.b.branch(ran).map_err(internal)?;
        self.b.begin_block(Some(run_rg)).map_err(internal)?;
        crate::trace::run_levels(self, raygen)?;
        self.b.branch(ran).map_err(internal)?;
        self.b.begin_block(Some(ran)).map_err(internal)?;
        // The record: state, code, detail, rays.
        let mut words = self.state_words()?;
        words.push(
            self.b
                .load(self.t_u32, None, self.lv.rays, None, [])
                .map_err(internal)?,
        );
        for (k, w) in words.into_iter().enumerate() {
            let kk = self.c_u32(k as u32);
            let i = self.iadd(rec, kk)?;
            self.store_word(self.g_status, i, w)?;
        }
        self.b.branch(done).map_err(internal)?;
        self.b.begin_block(Some(done)).map_err(internal)?;
        self.b.ret().map_err(internal)?;
        self.b.end_function().map_err(internal)?;
        self.main = Some((main, gid));
        Ok(())
    }

    /// Every global the entry point reaches (SPIR-V 1.4 lists them all).
    /// The invocation's state, exception code and three detail words: a record's start.
    fn state_words(&mut self) -> Res<Vec<Word>> {
        let uvec3 = self.uint_vec(32, 3);
        let state = self
            .b
            .load(self.t_u32, None, self.p_state, None, [])
            .map_err(internal)?;
        let code = self
            .b
            .load(self.t_u32, None, self.p_code, None, [])
            .map_err(internal)?;
        let det = self
            .b
            .load(uvec3, None, self.p_detail, None, [])
            .map_err(internal)?;
        let mut words = vec![state, code];
        for k in 0..3 {
            words.push(self.extract(self.t_u32, det, k)?);
        }
        Ok(words)
    }

    pub(crate) fn interface(&self, gid: Word) -> Vec<Word> {
        let mut v = vec![
            gid,
            self.g_params,
            self.g_vars,
            self.g_status,
            self.g_scene,
            self.g_debug,
        ];
        v.extend(&self.g_buffers);
        v.extend(self.g_buffers64.iter().flatten());
        v.extend([
            self.p_index,
            self.p_dim,
            self.p_state,
            self.p_code,
            self.p_detail,
            self.p_fuel,
            self.p_prim,
            self.p_lo,
            self.p_hi,
            self.p_reported,
            self.p_linear,
            self.p_print_seq,
        ]);
        v.extend(&self.privates);
        v
    }
}
