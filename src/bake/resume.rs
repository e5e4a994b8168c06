//! What `--resume` needs: each frame's state in `.splatbake/`, and the bake checkpoint (the
//! solver's checkpoint with the frame and the scene's fingerprint), both in the one versioned
//! codec of [`crate::sim::checkpoint`].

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

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> BakeError + '_ {
    move |source| BakeError::Io { path: path.to_path_buf(), source }
}

/// The per-frame states and the checkpoint of one bake's output folder.
pub struct StateStore {
    pub dir: PathBuf,
    fingerprint: String,
}

impl StateStore {
    /// Creates `.splatbake/` under `out`; `fingerprint` is [`fingerprint`] of the run.
    pub fn create(out: &Path, fingerprint: String) -> Result<StateStore, BakeError> {
        let dir = out.join(STATE_DIR);
        std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        Ok(StateStore { dir, fingerprint })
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

    pub fn remove(self) -> Result<(), BakeError> {
        std::fs::remove_dir_all(&self.dir).map_err(io_err(&self.dir))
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
