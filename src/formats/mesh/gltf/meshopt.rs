//! `EXT_meshopt_compression` / `KHR_meshopt_compression` buffer views, decoded by the reference
//! meshoptimizer decoder (the `meshopt` crate builds its C++ source; no pure-Rust decoder of the
//! codecs is published). The extension on a buffer view names the compressed bytes, the element
//! count and stride, the codec mode and a filter; the view's own bytes (often in a `fallback`
//! buffer with no data) are replaced by the decoded ones.

use serde_json::Value;

/// The two names of the same extension; KHR adds codec version 1 and the `COLOR` filter.
pub const EXTENSIONS: [&str; 2] = ["EXT_meshopt_compression", "KHR_meshopt_compression"];

/// Largest decoded/compressed ratio accepted: the codecs cannot reach it on real data, and it
/// bounds what a header's `count × byteStride` may make us allocate.
const MAX_EXPANSION: u64 = 1024;

/// The extension object of a buffer view, and which of the two names it uses.
pub fn extension_of(view: &gltf::json::buffer::View) -> Option<(&'static str, &Value)> {
    let others = &view.extensions.as_ref()?.others;
    EXTENSIONS.iter().find_map(|&name| others.get(name).map(|v| (name, v)))
}

/// True when a buffer is a meshopt `fallback` buffer: it may have no data at all.
pub fn is_fallback(buffer: &gltf::json::Buffer) -> bool {
    let Some(ext) = buffer.extensions.as_ref() else { return false };
    EXTENSIONS
        .iter()
        .any(|&name| ext.others.get(name).and_then(|v| v.get("fallback")).and_then(Value::as_bool).unwrap_or(false))
}

/// Where the compressed bytes are: `(buffer, byteOffset, byteLength)`.
pub fn source(ext: &Value) -> Result<(usize, u64, u64), String> {
    let number = |key: &str| ext.get(key).and_then(Value::as_u64);
    let buffer = number("buffer").ok_or("`buffer` is missing or not an index")? as usize;
    let length = number("byteLength").ok_or("`byteLength` is missing")?;
    Ok((buffer, number("byteOffset").unwrap_or(0), length))
}

/// Decodes `compressed` as the extension describes: `count` elements of `byteStride` bytes.
pub fn decode(compressed: &[u8], ext: &Value, name: &str) -> Result<Vec<u8>, String> {
    let number = |key: &str| ext.get(key).and_then(Value::as_u64);
    let count = number("count").ok_or("`count` is missing")?;
    let stride = number("byteStride").ok_or("`byteStride` is missing")?;
    let mode = ext.get("mode").and_then(Value::as_str).ok_or("`mode` is missing")?;
    let filter = ext.get("filter").and_then(Value::as_str).unwrap_or("NONE");
    let size = count.checked_mul(stride).ok_or("`count` × `byteStride` overflows")?;
    if size > MAX_EXPANSION * compressed.len() as u64 + 4096 {
        return Err(format!("{count} × {stride} bytes cannot come from {} compressed bytes", compressed.len()));
    }
    let (count, stride) = (count as usize, stride as usize);
    let mut out = vec![0u8; size as usize];
    let code = match mode {
        "ATTRIBUTES" => {
            if stride == 0 || !stride.is_multiple_of(4) || stride > 256 {
                return Err(format!("ATTRIBUTES `byteStride` {stride} must be a multiple of 4 up to 256"));
            }
            // SAFETY: `out` holds count × stride bytes; the decoder reads at most
            // `compressed.len()` bytes and is documented safe on untrusted input.
            unsafe {
                meshopt::ffi::meshopt_decodeVertexBuffer(
                    out.as_mut_ptr().cast(),
                    count,
                    stride,
                    compressed.as_ptr(),
                    compressed.len(),
                )
            }
        }
        "TRIANGLES" | "INDICES" => {
            if stride != 2 && stride != 4 {
                return Err(format!("{mode} `byteStride` {stride} must be 2 or 4"));
            }
            if mode == "TRIANGLES" && !count.is_multiple_of(3) {
                return Err(format!("TRIANGLES `count` {count} is not a multiple of 3"));
            }
            // SAFETY: as above; `out` holds count indices of `stride` bytes.
            unsafe {
                if mode == "TRIANGLES" {
                    meshopt::ffi::meshopt_decodeIndexBuffer(
                        out.as_mut_ptr().cast(),
                        count,
                        stride,
                        compressed.as_ptr(),
                        compressed.len(),
                    )
                } else {
                    meshopt::ffi::meshopt_decodeIndexSequence(
                        out.as_mut_ptr().cast(),
                        count,
                        stride,
                        compressed.as_ptr(),
                        compressed.len(),
                    )
                }
            }
        }
        other => return Err(format!("unknown `mode` {other:?}")),
    };
    if code != 0 {
        return Err(format!("the {mode} stream does not decode (meshoptimizer error {code})"));
    }
    if filter != "NONE" && mode != "ATTRIBUTES" {
        return Err(format!("filter {filter} on a {mode} stream"));
    }
    apply_filter(&mut out, count, stride, filter, name)?;
    Ok(out)
}

fn apply_filter(out: &mut [u8], count: usize, stride: usize, filter: &str, name: &str) -> Result<(), String> {
    let ok = match filter {
        "NONE" => return Ok(()),
        "OCTAHEDRAL" | "COLOR" => stride == 4 || stride == 8,
        "QUATERNION" => stride == 8,
        "EXPONENTIAL" => stride.is_multiple_of(4),
        other => return Err(format!("unknown `filter` {other:?}")),
    };
    if !ok {
        return Err(format!("filter {filter} does not allow `byteStride` {stride}"));
    }
    if filter == "COLOR" && name != "KHR_meshopt_compression" {
        return Err(format!("filter COLOR needs KHR_meshopt_compression, not {name}"));
    }
    let ptr = out.as_mut_ptr().cast();
    // SAFETY: `out` holds `count` elements of `stride` bytes, the strides were checked above
    // against what each filter requires, and the filters only rewrite those bytes.
    unsafe {
        match filter {
            "OCTAHEDRAL" => meshopt::ffi::meshopt_decodeFilterOct(ptr, count, stride),
            "QUATERNION" => meshopt::ffi::meshopt_decodeFilterQuat(ptr, count, stride),
            "EXPONENTIAL" => meshopt::ffi::meshopt_decodeFilterExp(ptr, count, stride),
            _ => meshopt::ffi::meshopt_decodeFilterColor(ptr, count, stride),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Round trip through the reference encoder: what it encodes decodes to the same bytes.
    #[test]
    fn vertex_and_index_streams_round_trip_through_the_reference_encoder() {
        let vertices: Vec<[f32; 3]> = (0..100).map(|i| [i as f32, (i * i) as f32 * 0.5, -(i as f32)]).collect();
        let encoded = meshopt::encoding::encode_vertex_buffer(&vertices).unwrap();
        let ext = serde_json::json!({"count": 100, "byteStride": 12, "mode": "ATTRIBUTES"});
        let decoded = decode(&encoded, &ext, EXTENSIONS[0]).unwrap();
        assert_eq!(decoded, bytemuck::cast_slice::<[f32; 3], u8>(&vertices));
        let indices: Vec<u32> = (0..30).flat_map(|i| [i, i + 1, i + 2]).collect();
        let encoded = meshopt::encoding::encode_index_buffer(&indices, 32).unwrap();
        let ext = serde_json::json!({"count": 90, "byteStride": 4, "mode": "TRIANGLES"});
        let decoded = decode(&encoded, &ext, EXTENSIONS[0]).unwrap();
        // The index codec keeps each triangle and its winding but may rotate its corners.
        let canonical = |t: &[u32]| {
            let r = (0..3).min_by_key(|&k| t[k]).unwrap_or(0);
            [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
        };
        let got: Vec<[u32; 3]> = bytemuck::cast_slice::<u8, u32>(&decoded).chunks(3).map(canonical).collect();
        let want: Vec<[u32; 3]> = indices.chunks(3).map(canonical).collect();
        assert_eq!(got, want);
        // A damaged stream is an error, and a header claiming more than the bytes can hold too.
        assert!(decode(&encoded[..encoded.len() / 2], &ext, EXTENSIONS[0]).is_err());
        let huge = serde_json::json!({"count": 1u64 << 40, "byteStride": 4, "mode": "TRIANGLES"});
        assert!(decode(&encoded, &huge, EXTENSIONS[0]).is_err());
    }
}
