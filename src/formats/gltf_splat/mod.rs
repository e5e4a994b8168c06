//! glTF 2.0 with `KHR_gaussian_splatting` (the ratified text, 2026): `.glb` and `.gltf`, read
//! and write, plain or SPZ-compressed (`KHR_gaussian_splatting_compression_spz_2`, and the
//! older `_compression_spz` read; see [`spz_ext`]).
//!
//! A splat primitive is a POINTS primitive with `POSITION`, `KHR_gaussian_splatting:ROTATION`
//! (unit quaternion, glTF's x y z w), `:SCALE` (linear), `:OPACITY` (linear), `:SH_DEGREE_0_COEF_0`
//! and `:SH_DEGREE_l_COEF_n` for each band present (3DGS coefficients, m from −l to l), plus
//! `COLOR_0` as the point-cloud fallback (linear RGBA, per the extension). The extension object
//! carries `kernel` ("ellipse") and `colorSpace`. Files are in the glTF frame, which splatbake
//! (like splat-transform) reaches from the PLY frame by a 180° turn about z ([`super::axes`]).
//!
//! JSON goes through serde over the glTF schema ([`schema`]): the `gltf` crate rejects the
//! extension's attribute names. Reading takes every splat primitive of the default scene,
//! placed by its node's world transform (translation, rotation and uniform scale; other
//! transforms are refused), and refuses what would change the result unseen: unknown required
//! extensions, sparse or compressed accessors, another kernel or projection, partial SH degrees.

mod accessor;
mod container;
mod read;
pub mod schema;
mod spz_ext;
mod write;

use std::path::Path;

pub use container::is_glb;
pub use spz_ext::{SPZ_1, SPZ_2};
pub use write::{write_glb, write_glb_with, write_gltf, write_gltf_with, GltfWriteOptions};

use super::FormatError;
use crate::gaussians::{sh, Cloud};

/// The extension's colour spaces of the reconstructed splat colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColorSpace {
    /// 3DGS's convention: SH colours are display-referred sRGB (what every viewer shows).
    #[default]
    SrgbRec709Display,
    LinRec709Display,
}

impl ColorSpace {
    pub fn name(self) -> &'static str {
        match self {
            ColorSpace::SrgbRec709Display => "srgb_rec709_display",
            ColorSpace::LinRec709Display => "lin_rec709_display",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "srgb_rec709_display" => Some(ColorSpace::SrgbRec709Display),
            "lin_rec709_display" => Some(ColorSpace::LinRec709Display),
            _ => None,
        }
    }
}

/// Reads a `.glb` or `.gltf` splat file from memory (`path` names it in errors and locates
/// external buffers). Returns the cloud in the PLY frame and warnings for what was converted
/// or left out.
pub fn read_gltf_splat_bytes(path: &Path, bytes: &[u8]) -> Result<(Cloud, Vec<String>), FormatError> {
    let (json, bin) = if is_glb(bytes) { container::split_glb(path, bytes)? } else { (bytes, None) };
    let root = container::parse_json(path, json)?;
    let buffers = container::load_buffers(path, &root, bin)?;
    read::read_root(path, &root, &buffers)
}

/// True when `bytes` (a `.glb`, or `.gltf` JSON) declare `KHR_gaussian_splatting` in
/// `extensionsUsed`: such a file is a splat cloud, not a mesh.
pub fn declares_splats(path: &Path, bytes: &[u8]) -> bool {
    let json = if is_glb(bytes) {
        match container::split_glb(path, bytes) {
            Ok((json, _)) => json,
            Err(_) => return false,
        }
    } else {
        bytes
    };
    #[derive(serde::Deserialize)]
    #[serde(rename_all = "camelCase")]
    struct Used {
        #[serde(default)]
        extensions_used: Vec<String>,
    }
    serde_json::from_slice::<Used>(json).is_ok_and(|u| u.extensions_used.iter().any(|e| e == schema::EXTENSION))
}

/// True when the glTF file at `path` declares splats. Reads only the GLB header and JSON
/// chunk (a `.gltf` whole), each length checked against the file first.
pub fn file_declares_splats(path: &Path) -> bool {
    use std::io::Read;
    let Ok(mut f) = std::fs::File::open(path) else { return false };
    let file_len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let mut head = [0u8; 20];
    if f.read_exact(&mut head).is_err() {
        return false;
    }
    let (json_len, mut json) = if is_glb(&head) {
        (u32::from_le_bytes([head[12], head[13], head[14], head[15]]) as u64, Vec::new())
    } else {
        (file_len.saturating_sub(20), head.to_vec())
    };
    if json_len > file_len {
        return false;
    }
    if f.take(json_len).read_to_end(&mut json).is_err() {
        return false;
    }
    declares_splats(path, &json)
}

/// A node's world transform in the glTF frame, decomposed as translation, rotation and one
/// positive scale (what a Gaussian can take exactly).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Transform {
    identity: bool,
    /// Row-major rotation.
    r: [[f64; 3]; 3],
    scale: f64,
    t: [f64; 3],
}

impl Transform {
    fn from_matrix(path: &Path, node: usize, m: &[[f64; 4]; 4]) -> Result<Self, FormatError> {
        let field = format!("nodes[{node}] world transform");
        let identity = (0..4).all(|i| (0..4).all(|j| (m[i][j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12));
        let len = |j: usize| (m[0][j] * m[0][j] + m[1][j] * m[1][j] + m[2][j] * m[2][j]).sqrt();
        let s = [len(0), len(1), len(2)];
        if !(s.iter().all(|v| v.is_finite() && *v > 0.0)) || m[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(FormatError::invalid(path, field, "is not an affine transform with positive scale"));
        }
        if (s[0] - s[1]).abs() > 1e-5 * s[0] || (s[0] - s[2]).abs() > 1e-5 * s[0] {
            return Err(FormatError::invalid(
                path,
                field,
                format!(
                    "scales the axes unequally ({:.6}, {:.6}, {:.6}); Gaussians take only a uniform node scale",
                    s[0], s[1], s[2]
                ),
            ));
        }
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = m[i][j] / s[j];
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        let ortho = (0..3).all(|a| {
            (0..3).all(|b| {
                let dot: f64 = (0..3).map(|k| r[k][a] * r[k][b]).sum();
                (dot - if a == b { 1.0 } else { 0.0 }).abs() < 1e-4
            })
        });
        if !ortho || (det - 1.0).abs() > 1e-4 {
            return Err(FormatError::invalid(
                path,
                field,
                format!("is sheared or mirrored (det {det:.4}); splat rendering under it is undefined"),
            ));
        }
        Ok(Self { identity, r, scale: s[0], t: [m[0][3], m[1][3], m[2][3]] })
    }

    /// Applies the transform to a cloud in the glTF frame: centres, orientations, scales and
    /// the SH bands (rotated with the Gaussian, so it looks the same from the turned view).
    fn apply(&self, c: &mut Cloud) {
        if self.identity {
            return;
        }
        let (r, s, t) = (&self.r, self.scale, self.t);
        for p in c.positions.iter_mut() {
            let v = [p[0] as f64, p[1] as f64, p[2] as f64];
            *p = [0, 1, 2].map(|i| (s * (r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2]) + t[i]) as f32);
        }
        for v in c.scales.iter_mut() {
            *v = v.map(|x| (x as f64 * s) as f32);
        }
        let qr = quat_of(r);
        for q in c.rotations.iter_mut() {
            *q = crate::formats::normalize_quat(quat_mul(qr, *q));
        }
        let rf = r.map(|row| row.map(|x| x as f32));
        sh::rotate_rest_all(c.sh_degree, &mut c.sh_rest, &rf);
    }
}

/// Hamilton product of `[w, x, y, z]` quaternions.
fn quat_mul(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Unit quaternion `[w, x, y, z]` of a row-major rotation matrix (Shepperd's method).
fn quat_of(r: &[[f64; 3]; 3]) -> [f32; 4] {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
        [(r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s]
    } else if r[1][1] > r[2][2] {
        let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
        [(r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s]
    } else {
        let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
        [(r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s]
    };
    q.map(|v| v as f32)
}

#[cfg(test)]
mod tests;
