//! USD, USDA, USDC and USDZ meshes through usd-core: `usd_bridge.py` (embedded in the binary)
//! runs in a Python with `pxr`, writes the stage's meshes as a world-space, Y-up, metre GLB into
//! a temporary folder, and the glTF importer reads that. The interpreter is `$SPLATBAKE_PYTHON`,
//! else `python3`.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::{load_gltf, Mesh};
use crate::prepare::AssetError;

const BRIDGE_PY: &str = include_str!("usd_bridge.py");

fn python() -> PathBuf {
    match std::env::var_os("SPLATBAKE_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => PathBuf::from("python3"),
    }
}

fn usd_error(path: &Path, message: impl Into<String>) -> AssetError {
    AssetError::Mesh { path: path.to_path_buf(), format: "USD", message: message.into() }
}

pub fn load_usd(path: &Path) -> Result<Mesh, AssetError> {
    if !path.is_file() {
        return Err(AssetError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        });
    }
    let dir = tempfile::tempdir().map_err(|source| AssetError::Io { path: std::env::temp_dir(), source })?;
    let script = dir.path().join("usd_bridge.py");
    std::fs::write(&script, BRIDGE_PY).map_err(|source| AssetError::Io { path: script.clone(), source })?;
    let glb = dir.path().join("mesh.glb");
    let python = python();
    let out = Command::new(&python).arg(&script).arg(path).arg(&glb).output().map_err(|e| {
        usd_error(
            path,
            format!("cannot run `{}` ({e}); set SPLATBAKE_PYTHON to a Python with usd-core", python.display()),
        )
    })?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message").trim().to_string();
        let message = if stderr.contains("No module named 'pxr'") {
            format!("`{}` has no usd-core; fix: `{} -m pip install usd-core`", python.display(), python.display())
        } else {
            last
        };
        return Err(usd_error(path, message));
    }
    // Errors in the intermediate GLB are the bridge's reading of this file.
    load_gltf(&glb).map_err(|e| usd_error(path, e.to_string().replace(&glb.display().to_string(), "bridge output")))
}
