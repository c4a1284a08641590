//! The ray context every function of a trace shares: its members (by index), its struct
//! type in the launch's ray precision, and access to them.

use super::{internal, Emit, Res};
use rspirv::spirv::{StorageClass, Word};
use rtx_ir::{ScalarType, Type};

pub const ORIGIN: u32 = 0;
pub const DIR: u32 = 1;
pub const TMIN: u32 = 2;
pub const TMAX: u32 = 3;
pub const TYPE: u32 = 4;
/// The closest accepted distance so far (`ray_tmax` in every program of the trace).
pub const CLOSEST: u32 = 5;
/// `hit_t`: the candidate's distance in an any hit program, the hit's in closest hit.
pub const HIT_T: u32 = 6;
/// `primitive_index`: the candidate's, then the hit's.
pub const PRIM: u32 = 7;
/// The candidate's instance.
pub const INST: u32 = 8;
/// What `potential_intersection` opened (0 or 1) and its distance.
pub const PENDING: u32 = 9;
pub const PENDING_T: u32 = 10;
/// The accepted hit: whether there is one, its distance, primitive, instance, slot.
pub const ACCEPTED: u32 = 11;
pub const ACC_T: u32 = 12;
pub const ACC_PRIM: u32 = 13;
pub const ACC_INST: u32 = 14;
pub const ACC_SLOT: u32 = 15;
pub const TERMINATED: u32 = 16;
/// What the any hit program decided: `VERDICT_*`.
pub const VERDICT: u32 = 17;
/// Attribute words: the candidate's, and the accepted hit's.
pub const CAND: u32 = 18;
pub const COMMITTED: u32 = 19;
/// Whether the ray is traced in f64 (1) or f32 (0).
pub const WIDE: u32 = 20;
pub const VERDICT_ACCEPT: u32 = 0;
pub const VERDICT_IGNORE: u32 = 1;
pub const VERDICT_TERMINATE: u32 = 2;

impl Emit<'_> {
    /// The ray context struct (`rcx` members).
    pub(super) fn rcx_type(&mut self) -> Word {
        let f32t = self.scalar(self.ray_f);
        let v3 = self.ty(Type::Vector(self.ray_f, 3));
        let u = self.t_u32;
        let n = self.c_u32(self.attr_total.max(1));
        let words = self.b.type_array(u, n);
        self.t_attr_words = words;
        let members = [
            v3, v3, f32t, f32t, u, f32t, f32t, u, u, u, f32t, u, f32t, u, u, u, u, u, words, words,
            u,
        ];
        let id = self.b.id();
        self.b.type_struct_id(Some(id), members)
    }

    /// `v`, a float of precision `from` with `lanes` lanes, in the ray context's precision
    /// (widened exactly: a narrower context never takes a wider value).
    pub fn widen_to_ray(&mut self, v: Word, from: ScalarType, lanes: u8) -> Res<Word> {
        if from == self.ray_f {
            return Ok(v);
        }
        let t = self.ty(Type::with_lanes(self.ray_f, lanes));
        self.b.f_convert(t, None, v).map_err(internal)
    }

    /// A pointer to member `k` of the ray context at `rcx`, of SPIR-V type `ty`.
    pub fn rcx_ptr(&mut self, rcx: Word, k: u32, ty: Word) -> Res<Word> {
        let p = self.ptr(StorageClass::Function, ty);
        let i = self.c_u32(k);
        self.b.access_chain(p, None, rcx, [i]).map_err(internal)
    }

    /// The SPIR-V type of ray context member `k`.
    pub fn rcx_member_type(&mut self, k: u32) -> Word {
        match k {
            ORIGIN | DIR => self.ty(Type::Vector(self.ray_f, 3)),
            TMIN | TMAX | CLOSEST | HIT_T | PENDING_T | ACC_T => self.scalar(self.ray_f),
            CAND | COMMITTED => self.t_attr_words,
            _ => self.t_u32,
        }
    }

    pub fn load_rcx(&mut self, rcx: Word, k: u32) -> Res<Word> {
        let t = self.rcx_member_type(k);
        let p = self.rcx_ptr(rcx, k, t)?;
        self.b.load(t, None, p, None, []).map_err(internal)
    }

    pub fn store_rcx(&mut self, rcx: Word, k: u32, v: Word) -> Res<()> {
        let t = self.rcx_member_type(k);
        let p = self.rcx_ptr(rcx, k, t)?;
        self.b.store(p, v, None, []).map_err(internal)
    }

    /// A pointer to attribute word `w` (an id) of the candidate's or the hit's words.
    pub fn attr_word_ptr(&mut self, rcx: Word, member: u32, w: Word) -> Res<Word> {
        let p = self.ptr(StorageClass::Function, self.t_u32);
        let k = self.c_u32(member);
        self.b.access_chain(p, None, rcx, [k, w]).map_err(internal)
    }
}
