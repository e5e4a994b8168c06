//! The two glTF containers: binary `.glb` (12-byte header, a JSON chunk, an optional BIN chunk)
//! and JSON `.gltf` (buffers as base64 `data:` URIs or files beside it).

use std::path::Path;

use base64::Engine;

use super::schema::Root;
use crate::formats::FormatError;

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;
const DATA_URI_BASE64: &str = ";base64,";

/// True when `bytes` start like a binary glTF.
pub fn is_glb(bytes: &[u8]) -> bool {
    bytes.starts_with(GLB_MAGIC)
}

fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

/// The JSON text and BIN chunk of a `.glb`, every length checked against the file.
pub fn split_glb<'a>(path: &Path, b: &'a [u8]) -> Result<(&'a [u8], Option<&'a [u8]>), FormatError> {
    let bad = |field: &str, problem: String| FormatError::invalid(path, field, problem);
    if b.len() < 20 || !is_glb(b) {
        return Err(bad("GLB header", format!("{} bytes, not a binary glTF (needs `glTF` and 20 bytes)", b.len())));
    }
    let version = u32_at(b, 4);
    if version != 2 {
        return Err(bad("GLB version", format!("{version}; only glTF 2 is supported")));
    }
    let total = u32_at(b, 8) as usize;
    if total > b.len() {
        return Err(bad("GLB length", format!("header claims {total} bytes, the file has {}", b.len())));
    }
    let b = &b[..total];
    let (json_len, json_type) = (u32_at(b, 12) as usize, u32_at(b, 16));
    if json_type != CHUNK_JSON {
        return Err(bad("GLB chunk 0", format!("type 0x{json_type:08x}, the first chunk must be JSON")));
    }
    let json_end = 20usize.checked_add(json_len).filter(|&e| e <= b.len()).ok_or_else(|| {
        bad("GLB JSON chunk", format!("claims {json_len} bytes, only {} follow the header", b.len() - 20))
    })?;
    let json = &b[20..json_end];
    let mut bin = None;
    let mut at = json_end;
    while at + 8 <= b.len() {
        let (len, kind) = (u32_at(b, at) as usize, u32_at(b, at + 4));
        let end = (at + 8)
            .checked_add(len)
            .filter(|&e| e <= b.len())
            .ok_or_else(|| bad("GLB chunk", format!("at byte {at} claims {len} bytes, past the end of the file")))?;
        if kind == CHUNK_BIN && bin.is_none() {
            bin = Some(&b[at + 8..end]);
        }
        at = end;
    }
    Ok((json, bin))
}

/// Parses the glTF JSON.
pub fn parse_json(path: &Path, json: &[u8]) -> Result<Root, FormatError> {
    serde_json::from_slice(json).map_err(|e| FormatError::invalid(path, "glTF JSON", e.to_string()))
}

/// Loads every buffer's bytes: the GLB BIN chunk, `data:` URIs, or files beside `path`. Each
/// must hold at least the `byteLength` it declares.
pub fn load_buffers(path: &Path, root: &Root, bin: Option<&[u8]>) -> Result<Vec<Vec<u8>>, FormatError> {
    let mut out = Vec::with_capacity(root.buffers.len());
    for (i, buffer) in root.buffers.iter().enumerate() {
        let field = format!("buffers[{i}]");
        let data = match buffer.uri.as_deref() {
            None => match (i, bin) {
                (0, Some(bin)) => bin.to_vec(),
                _ => return Err(FormatError::invalid(path, field, "has no uri and there is no GLB BIN chunk for it")),
            },
            Some(uri) if uri.starts_with("data:") => {
                let at = uri
                    .find(DATA_URI_BASE64)
                    .ok_or_else(|| FormatError::invalid(path, &field, "data URI is not base64-encoded"))?;
                base64::engine::general_purpose::STANDARD
                    .decode(&uri[at + DATA_URI_BASE64.len()..])
                    .map_err(|e| FormatError::invalid(path, &field, format!("data URI: {e}")))?
            }
            Some(uri) if uri.contains("://") || uri.starts_with('/') => {
                return Err(FormatError::invalid(
                    path,
                    field,
                    format!("uri `{uri}`: only files beside the glTF are read"),
                ));
            }
            Some(uri) => {
                let file = path.parent().unwrap_or(Path::new(".")).join(uri);
                std::fs::read(&file)
                    .map_err(|e| FormatError::invalid(path, &field, format!("cannot read `{}`: {e}", file.display())))?
            }
        };
        if data.len() < buffer.byte_length {
            return Err(FormatError::invalid(
                path,
                field,
                format!("declares {} bytes, only {} are there", buffer.byte_length, data.len()),
            ));
        }
        out.push(data);
    }
    Ok(out)
}

fn pad4(v: &mut Vec<u8>, with: u8) {
    while !v.len().is_multiple_of(4) {
        v.push(with);
    }
}

/// A `.glb` of `json` (padded with spaces) and `bin` (padded with zeros).
pub fn assemble_glb(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let mut j = json.to_vec();
    pad4(&mut j, b' ');
    let mut b = bin.to_vec();
    pad4(&mut b, 0);
    let total = 12 + 8 + j.len() + 8 + b.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(GLB_MAGIC);
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&j);
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&b);
    out
}

/// The `data:` URI of a buffer, for single-file `.gltf` output.
pub fn data_uri(bin: &[u8]) -> String {
    format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(bin))
}
