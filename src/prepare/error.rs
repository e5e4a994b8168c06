use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong while preparing one object; each names the file and the field.
#[derive(Debug, Error)]
pub enum AssetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a readable glTF/GLB: {message}")]
    Gltf { path: PathBuf, message: String },
    #[error("{path}: invalid glTF at `{field}`: {message}")]
    GltfField { path: PathBuf, field: String, message: String },
    #[error("{path}: requires glTF extension `{extension}`, which splatbake cannot read{hint}")]
    UnsupportedExtension { path: PathBuf, extension: String, hint: String },
    #[error("{path}: not a readable {format} mesh: {message}")]
    Mesh { path: PathBuf, format: &'static str, message: String },
    #[error("{path}: invalid mesh at `{field}`: {message}")]
    MeshField { path: PathBuf, field: String, message: String },
    #[error("{path}: {format} files are not read by splatbake; {hint}")]
    UnsupportedFormat { path: PathBuf, format: &'static str, hint: &'static str },
    #[error("{path}: image {image} ({what}): {message}")]
    Image { path: PathBuf, image: usize, what: String, message: String },
    #[error("{path}: has no triangles (meshes with only points or lines cannot be filled or sampled)")]
    NoTriangles { path: PathBuf },
    #[error("{what}: {message}")]
    Invalid { what: String, message: String },
    #[error("inpainter `{inpainter}`: {message}")]
    Inpaint { inpainter: String, message: String },
    #[error("segmentation: {message}")]
    Segment { message: String },
    /// A splat file that does not read; the format error names the file and field itself.
    #[error(transparent)]
    Format(#[from] crate::formats::FormatError),
}

impl AssetError {
    pub(crate) fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        AssetError::Invalid { what: what.into(), message: message.into() }
    }
}
