//! INRIA 3DGS PLY reader: a direct, parallel path for binary files with fixed-size rows (any
//! scalar types, either endianness; the all-float32 little-endian layout gets a specialised
//! inner loop), and ply-rs for ASCII and files with list properties before the vertices.

use std::io::Cursor;
use std::path::Path;

use ply_rs::parser::Parser;
use ply_rs::ply::{DefaultElement, Encoding, Property as PlyValue};
use rayon::prelude::*;

use super::header::{self, Element, Header, ScalarType};
use crate::formats::{activate_opacity, activate_scale, normalize_quat, FormatError, RAW_PREFIX};
use crate::gaussians::{Cloud, ExtraAttribute};

/// Rows decoded per parallel task.
const BLOCK_ROWS: usize = 8192;

/// Where a vertex property goes in the cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    Pos(usize),
    Normal(usize),
    Dc(usize),
    /// Offset inside the Gaussian's `[coeff][channel]` rest block.
    Rest(usize),
    Opacity,
    Scale(usize),
    Rot(usize),
    Material,
    Interior,
    Extra(usize),
}

/// One vertex property: target, byte offset in the row, type.
#[derive(Debug, Clone, Copy)]
struct Column {
    target: Target,
    offset: usize,
    scalar: ScalarType,
}

/// Names of the raw-value extras, in the order the reader appends them.
pub(crate) const RAW_NAMES: [&str; 8] =
    ["raw:opacity", "raw:scale_0", "raw:scale_1", "raw:scale_2", "raw:rot_0", "raw:rot_1", "raw:rot_2", "raw:rot_3"];

struct Plan {
    columns: Vec<Column>,
    sh_degree: u8,
    has_normals: bool,
    extra_names: Vec<String>,
    row_size: usize,
}

fn plan(path: &Path, vertex: &Element) -> Result<Plan, FormatError> {
    let field = |p: &str| format!("element `vertex` property `{p}`");
    for p in &vertex.properties {
        if p.scalar.is_none() {
            return Err(FormatError::invalid(path, field(&p.name), "is a list; splat vertices need scalar properties"));
        }
    }
    let rest_count = vertex.properties.iter().filter(|p| p.name.starts_with("f_rest_")).count();
    let sh_degree = match rest_count {
        0 => 0,
        9 => 1,
        24 => 2,
        45 => 3,
        n => {
            return Err(FormatError::invalid(
                path,
                "element `vertex` f_rest_*",
                format!("{n} f_rest properties; SH degree 1, 2, 3 need 9, 24, 45"),
            ))
        }
    };
    let per_channel = rest_count / 3;
    let has_normals = ["nx", "ny", "nz"].iter().all(|n| vertex.has_property(n));
    let mut columns = Vec::with_capacity(vertex.properties.len());
    let mut extra_names = Vec::new();
    let mut offset = 0;
    for p in &vertex.properties {
        let scalar = p.scalar.unwrap_or(ScalarType::Float);
        let target = match p.name.as_str() {
            "x" => Target::Pos(0),
            "y" => Target::Pos(1),
            "z" => Target::Pos(2),
            "nx" if has_normals => Target::Normal(0),
            "ny" if has_normals => Target::Normal(1),
            "nz" if has_normals => Target::Normal(2),
            "f_dc_0" => Target::Dc(0),
            "f_dc_1" => Target::Dc(1),
            "f_dc_2" => Target::Dc(2),
            "opacity" => Target::Opacity,
            "scale_0" => Target::Scale(0),
            "scale_1" => Target::Scale(1),
            "scale_2" => Target::Scale(2),
            "rot_0" => Target::Rot(0),
            "rot_1" => Target::Rot(1),
            "rot_2" => Target::Rot(2),
            "rot_3" => Target::Rot(3),
            "material_id" => Target::Material,
            "interior" => Target::Interior,
            name if name.starts_with("f_rest_") => {
                let k: usize =
                    name["f_rest_".len()..].parse().ok().filter(|k| *k < rest_count).ok_or_else(|| {
                        FormatError::invalid(path, field(name), format!("index outside 0..{rest_count}"))
                    })?;
                // File: channel-major (all R, then G, then B); cloud: [coeff][channel].
                let (channel, coeff) = (k / per_channel, k % per_channel);
                Target::Rest(coeff * 3 + channel)
            }
            name if name.starts_with(RAW_PREFIX) => {
                return Err(FormatError::invalid(path, field(name), "uses the reserved `raw:` prefix"))
            }
            name => {
                extra_names.push(name.to_string());
                Target::Extra(extra_names.len() - 1)
            }
        };
        if columns.iter().any(|c: &Column| c.target == target) {
            return Err(FormatError::invalid(path, field(&p.name), "appears twice"));
        }
        columns.push(Column { target, offset, scalar });
        offset += header::scalar_size(scalar);
    }
    let required = [
        ("x", Target::Pos(0)),
        ("y", Target::Pos(1)),
        ("z", Target::Pos(2)),
        ("f_dc_0", Target::Dc(0)),
        ("f_dc_1", Target::Dc(1)),
        ("f_dc_2", Target::Dc(2)),
        ("opacity", Target::Opacity),
        ("scale_0", Target::Scale(0)),
        ("scale_1", Target::Scale(1)),
        ("scale_2", Target::Scale(2)),
        ("rot_0", Target::Rot(0)),
        ("rot_1", Target::Rot(1)),
        ("rot_2", Target::Rot(2)),
        ("rot_3", Target::Rot(3)),
    ];
    for (name, target) in required {
        if !columns.iter().any(|c| c.target == target) {
            return Err(FormatError::invalid(
                path,
                field(name),
                "is missing (a 3DGS PLY needs x y z f_dc_0..2 opacity scale_0..2 rot_0..3)",
            ));
        }
    }
    Ok(Plan { columns, sh_degree, has_normals, extra_names, row_size: offset })
}

/// Mutable views of one block of rows in the output cloud.
struct Rows<'a> {
    pos: &'a mut [[f32; 3]],
    normals: &'a mut [[f32; 3]],
    dc: &'a mut [[f32; 3]],
    rest: &'a mut [f32],
    ops: &'a mut [f32],
    scales: &'a mut [[f32; 3]],
    rots: &'a mut [[f32; 4]],
    mats: &'a mut [u32],
    interior: &'a mut [bool],
    /// User extras followed by the eight raw columns ([`RAW_NAMES`]).
    extras: Vec<&'a mut [f32]>,
    first_row: usize,
}

impl Rows<'_> {
    #[inline(always)]
    fn put(&mut self, i: usize, target: Target, v: f32, n_user: usize, rest_per: usize) -> Result<(), String> {
        match target {
            Target::Pos(a) => self.pos[i][a] = v,
            Target::Normal(a) => self.normals[i][a] = v,
            Target::Dc(a) => self.dc[i][a] = v,
            Target::Rest(k) => self.rest[i * rest_per + k] = v,
            Target::Opacity => {
                self.extras[n_user][i] = v;
                self.ops[i] = activate_opacity(v);
            }
            Target::Scale(a) => {
                self.extras[n_user + 1 + a][i] = v;
                self.scales[i][a] = activate_scale(v);
            }
            Target::Rot(a) => {
                self.extras[n_user + 4 + a][i] = v;
                self.rots[i][a] = v;
            }
            Target::Material => {
                if !(v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f32) {
                    return Err(format!("material_id {v} at row {} is not a non-negative integer", self.first_row + i));
                }
                self.mats[i] = v as u32;
            }
            Target::Interior => self.interior[i] = v != 0.0,
            Target::Extra(e) => self.extras[e][i] = v,
        }
        Ok(())
    }

    #[inline(always)]
    fn finish_row(&mut self, i: usize) {
        self.rots[i] = normalize_quat(self.rots[i]);
    }
}

/// Splits `v` into `n_blocks` consecutive slices of `stride` items (the last may be shorter);
/// a zero stride yields empty slices.
fn split<T>(v: &mut [T], stride: usize, n_blocks: usize) -> std::vec::IntoIter<&mut [T]> {
    let parts: Vec<&mut [T]> = if stride == 0 {
        (0..n_blocks).map(|_| <&mut [T]>::default()).collect()
    } else {
        v.chunks_mut(stride).collect()
    };
    parts.into_iter()
}

fn empty_cloud(n: usize, plan: &Plan) -> Cloud {
    let per = ((plan.sh_degree as usize + 1).pow(2) - 1) * 3;
    let mut extras: Vec<ExtraAttribute> =
        plan.extra_names.iter().map(|name| ExtraAttribute { name: name.clone(), values: vec![0.0; n] }).collect();
    extras.extend(RAW_NAMES.iter().map(|name| ExtraAttribute { name: name.to_string(), values: vec![0.0; n] }));
    Cloud {
        positions: vec![[0.0; 3]; n],
        scales: vec![[0.0; 3]; n],
        rotations: vec![[0.0; 4]; n],
        opacities: vec![0.0; n],
        sh_degree: plan.sh_degree,
        sh_dc: vec![[0.0; 3]; n],
        sh_rest: vec![0.0; n * per],
        normals: plan.has_normals.then(|| vec![[0.0; 3]; n]),
        material_ids: vec![0; n],
        interior: vec![false; n],
        extras,
    }
}

/// Mutable block views over a whole cloud, `block` rows each.
fn blocks(cloud: &mut Cloud, block: usize) -> Vec<Rows<'_>> {
    let n = cloud.positions.len();
    let n_blocks = n.div_ceil(block.max(1));
    let per = cloud.sh_rest_per_channel() * 3;
    let mut pos = split(&mut cloud.positions, block, n_blocks);
    let mut normals = match cloud.normals.as_mut() {
        Some(v) => split(v, block, n_blocks),
        None => split(&mut [], 0, n_blocks),
    };
    let mut dc = split(&mut cloud.sh_dc, block, n_blocks);
    let mut rest = split(&mut cloud.sh_rest, block * per, n_blocks);
    let mut ops = split(&mut cloud.opacities, block, n_blocks);
    let mut scales = split(&mut cloud.scales, block, n_blocks);
    let mut rots = split(&mut cloud.rotations, block, n_blocks);
    let mut mats = split(&mut cloud.material_ids, block, n_blocks);
    let mut interior = split(&mut cloud.interior, block, n_blocks);
    let mut extras: Vec<_> = cloud.extras.iter_mut().map(|e| split(&mut e.values, block, n_blocks)).collect();
    (0..n_blocks)
        .map(|b| Rows {
            pos: pos.next().unwrap_or_default(),
            normals: normals.next().unwrap_or_default(),
            dc: dc.next().unwrap_or_default(),
            rest: rest.next().unwrap_or_default(),
            ops: ops.next().unwrap_or_default(),
            scales: scales.next().unwrap_or_default(),
            rots: rots.next().unwrap_or_default(),
            mats: mats.next().unwrap_or_default(),
            interior: interior.next().unwrap_or_default(),
            extras: extras.iter_mut().map(|e| e.next().unwrap_or_default()).collect(),
            first_row: b * block,
        })
        .collect()
}

#[inline(always)]
fn read_scalar(bytes: &[u8], t: ScalarType, big_endian: bool) -> f32 {
    macro_rules! get {
        ($ty:ty, $n:expr) => {{
            let mut a = [0u8; $n];
            a.copy_from_slice(&bytes[..$n]);
            if big_endian {
                <$ty>::from_be_bytes(a)
            } else {
                <$ty>::from_le_bytes(a)
            }
        }};
    }
    match t {
        ScalarType::Char => bytes[0] as i8 as f32,
        ScalarType::UChar => bytes[0] as f32,
        ScalarType::Short => get!(i16, 2) as f32,
        ScalarType::UShort => get!(u16, 2) as f32,
        ScalarType::Int => get!(i32, 4) as f32,
        ScalarType::UInt => get!(u32, 4) as f32,
        ScalarType::Float => get!(f32, 4),
        ScalarType::Double => get!(f64, 8) as f32,
    }
}

fn decode_binary(
    path: &Path,
    body: &[u8],
    plan: &Plan,
    cloud: &mut Cloud,
    big_endian: bool,
) -> Result<(), FormatError> {
    let n_user = plan.extra_names.len();
    let rest_per = cloud.sh_rest_per_channel() * 3;
    let row_size = plan.row_size;
    let all_f32_le = !big_endian && plan.columns.iter().all(|c| c.scalar == ScalarType::Float);
    let columns = &plan.columns;
    let work = blocks(cloud, BLOCK_ROWS);
    let result: Result<(), String> =
        work.into_par_iter().zip(body.par_chunks(BLOCK_ROWS * row_size)).try_for_each(|(mut rows, chunk)| {
            for (i, row) in chunk.chunks_exact(row_size).enumerate() {
                if all_f32_le {
                    for c in columns {
                        let mut a = [0u8; 4];
                        a.copy_from_slice(&row[c.offset..c.offset + 4]);
                        rows.put(i, c.target, f32::from_le_bytes(a), n_user, rest_per)?;
                    }
                } else {
                    for c in columns {
                        let v = read_scalar(&row[c.offset..], c.scalar, big_endian);
                        rows.put(i, c.target, v, n_user, rest_per)?;
                    }
                }
                rows.finish_row(i);
            }
            Ok(())
        });
    result.map_err(|problem| FormatError::invalid(path, "element `vertex`", problem))
}

fn value_to_f32(v: &PlyValue) -> Option<f32> {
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

/// The general case: ply-rs reads every element (ASCII, or lists before the vertices).
fn decode_general(path: &Path, bytes: &[u8], hdr: &Header, plan: &Plan, cloud: &mut Cloud) -> Result<(), FormatError> {
    let vertex = hdr.element("vertex").map(|e| e.properties.clone()).unwrap_or_default();
    let mut cursor = Cursor::new(&bytes[hdr.body_offset..]);
    let parser = Parser::<DefaultElement>::new();
    let mut rows_read = None;
    for (name, def) in &hdr.raw.elements {
        let rows = parser.read_payload_for_element(&mut cursor, def, &hdr.raw).map_err(|e| {
            FormatError::invalid(path, format!("element `{name}`"), e.to_string().replace('\n', " ").replace('\t', ""))
        })?;
        if name == "vertex" {
            rows_read = Some(rows);
            break;
        }
    }
    let rows = rows_read.ok_or_else(|| FormatError::invalid(path, "element `vertex`", "missing"))?;
    let n_user = plan.extra_names.len();
    let rest_per = cloud.sh_rest_per_channel() * 3;
    let n = rows.len();
    let mut work = blocks(cloud, n.max(1));
    let Some(out) = work.first_mut() else { return Ok(()) };
    for (i, row) in rows.iter().enumerate() {
        for (prop, col) in vertex.iter().zip(&plan.columns) {
            let v = row.get(&prop.name).and_then(value_to_f32).ok_or_else(|| {
                FormatError::invalid(path, format!("element `vertex` property `{}`", prop.name), "missing in a row")
            })?;
            out.put(i, col.target, v, n_user, rest_per)
                .map_err(|problem| FormatError::invalid(path, "element `vertex`", problem))?;
        }
        out.finish_row(i);
    }
    Ok(())
}

/// Reads an INRIA PLY (or a PlayCanvas compressed PLY, recognised by its header) from memory.
pub fn read_ply_bytes(path: &Path, bytes: &[u8]) -> Result<Cloud, FormatError> {
    let hdr = header::parse(path, bytes)?;
    let vertex = hdr
        .element("vertex")
        .ok_or_else(|| FormatError::invalid(path, "header", "no `element vertex` (not a splat PLY)"))?;
    if vertex.has_property("packed_position") {
        return crate::formats::compressed_ply::read(path, &hdr, bytes);
    }
    let plan = plan(path, vertex)?;
    if let Some(extra) = hdr.binary_end().map(|end| bytes.len().saturating_sub(end)).filter(|&b| b > 0) {
        log::warn!("{}: {extra} bytes of trailing data after the declared elements (ignored)", path.display());
    }
    let binary = !matches!(hdr.encoding, Encoding::Ascii);
    let offset = if binary { hdr.binary_offset_of(path, "vertex", bytes.len())? } else { None };
    match offset {
        Some(offset) => {
            let n = vertex.count;
            let body = &bytes[offset..offset + n * plan.row_size];
            let mut cloud = empty_cloud(n, &plan);
            decode_binary(path, body, &plan, &mut cloud, matches!(hdr.encoding, Encoding::BinaryBigEndian))?;
            Ok(cloud)
        }
        None => {
            hdr.check_min_sizes(path, bytes.len())?;
            let mut cloud = empty_cloud(vertex.count, &plan);
            decode_general(path, bytes, &hdr, &plan, &mut cloud)?;
            Ok(cloud)
        }
    }
}
