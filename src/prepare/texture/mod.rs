//! Interior texture (paper §3.1.2): axis-aligned orthographic slices through the filled cloud,
//! an interior mask per slice, an inpainter that paints the masked region, SH DC of the
//! interior Gaussians from the inpainted slices (eq. 3; higher orders zero), then iterative
//! refinement over 40 slices per axis (low-strength re-inpainting + a least-squares fit of the
//! interior SH DC to all 120 targets) until the slice loss converges.

mod exemplar;
mod external;
mod linear;
pub mod procedural;
mod propagate;

use rayon::prelude::*;

use crate::gaussians::sh::C0;
use crate::gaussians::Cloud;
use crate::render::{Axis, Camera};
use linear::{LinearSlices, Row, SliceModel, MIN_WEIGHT};

pub use exemplar::Exemplar;
pub use external::External;
pub use procedural::Recipe;
pub use propagate::Propagate;

use super::nearest::NearestSurface;
use super::AssetError;

/// One slice handed to an inpainter.
pub struct Slice {
    pub width: u32,
    pub height: u32,
    /// Linear RGB render of the cut (row-major, top row first).
    pub rgb: Vec<[f32; 3]>,
    /// True where the inpainter should paint (the object's interior on the cut plane).
    pub mask: Vec<bool>,
    /// World position of each pixel centre on the cut plane.
    pub world: Vec<[f32; 3]>,
}

/// Paints the masked pixels of each slice; `strength` is the denoising strength of a
/// generative inpainter (1 for the first pass, 0.1 for refinement, as in the paper).
pub trait Inpainter {
    fn name(&self) -> String;
    fn inpaint(&mut self, slices: &[Slice], prompt: &str, strength: f32) -> Result<Vec<Vec<[f32; 3]>>, AssetError>;
}

/// Paints the recipe evaluated at each masked pixel's world position.
pub struct Procedural {
    pub recipe: Recipe,
    pub seed: u64,
    pub bounds: ([f32; 3], [f32; 3]),
}

impl Inpainter for Procedural {
    fn name(&self) -> String {
        format!("procedural:{:?}", self.recipe).to_lowercase()
    }
    fn inpaint(&mut self, slices: &[Slice], _prompt: &str, _strength: f32) -> Result<Vec<Vec<[f32; 3]>>, AssetError> {
        let (lo, hi) = self.bounds;
        Ok(slices
            .par_iter()
            .map(|s| {
                (0..s.rgb.len())
                    .map(|i| {
                        if s.mask[i] {
                            procedural::color(self.recipe, self.seed, s.world[i], lo, hi)
                        } else {
                            s.rgb[i]
                        }
                    })
                    .collect()
            })
            .collect())
    }
}

/// Builds an inpainter for `cloud` (its bounds place the procedural recipes, its surface
/// Gaussians are the `exemplar` source) from a method string: `propagate`, `exemplar`,
/// `exemplar:<image>`, `procedural:<recipe>` (or just the recipe name) or `external:<command>`.
pub fn inpainter_from_method(method: &str, seed: u64, cloud: &Cloud) -> Result<Box<dyn Inpainter>, AssetError> {
    if method == "propagate" {
        return Ok(Box::new(Propagate::default()));
    }
    if method == "exemplar" {
        return Ok(Box::new(Exemplar::from_surface(cloud, seed)));
    }
    if let Some(image) = method.strip_prefix("exemplar:") {
        if image.trim().is_empty() {
            return Err(AssetError::invalid("texture method", "`exemplar:` needs an image path"));
        }
        return Ok(Box::new(Exemplar::from_image(std::path::Path::new(image.trim()), seed)));
    }
    if let Some(cmd) = method.strip_prefix("external:") {
        if cmd.trim().is_empty() {
            return Err(AssetError::invalid("texture method", "`external:` needs a command"));
        }
        return Ok(Box::new(External::new(cmd)));
    }
    let bounds = cloud.bounds().ok_or_else(|| AssetError::invalid("texture", "empty cloud"))?;
    let name = method.strip_prefix("procedural:").unwrap_or(method);
    match Recipe::parse(name) {
        Some(recipe) => Ok(Box::new(Procedural { recipe, seed, bounds })),
        None => Err(AssetError::invalid(
            "texture method",
            format!("`{method}`: expected propagate, exemplar[:IMAGE], external:CMD or procedural:<{}>", Recipe::NAMES),
        )),
    }
}

/// Slicing and refinement settings.
#[derive(Debug, Clone)]
pub struct TextureOptions {
    pub slices_per_axis: usize,
    /// Longest image side in pixels.
    pub resolution: u32,
    pub prompt: String,
    /// Refinement iterations at most (each: re-inpaint all slices, then one least-squares fit).
    pub max_iterations: usize,
    /// Conjugate-gradient iterations at most per least-squares fit (it stops earlier once an
    /// iteration lowers the slice loss by less than [`CG_TOLERANCE`] of it).
    pub steps: usize,
    pub refine_strength: f32,
    /// Stop when the loss changes by less than this fraction between iterations.
    pub tolerance: f32,
    /// Print the slice loss per iteration.
    pub verbose: bool,
}

impl Default for TextureOptions {
    fn default() -> Self {
        Self {
            slices_per_axis: 40,
            resolution: 96,
            prompt: String::new(),
            max_iterations: 5,
            steps: 40,
            refine_strength: 0.1,
            tolerance: 0.01,
            verbose: false,
        }
    }
}

/// The fit stops once a conjugate-gradient iteration lowers the loss by less than this fraction
/// of it: the remaining steps change the slices by far less than the 8-bit step.
pub const CG_TOLERANCE: f32 = 1e-3;

/// What texturing did.
#[derive(Debug, Clone, Default)]
pub struct TextureReport {
    /// Mean squared slice error after each refinement iteration.
    pub losses: Vec<f32>,
    pub coloured: usize,
}

struct SliceView {
    axis: usize,
    cut: f32,
    camera: Camera,
    /// Interior Gaussians whose centres lie within half a slab of the cut, and their pixel.
    members: Vec<(usize, [f32; 2])>,
    /// Every Gaussian whose centre lies from one spacing before the cut to
    /// [`SLAB_DEPTH_SPACINGS`] behind it (ascending): all that the slice's interior pixels see.
    visible: Vec<u32>,
}

/// How deep behind a cut the slice renders look. The interior grid (σ = ½ spacing, opaque)
/// leaves a transmittance of at most ~0.16 per layer, so 8 layers leave < 10⁻⁵: farther
/// Gaussians cannot change an interior pixel, and skipping them makes a slice render cost a
/// slab's Gaussians instead of the whole cloud's.
const SLAB_DEPTH_SPACINGS: f32 = 8.0;

/// The slices on all three axes through the cloud's bounds, `n` per axis.
fn slice_views(
    cloud: &Cloud,
    interior: &[usize],
    n: usize,
    ppm: f32,
    spacing: f32,
) -> Result<Vec<SliceView>, AssetError> {
    let (lo, hi) = cloud.bounds().ok_or_else(|| AssetError::invalid("texture", "empty cloud"))?;
    let mut views = Vec::with_capacity(3 * n);
    for axis in 0..3 {
        let slab = (hi[axis] - lo[axis]) / n as f32;
        for s in 0..n {
            let cut = lo[axis] + (s as f32 + 0.5) * slab;
            let camera = Camera::ortho_slice([Axis::X, Axis::Y, Axis::Z][axis], cut, true, lo, hi, ppm)
                .map_err(|e| AssetError::invalid("texture slice", e.to_string()))?;
            // Every interior Gaussian belongs to its nearest slice on each axis.
            let members = interior
                .iter()
                .filter(|&&i| {
                    let x = ((cloud.positions[i][axis] - lo[axis]) / slab.max(f32::MIN_POSITIVE)).floor();
                    (x.max(0.0) as usize).min(n - 1) == s
                })
                .map(|&i| (i, camera.project(camera.to_camera(cloud.positions[i]))))
                .collect();
            let (near, far) = (cut - spacing, cut + SLAB_DEPTH_SPACINGS * spacing);
            let visible = (0..cloud.len() as u32)
                .filter(|&i| (near..=far).contains(&cloud.positions[i as usize][axis]))
                .collect();
            views.push(SliceView { axis, cut, camera, members, visible });
        }
    }
    Ok(views)
}

/// Colours the interior Gaussians (`cloud.interior`) of a filled cloud.
///
/// Positions, shapes and opacities do not change while texturing, so every slice render is a
/// fixed linear map of the interior colours: the maps are recorded once ([`linear`]), slice
/// images come from them instead of the rasteriser, and each refinement iteration solves the
/// colour fit to its targets exactly (least squares by conjugate gradients) where gradient
/// steps through the rasteriser only approached it.
pub fn texture_interior(
    cloud: &mut Cloud,
    inpainter: &mut dyn Inpainter,
    opts: &TextureOptions,
) -> Result<TextureReport, AssetError> {
    let interior: Vec<usize> = (0..cloud.len()).filter(|&i| cloud.interior[i]).collect();
    let mut report = TextureReport::default();
    if interior.is_empty() {
        return Ok(report);
    }
    let (lo, hi) = cloud.bounds().ok_or_else(|| AssetError::invalid("texture", "empty cloud"))?;
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max).max(1e-6);
    let ppm = opts.resolution as f32 / extent;
    // Interior Gaussians have σ = half their spacing (fill::append_interior).
    let spacing = 2.0 * interior.iter().map(|&i| cloud.scales[i][0]).fold(0.0f32, f32::max);
    let views = slice_views(cloud, &interior, opts.slices_per_axis.max(1), ppm, spacing)?;
    // Higher SH orders of interior Gaussians are zero (isotropic appearance).
    let rest = cloud.sh_rest_per_channel() * 3;
    for &i in &interior {
        cloud.sh_rest[i * rest..(i + 1) * rest].iter_mut().for_each(|v| *v = 0.0);
    }
    let trees = Trees {
        surface: NearestSurface::surface_of(cloud, spacing),
        interior: NearestSurface::interior_of(cloud, spacing),
        spacing,
    };
    let mut unknown_of = vec![u32::MAX; cloud.len()];
    for (u, &i) in interior.iter().enumerate() {
        unknown_of[i] = u as u32;
    }
    let (frames, models): (Vec<SliceFrame>, Vec<SliceModel>) = views
        .par_iter()
        .map(|v| {
            let (frame, rows) = slice_frame(cloud, v, &trees);
            let model = SliceModel::build(cloud, &v.camera, &v.visible, &rows, &unknown_of, [0.0; 3], MIN_WEIGHT);
            (frame, model)
        })
        .unzip();
    let linear = LinearSlices::new(models, interior.len());
    if opts.verbose {
        let entries: usize = linear.models.iter().map(SliceModel::entries).sum();
        log::info!("texture: {} slices, {entries} compositing weights", views.len());
    }
    let colours_of = |cloud: &Cloud| -> Vec<[f32; 3]> {
        interior.iter().map(|&i| cloud.sh_dc[i].map(|v| (0.5 + C0 * v).max(0.0))).collect()
    };
    // Coarse initialisation: the X slices, inpainted at full strength, eq. 3.
    let x = colours_of(cloud);
    let x_slices: Vec<usize> = (0..views.len()).filter(|&k| views[k].axis == 0).collect();
    let slices: Vec<Slice> = x_slices.iter().map(|&k| frames[k].slice(&linear.models[k], &x)).collect();
    let painted = inpainter.inpaint(&slices, &opts.prompt, 1.0)?;
    check_shapes(&inpainter.name(), &slices, &painted)?;
    for ((&k, slice), image) in x_slices.iter().zip(&slices).zip(&painted) {
        for &(i, px) in &views[k].members {
            let c = bilinear(image, slice.width, slice.height, px);
            cloud.sh_dc[i] = c.map(|v| (v - 0.5) / C0);
            report.coloured += 1;
        }
    }
    // Refinement over all three axes.
    let masked: usize = frames.iter().map(|f| f.mask.iter().filter(|&&m| m).count()).sum();
    let norm = 1.0 / (3.0 * masked.max(1) as f64);
    let mut x = colours_of(cloud);
    let mut previous = f32::INFINITY;
    for iteration in 0..opts.max_iterations {
        let slices: Vec<Slice> = frames.iter().zip(&linear.models).map(|(f, m)| f.slice(m, &x)).collect();
        let targets = inpainter.inpaint(&slices, &opts.prompt, opts.refine_strength)?;
        check_shapes(&inpainter.name(), &slices, &targets)?;
        let loss = (linear.solve(&mut x, &targets, opts.steps, CG_TOLERANCE) * norm) as f32;
        for (&i, c) in interior.iter().zip(&x) {
            cloud.sh_dc[i] = c.map(|v| (v - 0.5) / C0);
        }
        report.losses.push(loss);
        if opts.verbose {
            log::info!("texture: iteration {} slice loss {loss:.6}", iteration + 1);
        }
        // (The first iteration has nothing to compare with: ∞ − loss ≤ tol·∞ would hold.)
        if previous.is_finite() && (previous - loss).abs() <= opts.tolerance * previous.max(1e-12) {
            break;
        }
        previous = loss;
    }
    Ok(report)
}

fn check_shapes(name: &str, slices: &[Slice], images: &[Vec<[f32; 3]>]) -> Result<(), AssetError> {
    if images.len() != slices.len() || images.iter().zip(slices).any(|(im, s)| im.len() != s.rgb.len()) {
        return Err(AssetError::Inpaint {
            inpainter: name.into(),
            message: "returned images of the wrong size".into(),
        });
    }
    Ok(())
}

struct Trees {
    surface: NearestSurface,
    interior: NearestSurface,
    spacing: f32,
}

/// What a slice shows that the interior colours cannot change: its size, mask, the world
/// point of each pixel and the skin colours around the cut.
struct SliceFrame {
    width: u32,
    height: u32,
    mask: Vec<bool>,
    world: Vec<[f32; 3]>,
    /// The nearest surface Gaussian's colour where the slice shows the skin; `None` where it
    /// shows the render.
    skin: Vec<Option<[f32; 3]>>,
}

impl SliceFrame {
    /// The slice's image for interior colours `x`: the skin, and the render elsewhere.
    fn slice(&self, model: &SliceModel, x: &[[f32; 3]]) -> Slice {
        let mut rgb: Vec<[f32; 3]> = self.skin.iter().map(|s| s.unwrap_or([0.0; 3])).collect();
        for (&pixel, c) in model.pixels.iter().zip(model.render(x)) {
            rgb[pixel as usize] = c;
        }
        Slice { width: self.width, height: self.height, rgb, mask: self.mask.clone(), world: self.world.clone() }
    }
}

/// The slice's frame and which pixels are rendered: interior pixels (the mask) are the render
/// of the cut and, around them, pixels within 1.5 interior spacings of the surface show the
/// colour of the nearest surface Gaussian (the skin around a cross-section, which surface
/// Gaussians seen edge-on do not show in the render); the rest show the render.
fn slice_frame(cloud: &Cloud, view: &SliceView, trees: &Trees) -> (SliceFrame, Vec<Row>) {
    let (surface, interior, spacing) = (&trees.surface, &trees.interior, trees.spacing);
    let rim = 1.5 * spacing;
    let cam = &view.camera;
    let (w, h) = (cam.width, cam.height);
    // Pixel → world on the cut plane, by inverting the projection's affine map.
    let origin = cam.project(cam.to_camera([0.0; 3]));
    let (u, v) = ((view.axis + 1) % 3, (view.axis + 2) % 3);
    let mut eu = [0.0; 3];
    eu[u] = 1.0;
    let mut ev = [0.0; 3];
    ev[v] = 1.0;
    let pu = cam.project(cam.to_camera(eu));
    let pv = cam.project(cam.to_camera(ev));
    let (a, b, c, d) = (pu[0] - origin[0], pv[0] - origin[0], pu[1] - origin[1], pv[1] - origin[1]);
    let det = a * d - b * c;
    let mut world = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f32 + 0.5 - origin[0], y as f32 + 0.5 - origin[1]);
            let (su, sv) = if det != 0.0 { ((d * dx - b * dy) / det, (a * dy - c * dx) / det) } else { (0.0, 0.0) };
            let mut p = [0.0; 3];
            p[view.axis] = view.cut;
            p[u] = su;
            p[v] = sv;
            world.push(p);
        }
    }
    // Mask: cut-plane points near an interior Gaussian and not on the skin (nearer than half an
    // interior spacing to a surface Gaussian). Every query is bounded by `rim`, so deep pixels
    // (no surface point near) cost a few tree nodes, not a walk over the whole surface.
    let pixels: Vec<(Row, Option<[f32; 3]>)> = world
        .par_iter()
        .map(|&x| {
            let skin = surface.within(x, rim);
            let near_interior = interior.within(x, 0.75 * spacing).is_some();
            let off_skin = skin.is_none_or(|n| n.distance > 0.5 * spacing);
            let masked = near_interior && off_skin;
            match skin {
                Some(n) if !masked => (Row::Skip, Some(cloud.sh_dc[n.index].map(|v| (0.5 + C0 * v).clamp(0.0, 1.0)))),
                _ => (if masked { Row::Masked } else { Row::Context }, None),
            }
        })
        .collect();
    let (rows, skin): (Vec<Row>, Vec<Option<[f32; 3]>>) = pixels.into_iter().unzip();
    let mask = rows.iter().map(|&r| r == Row::Masked).collect();
    (SliceFrame { width: w, height: h, mask, world, skin }, rows)
}

fn bilinear(image: &[[f32; 3]], w: u32, h: u32, p: [f32; 2]) -> [f32; 3] {
    let x = (p[0] - 0.5).clamp(0.0, (w - 1) as f32);
    let y = (p[1] - 0.5).clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |x: u32, y: u32| image[(y * w + x) as usize];
    let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
    std::array::from_fn(|k| {
        let top = a[k] + (b[k] - a[k]) * fx;
        let bottom = c[k] + (d[k] - c[k]) * fx;
        top + (bottom - top) * fy
    })
}
