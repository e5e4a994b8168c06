//! Image files: the PNG and EXR frames and the per-frame camera records the renderer computes
//! (`crate::render` returns images and never touches the disk). Every file is written to a
//! temporary and renamed into place, so a crash never leaves half a frame.

use std::io::{Seek, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::render::aov::Passes;
use crate::render::images::{self, ExrChannels};
use crate::render::Image;
use crate::util::atomic::write_atomically;

use super::frame_path;

#[derive(Debug, Error)]
pub enum ImageWriteError {
    #[error("writing {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("encoding {path}: {message}")]
    Encode { path: PathBuf, message: String },
}

impl From<std::io::Error> for ImageWriteError {
    fn from(source: std::io::Error) -> Self {
        ImageWriteError::Io { path: PathBuf::new(), source }
    }
}

/// Writes a bake frame's images into `dir`: `frame_NNNN.png` (the beauty,
/// RGBA, straight alpha) when `png`, `frame_NNNN.exr` (the beauty and every pass's channels and
/// attributes) when `exr`.
pub fn write_frame_images(
    dir: &Path,
    frame: u32,
    passes: &Passes,
    png: bool,
    exr: bool,
) -> Result<(), ImageWriteError> {
    if png {
        write_png(&frame_path(dir, frame, "png"), &passes.image)?;
    }
    if exr {
        write_exr_with(&frame_path(dir, frame, "exr"), &passes.image, &passes.channels, &passes.attributes)?;
    }
    Ok(())
}

/// Writes a frame's camera record (`crate::render::Camera::export`) to
/// `out/camera/frame_NNNN.json`.
pub fn write_camera(out: &Path, frame: u32, record: &serde_json::Value) -> Result<(), ImageWriteError> {
    let dir = out.join("camera");
    std::fs::create_dir_all(&dir).map_err(|source| ImageWriteError::Io { path: dir.clone(), source })?;
    let path = frame_path(&dir, frame, "json");
    let text = serde_json::to_string_pretty(record).unwrap_or_default();
    crate::util::atomic::write_bytes_atomically(&path, text.as_bytes())
        .map_err(|source| ImageWriteError::Io { path: path.clone(), source })
}

/// Writes a display-referred frame as an sRGB PNG: RGBA with straight alpha, or opaque over
/// `background` (linear RGB) when one is given.
pub fn write_png_over(path: &Path, image: &Image, background: Option<[f32; 3]>) -> Result<(), ImageWriteError> {
    let buffer = image::RgbaImage::from_raw(image.width, image.height, images::to_srgba8(image, background))
        .ok_or_else(|| ImageWriteError::Encode { path: path.to_path_buf(), message: "image size mismatch".into() })?;
    write_atomically(path, |w| {
        encode(path, w, |w| buffer.write_to(w, image::ImageFormat::Png).map_err(|e| e.to_string()))
    })
    .map_err(|e| with_path(e, path))
}

/// [`write_png_over`] with a transparent background.
pub fn write_png(path: &Path, image: &Image) -> Result<(), ImageWriteError> {
    write_png_over(path, image, None)
}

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
) -> Result<(), ImageWriteError> {
    use exr::prelude::{
        AnyChannel, AnyChannels, AttributeValue, Encoding, FlatSamples, Image as ExrImage, Layer, LayerAttributes,
        LineOrder, SmallVec, Text, WritableImage,
    };
    let (w, h) = (image.width as usize, image.height as usize);
    let linear = images::to_scene_linear(image);
    let mut list: Vec<AnyChannel<FlatSamples>> = ["R", "G", "B", "A"]
        .iter()
        .enumerate()
        .map(|(ch, name)| AnyChannel::new(*name, FlatSamples::F32(linear.pixels.iter().map(|p| p[ch]).collect())))
        .collect();
    for (name, values) in extra {
        if values.len() != w * h {
            return Err(ImageWriteError::Encode {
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
    exr_image.attributes.chromaticities = Some(images::rec709_chromaticities());
    let mut bytes = std::io::Cursor::new(Vec::new());
    encode(path, &mut bytes, |w| exr_image.write().to_buffered(w).map_err(|e| e.to_string()))?;
    let mut bytes = bytes.into_inner();
    sort_header_attributes(&mut bytes)
        .map_err(|message| ImageWriteError::Encode { path: path.to_path_buf(), message: message.into() })?;
    crate::util::atomic::write_bytes_atomically(path, &bytes)
        .map_err(|source| ImageWriteError::Io { path: path.to_path_buf(), source })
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
pub fn write_exr(path: &Path, image: &Image) -> Result<(), ImageWriteError> {
    write_exr_with(path, image, &Vec::new(), &[])
}

/// I/O errors from the atomic writer carry no path; name the file here.
fn with_path(e: ImageWriteError, path: &Path) -> ImageWriteError {
    match e {
        ImageWriteError::Io { source, .. } => ImageWriteError::Io { path: path.to_path_buf(), source },
        other => other,
    }
}

fn encode<W: Write + Seek>(
    path: &Path,
    w: &mut W,
    f: impl FnOnce(&mut W) -> Result<(), String>,
) -> Result<(), ImageWriteError> {
    f(w).map_err(|message| ImageWriteError::Encode { path: path.to_path_buf(), message })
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
