//! Triangle-mesh colliders: a narrow-band, sparse signed distance field on a lattice of half
//! the grid spacing, in the collider's rest placement (rigid motion moves the query point, not
//! the field).
//!
//! - **Sparse**: only lattice nodes within [`BAND_CELLS`] grid cells of a triangle get a value,
//!   in bricks of 4³ nodes; a dense table of brick indices spans the mesh's box (one `u32` per
//!   64 nodes). Each triangle visits only the nodes of its own box grown by the band, so the
//!   build is proportional to the band, not to the grid or the mesh's volume.
//! - **Sign by angle-weighted pseudo-normals** (Bærentzen & Aanæs 2005): the sign of
//!   `(x − c) · n` with `c` the closest point and `n` the pseudo-normal of the feature (face,
//!   edge or vertex) it lies on. Exact for closed, consistently wound meshes, and O(1) per node,
//!   where a winding number would cost O(triangles) per node.
//! - **Thin and open meshes**: a mesh with an edge not shared by exactly two faces (a plane, a
//!   shell, Suzanne's eye holes) has no inside, so its field is the unsigned distance minus
//!   half a grid cell, `|d| − dx/2`: a sheet becomes a slab one cell thick (as thin boxes are
//!   widened, [`crate::sim::ColliderShape::resolved_on_grid`]) and pushes each particle back to
//!   the side it came from. Closed meshes keep the exact signed distance.
//! - **Deforming meshes** rebuild the field for each substep's time ([`MeshCollider::field_at`],
//!   called by both backends with the substep's end time): a per-frame sequence from vertices
//!   interpolated linearly between the two frames around it, an animation
//!   ([`VertexAnimation`], an animated glTF's skin, morph and node animation) from its vertices
//!   posed at that very time. Each node stores the velocity of its closest surface point, so
//!   friction sees the surface move.
//!
//! Beyond the band the field reads "far outside": a point deep inside a closed mesh is not
//! pushed out (no particle gets there: motion per substep is under a cell, the band is
//! [`BAND_CELLS`] cells).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::sim::error::SimError;

/// How many grid cells either side of the surface the field covers.
pub const BAND_CELLS: f64 = 2.0;
/// Lattice nodes per grid cell along an axis.
pub const REFINE: f64 = 2.0;
/// Nodes along a brick's edge.
const BRICK: i64 = 4;
const BRICK_NODES: usize = (BRICK * BRICK * BRICK) as usize;
/// A brick-table entry with no brick.
pub const NO_BRICK: u32 = u32::MAX;

/// A deforming mesh's vertices at any time, in the collider's rest placement (the scene
/// frame). The scene layer builds one from a file; the solver only asks it for vertices.
pub trait VertexAnimation: Send + Sync + std::fmt::Debug {
    /// The vertices at time `t` (s), as many as the collider has, in its order.
    fn vertices_at(&self, t: f64) -> Vec<[f64; 3]>;
    /// Times between which the motion is smooth (the keys), sorted; the reach and the fastest
    /// vertex are measured on them and between them.
    fn key_times(&self) -> Vec<f64>;
}

/// Half-width (s) of the central difference that gives an animation's vertex velocities.
const ANIMATION_DT: f64 = 1e-3;
/// Poses measured per key interval for an animation's reach and fastest vertex.
const ANIMATION_SAMPLES: usize = 4;

/// A mesh collider's geometry at rest, and its field once the grid spacing is known.
#[derive(Debug)]
pub struct MeshCollider {
    /// The pivot of its rigid motion (the scene's `transform.translate`).
    pub pivot: [f64; 3],
    /// The largest distance from the pivot to any vertex of any frame.
    pub reach: f64,
    pub triangles: Vec<[u32; 3]>,
    /// Vertices per frame, rest placement, scene frame; one frame for a rigid mesh.
    pub frames: Vec<Vec<[f64; 3]>>,
    /// Time (s) of each frame.
    pub frame_times: Vec<f64>,
    /// Whether every edge joins exactly two faces (signed field) or not (shell field).
    pub closed: bool,
    /// Vertices at any time, for an animated mesh (then `frames` holds its first pose only).
    animation: Option<Arc<dyn VertexAnimation>>,
    /// The fastest any vertex moves (m/s).
    vertex_speed: f64,
    /// Field of a rigid mesh, built by [`MeshCollider::with_grid`].
    field: Option<Arc<SparseSdf>>,
    dx: f64,
    /// The last deforming field built, by time (the grid update and the contact pass of one
    /// substep ask for the same time).
    cache: Mutex<Option<(f64, Arc<SparseSdf>)>>,
}

impl PartialEq for MeshCollider {
    fn eq(&self, o: &MeshCollider) -> bool {
        self.pivot == o.pivot && self.triangles == o.triangles && self.frames == o.frames && self.dx == o.dx
    }
}

impl MeshCollider {
    /// A collider from triangles and per-frame vertices (all frames share the triangles);
    /// `index` names it in errors.
    pub fn new(
        pivot: [f64; 3],
        triangles: Vec<[u32; 3]>,
        frames: Vec<Vec<[f64; 3]>>,
        frame_times: Vec<f64>,
        index: usize,
    ) -> Result<MeshCollider, SimError> {
        let bad = |message: String| SimError::InvalidConfig {
            field: "colliders.source",
            message: format!("collider {index}: {message}"),
        };
        if triangles.is_empty() || frames.is_empty() || frames.len() != frame_times.len() {
            return Err(bad("a mesh collider needs triangles and at least one frame".into()));
        }
        let n = frames[0].len();
        if frames.iter().any(|f| f.len() != n) {
            return Err(bad("every frame of a mesh sequence must have the same vertices and triangles".into()));
        }
        if triangles.iter().flatten().any(|&i| i as usize >= n) {
            return Err(bad("a triangle indexes a missing vertex".into()));
        }
        if frames.iter().flatten().flatten().any(|c| !c.is_finite()) {
            return Err(bad("a vertex is not finite".into()));
        }
        let reach = frames
            .iter()
            .flatten()
            .map(|p| (0..3).map(|a| (p[a] - pivot[a]).powi(2)).sum::<f64>().sqrt())
            .fold(0.0, f64::max);
        let closed = is_closed(&weld(&frames[0], &triangles));
        let mut m = MeshCollider {
            pivot,
            reach,
            triangles,
            frames,
            frame_times,
            closed,
            animation: None,
            vertex_speed: 0.0,
            field: None,
            dx: 0.0,
            cache: Mutex::new(None),
        };
        m.vertex_speed = m.sequence_speed();
        Ok(m)
    }

    /// A collider whose vertices `animation` poses at every substep's time. Its reach and
    /// fastest vertex are measured at the keys and [`ANIMATION_SAMPLES`] times per interval;
    /// the reach is grown by the most any vertex moves between two such times.
    pub fn animated(
        pivot: [f64; 3],
        triangles: Vec<[u32; 3]>,
        animation: Arc<dyn VertexAnimation>,
        index: usize,
    ) -> Result<MeshCollider, SimError> {
        let keys = animation.key_times();
        let mut times = vec![keys.first().copied().unwrap_or(0.0)];
        for w in keys.windows(2) {
            times.extend((1..=ANIMATION_SAMPLES).map(|k| w[0] + (w[1] - w[0]) * k as f64 / ANIMATION_SAMPLES as f64));
        }
        let first = animation.vertices_at(times[0]);
        let mut m = MeshCollider::new(pivot, triangles, vec![first], vec![times[0]], index)?;
        let (mut prev, mut reach, mut speed, mut step) = (m.frames[0].clone(), m.reach, 0.0f64, 0.0f64);
        for w in times.windows(2) {
            let next = animation.vertices_at(w[1]);
            if next.len() != prev.len() || next.iter().flatten().any(|c| !c.is_finite()) {
                return Err(SimError::InvalidConfig {
                    field: "colliders.source",
                    message: format!(
                        "collider {index}: the animation gives a wrong or non-finite pose at t = {} s",
                        w[1]
                    ),
                });
            }
            for (p, q) in prev.iter().zip(&next) {
                let d = (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f64>().sqrt();
                step = step.max(d);
                speed = speed.max(d / (w[1] - w[0]));
                reach = reach.max((0..3).map(|a| (q[a] - pivot[a]).powi(2)).sum::<f64>().sqrt());
            }
            prev = next;
        }
        m.reach = reach + step;
        m.vertex_speed = speed;
        m.animation = Some(animation);
        Ok(m)
    }

    /// The collider with its field built for grid spacing `dx` (a rigid mesh's once; a
    /// deforming one's per substep, in [`MeshCollider::field_at`]).
    pub fn with_grid(&self, dx: f64) -> MeshCollider {
        let field = (!self.is_deforming()).then(|| Arc::new(SparseSdf::build(&self.frames[0], None, self, dx)));
        MeshCollider {
            pivot: self.pivot,
            reach: self.reach + 0.5 * dx,
            triangles: self.triangles.clone(),
            frames: self.frames.clone(),
            frame_times: self.frame_times.clone(),
            closed: self.closed,
            animation: self.animation.clone(),
            vertex_speed: self.vertex_speed,
            field,
            dx,
            cache: Mutex::new(None),
        }
    }

    /// A sequence of frames or an animation: its field is rebuilt for every substep's time.
    pub fn is_deforming(&self) -> bool {
        self.frames.len() > 1 || self.animation.is_some()
    }

    /// The rest-placement field at time `t` (`None` before [`MeshCollider::with_grid`]).
    pub fn field_at(&self, t: f64) -> Option<Arc<SparseSdf>> {
        if let Some(f) = &self.field {
            return Some(f.clone());
        }
        if self.dx <= 0.0 {
            return None;
        }
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((ct, f)) = cache.as_ref() {
            if *ct == t {
                return Some(f.clone());
            }
        }
        let (verts, vel) = self.vertices_at(t);
        let f = Arc::new(SparseSdf::build(&verts, Some(&vel), self, self.dx));
        *cache = Some((t, f.clone()));
        Some(f)
    }

    /// Vertices at `t` and their velocities: an animation's pose (velocity by central
    /// difference over ±[`ANIMATION_DT`]), or a sequence's, linear between the frames around `t`.
    pub fn vertices_at(&self, t: f64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        if let Some(a) = &self.animation {
            let (before, after) = (a.vertices_at(t - ANIMATION_DT), a.vertices_at(t + ANIMATION_DT));
            let inv = 0.5 / ANIMATION_DT;
            let vel = before.iter().zip(&after).map(|(p, q)| std::array::from_fn(|i| (q[i] - p[i]) * inv)).collect();
            return (a.vertices_at(t), vel);
        }
        let ft = &self.frame_times;
        let last = ft.len() - 1;
        let zero = vec![[0.0; 3]; self.frames[0].len()];
        if t <= ft[0] || last == 0 {
            return (self.frames[0].clone(), zero);
        }
        if t >= ft[last] {
            return (self.frames[last].clone(), zero);
        }
        let k = ft.partition_point(|&x| x <= t).saturating_sub(1).min(last - 1);
        let s = (t - ft[k]) / (ft[k + 1] - ft[k]);
        let inv = 1.0 / (ft[k + 1] - ft[k]);
        let (a, b) = (&self.frames[k], &self.frames[k + 1]);
        let verts = a.iter().zip(b).map(|(p, q)| std::array::from_fn(|i| p[i] + s * (q[i] - p[i]))).collect();
        let vel = a.iter().zip(b).map(|(p, q)| std::array::from_fn(|i| (q[i] - p[i]) * inv)).collect();
        (verts, vel)
    }

    /// The fastest any vertex moves: between two frames of a sequence, or between the times an
    /// animation was measured at ([`MeshCollider::animated`]).
    pub fn max_vertex_speed(&self) -> f64 {
        self.vertex_speed
    }

    fn sequence_speed(&self) -> f64 {
        let mut best = 0.0f64;
        for k in 1..self.frames.len() {
            let dt = self.frame_times[k] - self.frame_times[k - 1];
            for (p, q) in self.frames[k - 1].iter().zip(&self.frames[k]) {
                let d = (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f64>().sqrt();
                best = best.max(d / dt);
            }
        }
        best
    }
}

/// The field's lattice and values. Node `(i, j, k)` sits at `origin + h (i, j, k)`; brick
/// `(bi, bj, bk)` holds nodes `4 b + (0..4)`, its index in `table[bi + nb.x (bj + nb.y bk)]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseSdf {
    pub origin: [f64; 3],
    pub h: f64,
    /// Bricks along each axis of the table.
    pub bricks: [u32; 3],
    pub table: Vec<u32>,
    /// 64 values per brick, node `x + 4 (y + 4 z)` within it.
    pub phi: Vec<f32>,
    /// Surface velocity per node (deforming meshes only).
    pub vel: Option<Vec<[f32; 3]>>,
    /// What a node without a value reads: far outside.
    pub far: f32,
}

impl SparseSdf {
    /// Builds the field of `verts` (with the collider's triangles and closedness) at grid
    /// spacing `dx`; `vel`, when given, is each vertex's velocity.
    pub fn build(verts: &[[f64; 3]], vel: Option<&[[f64; 3]]>, mesh: &MeshCollider, dx: f64) -> SparseSdf {
        let h = dx / REFINE;
        let band = BAND_CELLS * dx;
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in verts {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let origin: [f64; 3] = std::array::from_fn(|a| lo[a] - band - h);
        let nodes: [i64; 3] = std::array::from_fn(|a| ((hi[a] + band + h - origin[a]) / h).ceil() as i64 + 1);
        let bricks: [u32; 3] = std::array::from_fn(|a| ((nodes[a] + BRICK - 1) / BRICK) as u32);
        let mut f = SparseSdf {
            origin,
            h,
            bricks,
            table: vec![NO_BRICK; bricks.iter().map(|&b| b as usize).product()],
            phi: Vec::new(),
            vel: vel.map(|_| Vec::new()),
            far: band as f32,
        };
        let topo = weld(verts, &mesh.triangles);
        let normals = PseudoNormals::new(verts, &mesh.triangles, &topo);
        // Per node: unsigned distance and sign, the closest triangle's best so far.
        let mut best: Vec<f32> = Vec::new();
        let mut sign: Vec<i8> = Vec::new();
        for (ti, tri) in mesh.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| verts[i as usize]);
            let range = |ax: usize| {
                let mn = a[ax].min(b[ax]).min(c[ax]) - band;
                let mx = a[ax].max(b[ax]).max(c[ax]) + band;
                (
                    ((mn - origin[ax]) / h).floor().max(0.0) as i64,
                    (((mx - origin[ax]) / h).ceil() as i64).min(nodes[ax] - 1),
                )
            };
            let (rx, ry, rz) = (range(0), range(1), range(2));
            for k in rz.0..=rz.1 {
                for j in ry.0..=ry.1 {
                    for i in rx.0..=rx.1 {
                        let x = [origin[0] + i as f64 * h, origin[1] + j as f64 * h, origin[2] + k as f64 * h];
                        let (cp, feature, bary) = closest_on_triangle(x, a, b, c);
                        let d2 = (0..3).map(|q| (x[q] - cp[q]).powi(2)).sum::<f64>();
                        if d2 >= band * band {
                            continue;
                        }
                        let slot = f.slot_or_insert([i, j, k], &mut best, &mut sign);
                        let d = d2.sqrt() as f32;
                        if d < best[slot] {
                            best[slot] = d;
                            let n = normals.at(ti, feature);
                            let s = (0..3).map(|q| (x[q] - cp[q]) * n[q]).sum::<f64>();
                            sign[slot] = if s < 0.0 { -1 } else { 1 };
                            if let (Some(out), Some(vv)) = (f.vel.as_mut(), vel) {
                                let [va, vb, vc] = tri.map(|i| vv[i as usize]);
                                out[slot] = std::array::from_fn(|q| {
                                    (bary[0] * va[q] + bary[1] * vb[q] + bary[2] * vc[q]) as f32
                                });
                            }
                        }
                    }
                }
            }
        }
        let shell = (0.5 * dx) as f32;
        f.phi = best
            .iter()
            .zip(&sign)
            .map(|(&d, &s)| {
                if d >= f.far {
                    f.far
                } else if mesh.closed {
                    s as f32 * d
                } else {
                    d - shell
                }
            })
            .collect();
        f
    }

    /// The value slot of node `n`, adding its brick (filled with "far") if it has none.
    fn slot_or_insert(&mut self, n: [i64; 3], best: &mut Vec<f32>, sign: &mut Vec<i8>) -> usize {
        let b = n.map(|c| (c / BRICK) as usize);
        let ti = b[0] + self.bricks[0] as usize * (b[1] + self.bricks[1] as usize * b[2]);
        if self.table[ti] == NO_BRICK {
            self.table[ti] = (best.len() / BRICK_NODES) as u32;
            best.extend(std::iter::repeat_n(self.far, BRICK_NODES));
            sign.extend(std::iter::repeat_n(1, BRICK_NODES));
            if let Some(v) = self.vel.as_mut() {
                v.extend(std::iter::repeat_n([0.0; 3], BRICK_NODES));
            }
        }
        let l = n.map(|c| (c % BRICK) as usize);
        self.table[ti] as usize * BRICK_NODES + l[0] + 4 * (l[1] + 4 * l[2])
    }

    /// Bricks holding values (the band's size).
    pub fn brick_count(&self) -> usize {
        self.phi.len() / BRICK_NODES
    }

    fn slot(&self, n: [i64; 3]) -> Option<usize> {
        if (0..3).any(|a| n[a] < 0 || n[a] >= self.bricks[a] as i64 * BRICK) {
            return None;
        }
        let b = n.map(|c| (c / BRICK) as usize);
        let e = self.table[b[0] + self.bricks[0] as usize * (b[1] + self.bricks[1] as usize * b[2])];
        if e == NO_BRICK {
            return None;
        }
        let l = n.map(|c| (c % BRICK) as usize);
        Some(e as usize * BRICK_NODES + l[0] + 4 * (l[1] + 4 * l[2]))
    }

    /// Trilinear value, unit gradient and (deforming meshes) surface velocity at `x`, or `None`
    /// where no corner of `x`'s lattice cell is in the band (far outside).
    pub fn sample(&self, x: [f64; 3]) -> Option<(f64, [f64; 3], [f64; 3])> {
        let u: [f64; 3] = std::array::from_fn(|a| (x[a] - self.origin[a]) / self.h);
        let i0: [i64; 3] = u.map(|c| c.floor() as i64);
        let fr: [f64; 3] = std::array::from_fn(|a| u[a] - i0[a] as f64);
        let (mut phi, mut g, mut v, mut any) = (0.0, [0.0; 3], [0.0; 3], false);
        for corner in 0..8 {
            let o = [corner & 1, corner >> 1 & 1, corner >> 2 & 1];
            let slot = self.slot(std::array::from_fn(|a| i0[a] + o[a] as i64));
            let val = slot.map_or(self.far, |s| self.phi[s]) as f64;
            any |= slot.is_some_and(|s| self.phi[s] < self.far);
            let w: [f64; 3] = std::array::from_fn(|a| if o[a] == 1 { fr[a] } else { 1.0 - fr[a] });
            let wt = w[0] * w[1] * w[2];
            phi += wt * val;
            for a in 0..3 {
                let sgn = if o[a] == 1 { 1.0 } else { -1.0 };
                g[a] += sgn * val * w[(a + 1) % 3] * w[(a + 2) % 3] / self.h;
            }
            if let (Some(vel), Some(s)) = (&self.vel, slot) {
                for a in 0..3 {
                    v[a] += wt * vel[s][a] as f64;
                }
            }
        }
        let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        if !any || len <= 0.0 {
            return None;
        }
        Some((phi, g.map(|c| c / len), v))
    }
}

/// Which feature of a triangle the closest point is on.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Feature {
    Face,
    Vertex(usize),
    /// Edge from corner `i` to `(i + 1) % 3`.
    Edge(usize),
}

/// Closest point on triangle `abc` to `p`, its feature and barycentric weights (Ericson,
/// Real-Time Collision Detection §5.1.5).
fn closest_on_triangle(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> ([f64; 3], Feature, [f64; 3]) {
    let sub = |u: [f64; 3], v: [f64; 3]| -> [f64; 3] { std::array::from_fn(|i| u[i] - v[i]) };
    let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let at = |w: [f64; 3]| -> [f64; 3] { std::array::from_fn(|i| w[0] * a[i] + w[1] * b[i] + w[2] * c[i]) };
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, Feature::Vertex(0), [1.0, 0.0, 0.0]);
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return (b, Feature::Vertex(1), [0.0, 1.0, 0.0]);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        let w = [1.0 - v, v, 0.0];
        return (at(w), Feature::Edge(0), w);
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return (c, Feature::Vertex(2), [0.0, 0.0, 1.0]);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        let bw = [1.0 - w, 0.0, w];
        return (at(bw), Feature::Edge(2), bw);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        let bw = [0.0, 1.0 - w, w];
        return (at(bw), Feature::Edge(1), bw);
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    let bw = [1.0 - v - w, v, w];
    (at(bw), Feature::Face, bw)
}

/// Vertices welded by exact position, and each undirected edge's faces.
struct Topology {
    /// Welded vertex id per triangle corner.
    ids: Vec<[u32; 3]>,
    welded: usize,
    edges: HashMap<(u32, u32), Vec<u32>>,
}

fn weld(verts: &[[f64; 3]], triangles: &[[u32; 3]]) -> Topology {
    let mut by_pos: HashMap<[u64; 3], u32> = HashMap::new();
    let id_of: Vec<u32> = verts
        .iter()
        .map(|p| {
            let n = by_pos.len() as u32;
            *by_pos.entry(p.map(|c| (c + 0.0).to_bits())).or_insert(n)
        })
        .collect();
    let ids: Vec<[u32; 3]> = triangles.iter().map(|t| t.map(|i| id_of[i as usize])).collect();
    let mut edges: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for (f, t) in ids.iter().enumerate() {
        for e in 0..3 {
            let (u, v) = (t[e], t[(e + 1) % 3]);
            edges.entry((u.min(v), u.max(v))).or_default().push(f as u32);
        }
    }
    Topology { ids, welded: by_pos.len(), edges }
}

fn is_closed(t: &Topology) -> bool {
    t.edges.values().all(|f| f.len() == 2)
}

/// Angle-weighted vertex normals, edge normals (sum of the two faces') and face normals.
struct PseudoNormals<'a> {
    face: Vec<[f64; 3]>,
    vertex: Vec<[f64; 3]>,
    topo: &'a Topology,
}

impl<'a> PseudoNormals<'a> {
    fn new(verts: &[[f64; 3]], triangles: &[[u32; 3]], topo: &'a Topology) -> PseudoNormals<'a> {
        use crate::sim::motion::cross;
        let sub = |u: [f64; 3], v: [f64; 3]| -> [f64; 3] { std::array::from_fn(|i| u[i] - v[i]) };
        let unit = |v: [f64; 3]| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if l > 0.0 {
                v.map(|c| c / l)
            } else {
                [0.0; 3]
            }
        };
        let mut face = Vec::with_capacity(triangles.len());
        let mut vertex = vec![[0.0; 3]; topo.welded];
        for (t, ids) in triangles.iter().zip(&topo.ids) {
            let p = t.map(|i| verts[i as usize]);
            let n = unit(cross(sub(p[1], p[0]), sub(p[2], p[0])));
            face.push(n);
            for k in 0..3 {
                let (e1, e2) = (unit(sub(p[(k + 1) % 3], p[k])), unit(sub(p[(k + 2) % 3], p[k])));
                let angle = (e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2]).clamp(-1.0, 1.0).acos();
                for a in 0..3 {
                    vertex[ids[k] as usize][a] += angle * n[a];
                }
            }
        }
        PseudoNormals { face, vertex, topo }
    }

    fn at(&self, tri: usize, feature: Feature) -> [f64; 3] {
        let ids = self.topo.ids[tri];
        match feature {
            Feature::Face => self.face[tri],
            Feature::Vertex(k) => self.vertex[ids[k] as usize],
            Feature::Edge(e) => {
                let (u, v) = (ids[e], ids[(e + 1) % 3]);
                let faces = self.topo.edges.get(&(u.min(v), u.max(v)));
                let mut n = [0.0; 3];
                for &f in faces.map(|f| f.as_slice()).unwrap_or(&[]) {
                    for a in 0..3 {
                        n[a] += self.face[f as usize][a];
                    }
                }
                n
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
