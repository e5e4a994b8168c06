//! Mesh readers: glTF/GLB ([`gltf`]), OBJ (+MTL), STL, PLY with faces and USD (through
//! usd-core), each returning one world-space [`Mesh`] in glTF's frame (Y-up, metres). FBX is
//! refused with a conversion hint. [`crate::formats::open`] picks the reader; [`load_mesh`]
//! reads a file known to be a mesh. Surface sampling and winding numbers are `prepare`'s.

pub mod basisu;
pub mod gltf;
mod obj;
mod ply;
mod stl;
pub mod texture;
mod types;
pub mod usd;

use std::path::Path;

pub use self::gltf::{load_gltf, shininess_from_glossiness, SUPPORTED_REQUIRED_EXTENSIONS};
pub use texture::{Texture, Wrap, MAX_TEXTURE_SIZE};
pub(crate) use types::{cross, dot, norm, sub, triangle_area};
pub use types::{Mesh, MeshMaterial, VertexAttribute};

use super::FormatError;

/// The mesh readers, by the format they read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// glTF 2.0 / GLB without `KHR_gaussian_splatting`.
    Gltf,
    Obj,
    Stl,
    /// A PLY whose header declares faces.
    Ply,
    /// USD, USDA, USDC, USDZ (through usd-core; a stage may hold Gaussian splats instead).
    Usd,
    /// Refused with a conversion hint.
    Fbx,
}

impl MeshFormat {
    /// The mesh format a path's extension names (case-insensitive), if any.
    pub fn from_extension(path: &Path) -> Option<MeshFormat> {
        match lowercase_extension(path).as_str() {
            "glb" | "gltf" => Some(MeshFormat::Gltf),
            "obj" => Some(MeshFormat::Obj),
            "stl" => Some(MeshFormat::Stl),
            "ply" => Some(MeshFormat::Ply),
            "usd" | "usda" | "usdc" | "usdz" => Some(MeshFormat::Usd),
            "fbx" => Some(MeshFormat::Fbx),
            _ => None,
        }
    }
}

/// A path's extension in lower case (empty when it has none).
pub(crate) fn lowercase_extension(path: &Path) -> String {
    path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default()
}

/// Reads a mesh file by its extension: glTF/GLB (also the fallback for unknown extensions),
/// OBJ, STL, PLY with faces, USD; FBX is refused with a conversion hint.
pub fn load_mesh(path: &Path) -> Result<Mesh, FormatError> {
    let format = MeshFormat::from_extension(path).unwrap_or(MeshFormat::Gltf);
    load_mesh_as(path, format)
}

/// Reads `path` with the reader of `format` (a USD stage of Gaussian splats is an error here).
pub fn load_mesh_as(path: &Path, format: MeshFormat) -> Result<Mesh, FormatError> {
    match format {
        MeshFormat::Gltf => load_gltf(path),
        MeshFormat::Obj => obj::load_obj(path),
        MeshFormat::Stl => stl::load_stl(path),
        MeshFormat::Ply => ply::load_ply_mesh(path),
        MeshFormat::Usd => usd::load_usd(path),
        MeshFormat::Fbx => Err(FormatError::UnsupportedFormat {
            path: path.to_path_buf(),
            format: "FBX",
            hint: "convert it to glTF first (Blender: File > Import > FBX, then Export > glTF 2.0; or FBX2glTF)",
        }),
    }
}
