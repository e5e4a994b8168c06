//! The texture fit as a linear least-squares problem. For fixed positions, shapes and opacities
//! a rendered slice pixel is `Σ_k w_k c_k + base`: `w_k = α_k T_k` is the compositing weight of
//! the k-th Gaussian it sees and `base` the fixed part (surface Gaussians, background). The
//! weights are recorded once per slice ([`SliceModel::build`], one forward pass), after which a
//! slice render is a sparse matrix-vector product and the colour fit is solved directly by
//! conjugate gradients on the normal equations ([`LinearSlices::solve`], CGLS) instead of by
//! gradient steps through the rasteriser.

use rayon::prelude::*;

use crate::gaussians::Cloud;
use crate::render::camera::Camera;
use crate::render::raster::{bin, composite, for_each_pixel, project_some, Colors};

/// Compositing weights below this are left out of the texture fit: they are the Gaussians deep
/// behind a cut that a pixel barely sees (the transmittance in front of them is a few 10⁻³), a
/// good part of all weights, and each colour they would add is below the 8-bit step.
pub(super) const MIN_WEIGHT: f32 = 1e-3;

/// What a slice pixel is to the fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Row {
    /// Not rendered (its colour comes from elsewhere, e.g. the skin around a cut).
    Skip,
    /// Rendered, but outside the loss (context for the inpainter).
    Context,
    /// Rendered and in the loss (the slice's interior mask).
    Masked,
}

/// One slice's rendered pixels as an affine map of the unknown colours (CSR rows).
pub(super) struct SliceModel {
    /// Image pixel of each row.
    pub pixels: Vec<u32>,
    /// Whether each row is in the loss.
    pub masked: Vec<bool>,
    offsets: Vec<u32>,
    unknowns: Vec<u32>,
    weights: Vec<f32>,
    /// Colour from everything that is not an unknown: fixed Gaussians and the background.
    base: Vec<[f32; 3]>,
}

impl SliceModel {
    /// Records the compositing weights of every pixel `rows` does not skip, with the same
    /// projection, binning, cut-offs and early termination as `rasterize_only(.., only)`.
    /// `unknown_of[i]` is Gaussian i's unknown index, `u32::MAX` for a fixed Gaussian. Unknowns
    /// whose weight in a pixel is below `min_weight` are left out of it (0 keeps every one, and
    /// the model then reproduces the rasteriser exactly).
    pub fn build(
        cloud: &Cloud,
        camera: &Camera,
        only: &[u32],
        rows: &[Row],
        unknown_of: &[u32],
        background: [f32; 3],
        min_weight: f32,
    ) -> SliceModel {
        let splats = project_some(cloud, camera, Colors::Sh { max_degree: 3 }, Some(only));
        let bins = bin(&splats, camera);
        let width = camera.width as usize;
        let mut model = SliceModel {
            pixels: Vec::new(),
            masked: Vec::new(),
            offsets: vec![0],
            unknowns: Vec::new(),
            weights: Vec::new(),
            base: Vec::new(),
        };
        let wanted = |x: u32, y: u32| rows.get(y as usize * width + x as usize).is_some_and(|&r| r != Row::Skip);
        for t in 0..(bins.tiles_x * bins.tiles_y) as usize {
            for_each_pixel(&splats, &bins, camera, t, wanted, |x, y, block| {
                let mut base = [0.0f32; 3];
                let t_acc = composite(block, x as f32 + 0.5, y as f32 + 0.5, |s, alpha, t_acc| {
                    let w = alpha * t_acc;
                    match unknown_of.get(s.index as usize) {
                        Some(&u) if u != u32::MAX => {
                            if w >= min_weight {
                                model.unknowns.push(u);
                                model.weights.push(w);
                            }
                        }
                        _ => (0..3).for_each(|ch| base[ch] += s.color[ch] * w),
                    }
                });
                let pixel = y as usize * width + x as usize;
                model.pixels.push(pixel as u32);
                model.masked.push(rows[pixel] == Row::Masked);
                model.base.push(std::array::from_fn(|ch| base[ch] + t_acc * background[ch]));
                model.offsets.push(model.unknowns.len() as u32);
            });
        }
        model
    }

    fn row(&self, r: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let (a, b) = (self.offsets[r] as usize, self.offsets[r + 1] as usize);
        self.unknowns[a..b].iter().zip(&self.weights[a..b]).map(|(&u, &w)| (u as usize, w))
    }

    /// The rendered colour of every row for the unknown colours `x`.
    pub fn render(&self, x: &[[f32; 3]]) -> Vec<[f32; 3]> {
        (0..self.pixels.len())
            .map(|r| {
                let mut c = self.base[r];
                for (u, w) in self.row(r) {
                    (0..3).for_each(|ch| c[ch] += w * x[u][ch]);
                }
                c
            })
            .collect()
    }

    /// Number of recorded weights (memory and work per product).
    pub fn entries(&self) -> usize {
        self.weights.len()
    }
}

/// Every slice's model over one set of unknowns, with the Jacobi scaling of the normal equations.
pub(super) struct LinearSlices {
    pub models: Vec<SliceModel>,
    unknowns: usize,
    /// 1 / √(diagonal of AᵀA) over the masked rows; 0 for unknowns no masked pixel sees.
    scale: Vec<f32>,
}

/// Per-channel sums.
type Rgb64 = [f64; 3];

fn add3(a: Rgb64, b: Rgb64) -> Rgb64 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

impl LinearSlices {
    pub fn new(models: Vec<SliceModel>, unknowns: usize) -> LinearSlices {
        let diag = models
            .par_iter()
            .fold(
                || vec![0.0f64; unknowns],
                |mut d, m| {
                    for r in (0..m.pixels.len()).filter(|&r| m.masked[r]) {
                        for (u, w) in m.row(r) {
                            d[u] += (w * w) as f64;
                        }
                    }
                    d
                },
            )
            .reduce(|| vec![0.0f64; unknowns], add_vec);
        let scale = diag.iter().map(|&d| if d > 1e-12 { (1.0 / d.sqrt()) as f32 } else { 0.0 }).collect();
        LinearSlices { models, unknowns, scale }
    }

    /// A·(S p) over the masked rows of every slice (S: the Jacobi scaling).
    fn forward(&self, p: &[[f32; 3]]) -> Vec<Vec<[f32; 3]>> {
        self.models
            .par_iter()
            .map(|m| {
                (0..m.pixels.len())
                    .filter(|&r| m.masked[r])
                    .map(|r| {
                        let mut q = [0.0f32; 3];
                        for (u, w) in m.row(r) {
                            let ws = w * self.scale[u];
                            (0..3).for_each(|ch| q[ch] += ws * p[u][ch]);
                        }
                        q
                    })
                    .collect()
            })
            .collect()
    }

    /// S·Aᵀ·r for residuals `r` over the masked rows (as [`Self::forward`] orders them).
    fn adjoint(&self, r: &[Vec<[f32; 3]>]) -> Vec<[f32; 3]> {
        let sums = self
            .models
            .par_iter()
            .zip(r)
            .fold(
                || vec![[0.0f64; 3]; self.unknowns],
                |mut g, (m, res)| {
                    for (row, e) in (0..m.pixels.len()).filter(|&k| m.masked[k]).zip(res) {
                        for (u, w) in m.row(row) {
                            (0..3).for_each(|ch| g[u][ch] += (w * e[ch]) as f64);
                        }
                    }
                    g
                },
            )
            .reduce(
                || vec![[0.0f64; 3]; self.unknowns],
                |mut a, b| {
                    a.iter_mut().zip(b).for_each(|(x, y)| *x = add3(*x, y));
                    a
                },
            );
        sums.iter().zip(&self.scale).map(|(g, &s)| g.map(|v| (v * s as f64) as f32)).collect()
    }

    /// Masked residuals `target − render(x)` per slice; `targets[k]` is slice k's whole image.
    fn residuals(&self, x: &[[f32; 3]], targets: &[Vec<[f32; 3]>]) -> Vec<Vec<[f32; 3]>> {
        self.models
            .par_iter()
            .zip(targets)
            .map(|(m, t)| {
                (0..m.pixels.len())
                    .filter(|&r| m.masked[r])
                    .map(|r| {
                        let mut c = m.base[r];
                        for (u, w) in m.row(r) {
                            (0..3).for_each(|ch| c[ch] += w * x[u][ch]);
                        }
                        let want = t.get(m.pixels[r] as usize).copied().unwrap_or(c);
                        std::array::from_fn(|ch| want[ch] - c[ch])
                    })
                    .collect()
            })
            .collect()
    }

    /// Minimises Σ over masked pixels of ‖render(x) − target‖² from the current `x` by at most
    /// `iterations` preconditioned CGLS steps per channel, stopping once a step lowers the sum
    /// of squares by less than `tolerance` of it (so a start that is already good costs few
    /// steps), then clamps the colours to [0, 1] (the rasteriser clamps negative colours, so
    /// the linear model holds only there). Returns the sum of squared residuals at the end.
    pub fn solve(&self, x: &mut [[f32; 3]], targets: &[Vec<[f32; 3]>], iterations: usize, tolerance: f32) -> f64 {
        let mut r = self.residuals(x, targets);
        let mut g = self.adjoint(&r);
        let mut p = g.clone();
        let mut gamma = norms(&g);
        let mut sse: f64 = r.iter().flatten().map(|e| e.iter().map(|&v| (v * v) as f64).sum::<f64>()).sum();
        for _ in 0..iterations {
            if gamma.iter().all(|&v| v == 0.0) {
                break;
            }
            let q = self.forward(&p);
            let delta = q.iter().flatten().fold([0.0f64; 3], |a, v| add3(a, v.map(|c| (c * c) as f64)));
            let alpha: [f32; 3] =
                std::array::from_fn(|ch| if delta[ch] > 0.0 { (gamma[ch] / delta[ch]) as f32 } else { 0.0 });
            // CGLS lowers ‖r‖² by α γ per channel.
            let gain: f64 = (0..3).map(|ch| alpha[ch] as f64 * gamma[ch]).sum();
            for (u, (xu, pu)) in x.iter_mut().zip(&p).enumerate() {
                (0..3).for_each(|ch| xu[ch] += alpha[ch] * self.scale[u] * pu[ch]);
            }
            r.iter_mut().zip(&q).for_each(|(rs, qs)| {
                rs.iter_mut().zip(qs).for_each(|(e, d)| (0..3).for_each(|ch| e[ch] -= alpha[ch] * d[ch]))
            });
            sse -= gain;
            if gain <= tolerance as f64 * sse.max(f64::MIN_POSITIVE) {
                break;
            }
            g = self.adjoint(&r);
            let next = norms(&g);
            let beta: [f32; 3] =
                std::array::from_fn(|ch| if gamma[ch] > 0.0 { (next[ch] / gamma[ch]) as f32 } else { 0.0 });
            p.iter_mut().zip(&g).for_each(|(pu, gu)| (0..3).for_each(|ch| pu[ch] = gu[ch] + beta[ch] * pu[ch]));
            gamma = next;
        }
        x.iter_mut().for_each(|c| *c = c.map(|v| v.clamp(0.0, 1.0)));
        self.residuals(x, targets).iter().flatten().map(|e| e.iter().map(|&v| (v * v) as f64).sum::<f64>()).sum()
    }
}

fn norms(g: &[[f32; 3]]) -> Rgb64 {
    g.iter().fold([0.0f64; 3], |a, v| add3(a, v.map(|c| (c * c) as f64)))
}

fn add_vec(mut a: Vec<f64>, b: Vec<f64>) -> Vec<f64> {
    a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaussians::sh::C0;
    use crate::render::{rasterize_only, Axis, RenderOptions};

    /// A small random cloud in the unit cube, every other Gaussian an unknown.
    fn cloud() -> Cloud {
        let mut c = Cloud::with_capacity(400, 0);
        let mut h = 12345u64;
        let mut rnd = || {
            h ^= h << 13;
            h ^= h >> 7;
            h ^= h << 17;
            (h % 10_000) as f32 / 10_000.0
        };
        for _ in 0..400 {
            let p = [rnd(), rnd(), rnd()];
            let dc = [rnd(), rnd(), rnd()].map(|v| (v - 0.5) / C0);
            let sigma = 0.04 + 0.03 * rnd();
            c.positions.push(p);
            c.scales.push([sigma; 3]);
            c.rotations.push([1.0, 0.0, 0.0, 0.0]);
            c.opacities.push(0.3 + 0.6 * rnd());
            c.sh_dc.push(dc);
            c.material_ids.push(0);
            c.interior.push(false);
        }
        c
    }

    /// The recorded weights reproduce the rasteriser's render of the same slab exactly.
    #[test]
    fn the_model_reproduces_the_rasteriser() {
        let c = cloud();
        let camera = Camera::ortho_slice(Axis::Z, 0.3, true, [0.0; 3], [1.0; 3], 40.0).unwrap();
        let only: Vec<u32> = (0..c.len() as u32).filter(|&i| c.positions[i as usize][2] > 0.25).collect();
        let n = (camera.width * camera.height) as usize;
        let rows: Vec<Row> = (0..n).map(|i| if i % 3 == 0 { Row::Context } else { Row::Masked }).collect();
        let unknown_of: Vec<u32> = (0..c.len() as u32).map(|i| if i % 2 == 0 { i / 2 } else { u32::MAX }).collect();
        let model = SliceModel::build(&c, &camera, &only, &rows, &unknown_of, [0.0; 3], 0.0);
        assert_eq!(model.pixels.len(), n);
        assert!(model.entries() > n, "{} weights", model.entries());
        let x: Vec<[f32; 3]> = (0..c.len()).step_by(2).map(|i| c.sh_dc[i].map(|v| 0.5 + C0 * v)).collect();
        let image = rasterize_only(&c, &camera, &RenderOptions::default(), Some(&only));
        for (r, got) in model.render(&x).iter().enumerate() {
            let want = image.pixels[model.pixels[r] as usize];
            for ch in 0..3 {
                assert!(
                    (got[ch] - want[ch]).abs() < 1e-5,
                    "pixel {} channel {ch}: {got:?} vs {want:?}",
                    model.pixels[r]
                );
            }
        }
        // Leaving out the smallest weights (as texturing does) changes no pixel by more than the
        // weight it leaves out, and keeps fewer weights.
        let cut = SliceModel::build(&c, &camera, &only, &rows, &unknown_of, [0.0; 3], MIN_WEIGHT);
        assert!(cut.entries() < model.entries());
        let worst = model
            .render(&x)
            .iter()
            .zip(cut.render(&x))
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max))
            .fold(0.0, f32::max);
        let dropped = (0..model.pixels.len())
            .map(|r| model.row(r).map(|(_, w)| w).filter(|&w| w < MIN_WEIGHT).sum::<f32>())
            .fold(0.0, f32::max);
        assert!(worst <= dropped + 1e-6 && dropped < 0.05, "worst change {worst}, most weight left out {dropped}");
    }

    /// CGLS reaches the least-squares colours: targets rendered from known colours are matched
    /// from a grey start, to far below what the grey start gives.
    #[test]
    fn the_solver_recovers_colours_that_explain_the_targets() {
        let c = cloud();
        let unknown_of: Vec<u32> = (0..c.len() as u32).collect();
        let truth: Vec<[f32; 3]> = c.sh_dc.iter().map(|d| d.map(|v| 0.5 + C0 * v)).collect();
        let mut models = Vec::new();
        let mut targets = Vec::new();
        for (k, axis) in [Axis::X, Axis::Y, Axis::Z].into_iter().enumerate() {
            for cut in [0.2f32, 0.5, 0.8] {
                let camera = Camera::ortho_slice(axis, cut, true, [0.0; 3], [1.0; 3], 30.0).unwrap();
                let only: Vec<u32> = (0..c.len() as u32).filter(|&i| c.positions[i as usize][k] > cut - 0.05).collect();
                let n = (camera.width * camera.height) as usize;
                let image = rasterize_only(&c, &camera, &RenderOptions::default(), Some(&only));
                targets.push(image.pixels.iter().map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>());
                models.push(SliceModel::build(&c, &camera, &only, &vec![Row::Masked; n], &unknown_of, [0.0; 3], 0.0));
            }
        }
        let slices = LinearSlices::new(models, c.len());
        let mut x = vec![[0.5f32; 3]; c.len()];
        let start = slices.solve(&mut x.clone(), &targets, 0, 0.0);
        let end = slices.solve(&mut x, &targets, 200, 1e-6);
        assert!(end < 1e-4 * start, "loss {start} → {end}");
        // Gaussians that dominate some pixel get their own colour back.
        let seen: Vec<usize> = (0..c.len()).filter(|&i| slices.scale[i] > 0.0 && slices.scale[i] < 1.0).collect();
        let close = seen.iter().filter(|&&i| (0..3).all(|ch| (x[i][ch] - truth[i][ch]).abs() < 0.02)).count();
        assert!(close > seen.len() * 8 / 10, "{close} of {} recovered", seen.len());
    }
}
