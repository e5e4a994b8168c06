//! Feature `openvdb`: the splats of a frame as an OpenVDB PointDataGrid (`vdb_points/frame_NNNN.vdb`),
//! written by the system OpenVDB through a small C++ bridge (`points_bridge.cpp`). Blender does
//! not import VDB points; Houdini and OpenVDB tools do.

use std::ffi::CString;
use std::path::{Path, PathBuf};

use super::VdbError;
use crate::cache::frame_path;
use crate::gaussians::{sh::C0, Cloud};
use crate::util::atomic::AtomicFile;

extern "C" {
    #[allow(clippy::too_many_arguments)]
    fn splatbake_write_point_vdb(
        path: *const std::ffi::c_char,
        n: usize,
        positions: *const f32,
        scales: *const f32,
        rotations_wxyz: *const f32,
        opacities: *const f32,
        colors: *const f32,
        velocities: *const f32,
        material_ids: *const u32,
        voxel_size: f32,
        err: *mut std::ffi::c_char,
        err_len: usize,
    ) -> i32;
}

/// Writes the PointDataGrid `splats` of `cloud` (velocities per Gaussian) atomically.
pub fn write_frame(
    dir: &Path,
    frame: u32,
    cloud: &Cloud,
    velocities: &[[f32; 3]],
    voxel: f32,
) -> Result<PathBuf, VdbError> {
    let path = frame_path(dir, frame, "vdb");
    let io = |source| VdbError::Io { path: path.clone(), source };
    std::fs::create_dir_all(dir).map_err(|source| VdbError::Io { path: dir.to_path_buf(), source })?;
    if velocities.len() != cloud.len() {
        return Err(io(std::io::Error::other("one velocity per Gaussian is needed")));
    }
    let colors: Vec<[f32; 3]> = cloud.sh_dc.iter().map(|d| d.map(|c| (0.5 + C0 * c).clamp(0.0, 1.0))).collect();
    // OpenVDB writes the file itself: give it the temporary's path, then rename.
    let tmp = AtomicFile::create(&path).map_err(io)?;
    let c_path = CString::new(tmp.path().to_string_lossy().into_owned()).map_err(|e| io(std::io::Error::other(e)))?;
    let mut err = vec![0 as std::ffi::c_char; 512];
    // SAFETY: every pointer is valid for `cloud.len()` elements of the stated width for the
    // duration of the call; the bridge only reads them and writes at most `err.len()` bytes.
    let status = unsafe {
        splatbake_write_point_vdb(
            c_path.as_ptr(),
            cloud.len(),
            cloud.positions.as_ptr().cast(),
            cloud.scales.as_ptr().cast(),
            cloud.rotations.as_ptr().cast(),
            cloud.opacities.as_ptr(),
            colors.as_ptr().cast(),
            velocities.as_ptr().cast(),
            cloud.material_ids.as_ptr(),
            voxel,
            err.as_mut_ptr(),
            err.len(),
        )
    };
    if status != 0 {
        // SAFETY: the bridge NUL-terminates the message inside the buffer.
        let message = unsafe { std::ffi::CStr::from_ptr(err.as_ptr()) }.to_string_lossy().into_owned();
        return Err(io(std::io::Error::other(format!("OpenVDB: {message}"))));
    }
    fix_uuid(tmp.path(), frame as u64 + 1).map_err(io)?;
    tmp.commit().map_err(io)?;
    Ok(path)
}

/// OpenVDB stamps every file with a random UUID, so the same frame would give different bytes and
/// `bake --resume` could not be bit-identical; replace it with the deterministic one the native
/// writer uses (OpenVDB only compares UUIDs, it never interprets them).
fn fix_uuid(path: &Path, seed: u64) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom, Write};
    let mut f = std::fs::OpenOptions::new().read(true).write(true).open(path)?;
    let mut old = [0u8; 36];
    f.seek(SeekFrom::Start(super::writer::UUID_OFFSET))?;
    f.read_exact(&mut old)?;
    if [8, 13, 18, 23].iter().any(|&i| old[i] != b'-') {
        return Err(std::io::Error::other("unexpected .vdb header: no UUID where OpenVDB writes it"));
    }
    f.seek(SeekFrom::Start(super::writer::UUID_OFFSET))?;
    f.write_all(super::writer::uuid(seed).as_bytes())
}
