//! USD through usd-core: splatbake stages raw arrays in a folder and runs the bridge script
//! (`bridge.py`, shipped inside the binary and written to a temporary file at run time) with a
//! Python that has `pxr`. Per object the layer has a `UsdVol.ParticleField3DGaussianSplat` and a
//! `UsdGeomPoints` beside it (Blender 5.0's USD importer has no ParticleField); see docs/caches.md.
//!
//! The interpreter is `--python`, else `$SPLATBAKE_PYTHON`, else `python3` on `PATH`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use thiserror::Error;

use super::ObjectSpan;
use crate::gaussians::Cloud;
use crate::util::atomic::write_bytes_atomically;

/// The bridge script, embedded so the binary needs no data files.
pub const BRIDGE_PY: &str = include_str!("bridge.py");
/// The usd-core release the bridge is tested with.
pub const USD_CORE_PIN: &str = "usd-core==26.11";

#[derive(Debug, Error)]
pub enum UsdError {
    #[error("USD output needs Python with usd-core's `pxr` (UsdVol.ParticleField3DGaussianSplat), but `{python}` {problem}; fix: `{python} -m pip install {pin}` or name another interpreter with --python / SPLATBAKE_PYTHON", pin = USD_CORE_PIN)]
    MissingPxr { python: String, problem: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("USD bridge (`{python}`) failed writing {output}:\n{stderr}")]
    Bridge { python: String, output: PathBuf, stderr: String },
}

/// The Python to use: the flag, else `SPLATBAKE_PYTHON`, else `python3`.
pub fn python_interpreter(flag: Option<&Path>) -> PathBuf {
    if let Some(p) = flag {
        return p.to_path_buf();
    }
    match std::env::var_os("SPLATBAKE_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => PathBuf::from("python3"),
    }
}

/// Checks that `python` runs and has a usd-core with ParticleField3DGaussianSplat.
pub fn check_python(python: &Path) -> Result<(), UsdError> {
    let out =
        Command::new(python).arg("-c").arg("from pxr import UsdVol; UsdVol.ParticleField3DGaussianSplat").output();
    let problem = match out {
        Err(e) => format!("cannot be run ({e})"),
        Ok(o) if o.status.success() => return Ok(()),
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            format!("cannot import it ({})", err.lines().last().unwrap_or("no message").trim())
        }
    };
    Err(UsdError::MissingPxr { python: python.display().to_string(), problem })
}

/// Frames staged for the bridge, written one by one as the bake goes, so memory stays one frame.
pub struct UsdStaging {
    dir: tempfile::TempDir,
    frames: Vec<u32>,
    /// Per-frame camera records (`render::Camera::export`), written as a UsdGeomCamera.
    cameras: Vec<serde_json::Value>,
}

fn write_raw<T: bytemuck::Pod>(dir: &Path, name: &str, values: &[T]) -> Result<(), UsdError> {
    let path = dir.join(name);
    write_bytes_atomically(&path, bytemuck::cast_slice(values)).map_err(|source| UsdError::Io { path, source })
}

impl UsdStaging {
    /// A staging folder inside `out_dir` (same filesystem as the output, removed when dropped).
    pub fn new(out_dir: &Path) -> Result<Self, UsdError> {
        let dir = tempfile::Builder::new()
            .prefix(".usd-staging.")
            .tempdir_in(out_dir)
            .map_err(|source| UsdError::Io { path: out_dir.to_path_buf(), source })?;
        Ok(Self { dir, frames: Vec::new(), cameras: Vec::new() })
    }

    pub fn add_frame(&mut self, frame: u32, deformed: &Cloud, velocities: &[[f32; 3]]) -> Result<(), UsdError> {
        let d = self.dir.path();
        if self.frames.is_empty() {
            write_raw(d, "opacities.f32", &deformed.opacities)?;
            write_raw(d, "sh_dc.f32", &deformed.sh_dc)?;
            write_raw(d, "material_ids.u32", &deformed.material_ids)?;
        }
        let base = format!("frame_{frame:06}");
        write_raw(d, &format!("{base}.pos.f32"), &deformed.positions)?;
        write_raw(d, &format!("{base}.rot.f32"), &deformed.rotations)?;
        write_raw(d, &format!("{base}.scale.f32"), &deformed.scales)?;
        write_raw(d, &format!("{base}.vel.f32"), velocities)?;
        if deformed.sh_degree > 0 {
            write_raw(d, &format!("{base}.sh_rest.f32"), &deformed.sh_rest)?;
        }
        self.frames.push(frame);
        Ok(())
    }

    /// Adds the scene camera of one frame (a `render::Camera::export` record).
    pub fn add_camera(&mut self, record: serde_json::Value) {
        self.cameras.push(record);
    }

    /// Runs the bridge: writes `output` (`.usdc`) atomically.
    pub fn finish(
        self,
        python: &Path,
        output: &Path,
        fps: f32,
        count: usize,
        sh_degree: u8,
        objects: &[ObjectSpan],
    ) -> Result<(), UsdError> {
        let d = self.dir.path();
        let manifest = serde_json::json!({
            "version": env!("CARGO_PKG_VERSION"),
            "output": std::path::absolute(output).unwrap_or_else(|_| output.to_path_buf()),
            "fps": fps,
            "count": count,
            "sh_degree": sh_degree,
            "frames": self.frames.iter().map(|f| serde_json::json!({"frame": f})).collect::<Vec<_>>(),
            "cameras": self.cameras,
            "objects": objects.iter().map(|o| serde_json::json!({"name": o.name, "start": o.range.start, "end": o.range.end})).collect::<Vec<_>>(),
        });
        let manifest_path = d.join("manifest.json");
        write_bytes_atomically(&manifest_path, manifest.to_string().as_bytes())
            .map_err(|source| UsdError::Io { path: manifest_path.clone(), source })?;
        let script = d.join("splatbake_usd_bridge.py");
        std::fs::File::create(&script)
            .and_then(|mut f| f.write_all(BRIDGE_PY.as_bytes()))
            .map_err(|source| UsdError::Io { path: script.clone(), source })?;
        let out = Command::new(python).arg(&script).arg(d).output().map_err(|e| UsdError::MissingPxr {
            python: python.display().to_string(),
            problem: format!("cannot be run ({e})"),
        })?;
        if !out.status.success() {
            return Err(UsdError::Bridge {
                python: python.display().to_string(),
                output: output.to_path_buf(),
                stderr: String::from_utf8_lossy(&out.stderr).trim_end().to_string(),
            });
        }
        Ok(())
    }
}
