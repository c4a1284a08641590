//! Image output: linear f32 RGBA to OpenEXR (exr), or to 8-bit sRGB PNG (png) after exposure
//! and tone mapping. Files are written beside the target and renamed into place, so a
//! failed run never leaves a half-written image.

use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ToneMap {
    /// Clamp to [0, 1].
    Clamp,
    /// `x / (1 + x)`.
    Reinhard,
    /// The Narkowicz fit of the ACES filmic curve.
    Aces,
}

impl ToneMap {
    pub fn from_name(s: &str) -> Option<ToneMap> {
        match s {
            "clamp" => Some(ToneMap::Clamp),
            "reinhard" => Some(ToneMap::Reinhard),
            "aces" => Some(ToneMap::Aces),
            _ => None,
        }
    }
    fn apply(self, x: f32) -> f32 {
        let x = if x.is_nan() { 0.0 } else { x.max(0.0) };
        match self {
            ToneMap::Clamp => x.min(1.0),
            ToneMap::Reinhard => x / (1.0 + x),
            ToneMap::Aces => {
                ((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14)).clamp(0.0, 1.0)
            }
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct PngOptions {
    /// Exposure in stops: values are scaled by 2^exposure before tone mapping.
    pub exposure: f32,
    pub tonemap: ToneMap,
}

impl Default for PngOptions {
    fn default() -> PngOptions {
        PngOptions {
            exposure: 0.0,
            tonemap: ToneMap::Clamp,
        }
    }
}

fn srgb_encode(x: f32) -> u8 {
    let s = if x <= 0.0031308 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// The 8-bit sRGB pixels of linear RGBA (alpha is written linearly).
pub fn to_srgb8(rgba: &[f32], o: PngOptions) -> Vec<u8> {
    let scale = o.exposure.exp2();
    rgba.chunks_exact(4)
        .flat_map(|p| {
            let c = |x: f32| srgb_encode(o.tonemap.apply(x * scale));
            let a = if p[3].is_nan() {
                1.0
            } else {
                p[3].clamp(0.0, 1.0)
            };
            [c(p[0]), c(p[1]), c(p[2]), (a * 255.0 + 0.5) as u8]
        })
        .collect()
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "image".into());
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp.{ext}", std::process::id()))
}

/// Writes `width` x `height` linear RGBA pixels (row 0 at the top) to `path`, as EXR or PNG
/// by its extension.
pub fn write(
    path: &Path,
    width: u32,
    height: u32,
    rgba: &[f32],
    png: PngOptions,
) -> Result<(), String> {
    assert_eq!(rgba.len(), (width * height * 4) as usize);
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("exr") => write_then_rename(path, |tmp| write_exr(tmp, width, height, rgba)),
        Some("png") => write_then_rename(path, |tmp| {
            write_png(tmp, width, height, &to_srgb8(rgba, png))
        }),
        _ => Err(format!(
            "{}: expected an output file ending in .exr or .png",
            path.display()
        )),
    }
}

/// Writes `bytes` to `path` as [`write_then_rename`] does: the one way every output of the
/// tools is written (images, parts, IR, shaders, tables). The error names the path.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), String> {
    write_then_rename(path, |tmp| {
        std::fs::write(tmp, bytes).map_err(|e| e.to_string())
    })
}

/// Writes `path` through `write` on a temporary name beside it, renamed into place when
/// `write` succeeds: a killed or failed run leaves no partial file under `path`.
pub(crate) fn write_then_rename(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), String> {
    let tmp = temp_path(path);
    match write(&tmp).and_then(|_| std::fs::rename(&tmp, path).map_err(|e| e.to_string())) {
        Ok(()) => Ok(()),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(format!("{}: {e}", path.display()))
        }
    }
}

/// The encoding of every EXR written here (images and parts): RLE in 64x64 tiles (exr's
/// default encoding) written in increasing order. The default `LineOrder::Unspecified`
/// writes blocks as the parallel compressors finish them, so identical renders gave
/// different files. Identical input must give identical bytes.
pub(crate) fn exr_encoding() -> exr::prelude::Encoding {
    exr::prelude::Encoding {
        line_order: exr::prelude::LineOrder::Increasing,
        ..exr::prelude::Encoding::FAST_LOSSLESS
    }
}

/// Linear RGBA as four f32 channels.
fn write_exr(path: &Path, w: u32, h: u32, rgba: &[f32]) -> Result<(), String> {
    use exr::prelude::*;
    let encoding = exr_encoding();
    let channels = SpecificChannels::rgba(|Vec2(x, y)| {
        let i = (y * w as usize + x) * 4;
        (rgba[i], rgba[i + 1], rgba[i + 2], rgba[i + 3])
    });
    Image::from_encoded_channels((w as usize, h as usize), encoding, channels)
        .write()
        .to_file(path)
        .map_err(|e| e.to_string())
}

fn write_png(path: &Path, w: u32, h: u32, px: &[u8]) -> Result<(), String> {
    let f = std::fs::File::create(path).map_err(|e| e.to_string())?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(png::ColorType::Rgba);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    let mut wr = enc.write_header().map_err(|e| e.to_string())?;
    wr.write_image_data(px).map_err(|e| e.to_string())?;
    wr.finish().map_err(|e| e.to_string())
}

/// Reads an image written by [`write`] back as linear RGBA (for tests and comparisons).
pub fn read_exr(path: &Path) -> Result<(u32, u32, Vec<f32>), String> {
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![0f32; res.width() * res.height() * 4]),
        |(w, px), pos, (r, g, b, a): (f32, f32, f32, f32)| {
            let i = (pos.y() * *w + pos.x()) * 4;
            px[i..i + 4].copy_from_slice(&[r, g, b, a]);
        },
    )
    .map_err(|e| format!("{}: {e}", path.display()))?;
    let size = img.layer_data.size;
    let (_, px) = img.layer_data.channel_data.pixels;
    Ok((size.width() as u32, size.height() as u32, px))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_and_tone_maps() {
        assert_eq!(srgb_encode(0.0), 0);
        assert_eq!(srgb_encode(1.0), 255);
        assert_eq!(srgb_encode(0.5), 188);
        assert_eq!(ToneMap::Reinhard.apply(1.0), 0.5);
        assert_eq!(ToneMap::Clamp.apply(f32::NAN), 0.0);
        assert_eq!(ToneMap::Clamp.apply(7.0), 1.0);
        let px = to_srgb8(
            &[0.25, 0.25, 0.25, 1.0],
            PngOptions {
                exposure: 2.0,
                tonemap: ToneMap::Clamp,
            },
        );
        assert_eq!(px, [255, 255, 255, 255]);
    }
}
