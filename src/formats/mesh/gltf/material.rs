//! glTF materials reduced to a base colour: metallic-roughness `baseColor`, or the diffuse of
//! `KHR_materials_pbrSpecularGlossiness` (whose glossiness becomes a relighting shininess), and
//! the textures they name, decoded once and downsampled past `MAX_TEXTURE_SIZE`.

use serde_json::Value;

use super::accessor::ViewBytes;
use super::shared::{Importer, MaterialUv};
use crate::formats::mesh::basisu;
use crate::formats::mesh::texture::{Texture, Wrap};
use crate::formats::mesh::types::MeshMaterial;
use crate::formats::FormatError;

const SPEC_GLOSS: &str = "KHR_materials_pbrSpecularGlossiness";

/// 2×3 affine UV transform of `KHR_texture_transform` (offset · rotation · scale).
fn uv_transform(offset: [f32; 2], rotation: f32, scale: [f32; 2]) -> [[f32; 3]; 2] {
    let [ox, oy] = offset;
    let [sx, sy] = scale;
    let (s, c) = rotation.sin_cos();
    [[c * sx, s * sy, ox], [-s * sx, c * sy, oy]]
}

/// Blinn-Phong exponent matching a GGX roughness r (α = r², n = 2/α² − 2), clamped to [1, 1024].
pub fn shininess_from_glossiness(glossiness: f32) -> f32 {
    let alpha = (1.0 - glossiness.clamp(0.0, 1.0)).powi(2).max(1e-3);
    (2.0 / (alpha * alpha) - 2.0).clamp(1.0, 1024.0)
}

fn number_array<const N: usize>(v: Option<&Value>, default: [f32; N]) -> Option<[f32; N]> {
    match v {
        None => Some(default),
        Some(Value::Array(a)) if a.len() == N => {
            let mut out = default;
            for (o, x) in out.iter_mut().zip(a) {
                *o = x.as_f64()? as f32;
            }
            Some(out)
        }
        Some(_) => None,
    }
}

/// A texture reference in raw JSON (`{"index", "texCoord", "extensions"}`): texture index and UV.
fn texture_info(info: &Value) -> Result<(usize, MaterialUv), String> {
    let index = info.get("index").and_then(Value::as_u64).ok_or("`index` is missing or not an index")? as usize;
    let mut uv = MaterialUv { set: info.get("texCoord").and_then(Value::as_u64).unwrap_or(0) as u32, transform: None };
    if let Some(t) = info.get("extensions").and_then(|e| e.get("KHR_texture_transform")) {
        let bad = || "`extensions.KHR_texture_transform` is malformed".to_string();
        let offset = number_array(t.get("offset"), [0.0, 0.0]).ok_or_else(bad)?;
        let scale = number_array(t.get("scale"), [1.0, 1.0]).ok_or_else(bad)?;
        let rotation = t.get("rotation").map_or(Some(0.0), Value::as_f64).ok_or_else(bad)? as f32;
        if let Some(set) = t.get("texCoord").and_then(Value::as_u64) {
            uv.set = set as u32;
        }
        uv.transform = Some(uv_transform(offset, rotation, scale));
    }
    Ok((index, uv))
}

impl Importer<'_> {
    pub(super) fn materials(&mut self) -> Result<(), FormatError> {
        let doc = self.doc;
        for m in doc.materials() {
            let index = m.index().unwrap_or(0);
            let name = m.name().map(str::to_string).unwrap_or_else(|| format!("material{index}"));
            let material = match m.extension_value(SPEC_GLOSS) {
                Some(sg) => self.spec_gloss_material(name, index, sg)?,
                None => {
                    let pbr = m.pbr_metallic_roughness();
                    let info = pbr.base_color_texture();
                    let texture = match &info {
                        Some(info) => Some(self.texture(info.texture().index())?),
                        None => None,
                    };
                    let tt = info.as_ref().and_then(|i| i.texture_transform());
                    let set = tt.as_ref().and_then(|t| t.tex_coord()).or(info.as_ref().map(|i| i.tex_coord()));
                    self.material_uv.push(MaterialUv {
                        set: set.unwrap_or(0),
                        transform: tt.as_ref().map(|t| uv_transform(t.offset(), t.rotation(), t.scale())),
                    });
                    MeshMaterial {
                        name,
                        base_color: pbr.base_color_factor(),
                        base_color_texture: texture,
                        shininess: None,
                    }
                }
            };
            self.mesh.materials.push(material);
        }
        self.default_material = self.mesh.materials.len() as u32;
        self.material_uv.push(MaterialUv::default());
        self.mesh.materials.push(MeshMaterial {
            name: "default".into(),
            base_color: [1.0; 4],
            base_color_texture: None,
            shininess: None,
        });
        Ok(())
    }

    /// Diffuse factor × diffuse texture as the base colour; glossiness as shininess.
    fn spec_gloss_material(&mut self, name: String, index: usize, sg: &Value) -> Result<MeshMaterial, FormatError> {
        let field = |what: &str| format!("materials[{index}].extensions.{SPEC_GLOSS}.{what}");
        let diffuse = number_array(sg.get("diffuseFactor"), [1.0; 4])
            .ok_or_else(|| self.field_error(field("diffuseFactor"), "not 4 numbers"))?;
        let glossiness = match sg.get("glossinessFactor") {
            None => 1.0,
            Some(v) => v.as_f64().ok_or_else(|| self.field_error(field("glossinessFactor"), "not a number"))? as f32,
        };
        let (texture, uv) = match sg.get("diffuseTexture") {
            Some(info) => {
                let (tex, uv) = texture_info(info).map_err(|m| self.field_error(field("diffuseTexture"), m))?;
                if tex >= self.root.textures.len() {
                    return Err(
                        self.field_error(field("diffuseTexture.index"), format!("texture {tex} does not exist"))
                    );
                }
                (Some(self.texture(tex)?), uv)
            }
            None => (None, MaterialUv::default()),
        };
        self.material_uv.push(uv);
        Ok(MeshMaterial {
            name,
            base_color: diffuse,
            base_color_texture: texture,
            shininess: Some(shininess_from_glossiness(glossiness)),
        })
    }

    /// The image a texture shows: the `EXT_texture_webp` source when present (raw extension
    /// JSON: gltf 1.4 has no typed support), else the core `source`.
    fn texture(&mut self, index: usize) -> Result<usize, FormatError> {
        if let Some(Some(slot)) = self.texture_slots.get(index) {
            return Ok(*slot);
        }
        let texture = self
            .doc
            .textures()
            .nth(index)
            .ok_or_else(|| self.field_error(format!("textures[{index}]"), "does not exist"))?;
        let webp = texture
            .extension_value("EXT_texture_webp")
            .and_then(|v| v.get("source"))
            .and_then(|v| v.as_u64())
            .map(|v| v as usize);
        let ktx2_source = texture
            .extension_value("KHR_texture_basisu")
            .map(|v| v.get("source").and_then(|s| s.as_u64()).map(|s| s as usize))
            .map(|s| {
                s.ok_or_else(|| {
                    self.field_error(
                        format!("textures[{index}].extensions.KHR_texture_basisu.source"),
                        "is missing or not an index",
                    )
                })
            })
            .transpose()?;
        // gltf-json marks an absent `source` (allowed with extensions) as u32::MAX.
        let source = Some(self.root.textures[index].source.value()).filter(|&i| i != u32::MAX as usize);
        // The KTX2 source is preferred when both are there (KHR_texture_basisu's fallback rule).
        let image_index = match (ktx2_source.or(webp), source) {
            (Some(i), _) if i < self.root.images.len() => i,
            (Some(i), _) => {
                return Err(
                    self.field_error(format!("textures[{index}].extensions"), format!("image {i} does not exist"))
                )
            }
            (None, Some(img)) if img < self.root.images.len() => img,
            (None, _) => return Err(self.field_error(format!("textures[{index}].source"), "missing image source")),
        };
        let bytes = self.image_bytes(image_index)?;
        let name = self.root.images.get(image_index).and_then(|i| i.name.clone()).unwrap_or_else(|| "unnamed".into());
        let sampler = texture.sampler();
        let wrap = [Wrap::from(sampler.wrap_s()), Wrap::from(sampler.wrap_t())];
        let decoded =
            if basisu::is_ktx2(&bytes) { basisu::decode_texture(&bytes, wrap) } else { Texture::decode(&bytes, wrap) };
        let (tex, downsampled) = decoded.map_err(|message| FormatError::Image {
            path: self.path.to_path_buf(),
            image: image_index,
            what: name,
            message,
        })?;
        self.downsampled += downsampled as usize;
        let slot = self.mesh.textures.len();
        self.mesh.textures.push(tex);
        if let Some(s) = self.texture_slots.get_mut(index) {
            *s = Some(slot);
        }
        Ok(slot)
    }

    /// An image's encoded bytes from its buffer view or URI, read from the JSON (the crate's
    /// `Image::source` unwraps a missing `mimeType`).
    fn image_bytes(&self, index: usize) -> Result<Vec<u8>, FormatError> {
        let image = self
            .root
            .images
            .get(index)
            .ok_or_else(|| self.field_error(format!("images[{index}]"), "does not exist"))?;
        match (image.buffer_view, image.uri.as_deref()) {
            (Some(view), _) => self
                .view_bytes(view.value())
                .map(|b| b.into_owned())
                .map_err(|m| self.field_error(format!("images[{index}].bufferView"), m)),
            (None, Some(uri)) => {
                // Buffer URIs and image URIs resolve the same way (data: URIs or relative files).
                let data = gltf::buffer::Data::from_source(gltf::buffer::Source::Uri(uri), self.path.parent())
                    .map_err(|e| self.field_error(format!("images[{index}].uri"), format!("{uri}: {e}")))?;
                Ok(data.0)
            }
            (None, None) => Err(self.field_error(format!("images[{index}]"), "neither bufferView nor uri")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glossier_surfaces_get_sharper_highlights() {
        assert!(shininess_from_glossiness(0.9) > shininess_from_glossiness(0.5));
        assert_eq!(shininess_from_glossiness(0.0), 1.0);
        assert_eq!(shininess_from_glossiness(1.0), 1024.0);
        let (i, uv) = texture_info(&serde_json::json!({"index": 2, "texCoord": 1})).unwrap();
        assert_eq!((i, uv.set), (2, 1));
        assert!(texture_info(&serde_json::json!({"texCoord": 1})).is_err());
    }
}
