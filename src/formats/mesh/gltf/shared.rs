//! What the glTF importer's parts share: the importer's state (filled by `import` and
//! `material`), a material's UV set and transform, the node-depth limit and the hint for an
//! unreadable extension. Imports none of `import`, `material` or `skin`.

use std::borrow::Cow;
use std::path::Path;

use super::accessor::{self, ViewBytes};
use crate::formats::mesh::types::Mesh;
use crate::formats::FormatError;

/// Depth limit of the node tree: a deeper (or cyclic) hierarchy is rejected, not recursed.
pub(super) const MAX_NODE_DEPTH: usize = 256;

/// What the error for an unreadable required extension adds: the re-encoding that fixes it.
pub(super) fn hint_for(extension: &str) -> String {
    match extension {
        "EXT_texture_avif" => "; re-encode the textures to PNG/JPEG/WebP (`gltf-transform png`)".into(),
        _ => String::new(),
    }
}

/// Which texture-coordinate set a material's colour texture reads, and its
/// `KHR_texture_transform` as a 2×3 affine map.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct MaterialUv {
    pub set: u32,
    pub transform: Option<[[f32; 3]; 2]>,
}

impl MaterialUv {
    pub fn apply(&self, uv: [f32; 2]) -> [f32; 2] {
        match &self.transform {
            Some(m) => [m[0][0] * uv[0] + m[0][1] * uv[1] + m[0][2], m[1][0] * uv[0] + m[1][1] * uv[1] + m[1][2]],
            None => uv,
        }
    }
}

pub(super) struct Importer<'a> {
    pub(super) path: &'a Path,
    pub(super) doc: &'a gltf::Document,
    pub(super) root: &'a gltf::json::Root,
    /// The file's buffers and decoded meshopt views (geometry is read through it).
    pub(super) loaded: &'a Loaded,
    pub(super) mesh: Mesh,
    /// glTF material index → our material index (the last entry is glTF's default material).
    pub(super) default_material: u32,
    /// Per glTF material: which UV set and transform its base-colour texture uses.
    pub(super) material_uv: Vec<MaterialUv>,
    /// glTF texture index → our texture index, decoded on first use.
    pub(super) texture_slots: Vec<Option<usize>>,
    /// Textures downsampled to the size limit (reported once).
    pub(super) downsampled: usize,
    /// When set, every primitive's unposed vertices, for posing at other times ([`Recipe`]).
    pub(super) recipes: Option<Vec<Recipe>>,
}

/// Skin influences of a primitive's vertices: `sets` groups of 4 per vertex (JOINTS_0/WEIGHTS_0,
/// then JOINTS_1/WEIGHTS_1 when present); vertex `v`'s group `s` is `joints[4 (v sets + s)..]`
/// and `weights[v sets + s]`.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Influences {
    pub joints: Vec<u32>,
    pub weights: Vec<[f32; 4]>,
    pub sets: usize,
}

/// One primitive's vertices before morphing and posing, and what poses them: the mesh node,
/// its skin, each morph target's displacements. `first` is its first vertex in the mesh.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Recipe {
    pub node: usize,
    pub skin: Option<usize>,
    pub first: usize,
    pub base: Vec<[f32; 3]>,
    /// Per morph target, its POSITION displacements (none when the target moves no position).
    pub targets: Vec<Option<Vec<[f32; 3]>>>,
    pub influences: Option<Influences>,
}

impl ViewBytes for Importer<'_> {
    fn view_bytes(&self, view: usize) -> Result<Cow<'_, [u8]>, String> {
        self.loaded.view_bytes(view)
    }
}

/// A glTF file read up to its data: the document, its buffers and its decoded meshopt views.
pub(super) struct Loaded {
    pub gltf: gltf::Gltf,
    pub buffers: Vec<gltf::buffer::Data>,
    /// Decoded meshopt views, by buffer-view index.
    pub decoded: Vec<Option<Vec<u8>>>,
}

impl ViewBytes for Loaded {
    fn view_bytes(&self, view: usize) -> Result<Cow<'_, [u8]>, String> {
        match self.decoded.get(view) {
            Some(Some(bytes)) => Ok(Cow::Borrowed(bytes)),
            _ => accessor::plain_view_bytes(self.gltf.document.as_json(), &self.buffers, view).map(Cow::Borrowed),
        }
    }
}

impl Importer<'_> {
    pub(super) fn field_error(&self, field: String, message: impl Into<String>) -> FormatError {
        FormatError::GltfField { path: self.path.to_path_buf(), field, message: message.into() }
    }
}
