//! glTF 2.0 / GLB import: the default scene's node tree with world transforms, every triangle
//! primitive (lists, strips, fans), base colour factor × texture (PNG, JPEG, WebP through
//! `EXT_texture_webp`; `KHR_materials_pbrSpecularGlossiness` diffuse), `KHR_texture_transform`,
//! texture-coordinate sets, `COLOR_0`, morph targets at their default weights and skinned meshes
//! at the pose the file describes. Geometry comes through [`super::accessor`] (spec checks first,
//! `KHR_mesh_quantization`, sparse accessors), `KHR_draco_mesh_compression` primitives through
//! [`super::draco`] and `EXT_/KHR_meshopt_compression` views through [`super::meshopt`].

use std::path::Path;

use gltf::json::validation::{Checked, Validate};
use gltf::mesh::Mode;
use nalgebra::{Matrix4, Vector4};

use super::accessor::{self, Role, ViewBytes};
use super::shared::{hint_for, Importer, Influences, Loaded, Recipe, MAX_NODE_DEPTH};
use super::skin::{morph_weights, NodeWorlds, Skinning};
use super::{draco, meshopt};
use crate::formats::mesh::texture::MAX_TEXTURE_SIZE;
use crate::formats::mesh::types::Mesh;
use crate::formats::FormatError;

/// Required extensions we read, or may ignore because they only change shading we do not
/// model (a Gaussian's colour is the base colour).
pub const SUPPORTED_REQUIRED_EXTENSIONS: &[&str] = &[
    "KHR_texture_transform",
    "EXT_texture_webp",
    "KHR_draco_mesh_compression",
    "KHR_mesh_quantization",
    "EXT_meshopt_compression",
    "KHR_meshopt_compression",
    "KHR_materials_pbrSpecularGlossiness",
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
    "KHR_materials_dispersion",
    "KHR_lights_punctual",
    "KHR_texture_basisu",
];

/// Optional extensions that change the colour a viewer shows, which we do not apply.
const COLOUR_CHANGING_OPTIONAL: &[&str] = &[
    "KHR_materials_variants",
    "EXT_texture_avif",
    "KHR_materials_diffuse_transmission",
    "EXT_materials_diffuse_roughness",
];

/// Reads a `.gltf` (with external or embedded buffers) or `.glb` into a world-space [`Mesh`].
pub fn load_gltf(path: &Path) -> Result<Mesh, FormatError> {
    let loaded = load_document(path)?;
    Ok(import_mesh(path, &loaded, false)?.0)
}

/// The file parsed, its required extensions and indices checked, its buffers and meshopt views
/// read.
pub(super) fn load_document(path: &Path) -> Result<Loaded, FormatError> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::io(path, source))?;
    let gltf = gltf::Gltf::from_slice_without_validation(&bytes)
        .map_err(|e| FormatError::Gltf { path: path.to_path_buf(), message: e.to_string() })?;
    check_required_extensions(path, &gltf)?;
    validate(path, &gltf.document)?;
    let root = gltf.document.as_json();
    let buffers = load_buffers(path, root, gltf.blob.clone())?;
    let decoded = decode_meshopt_views(path, root, &buffers)?;
    Ok(Loaded { gltf, buffers, decoded })
}

/// The default scene's mesh at the pose the file describes; with `record`, also every
/// primitive's unposed vertices ([`Recipe`]) for posing it at other times.
pub(super) fn import_mesh(
    path: &Path,
    loaded: &Loaded,
    record: bool,
) -> Result<(Mesh, Option<Vec<Recipe>>), FormatError> {
    let root = loaded.gltf.document.as_json();
    let worlds = NodeWorlds::new(root).map_err(|(field, m)| gltf_field(path, field, m))?;
    let mut importer = Importer {
        path,
        doc: &loaded.gltf.document,
        root,
        loaded,
        mesh: Mesh::default(),
        default_material: 0,
        material_uv: Vec::new(),
        texture_slots: vec![None; root.textures.len()],
        downsampled: 0,
        recipes: record.then(Vec::new),
    };
    importer.mesh.warnings = optional_extension_warnings(root);
    importer.materials()?;
    importer.scene(&worlds)?;
    if importer.downsampled > 0 {
        let n = importer.downsampled;
        importer
            .mesh
            .warnings
            .push(format!("{n} texture(s) larger than {0}×{0} were downsampled to fit", MAX_TEXTURE_SIZE));
    }
    let recipes = importer.recipes.take();
    Ok((importer.mesh.require_triangles(path)?, recipes))
}

pub(super) fn gltf_field(path: &Path, field: String, message: String) -> FormatError {
    FormatError::GltfField { path: path.to_path_buf(), field, message }
}

fn check_required_extensions(path: &Path, gltf: &gltf::Gltf) -> Result<(), FormatError> {
    for ext in gltf.extensions_required() {
        if !SUPPORTED_REQUIRED_EXTENSIONS.contains(&ext) {
            return Err(FormatError::UnsupportedExtension {
                path: path.to_path_buf(),
                extension: ext.to_string(),
                hint: hint_for(ext),
            });
        }
    }
    Ok(())
}

fn optional_extension_warnings(root: &gltf::json::Root) -> Vec<String> {
    root.extensions_used
        .iter()
        .filter(|e| COLOUR_CHANGING_OPTIONAL.contains(&e.as_str()) && !root.extensions_required.contains(e))
        .map(|e| format!("optional extension `{e}` is not applied; colours may differ from a viewer that does"))
        .collect()
}

/// The gltf crate's index validation (so no lookup can panic), minus its own list of required
/// extensions, which [`check_required_extensions`] replaces, and minus "missing data" on the
/// accessors of Draco primitives (they describe the decoded data and have no buffer view).
/// Works on the raw JSON only: the crate's wrappers unwrap indices and must not run before this.
fn validate(path: &Path, doc: &gltf::Document) -> Result<(), FormatError> {
    let root = doc.as_json();
    let mut draco_views = std::collections::HashSet::new();
    for prim in root.meshes.iter().flat_map(|m| m.primitives.iter()) {
        let draco = prim.extensions.as_ref().is_some_and(|e| e.others.contains_key("KHR_draco_mesh_compression"));
        if draco {
            for a in prim.attributes.values().chain(prim.indices.iter()) {
                draco_views.insert(format!("accessors[{}].bufferView", a.value()));
            }
        }
    }
    // gltf-json's own primitive hook indexes `accessors[POSITION]` unchecked: check first.
    let mut first = attribute_indices(root);
    if let Some((field, message)) = first {
        return Err(gltf_field(path, field, message));
    }
    root.validate(root, gltf::json::Path::new, &mut |field, error| {
        let field = field().to_string();
        if first.is_none() && !field.starts_with("extensionsRequired") && !draco_views.contains(&field) {
            first = Some((field, error.to_string()));
        }
    });
    if first.is_none() {
        first = attribute_semantics(root);
    }
    match first {
        Some((field, message)) => Err(gltf_field(path, field, message)),
        None => Ok(()),
    }
}

/// Every attribute, index and morph-target accessor reference in range.
fn attribute_indices(root: &gltf::json::Root) -> Option<(String, String)> {
    let n = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let field = format!("meshes[{m}].primitives[{p}]");
            let targets = prim.targets.iter().flatten().flat_map(|t| [t.positions, t.normals, t.tangents]).flatten();
            let refs = prim.attributes.values().copied().chain(prim.indices).chain(targets);
            if let Some(bad) = refs.map(|a| a.value()).find(|&a| a >= n) {
                return Some((field, format!("names accessor {bad}; the file has {n}")));
            }
        }
    }
    None
}

/// Attribute names the crate could not parse (their map key is `Checked::Invalid`, which its
/// iterators unwrap).
fn attribute_semantics(root: &gltf::json::Root) -> Option<(String, String)> {
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if prim.attributes.keys().any(|k| matches!(k, Checked::Invalid)) {
                return Some((format!("meshes[{m}].primitives[{p}].attributes"), "invalid attribute semantic".into()));
            }
        }
    }
    None
}

/// Buffer data: the GLB `BIN` chunk, `data:` URIs and files next to the `.gltf`; a meshopt
/// `fallback` buffer without a URI has no data (its views are decompressed instead).
fn load_buffers(
    path: &Path,
    root: &gltf::json::Root,
    mut blob: Option<Vec<u8>>,
) -> Result<Vec<gltf::buffer::Data>, FormatError> {
    let mut out = Vec::with_capacity(root.buffers.len());
    for (i, buffer) in root.buffers.iter().enumerate() {
        let field = || format!("buffers[{i}]");
        let data = match buffer.uri.as_deref() {
            Some(uri) => gltf::buffer::Data::from_source(gltf::buffer::Source::Uri(uri), path.parent())
                .map_err(|e| gltf_field(path, field(), format!("{uri}: {e}")))?,
            None if meshopt::is_fallback(buffer) && (i > 0 || blob.is_none()) => gltf::buffer::Data(Vec::new()),
            None => gltf::buffer::Data(
                blob.take().ok_or_else(|| gltf_field(path, field(), "no uri and no GLB BIN chunk".into()))?,
            ),
        };
        if data.0.len() < buffer.byte_length.0 as usize && !meshopt::is_fallback(buffer) {
            return Err(gltf_field(
                path,
                field(),
                format!("byteLength {} but only {} bytes of data", buffer.byte_length.0, data.0.len()),
            ));
        }
        out.push(data);
    }
    Ok(out)
}

fn decode_meshopt_views(
    path: &Path,
    root: &gltf::json::Root,
    buffers: &[gltf::buffer::Data],
) -> Result<Vec<Option<Vec<u8>>>, FormatError> {
    let mut decoded = vec![None; root.buffer_views.len()];
    for (i, view) in root.buffer_views.iter().enumerate() {
        let Some((name, ext)) = meshopt::extension_of(view) else { continue };
        let field = format!("bufferViews[{i}].extensions.{name}");
        let err = |m: String| gltf_field(path, field.clone(), m);
        let (buffer, offset, length) = meshopt::source(ext).map_err(err)?;
        let data = buffers.get(buffer).ok_or_else(|| err(format!("buffer {buffer} does not exist")))?;
        let end = offset.checked_add(length).ok_or_else(|| err("byte range overflows".into()))?;
        let compressed = usize::try_from(offset)
            .ok()
            .zip(usize::try_from(end).ok())
            .and_then(|(s, e)| data.0.get(s..e))
            .ok_or_else(|| err(format!("bytes {offset}..{end} exceed buffer {buffer}'s {} bytes", data.0.len())))?;
        let bytes = meshopt::decode(compressed, ext, name).map_err(err)?;
        if (bytes.len() as u64) < view.byte_length.0 {
            return Err(gltf_field(
                path,
                format!("bufferViews[{i}].byteLength"),
                format!("{} but the stream decodes to {} bytes", view.byte_length.0, bytes.len()),
            ));
        }
        decoded[i] = Some(bytes);
    }
    Ok(decoded)
}

impl Importer<'_> {
    /// An accessor-reader message (it names the accessor) attached to the primitive's field.
    fn accessor_error(&self, field: String, message: String) -> FormatError {
        self.field_error(field, message)
    }

    fn scene(&mut self, worlds: &NodeWorlds) -> Result<(), FormatError> {
        let root = self.root;
        let roots: Vec<usize> =
            match root.scene.map(|s| s.value()).or(if root.scenes.is_empty() { None } else { Some(0) }) {
                Some(scene) => root.scenes[scene].nodes.iter().map(|n| n.value()).collect(),
                // No scene: every node that is nobody's child is a root.
                None => worlds.parentless(),
            };
        for node in roots {
            self.node(worlds, node, 0)?;
        }
        Ok(())
    }

    fn node(&mut self, worlds: &NodeWorlds, node: usize, depth: usize) -> Result<(), FormatError> {
        if depth > MAX_NODE_DEPTH {
            return Err(self.field_error(format!("nodes[{node}]"), "node hierarchy too deep or cyclic"));
        }
        let root = self.root;
        let json = &root.nodes[node];
        if let Some(mesh_index) = json.mesh.map(|m| m.value()) {
            let world = worlds.world(node);
            let skinning = match json.skin.map(|s| s.value()) {
                Some(skin) => {
                    Some(Skinning::new(self.root, self, worlds, skin).map_err(|(f, m)| self.field_error(f, m))?)
                }
                None => None,
            };
            let mesh = &root.meshes[mesh_index];
            let node_id = self.mesh.node_names.len() as u32;
            let name = json.name.clone().or(mesh.name.clone()).unwrap_or_else(|| format!("node{node}"));
            self.mesh.node_names.push(name);
            let weights = morph_weights(json, mesh);
            let skin = json.skin.map(|s| s.value());
            for p in 0..mesh.primitives.len() {
                let at =
                    Placement { node, skin, world: &world, skinning: skinning.as_ref(), weights: &weights, node_id };
                self.primitive(mesh_index, p, &at)?;
            }
        }
        let children: Vec<usize> = json.children.iter().flatten().map(|c| c.value()).collect();
        for child in children {
            self.node(worlds, child, depth + 1)?;
        }
        Ok(())
    }

    fn primitive(&mut self, mesh_index: usize, p: usize, at: &Placement) -> Result<(), FormatError> {
        let Placement { world, skinning, weights, node_id, .. } = *at;
        let field = format!("meshes[{mesh_index}].primitives[{p}]");
        let root = self.root;
        let prim = &root.meshes[mesh_index].primitives[p];
        let mode = self.doc.meshes().nth(mesh_index).and_then(|m| m.primitives().nth(p)).map(|p| p.mode());
        let mode = mode.unwrap_or(Mode::Triangles);
        if matches!(mode, Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip) {
            self.mesh.skipped_primitives += 1;
            return Ok(());
        }
        let material = prim.material.map(|m| m.value() as u32).unwrap_or(self.default_material);
        let uv = self.material_uv.get(material as usize).copied().unwrap_or_default();
        let draco_ext = prim.extensions.as_ref().and_then(|e| e.others.get("KHR_draco_mesh_compression"));
        // A Draco mesh decodes to a triangle list whatever mode the primitive names.
        let (mut g, mode) = match draco_ext {
            Some(ext) => (self.draco_primitive(ext, &field, uv.set, skinning.is_some())?, Mode::Triangles),
            None => (self.plain_primitive(prim, &field, uv.set, skinning.is_some())?, mode),
        };
        let n = g.positions.len();
        if g.uvs.len() != n || g.colors.len() != n {
            return Err(self.field_error(field, "attribute counts differ from POSITION's"));
        }
        if let Some(&bad) = g.indices.iter().find(|&&i| i as usize >= n) {
            return Err(self.field_error(format!("{field}.indices"), format!("index {bad} ≥ vertex count {n}")));
        }
        let targets = match draco_ext {
            None => self.morph_targets(prim, &field, n, |k| {
                self.recipes.is_some() || weights.get(k).is_some_and(|&w| w != 0.0)
            })?,
            Some(_) => Vec::new(),
        };
        if let Some(recipes) = self.recipes.as_mut() {
            let influences = skinning.and(g.joints.clone());
            let first = self.mesh.positions.len();
            recipes.push(Recipe {
                node: at.node,
                skin: at.skin,
                first,
                base: g.positions.clone(),
                targets: targets.clone(),
                influences,
            });
        }
        morph(&mut g.positions, &targets, weights);
        let transforms: Vec<Matrix4<f32>> = match (skinning, &g.joints) {
            (Some(skin), Some(inf)) => skin
                .vertex_matrices(inf, world)
                .map_err(|m| self.field_error(format!("{field}.attributes.JOINTS_0"), m))?,
            _ => vec![*world; 1],
        };
        if let Some((i, _)) = g.positions.iter().enumerate().find(|(_, p)| !p.iter().all(|x| x.is_finite())) {
            return Err(self.field_error(format!("{field}.attributes.POSITION"), format!("vertex {i} is not finite")));
        }
        let triangles = assemble(mode, &g.indices);
        let base = self.mesh.positions.len() as u32;
        for (i, p) in g.positions.iter().enumerate() {
            let m = transforms.get(i).unwrap_or(&transforms[0]);
            let w = m * Vector4::new(p[0], p[1], p[2], 1.0);
            self.mesh.positions.push([w.x, w.y, w.z]);
            self.mesh.uvs.push(uv.apply(g.uvs[i]));
            self.mesh.colors.push(g.colors[i]);
        }
        for (name, values) in &g.custom {
            if values.len() != n {
                return Err(self.field_error(format!("{field}.attributes.{name}"), "count differs from POSITION's"));
            }
            self.mesh.push_vertex_attribute(name, base as usize, values);
        }
        self.mesh.pad_vertex_attributes();
        for t in triangles {
            // Mirroring transforms flip the winding; per triangle, since skinning varies.
            let m = transforms.get(t[0] as usize).unwrap_or(&transforms[0]);
            let flip = m.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
            let t = if flip { [t[0], t[2], t[1]] } else { t };
            self.mesh.triangles.push(t.map(|i| base + i));
            self.mesh.triangle_material.push(material);
            self.mesh.triangle_node.push(node_id);
        }
        Ok(())
    }

    /// Each morph target's POSITION displacements, read where `wanted(k)` (`None` elsewhere
    /// and for targets without POSITION).
    fn morph_targets(
        &self,
        prim: &gltf::json::mesh::Primitive,
        field: &str,
        n: usize,
        wanted: impl Fn(usize) -> bool,
    ) -> Result<Vec<Option<Vec<[f32; 3]>>>, FormatError> {
        let Some(targets) = &prim.targets else { return Ok(Vec::new()) };
        let mut out = Vec::with_capacity(targets.len());
        for (k, target) in targets.iter().enumerate() {
            let Some(index) = target.positions.filter(|_| wanted(k)) else {
                out.push(None);
                continue;
            };
            let d = accessor::read_f32::<3>(self.root, self, index.value(), Role::MorphPosition)
                .map_err(|m| self.accessor_error(format!("{field}.targets[{k}].POSITION"), m))?;
            if d.len() != n {
                return Err(self.field_error(format!("{field}.targets[{k}].POSITION"), "count differs from POSITION's"));
            }
            out.push(Some(d));
        }
        Ok(out)
    }
}

/// Where a mesh node's primitives go: the node, its skin (index and posed joints), its world
/// matrix, morph weights and our node id.
#[derive(Clone, Copy)]
struct Placement<'a> {
    node: usize,
    skin: Option<usize>,
    world: &'a Matrix4<f32>,
    skinning: Option<&'a Skinning>,
    weights: &'a [f32],
    node_id: u32,
}

/// Adds `Σ weight × displacement` of the morph targets to the base positions.
pub(super) fn morph(positions: &mut [[f32; 3]], targets: &[Option<Vec<[f32; 3]>>], weights: &[f32]) {
    for (k, d) in targets.iter().enumerate() {
        let w = weights.get(k).copied().unwrap_or(0.0);
        let Some(d) = d else { continue };
        if w == 0.0 {
            continue;
        }
        for (p, d) in positions.iter_mut().zip(d) {
            for a in 0..3 {
                p[a] += w * d[a];
            }
        }
    }
}

/// One primitive's vertex data before transforms.
struct Geometry {
    positions: Vec<[f32; 3]>,
    uvs: Vec<[f32; 2]>,
    colors: Vec<[f32; 4]>,
    indices: Vec<u32>,
    /// JOINTS_0/WEIGHTS_0 (and JOINTS_1/WEIGHTS_1 when present), read for skinned nodes.
    joints: Option<Influences>,
    /// Scalar `_`-prefixed custom attributes (painted weights), named with their `_`.
    custom: Vec<(String, Vec<f32>)>,
}

impl Importer<'_> {
    /// Positions, the material's UV set, COLOR_0 (white when absent), indices and, for skinned
    /// nodes, joints and weights, all through the checked accessor reader.
    fn plain_primitive(
        &self,
        prim: &gltf::json::mesh::Primitive,
        field: &str,
        set: u32,
        skinned: bool,
    ) -> Result<Geometry, FormatError> {
        use gltf::Semantic;
        let attr = |s: Semantic| prim.attributes.get(&Checked::Valid(s)).map(|a| a.value());
        let err = |what: String| move |m: String| self.accessor_error(format!("{field}.{what}"), m);
        let position = attr(Semantic::Positions)
            .ok_or_else(|| self.field_error(format!("{field}.attributes.POSITION"), "missing"))?;
        let positions = accessor::read_f32::<3>(self.root, self, position, Role::Position)
            .map_err(err("attributes.POSITION".into()))?;
        let n = positions.len();
        let uvs = match attr(Semantic::TexCoords(set)) {
            Some(a) => accessor::read_f32::<2>(self.root, self, a, Role::TexCoord)
                .map_err(err(format!("attributes.TEXCOORD_{set}")))?,
            None => vec![[0.0; 2]; n],
        };
        let colors = match attr(Semantic::Colors(0)) {
            Some(a) => {
                accessor::read_f32::<4>(self.root, self, a, Role::Color).map_err(err("attributes.COLOR_0".into()))?
            }
            None => vec![[1.0; 4]; n],
        };
        let indices = match prim.indices.map(|i| i.value()) {
            Some(a) => accessor::read_u32(self.root, self, a, Role::Indices).map_err(err("indices".into()))?,
            None => (0..n as u32).collect(),
        };
        let mut sets: Vec<(Vec<u32>, Vec<[f32; 4]>)> = Vec::new();
        for s in 0..2 {
            let (Some(j), Some(w)) = (attr(Semantic::Joints(s)), attr(Semantic::Weights(s))) else { break };
            if !skinned {
                break;
            }
            let joints =
                accessor::read_u32(self.root, self, j, Role::Joints).map_err(err(format!("attributes.JOINTS_{s}")))?;
            let weights = accessor::read_f32::<4>(self.root, self, w, Role::Weights)
                .map_err(err(format!("attributes.WEIGHTS_{s}")))?;
            if joints.len() != 4 * n || weights.len() != n {
                return Err(self.field_error(format!("{field}.attributes.JOINTS_{s}"), "count differs from POSITION's"));
            }
            sets.push((joints, weights));
        }
        let joints = interleave(sets, n);
        let custom = self.custom_attributes(prim, field)?;
        Ok(Geometry { positions, uvs, colors, indices, joints, custom })
    }

    /// The primitive's scalar custom attributes (`_NAME`); vector-valued ones are not weights
    /// and are left out.
    fn custom_attributes(
        &self,
        prim: &gltf::json::mesh::Primitive,
        field: &str,
    ) -> Result<Vec<(String, Vec<f32>)>, FormatError> {
        let mut out = Vec::new();
        for (semantic, index) in &prim.attributes {
            let Checked::Valid(gltf::Semantic::Extras(name)) = semantic else { continue };
            let scalar = self
                .root
                .accessors
                .get(index.value())
                .is_some_and(|a| matches!(a.type_, Checked::Valid(gltf::json::accessor::Type::Scalar)));
            if !scalar {
                continue;
            }
            let name = format!("_{name}");
            let values = accessor::read_f32::<1>(self.root, self, index.value(), Role::Custom)
                .map_err(|m| self.accessor_error(format!("{field}.attributes.{name}"), m))?;
            out.push((name, values.into_iter().map(|v| v[0]).collect()));
        }
        Ok(out)
    }

    /// The same from a `KHR_draco_mesh_compression` buffer view (see [`super::draco`]).
    fn draco_primitive(
        &self,
        ext: &serde_json::Value,
        field: &str,
        set: u32,
        skinned: bool,
    ) -> Result<Geometry, FormatError> {
        let ext_field = format!("{field}.extensions.KHR_draco_mesh_compression");
        let view_index = draco::buffer_view(ext).map_err(|m| self.field_error(ext_field.clone(), m))?;
        let bytes = self.view_bytes(view_index).map_err(|m| self.field_error(format!("{ext_field}.bufferView"), m))?;
        let d = draco::decode(&bytes, ext, set, skinned).map_err(|m| self.field_error(ext_field, m))?;
        let n = d.positions.len();
        Ok(Geometry {
            positions: d.positions,
            uvs: d.uvs.unwrap_or_else(|| vec![[0.0; 2]; n]),
            colors: d.colors.unwrap_or_else(|| vec![[1.0; 4]; n]),
            indices: d.indices,
            joints: d.joints.map(|(joints, weights)| Influences { joints, weights, sets: 1 }),
            // Draco's generic attributes carry no glTF name here; painted weights need a plain primitive.
            custom: Vec::new(),
        })
    }
}

/// Influence sets of `n` vertices, vertex-major ([`Influences`]); `None` for no set.
fn interleave(sets: Vec<(Vec<u32>, Vec<[f32; 4]>)>, n: usize) -> Option<Influences> {
    match sets.len() {
        0 => None,
        1 => sets.into_iter().next().map(|(joints, weights)| Influences { joints, weights, sets: 1 }),
        k => {
            let mut joints = Vec::with_capacity(4 * k * n);
            let mut weights = Vec::with_capacity(k * n);
            for v in 0..n {
                for (j, w) in &sets {
                    joints.extend_from_slice(&j[4 * v..4 * v + 4]);
                    weights.push(w[v]);
                }
            }
            Some(Influences { joints, weights, sets: k })
        }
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
