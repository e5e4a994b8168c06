//! Reading one accessor as `f32`s, with every offset, stride and count checked against its
//! buffer view and buffer before anything is allocated.

use std::path::Path;

use super::schema::{self, Accessor, Root};
use crate::formats::FormatError;

/// Reads accessor `index` (named `semantic` in errors) as `count × components` floats,
/// normalising integer components when the accessor says `normalized` (glTF 2.0 §3.11).
pub fn read_f32(
    path: &Path,
    root: &Root,
    buffers: &[Vec<u8>],
    index: usize,
    semantic: &str,
) -> Result<Vec<f32>, FormatError> {
    let field = format!("attribute `{semantic}` (accessor {index})");
    let bad = |problem: String| FormatError::invalid(path, &field, problem);
    let acc: &Accessor = root.accessors.get(index).ok_or_else(|| bad("no such accessor".into()))?;
    if acc.sparse.is_some() {
        return Err(bad("sparse accessors are not supported".into()));
    }
    let comps = schema::components(&acc.kind).ok_or_else(|| bad(format!("type `{}` is not a vector", acc.kind)))?;
    let size = schema::component_size(acc.component_type)
        .ok_or_else(|| bad(format!("componentType {} is not a glTF component type", acc.component_type)))?;
    let elem = comps * size;
    // An accessor without a buffer view would be all zeros: no valid splat has zero scales
    // and rotations, and its count could not be checked against the file.
    let view_index =
        acc.buffer_view.ok_or_else(|| bad("has no bufferView (all-zero accessors are not read)".into()))?;
    let view =
        root.buffer_views.get(view_index).ok_or_else(|| bad(format!("bufferView {view_index} does not exist")))?;
    if !view.extensions.is_empty() {
        let names: Vec<&String> = view.extensions.keys().collect();
        return Err(bad(format!("bufferView {view_index} uses extensions {names:?}, which are not supported")));
    }
    let data = buffers.get(view.buffer).ok_or_else(|| bad(format!("buffer {} does not exist", view.buffer)))?;
    let view_end = view.byte_offset.checked_add(view.byte_length).filter(|&e| e <= data.len()).ok_or_else(|| {
        bad(format!(
            "bufferView {view_index} spans bytes {}..+{} of buffer {}, which has {}",
            view.byte_offset,
            view.byte_length,
            view.buffer,
            data.len()
        ))
    })?;
    let bytes = &data[view.byte_offset..view_end];
    let stride = view.byte_stride.unwrap_or(elem);
    if stride < elem {
        return Err(bad(format!("byteStride {stride} is shorter than one element ({elem} bytes)")));
    }
    if acc.count == 0 {
        return Ok(Vec::new());
    }
    let need = (acc.count - 1).checked_mul(stride).and_then(|v| v.checked_add(acc.byte_offset + elem));
    if need.is_none_or(|n| n > bytes.len()) {
        return Err(bad(format!(
            "{} elements of {elem} bytes (stride {stride}, offset {}) need more than the {} bytes of bufferView {view_index}",
            acc.count,
            acc.byte_offset,
            bytes.len()
        )));
    }
    let mut out = Vec::with_capacity(acc.count * comps);
    for i in 0..acc.count {
        let at = acc.byte_offset + i * stride;
        for c in 0..comps {
            out.push(component(&bytes[at + c * size..], acc.component_type, acc.normalized));
        }
    }
    Ok(out)
}

#[inline]
fn component(b: &[u8], component_type: u32, normalized: bool) -> f32 {
    let (raw, scale) = match component_type {
        schema::BYTE => (b[0] as i8 as f32, 127.0),
        schema::UNSIGNED_BYTE => (b[0] as f32, 255.0),
        schema::SHORT => (i16::from_le_bytes([b[0], b[1]]) as f32, 32767.0),
        schema::UNSIGNED_SHORT => (u16::from_le_bytes([b[0], b[1]]) as f32, 65535.0),
        schema::UNSIGNED_INT => (u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32, 1.0),
        _ => (f32::from_le_bytes([b[0], b[1], b[2], b[3]]), 1.0),
    };
    if normalized && component_type != schema::FLOAT {
        (raw / scale).max(-1.0)
    } else {
        raw
    }
}

/// Checks an accessor's type and component type against what the extension allows.
pub fn expect_layout(
    path: &Path,
    root: &Root,
    index: usize,
    semantic: &str,
    kind: &str,
    allowed: &[(u32, bool)],
) -> Result<usize, FormatError> {
    let field = format!("attribute `{semantic}` (accessor {index})");
    let acc = root.accessors.get(index).ok_or_else(|| FormatError::invalid(path, &field, "no such accessor"))?;
    if acc.kind != kind {
        return Err(FormatError::invalid(path, field, format!("type `{}`, expected `{kind}`", acc.kind)));
    }
    if !allowed.contains(&(acc.component_type, acc.normalized)) {
        let names: Vec<String> = allowed.iter().map(|&(t, n)| schema::component_name(t, n)).collect();
        return Err(FormatError::invalid(
            path,
            field,
            format!(
                "component type {} is not allowed here (allowed: {})",
                schema::component_name(acc.component_type, acc.normalized),
                names.join(", ")
            ),
        ));
    }
    Ok(acc.count)
}
