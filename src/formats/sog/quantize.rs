//! The two quantisers SOG needs, written here (no crate does either): a 256-entry 1-D codebook
//! (Lloyd's algorithm on sorted values, started at quantiles) and a k-means palette for the SH
//! bands (Lloyd's algorithm, nearest centroid by brute force in parallel).

use rayon::prelude::*;

/// Up to `k` sorted centroids for `values` (non-finite values are ignored).
pub fn codebook_1d(values: &[f32], k: usize, iterations: usize) -> Vec<f32> {
    let mut sorted: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return vec![0.0];
    }
    sorted.sort_by(f32::total_cmp);
    sorted.dedup();
    if sorted.len() <= k {
        return sorted;
    }
    let n = sorted.len();
    let mut centroids: Vec<f64> = (0..k).map(|j| sorted[((2 * j + 1) * n) / (2 * k)] as f64).collect();
    for _ in 0..iterations {
        // Each centroid takes the values between the midpoints to its neighbours.
        let mut sums = vec![0f64; k];
        let mut counts = vec![0usize; k];
        let mut j = 0;
        for &v in &sorted {
            while j + 1 < k && (v as f64) > 0.5 * (centroids[j] + centroids[j + 1]) {
                j += 1;
            }
            sums[j] += v as f64;
            counts[j] += 1;
        }
        let mut moved = false;
        for j in 0..k {
            if counts[j] > 0 {
                let c = sums[j] / counts[j] as f64;
                moved |= c != centroids[j];
                centroids[j] = c;
            }
        }
        centroids.sort_by(f64::total_cmp);
        if !moved {
            break;
        }
    }
    let mut out: Vec<f32> = centroids.into_iter().map(|c| c as f32).collect();
    out.dedup();
    out
}

/// Index of the centroid of sorted `codebook` nearest to `v`.
pub fn nearest_1d(codebook: &[f32], v: f32) -> u8 {
    let i = codebook.partition_point(|&c| c < v);
    let pick = if i == 0 {
        0
    } else if i >= codebook.len() {
        codebook.len() - 1
    } else if (v - codebook[i - 1]) <= (codebook[i] - v) {
        i - 1
    } else {
        i
    };
    pick.min(255) as u8
}

/// A k-means palette of the `dim`-vectors in `data`: `(centroids, label per vector)`.
pub fn kmeans(data: &[f32], dim: usize, k: usize, iterations: usize) -> (Vec<f32>, Vec<u32>) {
    let n = data.len() / dim;
    let k = k.clamp(1, n.max(1));
    // Deterministic start: evenly spaced samples.
    let mut centroids: Vec<f32> =
        (0..k).flat_map(|j| data[(j * n / k) * dim..(j * n / k + 1) * dim].to_vec()).collect();
    let mut labels = vec![0u32; n];
    for it in 0..=iterations {
        let changed: usize = labels
            .par_iter_mut()
            .enumerate()
            .map(|(i, label)| {
                let v = &data[i * dim..(i + 1) * dim];
                let best = nearest(&centroids, dim, v);
                let c = usize::from(best != *label);
                *label = best;
                c
            })
            .sum();
        if it == iterations || (it > 0 && changed == 0) {
            break;
        }
        let mut sums = vec![0f64; k * dim];
        let mut counts = vec![0usize; k];
        for (i, &l) in labels.iter().enumerate() {
            counts[l as usize] += 1;
            for d in 0..dim {
                sums[l as usize * dim + d] += data[i * dim + d] as f64;
            }
        }
        for j in 0..k {
            if counts[j] > 0 {
                for d in 0..dim {
                    centroids[j * dim + d] = (sums[j * dim + d] / counts[j] as f64) as f32;
                }
            }
        }
    }
    (centroids, labels)
}

fn nearest(centroids: &[f32], dim: usize, v: &[f32]) -> u32 {
    let mut best = (f32::INFINITY, 0u32);
    for (j, c) in centroids.chunks_exact(dim).enumerate() {
        let d: f32 = c.iter().zip(v).map(|(a, b)| (a - b) * (a - b)).sum();
        if d < best.0 {
            best = (d, j as u32);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codebook_is_exact_for_few_values_and_close_for_many() {
        let few = [3.0f32, -1.0, 3.0, 0.5];
        let cb = codebook_1d(&few, 256, 10);
        assert_eq!(cb, vec![-1.0, 0.5, 3.0]);
        assert_eq!(cb[nearest_1d(&cb, 0.6) as usize], 0.5);
        let many: Vec<f32> = (0..20000).map(|i| ((i as f32) * 0.013).sin() * 4.0).collect();
        let cb = codebook_1d(&many, 256, 20);
        assert!(cb.len() <= 256 && cb.windows(2).all(|w| w[0] < w[1]));
        let worst = many.iter().map(|&v| (cb[nearest_1d(&cb, v) as usize] - v).abs()).fold(0f32, f32::max);
        // 256 levels over a range of 8: uniform steps would give 8/512 = 0.016 at worst.
        assert!(worst < 0.05, "{worst}");
    }

    #[test]
    fn kmeans_finds_separated_clusters() {
        let mut data = Vec::new();
        for i in 0..300 {
            let c = (i % 3) as f32 * 10.0;
            data.extend_from_slice(&[c + (i as f32 * 0.1).sin() * 0.1, -c]);
        }
        let (centroids, labels) = kmeans(&data, 2, 3, 10);
        for (i, &l) in labels.iter().enumerate() {
            let c = &centroids[l as usize * 2..l as usize * 2 + 2];
            assert!((c[0] - data[i * 2]).abs() < 0.2 && (c[1] - data[i * 2 + 1]).abs() < 0.2, "{i}");
        }
    }
}
