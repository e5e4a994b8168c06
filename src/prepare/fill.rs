//! Interior fill (paper §3.1.1, §3.2 "Initialization"): new Gaussians inside a mesh (by
//! generalized winding number) or inside a capture (by the density field of eq. 2, a boundary
//! threshold τ_d and a flood fill from outside).

use rayon::prelude::*;

use super::mesh::winding::WindingNumber;
use super::nearest::NearestSurface;
use super::AssetError;
use crate::formats::mesh::Mesh;
use crate::gaussians::geometry::rotated_diagonal;
use crate::gaussians::Cloud;

/// Refuse grids larger than this many points (about 2 GB of density floats at 512³).
pub const MAX_GRID_POINTS: usize = 512 * 512 * 512;

/// A regular grid of cell centres `lo + (i + ½)·h`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    pub lo: [f32; 3],
    pub h: f32,
    pub n: [usize; 3],
}

impl Grid {
    /// Cells of size `h` covering `[lo, hi]` plus `margin` cells on each side.
    pub fn covering(lo: [f32; 3], hi: [f32; 3], h: f32, margin: usize, what: &str) -> Result<Grid, AssetError> {
        if !(h.is_finite() && h > 0.0) || lo.iter().chain(&hi).any(|v| !v.is_finite()) {
            return Err(AssetError::invalid(what, format!("grid spacing {h} or bounds are not finite and positive")));
        }
        let n: [usize; 3] = std::array::from_fn(|k| ((hi[k] - lo[k]) / h).ceil().max(1.0) as usize + 2 * margin);
        let total = n.iter().try_fold(1usize, |acc, &v| acc.checked_mul(v)).unwrap_or(usize::MAX);
        if total > MAX_GRID_POINTS {
            return Err(AssetError::invalid(
                what,
                format!(
                    "a {}×{}×{} grid at spacing {h} m exceeds {MAX_GRID_POINTS} points; use a larger dx",
                    n[0], n[1], n[2]
                ),
            ));
        }
        let lo = std::array::from_fn(|k| lo[k] - margin as f32 * h);
        Ok(Grid { lo, h, n })
    }

    pub fn len(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.n[1] + j) * self.n[0] + i
    }

    pub fn center(&self, i: usize, j: usize, k: usize) -> [f32; 3] {
        [
            self.lo[0] + (i as f32 + 0.5) * self.h,
            self.lo[1] + (j as f32 + 0.5) * self.h,
            self.lo[2] + (k as f32 + 0.5) * self.h,
        ]
    }

    pub fn cell_of(&self, p: [f32; 3]) -> [i64; 3] {
        std::array::from_fn(|a| ((p[a] - self.lo[a]) / self.h).floor() as i64)
    }
}

/// Interior points of a mesh: grid cell centres with winding number > ½, spacing `h`
/// (the sim's dx over the cube root of particles per cell).
pub fn mesh_interior_points(mesh: &Mesh, h: f32) -> Result<Vec<[f32; 3]>, AssetError> {
    let (lo, hi) = mesh.bounds().ok_or_else(|| AssetError::invalid("mesh fill", "mesh has no triangles"))?;
    let grid = Grid::covering(lo, hi, h, 0, "mesh fill")?;
    let wn = WindingNumber::new(mesh);
    // One z-slab per task keeps the BVH hot in cache and gives rayon enough parallel work.
    let slabs: Vec<Vec<[f32; 3]>> = (0..grid.n[2])
        .into_par_iter()
        .map(|k| {
            let mut inside = Vec::new();
            for j in 0..grid.n[1] {
                for i in 0..grid.n[0] {
                    let p = grid.center(i, j, k);
                    if wn.at(p) > 0.5 {
                        inside.push(p);
                    }
                }
            }
            inside
        })
        .collect();
    Ok(slabs.concat())
}

/// Appends interior Gaussians at `points` to `cloud`: spherical, σ = ½·h (so neighbours overlap
/// at one σ), opaque, coloured like the nearest surface Gaussian until a texture step recolours
/// them, flagged `interior`. Returns that nearest surface Gaussian of each new one (exact within
/// four spacings of the surface, to about √3 spacings deeper: see [`NearestSurface`]).
pub fn append_interior(cloud: &mut Cloud, points: &[[f32; 3]], h: f32) -> Vec<Option<usize>> {
    let nearest: Vec<Option<usize>> =
        NearestSurface::surface_of(cloud, h).nearest_all(points).into_iter().map(|n| n.map(|n| n.index)).collect();
    let rest = cloud.sh_rest_per_channel() * 3;
    cloud.reserve(points.len());
    for (&p, near) in points.iter().zip(&nearest) {
        cloud.positions.push(p);
        cloud.scales.push([0.5 * h; 3]);
        cloud.rotations.push([1.0, 0.0, 0.0, 0.0]);
        cloud.opacities.push(1.0);
        cloud.sh_dc.push(near.map(|i| cloud.sh_dc[i]).unwrap_or([0.0; 3]));
        cloud.sh_rest.extend(std::iter::repeat_n(0.0, rest));
        cloud.material_ids.push(near.map(|i| cloud.material_ids[i]).unwrap_or(0));
        cloud.interior.push(true);
        if let Some(n) = cloud.normals.as_mut() {
            n.push([0.0; 3]);
        }
    }
    // Extra per-Gaussian attributes of a capture (e.g. a trainer's own channels) have no value
    // for Gaussians it never saw: 0 keeps every array the cloud's length.
    for extra in &mut cloud.extras {
        extra.values.resize(cloud.positions.len(), 0.0);
    }
    nearest
}

/// Parameters of the capture fill.
#[derive(Debug, Clone, Copy)]
pub struct SplatFillOptions {
    /// Grid cell size (m); new Gaussians are one per interior cell.
    pub cell: f32,
    /// Boundary threshold τ_d on d(x) of eq. 2.
    pub tau_d: f32,
    /// Gaussians are evaluated out to this many σ along their largest axis…
    pub sigmas: f32,
    /// …but never further than this many cells (huge covariances cannot stall the fill).
    pub max_radius_cells: usize,
    /// Gaussians below this opacity add nothing to the boundary.
    pub min_opacity: f32,
}

impl SplatFillOptions {
    pub fn with_cell(cell: f32) -> Self {
        Self { cell, tau_d: 0.3, sigmas: 3.0, max_radius_cells: 6, min_opacity: 0.02 }
    }
}

/// What the capture fill found.
#[derive(Debug, Clone)]
pub struct SplatFill {
    pub grid: Grid,
    pub boundary_cells: usize,
    pub interior: Vec<[f32; 3]>,
}

/// Σ⁻¹ = R diag(1/s²) Rᵀ of a Gaussian with scales floored to `min_scale`.
fn inverse_covariance(q: [f32; 4], s: [f32; 3], min_scale: f32) -> [[f32; 3]; 3] {
    let inv: [f32; 3] = std::array::from_fn(|a| {
        let v = if s[a].is_finite() { s[a].max(min_scale) } else { min_scale };
        1.0 / (v * v)
    });
    let m = rotated_diagonal(q, inv);
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// The density field d(x) of eq. 2 at every cell centre, each Gaussian evaluated only within
/// its clamped extent.
pub fn density_field(cloud: &Cloud, grid: &Grid, opts: &SplatFillOptions) -> Vec<f32> {
    // A grid cannot see a shell thinner than its cells: flooring every axis at half a cell
    // makes thin surface Gaussians close the boundary (and zero scales harmless).
    let min_scale = 0.5 * grid.h;
    let radius_cap = opts.max_radius_cells as f32 * grid.h;
    let chunk = (cloud.len() / (4 * rayon::current_num_threads().max(1))).max(4096);
    let indices: Vec<usize> = (0..cloud.len()).collect();
    indices
        .par_chunks(chunk)
        .fold(
            || vec![0.0f32; grid.len()],
            |mut field, ids| {
                for &g in ids {
                    splat_one(cloud, g, grid, opts, min_scale, radius_cap, &mut field);
                }
                field
            },
        )
        .reduce(
            || vec![0.0f32; grid.len()],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                a
            },
        )
}

fn splat_one(
    cloud: &Cloud,
    g: usize,
    grid: &Grid,
    opts: &SplatFillOptions,
    min_scale: f32,
    cap: f32,
    field: &mut [f32],
) {
    let alpha = cloud.opacities[g];
    let p = cloud.positions[g];
    if !(alpha >= opts.min_opacity) || p.iter().any(|v| !v.is_finite()) {
        return;
    }
    let s = cloud.scales[g];
    let largest = s.iter().copied().filter(|v| v.is_finite()).fold(min_scale, f32::max);
    let radius = (opts.sigmas * largest).min(cap);
    let inv = inverse_covariance(cloud.rotations[g], s, min_scale);
    let lo = grid.cell_of([p[0] - radius, p[1] - radius, p[2] - radius]);
    let hi = grid.cell_of([p[0] + radius, p[1] + radius, p[2] + radius]);
    let clamp = |v: i64, a: usize| v.clamp(0, grid.n[a] as i64 - 1) as usize;
    // Entirely outside the grid on some axis: nothing to add.
    if (0..3).any(|a| hi[a] < 0 || lo[a] >= grid.n[a] as i64) {
        return;
    }
    for k in clamp(lo[2], 2)..=clamp(hi[2], 2) {
        for j in clamp(lo[1], 1)..=clamp(hi[1], 1) {
            for i in clamp(lo[0], 0)..=clamp(hi[0], 0) {
                let c = grid.center(i, j, k);
                let d = [c[0] - p[0], c[1] - p[1], c[2] - p[2]];
                let mut m = 0.0;
                for a in 0..3 {
                    for b in 0..3 {
                        m += d[a] * inv[a][b] * d[b];
                    }
                }
                if m < 2.0 * opts.sigmas * opts.sigmas {
                    field[grid.index(i, j, k)] += alpha * (-0.5 * m).exp();
                }
            }
        }
    }
}

/// Boundary = cells with d ≥ τ_d; interior = the other cells a 6-connected flood fill from the
/// grid's border cannot reach. The grid has a one-cell empty margin so the outside is connected.
pub fn splat_interior(cloud: &Cloud, opts: &SplatFillOptions) -> Result<SplatFill, AssetError> {
    let (lo, hi) = cloud.bounds().ok_or_else(|| AssetError::invalid("splat fill", "the cloud is empty"))?;
    let grid = Grid::covering(lo, hi, opts.cell, 2, "splat fill")?;
    let field = density_field(cloud, &grid, opts);
    let boundary: Vec<bool> = field.iter().map(|&d| d >= opts.tau_d).collect();
    let mut outside = vec![false; grid.len()];
    let mut stack = Vec::new();
    let [nx, ny, nz] = grid.n;
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let border = i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1;
                let id = grid.index(i, j, k);
                if border && !boundary[id] && !outside[id] {
                    outside[id] = true;
                    stack.push((i, j, k));
                }
            }
        }
    }
    while let Some((i, j, k)) = stack.pop() {
        let mut visit = |i: usize, j: usize, k: usize| {
            let id = grid.index(i, j, k);
            if !boundary[id] && !outside[id] {
                outside[id] = true;
                stack.push((i, j, k));
            }
        };
        if i > 0 {
            visit(i - 1, j, k);
        }
        if i + 1 < nx {
            visit(i + 1, j, k);
        }
        if j > 0 {
            visit(i, j - 1, k);
        }
        if j + 1 < ny {
            visit(i, j + 1, k);
        }
        if k > 0 {
            visit(i, j, k - 1);
        }
        if k + 1 < nz {
            visit(i, j, k + 1);
        }
    }
    let mut interior = Vec::new();
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let id = grid.index(i, j, k);
                if !boundary[id] && !outside[id] {
                    interior.push(grid.center(i, j, k));
                }
            }
        }
    }
    Ok(SplatFill { grid, boundary_cells: boundary.iter().filter(|&&b| b).count(), interior })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::formats::mesh::MeshMaterial;
    use crate::prepare::mesh::sample::frame_quaternion;
    use crate::prepare::mesh::winding::tests::icosphere;

    fn mesh_from(tris: Vec<[[f32; 3]; 3]>) -> Mesh {
        let n = tris.len();
        Mesh {
            positions: tris.iter().flatten().copied().collect(),
            uvs: vec![[0.0; 2]; 3 * n],
            colors: vec![[1.0; 4]; 3 * n],
            triangles: (0..n as u32).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect(),
            triangle_material: vec![0; n],
            triangle_node: vec![0; n],
            materials: vec![MeshMaterial {
                name: "m".into(),
                base_color: [1.0; 4],
                base_color_texture: None,
                shininess: None,
            }],
            node_names: vec!["n".into()],
            textures: vec![],
            vertex_attributes: vec![],
            skipped_primitives: 0,
            warnings: Vec::new(),
        }
    }

    /// An axis-aligned box as 12 outward triangles.
    fn box_tris(size: [f32; 3]) -> Vec<[[f32; 3]; 3]> {
        let h = size.map(|s| s / 2.0);
        let v = |x: f32, y: f32, z: f32| [x * h[0], y * h[1], z * h[2]];
        let quads = [
            [v(-1., -1., -1.), v(-1., 1., -1.), v(1., 1., -1.), v(1., -1., -1.)],
            [v(-1., -1., 1.), v(1., -1., 1.), v(1., 1., 1.), v(-1., 1., 1.)],
            [v(-1., -1., -1.), v(1., -1., -1.), v(1., -1., 1.), v(-1., -1., 1.)],
            [v(-1., 1., -1.), v(-1., 1., 1.), v(1., 1., 1.), v(1., 1., -1.)],
            [v(-1., -1., -1.), v(-1., -1., 1.), v(-1., 1., 1.), v(-1., 1., -1.)],
            [v(1., -1., -1.), v(1., 1., -1.), v(1., 1., 1.), v(1., -1., 1.)],
        ];
        quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect()
    }

    fn icosphere_volume(tris: &[[[f32; 3]; 3]]) -> f64 {
        tris.iter()
            .map(|[a, b, c]| {
                let det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                    + a[2] * (b[0] * c[1] - b[1] * c[0]);
                det as f64 / 6.0
            })
            .sum()
    }

    #[test]
    fn mesh_fill_volume_matches_within_two_percent() {
        let h = 0.02;
        // Closed box.
        let tris = box_tris([1.0, 0.6, 0.4]);
        let v = mesh_interior_points(&mesh_from(tris), h).unwrap().len() as f64 * (h as f64).powi(3);
        assert!((v / 0.24 - 1.0).abs() < 0.02, "box volume {v}");
        // Icosahedron-like closed sphere (its exact polyhedral volume).
        let tris = icosphere(2, 0.5);
        let exact = icosphere_volume(&tris);
        let v = mesh_interior_points(&mesh_from(tris), h).unwrap().len() as f64 * (h as f64).powi(3);
        assert!((v / exact - 1.0).abs() < 0.02, "sphere volume {v} vs {exact}");
        // The bare 20-face icosahedron.
        let tris = icosphere(0, 0.5);
        let exact = icosphere_volume(&tris);
        let v = mesh_interior_points(&mesh_from(tris), h).unwrap().len() as f64 * (h as f64).powi(3);
        assert!((v / exact - 1.0).abs() < 0.02, "icosahedron volume {v} vs {exact}");
        // Open: the sphere with a hole of 4 triangles still fills to its closed volume.
        let mut tris = icosphere(2, 0.5);
        let exact = icosphere_volume(&tris);
        tris.truncate(tris.len() - 4);
        let v = mesh_interior_points(&mesh_from(tris), h).unwrap().len() as f64 * (h as f64).powi(3);
        assert!((v / exact - 1.0).abs() < 0.02, "open sphere volume {v} vs {exact}");
    }

    /// Flat surface Gaussians on a sphere of radius `r` (a synthetic capture).
    pub(crate) fn sphere_capture(r: f32, spacing: f32) -> Cloud {
        let n = (4.0 * std::f32::consts::PI * r * r / (spacing * spacing)) as usize;
        let mut cloud = Cloud::with_capacity(n, 0);
        for i in 0..n {
            let z = 1.0 - (2.0 * i as f32 + 1.0) / n as f32;
            let rho = (1.0 - z * z).sqrt();
            let phi = i as f32 * std::f32::consts::PI * (3.0 - 5f32.sqrt());
            let nrm = [rho * phi.cos(), rho * phi.sin(), z];
            let helper = if nrm[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
            let t1 = crate::formats::mesh::cross(helper, nrm);
            let t1 = t1.map(|v| v / crate::formats::mesh::norm(t1));
            let t2 = crate::formats::mesh::cross(nrm, t1);
            cloud.positions.push(nrm.map(|v| v * r));
            cloud.scales.push([spacing * 0.6, spacing * 0.6, spacing * 0.02]);
            cloud.rotations.push(frame_quaternion(t1, t2, nrm));
            cloud.opacities.push(0.9);
            cloud.sh_dc.push([0.0; 3]);
            cloud.material_ids.push(0);
            cloud.interior.push(false);
        }
        cloud
    }

    #[test]
    fn splat_fill_has_no_holes_and_nothing_outside() {
        let r = 0.5;
        let cell = 0.025;
        let cloud = sphere_capture(r, 0.015);
        let fill = splat_interior(&cloud, &SplatFillOptions::with_cell(cell)).unwrap();
        assert!(fill.boundary_cells > 0);
        // Nothing outside the surface.
        let outside = fill.interior.iter().filter(|p| crate::formats::mesh::norm(**p) > r).count();
        assert_eq!(outside, 0);
        // No holes: every cell centre deeper than two cells inside is filled.
        let g = fill.grid;
        let filled: std::collections::HashSet<[i64; 3]> = fill.interior.iter().map(|&p| g.cell_of(p)).collect();
        let mut deep = 0;
        for k in 0..g.n[2] {
            for j in 0..g.n[1] {
                for i in 0..g.n[0] {
                    let c = g.center(i, j, k);
                    if crate::formats::mesh::norm(c) < r - 2.0 * cell {
                        deep += 1;
                        assert!(filled.contains(&[i as i64, j as i64, k as i64]), "hole at {c:?}");
                    }
                }
            }
        }
        assert!(deep > 1000);
        // The filled volume is the sphere less the boundary shell (≤ 2 cells thick).
        let v = fill.interior.len() as f64 * (cell as f64).powi(3);
        let outer = 4.0 / 3.0 * std::f64::consts::PI * (r as f64).powi(3);
        let inner = 4.0 / 3.0 * std::f64::consts::PI * (r as f64 - 2.0 * cell as f64).powi(3);
        assert!(v <= outer && v >= inner, "filled volume {v} not in [{inner}, {outer}]");
    }

    #[test]
    fn degenerate_covariances_do_not_hang_or_explode() {
        let mut cloud = sphere_capture(0.5, 0.03);
        cloud.scales[0] = [1e6, 1e6, 1e6];
        cloud.scales[1] = [0.0, 0.0, 0.0];
        cloud.scales[2] = [f32::NAN, 1.0, f32::INFINITY];
        cloud.rotations[3] = [0.0; 4];
        let start = std::time::Instant::now();
        let fill = splat_interior(&cloud, &SplatFillOptions::with_cell(0.03)).unwrap();
        assert!(start.elapsed().as_secs() < 10);
        assert!(!fill.interior.is_empty());
    }
}
