//! Opacity-only refinement of a capture fill (paper §3.1.1): the new interior Gaussians must not
//! change how the capture looks. The original capture is rendered from views on a sphere around
//! it, the filled cloud from the same views, and only the logit opacities of the new Gaussians
//! are fitted (Adam) to the L2 image difference; the captured Gaussians stay fixed. New Gaussians
//! that end below ε_α are pruned. Hidden interior Gaussians get no gradient (the front-to-back
//! compositing never reaches them), so the interior stays filled.

use super::AssetError;
use crate::gaussians::Cloud;
use crate::render::raster::{composite_reaches, project_some, Colors, TILE};
use crate::render::{rasterize_and_backward, rasterize_only, Camera, Image, RenderOptions};

/// Parameters of the refinement.
#[derive(Debug, Clone, Copy)]
pub struct RefineOptions {
    /// Gradient steps at most (0: no refinement, pruning only).
    pub steps: usize,
    /// New Gaussians with opacity below this are removed (ε_α).
    pub prune_alpha: f32,
    /// Orthographic views on a Fibonacci sphere around the capture.
    pub views: usize,
    /// Square render size in pixels.
    pub resolution: u32,
    /// Adam step size on logit opacity (each step moves a logit by about this much).
    pub learning_rate: f32,
    /// Stop once a step lowers the loss by less than this fraction.
    pub tolerance: f32,
    /// Print the loss per step.
    pub verbose: bool,
}

/// Defaults: 30 steps, ε_α = 0.01, 8 views of 128², Adam step 0.5, 10⁻³ relative tolerance.
impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            steps: 30,
            prune_alpha: 0.01,
            views: 8,
            resolution: 128,
            learning_rate: 0.5,
            tolerance: 1e-3,
            verbose: false,
        }
    }
}

/// What the refinement did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RefineReport {
    /// Render loss before the first step and after each step.
    pub losses: Vec<f32>,
    /// The loss of the kept opacities (the lowest seen, so never above `losses[0]`).
    pub final_loss: f32,
    /// Every new Gaussian was hidden in every view before the first step (no pixel's
    /// compositing reached one), so the filled cloud rendered the capture exactly: `losses` is
    /// `[0.0]`, the exact step-0 loss, and no target was rendered.
    pub fill_hidden: bool,
    pub pruned: usize,
}

/// Logit opacities are kept inside this band so that σ'(x) never vanishes entirely.
const LOGIT_LIMIT: f32 = 6.0;
/// Convergence needs this many steps in a row that improve the loss by less than the tolerance
/// (a saturated sigmoid makes the first steps small).
const PATIENCE: usize = 3;

/// Refines the opacities of Gaussians `first_new..` of `cloud` against `original` (the capture
/// before filling: `cloud[..first_new]` must be the same Gaussians), then prunes the new ones
/// below `opts.prune_alpha`.
pub fn refine_interior_opacity(
    original: &Cloud,
    cloud: &mut Cloud,
    first_new: usize,
    opts: &RefineOptions,
) -> Result<RefineReport, AssetError> {
    let mut report = RefineReport::default();
    if !(0.0..1.0).contains(&opts.prune_alpha) {
        return Err(AssetError::invalid("--prune-alpha", format!("{} is not in [0, 1)", opts.prune_alpha)));
    }
    if first_new > cloud.len() || original.len() != first_new {
        return Err(AssetError::invalid(
            "opacity refinement",
            format!("{} original Gaussians but the new ones start at {first_new}", original.len()),
        ));
    }
    if first_new < cloud.len() && opts.steps > 0 {
        let cameras = views_around(original, opts.views.max(1), opts.resolution.max(16))?;
        fit_opacities(original, cloud, first_new, &cameras, opts, &mut report)?;
    }
    report.pruned = prune_new(cloud, first_new, opts.prune_alpha);
    Ok(report)
}

/// Orthographic cameras on a Fibonacci sphere, each framing the capture's bounding sphere.
pub fn views_around(cloud: &Cloud, views: usize, resolution: u32) -> Result<Vec<Camera>, AssetError> {
    let (lo, hi) = cloud.bounds().ok_or_else(|| AssetError::invalid("opacity refinement", "the capture is empty"))?;
    let centre: [f32; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
    let radius = 0.5 * (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f32>().sqrt();
    let radius = if radius > 0.0 { radius } else { 1.0 };
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..views)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f32 + 1.0) / views as f32;
            let rho = (1.0 - z * z).max(0.0).sqrt();
            let phi = i as f32 * golden;
            let dir = [rho * phi.cos(), rho * phi.sin(), z];
            let position: [f32; 3] = std::array::from_fn(|k| centre[k] + 3.0 * radius * dir[k]);
            let up = if dir[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [0.0, 1.0, 0.0] };
            Camera::orthographic(position, centre, up, 2.2 * radius, resolution, resolution)
                .map_err(|e| AssetError::invalid("opacity refinement", e.to_string()))
        })
        .collect()
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

fn logit(a: f32) -> f32 {
    let a = a.clamp(sigmoid(-LOGIT_LIMIT), sigmoid(LOGIT_LIMIT));
    (a / (1.0 - a)).ln()
}

/// One view's share of the mean squared RGBA difference over all pixels of all views (`scale` =
/// 1 / all pixels), and its gradient per pixel; pixels `mask` leaves out add nothing.
fn view_loss_and_gradient(render: &Image, target: &Image, scale: f32, mask: &[bool]) -> (f64, Vec<[f32; 4]>) {
    let mut loss = 0.0f64;
    let grad = render
        .pixels
        .iter()
        .zip(&target.pixels)
        .zip(mask)
        .map(|((a, b), &wanted)| {
            if !wanted {
                return [0.0; 4];
            }
            std::array::from_fn(|c| {
                let d = a[c] - b[c];
                loss += (d * d * scale) as f64;
                2.0 * d * scale
            })
        })
        .collect();
    (loss, grad)
}

/// What one view of the fit has to draw: the pixels of every tile a new Gaussian can reach at
/// any opacity, and the Gaussians that cover one of those tiles. Everywhere else the filled cloud
/// draws exactly the capture (the same splats in the same order), so loss and gradient are 0
/// there and leaving those pixels and Gaussians out changes no number; at 1M splats with a thin
/// fill this was 240 projections of the whole cloud.
struct ViewFocus {
    mask: Vec<bool>,
    only: Vec<u32>,
    /// No pixel's compositing reaches a new Gaussian at the current opacities, so this view of
    /// the filled cloud is the capture's bit for bit ([`composite_reaches`]).
    hidden: bool,
}

fn view_focus(cloud: &Cloud, first_new: usize, camera: &Camera) -> ViewFocus {
    let (tiles_x, tiles_y) = (camera.width.div_ceil(TILE), camera.height.div_ceil(TILE));
    let mut reached = vec![false; (tiles_x * tiles_y) as usize];
    // The new Gaussians' reach is largest at full opacity.
    let mut new = Cloud::with_capacity(cloud.len() - first_new, cloud.sh_degree);
    for i in first_new..cloud.len() {
        new.push_from(cloud, i);
    }
    new.opacities.iter_mut().for_each(|a| *a = 1.0);
    let covers = |t: [u32; 4]| (t[1]..t[3]).flat_map(move |y| (t[0]..t[2]).map(move |x| (y * tiles_x + x) as usize));
    for s in project_some(&new, camera, Colors::None, None) {
        covers(s.tiles).for_each(|t| reached[t] = true);
    }
    // One projection of the whole cloud serves both the hidden test and the focus.
    let splats = project_some(cloud, camera, Colors::None, None);
    let hidden = !composite_reaches(&splats, camera, |s| s.index as usize >= first_new);
    let mut only: Vec<u32> = splats
        .iter()
        .filter(|s| (s.index as usize) < first_new && covers(s.tiles).any(|t| reached[t]))
        .map(|s| s.index)
        .collect();
    only.extend(first_new as u32..cloud.len() as u32);
    let w = camera.width as usize;
    let mask = (0..w * camera.height as usize)
        .map(|p| reached[(p / w) / TILE as usize * tiles_x as usize + (p % w) / TILE as usize])
        .collect();
    ViewFocus { mask, only, hidden }
}

/// Fits the new Gaussians' opacities, or stops at once when every one is hidden in every view.
fn fit_opacities(
    original: &Cloud,
    cloud: &mut Cloud,
    first_new: usize,
    cameras: &[Camera],
    opts: &RefineOptions,
    report: &mut RefineReport,
) -> Result<(), AssetError> {
    let focus: Vec<ViewFocus> = cameras.iter().map(|c| view_focus(cloud, first_new, c)).collect();
    if focus.iter().all(|f| f.hidden) {
        // Each view then draws the capture's pixels bit for bit, so step 0's loss and every
        // gradient are 0 and the opacities stay: what the full step 0 would find, without the
        // targets and the backward pass.
        if opts.verbose {
            log::info!("opacity refinement step 0: loss 0 (every new Gaussian is hidden in every view)");
        }
        report.losses.push(0.0);
        report.final_loss = 0.0;
        report.fill_hidden = true;
        return Ok(());
    }
    fit_against_targets(original, cloud, first_new, cameras, &focus, opts, report)
}

/// The fit itself: the capture's targets in every view's focus, then Adam on the new logit
/// opacities until converged (see [`RefineOptions`]), keeping the lowest-loss opacities.
fn fit_against_targets(
    original: &Cloud,
    cloud: &mut Cloud,
    first_new: usize,
    cameras: &[Camera],
    focus: &[ViewFocus],
    opts: &RefineOptions,
    report: &mut RefineReport,
) -> Result<(), AssetError> {
    let render_opts = RenderOptions::default();
    // The loss reads the target only where the focus mask is set, and there the capture's
    // Gaussians that the focus keeps draw exactly what all of them would.
    let targets: Vec<Image> = cameras
        .iter()
        .zip(focus)
        .map(|(c, f)| {
            let kept = f.only.partition_point(|&i| (i as usize) < first_new);
            rasterize_only(original, c, &render_opts, Some(&f.only[..kept]))
        })
        .collect();
    let n_new = cloud.len() - first_new;
    let mut logits: Vec<f32> = cloud.opacities[first_new..].iter().map(|&a| logit(a)).collect();
    let mut m = vec![0.0f32; n_new];
    let mut v = vec![0.0f32; n_new];
    let (beta1, beta2, eps) = (0.9f32, 0.999f32, 1e-8f32);
    let mut best = (f32::INFINITY, cloud.opacities[first_new..].to_vec());
    let mut small_steps = 0;
    let pixels: usize = targets.iter().map(|t| t.pixels.len()).sum();
    let scale = 1.0 / pixels.max(1) as f32;
    for step in 0..=opts.steps {
        // Render, loss and backward per view through one projection (the last step's backward is
        // wasted, which costs less than projecting every view twice).
        let mut loss = 0.0f64;
        let mut d_logit = vec![0.0f32; n_new];
        for ((camera, target), focus) in cameras.iter().zip(&targets).zip(focus) {
            let (only, mask) = (Some(focus.only.as_slice()), Some(focus.mask.as_slice()));
            let d_opacity = rasterize_and_backward(cloud, camera, &render_opts, only, mask, |image| {
                let (l, g) = view_loss_and_gradient(image, target, scale, &focus.mask);
                loss += l;
                g
            })
            .map_err(|e| AssetError::invalid("opacity refinement", e.to_string()))?
            .d_opacity;
            for (d, (&g, x)) in d_logit.iter_mut().zip(d_opacity[first_new..].iter().zip(&logits)) {
                // σ'(x) of the logit, not of the stored opacity (1.0 for fresh fills, σ' = 0).
                let a = sigmoid(*x);
                *d += g * a * (1.0 - a);
            }
        }
        let loss = loss as f32;
        if opts.verbose {
            log::info!("opacity refinement step {step}: loss {loss:.6e}");
        }
        report.losses.push(loss);
        let previous = best.0;
        if loss < best.0 {
            best = (loss, cloud.opacities[first_new..].to_vec());
        }
        if step > 0 && previous.is_finite() && (previous - loss) <= opts.tolerance * previous {
            small_steps += 1;
        } else {
            small_steps = 0;
        }
        let converged = small_steps >= PATIENCE;
        if step == opts.steps || loss <= f32::EPSILON || converged {
            break;
        }
        // Every new Gaussian hidden (or clipped): no step can change any render.
        if d_logit.iter().all(|&g| g == 0.0) {
            break;
        }
        let t = (step + 1) as i32;
        let (c1, c2) = (1.0 - beta1.powi(t), 1.0 - beta2.powi(t));
        for i in 0..n_new {
            let g = d_logit[i];
            m[i] = beta1 * m[i] + (1.0 - beta1) * g;
            v[i] = beta2 * v[i] + (1.0 - beta2) * g * g;
            if g != 0.0 || m[i] != 0.0 {
                let update = opts.learning_rate * (m[i] / c1) / ((v[i] / c2).sqrt() + eps);
                logits[i] = (logits[i] - update).clamp(-LOGIT_LIMIT, LOGIT_LIMIT);
                cloud.opacities[first_new + i] = sigmoid(logits[i]);
            }
        }
    }
    cloud.opacities[first_new..].copy_from_slice(&best.1);
    report.final_loss = best.0;
    Ok(())
}

/// Removes the Gaussians at or after `first_new` whose opacity is below `threshold`; the ones
/// before stay untouched. Returns how many were removed.
pub fn prune_new(cloud: &mut Cloud, first_new: usize, threshold: f32) -> usize {
    let keep: Vec<bool> = (0..cloud.len()).map(|i| i < first_new || cloud.opacities[i] >= threshold).collect();
    let removed = keep.iter().filter(|&&k| !k).count();
    if removed == 0 {
        return 0;
    }
    let rest = cloud.sh_rest_per_channel() * 3;
    let mut w = first_new;
    for r in first_new..cloud.len() {
        if !keep[r] {
            continue;
        }
        cloud.positions[w] = cloud.positions[r];
        cloud.scales[w] = cloud.scales[r];
        cloud.rotations[w] = cloud.rotations[r];
        cloud.opacities[w] = cloud.opacities[r];
        cloud.sh_dc[w] = cloud.sh_dc[r];
        cloud.sh_rest.copy_within(r * rest..(r + 1) * rest, w * rest);
        cloud.material_ids[w] = cloud.material_ids[r];
        cloud.interior[w] = cloud.interior[r];
        if let Some(n) = cloud.normals.as_mut() {
            n[w] = n[r];
        }
        for extra in &mut cloud.extras {
            if let Some(&v) = extra.values.get(r) {
                extra.values[w] = v;
            }
        }
        w += 1;
    }
    cloud.positions.truncate(w);
    cloud.scales.truncate(w);
    cloud.rotations.truncate(w);
    cloud.opacities.truncate(w);
    cloud.sh_dc.truncate(w);
    cloud.sh_rest.truncate(w * rest);
    cloud.material_ids.truncate(w);
    cloud.interior.truncate(w);
    if let Some(n) = cloud.normals.as_mut() {
        n.truncate(w);
    }
    for extra in &mut cloud.extras {
        extra.values.truncate(w);
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::mesh::norm;
    use crate::prepare::fill::tests::sphere_capture;
    use crate::prepare::fill::{append_interior, splat_interior, SplatFillOptions};
    use crate::render::rasterize;

    #[test]
    fn refinement_lowers_the_loss_prunes_spurious_fill_and_keeps_the_interior() {
        let (r, cell) = (0.5, 0.04);
        let original = sphere_capture(r, 0.02);
        let fill = splat_interior(&original, &SplatFillOptions::with_cell(cell)).unwrap();
        let mut cloud = original.clone();
        let first = cloud.len();
        // The true fill plus spurious "interior" Gaussians outside the capture, which the
        // renders of the original do not show: refinement must fade them and pruning drop them.
        let spurious: Vec<[f32; 3]> = (0..24)
            .map(|i| {
                let a = i as f32 * std::f32::consts::TAU / 24.0;
                [0.8 * a.cos(), 0.8 * a.sin(), 0.1 * (i % 3) as f32 - 0.1]
            })
            .collect();
        let mut points = fill.interior.clone();
        points.extend(&spurious);
        append_interior(&mut cloud, &points, cell);
        let opts = RefineOptions { verbose: true, ..RefineOptions::default() };
        let report = refine_interior_opacity(&original, &mut cloud, first, &opts).unwrap();
        assert!(report.losses.len() >= 2);
        assert!(report.final_loss <= report.losses[0]);
        assert!(report.final_loss < 0.2 * report.losses[0], "losses {:?}", report.losses);
        // The captured Gaussians are untouched.
        assert_eq!(cloud.positions[..first], original.positions[..]);
        assert_eq!(cloud.opacities[..first], original.opacities[..]);
        // Every spurious Gaussian is gone and nothing new outside the capture remains.
        assert_eq!(report.pruned, spurious.len(), "pruned {}", report.pruned);
        assert!(cloud.positions[first..].iter().all(|&p| norm(p) < r));
        // Hidden interior Gaussians keep their opacity: no holes deeper than two cells.
        let g = fill.grid;
        let kept: std::collections::HashSet<[i64; 3]> = cloud.positions[first..]
            .iter()
            .zip(&cloud.opacities[first..])
            .filter(|(_, &a)| a > 0.9)
            .map(|(&p, _)| g.cell_of(p))
            .collect();
        let mut deep = 0;
        for k in 0..g.n[2] {
            for j in 0..g.n[1] {
                for i in 0..g.n[0] {
                    let c = g.center(i, j, k);
                    if norm(c) < r - 2.0 * cell {
                        deep += 1;
                        assert!(kept.contains(&[i as i64, j as i64, k as i64]), "hole at {c:?}");
                    }
                }
            }
        }
        assert!(deep > 500, "{deep} deep cells");
    }

    /// The focused view (the new Gaussians' tiles only) gives the full view's loss and new
    /// opacity gradients bit for bit, and draws less when the fill is small; so does the target
    /// drawn from the focus alone, on the pixels the loss reads.
    #[test]
    fn a_focused_view_gives_the_full_views_loss_and_gradients() {
        let original = sphere_capture(0.5, 0.02);
        let mut cloud = original.clone();
        let first = cloud.len();
        append_interior(&mut cloud, &[[0.1, 0.0, 0.0], [0.0, 0.2, 0.1], [0.7, 0.0, 0.0]], 0.04);
        cloud.opacities[first..].copy_from_slice(&[0.3, 0.8, 0.5]);
        let opts = RenderOptions::default();
        for camera in views_around(&original, 4, 128).unwrap() {
            let target = rasterize(&original, &camera, &opts);
            let focus = view_focus(&cloud, first, &camera);
            let drawn = focus.mask.iter().filter(|&&m| m).count();
            assert!(
                focus.only.len() < cloud.len() && drawn > 0,
                "{} of {}, {drawn} pixels",
                focus.only.len(),
                cloud.len()
            );
            let all = vec![true; focus.mask.len()];
            let mut losses = [0.0f64; 2];
            let full = rasterize_and_backward(&cloud, &camera, &opts, None, None, |image| {
                let (l, g) = view_loss_and_gradient(image, &target, 1e-3, &all);
                losses[0] = l;
                g
            })
            .unwrap();
            let focused =
                rasterize_and_backward(&cloud, &camera, &opts, Some(&focus.only), Some(&focus.mask), |image| {
                    let (l, g) = view_loss_and_gradient(image, &target, 1e-3, &focus.mask);
                    losses[1] = l;
                    g
                })
                .unwrap();
            assert!(losses[0] > 0.0);
            assert_eq!(losses[0], losses[1]);
            assert_eq!(full.d_opacity[first..], focused.d_opacity[first..]);
            // The target drawn from the focus's capture Gaussians only is the full target on
            // every pixel the loss reads.
            let kept = focus.only.partition_point(|&i| (i as usize) < first);
            let focused_target = rasterize_only(&original, &camera, &opts, Some(&focus.only[..kept]));
            let masked = |img: &Image| -> Vec<[f32; 4]> {
                img.pixels.iter().zip(&focus.mask).filter(|(_, &m)| m).map(|(p, _)| *p).collect()
            };
            assert_eq!(masked(&target), masked(&focused_target));
            assert_ne!(target.pixels, focused_target.pixels, "the focus left nothing out of this view");
        }
    }

    /// An opaque sphere capture with three fill Gaussians well inside it, and its views.
    fn opaque_sphere_with_a_deep_fill() -> (Cloud, Cloud, usize, Vec<Camera>) {
        let mut original = sphere_capture(0.5, 0.01);
        original.opacities.iter_mut().for_each(|a| *a = 1.0);
        let mut cloud = original.clone();
        let first = cloud.len();
        append_interior(&mut cloud, &[[0.0; 3], [0.1, 0.0, 0.0], [0.0, -0.15, 0.1]], 0.04);
        let opts = RefineOptions::default();
        let cameras = views_around(&original, opts.views, opts.resolution).unwrap();
        (original, cloud, first, cameras)
    }

    fn fill_hidden(cloud: &Cloud, first_new: usize, cameras: &[Camera]) -> bool {
        cameras.iter().all(|c| view_focus(cloud, first_new, c).hidden)
    }

    /// A fill hidden in every view takes the early exit: the opacities stay, the report says
    /// so, and the full fit (targets, render, backward) finds the same loss 0 and the same
    /// opacities. Hidden means exactly that: every view of the filled cloud is the capture's.
    #[test]
    fn a_hidden_fill_stops_before_the_targets_with_the_full_fits_result() {
        let (original, cloud, first, cameras) = opaque_sphere_with_a_deep_fill();
        assert!(fill_hidden(&cloud, first, &cameras));
        let render_opts = RenderOptions::default();
        for camera in &cameras {
            assert_eq!(
                rasterize(&cloud, camera, &render_opts).pixels,
                rasterize(&original, camera, &render_opts).pixels
            );
        }
        let opts = RefineOptions::default();
        let mut fast = cloud.clone();
        let report = refine_interior_opacity(&original, &mut fast, first, &opts).unwrap();
        assert!(report.fill_hidden);
        assert_eq!((report.losses.as_slice(), report.final_loss, report.pruned), ([0.0f32].as_slice(), 0.0, 0));
        let mut full = cloud.clone();
        let mut full_report = RefineReport::default();
        let focus: Vec<ViewFocus> = cameras.iter().map(|c| view_focus(&full, first, c)).collect();
        fit_against_targets(&original, &mut full, first, &cameras, &focus, &opts, &mut full_report).unwrap();
        assert_eq!((full_report.losses, full_report.final_loss), (report.losses, report.final_loss));
        assert_eq!(fast.opacities, cloud.opacities);
        assert_eq!(full.opacities, cloud.opacities);
    }

    /// Two fill Gaussians outside the capture are seen: no early exit, and the fit fades and
    /// prunes them while the hidden ones keep their full opacity.
    #[test]
    fn a_visible_fill_gaussian_is_refined_and_pruned() {
        let (original, mut cloud, first, cameras) = opaque_sphere_with_a_deep_fill();
        let hidden = cloud.positions[first..].to_vec();
        append_interior(&mut cloud, &[[0.8, 0.0, 0.0], [-0.1, 0.8, 0.2]], 0.1);
        assert!(!fill_hidden(&cloud, first, &cameras));
        let report = refine_interior_opacity(&original, &mut cloud, first, &RefineOptions::default()).unwrap();
        assert!(!report.fill_hidden);
        assert!(report.losses[0] > 0.0 && report.final_loss < 0.01 * report.losses[0], "{:?}", report.losses);
        assert_eq!(report.pruned, 2, "{report:?}");
        assert_eq!(cloud.positions[first..], hidden[..]);
        assert!(cloud.opacities[first..].iter().all(|&a| a == 1.0));
    }

    #[test]
    fn pruning_removes_only_new_gaussians_below_the_threshold() {
        let mut cloud = sphere_capture(0.5, 0.1);
        let first = cloud.len();
        cloud.opacities[0] = 0.001; // an original below ε_α stays
        let extra: Vec<f32> = (0..first).map(|i| i as f32).collect();
        cloud.extras.push(crate::gaussians::ExtraAttribute { name: "f_trainer".into(), values: extra });
        let points: Vec<[f32; 3]> = (0..10).map(|i| [0.02 * i as f32, 0.0, 0.0]).collect();
        append_interior(&mut cloud, &points, 0.05);
        let alphas = [0.5, 0.004, 0.01, 0.009, 1.0, 0.0, 0.2, 0.0099, 0.03, 0.011];
        cloud.opacities[first..].copy_from_slice(&alphas);
        let before = cloud.clone();
        let removed = prune_new(&mut cloud, first, 0.01);
        assert_eq!(removed, 4);
        cloud.validate().unwrap();
        assert_eq!(cloud.positions[..first], before.positions[..first]);
        assert_eq!(cloud.opacities[0], 0.001);
        let expect: Vec<([f32; 3], f32)> = points.iter().copied().zip(alphas).filter(|&(_, a)| a >= 0.01).collect();
        let got: Vec<([f32; 3], f32)> =
            cloud.positions[first..].iter().copied().zip(cloud.opacities[first..].iter().copied()).collect();
        assert_eq!(got, expect);
        // Per-Gaussian extras stay aligned: originals keep theirs, kept new ones carry 0.
        assert_eq!(cloud.extras[0].values[..first], before.extras[0].values[..first]);
        assert!(cloud.extras[0].values[first..].iter().all(|&v| v == 0.0));
        // Bad thresholds are errors, not silent removal of everything.
        let opts = RefineOptions { prune_alpha: f32::NAN, ..RefineOptions::default() };
        assert!(refine_interior_opacity(&before.clone(), &mut before.clone(), before.len(), &opts).is_err());
    }
}
