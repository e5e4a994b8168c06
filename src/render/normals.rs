//! Per-Gaussian normals by PCA over the k nearest centres (paper §3.3), recomputed every frame
//! because fracture exposes new surfaces; neighbours come from a cell list built per frame
//! ([`super::neighbours`]), not a k-d tree. Works when Gaussians are small and dense, which the
//! scale regularisation of eq. 1 encourages; [`NormalWarning`] says when a cloud is not like that.
//! Given a viewer ([`NormalOptions::facing`]), a flat captured Gaussian's own shortest axis is its
//! normal instead (no search; 93 % of the shared guitar), facing the viewer: it agrees better
//! with the rendered surface than PCA does ([`FLAT_RATIO`]).

use rayon::prelude::*;

use crate::gaussians::geometry::rotation_rows;
use crate::gaussians::Cloud;

use super::camera::{dot, normalize, sub};
use super::eigen3::smallest_eigen;
use super::neighbours::{distance2, finite_bounds, slot, CellGrid, Neighbour};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalOptions {
    /// Neighbours per PCA (including the Gaussian itself).
    pub k: usize,
    /// Fewer neighbours than this within `max_distance` → the shortest Gaussian axis is used.
    pub min_neighbours: usize,
    /// Neighbours farther than this are ignored; `None`: 3 × the median distance to the k-th
    /// neighbour, so isolated Gaussians fall back instead of fitting a plane to far-away ones.
    pub max_distance: Option<f32>,
    /// Warn when the median largest scale exceeds this many median nearest-neighbour spacings.
    pub warn_scale_ratio: f32,
    /// A Gaussian whose smallest scale is at most this fraction of its middle one is a flat disc:
    /// its shortest axis is its normal, facing [`NormalOptions::facing`], and no neighbours are
    /// searched for it. 0 turns this off.
    pub flat_ratio: f32,
    /// Where flat Gaussians' normals face (the camera); `None`: every normal comes from PCA.
    pub facing: Option<Facing>,
}

/// The viewer flat Gaussians' normals face: what a camera sees of a surface faces it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Facing {
    /// A perspective camera at this point.
    Point([f32; 3]),
    /// An orthographic camera looking along this direction.
    Along([f32; 3]),
}

/// The default [`NormalOptions::flat_ratio`]. Against normals taken from the rendered depth of the
/// shared guitar and donut captures (`depth_normals_agree_with_the_default_normals`), every cut from
/// 0.5 to 1 agrees as well (p50 13–35°), 0.25 is worse at p90 on the donut (50° against 40°), and PCA
/// alone is far worse (p50 28–58°, 5–35 % facing away): a trained Gaussian's shape is the better
/// surface cue. Rounder ones than this keep PCA.
pub const FLAT_RATIO: f32 = 0.8;

impl Default for NormalOptions {
    fn default() -> Self {
        Self {
            k: 32,
            min_neighbours: 5,
            max_distance: None,
            warn_scale_ratio: 3.0,
            flat_ratio: FLAT_RATIO,
            facing: None,
        }
    }
}

/// The cloud's Gaussians are large against their spacing: centres do not trace the visible
/// surface, so PCA normals are unreliable (train with eq. 1's scale regularisation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalWarning {
    pub median_largest_scale: f32,
    pub median_spacing: f32,
}

impl std::fmt::Display for NormalWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Gaussians are large for PCA normals: median largest scale {:.4} m is {:.1}× the median spacing \
             {:.4} m; relighting will look blotchy (train the capture with scale regularisation, eq. 1)",
            self.median_largest_scale,
            self.median_largest_scale / self.median_spacing.max(f32::MIN_POSITIVE),
            self.median_spacing
        )
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct NormalEstimate {
    /// Unit normals, oriented outward.
    pub normals: Vec<[f32; 3]>,
    /// How many Gaussians used the shortest-axis fallback.
    pub fallbacks: usize,
    /// How many were flat discs (their shortest axis, facing the viewer; no PCA).
    pub flat: usize,
    pub warning: Option<NormalWarning>,
}

/// Outward unit normals with default options (the contract the bake uses).
pub fn estimate_normals(cloud: &Cloud, k: usize) -> Vec<[f32; 3]> {
    estimate_normals_with(cloud, &NormalOptions { k, ..NormalOptions::default() }).normals
}

fn median(mut v: Vec<f32>) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f32::total_cmp);
    v[mid]
}

fn shortest_axis(scale: [f32; 3], rotation: [f32; 4]) -> [f32; 3] {
    let a = (0..3).min_by(|&a, &b| scale[a].total_cmp(&scale[b])).unwrap_or(2);
    rotation_column(rotation, a)
}

/// Column `a` of the rotation of quaternion `[w, x, y, z]` (the identity's for a zero or
/// non-finite quaternion, as [`quat_to_rows`](crate::gaussians::geometry::quat_to_rows) gives).
fn rotation_column(q: [f32; 4], a: usize) -> [f32; 3] {
    let r = rotation_rows(q);
    [r[0][a], r[1][a], r[2][a]]
}

fn smoothstep(lo: f32, hi: f32, x: f32) -> f32 {
    let t = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

struct Local {
    normal: [f32; 3],
    /// Signed outwardness cue: n · (p − neighbourhood centroid) over the in-plane spread.
    cue: f32,
    fallback: bool,
    /// The neighbourhood is not flat (inside a filled volume): the plane fit means nothing.
    bulk: bool,
}

/// Centres sampled for the spacing statistics: a median of 4096 is within about 1 % (its
/// standard error is 1.25 σ/√m), and every sampled centre costs a full k-nearest search.
const SPACING_SAMPLE: usize = 4096;

/// Spacing statistics from a strided sample (cheap, deterministic): the median distance to the
/// nearest other centre and to the k-th.
fn spacing_stats(positions: &[[f32; 3]], grid: &CellGrid, k: usize) -> (f32, f32) {
    let n = positions.len();
    let stride = (n / SPACING_SAMPLE).max(1);
    let sample: Vec<(f32, f32)> = (0..n)
        .step_by(stride)
        .collect::<Vec<_>>()
        .par_iter()
        .map_init(Vec::new, |buf, &i| {
            grid.nearest(positions[i], k, f32::INFINITY, k, buf);
            buf.sort_unstable();
            let spacing = buf.get(1).map_or(0.0, |&x| distance2(x).sqrt());
            (spacing, buf.get(k - 1).or(buf.last()).map_or(0.0, |&x| distance2(x).sqrt()))
        })
        .collect();
    (median(sample.iter().map(|s| s.0).collect()), median(sample.iter().map(|s| s.1).collect()))
}

/// A first cell size from the bounding box of `positions`: about one centre per cell if they
/// filled it (thin boxes counted at 1 % of their longest side).
fn first_cell_size(positions: &[[f32; 3]]) -> f32 {
    let Some((lo, hi)) = finite_bounds(positions) else { return 1.0 };
    let ext = [0, 1, 2].map(|a| (hi[a] - lo[a]) as f64);
    let longest = ext.iter().fold(0.0f64, |m, e| m.max(*e)).max(1e-9);
    let volume: f64 = ext.iter().map(|e| e.max(0.01 * longest)).product();
    (2.0 * (volume / positions.len().max(1) as f64).cbrt()) as f32
}

/// Centres sampled for the first guess at the k-th neighbour distance.
const GUESS_SAMPLE: usize = 4096;

/// A guess at the median distance to the k-th nearest centre from a strided sample alone: its
/// j-th nearest sample neighbour holds about j·n/m centres, scaled to k as on a surface-like
/// cloud (dimension 2.5, so a surface or a volume is off by at most ≈ 1.2×). It only sizes the
/// search grid, which answers exactly at any cell size.
fn guess_kth_distance(positions: &[[f32; 3]], k: usize) -> f32 {
    let n = positions.len();
    let stride = n.div_ceil(GUESS_SAMPLE).max(1);
    let sample: Vec<[f32; 3]> = positions.iter().step_by(stride).copied().collect();
    let m = sample.len();
    let j = ((k * m) as f64 / n as f64).round().clamp(1.0, m.saturating_sub(1).max(1) as f64) as usize;
    let grid = CellGrid::new(&sample, first_cell_size(&sample));
    let distances: Vec<f32> = sample
        .par_iter()
        .map_init(Vec::new, |buf, &p| {
            grid.nearest(p, j + 1, f32::INFINITY, j + 1, buf);
            buf.sort_unstable();
            buf.get(j).or(buf.last()).map_or(0.0, |&x| distance2(x).sqrt())
        })
        .collect();
    let scale = ((k * m) as f64 / (n * j) as f64).powf(1.0 / 2.5) as f32;
    median(distances) * scale
}

/// The grid the k-nearest queries run on, with the median nearest and k-th neighbour spacings
/// (exact, from [`spacing_stats`] on it). Cells of about 0.65 × the k-th neighbour distance: the
/// two rings around a query's cell then hold its k nearest for most queries, and the rows and
/// cells out of reach are skipped. The cells are first sized from a sample's guess, so the cloud
/// is binned once, and again only when the exact spacing calls for cells unlike the guess.
fn search_grid(cloud: &Cloud, k: usize) -> (CellGrid, f32, f32) {
    let positions = &cloud.positions;
    let guessed = 0.65 * guess_kth_distance(positions, k).max(f32::MIN_POSITIVE);
    let grid = CellGrid::new(positions, guessed);
    let (median_spacing, median_kth) = spacing_stats(positions, &grid, k);
    let wanted = 0.65 * median_kth.max(f32::MIN_POSITIVE);
    if (0.7..=1.4).contains(&(guessed / wanted)) {
        return (grid, median_spacing, median_kth);
    }
    drop(grid);
    (CellGrid::new(positions, wanted), median_spacing, median_kth)
}

pub fn estimate_normals_with(cloud: &Cloud, opts: &NormalOptions) -> NormalEstimate {
    let n = cloud.len();
    if n == 0 {
        return NormalEstimate { normals: Vec::new(), fallbacks: 0, flat: 0, warning: None };
    }
    let k = opts.k.clamp(3, 64).min(n);
    // Extra candidates so neighbours tied with the k-th (lattice-filled interiors) all count;
    // an arbitrary pick among ties would tilt the plane.
    let k_ties = (k + k / 2).min(n);
    let flat: Vec<Option<[f32; 3]>> = match opts.facing {
        Some(facing) if opts.flat_ratio > 0.0 => {
            (0..n).into_par_iter().with_min_len(4096).map(|i| flat_normal(cloud, i, opts.flat_ratio, facing)).collect()
        }
        _ => vec![None; n],
    };

    let (grid, median_spacing, median_kth) = search_grid(cloud, k);
    let max_distance = opts.max_distance.unwrap_or(3.0 * median_kth);
    let max_d2 = max_distance * max_distance;
    let stride = (n / 20_000).max(1);
    let median_largest_scale =
        median((0..n).step_by(stride).filter_map(|i| cloud.scales.get(i).map(|s| s[0].max(s[1]).max(s[2]))).collect());
    let warning = (median_largest_scale > opts.warn_scale_ratio * median_spacing)
        .then_some(NormalWarning { median_largest_scale, median_spacing });

    // Queries cell by cell (a cell's queries read the same cells), scattered back; flat
    // Gaussians need none. Gaussians the density gradient does not orient keep their k nearest
    // (cloud indices) for the vote, instead of a second search.
    // A bitmap (it stays in cache) of who is searched for.
    let searched: Vec<bool> = flat.par_iter().map(|f| f.is_none()).collect();
    // The first query of a cell filters at 1.7× the median k-th squared distance (cells with one
    // query each are common once most Gaussians are flat).
    let hint = 1.7 * median_kth * median_kth;
    let wanted = |s: u32| searched[grid.id(s) as usize];
    let by_slot: Vec<(u32, Local, Kept)> = grid
        .cells_with(wanted)
        .into_par_iter()
        .with_min_len(64)
        .map_init(Vec::new, |buf, c| {
            grid.nearest_in_cell(c as usize, wanted, (k, max_d2, k_ties, hint), buf, |s, buf| {
                let i = grid.id(s);
                let l = local_fit(cloud, (i as usize, grid.position(s)), &grid, buf, opts.min_neighbours);
                let keep = (!(l.cue.abs() > CONFIDENT)).then(|| {
                    if buf.len() > k {
                        buf.select_nth_unstable(k - 1);
                        buf.truncate(k);
                    }
                    buf.iter().map(|&x| grid.id(slot(x))).collect()
                });
                (i, l, keep)
            })
        })
        .flatten_iter()
        .collect();
    // Searched centres the grid left out (non-finite) fall back to their shortest axis.
    let left_out: Vec<(u32, Local, Kept)> = (0..n)
        .into_par_iter()
        .with_min_len(4096)
        .filter(|&i| flat[i].is_none() && !cloud.positions[i].iter().all(|x| x.is_finite()))
        .map(|i| (i as u32, fallback_fit(cloud, i), None))
        .collect();
    let fits: Vec<(u32, Local, Kept)> = by_slot.into_iter().chain(left_out).collect();
    let fallbacks = fits.iter().filter(|f| f.1.fallback).count();
    let flat_count = flat.iter().filter(|f| f.is_some()).count();
    let normals = orient(cloud, flat, &fits);
    NormalEstimate { normals, fallbacks, flat: flat_count, warning }
}

/// The shortest axis of Gaussian `i`, facing the viewer, when the Gaussian is a captured (not
/// filled) flat disc (smallest scale ≤ `ratio` × the middle one): trained flat splats lie in the
/// surface they draw (what relightable 3DGS methods shade with), and a surface that is seen faces
/// the viewer.
fn flat_normal(cloud: &Cloud, i: usize, ratio: f32, facing: Facing) -> Option<[f32; 3]> {
    // A fill Gaussian's shape is the fill's (isotropic, then strained), not a surface's.
    if cloud.interior.get(i).copied().unwrap_or(false) {
        return None;
    }
    let scale = *cloud.scales.get(i)?;
    let mut sorted = scale;
    sorted.sort_by(f32::total_cmp);
    if !(sorted[0] >= 0.0 && sorted[1] > 0.0 && sorted[0] <= ratio * sorted[1] && sorted[2].is_finite()) {
        return None;
    }
    let axis = normalize(shortest_axis(scale, *cloud.rotations.get(i)?))?;
    let towards = match facing {
        Facing::Point(eye) => sub(eye, cloud.positions[i]),
        Facing::Along(view) => view.map(|x| -x),
    };
    Some(if dot(axis, towards) < 0.0 { axis.map(|x| -x) } else { axis })
}

/// The shortest Gaussian axis, for a Gaussian without a neighbourhood that defines a plane.
fn fallback_fit(cloud: &Cloud, i: usize) -> Local {
    let scale = cloud.scales.get(i).copied().unwrap_or([1.0; 3]);
    let rot = cloud.rotations.get(i).copied().unwrap_or([1.0, 0.0, 0.0, 0.0]);
    Local { normal: shortest_axis(scale, rot), cue: 0.0, fallback: true, bulk: false }
}

/// The plane fit of Gaussian `i` at `p` over its neighbours `near` (squared distances and grid slots).
fn local_fit(
    cloud: &Cloud,
    (i, p): (usize, [f32; 3]),
    grid: &CellGrid,
    near: &[Neighbour],
    min_neighbours: usize,
) -> Local {
    let fallback = || fallback_fit(cloud, i);
    if near.len() < min_neighbours.max(3) {
        return fallback();
    }
    // Offsets from p in f64: the covariance of a small neighbourhood far from the origin.
    let offsets = || {
        near.iter().map(|&q| {
            let x = grid.position(slot(q));
            [0, 1, 2].map(|a| (x[a] - p[a]) as f64)
        })
    };
    let inv_count = 1.0 / near.len() as f64;
    let mut c = [0.0f64; 3];
    for d in offsets() {
        for a in 0..3 {
            c[a] += d[a];
        }
    }
    c = c.map(|x| x * inv_count);
    let mut sums = [0.0f64; 6];
    for d in offsets() {
        let e = [0, 1, 2].map(|a| d[a] - c[a]);
        let products = [e[0] * e[0], e[0] * e[1], e[0] * e[2], e[1] * e[1], e[1] * e[2], e[2] * e[2]];
        for (s, p) in sums.iter_mut().zip(products) {
            *s += p;
        }
    }
    let [xx, xy, xz, yy, yz, zz] = sums.map(|x| x * inv_count);
    let (values, v) = smallest_eigen([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]);
    let [l_min, l_mid, l_max] = values.map(|x| x as f32);
    // Collinear neighbours (a thin filament) do not define a plane.
    if !(l_mid > 1e-12) || !(l_mid > 0.05 * l_max) {
        return fallback();
    }
    let pca = v.map(|x| x as f32);
    let offset = c.map(|x| -x as f32);
    let cue = dot(pca, offset) / l_mid.sqrt();
    // On the surface of a filled volume the neighbourhood is a half ball: its centroid
    // offset (the density gradient, a first moment) is a steadier normal than the plane
    // fit (a second moment) when centres are randomly seeded, so blend towards it where
    // the asymmetry is strong. Surface-only captures have cue ≈ 0 and keep pure PCA.
    let w = smoothstep(0.3, 0.8, cue.abs());
    let normal = match normalize(offset) {
        Some(g) if w > 0.0 => {
            let s = cue.signum();
            normalize([0, 1, 2].map(|a| (1.0 - w) * s * pca[a] + w * g[a])).unwrap_or(pca)
        }
        _ => pca,
    };
    Local { normal, cue: if w > 0.0 { cue.abs() } else { cue }, fallback: false, bulk: l_min > 0.25 * l_mid }
}

/// The k nearest (cloud indices) kept for a Gaussian whose normal its neighbours orient.
type Kept = Option<Box<[u32]>>;

/// A density-gradient cue this strong orients a normal by itself.
const CONFIDENT: f32 = 0.05;

/// Orientation: flat Gaussians face the viewer already (`flat`); of the fitted ones (`fits`: cloud
/// index, plane fit, kept neighbours), a strong local density gradient decides (the
/// neighbourhood's centroid lies inside the material); weak ones follow their confidently
/// oriented neighbours (the k nearest within the distance cap, kept for exactly these), and what
/// is still undecided points away from the cloud's centroid.
fn orient(cloud: &Cloud, flat: Vec<Option<[f32; 3]>>, fits: &[(u32, Local, Kept)]) -> Vec<[f32; 3]> {
    let positions = &cloud.positions;
    let n = positions.len();
    // Fixed chunks summed in order: the same centroid on any number of threads.
    let chunk_sums: Vec<[f64; 3]> = positions
        .par_chunks(16_384)
        .map(|c| c.iter().fold([0.0f64; 3], |s, p| [0, 1, 2].map(|a| s[a] + p[a] as f64)))
        .collect();
    let sum = chunk_sums.iter().fold([0.0f64; 3], |s, c| [0, 1, 2].map(|a| s[a] + c[a]));
    let centroid = sum.map(|c| (c / n as f64) as f32);
    let mut oriented = flat;
    for (i, l, _) in fits {
        if l.cue.abs() > CONFIDENT {
            oriented[*i as usize] = Some(if l.cue > 0.0 { l.normal } else { l.normal.map(|x| -x) });
        }
    }
    let voted: Vec<(u32, [f32; 3])> = fits
        .par_iter()
        .with_min_len(256)
        .filter(|(_, l, _)| !(l.cue.abs() > CONFIDENT))
        .map(|(i, l, kept)| {
            (*i, by_neighbours(l, kept.as_deref().unwrap_or(&[]), &oriented, positions[*i as usize], centroid))
        })
        .collect();
    let mut normals: Vec<[f32; 3]> =
        oriented.par_iter().with_min_len(4096).map(|o| o.unwrap_or([0.0, 0.0, 1.0])).collect();
    for (i, nrm) in voted {
        normals[i as usize] = nrm;
    }
    normals
}

/// The orientation of a fit its own density gradient does not decide, from its neighbours `ids`.
fn by_neighbours(l: &Local, ids: &[u32], oriented: &[Option<[f32; 3]>], p: [f32; 3], centroid: [f32; 3]) -> [f32; 3] {
    let confident = ids.iter().filter_map(|&j| oriented[j as usize]);
    if l.bulk && !l.fallback {
        // Just under a surface (seen through the gaps between surface Gaussians) a
        // bulk Gaussian shades like the surface above it.
        let mut sum = [0.0f32; 3];
        for o in confident.clone() {
            for a in 0..3 {
                sum[a] += o[a];
            }
        }
        if let Some(avg) = normalize(sum) {
            return avg;
        }
    }
    let vote: f32 = confident.map(|o| dot(o, l.normal).signum()).sum();
    let sign = if vote != 0.0 { vote.signum() } else { dot(l.normal, sub(p, centroid)).signum() };
    let s = if sign == 0.0 { 1.0 } else { sign };
    normalize(l.normal.map(|x| x * s)).unwrap_or([0.0, 0.0, 1.0])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaussians::geometry::quat_to_rows;

    /// Every column of every quaternion (unnormalised, degenerate) against the full matrix.
    #[test]
    fn rotation_column_is_the_matrix_column() {
        let quats = [
            [1.0, 0.0, 0.0, 0.0],
            [0.3, -0.5, 0.8, 0.1],
            [2.0, 1.0, -3.0, 0.5],
            [0.0, 0.0, 0.0, 0.0],
            [f32::NAN, 1.0, 0.0, 0.0],
        ];
        for q in quats {
            let r = quat_to_rows(q);
            for a in 0..3 {
                let c = rotation_column(q, a);
                for k in 0..3 {
                    assert!((c[k] - r[k][a]).abs() < 1e-6, "{q:?} column {a}: {c:?} against {r:?}");
                }
            }
        }
    }
}
