//! Files that steer a run rather than hold the object: exemplar texture images, an external
//! inpainter's output images, segmentation rule files and batch manifests. Reading them is done
//! here, like every other file; parsing their contents stays with the stage that owns them.

use std::path::Path;

use super::FormatError;

/// An 8-bit RGB image as read, each channel scaled to [0, 1] (no colour-space change), row-major
/// from the top-left.
#[derive(Debug, Clone, PartialEq)]
pub struct Picture {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<[f32; 3]>,
}

/// Reads a PNG, JPEG or WebP image as RGB (alpha dropped, grey expanded).
pub fn read_picture(path: &Path) -> Result<Picture, FormatError> {
    let img = image::open(path).map_err(|source| FormatError::Picture { path: path.to_path_buf(), source })?.to_rgb8();
    let rgb = img.pixels().map(|p| p.0.map(|v| v as f32 / 255.0)).collect();
    Ok(Picture { width: img.width(), height: img.height(), rgb })
}

/// Reads a UTF-8 text file whole (segmentation rules, JSONL batch manifests).
pub fn read_text(path: &Path) -> Result<String, FormatError> {
    std::fs::read_to_string(path).map_err(|source| FormatError::io(path, source))
}

/// The whole lines of a log that a killed run may have left with a partial last line (a batch
/// manifest): the file is cut back to its last newline, so lines appended next start on a line of
/// their own, and the whole lines are returned. A missing file has none.
pub fn read_whole_lines(path: &Path) -> std::io::Result<String> {
    let text = match std::fs::read(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(String::new()),
        Err(e) => return Err(e),
    };
    let whole = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    if whole < text.len() {
        std::fs::OpenOptions::new().write(true).open(path)?.set_len(whole as u64)?;
    }
    Ok(String::from_utf8_lossy(&text[..whole]).into_owned())
}
