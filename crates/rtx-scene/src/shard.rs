//! Shards: one launch split across processes or machines, so that merging the parts gives
//! exactly the bytes one process would have written.
//!
//! An image splits two ways. **Tiles**: square tiles dealt to the shards in a fixed shuffled
//! order, so that each shard gets tiles from all over the image and shards take similar
//! time; every pixel is computed as a whole render computes it, so a merge copies pixels.
//! **Samples**: shard K renders a contiguous block of the sample indices, with the
//! `sample_index` a whole render gives them (so the same random numbers); the average is a
//! sum over a fixed binary tree of sample indices ([`SampleTree`]) that a whole render uses
//! too, so a merge completes the tree from the shards' subtrees and divides, bit for bit.
//! Ray batches split like tiles, in chunks of rays ([`deal`]).

use rtx_host::LaunchRange;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Shard `index` of `count`: `--shard K/N`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

/// At most this many shards (a job array larger than this is a mistake).
pub const MAX_SHARDS: u32 = 1 << 16;

impl Shard {
    /// `K/N` with 0 <= K < N.
    pub fn parse(s: &str) -> Result<Shard, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("expected K/N (shard K of N, from 0), found `{s}`"))?;
        let num = |t: &str| t.trim().parse::<u32>().ok();
        match (num(k), num(n)) {
            (Some(index), Some(count)) if (1..=MAX_SHARDS).contains(&count) && index < count => {
                Ok(Shard { index, count })
            }
            (Some(_), Some(count)) if (1..=MAX_SHARDS).contains(&count) => Err(format!(
                "`{s}`: the shard index must be below the shard count (shards count from 0)"
            )),
            _ => Err(format!(
                "expected K/N with 1 <= N <= {MAX_SHARDS} and 0 <= K < N, found `{s}`"
            )),
        }
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// How a render is split.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Tiles,
    Samples,
}

impl Split {
    pub fn from_name(s: &str) -> Option<Split> {
        match s {
            "tiles" => Some(Split::Tiles),
            "samples" => Some(Split::Samples),
            _ => None,
        }
    }
}

/// A 64-bit mix (the finaliser of MurmurHash3): the fixed shuffle of [`deal`].
fn mix(mut x: u64) -> u64 {
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
    x ^= x >> 33;
    x = x.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
    x ^ (x >> 33)
}

/// The shard of each of `items` work items dealt to `count` shards: the items in a fixed
/// pseudo-random order, dealt round-robin, so that every shard gets items from everywhere
/// (neighbouring tiles cost alike) and the counts differ by at most one.
pub fn deal(items: usize, count: u32) -> Vec<u32> {
    let mut order: Vec<usize> = (0..items).collect();
    order.sort_by_key(|&i| (mix(i as u64 ^ 0x5eed_5eed_5eed_5eed), i));
    let mut owner = vec![0; items];
    for (p, &i) in order.iter().enumerate() {
        owner[i] = (p % count as usize) as u32;
    }
    owner
}

/// The tile side for a `w` x `h` image split into `count` shards: 32 pixels, halved (to 8
/// at least) until there are 32 tiles per shard. More tiles balance shards better (a
/// path-traced image's tiles differ several times over in cost); a shard runs all its
/// tiles as one launch, so small tiles cost little.
pub fn tile_side(w: u32, h: u32, count: u32) -> u32 {
    let mut side = 32;
    while side > 8 && (w.div_ceil(side) as u64 * h.div_ceil(side) as u64) < 32 * count as u64 {
        side /= 2;
    }
    side
}

/// The image's tiles of `side` pixels in row-major order (those at the right and bottom
/// edges cut to the image).
pub fn tiles(w: u32, h: u32, side: u32) -> Vec<LaunchRange> {
    let mut out = Vec::new();
    for y in (0..h).step_by(side as usize) {
        for x in (0..w).step_by(side as usize) {
            out.push(LaunchRange {
                offset: [x, y, 0],
                size: [side.min(w - x), side.min(h - y), 1],
            });
        }
    }
    out
}

/// The tiles shard `shard` renders, in row-major order.
pub fn shard_tiles(w: u32, h: u32, side: u32, shard: Shard) -> Vec<LaunchRange> {
    let all = tiles(w, h, side);
    let owner = deal(all.len(), shard.count);
    all.into_iter()
        .zip(owner)
        .filter(|&(_, o)| o == shard.index)
        .map(|(t, _)| t)
        .collect()
}

/// Copies the pixels of `tiles` from `src` to `dst`, both RGBA images `w` pixels wide.
pub fn copy_tiles(dst: &mut [f32], src: &[f32], w: u32, tiles: &[LaunchRange]) {
    for t in tiles {
        for y in t.offset[1]..t.offset[1] + t.size[1] {
            let a = ((y * w + t.offset[0]) * 4) as usize;
            let b = a + (t.size[0] * 4) as usize;
            dst[a..b].copy_from_slice(&src[a..b]);
        }
    }
}

/// The sample indices shard `shard` renders of `spp`: contiguous blocks whose sizes differ
/// by at most one.
pub fn sample_block(spp: u32, shard: Shard) -> Result<Range<u32>, String> {
    if spp < shard.count {
        return Err(format!(
            "{spp} samples per pixel cannot be split into {} sample shards (each needs one sample at least)",
            shard.count
        ));
    }
    let at = |k: u32| (k as u64 * spp as u64 / shard.count as u64) as u32;
    Ok(at(shard.index)..at(shard.index + 1))
}

/// A node of the sample tree over `spp` samples: samples `[index 2^level, (index + 1)
/// 2^level)`, cut at `spp`. The root is the smallest level that covers them all.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TreeNode {
    pub level: u32,
    pub index: u32,
}

impl TreeNode {
    pub fn start(self) -> u64 {
        (self.index as u64) << self.level
    }
    pub fn end(self, spp: u32) -> u64 {
        ((self.index as u64 + 1) << self.level).min(spp as u64)
    }
    fn parent(self) -> TreeNode {
        TreeNode {
            level: self.level + 1,
            index: self.index / 2,
        }
    }
}

/// Sums images (one value per channel, in f64) over the fixed binary tree of sample indices:
/// a node's sum is its left child's plus its right child's, or its left child's alone where
/// the right one lies past the last sample. Nodes are pushed in sample order, and siblings
/// combine as soon as both are there, so at most one node per level is held. The result
/// depends only on the samples, never on how they were split between shards.
pub struct SampleTree {
    spp: u32,
    root_level: u32,
    /// Where the next pushed node must start.
    next: Option<u64>,
    stack: Vec<(TreeNode, Vec<f64>)>,
}

impl SampleTree {
    pub fn new(spp: u32) -> SampleTree {
        SampleTree {
            spp,
            root_level: spp.max(1).next_power_of_two().trailing_zeros(),
            next: None,
            stack: Vec::new(),
        }
    }

    /// Adds `node`'s sums; nodes must come in sample order with no gap, and be nodes of
    /// this tree.
    pub fn push(&mut self, node: TreeNode, sums: Vec<f64>) -> Result<(), String> {
        if node.level > self.root_level || node.start() >= self.spp as u64 {
            return Err(format!(
                "samples from {} are not a block of the {} samples",
                node.start(),
                self.spp
            ));
        }
        if let Some(next) = self.next {
            if node.start() != next {
                return Err(if node.start() < next {
                    format!("samples from {} are held twice", node.start())
                } else {
                    format!("samples {next} to {} are missing", node.start() - 1)
                });
            }
        }
        if let Some((_, s)) = self.stack.last() {
            if s.len() != sums.len() {
                return Err("the sample images differ in size".into());
            }
        }
        self.next = Some(node.end(self.spp));
        self.stack.push((node, sums));
        loop {
            let top = self.stack.last().unwrap().0;
            let n = self.stack.len();
            if top.level < self.root_level
                && top.index.is_multiple_of(2)
                && ((top.index as u64 + 1) << top.level) >= self.spp as u64
            {
                // A left child whose sibling holds no sample: its parent is itself.
                self.stack[n - 1].0 = top.parent();
            } else if n >= 2
                && top.index % 2 == 1
                && self.stack[n - 2].0.level == top.level
                && self.stack[n - 2].0.index + 1 == top.index
            {
                let (_, right) = self.stack.pop().unwrap();
                let (left_node, left) = self.stack.last_mut().unwrap();
                for (l, r) in left.iter_mut().zip(&right) {
                    *l += r;
                }
                *left_node = left_node.parent();
            } else {
                break;
            }
        }
        Ok(())
    }

    /// Adds sample `s`'s image.
    pub fn push_sample(&mut self, s: u32, image: Vec<f64>) -> Result<(), String> {
        self.push(TreeNode { level: 0, index: s }, image)
    }

    /// The largest nodes the pushed samples complete, in sample order: what a shard keeps.
    pub fn into_nodes(self) -> Vec<(TreeNode, Vec<f64>)> {
        self.stack
    }

    /// The sum over every sample: the root's, once every sample has been pushed.
    pub fn into_root(mut self) -> Result<Vec<f64>, String> {
        match (self.stack.len(), self.next) {
            (1, Some(next)) if next == self.spp as u64 && self.stack[0].0.start() == 0 => {
                Ok(self.stack.pop().unwrap().1)
            }
            (_, None) => Err("no samples".into()),
            (_, Some(next)) if next < self.spp as u64 => {
                Err(format!("samples {next} to {} are missing", self.spp - 1))
            }
            _ => Err(format!(
                "samples 0 to {} are missing",
                self.stack[0].0.start() - 1
            )),
        }
    }
}

/// The average of `spp` samples from their tree sum, as a whole render writes it.
pub fn average(sum: &[f64], spp: u32) -> Vec<f32> {
    sum.iter().map(|x| (x / spp as f64) as f32).collect()
}

/// The first field, other than those in `own` (what differs from shard to shard), in
/// which two parts' descriptions differ: its name and both values as JSON.
fn first_difference<T: Serialize>(a: &T, b: &T, own: &[&str]) -> Option<(String, String, String)> {
    let (serde_json::Value::Object(a), serde_json::Value::Object(b)) =
        (serde_json::to_value(a).ok()?, serde_json::to_value(b).ok()?)
    else {
        return None;
    };
    a.iter()
        .filter(|(k, _)| !own.contains(&k.as_str()))
        .find(|(k, v)| b.get(*k) != Some(v))
        .map(|(k, v)| {
            (
                k.clone(),
                v.to_string(),
                b.get(k).map_or("absent".into(), |v| v.to_string()),
            )
        })
}

/// Checks parts before a merge, each its description, its shard and its name: every
/// description equal to the first's but in the fields `own` (a part that does not belong
/// is named with the field that differs), and the shards 0 to N-1 of one N, each once.
/// Returns the parts' positions in shard order.
pub fn check_parts<T: Serialize>(
    parts: &[(T, Shard, String)],
    own: &[&str],
) -> Result<Vec<usize>, String> {
    let Some((first, _, first_name)) = parts.first() else {
        return Err("no parts to merge".into());
    };
    // Differences in what was rendered first: they explain a count mismatch too.
    for (info, _, name) in &parts[1..] {
        if let Some((field, a, b)) = first_difference(first, info, own) {
            return Err(format!(
                "{name} does not belong with {first_name}: `{field}` is {b} there and {a} here"
            ));
        }
    }
    let shards: Vec<(Shard, String)> = parts.iter().map(|(_, s, n)| (*s, n.clone())).collect();
    check_complete(&shards)?;
    let mut order: Vec<usize> = (0..parts.len()).collect();
    order.sort_by_key(|&i| parts[i].1.index);
    Ok(order)
}

/// SHA-256 in lower-case hex: how parts name what they were made from.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    crate::scene::hex(&Sha256::digest(bytes))
}

/// Checks that `shards` (each part's shard and name) are shards 0 to N-1 of one N, each
/// once: a missing or duplicated shard is named, with the parts at fault.
fn check_complete(shards: &[(Shard, String)]) -> Result<u32, String> {
    let Some((first, first_name)) = shards.first() else {
        return Err("no parts to merge".into());
    };
    let n = first.count;
    let mut seen: Vec<Option<&str>> = vec![None; n as usize];
    for (s, name) in shards {
        if s.count != n {
            return Err(format!(
                "{name} is shard {s} but {first_name} is shard {first}: parts of different splits"
            ));
        }
        if let Some(other) = seen[s.index as usize] {
            return Err(format!("{other} and {name} both hold shard {s}"));
        }
        seen[s.index as usize] = Some(name);
    }
    let missing: Vec<String> = (0..n)
        .filter(|&k| seen[k as usize].is_none())
        .map(|k| format!("{k}/{n}"))
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "shard{} {} {} missing ({} of {n} parts given)",
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", "),
            if missing.len() > 1 { "are" } else { "is" },
            shards.len()
        ));
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tree sum, written as a recursion over the definition (no stack).
    fn reference(samples: &[f64], lo: u64, level: u32) -> f64 {
        let n = samples.len() as u64;
        if level == 0 {
            return samples[lo as usize];
        }
        let mid = lo + (1 << (level - 1));
        if mid >= n {
            reference(samples, lo, level - 1)
        } else {
            reference(samples, lo, level - 1) + reference(samples, mid, level - 1)
        }
    }

    fn samples(n: u32) -> Vec<f64> {
        // Values over many magnitudes, so that a different order gives different bits.
        (0..n)
            .map(|i| (mix(i as u64) % 1000) as f64 * 10f64.powi((i % 13) as i32 - 6) / 7.0)
            .collect()
    }

    #[test]
    fn every_split_sums_as_the_whole_tree() {
        for spp in 1..=70u32 {
            let xs = samples(spp);
            let root = spp.next_power_of_two().trailing_zeros();
            let want = reference(&xs, 0, root);
            let mut whole = SampleTree::new(spp);
            for (s, &x) in xs.iter().enumerate() {
                whole.push_sample(s as u32, vec![x]).unwrap();
            }
            assert_eq!(
                whole.into_root().unwrap()[0].to_bits(),
                want.to_bits(),
                "{spp}"
            );
            for count in 1..=spp.min(9) {
                let mut parts = Vec::new();
                for index in (0..count).rev() {
                    let b = sample_block(spp, Shard { index, count }).unwrap();
                    let mut t = SampleTree::new(spp);
                    for s in b {
                        t.push_sample(s, vec![xs[s as usize]]).unwrap();
                    }
                    parts.extend(t.into_nodes());
                }
                parts.sort_by_key(|(n, _)| n.start());
                let mut merged = SampleTree::new(spp);
                for (n, v) in parts {
                    merged.push(n, v).unwrap();
                }
                let got = merged.into_root().unwrap()[0];
                assert_eq!(got.to_bits(), want.to_bits(), "{spp} in {count}");
            }
        }
    }

    #[test]
    fn gaps_and_repeats_are_named() {
        let mut t = SampleTree::new(8);
        t.push_sample(0, vec![1.0]).unwrap();
        assert_eq!(
            t.push_sample(2, vec![1.0]).unwrap_err(),
            "samples 1 to 1 are missing"
        );
        t.push_sample(1, vec![1.0]).unwrap();
        assert_eq!(
            t.push_sample(1, vec![1.0]).unwrap_err(),
            "samples from 1 are held twice"
        );
        assert_eq!(t.into_root().unwrap_err(), "samples 2 to 7 are missing");
        assert!(SampleTree::new(8)
            .push(TreeNode { level: 4, index: 0 }, vec![0.0])
            .is_err());
    }

    /// `deal(16, 4)`, computed outside Rust (a Python transcription of `mix` and the deal).
    const DEAL_16_4: [u32; 16] = [3, 1, 1, 2, 1, 2, 3, 1, 3, 2, 3, 0, 2, 0, 0, 0];

    /// The deal and the tile size are part of the part format (`rtx-part/1`): parts that
    /// one build writes must merge in another, so they are pinned here.
    #[test]
    fn the_deal_and_the_tile_size_are_fixed() {
        assert_eq!(deal(16, 4), DEAL_16_4);
        assert_eq!(deal(7, 1), [0; 7]);
        for (w, h, n, side) in [
            (1024, 768, 1, 32),
            (1024, 768, 24, 32),
            (1024, 768, 25, 16),
            (256, 192, 2, 16),
            (256, 192, 8, 8),
            (16, 16, 1, 8),
            (4000, 3000, 4, 32),
        ] {
            assert_eq!(tile_side(w, h, n), side, "{w}x{h} in {n}");
        }
        assert_eq!(Split::from_name("tiles"), Some(Split::Tiles));
        assert_eq!(Split::from_name("samples"), Some(Split::Samples));
        assert_eq!(Split::from_name("rows"), None);
    }

    #[test]
    fn tiles_are_dealt_evenly_and_cover_the_image_once() {
        for (w, h, n) in [
            (1024, 768, 8),
            (37, 5, 3),
            (37, 29, 3),
            (1, 1, 1),
            (64, 64, 16),
            (100, 3, 7),
        ] {
            let side = tile_side(w, h, n);
            let mut covered = vec![0u8; (w * h) as usize];
            let mut counts = Vec::new();
            for index in 0..n {
                let t = shard_tiles(w, h, side, Shard { index, count: n });
                counts.push(t.len());
                for r in t {
                    for i in 0..r.len() {
                        let [x, y, _] = r.index(i);
                        covered[(y * w + x) as usize] += 1;
                    }
                }
            }
            assert!(covered.iter().all(|&c| c == 1), "{w}x{h} in {n}");
            let (lo, hi) = (counts.iter().min().unwrap(), counts.iter().max().unwrap());
            assert!(hi - lo <= 1, "{w}x{h} in {n}: {counts:?}");
        }
    }

    #[test]
    fn shards_tiles_put_back_together_make_the_image() {
        let (w, h, n) = (37, 29, 3);
        let side = tile_side(w, h, n);
        let src: Vec<f32> = (0..w * h * 4).map(|i| i as f32 + 1.0).collect();
        let mut dst = vec![0f32; src.len()];
        for index in 0..n {
            let tiles = shard_tiles(w, h, side, Shard { index, count: n });
            let mut own = vec![0f32; src.len()];
            copy_tiles(&mut own, &src, w, &tiles);
            // Its own pixels, and nothing else.
            let mine = own.iter().filter(|&&x| x != 0.0).count();
            let want: u64 = tiles.iter().map(|t| t.len() * 4).sum();
            assert_eq!(mine as u64, want);
            copy_tiles(&mut dst, &own, w, &tiles);
        }
        assert_eq!(dst, src);
    }

    #[test]
    fn the_average_divides_the_sum_by_the_samples() {
        assert_eq!(average(&[3.0, 1.5, -0.75, 0.0], 3), [1.0, 0.5, -0.25, 0.0]);
        assert_eq!(average(&[0.1], 1), [0.1f64 as f32]);
    }

    #[test]
    fn an_unfinished_tree_names_the_samples_it_lacks() {
        assert_eq!(SampleTree::new(4).into_root().unwrap_err(), "no samples");
        let mut t = SampleTree::new(8);
        for s in 3..8 {
            t.push_sample(s, vec![1.0]).unwrap();
        }
        assert_eq!(t.into_root().unwrap_err(), "samples 0 to 2 are missing");
    }

    #[test]
    fn parts_that_do_not_belong_are_named_with_the_field() {
        #[derive(Serialize)]
        struct Info {
            scene: &'static str,
            size: u32,
            shard: u32,
        }
        let part = |scene, size, index: u32, count, name: &str| {
            (
                Info {
                    scene,
                    size,
                    shard: index,
                },
                Shard { index, count },
                name.to_string(),
            )
        };
        let parts = [
            part("a", 8, 2, 3, "p2"),
            part("a", 8, 0, 3, "p0"),
            part("a", 8, 1, 3, "p1"),
        ];
        assert_eq!(check_parts(&parts, &["shard"]), Ok(vec![1, 2, 0]));
        let e = check_parts(&parts, &[]).unwrap_err();
        assert_eq!(
            e,
            "p0 does not belong with p2: `shard` is 0 there and 2 here"
        );
        let foreign = [part("a", 8, 0, 2, "p0"), part("b", 8, 1, 2, "q1")];
        let e = check_parts(&foreign, &["shard"]).unwrap_err();
        assert_eq!(
            e,
            "q1 does not belong with p0: `scene` is \"b\" there and \"a\" here"
        );
        let sizes = [part("a", 8, 0, 2, "p0"), part("a", 9, 1, 2, "q1")];
        assert!(check_parts(&sizes, &["shard"])
            .unwrap_err()
            .contains("`size`"));
        assert_eq!(
            check_parts::<Info>(&[], &[]).unwrap_err(),
            "no parts to merge"
        );
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn shard_lists_are_checked() {
        let s = |index, count| Shard { index, count };
        let named = |v: &[(u32, u32)]| -> Vec<(Shard, String)> {
            v.iter()
                .map(|&(k, n)| (s(k, n), format!("part-{k}")))
                .collect()
        };
        assert_eq!(check_complete(&named(&[(1, 3), (0, 3), (2, 3)])), Ok(3));
        assert_eq!(
            check_complete(&named(&[(1, 3), (1, 3), (2, 3)])).unwrap_err(),
            "part-1 and part-1 both hold shard 1/3"
        );
        assert_eq!(
            check_complete(&named(&[(0, 4), (2, 4)])).unwrap_err(),
            "shards 1/4, 3/4 are missing (2 of 4 parts given)"
        );
        assert!(check_complete(&named(&[(0, 2), (1, 3)])).is_err());
        assert_eq!(Shard::parse("3/4"), Ok(s(3, 4)));
        assert!(Shard::parse("4/4").unwrap_err().contains("must be below"));
        assert!(Shard::parse("0/0").unwrap_err().contains("1 <= N"));
        assert!(Shard::parse("0/70000").unwrap_err().contains("1 <= N"));
        assert!(Shard::parse("1").is_err());
    }
}
