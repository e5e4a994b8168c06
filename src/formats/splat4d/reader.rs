//! Reading a `.splat4d`: the header, channel table and frame index are checked against the
//! file's real size before anything is allocated from them; the static block is decoded once
//! and any frame from its keyframe's block and its own.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use super::codec::{decompress, take_channel};
use super::{
    channel_comps, from_log_covariance, is_splat4d, Channel, Header, CHANNEL_BYTES, CH_LOG_COVARIANCE, CH_LOG_SCALE,
    CH_POSITION, CH_ROTATION, CH_SH_ROTATION, DC_STEP, HEADER_BYTES, KNOWN_REQUIRED_FLAGS, OLDEST_READ_VERSION,
    OPACITY_STEP, SH_REST_STEP, VERSION,
};
use crate::formats::FormatError;
use crate::gaussians::{Cloud, ExtraAttribute, ALPHA_ATTRIBUTE};

enum Source {
    File(File),
    Bytes(Vec<u8>),
}

impl Source {
    fn read_at(&self, offset: u64, len: usize) -> std::io::Result<Vec<u8>> {
        match self {
            Source::Bytes(b) => {
                let start = usize::try_from(offset).unwrap_or(usize::MAX);
                let range = start.checked_add(len).and_then(|end| b.get(start..end));
                range.map(<[u8]>::to_vec).ok_or_else(|| std::io::ErrorKind::UnexpectedEof.into())
            }
            Source::File(f) => {
                let mut f = f;
                f.seek(SeekFrom::Start(offset))?;
                let mut out = vec![0u8; len];
                f.read_exact(&mut out)?;
                Ok(out)
            }
        }
    }
}

/// What never changes, decoded once.
struct Static {
    opacities: Vec<f32>,
    sh_dc: Vec<[f32; 3]>,
    sh_rest: Vec<f32>,
    material_ids: Vec<u32>,
    interior: Vec<bool>,
}

/// Where a file's bytes go (for `inspect`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Splat4dSizes {
    pub file_bytes: u64,
    /// Fixed header and channel table.
    pub header_bytes: u64,
    /// The static block (opacity, colour, SH, material ids, interior flags).
    pub static_bytes: u64,
    /// Every frame's block, in order.
    pub frame_bytes: Vec<u64>,
    pub index_bytes: u64,
}

/// An open `.splat4d`.
pub struct Splat4d {
    path: PathBuf,
    source: Source,
    pub header: Header,
    pub channels: Vec<Channel>,
    /// Block starts: the static block, then frame 0, 1, …; each ends where the next starts
    /// (the last at the index).
    offsets: Vec<u64>,
    file_len: u64,
    stat: Static,
}

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn le_f32(b: &[u8], at: usize) -> f32 {
    f32::from_bits(le_u32(b, at))
}

impl Splat4d {
    /// Opens `path`, reading only the header, table, index and static block.
    pub fn open(path: &Path) -> Result<Self, FormatError> {
        let file = File::open(path).map_err(|e| FormatError::io(path, e))?;
        let len = file.metadata().map_err(|e| FormatError::io(path, e))?.len();
        Self::from_source(path, Source::File(file), len)
    }

    /// A file already read into memory.
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self, FormatError> {
        let len = bytes.len() as u64;
        Self::from_source(path, Source::Bytes(bytes), len)
    }

    fn bad(&self, field: impl Into<String>, problem: impl Into<String>) -> FormatError {
        FormatError::invalid(&self.path, field, problem)
    }

    fn from_source(path: &Path, source: Source, file_len: u64) -> Result<Self, FormatError> {
        let bad = |field: &str, problem: String| FormatError::invalid(path, field, problem);
        let head_len = (HEADER_BYTES as u64).min(file_len) as usize;
        let b = source.read_at(0, head_len).map_err(|e| FormatError::io(path, e))?;
        if !is_splat4d(&b) {
            return Err(bad("magic", "not a .splat4d file (no SPLAT4D magic)".into()));
        }
        if b.len() < HEADER_BYTES {
            return Err(bad("header", format!("{file_len} bytes; the header alone is {HEADER_BYTES}")));
        }
        let header = parse_header(&b);
        if !(OLDEST_READ_VERSION..=VERSION).contains(&header.version) {
            let problem =
                format!("version {}; this splatbake reads versions {OLDEST_READ_VERSION}..={VERSION}", header.version);
            return Err(bad("version", problem));
        }
        let unknown = header.required_flags & !KNOWN_REQUIRED_FLAGS;
        if unknown != 0 {
            return Err(bad("required_flags", format!("unknown required flag bits {unknown:#x}")));
        }
        if header.sh_degree > 3 || header.keyframe_interval == 0 {
            let problem = format!("sh_degree {} (0..=3), interval {}", header.sh_degree, header.keyframe_interval);
            return Err(bad("sh_degree/keyframe_interval", problem));
        }
        let table_end = (HEADER_BYTES + CHANNEL_BYTES * header.channels as usize) as u64;
        let index_len = 8 * (header.frames as u64 + 1);
        if header.index_offset < table_end || header.index_offset.checked_add(index_len) != Some(file_len) {
            let problem = format!(
                "the header claims {} frames indexed at byte {}, but the file has {file_len} bytes (truncated or damaged)",
                header.frames, header.index_offset
            );
            return Err(bad("index_offset", problem));
        }
        let table = source.read_at(HEADER_BYTES as u64, (table_end as usize) - HEADER_BYTES);
        let channels = parse_channels(path, header.version, &table.map_err(|e| FormatError::io(path, e))?)?;
        let index = source.read_at(header.index_offset, index_len as usize).map_err(|e| FormatError::io(path, e))?;
        let offsets: Vec<u64> =
            index.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8]))).collect();
        let ordered = offsets.windows(2).all(|w| w[0] <= w[1]);
        if offsets.first() != Some(&table_end) || !ordered || offsets.last().is_some_and(|&l| l > header.index_offset) {
            return Err(bad("frame index", "block offsets are not in order within the file".into()));
        }
        let mut s4d = Splat4d {
            path: path.to_path_buf(),
            source,
            header,
            channels,
            offsets,
            file_len,
            stat: Static {
                opacities: Vec::new(),
                sh_dc: Vec::new(),
                sh_rest: Vec::new(),
                material_ids: Vec::new(),
                interior: Vec::new(),
            },
        };
        s4d.stat = s4d.read_static()?;
        Ok(s4d)
    }

    /// Block `k` of the index (0: static, 1 + f: frame f), decompressed to at most `limit` bytes.
    fn block(&self, k: usize, limit: usize, field: &str) -> Result<Vec<u8>, FormatError> {
        let start = self.offsets[k];
        let end = self.offsets.get(k + 1).copied().unwrap_or(self.header.index_offset);
        let packed = self.source.read_at(start, (end - start) as usize).map_err(|e| FormatError::io(&self.path, e))?;
        decompress(&packed, limit).map_err(|p| self.bad(field, p))
    }

    fn read_static(&self) -> Result<Static, FormatError> {
        let n = self.header.count as usize;
        let per = ((self.header.sh_degree as usize + 1).pow(2) - 1) * 3;
        let comps = [1usize, 3, per, 1, 1];
        let limit: usize = comps.iter().filter(|&&c| c > 0).map(|c| 1 + 4 * n * c).sum();
        let raw = self.block(0, limit, "static block")?;
        let short = || self.bad("static block", format!("too short for {n} Gaussians"));
        // The last channel (interior flags) is at least one byte per Gaussian: the decoded
        // length proves the claimed count before anything is allocated from it.
        if raw.len() < n {
            return Err(short());
        }
        let mut at = 0;
        let opacity = take_channel(&raw, &mut at, n, 1).ok_or_else(short)?;
        let dc = take_channel(&raw, &mut at, n, 3).ok_or_else(short)?;
        let sh = if per > 0 { take_channel(&raw, &mut at, n, per).ok_or_else(short)? } else { Vec::new() };
        let ids = take_channel(&raw, &mut at, n, 1).ok_or_else(short)?;
        let interior = take_channel(&raw, &mut at, n, 1).ok_or_else(short)?;
        if at != raw.len() {
            return Err(self.bad("static block", format!("{} bytes left over", raw.len() - at)));
        }
        Ok(Static {
            opacities: opacity.iter().map(|&q| (q as f32 * OPACITY_STEP).clamp(0.0, 1.0)).collect(),
            sh_dc: dc.chunks_exact(3).map(|c| [0, 1, 2].map(|k| c[k] as f32 * DC_STEP)).collect(),
            sh_rest: sh.iter().map(|&q| q as f32 * SH_REST_STEP).collect(),
            material_ids: ids.iter().map(|&m| m.max(0) as u32).collect(),
            interior: interior.iter().map(|&b| b != 0).collect(),
        })
    }

    /// Frames in the file.
    pub fn frames(&self) -> u32 {
        self.header.frames
    }

    pub fn count(&self) -> usize {
        self.header.count as usize
    }

    /// The bake frame numbers the file holds.
    pub fn frame_numbers(&self) -> std::ops::Range<u32> {
        self.header.first_frame..self.header.first_frame.saturating_add(self.header.frames)
    }

    /// The frame of bake frame number `number` (`ply/frame_NNNN.ply` numbering); out of range is
    /// an error naming the file and what it holds.
    pub fn frame_number(&self, number: u32) -> Result<Cloud, FormatError> {
        let range = self.frame_numbers();
        if !range.contains(&number) {
            let held =
                if range.is_empty() { "none".to_string() } else { format!("{}..={}", range.start, range.end - 1) };
            let problem = format!("frame {number} is not in the file: it holds {} frames ({held})", self.frames());
            return Err(self.bad("frame", problem));
        }
        self.frame(number - range.start)
    }

    /// The integers of block `k` (kind byte checked), one Vec per channel.
    fn frame_ints(&self, f: u32, key: bool) -> Result<Vec<Vec<i32>>, FormatError> {
        let n = self.count();
        let limit = 1 + self.channels.iter().map(|c| 1 + 4 * n * c.comps).sum::<usize>();
        let field = format!("frame {f}");
        let raw = self.block(1 + f as usize, limit, &field)?;
        if raw.first() != Some(&u8::from(!key)) {
            let problem = format!("block kind {:?}, expected {}", raw.first(), if key { "keyframe" } else { "delta" });
            return Err(self.bad(field, problem));
        }
        let mut at = 1;
        let mut out = Vec::with_capacity(self.channels.len());
        for c in &self.channels {
            let short = || self.bad(format!("frame {f}"), format!("too short for {n} Gaussians"));
            out.push(take_channel(&raw, &mut at, n, c.comps).ok_or_else(short)?);
        }
        if at != raw.len() {
            return Err(self.bad(field, format!("{} bytes left over", raw.len() - at)));
        }
        Ok(out)
    }

    /// Frame `index` (0-based within the file), decoded from its keyframe and its own block.
    pub fn frame(&self, index: u32) -> Result<Cloud, FormatError> {
        if index >= self.frames() {
            return Err(self.bad("frame", format!("index {index}; the file holds {} frames", self.frames())));
        }
        let key = index - index % self.header.keyframe_interval;
        let mut ints = self.frame_ints(key, true)?;
        if key != index {
            for (values, delta) in ints.iter_mut().zip(self.frame_ints(index, false)?) {
                values.iter_mut().zip(delta).for_each(|(v, d)| *v = v.wrapping_add(d));
            }
        }
        Ok(self.cloud(&ints))
    }

    fn cloud(&self, ints: &[Vec<i32>]) -> Cloud {
        let n = self.count();
        let s = &self.stat;
        let mut cloud = Cloud {
            positions: vec![[0.0; 3]; n],
            scales: vec![[1.0; 3]; n],
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacities: s.opacities.clone(),
            sh_degree: self.header.sh_degree,
            sh_dc: s.sh_dc.clone(),
            sh_rest: s.sh_rest.clone(),
            normals: None,
            material_ids: s.material_ids.clone(),
            interior: s.interior.clone(),
            extras: Vec::new(),
        };
        let mut sh_rotations = None;
        for (c, values) in self.channels.iter().zip(ints) {
            let origin = |k: usize| c.origin.get(k).copied().unwrap_or(0.0);
            let value = |i: usize, k: usize| origin(k) + values[i * c.comps + k] as f32 * c.step;
            let quats = || -> Vec<[f32; 4]> {
                (0..n)
                    .map(|i| {
                        let q = crate::formats::normalize_quat([0, 1, 2, 3].map(|k| value(i, k)));
                        if q.iter().all(|v| *v == 0.0) {
                            [1.0, 0.0, 0.0, 0.0]
                        } else {
                            q
                        }
                    })
                    .collect()
            };
            match c.id {
                CH_POSITION => cloud.positions = (0..n).map(|i| [0, 1, 2].map(|k| value(i, k))).collect(),
                CH_LOG_SCALE => cloud.scales = (0..n).map(|i| [0, 1, 2].map(|k| value(i, k).exp())).collect(),
                CH_LOG_COVARIANCE => {
                    let shapes = (0..n).map(|i| from_log_covariance([0, 1, 2, 3, 4, 5].map(|k| value(i, k))));
                    (cloud.scales, cloud.rotations) = shapes.unzip();
                }
                CH_ROTATION => cloud.rotations = quats(),
                CH_SH_ROTATION => sh_rotations = Some(quats()),
                _ => cloud.extras.push(ExtraAttribute {
                    name: ALPHA_ATTRIBUTE.into(),
                    values: (0..n).map(|i| value(i, 0)).collect(),
                }),
            }
        }
        if let Some(r) = sh_rotations {
            crate::gaussians::geometry::rotate_sh(&mut cloud, &r);
        }
        cloud
    }

    /// Bytes per part of the file.
    pub fn sizes(&self) -> Splat4dSizes {
        let ends = self.offsets.iter().skip(1).copied().chain([self.header.index_offset]);
        let blocks: Vec<u64> = self.offsets.iter().zip(ends).map(|(s, e)| e - s).collect();
        Splat4dSizes {
            file_bytes: self.file_len,
            header_bytes: self.offsets.first().copied().unwrap_or(0),
            static_bytes: blocks.first().copied().unwrap_or(0),
            frame_bytes: blocks.iter().skip(1).copied().collect(),
            index_bytes: self.file_len - self.header.index_offset,
        }
    }
}

fn parse_header(b: &[u8]) -> Header {
    Header {
        version: le_u32(b, 8),
        required_flags: le_u32(b, 12),
        optional_flags: le_u32(b, 16),
        count: le_u32(b, 20),
        frames: le_u32(b, 24),
        first_frame: le_u32(b, 28),
        keyframe_interval: le_u32(b, 32),
        sh_degree: b[36],
        channels: b[37],
        fps: le_f32(b, 40),
        index_offset: u64::from_le_bytes(b[48..56].try_into().unwrap_or([0; 8])),
    }
}

/// The channel table: ids `version` knows with their component counts, positive finite steps, no
/// id twice, position and the shape present (version 1: rotation and scale; 2: log-covariance).
fn parse_channels(path: &Path, version: u32, table: &[u8]) -> Result<Vec<Channel>, FormatError> {
    let mut channels: Vec<Channel> = Vec::new();
    for (k, e) in table.chunks_exact(CHANNEL_BYTES).enumerate() {
        let field = format!("channel {k}");
        let Some(comps) = channel_comps(version, e[0]) else {
            let problem = format!("unknown channel id {} in version {version}", e[0]);
            return Err(FormatError::invalid(path, field, problem));
        };
        let step = le_f32(e, 4);
        if e[1] as usize != comps || !(step > 0.0 && step.is_finite()) || channels.iter().any(|c| c.id == e[0]) {
            let problem = format!("id {} with {} components, step {step} (or given twice)", e[0], e[1]);
            return Err(FormatError::invalid(path, field, problem));
        }
        let origin = [0, 1, 2, 3].map(|c| le_f32(e, 8 + 4 * c));
        channels.push(Channel { id: e[0], comps, step, origin });
    }
    let shape: &[(u8, &str)] = if version == 1 {
        &[(CH_ROTATION, "rotation"), (CH_LOG_SCALE, "scale")]
    } else {
        &[(CH_LOG_COVARIANCE, "log-covariance")]
    };
    for &(id, name) in [(CH_POSITION, "position")].iter().chain(shape) {
        if !channels.iter().any(|c| c.id == id) {
            return Err(FormatError::invalid(path, "channels", format!("no {name} channel")));
        }
    }
    Ok(channels)
}
