//! Compositing passes (AOVs) beside the beauty image, from the same projection and the same
//! front-to-back weights w_i = α_i T_i as the colour, so every pass lines up with the beauty
//! pixel for pixel:
//! - `Z`: camera depth (metres along the view axis), Σ w_i z_i / Σ w_i on covered pixels,
//!   [`BACKGROUND_DEPTH`] elsewhere (Blender's and Cycles' convention);
//! - `N.X/N.Y/N.Z`: world normals, Σ w_i n_i normalised (0 where uncovered);
//! - `motion.X/motion.Y`: pixels each centre moves by the next frame, weighted like Z;
//! - Cryptomatte `CryptoObject` / `CryptoMaterial`: per pixel Σ w_i of each ID, ranked, so the
//!   coverages of a pixel add up to its alpha (up to [`MAX_IDS`] distinct IDs a pixel);
//! - `shadow`: see [`shadow_catcher`].

use rayon::prelude::*;

use crate::gaussians::Cloud;
use crate::scene::Light;

use super::camera::{dot, Camera};
use super::cryptomatte;
use super::images::ExrChannels;
use super::raster::{bin, composite, composite_image, project_all, Colors, Image};
use super::relight::{transmittance_at_cached, ShadowCache, ShadowOptions};
use super::{Projection, RenderError};

/// Depth written where nothing covers a pixel.
pub const BACKGROUND_DEPTH: f32 = 1.0e10;
/// Distinct IDs tracked per pixel and type (more than the ranks written, so ranking is right).
pub const MAX_IDS: usize = 12;

/// Names for one Cryptomatte type: the ID index of every Gaussian and the names they index.
#[derive(Debug, Clone, Copy)]
pub struct IdLayer<'a> {
    pub type_name: &'a str,
    pub ids: &'a [u32],
    pub names: &'a [String],
}

/// What the passes need besides the cloud and the camera; each `None` leaves its pass out.
#[derive(Debug, Clone, Copy, Default)]
pub struct AovInputs<'a> {
    /// Display colours that replace SH evaluation (relit frames).
    pub colors: Option<&'a [[f32; 3]]>,
    pub normals: Option<&'a [[f32; 3]]>,
    /// World-space displacement of every Gaussian centre until the next frame (metres).
    pub displacement: Option<&'a [[f32; 3]]>,
    /// The next frame's camera (motion includes the camera's own); `None`: this camera.
    pub next_camera: Option<&'a Camera>,
    pub objects: Option<IdLayer<'a>>,
    pub materials: Option<IdLayer<'a>>,
}

/// The beauty image (display-referred, premultiplied) and the extra EXR channels and header
/// attributes of the passes.
#[derive(Debug, Clone)]
pub struct Passes {
    pub image: Image,
    pub channels: ExrChannels,
    pub attributes: Vec<(String, String)>,
}

#[derive(Clone, Copy)]
struct Ids {
    id: [u32; MAX_IDS],
    weight: [f32; MAX_IDS],
    len: usize,
}

impl Ids {
    const EMPTY: Ids = Ids { id: [0; MAX_IDS], weight: [0.0; MAX_IDS], len: 0 };

    fn add(&mut self, id: u32, w: f32) {
        if let Some(k) = self.id[..self.len].iter().position(|&x| x == id) {
            self.weight[k] += w;
        } else if self.len < MAX_IDS {
            self.id[self.len] = id;
            self.weight[self.len] = w;
            self.len += 1;
        }
    }

    /// `(id, weight)` by decreasing weight (ties by id), at most `n`.
    fn ranked(&self, n: usize) -> Vec<(u32, f32)> {
        let mut v: Vec<(u32, f32)> = (0..self.len).map(|k| (self.id[k], self.weight[k])).collect();
        v.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        v.truncate(n);
        v
    }
}

#[derive(Clone, Copy)]
struct Pixel {
    rgba: [f32; 4],
    z: f32,
    n: [f32; 3],
    motion: [f32; 2],
    objects: Ids,
    materials: Ids,
}

/// Screen-space motion (pixels) of each Gaussian centre displaced by `d` and seen by `next`.
fn motion_pixels(cloud: &Cloud, camera: &Camera, next: &Camera, d: &[[f32; 3]]) -> Vec<[f32; 2]> {
    (0..cloud.len())
        .into_par_iter()
        .with_min_len(4096)
        .map(|i| {
            let p = cloud.positions[i];
            let q = [p[0] + d[i][0], p[1] + d[i][1], p[2] + d[i][2]];
            let (a, b) = (camera.to_camera(p), next.to_camera(q));
            if !(a[2] > 0.0 && b[2] > 0.0) && matches!(camera.projection, Projection::Perspective { .. }) {
                return [0.0; 2];
            }
            let (pa, pb) = (camera.project(a), next.project(b));
            let m = [pb[0] - pa[0], pb[1] - pa[1]];
            if m.iter().all(|v| v.is_finite()) {
                m
            } else {
                [0.0; 2]
            }
        })
        .collect()
}

/// Renders the beauty image and every pass `inputs` asks for in one projection.
pub fn render_passes(cloud: &Cloud, camera: &Camera, inputs: &AovInputs) -> Result<Passes, RenderError> {
    let n = cloud.len();
    let check = |name: &str, len: Option<usize>| match len {
        Some(l) if l != n => Err(RenderError::Relight(format!("{name}: {l} values for {n} Gaussians"))),
        _ => Ok(()),
    };
    check("normals", inputs.normals.map(<[_]>::len))?;
    check("displacement", inputs.displacement.map(<[_]>::len))?;
    check("object ids", inputs.objects.map(|l| l.ids.len()))?;
    check("material ids", inputs.materials.map(|l| l.ids.len()))?;
    let colors = match inputs.colors {
        Some(c) => Colors::Given(c),
        None => Colors::Sh { max_degree: 3 },
    };
    let motion = inputs.displacement.map(|d| motion_pixels(cloud, camera, inputs.next_camera.unwrap_or(camera), d));
    let splats = project_all(cloud, camera, colors);
    let bins = bin(&splats, camera);
    let blank =
        Pixel { rgba: [0.0; 4], z: 0.0, n: [0.0; 3], motion: [0.0; 2], objects: Ids::EMPTY, materials: Ids::EMPTY };
    let pixels = composite_image(
        &splats,
        &bins,
        camera,
        blank,
        |_, _| true,
        |x, y, block| {
            let mut p = blank;
            let t_acc = composite(block, x as f32 + 0.5, y as f32 + 0.5, |s, alpha, t_acc| {
                let w = alpha * t_acc;
                let i = s.index as usize;
                for ch in 0..3 {
                    p.rgba[ch] += s.color[ch] * w;
                }
                p.z += w * s.depth;
                if let Some(nrm) = inputs.normals {
                    for k in 0..3 {
                        p.n[k] += w * nrm[i][k];
                    }
                }
                if let Some(m) = &motion {
                    p.motion[0] += w * m[i][0];
                    p.motion[1] += w * m[i][1];
                }
                if let Some(l) = inputs.objects {
                    p.objects.add(l.ids[i], w);
                }
                if let Some(l) = inputs.materials {
                    p.materials.add(l.ids[i], w);
                }
            });
            p.rgba[3] = 1.0 - t_acc;
            p
        },
    );
    Ok(assemble(camera, &pixels, inputs))
}

/// Per-pixel sums → the image, normalised passes and Cryptomatte channels.
fn assemble(camera: &Camera, pixels: &[Pixel], inputs: &AovInputs) -> Passes {
    let image = Image { width: camera.width, height: camera.height, pixels: pixels.iter().map(|p| p.rgba).collect() };
    let covered = |p: &Pixel| p.rgba[3] > 1e-6;
    let mut channels: ExrChannels = Vec::new();
    channels.push((
        "Z".into(),
        pixels.iter().map(|p| if covered(p) { p.z / p.rgba[3] } else { BACKGROUND_DEPTH }).collect(),
    ));
    if inputs.normals.is_some() {
        let unit: Vec<[f32; 3]> = pixels
            .iter()
            .map(|p| {
                let len = dot(p.n, p.n).sqrt();
                if covered(p) && len > 1e-12 {
                    p.n.map(|v| v / len)
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
            channels.push((format!("N.{axis}"), unit.iter().map(|n| n[k]).collect()));
        }
    }
    if inputs.displacement.is_some() {
        for (k, axis) in ["X", "Y"].iter().enumerate() {
            let v = pixels.iter().map(|p| if covered(p) { p.motion[k] / p.rgba[3] } else { 0.0 }).collect();
            channels.push((format!("motion.{axis}"), v));
        }
    }
    let mut attributes = Vec::new();
    for (layer, pick) in [(inputs.objects, 0usize), (inputs.materials, 1)] {
        let Some(layer) = layer else { continue };
        let ids: Vec<f32> = layer.names.iter().map(|n| cryptomatte::id_of(n)).collect();
        let names = cryptomatte::channel_names(layer.type_name);
        let mut values = vec![vec![0.0f32; pixels.len()]; names.len()];
        for (k, p) in pixels.iter().enumerate() {
            let set = if pick == 0 { &p.objects } else { &p.materials };
            for (rank, (id, weight)) in set.ranked(cryptomatte::RANKS).into_iter().enumerate() {
                values[2 * rank][k] = ids.get(id as usize).copied().unwrap_or(0.0);
                values[2 * rank + 1][k] = weight;
            }
        }
        channels.extend(names.into_iter().zip(values));
        attributes.extend(cryptomatte::metadata(layer.type_name, layer.names));
    }
    Passes { image, channels, attributes }
}

/// The ground plane's shadow pass: for each pixel whose camera ray meets the plane
/// `z = height` in front of the camera, the fraction of the light that the splats block there,
/// 1 − Σ_m T_m(g) E_m(g) / Σ_m E_m(g), with T_m read from the same transmittance maps that
/// shadow the splats and E_m the unshadowed irradiance on the plane (normal +Z); 0 elsewhere.
/// A compositor multiplies the plate by (1 − shadow) under the splats.
pub fn shadow_catcher(
    cloud: &Cloud,
    camera: &Camera,
    lights: &[Light],
    height: f32,
    opts: &ShadowOptions,
) -> Result<Vec<f32>, RenderError> {
    shadow_catcher_cached(cloud, camera, lights, height, opts, &ShadowCache::default())
}

/// As [`shadow_catcher`], with each light's transmittance maps from `cache` (relighting's, when
/// the two share one).
pub fn shadow_catcher_cached(
    cloud: &Cloud,
    camera: &Camera,
    lights: &[Light],
    height: f32,
    opts: &ShadowOptions,
    cache: &ShadowCache,
) -> Result<Vec<f32>, RenderError> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let hits: Vec<Option<[f32; 3]>> = (0..w * h).map(|k| ground_hit(camera, k % w, k / w, height)).collect();
    let points: Vec<[f32; 3]> = hits.iter().flatten().copied().collect();
    let mut blocked = vec![0.0f32; points.len()];
    let mut total = vec![0.0f32; points.len()];
    for light in lights {
        let t = transmittance_at_cached(cloud, light, opts, &points, cache)?;
        for (k, g) in points.iter().enumerate() {
            let e = super::relight::irradiance_on_ground(light, *g);
            blocked[k] += (1.0 - t[k]) * e;
            total[k] += e;
        }
    }
    let mut k = 0;
    Ok(hits
        .iter()
        .map(|hit| match hit {
            Some(_) => {
                let v = if total[k] > 0.0 { (blocked[k] / total[k]).clamp(0.0, 1.0) } else { 0.0 };
                k += 1;
                v
            }
            None => 0.0,
        })
        .collect())
}

/// Where the ray through pixel centre `(x, y)` meets the plane `z = height` (in front).
fn ground_hit(camera: &Camera, x: usize, y: usize, height: f32) -> Option<[f32; 3]> {
    let (cx, cy) = (0.5 * camera.width as f32, 0.5 * camera.height as f32);
    let (u, v) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
    let r = camera.rotation;
    // Camera axes in world space are the rows of the world → camera rotation.
    let along = |c: [f32; 3]| [0, 1, 2].map(|k| r[0][k] * c[0] + r[1][k] * c[1] + r[2][k] * c[2]);
    let (origin, dir) = match camera.projection {
        Projection::Perspective { fx, fy } => (camera.position, along([u / fx, v / fy, 1.0])),
        Projection::Orthographic { pixels_per_metre: s } => {
            let o = along([u / s, v / s, 0.0]);
            ([camera.position[0] + o[0], camera.position[1] + o[1], camera.position[2] + o[2]], r[2])
        }
    };
    if !(dir[2].abs() > 1e-9) {
        return None;
    }
    let t = (height - origin[2]) / dir[2];
    (t > 0.0 && t.is_finite()).then(|| [origin[0] + t * dir[0], origin[1] + t * dir[1], height])
}
