//! Wavefront OBJ with its MTL materials (`Kd` × `map_Kd`, `d`), read by the `tobj` crate.
//! OBJ has no units or axis metadata; by convention (Blender's and trimesh's exporters) it is
//! Y-up like glTF, one unit a metre, and its `v` texture axis points up, so it is flipped.

use std::path::Path;

use super::texture::{Texture, Wrap};
use super::types::{Mesh, MeshMaterial};
use crate::formats::FormatError;

fn error(path: &Path, field: impl Into<String>, message: impl Into<String>) -> FormatError {
    FormatError::MeshField { path: path.to_path_buf(), field: field.into(), message: message.into() }
}

/// The file a `map_Kd` statement names: its last token (options such as `-s 1 1 1` come first).
fn texture_file(statement: &str) -> &str {
    statement.split_whitespace().last().unwrap_or(statement)
}

/// Reads an `.obj` (and the `.mtl` files it names, with their textures) into a [`Mesh`].
pub fn load_obj(path: &Path) -> Result<Mesh, FormatError> {
    let options = tobj::LoadOptions { triangulate: true, single_index: true, ignore_points: true, ignore_lines: true };
    let (models, materials) = tobj::load_obj(path, &options).map_err(|e| FormatError::Mesh {
        path: path.to_path_buf(),
        format: "OBJ",
        message: e.to_string(),
    })?;
    let mut mesh = Mesh::default();
    let base = path.parent().unwrap_or(Path::new("."));
    match materials {
        Ok(materials) => {
            for (i, m) in materials.iter().enumerate() {
                let kd = m.diffuse.unwrap_or([1.0; 3]);
                let alpha = m.dissolve.unwrap_or(1.0);
                let texture = match &m.diffuse_texture {
                    Some(file) => {
                        let file = base.join(texture_file(file));
                        let bytes = std::fs::read(&file).map_err(|source| FormatError::io(&file, source))?;
                        let (tex, downsampled) = Texture::decode(&bytes, [Wrap::Repeat; 2]).map_err(|e| {
                            error(path, format!("materials[{i}].map_Kd"), format!("{}: {e}", file.display()))
                        })?;
                        if downsampled {
                            mesh.warnings.push(format!("texture {} was downsampled", file.display()));
                        }
                        mesh.textures.push(tex);
                        Some(mesh.textures.len() - 1)
                    }
                    None => None,
                };
                let name = if m.name.is_empty() { format!("material{i}") } else { m.name.clone() };
                mesh.materials.push(MeshMaterial {
                    name,
                    base_color: [kd[0], kd[1], kd[2], alpha],
                    base_color_texture: texture,
                    shininess: m.shininess.filter(|s| *s > 0.0),
                });
            }
        }
        // No MTL named is fine; one named but unreadable changes the colours, so it is an error.
        Err(_) if models.iter().all(|m| m.mesh.material_id.is_none()) => {}
        Err(e) => return Err(error(path, "mtllib", e.to_string())),
    }
    let default_material = mesh.materials.len() as u32;
    mesh.materials.push(MeshMaterial::default_white());
    for (node, model) in models.iter().enumerate() {
        let m = &model.mesh;
        let n = m.positions.len() / 3;
        let field = |what: &str| format!("objects[{node}].{what}");
        if m.texcoords.len() != 2 * n && !m.texcoords.is_empty() {
            return Err(error(path, field("vt"), "texture coordinates do not match the vertices"));
        }
        if m.vertex_color.len() != 3 * n && !m.vertex_color.is_empty() {
            return Err(error(path, field("v"), "vertex colours do not match the vertices"));
        }
        let material = match m.material_id {
            Some(id) if id < default_material as usize => id as u32,
            Some(id) => return Err(error(path, field("usemtl"), format!("material {id} does not exist"))),
            None => default_material,
        };
        let base_index = mesh.positions.len() as u32;
        for v in 0..n {
            let p = [m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]];
            if !p.iter().all(|x| x.is_finite()) {
                return Err(error(path, field("v"), format!("vertex {v} is not finite")));
            }
            mesh.positions.push(p);
            mesh.uvs.push(if m.texcoords.is_empty() {
                [0.0; 2]
            } else {
                [m.texcoords[2 * v], 1.0 - m.texcoords[2 * v + 1]]
            });
            mesh.colors.push(if m.vertex_color.is_empty() {
                [1.0; 4]
            } else {
                let c = &m.vertex_color[3 * v..3 * v + 3];
                [c[0], c[1], c[2], 1.0]
            });
        }
        for t in m.indices.chunks_exact(3) {
            if t.iter().any(|&i| i as usize >= n) {
                return Err(error(path, field("f"), format!("face names vertex {:?} of {n}", t)));
            }
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                continue;
            }
            mesh.triangles.push([base_index + t[0], base_index + t[1], base_index + t[2]]);
            mesh.triangle_material.push(material);
            mesh.triangle_node.push(node as u32);
        }
        mesh.node_names.push(if model.name.is_empty() { format!("object{node}") } else { model.name.clone() });
    }
    mesh.require_triangles(path)
}
