//! Fracture you can count: the connected pieces of a frame's particles, linked when closer than
//! a distance (1.5 dx in the report), counting only pieces of at least a minimum size (8), so
//! single flying particles are not fragments.

use std::collections::HashMap;

/// Pieces of at least `min_size` particles among `positions`, two particles linked when they
/// are within `link` of each other (union-find over a cell grid of that size).
pub fn count_fragments(positions: &[[f32; 3]], link: f32, min_size: usize) -> usize {
    if positions.is_empty() || !(link > 0.0) {
        return 0;
    }
    let cell = |p: &[f32; 3]| -> [i64; 3] { std::array::from_fn(|a| (p[a] / link).floor() as i64) };
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (i, p) in positions.iter().enumerate() {
        if p.iter().all(|c| c.is_finite()) {
            grid.entry(cell(p)).or_default().push(i as u32);
        }
    }
    let mut parent: Vec<u32> = (0..positions.len() as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let up = parent[parent[i as usize] as usize];
            parent[i as usize] = up;
            i = up;
        }
        i
    }
    let link2 = link * link;
    for (c, members) in &grid {
        for d in 0..27i64 {
            let n = [c[0] + d % 3 - 1, c[1] + (d / 3) % 3 - 1, c[2] + d / 9 - 1];
            let Some(others) = grid.get(&n) else { continue };
            for &i in members {
                for &j in others.iter().filter(|&&j| j > i) {
                    let (a, b) = (positions[i as usize], positions[j as usize]);
                    let d2: f32 = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum();
                    if d2 <= link2 {
                        let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                        parent[ri.max(rj) as usize] = ri.min(rj);
                    }
                }
            }
        }
    }
    let mut sizes: HashMap<u32, usize> = HashMap::new();
    for members in grid.values() {
        for &i in members {
            *sizes.entry(root(&mut parent, i)).or_default() += 1;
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
