//! `rtxc merge`: the parts of a sharded render (EXR part files) into the image one render
//! writes, or the parts of a sharded ray batch (answer folders) into one answer folder.

use rtx_scene::image::{PngOptions, ToneMap};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args)]
pub struct MergeArgs {
    /// Every part, in any order: part files of `rtxc render --shard`, or answer folders of
    /// `rtxc trace --shard --out`.
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// The merged image (.exr or .png), or for ray batches the answer folder.
    #[arg(short, long)]
    pub output: PathBuf,
    /// PNG only: exposure in stops.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub exposure: f32,
    /// PNG only: clamp, reinhard or aces.
    #[arg(long, default_value = "clamp", value_parser = |s: &str| ToneMap::from_name(s).ok_or_else(|| format!("expected clamp, reinhard or aces, found `{s}`")))]
    pub tonemap: ToneMap,
}

pub fn run(a: MergeArgs) -> ExitCode {
    let start = Instant::now();
    let result = if a.parts.iter().all(|p| p.is_dir()) {
        crate::ray_parts::merge(&a.parts, &a.output)
    } else if let Some(d) = a.parts.iter().find(|p| p.is_dir()) {
        Err(format!(
            "{}: a folder among image parts (answer folders and part files do not merge together)",
            d.display()
        ))
    } else {
        merge_images(&a)
    };
    match result {
        Ok(what) => {
            eprintln!(
                "wrote {} ({what}) from {} parts in {:.3} s",
                a.output.display(),
                a.parts.len(),
                start.elapsed().as_secs_f64()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn merge_images(a: &MergeArgs) -> Result<String, String> {
    let m = rtx_scene::part::merge(&a.parts)?;
    let png = PngOptions {
        exposure: a.exposure,
        tonemap: a.tonemap,
    };
    rtx_scene::image::write(&a.output, m.width, m.height, &m.rgba, png)?;
    Ok(format!(
        "{}x{}, {} spp, {} shards by {}",
        m.width,
        m.height,
        m.info.spp,
        m.info.shards,
        match m.info.split {
            rtx_scene::shard::Split::Tiles => "tiles",
            rtx_scene::shard::Split::Samples => "samples",
        }
    ))
}
