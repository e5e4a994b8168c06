//! Encoding a `.splat4d` stream: the static block once, then one block per frame, then the
//! frame index; the header is rewritten at the end with the frame count and the index offset.

use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::codec::{compress, put_channel, put_channel_wide};
use super::{
    log_covariance, Channel, Header, ALPHA_STEP, CHANNEL_BYTES, CH_ALPHA, CH_LOG_COVARIANCE, CH_POSITION,
    CH_SH_ROTATION, DC_STEP, HEADER_BYTES, LOG_COVARIANCE_STEP, OPACITY_STEP, POSITION_STEP_OF_EXTENT, ROTATION_STEP,
    SH_REST_STEP, VERSION,
};
use crate::formats::FormatError;
use crate::gaussians::Cloud;

/// Encoder settings.
#[derive(Debug, Clone, Copy)]
pub struct Splat4dOptions {
    /// A keyframe every this many frames (≥ 1).
    pub keyframe_interval: u32,
    /// Position step in metres; `None`: [`POSITION_STEP_OF_EXTENT`] × the first frame's extent.
    pub position_step: Option<f32>,
    /// zstd level of every block (15: the first level with zstd's optimal parsing, 6 % smaller
    /// than 9 on the demo at about a quarter of the speed; docs/caches.md).
    pub level: i32,
}

impl Default for Splat4dOptions {
    fn default() -> Self {
        Self { keyframe_interval: 4, position_step: None, level: 15 }
    }
}

/// Where the file's frames sit in the bake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeline {
    /// The bake frame number of the first frame.
    pub first_frame: u32,
    pub fps: f32,
}

/// One frame's motion, Gaussian `i` being the static block's `i`.
#[derive(Debug, Clone, Copy)]
pub struct FrameMotion<'a> {
    pub positions: &'a [[f32; 3]],
    /// Unit quaternions `[w, x, y, z]`; the sign is free.
    pub rotations: &'a [[f32; 4]],
    /// Linear scales (positive).
    pub scales: &'a [[f32; 3]],
    /// The rotation the SH bands were turned by this frame (only when the file has bands).
    pub sh_rotations: Option<&'a [[f32; 4]]>,
    /// The plastic state (only when the file was created with it).
    pub alpha: Option<&'a [f32]>,
}

/// A `.splat4d` being written to `W` (a file opened by `util::atomic`, or memory).
pub struct Splat4dEncoder<W: Write + Seek> {
    w: W,
    /// Named in errors.
    path: PathBuf,
    header: Header,
    channels: Vec<Channel>,
    /// The last keyframe's integers per channel, for the frames that follow it.
    keyframe: Vec<Vec<i32>>,
    /// The last keyframe's quaternions per quaternion channel, so each frame picks the sign
    /// nearest them (q and −q are one rotation; the nearer one gives small residuals).
    key_quats: Vec<Vec<[f32; 4]>>,
    offsets: Vec<u64>,
    written: u64,
    opts: Splat4dOptions,
}

fn invalid(path: &Path, field: impl Into<String>, problem: impl Into<String>) -> FormatError {
    FormatError::invalid(path, field, problem)
}

/// The first frame's extent: the largest side of its centres' bounding box (1 when empty/flat).
fn extent(positions: &[[f32; 3]]) -> ([f32; 3], f32) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in positions.iter().filter(|p| p.iter().all(|c| c.is_finite())) {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if !lo[0].is_finite() {
        return ([0.0; 3], 1.0);
    }
    let e = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    (lo, if e > 0.0 { e } else { 1.0 })
}

/// Integers of `x / step`, refusing values that are not finite or overflow an i32.
fn quantise(x: f32, step: f32) -> Option<i32> {
    let q = (x as f64 / step as f64).round();
    (q.is_finite() && q.abs() < i32::MAX as f64).then_some(q as i32)
}

impl<W: Write + Seek> Splat4dEncoder<W> {
    /// Writes the header placeholder, the channel table and the static block of `rest`
    /// (opacity, colour, SH bands, material ids, interior flags: unchanged by any frame).
    /// `first_positions` (the first frame's centres) fix the position step; `alpha` says
    /// whether every frame will carry the plastic state.
    pub fn new(
        mut w: W,
        path: &Path,
        rest: &Cloud,
        first_positions: &[[f32; 3]],
        timeline: Timeline,
        alpha: bool,
        opts: Splat4dOptions,
    ) -> Result<Self, FormatError> {
        let n = rest.len();
        let count = u32::try_from(n).map_err(|_| invalid(path, "count", format!("{n} Gaussians exceed u32")))?;
        if opts.keyframe_interval == 0 {
            return Err(invalid(path, "keyframe_interval", "must be at least 1"));
        }
        let (origin, ext) = extent(first_positions);
        let step = opts.position_step.unwrap_or(ext * POSITION_STEP_OF_EXTENT);
        if !(step > 0.0 && step.is_finite()) {
            return Err(invalid(path, "position step", format!("{step} is not a positive finite step")));
        }
        let mut channels = vec![
            Channel { id: CH_POSITION, comps: 3, step, origin: [origin[0], origin[1], origin[2], 0.0] },
            Channel { id: CH_LOG_COVARIANCE, comps: 6, step: LOG_COVARIANCE_STEP, origin: [0.0; 4] },
        ];
        if rest.sh_degree > 0 {
            channels.push(Channel { id: CH_SH_ROTATION, comps: 4, step: ROTATION_STEP, origin: [0.0; 4] });
        }
        if alpha {
            channels.push(Channel { id: CH_ALPHA, comps: 1, step: ALPHA_STEP, origin: [0.0; 4] });
        }
        let header = Header {
            version: VERSION,
            required_flags: 0,
            optional_flags: 0,
            count,
            frames: 0,
            first_frame: timeline.first_frame,
            keyframe_interval: opts.keyframe_interval,
            sh_degree: rest.sh_degree,
            channels: channels.len() as u8,
            fps: timeline.fps,
            index_offset: 0,
        };
        let io = |e| FormatError::io(path, e);
        w.write_all(&header.to_bytes()).map_err(io)?;
        for c in &channels {
            w.write_all(&c.to_bytes()).map_err(io)?;
        }
        let written = (HEADER_BYTES + CHANNEL_BYTES * channels.len()) as u64;
        let quats = channels.iter().filter(|c| c.comps == 4).count();
        let mut enc = Self {
            w,
            path: path.to_path_buf(),
            header,
            keyframe: vec![Vec::new(); channels.len()],
            key_quats: vec![Vec::new(); quats],
            channels,
            offsets: Vec::new(),
            written,
            opts,
        };
        let block = static_block(rest).ok_or_else(|| invalid(path, "static block", "a value is not finite"))?;
        enc.put_block(&block)?;
        Ok(enc)
    }

    fn put_block(&mut self, raw: &[u8]) -> Result<(), FormatError> {
        let packed = compress(raw, self.opts.level).map_err(|e| FormatError::io(&self.path, e))?;
        self.w.write_all(&packed).map_err(|e| FormatError::io(&self.path, e))?;
        self.offsets.push(self.written);
        self.written += packed.len() as u64;
        Ok(())
    }

    /// Encodes the next frame: a keyframe every `keyframe_interval` frames, else relative to
    /// the last keyframe.
    pub fn add_frame(&mut self, m: &FrameMotion) -> Result<(), FormatError> {
        let n = self.header.count as usize;
        let f = self.header.frames;
        let key = f.is_multiple_of(self.header.keyframe_interval);
        let lens = [m.positions.len(), m.rotations.len(), m.scales.len()];
        if lens.iter().any(|&l| l != n) {
            return Err(invalid(&self.path, format!("frame {f}"), format!("{lens:?} values for {n} Gaussians")));
        }
        let mut raw = vec![u8::from(!key)];
        let mut quat = 0;
        for k in 0..self.channels.len() {
            let ch = self.channels[k];
            let values = match ch.id {
                CH_POSITION => self.ints(f, "position", m.positions.iter().map(|p| p.to_vec()), ch)?,
                CH_LOG_COVARIANCE => {
                    let logs = m.scales.iter().zip(m.rotations).map(|(&s, &r)| log_covariance(s, r).to_vec());
                    self.ints(f, "shape", logs, ch)?
                }
                CH_SH_ROTATION => {
                    let q = m.sh_rotations.filter(|q| q.len() == n).ok_or_else(|| {
                        invalid(&self.path, format!("frame {f}"), "no SH rotation for every Gaussian")
                    })?;
                    let aligned = self.align(quat, q, key);
                    quat += 1;
                    self.ints(f, "SH rotation", aligned.iter().map(|q| q.to_vec()), ch)?
                }
                _ => {
                    let a = m.alpha.filter(|a| a.len() == n).ok_or_else(|| {
                        invalid(&self.path, format!("frame {f}"), "no plastic state for every Gaussian")
                    })?;
                    self.ints(f, "alpha", a.iter().map(|v| vec![*v]), ch)?
                }
            };
            if key {
                put_channel(&mut raw, &values, ch.comps);
                self.keyframe[k] = values;
            } else {
                let delta: Vec<i32> = values.iter().zip(&self.keyframe[k]).map(|(v, k)| v.wrapping_sub(*k)).collect();
                put_channel(&mut raw, &delta, ch.comps);
            }
        }
        self.put_block(&raw)?;
        self.header.frames += 1;
        Ok(())
    }

    /// Unit quaternions with the sign nearest the keyframe's (keyframes: w ≥ 0).
    fn align(&mut self, which: usize, q: &[[f32; 4]], key: bool) -> Vec<[f32; 4]> {
        let unit = q.iter().map(|&q| {
            let q = crate::formats::normalize_quat(q);
            if q.iter().all(|c| *c == 0.0) {
                [1.0, 0.0, 0.0, 0.0]
            } else {
                q
            }
        });
        if key {
            let out: Vec<[f32; 4]> = unit.map(|q| if q[0] < 0.0 { q.map(|c| -c) } else { q }).collect();
            self.key_quats[which] = out.clone();
            return out;
        }
        unit.zip(&self.key_quats[which])
            .map(|(q, k)| {
                let dot: f32 = (0..4).map(|c| q[c] * k[c]).sum();
                if dot < 0.0 {
                    q.map(|c| -c)
                } else {
                    q
                }
            })
            .collect()
    }

    /// The channel's integers of `values` (one Vec per Gaussian), naming frame and Gaussian on
    /// a value that is not finite or does not fit.
    fn ints(
        &self,
        f: u32,
        what: &str,
        values: impl Iterator<Item = Vec<f32>>,
        ch: Channel,
    ) -> Result<Vec<i32>, FormatError> {
        let mut out = Vec::with_capacity(self.header.count as usize * ch.comps);
        for (i, v) in values.enumerate() {
            for c in 0..ch.comps {
                let x = v.get(c).copied().unwrap_or(f32::NAN) - ch.origin.get(c).copied().unwrap_or(0.0);
                let q = quantise(x, ch.step).ok_or_else(|| {
                    invalid(
                        &self.path,
                        format!("frame {f}, Gaussian {i}"),
                        format!("{what} {v:?} is not finite or too far"),
                    )
                })?;
                out.push(q);
            }
        }
        Ok(out)
    }

    /// Writes the frame index and the final header; returns the writer.
    pub fn finish(mut self) -> Result<W, FormatError> {
        let io = |e| FormatError::io(&self.path, e);
        let index_offset = self.written;
        let mut index = Vec::with_capacity(8 * self.offsets.len());
        for o in &self.offsets {
            index.extend_from_slice(&o.to_le_bytes());
        }
        self.w.write_all(&index).map_err(io)?;
        self.header.index_offset = index_offset;
        self.w.seek(SeekFrom::Start(0)).map_err(io)?;
        self.w.write_all(&self.header.to_bytes()).map_err(io)?;
        self.w.seek(SeekFrom::End(0)).map_err(io)?;
        self.w.flush().map_err(io)?;
        Ok(self.w)
    }
}

/// The static block: opacity, SH DC, SH rest, material ids and interior flags, each a channel
/// of integers at the fixed version-1 steps; `None` when a value is not finite.
fn static_block(rest: &Cloud) -> Option<Vec<u8>> {
    let n = rest.len();
    let mut raw = Vec::new();
    let q = |x: f32, step: f32| quantise(x, step);
    let opacity: Option<Vec<i32>> = rest.opacities.iter().map(|&o| q(o, OPACITY_STEP)).collect();
    put_channel(&mut raw, &opacity?, 1);
    let dc: Option<Vec<i32>> = rest.sh_dc.iter().flat_map(|d| d.iter().map(|&c| q(c, DC_STEP))).collect();
    put_channel(&mut raw, &dc?, 3);
    let per = rest.sh_rest_per_channel() * 3;
    if per > 0 {
        let sh: Option<Vec<i32>> = rest.sh_rest.iter().take(n * per).map(|&c| q(c, SH_REST_STEP)).collect();
        put_channel(&mut raw, &sh?, per);
    }
    let ids: Vec<i32> = rest.material_ids.iter().map(|&m| m.min(i32::MAX as u32) as i32).collect();
    put_channel(&mut raw, &ids, 1);
    let interior: Vec<i32> = rest.interior.iter().map(|&b| i32::from(b)).collect();
    put_channel_wide(&mut raw, &interior, 1, 1);
    Some(raw)
}
