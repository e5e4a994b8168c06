//! One frame, end to end: normals → eq. 12 colours → image. The call the `render` subcommand and
//! the bake use per frame (relighting is left out when there are no lights).

use crate::gaussians::Cloud;
use crate::scene::{Light, Scene};

use super::normals::{estimate_normals_with, NormalOptions, NormalWarning};
use super::raster::{rasterize, Image, RenderOptions};
use super::relight::{relight_with, RelightOptions, DEFAULT_SHININESS};
use super::{Camera, RenderError};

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
}

impl Lighting {
    /// The scene's lights, ambient and per-material shininess; `None` when it has no lights.
    pub fn from_scene(scene: &Scene) -> Option<Lighting> {
        (!scene.lights.is_empty()).then(|| Lighting {
            lights: scene.lights.clone(),
            ambient: scene.ambient.unwrap_or(DEFAULT_AMBIENT),
            shininess_per_material: scene.materials.iter().map(|m| m.shininess).collect(),
            relight: RelightOptions::default(),
            normals: NormalOptions::default(),
        })
    }

    /// Eq. 12 colours of `cloud` seen from `eye`, with normals recomputed from its centres (fracture
    /// exposes new surfaces), and how long each of the two steps took.
    pub fn relight(&self, cloud: &Cloud, eye: [f32; 3]) -> Result<Relit, RenderError> {
        let t = std::time::Instant::now();
        let estimate = estimate_normals_with(cloud, &self.normals);
        let normals_s = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let colors = relight_with(
            cloud,
            &estimate.normals,
            &self.lights,
            self.ambient,
            eye,
            &self.shininess_per_material,
            &self.relight,
        )?;
        Ok(Relit { colors, warning: estimate.warning, normals_s, relight_s: t.elapsed().as_secs_f64() })
    }

    pub fn new(lights: Vec<Light>, ambient: [f32; 3]) -> Lighting {
        Lighting {
            lights,
            ambient,
            shininess_per_material: vec![DEFAULT_SHININESS],
            relight: RelightOptions::default(),
            normals: NormalOptions::default(),
        }
    }
}

/// What [`Lighting::relight`] returns.
#[derive(Debug, Clone)]
pub struct Relit {
    pub colors: Vec<[f32; 3]>,
    pub warning: Option<NormalWarning>,
    pub normals_s: f64,
    pub relight_s: f64,
}

#[derive(Debug, Clone)]
pub struct RenderedFrame {
    pub image: Image,
    /// Relit per-Gaussian colours (for relit splat caches); `None` without lighting.
    pub colors: Option<Vec<[f32; 3]>>,
    pub warning: Option<NormalWarning>,
}

/// Renders one frame, relit when `lighting` is given (normals recomputed from this frame's
/// centres, because fracture exposes new surfaces).
pub fn render_frame(
    cloud: &Cloud,
    camera: &Camera,
    lighting: Option<&Lighting>,
    background: [f32; 3],
) -> Result<RenderedFrame, RenderError> {
    let Some(lighting) = lighting else {
        let image = rasterize(cloud, camera, &RenderOptions { background, ..Default::default() });
        return Ok(RenderedFrame { image, colors: None, warning: None });
    };
    let Relit { colors, warning, .. } = lighting.relight(cloud, camera.position)?;
    let image = rasterize(cloud, camera, &RenderOptions { background, colors: Some(&colors), max_sh_degree: None });
    Ok(RenderedFrame { image, colors: Some(colors), warning })
}
