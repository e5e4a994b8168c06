//! `propagate`: surface colours diffused inward — per slice, the masked region is the harmonic
//! (Laplace) fill of the colours on its border, by Jacobi iterations.

use rayon::prelude::*;

use super::{Inpainter, Slice};
use crate::prepare::AssetError;

#[derive(Debug, Clone)]
pub struct Propagate {
    pub iterations: usize,
}

impl Default for Propagate {
    fn default() -> Self {
        Self { iterations: 400 }
    }
}

impl Inpainter for Propagate {
    fn name(&self) -> String {
        "propagate".into()
    }
    fn inpaint(&mut self, slices: &[Slice], _prompt: &str, _strength: f32) -> Result<Vec<Vec<[f32; 3]>>, AssetError> {
        Ok(slices.par_iter().map(|s| diffuse(s, self.iterations)).collect())
    }
}

fn diffuse(s: &Slice, iterations: usize) -> Vec<[f32; 3]> {
    let (w, h) = (s.width as usize, s.height as usize);
    let mut img = s.rgb.clone();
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
        return img;
    }
    let mean = sum.map(|v| (v / count as f64) as f32);
    for i in 0..img.len() {
        if s.mask[i] {
            img[i] = mean;
        }
    }
    let mut next = img.clone();
    for _ in 0..iterations {
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if !s.mask[i] {
                    continue;
                }
                let mut acc = [0.0f32; 3];
                let mut n = 0.0;
                for (nx, ny) in neighbours(x, y, w, h) {
                    let j = ny * w + nx;
                    for k in 0..3 {
                        acc[k] += img[j][k];
                    }
                    n += 1.0;
                }
                next[i] = acc.map(|v| v / n);
            }
        }
        std::mem::swap(&mut img, &mut next);
    }
    img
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
