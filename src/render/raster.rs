//! CPU 3DGS rasteriser: EWA splatting (Zwicker et al.; Kerbl et al. 2023) over 16×16 tiles with
//! rayon, per-tile depth sort and front-to-back compositing, plus the backward pass for opacity
//! and SH DC that the prepare stage fits with.

use bytemuck::Zeroable;
use rayon::prelude::*;

use crate::gaussians::geometry::rotation_rows;
use crate::gaussians::{sh, Cloud};
use crate::util::total_order_key;

use super::camera::{Camera, Projection};

/// Side of a screen tile in pixels.
pub const TILE: u32 = 16;
/// Contributions below this alpha are skipped (as in the reference 3DGS rasteriser).
pub const MIN_ALPHA: f32 = 1.0 / 255.0;
/// Alpha is clamped to this so that transmittance can be inverted in the backward pass.
pub const MAX_ALPHA: f32 = 0.99;
/// A pixel stops compositing once its transmittance would fall below this.
pub const MIN_TRANSMITTANCE: f32 = 1e-4;
/// Screen-space low-pass filter added to every 2D covariance (pixels²), the anti-aliasing term.
pub const LOW_PASS: f32 = 0.3;

/// RGBA image; `alpha` is coverage (1 − final transmittance) and RGB, in the colours' own space
/// (display-referred for frames: SH colours as captured), already includes the background behind
/// the uncovered part (premultiplied when the background is black).
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[f32; 4]>,
}

impl Image {
    pub fn new(width: u32, height: u32) -> Image {
        Image { width, height, pixels: vec![[0.0; 4]; width as usize * height as usize] }
    }
    pub fn get(&self, x: u32, y: u32) -> [f32; 4] {
        self.pixels[y as usize * self.width as usize + x as usize]
    }
}

/// What the rasteriser draws.
#[derive(Debug, Clone, Default)]
pub struct RenderOptions<'a> {
    /// RGB behind the splats, in the colours' space (black: a premultiplied image).
    pub background: [f32; 3],
    /// Per-Gaussian colours that replace SH evaluation (relit colours); must have `cloud.len()`
    /// entries, otherwise SH colours are used.
    pub colors: Option<&'a [[f32; 3]]>,
    /// Evaluate SH only up to this degree (`None`: the cloud's own degree).
    pub max_sh_degree: Option<u8>,
}

/// One Gaussian after projection to the screen (all zero but the index: culled, in no tile).
#[derive(Debug, Clone, Copy, bytemuck::Zeroable)]
pub(crate) struct Splat {
    pub index: u32,
    pub mean: [f32; 2],
    /// Inverse 2D covariance `[a, b, c]` of `a x² + 2 b x y + c y²`.
    pub conic: [f32; 3],
    pub depth: f32,
    pub opacity: f32,
    /// `ln(MIN_ALPHA / opacity)`: below this exponent the splat adds nothing, so most pixels of
    /// a tile reject a small splat without evaluating `exp`.
    pub min_power: f32,
    /// Half-widths of the box outside which the splat's alpha is below [`MIN_ALPHA`] (with a
    /// small safety margin), for culling it from pixel blocks it cannot reach.
    pub reach: [f32; 2],
    pub color: [f32; 3],
    /// Bit c set when channel c was clamped at 0 (no colour gradient flows there).
    pub clamped: u8,
    /// Covered tiles `[x0, y0, x1, y1)`.
    pub tiles: [u32; 4],
}

/// How many pixel centres `x + 0.5` (x ≥ 0) lie below `v` (`strict`) or at most at `v`, so a
/// box's first and one-past-last pixels without the libm calls the baseline target makes of
/// `floorf` and `ceilf` (`ceil(v − 0.5)` and `floor(v − 0.5) + 1`, clamped at 0).
#[inline]
pub(crate) fn centres_before(v: f32, strict: bool) -> u32 {
    let c = v - 0.5;
    if !(c >= 0.0) {
        return 0;
    }
    let f = c as u32; // c ≥ 0: truncation is the floor (saturating far off screen)
    if strict && f as f32 == c {
        f
    } else {
        f.saturating_add(1)
    }
}

/// EWA projection of one Gaussian: 2D mean, 2D covariance `[xx, xy, yy]` (with the low-pass
/// term) and camera depth; `None` when clipped or degenerate. The covariance is `M Mᵀ` with the
/// 2×3 `M = J W R S`, not `J W Σ Wᵀ Jᵀ` from the 3×3 Σ: a third of the products.
pub(crate) fn project_gaussian(
    camera: &Camera,
    position: [f32; 3],
    scale: [f32; 3],
    rotation: [f32; 4],
) -> Option<([f32; 2], [f32; 3], f32)> {
    let t = camera.to_camera(position);
    if !(t[2] > camera.near && t[2] < camera.far) || !t.iter().all(|v| v.is_finite()) {
        return None;
    }
    let w = camera.rotation;
    // J W: the Jacobian of the projection at t times the camera rotation (2×3).
    let jw: [[f32; 3]; 2] = match camera.projection {
        Projection::Perspective { fx, fy } => {
            // Clamp the lateral offset like the reference rasteriser: the linearisation is poor
            // far outside the frustum and would blow the footprint up.
            let lim_x = 1.3 * 0.5 * camera.width as f32 / fx;
            let lim_y = 1.3 * 0.5 * camera.height as f32 / fy;
            let tz = t[2];
            let tx = (t[0] / tz).clamp(-lim_x, lim_x) * tz;
            let ty = (t[1] / tz).clamp(-lim_y, lim_y) * tz;
            let (a, b) = (fx / tz, -fx * tx / (tz * tz));
            let (c, d) = (fy / tz, -fy * ty / (tz * tz));
            [[0, 1, 2].map(|j| a * w[0][j] + b * w[2][j]), [0, 1, 2].map(|j| c * w[1][j] + d * w[2][j])]
        }
        Projection::Orthographic { pixels_per_metre: s } => [w[0].map(|x| s * x), w[1].map(|x| s * x)],
    };
    let r = rotation_rows(rotation);
    // M = (J W) R S.
    let m: [[f32; 3]; 2] =
        jw.map(|row| [0, 1, 2].map(|j| (row[0] * r[0][j] + row[1] * r[1][j] + row[2] * r[2][j]) * scale[j]));
    let dot3 = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let cxx = dot3(m[0], m[0]) + LOW_PASS;
    let cxy = dot3(m[0], m[1]);
    let cyy = dot3(m[1], m[1]) + LOW_PASS;
    let mean = camera.project(t);
    let ok = cxx * cyy - cxy * cxy > 0.0 && [cxx, cxy, cyy, mean[0], mean[1]].iter().all(|v| v.is_finite());
    ok.then_some((mean, [cxx, cxy, cyy], t[2]))
}

/// Colour source for projection.
#[derive(Clone, Copy)]
pub(crate) enum Colors<'a> {
    Sh {
        max_degree: u8,
    },
    Given(&'a [[f32; 3]]),
    /// Opacity only (transmittance maps).
    None,
}

/// Projects every Gaussian, one entry each in the Gaussians' order; one that is clipped,
/// transparent or off-screen covers no tile (and so is in no bin).
pub(crate) fn project_all(cloud: &Cloud, camera: &Camera, colors: Colors) -> Vec<Splat> {
    project_some(cloud, camera, colors, None)
}

/// As [`project_all`] over the Gaussians `only` lists (ascending; all when `None`).
pub(crate) fn project_some(cloud: &Cloud, camera: &Camera, colors: Colors, only: Option<&[u32]>) -> Vec<Splat> {
    let n = cloud.len();
    let tiles_x = camera.width.div_ceil(TILE);
    let tiles_y = camera.height.div_ceil(TILE);
    let rest_len = cloud.sh_rest_per_channel() * 3;
    let sh_ok = cloud.sh_rest.len() == n * rest_len && cloud.sh_dc.len() == n;
    let colors = match colors {
        Colors::Given(c) if c.len() != n => Colors::Sh { max_degree: 3 },
        other => other,
    };
    let (ln_min_alpha, ln_max_alpha) = (MIN_ALPHA.ln(), MAX_ALPHA.ln());
    let project = |i: usize| -> Option<Splat> {
        let opacity = *cloud.opacities.get(i)?;
        if !(opacity >= MIN_ALPHA) {
            return None;
        }
        let (mean, cov, depth) =
            project_gaussian(camera, cloud.positions[i], *cloud.scales.get(i)?, *cloud.rotations.get(i)?)?;
        // One logarithm: `min_power = ln(MIN_ALPHA / opacity)`, and the tile bounds' radius
        // `q = 2 ln(min(opacity, MAX_ALPHA) / MIN_ALPHA)` (where the clamped alpha reaches MIN_ALPHA).
        let ln_opacity = opacity.ln();
        let min_power = ln_min_alpha - ln_opacity;
        let q = 2.0 * (ln_opacity.min(ln_max_alpha) - ln_min_alpha);
        let half_x = (q * cov[0]).sqrt();
        let half_y = (q * cov[2]).sqrt();
        // Pixel centres sit at +0.5; a tile is covered when any centre lies in the box.
        let x0 = centres_before(mean[0] - half_x, true) / TILE;
        let y0 = centres_before(mean[1] - half_y, true) / TILE;
        let x1 = centres_before(mean[0] + half_x, false).div_ceil(TILE).min(tiles_x);
        let y1 = centres_before(mean[1] + half_y, false).div_ceil(TILE).min(tiles_y);
        if x0 >= x1 || y0 >= y1 || mean[0] + half_x < 0.0 || mean[1] + half_y < 0.0 {
            return None;
        }
        let det = cov[0] * cov[2] - cov[1] * cov[1];
        let conic = [cov[2] / det, -cov[1] / det, cov[0] / det];
        let (color, clamped) = match colors {
            Colors::Sh { max_degree } if sh_ok => {
                let degree = cloud.sh_degree.min(max_degree).min(3);
                let rest = &cloud.sh_rest[i * rest_len..(i + 1) * rest_len];
                let raw = sh::evaluate(degree, cloud.sh_dc[i], rest, camera.view_direction(cloud.positions[i]));
                let mut clamped = 0u8;
                let mut c = [0.0; 3];
                for ch in 0..3 {
                    if raw[ch] < 0.0 {
                        clamped |= 1 << ch;
                    } else {
                        c[ch] = raw[ch];
                    }
                }
                (c, clamped)
            }
            Colors::Given(c) => (c[i], 0),
            _ => ([0.0; 3], 7),
        };
        // The exact (unclamped) level set of alpha = MIN_ALPHA, widened a little: culling by
        // it must never drop a pixel the per-pixel test would keep.
        let q_exact = -2.0 * min_power;
        let reach = [cov[0], cov[2]].map(|c| (q_exact * c).sqrt() * 1.001 + 1e-3);
        Some(Splat {
            index: i as u32,
            mean,
            conic,
            depth,
            opacity,
            min_power,
            reach,
            color,
            clamped,
            tiles: [x0, y0, x1, y1],
        })
    };
    // Indexed (a culled Gaussian keeps an empty entry): rayon then writes every result in place
    // on every core, where a filtered collect appends its pieces on one (76 MB at 1M splats).
    let culled = |i: usize| Splat { index: i as u32, ..Splat::zeroed() };
    match only {
        Some(ids) => ids
            .par_iter()
            .with_min_len(1024)
            .map(|&i| project(i as usize).unwrap_or_else(|| culled(i as usize)))
            .collect(),
        None => (0..n).into_par_iter().with_min_len(1024).map(|i| project(i).unwrap_or_else(|| culled(i))).collect(),
    }
}

/// Per-tile lists of splat indices (into the projected `Vec<Splat>`), each sorted front to back.
pub(crate) struct Bins {
    pub tiles_x: u32,
    pub tiles_y: u32,
    pub offsets: Vec<usize>,
    pub lists: Vec<u32>,
}

impl Bins {
    pub fn tile(&self, t: usize) -> &[u32] {
        &self.lists[self.offsets[t]..self.offsets[t + 1]]
    }

    /// Tile `t`'s splats, copied front to back into one contiguous array: every pixel of the
    /// tile walks the list, so one gather per tile replaces a random read per pixel and splat.
    pub fn gather(&self, splats: &[Splat], t: usize) -> Vec<Splat> {
        let mut local = Vec::new();
        self.gather_into(splats, t, &mut local);
        local
    }

    /// As [`Bins::gather`], into a buffer reused between tiles.
    pub fn gather_into(&self, splats: &[Splat], t: usize, local: &mut Vec<Splat>) {
        local.clear();
        local.extend(self.tile(t).iter().map(|&k| splats[k as usize]));
    }
}

pub(crate) fn bin(splats: &[Splat], camera: &Camera) -> Bins {
    let tiles_x = camera.width.div_ceil(TILE);
    let tiles_y = camera.height.div_ceil(TILE);
    let n_tiles = (tiles_x * tiles_y) as usize;
    let mut counts = vec![0usize; n_tiles + 1];
    for s in splats {
        for ty in s.tiles[1]..s.tiles[3] {
            for tx in s.tiles[0]..s.tiles[2] {
                counts[(ty * tiles_x + tx) as usize] += 1;
            }
        }
    }
    let mut offsets = vec![0usize; n_tiles + 1];
    for t in 0..n_tiles {
        offsets[t + 1] = offsets[t] + counts[t];
    }
    let mut cursor = offsets.clone();
    let mut lists = vec![0u32; offsets[n_tiles]];
    for (k, s) in splats.iter().enumerate() {
        for ty in s.tiles[1]..s.tiles[3] {
            for tx in s.tiles[0]..s.tiles[2] {
                let t = (ty * tiles_x + tx) as usize;
                lists[cursor[t]] = k as u32;
                cursor[t] += 1;
            }
        }
    }
    // Per-tile depth sort (ties by Gaussian index, so the order is deterministic).
    let mut slices: Vec<&mut [u32]> = Vec::with_capacity(n_tiles);
    let mut rest: &mut [u32] = &mut lists;
    for t in 0..n_tiles {
        let (head, tail) = rest.split_at_mut(offsets[t + 1] - offsets[t]);
        slices.push(head);
        rest = tail;
    }
    // Sorted as (depth, position) keys in a buffer, not through a comparator reading the splats:
    // one gather per entry instead of two random reads per comparison. `splats` is in Gaussian
    // order, so the position breaks ties as the Gaussian index does.
    slices.par_iter_mut().for_each_init(Vec::new, |keys: &mut Vec<u64>, list| {
        keys.clear();
        keys.extend(list.iter().map(|&k| ((total_order_key(splats[k as usize].depth) as u64) << 32) | k as u64));
        keys.sort_unstable();
        for (slot, key) in list.iter_mut().zip(keys.iter()) {
            *slot = *key as u32;
        }
    });
    Bins { tiles_x, tiles_y, offsets, lists }
}

/// The Gaussian exponent of splat `s` at pixel centre `(px, py)` (≤ 0 inside its ellipse's
/// reach; [`splat_alpha`] decides from it).
#[inline]
pub(crate) fn splat_power(s: &Splat, px: f32, py: f32) -> f32 {
    let dx = px - s.mean[0];
    let dy = py - s.mean[1];
    -0.5 * (s.conic[0] * dx * dx + s.conic[2] * dy * dy) - s.conic[1] * dx * dy
}

/// Alpha of splat `s` at pixel centre `(px, py)`, with the Gaussian falloff `g`; `None` when it
/// does not contribute.
#[inline]
pub(crate) fn splat_alpha(s: &Splat, px: f32, py: f32) -> Option<(f32, f32)> {
    alpha_from_power(s, splat_power(s, px, py))
}

/// [`splat_alpha`] from the exponent [`splat_power`] gave (for walks that find the exponents of
/// several pixels first).
#[inline]
pub(crate) fn alpha_from_power(s: &Splat, power: f32) -> Option<(f32, f32)> {
    // The margin keeps this cheap test strictly conservative: the exact test below decides.
    if power > 0.0 || power < s.min_power - 1e-3 {
        return None;
    }
    let g = power.exp();
    let alpha = (s.opacity * g).min(MAX_ALPHA);
    (alpha >= MIN_ALPHA).then_some((alpha, g))
}

/// Pixel rectangle `(x0, y0, x1, y1)` of tile `t`.
pub(crate) fn tile_pixels(bins: &Bins, camera: &Camera, t: usize) -> (u32, u32, u32, u32) {
    let tx = t as u32 % bins.tiles_x;
    let ty = t as u32 / bins.tiles_x;
    (tx * TILE, ty * TILE, ((tx + 1) * TILE).min(camera.width), ((ty + 1) * TILE).min(camera.height))
}

/// Pixel blocks of this side within a tile: each pixel walks only the splats that can reach its
/// block, not the tile's whole list (for small splats a fraction of it).
pub(crate) const BLOCK: u32 = 4;

/// The `BLOCK`×`BLOCK` pixel blocks `(x0, y0, x1, y1)` of a tile rectangle.
pub(crate) fn blocks(x0: u32, y0: u32, x1: u32, y1: u32) -> impl Iterator<Item = (u32, u32, u32, u32)> {
    (y0..y1).step_by(BLOCK as usize).flat_map(move |by| {
        (x0..x1).step_by(BLOCK as usize).map(move |bx| (bx, by, (bx + BLOCK).min(x1), (by + BLOCK).min(y1)))
    })
}

/// Whether splat `s` can reach a pixel centre of the block.
#[inline]
pub(crate) fn reaches(s: &Splat, x0: u32, y0: u32, x1: u32, y1: u32) -> bool {
    s.mean[0] + s.reach[0] >= x0 as f32 + 0.5
        && s.mean[0] - s.reach[0] <= x1 as f32 - 0.5
        && s.mean[1] + s.reach[1] >= y0 as f32 + 0.5
        && s.mean[1] - s.reach[1] <= y1 as f32 - 0.5
}

/// Renders `cloud` seen by `camera` (see [`RenderOptions`]). Expects a validated cloud; arrays of
/// the wrong length render only the Gaussians they fully describe.
pub fn rasterize(cloud: &Cloud, camera: &Camera, opts: &RenderOptions) -> Image {
    rasterize_only(cloud, camera, opts, None)
}

/// As [`rasterize`], drawing only the Gaussians `only` lists (ascending indices): a caller that
/// knows which Gaussians can reach the image (a slab behind a slice's cut) skips projecting the rest.
pub fn rasterize_only(cloud: &Cloud, camera: &Camera, opts: &RenderOptions, only: Option<&[u32]>) -> Image {
    let colors = match opts.colors {
        Some(c) => Colors::Given(c),
        None => Colors::Sh { max_degree: opts.max_sh_degree.unwrap_or(3) },
    };
    let splats = project_some(cloud, camera, colors, only);
    let bins = bin(&splats, camera);
    blend(&splats, &bins, camera, opts.background, None)
}

/// Front-to-back compositing of projected, binned splats; with `mask`, only the pixels it marks
/// are composited (the others stay transparent black) and tiles without one are skipped.
fn blend(splats: &[Splat], bins: &Bins, camera: &Camera, bg: [f32; 3], mask: Option<&[bool]>) -> Image {
    let width = camera.width as usize;
    let wanted = |x: u32, y: u32| mask.is_none_or(|m| m[y as usize * width + x as usize]);
    let pixels = composite_image(splats, bins, camera, [0.0f32; 4], wanted, |x, y, block| {
        let mut c = [0.0f32; 3];
        let t_acc = composite(block, x as f32 + 0.5, y as f32 + 0.5, |s, alpha, t_acc| {
            for ch in 0..3 {
                c[ch] += s.color[ch] * alpha * t_acc;
            }
        });
        [c[0] + t_acc * bg[0], c[1] + t_acc * bg[1], c[2] + t_acc * bg[2], 1.0 - t_acc]
    });
    Image { width: camera.width, height: camera.height, pixels }
}

/// Front-to-back over the splats of `block` (depth order) at the pixel centre `(px, py)`: calls
/// `visit(splat, alpha, transmittance in front of it)` for every splat that covers the centre,
/// and stops before the transmittance would fall below [`MIN_TRANSMITTANCE`]; returns the
/// transmittance left. The beauty, the passes and the texture fit's weights all composite
/// here, so they agree pixel for pixel.
#[inline]
pub(crate) fn composite(block: &[&Splat], px: f32, py: f32, visit: impl FnMut(&Splat, f32, f32)) -> f32 {
    composite_to_cutoff(block, px, py, visit).0
}

/// [`composite`], also returning the splat the walk stopped at: the first that covers the centre
/// but would take the transmittance below [`MIN_TRANSMITTANCE`] (`None` when the walk ran to the
/// end of `block`). Drawn or stopped at, that splat decides what the pixel shows; every other
/// splat of `block` is skipped or behind the cut-off.
#[inline]
pub(crate) fn composite_to_cutoff<'a>(
    block: &[&'a Splat],
    px: f32,
    py: f32,
    mut visit: impl FnMut(&Splat, f32, f32),
) -> (f32, Option<&'a Splat>) {
    let mut t_acc = 1.0f32;
    for &s in block {
        let Some((alpha, _)) = splat_alpha(s, px, py) else { continue };
        let next = t_acc * (1.0 - alpha);
        if next < MIN_TRANSMITTANCE {
            return (t_acc, Some(s));
        }
        visit(s, alpha, t_acc);
        t_acc = next;
    }
    (t_acc, None)
}

/// Whether front-to-back compositing of `splats` (projected in Gaussian order, as
/// [`project_some`] gives them) reaches, at any pixel of the image, a splat `marked` selects:
/// draws it or stops at it at the cut-off ([`composite_to_cutoff`]). When it reaches none, every
/// pixel composites exactly what it would without the marked splats (they are skipped or behind
/// the cut-off wherever they fall), bit for bit. Only the pixel blocks a marked splat reaches are
/// walked, over the splats that cover a marked tile and are not behind the deepest marked one
/// (splats after every marked one in a pixel's depth order cannot decide whether one is reached);
/// the walk stops at the first pixel that reaches one.
pub(crate) fn composite_reaches(splats: &[Splat], camera: &Camera, marked: impl Fn(&Splat) -> bool + Sync) -> bool {
    let tiles_x = camera.width.div_ceil(TILE);
    let n_tiles = (tiles_x * camera.height.div_ceil(TILE)) as usize;
    let (blocks_x, blocks_y) = (camera.width.div_ceil(BLOCK), camera.height.div_ceil(BLOCK));
    let covered = |s: &Splat| {
        let [x0, y0, x1, y1] = s.tiles;
        (y0..y1).flat_map(move |y| (x0..x1).map(move |x| (x, y)))
    };
    let mut marked_tiles = vec![false; n_tiles];
    let mut marked_blocks = vec![false; (blocks_x * blocks_y) as usize];
    let mut deepest = None;
    for s in splats.iter().filter(|s| marked(s)) {
        for (tx, ty) in covered(s) {
            marked_tiles[(ty * tiles_x + tx) as usize] = true;
            let (x1, y1) = (((tx + 1) * TILE).min(camera.width), ((ty + 1) * TILE).min(camera.height));
            for (bx0, by0, bx1, by1) in blocks(tx * TILE, ty * TILE, x1, y1) {
                if reaches(s, bx0, by0, bx1, by1) {
                    marked_blocks[((by0 / BLOCK) * blocks_x + bx0 / BLOCK) as usize] = true;
                }
            }
            deepest = deepest.max(Some(total_order_key(s.depth)));
        }
    }
    let Some(deepest) = deepest else { return false };
    // In Gaussian order, so the depth sort breaks ties as it does over all of `splats`.
    let kept: Vec<Splat> = splats
        .par_iter()
        .filter(|s| {
            total_order_key(s.depth) <= deepest && covered(s).any(|(x, y)| marked_tiles[(y * tiles_x + x) as usize])
        })
        .copied()
        .collect();
    let bins = bin(&kept, camera);
    let wanted = |x: u32, y: u32| marked_blocks[((y / BLOCK) * blocks_x + x / BLOCK) as usize];
    (0..n_tiles).into_par_iter().filter(|&t| marked_tiles[t]).any(|t| {
        let mut found = false;
        for_each_pixel(&kept, &bins, camera, t, wanted, |x, y, block| {
            if !found {
                let (_, stop) =
                    composite_to_cutoff(block, x as f32 + 0.5, y as f32 + 0.5, |s, _, _| found |= marked(s));
                found |= stop.is_some_and(&marked);
            }
        });
        found
    })
}

/// Walks tile `t` block by block and calls `pixel(x, y, block)` for every pixel `wanted` marks,
/// with the splats of the block that can reach it (depth order). Tiles and blocks without a
/// wanted pixel are skipped before their splats are gathered.
pub(crate) fn for_each_pixel(
    splats: &[Splat],
    bins: &Bins,
    camera: &Camera,
    t: usize,
    wanted: impl Fn(u32, u32) -> bool,
    mut pixel: impl FnMut(u32, u32, &[&Splat]),
) {
    let (x0, y0, x1, y1) = tile_pixels(bins, camera, t);
    if !(y0..y1).any(|y| (x0..x1).any(|x| wanted(x, y))) {
        return;
    }
    let local = bins.gather(splats, t);
    let mut block: Vec<&Splat> = Vec::with_capacity(local.len());
    for (bx0, by0, bx1, by1) in blocks(x0, y0, x1, y1) {
        if !(by0..by1).any(|y| (bx0..bx1).any(|x| wanted(x, y))) {
            continue;
        }
        block.clear();
        block.extend(local.iter().filter(|s| reaches(s, bx0, by0, bx1, by1)));
        for y in by0..by1 {
            for x in bx0..bx1 {
                if wanted(x, y) {
                    pixel(x, y, &block);
                }
            }
        }
    }
}

/// Every tile in parallel through [`for_each_pixel`], `pixel` giving each wanted pixel's value:
/// the row-major image of them, `blank` where a pixel is not wanted.
pub(crate) fn composite_image<P: Copy + Send + Sync>(
    splats: &[Splat],
    bins: &Bins,
    camera: &Camera,
    blank: P,
    wanted: impl Fn(u32, u32) -> bool + Sync,
    pixel: impl Fn(u32, u32, &[&Splat]) -> P + Sync,
) -> Vec<P> {
    let n_tiles = (bins.tiles_x * bins.tiles_y) as usize;
    let tiles: Vec<Vec<P>> = (0..n_tiles)
        .into_par_iter()
        .map(|t| {
            let (x0, y0, x1, y1) = tile_pixels(bins, camera, t);
            let tw = (x1 - x0) as usize;
            let mut out = vec![blank; tw * (y1 - y0) as usize];
            for_each_pixel(splats, bins, camera, t, &wanted, |x, y, block| {
                out[(y - y0) as usize * tw + (x - x0) as usize] = pixel(x, y, block);
            });
            out
        })
        .collect();
    let width = camera.width as usize;
    let mut image = vec![blank; width * camera.height as usize];
    for (t, tile) in tiles.into_iter().enumerate() {
        let (x0, y0, x1, _) = tile_pixels(bins, camera, t);
        let tw = (x1 - x0) as usize;
        for (k, p) in tile.into_iter().enumerate() {
            image[(y0 as usize + k / tw) * width + x0 as usize + k % tw] = p;
        }
    }
    image
}

/// Forward and backward through one projection (a fitting loop's step): renders the pixels
/// `mask` marks (all when `None`) of the Gaussians `only` lists, asks `loss_gradient` for
/// ∂loss/∂RGBA of every pixel of that image (zero where it does not care), and returns the image
/// with the gradients of [`rasterize_backward_only`]. Projecting once instead of twice, and
/// compositing only the pixels a masked loss reads, is what makes the interior-texture
/// refinement affordable.
pub fn rasterize_and_backward(
    cloud: &Cloud,
    camera: &Camera,
    opts: &RenderOptions,
    only: Option<&[u32]>,
    mask: Option<&[bool]>,
    loss_gradient: impl FnOnce(&Image) -> Vec<[f32; 4]>,
) -> Result<RenderedWithGradients, super::RenderError> {
    let expected = camera.width as usize * camera.height as usize;
    if let Some(m) = mask {
        if m.len() != expected {
            return Err(super::RenderError::Gradient { got: m.len(), expected });
        }
    }
    let splats = project_some(cloud, camera, Colors::Sh { max_degree: opts.max_sh_degree.unwrap_or(3) }, only);
    let bins = bin(&splats, camera);
    let image = blend(&splats, &bins, camera, opts.background, mask);
    let d_pixel = loss_gradient(&image);
    if d_pixel.len() != expected {
        return Err(super::RenderError::Gradient { got: d_pixel.len(), expected });
    }
    let (d_opacity, d_dc) = backward(cloud.len(), &splats, &bins, camera, opts.background, &d_pixel);
    Ok(RenderedWithGradients { image, d_opacity, d_dc })
}

/// What [`rasterize_and_backward`] returns: the (masked) image and ∂loss/∂opacity and ∂loss/∂SH DC
/// per Gaussian of the cloud.
#[derive(Debug, Clone)]
pub struct RenderedWithGradients {
    pub image: Image,
    pub d_opacity: Vec<f32>,
    pub d_dc: Vec<[f32; 3]>,
}

/// Gradients of a scalar loss with respect to each Gaussian's opacity and SH DC coefficients,
/// given `d_loss_d_pixel` (∂loss/∂RGBA of each pixel of `rasterize(cloud, camera, opts)` with SH
/// colours and `opts.background`). Gaussians that are clipped get zero gradients. Returns an
/// error message when the gradient image has the wrong size.
pub fn rasterize_backward(
    cloud: &Cloud,
    camera: &Camera,
    opts: &RenderOptions,
    d_loss_d_pixel: &[[f32; 4]],
) -> Result<(Vec<f32>, Vec<[f32; 3]>), super::RenderError> {
    rasterize_backward_only(cloud, camera, opts, d_loss_d_pixel, None)
}

/// As [`rasterize_backward`] for the image of [`rasterize_only`] with the same `only`; Gaussians
/// not listed get zero gradients.
pub fn rasterize_backward_only(
    cloud: &Cloud,
    camera: &Camera,
    opts: &RenderOptions,
    d_loss_d_pixel: &[[f32; 4]],
    only: Option<&[u32]>,
) -> Result<(Vec<f32>, Vec<[f32; 3]>), super::RenderError> {
    let expected = camera.width as usize * camera.height as usize;
    if d_loss_d_pixel.len() != expected {
        return Err(super::RenderError::Gradient { got: d_loss_d_pixel.len(), expected });
    }
    let splats = project_some(cloud, camera, Colors::Sh { max_degree: opts.max_sh_degree.unwrap_or(3) }, only);
    let bins = bin(&splats, camera);
    Ok(backward(cloud.len(), &splats, &bins, camera, opts.background, d_loss_d_pixel))
}

/// The backward pass over projected, binned splats: ∂loss/∂opacity and ∂loss/∂SH DC for each of
/// `n` Gaussians.
fn backward(
    n: usize,
    splats: &[Splat],
    bins: &Bins,
    camera: &Camera,
    bg: [f32; 3],
    d_loss_d_pixel: &[[f32; 4]],
) -> (Vec<f32>, Vec<[f32; 3]>) {
    if d_loss_d_pixel.iter().all(|d| *d == [0.0; 4]) {
        return (vec![0.0; n], vec![[0.0; 3]; n]);
    }
    let n_tiles = (bins.tiles_x * bins.tiles_y) as usize;
    // Gradients per projected splat: [d_opacity, d_color r, g, b].
    let chunk = n_tiles.div_ceil(4 * rayon::current_num_threads().max(1)).max(1);
    let grads = (0..n_tiles)
        .into_par_iter()
        .with_min_len(chunk)
        .fold(
            || vec![[0.0f32; 4]; splats.len()],
            |mut acc, t| {
                let (x0, y0, x1, y1) = tile_pixels(bins, camera, t);
                let list = bins.tile(t);
                let d_at = |x: u32, y: u32| d_loss_d_pixel[y as usize * camera.width as usize + x as usize];
                let mut local: Option<Vec<Splat>> = None;
                let (mut block, mut block_list) = (Vec::new(), Vec::new());
                for (bx0, by0, bx1, by1) in blocks(x0, y0, x1, y1) {
                    // Pixels the loss does not see (masked out, or already matching) add nothing.
                    if (by0..by1).all(|y| (bx0..bx1).all(|x| d_at(x, y) == [0.0; 4])) {
                        continue;
                    }
                    let local = local.get_or_insert_with(|| bins.gather(splats, t));
                    block.clear();
                    block_list.clear();
                    for (s, &k) in local.iter().zip(list) {
                        if reaches(s, bx0, by0, bx1, by1) {
                            block.push(*s);
                            block_list.push(k);
                        }
                    }
                    for y in by0..by1 {
                        for x in bx0..bx1 {
                            let d_pix = d_at(x, y);
                            if d_pix != [0.0; 4] {
                                backward_pixel(
                                    &block,
                                    &block_list,
                                    x as f32 + 0.5,
                                    y as f32 + 0.5,
                                    bg,
                                    d_pix,
                                    &mut acc,
                                );
                            }
                        }
                    }
                }
                acc
            },
        )
        .reduce(
            || vec![[0.0f32; 4]; splats.len()],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    for k in 0..4 {
                        x[k] += y[k];
                    }
                }
                a
            },
        );
    let mut d_opacity = vec![0.0f32; n];
    let mut d_dc = vec![[0.0f32; 3]; n];
    for (s, g) in splats.iter().zip(grads) {
        let i = s.index as usize;
        d_opacity[i] = g[0];
        for ch in 0..3 {
            if s.clamped & (1 << ch) == 0 {
                d_dc[i][ch] = g[1 + ch] * sh::C0;
            }
        }
    }
    (d_opacity, d_dc)
}

/// Backward pass of one pixel: replays the forward pass to find the final transmittance and the
/// last contributor, then walks back to front (the reference rasteriser's scheme). `local` is
/// the tile's gathered splats; `list[pos]` is where splat `local[pos]` accumulates.
fn backward_pixel(
    local: &[Splat],
    list: &[u32],
    px: f32,
    py: f32,
    bg: [f32; 3],
    d_pix: [f32; 4],
    acc: &mut [[f32; 4]],
) {
    let mut t_acc = 1.0f32;
    let mut last = 0usize;
    for (pos, s) in local.iter().enumerate() {
        let Some((alpha, _)) = splat_alpha(s, px, py) else { continue };
        let next = t_acc * (1.0 - alpha);
        if next < MIN_TRANSMITTANCE {
            break;
        }
        t_acc = next;
        last = pos + 1;
    }
    let t_final = t_acc;
    // `behind` = colour composited behind the current splat, normalised by the transmittance
    // just after it: C_behind / T_{k+1}.
    let mut behind = bg;
    let mut t_after = t_final;
    for (s, &k) in local[..last].iter().zip(&list[..last]).rev() {
        let Some((alpha, g)) = splat_alpha(s, px, py) else { continue };
        let t_before = t_after / (1.0 - alpha);
        let mut d_alpha = 0.0;
        for ch in 0..3 {
            d_alpha += d_pix[ch] * t_before * (s.color[ch] - behind[ch]);
            acc[k as usize][1 + ch] += d_pix[ch] * alpha * t_before;
        }
        // Coverage A = 1 − T_final, and ∂T_final/∂α = −T_final / (1 − α).
        d_alpha += d_pix[3] * t_final / (1.0 - alpha);
        if s.opacity * g < MAX_ALPHA {
            acc[k as usize][0] += d_alpha * g;
        }
        for ch in 0..3 {
            behind[ch] = alpha * s.color[ch] + (1.0 - alpha) * behind[ch];
        }
        t_after = t_before;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaussians::geometry::covariance;
    use nalgebra::{Matrix2x3, Matrix3};
    use rand::{Rng, SeedableRng};

    /// `centres_before` is `ceil(v − 0.5)` (strict) and `floor(v − 0.5) + 1`, clamped at 0, wherever
    /// f32 counts pixels exactly (below 2^24; past that both are far beyond any image).
    #[test]
    fn centres_before_is_the_ceiling_and_the_floor() {
        let mut values = vec![-3.0, -0.5, 0.0, 0.49, 0.5, 0.5001, 1.5, 2.0, 16.5, 1e9, 1e20, f32::NAN, f32::INFINITY];
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        values.extend((0..10_000).map(|_| rng.random_range(-40.0f32..4000.0)));
        values.extend((0..200).map(|i| i as f32 * 0.5));
        for v in values {
            let c = v - 0.5;
            let ceil = if c.is_nan() { 0 } else { c.ceil().max(0.0) as u32 };
            let floor1 = if c.is_nan() { 0 } else { (c.floor() + 1.0).max(0.0) as u32 };
            if v >= (1u32 << 24) as f32 {
                assert!(centres_before(v, true) >= 1 << 24 && centres_before(v, false) >= 1 << 24, "{v}");
                continue;
            }
            assert_eq!(centres_before(v, true), ceil, "strict, {v}");
            assert_eq!(centres_before(v, false), floor1, "inclusive, {v}");
        }
    }

    /// A marked splat counts as reached when it is drawn and when the cut-off stops at it (it is
    /// never drawn, yet leaving it out lets the splat behind it show); behind the cut-off it is
    /// not reached, and leaving it out changes no pixel.
    #[test]
    fn the_splat_the_cut_off_stops_at_is_reached() {
        let camera = Camera::orthographic([0.0, 0.0, 5.0], [0.0; 3], [0.0, 1.0, 0.0], 1.0, 24, 24).unwrap();
        // Wide discs facing the camera (alpha ≥ 0.99 × opacity on every pixel), listed front to back.
        let discs = |layers: &[f32]| {
            let mut cloud = Cloud::with_capacity(layers.len(), 0);
            for (k, &opacity) in layers.iter().enumerate() {
                cloud.positions.push([0.0, 0.0, 0.5 - 0.1 * k as f32]);
                cloud.scales.push([5.0, 5.0, 0.001]);
                cloud.rotations.push([1.0, 0.0, 0.0, 0.0]);
                cloud.opacities.push(opacity);
                cloud.sh_dc.push([1.0, 0.0, 0.0]);
                cloud.material_ids.push(0);
                cloud.interior.push(false);
            }
            cloud.validate().unwrap();
            cloud
        };
        let opts = RenderOptions::default();
        // (layers, the marked one, reached): after 0.99 and 0.95 the transmittance is ≈ 5e-4, so
        // a third disc of 0.99 stops the walk and one of 0.5 behind it would still be drawn.
        let cases: [(&[f32], usize, bool); 4] = [
            (&[0.99, 0.95, 0.99, 0.5], 2, true),
            (&[0.5, 0.99, 0.95, 0.99], 0, true),
            (&[0.99, 0.95, 0.99, 0.99], 3, false),
            (&[0.99, 0.95, 0.5, 0.99, 0.99], 4, false),
        ];
        for (layers, mark, reached) in cases {
            let cloud = discs(layers);
            let splats = project_all(&cloud, &camera, Colors::None);
            assert_eq!(composite_reaches(&splats, &camera, |s| s.index as usize == mark), reached, "{layers:?}");
            let mut without = cloud.clone();
            without.opacities[mark] = 0.0;
            let same = rasterize(&cloud, &camera, &opts).pixels == rasterize(&without, &camera, &opts).pixels;
            assert_eq!(same, !reached, "{layers:?}");
        }
        // Nothing marked, or marked but culled: nothing reached.
        let cloud = discs(&[0.99, 0.0]);
        let splats = project_all(&cloud, &camera, Colors::None);
        assert!(!composite_reaches(&splats, &camera, |_| false));
        assert!(!composite_reaches(&splats, &camera, |s| s.index == 1));
    }

    /// The 2D covariance from `M = J W R S` against `J W Σ Wᵀ Jᵀ` built in f64 with nalgebra,
    /// perspective and orthographic, for random Gaussians in view.
    #[test]
    fn projected_covariance_is_the_ewa_sandwich() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let persp = Camera::perspective([0.3, -2.5, 0.8], [0.0; 3], [0.0, 0.0, 1.0], 45.0, 640, 480).unwrap();
        let ortho = Camera::orthographic([0.3, -2.5, 0.8], [0.0; 3], [0.0, 0.0, 1.0], 2.0, 640, 480).unwrap();
        for camera in [persp, ortho] {
            for _ in 0..2000 {
                let p = [0, 1, 2].map(|_| rng.random_range(-0.5f32..0.5));
                let s = [0, 1, 2].map(|_| rng.random_range(0.001f32..0.1));
                let q = [0, 1, 2, 3].map(|_| rng.random_range(-1.0f32..1.0));
                let Some((_, cov, _)) = project_gaussian(&camera, p, s, q) else { continue };
                let sigma = Matrix3::from_fn(|i, j| covariance(s, q)[i][j] as f64);
                let w = Matrix3::from_fn(|i, j| camera.rotation[i][j] as f64);
                let t = camera.to_camera(p).map(|x| x as f64);
                let jac = match camera.projection {
                    Projection::Perspective { fx, fy } => {
                        let (fx, fy, z) = (fx as f64, fy as f64, t[2]);
                        Matrix2x3::new(fx / z, 0.0, -fx * t[0] / (z * z), 0.0, fy / z, -fy * t[1] / (z * z))
                    }
                    Projection::Orthographic { pixels_per_metre: k } => {
                        Matrix2x3::new(k as f64, 0.0, 0.0, 0.0, k as f64, 0.0)
                    }
                };
                let want = jac * w * sigma * w.transpose() * jac.transpose();
                let want = [want[(0, 0)] + LOW_PASS as f64, want[(0, 1)], want[(1, 1)] + LOW_PASS as f64];
                let scale = want[0].max(want[2]);
                for (g, w) in cov.iter().zip(want) {
                    assert!((*g as f64 - w).abs() <= 1e-5 * scale, "{cov:?} against {want:?}");
                }
            }
        }
    }
}
