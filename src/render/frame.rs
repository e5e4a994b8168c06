//! One frame, end to end: normals → eq. 12 colours (linear light) → display encoding → image.
//! The call the `render` subcommand and the bake use per frame (relighting is left out when there
//! are no lights). Gaussians are composited in the display-referred space they were captured and
//! trained in, so an unlit frame is exactly what a 3DGS viewer shows.

use rayon::prelude::*;

use crate::gaussians::{color, Cloud};
use crate::scene::{Light, Scene};

use super::normals::{estimate_normals_with, Facing, NormalOptions, NormalWarning};
use super::raster::{rasterize, Image, RenderOptions};
use super::relight::{relight_cached, RelightOptions, ShadowCache, DEFAULT_SHININESS};
use super::{Camera, Projection, RenderError};

/// Ambient light I_a when a scene has lights but sets none.
pub const DEFAULT_AMBIENT: [f32; 3] = [0.1, 0.1, 0.1];

/// Everything eq. 12 needs besides the cloud and the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    pub lights: Vec<Light>,
    pub ambient: [f32; 3],
    /// Indexed by material id (the scene's `[[materials]]` order).
    pub shininess_per_material: Vec<f32>,
    pub relight: RelightOptions,
    pub normals: NormalOptions,
    /// Shadow maps kept while neither a light nor the cloud moves (shared with the shadow
    /// catcher of the same frame).
    pub shadow_cache: std::sync::Arc<ShadowCache>,
}

impl Lighting {
    /// The scene's lights, ambient and per-material shininess; `None` when it has no lights.
    pub fn from_scene(scene: &Scene) -> Option<Lighting> {
        (!scene.lights.is_empty()).then(|| Lighting {
            lights: scene.lights.clone(),
            ambient: scene.ambient.unwrap_or(DEFAULT_AMBIENT),
            shininess_per_material: scene.materials.iter().map(|m| m.shininess.unwrap_or(DEFAULT_SHININESS)).collect(),
            relight: RelightOptions::default(),
            normals: NormalOptions::default(),
            shadow_cache: Default::default(),
        })
    }

    /// Takes the shininess of each material the scene leaves unset from its sources
    /// (`from_sources[m]`: the mean over material `m`'s Gaussians whose source material says one,
    /// such as a spec-gloss glossiness); returns a note per material so taken.
    pub fn take_source_shininess(&mut self, scene: &Scene, from_sources: &[Option<f32>]) -> Vec<String> {
        let mut notes = Vec::new();
        for (m, material) in scene.materials.iter().enumerate() {
            let (None, Some(Some(s)), Some(slot)) =
                (material.shininess, from_sources.get(m), self.shininess_per_material.get_mut(m))
            else {
                continue;
            };
            *slot = *s;
            notes.push(format!("material `{}`: shininess {s:.1} from its source's material", material.name));
        }
        notes
    }

    /// Eq. 12 colours of `cloud` seen by `camera` (its view direction picks the SH colour c0),
    /// with normals recomputed from its centres (fracture exposes new surfaces), and how long each
    /// of the two steps took.
    pub fn relight(&self, cloud: &Cloud, camera: &Camera) -> Result<Relit, RenderError> {
        let eye = camera.position;
        let mut options = self.relight;
        if let Projection::Orthographic { .. } = camera.projection {
            options.view_axis = Some(camera.forward());
        }
        // Flat Gaussians face this camera (a perspective camera's eye, an orthographic one's axis).
        let mut normal_opts = self.normals;
        normal_opts.facing = normal_opts.facing.or(Some(match camera.projection {
            Projection::Orthographic { .. } => Facing::Along(camera.forward()),
            Projection::Perspective { .. } => Facing::Point(eye),
        }));
        // The shadow maps do not need the normals: built beside them, each fills the cores the
        // other's serial parts leave idle.
        let t = std::time::Instant::now();
        let (timed_estimate, prepared) = rayon::join(
            || {
                let estimate = estimate_normals_with(cloud, &normal_opts);
                (estimate, t.elapsed().as_secs_f64())
            },
            || self.shadow_cache.prepare(cloud, &self.lights, &options),
        );
        prepared?;
        let (estimate, normals_s) = timed_estimate;
        let linear = relight_cached(
            cloud,
            &estimate.normals,
            &self.lights,
            self.ambient,
            eye,
            &self.shininess_per_material,
            &options,
            &self.shadow_cache,
        )?;
        let colors = linear.par_iter().with_min_len(4096).map(|c| c.map(color::linear_to_srgb)).collect();
        // The rest of the wall time: shadow maps (beside the normals) and eq. 12.
        let relight_s = t.elapsed().as_secs_f64() - normals_s;
        Ok(Relit { colors, linear, normals: estimate.normals, warning: estimate.warning, normals_s, relight_s })
    }

    pub fn new(lights: Vec<Light>, ambient: [f32; 3]) -> Lighting {
        Lighting {
            lights,
            ambient,
            shininess_per_material: vec![DEFAULT_SHININESS],
            relight: RelightOptions::default(),
            normals: NormalOptions::default(),
            shadow_cache: Default::default(),
        }
    }
}

/// What [`Lighting::relight`] returns.
#[derive(Debug, Clone)]
pub struct Relit {
    /// Eq. 12 per Gaussian encoded for display (sRGB, not clamped): what is composited and what
    /// relit splat caches store.
    pub colors: Vec<[f32; 3]>,
    /// Eq. 12 per Gaussian in scene-linear light.
    pub linear: Vec<[f32; 3]>,
    /// The normals the colours were shaded with (the EXR's `N` pass reuses them).
    pub normals: Vec<[f32; 3]>,
    pub warning: Option<NormalWarning>,
    /// Wall seconds of the normals (the shadow maps were built beside them).
    pub normals_s: f64,
    /// The rest of the relight's wall seconds: the shadow maps' part not hidden by the normals,
    /// eq. 12 and the display encoding.
    pub relight_s: f64,
}

#[derive(Debug, Clone)]
pub struct RenderedFrame {
    /// Display-referred, premultiplied, over a transparent background (write it with
    /// `images::write_png*` / `write_exr*`, which encode once).
    pub image: Image,
    /// Relit per-Gaussian display colours (for relit splat caches); `None` without lighting.
    pub colors: Option<Vec<[f32; 3]>>,
    pub warning: Option<NormalWarning>,
}

/// Renders one frame, relit when `lighting` is given (normals recomputed from this frame's
/// centres, because fracture exposes new surfaces).
pub fn render_frame(cloud: &Cloud, camera: &Camera, lighting: Option<&Lighting>) -> Result<RenderedFrame, RenderError> {
    let Some(lighting) = lighting else {
        let image = rasterize(cloud, camera, &RenderOptions::default());
        return Ok(RenderedFrame { image, colors: None, warning: None });
    };
    let Relit { colors, warning, .. } = lighting.relight(cloud, camera)?;
    let image = rasterize(cloud, camera, &RenderOptions { colors: Some(&colors), ..Default::default() });
    Ok(RenderedFrame { image, colors: Some(colors), warning })
}
