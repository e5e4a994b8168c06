//! The PLY sequence: one INRIA-layout 3DGS PLY per frame (`ply/<name>_0000.ply`, ...), every
//! attribute plus `material_id`, as splat tools and Blender's PLY importer read it.
//!
//! The writer here is the INRIA layout only (log scales, logit opacity, channel-major `f_rest`);
//! it stays small on purpose. It matches `formats::ply`'s layout so the formats reader reads it back.

use std::io::Write;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::gaussians::Cloud;
use crate::util::atomic::write_atomically;

#[derive(Debug, Error)]
pub enum PlySeqError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn logit(p: f32) -> f32 {
    let p = p.clamp(1e-6, 1.0 - 1e-6);
    (p / (1.0 - p)).ln()
}

/// Writes `cloud` as a binary little-endian INRIA PLY with a `material_id` int property.
pub fn write_inria_ply<W: Write>(w: &mut W, cloud: &Cloud) -> std::io::Result<()> {
    let n_rest = cloud.sh_rest_per_channel();
    let mut header = String::from("ply\nformat binary_little_endian 1.0\ncomment splatbake frame\n");
    header.push_str(&format!("element vertex {}\n", cloud.len()));
    for p in ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"] {
        header.push_str(&format!("property float {p}\n"));
    }
    for k in 0..n_rest * 3 {
        header.push_str(&format!("property float f_rest_{k}\n"));
    }
    for p in ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"] {
        header.push_str(&format!("property float {p}\n"));
    }
    header.push_str("property int material_id\nend_header\n");
    w.write_all(header.as_bytes())?;
    let stride = (17 + n_rest * 3) * 4 + 4;
    let mut row = Vec::with_capacity(stride);
    for i in 0..cloud.len() {
        row.clear();
        let mut put = |v: f32| row.extend_from_slice(&v.to_le_bytes());
        cloud.positions[i].iter().for_each(|&v| put(v));
        let normal = cloud.normals.as_ref().map_or([0.0; 3], |n| n[i]);
        normal.iter().for_each(|&v| put(v));
        cloud.sh_dc[i].iter().for_each(|&v| put(v));
        let rest = cloud.sh_rest_of(i);
        for ch in 0..3 {
            for k in 0..n_rest {
                put(rest[k * 3 + ch]);
            }
        }
        put(logit(cloud.opacities[i]));
        cloud.scales[i].iter().for_each(|&s| put(s.max(1e-12).ln()));
        cloud.rotations[i].iter().for_each(|&v| put(v));
        row.extend_from_slice(&(cloud.material_ids[i] as i32).to_le_bytes());
        w.write_all(&row)?;
    }
    Ok(())
}

/// Path of frame `frame` in the sequence folder.
pub fn frame_path(dir: &Path, frame: u32) -> PathBuf {
    dir.join(format!("frame_{frame:04}.ply"))
}

/// Writes one frame of the sequence atomically; returns its path.
pub fn write_frame(dir: &Path, frame: u32, cloud: &Cloud) -> Result<PathBuf, PlySeqError> {
    let path = frame_path(dir, frame);
    std::fs::create_dir_all(dir).map_err(|source| PlySeqError::Io { path: dir.to_path_buf(), source })?;
    write_atomically(&path, |w| write_inria_ply(w, cloud))
        .map_err(|source| PlySeqError::Io { path: path.clone(), source })?;
    Ok(path)
}
