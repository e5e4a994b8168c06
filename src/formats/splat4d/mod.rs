//! `.splat4d`: a whole bake in one file (layout and error bounds in `docs/caches.md`).
//!
//! What never changes (opacity, colour and SH bands, material ids, interior flags) is stored
//! once; per frame only the motion: positions, the deformed shape as the matrix logarithm of
//! its covariance (version 2; version 1 stored rotations and log-scales, and is still read), the
//! SH rotation when there are bands, the plastic state when the bake carries it. Every channel is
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
/// The layout version this build writes.
pub const VERSION: u32 = 2;
/// The oldest layout version this build still reads (version 1: rotation and log-scale channels).
pub const OLDEST_READ_VERSION: u32 = 1;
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
/// Version 2's shape: the 6 entries `[L00, L11, L22, L01, L02, L12]` of `L = log Σ`, the matrix
/// logarithm of the covariance `Σ = R diag(s²) Rᵀ` (replaces version 1's rotation and log-scale).
pub const CH_LOG_COVARIANCE: u8 = 6;

/// Quantisation steps of the static block (fixed since version 1).
pub const OPACITY_STEP: f32 = 1.0 / 65536.0;
pub const DC_STEP: f32 = 1.0 / 4096.0;
pub const SH_REST_STEP: f32 = 1.0 / 512.0;

/// Default steps of the per-frame channels: the position step is this fraction of the first
/// frame's extent (largest side of its bounding box).
/// Error ≤ half of it: 4.9e-4 of the extent, half the 1e-3 budget.
pub const POSITION_STEP_OF_EXTENT: f32 = 1.0 / 1024.0;
/// SH-rotation quaternion components: error ≤ 2⁻¹⁰ each, angle error ≤ 2·asin(√4·2⁻¹⁰) ≈
/// 3.9e-3 rad (0.22°), about SPZ v3's.
pub const ROTATION_STEP: f32 = 1.0 / 512.0;
/// Entries of `log Σ`: each within 2⁻⁵, so `‖ΔL‖₂ ≤ 3 · 2⁻⁵` and (Weyl) every sorted axis length
/// is within a factor e^(±3 · 2⁻⁶) ≈ ±4.8 % of the baked one; the orientation error is what that
/// bound allows (none is defined for a sphere). Chosen on the demo's bytes (docs/caches.md).
pub const LOG_COVARIANCE_STEP: f32 = 1.0 / 16.0;
/// The plastic state α (`nacc_alpha`): error ≤ 4.9e-4.
pub const ALPHA_STEP: f32 = 1.0 / 1024.0;

/// Which components a channel id carries in layout `version`, `None` for an id that version
/// does not know (rotation and log-scale are version 1's, the log-covariance version 2's).
pub fn channel_comps(version: u32, id: u8) -> Option<usize> {
    match (version, id) {
        (_, CH_POSITION) | (1, CH_LOG_SCALE) => Some(3),
        (1, CH_ROTATION) | (_, CH_SH_ROTATION) => Some(4),
        (_, CH_ALPHA) => Some(1),
        (2, CH_LOG_COVARIANCE) => Some(6),
        _ => None,
    }
}

/// `log Σ` of a Gaussian with linear `scale` and unit `rotation`: `R diag(2 ln s) Rᵀ` as
/// `[L00, L11, L22, L01, L02, L12]` (f64 inside; scales below 1e-30 count as 1e-30).
pub fn log_covariance(scale: [f32; 3], rotation: [f32; 4]) -> [f32; 6] {
    let r = crate::gaussians::geometry::quat_to_matrix(rotation).cast::<f64>();
    let d = scale.map(|s| 2.0 * (s.max(1e-30) as f64).ln());
    let l = |i: usize, j: usize| (0..3).map(|k| r[(i, k)] * d[k] * r[(j, k)]).sum::<f64>() as f32;
    [l(0, 0), l(1, 1), l(2, 2), l(0, 1), l(0, 2), l(1, 2)]
}

/// The Gaussian of a `log Σ` ([`log_covariance`]'s order): its eigenvectors are the axes (a
/// right-handed rotation) and `exp(λ / 2)` the linear scales. Non-finite input gives a unit sphere.
pub fn from_log_covariance(l: [f32; 6]) -> ([f32; 3], [f32; 4]) {
    if !l.iter().all(|v| v.is_finite()) {
        return ([1.0; 3], [1.0, 0.0, 0.0, 0.0]);
    }
    let [a, b, c, d, e, f] = l.map(f64::from);
    let m = nalgebra::Matrix3::new(a, d, e, d, b, f, e, f, c);
    let eig = nalgebra::SymmetricEigen::new(m);
    let mut axes = eig.eigenvectors;
    if axes.determinant() < 0.0 {
        axes.set_column(2, &(-axes.column(2)));
    }
    let scales = [0, 1, 2].map(|k| (0.5 * eig.eigenvalues[k]).exp() as f32);
    (scales, crate::gaussians::geometry::matrix_to_quat(&axes.cast::<f32>()))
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
