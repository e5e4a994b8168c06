//! Image and relit-cache output. The frames the rasteriser composites are display-referred
//! (premultiplied sRGB, the 3DGS convention; see docs/render.md "Colour"); each output encodes
//! once from there: PNG is 8-bit sRGB RGBA with straight alpha (transparent where nothing is
//! drawn, or composited over a background), EXR is scene-linear Rec.709, premultiplied, with the
//! `chromaticities` attribute. Relit clouds carry display-referred colours in SH DC, as captures
//! do. Every file is written to a temporary and renamed into place.

use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

use crate::gaussians::{color, sh, Cloud};
use crate::util::atomic::write_atomically;

use super::raster::Image;
use super::RenderError;

/// Linear → sRGB transfer function (IEC 61966-2-1), clamped to [0, 1] (NaN → 0).
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 };
    color::linear_to_srgb(x)
}

/// `dir/frame_0007.png` style names, the layout DCC tools read as a sequence.
pub fn frame_path(dir: &Path, frame: u32, extension: &str) -> PathBuf {
    dir.join(format!("frame_{frame:04}.{extension}"))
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

/// Writes a display-referred frame as an sRGB PNG: RGBA with straight alpha, or opaque over
/// `background` (linear RGB) when one is given.
pub fn write_png_over(path: &Path, image: &Image, background: Option<[f32; 3]>) -> Result<(), RenderError> {
    let buffer = image::RgbaImage::from_raw(image.width, image.height, to_srgba8(image, background))
        .ok_or_else(|| RenderError::Encode { path: path.to_path_buf(), message: "image size mismatch".into() })?;
    write_atomically(path, |w| {
        encode(path, w, |w| buffer.write_to(w, image::ImageFormat::Png).map_err(|e| e.to_string()))
    })
    .map_err(|e| with_path(e, path))
}

/// [`write_png_over`] with a transparent background.
pub fn write_png(path: &Path, image: &Image) -> Result<(), RenderError> {
    write_png_over(path, image, None)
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

/// Writes a display-referred frame as a scene-linear EXR: premultiplied `R,G,B,A` (f32) plus
/// `extra` channels, with Rec.709 `chromaticities` and `attributes` (string header attributes,
/// e.g. Cryptomatte metadata). Blocks are written in increasing order: exr's default
/// (`LineOrder::Unspecified`) writes them as its threads finish, so the same image could give
/// different bytes, and `bake --resume` promises bit-identical files.
pub fn write_exr_with(
    path: &Path,
    image: &Image,
    extra: &ExrChannels,
    attributes: &[(String, String)],
) -> Result<(), RenderError> {
    use exr::prelude::{
        AnyChannel, AnyChannels, AttributeValue, Encoding, FlatSamples, Image as ExrImage, Layer, LayerAttributes,
        LineOrder, SmallVec, Text, WritableImage,
    };
    let (w, h) = (image.width as usize, image.height as usize);
    let linear = to_scene_linear(image);
    let mut list: Vec<AnyChannel<FlatSamples>> = ["R", "G", "B", "A"]
        .iter()
        .enumerate()
        .map(|(ch, name)| AnyChannel::new(*name, FlatSamples::F32(linear.pixels.iter().map(|p| p[ch]).collect())))
        .collect();
    for (name, values) in extra {
        if values.len() != w * h {
            return Err(RenderError::Encode {
                path: path.to_path_buf(),
                message: format!("channel {name} has {} values for {w}x{h} pixels", values.len()),
            });
        }
        list.push(AnyChannel::new(name.as_str(), FlatSamples::F32(values.clone())));
    }
    let encoding = Encoding { line_order: LineOrder::Increasing, ..Encoding::FAST_LOSSLESS };
    let mut layer_attributes = LayerAttributes::default();
    for (key, value) in attributes {
        layer_attributes.other.insert(Text::from(key.as_str()), AttributeValue::Text(Text::from(value.as_str())));
    }
    let layer = Layer::new((w, h), layer_attributes, encoding, AnyChannels::sort(SmallVec::from_vec(list)));
    let mut exr_image = ExrImage::from_layer(layer);
    exr_image.attributes.chromaticities = Some(rec709_chromaticities());
    let mut bytes = std::io::Cursor::new(Vec::new());
    encode(path, &mut bytes, |w| exr_image.write().to_buffered(w).map_err(|e| e.to_string()))?;
    let mut bytes = bytes.into_inner();
    sort_header_attributes(&mut bytes)
        .map_err(|message| RenderError::Encode { path: path.to_path_buf(), message: message.into() })?;
    crate::util::atomic::write_bytes_atomically(path, &bytes)
        .map_err(|source| RenderError::Io { path: path.to_path_buf(), source })
}

/// Sorts the attributes of a single-part EXR header by name, in place. The exr crate keeps
/// custom attributes (the Cryptomatte metadata) in a `HashMap` and writes them in its random
/// iteration order, so the same frame would give different bytes from run to run, and
/// `bake --resume` promises bit-identical files. The header's length is unchanged, so the
/// chunk offsets after it stay valid.
fn sort_header_attributes(bytes: &mut [u8]) -> Result<(), &'static str> {
    let bad = "malformed EXR header";
    let mut at = 8; // magic number and version
    let mut records: Vec<(Vec<u8>, std::ops::Range<usize>)> = Vec::new();
    loop {
        let name_end = at + bytes.get(at..).ok_or(bad)?.iter().position(|&b| b == 0).ok_or(bad)?;
        if name_end == at {
            break; // the header's terminating null byte
        }
        let type_end = name_end + 1 + bytes.get(name_end + 1..).ok_or(bad)?.iter().position(|&b| b == 0).ok_or(bad)?;
        let size = bytes.get(type_end + 1..type_end + 5).ok_or(bad)?;
        let size = i32::from_le_bytes([size[0], size[1], size[2], size[3]]);
        let end = type_end + 5 + usize::try_from(size).map_err(|_| bad)?;
        if end > bytes.len() {
            return Err(bad);
        }
        records.push((bytes[at..name_end].to_vec(), at..end));
        at = end;
    }
    let start = records.first().map_or(8, |r| r.1.start);
    records.sort_by(|a, b| a.0.cmp(&b.0));
    let sorted: Vec<u8> = records.iter().flat_map(|(_, r)| bytes[r.clone()].to_vec()).collect();
    bytes[start..start + sorted.len()].copy_from_slice(&sorted);
    Ok(())
}

/// [`write_exr_with`] with `R,G,B,A` only.
pub fn write_exr(path: &Path, image: &Image) -> Result<(), RenderError> {
    write_exr_with(path, image, &Vec::new(), &[])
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_bytes_do_not_depend_on_attribute_order() {
        let image = Image { width: 3, height: 2, pixels: vec![[0.2, 0.1, 0.0, 0.5]; 6] };
        let attributes: Vec<(String, String)> = (0..12).map(|k| (format!("key/{k}"), format!("value {k}"))).collect();
        let dir = tempfile::tempdir().unwrap();
        let mut files = Vec::new();
        for (n, order) in [attributes.clone(), attributes.iter().rev().cloned().collect()].iter().enumerate() {
            let path = dir.path().join(format!("{n}.exr"));
            write_exr_with(&path, &image, &vec![("Z".into(), vec![1.0; 6])], order).unwrap();
            files.push(std::fs::read(&path).unwrap());
        }
        assert_eq!(files[0], files[1]);
        // Still a valid EXR with every attribute.
        let read = exr::prelude::read_all_flat_layers_from_file(dir.path().join("0.exr")).unwrap();
        assert_eq!(read.layer_data[0].attributes.other.len(), 12);
    }
}
