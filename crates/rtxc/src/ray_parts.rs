//! The parts of a sharded ray batch (`rtxc trace --shard K/N --out DIR`): which rays a
//! shard traces, the part folder it writes (the answer files one run writes, for its rays,
//! and `part.json`), and `rtxc merge` of part folders back into one run's answer files.

use rtx_apps::rays;
use rtx_scene::shard::{self, Shard};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Rays per chunk of a sharded batch: large enough to keep a chunk's rays coherent (tiles of
/// an image stay whole), small enough to deal evenly.
pub(crate) const RAY_CHUNK: usize = 4096;

/// The file in a part folder that says what the part holds.
const RAY_PART_FILE: &str = "part.json";

/// What a part folder of `rtxc trace --shard` holds and what it was traced from. Parts
/// merge only when every field but `shard` is equal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct RayPart {
    pub(crate) format: String,
    pub(crate) engine: String,
    /// SHA-256 of the mesh file, and of the rays as traced (origin, direction, extent).
    pub(crate) mesh: String,
    pub(crate) rays: String,
    pub(crate) count: usize,
    pub(crate) query: String,
    pub(crate) backend: String,
    pub(crate) quality: String,
    pub(crate) precision: String,
    pub(crate) passes: String,
    /// The image the rays are the pixels of, and the tile order they were traced in.
    pub(crate) image: Option<(u32, u32)>,
    pub(crate) tile: u32,
    pub(crate) chunk: usize,
    pub(crate) shard: u32,
    pub(crate) shards: u32,
}

pub(crate) const RAY_PART_FORMAT: &str = "rtx-ray-part/1";

/// The indices (in the order given) of the rays shard `shard` traces, in the order it
/// traces them: the batch in tile order, cut into chunks dealt to the shards.
pub(crate) fn shard_rays(order: Option<&[u32]>, count: usize, shard: Shard) -> Vec<usize> {
    let owner = shard::deal(count.div_ceil(RAY_CHUNK), shard.count);
    (0..count)
        .filter(|p| owner[p / RAY_CHUNK] == shard.index)
        .map(|p| order.map_or(p, |o| o[p] as usize))
        .collect()
}

/// Writes the answers the peers' layout names: `ao_occluded.u8` for any-hit queries,
/// `primary_t.f32` and `primary_prim.i32` for closest-hit ones.
pub(crate) fn write_answers(
    dir: &Path,
    any: bool,
    answers: &[Option<(f32, i32)>],
) -> Result<(), String> {
    if any {
        std::fs::create_dir_all(dir)
            .and_then(|_| {
                std::fs::write(
                    dir.join("ao_occluded.u8"),
                    answers
                        .iter()
                        .map(|h| h.is_some() as u8)
                        .collect::<Vec<_>>(),
                )
            })
            .map_err(|e| format!("{}: {e}", dir.display()))
    } else {
        rays::write_closest(dir, "primary", answers)
    }
}

fn read_answers(dir: &Path, any: bool) -> Result<Vec<Option<(f32, i32)>>, String> {
    if any {
        let p = dir.join("ao_occluded.u8");
        let bytes = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        Ok(bytes
            .iter()
            .map(|&o| (o != 0).then_some((0.0, 0)))
            .collect())
    } else {
        rays::read_closest(dir, "primary")
    }
}

/// Writes a part folder: the answers and `part.json`, in a temporary folder renamed into
/// place, so that an interrupted shard leaves no part. An older part at `dir` is replaced;
/// any other folder there is left alone.
pub(crate) fn write_part(
    dir: &Path,
    part: &RayPart,
    answers: &[Option<(f32, i32)>],
) -> Result<(), String> {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "part".into());
    let tmp = dir.with_file_name(format!(".{name}.tmp.{}", std::process::id()));
    let at = |e: std::io::Error| format!("{}: {e}", tmp.display());
    if dir.exists() && !dir.join(RAY_PART_FILE).is_file() {
        return Err(format!(
            "{}: exists and is not a part folder (no {RAY_PART_FILE}); not replacing it",
            dir.display()
        ));
    }
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(at)?;
    let json = serde_json::to_string_pretty(part).map_err(|e| e.to_string())?;
    let written = write_answers(&tmp, part.query == "any", answers)
        .and_then(|_| std::fs::write(tmp.join(RAY_PART_FILE), json).map_err(at))
        .and_then(|_| {
            if dir.exists() {
                std::fs::remove_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            }
            std::fs::rename(&tmp, dir).map_err(at)
        });
    if written.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    written
}

fn read_part_info(dir: &Path) -> Result<RayPart, String> {
    let p = dir.join(RAY_PART_FILE);
    let text = std::fs::read_to_string(&p).map_err(|e| {
        format!(
            "{}: {e} (part folders are written by `rtxc trace --shard --out`)",
            p.display()
        )
    })?;
    let part: RayPart = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))?;
    if part.format != RAY_PART_FORMAT {
        return Err(format!(
            "{}: a part of format `{}`; this rtxc reads `{RAY_PART_FORMAT}`",
            p.display(),
            part.format
        ));
    }
    Shard::parse(&format!("{}/{}", part.shard, part.shards))
        .map_err(|e| format!("{}: {e}", p.display()))?;
    Ok(part)
}

/// `rtxc merge` of part folders: the answers of every shard, in the order given, written
/// as one unsharded `--out` writes them.
pub fn merge(parts: &[PathBuf], out: &Path) -> Result<String, String> {
    let mut infos = Vec::new();
    for p in parts {
        let info = read_part_info(p)?;
        let shard = shards_of(&info);
        infos.push((info, shard, p.display().to_string()));
    }
    let order = shard::check_parts(&infos, &["shard"])?;
    let (first, _, first_name) = &infos[order[0]];
    if first.chunk != RAY_CHUNK {
        return Err(format!(
            "{first_name}: chunks of {} rays; this rtxc deals chunks of {RAY_CHUNK}",
            first.chunk
        ));
    }
    let any = first.query == "any";
    // What the parts hold on disk, before anything the descriptions claim is allocated.
    let mut held = 0u64;
    for dir in parts {
        let file = dir.join(if any {
            "ao_occluded.u8"
        } else {
            "primary_t.f32"
        });
        let bytes = std::fs::metadata(&file)
            .map_err(|e| format!("{}: {e}", file.display()))?
            .len();
        held += if any { bytes } else { bytes / 4 };
    }
    if held != first.count as u64 {
        return Err(format!(
            "the parts hold {held} answers, where the batch has {} rays",
            first.count
        ));
    }
    if let Some((w, h)) = first.image {
        if w as u64 * h as u64 != first.count as u64 {
            return Err(format!(
                "{first_name}: an image of {w}x{h} for {} rays",
                first.count
            ));
        }
    }
    let tiled = first
        .image
        .filter(|_| first.tile > 1)
        .map(|(w, h)| rays::tile_order(w, h, first.tile));
    // Complete and disjoint shards cover every ray once.
    let mut all: Vec<Option<(f32, i32)>> = vec![None; first.count];
    for ((info, _, name), dir) in infos.iter().zip(parts) {
        let mut indices = shard_rays(tiled.as_deref(), info.count, shards_of(info));
        indices.sort_unstable();
        let answers = read_answers(dir, any)?;
        if answers.len() != indices.len() {
            return Err(format!(
                "{name}: {} answers, where shard {}/{} of {} rays holds {}",
                answers.len(),
                info.shard,
                info.shards,
                info.count,
                indices.len()
            ));
        }
        for (i, a) in indices.into_iter().zip(answers) {
            all[i] = a;
        }
    }
    write_answers(out, any, &all)?;
    Ok(format!(
        "{} {} answers, {} shards",
        first.count, first.query, first.shards
    ))
}

fn shards_of(p: &RayPart) -> Shard {
    Shard {
        index: p.shard,
        count: p.shards,
    }
}
