//! PlayCanvas / SuperSplat compressed PLY (read only): a `chunk` element of per-256-Gaussian
//! bounds and a `vertex` element of four packed u32 words, optionally an `sh` element of u8
//! `f_rest_*` (channel-major, like INRIA PLY).
//!
//! - position: 11/10/11 bits, a fraction of the chunk's `min_*..max_*`;
//! - rotation: top 2 bits the index (w x y z order) of the largest component, three 10-bit
//!   others in `[-1/√2, 1/√2]`;
//! - scale: 11/10/11 bits between `min_scale_*..max_scale_*` (log-scales);
//! - colour: RGBA 8 bits each; RGB a fraction of `min_r..max_r` when the chunk has colour
//!   bounds (else of 0..1) giving `0.5 + C0 · dc`, A the linear opacity;
//! - SH byte `b`: `(b/256 + 1/512 - 0.5) · 8` (with 0 and 255 mapped to the ends).

use std::path::Path;

use ply_rs::ply::Encoding;

use super::ply::header::{scalar_size, Element, Header, ScalarType};
use super::FormatError;
use crate::gaussians::sh::C0;
use crate::gaussians::Cloud;

const CHUNK: usize = 256;

/// Byte offsets of named properties in one element's rows.
struct RowReader<'a> {
    element: &'a Element,
    row_size: usize,
}

impl<'a> RowReader<'a> {
    fn new(path: &Path, element: &'a Element) -> Result<Self, FormatError> {
        let row_size = element
            .row_size()
            .ok_or_else(|| FormatError::invalid(path, format!("element `{}`", element.name), "has a list property"))?;
        Ok(Self { element, row_size })
    }

    /// Offset and type of property `name`.
    fn find(&self, path: &Path, name: &str) -> Result<(usize, ScalarType), FormatError> {
        let mut off = 0;
        for p in &self.element.properties {
            let t = p.scalar.unwrap_or(ScalarType::UChar);
            if p.name == name {
                return Ok((off, t));
            }
            off += scalar_size(t);
        }
        Err(FormatError::invalid(
            path,
            format!("element `{}` property `{name}`", self.element.name),
            "is missing (needed by the compressed PLY layout)",
        ))
    }
}

fn get(row: &[u8], (off, t): (usize, ScalarType)) -> f32 {
    let w = |n: usize| {
        let mut a = [0u8; 8];
        a[..n].copy_from_slice(&row[off..off + n]);
        a
    };
    match t {
        ScalarType::Float => f32::from_le_bytes([row[off], row[off + 1], row[off + 2], row[off + 3]]),
        ScalarType::Double => f64::from_le_bytes(w(8)) as f32,
        ScalarType::UInt => u32::from_le_bytes([row[off], row[off + 1], row[off + 2], row[off + 3]]) as f32,
        ScalarType::Int => i32::from_le_bytes([row[off], row[off + 1], row[off + 2], row[off + 3]]) as f32,
        ScalarType::UShort => u16::from_le_bytes([row[off], row[off + 1]]) as f32,
        ScalarType::Short => i16::from_le_bytes([row[off], row[off + 1]]) as f32,
        ScalarType::UChar => row[off] as f32,
        ScalarType::Char => row[off] as i8 as f32,
    }
}

fn get_u32(path: &Path, name: &str, row: &[u8], (off, t): (usize, ScalarType)) -> Result<u32, FormatError> {
    if t != ScalarType::UInt && t != ScalarType::Int {
        return Err(FormatError::invalid(path, format!("element `vertex` property `{name}`"), "must be a 32-bit uint"));
    }
    Ok(u32::from_le_bytes([row[off], row[off + 1], row[off + 2], row[off + 3]]))
}

#[inline]
fn unorm(v: u32, bits: u32) -> f32 {
    let max = (1u32 << bits) - 1;
    (v & max) as f32 / max as f32
}

#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a * (1.0 - t) + b * t
}

pub fn read(path: &Path, hdr: &Header, bytes: &[u8]) -> Result<Cloud, FormatError> {
    if hdr.encoding != Encoding::BinaryLittleEndian {
        return Err(FormatError::invalid(path, "format", "compressed PLY must be binary_little_endian"));
    }
    let chunk = hdr
        .element("chunk")
        .ok_or_else(|| FormatError::invalid(path, "element `chunk`", "missing (needed with packed_position)"))?;
    let vertex = hdr.element("vertex").ok_or_else(|| FormatError::invalid(path, "element `vertex`", "missing"))?;
    let n = vertex.count;
    if chunk.count.saturating_mul(CHUNK) < n {
        return Err(FormatError::invalid(
            path,
            "element `chunk`",
            format!("{} chunks cover {} Gaussians, the file has {n}", chunk.count, chunk.count * CHUNK),
        ));
    }
    let chunk_off = hdr
        .binary_offset_of(path, "chunk", bytes.len())?
        .ok_or_else(|| FormatError::invalid(path, "header", "list properties are not allowed"))?;
    let vertex_off = hdr
        .binary_offset_of(path, "vertex", bytes.len())?
        .ok_or_else(|| FormatError::invalid(path, "header", "list properties are not allowed"))?;
    let sh = hdr.element("sh");
    let sh_off = match sh {
        Some(_) => hdr.binary_offset_of(path, "sh", bytes.len())?,
        None => None,
    };
    let cr = RowReader::new(path, chunk)?;
    let vr = RowReader::new(path, vertex)?;
    let bound_names = ["min_x", "min_y", "min_z", "max_x", "max_y", "max_z"];
    let scale_names = ["min_scale_x", "min_scale_y", "min_scale_z", "max_scale_x", "max_scale_y", "max_scale_z"];
    let colour_names = ["min_r", "min_g", "min_b", "max_r", "max_g", "max_b"];
    let mut bounds = Vec::with_capacity(6);
    for name in bound_names {
        bounds.push(cr.find(path, name)?);
    }
    let mut scale_bounds = Vec::with_capacity(6);
    for name in scale_names {
        scale_bounds.push(cr.find(path, name)?);
    }
    let colour_bounds: Option<Vec<_>> = colour_names.iter().map(|n| cr.find(path, n).ok()).collect();
    let pp = vr.find(path, "packed_position")?;
    let pr = vr.find(path, "packed_rotation")?;
    let ps = vr.find(path, "packed_scale")?;
    let pc = vr.find(path, "packed_color")?;

    let (sh_degree, sh_cols) = match (sh, sh_off) {
        (Some(e), Some(off)) => {
            if e.count != n {
                return Err(FormatError::invalid(path, "element `sh`", format!("{} rows, vertex has {n}", e.count)));
            }
            let r = RowReader::new(path, e)?;
            let k = e.properties.len();
            let degree = match k {
                9 => 1,
                24 => 2,
                45 => 3,
                _ => {
                    return Err(FormatError::invalid(path, "element `sh`", format!("{k} properties; need 9, 24 or 45")))
                }
            };
            let mut cols = Vec::with_capacity(k);
            for j in 0..k {
                cols.push(r.find(path, &format!("f_rest_{j}"))?);
            }
            (degree, Some((off, r.row_size, cols)))
        }
        _ => (0, None),
    };
    let per = (sh_degree as usize + 1).pow(2) - 1;
    let mut c = Cloud::with_capacity(n, sh_degree);
    let chunk_rows = &bytes[chunk_off..chunk_off + chunk.count * cr.row_size];
    let vertex_rows = &bytes[vertex_off..vertex_off + n * vr.row_size];
    for (i, row) in vertex_rows.chunks_exact(vr.row_size).enumerate() {
        let ch = &chunk_rows[(i / CHUNK) * cr.row_size..(i / CHUNK + 1) * cr.row_size];
        let b: Vec<f32> = bounds.iter().map(|&p| get(ch, p)).collect();
        let p = get_u32(path, "packed_position", row, pp)?;
        c.positions.push([
            lerp(b[0], b[3], unorm(p >> 21, 11)),
            lerp(b[1], b[4], unorm(p >> 11, 10)),
            lerp(b[2], b[5], unorm(p, 11)),
        ]);
        let r = get_u32(path, "packed_rotation", row, pr)?;
        let norm = std::f32::consts::SQRT_2;
        let abc = [(unorm(r >> 20, 10) - 0.5) * norm, (unorm(r >> 10, 10) - 0.5) * norm, (unorm(r, 10) - 0.5) * norm];
        let m = (1.0 - abc.iter().map(|v| v * v).sum::<f32>()).max(0.0).sqrt();
        let q = match r >> 30 {
            0 => [m, abc[0], abc[1], abc[2]],
            1 => [abc[0], m, abc[1], abc[2]],
            2 => [abc[0], abc[1], m, abc[2]],
            _ => [abc[0], abc[1], abc[2], m],
        };
        c.rotations.push(super::normalize_quat(q));
        let s = get_u32(path, "packed_scale", row, ps)?;
        let sb: Vec<f32> = scale_bounds.iter().map(|&p| get(ch, p)).collect();
        c.scales.push([
            lerp(sb[0], sb[3], unorm(s >> 21, 11)).exp(),
            lerp(sb[1], sb[4], unorm(s >> 11, 10)).exp(),
            lerp(sb[2], sb[5], unorm(s, 11)).exp(),
        ]);
        let col = get_u32(path, "packed_color", row, pc)?;
        let t = [unorm(col >> 24, 8), unorm(col >> 16, 8), unorm(col >> 8, 8)];
        let rgb = match &colour_bounds {
            Some(cb) => [0, 1, 2].map(|k| lerp(get(ch, cb[k]), get(ch, cb[k + 3]), t[k])),
            None => t,
        };
        c.sh_dc.push(rgb.map(|v| (v - 0.5) / C0));
        c.opacities.push(unorm(col, 8));
        if let Some((off, row_size, cols)) = &sh_cols {
            let srow = &bytes[off + i * row_size..off + (i + 1) * row_size];
            let start = c.sh_rest.len();
            c.sh_rest.resize(start + per * 3, 0.0);
            for (k, &(o, _)) in cols.iter().enumerate() {
                let byte = srow[o];
                let t = match byte {
                    0 => 0.0,
                    255 => 1.0,
                    b => (b as f32 + 0.5) / 256.0,
                };
                let (channel, coeff) = (k / per, k % per);
                c.sh_rest[start + coeff * 3 + channel] = (t - 0.5) * 8.0;
            }
        }
        c.material_ids.push(0);
        c.interior.push(false);
    }
    Ok(c)
}
