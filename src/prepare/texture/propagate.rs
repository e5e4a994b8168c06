//! `propagate`: surface colours diffused inward — per slice, the masked region is the harmonic
//! (Laplace) fill of the colours on its border, by red-black successive over-relaxation (SOR),
//! which converges in O(side) sweeps where Jacobi needs O(side²).

use rayon::prelude::*;

use super::{Inpainter, Slice};
use crate::prepare::AssetError;

/// A slice's mask and the fill computed for it.
type Fill = (Vec<bool>, Vec<[f32; 3]>);

#[derive(Debug, Clone)]
pub struct Propagate {
    /// Sweeps at most; a fill stops earlier once no pixel moves by more than [`TOLERANCE`].
    pub iterations: usize,
    /// The last fill of each slice position, the start of the next pass.
    previous: Vec<Option<Fill>>,
}

impl Default for Propagate {
    fn default() -> Self {
        Self { iterations: 400, previous: Vec::new() }
    }
}

/// Convergence: the largest change of any channel in one sweep.
const TOLERANCE: f32 = 1e-5;

impl Inpainter for Propagate {
    fn name(&self) -> String {
        "propagate".into()
    }
    /// The harmonic fill does not depend on the strength. Refinement passes (strength < 1) start
    /// the sweeps where they can from this slice's previous fill (its border, the skin, is the
    /// same, so few sweeps are left), else from the slice's current masked pixels, which the
    /// coarse pass has brought close; the coarse pass starts from the border mean.
    fn inpaint(&mut self, slices: &[Slice], _prompt: &str, strength: f32) -> Result<Vec<Vec<[f32; 3]>>, AssetError> {
        let previous = std::mem::take(&mut self.previous);
        let filled: Vec<Vec<[f32; 3]>> = slices
            .par_iter()
            .enumerate()
            .map(|(k, s)| {
                let cached = previous.get(k).and_then(|p| p.as_ref()).filter(|(mask, _)| *mask == s.mask);
                match cached {
                    Some((_, fill)) if strength < 1.0 => {
                        let start: Vec<[f32; 3]> =
                            (0..s.rgb.len()).map(|i| if s.mask[i] { fill[i] } else { s.rgb[i] }).collect();
                        diffuse(
                            &Slice { rgb: start, mask: s.mask.clone(), world: Vec::new(), ..*s },
                            self.iterations,
                            true,
                        )
                    }
                    _ => diffuse(s, self.iterations, strength < 1.0),
                }
            })
            .collect();
        self.previous = slices.iter().zip(&filled).map(|(s, f)| Some((s.mask.clone(), f.clone()))).collect();
        Ok(filled)
    }
}

fn diffuse(s: &Slice, iterations: usize, warm: bool) -> Vec<[f32; 3]> {
    let mut img = s.rgb.clone();
    // A mask without a border has nothing to propagate.
    if warm || start_from_border_mean(s, &mut img) {
        sor(s, &mut img, iterations);
    }
    img
}

/// Sets every masked pixel to the mean colour of the unmasked pixels next to the mask; false
/// when the mask has no such border.
fn start_from_border_mean(s: &Slice, img: &mut [[f32; 3]]) -> bool {
    let (w, h) = (s.width as usize, s.height as usize);
    // Start from the mean of the border colours so few iterations suffice.
    let mut sum = [0.0f64; 3];
    let mut count = 0usize;
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if !s.mask[i] {
                continue;
            }
            for (nx, ny) in neighbours(x, y, w, h) {
                let j = ny * w + nx;
                if !s.mask[j] {
                    for k in 0..3 {
                        sum[k] += s.rgb[j][k] as f64;
                    }
                    count += 1;
                }
            }
        }
    }
    if count == 0 {
        return false;
    }
    let mean = sum.map(|v| (v / count as f64) as f32);
    for i in 0..img.len() {
        if s.mask[i] {
            img[i] = mean;
        }
    }
    true
}

/// Red-black SOR sweeps of the masked pixels towards the harmonic fill.
fn sor(s: &Slice, img: &mut [[f32; 3]], iterations: usize) {
    let (w, h) = (s.width as usize, s.height as usize);
    if !s.mask.iter().any(|&m| m) {
        return;
    }
    // The masked pixels in sweep order (red, then black) with their neighbours, listed once:
    // the sweeps then touch only the mask, without bounds tests per pixel and sweep.
    let mut cells: Vec<(u32, [u32; 4], u8)> = Vec::new();
    for colour in 0..2 {
        for y in 0..h {
            for x in ((y + colour) % 2..w).step_by(2) {
                let i = y * w + x;
                if s.mask[i] {
                    let mut nb = [0u32; 4];
                    let mut n = 0u8;
                    for (nx, ny) in neighbours(x, y, w, h) {
                        nb[n as usize] = (ny * w + nx) as u32;
                        n += 1;
                    }
                    cells.push((i as u32, nb, n));
                }
            }
        }
    }
    // The optimal SOR factor for the Laplacian on a square of this side.
    let side = w.max(h).max(2) as f32;
    let omega = 2.0 / (1.0 + (std::f32::consts::PI / side).sin());
    for _ in 0..iterations {
        let mut largest = 0.0f32;
        for &(i, nb, n) in &cells {
            let mut acc = [0.0f32; 3];
            for &j in &nb[..n as usize] {
                let c = img[j as usize];
                for k in 0..3 {
                    acc[k] += c[k];
                }
            }
            let pixel = &mut img[i as usize];
            for k in 0..3 {
                let change = omega * (acc[k] / n as f32 - pixel[k]);
                pixel[k] += change;
                largest = largest.max(change.abs());
            }
        }
        if largest < TOLERANCE {
            break;
        }
    }
}

fn neighbours(x: usize, y: usize, w: usize, h: usize) -> impl Iterator<Item = (usize, usize)> {
    let mut out = [(usize::MAX, usize::MAX); 4];
    if x > 0 {
        out[0] = (x - 1, y);
    }
    if x + 1 < w {
        out[1] = (x + 1, y);
    }
    if y > 0 {
        out[2] = (x, y - 1);
    }
    if y + 1 < h {
        out[3] = (x, y + 1);
    }
    out.into_iter().filter(|p| p.0 != usize::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear border colour has a linear harmonic fill: the result must be that plane (400
    /// Jacobi sweeps from the mean, as before, were still 0.041 off on this 56-pixel disc).
    #[test]
    fn fills_a_disc_with_the_harmonic_extension_of_its_border() {
        let (w, h) = (64usize, 64usize);
        let plane = |x: usize, y: usize| [0.2 + 0.01 * x as f32, 0.9 - 0.012 * y as f32, 0.5];
        let mut rgb = Vec::new();
        let mut mask = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let inside = (x as f32 - 31.5).powi(2) + (y as f32 - 31.5).powi(2) < 28.0f32.powi(2);
                mask.push(inside);
                rgb.push(if inside { [0.0; 3] } else { plane(x, y) });
            }
        }
        let slice = Slice { width: w as u32, height: h as u32, rgb, mask, world: vec![[0.0; 3]; w * h] };
        let filled = diffuse(&slice, Propagate::default().iterations, false);
        let worst = (0..w * h)
            .filter(|&i| slice.mask[i])
            .map(|i| {
                let want = plane(i % w, i / w);
                (0..3).map(|k| (filled[i][k] - want[k]).abs()).fold(0.0f32, f32::max)
            })
            .fold(0.0f32, f32::max);
        assert!(worst < 2e-3, "harmonic fill off by {worst}");
        // A warm start from the fill itself stays there.
        let warm = diffuse(&Slice { rgb: filled.clone(), ..slice }, 400, true);
        let moved = warm
            .iter()
            .zip(&filled)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max))
            .fold(0.0, f32::max);
        assert!(moved < 1e-3, "warm start moved by {moved}");
    }
}
