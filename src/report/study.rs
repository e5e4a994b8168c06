//! `splatbake study`: error against run time on problems with known answers, over a ladder of
//! resolutions (dx, with dt from the CFL rule), with the observed convergence order and a plot.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;
use thiserror::Error;

use crate::sim::cpu::CpuSolver;
use crate::sim::frames::ParticleSetup;
use crate::sim::models;
use crate::sim::{
    Backend, BoundaryMode, ColliderParams, ColliderShape, MaterialParams, MaterialSpec, ModelKind, Motion, SimConfig,
    SimError,
};

#[derive(Debug, Error)]
pub enum StudyError {
    #[error("unknown built-in study `{0}`; `splatbake study --list` names them")]
    Unknown(String),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("{0}")]
    Measure(String),
    #[error("{path}: cannot write plot: {message}")]
    Plot { path: String, message: String },
}

/// One resolution of a study.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Grid spacing (m); for `nacc_hydrostatic` the strain increment of the load path.
    pub dx: f64,
    /// Largest substep taken (s); for `nacc_hydrostatic` the load increment again.
    pub dt: f64,
    pub substeps: u64,
    pub particles: usize,
    pub wall_s: f64,
    /// Relative error against the analytic answer (user scenes: against the finest run).
    pub error: f64,
    /// User scenes only: relative error of the objects' centre-of-mass trajectories.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub com_error: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Study {
    pub name: String,
    pub description: String,
    pub reference: String,
    pub rows: Vec<Row>,
    /// Least-squares slope of log(error) against log(dx).
    pub observed_order: f64,
    pub expected_order: f64,
}

pub struct Builtin {
    pub name: &'static str,
    pub description: &'static str,
    pub expected_order: f64,
    run: fn(level: usize) -> Result<Row, StudyError>,
    reference: &'static str,
}

pub const LEVELS: usize = 3;

pub fn builtins() -> Vec<Builtin> {
    vec![
        Builtin {
            name: "free_fall",
            description: "a jelly cube falling 0.2 s under gravity; error of the mean height",
            reference: "z(t) = z0 − g t² / 2",
            expected_order: 1.0,
            run: free_fall,
        },
        Builtin {
            name: "bar_frequency",
            description: "fixed-free elastic bar (ν = 0) in its first mode; error of the frequency",
            reference: "f = c / (4 L), c = √(E/ρ)",
            expected_order: 1.0,
            run: |l| bar(l, false),
        },
        Builtin {
            name: "p_wave",
            description:
                "laterally confined fixed-free column (ν = 0.3) in its first mode; error of the wave speed 4 L f",
            reference: "c_p = √((λ + 2μ)/ρ)",
            expected_order: 1.0,
            run: |l| bar(l, true),
        },
        Builtin {
            name: "nacc_hydrostatic",
            description: "NACC material point under hydrostatic compression; error of the pressure at first yield \
                          (ladder over the strain increment, reported as dx)",
            reference: "yield at p0 = κ sinh(ξ max(−α0, 0))",
            expected_order: 1.0,
            run: nacc_hydrostatic,
        },
        Builtin {
            name: "angular_momentum",
            description: "a spinning elastic cube without gravity for 0.2 s; drift of the particles' angular \
                          momentum Σ x × m v (APIC keeps the rest in C)",
            reference: "L(t) = L(0)",
            expected_order: 2.0,
            run: spinning,
        },
    ]
}

fn material(model: ModelKind, e: f32, nu: f32, rho: f32) -> Result<MaterialParams, SimError> {
    MaterialParams::resolve(&MaterialSpec::new("study", model, e, nu, rho))
}

fn config(dx: f32, fps: f32, m: MaterialParams, colliders: Vec<ColliderParams>, gravity: [f32; 3]) -> SimConfig {
    SimConfig {
        dx,
        domain_min: [-1.0; 3],
        domain_max: [1.0; 3],
        gravity,
        fps,
        frames: 1,
        cfl: 0.4,
        fixed_substep: None,
        max_substep: None,
        materials: vec![m],
        colliders,
        deterministic: true,
        track_total_deformation: false,
    }
}

/// A box of particles at spacing dx/2 (8 per cell) filling [lo, hi].
fn block(lo: [f32; 3], hi: [f32; 3], dx: f32) -> ParticleSetup {
    let sp = dx / 2.0;
    let n: [usize; 3] = std::array::from_fn(|a| ((hi[a] - lo[a]) / sp).round().max(1.0) as usize);
    let mut s = ParticleSetup::default();
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                s.positions.push([
                    lo[0] + (i as f32 + 0.5) * sp,
                    lo[1] + (j as f32 + 0.5) * sp,
                    lo[2] + (k as f32 + 0.5) * sp,
                ]);
                s.velocities.push([0.0; 3]);
                s.volumes.push(sp * sp * sp);
                s.material_ids.push(0);
            }
        }
    }
    s
}

fn dx_of(level: usize, coarse: f32) -> f32 {
    coarse / (1 << level) as f32
}

fn free_fall(level: usize) -> Result<Row, StudyError> {
    let dx = dx_of(level, 0.08);
    let m = material(ModelKind::FixedCorotated, 1e4, 0.3, 1000.0)?;
    let cfg = config(dx, 50.0, m, vec![], [0.0, 0.0, -9.81]);
    let setup = block([-0.08, -0.08, 0.5], [0.08, 0.08, 0.66], dx);
    let z0 = mean(&setup.positions, 2);
    let n = setup.len();
    let start = Instant::now();
    let mut s = CpuSolver::new(cfg, setup)?;
    let mut dt = 0.0f64;
    let mut last = None;
    for _ in 0..10 {
        let f = s.advance_frame()?;
        dt = dt.max(f.diagnostics.dt);
        last = Some(f);
    }
    let wall = start.elapsed().as_secs_f64();
    let f = last.ok_or_else(|| StudyError::Measure("no frames".into()))?;
    let t = s.time();
    let exact = z0 - 0.5 * 9.81 * t * t;
    let err = (mean(&f.positions, 2) - exact).abs() / (0.5 * 9.81 * t * t);
    Ok(Row { dx: dx as f64, dt, substeps: s.substeps(), particles: n, wall_s: wall, error: err, com_error: None })
}

fn bar(level: usize, confined: bool) -> Result<Row, StudyError> {
    let dx = dx_of(level, 0.04);
    let len = 0.4f32;
    let (e, nu, rho) = (1e4f32, if confined { 0.3 } else { 0.0 }, 1000.0f32);
    let m = material(ModelKind::FixedCorotated, e, nu, rho)?;
    let c = if confined { m.wave_speed() } else { (e as f64 / rho as f64).sqrt() };
    let freq = c / (4.0 * len as f64);
    let half = dx; // cross-section: two cells
    let wall = |center: [f32; 3], half_size: [f32; 3], mode| ColliderParams {
        shape: ColliderShape::aligned_box(center, half_size),
        mode,
        friction: 0.0,
        motion: Motion::Static,
    };
    // The clamp fills x < 0; confinement boxes touch the bar's four long faces.
    let mut colliders = vec![wall([-0.25, 0.0, 0.0], [0.25, 0.5, 0.5], BoundaryMode::Sticky)];
    if confined {
        let t = 0.2;
        for (ax, s) in [(1, 1.0f32), (1, -1.0), (2, 1.0), (2, -1.0)] {
            let mut center = [len / 2.0, 0.0, 0.0];
            center[ax] = s * (half + t);
            let mut hs = [len, 0.5, 0.5];
            hs[ax] = t;
            colliders.push(wall(center, hs, BoundaryMode::Slip));
        }
    }
    let fps = 400.0;
    let cfg = config(dx, fps, m, colliders, [0.0; 3]);
    let mut setup = block([0.0, -half, -half], [len, half, half], dx);
    let amp = 0.02 * c as f32;
    for (p, v) in setup.positions.iter().zip(setup.velocities.iter_mut()) {
        *v = [amp * (std::f32::consts::FRAC_PI_2 * p[0] / len).sin(), 0.0, 0.0];
    }
    let n = setup.len();
    let start = Instant::now();
    let mut s = CpuSolver::new(cfg, setup)?;
    // Mean axial velocity ∝ cos(2π f t): its zero crossings are T/4 and 3T/4 apart by T/2.
    let mut crossings = Vec::new();
    let (mut t_prev, mut v_prev) = (0.0, mean_f32(&s.particles().v, 0));
    let mut dt = 0.0f64;
    let frames = (1.2 / freq * fps as f64).ceil() as u32;
    for _ in 0..frames {
        let f = s.advance_frame()?;
        dt = dt.max(f.diagnostics.dt);
        let v = mean(&f.velocities, 0);
        let t = f.diagnostics.time;
        if v_prev.signum() != v.signum() && v_prev != 0.0 {
            crossings.push(t_prev + (t - t_prev) * v_prev / (v_prev - v));
        }
        (t_prev, v_prev) = (t, v);
        if crossings.len() == 2 {
            break;
        }
    }
    let wall_s = start.elapsed().as_secs_f64();
    if crossings.len() < 2 {
        return Err(StudyError::Measure(format!("bar at dx {dx}: fewer than two velocity zero crossings")));
    }
    let measured = 1.0 / (2.0 * (crossings[1] - crossings[0]));
    Ok(Row {
        dx: dx as f64,
        dt,
        substeps: s.substeps(),
        particles: n,
        wall_s,
        error: (measured - freq).abs() / freq,
        com_error: None,
    })
}

fn nacc_hydrostatic(level: usize) -> Result<Row, StudyError> {
    let mut m = material(ModelKind::Nacc, 1e5, 0.3, 1000.0)?;
    m.alpha0 = -0.04;
    let p0 = models::nacc::p0_from_alpha(m.bulk as f64, m.xi as f64, m.alpha0 as f64);
    // Log-strain increment placed so yield falls half-way through a step at every level: the
    // first plastic trial then overshoots p0 by half an increment, which halves with the step.
    let j_yield = models::nacc::j_from_p(p0, m.bulk as f64);
    let strain_to_yield = -j_yield.ln() / 3.0;
    let step = strain_to_yield / (8.0 * (1 << level) as f64 + 0.5);
    let start = Instant::now();
    let mut alpha = m.alpha0;
    let mut f = nalgebra::Matrix3::<f32>::identity();
    let mut steps = 0u64;
    let mut yield_p = None;
    // Shrink F isotropically by `step` in log strain per increment until the first plastic step.
    while steps < 1_000_000 {
        steps += 1;
        let trial = f * (-step as f32).exp();
        let j_trial = trial.determinant() as f64;
        let before = alpha;
        let up = models::update(&m, &trial, &mut alpha);
        if alpha != before {
            yield_p = Some(models::nacc::p_from_j(j_trial, m.bulk as f64));
            break;
        }
        f = up.f;
    }
    let p = yield_p.ok_or_else(|| StudyError::Measure("NACC never yielded".into()))?;
    Ok(Row {
        dx: step,
        dt: step,
        substeps: steps,
        particles: 1,
        wall_s: start.elapsed().as_secs_f64(),
        error: (p - p0).abs() / p0,
        com_error: None,
    })
}

fn spinning(level: usize) -> Result<Row, StudyError> {
    let dx = dx_of(level, 0.08);
    let m = material(ModelKind::FixedCorotated, 5e4, 0.3, 1000.0)?;
    let cfg = config(dx, 50.0, m, vec![], [0.0; 3]);
    let mut setup = block([-0.08; 3], [0.08; 3], dx);
    setup.velocities = setup.positions.iter().map(|p| [-p[1] * 4.0, p[0] * 4.0, 0.0]).collect();
    let n = setup.len();
    let lz = |x: &[[f32; 3]], v: &[[f32; 3]], mass: f64| -> f64 {
        x.iter().zip(v).map(|(x, v)| mass * (x[0] as f64 * v[1] as f64 - x[1] as f64 * v[0] as f64)).sum()
    };
    let mass = setup.volumes[0] as f64 * 1000.0;
    let l0 = lz(&setup.positions, &setup.velocities, mass);
    let start = Instant::now();
    let mut s = CpuSolver::new(cfg, setup)?;
    let mut dt = 0.0f64;
    let mut l = l0;
    for _ in 0..10 {
        let f = s.advance_frame()?;
        dt = dt.max(f.diagnostics.dt);
        l = lz(&f.positions, &f.velocities, mass);
    }
    Ok(Row {
        dx: dx as f64,
        dt,
        substeps: s.substeps(),
        particles: n,
        wall_s: start.elapsed().as_secs_f64(),
        error: ((l - l0) / l0).abs(),
        com_error: None,
    })
}

fn mean(v: &[[f32; 3]], axis: usize) -> f64 {
    v.iter().map(|p| p[axis] as f64).sum::<f64>() / v.len().max(1) as f64
}
fn mean_f32(v: &[[f32; 3]], axis: usize) -> f64 {
    mean(v, axis)
}

/// Least-squares slope of log(error) on log(dx).
pub fn observed_order(rows: &[Row]) -> f64 {
    let pts: Vec<(f64, f64)> =
        rows.iter().filter(|r| r.error > 0.0 && r.dx > 0.0).map(|r| (r.dx.ln(), r.error.ln())).collect();
    if pts.len() < 2 {
        return f64::NAN;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    sxy / sxx
}

/// Runs a built-in study over [`LEVELS`] resolutions.
pub fn run_builtin(name: &str) -> Result<Study, StudyError> {
    let b = builtins().into_iter().find(|b| b.name == name).ok_or_else(|| StudyError::Unknown(name.into()))?;
    let rows = (0..LEVELS).map(|l| (b.run)(l)).collect::<Result<Vec<_>, _>>()?;
    Ok(Study {
        name: b.name.into(),
        description: b.description.into(),
        reference: b.reference.into(),
        observed_order: observed_order(&rows),
        expected_order: b.expected_order,
        rows,
    })
}

impl Study {
    pub fn to_text(&self) -> String {
        let mut s = format!("{}: {}\nreference: {}\n", self.name, self.description, self.reference);
        s += &format!(
            "{:>12} {:>12} {:>9} {:>9} {:>10} {:>12}\n",
            "dx", "dt", "substeps", "particles", "wall_s", "error"
        );
        for r in &self.rows {
            s += &format!(
                "{:>12.4e} {:>12.4e} {:>9} {:>9} {:>10.3} {:>12.4e}",
                r.dx, r.dt, r.substeps, r.particles, r.wall_s, r.error
            );
            if let Some(c) = r.com_error {
                s += &format!("  com_error {c:.4e}");
            }
            s += "\n";
        }
        s += &format!("observed order {:.2} (expected ≈ {})\n", self.observed_order, self.expected_order);
        s
    }

    /// Log-log plot of error against wall time, as SVG (no fonts needed).
    pub fn write_plot(&self, path: &Path) -> Result<(), StudyError> {
        use plotters::prelude::*;
        let err = |e: String| StudyError::Plot { path: path.display().to_string(), message: e };
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (640, 480)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
            let (mut tmin, mut tmax, mut emin, mut emax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for r in &self.rows {
                let t = r.wall_s.max(1e-6);
                let e = r.error.max(1e-16);
                tmin = tmin.min(t);
                tmax = tmax.max(t);
                emin = emin.min(e);
                emax = emax.max(e);
            }
            let mut chart = ChartBuilder::on(&root)
                .caption(format!("{}: error vs run time", self.name), ("sans-serif", 20))
                .margin(20)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d((tmin / 2.0..tmax * 2.0).log_scale(), (emin / 2.0..emax * 2.0).log_scale())
                .map_err(|e| err(e.to_string()))?;
            chart
                .configure_mesh()
                .x_desc("wall seconds")
                .y_desc("relative error")
                .draw()
                .map_err(|e| err(e.to_string()))?;
            let pts: Vec<(f64, f64)> = self.rows.iter().map(|r| (r.wall_s.max(1e-6), r.error.max(1e-16))).collect();
            chart.draw_series(LineSeries::new(pts.clone(), &BLUE)).map_err(|e| err(e.to_string()))?;
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, BLUE.filled()))).map_err(|e| err(e.to_string()))?;
            root.present().map_err(|e| err(e.to_string()))?;
        }
        crate::util::atomic::write_bytes_atomically(path, svg.as_bytes()).map_err(|e| err(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_of_an_exact_power_law() {
        let rows: Vec<Row> = [0.1, 0.05, 0.025]
            .iter()
            .map(|&dx| Row {
                dx,
                dt: dx,
                substeps: 1,
                particles: 1,
                wall_s: 1.0,
                error: 3.0 * dx * dx,
                com_error: None,
            })
            .collect();
        assert!((observed_order(&rows) - 2.0).abs() < 1e-12);
    }

    /// Every built-in converges: error falls level to level and the observed order is near the
    /// expected one, judged on the finest pair (the coarse levels of a 3-level ladder are
    /// pre-asymptotic).
    #[test]
    fn every_builtin_converges_at_its_order() {
        for b in builtins() {
            let s = run_builtin(b.name).unwrap_or_else(|e| panic!("{}: {e}", b.name));
            assert_eq!(s.rows.len(), LEVELS);
            assert!(s.rows.windows(2).all(|w| w[1].error < w[0].error), "{}", s.to_text());
            // The local order of the two finest levels is near the expected one (measured:
            // 0.97–1.09 for the first-order studies, 1.83 for the second-order one), and the
            // coarse pair is no closer: the ladder approaches the asymptotic rate from below.
            let local = |a: &Row, b: &Row| (a.error / b.error).ln() / (a.dx / b.dx).ln();
            let (coarse, fine) = (local(&s.rows[0], &s.rows[1]), local(&s.rows[1], &s.rows[2]));
            assert!((fine - s.expected_order).abs() < 0.2, "finest-pair order {fine:.3}\n{}", s.to_text());
            assert!(
                (fine - s.expected_order).abs() <= (coarse - s.expected_order).abs() + 0.05,
                "orders {coarse:.3} then {fine:.3} move away from {}\n{}",
                s.expected_order,
                s.to_text()
            );
            if s.expected_order == 1.0 {
                assert!((s.observed_order - 1.0).abs() < 0.15, "{}", s.to_text());
            }
            assert!(s.rows.last().is_some_and(|r| r.error < 0.05), "{}", s.to_text());
        }
    }

    #[test]
    fn hydrostatic_nacc_yields_at_p0_first_order() {
        let s = run_builtin("nacc_hydrostatic").unwrap_or_else(|e| panic!("{e}"));
        assert!(s.rows.iter().all(|r| r.error < 0.06), "{}", s.to_text());
        assert!(s.rows.windows(2).all(|w| w[1].error < w[0].error), "{}", s.to_text());
        assert!((s.observed_order - 1.0).abs() < 0.05, "{}", s.to_text());
    }
}
