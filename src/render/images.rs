//! Image and relit-cache output: PNG (8-bit sRGB, opaque over the render background), EXR
//! (linear f32 RGBA), and clouds whose SH DC carries per-frame relit colours for tools that cannot
//! shade. Every file is written to a temporary and renamed into place.

use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

use crate::gaussians::{sh, Cloud};
use crate::util::atomic::write_atomically;

use super::raster::Image;
use super::RenderError;

/// Linear → sRGB transfer function (IEC 61966-2-1).
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 };
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// `dir/frame_0007.png` style names, the layout DCC tools read as a sequence.
pub fn frame_path(dir: &Path, frame: u32, extension: &str) -> PathBuf {
    dir.join(format!("frame_{frame:04}.{extension}"))
}

/// 8-bit sRGB bytes of an image (RGB, background composited).
pub fn to_srgb8(image: &Image) -> Vec<u8> {
    let mut out = Vec::with_capacity(image.pixels.len() * 3);
    for p in &image.pixels {
        for &c in &p[..3] {
            out.push((linear_to_srgb(c) * 255.0 + 0.5) as u8);
        }
    }
    out
}

pub fn write_png(path: &Path, image: &Image) -> Result<(), RenderError> {
    let buffer = image::RgbImage::from_raw(image.width, image.height, to_srgb8(image))
        .ok_or_else(|| RenderError::Encode { path: path.to_path_buf(), message: "image size mismatch".into() })?;
    write_atomically(path, |w| {
        encode(path, w, |w| buffer.write_to(w, image::ImageFormat::Png).map_err(|e| e.to_string()))
    })
    .map_err(|e| with_path(e, path))
}

/// Linear RGBA f32 EXR (alpha = coverage). Blocks are written in increasing order: exr's
/// default (`LineOrder::Unspecified`) writes them as its threads finish, so the same image could
/// give different bytes, and `bake --resume` promises bit-identical files.
pub fn write_exr(path: &Path, image: &Image) -> Result<(), RenderError> {
    use exr::prelude::{Encoding, Image as ExrImage, LineOrder, SpecificChannels, Vec2, WritableImage};
    let w = image.width as usize;
    let channels = SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| {
        let p = image.pixels[y * w + x];
        (p[0], p[1], p[2], p[3])
    });
    let encoding = Encoding { line_order: LineOrder::Increasing, ..Encoding::FAST_LOSSLESS };
    let exr_image = ExrImage::from_encoded_channels((w, image.height as usize), encoding, channels);
    write_atomically(path, |w| encode(path, w, |w| exr_image.write().to_buffered(w).map_err(|e| e.to_string())))
        .map_err(|e| with_path(e, path))
}

/// I/O errors from the atomic writer carry no path; name the file here.
fn with_path(e: RenderError, path: &Path) -> RenderError {
    match e {
        RenderError::Io { source, .. } => RenderError::Io { path: path.to_path_buf(), source },
        other => other,
    }
}

fn encode<W: Write + Seek>(
    path: &Path,
    w: &mut W,
    f: impl FnOnce(&mut W) -> Result<(), String>,
) -> Result<(), RenderError> {
    f(w).map_err(|message| RenderError::Encode { path: path.to_path_buf(), message })
}

impl From<std::io::Error> for RenderError {
    fn from(source: std::io::Error) -> Self {
        RenderError::Io { path: PathBuf::new(), source }
    }
}

/// A copy of `cloud` whose SH DC reproduces `colors` (linear RGB) and whose higher SH bands are
/// zeroed (degree 0), so any splat viewer shows the relit frame.
pub fn relit_cloud(cloud: &Cloud, colors: &[[f32; 3]]) -> Result<Cloud, RenderError> {
    if colors.len() != cloud.len() {
        return Err(RenderError::Relight(format!("{} colours for {} Gaussians", colors.len(), cloud.len())));
    }
    let mut out = cloud.clone();
    out.sh_degree = 0;
    out.sh_rest.clear();
    out.sh_dc = colors.iter().map(|c| c.map(|x| (x - 0.5) / sh::C0)).collect();
    Ok(out)
}
