//! Fracture you can count: the connected pieces of a frame's particles, linked when closer than
//! a distance (1.5 dx in the report), counting only pieces of at least a minimum size (8), so
//! single flying particles are not fragments.

use std::collections::HashMap;

/// Pieces of at least `min_size` particles among `positions`, two particles linked when they
/// are within `link` of each other; non-finite particles belong to no piece.
pub fn count_fragments(positions: &[[f32; 3]], link: f32, min_size: usize) -> usize {
    if positions.is_empty() || !(link > 0.0) {
        return 0;
    }
    let labels = crate::util::components::linked_labels(positions, link);
    let mut sizes: HashMap<u32, usize> = HashMap::new();
    for (p, label) in positions.iter().zip(labels) {
        if p.iter().all(|c| c.is_finite()) {
            *sizes.entry(label).or_default() += 1;
        }
    }
    sizes.values().filter(|&&s| s >= min_size).count()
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
}
