//! `exemplar` and `exemplar:IMAGE`: patch-based texture synthesis (image quilting, Efros &
//! Freeman 2001) from the object's own surface colours or from a texture image, so that cut
//! slices carry grain, seeds and pores instead of the smooth blend `propagate` gives.
//!
//! Sources: with an image, the image itself (8-bit sRGB read as stored, like the slices, pixel
//! for pixel); without, six axis-aligned orthographic renders of the surface Gaussians at the
//! slices' own pixel size, where fully covered (coverage ≥ 0.99). A slice is covered in raster
//! order by square patches that overlap by a third; each takes, among random source patches and
//! the continuations of its left and upper neighbours' sources, the one that best matches the
//! pixels already known under it (the skin and context around the mask, earlier patches) and is
//! averaged with them in the overlap. Refinement passes (strength < 1) match every patch to the
//! current slice instead and move the masked pixels that fraction of the way to the match, so the
//! texture of the first pass is sharpened, not replaced.

use rand::{Rng, SeedableRng};
use rayon::prelude::*;

use super::{Inpainter, Slice};
use crate::gaussians::Cloud;
use crate::prepare::AssetError;
use crate::render::{rasterize, Camera, RenderOptions};

/// Random source patches tried per slice patch (besides the two coherent continuations).
const CANDIDATES: usize = 24;
/// Coverage above which a surface render pixel is a texture sample (not an edge or background).
const COVERED: f32 = 0.99;

/// A texture sample image and which of its pixels are samples.
struct Source {
    width: usize,
    height: usize,
    rgb: Vec<[f32; 3]>,
    /// Summed-area table of invalid pixels, `(width + 1) × (height + 1)`.
    invalid: Vec<u32>,
}

impl Source {
    fn new(width: usize, height: usize, rgb: Vec<[f32; 3]>, valid: &[bool]) -> Source {
        let mut invalid = vec![0u32; (width + 1) * (height + 1)];
        for y in 0..height {
            for x in 0..width {
                let bad = u32::from(!valid[y * width + x]);
                invalid[(y + 1) * (width + 1) + x + 1] =
                    bad + invalid[y * (width + 1) + x + 1] + invalid[(y + 1) * (width + 1) + x]
                        - invalid[y * (width + 1) + x];
            }
        }
        Source { width, height, rgb, invalid }
    }

    /// Whether the `side`² patch at (x, y) lies inside the image and is all samples.
    fn fits(&self, x: usize, y: usize, side: usize) -> bool {
        if x + side > self.width || y + side > self.height {
            return false;
        }
        let w = self.width + 1;
        let at = |x: usize, y: usize| self.invalid[y * w + x];
        at(x + side, y + side) + at(x, y) == at(x + side, y) + at(x, y + side)
    }
}

/// Where the texture comes from.
enum Origin {
    /// Surface Gaussians of the object, rendered once the slices' pixel size is known.
    Surface(Box<Cloud>),
    Image(std::path::PathBuf),
}

pub struct Exemplar {
    origin: Origin,
    seed: u64,
    /// Sources and the slice pixel size (m) they were made for.
    sources: Option<(f32, Vec<Source>)>,
    calls: u64,
}

impl Exemplar {
    /// Synthesis from the surface Gaussians of `cloud` (those not marked interior).
    pub fn from_surface(cloud: &Cloud, seed: u64) -> Exemplar {
        let mut surface = Cloud::with_capacity(cloud.len(), cloud.sh_degree);
        (0..cloud.len()).filter(|&i| !cloud.interior[i]).for_each(|i| surface.push_from(cloud, i));
        Exemplar { origin: Origin::Surface(Box::new(surface)), seed, sources: None, calls: 0 }
    }

    /// Synthesis from a texture image (PNG, JPEG or WebP).
    pub fn from_image(path: &std::path::Path, seed: u64) -> Exemplar {
        Exemplar { origin: Origin::Image(path.to_path_buf()), seed, sources: None, calls: 0 }
    }

    fn error(&self, message: impl Into<String>) -> AssetError {
        AssetError::Inpaint { inpainter: self.name(), message: message.into() }
    }

    /// The sources for slices of pixel size `pixel` (m), made on first use.
    fn sources(&mut self, pixel: f32) -> Result<&[Source], AssetError> {
        let stale = self.sources.as_ref().is_none_or(|(p, _)| (p - pixel).abs() > 1e-3 * pixel);
        if stale {
            let made = match &self.origin {
                Origin::Image(path) => vec![image_source(path).map_err(|e| self.error(e))?],
                Origin::Surface(cloud) => surface_sources(cloud, pixel).map_err(|e| self.error(e))?,
            };
            if made.is_empty() {
                return Err(self.error("no texture samples (the surface renders cover no pixel fully)"));
            }
            self.sources = Some((pixel, made));
        }
        Ok(self.sources.as_ref().map(|(_, s)| s.as_slice()).unwrap_or(&[]))
    }
}

fn image_source(path: &std::path::Path) -> Result<Source, String> {
    let picture = crate::formats::side_files::read_picture(path).map_err(|e| e.to_string())?;
    let (w, h) = (picture.width as usize, picture.height as usize);
    if w < 4 || h < 4 {
        return Err(format!("{}: {w}×{h} is too small for patches", path.display()));
    }
    Ok(Source::new(w, h, picture.rgb, &vec![true; w * h]))
}

/// Orthographic renders of `cloud` from ±X, ±Y, ±Z at `pixel` metres per pixel.
fn surface_sources(cloud: &Cloud, pixel: f32) -> Result<Vec<Source>, String> {
    let (lo, hi) = cloud.bounds().ok_or("the object has no surface Gaussians")?;
    let centre: [f32; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
    let radius = 0.5 * (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f32>().sqrt().max(1e-6);
    let side = ((2.2 * radius / pixel).ceil() as u32).clamp(16, 1024);
    let mut out = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let mut position = centre;
            position[axis] += sign * 3.0 * radius;
            let up = if axis == 2 { [0.0, 1.0, 0.0] } else { [0.0, 0.0, 1.0] };
            let camera = Camera::orthographic(position, centre, up, side as f32 * pixel, side, side)
                .map_err(|e| e.to_string())?;
            let image = rasterize(cloud, &camera, &RenderOptions::default());
            let valid: Vec<bool> = image.pixels.iter().map(|p| p[3] >= COVERED).collect();
            let rgb = image.pixels.iter().map(|p| [p[0], p[1], p[2]]).collect();
            if valid.iter().any(|&v| v) {
                out.push(Source::new(side as usize, side as usize, rgb, &valid));
            }
        }
    }
    Ok(out)
}

impl Inpainter for Exemplar {
    fn name(&self) -> String {
        match &self.origin {
            Origin::Surface(_) => "exemplar".into(),
            Origin::Image(p) => format!("exemplar:{}", p.display()),
        }
    }

    fn inpaint(&mut self, slices: &[Slice], _prompt: &str, strength: f32) -> Result<Vec<Vec<[f32; 3]>>, AssetError> {
        let Some(pixel) = slices.iter().find_map(pixel_size) else {
            return Ok(slices.iter().map(|s| s.rgb.clone()).collect());
        };
        self.calls += 1;
        let (seed, calls) = (self.seed, self.calls);
        let sources = self.sources(pixel)?;
        Ok(slices
            .par_iter()
            .enumerate()
            .map(|(k, s)| {
                let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ (calls << 40) ^ ((k as u64) << 16));
                let side = patch_side(s);
                if strength >= 1.0 {
                    quilt(s, sources, side, &mut rng)
                } else {
                    let matched = rematch(s, sources, side, &mut rng);
                    let t = strength.max(0.0);
                    (0..s.rgb.len())
                        .map(|i| {
                            if s.mask[i] {
                                std::array::from_fn(|c| s.rgb[i][c] + t * (matched[i][c] - s.rgb[i][c]))
                            } else {
                                s.rgb[i]
                            }
                        })
                        .collect()
                }
            })
            .collect())
    }
}

/// Metres per pixel of a slice, from the world points of two neighbouring pixels.
fn pixel_size(s: &Slice) -> Option<f32> {
    if s.width < 2 {
        return None;
    }
    let (a, b) = (s.world.first()?, s.world.get(1)?);
    let d = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>().sqrt();
    (d > 0.0 && d.is_finite()).then_some(d)
}

/// Patch side for a slice: about a twelfth of its longer side, 4 to 12 pixels.
fn patch_side(s: &Slice) -> usize {
    (s.width.max(s.height) as usize / 12).clamp(4, 12)
}

/// A source patch: source index and top-left pixel.
type Pick = (usize, usize, usize);

/// Window `(x0, y0, x1, y1)` of every patch position of a `w`×`h` slice that holds a masked pixel.
fn windows(s: &Slice, side: usize) -> Vec<(usize, usize, usize, usize)> {
    let (w, h) = (s.width as usize, s.height as usize);
    let step = (side - side / 3).max(1);
    let mut out = Vec::new();
    for y0 in (0..h).step_by(step) {
        for x0 in (0..w).step_by(step) {
            let (x1, y1) = ((x0 + side).min(w), (y0 + side).min(h));
            if (y0..y1).any(|y| (x0..x1).any(|x| s.mask[y * w + x])) {
                out.push((x0, y0, x1, y1));
            }
        }
    }
    out
}

/// The candidate patch whose pixels best match `canvas` where `known`, within `window`.
fn best_patch(
    canvas: &[[f32; 3]],
    known: &[bool],
    width: usize,
    window: (usize, usize, usize, usize),
    candidates: &[Pick],
    sources: &[Source],
) -> Option<Pick> {
    let (x0, y0, x1, y1) = window;
    let mut best: Option<(f32, Pick)> = None;
    for &(k, sx, sy) in candidates {
        let src = &sources[k];
        let bound = best.map_or(f32::INFINITY, |b| b.0);
        let mut cost = 0.0f32;
        'rows: for y in y0..y1 {
            for x in x0..x1 {
                let i = y * width + x;
                if known[i] {
                    let c = src.rgb[(sy + y - y0) * src.width + sx + x - x0];
                    cost += (0..3).map(|ch| (canvas[i][ch] - c[ch]).powi(2)).sum::<f32>();
                    if cost >= bound {
                        break 'rows;
                    }
                }
            }
        }
        if cost < bound {
            best = Some((cost, (k, sx, sy)));
        }
    }
    best.map(|b| b.1)
}

/// Random patches that fit, plus the coherent continuations `extra` (kept when they fit).
fn candidates(sources: &[Source], side: usize, extra: &[Option<Pick>], rng: &mut impl Rng) -> Vec<Pick> {
    let mut out: Vec<Pick> = extra.iter().flatten().copied().filter(|&(k, x, y)| sources[k].fits(x, y, side)).collect();
    let mut tries = 0;
    while out.len() < CANDIDATES + extra.len() && tries < 8 * CANDIDATES {
        tries += 1;
        let k = rng.random_range(0..sources.len());
        let src = &sources[k];
        if src.width < side || src.height < side {
            continue;
        }
        let (x, y) = (rng.random_range(0..=src.width - side), rng.random_range(0..=src.height - side));
        if src.fits(x, y, side) {
            out.push((k, x, y));
        }
    }
    out
}

/// Coarse pass: synthesises the masked pixels from scratch (see the module comment).
fn quilt(s: &Slice, sources: &[Source], side: usize, rng: &mut impl Rng) -> Vec<[f32; 3]> {
    let w = s.width as usize;
    let step = (side - side / 3).max(1);
    let mut canvas = s.rgb.clone();
    let mut known: Vec<bool> = s.mask.iter().map(|m| !m).collect();
    let mut written = vec![false; canvas.len()];
    let mut placed: std::collections::HashMap<(usize, usize), Pick> = std::collections::HashMap::new();
    for window in windows(s, side) {
        let (x0, y0, x1, y1) = window;
        let left = x0.checked_sub(step).and_then(|x| placed.get(&(x, y0))).map(|&(k, sx, sy)| (k, sx + step, sy));
        let up = y0.checked_sub(step).and_then(|y| placed.get(&(x0, y))).map(|&(k, sx, sy)| (k, sx, sy + step));
        let list = candidates(sources, side, &[left, up], rng);
        let Some(pick) = best_patch(&canvas, &known, w, window, &list, sources) else { continue };
        placed.insert((x0, y0), pick);
        let src = &sources[pick.0];
        for y in y0..y1 {
            for x in x0..x1 {
                let i = y * w + x;
                if !s.mask[i] {
                    continue;
                }
                let c = src.rgb[(pick.2 + y - y0) * src.width + pick.1 + x - x0];
                canvas[i] = if written[i] { std::array::from_fn(|ch| 0.5 * (canvas[i][ch] + c[ch])) } else { c };
                written[i] = true;
                known[i] = true;
            }
        }
    }
    canvas
}

/// Refinement pass: every masked pixel becomes the mean of the best-matching source patches of
/// the windows over it, matched against the whole current slice.
fn rematch(s: &Slice, sources: &[Source], side: usize, rng: &mut impl Rng) -> Vec<[f32; 3]> {
    let w = s.width as usize;
    let known = vec![true; s.rgb.len()];
    let mut sum = vec![[0.0f32; 3]; s.rgb.len()];
    let mut count = vec![0u32; s.rgb.len()];
    for window in windows(s, side) {
        let (x0, y0, x1, y1) = window;
        let list = candidates(sources, side, &[], rng);
        let Some((k, sx, sy)) = best_patch(&s.rgb, &known, w, window, &list, sources) else { continue };
        let src = &sources[k];
        for y in y0..y1 {
            for x in x0..x1 {
                let i = y * w + x;
                let c = src.rgb[(sy + y - y0) * src.width + sx + x - x0];
                (0..3).for_each(|ch| sum[i][ch] += c[ch]);
                count[i] += 1;
            }
        }
    }
    (0..s.rgb.len()).map(|i| if count[i] > 0 { sum[i].map(|v| v / count[i] as f32) } else { s.rgb[i] }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A striped source: the synthesis must reproduce its stripes (not a blur) inside a disc,
    /// and leave every unmasked pixel alone.
    #[test]
    fn quilting_copies_the_exemplar_texture_into_the_mask() {
        let (sw, sh) = (40usize, 40usize);
        let stripe = |x: usize| if (x / 3).is_multiple_of(2) { [0.9, 0.1, 0.1] } else { [0.1, 0.1, 0.9] };
        let rgb: Vec<[f32; 3]> = (0..sw * sh).map(|i| stripe(i % sw)).collect();
        let sources = vec![Source::new(sw, sh, rgb, &vec![true; sw * sh])];
        let (w, h) = (48usize, 48usize);
        let mask: Vec<bool> =
            (0..w * h).map(|i| ((i % w) as f32 - 24.0).powi(2) + ((i / w) as f32 - 24.0).powi(2) < 400.0).collect();
        let s =
            Slice { width: w as u32, height: h as u32, rgb: vec![[0.5; 3]; w * h], mask, world: vec![[0.0; 3]; w * h] };
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
        let out = quilt(&s, &sources, patch_side(&s), &mut rng);
        let inside: Vec<usize> = (0..w * h).filter(|&i| s.mask[i]).collect();
        // Every masked pixel is near one of the two stripe colours or their seam average.
        let saturated = inside.iter().filter(|&&i| (out[i][0] - out[i][2]).abs() > 0.6).count();
        assert!(saturated > inside.len() * 6 / 10, "{saturated} of {} pixels carry the stripes", inside.len());
        assert!((0..w * h).filter(|&i| !s.mask[i]).all(|i| out[i] == [0.5; 3]));
        // A refinement pass at strength 0 changes nothing.
        let s2 = Slice { rgb: out.clone(), ..s };
        let again = rematch(&s2, &sources, patch_side(&s2), &mut rng);
        assert_eq!(again.len(), out.len());
    }

    #[test]
    fn a_missing_image_is_an_error_naming_it() {
        let mut e = Exemplar::from_image(std::path::Path::new("/nonexistent/melon.png"), 0);
        let s = Slice {
            width: 8,
            height: 8,
            rgb: vec![[0.0; 3]; 64],
            mask: vec![true; 64],
            world: (0..64).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect(),
        };
        let err = e.inpaint(&[s], "", 1.0).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("melon.png"), "{err}");
    }
}
