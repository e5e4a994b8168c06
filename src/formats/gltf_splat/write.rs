//! Writing one KHR_gaussian_splatting POINTS primitive in the glTF frame: float attributes, or
//! (with [`GltfWriteOptions::spz`]) placeholder accessors and one SPZ blob under
//! `KHR_gaussian_splatting_compression_spz_2`. The extension object carries exactly what the
//! ratified text defines: `kernel` and `colorSpace` (required), `projection` and `sortingMethod`
//! (their defaults, written out for readers of the release candidate).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use super::container::{assemble_glb, data_uri};
use super::schema::{self, Accessor, Asset, Buffer, BufferView, Mesh, Node, Primitive, Root, Scene, SplatExtension};
use super::spz_ext::{self, SpzExtension, SPZ_2};
use super::ColorSpace;
use crate::formats::axes::{apply_sh_signs, flip_xy, rdf_to_gltf_quat, RDF_GLTF_SH_SIGNS};
use crate::formats::{normalize_quat, FormatError};
use crate::gaussians::{sh, Cloud};

/// How to write a splat glTF.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GltfWriteOptions {
    /// Store the Gaussians as one SPZ blob (`KHR_gaussian_splatting_compression_spz_2`, listed
    /// as required: its placeholder accessors hold no data).
    pub spz: bool,
}

/// One attribute's bytes and accessor description.
struct Attribute {
    name: String,
    data: Vec<u8>,
    component_type: u32,
    kind: &'static str,
    normalized: bool,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
}

fn floats(name: String, kind: &'static str, values: impl Iterator<Item = f32>) -> Attribute {
    let data = values.flat_map(f32::to_le_bytes).collect();
    Attribute { name, data, component_type: schema::FLOAT, kind, normalized: false, bounds: None }
}

fn srgb_decode(e: f32) -> f32 {
    if e <= 0.040_45 {
        e / 12.92
    } else {
        ((e + 0.055) / 1.055).powf(2.4)
    }
}

/// The attributes of `cloud` in the glTF frame.
fn attributes(cloud: &Cloud) -> Vec<Attribute> {
    let n = cloud.len();
    let pos: Vec<[f32; 3]> = cloud.positions.iter().map(|p| flip_xy(*p)).collect();
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &pos {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let mut out = Vec::new();
    let mut position = floats("POSITION".into(), "VEC3", pos.iter().flatten().copied());
    // f32 → f64 is exact, so the declared bounds equal the stored values bit for bit.
    position.bounds = Some((lo.map(f64::from).to_vec(), hi.map(f64::from).to_vec()));
    out.push(position);
    // COLOR_0: the fallback point colour, linear RGB (the sRGB display colour decoded) and opacity.
    let mut color = Vec::with_capacity(n * 4);
    for i in 0..n {
        for ch in 0..3 {
            let c = (0.5 + sh::C0 * cloud.sh_dc[i][ch]).clamp(0.0, 1.0);
            color.push((srgb_decode(c) * 255.0).round() as u8);
        }
        color.push((cloud.opacities[i].clamp(0.0, 1.0) * 255.0).round() as u8);
    }
    out.push(Attribute {
        name: "COLOR_0".into(),
        data: color,
        component_type: schema::UNSIGNED_BYTE,
        kind: "VEC4",
        normalized: true,
        bounds: None,
    });
    let p = schema::ATTR_PREFIX;
    let rot = cloud.rotations.iter().flat_map(|q| {
        let [w, x, y, z] = rdf_to_gltf_quat(normalize_quat(*q));
        [x, y, z, w]
    });
    out.push(floats(format!("{p}ROTATION"), "VEC4", rot));
    out.push(floats(format!("{p}SCALE"), "VEC3", cloud.scales.iter().flatten().map(|s| s.max(0.0))));
    out.push(floats(format!("{p}OPACITY"), "SCALAR", cloud.opacities.iter().map(|o| o.clamp(0.0, 1.0))));
    out.push(floats(format!("{p}SH_DEGREE_0_COEF_0"), "VEC3", cloud.sh_dc.iter().flatten().copied()));
    let per = cloud.sh_rest_per_channel();
    if per > 0 {
        let mut rest = cloud.sh_rest.clone();
        apply_sh_signs(&mut rest, per, &RDF_GLTF_SH_SIGNS);
        let mut k = 0;
        for l in 1..=cloud.sh_degree as usize {
            for m in 0..2 * l + 1 {
                let values = (0..n).flat_map(|i| {
                    let at = (i * per + k) * 3;
                    [rest[at], rest[at + 1], rest[at + 2]]
                });
                out.push(floats(format!("{p}SH_DEGREE_{l}_COEF_{m}"), "VEC3", values.collect::<Vec<_>>().into_iter()));
                k += 1;
            }
        }
    }
    out
}

/// The SPZ blob as bufferView 0 and accessors without a bufferView for every attribute it
/// replaces (typed as after decoding, counted as the blob's Gaussians, POSITION bounded).
fn spz_placeholders(
    cloud: &Cloud,
    root: &mut Root,
    bin: &mut Vec<u8>,
    attrs: &mut BTreeMap<String, usize>,
) -> Result<(), FormatError> {
    let spz_ext::Encoded { blob, lo, hi } = spz_ext::encode(cloud)?;
    root.buffer_views.push(BufferView { buffer: 0, byte_offset: 0, byte_length: blob.len(), ..Default::default() });
    bin.extend_from_slice(&blob);
    let p = schema::ATTR_PREFIX;
    let mut names: Vec<(String, &str)> = vec![
        ("POSITION".into(), "VEC3"),
        ("COLOR_0".into(), "VEC4"),
        (format!("{p}ROTATION"), "VEC4"),
        (format!("{p}SCALE"), "VEC3"),
        (format!("{p}OPACITY"), "SCALAR"),
        (format!("{p}SH_DEGREE_0_COEF_0"), "VEC3"),
    ];
    for l in 1..=cloud.sh_degree as usize {
        for m in 0..2 * l + 1 {
            names.push((format!("{p}SH_DEGREE_{l}_COEF_{m}"), "VEC3"));
        }
    }
    for (name, kind) in names {
        let bounds = name == "POSITION";
        attrs.insert(name, root.accessors.len());
        root.accessors.push(Accessor {
            buffer_view: None,
            component_type: schema::FLOAT,
            count: cloud.len(),
            kind: kind.into(),
            min: bounds.then(|| lo.map(f64::from).to_vec()),
            max: bounds.then(|| hi.map(f64::from).to_vec()),
            ..Default::default()
        });
    }
    Ok(())
}

/// The glTF document and its one binary buffer for `cloud`.
fn document(cloud: &Cloud, color_space: ColorSpace, opts: GltfWriteOptions) -> Result<(Root, Vec<u8>), FormatError> {
    if cloud.is_empty() {
        return Err(FormatError::WriteUnsupported {
            path: "<stream>".into(),
            problem: "an empty cloud (glTF accessors need at least one element)".into(),
        });
    }
    let mut root = Root {
        asset: Asset {
            version: "2.0".into(),
            generator: Some(format!("splatbake {}", env!("CARGO_PKG_VERSION"))),
            min_version: None,
        },
        extensions_used: vec![schema::EXTENSION.into()],
        scene: Some(0),
        scenes: vec![Scene { nodes: vec![0] }],
        nodes: vec![Node { mesh: Some(0), ..Default::default() }],
        ..Default::default()
    };
    let mut bin = Vec::new();
    let mut attrs = BTreeMap::new();
    let mut nested = BTreeMap::new();
    if opts.spz {
        spz_placeholders(cloud, &mut root, &mut bin, &mut attrs)?;
        let ext = SpzExtension { buffer_view: 0 };
        nested.insert(SPZ_2.to_string(), serde_json::to_value(ext).map_err(std::io::Error::other)?);
        root.extensions_used.push(SPZ_2.into());
        root.extensions_required = vec![schema::EXTENSION.into(), SPZ_2.into()];
    }
    // SPZ primitives have only placeholders; plain ones one buffer view per attribute.
    let plain = if opts.spz { Vec::new() } else { attributes(cloud) };
    for (i, a) in plain.into_iter().enumerate() {
        root.buffer_views.push(BufferView {
            buffer: 0,
            byte_offset: bin.len(),
            byte_length: a.data.len(),
            target: Some(schema::ARRAY_BUFFER),
            ..Default::default()
        });
        bin.extend_from_slice(&a.data);
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let (min, max) = a.bounds.map_or((None, None), |(lo, hi)| (Some(lo), Some(hi)));
        root.accessors.push(Accessor {
            buffer_view: Some(i),
            component_type: a.component_type,
            normalized: a.normalized,
            count: cloud.len(),
            kind: a.kind.into(),
            min,
            max,
            ..Default::default()
        });
        attrs.insert(a.name, i);
    }
    let ext = SplatExtension {
        kernel: "ellipse".into(),
        color_space: color_space.name().into(),
        projection: Some("perspective".into()),
        sorting_method: Some("cameraDistance".into()),
        extensions: nested,
    };
    let mut extensions = BTreeMap::new();
    extensions.insert(schema::EXTENSION.to_string(), serde_json::to_value(ext).map_err(std::io::Error::other)?);
    root.meshes.push(Mesh {
        primitives: vec![Primitive { attributes: attrs, mode: schema::MODE_POINTS, indices: None, extensions }],
    });
    root.buffers.push(Buffer { uri: None, byte_length: bin.len() });
    Ok((root, bin))
}

fn check_size(bytes: usize) -> Result<(), FormatError> {
    if bytes > u32::MAX as usize {
        return Err(FormatError::WriteUnsupported {
            path: Path::new("<stream>").to_path_buf(),
            problem: format!("{bytes} bytes: a GLB holds at most 4 GiB"),
        });
    }
    Ok(())
}

/// Writes `cloud` as a binary `.glb` (the cloud's sRGB display colours: `srgb_rec709_display`).
pub fn write_glb<W: Write>(w: W, cloud: &Cloud) -> Result<(), FormatError> {
    write_glb_with(w, cloud, GltfWriteOptions::default())
}

/// [`write_glb`] with explicit settings (SPZ compression).
pub fn write_glb_with<W: Write>(mut w: W, cloud: &Cloud, opts: GltfWriteOptions) -> Result<(), FormatError> {
    let (root, bin) = document(cloud, ColorSpace::SrgbRec709Display, opts)?;
    let json = serde_json::to_vec(&root).map_err(std::io::Error::other)?;
    check_size(json.len() + bin.len() + 64)?;
    w.write_all(&assemble_glb(&json, &bin))?;
    w.flush()?;
    Ok(())
}

/// Writes `cloud` as one self-contained `.gltf` (the buffer as a base64 `data:` URI).
pub fn write_gltf<W: Write>(w: W, cloud: &Cloud) -> Result<(), FormatError> {
    write_gltf_with(w, cloud, GltfWriteOptions::default())
}

/// [`write_gltf`] with explicit settings (SPZ compression).
pub fn write_gltf_with<W: Write>(mut w: W, cloud: &Cloud, opts: GltfWriteOptions) -> Result<(), FormatError> {
    let (mut root, bin) = document(cloud, ColorSpace::SrgbRec709Display, opts)?;
    root.buffers[0].uri = Some(data_uri(&bin));
    serde_json::to_writer(&mut w, &root).map_err(std::io::Error::other)?;
    w.flush()?;
    Ok(())
}
