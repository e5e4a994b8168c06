//! Niantic SPZ: v2 and v3 (a gzip stream, or the same bytes uncompressed) and v4 (a plain
//! 32-byte `NGSP` header, a table of contents and one zstd stream per attribute).
//!
//! Layout (little endian): header `magic "NGSP", version u32, count u32, sh_degree u8,
//! fractional_bits u8, flags u8, reserved u8` (v4: `reserved` is the stream count and a u32
//! TOC offset plus 12 reserved bytes follow), then per attribute block, all Gaussians in
//! turn: positions (3 × 24-bit fixed point), alphas (u8), colours (3 × u8, SH DC scaled by
//! 0.15), scales (3 × u8, `(ln s + 10) · 16`), rotations (v2: 3 × u8 xyz with w ≥ 0; v3/v4:
//! smallest-three in a u32), SH (u8 per coefficient, `[coeff][channel]`, `(v · 128) + 128`).
//! SPZ is in RUB; the cloud in RDF ([`super::axes`]).

use std::io::{Read, Write};
use std::path::Path;

use flate2::read::GzDecoder;
use flate2::write::GzEncoder;

use super::axes::{flip_yz, flip_yz_quat, RDF_RUB_SH_SIGNS};
use super::FormatError;
use crate::gaussians::Cloud;

const MAGIC: &[u8; 4] = b"NGSP";
const COLOR_SCALE: f32 = 0.15;
const FLAG_ANTIALIASED: u8 = 0x1;
const FLAG_EXTENSIONS: u8 = 0x2;
/// Deflate cannot expand more than about 1032:1; a header claiming more is lying.
const GZIP_MAX_RATIO: usize = 1100;
/// zstd's best case (RLE blocks) is about 32768:1.
const ZSTD_MAX_RATIO: usize = 33_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpzWriteOptions {
    /// 2 or 3 (gzip) or 4 (zstd streams).
    pub version: u32,
    /// Bits after the binary point for positions (12: 0.24 mm steps, ±2048 m range).
    pub fractional_bits: u8,
    pub antialiased: bool,
}

impl Default for SpzWriteOptions {
    fn default() -> Self {
        Self { version: 3, fractional_bits: 12, antialiased: false }
    }
}

fn rest_bytes(sh_degree: u8) -> usize {
    ((sh_degree as usize + 1).pow(2) - 1) * 3
}

/// Sizes of the attribute blocks for `n` Gaussians, in file order.
fn block_sizes(n: usize, sh_degree: u8, version: u32) -> [usize; 6] {
    let rot = if version == 2 { 3 } else { 4 };
    [n * 9, n, n * 3, n * 3, n * rot, n * rest_bytes(sh_degree)]
}

struct Header {
    version: u32,
    count: usize,
    sh_degree: u8,
    fractional_bits: u8,
    flags: u8,
}

fn parse_header(path: &Path, b: &[u8]) -> Result<Header, FormatError> {
    if b.len() < 16 {
        return Err(FormatError::invalid(path, "header", format!("{} bytes; an SPZ header needs 16", b.len())));
    }
    if &b[0..4] != MAGIC {
        return Err(FormatError::invalid(path, "magic", "not `NGSP` (not an SPZ file, or corrupt)"));
    }
    let u32_at = |o: usize| u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
    let version = u32_at(4);
    if !(2..=4).contains(&version) {
        return Err(FormatError::invalid(path, "version", format!("{version}; supported are 2, 3 and 4")));
    }
    let sh_degree = b[12];
    if sh_degree > 3 {
        return Err(FormatError::invalid(path, "sh_degree", format!("{sh_degree}; supported are 0..=3")));
    }
    let fractional_bits = b[13];
    if fractional_bits > 23 {
        return Err(FormatError::invalid(path, "fractional_bits", format!("{fractional_bits} is above 23")));
    }
    Ok(Header { version, count: u32_at(8) as usize, sh_degree, fractional_bits, flags: b[14] })
}

/// Reads an SPZ file of any supported version from memory.
pub fn read_spz_bytes(path: &Path, bytes: &[u8]) -> Result<Cloud, FormatError> {
    if bytes.starts_with(&[0x1f, 0x8b]) {
        let mut dec = GzDecoder::new(bytes);
        let mut head = [0u8; 16];
        dec.read_exact(&mut head).map_err(|e| FormatError::invalid(path, "gzip stream", e.to_string()))?;
        let h = parse_header(path, &head)?;
        if h.version == 4 {
            return Err(FormatError::invalid(path, "version", "4 inside gzip; SPZ v4 is stored uncompressed"));
        }
        let need: usize = block_sizes(h.count, h.sh_degree, h.version).iter().sum();
        if need > bytes.len().saturating_mul(GZIP_MAX_RATIO) {
            return Err(FormatError::invalid(
                path,
                "count",
                format!("{} Gaussians need {need} bytes, more than {} compressed bytes can hold", h.count, bytes.len()),
            ));
        }
        let mut payload = vec![0u8; need];
        dec.read_exact(&mut payload)
            .map_err(|e| FormatError::invalid(path, "gzip stream", format!("{e} (truncated or corrupt payload)")))?;
        return decode(path, &h, &blocks_of(&payload, &h));
    }
    let h = parse_header(path, bytes)?;
    if h.version == 4 {
        return read_v4(path, bytes, &h);
    }
    let need: usize = block_sizes(h.count, h.sh_degree, h.version).iter().sum();
    if bytes.len() - 16 < need {
        return Err(FormatError::invalid(
            path,
            "payload",
            format!("{} Gaussians need {need} bytes after the header, the file has {}", h.count, bytes.len() - 16),
        ));
    }
    decode(path, &h, &blocks_of(&bytes[16..], &h))
}

fn blocks_of<'a>(payload: &'a [u8], h: &Header) -> Vec<&'a [u8]> {
    let mut out = Vec::with_capacity(6);
    let mut off = 0;
    for size in block_sizes(h.count, h.sh_degree, h.version) {
        out.push(&payload[off..off + size]);
        off += size;
    }
    out
}

fn read_v4(path: &Path, bytes: &[u8], h: &Header) -> Result<Cloud, FormatError> {
    if bytes.len() < 32 {
        return Err(FormatError::invalid(path, "header", "SPZ v4 needs a 32-byte header"));
    }
    let n_streams = bytes[15] as usize;
    let toc = u32::from_le_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]) as usize;
    let sizes = block_sizes(h.count, h.sh_degree, 4);
    let expected_streams = if h.sh_degree == 0 { 5 } else { 6 };
    if n_streams != expected_streams {
        return Err(FormatError::invalid(
            path,
            "stream count",
            format!("{n_streams}; SH degree {} needs {expected_streams}", h.sh_degree),
        ));
    }
    if toc < 32 || toc.saturating_add(n_streams * 16) > bytes.len() {
        return Err(FormatError::invalid(path, "toc offset", format!("{toc} is outside the file")));
    }
    let mut data_off = toc + n_streams * 16;
    let mut owned = Vec::with_capacity(n_streams);
    for (s, &size) in sizes.iter().enumerate().take(n_streams) {
        let e = toc + s * 16;
        let u64_at = |o: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&bytes[o..o + 8]);
            u64::from_le_bytes(a)
        };
        let (compressed, uncompressed) = (u64_at(e) as usize, u64_at(e + 8) as usize);
        let field = format!("stream {s}");
        if uncompressed != size {
            return Err(FormatError::invalid(
                path,
                field,
                format!("claims {uncompressed} bytes, {} Gaussians need {size}", h.count),
            ));
        }
        let end = data_off.checked_add(compressed).filter(|&end| end <= bytes.len()).ok_or_else(|| {
            FormatError::invalid(path, format!("stream {s}"), "compressed bytes run past the end of the file")
        })?;
        if size > compressed.saturating_mul(ZSTD_MAX_RATIO).saturating_add(1 << 16) {
            return Err(FormatError::invalid(path, field, "claims more bytes than its compressed size can hold"));
        }
        let data = if size == 0 {
            Vec::new()
        } else {
            zstd::bulk::decompress(&bytes[data_off..end], size)
                .map_err(|e| FormatError::invalid(path, format!("stream {s}"), format!("zstd: {e}")))?
        };
        if data.len() != size {
            return Err(FormatError::invalid(
                path,
                field,
                format!("decompressed to {} bytes, expected {size}", data.len()),
            ));
        }
        owned.push(data);
        data_off = end;
    }
    let mut views: Vec<&[u8]> = owned.iter().map(|v| v.as_slice()).collect();
    if views.len() == 5 {
        views.push(&[]);
    }
    decode(path, h, &views)
}

#[inline]
fn unpack_smallest_three(packed: u32) -> [f32; 4] {
    // xyzw order in the file; the largest component's index sits in the top two bits.
    let largest = (packed >> 30) as usize;
    let mut q = [0f32; 4];
    let mut bits = packed;
    let mut sum = 0.0;
    for j in (0..4).rev() {
        if j == largest {
            continue;
        }
        let mag = (bits & 511) as f32 / 511.0 * std::f32::consts::FRAC_1_SQRT_2;
        let v = if (bits >> 9) & 1 == 1 { -mag } else { mag };
        bits >>= 10;
        q[j] = v;
        sum += v * v;
    }
    q[largest] = (1.0 - sum).max(0.0).sqrt();
    [q[3], q[0], q[1], q[2]]
}

#[inline]
fn pack_smallest_three(q_wxyz: [f32; 4]) -> u32 {
    let n = super::normalize_quat(q_wxyz);
    let mut q = [n[1], n[2], n[3], n[0]];
    let mut largest = 0;
    for j in 1..4 {
        if q[j].abs() > q[largest].abs() {
            largest = j;
        }
    }
    if q[largest] < 0.0 {
        q = q.map(|v| -v);
    }
    let mut packed = 0u32;
    for (j, v) in q.iter().enumerate() {
        if j == largest {
            continue;
        }
        let mag = ((v.abs() / std::f32::consts::FRAC_1_SQRT_2) * 511.0).round().clamp(0.0, 511.0) as u32;
        packed = (packed << 10) | (u32::from(*v < 0.0) << 9) | mag;
    }
    packed | ((largest as u32) << 30)
}

fn decode(path: &Path, h: &Header, blocks: &[&[u8]]) -> Result<Cloud, FormatError> {
    if h.flags & FLAG_EXTENSIONS != 0 && h.version < 4 {
        return Err(FormatError::invalid(path, "flags", "extension flag set on a pre-v4 file"));
    }
    let n = h.count;
    let [pos, alpha, col, scale, rot, sh] = [blocks[0], blocks[1], blocks[2], blocks[3], blocks[4], blocks[5]];
    let per = rest_bytes(h.sh_degree);
    let mut c = Cloud::with_capacity(n, h.sh_degree);
    let step = 1.0 / (1u32 << h.fractional_bits) as f32;
    for i in 0..n {
        let mut p = [0f32; 3];
        for (a, v) in p.iter_mut().enumerate() {
            let o = i * 9 + a * 3;
            let raw = i32::from_le_bytes([0, pos[o], pos[o + 1], pos[o + 2]]) >> 8;
            *v = raw as f32 * step;
        }
        c.positions.push(flip_yz(p));
        c.opacities.push(alpha[i] as f32 / 255.0);
        c.sh_dc.push([0, 1, 2].map(|k| (col[i * 3 + k] as f32 / 255.0 - 0.5) / COLOR_SCALE));
        c.scales.push([0, 1, 2].map(|k| (scale[i * 3 + k] as f32 / 16.0 - 10.0).exp()));
        let q = if h.version == 2 {
            let xyz = [0, 1, 2].map(|k| rot[i * 3 + k] as f32 / 127.5 - 1.0);
            let w = (1.0 - xyz.iter().map(|v| v * v).sum::<f32>()).max(0.0).sqrt();
            [w, xyz[0], xyz[1], xyz[2]]
        } else {
            unpack_smallest_three(u32::from_le_bytes([rot[i * 4], rot[i * 4 + 1], rot[i * 4 + 2], rot[i * 4 + 3]]))
        };
        c.rotations.push(super::normalize_quat(flip_yz_quat(q)));
        for (k, b) in sh[i * per..(i + 1) * per].iter().enumerate() {
            c.sh_rest.push((*b as f32 - 128.0) / 128.0 * RDF_RUB_SH_SIGNS[k / 3]);
        }
        c.material_ids.push(0);
        c.interior.push(false);
    }
    Ok(c)
}

#[inline]
fn to_u8(x: f32) -> u8 {
    x.round().clamp(0.0, 255.0) as u8
}

/// SPZ's SH quantisation: 8 bits, rounded to buckets (degree 1 keeps 5 bits, higher 4).
#[inline]
fn quantize_sh(x: f32, bucket: i32) -> u8 {
    let q = (x * 128.0).round() as i32 + 128;
    let q = (q + bucket / 2) / bucket * bucket;
    q.clamp(0, 255) as u8
}

/// Encodes the attribute blocks (RDF cloud → RUB file).
fn encode(cloud: &Cloud, opts: &SpzWriteOptions) -> [Vec<u8>; 6] {
    let n = cloud.len();
    let sizes = block_sizes(n, cloud.sh_degree, opts.version);
    let mut out: [Vec<u8>; 6] = sizes.map(Vec::with_capacity);
    let scale = (1u32 << opts.fractional_bits) as f32;
    let limit = (1 << 23) - 1;
    let per = rest_bytes(cloud.sh_degree);
    for i in 0..n {
        for v in flip_yz(cloud.positions[i]) {
            let fixed = ((v * scale).round() as i64).clamp(-limit - 1, limit) as i32;
            out[0].extend_from_slice(&fixed.to_le_bytes()[..3]);
        }
        out[1].push(to_u8(cloud.opacities[i] * 255.0));
        for d in cloud.sh_dc[i] {
            out[2].push(to_u8(d * (COLOR_SCALE * 255.0) + 127.5));
        }
        for s in cloud.scales[i] {
            out[3].push(to_u8((super::deactivate_scale(s) + 10.0) * 16.0));
        }
        let q = flip_yz_quat(super::normalize_quat(cloud.rotations[i]));
        if opts.version == 2 {
            let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
            for v in &q[1..] {
                out[4].push(to_u8(v * sign * 127.5 + 127.5));
            }
        } else {
            out[4].extend_from_slice(&pack_smallest_three(q).to_le_bytes());
        }
        let rest = cloud.sh_rest_of(i);
        for k in 0..per {
            let bucket = if k < 9 { 8 } else { 16 };
            out[5].push(quantize_sh(rest[k] * RDF_RUB_SH_SIGNS[k / 3], bucket));
        }
    }
    out
}

/// Writes `cloud` as SPZ (version per `opts`).
pub fn write_spz<W: Write>(mut w: W, cloud: &Cloud, opts: &SpzWriteOptions) -> Result<(), FormatError> {
    let stream = Path::new("<stream>");
    if !(2..=4).contains(&opts.version) {
        return Err(FormatError::WriteUnsupported {
            path: stream.to_path_buf(),
            problem: format!("SPZ version {} (supported: 2, 3, 4)", opts.version),
        });
    }
    if cloud.len() > u32::MAX as usize {
        return Err(FormatError::WriteUnsupported {
            path: stream.to_path_buf(),
            problem: "more than 2^32 Gaussians".into(),
        });
    }
    let blocks = encode(cloud, opts);
    let flags = if opts.antialiased { FLAG_ANTIALIASED } else { 0 };
    let mut head = Vec::with_capacity(32);
    head.extend_from_slice(MAGIC);
    head.extend_from_slice(&opts.version.to_le_bytes());
    head.extend_from_slice(&(cloud.len() as u32).to_le_bytes());
    head.extend_from_slice(&[cloud.sh_degree, opts.fractional_bits, flags]);
    if opts.version == 4 {
        let streams: Vec<&Vec<u8>> = blocks.iter().take(if cloud.sh_degree == 0 { 5 } else { 6 }).collect();
        head.push(streams.len() as u8);
        head.extend_from_slice(&32u32.to_le_bytes());
        head.extend_from_slice(&[0u8; 12]);
        let mut compressed = Vec::with_capacity(streams.len());
        for s in &streams {
            compressed.push(zstd::bulk::compress(s, 12)?);
        }
        for (c, s) in compressed.iter().zip(&streams) {
            head.extend_from_slice(&(c.len() as u64).to_le_bytes());
            head.extend_from_slice(&(s.len() as u64).to_le_bytes());
        }
        w.write_all(&head)?;
        for c in &compressed {
            w.write_all(c)?;
        }
    } else {
        head.push(0);
        let mut gz = GzEncoder::new(&mut w, flate2::Compression::default());
        gz.write_all(&head)?;
        for b in &blocks {
            gz.write_all(b)?;
        }
        gz.finish()?;
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smallest_three_round_trips_within_quantisation() {
        for q in [[1.0f32, 0.0, 0.0, 0.0], [0.5, -0.5, 0.5, -0.5], [0.1, 0.9, -0.3, 0.2], [-0.2, 0.1, 0.1, -0.95]] {
            let n = crate::formats::normalize_quat(q);
            let back = unpack_smallest_three(pack_smallest_three(n));
            let dot: f32 = n.iter().zip(&back).map(|(a, b)| a * b).sum();
            assert!(dot.abs() > 0.9995, "{n:?} -> {back:?}");
        }
    }
}
