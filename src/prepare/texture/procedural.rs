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
    /// Orange flesh wall under a darker skin band, a hollow of pale strings and flat cream seeds.
    Pumpkin,
    /// White flesh dense with tiny black seeds inside a magenta rind.
    Dragonfruit,
    /// Yellow fibrous flesh with radial streaks, a pale woody core (axis: longest extent) and
    /// brown eyes under the rind.
    Pineapple,
}

impl Recipe {
    pub fn parse(name: &str) -> Option<Recipe> {
        match name {
            "watermelon" => Some(Recipe::Watermelon),
            "kiwi" => Some(Recipe::Kiwi),
            "cake" => Some(Recipe::Cake),
            "bread" => Some(Recipe::Bread),
            "pumpkin" => Some(Recipe::Pumpkin),
            "dragonfruit" => Some(Recipe::Dragonfruit),
            "pineapple" => Some(Recipe::Pineapple),
            _ => None,
        }
    }
    pub const ALL: [Recipe; 7] = [
        Recipe::Watermelon,
        Recipe::Kiwi,
        Recipe::Cake,
        Recipe::Bread,
        Recipe::Pumpkin,
        Recipe::Dragonfruit,
        Recipe::Pineapple,
    ];
    pub const NAMES: &'static str = "watermelon, kiwi, cake, bread, pumpkin, dragonfruit, pineapple";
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

/// Where a point lies in the object: normalised coordinates `q` (the bounding ellipsoid is the
/// unit sphere), their radius `rho`, `world` = p over the largest half extent, and the index of
/// the longest axis.
struct Frame {
    q: [f32; 3],
    rho: f32,
    world: [f32; 3],
    long_axis: usize,
}

impl Frame {
    fn new(p: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> Frame {
        let centre: [f32; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
        let half: [f32; 3] = std::array::from_fn(|k| (0.5 * (hi[k] - lo[k])).max(1e-9));
        let scale = half.iter().copied().fold(0.0f32, f32::max);
        let q: [f32; 3] = std::array::from_fn(|k| (p[k] - centre[k]) / half[k]);
        let rho = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
        let long_axis = (0..3).max_by(|&a, &b| half[a].total_cmp(&half[b])).unwrap_or(2);
        Frame { q, rho, world: p.map(|x| x / scale), long_axis }
    }

    /// Radius from the longest axis and the angle around it.
    fn around_long_axis(&self) -> (f32, f32) {
        let (u, v) = ((self.long_axis + 1) % 3, (self.long_axis + 2) % 3);
        ((self.q[u] * self.q[u] + self.q[v] * self.q[v]).sqrt(), self.q[v].atan2(self.q[u]))
    }
}

/// Display-referred RGB (the SH colour convention) of the recipe at `p`, for an object with
/// bounds `[lo, hi]`.
pub fn color(recipe: Recipe, seed: u64, p: [f32; 3], lo: [f32; 3], hi: [f32; 3]) -> [f32; 3] {
    let f = Frame::new(p, lo, hi);
    match recipe {
        Recipe::Watermelon => watermelon(seed, &f),
        Recipe::Kiwi => kiwi(seed, &f),
        Recipe::Cake => cake(seed, &f),
        Recipe::Bread => bread(seed, &f),
        Recipe::Pumpkin => pumpkin(seed, &f),
        Recipe::Dragonfruit => dragonfruit(seed, &f),
        Recipe::Pineapple => pineapple(seed, &f),
    }
}

fn watermelon(seed: u64, f: &Frame) -> [f32; 3] {
    let n = fbm(seed, f.world.map(|x| x * 6.0));
    let flesh = mix([0.70, 0.04, 0.06], [0.85, 0.12, 0.12], n);
    let pale = mix(flesh, [0.85, 0.90, 0.65], (f.rho - 0.82) / 0.12);
    let (d, _) = nearest_seed(seed + 17, f.world.map(|x| x * 9.0));
    let in_seed_shell = (0.35..0.72).contains(&f.rho);
    if in_seed_shell && d < 0.16 {
        [0.02, 0.02, 0.015]
    } else {
        pale
    }
}

fn kiwi(seed: u64, f: &Frame) -> [f32; 3] {
    let (r, angle) = f.around_long_axis();
    let streak = 0.5 + 0.5 * (angle * 40.0 + 3.0 * fbm(seed, f.world.map(|x| x * 5.0))).sin();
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

fn cake(seed: u64, f: &Frame) -> [f32; 3] {
    let layers = 5.0;
    let t = (f.q[2] * 0.5 + 0.5) * layers + 0.15 * fbm(seed, f.world.map(|x| x * 4.0));
    let band = t.floor() as i64;
    let frac = t - t.floor();
    let sponge = mix([0.78, 0.55, 0.22], [0.90, 0.70, 0.35], fbm(seed + 5, f.world.map(|x| x * 20.0)));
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

fn bread(seed: u64, f: &Frame) -> [f32; 3] {
    let crumb = mix([0.80, 0.62, 0.35], [0.92, 0.80, 0.55], fbm(seed, f.world.map(|x| x * 12.0)));
    let (d, size) = nearest_seed(seed + 29, f.world.map(|x| x * 14.0));
    if d < 0.12 + 0.2 * size * size {
        mix(crumb, [0.45, 0.32, 0.16], 0.7)
    } else {
        crumb
    }
}

fn pumpkin(seed: u64, f: &Frame) -> [f32; 3] {
    let grain = fbm(seed, f.world.map(|x| x * 10.0));
    let flesh = mix([0.93, 0.45, 0.05], [0.98, 0.58, 0.12], grain);
    if f.rho > 0.9 {
        return mix(flesh, [0.75, 0.30, 0.03], (f.rho - 0.9) / 0.08);
    }
    if f.rho > 0.55 {
        return flesh;
    }
    // The hollow: stringy pulp (thin noise ridges) and flat cream seeds around the wall.
    let (d, _) = nearest_seed(seed + 41, f.world.map(|x| x * 8.0));
    if f.rho > 0.3 && d < 0.18 {
        return [0.95, 0.90, 0.70];
    }
    let strings = (fbm(seed + 7, f.world.map(|x| x * 14.0)) - 0.5).abs();
    if strings < 0.06 {
        [0.96, 0.62, 0.20]
    } else {
        mix([0.55, 0.30, 0.08], [0.80, 0.45, 0.10], grain)
    }
}

fn dragonfruit(seed: u64, f: &Frame) -> [f32; 3] {
    if f.rho > 0.88 {
        return mix([0.85, 0.10, 0.45], [0.95, 0.25, 0.55], fbm(seed, f.world.map(|x| x * 8.0)));
    }
    let flesh = mix([0.93, 0.92, 0.88], [0.99, 0.98, 0.95], fbm(seed + 3, f.world.map(|x| x * 10.0)));
    let (d, _) = nearest_seed(seed + 53, f.world.map(|x| x * 22.0));
    if d < 0.22 {
        [0.02, 0.02, 0.02]
    } else {
        flesh
    }
}

fn pineapple(seed: u64, f: &Frame) -> [f32; 3] {
    let (r, angle) = f.around_long_axis();
    if r < 0.2 {
        return mix([0.93, 0.88, 0.62], [0.88, 0.80, 0.50], fbm(seed, f.world.map(|x| x * 12.0)));
    }
    if f.rho > 0.85 {
        // Eyes: a cellular pattern of brown pits in the yellow under the rind.
        let (d, _) = nearest_seed(seed + 61, f.world.map(|x| x * 7.0));
        return if d < 0.3 { [0.45, 0.30, 0.10] } else { [0.90, 0.75, 0.25] };
    }
    let fibre = 0.5 + 0.5 * (angle * 60.0 + 4.0 * fbm(seed + 9, f.world.map(|x| x * 6.0))).sin();
    mix([0.95, 0.78, 0.15], [1.0, 0.90, 0.35], fibre)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recipes_are_seeded_and_layered() {
        let (lo, hi) = ([-1.0; 3], [1.0; 3]);
        for recipe in Recipe::ALL {
            let a = color(recipe, 7, [0.3, 0.1, -0.2], lo, hi);
            assert_eq!(a, color(recipe, 7, [0.3, 0.1, -0.2], lo, hi));
            assert!(a.iter().all(|c| (0.0..=1.0).contains(c)));
            // Every recipe is a pattern, not a flat colour: a vertical cut through the middle
            // has colours far apart.
            let cut: Vec<[f32; 3]> = (0..900)
                .map(|i| color(recipe, 7, [0.05, (i % 30) as f32 / 15.0 - 1.0, (i / 30) as f32 / 15.0 - 1.0], lo, hi))
                .collect();
            let spread = (0..3)
                .map(|k| {
                    cut.iter().map(|c| c[k]).fold(0.0f32, f32::max) - cut.iter().map(|c| c[k]).fold(1.0f32, f32::min)
                })
                .fold(0.0f32, f32::max);
            assert!(spread > 0.3, "{recipe:?}: channel spread {spread}");
            assert!(Recipe::parse(&format!("{recipe:?}").to_lowercase()) == Some(recipe));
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
