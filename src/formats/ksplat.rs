//! GaussianSplats3D `.ksplat` (format 0.1+, compression levels 0–2), read only.
//!
//! A 4096-byte main header (`u8 major = 0, u8 minor ≥ 1`, `u32 sections @4`, `u32 count @16`,
//! `u16 compression @20`, `f32 SH min/max @36/@40`, 0 meaning ±1.5), then one 1024-byte header
//! per section (`u32 count @0, max count @4, bucket capacity @8, bucket count @12`,
//! `f32 block size @16`, `u16 bucket storage @20`, `u32 quantisation range @24`,
//! `u32 full buckets @32, partial buckets @36`, `u16 SH degree @40`), then per section the
//! partial bucket sizes, the bucket centres and `max count` splat records. Records: level 0 is
//! float32 position, scale (linear), quaternion w x y z; levels 1–2 are 16-bit positions
//! relative to their bucket centre and half-float scale and quaternion; then RGBA8 (colour as
//! displayed, opacity linear) and the SH rest coefficients band by band, channel-major within a
//! band (float32, half float, or 8 bits between the header's SH min and max). PLY frame.

use std::path::Path;

use super::FormatError;
use crate::gaussians::{sh, Cloud};

const MAIN_HEADER: usize = 4096;
const SECTION_HEADER: usize = 1024;

/// Bytes of (centre, scale, rotation, colour) and of one SH coefficient, per compression level.
const LAYOUT: [(usize, usize, usize, usize, usize); 3] = [(12, 12, 16, 4, 4), (6, 6, 8, 4, 2), (6, 6, 8, 4, 1)];

fn u16_at(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([b[o], b[o + 1]])
}
fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}
fn f32_at(b: &[u8], o: usize) -> f32 {
    f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

/// IEEE half float to f32.
fn half(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let man = (h & 0x3ff) as f32;
    match exp {
        0 => sign * man * 2f32.powi(-24),
        31 => {
            if man == 0.0 {
                sign * f32::INFINITY
            } else {
                f32::NAN
            }
        }
        _ => sign * (1.0 + man / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// One section's header, with the byte ranges of its parts checked against the file.
struct Section {
    count: usize,
    capacity: usize,
    buckets: usize,
    block: f32,
    range: f32,
    full: usize,
    partial: usize,
    degree: u8,
    /// Offsets of the partial sizes, the bucket centres and the records.
    sizes_at: usize,
    centres_at: usize,
    records_at: usize,
    record: usize,
}

fn sections(path: &Path, b: &[u8], n_sections: usize, level: usize) -> Result<Vec<Section>, FormatError> {
    let (c, s, r, col, shb) = LAYOUT[level];
    let mut at = MAIN_HEADER + n_sections * SECTION_HEADER;
    let mut out = Vec::with_capacity(n_sections);
    for k in 0..n_sections {
        let h = MAIN_HEADER + k * SECTION_HEADER;
        let field = format!("section {k}");
        let bad = |p: String| FormatError::invalid(path, &field, p);
        let degree = u16_at(b, h + 40);
        if degree > 3 {
            return Err(bad(format!("SH degree {degree}; 0..=3 are supported")));
        }
        let count = u32_at(b, h) as usize;
        let max_count = u32_at(b, h + 4) as usize;
        let (capacity, buckets) = (u32_at(b, h + 8) as usize, u32_at(b, h + 12) as usize);
        let storage = u16_at(b, h + 20) as usize;
        let quant = u32_at(b, h + 24);
        let (full, partial) = (u32_at(b, h + 32) as usize, u32_at(b, h + 36) as usize);
        if count > max_count {
            return Err(bad(format!("{count} splats in room for {max_count}")));
        }
        let record = c + s + r + col + ((degree as usize + 1).pow(2) - 1) * 3 * shb;
        let meta = partial.checked_mul(4);
        let bucket_bytes = storage.checked_mul(buckets).and_then(|v| v.checked_add(meta?));
        let data = record.checked_mul(max_count);
        let end = bucket_bytes.and_then(|bb| at.checked_add(bb)?.checked_add(data?));
        let Some(end) = end.filter(|&e| e <= b.len()) else {
            return Err(bad(format!(
                "{max_count} records and {buckets} buckets run past the end of the file ({} bytes)",
                b.len()
            )));
        };
        if level > 0 && count > 0 {
            if storage < 12 || buckets == 0 {
                return Err(bad(format!(
                    "bucket storage {storage} bytes × {buckets}: compressed positions need bucket centres"
                )));
            }
            if full + partial > buckets || full.saturating_mul(capacity) > count {
                return Err(bad(format!("{full} full + {partial} partial buckets of {capacity} do not fit {buckets} buckets and {count} splats")));
            }
        }
        let default_range = if level == 0 { 1.0 } else { 32767.0 };
        let sec = Section {
            count,
            capacity,
            buckets,
            block: f32_at(b, h + 16),
            range: if quant == 0 { default_range } else { quant as f32 },
            full,
            partial,
            degree: degree as u8,
            sizes_at: at,
            centres_at: at + partial * 4,
            records_at: at + bucket_bytes.unwrap_or(0),
            record,
        };
        at = end;
        out.push(sec);
    }
    Ok(out)
}

/// Reads a `.ksplat` from memory.
pub fn read_ksplat_bytes(path: &Path, b: &[u8]) -> Result<Cloud, FormatError> {
    if b.len() < MAIN_HEADER {
        return Err(FormatError::invalid(path, "header", format!("{} bytes; a .ksplat header has 4096", b.len())));
    }
    let (major, minor) = (b[0], b[1]);
    if major != 0 || minor < 1 {
        return Err(FormatError::invalid(path, "version", format!("{major}.{minor}; supported are 0.1 and later 0.x")));
    }
    let n_sections = u32_at(b, 4) as usize;
    let count = u32_at(b, 16) as usize;
    let level = u16_at(b, 20) as usize;
    if level > 2 {
        return Err(FormatError::invalid(path, "compression level", format!("{level}; levels 0, 1 and 2 exist")));
    }
    if n_sections.checked_mul(SECTION_HEADER).and_then(|v| v.checked_add(MAIN_HEADER)).is_none_or(|e| e > b.len()) {
        return Err(FormatError::invalid(
            path,
            "sections",
            format!("{n_sections} section headers do not fit in {} bytes", b.len()),
        ));
    }
    let secs = sections(path, b, n_sections, level)?;
    let total: usize = secs.iter().map(|s| s.count).sum();
    if total != count {
        return Err(FormatError::invalid(
            path,
            "count",
            format!("header says {count} splats, the sections hold {total}"),
        ));
    }
    let sh_min = Some(f32_at(b, 36)).filter(|v| *v != 0.0).unwrap_or(-1.5);
    let sh_max = Some(f32_at(b, 40)).filter(|v| *v != 0.0).unwrap_or(1.5);
    let degree = secs.iter().filter(|s| s.count > 0).map(|s| s.degree).max().unwrap_or(0);
    let mut cloud = Cloud::with_capacity(count, degree);
    for (k, s) in secs.iter().enumerate() {
        decode_section(path, b, s, k, level, (sh_min, sh_max), &mut cloud)?;
    }
    Ok(cloud)
}

fn decode_section(
    path: &Path,
    b: &[u8],
    s: &Section,
    k: usize,
    level: usize,
    sh_range: (f32, f32),
    cloud: &mut Cloud,
) -> Result<(), FormatError> {
    let (c, sc, r, _, _) = LAYOUT[level];
    let per = ((s.degree as usize + 1).pow(2) - 1) * 3;
    let out_per = cloud.sh_rest_per_channel();
    let step = s.block / 2.0 / s.range;
    let mut bucket_end = s.full * s.capacity;
    let mut bucket = s.full;
    for i in 0..s.count {
        let o = s.records_at + i * s.record;
        let p = if level == 0 {
            [f32_at(b, o), f32_at(b, o + 4), f32_at(b, o + 8)]
        } else {
            let bi = if i < s.full * s.capacity {
                i / s.capacity.max(1)
            } else {
                while i >= bucket_end {
                    if bucket - s.full >= s.partial {
                        return Err(FormatError::invalid(
                            path,
                            format!("section {k}"),
                            format!("splat {i} lies past the last partial bucket"),
                        ));
                    }
                    bucket_end += u32_at(b, s.sizes_at + (bucket - s.full) * 4) as usize;
                    bucket += 1;
                }
                bucket - 1
            };
            if bi >= s.buckets {
                return Err(FormatError::invalid(
                    path,
                    format!("section {k}"),
                    format!("splat {i} is in bucket {bi} of {}", s.buckets),
                ));
            }
            let centre = s.centres_at + bi * 12;
            [0, 1, 2].map(|a| (u16_at(b, o + a * 2) as f32 - s.range) * step + f32_at(b, centre + a * 4))
        };
        cloud.positions.push(p);
        let f = |at: usize| if level == 0 { f32_at(b, at) } else { half(u16_at(b, at)) };
        let w = if level == 0 { 4 } else { 2 };
        cloud.scales.push([0, 1, 2].map(|a| f(o + c + a * w)));
        let q = [0, 1, 2, 3].map(|a| f(o + c + sc + a * w));
        cloud.rotations.push(super::normalize_quat(q));
        let col = o + c + sc + r;
        cloud.sh_dc.push([0, 1, 2].map(|ch| (b[col + ch] as f32 / 255.0 - 0.5) / sh::C0));
        cloud.opacities.push(b[col + 3] as f32 / 255.0);
        let sh_at = col + 4;
        let start = cloud.sh_rest.len();
        cloud.sh_rest.resize(start + out_per * 3, 0.0);
        for j in 0..per {
            // Band by band, channel-major inside a band.
            let (band_first, band_len) = match j {
                0..9 => (0, 3),
                9..24 => (9, 5),
                _ => (24, 7),
            };
            let (channel, m) = ((j - band_first) / band_len, (j - band_first) % band_len);
            let coeff = band_first / 3 + m;
            let v = match level {
                0 => f32_at(b, sh_at + j * 4),
                1 => half(u16_at(b, sh_at + j * 2)),
                _ => sh_range.0 + b[sh_at + j] as f32 / 255.0 * (sh_range.1 - sh_range.0),
            };
            cloud.sh_rest[start + coeff * 3 + channel] = v;
        }
        cloud.material_ids.push(0);
        cloud.interior.push(false);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats_decode() {
        assert_eq!(half(0x3c00), 1.0);
        assert_eq!(half(0xc000), -2.0);
        assert_eq!(half(0x3555), 0.333_251_95);
        assert_eq!(half(0x0001), 2f32.powi(-24));
        assert!(half(0x7e00).is_nan());
    }

    #[test]
    fn lying_headers_fail_before_allocating() {
        let mut b = vec![0u8; MAIN_HEADER + SECTION_HEADER];
        b[1] = 1;
        b[4] = 1;
        b[16..20].copy_from_slice(&u32::MAX.to_le_bytes());
        b[MAIN_HEADER..MAIN_HEADER + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        b[MAIN_HEADER + 4..MAIN_HEADER + 8].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = read_ksplat_bytes(Path::new("big.ksplat"), &b).unwrap_err().to_string();
        assert!(e.contains("big.ksplat") && e.contains("section 0") && e.contains("past the end"), "{e}");
        b[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = read_ksplat_bytes(Path::new("big.ksplat"), &b).unwrap_err().to_string();
        assert!(e.contains("sections"), "{e}");
    }
}
