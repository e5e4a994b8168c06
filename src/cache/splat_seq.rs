//! Compact frame sequences beside the PLY one: `spz/frame_0000.spz` (Niantic SPZ v3, about
//! 15 bytes a Gaussian) and `sog/frame_0000.sog` (PlayCanvas SOG), one file per frame through the
//! formats stage's writers, each written atomically. Blender 5.3 imports SPZ natively.

use std::path::{Path, PathBuf};

use super::ply_seq::PlySeqError;
use crate::formats::{self, WriteOptions};
use crate::gaussians::Cloud;
use crate::scene::OutputFormat;

/// The compact sequence formats, their folder and extension.
const SEQUENCES: [(OutputFormat, &str); 2] = [(OutputFormat::Spz, "spz"), (OutputFormat::Sog, "sog")];

/// Path of frame `frame` of the `ext` sequence under the bake's output folder.
pub fn frame_path(out: &Path, ext: &str, frame: u32) -> PathBuf {
    out.join(ext).join(format!("frame_{frame:04}.{ext}"))
}

/// The frame files `formats` asks for (none when it names no compact sequence).
pub fn frame_paths(out: &Path, formats: &[OutputFormat], frame: u32) -> Vec<PathBuf> {
    SEQUENCES.iter().filter(|(f, _)| formats.contains(f)).map(|(_, ext)| frame_path(out, ext, frame)).collect()
}

/// Writes frame `frame` of every compact sequence `formats` asks for; returns the seconds spent
/// per sequence (`cache.spz`, `cache.sog`) for the run report.
pub fn write_frame(
    out: &Path,
    formats: &[OutputFormat],
    frame: u32,
    cloud: &Cloud,
) -> Result<Vec<(String, f64)>, PlySeqError> {
    let mut times = Vec::new();
    for (_, ext) in SEQUENCES.iter().filter(|(f, _)| formats.contains(f)) {
        let t = std::time::Instant::now();
        let path = frame_path(out, ext, frame);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| PlySeqError::Io { path: dir.to_path_buf(), source })?;
        }
        formats::write_cloud_with(&path, cloud, &WriteOptions::default())?;
        times.push((format!("cache.{ext}"), t.elapsed().as_secs_f64()));
    }
    Ok(times)
}
