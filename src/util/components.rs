//! Connected pieces of a point set: two points are linked when they lie within `link` of each
//! other and `linked(i, j)` holds (union-find over a cell grid of size `link`). One mechanism for
//! the fracture count (`report::fragments`) and the rigid bodies (`sim::cpu::rigid`).

use std::collections::HashMap;

/// For each point, the smallest index of its connected piece. Non-finite points, and every
/// point when `link` is not positive, are pieces of their own.
pub fn connected_labels(points: &[[f32; 3]], link: f32, linked: impl Fn(usize, usize) -> bool) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..points.len() as u32).collect();
    if !(link > 0.0) {
        return parent;
    }
    let cell = |p: &[f32; 3]| -> [i64; 3] { std::array::from_fn(|a| (p[a] / link).floor() as i64) };
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        if p.iter().all(|c| c.is_finite()) {
            grid.entry(cell(p)).or_default().push(i as u32);
        }
    }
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
                    let (a, b) = (points[i as usize], points[j as usize]);
                    let d2: f32 = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum();
                    if d2 <= link2 && linked(i as usize, j as usize) {
                        let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                        // The smaller root wins, so a label is its piece's smallest index.
                        parent[ri.max(rj) as usize] = ri.min(rj);
                    }
                }
            }
        }
    }
    (0..points.len() as u32).map(|k| root(&mut parent, k)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chains_within_the_link_join_and_the_predicate_can_split_them() {
        let points = [[0.0, 0.0, 0.0], [0.9, 0.0, 0.0], [1.8, 0.0, 0.0], [5.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0]];
        assert_eq!(connected_labels(&points, 1.0, |_, _| true), vec![0, 0, 0, 3, 4]);
        // Point 2 may not link to anything: it is cut off, and 0–1 stay joined.
        assert_eq!(connected_labels(&points, 1.0, |i, j| i != 2 && j != 2), vec![0, 0, 2, 3, 4]);
        assert_eq!(connected_labels(&points, 0.0, |_, _| true), vec![0, 1, 2, 3, 4]);
    }
}
