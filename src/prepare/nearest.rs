//! Nearest surface Gaussian of a point: exact near the surface, grid-approximate deep inside.
//!
//! A k-d tree answers "nearest within r" quickly only while r is small: deep inside a closed
//! capture every surface Gaussian is almost equally far (at the centre of a sphere, all are), so
//! an exact unbounded query visits most of the tree. Filling a 1M-splat sphere made 500k such
//! queries and ran for over ten minutes. Here queries are exact within [`NearestSurface::exact_radius`]
//! (a bounded k-d search) and, beyond it, read from a seed field built by jump flooding over a
//! regular grid (Rong & Tan 2006, with the two extra "+2" passes), which is O(cells · log n)
//! whatever the geometry. Beyond the exact radius the answer is a surface Gaussian whose
//! distance is within about √3 field cells of the true nearest one: good enough for what deep
//! queries are used for (a placeholder colour, an inherited label).

use std::num::NonZeroUsize;
use std::sync::OnceLock;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::gaussians::Cloud;

/// The seed field has at most this many cells along its longest axis (memory: 8 bytes a cell
/// while it is built, 4 after).
const MAX_FIELD_CELLS_PER_AXIS: usize = 256;
const NONE: u32 = u32::MAX;

/// Nearest-point queries over a chosen subset of a cloud's Gaussians.
pub struct NearestSurface {
    /// Cloud index of each tree item.
    ids: Vec<usize>,
    positions: Vec<[f32; 3]>,
    tree: Option<ImmutableKdTree<f32, 3>>,
    /// Queries are exact when the nearest point is at most this far.
    exact_radius: f32,
    /// Requested field cell size; coarsened so that no axis exceeds [`MAX_FIELD_CELLS_PER_AXIS`].
    field_cell: f32,
    field: OnceLock<SeedField>,
}

/// A hit: the cloud index and the distance to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    pub index: usize,
    pub distance: f32,
}

impl NearestSurface {
    /// Over the surface (non-interior) Gaussians; `cell` is a length of the scale of the fill
    /// spacing: exact within 4 cells, approximate (to about √3 cells) beyond.
    pub fn surface_of(cloud: &Cloud, cell: f32) -> Self {
        Self::over(cloud, cell, |i| !cloud.interior[i])
    }

    /// Over the interior Gaussians instead.
    pub fn interior_of(cloud: &Cloud, cell: f32) -> Self {
        Self::over(cloud, cell, |i| cloud.interior[i])
    }

    fn over(cloud: &Cloud, cell: f32, select: impl Fn(usize) -> bool) -> Self {
        let ids: Vec<usize> =
            (0..cloud.len()).filter(|&i| select(i) && cloud.positions[i].iter().all(|v| v.is_finite())).collect();
        let positions: Vec<[f32; 3]> = ids.iter().map(|&i| cloud.positions[i]).collect();
        let tree = (!positions.is_empty()).then(|| ImmutableKdTree::new_from_slice(&positions));
        let cell = if cell.is_finite() && cell > 0.0 { cell } else { f32::MAX };
        Self { ids, positions, tree, exact_radius: 4.0 * cell, field_cell: cell, field: OnceLock::new() }
    }

    pub fn exact_radius(&self) -> f32 {
        self.exact_radius
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The nearest point within `radius` (inclusive), exactly; `None` when there is none.
    pub fn within(&self, p: [f32; 3], radius: f32) -> Option<Nearest> {
        let tree = self.tree.as_ref()?;
        if !(radius >= 0.0) || p.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let hit = tree.nearest_n_within::<SquaredEuclidean>(&p, radius * radius, NonZeroUsize::MIN, true);
        hit.first().map(|h| Nearest { index: self.ids[h.item as usize], distance: h.distance.sqrt() })
    }

    /// The nearest point: exact when it is within the exact radius, else from the seed field.
    pub fn nearest(&self, p: [f32; 3]) -> Option<Nearest> {
        self.within(p, self.exact_radius).or_else(|| self.seeded(p))
    }

    /// The field's answer (for points with nothing within the exact radius).
    fn seeded(&self, p: [f32; 3]) -> Option<Nearest> {
        if self.tree.is_none() || p.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let seed = self.field().seed_near(p)?;
        let q = self.positions[seed as usize];
        let distance = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>().sqrt();
        Some(Nearest { index: self.ids[seed as usize], distance })
    }

    /// [`Self::nearest`] for many points in parallel. The seed field, when any point needs it, is
    /// built between the exact and the deep queries, so its own parallel passes have every thread
    /// (built lazily inside the parallel loop, the other threads would wait on it).
    pub fn nearest_all(&self, points: &[[f32; 3]]) -> Vec<Option<Nearest>> {
        let exact: Vec<Option<Nearest>> = points.par_iter().map(|&p| self.within(p, self.exact_radius)).collect();
        if self.tree.is_some() && exact.iter().any(|n| n.is_none()) {
            self.field();
        }
        exact.into_par_iter().zip(points).map(|(hit, &p)| hit.or_else(|| self.seeded(p))).collect()
    }

    fn field(&self) -> &SeedField {
        self.field.get_or_init(|| SeedField::build(&self.positions, self.field_cell))
    }
}

/// A cell's seed: the point's position (kept beside its id so a flooding pass reads neighbouring
/// cells only, never the scattered point array) and its index, [`NONE`] for no seed yet.
#[derive(Clone, Copy)]
struct Seed {
    p: [f32; 3],
    id: u32,
}

const EMPTY: Seed = Seed { p: [0.0; 3], id: NONE };

/// For every cell of a grid, the point nearest its centre (approximately), by jump flooding.
struct SeedField {
    lo: [f32; 3],
    h: f32,
    n: [usize; 3],
    cells: Vec<Seed>,
}

impl SeedField {
    fn build(points: &[[f32; 3]], cell: f32) -> SeedField {
        let mut lo = [f32::MAX; 3];
        let mut hi = [f32::MIN; 3];
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
        let h = cell.max(extent / MAX_FIELD_CELLS_PER_AXIS as f32).max(f32::MIN_POSITIVE);
        let n: [usize; 3] = std::array::from_fn(|a| (((hi[a] - lo[a]) / h).floor() as usize + 1).max(1));
        let mut field = SeedField { lo, h, n, cells: vec![EMPTY; n[0] * n[1] * n[2]] };
        // Each occupied cell starts with its point nearest the cell centre.
        for (i, p) in points.iter().enumerate() {
            let c = field.cell_of(*p);
            let centre = field.centre(c);
            let id = field.index(c);
            let current = field.cells[id];
            if current.id == NONE || dist2(centre, *p) < dist2(centre, current.p) {
                field.cells[id] = Seed { p: *p, id: i as u32 };
            }
        }
        let longest = n.iter().copied().max().unwrap_or(1);
        let mut steps = Vec::new();
        let mut k = longest.next_power_of_two() / 2;
        while k >= 1 {
            steps.push(k);
            k /= 2;
        }
        steps.extend([2, 1]);
        let mut next = vec![EMPTY; field.cells.len()];
        for &k in &steps {
            field.flood_pass(k, &mut next);
            std::mem::swap(&mut field.cells, &mut next);
        }
        field
    }

    fn index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.n[1] + c[1]) * self.n[0] + c[0]
    }

    fn centre(&self, c: [usize; 3]) -> [f32; 3] {
        std::array::from_fn(|a| self.lo[a] + (c[a] as f32 + 0.5) * self.h)
    }

    /// The (clamped) cell of a point.
    fn cell_of(&self, p: [f32; 3]) -> [usize; 3] {
        std::array::from_fn(|a| {
            let x = ((p[a] - self.lo[a]) / self.h).floor();
            if x.is_nan() {
                0
            } else {
                (x.max(0.0) as usize).min(self.n[a] - 1)
            }
        })
    }

    /// One jump-flooding pass with step `k`: each cell takes the best seed of the 27 cells at
    /// offsets {-k, 0, k}³. z-slabs run in parallel (they only read the previous pass).
    fn flood_pass(&self, k: usize, out: &mut [Seed]) {
        let [nx, ny, nz] = self.n;
        let k = k as isize;
        let axis = |v: usize, d: isize, len: usize| {
            let w = v as isize + d;
            (w >= 0 && w < len as isize).then_some(w as usize)
        };
        out.par_chunks_mut(nx * ny).enumerate().for_each(|(z, slab)| {
            let zs: Vec<usize> = [-k, 0, k].iter().filter_map(|&d| axis(z, d, nz)).collect();
            for y in 0..ny {
                let ys: Vec<usize> = [-k, 0, k].iter().filter_map(|&d| axis(y, d, ny)).collect();
                for x in 0..nx {
                    let centre = self.centre([x, y, z]);
                    let mut best = EMPTY;
                    let mut best_d = f32::INFINITY;
                    for &zz in &zs {
                        for &yy in &ys {
                            let row = (zz * ny + yy) * nx;
                            for d in [-k, 0, k] {
                                let Some(xx) = axis(x, d, nx) else { continue };
                                let s = self.cells[row + xx];
                                if s.id != NONE {
                                    let dd = dist2(centre, s.p);
                                    if dd < best_d {
                                        best = s;
                                        best_d = dd;
                                    }
                                }
                            }
                        }
                    }
                    slab[y * nx + x] = best;
                }
            }
        });
    }

    fn seed_near(&self, p: [f32; 3]) -> Option<u32> {
        let s = self.cells[self.index(self.cell_of(p))];
        (s.id != NONE).then_some(s.id)
    }
}

fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prepare::fill::tests::sphere_capture;

    fn brute(cloud: &Cloud, p: [f32; 3]) -> (usize, f32) {
        (0..cloud.len())
            .filter(|&i| !cloud.interior[i])
            .map(|i| (i, (0..3).map(|a| (p[a] - cloud.positions[i][a]).powi(2)).sum::<f32>().sqrt()))
            .fold((usize::MAX, f32::INFINITY), |b, c| if c.1 < b.1 { c } else { b })
    }

    /// Exact within the exact radius, within √3 field cells (plus nothing) beyond it, on a
    /// sphere shell: the geometry that makes unbounded k-d queries degenerate.
    #[test]
    fn exact_near_the_surface_and_close_deep_inside() {
        let cloud = sphere_capture(0.5, 0.02);
        let cell = 0.03;
        let nearest = NearestSurface::surface_of(&cloud, cell);
        let mut worst_deep = 0.0f32;
        let mut exact = 0;
        for i in 0..2000 {
            // Points on a spiral from the centre to beyond the shell.
            let t = i as f32 / 2000.0;
            let r = 0.7 * t;
            let (th, ph) = (i as f32 * 2.399, (1.0 - 2.0 * t).acos());
            let p = [r * ph.sin() * th.cos(), r * ph.sin() * th.sin(), r * ph.cos()];
            let (bi, bd) = brute(&cloud, p);
            let hit = nearest.nearest(p).unwrap();
            if bd <= nearest.exact_radius() {
                assert_eq!(hit.distance, bd, "exact query at {p:?}");
                assert!(hit.index == bi || hit.distance == bd);
                exact += 1;
            } else {
                assert!(hit.distance >= bd);
                worst_deep = worst_deep.max(hit.distance - bd);
            }
        }
        assert!(exact > 200, "{exact} exact queries");
        assert!(worst_deep <= 3f32.sqrt() * cell, "deep error {worst_deep} > √3 cells");
        // The centre of the sphere: every surface point is 0.5 away.
        let centre = nearest.nearest([0.0; 3]).unwrap();
        assert!((centre.distance - 0.5).abs() < 1e-4);
    }

    #[test]
    fn bounded_queries_and_empty_sets() {
        let cloud = sphere_capture(0.5, 0.05);
        let nearest = NearestSurface::surface_of(&cloud, 0.05);
        assert!(nearest.within([0.0; 3], 0.4).is_none());
        let hit = nearest.within([0.0, 0.0, 0.45], 0.1).unwrap();
        assert!((hit.distance - brute(&cloud, [0.0, 0.0, 0.45]).1).abs() < 1e-6);
        let interior = NearestSurface::interior_of(&cloud, 0.05);
        assert!(interior.is_empty() && interior.nearest([0.0; 3]).is_none());
        assert!(nearest.within([f32::NAN, 0.0, 0.0], 1.0).is_none());
    }

    /// The degenerate case that used to take minutes: 200k points on a sphere, 100k queries
    /// filling its inside. Bounded: the whole batch must take well under a minute even unoptimised.
    #[test]
    fn deep_queries_inside_a_dense_shell_are_fast() {
        let cloud = sphere_capture(0.5, 0.0035);
        assert!(cloud.len() > 200_000);
        let nearest = NearestSurface::surface_of(&cloud, 0.02);
        let points: Vec<[f32; 3]> = (0..100_000)
            .map(|i| {
                let t = i as f32 / 100_000.0;
                [0.45 * (t * 91.0).sin() * t, 0.45 * (t * 37.0).cos() * t, 0.9 * t - 0.45]
            })
            .collect();
        let start = std::time::Instant::now();
        let hits = nearest.nearest_all(&points);
        assert!(hits.iter().all(|h| h.is_some_and(|h| h.distance > 0.0)));
        assert!(start.elapsed().as_secs() < 60, "{:?}", start.elapsed());
    }
}
