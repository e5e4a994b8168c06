//! What `--resume` needs: each frame's state in `.splatbake/`, and the bake checkpoint (the
//! solver's checkpoint with the frame and the scene's fingerprint), both in the one versioned
//! codec of [`crate::sim::checkpoint`]. With `--keep-states` also every frame's full solver
//! checkpoint (zstd-compressed) and a header saying what seeded them, kept after the bake, for
//! `--from-frame N`.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::gaussians::Cloud;
use crate::scene::Scene;
use crate::sim::checkpoint::{CheckpointReader, CheckpointWriter};
use crate::sim::frames::{FrameDiagnostics, FrameState};
use crate::sim::{Backend, SimError};
use crate::util::atomic::write_bytes_atomically;

use super::BakeError;

pub const STATE_DIR: &str = ".splatbake";
const FRAME_KIND: &[u8; 4] = b"FRAM";
const BAKE_KIND: &[u8; 4] = b"BAKE";
const REBAKE_KIND: &[u8; 4] = b"RBAK";
const HEADER: &str = "rebake.json";
/// zstd level of the kept per-frame checkpoints (fast; floats compress little anyway).
const ZSTD_LEVEL: i32 = 3;

/// What must not change between a kept bake and a `--from-frame` rebake: the particle set and
/// the grid and frame spacing it was simulated at.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RebakeHeader {
    pub particles: u64,
    pub dx: f32,
    pub fps: f32,
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> BakeError + '_ {
    move |source| BakeError::Io { path: path.to_path_buf(), source }
}

/// The per-frame states and the checkpoint of one bake's output folder.
pub struct StateStore {
    pub dir: PathBuf,
    fingerprint: String,
    /// Keep every frame's solver checkpoint (`--keep-states`).
    keep: bool,
}

impl StateStore {
    /// Creates `.splatbake/` under `out`; `fingerprint` is [`fingerprint`] of the run.
    pub fn create(out: &Path, fingerprint: String, keep: bool) -> Result<StateStore, BakeError> {
        let dir = out.join(STATE_DIR);
        std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        Ok(StateStore { dir, fingerprint, keep })
    }

    fn frame_checkpoint_path(&self, frame: u32) -> PathBuf {
        self.dir.join(format!("checkpoint_{frame:04}.bin.zst"))
    }

    /// Frame `frame`'s full solver checkpoint, when states are kept.
    pub fn write_frame_checkpoint(&self, frame: u32, backend: &dyn Backend) -> Result<(), BakeError> {
        if !self.keep {
            return Ok(());
        }
        let raw = CheckpointWriter::new(REBAKE_KIND, 64).u32(frame).bytes(&backend.checkpoint()).finish();
        let path = self.frame_checkpoint_path(frame);
        let packed = zstd::bulk::compress(&raw, ZSTD_LEVEL).map_err(io_err(&path))?;
        write_bytes_atomically(&path, &packed).map_err(io_err(&path))
    }

    /// What seeded the kept checkpoints.
    pub fn write_header(&self, header: &RebakeHeader) -> Result<(), BakeError> {
        let path = self.dir.join(HEADER);
        let bytes = serde_json::to_vec_pretty(header).map_err(|e| BakeError::Resume { path: path.clone(), message: e.to_string() })?;
        write_bytes_atomically(&path, &bytes).map_err(io_err(&path))
    }

    /// Drops kept checkpoints of an earlier bake (a fresh bake must not leave another scene's
    /// frames for a later `--from-frame`).
    pub fn forget_frames(&self) -> Result<(), BakeError> {
        let entries = std::fs::read_dir(&self.dir).map_err(io_err(&self.dir))?;
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name == HEADER || (name.starts_with("checkpoint_") && name.ends_with(".bin.zst")) {
                std::fs::remove_file(entry.path()).map_err(io_err(&entry.path()))?;
            }
        }
        Ok(())
    }

    /// Restores `backend` to frame `frame` of a kept bake, after checking that this scene seeds
    /// the same particle set at the same dx and fps (`current`); returns the frame.
    pub fn restore_frame(
        &self,
        frame: u32,
        first: u32,
        current: &RebakeHeader,
        backend: &mut dyn Backend,
    ) -> Result<u32, BakeError> {
        let refuse = |message: String| BakeError::Rebake { frame, message };
        if frame < first {
            return Err(refuse(format!("is before the first frame written ({first})")));
        }
        let header_path = self.dir.join(HEADER);
        let path = self.frame_checkpoint_path(frame);
        if !header_path.is_file() || !path.is_file() {
            return Err(refuse(format!(
                "no kept checkpoint {} in this output folder; bake with --keep-states first",
                path.display()
            )));
        }
        let text = std::fs::read(&header_path).map_err(io_err(&header_path))?;
        let kept: RebakeHeader = serde_json::from_slice(&text)
            .map_err(|e| BakeError::Resume { path: header_path.clone(), message: e.to_string() })?;
        if kept.particles != current.particles {
            return Err(refuse(format!(
                "the scene now seeds {} particles, the kept bake has {}: objects, shapes, sources, dx, \
                 particles_per_cell and fill must stay as they were (edit materials, colliders, pins, output instead)",
                current.particles, kept.particles
            )));
        }
        if kept.dx != current.dx || kept.fps != current.fps {
            return Err(refuse(format!(
                "dx {} and fps {} differ from the kept bake's dx {} and fps {}; they must stay the same",
                current.dx, current.fps, kept.dx, kept.fps
            )));
        }
        let packed = std::fs::read(&path).map_err(io_err(&path))?;
        let bad = |m: String| BakeError::Resume { path: path.clone(), message: m };
        // Bounded by what a checkpoint of this many particles can hold (≤ 1 KiB each).
        let limit = (current.particles as usize).saturating_mul(1024).saturating_add(1 << 20);
        let raw = zstd::bulk::decompress(&packed, limit).map_err(|e| bad(e.to_string()))?;
        let sim = |e: SimError| bad(e.to_string());
        let mut r = CheckpointReader::new(&raw, REBAKE_KIND).map_err(sim)?;
        let stored = r.u32().map_err(sim)?;
        let solver = r.bytes("solver").map_err(sim)?;
        r.finish().map_err(sim)?;
        if stored != frame {
            return Err(bad(format!("holds frame {stored}, not {frame}")));
        }
        backend.restore(&solver)?;
        Ok(frame)
    }

    fn state_path(&self, frame: u32) -> PathBuf {
        self.dir.join(format!("frame_{frame:04}.state"))
    }

    fn checkpoint_path(&self) -> PathBuf {
        self.dir.join("checkpoint.bin")
    }

    pub fn write_state(&self, frame: u32, s: &FrameState) -> Result<(), BakeError> {
        let path = self.state_path(frame);
        write_bytes_atomically(&path, &encode_state(s)?).map_err(io_err(&path))
    }

    pub fn read_state(&self, frame: u32, particles: usize) -> Result<FrameState, BakeError> {
        let path = self.state_path(frame);
        let bytes = std::fs::read(&path).map_err(io_err(&path))?;
        decode_state(&bytes, particles).map_err(|e| BakeError::Resume { path, message: e.to_string() })
    }

    /// The checkpoint after `backend`'s latest frame.
    pub fn write_checkpoint(&self, backend: &dyn Backend) -> Result<(), BakeError> {
        let bytes = CheckpointWriter::new(BAKE_KIND, 64)
            .u32(backend.frame())
            .bytes(self.fingerprint.as_bytes())
            .bytes(&backend.checkpoint())
            .finish();
        let path = self.checkpoint_path();
        write_bytes_atomically(&path, &bytes).map_err(io_err(&path))
    }

    /// Restores `backend` from the checkpoint, if there is one; returns the frame it restored.
    pub fn resume(&self, backend: &mut dyn Backend) -> Result<Option<u32>, BakeError> {
        let path = self.checkpoint_path();
        if !path.is_file() {
            return Ok(None);
        }
        let bytes = std::fs::read(&path).map_err(io_err(&path))?;
        let bad = |m: String| BakeError::Resume { path: path.clone(), message: m };
        let sim = |e: SimError| bad(e.to_string());
        let mut r = CheckpointReader::new(&bytes, BAKE_KIND).map_err(sim)?;
        let frame = r.u32().map_err(sim)?;
        let stored = r.bytes("fingerprint").map_err(sim)?;
        if stored != self.fingerprint.as_bytes() {
            return Err(bad(
                "the scene, the frame range or splatbake changed since this bake started; bake again without --resume"
                    .into(),
            ));
        }
        let solver = r.bytes("solver").map_err(sim)?;
        r.finish().map_err(sim)?;
        backend.restore(&solver)?;
        if frame != backend.frame() {
            return Err(bad(format!("checkpoint says frame {frame}, solver restored frame {}", backend.frame())));
        }
        Ok(Some(frame))
    }

    /// At the end of a bake: everything goes, unless states are kept (then the per-frame states
    /// and checkpoints stay for `--from-frame`, the resume checkpoint goes).
    pub fn finish(self) -> Result<(), BakeError> {
        if !self.keep {
            return std::fs::remove_dir_all(&self.dir).map_err(io_err(&self.dir));
        }
        let path = self.checkpoint_path();
        std::fs::remove_file(&path).map_err(io_err(&path))
    }
}

/// A fingerprint of what determines the bake, so `--resume` refuses a changed scene.
pub fn fingerprint(scene: &Scene, frames: (u32, u32)) -> String {
    let text = format!("{:?}{:?}{}", scene, frames, env!("CARGO_PKG_VERSION"));
    Sha256::digest(text.as_bytes()).iter().take(12).map(|b| format!("{b:02x}")).collect()
}

fn encode_state(s: &FrameState) -> Result<Vec<u8>, BakeError> {
    let diagnostics = serde_json::to_vec(&s.diagnostics)
        .map_err(|e| BakeError::Resume { path: STATE_DIR.into(), message: e.to_string() })?;
    Ok(CheckpointWriter::new(FRAME_KIND, s.positions.len() * 76)
        .pods(&s.positions)
        .pods(&s.velocities)
        .pods(&s.deformation)
        .pods(&s.rotation)
        .pods(&s.plastic)
        .pods(&s.total_deformation)
        .bytes(&diagnostics)
        .finish())
}

fn decode_state(bytes: &[u8], particles: usize) -> Result<FrameState, SimError> {
    let mut r = CheckpointReader::new(bytes, FRAME_KIND)?;
    let n = Some(particles);
    let positions = r.pods("positions", n)?;
    let velocities = r.pods("velocities", n)?;
    let deformation = r.pods("deformation", n)?;
    let rotation = r.pods("rotation", n)?;
    let plastic = r.pods("plastic", n)?;
    let total_deformation: Vec<[f32; 9]> = r.pods("total_deformation", None)?;
    if !total_deformation.is_empty() && total_deformation.len() != particles {
        return Err(SimError::Checkpoint(format!(
            "total_deformation: {} entries, expected 0 or {particles}",
            total_deformation.len()
        )));
    }
    let json = r.bytes("diagnostics")?;
    r.finish()?;
    let diagnostics = serde_json::from_slice(&json).map_err(|e| SimError::Checkpoint(e.to_string()))?;
    Ok(FrameState { positions, velocities, deformation, rotation, plastic, total_deformation, diagnostics })
}

/// The rest state as frame 0 (F = I, the initial plastic state).
pub fn rest_state(cloud: &Cloud, velocities: &[[f32; 3]], plastic: &[f32]) -> FrameState {
    let n = cloud.len();
    FrameState {
        positions: cloud.positions.clone(),
        velocities: velocities.to_vec(),
        deformation: vec![[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]; n],
        rotation: vec![[1.0, 0.0, 0.0, 0.0]; n],
        plastic: plastic.to_vec(),
        total_deformation: Vec::new(),
        diagnostics: FrameDiagnostics { min_j: 1.0, max_j: 1.0, ..Default::default() },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_states_round_trip_and_refuse_other_counts() {
        let s = FrameState {
            positions: vec![[1.0, 2.0, 3.0]; 2],
            velocities: vec![[0.5; 3]; 2],
            deformation: vec![[1.0; 9]; 2],
            rotation: vec![[1.0, 0.0, 0.0, 0.0]; 2],
            plastic: vec![-0.04, 0.25],
            total_deformation: vec![[1.5; 9]; 2],
            diagnostics: FrameDiagnostics { frame: 3, substeps: 7, ..Default::default() },
        };
        let b = encode_state(&s).unwrap();
        let back = decode_state(&b, 2).unwrap();
        assert_eq!(back.positions, s.positions);
        assert_eq!(back.deformation, s.deformation);
        assert_eq!(back.plastic, s.plastic);
        assert_eq!(back.total_deformation, s.total_deformation);
        assert_eq!((back.diagnostics.frame, back.diagnostics.substeps), (3, 7));
        assert!(decode_state(&b, 3).unwrap_err().to_string().contains("expected 3"));
        assert!(decode_state(&b[..b.len() - 1], 2).is_err());
    }
}
