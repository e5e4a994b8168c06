//! SPZ inside glTF: `KHR_gaussian_splatting_compression_spz_2` (read and written) and its
//! predecessor `KHR_gaussian_splatting_compression_spz` (read). Both are drafts that extend
//! `KHR_gaussian_splatting`: the primitive's accessors are placeholders without a bufferView and
//! the extension's `bufferView` holds one SPZ blob, packed from the glTF frame (LUF) as the
//! drafts ask. The SPZ codec itself is [`crate::formats::spz`]; this module only frames it.
//!
//! SPZ stores RUB; packing LUF data turns it by `diag(-1, 1, -1)`, and the PLY frame (RDF)
//! reaches LUF by `diag(-1, -1, 1)`, so the blob equals a standalone `.spz` of the cloud.

use std::path::Path;

use super::schema::{self, Primitive, Root, ATTR_PREFIX};
use crate::formats::axes::{apply_sh_signs, flip_xy, rdf_to_gltf_quat, RDF_GLTF_SH_SIGNS};
use crate::formats::spz::{self, SpzWriteOptions};
use crate::formats::FormatError;
use crate::gaussians::Cloud;

/// The draft we write: SPZ as written by the spz library 2.x (gzip, format version 3).
pub const SPZ_2: &str = "KHR_gaussian_splatting_compression_spz_2";
/// The first draft's name, still emitted by some writers (read only).
pub const SPZ_1: &str = "KHR_gaussian_splatting_compression_spz";
/// The SPZ format version put inside glTF: what the spz library 2.x writes and reads.
pub const SPZ_VERSION_IN_GLTF: u32 = 3;

/// The nested SPZ extension object (`{"bufferView": i}`).
#[derive(Debug, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "camelCase")]
pub struct SpzExtension {
    pub buffer_view: usize,
}

/// Decodes the SPZ blob of a compressed primitive into a cloud in the glTF frame, checking the
/// placeholders the draft constrains: POSITION's `count` must equal the SPZ point count, and SH
/// attributes, where given, must describe the blob's degree.
pub fn read_spz_primitive(
    path: &Path,
    root: &Root,
    buffers: &[Vec<u8>],
    prim: &Primitive,
    field: &str,
    name: &str,
    buffer_view: usize,
) -> Result<Cloud, FormatError> {
    let ext_field = format!("{field}.extensions.{}.extensions.{name}", schema::EXTENSION);
    let bad = |what: &str, problem: String| FormatError::invalid(path, format!("{ext_field}.{what}"), problem);
    let view = root
        .buffer_views
        .get(buffer_view)
        .ok_or_else(|| bad("bufferView", format!("bufferView {buffer_view} does not exist")))?;
    let data =
        buffers.get(view.buffer).ok_or_else(|| bad("bufferView", format!("buffer {} does not exist", view.buffer)))?;
    let end = view.byte_offset.checked_add(view.byte_length).filter(|&e| e <= data.len()).ok_or_else(|| {
        bad(
            "bufferView",
            format!(
                "bufferView {buffer_view} spans bytes {}..+{} of buffer {}, which has {}",
                view.byte_offset,
                view.byte_length,
                view.buffer,
                data.len()
            ),
        )
    })?;
    let mut cloud = spz::read_spz_bytes(path, &data[view.byte_offset..end]).map_err(|e| match e {
        FormatError::Invalid { path, field, problem } => {
            FormatError::Invalid { path, field: format!("{ext_field} SPZ {field}"), problem }
        }
        other => other,
    })?;
    let position = prim.attributes.get("POSITION").copied().ok_or_else(|| {
        FormatError::invalid(path, format!("{field}.attributes"), "required attribute `POSITION` is missing")
    })?;
    let count = root.accessors.get(position).map(|a| a.count).ok_or_else(|| {
        FormatError::invalid(
            path,
            format!("{field}.attributes"),
            format!("POSITION accessor {position} does not exist"),
        )
    })?;
    if count != cloud.len() {
        return Err(FormatError::invalid(
            path,
            format!("{field}.attributes.POSITION"),
            format!("count {count}, but the SPZ blob holds {} Gaussians (the draft requires them equal)", cloud.len()),
        ));
    }
    let declared = (1..=3u8)
        .take_while(|l| prim.attributes.contains_key(&format!("{ATTR_PREFIX}SH_DEGREE_{l}_COEF_0")))
        .last()
        .unwrap_or(0);
    let any_sh = prim.attributes.keys().any(|k| k.starts_with(&format!("{ATTR_PREFIX}SH_DEGREE_")));
    if any_sh && declared != cloud.sh_degree {
        return Err(FormatError::invalid(
            path,
            format!("{field}.attributes"),
            format!("declare SH degree {declared}, the SPZ blob has degree {}", cloud.sh_degree),
        ));
    }
    to_gltf_frame(&mut cloud);
    Ok(cloud)
}

/// PLY frame (RDF) → glTF frame, the inverse of the reader's final step.
fn to_gltf_frame(c: &mut Cloud) {
    for p in c.positions.iter_mut() {
        *p = flip_xy(*p);
    }
    for q in c.rotations.iter_mut() {
        *q = rdf_to_gltf_quat(*q);
    }
    let per = c.sh_rest_per_channel();
    apply_sh_signs(&mut c.sh_rest, per, &RDF_GLTF_SH_SIGNS);
}

/// An encoded SPZ blob and the glTF-frame bounds of the positions a reader decodes from it.
pub struct Encoded {
    pub blob: Vec<u8>,
    pub lo: [f32; 3],
    pub hi: [f32; 3],
}

/// The SPZ blob of `cloud` (PLY frame) for a `_spz_2` primitive, with its decoded bounds
/// (POSITION's `min`/`max` must bound the real data).
pub fn encode(cloud: &Cloud) -> Result<Encoded, FormatError> {
    let mut blob = Vec::new();
    let opts = SpzWriteOptions { version: SPZ_VERSION_IN_GLTF, ..Default::default() };
    spz::write_spz(&mut blob, cloud, &opts)?;
    let decoded = spz::read_spz_bytes(Path::new("<stream>"), &blob)?;
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &decoded.positions {
        let g = flip_xy(*p);
        for a in 0..3 {
            lo[a] = lo[a].min(g[a]);
            hi[a] = hi[a].max(g[a]);
        }
    }
    Ok(Encoded { blob, lo, hi })
}
