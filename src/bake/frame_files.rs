//! The files a bake writes for every frame as it goes: PLY, VDB, relit PLY and images.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cache::{self, deform::deform_cloud};
use crate::gaussians::Cloud;
use crate::render::display::DisplayLimits;
use crate::render::output::{frame_camera, FrameImages};
use crate::render::{images, Camera, Lighting};
use crate::sim::frames::FrameState;

use super::BakeError;

/// Wall time per stage name, summed over frames.
pub type StageTimes = BTreeMap<String, f64>;

/// Adds the time since `t` to `name`.
pub fn timed(times: &mut StageTimes, name: &str, t: Instant) {
    *times.entry(name.into()).or_default() += t.elapsed().as_secs_f64();
}

/// What the plan decided to write per frame.
pub struct FrameOutputs {
    pub ply: bool,
    /// `[output].formats`, for the compact sequences (`cache::splat_seq`: SPZ, SOG).
    pub formats: Vec<crate::scene::OutputFormat>,
    pub vdb: bool,
    pub png: bool,
    pub exr: bool,
    /// The scene camera at time 0, when relighting or images need one (checked before simulating).
    pub camera: Option<Camera>,
    /// The scene camera with its path: each frame is drawn (and written to `camera/`) from it.
    pub scene_camera: Option<crate::scene::Camera>,
    pub fps: f32,
    pub lighting: Option<Lighting>,
    /// Display caps on needles: what is relit and drawn, never the caches of the state.
    pub display: DisplayLimits,
    /// Beauty, AOVs and Cryptomatte names; set once the objects are loaded.
    pub images: Option<FrameImages>,
    /// VDB voxel size (m).
    pub voxel: f32,
    /// `[render] deform`: which F deforms the Gaussians of every cache and image.
    pub deform: crate::sim::frames::DeformBy,
}

/// Writes one frame's files under `out`; frames before `first` are simulated only.
pub struct FrameWriter<'a> {
    pub out: &'a Path,
    pub rest: &'a Cloud,
    pub outputs: &'a FrameOutputs,
    pub first: u32,
    /// The first normals warning, reported once.
    pub normal_warning: Cell<Option<String>>,
}

impl FrameWriter<'_> {
    pub fn ply_dir(&self) -> PathBuf {
        self.out.join("ply")
    }
    pub fn vdb_dir(&self) -> PathBuf {
        self.out.join("vdb")
    }
    pub fn images_dir(&self) -> PathBuf {
        self.out.join("images")
    }
    pub fn relit_dir(&self) -> PathBuf {
        self.out.join("relit")
    }

    pub fn write(&self, f: u32, state: &FrameState, wall: &mut StageTimes) -> Result<(), BakeError> {
        if f < self.first {
            return Ok(());
        }
        let o = self.outputs;
        let deformed = deform_cloud(self.rest, state, o.deform);
        if o.ply {
            let t = Instant::now();
            cache::ply_seq::write_frame(&self.ply_dir(), f, &deformed)?;
            timed(wall, "cache.ply", t);
        }
        for (stage, s) in cache::splat_seq::write_frame(self.out, &o.formats, f, &deformed)? {
            *wall.entry(stage).or_default() += s;
        }
        if o.vdb {
            let t = Instant::now();
            cache::vdb::write_frame(&self.vdb_dir(), f, &deformed, &state.velocities, o.voxel)?;
            #[cfg(feature = "openvdb")]
            cache::vdb::points::write_frame(&self.out.join("vdb_points"), f, &deformed, &state.velocities, o.voxel)?;
            timed(wall, "cache.vdb", t);
        }
        // What is shown (relit, drawn, relit caches) has its needles capped; the caches above keep F.
        let deformed = o.display.apply(deformed, self.rest);
        let camera = match frame_camera(o.scene_camera.as_ref(), o.camera.is_some(), f, o.fps)? {
            Some(c) => {
                cache::images::write_camera(self.out, f, &c.record)?;
                Some(c.camera)
            }
            None => None,
        };
        let relit = self.relight(f, &deformed, camera.as_ref(), wall)?;
        let (colors, normals) = relit.map(|r| (r.colors, r.normals)).unzip();
        if let (true, Some(camera), Some(images)) = (o.png || o.exr, &camera, &o.images) {
            let t = Instant::now();
            let dir = self.images_dir();
            std::fs::create_dir_all(&dir).map_err(|source| BakeError::Io { path: dir.clone(), source })?;
            let velocities = Some(state.velocities.as_slice());
            let (colors, normals) = (colors.as_deref(), normals.as_deref());
            let passes = images.render(f, &deformed, camera, colors, velocities, normals, o.exr)?;
            cache::images::write_frame_images(&dir, f, &passes, o.png, o.exr)?;
            timed(wall, "render", t);
        }
        Ok(())
    }

    /// This frame relit (and its relit PLY), with normals recomputed from this frame's centres:
    /// fracture exposes new surfaces.
    fn relight(
        &self,
        f: u32,
        deformed: &Cloud,
        camera: Option<&Camera>,
        wall: &mut StageTimes,
    ) -> Result<Option<crate::render::Relit>, BakeError> {
        let (Some(lighting), Some(camera)) = (&self.outputs.lighting, camera) else {
            return Ok(None);
        };
        let relit = lighting.relight(deformed, camera)?;
        *wall.entry("normals".into()).or_default() += relit.normals_s;
        *wall.entry("relight".into()).or_default() += relit.relight_s;
        if let Some(w) = &relit.warning {
            // Keep the first frame's warning (a later frame without one must not clear it).
            let first = self.normal_warning.take();
            self.normal_warning.set(first.or_else(|| Some(format!("normals (frame {f}): {w}"))));
        }
        let t = Instant::now();
        cache::ply_seq::write_frame(&self.relit_dir(), f, &images::relit_cloud(deformed, &relit.colors)?)?;
        timed(wall, "cache.relit_ply", t);
        Ok(Some(relit))
    }

    /// Every per-frame file this bake wrote, in frame order.
    pub fn files(&self, end: u32) -> Vec<PathBuf> {
        let o = self.outputs;
        let mut files = Vec::new();
        for f in self.first..end {
            if o.ply {
                files.push(cache::frame_path(&self.ply_dir(), f, "ply"));
            }
            files.extend(cache::splat_seq::frame_paths(self.out, &o.formats, f));
            if o.vdb {
                files.push(cache::frame_path(&self.vdb_dir(), f, "vdb"));
                #[cfg(feature = "openvdb")]
                files.push(cache::frame_path(&self.out.join("vdb_points"), f, "vdb"));
            }
            if o.lighting.is_some() {
                files.push(cache::frame_path(&self.relit_dir(), f, "ply"));
            }
            if o.png {
                files.push(cache::frame_path(&self.images_dir(), f, "png"));
            }
            if o.exr {
                files.push(cache::frame_path(&self.images_dir(), f, "exr"));
            }
        }
        files
    }
}
