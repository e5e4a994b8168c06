//! STL, binary or ASCII, read by the `stl_io` crate. STL carries neither units nor axes; as
//! Blender (and every slicer) reads it, it is Z-up, so it is turned to glTF's Y-up here, one unit
//! a metre. It has no colour: the surface is white.

use std::path::Path;

use super::types::Mesh;
use crate::formats::FormatError;

/// Z-up (Blender, STL, PLY scans) to glTF's Y-up: `(x, y, z) → (x, z, −y)`.
pub(super) fn z_up_to_y_up(p: [f32; 3]) -> [f32; 3] {
    [p[0], p[2], -p[1]]
}

pub fn load_stl(path: &Path) -> Result<Mesh, FormatError> {
    let file = std::fs::File::open(path).map_err(|source| FormatError::io(path, source))?;
    let mut reader = std::io::BufReader::new(file);
    let stl = stl_io::read_stl(&mut reader).map_err(|e| FormatError::MeshField {
        path: path.to_path_buf(),
        field: "facets".into(),
        message: e.to_string(),
    })?;
    let mut mesh = Mesh::default();
    for (i, v) in stl.vertices.iter().enumerate() {
        if !v.0.iter().all(|x| x.is_finite()) {
            return Err(FormatError::MeshField {
                path: path.to_path_buf(),
                field: format!("vertex {i}"),
                message: "not finite".into(),
            });
        }
        mesh.positions.push(z_up_to_y_up(v.0));
    }
    let n = mesh.positions.len();
    mesh.uvs = vec![[0.0; 2]; n];
    mesh.colors = vec![[1.0; 4]; n];
    for f in &stl.faces {
        let [a, b, c] = f.vertices;
        if a == b || b == c || a == c || a.max(b).max(c) >= n {
            continue;
        }
        mesh.triangles.push([a as u32, b as u32, c as u32]);
        mesh.triangle_material.push(0);
        mesh.triangle_node.push(0);
    }
    mesh.finish_single_object(path)
}
