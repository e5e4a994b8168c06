//! Compact frame sequences beside the PLY one: `spz/frame_0000.spz` (Niantic SPZ v3, about
//! 15 bytes a Gaussian) and `sog/frame_0000.sog` (PlayCanvas SOG), one file per frame through the
//! formats stage's writers, each written atomically. Blender 5.3 imports SPZ natively.
//!
//! Axes: bake frames are in the scene's Z-up frame. SPZ defines its axes (RUB: y up), and its
//! readers (Blender 5.3, Niantic's viewer, splat-transform) show y as up, so SPZ frames map the
//! scene's up to SPZ's: the frame turns by R_x(+90°), (x, y, z) → (x, −z, y), into the PLY frame
//! that the SPZ writer then flips to RUB. Blender's SPZ importer undoes exactly that, so an SPZ
//! frame lands in Blender where the PLY frame does. SOG has no axes of its own (splat-transform
//! reads it in the PLY frame), so SOG frames keep the PLY frames' axes.

use std::path::{Path, PathBuf};

use super::frame_path;
use super::ply_seq::PlySeqError;
use crate::formats::{self, WriteOptions};
use crate::gaussians::Cloud;
use crate::scene::OutputFormat;

/// The compact sequence formats, their folder and extension.
const SEQUENCES: [(OutputFormat, &str); 2] = [(OutputFormat::Spz, "spz"), (OutputFormat::Sog, "sog")];

/// The frame files `formats` asks for (none when it names no compact sequence).
pub fn frame_paths(out: &Path, formats: &[OutputFormat], frame: u32) -> Vec<PathBuf> {
    SEQUENCES
        .iter()
        .filter(|(f, _)| formats.contains(f))
        .map(|(_, ext)| frame_path(&out.join(ext), frame, ext))
        .collect()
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
        let path = frame_path(&out.join(ext), frame, ext);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| PlySeqError::Io { path: dir.to_path_buf(), source })?;
        }
        if *ext == "spz" {
            formats::write_cloud_with(&path, &z_up_to_spz_frame(cloud), &WriteOptions::default())?;
        } else {
            // Gaussian i of every frame stays particle i: no Morton reordering.
            let sog = formats::sog::SogWriteOptions { morton_order: false, ..Default::default() };
            formats::write_cloud_with(&path, cloud, &WriteOptions { sog, ..Default::default() })?;
        }
        times.push((format!("cache.{ext}"), t.elapsed().as_secs_f64()));
    }
    Ok(times)
}

/// The scene's Z-up frame turned into the PLY frame SPZ's writer expects, with SPZ's y up
/// becoming the scene's z up: R_x(+90°) (see the module note).
fn z_up_to_spz_frame(cloud: &Cloud) -> Cloud {
    let half = std::f32::consts::FRAC_PI_4;
    let mut turned = cloud.clone();
    crate::gaussians::geometry::rotate_cloud(&mut turned, [half.cos(), half.sin(), 0.0, 0.0]);
    turned
}
