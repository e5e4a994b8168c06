//! USD, USDA, USDC and USDZ through usd-core: `usd_bridge.py` (embedded in the binary) runs in a
//! Python with `pxr`. A stage with `UsdVol.ParticleField3DGaussianSplat` prims (Omniverse, Houdini,
//! splatbake's own bake) comes back as Gaussians: one PLY per prim in its own frame plus its
//! world matrix, applied here (positions, orientations, uniform scale, SH rotated) before the
//! Y-up → PLY-axes change. Any other stage's meshes come back as a world-space, Y-up, metre GLB
//! for the glTF importer. The interpreter is `$SPLATBAKE_PYTHON`, else `python3`.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::gltf::load_gltf;
use super::types::Mesh;
use crate::formats::FormatError;
use crate::gaussians::Cloud;

/// What a USD stage holds, as splatbake reads it.
pub enum UsdContent {
    Mesh(Mesh),
    Splats(Cloud),
}

const BRIDGE_PY: &str = include_str!("usd_bridge.py");

fn python() -> PathBuf {
    match std::env::var_os("SPLATBAKE_PYTHON") {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => PathBuf::from("python3"),
    }
}

fn usd_error(path: &Path, message: impl Into<String>) -> FormatError {
    FormatError::Mesh { path: path.to_path_buf(), format: "USD", message: message.into() }
}

/// The stage's meshes (a stage of Gaussian splats is an error here: it is not a mesh).
pub fn load_usd(path: &Path) -> Result<Mesh, FormatError> {
    match load_usd_content(path)? {
        UsdContent::Mesh(mesh) => Ok(mesh),
        UsdContent::Splats(_) => Err(usd_error(path, "the stage holds Gaussian splats (ParticleField), not meshes")),
    }
}

/// The stage's Gaussian splats when it has ParticleField prims, else its meshes.
pub fn load_usd_content(path: &Path) -> Result<UsdContent, FormatError> {
    if !path.is_file() {
        return Err(FormatError::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "no such file")));
    }
    let dir = tempfile::tempdir().map_err(|source| FormatError::io(&std::env::temp_dir(), source))?;
    let script = dir.path().join("usd_bridge.py");
    std::fs::write(&script, BRIDGE_PY).map_err(|source| FormatError::io(&script, source))?;
    let glb = dir.path().join("mesh.glb");
    let splats = dir.path().join("splats");
    std::fs::create_dir_all(&splats).map_err(|source| FormatError::io(&splats, source))?;
    let python = python();
    let out = Command::new(&python).arg(&script).arg(path).arg(&glb).arg(&splats).output().map_err(|e| {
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
    if splats.join("splats.json").is_file() {
        return read_splats(path, &splats).map(UsdContent::Splats);
    }
    // Errors in the intermediate GLB are the bridge's reading of this file.
    load_gltf(&glb)
        .map(UsdContent::Mesh)
        .map_err(|e| usd_error(path, e.to_string().replace(&glb.display().to_string(), "bridge output")))
}

#[derive(serde::Deserialize)]
struct FieldEntry {
    ply: String,
    prim: String,
    /// Local-to-world in Y-up metres, row-vector convention (`p' = p · M`).
    matrix: [[f64; 4]; 4],
}

/// The bridge's per-prim PLYs, each moved into the world by its matrix, then turned from Y-up
/// (x right, y up, z back: RUB) into the PLY axes every splat reader returns.
fn read_splats(path: &Path, dir: &Path) -> Result<Cloud, FormatError> {
    let manifest = dir.join("splats.json");
    let text = std::fs::read_to_string(&manifest).map_err(|source| FormatError::io(&manifest, source))?;
    let entries: Vec<FieldEntry> =
        serde_json::from_str(&text).map_err(|e| usd_error(path, format!("bridge manifest: {e}")))?;
    let mut out: Option<Cloud> = None;
    for e in entries {
        let ply = dir.join(&e.ply);
        let bytes = std::fs::read(&ply).map_err(|source| FormatError::io(&ply, source))?;
        let mut cloud = crate::formats::ply::read_ply_bytes(&ply, &bytes).map_err(|err| {
            usd_error(
                path,
                format!("{}: {}", e.prim, err.to_string().replace(&ply.display().to_string(), "bridge output")),
            )
        })?;
        place(&mut cloud, &e.matrix).map_err(|m| usd_error(path, format!("{}: {m}", e.prim)))?;
        crate::formats::axes::convert_rdf_rub(&mut cloud);
        match out.as_mut() {
            None => out = Some(cloud),
            Some(all) if all.sh_degree == cloud.sh_degree => (0..cloud.len()).for_each(|i| all.push_from(&cloud, i)),
            Some(_) => {
                return Err(usd_error(
                    path,
                    format!("{}: SH degree differs from the other ParticleField prims", e.prim),
                ))
            }
        }
    }
    out.ok_or_else(|| usd_error(path, "no ParticleField3DGaussianSplat prim"))
}

/// Applies a similarity transform (row-vector 4×4) to centres, orientations, scales and SH.
fn place(cloud: &mut Cloud, m: &[[f64; 4]; 4]) -> Result<(), String> {
    // Column-vector form: A = (upper 3×3 of M)ᵀ, t = M's last row.
    let a = Matrix3::from_fn(|r, c| m[c][r]);
    let t = Vector3::new(m[3][0], m[3][1], m[3][2]);
    let det = a.determinant();
    if !(det > 0.0 && det.is_finite()) {
        return Err(format!("its transform mirrors or collapses space (det {det:.3e})"));
    }
    let s = det.cbrt();
    let r = a / s;
    if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-4 {
        return Err("its transform scales non-uniformly, which a Gaussian's covariance cannot keep".into());
    }
    if a == Matrix3::identity() && t == Vector3::zeros() {
        return Ok(());
    }
    let rf = r.map(|v| v as f32);
    let q = UnitQuaternion::from_matrix(&rf);
    for i in 0..cloud.len() {
        let p = a * Vector3::from(cloud.positions[i].map(|v| v as f64)) + t;
        cloud.positions[i] = [p.x as f32, p.y as f32, p.z as f32];
        cloud.scales[i] = cloud.scales[i].map(|v| v * s as f32);
        let g = cloud.rotations[i];
        let world = q * UnitQuaternion::from_quaternion(Quaternion::new(g[0], g[1], g[2], g[3]));
        cloud.rotations[i] = [world.w, world.i, world.j, world.k];
    }
    crate::gaussians::geometry::rotate_sh_all(cloud, [q.w, q.i, q.j, q.k]);
    Ok(())
}
