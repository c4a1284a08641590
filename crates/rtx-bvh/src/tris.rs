//! The triangle BVH: [`Node8`]s (eight children, one AVX register per plane) whose leaves
//! are blocks of four triangles with their vertices in SoA form, so that one pass of the
//! watertight test decides four triangles.
//!
//! A leaf slot of a node holds (first block, block count) where an inner slot holds (node,
//! 0). Blocks keep the order of the binary BVH's leaves, so a ray meets the triangles of a
//! leaf in the same order whatever kernel runs; lanes past the end of a leaf are empty
//! (primitive [`EMPTY_LANE`]) and never hit.

use crate::node::{collapse, pad_box, pad_centre, Node8, EMPTY_SLOT};
use crate::triangle::TriangleHit;
use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;

/// Triangles per leaf block.
pub const BLOCK: usize = 4;

/// Children per node.
pub const WIDTH: usize = 8;

/// The primitive of an empty lane of a [`TriBlock4`].
pub const EMPTY_LANE: u32 = u32::MAX;

/// Four triangles: `v[vertex][axis][lane]`, and the primitive id of each lane.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(16))]
pub struct TriBlock4 {
    pub v: [[[f32; 4]; 3]; 3],
    pub prim: [u32; 4],
}

const _: () = assert!(std::mem::size_of::<TriBlock4>() == 160);
const _: () = assert!(std::mem::size_of::<Node8>() == 256);

impl TriBlock4 {
    /// The triangle of lane `k` (empty lanes repeat the block's first triangle).
    pub fn triangle(&self, k: usize) -> [[f32; 3]; 3] {
        [0, 1, 2].map(|v| [0, 1, 2].map(|a| self.v[v][a][k]))
    }
}

/// A BVH over triangles for f32 rays.
#[derive(Clone, Debug, Default)]
pub struct TriBvh {
    pub nodes: Vec<Node8>,
    pub blocks: Vec<TriBlock4>,
    /// Inner nodes on the longest path from the root: a traversal's stack never holds
    /// more than `WIDTH - 1` entries per level.
    pub depth: u32,
}

impl TriBvh {
    /// The triangle BVH of a binary BVH whose node boxes are grown (`node::pad_nodes`) and
    /// whose leaves index primitives that `tri` gives the vertices of.
    pub fn from_bvh2(b: &Bvh2, tri: impl Fn(u32) -> [[f32; 3]; 3]) -> TriBvh {
        let t = TriBvh::from_nodes(collapse::<WIDTH>(b), &b.primitive_indices, tri);
        debug_assert_eq!(t.validate(!b.uses_spatial_splits), Ok(()));
        t
    }

    /// Turns collapsed nodes whose leaf slots are ranges of `order` (primitive ids in leaf
    /// order) into a triangle BVH, reading each primitive's vertices from `tri`.
    pub fn from_nodes(
        mut nodes: Vec<Node8>,
        order: &[u32],
        tri: impl Fn(u32) -> [[f32; 3]; 3],
    ) -> TriBvh {
        let mut blocks = Vec::with_capacity(order.len() / 2 + 1);
        for n in nodes.iter_mut() {
            for slot in 0..WIDTH {
                let (child, count) = (n.child[slot], n.count[slot]);
                if child == EMPTY_SLOT || count == 0 {
                    continue;
                }
                let first = blocks.len() as u32;
                let prims = &order[child as usize..(child + count) as usize];
                for chunk in prims.chunks(BLOCK) {
                    let mut b = TriBlock4 {
                        v: [[[0.0; 4]; 3]; 3],
                        prim: [EMPTY_LANE; 4],
                    };
                    for k in 0..BLOCK {
                        // Empty lanes repeat the first triangle: their arithmetic stays
                        // tame, and their primitive marks them never hit.
                        let p = chunk.get(k).copied();
                        let t = tri(p.unwrap_or(chunk[0]));
                        for (bv, tv) in b.v.iter_mut().zip(t) {
                            for (ba, ta) in bv.iter_mut().zip(tv) {
                                ba[k] = ta;
                            }
                        }
                        b.prim[k] = p.unwrap_or(EMPTY_LANE);
                    }
                    blocks.push(b);
                }
                n.count[slot] = blocks.len() as u32 - first;
                n.child[slot] = first;
            }
        }
        let depth = depth(&nodes);
        TriBvh {
            nodes,
            blocks,
            depth,
        }
    }

    /// Moves the triangles to the vertices `tri` gives now, keeping the tree: each block's
    /// lanes are rewritten, each leaf slot's box becomes the grown box of its triangles and
    /// each inner slot's the union of its child's (children come after their parents, so
    /// one backward pass suffices). The tree's quality degrades as things move.
    pub fn refit(&mut self, tri: impl Fn(u32) -> [[f32; 3]; 3]) {
        for b in self.blocks.iter_mut() {
            let first = tri(b.prim[0]);
            for k in 0..BLOCK {
                let t = if b.prim[k] == EMPTY_LANE {
                    first
                } else {
                    tri(b.prim[k])
                };
                for (bv, tv) in b.v.iter_mut().zip(t) {
                    for (ba, ta) in bv.iter_mut().zip(tv) {
                        ba[k] = ta;
                    }
                }
            }
        }
        // The pads are about the centre of the triangles where they are now (`pad_box`).
        let mut all = Aabb::INVALID;
        for blk in &self.blocks {
            for k in (0..BLOCK).filter(|&k| blk.prim[k] != EMPTY_LANE) {
                for p in blk.triangle(k) {
                    all.extend(p.into());
                }
            }
        }
        let about = pad_centre(&all);
        for i in (0..self.nodes.len()).rev() {
            for s in 0..WIDTH {
                let (c, count) = (self.nodes[i].child[s], self.nodes[i].count[s]);
                if c == EMPTY_SLOT {
                    continue;
                }
                let mut b = Aabb::INVALID;
                if count == 0 {
                    let n = &self.nodes[c as usize];
                    for k in (0..WIDTH).filter(|&k| n.child[k] != EMPTY_SLOT) {
                        b.extend(glam::Vec3A::new(n.lo[0][k], n.lo[1][k], n.lo[2][k]));
                        b.extend(glam::Vec3A::new(n.hi[0][k], n.hi[1][k], n.hi[2][k]));
                    }
                } else {
                    for blk in &self.blocks[c as usize..(c + count) as usize] {
                        for k in (0..BLOCK).filter(|&k| blk.prim[k] != EMPTY_LANE) {
                            for p in blk.triangle(k) {
                                b.extend(p.into());
                            }
                        }
                    }
                    b = pad_box(&b, about);
                }
                self.nodes[i].set(s, &b, c, count);
            }
        }
    }

    pub fn bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Node8>()
            + self.blocks.len() * std::mem::size_of::<TriBlock4>()
    }

    /// Checks the structure: every inner slot names a later node, every leaf a range of
    /// blocks inside the list, each block referenced once, empty lanes only at the end of a
    /// leaf, and (with `contained`: a build without spatial splits, which clip triangles to
    /// several leaves) every triangle inside the box of the slot that holds it. For debug
    /// and test builds after each build.
    pub fn validate(&self, contained: bool) -> Result<(), String> {
        let mut seen = vec![false; self.blocks.len()];
        for (i, n) in self.nodes.iter().enumerate() {
            for s in 0..WIDTH {
                let (c, count) = (n.child[s], n.count[s]);
                if c == EMPTY_SLOT {
                    continue;
                }
                if count == 0 {
                    if c as usize <= i || c as usize >= self.nodes.len() {
                        return Err(format!("node {i} slot {s}: child node {c} out of order"));
                    }
                    continue;
                }
                let end = c as usize + count as usize;
                if end > self.blocks.len() {
                    return Err(format!("node {i} slot {s}: blocks {c}..{end} past the end"));
                }
                for (b, blk) in self.blocks.iter().enumerate().take(end).skip(c as usize) {
                    if std::mem::replace(&mut seen[b], true) {
                        return Err(format!("block {b} is in two leaves"));
                    }
                    for k in 0..BLOCK {
                        if blk.prim[k] == EMPTY_LANE {
                            if b + 1 != end || blk.prim[k..].iter().any(|&p| p != EMPTY_LANE) {
                                return Err(format!("block {b}: an empty lane before a full one"));
                            }
                            continue;
                        }
                        for p in blk.triangle(k).into_iter().filter(|_| contained) {
                            for (a, &x) in p.iter().enumerate() {
                                if !(n.lo[a][s] <= x && x <= n.hi[a][s]) && x.is_finite() {
                                    return Err(format!(
                                        "node {i} slot {s}: triangle {} lies outside its box",
                                        blk.prim[k]
                                    ));
                                }
                            }
                        }
                    }
                }
            }
        }
        match seen.iter().position(|&s| !s) {
            Some(b) => Err(format!("block {b} is in no leaf")),
            None => Ok(()),
        }
    }
}

/// The inner nodes on the longest path from the root (nodes come parent before child).
fn depth(nodes: &[Node8]) -> u32 {
    let mut d = vec![0u32; nodes.len()];
    let mut deepest = 0;
    for i in 0..nodes.len() {
        let level = d[i].max(1);
        deepest = deepest.max(level);
        for s in 0..WIDTH {
            let (c, count) = (nodes[i].child[s], nodes[i].count[s]);
            if c != EMPTY_SLOT && count == 0 && (c as usize) < nodes.len() {
                d[c as usize] = d[c as usize].max(level + 1);
            }
        }
    }
    deepest
}

/// What traversal does with a candidate, decided by [`Candidates::hit`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Not a hit: the interval stays as it was.
    Ignore,
    /// The closest hit so far: the interval ends at its distance.
    Accept,
    /// Accept and end the traversal (an any hit query, or a program that terminates).
    AcceptStop,
    /// End the traversal without accepting (an error, or an ignore that terminates).
    Stop,
}

/// Decides the candidates of a traversal: a triangle that the ray hits within its current
/// interval. Instance, material and mask lookups and any hit programs live here, so they
/// run for actual hits only, never for the primitives merely visited.
pub trait Candidates {
    fn hit(&mut self, prim: u32, h: &TriangleHit) -> Verdict;
    /// Whether the first accepted hit ends the traversal (an occlusion test): then the
    /// children of a node are visited in slot order, unsorted, as no hit needs to be the
    /// nearest.
    fn any(&self) -> bool {
        false
    }
}

/// Accepts every hit: a closest-hit query with nothing to filter.
pub struct AcceptAll;

impl Candidates for AcceptAll {
    #[inline(always)]
    fn hit(&mut self, _: u32, _: &TriangleHit) -> Verdict {
        Verdict::Accept
    }
}

/// An f32 ray: origin, direction and the interval [tmin, tmax].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray32 {
    pub org: [f32; 3],
    pub dir: [f32; 3],
    pub tmin: f32,
    pub tmax: f32,
}
