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
    pub(super) buffers: &'a [gltf::buffer::Data],
    /// Decoded meshopt views, by buffer-view index.
    pub(super) decoded: Vec<Option<Vec<u8>>>,
    pub(super) mesh: Mesh,
    /// glTF material index → our material index (the last entry is glTF's default material).
    pub(super) default_material: u32,
    /// Per glTF material: which UV set and transform its base-colour texture uses.
    pub(super) material_uv: Vec<MaterialUv>,
    /// glTF texture index → our texture index, decoded on first use.
    pub(super) texture_slots: Vec<Option<usize>>,
    /// Textures downsampled to the size limit (reported once).
    pub(super) downsampled: usize,
}

impl ViewBytes for Importer<'_> {
    fn view_bytes(&self, view: usize) -> Result<Cow<'_, [u8]>, String> {
        match self.decoded.get(view) {
            Some(Some(bytes)) => Ok(Cow::Borrowed(bytes)),
            _ => accessor::plain_view_bytes(self.root, self.buffers, view).map(Cow::Borrowed),
        }
    }
}

impl Importer<'_> {
    pub(super) fn field_error(&self, field: String, message: impl Into<String>) -> FormatError {
        FormatError::GltfField { path: self.path.to_path_buf(), field, message: message.into() }
    }
}
