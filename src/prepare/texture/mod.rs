//! Interior texture (paper §3.1.2): axis-aligned orthographic slices through the filled cloud,
//! an interior mask per slice, an inpainter that paints the masked region, SH DC of the
//! interior Gaussians from the inpainted slices (eq. 3; higher orders zero), then iterative
//! refinement over 40 slices per axis (low-strength re-inpainting + a few optimisation steps on
//! the interior SH DC against all 120 targets) until the slice loss converges.

mod external;
pub mod procedural;
mod propagate;

use rayon::prelude::*;

use crate::gaussians::sh::C0;
use crate::gaussians::Cloud;
use crate::render::{rasterize_and_backward, rasterize_only, Axis, Camera, RenderOptions};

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

/// Builds an inpainter from a method string: `propagate`, `procedural:<recipe>` (or just the
/// recipe name) or `external:<command>`.
pub fn inpainter_from_method(
    method: &str,
    seed: u64,
    bounds: ([f32; 3], [f32; 3]),
) -> Result<Box<dyn Inpainter>, AssetError> {
    if method == "propagate" {
        return Ok(Box::new(Propagate::default()));
    }
    if let Some(cmd) = method.strip_prefix("external:") {
        if cmd.trim().is_empty() {
            return Err(AssetError::invalid("texture method", "`external:` needs a command"));
        }
        return Ok(Box::new(External::new(cmd)));
    }
    let name = method.strip_prefix("procedural:").unwrap_or(method);
    match Recipe::parse(name) {
        Some(recipe) => Ok(Box::new(Procedural { recipe, seed, bounds })),
        None => Err(AssetError::invalid(
            "texture method",
            format!("`{method}`: expected propagate, external:CMD or procedural:<{}>", Recipe::NAMES),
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
    /// Refinement iterations at most (each: re-inpaint all slices, then `steps` updates).
    pub max_iterations: usize,
    pub steps: usize,
    pub refine_strength: f32,
    /// Stop when the loss changes by less than this fraction between iterations.
    pub tolerance: f32,
    pub learning_rate: f32,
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
            steps: 5,
            refine_strength: 0.1,
            tolerance: 0.01,
            learning_rate: 0.5,
            verbose: false,
        }
    }
}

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

/// Colours the interior Gaussians (`cloud.interior`) of a filled cloud.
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
    let n = opts.slices_per_axis.max(1);
    // Interior Gaussians have σ = half their spacing (fill::append_interior).
    let spacing = 2.0 * interior.iter().map(|&i| cloud.scales[i][0]).fold(0.0f32, f32::max);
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
    // Higher SH orders of interior Gaussians are zero (isotropic appearance).
    let rest = cloud.sh_rest_per_channel() * 3;
    for &i in &interior {
        cloud.sh_rest[i * rest..(i + 1) * rest].iter_mut().for_each(|v| *v = 0.0);
    }
    // Coarse initialisation: the X slices, inpainted at full strength, eq. 3.
    let trees = Trees {
        surface: NearestSurface::surface_of(cloud, spacing),
        interior: NearestSurface::interior_of(cloud, spacing),
        spacing,
    };
    let x_views: Vec<&SliceView> = views.iter().filter(|v| v.axis == 0).collect();
    let slices: Vec<Slice> = x_views.iter().map(|v| make_slice(cloud, v, &trees)).collect();
    let painted = inpainter.inpaint(&slices, &opts.prompt, 1.0)?;
    check_shapes(&inpainter.name(), &slices, &painted)?;
    for ((view, slice), image) in x_views.iter().zip(&slices).zip(&painted) {
        for &(i, px) in &view.members {
            let c = bilinear(image, slice.width, slice.height, px);
            cloud.sh_dc[i] = c.map(|v| (v - 0.5) / C0);
            report.coloured += 1;
        }
    }
    // Refinement over all three axes.
    let mut previous = f32::INFINITY;
    let mut adam = Adam::new(cloud.len(), opts.learning_rate);
    for iteration in 0..opts.max_iterations {
        let slices: Vec<Slice> = views.iter().map(|v| make_slice(cloud, v, &trees)).collect();
        let targets = inpainter.inpaint(&slices, &opts.prompt, opts.refine_strength)?;
        check_shapes(&inpainter.name(), &slices, &targets)?;
        let mut loss = 0.0;
        for _ in 0..opts.steps {
            let (l, grad) = slice_loss_and_gradient(cloud, &views, &slices, &targets)?;
            loss = l;
            adam.step(cloud, &interior, &grad);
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

/// The slice's image: the render of the cut for interior pixels and, around them, the colour of
/// the nearest surface Gaussian (the skin around a cross-section, which surface Gaussians seen
/// edge-on do not show in the render) within 1.5 interior spacings of the surface, else the render.
fn make_slice(cloud: &Cloud, view: &SliceView, trees: &Trees) -> Slice {
    let (surface, interior, spacing) = (&trees.surface, &trees.interior, trees.spacing);
    let rim = 1.5 * spacing;
    let cam = &view.camera;
    let image = rasterize_only(cloud, cam, &RenderOptions::default(), Some(&view.visible));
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
    let pixels: Vec<(bool, [f32; 3])> = world
        .par_iter()
        .zip(&image.pixels)
        .map(|(&x, p)| {
            let skin = surface.within(x, rim);
            let near_interior = interior.within(x, 0.75 * spacing).is_some();
            let off_skin = skin.is_none_or(|n| n.distance > 0.5 * spacing);
            let masked = near_interior && off_skin;
            match skin {
                Some(n) if !masked => (false, cloud.sh_dc[n.index].map(|v| (0.5 + C0 * v).clamp(0.0, 1.0))),
                _ => (masked, [p[0], p[1], p[2]]),
            }
        })
        .collect();
    let (mask, rgb) = pixels.into_iter().unzip();
    Slice { width: w, height: h, rgb, mask, world }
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

/// Mean squared error over the masked pixels of all slices, and its gradient w.r.t. SH DC.
fn slice_loss_and_gradient(
    cloud: &Cloud,
    views: &[SliceView],
    slices: &[Slice],
    targets: &[Vec<[f32; 3]>],
) -> Result<(f32, Vec<[f32; 3]>), AssetError> {
    let mut grad = vec![[0.0f32; 3]; cloud.len()];
    let masked: usize = slices.iter().map(|s| s.mask.iter().filter(|&&m| m).count()).sum();
    let norm = 1.0 / (3.0 * masked.max(1) as f32);
    let mut loss = 0.0f64;
    let opts = RenderOptions::default();
    for ((view, slice), target) in views.iter().zip(slices).zip(targets) {
        // One projection for both passes; only the masked pixels are composited.
        let d_dc =
            rasterize_and_backward(cloud, &view.camera, &opts, Some(&view.visible), Some(&slice.mask), |image| {
                let mut d_pixel = vec![[0.0f32; 4]; image.pixels.len()];
                for (i, p) in image.pixels.iter().enumerate() {
                    if slice.mask[i] {
                        for k in 0..3 {
                            let e = p[k] - target[i][k];
                            loss += (e * e * norm) as f64;
                            d_pixel[i][k] = 2.0 * e * norm;
                        }
                    }
                }
                d_pixel
            })
            .map_err(|e| AssetError::invalid("texture gradient", e.to_string()))?
            .d_dc;
        for (g, d) in grad.iter_mut().zip(&d_dc) {
            for k in 0..3 {
                g[k] += d[k];
            }
        }
    }
    Ok((loss as f32, grad))
}

/// Adam on the SH DC of the interior Gaussians only.
struct Adam {
    m: Vec<[f32; 3]>,
    v: Vec<[f32; 3]>,
    t: i32,
    lr: f32,
}

impl Adam {
    fn new(n: usize, lr: f32) -> Self {
        Self { m: vec![[0.0; 3]; n], v: vec![[0.0; 3]; n], t: 0, lr }
    }
    fn step(&mut self, cloud: &mut Cloud, interior: &[usize], grad: &[[f32; 3]]) {
        let (b1, b2, eps) = (0.9f32, 0.999f32, 1e-8f32);
        self.t += 1;
        let (c1, c2) = (1.0 - b1.powi(self.t), 1.0 - b2.powi(self.t));
        for &i in interior {
            for k in 0..3 {
                let g = grad[i][k];
                self.m[i][k] = b1 * self.m[i][k] + (1.0 - b1) * g;
                self.v[i][k] = b2 * self.v[i][k] + (1.0 - b2) * g * g;
                let step = self.lr * (self.m[i][k] / c1) / ((self.v[i][k] / c2).sqrt() + eps);
                cloud.sh_dc[i][k] -= step;
            }
        }
    }
}
