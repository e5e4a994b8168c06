//! Every file splatbake reads lives here; [`open`] is the one front door for an input: it
//! sniffs the file ([`sniff`]: magic bytes first, the extension second) and returns splats, a
//! mesh or a point cloud ([`Content`]) with what the reading noticed. `prepare`, `convert` and
//! scene sources all come through it. Meshes (glTF/GLB, OBJ, STL, PLY with faces, USD) are read
//! by [`mesh`], plain point-cloud PLYs by [`points`], and the files that steer a run (exemplar
//! images, inpainter outputs, segmentation rules, batch manifests) by [`side_files`].
//!
//! Splat file formats: INRIA 3DGS PLY (binary LE/BE, ASCII), PlayCanvas compressed PLY (read),
//! Niantic SPZ v2/v3 (gzip) and v4 (`NGSP` + zstd streams), antimatter15 `.splat`, glTF
//! `KHR_gaussian_splatting` (`.glb`/`.gltf`, [`gltf_splat`]), PlayCanvas SOG (`.sog` or
//! `meta.json` + WebP, [`sog`]), GaussianSplats3D `.ksplat` (read, [`ksplat`]).
//!
//! Every reader returns a [`Cloud`] in *linear* units (activations happen here, at the
//! boundary) and in the PLY axis convention (RDF: x right, y down, z forward — the frame the
//! capture tools train in). Formats in another frame (SPZ is RUB) are converted on read and
//! converted back on write; see [`axes`].
//!
//! Lossless PLY round trips: log-scales, logit-opacities and unnormalised quaternions cannot be
//! recovered bit-exactly from linear values, so the PLY reader keeps the file's values in
//! [`Cloud::extras`] under names starting with [`RAW_PREFIX`]. A writer uses a kept value only
//! while the linear value still equals its activation bit-for-bit, so any stage that changes a
//! Gaussian automatically gets a freshly computed file value. Other writers must skip extras
//! whose name starts with [`RAW_PREFIX`] ([`is_boundary_cache`]).

pub mod axes;
pub mod compressed_ply;
pub mod gltf_splat;
pub mod ksplat;
pub mod mesh;
mod open;
pub mod ply;
pub mod points;
pub mod side_files;
pub mod sog;
pub mod splat;
pub mod splat4d;
pub mod spz;
pub mod stats;

pub use mesh::MeshFormat;
pub use open::{open, sniff, Content, InputKind, Opened};

use std::io;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::gaussians::{Cloud, CloudError};

/// Prefix of the extras that carry a file's raw (pre-activation) values; see the module docs.
pub const RAW_PREFIX: &str = "raw:";

/// True for the extras that carry raw file values rather than user attributes.
pub fn is_boundary_cache(name: &str) -> bool {
    name.starts_with(RAW_PREFIX)
}

/// Removes the raw-value extras (saves 32 bytes per Gaussian when nothing will be written as PLY).
pub fn drop_boundary_cache(cloud: &mut Cloud) {
    cloud.extras.retain(|e| !is_boundary_cache(&e.name));
}

#[derive(Debug, Error)]
pub enum FormatError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    /// A malformed or unsupported file; `field` names the header line, property or section.
    #[error("{}: {field}: {problem}", path.display())]
    Invalid { path: PathBuf, field: String, problem: String },
    #[error("{}: unknown splat format (extension `{extension}`; expected .ply, .spz, .splat, .glb, .gltf, .sog, meta.json, .ksplat)", path.display())]
    UnknownFormat { path: PathBuf, extension: String },
    #[error("{}: cannot write this format: {problem}", path.display())]
    WriteUnsupported { path: PathBuf, problem: String },
    #[error("{}: inconsistent cloud: {source}", path.display())]
    Cloud { path: PathBuf, source: CloudError },
    /// An input that is neither a splat file nor a mesh or point cloud splatbake reads.
    #[error("{}: unknown splat format (extension `{extension}`; expected .ply, .spz, .splat, .glb, .gltf, .sog, meta.json, .ksplat, or a mesh: .obj, .stl, .usd, .usda, .usdc, .usdz)", path.display())]
    UnknownInput { path: PathBuf, extension: String },
    #[error("{}: not a readable glTF/GLB: {message}", path.display())]
    Gltf { path: PathBuf, message: String },
    #[error("{}: invalid glTF at `{field}`: {message}", path.display())]
    GltfField { path: PathBuf, field: String, message: String },
    #[error("{}: requires glTF extension `{extension}`, which splatbake cannot read{hint}", path.display())]
    UnsupportedExtension { path: PathBuf, extension: String, hint: String },
    #[error("{}: not a readable {format} mesh: {message}", path.display())]
    Mesh { path: PathBuf, format: &'static str, message: String },
    #[error("{}: invalid mesh at `{field}`: {message}", path.display())]
    MeshField { path: PathBuf, field: String, message: String },
    #[error("{}: {format} files are not read by splatbake; {hint}", path.display())]
    UnsupportedFormat { path: PathBuf, format: &'static str, hint: &'static str },
    /// An image inside a mesh file (`image` is its index there, `what` its name).
    #[error("{}: image {image} ({what}): {message}", path.display())]
    Image { path: PathBuf, image: usize, what: String, message: String },
    /// An image file of its own (an exemplar texture, an inpainter's output).
    #[error("{}: {source}", path.display())]
    Picture { path: PathBuf, source: image::ImageError },
    #[error("{}: has no triangles (meshes with only points or lines cannot be filled or sampled)", path.display())]
    NoTriangles { path: PathBuf },
}

impl FormatError {
    pub(crate) fn invalid(path: &Path, field: impl Into<String>, problem: impl Into<String>) -> Self {
        FormatError::Invalid { path: path.to_path_buf(), field: field.into(), problem: problem.into() }
    }

    pub(crate) fn io(path: &Path, source: io::Error) -> Self {
        FormatError::Io { path: path.to_path_buf(), source }
    }

    /// Re-labels an error raised against a stream placeholder with the real file.
    pub(crate) fn at_path(self, path: &Path) -> Self {
        match self {
            FormatError::Io { source, .. } => FormatError::Io { path: path.to_path_buf(), source },
            FormatError::Invalid { field, problem, .. } => {
                FormatError::Invalid { path: path.to_path_buf(), field, problem }
            }
            FormatError::UnknownFormat { extension, .. } => {
                FormatError::UnknownFormat { path: path.to_path_buf(), extension }
            }
            FormatError::WriteUnsupported { problem, .. } => {
                FormatError::WriteUnsupported { path: path.to_path_buf(), problem }
            }
            FormatError::Cloud { source, .. } => FormatError::Cloud { path: path.to_path_buf(), source },
            // The mesh, image and front-door errors are raised against the real file.
            other => other,
        }
    }
}

/// The formats splatbake reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// INRIA 3DGS PLY (also the reader for PlayCanvas compressed PLY, recognised by its header).
    Ply,
    Spz,
    Splat,
    /// Binary glTF with `KHR_gaussian_splatting`.
    Glb,
    /// JSON glTF with `KHR_gaussian_splatting` (written with the buffer embedded).
    Gltf,
    /// PlayCanvas SOG, zipped.
    Sog,
    /// PlayCanvas SOG unzipped: a `.json` meta with its WebP textures beside it.
    SogMeta,
    /// GaussianSplats3D `.ksplat` (read only).
    Ksplat,
    /// A whole bake in one file ([`splat4d`]); read as its first frame, written by the bake.
    Splat4d,
}

impl Format {
    /// The format named by a path's extension (case-insensitive).
    pub fn from_extension(path: &Path) -> Result<Format, FormatError> {
        let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
        match ext.as_str() {
            "ply" => Ok(Format::Ply),
            "spz" => Ok(Format::Spz),
            "splat" => Ok(Format::Splat),
            "glb" => Ok(Format::Glb),
            "gltf" => Ok(Format::Gltf),
            "sog" => Ok(Format::Sog),
            "json" => Ok(Format::SogMeta),
            "ksplat" => Ok(Format::Ksplat),
            "splat4d" => Ok(Format::Splat4d),
            _ => Err(FormatError::UnknownFormat { path: path.to_path_buf(), extension: ext }),
        }
    }

    /// The format of file contents, from magic bytes first and the extension second
    /// (`.splat` has no magic).
    pub fn detect(path: &Path, bytes: &[u8]) -> Result<Format, FormatError> {
        if bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n") {
            return Ok(Format::Ply);
        }
        if bytes.starts_with(&[0x1f, 0x8b]) || bytes.starts_with(b"NGSP") {
            return Ok(Format::Spz);
        }
        if gltf_splat::is_glb(bytes) {
            return Ok(Format::Glb);
        }
        if sog::is_zip(bytes) {
            return Ok(Format::Sog);
        }
        if splat4d::is_splat4d(bytes) {
            return Ok(Format::Splat4d);
        }
        if sog::is_sog_meta(bytes) {
            return Ok(Format::SogMeta);
        }
        Format::from_extension(path)
    }
}

/// Reads a splat file (format by magic bytes, then extension) and repairs what can be
/// repaired, with a warning (through `log`) that says how many Gaussians were affected (and the
/// reader's own warnings: what a format conversion left out or changed).
pub fn read_cloud(path: &Path) -> Result<Cloud, FormatError> {
    let (mut cloud, warnings) = read_cloud_with_warnings(path)?;
    let report = repair(&mut cloud);
    for w in warnings.iter().map(String::as_str).chain(report.message().as_deref()) {
        log::warn!("{}: {w}", path.display());
    }
    Ok(cloud)
}

/// Reads a splat file exactly as stored (NaN values and zero quaternions kept), for `inspect`.
pub fn read_cloud_unrepaired(path: &Path) -> Result<Cloud, FormatError> {
    let (cloud, warnings) = read_cloud_with_warnings(path)?;
    for w in &warnings {
        log::warn!("{}: {w}", path.display());
    }
    Ok(cloud)
}

/// Reads a splat file as stored, with the reader's warnings (lossy conversions, parts left out).
pub fn read_cloud_with_warnings(path: &Path) -> Result<(Cloud, Vec<String>), FormatError> {
    let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, e))?;
    let (cloud, warnings) = match Format::detect(path, &bytes)? {
        Format::Ply => (ply::read_ply_bytes(path, &bytes)?, Vec::new()),
        Format::Spz => (spz::read_spz_bytes(path, &bytes)?, Vec::new()),
        Format::Splat => (splat::read_splat_bytes(path, &bytes)?, Vec::new()),
        Format::Glb | Format::Gltf => gltf_splat::read_gltf_splat_bytes(path, &bytes)?,
        Format::Sog | Format::SogMeta => (sog::read_sog_bytes(path, &bytes)?, Vec::new()),
        Format::Ksplat => (ksplat::read_ksplat_bytes(path, &bytes)?, Vec::new()),
        Format::Splat4d => {
            let file = splat4d::Splat4d::from_bytes(path, bytes)?;
            let note = format!(
                "read frame {} of {} (splatbake convert --frame picks another)",
                file.header.first_frame,
                file.frames()
            );
            (file.frame(0)?, vec![note])
        }
    };
    cloud.validate().map_err(|source| FormatError::Cloud { path: path.to_path_buf(), source })?;
    Ok((cloud, warnings))
}

/// Per-format writer settings for [`write_cloud_with`].
#[derive(Debug, Clone, Default)]
pub struct WriteOptions {
    pub ply: ply::PlyWriteOptions,
    pub spz: spz::SpzWriteOptions,
    pub sog: sog::SogWriteOptions,
    pub gltf: gltf_splat::GltfWriteOptions,
}

/// Writes a cloud in the format named by the extension, atomically (temporary + rename), so a
/// failure never leaves a partial file.
pub fn write_cloud(path: &Path, cloud: &Cloud) -> Result<(), FormatError> {
    write_cloud_with(path, cloud, &WriteOptions::default())
}

/// [`write_cloud`] with explicit per-format settings.
pub fn write_cloud_with(path: &Path, cloud: &Cloud, opts: &WriteOptions) -> Result<(), FormatError> {
    let format = Format::from_extension(path)?;
    cloud.validate().map_err(|source| FormatError::Cloud { path: path.to_path_buf(), source })?;
    if format == Format::Ksplat || format == Format::Splat4d {
        let problem = match format {
            Format::Ksplat => ".ksplat is read only (write .ply, .spz, .sog or .glb)",
            _ => {
                ".splat4d holds a whole bake: add \"splat4d\" to [output] formats (write .ply, .spz, .sog or .glb here)"
            }
        };
        return Err(FormatError::WriteUnsupported { path: path.to_path_buf(), problem: problem.into() });
    }
    if format == Format::SogMeta {
        // Several files: each written atomically, the meta last.
        return sog::write_sog_dir(path, cloud, &opts.sog).map_err(|e| match e {
            FormatError::WriteUnsupported { .. } => e.at_path(path),
            other => other,
        });
    }
    let result = crate::util::atomic::write_atomically(path, |w| -> Result<(), FormatError> {
        match format {
            Format::Ply => ply::write_ply(w, cloud, &opts.ply),
            Format::Spz => spz::write_spz(w, cloud, &opts.spz),
            Format::Splat => splat::write_splat(w, cloud),
            Format::Glb => gltf_splat::write_glb_with(w, cloud, opts.gltf),
            Format::Gltf => gltf_splat::write_gltf_with(w, cloud, opts.gltf),
            Format::Sog => sog::write_sog(w, cloud, &opts.sog),
            Format::SogMeta | Format::Ksplat | Format::Splat4d => Ok(()),
        }
    });
    result.map_err(|e| e.at_path(path))
}

impl From<io::Error> for FormatError {
    /// Only for stream writes, relabelled with the real path by [`write_cloud`].
    fn from(source: io::Error) -> Self {
        FormatError::Io { path: PathBuf::from("<stream>"), source }
    }
}

/// What [`repair`] changed.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct RepairReport {
    /// Gaussians dropped because a position, scale, opacity, rotation or colour was NaN/Inf.
    pub dropped_non_finite: usize,
    /// Zero-length quaternions replaced by the identity.
    pub fixed_zero_rotations: usize,
}

impl RepairReport {
    pub fn message(&self) -> Option<String> {
        let mut parts = Vec::new();
        if self.dropped_non_finite > 0 {
            parts.push(format!("dropped {} Gaussians with NaN/Inf values", self.dropped_non_finite));
        }
        if self.fixed_zero_rotations > 0 {
            parts.push(format!("replaced {} zero quaternions by the identity", self.fixed_zero_rotations));
        }
        (!parts.is_empty()).then(|| parts.join("; "))
    }
}

/// True when every value the renderer and the solver consume is finite.
fn gaussian_is_finite(cloud: &Cloud, i: usize) -> bool {
    let finite3 = |v: &[f32; 3]| v.iter().all(|x| x.is_finite());
    finite3(&cloud.positions[i])
        && finite3(&cloud.scales[i])
        && cloud.rotations[i].iter().all(|x| x.is_finite())
        && cloud.opacities[i].is_finite()
        && finite3(&cloud.sh_dc[i])
        && cloud.sh_rest_of(i).iter().all(|x| x.is_finite())
}

/// Drops Gaussians with non-finite values and replaces zero quaternions by the identity.
pub fn repair(cloud: &mut Cloud) -> RepairReport {
    let mut report = RepairReport::default();
    for q in cloud.rotations.iter_mut() {
        if q.iter().all(|&c| c == 0.0) {
            *q = [1.0, 0.0, 0.0, 0.0];
            report.fixed_zero_rotations += 1;
        }
    }
    let keep: Vec<bool> = (0..cloud.len()).map(|i| gaussian_is_finite(cloud, i)).collect();
    report.dropped_non_finite = keep.iter().filter(|k| !**k).count();
    if report.dropped_non_finite > 0 {
        retain(cloud, &keep);
    }
    report
}

/// Keeps the Gaussians whose `keep` entry is true, extras included.
pub fn retain(cloud: &mut Cloud, keep: &[bool]) {
    fn filter<T: Copy>(v: &mut Vec<T>, keep: &[bool]) {
        let mut k = keep.iter();
        v.retain(|_| k.next().copied().unwrap_or(false));
    }
    let per = cloud.sh_rest_per_channel() * 3;
    filter(&mut cloud.positions, keep);
    filter(&mut cloud.scales, keep);
    filter(&mut cloud.rotations, keep);
    filter(&mut cloud.opacities, keep);
    filter(&mut cloud.sh_dc, keep);
    filter(&mut cloud.material_ids, keep);
    filter(&mut cloud.interior, keep);
    if let Some(n) = cloud.normals.as_mut() {
        filter(n, keep);
    }
    for e in cloud.extras.iter_mut() {
        filter(&mut e.values, keep);
    }
    if per > 0 {
        let mut rest = Vec::with_capacity(cloud.positions.len() * per);
        for (i, chunk) in cloud.sh_rest.chunks_exact(per).enumerate() {
            if keep.get(i).copied().unwrap_or(false) {
                rest.extend_from_slice(chunk);
            }
        }
        cloud.sh_rest = rest;
    }
}

// ---- activations at the boundary (one definition, so raw-value checks are exact) ----

/// Linear scale from a stored log-scale.
#[inline]
pub fn activate_scale(log_scale: f32) -> f32 {
    log_scale.exp()
}

/// Stored log-scale from a linear scale (zero maps to the log of the smallest normal float).
#[inline]
pub fn deactivate_scale(scale: f32) -> f32 {
    scale.max(f32::MIN_POSITIVE).ln()
}

/// Linear opacity from a stored logit.
#[inline]
pub fn activate_opacity(logit: f32) -> f32 {
    1.0 / (1.0 + (-logit).exp())
}

/// Stored logit from a linear opacity, clamped off 0 and 1 so it stays finite.
#[inline]
pub fn deactivate_opacity(opacity: f32) -> f32 {
    let o = opacity.clamp(1e-7, 1.0 - 1e-7);
    (o / (1.0 - o)).ln()
}

/// Unit quaternion from a stored one; a zero quaternion stays zero ([`repair`] fixes it).
#[inline]
pub fn normalize_quat(q: [f32; 4]) -> [f32; 4] {
    let n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if n2 > 0.0 && n2.is_finite() {
        let inv = 1.0 / n2.sqrt();
        [q[0] * inv, q[1] * inv, q[2] * inv, q[3] * inv]
    } else {
        q
    }
}

/// A named extra column of `cloud`, if present with the right length.
pub(crate) fn extra<'a>(cloud: &'a Cloud, name: &str) -> Option<&'a [f32]> {
    cloud.extras.iter().find(|e| e.name == name && e.values.len() == cloud.len()).map(|e| e.values.as_slice())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repair_drops_nan_and_fixes_zero_quaternions() {
        let mut c = Cloud::with_capacity(3, 0);
        for i in 0..3 {
            c.positions.push([i as f32, 0.0, 0.0]);
            c.scales.push([0.1; 3]);
            c.rotations.push(if i == 1 { [0.0; 4] } else { [1.0, 0.0, 0.0, 0.0] });
            c.opacities.push(if i == 2 { f32::NAN } else { 0.5 });
            c.sh_dc.push([0.0; 3]);
            c.material_ids.push(0);
            c.interior.push(false);
        }
        let r = repair(&mut c);
        assert_eq!(r, RepairReport { dropped_non_finite: 1, fixed_zero_rotations: 1 });
        assert_eq!(c.len(), 2);
        assert_eq!(c.rotations[1], [1.0, 0.0, 0.0, 0.0]);
        c.validate().unwrap();
        assert!(r.message().unwrap().contains("dropped 1"));
    }

    #[test]
    fn activations_invert_within_float_precision() {
        for &x in &[-9.0f32, -3.5, 0.0, 0.7, 4.0] {
            assert!((deactivate_scale(activate_scale(x)) - x).abs() < 1e-5);
            assert!((deactivate_opacity(activate_opacity(x)) - x).abs() < 1e-3 * (1.0 + x.abs()));
        }
        assert!(deactivate_opacity(0.0).is_finite() && deactivate_opacity(1.0).is_finite());
        assert!(deactivate_scale(0.0).is_finite());
    }
}
