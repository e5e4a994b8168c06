//! A bake frame's images: the beauty and, for the multichannel EXR, the passes of
//! [`super::aov`], from one projection. The bake builds one [`FrameImages`] from the scene,
//! calls [`FrameImages::render`] per frame and hands the result to `crate::cache::images`.

use std::ops::Range;

use crate::gaussians::Cloud;
use crate::scene::{Collider, Light, Scene};

use super::aov::{render_passes, shadow_catcher_cached, AovInputs, IdLayer, Passes};
use super::normals::{estimate_normals_with, NormalOptions};
use super::relight::{ShadowCache, ShadowOptions};
use super::{Camera, RenderError};

/// The scene camera at one frame (its path followed) and its record ([`Camera::export`]), which
/// the bake writes to `out/camera/frame_NNNN.json`.
#[derive(Debug, Clone)]
pub struct FrameCamera {
    pub camera: Camera,
    pub record: serde_json::Value,
}

/// The scene camera at frame `frame`; `None` when the bake renders nothing.
pub fn frame_camera(
    scene_camera: Option<&crate::scene::Camera>,
    wanted: bool,
    frame: u32,
    fps: f32,
) -> Result<Option<FrameCamera>, RenderError> {
    let Some(cam) = scene_camera.filter(|_| wanted) else { return Ok(None) };
    let time = frame as f64 / fps.max(1e-6) as f64;
    let camera = Camera::from_scene_at(cam, time as f32)?;
    let record = camera.export(frame, time);
    Ok(Some(FrameCamera { camera, record }))
}

/// Everything per-frame image output needs from the scene.
#[derive(Debug, Clone)]
pub struct FrameImages {
    object_names: Vec<String>,
    object_ids: Vec<u32>,
    material_names: Vec<String>,
    /// Lights and ground height of the shadow catcher, when the scene asks for one.
    shadow: Option<(Vec<Light>, f32)>,
    frame_time: f32,
    /// The scene camera, for the next frame's view (motion vectors include camera motion).
    camera: Option<crate::scene::Camera>,
    pub normals: NormalOptions,
    pub shadows: ShadowOptions,
    /// The shadow catcher's maps; give it the relighting's cache to share a frame's maps.
    pub shadow_cache: std::sync::Arc<ShadowCache>,
}

impl FrameImages {
    /// `objects`: each object's name and its Gaussians (scene order, covering the cloud).
    pub fn from_scene(scene: &Scene, objects: &[(String, Range<usize>)]) -> Result<FrameImages, RenderError> {
        let n = objects.iter().map(|(_, r)| r.end).max().unwrap_or(0);
        let mut object_ids = vec![0u32; n];
        for (k, (_, range)) in objects.iter().enumerate() {
            object_ids[range.clone()].iter_mut().for_each(|id| *id = k as u32);
        }
        let shadow = if scene.render.shadow_catcher {
            let height = scene
                .colliders
                .iter()
                .find_map(|c| match c {
                    Collider::Ground { height, .. } => Some(*height),
                    _ => None,
                })
                .ok_or_else(|| RenderError::Camera("render.shadow_catcher needs a `ground` collider".into()))?;
            if scene.lights.is_empty() {
                return Err(RenderError::Camera("render.shadow_catcher needs at least one light".into()));
            }
            Some((scene.lights.clone(), height))
        } else {
            None
        };
        Ok(FrameImages {
            object_names: objects.iter().map(|(name, _)| name.clone()).collect(),
            object_ids,
            material_names: scene.materials.iter().map(|m| m.name.clone()).collect(),
            shadow,
            frame_time: 1.0 / scene.simulation.fps.max(1e-6),
            camera: scene.camera.clone(),
            normals: NormalOptions::default(),
            shadows: ShadowOptions::default(),
            shadow_cache: Default::default(),
        })
    }

    /// Renders frame `frame` of `cloud`: the beauty (display-referred, premultiplied) and, with
    /// `passes`, the EXR's channels (`Z`, `N.*`, `motion.*` from `velocities` (m/s per Gaussian),
    /// Cryptomatte objects and materials, `shadow` when asked for). `normals` are the relit
    /// frame's, when it has them; without them they are estimated here.
    #[allow(clippy::too_many_arguments)] // one call per frame from the bake, every input used
    pub fn render(
        &self,
        frame: u32,
        cloud: &Cloud,
        camera: &Camera,
        colors: Option<&[[f32; 3]]>,
        velocities: Option<&[[f32; 3]]>,
        normals: Option<&[[f32; 3]]>,
        passes: bool,
    ) -> Result<Passes, RenderError> {
        if !passes {
            let image = super::rasterize(cloud, camera, &super::RenderOptions { colors, ..Default::default() });
            return Ok(Passes { image, channels: Vec::new(), attributes: Vec::new() });
        }
        let estimated;
        let normals = match normals.filter(|n| n.len() == cloud.len()) {
            Some(n) => n,
            None => {
                estimated = estimate_normals_with(cloud, &self.normals).normals;
                &estimated
            }
        };
        let displacement: Option<Vec<[f32; 3]>> = velocities
            .filter(|v| v.len() == cloud.len())
            .map(|v| v.iter().map(|v| v.map(|x| x * self.frame_time)).collect());
        let next_camera = match &self.camera {
            Some(c) => Some(Camera::from_scene_at(c, (frame + 1) as f32 * self.frame_time)?),
            None => None,
        };
        let ids_ok = self.object_ids.len() == cloud.len();
        let inputs = AovInputs {
            colors,
            normals: Some(normals),
            displacement: displacement.as_deref(),
            next_camera: next_camera.as_ref(),
            objects: ids_ok.then_some(IdLayer {
                type_name: "CryptoObject",
                ids: &self.object_ids,
                names: &self.object_names,
            }),
            materials: (cloud.material_ids.len() == cloud.len()).then_some(IdLayer {
                type_name: "CryptoMaterial",
                ids: &cloud.material_ids,
                names: &self.material_names,
            }),
        };
        let mut passes = render_passes(cloud, camera, &inputs)?;
        if let Some((lights, height)) = &self.shadow {
            passes.channels.push((
                "shadow".into(),
                shadow_catcher_cached(cloud, camera, lights, *height, &self.shadows, &self.shadow_cache)?,
            ));
        }
        Ok(passes)
    }
}
