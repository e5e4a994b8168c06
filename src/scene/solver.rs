//! The scene file's simulation blocks turned into the solver's own parameter types, so that
//! `crate::sim` never sees the file schema.

use std::path::Path;

use crate::sim::frames::ParticleSetup;
use crate::sim::{self, ColliderParams, ColliderShape, MaterialParams, MaterialSpec, Motion, SimConfig, SimError};

use super::schema::{BackendKind, BoundaryMode, Collider, Material, Scene};

impl From<BoundaryMode> for sim::BoundaryMode {
    fn from(b: BoundaryMode) -> Self {
        match b {
            BoundaryMode::Sticky => sim::BoundaryMode::Sticky,
            BoundaryMode::Slip => sim::BoundaryMode::Slip,
            BoundaryMode::Separate => sim::BoundaryMode::Separate,
        }
    }
}

impl From<BackendKind> for sim::BackendKind {
    fn from(b: BackendKind) -> Self {
        match b {
            BackendKind::Cpu => sim::BackendKind::Cpu,
            BackendKind::Gpu => sim::BackendKind::Gpu,
        }
    }
}

/// The solver's view of a scene material (the shininess is the renderer's).
pub fn material_spec(m: &Material) -> MaterialSpec {
    MaterialSpec {
        name: m.name.clone(),
        model: m.model,
        youngs: m.youngs_modulus,
        nu: m.nu,
        rho: m.rho,
        alpha0: m.alpha0,
        beta: m.beta,
        xi: m.xi,
        m: m.m,
        friction_angle_deg: m.friction_angle_deg,
        return_map: m.return_map,
        k: m.k,
        strength: m.weibull_modulus.map(|modulus| crate::sim::strength::StrengthField {
            modulus,
            length: m.flaw_length.unwrap_or(crate::sim::strength::DEFAULT_FLAW_LENGTH),
            seed: m.flaw_seed.unwrap_or(0),
        }),
        crack_band: m.crack_band,
    }
}

/// Resolves and validates one scene material; errors name the material and the field.
pub fn material_params(m: &Material) -> Result<MaterialParams, SimError> {
    MaterialParams::resolve(&material_spec(m))
}

/// A scene collider as the solver's collider; `index` names it in errors. A mesh collider's
/// `source` is read relative to `scene_path`, a sequence's frames at `fps` (the collider's or
/// the scene's).
pub fn collider_params(c: &Collider, index: usize, scene_path: &Path, fps: f32) -> Result<ColliderParams, SimError> {
    let motion = |v: &[f32; 3], w: &[f32; 3], p: &Option<super::schema::Path>| {
        Motion::resolve(v, w, p.as_ref().map(|p| p.keyframes.as_slice()), index)
    };
    match c {
        Collider::Ground { height, mode, friction } => ColliderParams::new(
            ColliderShape::Ground { height: *height },
            (*mode).into(),
            *friction,
            Motion::Static,
            index,
        ),
        Collider::Walls { mode, friction } => ColliderParams::new(
            ColliderShape::Walls { cells: sim::DEFAULT_WALL_CELLS },
            (*mode).into(),
            *friction,
            Motion::Static,
            index,
        ),
        Collider::Sphere { center, radius, mode, friction, velocity, angular_velocity, path } => ColliderParams::new(
            ColliderShape::Sphere { center: *center, radius: *radius },
            (*mode).into(),
            *friction,
            motion(velocity, angular_velocity, path)?,
            index,
        ),
        Collider::Box { center, half_size, rotation, mode, friction, velocity, angular_velocity, path } => {
            ColliderParams::new(
                ColliderShape::Box { center: *center, half_size: *half_size, rotation: unit(*rotation) },
                (*mode).into(),
                *friction,
                motion(velocity, angular_velocity, path)?,
                index,
            )
        }
        // A blade cuts: material in its way takes its velocity (sticky, no friction).
        Collider::Blade { center, half_size, rotation, velocity, angular_velocity, path } => ColliderParams::new(
            ColliderShape::Box { center: *center, half_size: *half_size, rotation: unit(*rotation) },
            sim::BoundaryMode::Sticky,
            0.0,
            motion(velocity, angular_velocity, path)?,
            index,
        ),
        Collider::Mesh { source, transform, mode, friction, velocity, angular_velocity, path, fps: own, animation } => {
            let timing = super::collider_mesh::Timing { fps: own.unwrap_or(fps), animation: animation.as_deref() };
            let mesh = super::collider_mesh::load(scene_path, source, transform, timing, index)?;
            ColliderParams::new(
                ColliderShape::Mesh(std::sync::Arc::new(mesh)),
                (*mode).into(),
                *friction,
                motion(velocity, angular_velocity, path)?,
                index,
            )
        }
    }
}

/// A quaternion scaled to unit length (load validation refused zero ones).
fn unit(q: [f32; 4]) -> [f32; 4] {
    crate::sim::motion::quat_normalize(q.map(|c| c as f64)).map(|c| c as f32)
}

/// One line per collider the grid widened ([`ColliderShape::resolved_on_grid`]): what
/// the scene asked for, what the solver runs, and why, for the bake's notes.
pub fn widened_colliders(scene: &Scene, config: &SimConfig) -> Vec<String> {
    let fps = scene.simulation.fps;
    let describe = |shape: &ColliderShape| match shape {
        ColliderShape::Box { half_size, .. } => format!("half_size {half_size:?}"),
        ColliderShape::Sphere { radius, .. } => format!("radius {radius}"),
        _ => String::new(),
    };
    scene
        .colliders
        .iter()
        .enumerate()
        .zip(&config.colliders)
        .filter(|((_, c), _)| !matches!(c, Collider::Mesh { .. }))
        .filter_map(|((i, c), resolved)| {
            let given = collider_params(c, i, Path::new(""), fps).ok()?.shape;
            (given != resolved.shape).then(|| {
                format!(
                    "collider {i}: {} widened to {} (at dx {}, a thinner collider can sit between grid nodes and touch none)",
                    describe(&given),
                    describe(&resolved.shape),
                    config.dx
                )
            })
        })
        .collect()
}

/// A pin's `path` as the solver's pose track (4-column rows: the identity rotation;
/// quaternions normalised); no path: held still at the origin, so pinned particles stay put.
pub fn pose_track(path: Option<&crate::scene::PosePath>) -> sim::pins::PoseTrack {
    let identity = [1.0, 0.0, 0.0, 0.0];
    let Some(path) = path else {
        return sim::pins::PoseTrack { keys: vec![sim::pins::PoseKey { t: 0.0, x: [0.0; 3], q: identity }] };
    };
    let keys = path
        .keyframes
        .iter()
        .map(|row| {
            let at = |i: usize| row.get(i).copied().unwrap_or(0.0);
            let q = if row.len() >= 8 { [at(4), at(5), at(6), at(7)] } else { identity };
            let norm = q.iter().map(|c| c * c).sum::<f32>().sqrt().max(1e-12);
            sim::pins::PoseKey { t: at(0), x: [at(1), at(2), at(3)], q: q.map(|c| c / norm) }
        })
        .collect();
    sim::pins::PoseTrack { keys }
}

/// The scene's simulation block, materials and colliders resolved for these particles.
/// Mesh colliders' files are read relative to `scene_path`.
pub fn sim_config(scene: &Scene, scene_path: &Path, setup: &ParticleSetup) -> Result<SimConfig, SimError> {
    let materials = scene.materials.iter().map(material_params).collect::<Result<Vec<_>, _>>()?;
    let fps = scene.simulation.fps;
    let colliders = scene
        .colliders
        .iter()
        .enumerate()
        .map(|(i, c)| collider_params(c, i, scene_path, fps))
        .collect::<Result<Vec<_>, _>>()?;
    let s = &scene.simulation;
    let settings = sim::SimSettings {
        dx: s.dx,
        domain_min: s.domain_min,
        domain_max: s.domain_max,
        gravity: s.gravity,
        fps: s.fps,
        frames: s.frames,
        cfl: s.cfl,
        substep: s.substep,
        max_substep: s.max_substep,
        deterministic: s.deterministic,
        track_total_deformation: scene.render.deform == crate::sim::frames::DeformBy::Total,
    };
    SimConfig::resolve(&settings, materials, colliders, setup)
}

/// The substep a scene will run at (with `dx`, the spacing its particles are seeded for), known
/// before any particle exists: every material counts, and the objects' initial velocities.
/// `check` refuses a cost past [`crate::sim::MAX_SUBSTEPS_PER_FRAME`] with the cause and the fix.
pub fn substep_cost(
    scene: &Scene,
    scene_path: &Path,
    dx: f32,
    check: bool,
) -> Result<crate::sim::SubstepCost, SimError> {
    let mut scene = scene.clone();
    scene.simulation.dx = Some(dx);
    let config = sim_config(&scene, scene_path, &ParticleSetup::default())?;
    let used = vec![true; config.materials.len()];
    let norm = |v: &[f32; 3]| (v.iter().map(|c| (*c as f64).powi(2)).sum::<f64>()).sqrt();
    let speed = scene.objects.iter().map(|o| norm(&o.velocity)).fold(0.0, f64::max);
    if check {
        config.check_cost(&used, speed)
    } else {
        Ok(config.substep_cost(&used, speed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SCENE: &str = r#"
[simulation]
dx = 0.02
fps = 30

[[materials]]
name = "jelly"
model = "nacc"
E = 2000.0
nu = 0.45
rho = 1000.0
friction_angle_deg = 40.0
return_map = "center"

[[objects]]
name = "cube"
shape = { kind = "box", size = [0.2, 0.2, 0.2] }
material = "jelly"

[[colliders]]
kind = "ground"
height = -0.5
mode = "slip"

[[colliders]]
kind = "blade"
center = [0.0, 0.0, 0.3]
half_size = [0.2, 0.001, 0.05]
path = { keyframes = [[0.0, 0.0, 0.0, 0.3], [0.5, 0.0, 0.0, -0.1]] }
"#;

    #[test]
    fn a_scene_becomes_the_solver_config_field_for_field() {
        let scene = super::super::parse_scene(SCENE, std::path::Path::new("t.toml")).unwrap();
        let setup = ParticleSetup {
            positions: vec![[0.0; 3]],
            velocities: vec![[0.0; 3]],
            volumes: vec![1e-6],
            material_ids: vec![0],
        };
        let c = sim_config(&scene, Path::new("scene.toml"), &setup).unwrap();
        assert_eq!(c.dx, 0.02);
        assert_eq!(c.fps, 30.0);
        let m = &c.materials[0];
        assert_eq!((m.model, m.return_map), (sim::ModelKind::Nacc, sim::ReturnMap::Center));
        assert_eq!(c.colliders[0].mode, sim::BoundaryMode::Slip);
        assert_eq!(c.colliders[0].shape, ColliderShape::Ground { height: -0.5 });
        // A blade is a sticky, frictionless box on its path.
        assert_eq!((c.colliders[1].mode, c.colliders[1].friction), (sim::BoundaryMode::Sticky, 0.0));
        assert!(matches!(c.colliders[1].motion, Motion::Keyframes(ref k) if k.len() == 2));
        let mut bad = scene.clone();
        bad.materials[0].nu = 0.5;
        let e = sim_config(&bad, Path::new("scene.toml"), &setup).unwrap_err().to_string();
        assert!(e.contains("jelly") && e.contains("nu"), "{e}");
    }

    #[test]
    fn the_substep_cost_is_known_before_any_particle_and_extreme_ones_are_refused() {
        let scene = super::super::parse_scene(SCENE, std::path::Path::new("t.toml")).unwrap();
        // The jelly (E 2000, ν 0.45, ρ 1000): c = √((λ+2μ)/ρ); dt = cfl · dx / c.
        let m = material_params(&scene.materials[0]).unwrap();
        let c = m.wave_speed();
        let cost = substep_cost(&scene, Path::new("scene.toml"), 0.02, true).unwrap();
        let want = scene.simulation.cfl as f64 * 0.02f32 as f64 / c;
        assert!((cost.dt / want - 1.0).abs() < 1e-9, "{cost:?} vs {want}");
        assert_eq!(cost.per_frame, ((1.0 / 30.0) / cost.dt).ceil());
        assert!(matches!(cost.limit, crate::sim::SubstepLimit::Material { ref name, .. } if name == "jelly"));
        // E = 1e30 needs ~1e14 substeps a frame: refused, naming the material and the fix.
        let mut stiff = scene.clone();
        stiff.materials[0].youngs_modulus = 1e30;
        let e = substep_cost(&stiff, Path::new("scene.toml"), 0.02, true).unwrap_err().to_string();
        assert!(e.contains("jelly") && e.contains("--force") && e.contains("substeps per frame"), "{e}");
        assert!(substep_cost(&stiff, Path::new("scene.toml"), 0.02, false).unwrap().per_frame > 1e12);
        // A bullet at 1e6 m/s (4e6 substeps a frame at this dx): the collider sets the step.
        let mut fast = scene.clone();
        fast.colliders.push(Collider::Sphere {
            center: [0.0; 3],
            radius: 0.01,
            mode: BoundaryMode::Sticky,
            friction: 0.0,
            velocity: [1e6, 0.0, 0.0],
            angular_velocity: [0.0; 3],
            path: None,
        });
        let e = substep_cost(&fast, Path::new("scene.toml"), 0.02, true).unwrap_err().to_string();
        assert!(e.contains("collider") && e.contains("--force"), "{e}");
    }
}
