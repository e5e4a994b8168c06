//! INRIA 3DGS PLY writer (binary little/big endian or ASCII), float32 columns in the INRIA
//! order: x y z [nx ny nz] f_dc_0..2 f_rest_* opacity scale_0..2 rot_0..3 [material_id]
//! [interior] [extras]. Rows are encoded in parallel, a slab at a time.

use std::fmt::Write as _;
use std::io::Write;

use rayon::prelude::*;

use super::read::RAW_NAMES;
use crate::formats::{
    activate_opacity, activate_scale, deactivate_opacity, deactivate_scale, extra, is_boundary_cache, normalize_quat,
    FormatError,
};
use crate::gaussians::Cloud;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlyEncoding {
    #[default]
    BinaryLittleEndian,
    BinaryBigEndian,
    /// Values printed in Rust's shortest round-trip form, so ASCII is lossless too.
    Ascii,
}

#[derive(Debug, Clone, Default)]
pub struct PlyWriteOptions {
    pub encoding: PlyEncoding,
    /// Write `material_id` even when every Gaussian has material 0.
    pub material_id: bool,
    /// `comment` lines for the header.
    pub comments: Vec<String>,
}

/// Rows encoded per parallel task, and rows per slab handed to the writer.
const TASK_ROWS: usize = 16 * 1024;
const SLAB_ROWS: usize = 256 * 1024;

/// Names a writer must not emit as extras (they are standard columns).
const STANDARD: [&str; 21] = [
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "f_dc_0",
    "f_dc_1",
    "f_dc_2",
    "opacity",
    "scale_0",
    "scale_1",
    "scale_2",
    "rot_0",
    "rot_1",
    "rot_2",
    "rot_3",
    "material_id",
    "interior",
    "packed_position",
    "packed_rotation",
];

struct Layout<'a> {
    cloud: &'a Cloud,
    per_channel: usize,
    material: bool,
    interior: bool,
    extras: Vec<&'a [f32]>,
    raw_opacity: Option<&'a [f32]>,
    raw_scale: Option<[&'a [f32]; 3]>,
    raw_rot: Option<[&'a [f32]; 4]>,
}

impl<'a> Layout<'a> {
    fn new(cloud: &'a Cloud, opts: &PlyWriteOptions) -> (Self, Vec<String>) {
        let raw = |k: usize| extra(cloud, RAW_NAMES[k]);
        let raw_scale = match (raw(1), raw(2), raw(3)) {
            (Some(a), Some(b), Some(c)) => Some([a, b, c]),
            _ => None,
        };
        let raw_rot = match (raw(4), raw(5), raw(6), raw(7)) {
            (Some(a), Some(b), Some(c), Some(d)) => Some([a, b, c, d]),
            _ => None,
        };
        let user_extras: Vec<_> = cloud
            .extras
            .iter()
            .filter(|e| {
                !is_boundary_cache(&e.name)
                    && !STANDARD.contains(&e.name.as_str())
                    && !e.name.starts_with("f_rest_")
                    && e.values.len() == cloud.len()
                    && !e.name.is_empty()
                    && !e.name.contains(char::is_whitespace)
            })
            .collect();
        let layout = Layout {
            cloud,
            per_channel: cloud.sh_rest_per_channel(),
            material: opts.material_id || cloud.material_ids.iter().any(|&m| m != 0),
            interior: cloud.interior.iter().any(|&b| b),
            extras: user_extras.iter().map(|e| e.values.as_slice()).collect(),
            raw_opacity: raw(0),
            raw_scale,
            raw_rot,
        };
        let mut names: Vec<String> = ["x", "y", "z"].iter().map(|s| s.to_string()).collect();
        if cloud.normals.is_some() {
            names.extend(["nx", "ny", "nz"].iter().map(|s| s.to_string()));
        }
        names.extend((0..3).map(|c| format!("f_dc_{c}")));
        names.extend((0..layout.per_channel * 3).map(|k| format!("f_rest_{k}")));
        names.push("opacity".into());
        names.extend((0..3).map(|a| format!("scale_{a}")));
        names.extend((0..4).map(|a| format!("rot_{a}")));
        if layout.material {
            names.push("material_id".into());
        }
        if layout.interior {
            names.push("interior".into());
        }
        names.extend(user_extras.iter().map(|e| e.name.clone()));
        (layout, names)
    }

    /// The file values of Gaussian `i`, in header order. Raw values the reader kept are used
    /// while the linear value still equals their activation bit-for-bit.
    #[inline]
    fn row(&self, i: usize, out: &mut Vec<f32>) {
        let c = self.cloud;
        out.clear();
        out.extend_from_slice(&c.positions[i]);
        if let Some(n) = &c.normals {
            out.extend_from_slice(&n[i]);
        }
        out.extend_from_slice(&c.sh_dc[i]);
        let rest = c.sh_rest_of(i);
        for ch in 0..3 {
            for k in 0..self.per_channel {
                out.push(rest[k * 3 + ch]);
            }
        }
        let op = c.opacities[i];
        out.push(match self.raw_opacity {
            Some(r) if activate_opacity(r[i]).to_bits() == op.to_bits() => r[i],
            _ => deactivate_opacity(op),
        });
        for a in 0..3 {
            let s = c.scales[i][a];
            out.push(match self.raw_scale {
                Some(r) if activate_scale(r[a][i]).to_bits() == s.to_bits() => r[a][i],
                _ => deactivate_scale(s),
            });
        }
        let q = c.rotations[i];
        let raw_q = self.raw_rot.map(|r| [r[0][i], r[1][i], r[2][i], r[3][i]]);
        match raw_q {
            Some(rq) if normalize_quat(rq).map(f32::to_bits) == q.map(f32::to_bits) => out.extend_from_slice(&rq),
            _ => out.extend_from_slice(&q),
        }
        if self.material {
            out.push(c.material_ids[i] as f32);
        }
        if self.interior {
            out.push(if c.interior[i] { 1.0 } else { 0.0 });
        }
        for e in &self.extras {
            out.push(e[i]);
        }
    }
}

/// Writes `cloud` as an INRIA 3DGS PLY to any writer.
pub fn write_ply<W: Write>(mut w: W, cloud: &Cloud, opts: &PlyWriteOptions) -> Result<(), FormatError> {
    let (layout, names) = Layout::new(cloud, opts);
    let mut head = String::from("ply\n");
    let format = match opts.encoding {
        PlyEncoding::BinaryLittleEndian => "binary_little_endian",
        PlyEncoding::BinaryBigEndian => "binary_big_endian",
        PlyEncoding::Ascii => "ascii",
    };
    let _ = writeln!(head, "format {format} 1.0");
    for c in &opts.comments {
        let _ = writeln!(head, "comment {}", c.replace(['\n', '\r'], " "));
    }
    let _ = writeln!(head, "element vertex {}", cloud.len());
    for n in &names {
        let _ = writeln!(head, "property float {n}");
    }
    head.push_str("end_header\n");
    w.write_all(head.as_bytes())?;

    let n_cols = names.len();
    let row_bytes = n_cols * 4;
    let n = cloud.len();
    let mut slab: Vec<u8> = Vec::new();
    for start in (0..n).step_by(SLAB_ROWS) {
        let end = (start + SLAB_ROWS).min(n);
        match opts.encoding {
            PlyEncoding::Ascii => {
                let parts: Vec<String> = (start..end)
                    .collect::<Vec<_>>()
                    .par_chunks(TASK_ROWS)
                    .map(|rows| {
                        let mut s = String::with_capacity(rows.len() * n_cols * 12);
                        let mut vals = Vec::with_capacity(n_cols);
                        for &i in rows {
                            layout.row(i, &mut vals);
                            for (k, v) in vals.iter().enumerate() {
                                if k > 0 {
                                    s.push(' ');
                                }
                                let _ = write!(s, "{v}");
                            }
                            s.push('\n');
                        }
                        s
                    })
                    .collect();
                for p in parts {
                    w.write_all(p.as_bytes())?;
                }
            }
            encoding => {
                let big = encoding == PlyEncoding::BinaryBigEndian;
                slab.resize((end - start) * row_bytes, 0);
                slab.par_chunks_mut(TASK_ROWS * row_bytes).enumerate().for_each(|(t, chunk)| {
                    let mut vals = Vec::with_capacity(n_cols);
                    let first = start + t * TASK_ROWS;
                    for (r, out) in chunk.chunks_exact_mut(row_bytes).enumerate() {
                        layout.row(first + r, &mut vals);
                        for (dst, v) in out.chunks_exact_mut(4).zip(&vals) {
                            dst.copy_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() });
                        }
                    }
                });
                w.write_all(&slab)?;
            }
        }
    }
    w.flush()?;
    Ok(())
}
