//! `KHR_draco_mesh_compression` primitives, decoded by the pure-Rust `draco-core` crate (a port
//! of Google's Draco bitstream decoder; no C++ linked). The extension names a buffer view holding
//! one Draco mesh and maps glTF attribute semantics to Draco attribute unique ids; the
//! primitive's accessors only describe the decoded result, so everything is read from the
//! decoded mesh here.

use draco_core::{DataType, DecoderBuffer, Mesh, MeshDecoder, PointAttribute, PointIndex};
use serde_json::Value;

/// A decoded primitive: one entry per Draco point; `None` for attributes the file does not carry.
pub struct DracoPrimitive {
    pub positions: Vec<[f32; 3]>,
    pub uvs: Option<Vec<[f32; 2]>>,
    pub colors: Option<Vec<[f32; 4]>>,
    /// Triangle list.
    pub indices: Vec<u32>,
    /// JOINTS_0 (4 per point) and WEIGHTS_0, when asked for and present.
    pub joints: Option<(Vec<u32>, Vec<[f32; 4]>)>,
}

/// Where the compressed bytes are: the extension's `bufferView`.
pub fn buffer_view(extension: &Value) -> Result<usize, String> {
    extension
        .get("bufferView")
        .and_then(Value::as_u64)
        .map(|v| v as usize)
        .ok_or_else(|| "`bufferView` is missing or not an index".to_string())
}

/// Decodes `bytes` and reads POSITION, `TEXCOORD_<uv_set>`, COLOR_0 and (for skinned nodes)
/// JOINTS_0/WEIGHTS_0 through the extension's `attributes` map. Errors are messages for the caller to attach the file and field to.
pub fn decode(bytes: &[u8], extension: &Value, uv_set: u32, skinned: bool) -> Result<DracoPrimitive, String> {
    let attributes = extension.get("attributes").and_then(Value::as_object).ok_or("`attributes` is missing")?;
    let id_of = |semantic: &str| -> Result<Option<u32>, String> {
        match attributes.get(semantic) {
            None => Ok(None),
            Some(v) => v
                .as_u64()
                .and_then(|v| u32::try_from(v).ok())
                .map(Some)
                .ok_or_else(|| format!("`attributes.{semantic}` is not an attribute id")),
        }
    };
    let position_id = id_of("POSITION")?.ok_or("`attributes.POSITION` is missing")?;
    // The decoder is new code reading untrusted bytes: a panic inside it becomes an error.
    let mesh = std::panic::catch_unwind(|| {
        let mut buffer = DecoderBuffer::new(bytes);
        let mut mesh = Mesh::new();
        MeshDecoder::new().decode(&mut buffer, &mut mesh).map(|_| mesh)
    })
    .map_err(|_| "the Draco decoder failed on this bitstream".to_string())?
    .map_err(|e| format!("Draco bitstream: {e}"))?;
    let points = mesh.num_points();
    let attribute = |id: u32, what: &str| {
        mesh.attribute_by_unique_id(id).ok_or_else(|| format!("`attributes.{what}` = {id}: no such Draco attribute"))
    };
    let positions = read::<3>(attribute(position_id, "POSITION")?, points, "POSITION")?;
    let uv_name = format!("TEXCOORD_{uv_set}");
    let uvs = match id_of(&uv_name)? {
        Some(id) => Some(read::<2>(attribute(id, &uv_name)?, points, &uv_name)?),
        None => None,
    };
    let colors = match id_of("COLOR_0")? {
        Some(id) => {
            let a = attribute(id, "COLOR_0")?;
            Some(match a.num_components() {
                3 => read::<3>(a, points, "COLOR_0")?.into_iter().map(|c| [c[0], c[1], c[2], 1.0]).collect(),
                4 => read::<4>(a, points, "COLOR_0")?,
                n => return Err(format!("COLOR_0 has {n} components (3 or 4 expected)")),
            })
        }
        None => None,
    };
    let mut indices = Vec::with_capacity(mesh.num_faces().saturating_mul(3));
    for f in 0..mesh.num_faces() {
        let face = mesh.face(draco_core::FaceIndex(f as u32));
        for p in face {
            if p.0 as usize >= points {
                return Err(format!("face {f} names point {} of {points}", p.0));
            }
            indices.push(p.0);
        }
    }
    let joints = match (skinned, id_of("JOINTS_0")?, id_of("WEIGHTS_0")?) {
        (true, Some(j), Some(w)) => {
            let j = read::<4>(attribute(j, "JOINTS_0")?, points, "JOINTS_0")?;
            let w = read::<4>(attribute(w, "WEIGHTS_0")?, points, "WEIGHTS_0")?;
            Some((j.iter().flatten().map(|&x| x.max(0.0) as u32).collect(), w))
        }
        _ => None,
    };
    Ok(DracoPrimitive { positions, uvs, colors, indices, joints })
}

/// The first `N` components of every point's value as floats; normalised integers map to
/// [0, 1] (unsigned) or [−1, 1] (signed), as glTF accessors do.
fn read<const N: usize>(a: &PointAttribute, points: usize, what: &str) -> Result<Vec<[f32; N]>, String> {
    let components = a.num_components() as usize;
    if components < N {
        return Err(format!("{what} has {components} components, {N} expected"));
    }
    let size = a.data_type().byte_length();
    let convert: fn(&[u8], bool) -> f32 = match a.data_type() {
        DataType::Float32 => |b, _| f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        DataType::Uint8 => |b, n| if n { b[0] as f32 / 255.0 } else { b[0] as f32 },
        DataType::Int8 => |b, n| if n { (b[0] as i8 as f32 / 127.0).max(-1.0) } else { b[0] as i8 as f32 },
        DataType::Uint16 => |b, n| {
            let v = u16::from_le_bytes([b[0], b[1]]) as f32;
            if n {
                v / 65535.0
            } else {
                v
            }
        },
        DataType::Int16 => |b, n| {
            let v = i16::from_le_bytes([b[0], b[1]]) as f32;
            if n {
                (v / 32767.0).max(-1.0)
            } else {
                v
            }
        },
        DataType::Uint32 => |b, _| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        DataType::Int32 => |b, _| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        other => return Err(format!("{what} has Draco data type {other:?}, which glTF does not use")),
    };
    let normalized = a.normalized();
    let stride = usize::try_from(a.byte_stride()).map_err(|_| format!("{what}: negative byte stride"))?;
    let data = a.buffer().data();
    (0..points)
        .map(|p| {
            let value = a.mapped_index(PointIndex(p as u32)).0 as usize;
            // A decoded attribute owns its buffer, values from byte 0.
            let start = value.checked_mul(stride);
            let bytes = start
                .and_then(|s| data.get(s..s.checked_add(N * size)?))
                .ok_or_else(|| format!("{what}: value {value} lies outside the decoded buffer"))?;
            Ok(std::array::from_fn(|k| convert(&bytes[k * size..(k + 1) * size], normalized)))
        })
        .collect()
}
