//! Two outcomes a user sees at once and the report states: how deep any particle sits inside a
//! collider (splats sunk into the ground), and whether an elastic body kept its shape (a jelly
//! that spreads into a puddle has not).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::sim::colliders::{acts_on_particles, place};
use crate::sim::params::ColliderParams;

/// Deepest any particle of `positions` is inside a collider at time `t`, in cells of `dx`;
/// 0 when none is. The domain walls are left out (grid-only), and so are particles outside the
/// domain shrunk by a cell, `inner`: those are the ones the solver froze where they left (it
/// freezes every particle past it), which a collider flying out after them may pass over.
pub fn deepest_penetration(
    positions: &[[f32; 3]],
    colliders: &[ColliderParams],
    inner: ([f32; 3], [f32; 3]),
    t: f64,
    dx: f32,
) -> f64 {
    let solid: Vec<_> = colliders.iter().filter(|c| acts_on_particles(c)).map(|c| place(c, t)).collect();
    if solid.is_empty() || !(dx > 0.0) {
        return 0.0;
    }
    let depth = positions
        .par_chunks(4096)
        .map(|chunk| {
            let mut deepest = 0.0f64;
            let active = |p: &&[f32; 3]| (0..3).all(|a| p[a] >= inner.0[a] && p[a] <= inner.1[a]);
            for p in chunk.iter().filter(active) {
                let x = p.map(|a| a as f64);
                for c in &solid {
                    if let Some((phi, _, _)) = c.sdf(x) {
                        deepest = deepest.max(-phi);
                    }
                }
            }
            deepest
        })
        .reduce(|| 0.0, f64::max);
    depth / dx as f64
}

/// One object's size at rest and at the last frame, over its elastic particles (those meant to
/// keep their shape; a rigid core flown out of a jelly is its own body).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeHeld {
    pub object: String,
    pub particles: usize,
    /// The largest of the three axis extents (max − min), at rest and at the end (m).
    pub rest_extent_m: f64,
    pub end_extent_m: f64,
    /// The same over the central 98 % of the particles on each axis (1st to 99th percentile),
    /// so a few drops torn off and flung away do not stand for the body (m).
    pub rest_central_extent_m: f64,
    pub end_central_extent_m: f64,
    /// The largest axis extent of the body at the end: the largest piece of the object's
    /// elastic particles linked within 1.5 dx (a chunk a bullet tore off and carried away is
    /// not the body), and the share of those particles it holds.
    #[serde(default)]
    pub end_body_extent_m: f64,
    #[serde(default)]
    pub end_body_share: f64,
}

impl ShapeHeld {
    /// End over rest of the central extent: 1 for a body that kept its size.
    pub fn central_ratio(&self) -> f64 {
        self.end_central_extent_m / self.rest_central_extent_m.max(1e-12)
    }

    /// End over rest of the body's extent (the rest extent is the whole object's).
    pub fn body_ratio(&self) -> f64 {
        self.end_body_extent_m / self.rest_extent_m.max(1e-12)
    }
}

/// The largest piece of `points` linked within `link` (its points), for [`ShapeHeld`]'s body.
pub fn largest_piece(points: &[[f32; 3]], link: f32) -> Vec<[f32; 3]> {
    let labels = crate::util::components::linked_labels(points, link);
    let mut count = std::collections::HashMap::<u32, usize>::new();
    for &l in &labels {
        *count.entry(l).or_default() += 1;
    }
    let Some(biggest) = count.iter().max_by_key(|(l, n)| (**n, std::cmp::Reverse(**l))).map(|(l, _)| *l) else {
        return Vec::new();
    };
    points.iter().zip(&labels).filter(|(_, &l)| l == biggest).map(|(p, _)| *p).collect()
}

/// The largest axis extent of `points` (finite ones), whole and over the central 98 %.
pub fn extents(points: &[[f32; 3]]) -> (f64, f64) {
    let mut whole = 0.0f64;
    let mut central = 0.0f64;
    for a in 0..3 {
        let mut v: Vec<f32> = points.iter().map(|p| p[a]).filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            continue;
        }
        v.sort_by(f32::total_cmp);
        let last = v.len() - 1;
        let at = |q: f64| v[((q * last as f64).round() as usize).min(last)] as f64;
        whole = whole.max(at(1.0) - at(0.0));
        central = central.max(at(0.99) - at(0.01));
    }
    (whole, central)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::params::{BoundaryMode, ColliderShape, Motion};

    fn collider(shape: ColliderShape, motion: Motion) -> ColliderParams {
        ColliderParams { shape, mode: BoundaryMode::Separate, friction: 0.0, motion }
    }

    #[test]
    fn penetration_is_the_deepest_point_inside_in_cells() {
        let ground = collider(ColliderShape::Ground { height: 0.0 }, Motion::Static);
        let ball = collider(
            ColliderShape::Sphere { center: [0.0, 0.0, 1.0], radius: 0.1 },
            Motion::translating([1.0, 0.0, 0.0]),
        );
        let walls = collider(ColliderShape::Walls { cells: 2 }, Motion::Static);
        let points = [[0.0, 0.0, 0.5], [0.3, 0.0, -0.004], [0.5, 0.0, 1.0]];
        let inner = ([-1.0; 3], [1.0; 3]);
        let cs = [ground.clone(), walls.clone()];
        assert!((deepest_penetration(&points, &cs, inner, 0.0, 0.01) - 0.4).abs() < 1e-3);
        // At t = 0.5 the ball's centre is at x = 0.5: the third point is 0.1 deep, 10 cells.
        let cs = [ground, ball, walls];
        assert!((deepest_penetration(&points, &cs, inner, 0.5, 0.01) - 10.0).abs() < 1e-3);
        assert_eq!(deepest_penetration(&points[..1], &cs, inner, 0.0, 0.01), 0.0, "nothing inside");
        // A particle frozen outside the inner domain is not asked.
        let frozen = ([-1.0; 3], [0.45, 1.0, 1.0]);
        assert!((deepest_penetration(&points, &cs, frozen, 0.5, 0.01) - 0.4).abs() < 1e-3);
    }

    #[test]
    fn extents_keep_the_body_and_leave_out_a_few_flung_drops() {
        // A 0.2 m lattice (11³) and one drop flung 2 m away.
        let mut p: Vec<[f32; 3]> = (0..1331)
            .map(|i| [(i % 11) as f32 * 0.02, ((i / 11) % 11) as f32 * 0.02, (i / 121) as f32 * 0.02])
            .collect();
        let (whole, central) = extents(&p);
        assert!((whole - 0.2).abs() < 1e-6 && (central - 0.2).abs() < 1e-6, "{whole} {central}");
        p.push([2.0, 0.1, 0.1]);
        let (whole, central) = extents(&p);
        assert!((whole - 2.0).abs() < 1e-6 && (central - 0.2).abs() < 1e-6, "{whole} {central}");
        // A chunk of 5 % flung away: the central extent sees it, the body does not.
        p.extend((0..70).map(|i| [1.5 + (i % 7) as f32 * 0.02, (i / 7) as f32 * 0.02, 0.0]));
        let body = largest_piece(&p, 0.03);
        assert_eq!(body.len(), 1331);
        assert!((extents(&body).0 - 0.2).abs() < 1e-6 && extents(&p).1 > 1.0);
    }
}
