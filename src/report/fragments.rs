//! Fracture you can count: the connected pieces of a frame's particles, and the share of the mass
//! each holds.
//!
//! Two particles are linked when they are closer than a distance (1.5 dx in the report) and both
//! are *intact*: a fully damaged particle (NACC with α ≥ 0, no cohesion left) links nothing, so
//! the two sides of a crack stay two pieces when they touch again. A damaged particle still
//! belongs to the piece of its nearest intact neighbour within the distance (it is part of that
//! piece's mass, as a crumb on a cut face is); one with no intact neighbour is dust. Only pieces
//! of at least a minimum size (8 particles) count, so single flying particles are not fragments.

use std::collections::HashMap;

/// Pieces of at least this share of the total mass are listed in
/// [`Fragments::mass_fractions`] (the report's `fragment_mass_fractions`).
pub const MIN_LISTED_MASS_FRACTION: f64 = 0.01;

/// A frame's pieces.
#[derive(Debug, Clone, PartialEq)]
pub struct Fragments {
    /// Pieces of at least `min_size` particles.
    pub count: usize,
    /// The mass fraction of every piece holding at least [`MIN_LISTED_MASS_FRACTION`] of the
    /// mass, largest first.
    pub mass_fractions: Vec<f64>,
}

/// One frame's particles as the count needs them: all three slices have the same length.
pub struct FrameParticles<'a> {
    pub positions: &'a [[f32; 3]],
    /// Mass per particle (kg); only the ratios matter.
    pub masses: &'a [f32],
    /// True for particles with no cohesion left, which link nothing.
    pub damaged: &'a [bool],
}

/// The pieces of `frame`, particles linked within `link` through intact material (see the
/// module docs); non-finite particles belong to no piece.
pub fn fragments(frame: &FrameParticles, link: f32, min_size: usize) -> Fragments {
    let n = frame.positions.len();
    if n == 0 || !(link > 0.0) {
        return Fragments { count: 0, mass_fractions: Vec::new() };
    }
    let finite = |i: usize| frame.positions[i].iter().all(|c| c.is_finite());
    let intact: Vec<u32> = (0..n).filter(|&i| finite(i) && !frame.damaged[i]).map(|i| i as u32).collect();
    let intact_positions: Vec<[f32; 3]> = intact.iter().map(|&i| frame.positions[i as usize]).collect();
    let intact_labels = crate::util::components::linked_labels(&intact_positions, link);
    // A piece's label is the setup index of its smallest intact member.
    let mut label: Vec<Option<u32>> = vec![None; n];
    for (k, &i) in intact.iter().enumerate() {
        label[i as usize] = Some(intact[intact_labels[k] as usize]);
    }
    let near = NearestIntact::new(&intact_positions, link);
    for i in (0..n).filter(|&i| finite(i) && frame.damaged[i]) {
        label[i] = near.find(frame.positions[i]).map(|k| label[intact[k] as usize].unwrap_or(intact[k]));
    }
    let mut pieces: HashMap<u32, (usize, f64)> = HashMap::new();
    for (i, l) in label.iter().enumerate() {
        if let Some(l) = l {
            let piece = pieces.entry(*l).or_default();
            piece.0 += 1;
            piece.1 += frame.masses[i] as f64;
        }
    }
    let total: f64 = frame.masses.iter().map(|&m| m as f64).sum();
    let count = pieces.values().filter(|p| p.0 >= min_size).count();
    let mut mass_fractions: Vec<f64> = if total > 0.0 {
        pieces.values().map(|p| p.1 / total).filter(|&f| f >= MIN_LISTED_MASS_FRACTION).collect()
    } else {
        Vec::new()
    };
    mass_fractions.sort_by(|a, b| b.total_cmp(a));
    Fragments { count, mass_fractions }
}

/// Pieces of at least `min_size` particles among `positions`, every particle intact (the count
/// before damage was taken into account; the tests' reference).
#[cfg(test)]
fn count_fragments(positions: &[[f32; 3]], link: f32, min_size: usize) -> usize {
    let masses = vec![1.0; positions.len()];
    let damaged = vec![false; positions.len()];
    fragments(&FrameParticles { positions, masses: &masses, damaged: &damaged }, link, min_size).count
}

/// The nearest of a set of points within `link` of a query, over a cell grid of side `link`.
struct NearestIntact<'a> {
    points: &'a [[f32; 3]],
    link: f32,
    cells: HashMap<[i64; 3], Vec<u32>>,
}

impl<'a> NearestIntact<'a> {
    fn new(points: &'a [[f32; 3]], link: f32) -> Self {
        let mut cells: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
        for (k, p) in points.iter().enumerate() {
            cells.entry(Self::cell(p, link)).or_default().push(k as u32);
        }
        NearestIntact { points, link, cells }
    }

    fn cell(p: &[f32; 3], link: f32) -> [i64; 3] {
        std::array::from_fn(|a| (p[a] / link).floor() as i64)
    }

    /// The index of the nearest point within `link` of `q` (the smaller index on a tie).
    fn find(&self, q: [f32; 3]) -> Option<usize> {
        let c = Self::cell(&q, self.link);
        let mut best: Option<(f32, u32)> = None;
        for d in 0..27i64 {
            let key = [c[0] + d % 3 - 1, c[1] + (d / 3) % 3 - 1, c[2] + d / 9 - 1];
            for &k in self.cells.get(&key).into_iter().flatten() {
                let p = self.points[k as usize];
                let d2: f32 = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum();
                if d2 <= self.link * self.link && best.is_none_or(|b| (d2, k) < b) {
                    best = Some((d2, k));
                }
            }
        }
        best.map(|(_, k)| k as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blob(center: [f32; 3], n: usize, spacing: f32) -> Vec<[f32; 3]> {
        let side = (n as f32).cbrt().ceil() as usize;
        (0..n)
            .map(|i| {
                let (x, y, z) = (i % side, (i / side) % side, i / (side * side));
                [center[0] + x as f32 * spacing, center[1] + y as f32 * spacing, center[2] + z as f32 * spacing]
            })
            .collect()
    }

    #[test]
    fn counts_separate_pieces_and_ignores_specks() {
        let dx = 0.1;
        let mut p = blob([0.0; 3], 64, 0.5 * dx);
        p.extend(blob([1.0, 0.0, 0.0], 27, 0.5 * dx));
        // A speck of 5 particles and a lone particle are not fragments.
        p.extend(blob([0.0, 1.0, 0.0], 5, 0.5 * dx));
        p.push([3.0, 3.0, 3.0]);
        assert_eq!(count_fragments(&p, 1.5 * dx, 8), 2);
        // A chain of particles 1.4 dx apart joins the two pieces into one.
        p.extend((1..7).map(|k| [0.15 + k as f32 * 0.14 * 0.9, 0.0, 0.0]));
        assert_eq!(count_fragments(&p, 1.5 * dx, 8), 1);
        // Beyond the link distance nothing joins: every particle of a sparse lattice is alone.
        let sparse = blob([0.0; 3], 64, 2.0 * dx);
        assert_eq!(count_fragments(&sparse, 1.5 * dx, 1), 64);
        assert_eq!(count_fragments(&[], 0.1, 8), 0);
    }

    /// Two halves of a bar touching across a fully damaged layer stay two pieces; the layer's
    /// particles join the nearer half, so the mass fractions still add up to one.
    #[test]
    fn a_damaged_layer_separates_touching_halves() {
        let dx = 0.1;
        let spacing = 0.5 * dx;
        // A 20 × 4 × 4 bar of particles; the layer at x index 10 is fully damaged.
        let mut positions = Vec::new();
        let mut damaged = Vec::new();
        for i in 0..20 {
            for j in 0..4 {
                for k in 0..4 {
                    positions.push([i as f32 * spacing, j as f32 * spacing, k as f32 * spacing]);
                    damaged.push(i == 10);
                }
            }
        }
        let masses = vec![2.0; positions.len()];
        let frame = FrameParticles { positions: &positions, masses: &masses, damaged: &damaged };
        let whole = count_fragments(&positions, 1.5 * dx, 8);
        assert_eq!(whole, 1, "without damage the bar is one piece");
        let f = fragments(&frame, 1.5 * dx, 8);
        // Links reach 1.5 dx = 3 spacings, so one damaged layer is not enough to cut: the
        // intact layers 9 and 11 are 2 spacings apart.
        assert_eq!(f.count, 1);
        // Three damaged layers (9, 10, 11) leave intact layers 8 and 12, 4 spacings apart.
        let layer = |p: &[f32; 3]| (p[0] / spacing).round() as i32;
        let damaged: Vec<bool> = positions.iter().map(|p| (9..=11).contains(&layer(p))).collect();
        let frame = FrameParticles { positions: &positions, masses: &masses, damaged: &damaged };
        let f = fragments(&frame, 1.5 * dx, 8);
        assert_eq!(f.count, 2, "{f:?}");
        let sum: f64 = f.mass_fractions.iter().sum();
        assert!((sum - 1.0).abs() < 1e-9, "every damaged particle joins a half: {f:?}");
        assert!(f.mass_fractions[0] >= f.mass_fractions[1], "largest first: {f:?}");
        // Layer 9 joins layer 8's half, 11 joins 12's, and 10 (equally near both) the first:
        // 11 layers against 9.
        assert!((f.mass_fractions[0] - 0.5).abs() <= 0.05 + 1e-9, "{f:?}");
    }

    #[test]
    fn small_pieces_are_not_listed_by_mass_and_dust_belongs_to_none() {
        let dx = 0.1;
        let mut positions = blob([0.0; 3], 1000, 0.5 * dx);
        positions.extend(blob([5.0, 0.0, 0.0], 8, 0.5 * dx));
        // A damaged particle far from everything is dust, in no piece.
        positions.push([9.0, 9.0, 9.0]);
        let mut damaged = vec![false; positions.len()];
        *damaged.last_mut().unwrap() = true;
        let masses = vec![1.0; positions.len()];
        let f = fragments(&FrameParticles { positions: &positions, masses: &masses, damaged: &damaged }, 1.5 * dx, 8);
        assert_eq!(f.count, 2);
        // The 8-particle piece holds 0.8 % of the mass, under the 1 % listed.
        assert_eq!(f.mass_fractions.len(), 1, "{f:?}");
        assert!((f.mass_fractions[0] - 1000.0 / 1009.0).abs() < 1e-9);
    }
}
