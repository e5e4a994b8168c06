//! One MCAP file per bake: a `foxglove.PointCloud` channel per object (plays in Foxglove), a
//! full-state splat channel with splatbake's own schema, and a diagnostics channel. Log and
//! publish times are the frame's simulated time.
//!
//! Why `mcap` + a hand-written protobuf encoder rather than the `foxglove` SDK crate: the SDK's
//! default features pull in a TLS stack (aws-lc-rs, a C/assembly build) and tokio for its live
//! WebSocket server, which a file writer does not need; with them off it still adds a second
//! `mcap` version. We need four flat messages, so [`super::protobuf`] writes them and their
//! `FileDescriptorSet`s (checked against `foxglove-schemas-protobuf` by the tests).
//!
//! Static data is written once: `splatbake.SplatStatic` on `/splats/static` at the first frame
//! (opacities, colour DC, material ids, object spans); `splatbake.SplatFrame` on `/splats` every
//! frame carries only what changes (positions, rotations, scales, velocities, rotated SH rest).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::protobuf::{descriptor as d, timestamp, Encoder};
use super::ObjectSpan;
use crate::gaussians::{sh::C0, Cloud};
use crate::sim::frames::FrameState;
use crate::util::atomic::AtomicFile;

#[derive(Debug, Error)]
pub enum McapCacheError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: MCAP writer: {source}")]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
}

pub const POINTCLOUD_SCHEMA: &str = "foxglove.PointCloud";
pub const SPLAT_FRAME_SCHEMA: &str = "splatbake.SplatFrame";
pub const SPLAT_STATIC_SCHEMA: &str = "splatbake.SplatStatic";
pub const DIAGNOSTICS_SCHEMA: &str = "splatbake.FrameDiagnostics";

fn timestamp_file() -> Encoder {
    use d::{field, Type::*};
    let ts = d::message("Timestamp", &[field("seconds", 1, Int64), field("nanos", 2, Int32)], &[]);
    d::file("google/protobuf/timestamp.proto", "google.protobuf", &[], &[ts])
}

/// `foxglove.PointCloud` and its dependencies, laid out file by file as foxglove-schemas has them.
pub fn pointcloud_descriptor_set() -> Vec<u8> {
    use d::{field, typed, Type::*};
    let vector3 = d::message("Vector3", &[field("x", 1, Double), field("y", 2, Double), field("z", 3, Double)], &[]);
    let quaternion = d::message(
        "Quaternion",
        &[field("x", 1, Double), field("y", 2, Double), field("z", 3, Double), field("w", 4, Double)],
        &[],
    );
    let pose = d::message(
        "Pose",
        &[typed("position", 1, Message, ".foxglove.Vector3"), typed("orientation", 2, Message, ".foxglove.Quaternion")],
        &[],
    );
    let numeric = d::enumeration(
        "NumericType",
        &[
            ("UNKNOWN", 0),
            ("UINT8", 1),
            ("INT8", 2),
            ("UINT16", 3),
            ("INT16", 4),
            ("UINT32", 5),
            ("INT32", 6),
            ("FLOAT32", 7),
            ("FLOAT64", 8),
        ],
    );
    let packed = d::message(
        "PackedElementField",
        &[
            field("name", 1, String),
            field("offset", 2, Fixed32),
            typed("type", 3, Enum, ".foxglove.PackedElementField.NumericType"),
        ],
        &[numeric],
    );
    let mut fields = typed("fields", 5, Message, ".foxglove.PackedElementField");
    fields.repeated = true;
    let pointcloud = d::message(
        "PointCloud",
        &[
            typed("timestamp", 1, Message, ".google.protobuf.Timestamp"),
            field("frame_id", 2, String),
            typed("pose", 3, Message, ".foxglove.Pose"),
            field("point_stride", 4, Fixed32),
            fields,
            field("data", 6, Bytes),
        ],
        &[],
    );
    d::set(&[
        timestamp_file(),
        d::file("foxglove/Vector3.proto", "foxglove", &[], &[vector3]),
        d::file("foxglove/Quaternion.proto", "foxglove", &[], &[quaternion]),
        d::file("foxglove/Pose.proto", "foxglove", &["foxglove/Quaternion.proto", "foxglove/Vector3.proto"], &[pose]),
        d::file("foxglove/PackedElementField.proto", "foxglove", &[], &[packed]),
        d::file(
            "foxglove/PointCloud.proto",
            "foxglove",
            &["foxglove/PackedElementField.proto", "foxglove/Pose.proto", "google/protobuf/timestamp.proto"],
            &[pointcloud],
        ),
    ])
}

/// splatbake's own schemas (documented in docs/caches.md); one `.proto` file.
pub fn splat_descriptor_set() -> Vec<u8> {
    use d::{field, typed, Type::*};
    let mut object_names = field("object_names", 7, String);
    object_names.repeated = true;
    let mut object_starts = field("object_starts", 8, Uint32);
    object_starts.repeated = true;
    let splat_static = d::message(
        "SplatStatic",
        &[
            typed("timestamp", 1, Message, ".google.protobuf.Timestamp"),
            field("count", 2, Uint32),
            field("sh_degree", 3, Uint32),
            field("opacities", 4, Bytes),
            field("sh_dc", 5, Bytes),
            field("material_ids", 6, Bytes),
            object_names,
            object_starts,
        ],
        &[],
    );
    let splat_frame = d::message(
        "SplatFrame",
        &[
            typed("timestamp", 1, Message, ".google.protobuf.Timestamp"),
            field("frame", 2, Uint32),
            field("count", 3, Uint32),
            field("positions", 4, Bytes),
            field("rotations", 5, Bytes),
            field("scales", 6, Bytes),
            field("velocities", 7, Bytes),
            field("sh_rest", 8, Bytes),
        ],
        &[],
    );
    let mut momentum = field("momentum", 8, Double);
    momentum.repeated = true;
    let mut angular = field("angular_momentum", 9, Double);
    angular.repeated = true;
    let diagnostics = d::message(
        "FrameDiagnostics",
        &[
            typed("timestamp", 1, Message, ".google.protobuf.Timestamp"),
            field("frame", 2, Uint32),
            field("substeps", 3, Uint32),
            field("dt", 4, Double),
            field("kinetic_energy", 5, Double),
            field("potential_energy", 6, Double),
            field("elastic_energy", 7, Double),
            momentum,
            angular,
            field("max_speed", 10, Float),
            field("min_j", 11, Float),
            field("max_j", 12, Float),
            field("active_blocks", 13, Uint32),
            field("wall_s", 14, Double),
        ],
        &[],
    );
    d::set(&[
        timestamp_file(),
        d::file(
            "splatbake/splat.proto",
            "splatbake",
            &["google/protobuf/timestamp.proto"],
            &[splat_static, splat_frame, diagnostics],
        ),
    ])
}

fn le_bytes<T: bytemuck::Pod>(v: &[T]) -> &[u8] {
    bytemuck::cast_slice(v)
}

/// The point cloud message of Gaussians `range` of `cloud`: x, y, z, red, green, blue, alpha (FLOAT32).
pub fn pointcloud_message(cloud: &Cloud, range: std::ops::Range<usize>, time: f64, frame_id: &str) -> Vec<u8> {
    const NAMES: [&str; 7] = ["x", "y", "z", "red", "green", "blue", "alpha"];
    let mut data = Vec::with_capacity(range.len() * 28);
    for i in range {
        let p = cloud.positions[i];
        let dc = cloud.sh_dc[i];
        let rgba = [
            (0.5 + C0 * dc[0]).clamp(0.0, 1.0),
            (0.5 + C0 * dc[1]).clamp(0.0, 1.0),
            (0.5 + C0 * dc[2]).clamp(0.0, 1.0),
            cloud.opacities[i].clamp(0.0, 1.0),
        ];
        for v in p.iter().chain(rgba.iter()) {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut identity_q = Encoder::new();
    identity_q.double(4, 1.0);
    let mut pose = Encoder::new();
    pose.message(1, &Encoder::new()).message(2, &identity_q);
    let mut m = Encoder::new();
    m.message(1, &timestamp(time)).bytes(2, frame_id.as_bytes()).message(3, &pose).fixed32(4, 28);
    for (k, name) in NAMES.iter().enumerate() {
        let mut f = Encoder::new();
        f.string(1, name).fixed32(2, (k * 4) as u32).uint(3, 7);
        m.message(5, &f);
    }
    m.bytes(6, &data);
    m.buf
}

fn splat_static_message(cloud: &Cloud, objects: &[ObjectSpan], time: f64) -> Vec<u8> {
    let mut m = Encoder::new();
    m.message(1, &timestamp(time))
        .uint(2, cloud.len() as u64)
        .uint(3, cloud.sh_degree as u64)
        .bytes(4, le_bytes(&cloud.opacities))
        .bytes(5, le_bytes(&cloud.sh_dc))
        .bytes(6, le_bytes(&cloud.material_ids));
    for o in objects {
        m.string(7, &o.name);
    }
    let starts: Vec<u8> = {
        let mut e = Encoder::new();
        for o in objects {
            let mut v = o.range.start as u64;
            while v >= 0x80 {
                e.buf.push((v as u8) | 0x80);
                v >>= 7;
            }
            e.buf.push(v as u8);
        }
        e.buf
    };
    // Packed repeated uint32 (written even when the only start is 0).
    if !objects.is_empty() {
        m.bytes(8, &starts);
    }
    m.buf
}

fn splat_frame_message(cloud: &Cloud, state: &FrameState, frame: u32, time: f64) -> Vec<u8> {
    let mut m = Encoder::new();
    m.message(1, &timestamp(time))
        .uint(2, frame as u64)
        .uint(3, cloud.len() as u64)
        .bytes(4, le_bytes(&cloud.positions))
        .bytes(5, le_bytes(&cloud.rotations))
        .bytes(6, le_bytes(&cloud.scales))
        .bytes(7, le_bytes(&state.velocities))
        .bytes(8, le_bytes(&cloud.sh_rest));
    m.buf
}

fn diagnostics_message(state: &FrameState, frame: u32, time: f64) -> Vec<u8> {
    let dg = &state.diagnostics;
    let mut m = Encoder::new();
    m.message(1, &timestamp(time))
        .uint(2, frame as u64)
        .uint(3, dg.substeps as u64)
        .double(4, dg.dt)
        .double(5, dg.kinetic_energy)
        .double(6, dg.potential_energy)
        .double(7, dg.elastic_energy)
        .packed_doubles(8, &dg.momentum)
        .packed_doubles(9, &dg.angular_momentum)
        .float(10, dg.max_speed)
        .float(11, dg.min_j)
        .float(12, dg.max_j)
        .uint(13, dg.active_blocks as u64)
        .double(14, dg.wall_s);
    m.buf
}

struct Channels {
    objects: Vec<(u16, ObjectSpan)>,
    splats: u16,
    splat_static: u16,
    diagnostics: u16,
}

/// Writes one bake's MCAP, frame by frame, into a temporary that appears on [`McapCache::finish`].
pub struct McapCache {
    path: PathBuf,
    atomic: Option<AtomicFile>,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: Channels,
    sequence: u32,
    wrote_static: bool,
    objects: Vec<ObjectSpan>,
}

impl McapCache {
    pub fn create(path: &Path, objects: &[ObjectSpan]) -> Result<Self, McapCacheError> {
        let io = |source| McapCacheError::Io { path: path.to_path_buf(), source };
        let mc = |source| McapCacheError::Mcap { path: path.to_path_buf(), source };
        let mut atomic = AtomicFile::create(path).map_err(io)?;
        let file = atomic.file().try_clone().map_err(io)?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(format!("splatbake {}", env!("CARGO_PKG_VERSION")));
        let mut w = options.create(BufWriter::with_capacity(1 << 20, file)).map_err(mc)?;
        let pc_schema = w.add_schema(POINTCLOUD_SCHEMA, "protobuf", &pointcloud_descriptor_set()).map_err(mc)?;
        let splat_set = splat_descriptor_set();
        let frame_schema = w.add_schema(SPLAT_FRAME_SCHEMA, "protobuf", &splat_set).map_err(mc)?;
        let static_schema = w.add_schema(SPLAT_STATIC_SCHEMA, "protobuf", &splat_set).map_err(mc)?;
        let diag_schema = w.add_schema(DIAGNOSTICS_SCHEMA, "protobuf", &splat_set).map_err(mc)?;
        let none = BTreeMap::new();
        let mut object_channels = Vec::new();
        for o in objects {
            let id = w.add_channel(pc_schema, &format!("/objects/{}", o.name), "protobuf", &none).map_err(mc)?;
            object_channels.push((id, o.clone()));
        }
        let channels = Channels {
            objects: object_channels,
            splats: w.add_channel(frame_schema, "/splats", "protobuf", &none).map_err(mc)?,
            splat_static: w.add_channel(static_schema, "/splats/static", "protobuf", &none).map_err(mc)?,
            diagnostics: w.add_channel(diag_schema, "/diagnostics", "protobuf", &none).map_err(mc)?,
        };
        Ok(Self {
            path: path.to_path_buf(),
            atomic: Some(atomic),
            writer: Some(w),
            channels,
            sequence: 0,
            wrote_static: false,
            objects: objects.to_vec(),
        })
    }

    fn put(&mut self, channel_id: u16, time: f64, data: &[u8]) -> Result<(), McapCacheError> {
        let ns = (time * 1e9).round().max(0.0) as u64;
        let header =
            mcap::records::MessageHeader { channel_id, sequence: self.sequence, log_time: ns, publish_time: ns };
        self.sequence += 1;
        if let Some(w) = self.writer.as_mut() {
            w.write_to_known_channel(&header, data)
                .map_err(|source| McapCacheError::Mcap { path: self.path.clone(), source })?;
        }
        Ok(())
    }

    /// Writes frame `frame` (simulated time `time`): `deformed` is the rest cloud deformed by `state`.
    pub fn write_frame(
        &mut self,
        frame: u32,
        time: f64,
        deformed: &Cloud,
        state: &FrameState,
    ) -> Result<(), McapCacheError> {
        if !self.wrote_static {
            let msg = splat_static_message(deformed, &self.objects, time);
            self.put(self.channels.splat_static, time, &msg)?;
            self.wrote_static = true;
        }
        let objects = self.channels.objects.clone();
        for (id, span) in &objects {
            let msg = pointcloud_message(deformed, span.range.clone(), time, "world");
            self.put(*id, time, &msg)?;
        }
        self.put(self.channels.splats, time, &splat_frame_message(deformed, state, frame, time))?;
        self.put(self.channels.diagnostics, time, &diagnostics_message(state, frame, time))?;
        Ok(())
    }

    /// Writes the summary and index and moves the file into place.
    pub fn finish(mut self) -> Result<(), McapCacheError> {
        let io = |source| McapCacheError::Io { path: self.path.clone(), source };
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|source| McapCacheError::Mcap { path: self.path.clone(), source })?;
            let buffered = w.into_inner();
            buffered.into_inner().map_err(|e| io(e.into_error()))?;
        }
        if let Some(atomic) = self.atomic.take() {
            atomic.commit().map_err(io)?;
        }
        Ok(())
    }
}
