//! glTF 2.0 / GLB import: the default scene's node tree with world transforms, every triangle
//! primitive (lists, strips, fans), base colour factor × texture (PNG, JPEG, WebP through
//! `EXT_texture_webp`), `KHR_texture_transform`, texture-coordinate sets, `COLOR_0`, and skinned
//! meshes in their bind pose; `KHR_draco_mesh_compression` primitives through [`super::draco`].

use std::path::Path;

use gltf::json::validation::Validate;
use gltf::mesh::Mode;
use nalgebra::{Matrix4, Vector4};

use super::draco;
use super::texture::{Texture, Wrap};
use super::{Mesh, MeshMaterial};
use crate::prepare::AssetError;

/// Required extensions we read, or may ignore because they only change shading we do not
/// model (a Gaussian's colour is the base colour).
pub const SUPPORTED_REQUIRED_EXTENSIONS: &[&str] = &[
    "KHR_texture_transform",
    "EXT_texture_webp",
    "KHR_draco_mesh_compression",
    "KHR_materials_emissive_strength",
    "KHR_materials_unlit",
    "KHR_materials_clearcoat",
    "KHR_materials_ior",
    "KHR_materials_specular",
    "KHR_materials_transmission",
    "KHR_materials_volume",
    "KHR_materials_sheen",
    "KHR_materials_iridescence",
    "KHR_materials_anisotropy",
    "KHR_lights_punctual",
];

/// Depth limit of the node tree: a deeper (or cyclic) hierarchy is rejected, not recursed.
const MAX_NODE_DEPTH: usize = 256;

fn hint_for(extension: &str) -> String {
    match extension {
        "EXT_meshopt_compression" => "; decompress it first (e.g. with `gltf-transform copy`)".into(),
        "KHR_mesh_quantization" => "; dequantize it first (`gltf-transform dequantize`)".into(),
        _ => String::new(),
    }
}

struct Importer<'a> {
    path: &'a Path,
    doc: &'a gltf::Document,
    buffers: &'a [gltf::buffer::Data],
    mesh: Mesh,
    /// glTF material index → our material index (the last entry is glTF's default material).
    default_material: u32,
    /// glTF texture index → our texture index, decoded on first use.
    texture_slots: Vec<Option<usize>>,
}

/// Reads a `.gltf` (with external or embedded buffers) or `.glb` into a world-space [`Mesh`].
pub fn load_gltf(path: &Path) -> Result<Mesh, AssetError> {
    let bytes = std::fs::read(path).map_err(|source| AssetError::Io { path: path.to_path_buf(), source })?;
    let gltf = gltf::Gltf::from_slice_without_validation(&bytes)
        .map_err(|e| AssetError::Gltf { path: path.to_path_buf(), message: e.to_string() })?;
    check_required_extensions(path, &gltf)?;
    validate(path, &gltf.document)?;
    let base = path.parent();
    let buffers = gltf::import_buffers(&gltf.document, base, gltf.blob.clone())
        .map_err(|e| AssetError::Gltf { path: path.to_path_buf(), message: format!("buffers: {e}") })?;
    let mut importer = Importer {
        path,
        doc: &gltf.document,
        buffers: &buffers,
        mesh: Mesh::default(),
        default_material: 0,
        texture_slots: vec![None; gltf.document.textures().len()],
    };
    importer.materials()?;
    importer.scene()?;
    if importer.mesh.triangles.is_empty() {
        return Err(AssetError::NoTriangles { path: path.to_path_buf() });
    }
    Ok(importer.mesh)
}

fn check_required_extensions(path: &Path, gltf: &gltf::Gltf) -> Result<(), AssetError> {
    for ext in gltf.extensions_required() {
        if !SUPPORTED_REQUIRED_EXTENSIONS.contains(&ext) {
            return Err(AssetError::UnsupportedExtension {
                path: path.to_path_buf(),
                extension: ext.to_string(),
                hint: hint_for(ext),
            });
        }
    }
    Ok(())
}

/// The gltf crate's index validation (so no lookup can panic), minus its own list of required
/// extensions, which [`check_required_extensions`] replaces, and minus "missing data" on the
/// accessors of Draco primitives (they describe the decoded data and have no buffer view).
fn validate(path: &Path, doc: &gltf::Document) -> Result<(), AssetError> {
    let root = doc.as_json();
    let draco_views: std::collections::HashSet<String> = doc
        .meshes()
        .flat_map(|m| m.primitives())
        .filter(|p| p.extension_value("KHR_draco_mesh_compression").is_some())
        .flat_map(|p| p.attributes().map(|(_, a)| a.index()).chain(p.indices().map(|a| a.index())).collect::<Vec<_>>())
        .map(|a| format!("accessors[{a}].bufferView"))
        .collect();
    let mut first: Option<(String, String)> = None;
    root.validate(root, gltf::json::Path::new, &mut |field, error| {
        let field = field().to_string();
        if first.is_none() && !field.starts_with("extensionsRequired") && !draco_views.contains(&field) {
            first = Some((field, error.to_string()));
        }
    });
    match first {
        Some((field, message)) => Err(AssetError::GltfField { path: path.to_path_buf(), field, message }),
        None => Ok(()),
    }
}

/// 2×3 affine UV transform of `KHR_texture_transform` (offset · rotation · scale).
fn uv_transform(t: &gltf::texture::TextureTransform) -> [[f32; 3]; 2] {
    let [ox, oy] = t.offset();
    let [sx, sy] = t.scale();
    let (s, c) = t.rotation().sin_cos();
    [[c * sx, s * sy, ox], [-s * sx, c * sy, oy]]
}

impl Importer<'_> {
    fn field_error(&self, field: String, message: impl Into<String>) -> AssetError {
        AssetError::GltfField { path: self.path.to_path_buf(), field, message: message.into() }
    }

    fn materials(&mut self) -> Result<(), AssetError> {
        for m in self.doc.materials() {
            let name = m.name().map(str::to_string).unwrap_or_else(|| format!("material{}", m.index().unwrap_or(0)));
            let pbr = m.pbr_metallic_roughness();
            let texture = match pbr.base_color_texture() {
                Some(info) => Some(self.texture(info.texture())?),
                None => None,
            };
            self.mesh.materials.push(MeshMaterial {
                name,
                base_color: pbr.base_color_factor(),
                base_color_texture: texture,
            });
        }
        self.default_material = self.mesh.materials.len() as u32;
        self.mesh.materials.push(MeshMaterial {
            name: "default".into(),
            base_color: [1.0; 4],
            base_color_texture: None,
        });
        Ok(())
    }

    /// The image a texture shows: the `EXT_texture_webp` source when present (raw extension
    /// JSON: gltf 1.4 has no typed support), else the core `source`.
    fn texture(&mut self, texture: gltf::Texture) -> Result<usize, AssetError> {
        let index = texture.index();
        if let Some(Some(slot)) = self.texture_slots.get(index) {
            return Ok(*slot);
        }
        let webp = texture
            .extension_value("EXT_texture_webp")
            .and_then(|v| v.get("source"))
            .and_then(|v| v.as_u64())
            .map(|v| v as usize);
        let image_index = match (webp, texture.source()) {
            (Some(i), _) => i,
            (None, Some(img)) => img.index(),
            (None, None) => return Err(self.field_error(format!("textures[{index}].source"), "missing image source")),
        };
        let image = self.doc.images().nth(image_index).ok_or_else(|| {
            self.field_error(format!("textures[{index}]"), format!("image {image_index} does not exist"))
        })?;
        let bytes = self.image_bytes(&image)?;
        let decoded = image::load_from_memory(&bytes).map_err(|e| AssetError::Image {
            path: self.path.to_path_buf(),
            image: image_index,
            what: image.name().unwrap_or("unnamed").to_string(),
            message: e.to_string(),
        })?;
        let rgba = decoded.to_rgba8();
        let sampler = texture.sampler();
        let wrap = [Wrap::from(sampler.wrap_s()), Wrap::from(sampler.wrap_t())];
        let tex = Texture::from_srgba8(rgba.width(), rgba.height(), rgba.as_raw(), wrap);
        let slot = self.mesh.textures.len();
        self.mesh.textures.push(tex);
        if let Some(s) = self.texture_slots.get_mut(index) {
            *s = Some(slot);
        }
        Ok(slot)
    }

    fn image_bytes(&self, image: &gltf::Image) -> Result<Vec<u8>, AssetError> {
        match image.source() {
            gltf::image::Source::View { view, .. } => {
                let buffer = self.buffers.get(view.buffer().index()).ok_or_else(|| {
                    self.field_error(format!("images[{}].bufferView", image.index()), "buffer missing")
                })?;
                let (start, len) = (view.offset(), view.length());
                buffer.get(start..start.saturating_add(len)).map(<[u8]>::to_vec).ok_or_else(|| {
                    self.field_error(
                        format!("bufferViews[{}]", view.index()),
                        format!("bytes {start}..{} exceed buffer length {}", start + len, buffer.len()),
                    )
                })
            }
            gltf::image::Source::Uri { uri, .. } => {
                // Buffer URIs and image URIs resolve the same way (data: URIs or relative files).
                let data = gltf::buffer::Data::from_source(gltf::buffer::Source::Uri(uri), self.path.parent())
                    .map_err(|e| self.field_error(format!("images[{}].uri", image.index()), format!("{uri}: {e}")))?;
                Ok(data.0)
            }
        }
    }

    fn scene(&mut self) -> Result<(), AssetError> {
        let doc = self.doc;
        let roots: Vec<gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
            Some(scene) => scene.nodes().collect(),
            // No scene: every node that is nobody's child is a root.
            None => {
                let mut is_child = vec![false; doc.nodes().len()];
                for n in doc.nodes() {
                    for c in n.children() {
                        is_child[c.index()] = true;
                    }
                }
                doc.nodes().filter(|n| !is_child[n.index()]).collect()
            }
        };
        for node in roots {
            self.node(node, Matrix4::identity(), 0)?;
        }
        Ok(())
    }

    fn node(&mut self, node: gltf::Node, parent: Matrix4<f32>, depth: usize) -> Result<(), AssetError> {
        if depth > MAX_NODE_DEPTH {
            return Err(self.field_error(format!("nodes[{}]", node.index()), "node hierarchy too deep or cyclic"));
        }
        let local = Matrix4::from(node.transform().matrix());
        let world = parent * local;
        if let Some(mesh) = node.mesh() {
            // Skinned vertices are stored in bind pose already (joint world × inverse bind =
            // identity there), and glTF says the skinned node's own transform is ignored.
            let transform = if node.skin().is_some() { Matrix4::identity() } else { world };
            let node_id = self.mesh.node_names.len() as u32;
            let name =
                node.name().or(mesh.name()).map(str::to_string).unwrap_or_else(|| format!("node{}", node.index()));
            self.mesh.node_names.push(name);
            for prim in mesh.primitives() {
                self.primitive(&prim, &transform, node_id, mesh.index())?;
            }
        }
        for child in node.children() {
            self.node(child, world, depth + 1)?;
        }
        Ok(())
    }

    fn primitive(
        &mut self,
        prim: &gltf::Primitive,
        transform: &Matrix4<f32>,
        node_id: u32,
        mesh_index: usize,
    ) -> Result<(), AssetError> {
        let field = format!("meshes[{mesh_index}].primitives[{}]", prim.index());
        let mode = prim.mode();
        if matches!(mode, Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip) {
            self.mesh.skipped_primitives += 1;
            return Ok(());
        }
        let gltf_material = prim.material();
        let material = gltf_material.index().map(|i| i as u32).unwrap_or(self.default_material);
        let info = gltf_material.pbr_metallic_roughness().base_color_texture();
        let tt = info.as_ref().and_then(|i| i.texture_transform());
        let set = tt.as_ref().and_then(|t| t.tex_coord()).or(info.as_ref().map(|i| i.tex_coord())).unwrap_or(0);
        // A Draco mesh decodes to a triangle list whatever mode the primitive names.
        let ((positions, uvs, colors, indices), mode) = match prim.extension_value("KHR_draco_mesh_compression") {
            Some(ext) => (self.draco_primitive(ext, &field, set)?, Mode::Triangles),
            None => (self.plain_primitive(prim, &field, set)?, mode),
        };
        let n = positions.len();
        if uvs.len() != n || colors.len() != n {
            return Err(self.field_error(field, "attribute counts differ from POSITION's"));
        }
        if let Some(&bad) = indices.iter().find(|&&i| i as usize >= n) {
            return Err(self.field_error(format!("{field}.indices"), format!("index {bad} ≥ vertex count {n}")));
        }
        let triangles = assemble(mode, &indices);
        let flip = transform.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
        let base = self.mesh.positions.len() as u32;
        let uv_map = tt.as_ref().map(uv_transform);
        for (i, p) in positions.iter().enumerate() {
            let w = transform * Vector4::new(p[0], p[1], p[2], 1.0);
            self.mesh.positions.push([w.x, w.y, w.z]);
            let uv = uvs[i];
            self.mesh.uvs.push(match &uv_map {
                Some(m) => [m[0][0] * uv[0] + m[0][1] * uv[1] + m[0][2], m[1][0] * uv[0] + m[1][1] * uv[1] + m[1][2]],
                None => uv,
            });
            self.mesh.colors.push(colors[i]);
        }
        for t in triangles {
            let t = if flip { [t[0], t[2], t[1]] } else { t };
            self.mesh.triangles.push(t.map(|i| base + i));
            self.mesh.triangle_material.push(material);
            self.mesh.triangle_node.push(node_id);
        }
        Ok(())
    }
}

type Attributes = (Vec<[f32; 3]>, Vec<[f32; 2]>, Vec<[f32; 4]>, Vec<u32>);

impl Importer<'_> {
    /// Positions, the material's UV set, COLOR_0 (white when absent) and indices from accessors.
    fn plain_primitive(&self, prim: &gltf::Primitive, field: &str, set: u32) -> Result<Attributes, AssetError> {
        if let Some(acc) = prim.get(&gltf::Semantic::Positions) {
            if acc.data_type() != gltf::accessor::DataType::F32 || acc.normalized() {
                return Err(self.field_error(format!("{field}.attributes.POSITION"), "positions must be float32"));
            }
        }
        let buffers = self.buffers;
        let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
        let positions: Vec<[f32; 3]> = reader
            .read_positions()
            .ok_or_else(|| self.field_error(format!("{field}.attributes.POSITION"), "missing or unreadable"))?
            .collect();
        let n = positions.len();
        let uvs: Vec<[f32; 2]> = match reader.read_tex_coords(set) {
            Some(t) => t.into_f32().collect(),
            None => vec![[0.0; 2]; n],
        };
        let colors: Vec<[f32; 4]> = match reader.read_colors(0) {
            Some(c) => c.into_rgba_f32().collect(),
            None => vec![[1.0; 4]; n],
        };
        let indices: Vec<u32> = match reader.read_indices() {
            Some(i) => i.into_u32().collect(),
            None => (0..n as u32).collect(),
        };
        Ok((positions, uvs, colors, indices))
    }

    /// The same from a `KHR_draco_mesh_compression` buffer view (see [`super::draco`]).
    fn draco_primitive(&self, ext: &serde_json::Value, field: &str, set: u32) -> Result<Attributes, AssetError> {
        let ext_field = format!("{field}.extensions.KHR_draco_mesh_compression");
        let view_index = draco::buffer_view(ext).map_err(|m| self.field_error(ext_field.clone(), m))?;
        let view = self.doc.views().nth(view_index).ok_or_else(|| {
            self.field_error(format!("{ext_field}.bufferView"), format!("buffer view {view_index} does not exist"))
        })?;
        let buffer = self
            .buffers
            .get(view.buffer().index())
            .ok_or_else(|| self.field_error(format!("bufferViews[{view_index}].buffer"), "buffer missing"))?;
        let (start, len) = (view.offset(), view.length());
        let bytes = buffer.get(start..start.saturating_add(len)).ok_or_else(|| {
            self.field_error(
                format!("bufferViews[{view_index}]"),
                format!("bytes {start}..{} exceed buffer length {}", start.saturating_add(len), buffer.len()),
            )
        })?;
        let d = draco::decode(bytes, ext, set).map_err(|m| self.field_error(ext_field, m))?;
        let n = d.positions.len();
        Ok((
            d.positions,
            d.uvs.unwrap_or_else(|| vec![[0.0; 2]; n]),
            d.colors.unwrap_or_else(|| vec![[1.0; 4]; n]),
            d.indices,
        ))
    }
}

/// Triangle lists, strips (alternating winding) and fans to a list, dropping degenerate ones.
fn assemble(mode: Mode, idx: &[u32]) -> Vec<[u32; 3]> {
    let tris: Vec<[u32; 3]> = match mode {
        Mode::Triangles => idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        Mode::TriangleStrip => (2..idx.len())
            .map(|i| if i % 2 == 0 { [idx[i - 2], idx[i - 1], idx[i]] } else { [idx[i - 1], idx[i - 2], idx[i]] })
            .collect(),
        Mode::TriangleFan => (2..idx.len()).map(|i| [idx[0], idx[i - 1], idx[i]]).collect(),
        _ => Vec::new(),
    };
    tris.into_iter().filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_alternate_winding_and_fans_share_the_first_vertex() {
        assert_eq!(assemble(Mode::TriangleStrip, &[0, 1, 2, 3]), vec![[0, 1, 2], [2, 1, 3]]);
        assert_eq!(assemble(Mode::TriangleFan, &[0, 1, 2, 3]), vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(assemble(Mode::Triangles, &[0, 1, 2, 3, 3, 4]), vec![[0, 1, 2]]);
    }
}
