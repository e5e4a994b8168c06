//! What the image files are made of, computed here and written by `crate::cache::images`. The
//! frames the rasteriser composites are display-referred (premultiplied sRGB, the 3DGS
//! convention; see docs/render.md "Colour"); each output encodes once from there: PNG is 8-bit
//! sRGB RGBA with straight alpha ([`to_srgba8`]), EXR is scene-linear Rec.709, premultiplied
//! ([`to_scene_linear`]). Relit clouds carry display-referred colours in SH DC, as captures do.

use crate::gaussians::{color, sh, Cloud};

use super::raster::Image;
use super::RenderError;

/// Linear → sRGB transfer function (IEC 61966-2-1), clamped to [0, 1] (NaN → 0).
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 };
    color::linear_to_srgb(x)
}

fn byte(v: f32) -> u8 {
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    (v * 255.0 + 0.5) as u8
}

/// 8-bit RGBA of a display-referred premultiplied image: straight alpha, or (with
/// `background`, a linear colour) composited over it and opaque.
pub fn to_srgba8(image: &Image, background: Option<[f32; 3]>) -> Vec<u8> {
    let bg = background.map(|b| b.map(linear_to_srgb));
    let mut out = Vec::with_capacity(image.pixels.len() * 4);
    for p in &image.pixels {
        let a = p[3].clamp(0.0, 1.0);
        match bg {
            Some(bg) => {
                for ch in 0..3 {
                    out.push(byte(p[ch] + (1.0 - a) * bg[ch]));
                }
                out.push(255);
            }
            None => {
                for ch in 0..3 {
                    out.push(if a > 0.0 { byte(p[ch] / a) } else { 0 });
                }
                out.push(byte(a));
            }
        }
    }
    out
}

/// The scene-linear, premultiplied version of a display-referred premultiplied image: each pixel
/// is un-premultiplied, decoded from sRGB and premultiplied again (values above 1 are kept).
pub fn to_scene_linear(image: &Image) -> Image {
    let pixels = image
        .pixels
        .iter()
        .map(|p| {
            let a = p[3];
            if !(a > 0.0) {
                return [0.0; 4];
            }
            let lin = [0, 1, 2].map(|ch| color::srgb_to_linear((p[ch] / a).max(0.0)) * a);
            [lin[0], lin[1], lin[2], a]
        })
        .collect();
    Image { width: image.width, height: image.height, pixels }
}

/// Rec.709 primaries and the D65 white point (ITU-R BT.709), the EXR `chromaticities` of
/// scene-linear sRGB.
pub fn rec709_chromaticities() -> exr::meta::attribute::Chromaticities {
    use exr::prelude::Vec2;
    exr::meta::attribute::Chromaticities {
        red: Vec2(0.64, 0.33),
        green: Vec2(0.30, 0.60),
        blue: Vec2(0.15, 0.06),
        white: Vec2(0.3127, 0.3290),
    }
}

/// Extra named float channels of a frame's EXR (AOVs), one value per pixel.
pub type ExrChannels = Vec<(String, Vec<f32>)>;

/// A copy of `cloud` whose SH DC reproduces `colors` (display-referred sRGB, what
/// [`super::frame::Relit::colors`] holds: the captures' convention) and whose higher SH bands are
/// zeroed (degree 0), so any splat viewer shows the relit frame as splatbake draws it.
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
