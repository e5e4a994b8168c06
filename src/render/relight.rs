//! Blinn-Phong relighting exactly as paper eq. 12, in scene-linear light (c0 is the Gaussian's
//! display-referred SH colour seen from the camera, decoded from sRGB; the result is linear):
//! L_i = c0 ⊙ I_a + Σ_m T_{i,m} (c0 ⊙ I_{L,m}) (D_m + S_m) / r_m²,
//! D_m = max(n·l, 0), S_m = max(n·h, 0)^p, h = (l + v)/|l + v|.
//! T_{i,m} comes from a transmittance map splatted from light m (an opacity shadow map: the
//! light's view composited front to back, transmittance recorded at depth layers), so
//! fragments and whole objects shadow each other.

use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::gaussians::{color, sh, Cloud};
use crate::scene::Light;

use super::camera::{cross, dot, norm, normalize, sub, Camera};
use super::raster::{
    alpha_from_power, bin, centres_before, project_all, splat_power, tile_pixels, Colors, Splat, MIN_ALPHA, TILE,
};
use super::RenderError;

/// Shadow-map settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowOptions {
    /// Side of a light's transmittance map in pixels (cube-map faces use half).
    pub resolution: u32,
    /// Depth layers between the nearest and farthest Gaussian seen from the light.
    pub layers: usize,
    /// A Gaussian is shadowed only by what lies this many of its own largest scales (plus one
    /// layer) closer to the light, so a surface does not shadow itself.
    pub bias_scales: f32,
}

impl Default for ShadowOptions {
    fn default() -> Self {
        Self { resolution: 512, layers: 32, bias_scales: 3.0 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RelightOptions {
    pub shadows: ShadowOptions,
    /// Ignore every light's `shadows` flag and use T = 1 (for checks against eq. 12 alone).
    pub disable_shadows: bool,
    /// The SH view direction of an orthographic camera (its axis); `None`: from `camera_pos`
    /// to each Gaussian, as a perspective camera sees it.
    pub view_axis: Option<[f32; 3]>,
}

/// Shininess used for material ids the table does not cover (the scene default).
pub const DEFAULT_SHININESS: f32 = 32.0;

/// Base colour c0 of each Gaussian in linear light: its SH colour seen from `camera_pos` (or
/// along `view_axis`) with every band it has, clamped at 0 as the rasteriser clamps it, then
/// decoded from display-referred sRGB. Ambient light 1 alone therefore re-encodes to exactly
/// what the unlit render shows.
pub fn linear_base_colors(cloud: &Cloud, camera_pos: [f32; 3], view_axis: Option<[f32; 3]>) -> Vec<[f32; 3]> {
    let base = BaseColors::new(cloud, camera_pos, view_axis);
    (0..cloud.len()).into_par_iter().with_min_len(4096).map(|i| base.at(i)).collect()
}

/// What [`linear_base_colors`] reads, so eq. 12 can take each Gaussian's c0 where it needs it.
struct BaseColors<'a> {
    cloud: &'a Cloud,
    camera_pos: [f32; 3],
    view_axis: Option<[f32; 3]>,
    per: usize,
    rest_ok: bool,
    degree: u8,
}

impl<'a> BaseColors<'a> {
    fn new(cloud: &'a Cloud, camera_pos: [f32; 3], view_axis: Option<[f32; 3]>) -> Self {
        let per = cloud.sh_rest_per_channel() * 3;
        let rest_ok = cloud.sh_rest.len() == cloud.len() * per;
        let degree = if rest_ok { cloud.sh_degree.min(3) } else { 0 };
        BaseColors { cloud, camera_pos, view_axis, per, rest_ok, degree }
    }

    fn at(&self, i: usize) -> [f32; 3] {
        let (cloud, per) = (self.cloud, self.per);
        let p = cloud.positions[i];
        let d = self.view_axis.or_else(|| normalize(sub(p, self.camera_pos))).unwrap_or([0.0, 0.0, 1.0]);
        let rest = if self.rest_ok { &cloud.sh_rest[i * per..(i + 1) * per] } else { &[][..] };
        sh::evaluate(self.degree, cloud.sh_dc[i], rest, d).map(|c| color::srgb_to_linear(c.max(0.0)))
    }
}

/// Per-Gaussian relit colour (eq. 12) with default shadow settings.
pub fn relight(
    cloud: &Cloud,
    normals: &[[f32; 3]],
    lights: &[Light],
    ambient: [f32; 3],
    camera_pos: [f32; 3],
    shininess_per_material: &[f32],
) -> Result<Vec<[f32; 3]>, RenderError> {
    relight_with(cloud, normals, lights, ambient, camera_pos, shininess_per_material, &RelightOptions::default())
}

/// What one light contributes at a point: direction to the light `l`, its colour·intensity
/// (with the spot cone applied) and the 1/r² falloff (1 for directional lights).
fn light_at(light: &Light, p: [f32; 3]) -> Option<([f32; 3], [f32; 3], f32)> {
    match *light {
        Light::Point { position, color, intensity, .. } => {
            let d = sub(position, p);
            let r2 = dot(d, d);
            Some((normalize(d)?, color.map(|c| c * intensity), 1.0 / r2))
        }
        Light::Directional { direction, color, intensity, .. } => {
            Some((normalize(direction)?.map(|x| -x), color.map(|c| c * intensity), 1.0))
        }
        Light::Spot { position, direction, cone_deg, color, intensity, .. } => {
            let d = sub(position, p);
            let r2 = dot(d, d);
            let l = normalize(d)?;
            let axis = normalize(direction)?;
            let cos_angle = -dot(l, axis);
            let cone = spot_factor(cos_angle, cone_deg);
            Some((l, color.map(|c| c * intensity * cone), 1.0 / r2))
        }
    }
}

/// Spot cone: `cone_deg` is the full apex angle (as Blender's spot size); full intensity inside
/// 90 % of the half angle, a smoothstep to zero at the edge.
pub fn spot_factor(cos_angle: f32, cone_deg: f32) -> f32 {
    let half = 0.5 * cone_deg.to_radians();
    let (outer, inner) = (half.cos(), (0.9 * half).cos());
    if inner <= outer {
        return if cos_angle >= outer { 1.0 } else { 0.0 };
    }
    let t = ((cos_angle - outer) / (inner - outer)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn light_casts_shadows(light: &Light) -> bool {
    match *light {
        Light::Point { shadows, .. } | Light::Directional { shadows, .. } | Light::Spot { shadows, .. } => shadows,
    }
}

/// Eq. 12 for every Gaussian, in linear light (encode with [`color::linear_to_srgb`] to draw).
pub fn relight_with(
    cloud: &Cloud,
    normals: &[[f32; 3]],
    lights: &[Light],
    ambient: [f32; 3],
    camera_pos: [f32; 3],
    shininess_per_material: &[f32],
    opts: &RelightOptions,
) -> Result<Vec<[f32; 3]>, RenderError> {
    let cache = ShadowCache::default();
    relight_cached(cloud, normals, lights, ambient, camera_pos, shininess_per_material, opts, &cache)
}

/// As [`relight_with`], taking each light's transmittance maps from `cache` when neither the
/// light nor the cloud changed since they were built.
#[allow(clippy::too_many_arguments)] // eq. 12's inputs plus the cache
pub fn relight_cached(
    cloud: &Cloud,
    normals: &[[f32; 3]],
    lights: &[Light],
    ambient: [f32; 3],
    camera_pos: [f32; 3],
    shininess_per_material: &[f32],
    opts: &RelightOptions,
    cache: &ShadowCache,
) -> Result<Vec<[f32; 3]>, RenderError> {
    let n = cloud.len();
    if normals.len() != n || cloud.sh_dc.len() != n || cloud.material_ids.len() != n {
        return Err(RenderError::Relight(format!(
            "{} normals / {} colours / {} material ids for {} Gaussians",
            normals.len(),
            cloud.sh_dc.len(),
            cloud.material_ids.len(),
            n
        )));
    }
    // One pass a Gaussian: its c0, its transmittance towards each light and eq. 12.
    let maps: Vec<Option<Arc<Vec<LayerMap>>>> = lights
        .iter()
        .map(|l| {
            (!opts.disable_shadows && light_casts_shadows(l)).then(|| cache.maps(cloud, l, &opts.shadows)).transpose()
        })
        .collect::<Result<_, _>>()?;
    let base = BaseColors::new(cloud, camera_pos, opts.view_axis);
    Ok((0..n)
        .into_par_iter()
        .with_min_len(1024)
        .map(|i| {
            let p = cloud.positions[i];
            let c0 = base.at(i);
            let nrm = normals[i];
            let shininess =
                shininess_per_material.get(cloud.material_ids[i] as usize).copied().unwrap_or(DEFAULT_SHININESS);
            let v = normalize(sub(camera_pos, p)).unwrap_or(nrm);
            let mut out = [c0[0] * ambient[0], c0[1] * ambient[1], c0[2] * ambient[2]];
            for (m, light) in lights.iter().enumerate() {
                let Some((l, il, falloff)) = light_at(light, p) else { continue };
                let t = maps[m].as_ref().map_or(1.0, |maps| visibility_of(maps, cloud, i, &opts.shadows));
                let diffuse = dot(nrm, l).max(0.0);
                let specular = normalize([l[0] + v[0], l[1] + v[1], l[2] + v[2]])
                    .map_or(0.0, |h| specular_power(dot(nrm, h).max(0.0), shininess));
                let k = t * falloff * (diffuse + specular);
                for ch in 0..3 {
                    out[ch] += k * c0[ch] * il[ch];
                }
            }
            out
        })
        .collect())
}

/// `x^p` for `x` in [0, 1]: by squaring when `p` is a whole number up to 256 (the usual
/// shininess; within a few ulp of `powf`, at a fraction of its cost per Gaussian and light).
#[inline]
fn specular_power(x: f32, p: f32) -> f32 {
    if p.fract() == 0.0 && (0.0..=256.0).contains(&p) {
        x.powi(p as i32)
    } else {
        x.powf(p)
    }
}

/// A depth between a map's layer boundaries: above the first (the fraction of the way down to
/// it), past the last, or between boundary `l` and `l + 1` (with the fraction).
#[derive(Clone, Copy)]
enum DepthSlot {
    First(f32),
    Last,
    Between(usize, f32),
}

/// Transmittance at depth layers of one light view.
pub struct LayerMap {
    camera: Camera,
    depth_min: f32,
    layer_depth: f32,
    layers: usize,
    tiles_x: usize,
    /// Tile by tile (each `TILE`² pixels, row-major, edge tiles padded), then `[layer]`:
    /// transmittance of everything with depth < depth_min + (layer + 1)·Δ. Tile-major, so
    /// each tile's walk writes its own slice in place.
    t: Vec<f32>,
}

impl LayerMap {
    fn build(cloud: &Cloud, camera: Camera, layers: usize) -> Option<LayerMap> {
        let (lo, hi) = cloud
            .positions
            .par_iter()
            .with_min_len(16_384)
            .map(|p| camera.to_camera(*p)[2])
            .filter(|z| *z > camera.near && z.is_finite())
            .fold(|| (f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), z| (lo.min(z), hi.max(z)))
            .reduce(|| (f32::INFINITY, f32::NEG_INFINITY), |a, b| (a.0.min(b.0), a.1.max(b.1)));
        if lo > hi {
            return None;
        }
        let layer_depth = ((hi - lo) / layers as f32).max(1e-6);
        let splats = project_all(cloud, &camera, Colors::None);
        let bins = bin(&splats, &camera);
        let per_tile = (TILE * TILE) as usize * layers;
        // Zeroed (pages mapped lazily), not filled: the walk writes every layer of every pixel,
        // and the padding of edge tiles is never read.
        let mut t = vec![0.0f32; (bins.tiles_x * bins.tiles_y) as usize * per_tile];
        // Each tile's splats copied in order first: the copy's reads are independent, where the
        // walk's would wait on one cache miss after another.
        t.par_chunks_mut(per_tile).enumerate().for_each_init(Vec::new, |local, (tile, out)| {
            bins.gather_into(&splats, tile, local);
            let rect = tile_pixels(&bins, &camera, tile);
            tile_transmittance_layers(local, rect, (lo, layer_depth), layers, out);
        });
        Some(LayerMap { camera, depth_min: lo, layer_depth, layers, tiles_x: bins.tiles_x as usize, t })
    }

    /// Where pixel `(x, y)`'s layers start in `t`.
    fn base(&self, x: usize, y: usize) -> usize {
        let tile = (y / TILE as usize) * self.tiles_x + x / TILE as usize;
        let within = (y % TILE as usize) * TILE as usize + x % TILE as usize;
        (tile * (TILE * TILE) as usize + within) * self.layers
    }

    /// Where depth `z` falls between the layer boundaries, for [`LayerMap::at_pixel`] (the same
    /// for the four pixels of a bilinear lookup, so found once).
    fn depth_slot(&self, z: f32) -> DepthSlot {
        let f = (z - self.depth_min) / self.layer_depth;
        if f <= 1.0 {
            // Above the first boundary the only occluders are in layer 0.
            return DepthSlot::First(f.max(0.0));
        }
        // f > 1 here, so truncation is the floor (without a libm call).
        let l = (f - 1.0) as usize;
        if l + 1 >= self.layers {
            return DepthSlot::Last;
        }
        DepthSlot::Between(l, f - 1.0 - l as f32)
    }

    /// Transmittance at pixel `(x, y)` at `slot` (linear between layer boundaries).
    fn at_pixel(&self, x: usize, y: usize, slot: DepthSlot) -> f32 {
        let base = self.base(x, y);
        match slot {
            DepthSlot::First(f) => 1.0 + (self.t[base] - 1.0) * f,
            DepthSlot::Last => self.t[base + self.layers - 1],
            DepthSlot::Between(l, frac) => self.t[base + l] * (1.0 - frac) + self.t[base + l + 1] * frac,
        }
    }

    /// Transmittance towards the light at world point `p` seen at depth offset `bias`; `None`
    /// when `p` is outside this view.
    fn lookup(&self, p: [f32; 3], bias: f32) -> Option<f32> {
        let tc = self.camera.to_camera(p);
        if !(tc[2] > self.camera.near) {
            return None;
        }
        let px = self.camera.project(tc);
        let (w, h) = (self.camera.width as f32, self.camera.height as f32);
        if !(px[0] >= 0.0 && px[0] < w && px[1] >= 0.0 && px[1] < h) {
            return None;
        }
        let z = tc[2] - bias - self.layer_depth;
        // Bilinear over the four nearest pixel centres (clamped at the border).
        let fx = (px[0] - 0.5).clamp(0.0, w - 1.0);
        let fy = (px[1] - 0.5).clamp(0.0, h - 1.0);
        let (x0, y0) = (fx as usize, fy as usize); // fx, fy ≥ 0: truncation is the floor
        let (x1, y1) = ((x0 + 1).min(w as usize - 1), (y0 + 1).min(h as usize - 1));
        let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
        let slot = self.depth_slot(z);
        let top = self.at_pixel(x0, y0, slot) * (1.0 - ax) + self.at_pixel(x1, y0, slot) * ax;
        let bottom = self.at_pixel(x0, y1, slot) * (1.0 - ax) + self.at_pixel(x1, y1, slot) * ax;
        Some(top * (1.0 - ay) + bottom * ay)
    }
}

/// Below this transmittance a shadow-map pixel counts as opaque (T = 0): it changes direct light
/// by under 1/255, the least step a display shows, and the walk stops sooner than at the beauty's
/// 1e-4 (which matches 3DGS viewers; no viewer draws these maps).
const OPAQUE_FOR_LIGHT: f32 = MIN_ALPHA;

/// Pixels of a tile.
const TILE_PIXELS: usize = (TILE * TILE) as usize;

/// The transmittance after each depth layer boundary `lo + (l + 1)·Δ` of every pixel of the tile
/// `(x0, y0, x1, y1)`, from its splats (front to back), into `out` (pixel by pixel, `layers` values
/// each). A map splat covers a few pixels of the light's view, so each is scattered to the pixel
/// centres within its reach box (outside it its alpha is below [`MIN_ALPHA`]) rather than every
/// pixel testing every splat. A pixel records its transmittance
/// at the boundaries its next contributor crosses (it is unchanged since its last one), stops at
/// T < [`OPAQUE_FOR_LIGHT`] (T = 0 from there), and the walk stops when every pixel has. Per
/// pixel, the same products in the same order as a pixel-by-pixel walk.
fn tile_transmittance_layers(
    splats: &[Splat],
    (x0, y0, x1, y1): (u32, u32, u32, u32),
    (lo, layer_depth): (f32, f32),
    layers: usize,
    out: &mut [f32],
) {
    let mut t = [1.0f32; TILE_PIXELS];
    // The layers each pixel has recorded so far.
    let mut recorded = [0u16; TILE_PIXELS];
    let mut alive = ((x1 - x0) * (y1 - y0)) as usize;
    // The boundaries crossed before the current splat (depths ascend along the list).
    let mut layer = 0usize;
    let mut boundary = lo + layer_depth;
    for s in splats {
        while layer < layers && s.depth >= boundary {
            layer += 1;
            boundary = lo + (layer + 1) as f32 * layer_depth;
        }
        // The pixel centres within the reach box, as `reaches` tests them (inclusive).
        let xa = centres_before(s.mean[0] - s.reach[0], true).max(x0);
        let ya = centres_before(s.mean[1] - s.reach[1], true).max(y0);
        let xb = centres_before(s.mean[0] + s.reach[0], false).min(x1);
        let yb = centres_before(s.mean[1] + s.reach[1], false).min(y1);
        for y in ya..yb {
            let row = ((y - y0) * TILE) as usize;
            for x in xa..xb {
                let p = row + (x - x0) as usize;
                if t[p] == 0.0 {
                    continue;
                }
                let power = splat_power(s, x as f32 + 0.5, y as f32 + 0.5);
                let Some((alpha, _)) = alpha_from_power(s, power) else { continue };
                let from = recorded[p] as usize;
                if from < layer {
                    out[p * layers + from..p * layers + layer].fill(t[p]);
                    recorded[p] = layer as u16;
                }
                t[p] *= 1.0 - alpha;
                if t[p] < OPAQUE_FOR_LIGHT {
                    t[p] = 0.0;
                    alive -= 1;
                }
            }
        }
        if alive == 0 {
            break;
        }
    }
    for y in y0..y1 {
        for x in x0..x1 {
            let p = ((y - y0) * TILE + (x - x0)) as usize;
            out[p * layers + recorded[p] as usize..(p + 1) * layers].fill(t[p]);
        }
    }
}

/// Bounding sphere of the centres (centre, radius including the largest Gaussian extent).
fn bounding_sphere(cloud: &Cloud) -> Option<([f32; 3], f32)> {
    let (lo, hi) = cloud.bounds()?;
    let c = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])];
    let r = cloud.positions.par_iter().with_min_len(16_384).map(|p| norm(sub(*p, c))).reduce(|| 0.0, f32::max);
    let max_scale =
        cloud.scales.par_iter().with_min_len(16_384).map(|s| s[0].max(s[1]).max(s[2])).reduce(|| 0.0, f32::max);
    Some((c, r + 3.0 * max_scale + 1e-4))
}

/// A unit vector not parallel to `d`, for the light camera's "up".
fn any_up(d: [f32; 3]) -> [f32; 3] {
    let a = [d[0].abs(), d[1].abs(), d[2].abs()];
    if a[2] < 0.9 {
        [0.0, 0.0, 1.0]
    } else if a[1] < 0.9 {
        [0.0, 1.0, 0.0]
    } else {
        [1.0, 0.0, 0.0]
    }
}

/// The views a light's transmittance map needs: one orthographic view for a directional light,
/// one perspective view for a point or spot light outside the cloud, a cube of six otherwise.
fn light_views(cloud: &Cloud, light: &Light, opts: &ShadowOptions) -> Result<Vec<Camera>, RenderError> {
    let Some((centre, radius)) = bounding_sphere(cloud) else { return Ok(Vec::new()) };
    let res = opts.resolution.clamp(16, 8192);
    match *light {
        Light::Directional { direction, .. } => {
            let d = normalize(direction)
                .ok_or_else(|| RenderError::Relight("directional light has a zero direction".into()))?;
            let eye =
                [centre[0] - d[0] * 2.0 * radius, centre[1] - d[1] * 2.0 * radius, centre[2] - d[2] * 2.0 * radius];
            let mut cam = Camera::orthographic(eye, centre, any_up(d), 2.0 * radius, res, res)?;
            cam.near = 0.0;
            Ok(vec![cam])
        }
        Light::Point { position, .. } | Light::Spot { position, .. } => {
            let dist = norm(sub(centre, position));
            if dist > 1.05 * radius {
                let half = (radius / dist).asin();
                let fov = (2.0 * half).to_degrees() * 1.05;
                if fov < 120.0 {
                    let to = normalize(sub(centre, position)).unwrap_or([0.0, 0.0, -1.0]);
                    let cam = Camera::perspective(position, centre, any_up(to), fov, res, res)?;
                    return Ok(vec![cam]);
                }
            }
            let face = (res / 2).max(16);
            let dirs = [
                [1.0, 0.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
            ];
            dirs.iter()
                .map(|d: &[f32; 3]| {
                    let target = [position[0] + d[0], position[1] + d[1], position[2] + d[2]];
                    let mut cam = Camera::perspective(position, target, any_up(*d), 91.0, face, face)?;
                    cam.near = 1e-4;
                    Ok(cam)
                })
                .collect()
        }
    }
}

/// T_{i,m}: the transmittance from each Gaussian towards `light`, read from a transmittance
/// map splatted from the light.
pub fn light_visibility(cloud: &Cloud, light: &Light, opts: &ShadowOptions) -> Result<Vec<f32>, RenderError> {
    light_visibility_cached(cloud, light, opts, &ShadowCache::default())
}

/// Transmittance maps kept between calls: a light's depth layers are rebuilt only when the
/// light, the shadow settings or the cloud (centres, scales, rotations, opacities) changed, so
/// the shadow catcher reuses relighting's maps and a cloud at rest reuses the last frame's.
#[derive(Default)]
pub struct ShadowCache {
    entries: Mutex<Vec<(u128, Arc<Vec<LayerMap>>)>>,
}

/// Maps kept at most (each is up to `resolution² × layers` floats a view).
const CACHED_LIGHTS: usize = 4;

impl std::fmt::Debug for ShadowCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self.entries.lock().map(|e| e.len()).unwrap_or(0);
        write!(f, "ShadowCache({n} lights)")
    }
}

/// A cache never makes two lightings differ.
impl PartialEq for ShadowCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl ShadowCache {
    /// How many lights' maps are held.
    pub fn len(&self) -> usize {
        self.entries.lock().map(|e| e.len()).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Builds (or finds) the maps of every light that eq. 12 will read a transmittance from, so
    /// that a caller can build them beside other work (the normals) before [`relight_cached`].
    pub fn prepare(&self, cloud: &Cloud, lights: &[Light], opts: &RelightOptions) -> Result<(), RenderError> {
        if opts.disable_shadows {
            return Ok(());
        }
        for light in lights.iter().filter(|l| light_casts_shadows(l)).take(CACHED_LIGHTS) {
            self.maps(cloud, light, &opts.shadows)?;
        }
        Ok(())
    }

    /// The maps of `light` over `cloud`, built unless held.
    fn maps(&self, cloud: &Cloud, light: &Light, opts: &ShadowOptions) -> Result<Arc<Vec<LayerMap>>, RenderError> {
        let key = fingerprint(cloud, light, opts);
        if let Some((_, maps)) = self.entries.lock().ok().and_then(|e| e.iter().find(|x| x.0 == key).cloned()) {
            return Ok(maps);
        }
        let layers = opts.layers.clamp(2, 256);
        let views = light_views(cloud, light, opts)?;
        let maps =
            Arc::new(views.into_iter().filter_map(|cam| LayerMap::build(cloud, cam, layers)).collect::<Vec<_>>());
        if let Ok(mut e) = self.entries.lock() {
            if e.len() >= CACHED_LIGHTS {
                e.remove(0);
            }
            e.push((key, maps.clone()));
        }
        Ok(maps)
    }
}

/// What a light's maps depend on, hashed (xxh3, 128 bits): the light, the settings and every
/// Gaussian's centre, scale, rotation and opacity, in parallel chunks (a few ms at 1M).
fn fingerprint(cloud: &Cloud, light: &Light, opts: &ShadowOptions) -> u128 {
    use xxhash_rust::xxh3::Xxh3;
    const CHUNK: usize = 65_536;
    let n = cloud.len();
    let chunks: Vec<u128> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let r = c * CHUNK..((c + 1) * CHUNK).min(n);
            let mut h = Xxh3::new();
            h.update(bytemuck::cast_slice(&cloud.positions[r.clone()]));
            h.update(bytemuck::cast_slice(cloud.scales.get(r.clone()).unwrap_or(&[])));
            h.update(bytemuck::cast_slice(cloud.rotations.get(r.clone()).unwrap_or(&[])));
            h.update(bytemuck::cast_slice(cloud.opacities.get(r).unwrap_or(&[])));
            h.digest128()
        })
        .collect();
    let mut h = Xxh3::new();
    h.update(&(n as u64).to_le_bytes());
    h.update(bytemuck::cast_slice(&chunks));
    h.update(format!("{light:?} {opts:?}").as_bytes());
    h.digest128()
}

/// As [`light_visibility`], with the maps from `cache`.
pub fn light_visibility_cached(
    cloud: &Cloud,
    light: &Light,
    opts: &ShadowOptions,
    cache: &ShadowCache,
) -> Result<Vec<f32>, RenderError> {
    let maps = cache.maps(cloud, light, opts)?;
    Ok((0..cloud.len()).into_par_iter().with_min_len(1024).map(|i| visibility_of(&maps, cloud, i, opts)).collect())
}

/// Gaussian `i`'s transmittance towards the light of `maps`, read `bias_scales` × its largest
/// scale closer to the light (1 outside every view).
fn visibility_of(maps: &[LayerMap], cloud: &Cloud, i: usize, opts: &ShadowOptions) -> f32 {
    let s = cloud.scales.get(i).copied().unwrap_or([0.0; 3]);
    let bias = opts.bias_scales * s[0].max(s[1]).max(s[2]);
    maps.iter().find_map(|m| m.lookup(cloud.positions[i], bias)).unwrap_or(1.0)
}

/// Unit vector perpendicular to `d` (used by tests and callers building light frames).
pub fn perpendicular(d: [f32; 3]) -> [f32; 3] {
    normalize(cross(d, any_up(d))).unwrap_or([1.0, 0.0, 0.0])
}

/// Transmittance towards `light` at arbitrary world points (the shadow catcher's ground), read
/// from the same maps as [`light_visibility`] with no self-shadowing bias; 1 outside every view.
pub fn transmittance_at(
    cloud: &Cloud,
    light: &Light,
    opts: &ShadowOptions,
    points: &[[f32; 3]],
) -> Result<Vec<f32>, RenderError> {
    transmittance_at_cached(cloud, light, opts, points, &ShadowCache::default())
}

/// As [`transmittance_at`], with the maps from `cache`.
pub fn transmittance_at_cached(
    cloud: &Cloud,
    light: &Light,
    opts: &ShadowOptions,
    points: &[[f32; 3]],
    cache: &ShadowCache,
) -> Result<Vec<f32>, RenderError> {
    if !light_casts_shadows(light) {
        return Ok(vec![1.0; points.len()]);
    }
    let maps = cache.maps(cloud, light, opts)?;
    Ok(points
        .par_iter()
        .with_min_len(4096)
        .map(|p| maps.iter().find_map(|m| m.lookup(*p, 0.0)).unwrap_or(1.0))
        .collect())
}

/// Unshadowed irradiance weight of `light` on a +Z-facing plane at `p`: max(n·l, 0) × the
/// light's mean colour·intensity × falloff (eq. 12's diffuse term without c0).
pub fn irradiance_on_ground(light: &Light, p: [f32; 3]) -> f32 {
    light_at(light, p).map_or(0.0, |(l, il, falloff)| l[2].max(0.0) * falloff * (il[0] + il[1] + il[2]) / 3.0)
}

#[cfg(test)]
mod tests {
    use super::super::raster::splat_alpha;
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The scatter walk against the plain one: every pixel of every tile walks the tile's whole
    /// list front to back, recording its transmittance at each boundary the next splat crosses.
    /// Small, large, overlapping, off-map and clipped splats, partial edge tiles; equal bit for bit.
    #[test]
    fn the_tile_walk_is_the_pixel_by_pixel_walk() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let n = 4000;
        let mut cloud = Cloud::with_capacity(n, 0);
        for i in 0..n {
            let big = if i % 50 == 0 { 8.0 } else { 1.0 };
            cloud.positions.push([
                rng.random_range(-1.2..1.2),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ]);
            cloud.scales.push([0, 1, 2].map(|_| big * rng.random_range(0.002..0.03)));
            cloud.rotations.push([0, 1, 2, 3].map(|_| rng.random_range(-1.0..1.0)));
            cloud.opacities.push(rng.random_range(0.0..1.0));
            cloud.sh_dc.push([0.5; 3]);
            cloud.material_ids.push(0);
            cloud.interior.push(false);
        }
        // 56 × 40 pixels: the last column and row of tiles are partial.
        let mut camera = Camera::orthographic([0.0, 0.0, 3.0], [0.0; 3], [0.0, 1.0, 0.0], 2.0, 56, 40).unwrap();
        camera.near = 0.0;
        let layers = 7;
        let (lo, layer_depth) = (2.0, 2.0 / layers as f32);
        let splats = project_all(&cloud, &camera, Colors::None);
        let bins = bin(&splats, &camera);
        let per_tile = TILE_PIXELS * layers;
        for tile in 0..(bins.tiles_x * bins.tiles_y) as usize {
            let local = bins.gather(&splats, tile);
            let rect = tile_pixels(&bins, &camera, tile);
            let mut got = vec![f32::NAN; per_tile];
            tile_transmittance_layers(&local, rect, (lo, layer_depth), layers, &mut got);
            let (x0, y0, x1, y1) = rect;
            for y in y0..y1 {
                for x in x0..x1 {
                    let mut want = Vec::with_capacity(layers);
                    let mut t = 1.0f32;
                    for s in &local {
                        while want.len() < layers && s.depth >= lo + (want.len() + 1) as f32 * layer_depth {
                            want.push(t);
                        }
                        if t == 0.0 {
                            continue;
                        }
                        if let Some((alpha, _)) = splat_alpha(s, x as f32 + 0.5, y as f32 + 0.5) {
                            t *= 1.0 - alpha;
                            if t < OPAQUE_FOR_LIGHT {
                                t = 0.0;
                            }
                        }
                    }
                    want.resize(layers, t);
                    let p = ((y - y0) * TILE + (x - x0)) as usize;
                    let got = &got[p * layers..(p + 1) * layers];
                    assert_eq!(got, &want[..], "tile {tile} pixel ({x}, {y})");
                }
            }
        }
        // The scene is not trivial: some pixels are opaque, some clear, some in between.
        let all = light_visibility(
            &cloud,
            &Light::Directional { direction: [0.0, 0.0, -1.0], color: [1.0; 3], intensity: 1.0, shadows: true },
            &ShadowOptions::default(),
        )
        .unwrap();
        assert!(
            all.iter().any(|&v| v < 0.05) && all.iter().any(|&v| v > 0.95) && all.iter().any(|&v| v > 0.2 && v < 0.8)
        );
    }
}
