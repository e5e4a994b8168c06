//! PLY triangle meshes: files with a `face` element (splat and point-cloud PLYs have none),
//! vertices `x y z` with optional `red green blue [alpha]` (8-bit sRGB or float) colours,
//! faces as `vertex_indices` lists (polygons fanned). Like Blender's importer, the coordinates
//! are taken as Z-up and turned to glTF's Y-up, one unit a metre.

use std::io::Cursor;
use std::path::Path;

use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Property as PlyValue};

use super::stl::z_up_to_y_up;
use super::texture::{srgb8_to_linear, srgb_to_linear};
use super::types::Mesh;
use crate::formats::ply::header;
use crate::formats::FormatError;

fn indices(v: &PlyValue) -> Option<Vec<i64>> {
    Some(match v {
        PlyValue::ListChar(l) => l.iter().map(|&x| x as i64).collect(),
        PlyValue::ListUChar(l) => l.iter().map(|&x| x as i64).collect(),
        PlyValue::ListShort(l) => l.iter().map(|&x| x as i64).collect(),
        PlyValue::ListUShort(l) => l.iter().map(|&x| x as i64).collect(),
        PlyValue::ListInt(l) => l.iter().map(|&x| x as i64).collect(),
        PlyValue::ListUInt(l) => l.iter().map(|&x| x as i64).collect(),
        _ => return None,
    })
}

/// A colour channel: display sRGB, 8-bit or float in [0, 1], decoded to linear.
fn channel(v: &PlyValue) -> Option<f32> {
    match *v {
        PlyValue::UChar(x) => Some(srgb8_to_linear(x)),
        _ => crate::formats::ply::ply_number(v).map(|x| srgb_to_linear((x as f32).clamp(0.0, 1.0))),
    }
}

/// Vertex properties other than position, colour and normal, as painted weights (numeric
/// scalars only; a row lacking one reads 0).
fn extra_properties(vertices: &[DefaultElement]) -> Vec<super::types::VertexAttribute> {
    const KNOWN: [&str; 10] = ["x", "y", "z", "red", "green", "blue", "alpha", "nx", "ny", "nz"];
    let Some(first) = vertices.first() else { return Vec::new() };
    let mut names: Vec<&String> = first
        .iter()
        .filter(|(k, v)| !KNOWN.contains(&k.as_str()) && crate::formats::ply::ply_number(v).is_some())
        .map(|(k, _)| k)
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|name| super::types::VertexAttribute {
            name: name.clone(),
            values: vertices
                .iter()
                .map(|row| row.get(name).and_then(crate::formats::ply::ply_number).unwrap_or(0.0) as f32)
                .collect(),
        })
        .collect()
}

pub fn load_ply_mesh(path: &Path) -> Result<Mesh, FormatError> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::io(path, source))?;
    let field_err = |field: &str, message: String| FormatError::MeshField {
        path: path.to_path_buf(),
        field: field.into(),
        message,
    };
    let hdr = header::parse(path, &bytes)?;
    hdr.check_min_sizes(path, bytes.len())?;
    let mut cursor = Cursor::new(&bytes[hdr.body_offset..]);
    let parser = Parser::<DefaultElement>::new();
    let (mut vertices, mut faces) = (None, None);
    for (name, def) in &hdr.raw.elements {
        let rows = parser
            .read_payload_for_element(&mut cursor, def, &hdr.raw)
            .map_err(|e| field_err(&format!("element `{name}`"), e.to_string().replace(['\n', '\t'], " ")))?;
        match name.as_str() {
            "vertex" => vertices = Some(rows),
            "face" => faces = Some(rows),
            _ => {}
        }
        if vertices.is_some() && faces.is_some() {
            break;
        }
    }
    let vertices = vertices.ok_or_else(|| field_err("element `vertex`", "missing".into()))?;
    let faces = faces.ok_or_else(|| field_err("element `face`", "missing".into()))?;
    let mut mesh = Mesh::default();
    for (i, row) in vertices.iter().enumerate() {
        let coord = |k: &str| row.get(k).and_then(crate::formats::ply::ply_number).map(|x| x as f32);
        let (Some(x), Some(y), Some(z)) = (coord("x"), coord("y"), coord("z")) else {
            return Err(field_err("element `vertex`", format!("row {i} lacks numeric x, y, z")));
        };
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            return Err(field_err("element `vertex`", format!("row {i} is not finite")));
        }
        mesh.positions.push(z_up_to_y_up([x, y, z]));
        let c = |k: &str| row.get(k).and_then(channel);
        mesh.colors.push(match (c("red"), c("green"), c("blue")) {
            (Some(r), Some(g), Some(b)) => {
                let a = row.get("alpha").and_then(|v| match *v {
                    PlyValue::UChar(x) => Some(x as f32 / 255.0),
                    _ => crate::formats::ply::ply_number(v).map(|x| x as f32),
                });
                [r, g, b, a.unwrap_or(1.0)]
            }
            _ => [1.0; 4],
        });
        mesh.uvs.push([0.0; 2]);
    }
    mesh.vertex_attributes = extra_properties(&vertices);
    let n = mesh.positions.len() as i64;
    for (f, row) in faces.iter().enumerate() {
        let list = row
            .get("vertex_indices")
            .or_else(|| row.get("vertex_index"))
            .and_then(indices)
            .ok_or_else(|| field_err("element `face`", format!("row {f} has no vertex_indices list")))?;
        if let Some(bad) = list.iter().find(|&&i| i < 0 || i >= n) {
            return Err(field_err("element `face`", format!("row {f} names vertex {bad} of {n}")));
        }
        for k in 2..list.len() {
            let t = [list[0] as u32, list[k - 1] as u32, list[k] as u32];
            if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                mesh.triangles.push(t);
                mesh.triangle_material.push(0);
                mesh.triangle_node.push(0);
            }
        }
    }
    mesh.finish_single_object(path)
}
