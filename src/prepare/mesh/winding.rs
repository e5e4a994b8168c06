//! Generalized winding numbers (Jacobson et al. 2013) with the hierarchical far-field
//! approximation of Barill et al. 2018: w(q) = Σ Ω_t(q) / 4π, exact for near triangles, and a
//! dipole (area-weighted normal at the area centroid) for BVH nodes far from q. The dipole alone
//! (no higher-order terms) is accurate to about 1 % at `beta = 3`, far more than an inside test at
//! w = 0.5 needs; triangles near q, which decide that test, are always summed exactly.
//!
//! w is 1 inside a closed, consistently oriented mesh, 0 outside, and degrades gracefully on
//! open, non-manifold and self-intersecting meshes (holes give fractional values ~0.5 at
//! the hole), so `w > 0.5` is a robust inside test for real-world assets.

use crate::formats::mesh::{cross, dot, norm, sub, Mesh};

/// Leaves hold at most this many triangles.
const LEAF_SIZE: usize = 8;

#[derive(Debug, Clone)]
struct Node {
    lo: [f32; 3],
    hi: [f32; 3],
    /// Area-weighted centroid and Σ ½ (b−a)×(c−a) (the dipole).
    center: [f32; 3],
    area_normal: [f32; 3],
    /// Max distance from `center` to any vertex below.
    radius: f32,
    /// Leaf: `first..first+count` into `order`; inner: children `left`, `left + 1`… stored as indices.
    first: u32,
    count: u32,
    left: u32,
    right: u32,
}

/// A BVH over a mesh's triangles with per-node dipoles.
#[derive(Debug, Clone)]
pub struct WindingNumber {
    tris: Vec<[[f32; 3]; 3]>,
    nodes: Vec<Node>,
    order: Vec<u32>,
    /// Far-field acceptance: a node is far when |q − c| > beta · radius.
    pub beta: f32,
}

impl WindingNumber {
    pub fn new(mesh: &Mesh) -> Self {
        let tris: Vec<[[f32; 3]; 3]> = (0..mesh.triangles.len()).map(|t| mesh.triangle(t)).collect();
        Self::from_triangles(tris)
    }

    pub fn from_triangles(tris: Vec<[[f32; 3]; 3]>) -> Self {
        let mut order: Vec<u32> = (0..tris.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * tris.len() / LEAF_SIZE + 1);
        if !tris.is_empty() {
            build(&tris, &mut order, 0, tris.len(), &mut nodes);
        }
        Self { tris, nodes, order, beta: 3.0 }
    }

    /// The winding number at `q` (≈1 inside, ≈0 outside).
    pub fn at(&self, q: [f32; 3]) -> f32 {
        if self.nodes.is_empty() {
            return 0.0;
        }
        let mut total = 0.0f64;
        let mut stack = vec![0u32];
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i as usize];
            let d = sub(node.center, q);
            let dist = norm(d);
            if dist > self.beta * node.radius && !inside_box(q, node) {
                total += dot(node.area_normal, d) as f64 / (dist as f64).powi(3);
            } else if node.count > 0 {
                for &t in &self.order[node.first as usize..(node.first + node.count) as usize] {
                    total += solid_angle(self.tris[t as usize], q);
                }
            } else {
                stack.push(node.left);
                stack.push(node.right);
            }
        }
        (total / (4.0 * std::f64::consts::PI)) as f32
    }

    /// The exact (all-pairs) winding number, for tests.
    pub fn exact(&self, q: [f32; 3]) -> f32 {
        (self.tris.iter().map(|&t| solid_angle(t, q)).sum::<f64>() / (4.0 * std::f64::consts::PI)) as f32
    }
}

fn inside_box(q: [f32; 3], n: &Node) -> bool {
    (0..3).all(|a| q[a] >= n.lo[a] && q[a] <= n.hi[a])
}

/// Signed solid angle of a triangle seen from q (Van Oosterom & Strackee 1983).
fn solid_angle([a, b, c]: [[f32; 3]; 3], q: [f32; 3]) -> f64 {
    let to64 = |v: [f32; 3]| [v[0] as f64, v[1] as f64, v[2] as f64];
    let (a, b, c) = (to64(sub(a, q)), to64(sub(b, q)), to64(sub(c, q)));
    let len = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let d = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let (la, lb, lc) = (len(a), len(b), len(c));
    let det =
        a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
    let denom = la * lb * lc + d(a, b) * lc + d(b, c) * la + d(c, a) * lb;
    2.0 * det.atan2(denom)
}

fn build(tris: &[[[f32; 3]; 3]], order: &mut [u32], first: usize, count: usize, nodes: &mut Vec<Node>) -> u32 {
    let slice = &mut order[first..first + count];
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    let (mut area_sum, mut centroid, mut area_normal) = (0.0f64, [0.0f64; 3], [0.0f32; 3]);
    for &t in slice.iter() {
        let [a, b, c] = tris[t as usize];
        for v in [a, b, c] {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        let n = cross(sub(b, a), sub(c, a));
        let area = 0.5 * norm(n) as f64;
        for k in 0..3 {
            area_normal[k] += 0.5 * n[k];
            centroid[k] += area * (a[k] + b[k] + c[k]) as f64 / 3.0;
        }
        area_sum += area;
    }
    let center: [f32; 3] = if area_sum > 0.0 {
        std::array::from_fn(|k| (centroid[k] / area_sum) as f32)
    } else {
        std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]))
    };
    let radius = slice.iter().flat_map(|&t| tris[t as usize]).map(|v| norm(sub(v, center))).fold(0.0f32, f32::max);
    let index = nodes.len() as u32;
    nodes.push(Node { lo, hi, center, area_normal, radius, first: first as u32, count: 0, left: 0, right: 0 });
    if count <= LEAF_SIZE {
        nodes[index as usize].count = count as u32;
        return index;
    }
    // Split at the median along the longest axis of the box.
    let axis = (0..3).max_by(|&x, &y| (hi[x] - lo[x]).total_cmp(&(hi[y] - lo[y]))).unwrap_or(0);
    let key = |t: &u32| {
        let [a, b, c] = tris[*t as usize];
        a[axis] + b[axis] + c[axis]
    };
    let mid = count / 2;
    slice.select_nth_unstable_by(mid, |x, y| key(x).total_cmp(&key(y)));
    let left = build(tris, order, first, mid, nodes);
    let right = build(tris, order, first + mid, count - mid, nodes);
    nodes[index as usize].left = left;
    nodes[index as usize].right = right;
    index
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A unit-radius icosphere with `level` subdivisions, outward-oriented.
    pub(crate) fn icosphere(level: u32, radius: f32) -> Vec<[[f32; 3]; 3]> {
        let t = (1.0 + 5f32.sqrt()) / 2.0;
        let v = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ];
        let f: [[usize; 3]; 20] = [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        let unit = |p: [f32; 3]| p.map(|x| x / norm(p));
        let mut tris: Vec<[[f32; 3]; 3]> = f.iter().map(|f| [unit(v[f[0]]), unit(v[f[1]]), unit(v[f[2]])]).collect();
        for _ in 0..level {
            let mut next = Vec::with_capacity(tris.len() * 4);
            for [a, b, c] in tris {
                let m =
                    |p: [f32; 3], q: [f32; 3]| unit([(p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0, (p[2] + q[2]) / 2.0]);
                let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
                next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
            }
            tris = next;
        }
        tris.into_iter().map(|t| t.map(|p| p.map(|x| x * radius))).collect()
    }

    #[test]
    fn closed_sphere_is_one_inside_zero_outside_and_fast_matches_exact() {
        let wn = WindingNumber::from_triangles(icosphere(3, 1.0));
        for q in [[0.0, 0.0, 0.0], [0.5, 0.2, -0.3], [0.0, 0.0, 0.95]] {
            assert!((wn.exact(q) - 1.0).abs() < 1e-4);
            assert!((wn.at(q) - 1.0).abs() < 0.02, "inside {q:?}: {}", wn.at(q));
        }
        for q in [[1.5, 0.0, 0.0], [3.0, 3.0, 3.0], [0.0, -1.05, 0.0]] {
            assert!(wn.exact(q).abs() < 1e-4);
            assert!(wn.at(q).abs() < 0.02, "outside {q:?}: {}", wn.at(q));
        }
        for q in [[0.3, 0.3, 0.3], [0.9, 0.1, 0.0], [1.2, 0.4, 0.1]] {
            assert!((wn.at(q) - wn.exact(q)).abs() < 0.02);
        }
    }

    #[test]
    fn an_open_mesh_still_separates_inside_from_outside() {
        let mut tris = icosphere(2, 1.0);
        tris.truncate(tris.len() - 6); // punch a hole
        let wn = WindingNumber::from_triangles(tris);
        assert!(wn.at([0.0, 0.0, 0.0]) > 0.8);
        assert!(wn.at([2.0, 0.0, 0.0]) < 0.2);
    }
}
