//! Plain point-cloud PLYs (`x y z [red green blue] [nx ny nz]`, as COLMAP, LiDAR and
//! photogrammetry tools write them) turned into Gaussians: each point one Gaussian whose size is
//! the mean distance to its 3 nearest neighbours, flat along the normal where one is given,
//! isotropic otherwise, opaque, coloured by the point colour (display sRGB, the 3DGS convention;
//! grey when absent). Coordinates stay as stored, as for splat PLYs.

use std::io::Cursor;
use std::num::NonZeroUsize;
use std::path::Path;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Property as PlyValue};
use rayon::prelude::*;

use super::mesh::sample::frame_quaternion;
use super::AssetError;
use crate::formats::ply::header;
use crate::gaussians::Cloud;

const C0: f32 = 0.282_094_8;
/// Thickness of a Gaussian along its point's normal, relative to its size.
const NORMAL_SCALE: f32 = 0.1;

/// True for a PLY whose vertices are plain points: `x y z`, no `f_dc_0` / `packed_position`
/// (splats) and no faces (meshes).
pub fn is_point_cloud_ply(path: &Path) -> bool {
    if !path.extension().is_some_and(|e| e.eq_ignore_ascii_case("ply")) {
        return false;
    }
    let mut head = Vec::new();
    let read = std::fs::File::open(path)
        .and_then(|f| std::io::Read::read_to_end(&mut std::io::Read::take(f, 64 * 1024), &mut head));
    if read.is_err() || crate::formats::ply_has_faces(&head) {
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
    Some(match *v {
        PlyValue::Char(x) => x as f32,
        PlyValue::UChar(x) => x as f32,
        PlyValue::Short(x) => x as f32,
        PlyValue::UShort(x) => x as f32,
        PlyValue::Int(x) => x as f32,
        PlyValue::UInt(x) => x as f32,
        PlyValue::Float(x) => x,
        PlyValue::Double(x) => x as f32,
        _ => return None,
    })
}

/// Points with optional colour (display sRGB in [0, 1]) and normal.
struct Points {
    positions: Vec<[f32; 3]>,
    colors: Option<Vec<[f32; 3]>>,
    normals: Option<Vec<[f32; 3]>>,
}

fn read_points(path: &Path) -> Result<Points, AssetError> {
    let bytes = std::fs::read(path).map_err(|source| AssetError::Io { path: path.to_path_buf(), source })?;
    let err = |field: String, message: String| AssetError::MeshField { path: path.to_path_buf(), field, message };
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
    let mut points = Points {
        positions: Vec::with_capacity(rows.len()),
        colors: has(["red", "green", "blue"]).then(Vec::new),
        normals: has(["nx", "ny", "nz"]).then(Vec::new),
    };
    for (i, row) in rows.iter().enumerate() {
        let get3 = |names: [&str; 3]| -> Result<[f32; 3], AssetError> {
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

/// Reads a point-cloud PLY as Gaussians and a note saying that it was points.
pub fn point_cloud_gaussians(path: &Path) -> Result<(Cloud, String), AssetError> {
    let points = read_points(path)?;
    let n = points.positions.len();
    if n < 2 {
        return Err(AssetError::invalid(path.display().to_string(), format!("{n} points: too few to size Gaussians")));
    }
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&points.positions);
    let k = NonZeroUsize::new(4.min(n)).unwrap_or(NonZeroUsize::MIN);
    let mut spacing: Vec<f32> = points
        .positions
        .par_iter()
        .map(|p| {
            let nn = tree.nearest_n::<SquaredEuclidean>(p, k);
            let d: Vec<f32> = nn.iter().skip(1).map(|x| x.distance.sqrt()).filter(|d| *d > 0.0).collect();
            if d.is_empty() {
                0.0
            } else {
                d.iter().sum::<f32>() / d.len() as f32
            }
        })
        .collect();
    // Duplicated points have no spacing of their own: give them the median.
    let mut sorted: Vec<f32> = spacing.iter().copied().filter(|d| *d > 0.0).collect();
    sorted.sort_by(f32::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(1e-3);
    for s in &mut spacing {
        if !(*s > 0.0) {
            *s = median;
        }
    }
    let mut cloud = Cloud::with_capacity(n, 0);
    for i in 0..n {
        let s = spacing[i];
        let normal =
            points.normals.as_ref().map(|v| v[i]).filter(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) > 1e-12);
        let (rotation, scale) = match normal {
            Some(nv) => {
                let len = (nv[0] * nv[0] + nv[1] * nv[1] + nv[2] * nv[2]).sqrt();
                let nn = nv.map(|x| x / len);
                let helper = if nn[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
                let t1 = normalize(cross(helper, nn));
                let t2 = cross(nn, t1);
                (frame_quaternion(t1, t2, nn), [s, s, (s * NORMAL_SCALE).max(1e-7)])
            }
            None => ([1.0, 0.0, 0.0, 0.0], [s; 3]),
        };
        let color = points.colors.as_ref().map_or([0.5; 3], |c| c[i]);
        cloud.positions.push(points.positions[i]);
        cloud.scales.push(scale);
        cloud.rotations.push(rotation);
        cloud.opacities.push(1.0);
        cloud.sh_dc.push(color.map(|c| (c - 0.5) / C0));
        cloud.material_ids.push(0);
        cloud.interior.push(false);
    }
    let what = match (points.colors.is_some(), points.normals.is_some()) {
        (true, true) => "coloured points with normals",
        (true, false) => "coloured points",
        (false, true) => "uncoloured points with normals (grey)",
        (false, false) => "uncoloured points (grey)",
    };
    let note =
        format!("{n} {what}, not splats: one Gaussian per point, sized by the neighbour spacing (median {median:.4})");
    Ok((cloud, note))
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalize(a: [f32; 3]) -> [f32; 3] {
    let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(f32::MIN_POSITIVE);
    a.map(|x| x / l)
}
