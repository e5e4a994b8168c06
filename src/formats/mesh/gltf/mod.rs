//! glTF 2.0 / GLB meshes. [`import`] walks the scene and its primitives, [`material`] reduces
//! materials to a base colour and decodes their textures, [`skin`] poses nodes (world
//! matrices, skinning, morph weights), [`animation`] samples an animation and poses the
//! importer's unposed vertices with it at any time; what they share (the importer's state, the UV
//! transform of a material, the node-depth limit) is in [`shared`], which imports none of them,
//! so no two of these files import each other. Geometry goes through [`accessor`],
//! `KHR_draco_mesh_compression` through [`draco`], `EXT_/KHR_meshopt_compression` through
//! [`meshopt`].

mod accessor;
mod animation;
mod draco;
mod import;
mod material;
mod meshopt;
mod shared;
mod skin;

pub use animation::{load_gltf_animated, MeshAnimation};
pub use import::{load_gltf, SUPPORTED_REQUIRED_EXTENSIONS};
pub use material::shininess_from_glossiness;
