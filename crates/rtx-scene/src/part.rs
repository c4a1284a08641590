//! Part files: what one shard of a render wrote, as an OpenEXR image that any viewer opens
//! (a tile shard's own pixels with the rest black, a sample shard's own average), with a
//! description of what it holds ([`PartInfo`], JSON in the header attribute `rtxPart`) and,
//! for a sample shard, its exact sample-tree sums: each f64 as its bit pattern in two u32
//! channels. [`merge`] checks parts against each other and assembles the image.

use crate::shard::{self, SampleTree, Shard, Split, TreeNode};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The header attribute holding a part's [`PartInfo`].
pub const PART_ATTRIBUTE: &str = "rtxPart";
/// The version of the part layout; a merge refuses any other.
pub const PART_FORMAT: &str = "rtx-part/1";

/// What a part holds and what it was rendered from. Parts merge only when every field but
/// `shard`, `samples` and `nodes` is equal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartInfo {
    pub format: String,
    /// `rtx` and its version.
    pub engine: String,
    /// [`crate::Scene::digest`].
    pub scene: String,
    /// SHA-256 of the programs as the launch ran them (after the passes).
    pub program: String,
    pub passes: String,
    pub precision: String,
    pub executor: String,
    pub entry: usize,
    pub width: u32,
    pub height: u32,
    /// Samples per pixel of the whole render.
    pub spp: u32,
    pub split: Split,
    /// Tile shards: the tiles' side in pixels (0 for sample shards).
    pub tile: u32,
    pub shard: u32,
    pub shards: u32,
    /// The sample indices this part rendered: `[first, end)`.
    pub samples: [u32; 2],
    /// Sample shards: the sample-tree nodes whose sums the part holds, in sample order.
    pub nodes: Vec<TreeNode>,
}

impl PartInfo {
    pub fn shard(&self) -> Shard {
        Shard {
            index: self.shard,
            count: self.shards,
        }
    }
}

/// A part: its description, its preview pixels (RGBA, row 0 at the top) and, for a sample
/// shard, the sums of `info.nodes` (RGBA per pixel, f64).
pub struct Part {
    pub info: PartInfo,
    pub rgba: Vec<f32>,
    pub sums: Vec<Vec<f64>>,
}

const RGBA: [&str; 4] = ["R", "G", "B", "A"];

fn sum_channel(node: usize, c: usize, half: &str) -> String {
    format!("sum{node}.{}.{half}", RGBA[c])
}

/// Writes `part` to `path` (through a temporary file, so a killed shard leaves none).
pub fn write_part(path: &Path, part: &Part) -> Result<(), String> {
    use exr::prelude::*;
    let (w, h) = (part.info.width as usize, part.info.height as usize);
    assert_eq!(part.rgba.len(), w * h * 4);
    assert_eq!(part.sums.len(), part.info.nodes.len());
    let json = serde_json::to_string(&part.info).map_err(|e| e.to_string())?;
    let text = Text::new_or_none(&json)
        .ok_or_else(|| format!("{}: the part's description is not ASCII", path.display()))?;
    let mut channels = Vec::new();
    for (c, name) in RGBA.iter().enumerate() {
        let v = part.rgba.iter().skip(c).step_by(4).copied().collect();
        channels.push(AnyChannel::new(*name, FlatSamples::F32(v)));
    }
    for (n, sums) in part.sums.iter().enumerate() {
        assert_eq!(sums.len(), w * h * 4);
        for c in 0..4 {
            let bits: Vec<u64> = sums
                .iter()
                .skip(c)
                .step_by(4)
                .map(|x| x.to_bits())
                .collect();
            let hi = bits.iter().map(|b| (b >> 32) as u32).collect();
            let lo = bits.iter().map(|&b| b as u32).collect();
            channels.push(AnyChannel::new(
                sum_channel(n, c, "hi").as_str(),
                FlatSamples::U32(hi),
            ));
            channels.push(AnyChannel::new(
                sum_channel(n, c, "lo").as_str(),
                FlatSamples::U32(lo),
            ));
        }
    }
    let mut attributes = LayerAttributes::default();
    attributes
        .other
        .insert(Text::from(PART_ATTRIBUTE), AttributeValue::Text(text));
    let layer = Layer::new(
        (w, h),
        attributes,
        crate::image::exr_encoding(),
        AnyChannels::sort(SmallVec::from_vec(channels)),
    );
    crate::image::write_then_rename(path, |tmp| {
        Image::from_layer(layer)
            .write()
            .to_file(tmp)
            .map_err(|e| e.to_string())
    })
}

fn parse_info(path: &Path, attrs: &exr::meta::header::LayerAttributes) -> Result<PartInfo, String> {
    use exr::prelude::*;
    let at = |e: String| format!("{}: {e}", path.display());
    let Some(AttributeValue::Text(t)) = attrs.other.get(&Text::from(PART_ATTRIBUTE)) else {
        return Err(at(format!(
            "not a part file (no `{PART_ATTRIBUTE}` attribute; parts are written by `rtxc render --shard`)"
        )));
    };
    let info: PartInfo =
        serde_json::from_slice(t.as_slice()).map_err(|e| at(format!("`{PART_ATTRIBUTE}`: {e}")))?;
    if info.format != PART_FORMAT {
        return Err(at(format!(
            "a part of format `{}`; this rtxc reads `{PART_FORMAT}`",
            info.format
        )));
    }
    Shard::parse(&format!("{}/{}", info.shard, info.shards)).map_err(at)?;
    Ok(info)
}

/// The most a merge decodes of one part: 2 GiB, a sample part of a 4K image with some 60
/// tree nodes. Checked against the header before anything is read, so that a damaged
/// header cannot make the reader allocate what it claims.
pub const MAX_PART_BYTES: u64 = 1 << 31;

/// Reads only a part's description (its header), and checks that the image the header
/// declares is the one the description says: its size, the channels a part of its kind
/// has (the preview, and two u32 channels per sum) and at most [`MAX_PART_BYTES`].
pub fn read_info(path: &Path) -> Result<PartInfo, String> {
    use exr::prelude::SampleType;
    let at = |e: String| format!("{}: {e}", path.display());
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| at(e.to_string()))?;
    let [header] = meta.headers.as_slice() else {
        return Err(at(format!(
            "{} images in the file, where a part has one",
            meta.headers.len()
        )));
    };
    let info = parse_info(path, &header.own_attributes)?;
    let size = header.layer_size;
    if (size.width(), size.height()) != (info.width as usize, info.height as usize) {
        return Err(at(format!(
            "the image is {}x{} but the part says {}x{}",
            size.width(),
            size.height(),
            info.width,
            info.height
        )));
    }
    let mut want: Vec<(String, SampleType)> = RGBA
        .iter()
        .map(|c| (c.to_string(), SampleType::F32))
        .collect();
    for n in 0..info.nodes.len() {
        for c in 0..4 {
            for half in ["hi", "lo"] {
                want.push((sum_channel(n, c, half), SampleType::U32));
            }
        }
    }
    let bytes = info.width as u64 * info.height as u64 * want.len() as u64 * 4;
    if bytes > MAX_PART_BYTES {
        return Err(at(format!(
            "a part of {bytes} bytes, more than the {MAX_PART_BYTES} bytes a merge reads"
        )));
    }
    want.sort_by(|a, b| a.0.cmp(&b.0));
    let mut have: Vec<(String, SampleType)> = header
        .channels
        .list
        .iter()
        .map(|c| (c.name.to_string(), c.sample_type))
        .collect();
    have.sort_by(|a, b| a.0.cmp(&b.0));
    if have != want {
        return Err(at(format!(
            "the image has channels {:?}, where a part of {} sums has {:?}",
            have.iter().map(|c| &c.0).collect::<Vec<_>>(),
            info.nodes.len(),
            want.iter().map(|c| &c.0).collect::<Vec<_>>()
        )));
    }
    Ok(info)
}

/// Reads a whole part.
pub fn read_part(path: &Path) -> Result<Part, String> {
    use exr::prelude::*;
    let at = |e: String| format!("{}: {e}", path.display());
    // The header first: nothing is decoded that it does not describe as a part.
    read_info(path)?;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| at(e.to_string()))?;
    let layer = image.layer_data;
    let info = parse_info(path, &layer.attributes)?;
    let (w, h) = (layer.size.width(), layer.size.height());
    if (w, h) != (info.width as usize, info.height as usize) {
        return Err(at(format!(
            "the image is {w}x{h} but the part says {}x{}",
            info.width, info.height
        )));
    }
    let channel = |name: &str| {
        layer
            .channel_data
            .list
            .iter()
            .find(|c| c.name == *name)
            .map(|c| &c.sample_data)
            .ok_or_else(|| at(format!("the part has no channel `{name}`")))
    };
    let mut rgba = vec![0f32; w * h * 4];
    for (c, name) in RGBA.iter().enumerate() {
        let FlatSamples::F32(v) = channel(name)? else {
            return Err(at(format!("channel `{name}` is not f32")));
        };
        for (p, x) in v.iter().enumerate() {
            rgba[p * 4 + c] = *x;
        }
    }
    let mut sums = Vec::new();
    for n in 0..info.nodes.len() {
        let mut s = vec![0f64; w * h * 4];
        for c in 0..4 {
            let hi_name = sum_channel(n, c, "hi");
            let lo_name = sum_channel(n, c, "lo");
            let (FlatSamples::U32(hi), FlatSamples::U32(lo)) =
                (channel(&hi_name)?, channel(&lo_name)?)
            else {
                return Err(at(format!(
                    "channels `{hi_name}` and `{lo_name}` are not u32"
                )));
            };
            for (p, (hi, lo)) in hi.iter().zip(lo).enumerate() {
                s[p * 4 + c] = f64::from_bits((*hi as u64) << 32 | *lo as u64);
            }
        }
        sums.push(s);
    }
    Ok(Part { info, rgba, sums })
}

/// A merged image: linear RGBA, row 0 at the top.
pub struct Merged {
    /// The first part's description (shard 0).
    pub info: PartInfo,
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<f32>,
}

/// Merges the parts at `paths` (in any order) into the image one render of the whole
/// launch writes: all shards 0 to N-1 of one split, each once, rendered from the same
/// scene, programs and settings.
pub fn merge(paths: &[PathBuf]) -> Result<Merged, String> {
    let mut infos = Vec::new();
    for p in paths {
        let info = read_info(p)?;
        let shard = info.shard();
        infos.push((info, shard, p.display().to_string()));
    }
    let order = shard::check_parts(&infos, &["shard", "samples", "nodes"])?;
    let (info, _, first_name) = infos[order[0]].clone();
    let (w, h, n) = (info.width, info.height, info.shards);
    let mut rgba = vec![0f32; (w * h * 4) as usize];
    match info.split {
        Split::Tiles => {
            if info.tile != shard::tile_side(w, h, n) {
                return Err(format!(
                    "{first_name}: tiles of {} pixels, where {n} shards of {w}x{h} take {}",
                    info.tile,
                    shard::tile_side(w, h, n)
                ));
            }
            for &i in &order {
                let part = read_part(&paths[i])?;
                let tiles = shard::shard_tiles(w, h, info.tile, part.info.shard());
                shard::copy_tiles(&mut rgba, &part.rgba, w, &tiles);
            }
        }
        Split::Samples => {
            let mut tree = SampleTree::new(info.spp);
            for &i in &order {
                let part = read_part(&paths[i])?;
                let at = |e: String| format!("{}: {e}", paths[i].display());
                let block = shard::sample_block(info.spp, part.info.shard()).map_err(at)?;
                if part.info.samples != [block.start, block.end] {
                    return Err(at(format!(
                        "holds samples {:?}, where shard {} of {} samples takes {block:?}",
                        part.info.samples,
                        part.info.shard(),
                        info.spp
                    )));
                }
                for (node, sums) in part.info.nodes.iter().zip(part.sums) {
                    if node.start() < block.start as u64 || node.end(info.spp) > block.end as u64 {
                        return Err(at(format!("holds a sum outside its samples {block:?}")));
                    }
                    tree.push(*node, sums).map_err(at)?;
                }
            }
            rgba = shard::average(&tree.into_root()?, info.spp);
        }
    }
    Ok(Merged {
        info,
        width: w,
        height: h,
        rgba,
    })
}
