//! The PLY sequence: one INRIA-layout 3DGS PLY per frame (`ply/frame_0000.ply`, ...), every
//! attribute plus `material_id` (always written, so every frame has the same columns), through
//! the formats stage's writer — the layout splat tools and Blender's PLY importer read.

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::formats::ply::{write_ply, PlyWriteOptions};
use crate::formats::FormatError;
use crate::gaussians::Cloud;
use crate::util::atomic::write_atomically;

use super::frame_path;

#[derive(Debug, Error)]
pub enum PlySeqError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Format(#[from] FormatError),
}

impl From<std::io::Error> for PlySeqError {
    fn from(source: std::io::Error) -> Self {
        PlySeqError::Io { path: PathBuf::new(), source }
    }
}

/// Writes one frame of the sequence atomically; returns its path.
pub fn write_frame(dir: &Path, frame: u32, cloud: &Cloud) -> Result<PathBuf, PlySeqError> {
    let path = frame_path(dir, frame, "ply");
    std::fs::create_dir_all(dir).map_err(|source| PlySeqError::Io { path: dir.to_path_buf(), source })?;
    let opts =
        PlyWriteOptions { material_id: true, comments: vec![format!("splatbake frame {frame}")], ..Default::default() };
    write_atomically(&path, |w| write_ply(w, cloud, &opts).map_err(PlySeqError::from)).map_err(|e| match e {
        PlySeqError::Io { source, .. } => PlySeqError::Io { path: path.clone(), source },
        // The PLY writer's own errors (a full disk mid-write) name the stream: name the file.
        PlySeqError::Format(e) => PlySeqError::Format(e.at_path(&path)),
    })?;
    Ok(path)
}
