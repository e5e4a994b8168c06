//! Per-frame splat caches. Each is fed the rest [`Cloud`] deformed by a frame's
//! [`crate::sim::frames::FrameState`] ([`deform`]); static data is written once where the format
//! allows it, per frame only what changes. Every file goes through `util::atomic`.

pub mod deform;
pub mod images;
pub mod mcap;
pub mod ply_seq;
pub mod protobuf;
pub mod splat4d;
pub mod splat_seq;
pub mod usd;
pub mod vdb;
pub mod viewer;

pub use crate::gaussians::ObjectSpan;

use std::path::{Path, PathBuf};

/// `dir/frame_0007.ext`: every per-frame file of every sequence is named so, the layout DCC
/// tools read as a sequence.
pub fn frame_path(dir: &Path, frame: u32, extension: &str) -> PathBuf {
    dir.join(format!("frame_{frame:04}.{extension}"))
}
