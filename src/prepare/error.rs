use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong while preparing one object; each names the file and the field.
/// Reading errors (splats, meshes, point clouds, side files) are [`crate::formats::FormatError`]s.
#[derive(Debug, Error)]
pub enum AssetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{what}: {message}")]
    Invalid { what: String, message: String },
    #[error("inpainter `{inpainter}`: {message}")]
    Inpaint { inpainter: String, message: String },
    #[error("segmentation: {message}")]
    Segment { message: String },
    /// An input or side file that does not read; the format error names the file and field itself.
    #[error(transparent)]
    Format(#[from] crate::formats::FormatError),
}

impl AssetError {
    pub(crate) fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        AssetError::Invalid { what: what.into(), message: message.into() }
    }
}
