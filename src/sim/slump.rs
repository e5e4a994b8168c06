//! Will a body hold itself up? Under gravity g an elastic column of height h carries ρ g h at its
//! base, so its strain there is about ρ g h / E. What sets the sag is that ratio, not E alone:
//! Table A1's E = 2000 Pa jelly, taken with ρ = 1000 instead of the table's ρ = 2, is 500× softer
//! per unit density, and a 0.25 m cube of it slumps into a puddle (strain 1.2). `plan` and `bake`
//! warn before that, naming the object and the stiffness that would hold it.

use std::collections::BTreeSet;

use crate::gaussians::ObjectSpan;
use crate::sim::frames::ParticleSetup;
use crate::sim::params::SimConfig;

/// Above this base strain (ρ g h / E) a body slumps visibly: it is warned about.
pub const SLUMP_STRAIN: f64 = 0.25;
/// The stiffness suggested holds the body within this strain (10 %).
pub const HOLDING_STRAIN: f64 = 0.1;

/// One material of one object that cannot hold itself up.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Slump {
    pub object: String,
    pub material: String,
    /// The object's extent along gravity (m).
    pub height_m: f64,
    /// ρ g h / E.
    pub strain: f64,
    pub youngs: f32,
    pub rho: f32,
    /// The Young's modulus that keeps the base strain at [`HOLDING_STRAIN`] (Pa).
    pub holding_youngs: f64,
}

impl std::fmt::Display for Slump {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "object `{}` ({:.2} m tall) would slump under its own weight: material `{}` (E {} Pa, ρ {} kg/m³) \
             gives ρ g h / E = {:.2} (above {SLUMP_STRAIN}); E ≥ {:.2e} Pa would hold it within {:.0} %, \
             or keep Table A1's E/ρ (docs/sim.md, \"Can it hold itself up?\")",
            self.object,
            self.height_m,
            self.material,
            self.youngs,
            self.rho,
            self.strain,
            self.holding_youngs,
            100.0 * HOLDING_STRAIN
        )
    }
}

/// Every (object, material) whose base strain under its own weight passes [`SLUMP_STRAIN`]; only
/// materials meant to keep their shape elastically are asked (sand piles and fluid flows by design).
pub fn slumping(config: &SimConfig, setup: &ParticleSetup, objects: &[ObjectSpan]) -> Vec<Slump> {
    let g = config.gravity.iter().map(|&c| (c as f64).powi(2)).sum::<f64>().sqrt();
    if !(g > 0.0) {
        return Vec::new();
    }
    let down: [f64; 3] = std::array::from_fn(|a| config.gravity[a] as f64 / g);
    let mut out = Vec::new();
    for object in objects {
        let range = object.range.start.min(setup.len())..object.range.end.min(setup.len());
        let along = setup.positions[range.clone()]
            .iter()
            .map(|p| p.iter().zip(&down).map(|(&x, &d)| x as f64 * d).sum::<f64>())
            .filter(|v| v.is_finite());
        let (lo, hi) = along.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
        if !(hi > lo) {
            continue;
        }
        let height = hi - lo;
        let materials: BTreeSet<u32> = setup.material_ids[range].iter().copied().collect();
        for material in materials.iter().filter_map(|&m| config.materials.get(m as usize)) {
            if !material.model.holds_its_shape() || !(material.youngs > 0.0) {
                continue;
            }
            let load = material.rho as f64 * g * height;
            let strain = load / material.youngs as f64;
            if strain > SLUMP_STRAIN {
                out.push(Slump {
                    object: object.name.clone(),
                    material: material.name.clone(),
                    height_m: height,
                    strain,
                    youngs: material.youngs,
                    rho: material.rho,
                    holding_youngs: load / HOLDING_STRAIN,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::params::ModelKind;

    fn column(height: f32, model: ModelKind, youngs: f32, rho: f32) -> (SimConfig, ParticleSetup, Vec<ObjectSpan>) {
        let (mut config, _) = crate::sim::bench::jelly_cube(8, 1).unwrap();
        config.materials[0].model = model;
        config.materials[0].youngs = youngs;
        config.materials[0].rho = rho;
        let positions: Vec<[f32; 3]> = (0..=10).map(|k| [0.5, 0.5, 0.2 + height * k as f32 / 10.0]).collect();
        let n = positions.len();
        let setup = ParticleSetup {
            positions,
            velocities: vec![[0.0; 3]; n],
            volumes: vec![1e-6; n],
            material_ids: vec![0; n],
        };
        (config, setup, vec![ObjectSpan { name: "cube".into(), range: 0..n }])
    }

    #[test]
    fn a_soft_jelly_slumps_and_a_stiff_one_holds() {
        // Table A1's E = 2000 Pa at ρ = 1000 and 0.25 m: ρ g h / E = 1000 · 9.81 · 0.25 / 2000 = 1.23.
        let (mut config, setup, objects) = column(0.25, ModelKind::FixedCorotated, 2000.0, 1000.0);
        config.gravity = [0.0, 0.0, -9.81];
        let s = slumping(&config, &setup, &objects);
        assert_eq!(s.len(), 1, "{s:?}");
        assert!((s[0].strain - 1.226_25).abs() < 1e-3, "{s:?}");
        assert!((s[0].height_m - 0.25).abs() < 1e-6);
        assert!((s[0].holding_youngs - 24_525.0).abs() < 1.0, "{s:?}");
        let text = s[0].to_string();
        assert!(text.contains("`cube`") && text.contains("E ≥ 2.45e4 Pa"), "{text}");
        // The table's own ρ = 2 (its E/ρ) holds: strain 0.0025.
        config.materials[0].rho = 2.0;
        assert!(slumping(&config, &setup, &objects).is_empty());
        // Real gelatine, E 2e4 at ρ 1000, holds a 0.25 m cube (0.12).
        config.materials[0].rho = 1000.0;
        config.materials[0].youngs = 2e4;
        assert!(slumping(&config, &setup, &objects).is_empty());
        // Without gravity nothing sags.
        config.materials[0].youngs = 2000.0;
        config.gravity = [0.0; 3];
        assert!(slumping(&config, &setup, &objects).is_empty());
    }

    #[test]
    fn sand_and_fluid_are_not_asked() {
        for model in [ModelKind::DruckerPrager, ModelKind::Fluid] {
            let (mut config, setup, objects) = column(1.0, model, 100.0, 1000.0);
            config.gravity = [0.0, 0.0, -9.81];
            assert!(slumping(&config, &setup, &objects).is_empty(), "{model:?}");
        }
    }
}
