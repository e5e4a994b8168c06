//! `splatbake study SCENE.toml --fracture`: does a scene's fracture converge as dx shrinks?
//!
//! Fracture has no analytic answer and no particle of one run is "the same" as one of another,
//! so the study compares what a user sees: at the last frame, the number of fragments (pieces of
//! ≥ 8 particles linked through intact material, as `report.json` counts them), the share of the
//! mass in the largest one, and the energy the run dissipated (initial total energy minus the
//! last frame's kinetic + potential + elastic energy: plastic work, contact and the transfer's
//! numerical damping together; the solvers do not book plastic work apart). The convergence is
//! judged from Cauchy differences between neighbouring levels, |q(dx_l) − q(dx_{l+1})|: they
//! shrink as the grid converges, and the slope of log difference against log dx is the observed
//! order.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use crate::prepare::objects::scene_dx;
use crate::report::fragments::{fragments, FrameParticles};
use crate::report::scene_study::{prepare_level, Level, SceneStudyError};
use crate::report::study::{observed_order, Row, Study};
use crate::scene::Scene;

/// One resolution of the ladder, at its last frame.
#[derive(Debug, Clone, Serialize)]
pub struct FractureRow {
    pub dx: f64,
    /// Largest substep taken (s).
    pub dt: f64,
    pub substeps: u64,
    pub particles: usize,
    /// Wall time of the simulation alone (s).
    pub wall_s: f64,
    /// Fragments (≥ 8 particles) at the last frame.
    pub fragments: usize,
    /// Mass fractions of the pieces holding ≥ 1 % of the mass, largest first.
    pub mass_fractions: Vec<f64>,
    /// The largest piece's share of the mass.
    pub largest_share: f64,
    /// Energy lost between the rest state and the last frame (J).
    pub dissipated_j: f64,
    /// The same, as a fraction of the initial total energy.
    pub dissipated_share: f64,
}

/// Cauchy differences between level l and l + 1, for each measured quantity.
#[derive(Debug, Clone, Serialize)]
pub struct Differences {
    /// dx of the coarser level of each pair.
    pub dx: Vec<f64>,
    pub fragments: Vec<f64>,
    pub largest_share: Vec<f64>,
    pub dissipated_share: Vec<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct FractureStudy {
    pub name: String,
    pub description: String,
    pub frames: u32,
    pub rows: Vec<FractureRow>,
    pub differences: Differences,
    /// Slope of log |Δ largest share| against log dx (NaN when a difference is 0 or only one pair).
    pub observed_order_largest_share: f64,
    /// Slope of log |Δ dissipated share| against log dx.
    pub observed_order_dissipated: f64,
    /// What the figures do not mean in this scene (a moving collider's work on the material).
    pub notes: Vec<String>,
}

/// Runs `scene` at every dx of `dxs` (coarsest first) for `frames` frames (the scene's own
/// count when `None`) and measures its fracture at the last frame.
pub fn run_fracture(
    scene: &Scene,
    scene_path: &Path,
    dxs: &[f32],
    frames: Option<u32>,
) -> Result<FractureStudy, SceneStudyError> {
    let name = scene_path.display().to_string();
    if dxs.len() < 2 {
        return Err(SceneStudyError::Levels { scene: name, levels: dxs.len() });
    }
    let mut scene = scene.clone();
    if let Some(f) = frames {
        scene.simulation.frames = f;
    }
    if scene.simulation.frames == 0 {
        return Err(SceneStudyError::NoFrames { scene: name });
    }
    let levels = dxs.iter().map(|&dx| run_level(&scene, scene_path, dx)).collect::<Result<Vec<_>, _>>()?;
    let moving = levels.first().map_or(0, |(_, moving)| *moving);
    let rows: Vec<FractureRow> = levels.into_iter().map(|(row, _)| row).collect();
    let mut notes = Vec::new();
    if moving > 0 {
        notes.push(format!(
            "{moving} moving collider(s) do work on the material that this study does not measure: `dissipated` is \
             the rest state's energy minus the last frame's, so the collider's work counts against it (it can be \
             negative) and its differences and order are not those of the material's dissipation"
        ));
    }
    let pairs = rows.windows(2);
    let differences = Differences {
        dx: rows.iter().take(rows.len() - 1).map(|r| r.dx).collect(),
        fragments: pairs.clone().map(|w| (w[0].fragments as f64 - w[1].fragments as f64).abs()).collect(),
        largest_share: pairs.clone().map(|w| (w[0].largest_share - w[1].largest_share).abs()).collect(),
        dissipated_share: pairs.map(|w| (w[0].dissipated_share - w[1].dissipated_share).abs()).collect(),
    };
    let order = |d: &[f64]| {
        let rows: Vec<Row> = differences
            .dx
            .iter()
            .zip(d)
            .map(|(&dx, &e)| Row { dx, dt: 0.0, substeps: 0, particles: 0, wall_s: 0.0, error: e, com_error: None })
            .collect();
        observed_order(&rows)
    };
    Ok(FractureStudy {
        description: format!(
            "fracture of a user scene, {} frames, dx {:.4e} to {:.4e} (scene dx {:.4e}); at the last frame: fragments, \
             largest-fragment share, energy dissipated since rest; convergence from the differences of neighbouring levels",
            scene.simulation.frames,
            dxs[0],
            dxs[dxs.len() - 1],
            scene_dx(&scene)
        ),
        name,
        frames: scene.simulation.frames,
        observed_order_largest_share: order(&differences.largest_share),
        observed_order_dissipated: order(&differences.dissipated_share),
        differences,
        rows,
        notes,
    })
}

/// One level of the ladder, and how many of its colliders move (they put energy in).
fn run_level(scene: &Scene, scene_path: &Path, dx: f32) -> Result<(FractureRow, usize), SceneStudyError> {
    let name = || scene_path.display().to_string();
    let sim = |source| SceneStudyError::Sim { scene: name(), source };
    let Level { scene, particles: p, config } = prepare_level(scene, scene_path, dx)?;
    let damage: Vec<bool> = config.materials.iter().map(|m| m.model.plastic_state_is_damage()).collect();
    let masses: Vec<f32> = p
        .setup
        .volumes
        .iter()
        .zip(&p.setup.material_ids)
        .map(|(v, &m)| v * config.materials.get(m as usize).map_or(1.0, |m| m.rho))
        .collect();
    let initial = initial_energy(&config, &p.setup, &masses);
    let moving = config.colliders.iter().filter(|c| c.moves()).count();
    let n = p.setup.len();
    let ids = p.setup.material_ids.clone();
    let start = Instant::now();
    let mut solver = crate::sim::new_backend(scene.simulation.backend.into(), config, p.setup).map_err(sim)?;
    let (mut substeps, mut dt, mut last) = (0u64, 0.0f64, None);
    for _ in 0..scene.simulation.frames {
        let f = solver.advance_frame().map_err(sim)?;
        substeps += f.diagnostics.substeps as u64;
        dt = dt.max(f.diagnostics.dt);
        last = Some(f);
    }
    let wall_s = start.elapsed().as_secs_f64();
    let Some(last) = last else { return Err(SceneStudyError::NoFrames { scene: name() }) };
    let damaged: Vec<bool> = last
        .plastic
        .iter()
        .zip(&ids)
        .map(|(&a, &m)| a >= 0.0 && damage.get(m as usize).copied().unwrap_or(false))
        .collect();
    let frame = FrameParticles { positions: &last.positions, masses: &masses, damaged: &damaged };
    let pieces = fragments(&frame, 1.5 * dx, 8);
    let d = &last.diagnostics;
    let dissipated = initial - (d.kinetic_energy + d.potential_energy + d.elastic_energy);
    let row = FractureRow {
        dx: dx as f64,
        dt,
        substeps,
        particles: n,
        wall_s,
        fragments: pieces.count,
        largest_share: pieces.mass_fractions.first().copied().unwrap_or(0.0),
        mass_fractions: pieces.mass_fractions,
        dissipated_j: dissipated,
        dissipated_share: if initial > 0.0 { dissipated / initial } else { 0.0 },
    };
    Ok((row, moving))
}

/// Kinetic + potential energy of the rest state (its elastic energy is zero: F = I), with the
/// potential measured as the solvers measure it (height above the domain's low corner along −g).
fn initial_energy(config: &crate::sim::SimConfig, setup: &crate::sim::frames::ParticleSetup, masses: &[f32]) -> f64 {
    let g = config.gravity;
    let lo = config.domain_min;
    setup
        .positions
        .iter()
        .zip(&setup.velocities)
        .zip(masses)
        .map(|((x, v), &m)| {
            let m = m as f64;
            let v2: f64 = v.iter().map(|&c| (c as f64).powi(2)).sum();
            0.5 * m * v2 - m * (0..3).map(|a| g[a] as f64 * (x[a] - lo[a]) as f64).sum::<f64>()
        })
        .sum()
}

impl FractureStudy {
    /// The ladder as error against run time, as the other studies plot it: each level but the
    /// finest, with its wall time, and as error its largest-share difference to the next finer.
    pub fn error_study(&self) -> Study {
        let rows = self
            .rows
            .iter()
            .zip(&self.differences.largest_share)
            .map(|(r, &e)| Row {
                dx: r.dx,
                dt: r.dt,
                substeps: r.substeps,
                particles: r.particles,
                wall_s: r.wall_s,
                error: e,
                com_error: None,
            })
            .collect();
        Study {
            name: format!("{} (fracture)", self.name),
            description: self.description.clone(),
            reference: "the next finer level".into(),
            rows,
            observed_order: self.observed_order_largest_share,
            expected_order: 1.0,
        }
    }

    pub fn to_text(&self) -> String {
        let mut s = format!("{}: {}\n", self.name, self.description);
        s += &format!(
            "{:>10} {:>10} {:>9} {:>9} {:>9} {:>9} {:>8} {:>11}  pieces ≥ 1 %\n",
            "dx", "dt", "substeps", "particles", "wall_s", "fragments", "largest", "dissipated"
        );
        for r in &self.rows {
            let pieces: Vec<String> = r.mass_fractions.iter().map(|f| format!("{f:.3}")).collect();
            s += &format!(
                "{:>10.4e} {:>10.3e} {:>9} {:>9} {:>9.1} {:>9} {:>8.3} {:>10.1}%  [{}]\n",
                r.dx,
                r.dt,
                r.substeps,
                r.particles,
                r.wall_s,
                r.fragments,
                r.largest_share,
                100.0 * r.dissipated_share,
                pieces.join(", ")
            );
        }
        s += "differences between neighbouring levels (coarser dx: fragments, largest share, dissipated share):\n";
        for (i, dx) in self.differences.dx.iter().enumerate() {
            s += &format!(
                "  {:>10.4e}: {:>4} {:>8.4} {:>8.4}\n",
                dx,
                self.differences.fragments[i],
                self.differences.largest_share[i],
                self.differences.dissipated_share[i]
            );
        }
        s += &format!(
            "observed order: largest share {:.2}, dissipated energy {:.2}\n",
            self.observed_order_largest_share, self.observed_order_dissipated
        );
        for note in &self.notes {
            s += &format!("note: {note}\n");
        }
        s
    }
}
