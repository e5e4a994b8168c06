//! `.splat4d`: a whole bake in one file (layout and error bounds in `docs/caches.md`).
//!
//! What never changes (opacity, colour and SH bands, material ids, interior flags) is stored
//! once; per frame only the motion: positions, the deformed rotations and log-scales, the SH
//! rotation when there are bands, the plastic state when the bake carries it. Every channel is
//! quantised to a fixed step (so errors are bounded, not data-dependent), stored absolute on
//! keyframes every `keyframe_interval` frames and relative to its keyframe in between, so any
//! frame decodes from two blocks (its keyframe and itself) found through the frame index.
//! Blocks are zstd-compressed byte planes ([`codec`]).

pub mod codec;
mod reader;
mod writer;

pub use reader::{Splat4d, Splat4dSizes};
pub use writer::{FrameMotion, Splat4dEncoder, Splat4dOptions, Timeline};

/// The file's first eight bytes.
pub const MAGIC: &[u8; 8] = b"SPLAT4D\0";
/// The layout version this build writes and reads.
pub const VERSION: u32 = 1;
/// Fixed header bytes before the channel table.
pub const HEADER_BYTES: usize = 64;
/// Bytes per channel-table entry: id, comps, reserved u16, step f32, origin 4 × f32.
pub const CHANNEL_BYTES: usize = 24;
/// Required flags this version understands (none yet): any other bit set is refused.
pub const KNOWN_REQUIRED_FLAGS: u32 = 0;

/// Per-frame channel ids.
pub const CH_POSITION: u8 = 1;
pub const CH_ROTATION: u8 = 2;
pub const CH_LOG_SCALE: u8 = 3;
pub const CH_SH_ROTATION: u8 = 4;
pub const CH_ALPHA: u8 = 5;

/// Quantisation steps of the static block (fixed in version 1).
pub const OPACITY_STEP: f32 = 1.0 / 65536.0;
pub const DC_STEP: f32 = 1.0 / 4096.0;
pub const SH_REST_STEP: f32 = 1.0 / 512.0;

/// Default steps of the per-frame channels: the position step is this fraction of the first
/// frame's extent (largest side of its bounding box).
/// Error ≤ half of it: 4.9e-4 of the extent, half the 1e-3 budget.
pub const POSITION_STEP_OF_EXTENT: f32 = 1.0 / 1024.0;
/// Quaternion components: error ≤ 2⁻¹⁰ each, angle error ≤ 2·asin(√4·2⁻¹⁰) ≈ 3.9e-3 rad (0.22°),
/// about SPZ v3's.
pub const ROTATION_STEP: f32 = 1.0 / 512.0;
/// Natural-log scale: ratio error ≤ e^(2⁻⁷) − 1 ≈ 0.8 % (SPZ's 1/16 step: 3.2 %).
pub const LOG_SCALE_STEP: f32 = 1.0 / 64.0;
/// The plastic state α (`nacc_alpha`): error ≤ 4.9e-4.
pub const ALPHA_STEP: f32 = 1.0 / 1024.0;

/// Which components a channel id carries, `None` for an id this version does not know.
pub fn channel_comps(id: u8) -> Option<usize> {
    match id {
        CH_POSITION | CH_LOG_SCALE => Some(3),
        CH_ROTATION | CH_SH_ROTATION => Some(4),
        CH_ALPHA => Some(1),
        _ => None,
    }
}

/// One per-frame channel: the integer `q` of component `c` stands for `origin[c] + q × step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Channel {
    pub id: u8,
    pub comps: usize,
    pub step: f32,
    pub origin: [f32; 4],
}

impl Channel {
    fn to_bytes(self) -> [u8; CHANNEL_BYTES] {
        let mut b = [0u8; CHANNEL_BYTES];
        b[0] = self.id;
        b[1] = self.comps as u8;
        b[4..8].copy_from_slice(&self.step.to_le_bytes());
        for (c, o) in self.origin.iter().enumerate() {
            b[8 + 4 * c..12 + 4 * c].copy_from_slice(&o.to_le_bytes());
        }
        b
    }
}

/// The fixed header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Header {
    pub version: u32,
    pub required_flags: u32,
    pub optional_flags: u32,
    pub count: u32,
    pub frames: u32,
    /// The bake frame number of the file's first frame (`ply/frame_NNNN.ply` numbering).
    pub first_frame: u32,
    pub keyframe_interval: u32,
    pub sh_degree: u8,
    pub channels: u8,
    pub fps: f32,
    /// Where the frame index starts; the file ends 8 × (frames + 1) bytes after it.
    pub index_offset: u64,
}

impl Header {
    fn to_bytes(self) -> [u8; HEADER_BYTES] {
        let mut b = [0u8; HEADER_BYTES];
        b[..8].copy_from_slice(MAGIC);
        let words = [
            self.version,
            self.required_flags,
            self.optional_flags,
            self.count,
            self.frames,
            self.first_frame,
            self.keyframe_interval,
        ];
        for (k, w) in words.iter().enumerate() {
            b[8 + 4 * k..12 + 4 * k].copy_from_slice(&w.to_le_bytes());
        }
        b[36] = self.sh_degree;
        b[37] = self.channels;
        b[40..44].copy_from_slice(&self.fps.to_le_bytes());
        b[48..56].copy_from_slice(&self.index_offset.to_le_bytes());
        b
    }
}

/// True when `bytes` starts with the `.splat4d` magic.
pub fn is_splat4d(bytes: &[u8]) -> bool {
    bytes.starts_with(MAGIC)
}

#[cfg(test)]
mod tests;
