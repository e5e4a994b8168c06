//! glTF accessors read from the JSON with every rule of the spec checked first: the type and
//! component types the attribute's semantic allows (with `KHR_mesh_quantization`'s additions),
//! the element count, byte offsets, strides and buffer-view ranges, and sparse substitutions.
//!
//! The `gltf` crate's readers trust the file (a `TEXCOORD_0` of a disallowed component type hits
//! `unreachable!()`, views past the buffer end are sliced), so this module replaces them: every
//! error is a message naming the accessor for the caller to attach the file to.

use std::borrow::Cow;

use gltf::json::accessor::{ComponentType, Type};
use gltf::json::validation::Checked;
use gltf::json::Root;

/// What an accessor is read as; the role decides which types the spec allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Position,
    TexCoord,
    Color,
    Joints,
    Weights,
    Indices,
    InverseBindMatrices,
    /// A morph target's POSITION displacement.
    MorphPosition,
    /// An application-specific (`_`-prefixed) scalar vertex attribute: a painted weight.
    Custom,
    /// An animation sampler's key times.
    AnimationInput,
    /// An animation sampler's translations, scales or morph weights.
    AnimationOutput,
    /// An animation sampler's rotations.
    AnimationRotation,
}

/// Most elements an accessor without a buffer view (all zeros, maybe sparse) may claim: its
/// count is a header number that no data backs, so it is bounded before anything is allocated.
const MAX_UNBACKED_ELEMENTS: u64 = 1 << 24;

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Position => "POSITION",
            Role::TexCoord => "TEXCOORD",
            Role::Color => "COLOR",
            Role::Joints => "JOINTS",
            Role::Weights => "WEIGHTS",
            Role::Indices => "indices",
            Role::InverseBindMatrices => "inverseBindMatrices",
            Role::MorphPosition => "morph target POSITION",
            Role::Custom => "custom attribute",
            Role::AnimationInput => "animation input",
            Role::AnimationOutput => "animation output",
            Role::AnimationRotation => "animation rotation output",
        }
    }

    fn allows_type(self, t: Type) -> bool {
        match self {
            Role::Position | Role::MorphPosition => t == Type::Vec3,
            Role::TexCoord => t == Type::Vec2,
            Role::Color => matches!(t, Type::Vec3 | Type::Vec4),
            Role::Joints | Role::Weights => t == Type::Vec4,
            Role::Indices => t == Type::Scalar,
            Role::InverseBindMatrices => t == Type::Mat4,
            Role::Custom | Role::AnimationInput => t == Type::Scalar,
            Role::AnimationOutput => matches!(t, Type::Vec3 | Type::Scalar),
            Role::AnimationRotation => t == Type::Vec4,
        }
    }

    /// Core glTF 2.0 §3.7.2.1 plus `KHR_mesh_quantization` (which this importer implements).
    fn allows_component(self, c: ComponentType, normalized: bool) -> bool {
        use ComponentType::*;
        match self {
            Role::Position | Role::MorphPosition => match c {
                F32 => !normalized,
                I8 | U8 | I16 | U16 => true,
                U32 => false,
            },
            Role::TexCoord => match c {
                F32 => !normalized,
                I8 | U8 | I16 | U16 => true,
                U32 => false,
            },
            Role::Color | Role::Weights => matches!((c, normalized), (F32, false) | (U8, true) | (U16, true)),
            Role::Joints => matches!((c, normalized), (U8, false) | (U16, false)),
            Role::Indices => matches!((c, normalized), (U8, false) | (U16, false) | (U32, false)),
            Role::InverseBindMatrices => matches!((c, normalized), (F32, false)),
            // The spec leaves custom attributes to the application: any scalar component.
            Role::Custom => !(c == F32 && normalized),
            Role::AnimationInput => c == F32 && !normalized,
            // §3.11: float, or (rotations, weights) normalised 8- and 16-bit integers.
            Role::AnimationOutput | Role::AnimationRotation => match c {
                F32 => !normalized,
                I8 | U8 | I16 | U16 => normalized,
                U32 => false,
            },
        }
    }
}

fn components(t: Type) -> usize {
    match t {
        Type::Scalar => 1,
        Type::Vec2 => 2,
        Type::Vec3 => 3,
        Type::Vec4 | Type::Mat2 => 4,
        Type::Mat3 => 9,
        Type::Mat4 => 16,
    }
}

/// Bytes one element occupies, with the 4-byte column alignment of small-component matrices.
fn element_size(t: Type, c: ComponentType) -> usize {
    let size = c.size();
    match t {
        Type::Mat2 | Type::Mat3 => {
            let rows = if t == Type::Mat2 { 2 } else { 3 };
            rows * (rows * size).next_multiple_of(4)
        }
        _ => components(t) * size,
    }
}

/// Byte position of component `k` inside an element.
fn component_offset(t: Type, c: ComponentType, k: usize) -> usize {
    let size = c.size();
    match t {
        Type::Mat2 | Type::Mat3 => {
            let rows = if t == Type::Mat2 { 2 } else { 3 };
            (k / rows) * (rows * size).next_multiple_of(4) + (k % rows) * size
        }
        _ => k * size,
    }
}

/// One component as a number: normalised integers map to [0, 1] or [−1, 1] (spec §3.11).
fn decode(bytes: &[u8], c: ComponentType, normalized: bool) -> f64 {
    let v = match c {
        ComponentType::I8 => bytes[0] as i8 as f64,
        ComponentType::U8 => bytes[0] as f64,
        ComponentType::I16 => i16::from_le_bytes([bytes[0], bytes[1]]) as f64,
        ComponentType::U16 => u16::from_le_bytes([bytes[0], bytes[1]]) as f64,
        ComponentType::U32 => u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as f64,
        ComponentType::F32 => f32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as f64,
    };
    if !normalized {
        return v;
    }
    match c {
        ComponentType::I8 => (v / 127.0).max(-1.0),
        ComponentType::U8 => v / 255.0,
        ComponentType::I16 => (v / 32767.0).max(-1.0),
        ComponentType::U16 => v / 65535.0,
        _ => v,
    }
}

/// Source of a buffer view's bytes: the buffer slice, or its decompressed contents when the
/// view is `EXT_meshopt_compression`-encoded (see [`super::meshopt`]).
pub trait ViewBytes {
    fn view_bytes(&self, view: usize) -> Result<Cow<'_, [u8]>, String>;
}

/// Plain buffer-view bytes with the range checked against the buffer.
pub fn plain_view_bytes<'a>(root: &Root, buffers: &'a [gltf::buffer::Data], view: usize) -> Result<&'a [u8], String> {
    let v = root.buffer_views.get(view).ok_or_else(|| format!("bufferViews[{view}] does not exist"))?;
    let buffer = v.buffer.value();
    let data = buffers.get(buffer).ok_or_else(|| format!("bufferViews[{view}].buffer: buffer {buffer} is missing"))?;
    let start = v.byte_offset.map_or(0, |o| o.0);
    let end = start.checked_add(v.byte_length.0).ok_or_else(|| format!("bufferViews[{view}]: range overflows"))?;
    usize::try_from(start).ok().zip(usize::try_from(end).ok()).and_then(|(s, e)| data.0.get(s..e)).ok_or_else(|| {
        format!("bufferViews[{view}]: bytes {start}..{end} exceed buffer {buffer}'s {} bytes", data.0.len())
    })
}

/// Reads accessor `index` as `role`: one `f64` per component, `components` per element.
pub fn read(root: &Root, views: &dyn ViewBytes, index: usize, role: Role) -> Result<(Vec<f64>, usize), String> {
    let field = format!("accessors[{index}]");
    let acc = root.accessors.get(index).ok_or_else(|| format!("{field} does not exist"))?;
    let (Checked::Valid(t), Checked::Valid(c)) = (acc.type_, acc.component_type) else {
        return Err(format!("{field}: invalid type or componentType"));
    };
    let c = c.0;
    if !role.allows_type(t) {
        return Err(format!("{field}: type {t:?} is not allowed for {}", role.name()));
    }
    if !role.allows_component(c, acc.normalized) {
        let norm = if acc.normalized { "normalized " } else { "" };
        return Err(format!("{field}: componentType {norm}{c:?} is not allowed for {}", role.name()));
    }
    let dims = components(t);
    let count = acc.count.0;
    let elem = element_size(t, c);
    let mut values = match acc.buffer_view {
        Some(view_index) => {
            let view = view_index.value();
            let bytes = views.view_bytes(view).map_err(|m| format!("{field}.bufferView: {m}"))?;
            let stride = match root.buffer_views.get(view).and_then(|v| v.byte_stride) {
                Some(s) => s.0,
                None => elem,
            };
            if stride < elem {
                return Err(format!("{field}: bufferViews[{view}].byteStride {stride} < element size {elem}"));
            }
            let offset = acc.byte_offset.map_or(0, |o| o.0);
            if !offset.is_multiple_of(c.size() as u64) {
                return Err(format!("{field}.byteOffset {offset} is not a multiple of the component size"));
            }
            let needed = match count {
                0 => Some(0),
                n => (n - 1).checked_mul(stride as u64).and_then(|b| b.checked_add(offset + elem as u64)),
            }
            .ok_or_else(|| format!("{field}: count {count} overflows"))?;
            if offset.checked_add(needed).is_none() || needed > bytes.len() as u64 {
                return Err(format!(
                    "{field}: {count} elements at offset {offset}, stride {stride} need {needed} bytes; bufferViews[{view}] has {}",
                    bytes.len()
                ));
            }
            let (offset, count) = (offset as usize, count as usize);
            let mut out = Vec::with_capacity(count * dims);
            for i in 0..count {
                let base = offset + i * stride;
                for k in 0..dims {
                    let at = base + component_offset(t, c, k);
                    out.push(decode(&bytes[at..at + c.size()], c, acc.normalized));
                }
            }
            out
        }
        None => {
            if acc.sparse.is_none() {
                return Err(format!("{field}: no bufferView and no sparse values"));
            }
            if count.saturating_mul(dims as u64) > MAX_UNBACKED_ELEMENTS {
                return Err(format!("{field}: count {count} without a bufferView is implausibly large"));
            }
            vec![0.0; count as usize * dims]
        }
    };
    if let Some(sparse) = &acc.sparse {
        apply_sparse(views, &field, sparse, (count, dims, c, acc.normalized), &mut values)?;
    }
    Ok((values, dims))
}

/// Substitutes `sparse.count` elements (indices strictly increasing, each below `count`).
fn apply_sparse(
    views: &dyn ViewBytes,
    field: &str,
    sparse: &gltf::json::accessor::sparse::Sparse,
    (count, dims, c, normalized): (u64, usize, ComponentType, bool),
    values: &mut [f64],
) -> Result<(), String> {
    let n = sparse.count.0;
    if n == 0 || n > count {
        return Err(format!("{field}.sparse.count {n} must be in 1..={count}"));
    }
    let Checked::Valid(ic) = sparse.indices.component_type else {
        return Err(format!("{field}.sparse.indices.componentType is invalid"));
    };
    let ic = ic.0;
    if !matches!(ic, ComponentType::U8 | ComponentType::U16 | ComponentType::U32) {
        return Err(format!("{field}.sparse.indices.componentType {ic:?} is not an index type"));
    }
    let range = |view: usize, offset: u64, len: u64, what: &str| -> Result<(Cow<'_, [u8]>, usize), String> {
        let bytes = views.view_bytes(view).map_err(|m| format!("{field}.sparse.{what}: {m}"))?;
        let end = offset.checked_add(len);
        if end.is_none_or(|e| e > bytes.len() as u64) {
            return Err(format!(
                "{field}.sparse.{what}: {len} bytes at offset {offset} exceed bufferViews[{view}]'s {}",
                bytes.len()
            ));
        }
        Ok((bytes, offset as usize))
    };
    let (ibytes, ioff) =
        range(sparse.indices.buffer_view.value(), sparse.indices.byte_offset.0, n * ic.size() as u64, "indices")?;
    let (vbytes, voff) =
        range(sparse.values.buffer_view.value(), sparse.values.byte_offset.0, n * (dims * c.size()) as u64, "values")?;
    let mut previous: Option<u64> = None;
    for s in 0..n as usize {
        let at = ioff + s * ic.size();
        let target = decode(&ibytes[at..at + ic.size()], ic, false) as u64;
        if target >= count || previous.is_some_and(|p| target <= p) {
            return Err(format!("{field}.sparse.indices[{s}] = {target}: not increasing or ≥ count {count}"));
        }
        previous = Some(target);
        for k in 0..dims {
            let at = voff + (s * dims + k) * c.size();
            values[target as usize * dims + k] = decode(&vbytes[at..at + c.size()], c, normalized);
        }
    }
    Ok(())
}

/// `N`-component float elements (a VEC3 colour is padded with alpha 1 when `N` is 4).
pub fn read_f32<const N: usize>(
    root: &Root,
    views: &dyn ViewBytes,
    index: usize,
    role: Role,
) -> Result<Vec<[f32; N]>, String> {
    let (values, dims) = read(root, views, index, role)?;
    Ok(values.chunks_exact(dims).map(|e| std::array::from_fn(|k| if k < dims { e[k] as f32 } else { 1.0 })).collect())
}

/// Integer scalars or vectors (indices, joints).
pub fn read_u32(root: &Root, views: &dyn ViewBytes, index: usize, role: Role) -> Result<Vec<u32>, String> {
    let (values, _) = read(root, views, index, role)?;
    Ok(values.into_iter().map(|v| v as u32).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalised_integers_follow_the_spec() {
        assert_eq!(decode(&[255], ComponentType::U8, true), 1.0);
        assert_eq!(decode(&[0x80], ComponentType::I8, true), -1.0);
        assert_eq!(decode(&[0x81], ComponentType::I8, true), -1.0);
        assert_eq!(decode(&[0xff, 0x7f], ComponentType::I16, true), 1.0);
        assert_eq!(decode(&[0x00, 0x80], ComponentType::U16, false), 32768.0);
    }

    #[test]
    fn semantics_reject_types_the_spec_does_not_allow() {
        assert!(!Role::TexCoord.allows_component(ComponentType::U32, false));
        assert!(!Role::TexCoord.allows_component(ComponentType::F32, true));
        assert!(Role::TexCoord.allows_component(ComponentType::I16, false));
        assert!(!Role::Indices.allows_component(ComponentType::F32, false));
        assert!(!Role::Color.allows_component(ComponentType::U8, false));
        assert!(Role::Position.allows_component(ComponentType::U16, false));
    }

    #[test]
    fn small_matrices_pad_columns_to_four_bytes() {
        assert_eq!(element_size(Type::Mat3, ComponentType::U8), 12);
        assert_eq!(component_offset(Type::Mat3, ComponentType::U8, 3), 4);
        assert_eq!(element_size(Type::Mat4, ComponentType::F32), 64);
    }
}
