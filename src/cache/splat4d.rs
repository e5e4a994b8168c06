//! `bake.splat4d`: the whole bake in one compact file ([`crate::formats::splat4d`]), fed the
//! deformed Gaussians of every written frame and committed (temporary + rename) at the end.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::formats::splat4d::{FrameMotion, Splat4dEncoder, Splat4dOptions, Timeline};
use crate::formats::FormatError;
use crate::gaussians::geometry::matrix_from_row_major;
use crate::gaussians::{Cloud, ALPHA_ATTRIBUTE};
use crate::sim::frames::{DeformBy, FrameState};
use crate::util::atomic::AtomicFile;

/// An open `bake.splat4d` (created at the first frame: its positions fix the position step).
pub struct Splat4dCache {
    path: PathBuf,
    file: AtomicFile,
    encoder: Splat4dEncoder<BufWriter<File>>,
}

/// The rotation each Gaussian's SH bands were turned by, as `cache::deform::deform_cloud`
/// turns them: the polar rotation of the total F under `deform = "total"`, else the elastic one.
pub fn sh_rotations(state: &FrameState, by: DeformBy) -> Vec<[f32; 4]> {
    if by == DeformBy::Total && !state.total_deformation.is_empty() {
        let polar = |f: &[f32; 9]| crate::sim::models::polar_quaternion(&matrix_from_row_major(f));
        state.total_deformation.iter().map(polar).collect()
    } else {
        state.rotation.clone()
    }
}

impl Splat4dCache {
    pub fn create(path: &Path, rest: &Cloud, first: &Cloud, timeline: Timeline) -> Result<Self, FormatError> {
        let io = |e| FormatError::io(path, e);
        let mut file = AtomicFile::create(path).map_err(io)?;
        let handle = file.file().try_clone().map_err(io)?;
        let w = BufWriter::with_capacity(1 << 20, handle);
        let opts = Splat4dOptions::default();
        let encoder = Splat4dEncoder::new(w, path, rest, &first.positions, timeline, true, opts)?;
        Ok(Self { path: path.to_path_buf(), file, encoder })
    }

    /// Adds one frame: `deformed` is `deform_cloud(rest, state, by)`.
    pub fn add(&mut self, deformed: &Cloud, state: &FrameState, by: DeformBy) -> Result<(), FormatError> {
        let n = deformed.len();
        let sh = (deformed.sh_degree > 0).then(|| {
            let mut r = sh_rotations(state, by);
            r.resize(n, [1.0, 0.0, 0.0, 0.0]);
            r
        });
        let zeros;
        let alpha = match crate::formats::extra(deformed, ALPHA_ATTRIBUTE) {
            Some(a) => a,
            None => {
                zeros = vec![0.0; n];
                &zeros
            }
        };
        self.encoder.add_frame(&FrameMotion {
            positions: &deformed.positions,
            rotations: &deformed.rotations,
            scales: &deformed.scales,
            sh_rotations: sh.as_deref(),
            alpha: Some(alpha),
        })
    }

    /// Writes the index and renames the file into place.
    pub fn finish(self) -> Result<(), FormatError> {
        let w = self.encoder.finish()?;
        w.into_inner().map_err(|e| FormatError::io(&self.path, e.into_error()))?;
        self.file.commit().map_err(|e| FormatError::io(&self.path, e))
    }
}
