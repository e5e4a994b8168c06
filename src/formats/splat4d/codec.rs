//! The block codec of `.splat4d`: quantised integer channels, predicted (keyframe, then the
//! previous Gaussian), zig-zagged, split into byte planes and zstd-compressed. Pure functions on
//! bytes, shared by the writer and the reader; the layout is in `docs/caches.md`.

use std::io::Read;

/// Zig-zag: small signed residuals become small unsigned ones (0, -1, 1, -2 → 0, 1, 2, 3).
#[inline]
pub fn zigzag(v: i32) -> u32 {
    ((v << 1) ^ (v >> 31)) as u32
}

#[inline]
pub fn unzigzag(z: u32) -> i32 {
    ((z >> 1) as i32) ^ -((z & 1) as i32)
}

/// Appends one channel of a block: `values` are `n × comps` integers (Gaussian-major), already
/// relative to the keyframe for a delta frame. Each is predicted by the same component of the
/// previous Gaussian (neighbours in a bake move together), zig-zagged, and written as `width`
/// byte planes per component, low byte first, so zstd sees runs of equal high bytes.
pub fn put_channel(out: &mut Vec<u8>, values: &[i32], comps: usize) {
    put_channel_wide(out, values, comps, 0);
}

/// [`put_channel`] with at least `min_width` byte planes (the static block's last channel is
/// one byte per Gaussian at least, so its decoded length proves the count the header claims).
pub fn put_channel_wide(out: &mut Vec<u8>, values: &[i32], comps: usize, min_width: usize) {
    let n = values.len().checked_div(comps).unwrap_or(0);
    let mut residuals = vec![0u32; values.len()];
    for c in 0..comps {
        let mut prev = 0i32;
        for i in 0..n {
            let v = values[i * comps + c];
            residuals[c * n + i] = zigzag(v.wrapping_sub(prev));
            prev = v;
        }
    }
    let max = residuals.iter().copied().max().unwrap_or(0);
    let width = ((32 - max.leading_zeros()).div_ceil(8) as usize).max(min_width);
    out.push(width as u8);
    out.reserve(width * residuals.len());
    for plane in residuals.chunks(n.max(1)) {
        for b in 0..width {
            out.extend(plane.iter().map(|z| (z >> (8 * b)) as u8));
        }
    }
}

/// Reads one channel written by [`put_channel`] from `bytes[*at..]`; `None` when the block is
/// too short or the width is not 0..=4 (the caller names the file and field).
pub fn take_channel(bytes: &[u8], at: &mut usize, n: usize, comps: usize) -> Option<Vec<i32>> {
    let width = *bytes.get(*at)? as usize;
    *at += 1;
    if width > 4 {
        return None;
    }
    let len = width.checked_mul(n)?.checked_mul(comps)?;
    let planes = bytes.get(*at..at.checked_add(len)?)?;
    *at += len;
    let mut values = vec![0i32; n * comps];
    for c in 0..comps {
        let mut prev = 0i32;
        for i in 0..n {
            let mut z = 0u32;
            for b in 0..width {
                z |= (planes[(c * width + b) * n + i] as u32) << (8 * b);
            }
            prev = prev.wrapping_add(unzigzag(z));
            values[i * comps + c] = prev;
        }
    }
    Some(values)
}

/// zstd-compresses a block at `level`.
pub fn compress(raw: &[u8], level: i32) -> std::io::Result<Vec<u8>> {
    zstd::bulk::compress(raw, level)
}

/// Decompresses a block expected to hold at most `limit` bytes. The output grows only as the
/// stream really decodes (never preallocated from a claimed size), and more than `limit` is an
/// error: a damaged or hostile block cannot make the reader allocate beyond what it expects.
pub fn decompress(block: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    let decoder = zstd::stream::read::Decoder::with_buffer(block).map_err(|e| format!("not a zstd block ({e})"))?;
    let mut out = Vec::new();
    decoder.take(limit as u64 + 1).read_to_end(&mut out).map_err(|e| format!("damaged zstd block ({e})"))?;
    if out.len() > limit {
        return Err(format!("decodes to more than the {limit} bytes it can hold"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channels_round_trip_at_every_width() {
        for scale in [0i32, 1, 100, 70_000, i32::MAX / 3] {
            let values: Vec<i32> = (0..90i32).map(|i| ((i * 7919) % 97 - 48).wrapping_mul(scale)).collect();
            let mut out = vec![9u8];
            put_channel(&mut out, &values, 3);
            let mut at = 1;
            assert_eq!(take_channel(&out, &mut at, 30, 3).unwrap(), values);
            assert_eq!(at, out.len());
            // One byte short: refused, not read past the end.
            let mut at = 1;
            assert!(scale == 0 || take_channel(&out[..out.len() - 1], &mut at, 30, 3).is_none());
        }
        for v in [0, 1, -1, i32::MIN, i32::MAX] {
            assert_eq!(unzigzag(zigzag(v)), v);
        }
    }

    #[test]
    fn decompress_refuses_more_than_the_limit() {
        let block = compress(&[0u8; 10_000], 3).unwrap();
        assert_eq!(decompress(&block, 10_000).unwrap().len(), 10_000);
        assert!(decompress(&block, 9_999).unwrap_err().contains("more than"));
        assert!(decompress(b"not zstd", 10).is_err());
    }
}
