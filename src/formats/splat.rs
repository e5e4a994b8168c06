//! antimatter15 `.splat`: 32 bytes per Gaussian, no header, SH degree 0, PLY axes (RDF):
//! position 3 × f32, linear scale 3 × f32, colour RGBA u8 (`rgb = (0.5 + C0 · dc) · 255`,
//! `a = opacity · 255`), rotation u8 × 4 (`w x y z`, `q · 128 + 128`).

use std::io::Write;
use std::path::Path;

use super::FormatError;
use crate::gaussians::sh::C0;
use crate::gaussians::Cloud;

pub const ROW_BYTES: usize = 32;

pub fn read_splat_bytes(path: &Path, bytes: &[u8]) -> Result<Cloud, FormatError> {
    if !bytes.len().is_multiple_of(ROW_BYTES) {
        return Err(FormatError::invalid(
            path,
            "file size",
            format!("{} bytes is not a multiple of 32 (truncated, or not a .splat file)", bytes.len()),
        ));
    }
    let n = bytes.len() / ROW_BYTES;
    let mut c = Cloud::with_capacity(n, 0);
    let f = |row: &[u8], k: usize| f32::from_le_bytes([row[k * 4], row[k * 4 + 1], row[k * 4 + 2], row[k * 4 + 3]]);
    for row in bytes.chunks_exact(ROW_BYTES) {
        c.positions.push([f(row, 0), f(row, 1), f(row, 2)]);
        c.scales.push([f(row, 3), f(row, 4), f(row, 5)]);
        c.sh_dc.push([0, 1, 2].map(|k| (row[24 + k] as f32 / 255.0 - 0.5) / C0));
        c.opacities.push(row[27] as f32 / 255.0);
        let q = [0, 1, 2, 3].map(|k| (row[28 + k] as f32 - 128.0) / 128.0);
        c.rotations.push(super::normalize_quat(q));
        c.material_ids.push(0);
        c.interior.push(false);
    }
    Ok(c)
}

/// Writes SH degree 0 only (the format has no higher bands).
pub fn write_splat<W: Write>(mut w: W, cloud: &Cloud) -> Result<(), FormatError> {
    let to_u8 = |x: f32| x.round().clamp(0.0, 255.0) as u8;
    let mut buf = Vec::with_capacity(cloud.len().min(1 << 16) * ROW_BYTES);
    for i in 0..cloud.len() {
        for v in cloud.positions[i].iter().chain(&cloud.scales[i]) {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        for d in cloud.sh_dc[i] {
            buf.push(to_u8((0.5 + C0 * d) * 255.0));
        }
        buf.push(to_u8(cloud.opacities[i] * 255.0));
        for q in super::normalize_quat(cloud.rotations[i]) {
            buf.push(to_u8(q * 128.0 + 128.0));
        }
        if buf.len() >= (1 << 16) * ROW_BYTES {
            w.write_all(&buf)?;
            buf.clear();
        }
    }
    w.write_all(&buf)?;
    w.flush()?;
    Ok(())
}
