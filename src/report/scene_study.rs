//! `splatbake study SCENE.toml`: a resolution ladder for a user scene, with the finest run as the
//! reference (a user scene has no analytic answer).
//!
//! Particles are seeded afresh at every dx, so no particle of one run is "the same" as a particle
//! of another. The error therefore compares fields, not particles:
//! - **displacement field** (the `error` column): u(X) = x(t_end) − X as a function of the
//!   material point X. It is sampled at the finest run's own material points (up to
//!   [`MAX_SAMPLES`], evenly strided); a coarser run's u(X) is the mean displacement of its
//!   particles of the same object whose initial positions lie within one coarse cell (dx) of X.
//!   The error is the RMS of |u_run(X) − u_ref(X)| over the samples, divided by the RMS of
//!   |u_ref| (absolute when the reference barely moves, below 1e-9 m).
//! - **centre of mass** (`com_error`): the RMS over frames and objects of the distance between
//!   each object's centre of mass in the run and in the reference, divided by the RMS
//!   displacement again — a smooth, resolution-independent check on the bulk motion.
//!
//! The ladder ends at the scene's own dx, so a study costs at most a few times the bake itself:
//! dx_l = dx · 2^((L−1−l)/2) for l = 0..L (factor √2 per level, 8^½ ≈ 2.8× fewer particles per level).

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use thiserror::Error;

use crate::prepare::objects::{scene_dx, scene_particles};
use crate::prepare::PrepareError;
use crate::scene::Scene;
use crate::sim::SimError;

use super::study::{observed_order, Row, Study};

/// Most material points the displacement field is compared at (cost bound on large scenes).
pub const MAX_SAMPLES: usize = 4096;
/// Fewest resolutions a study runs (the finest is the reference, so two rows carry an error).
pub const MIN_LEVELS: usize = 3;

#[derive(Debug, Error)]
pub enum SceneStudyError {
    #[error("{scene}: {source}")]
    Prepare { scene: String, source: PrepareError },
    #[error("{scene}: {source}")]
    Sim { scene: String, source: SimError },
    #[error("{scene}: study needs at least {MIN_LEVELS} levels, got {levels}")]
    Levels { scene: String, levels: usize },
    #[error("{scene}: simulation.frames is 0; give --frames N")]
    NoFrames { scene: String },
    #[error("{scene}: at dx {dx} object `{object}` has no particles near a reference point; use fewer levels")]
    Unmapped { scene: String, dx: f32, object: String },
}

/// One object's particles in one run: where they started and where the last frame left them.
struct ObjectRun {
    name: String,
    initial: Vec<[f32; 3]>,
    last: Vec<[f32; 3]>,
}

/// One run of the ladder: what the error needs.
struct Run {
    row: Row,
    objects: Vec<ObjectRun>,
    /// Per frame, per object: centre of mass.
    com: Vec<Vec<[f64; 3]>>,
}

/// Runs the ladder for `scene` (loaded from `scene_path`) over `levels` resolutions and
/// `frames` frames (the scene's own count when `None`).
pub fn run_scene(
    scene: &Scene,
    scene_path: &Path,
    levels: usize,
    frames: Option<u32>,
) -> Result<Study, SceneStudyError> {
    let name = scene_path.display().to_string();
    if levels < MIN_LEVELS {
        return Err(SceneStudyError::Levels { scene: name, levels });
    }
    let mut scene = scene.clone();
    if let Some(f) = frames {
        scene.simulation.frames = f;
    }
    if scene.simulation.frames == 0 {
        return Err(SceneStudyError::NoFrames { scene: name });
    }
    let finest = scene_dx(&scene);
    let mut runs = Vec::with_capacity(levels);
    for l in 0..levels {
        let dx = finest * 2f32.powf((levels - 1 - l) as f32 / 2.0);
        runs.push(run_level(&scene, scene_path, dx)?);
    }
    let Some(reference) = runs.last() else { return Err(SceneStudyError::Levels { scene: name, levels }) };
    let scale = rms_displacement(reference);
    let norm = if scale > 1e-9 { scale } else { 1.0 };
    let mut rows = Vec::with_capacity(levels);
    for (l, run) in runs.iter().enumerate() {
        let mut row = run.row.clone();
        // The reference is exact by definition (mapping it onto itself would only measure the
        // smoothing of the cell average).
        let is_reference = l + 1 == levels;
        row.error = if is_reference { 0.0 } else { displacement_error(run, reference, &name)? / norm };
        row.com_error = Some(if is_reference { 0.0 } else { com_error(run, reference) / norm });
        rows.push(row);
    }
    // The reference's own zero error carries no information about the order.
    let order = observed_order(&rows[..rows.len() - 1]);
    Ok(Study {
        name,
        description: format!(
            "user scene on the {} backend, {} frames, {} levels from dx {:.4e} to {:.4e}; error = RMS difference of the final \
             displacement field at the reference's material points, relative to its RMS (com_error: the \
             objects' centre-of-mass trajectories)",
            match scene.simulation.backend {
                crate::scene::BackendKind::Cpu => "cpu",
                crate::scene::BackendKind::Gpu => "gpu",
            },
            scene.simulation.frames,
            levels,
            rows[0].dx,
            finest
        ),
        reference: "finest run".into(),
        rows,
        observed_order: order,
        expected_order: 1.0,
    })
}

/// One rung of a refinement ladder: the scene at `dx`, its particles and its solver config.
pub(crate) struct Level {
    pub scene: Scene,
    pub particles: crate::prepare::objects::SceneParticles,
    pub config: crate::sim::params::SimConfig,
}

/// Seeds `scene` at `dx` and resolves its solver config (the scene and fracture studies' rungs).
pub(crate) fn prepare_level(scene: &Scene, scene_path: &Path, dx: f32) -> Result<Level, SceneStudyError> {
    let name = || scene_path.display().to_string();
    let mut scene = scene.clone();
    scene.simulation.dx = Some(dx);
    let p = scene_particles(&scene, scene_path).map_err(|source| SceneStudyError::Prepare { scene: name(), source })?;
    let config = crate::scene::solver::sim_config(&scene, scene_path, &p.setup)
        .map_err(|source| SceneStudyError::Sim { scene: name(), source })?;
    Ok(Level { scene, particles: p, config })
}

fn run_level(scene: &Scene, scene_path: &Path, dx: f32) -> Result<Run, SceneStudyError> {
    let name = || scene_path.display().to_string();
    let sim = |source| SceneStudyError::Sim { scene: name(), source };
    let Level { scene, particles: p, config } = prepare_level(scene, scene_path, dx)?;
    let initial = p.setup.positions.clone();
    let masses: Vec<f64> = p
        .setup
        .volumes
        .iter()
        .zip(&p.setup.material_ids)
        .map(|(v, &m)| *v as f64 * config.materials.get(m as usize).map_or(1.0, |m| m.rho as f64))
        .collect();
    let n = p.setup.len();
    let start = Instant::now();
    // The scene's backend (`--backend` overrides it): a study can measure the GPU backend too.
    let mut solver = crate::sim::new_backend(scene.simulation.backend.into(), config, p.setup).map_err(sim)?;
    let mut substeps = 0u64;
    let mut dt = 0.0f64;
    let mut com = Vec::new();
    let mut last = Vec::new();
    for _ in 0..scene.simulation.frames {
        let f = solver.advance_frame().map_err(sim)?;
        substeps += f.diagnostics.substeps as u64;
        dt = dt.max(f.diagnostics.dt);
        com.push(
            p.objects.iter().map(|o| centre_of_mass(&f.positions[o.range.clone()], &masses[o.range.clone()])).collect(),
        );
        last = f.positions;
    }
    let wall_s = start.elapsed().as_secs_f64();
    let objects = p
        .objects
        .iter()
        .map(|o| ObjectRun {
            name: o.name.clone(),
            initial: initial[o.range.clone()].to_vec(),
            last: last[o.range.clone()].to_vec(),
        })
        .collect();
    let row = Row { dx: dx as f64, dt, substeps, particles: n, wall_s, error: 0.0, com_error: None };
    Ok(Run { row, objects, com })
}

fn centre_of_mass(x: &[[f32; 3]], m: &[f64]) -> [f64; 3] {
    let total: f64 = m.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let mut c = [0.0; 3];
    for (x, m) in x.iter().zip(m) {
        for a in 0..3 {
            c[a] += x[a] as f64 * m;
        }
    }
    c.map(|v| v / total)
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

fn disp(x0: [f32; 3], x: [f32; 3]) -> [f64; 3] {
    std::array::from_fn(|a| x[a] as f64 - x0[a] as f64)
}

/// Evenly strided sample indices into the reference's particles of one object.
fn samples(len: usize, total: usize) -> impl Iterator<Item = usize> {
    let budget = (MAX_SAMPLES * len).div_ceil(total.max(1)).max(1);
    let stride = len.div_ceil(budget).max(1);
    (0..len).step_by(stride)
}

fn rms_displacement(reference: &Run) -> f64 {
    let total: usize = reference.objects.iter().map(|o| o.initial.len()).sum();
    let (mut sum, mut count) = (0.0, 0usize);
    for ObjectRun { initial: x0, last: x, .. } in &reference.objects {
        for i in samples(x0.len(), total) {
            sum += dist2(disp(x0[i], x[i]), [0.0; 3]);
            count += 1;
        }
    }
    (sum / count.max(1) as f64).sqrt()
}

/// RMS over the reference's sample points of the difference of the final displacement fields.
fn displacement_error(run: &Run, reference: &Run, scene: &str) -> Result<f64, SceneStudyError> {
    let dx = run.row.dx as f32;
    let total: usize = reference.objects.iter().map(|o| o.initial.len()).sum();
    let (mut sum, mut count) = (0.0, 0usize);
    for (o, ro) in run.objects.iter().zip(&reference.objects) {
        let (name, x0, x, r0, r) = (&o.name, &o.initial, &o.last, &ro.initial, &ro.last);
        let cell = |p: [f32; 3]| p.map(|v| (v / dx).floor() as i32);
        let mut bins: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
        for (i, p) in x0.iter().enumerate() {
            bins.entry(cell(*p)).or_default().push(i as u32);
        }
        for s in samples(r0.len(), total) {
            let c = cell(r0[s]);
            let (mut u, mut k) = ([0.0f64; 3], 0usize);
            for o in 0..27 {
                let key = [c[0] + o % 3 - 1, c[1] + (o / 3) % 3 - 1, c[2] + o / 9 - 1];
                for &i in bins.get(&key).into_iter().flatten() {
                    let i = i as usize;
                    let d2: f32 = (0..3).map(|a| (x0[i][a] - r0[s][a]).powi(2)).sum();
                    if d2 <= dx * dx {
                        let d = disp(x0[i], x[i]);
                        (0..3).for_each(|a| u[a] += d[a]);
                        k += 1;
                    }
                }
            }
            if k == 0 {
                return Err(SceneStudyError::Unmapped { scene: scene.into(), dx, object: name.clone() });
            }
            let u = u.map(|v| v / k as f64);
            sum += dist2(u, disp(r0[s], r[s]));
            count += 1;
        }
    }
    Ok((sum / count.max(1) as f64).sqrt())
}

/// RMS over frames and objects of the centre-of-mass distance to the reference.
fn com_error(run: &Run, reference: &Run) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for (a, b) in run.com.iter().zip(&reference.com) {
        for (a, b) in a.iter().zip(b) {
            sum += dist2(*a, *b);
            count += 1;
        }
    }
    (sum / count.max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_cover_each_object_within_budget() {
        let all: Vec<usize> = samples(10_000, 20_000).collect();
        assert!(all.len() <= MAX_SAMPLES / 2 + 1 && all.len() > MAX_SAMPLES / 4, "{}", all.len());
        assert_eq!(samples(10, 20).count(), 10);
    }
}
