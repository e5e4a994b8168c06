//! The damage distribution per material (paper Figure 4): quantiles of the NACC hardening state
//! α at a frame. α grows from α0 as a particle dilates plastically; at α ≥ 0 its yield surface
//! has shrunk to nothing (p0 = K sinh(ξ max(-α, 0)) = 0), so it has no cohesion left.

use serde::{Deserialize, Serialize};

/// Quantile levels reported, as fractions.
pub const LEVELS: [f32; 7] = [0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaterialDamage {
    pub material: String,
    pub particles: usize,
    /// α at the [`LEVELS`] quantiles (min, 5 %, 25 %, median, 75 %, 95 %, max).
    pub alpha_quantiles: Vec<f32>,
    /// Share of the material's particles with α ≥ 0 (no yield strength left).
    pub softened_fraction: f64,
    /// Share that has yielded at all (α above its α0): the softened path of a bullet shows here
    /// long before any particle reaches α = 0.
    #[serde(default)]
    pub yielded_fraction: f64,
}

/// α quantiles of every material that has particles; `names[m]` names material `m`, whose
/// particles start at `alpha0[m]`.
pub fn alpha_quantiles(alpha: &[f32], material_ids: &[u32], names: &[String], alpha0: &[f32]) -> Vec<MaterialDamage> {
    let mut out = Vec::new();
    for (m, name) in names.iter().enumerate() {
        let mut values: Vec<f32> =
            alpha.iter().zip(material_ids).filter(|(_, &id)| id as usize == m).map(|(&a, _)| a).collect();
        if values.is_empty() {
            continue;
        }
        values.sort_by(f32::total_cmp);
        let last = values.len() - 1;
        let at = |q: f32| values[((q * last as f32).round() as usize).min(last)];
        let softened = values.iter().filter(|&&a| a >= 0.0).count();
        let start = alpha0.get(m).copied().unwrap_or(f32::NEG_INFINITY);
        // Above α0 by more than f32 rounding of the return map's update.
        let yielded = values.iter().filter(|&&a| a > start + 1e-6 * start.abs().max(1.0)).count();
        out.push(MaterialDamage {
            material: name.clone(),
            particles: values.len(),
            alpha_quantiles: LEVELS.iter().map(|&q| at(q)).collect(),
            softened_fraction: softened as f64 / values.len() as f64,
            yielded_fraction: yielded as f64 / values.len() as f64,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_per_material_and_match_a_sorted_reference() {
        // Material 0: α = -0.1, -0.09, ..., 0.0 (11 values, one at 0); material 1: all -0.5.
        let mut alpha: Vec<f32> = (0..11).map(|i| (i as f32 - 10.0) * 0.01).collect();
        let mut ids = vec![0u32; 11];
        alpha.extend([-0.5; 4]);
        ids.extend([1; 4]);
        let names = vec!["flesh".to_string(), "rind".to_string(), "unused".to_string()];
        let d = alpha_quantiles(&alpha, &ids, &names, &[-0.1, -0.5, -0.5]);
        assert_eq!(d.len(), 2, "materials without particles are left out");
        assert_eq!((d[0].material.as_str(), d[0].particles), ("flesh", 11));
        let q = &d[0].alpha_quantiles;
        assert!((q[0] + 0.1).abs() < 1e-6 && (q[3] + 0.05).abs() < 1e-6 && q[6].abs() < 1e-6, "{q:?}");
        assert!((d[0].softened_fraction - 1.0 / 11.0).abs() < 1e-9);
        // Flesh starts at -0.1: ten of its eleven have yielded; the rind none.
        assert!((d[0].yielded_fraction - 10.0 / 11.0).abs() < 1e-9 && d[1].yielded_fraction == 0.0);
        assert!(d[1].alpha_quantiles.iter().all(|&a| a == -0.5) && d[1].softened_fraction == 0.0);
    }
}
