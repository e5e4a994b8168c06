//! Seeded, layered, noise-based interior recipes evaluated at a world point: a 3D texture that
//! is consistent across every slice by construction.

/// A procedural interior recipe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recipe {
    /// Red flesh, a pale band under the rind, black seeds in a shell.
    Watermelon,
    /// Cream core, a ring of black seeds, green flesh with radial streaks (axis: longest extent).
    Kiwi,
    /// Horizontal sponge, cream and jam layers.
    Cake,
    /// Beige crumb with air pockets.
    Bread,
}

impl Recipe {
    pub fn parse(name: &str) -> Option<Recipe> {
        match name {
            "watermelon" => Some(Recipe::Watermelon),
            "kiwi" => Some(Recipe::Kiwi),
            "cake" => Some(Recipe::Cake),
            "bread" => Some(Recipe::Bread),
            _ => None,
        }
    }
    pub const NAMES: &'static str = "watermelon, kiwi, cake, bread";
}

/// Integer lattice hash → [0, 1).
fn hash(seed: u64, i: i64, j: i64, k: i64) -> f32 {
    let mut h = seed ^ 0x9E37_79B9_7F4A_7C15;
    for v in [i, j, k] {
        h ^= (v as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h = (h ^ (h >> 31)).wrapping_mul(0x94D0_49BB_1331_11EB);
    }
    ((h >> 40) as f32) / (1u64 << 24) as f32
}

/// Trilinear value noise in [0, 1).
fn value_noise(seed: u64, p: [f32; 3]) -> f32 {
    let f = p.map(f32::floor);
    let t = [p[0] - f[0], p[1] - f[1], p[2] - f[2]].map(|x| x * x * (3.0 - 2.0 * x));
    let (i, j, k) = (f[0] as i64, f[1] as i64, f[2] as i64);
    let mut acc = 0.0;
    for c in 0..8 {
        let (di, dj, dk) = ((c & 1) as i64, ((c >> 1) & 1) as i64, ((c >> 2) & 1) as i64);
        let w = (if di == 1 { t[0] } else { 1.0 - t[0] })
            * (if dj == 1 { t[1] } else { 1.0 - t[1] })
            * (if dk == 1 { t[2] } else { 1.0 - t[2] });
        acc += w * hash(seed, i + di, j + dj, k + dk);
    }
    acc
}

/// Three octaves of value noise (fractal), in [0, 1).
fn fbm(seed: u64, p: [f32; 3]) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut freq = 1.0;
    for o in 0..3 {
        sum += amp * value_noise(seed.wrapping_add(o), p.map(|x| x * freq));
        amp *= 0.5;
        freq *= 2.0;
    }
    sum / 0.875
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0);
    std::array::from_fn(|k| a[k] + (b[k] - a[k]) * t)
}

/// Distance (in lattice units) to the nearest jittered seed point of the cells around `p`, and
/// that seed's random value.
fn nearest_seed(seed: u64, p: [f32; 3]) -> (f32, f32) {
    let f = p.map(f32::floor);
    let mut best = (f32::INFINITY, 0.0);
    for di in -1..=1 {
        for dj in -1..=1 {
            for dk in -1..=1 {
                let c = [f[0] as i64 + di, f[1] as i64 + dj, f[2] as i64 + dk];
                let q = [
                    c[0] as f32 + hash(seed, c[0], c[1], c[2]),
                    c[1] as f32 + hash(seed + 1, c[0], c[1], c[2]),
                    c[2] as f32 + hash(seed + 2, c[0], c[1], c[2]),
                ];
                let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                if d < best.0 {
                    best = (d, hash(seed + 3, c[0], c[1], c[2]));
                }
            }
        }
    }
    best
}

/// Linear RGB of the recipe at `p`, for an object with bounds `[lo, hi]`.
pub fn color(recipe: Recipe, seed: u64, p: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> [f32; 3] {
    let centre: [f32; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
    let half: [f32; 3] = std::array::from_fn(|k| (0.5 * (hi[k] - lo[k])).max(1e-9));
    let scale = half.iter().copied().fold(0.0f32, f32::max);
    // Normalised coordinates: the object's bounding ellipsoid is the unit sphere.
    let q: [f32; 3] = std::array::from_fn(|k| (p[k] - centre[k]) / half[k]);
    let rho = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    let world = p.map(|x| x / scale);
    match recipe {
        Recipe::Watermelon => {
            let n = fbm(seed, world.map(|x| x * 6.0));
            let flesh = mix([0.70, 0.04, 0.06], [0.85, 0.12, 0.12], n);
            let pale = mix(flesh, [0.85, 0.90, 0.65], (rho - 0.82) / 0.12);
            let (d, _) = nearest_seed(seed + 17, world.map(|x| x * 9.0));
            let in_seed_shell = (0.35..0.72).contains(&rho);
            if in_seed_shell && d < 0.16 {
                [0.02, 0.02, 0.015]
            } else {
                pale
            }
        }
        Recipe::Kiwi => {
            let axis = (0..3).max_by(|&a, &b| half[a].total_cmp(&half[b])).unwrap_or(2);
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let r = (q[u] * q[u] + q[v] * q[v]).sqrt();
            let angle = q[v].atan2(q[u]);
            let streak = 0.5 + 0.5 * (angle * 40.0 + 3.0 * fbm(seed, world.map(|x| x * 5.0))).sin();
            let flesh = mix([0.25, 0.55, 0.05], [0.45, 0.70, 0.12], streak * (r / 0.9).min(1.0));
            let seeds_ring = (r - 0.38).abs() < 0.05 && (angle * 24.0).sin() > 0.55;
            if r < 0.22 {
                mix([0.95, 0.93, 0.75], flesh, ((r - 0.16) / 0.06).max(0.0))
            } else if seeds_ring {
                [0.03, 0.02, 0.01]
            } else {
                flesh
            }
        }
        Recipe::Cake => {
            let layers = 5.0;
            let t = (q[2] * 0.5 + 0.5) * layers + 0.15 * fbm(seed, world.map(|x| x * 4.0));
            let band = t.floor() as i64;
            let frac = t - t.floor();
            let sponge = mix([0.78, 0.55, 0.22], [0.90, 0.70, 0.35], fbm(seed + 5, world.map(|x| x * 20.0)));
            if frac > 0.82 {
                if band % 2 == 0 {
                    [0.95, 0.92, 0.85]
                } else {
                    [0.55, 0.03, 0.08]
                }
            } else {
                sponge
            }
        }
        Recipe::Bread => {
            let crumb = mix([0.80, 0.62, 0.35], [0.92, 0.80, 0.55], fbm(seed, world.map(|x| x * 12.0)));
            let (d, size) = nearest_seed(seed + 29, world.map(|x| x * 14.0));
            if d < 0.12 + 0.2 * size * size {
                mix(crumb, [0.45, 0.32, 0.16], 0.7)
            } else {
                crumb
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recipes_are_seeded_and_layered() {
        let (lo, hi) = ([-1.0; 3], [1.0; 3]);
        for recipe in [Recipe::Watermelon, Recipe::Kiwi, Recipe::Cake, Recipe::Bread] {
            let a = color(recipe, 7, [0.3, 0.1, -0.2], lo, hi);
            assert_eq!(a, color(recipe, 7, [0.3, 0.1, -0.2], lo, hi));
            assert!(a.iter().all(|c| (0.0..=1.0).contains(c)));
        }
        // Watermelon: mostly red flesh, with some black seeds in the shell.
        let mut seeds = 0;
        let mut red = 0;
        let n = 40;
        for i in 0..n {
            for j in 0..n {
                let p = [i as f32 / n as f32 * 1.2 - 0.6, j as f32 / n as f32 * 1.2 - 0.6, 0.0];
                let c = color(Recipe::Watermelon, 1, p, lo, hi);
                if c[0] < 0.1 {
                    seeds += 1;
                } else if c[0] > 0.5 && c[1] < 0.3 {
                    red += 1;
                }
            }
        }
        assert!(seeds > 5 && red > seeds * 4, "seeds {seeds}, red {red}");
        // Cake: colour depends on height (layers), not on x.
        let top = color(Recipe::Cake, 0, [0.0, 0.0, 0.9], lo, hi);
        let differs = (0..40).any(|k| color(Recipe::Cake, 0, [0.0, 0.0, -1.0 + k as f32 * 0.05], lo, hi) != top);
        assert!(differs);
        assert!(Recipe::parse("kiwi").is_some() && Recipe::parse("pizza").is_none());
    }
}
