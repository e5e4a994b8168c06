//! Connected pieces of a point set: two points are linked when they lie within `link` of each
//! other and `linked(i, j)` holds (union-find over a cell grid of size `link`). One mechanism for
//! the fracture count (`report::fragments`) and the rigid bodies (`sim::cpu::rigid`).

use std::collections::HashMap;

use rayon::slice::ParallelSliceMut;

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

/// [`connected_labels`] with every pair within `link` linked, fast on dense clouds (the fracture
/// count of a 1M-splat capture took 15 s pairwise): in cells of side a little under link/√3 all
/// points are within `link` of each other, so a cell joins as a whole, and two nearby cells are
/// searched for a linking pair only while they are not joined yet. Same labels.
pub fn linked_labels(points: &[[f32; 3]], link: f32) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..points.len() as u32).collect();
    if !(link > 0.0) {
        return parent;
    }
    let h = 0.999 * link / 3f32.sqrt();
    let cell = |p: &[f32; 3]| -> [i64; 3] { std::array::from_fn(|a| (p[a] / h).floor() as i64) };
    let mut order: Vec<(u32, [i64; 3])> = (0..points.len() as u32)
        .filter(|&i| points[i as usize].iter().all(|c| c.is_finite()))
        .map(|i| (i, cell(&points[i as usize])))
        .collect();
    order.par_sort_unstable_by_key(|&(i, c)| (c, i));
    let mut cells: HashMap<[i64; 3], std::ops::Range<usize>> = HashMap::new();
    let mut at = 0;
    while at < order.len() {
        let c = order[at].1;
        let end = at + order[at..].iter().take_while(|x| x.1 == c).count();
        // Within a cell everything is linked: the smallest index is the root.
        for &(i, _) in &order[at + 1..end] {
            parent[i as usize] = order[at].0;
        }
        cells.insert(c, at..end);
        at = end;
    }
    let link2 = link * link;
    // Half of the cells that can hold a point within `link` (gaps of |d| − 1 cells per axis).
    let offsets: Vec<[i64; 3]> = (-2..=2i64)
        .flat_map(|x| (-2..=2i64).flat_map(move |y| (-2..=2i64).map(move |z| [x, y, z])))
        .filter(|d| *d > [0, 0, 0])
        .filter(|d| d.iter().map(|&v| ((v.abs() - 1).max(0) as f32 * h).powi(2)).sum::<f32>() <= link2)
        .collect();
    let mut keys: Vec<&[i64; 3]> = cells.keys().collect();
    keys.sort_unstable();
    for c in keys {
        let a = &order[cells[c].clone()];
        for d in &offsets {
            let Some(b) = cells.get(&[c[0] + d[0], c[1] + d[1], c[2] + d[2]]) else { continue };
            let b = &order[b.clone()];
            let (ra, rb) = (root(&mut parent, a[0].0), root(&mut parent, b[0].0));
            if ra == rb {
                continue;
            }
            let close = |i: u32, j: u32| {
                let (p, q) = (points[i as usize], points[j as usize]);
                (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>() <= link2
            };
            if a.iter().any(|&(i, _)| b.iter().any(|&(j, _)| close(i, j))) {
                parent[ra.max(rb) as usize] = ra.min(rb);
            }
        }
    }
    (0..points.len() as u32).map(|k| root(&mut parent, k)).collect()
}

/// The root of `i`'s tree, halving the path on the way.
fn root(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let up = parent[parent[i as usize] as usize];
        parent[i as usize] = up;
        i = up;
    }
    i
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
        assert_eq!(linked_labels(&points, 1.0), vec![0, 0, 0, 3, 4]);
        assert_eq!(linked_labels(&points, 0.0), vec![0, 1, 2, 3, 4]);
    }

    /// The cell shortcut gives the pairwise labels on clustered random points (dense blobs,
    /// a sparse spray, pieces just under and over the link apart).
    #[test]
    fn linked_labels_match_the_pairwise_ones() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        for (n, spread) in [(3000, 1.0f32), (2000, 4.0), (500, 10.0)] {
            let mut pts: Vec<[f32; 3]> = (0..n)
                .map(|i| {
                    let c = (i % 5) as f32 * 0.7;
                    let s = if i % 3 == 0 { spread } else { 0.2 };
                    [c + rng.random_range(-s..s), rng.random_range(-s..s), rng.random_range(-s..s) * 0.3]
                })
                .collect();
            pts.push([f32::NAN, 0.0, 0.0]);
            for link in [0.03f32, 0.1, 0.25] {
                assert_eq!(linked_labels(&pts, link), connected_labels(&pts, link, |_, _| true), "n {n} link {link}");
            }
        }
    }
}
