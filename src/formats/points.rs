//! Plain point-cloud PLYs (`x y z [red green blue] [nx ny nz]`, as COLMAP, LiDAR and
//! photogrammetry tools write them): the points as stored. Turning them into Gaussians (sizes
//! from the neighbour spacing) is `prepare::points`'s job.

use std::io::Cursor;
use std::path::Path;

use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Property as PlyValue};

use super::ply::header;
use super::FormatError;

/// Points with optional colour (display sRGB in [0, 1]) and normal, in the file's coordinates.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    pub positions: Vec<[f32; 3]>,
    pub colors: Option<Vec<[f32; 3]>>,
    pub normals: Option<Vec<[f32; 3]>>,
}

/// True when the PLY header at the start of `bytes` declares a non-empty `face` element.
pub fn ply_has_faces(bytes: &[u8]) -> bool {
    let Some(end) = bytes.windows(10).position(|w| w == b"end_header") else { return false };
    String::from_utf8_lossy(&bytes[..end]).lines().any(|l| {
        let mut t = l.split_whitespace();
        t.next() == Some("element")
            && t.next() == Some("face")
            && t.next().and_then(|n| n.parse::<u64>().ok()).is_some_and(|n| n > 0)
    })
}

/// True for a PLY header whose vertices are plain points: `x y z`, no `f_dc_0` /
/// `packed_position` (splats) and no faces (meshes).
pub fn is_point_cloud_header(head: &[u8]) -> bool {
    if ply_has_faces(head) {
        return false;
    }
    let Some(end) = head.windows(10).position(|w| w == b"end_header") else { return false };
    let text = String::from_utf8_lossy(&head[..end]);
    let props: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("element vertex"))
        .skip(1)
        .take_while(|l| !l.starts_with("element"))
        .filter_map(|l| l.split_whitespace().last())
        .collect();
    ["x", "y", "z"].iter().all(|p| props.contains(p))
        && !props.contains(&"f_dc_0")
        && !props.contains(&"packed_position")
}

fn number(v: &PlyValue) -> Option<f32> {
    super::ply::ply_number(v).map(|x| x as f32)
}

/// Reads a point-cloud PLY's vertices (colours scaled from 8/16-bit to [0, 1]); a missing or
/// non-finite value is an error naming the property and the row.
pub fn read_points(path: &Path) -> Result<PointCloud, FormatError> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::io(path, source))?;
    let err = |field: String, message: String| FormatError::MeshField { path: path.to_path_buf(), field, message };
    let hdr = header::parse(path, &bytes)?;
    hdr.check_min_sizes(path, bytes.len())?;
    let mut cursor = Cursor::new(&bytes[hdr.body_offset..]);
    let parser = Parser::<DefaultElement>::new();
    let mut rows = None;
    for (name, def) in &hdr.raw.elements {
        let r = parser
            .read_payload_for_element(&mut cursor, def, &hdr.raw)
            .map_err(|e| err(format!("element `{name}`"), e.to_string().replace(['\n', '\t'], " ")))?;
        if name == "vertex" {
            rows = Some(r);
            break;
        }
    }
    let rows = rows.ok_or_else(|| err("element `vertex`".into(), "missing".into()))?;
    let vertex = hdr.element("vertex").ok_or_else(|| err("element `vertex`".into(), "missing".into()))?;
    let has = |names: [&str; 3]| names.iter().all(|n| vertex.has_property(n));
    let colour_scale = |v: &PlyValue| match v {
        PlyValue::UChar(_) => 1.0 / 255.0,
        PlyValue::UShort(_) => 1.0 / 65535.0,
        _ => 1.0,
    };
    let mut points = PointCloud {
        positions: Vec::with_capacity(rows.len()),
        colors: has(["red", "green", "blue"]).then(Vec::new),
        normals: has(["nx", "ny", "nz"]).then(Vec::new),
    };
    for (i, row) in rows.iter().enumerate() {
        let get3 = |names: [&str; 3]| -> Result<[f32; 3], FormatError> {
            let mut out = [0.0; 3];
            for (o, n) in out.iter_mut().zip(names) {
                let v = row
                    .get(n)
                    .ok_or_else(|| err(format!("element `vertex` property `{n}`"), format!("missing in row {i}")))?;
                let x = number(v)
                    .ok_or_else(|| err(format!("element `vertex` property `{n}`"), "not a number".into()))?
                    * if n.len() > 2 { colour_scale(v) } else { 1.0 };
                if !x.is_finite() {
                    return Err(err(format!("element `vertex` property `{n}`"), format!("row {i} is not finite")));
                }
                *o = x;
            }
            Ok(out)
        };
        points.positions.push(get3(["x", "y", "z"])?);
        if let Some(c) = points.colors.as_mut() {
            c.push(get3(["red", "green", "blue"])?.map(|x| x.clamp(0.0, 1.0)));
        }
        if let Some(n) = points.normals.as_mut() {
            n.push(get3(["nx", "ny", "nz"])?);
        }
    }
    Ok(points)
}
