//! The run report: `report.json` (everything), `report.txt` (a short summary for people), and
//! `energy.png` / `momentum.png` curves. plotters has no fonts in this build, so the PNGs are
//! plain curves on a white background — axes and legend are described in `report.txt`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::gaussians::ObjectSpan;
use crate::sim::frames::FrameDiagnostics;
use crate::util::atomic::write_bytes_atomically;

/// A report file that could not be written (or serialised), naming the file.
#[derive(Debug, Error)]
#[error("{}: {source}", path.display())]
pub struct ReportError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// One cache file in the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CacheFile {
    pub path: String,
    pub bytes: u64,
    pub sha256: String,
}

/// Everything a bake did: `report.json` is this, plus the total time and the plots' ranges.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    pub splatbake: String,
    pub scene: String,
    pub backend: String,
    pub particles: usize,
    pub objects: Vec<ObjectSpan>,
    pub dx: f32,
    pub fps: f32,
    pub frames_written: (u32, u32),
    pub resumed_from_frame: Option<u32>,
    pub plan: Vec<ReportStage>,
    /// Wall time per stage (s): load, simulate, normals, relight, render, cache.ply, cache.relit_ply,
    /// cache.vdb, cache.mcap, cache.usd.
    pub stage_wall_s: BTreeMap<String, f64>,
    pub total_substeps: u64,
    pub stability: Stability,
    pub diagnostics: Vec<FrameDiagnostics>,
    /// Connected pieces of ≥ 8 particles per frame, frame 0 first: particles linked within
    /// 1.5 dx through intact material (a NACC particle at α ≥ 0 links nothing).
    #[serde(default)]
    pub fragments: Vec<usize>,
    /// Per frame, frame 0 first: the mass fraction of every piece holding at least 1 % of the
    /// mass, largest first.
    #[serde(default)]
    pub fragment_mass_fractions: Vec<Vec<f64>>,
    /// The same count per object, when the scene has more than one (empty otherwise).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub fragments_by_object: BTreeMap<String, Vec<usize>>,
    /// α quantiles per NACC material at the last frame (the damage of Figure 4).
    #[serde(default)]
    pub damage: Vec<crate::report::damage::MaterialDamage>,
    /// Per frame, frame 0 first: the deepest any particle sits inside a ground, box or sphere
    /// collider, in cells (0 when none is inside; the limit users notice is half a cell).
    #[serde(default)]
    pub penetration_dx: Vec<f64>,
    /// Each object's size at rest and at the end, over its elastic particles: whether a jelly
    /// kept its shape or spread.
    #[serde(default)]
    pub shape: Vec<crate::report::outcome::ShapeHeld>,
    pub caches: Vec<CacheFile>,
    pub notes: Vec<String>,
    /// What the bake was priced at before it ran, beside what it took.
    #[serde(default)]
    pub estimate: Option<CostEstimate>,
    /// The memory the bake was priced at beside its measured peak RSS.
    #[serde(default)]
    pub memory: Option<MemoryEstimate>,
}

/// A short run of the scene's own particles that measures this machine's solver throughput.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub particles: usize,
    pub substeps: u32,
    pub wall_s: f64,
    pub particle_substeps_per_s: f64,
}

/// A bake's price before it runs (substeps, what sets them, estimated simulation time) and,
/// once it has run, the truth beside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CostEstimate {
    pub substeps_per_frame: f64,
    pub substep_s: f64,
    /// The material, collider or setting that sets the substep.
    pub set_by: String,
    pub particles: usize,
    /// Frames to simulate.
    pub frames: u32,
    pub calibration: Option<Calibration>,
    pub estimated_simulate_s: Option<f64>,
    pub measured_simulate_s: Option<f64>,
    pub measured_substeps: Option<u64>,
    pub note: Option<String>,
    /// Wall time of pricing (the calibration run with its set-up).
    #[serde(default)]
    pub pricing_s: f64,
}

/// A bake's memory estimate (`bake::memory` makes it) and, after the run, the measured peak
/// beside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemoryEstimate {
    pub particles: u64,
    pub grid_blocks: u64,
    pub pixels: u64,
    pub particle_bytes: u64,
    pub grid_bytes: u64,
    pub render_bytes: u64,
    pub base_bytes: u64,
    pub total_bytes: u64,
    /// What this machine had free when the bake started, and where that figure came from.
    pub available_bytes: Option<u64>,
    pub available_from: Option<String>,
    /// The process's peak resident set (`VmHWM`) at the end of the bake.
    #[serde(default)]
    pub measured_peak_rss_bytes: Option<u64>,
}

/// "1.2 h", "3.4e9 years": a duration a person can read.
pub fn human_seconds(s: f64) -> String {
    const YEAR: f64 = 365.25 * 86_400.0;
    if !s.is_finite() {
        return "forever".into();
    }
    match s {
        s if s < 120.0 => format!("{s:.1} s"),
        s if s < 7_200.0 => format!("{:.1} min", s / 60.0),
        s if s < 172_800.0 => format!("{:.1} h", s / 3_600.0),
        s if s < YEAR => format!("{:.1} days", s / 86_400.0),
        s => format!("{:.2e} years", s / YEAR),
    }
}

impl CostEstimate {
    /// "3.3e14 substeps per frame (dt …, set by material `jelly` …), 24 frames of 1000 particles:
    /// estimated 2.1e9 years of simulation at 2.5e6 particle-substeps/s (measured here)".
    pub fn summary(&self) -> String {
        let time = match (&self.estimated_simulate_s, &self.calibration) {
            (Some(s), Some(c)) => format!(
                "estimated {} of simulation at {:.3e} particle-substeps/s (measured on {} of its particles)",
                human_seconds(*s),
                c.particle_substeps_per_s,
                c.particles
            ),
            _ => self.note.clone().unwrap_or_else(|| "no time estimate".into()),
        };
        format!(
            "{:.3e} substeps per frame ({}), {} frames of {} particles: {time}",
            self.substeps_per_frame, self.set_by, self.frames, self.particles
        )
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReportStage {
    pub name: String,
    pub decision: String,
    pub reason: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Stability {
    pub min_j: f32,
    pub max_j: f32,
    pub max_speed: f32,
    /// Relative change of the total energy (kinetic + potential + elastic) first to last frame.
    pub energy_drift: f64,
}

impl Stability {
    /// det F range, top speed and energy drift over the simulated frames (`diagnostics[0]` is
    /// the rest state).
    pub fn of(diagnostics: &[FrameDiagnostics]) -> Stability {
        let energy = |d: &FrameDiagnostics| d.kinetic_energy + d.potential_energy + d.elastic_energy;
        let (e0, e1) = (diagnostics.get(1).map(energy).unwrap_or(0.0), diagnostics.last().map(energy).unwrap_or(0.0));
        let simulated = &diagnostics[1.min(diagnostics.len())..];
        Stability {
            min_j: simulated.iter().map(|d| d.min_j).fold(f32::INFINITY, f32::min),
            max_j: simulated.iter().map(|d| d.max_j).fold(f32::NEG_INFINITY, f32::max),
            max_speed: simulated.iter().map(|d| d.max_speed).fold(0.0, f32::max),
            energy_drift: if e0.abs() > 0.0 { (e1 - e0) / e0.abs() } else { 0.0 },
        }
    }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    write_bytes_atomically(path, bytes).map_err(|source| ReportError { path: path.to_path_buf(), source })
}

const W: u32 = 640;
const H: u32 = 360;

/// Draws each series (x = frame) scaled to a shared y range; returns that range.
fn plot(path: &Path, series: &[(RGBColor, Vec<f64>)]) -> Result<(f64, f64), String> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, ys) in series {
        for &y in ys.iter().filter(|y| y.is_finite()) {
            lo = lo.min(y);
            hi = hi.max(y);
        }
    }
    if !lo.is_finite() {
        lo = 0.0;
        hi = 1.0;
    }
    if hi - lo < 1e-12 {
        hi = lo + 1.0;
    }
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let margin = 20.0;
    let to_px = |i: usize, n: usize, y: f64| {
        let x = margin + (W as f64 - 2.0 * margin) * i as f64 / (n.max(2) - 1) as f64;
        let v = H as f64 - margin - (H as f64 - 2.0 * margin) * (y - lo) / (hi - lo);
        (x as i32, v as i32)
    };
    // Axes: bottom and left edges, and the zero line when it is in range.
    let axis = BLACK.stroke_width(1);
    root.draw(&PathElement::new(vec![(20, (H - 20) as i32), ((W - 20) as i32, (H - 20) as i32)], axis))
        .map_err(|e| e.to_string())?;
    root.draw(&PathElement::new(vec![(20, 20), (20, (H - 20) as i32)], axis)).map_err(|e| e.to_string())?;
    if lo < 0.0 && hi > 0.0 {
        let (_, y0) = to_px(0, 2, 0.0);
        root.draw(&PathElement::new(vec![(20, y0), ((W - 20) as i32, y0)], RGBColor(180, 180, 180).stroke_width(1)))
            .map_err(|e| e.to_string())?;
    }
    for (color, ys) in series {
        let pts: Vec<(i32, i32)> = ys.iter().enumerate().map(|(i, &y)| to_px(i, ys.len(), y)).collect();
        root.draw(&PathElement::new(pts, color.stroke_width(2))).map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok((lo, hi))
}

fn curves(path: &Path, series: &[(RGBColor, Vec<f64>)]) -> Result<(f64, f64), ReportError> {
    // Draw to a temporary name, then rename, like every other output.
    let tmp = path.with_extension("tmp.png");
    let range =
        plot(&tmp, series).map_err(|m| ReportError { path: path.to_path_buf(), source: std::io::Error::other(m) })?;
    std::fs::rename(&tmp, path).map_err(|source| ReportError { path: path.to_path_buf(), source })?;
    Ok(range)
}

/// Writes report.json, report.txt, energy.png and momentum.png into `out`.
pub fn write_report(out: &Path, report: &Report, total_s: f64) -> Result<(), ReportError> {
    let d: &[FrameDiagnostics] = &report.diagnostics;
    let pick = |f: &dyn Fn(&FrameDiagnostics) -> f64| d.iter().map(f).collect::<Vec<_>>();
    let energy_range = curves(
        &out.join("energy.png"),
        &[
            (RGBColor(220, 50, 40), pick(&|x| x.kinetic_energy)),
            (RGBColor(40, 110, 220), pick(&|x| x.potential_energy)),
            (RGBColor(40, 160, 60), pick(&|x| x.elastic_energy)),
            (BLACK, pick(&|x| x.kinetic_energy + x.potential_energy + x.elastic_energy)),
        ],
    )?;
    let momentum_range = curves(
        &out.join("momentum.png"),
        &[
            (RGBColor(220, 50, 40), pick(&|x| x.momentum[0])),
            (RGBColor(40, 160, 60), pick(&|x| x.momentum[1])),
            (RGBColor(40, 110, 220), pick(&|x| x.momentum[2])),
        ],
    )?;
    let json_error = |e: serde_json::Error| ReportError { path: out.join("report.json"), source: e.into() };
    let mut json = serde_json::to_value(report).map_err(json_error)?;
    json["total_wall_s"] = serde_json::json!(total_s);
    json["plots"] = serde_json::json!({
        "energy.png": {"x": "frame", "y_range_J": [energy_range.0, energy_range.1],
                       "curves": {"red": "kinetic", "blue": "potential", "green": "elastic", "black": "total"}},
        "momentum.png": {"x": "frame", "y_range_kg_m_per_s": [momentum_range.0, momentum_range.1],
                         "curves": {"red": "x", "green": "y", "blue": "z"}},
    });
    let text = serde_json::to_string_pretty(&json).map_err(json_error)?;
    write_file(&out.join("report.json"), text.as_bytes())?;

    let mut t = String::new();
    t.push_str(&format!("splatbake {} — {}\n", report.splatbake, report.scene));
    t.push_str(&format!(
        "backend: {}   particles: {}   dx: {} m   frames {}..{} at {} fps   substeps: {}\n",
        report.backend,
        report.particles,
        report.dx,
        report.frames_written.0,
        report.frames_written.1,
        report.fps,
        report.total_substeps
    ));
    if let Some(f) = report.resumed_from_frame {
        t.push_str(&format!("resumed from frame {f}\n"));
    }
    if let Some(m) = &report.memory {
        let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
        let peak = m.measured_peak_rss_bytes.map_or("unknown".into(), |b| format!("{:.0} MiB", mib(b)));
        t.push_str(&format!("memory: estimated {:.0} MiB, measured peak {peak}\n", mib(m.total_bytes)));
    }
    t.push_str("\nplan:\n");
    for s in &report.plan {
        t.push_str(&format!("  {:<8}  {:<18} {}\n", s.decision, s.name, s.reason));
    }
    t.push_str("\nwall time (s):\n");
    for (k, v) in &report.stage_wall_s {
        t.push_str(&format!("  {k:<16} {v:.3}\n"));
    }
    t.push_str(&format!("  {:<16} {total_s:.3}\n", "total"));
    if let Some(e) = &report.estimate {
        t.push_str(&format!("\nprice before the run: {}\n", e.summary()));
        if let (Some(est), Some(got)) = (e.estimated_simulate_s, e.measured_simulate_s) {
            t.push_str(&format!("simulation estimated {est:.2} s, took {got:.2} s ({:.2}×)\n", got / est.max(1e-12)));
        }
    }
    let s = &report.stability;
    t.push_str(&format!(
        "\nstability: det F in [{:.4}, {:.4}], max speed {:.3} m/s, energy drift {:+.2}%\n",
        s.min_j,
        s.max_j,
        s.max_speed,
        100.0 * s.energy_drift
    ));
    t.push_str(&format!(
        "curves: energy.png (kinetic red, potential blue, elastic green, total black; J in [{:.4e}, {:.4e}]),\n        momentum.png (x red, y green, z blue; kg·m/s in [{:.4e}, {:.4e}])\n",
        energy_range.0, energy_range.1, momentum_range.0, momentum_range.1
    ));
    if let (Some(first), Some(last)) = (report.fragments.first(), report.fragments.last()) {
        let most = report.fragments.iter().max().unwrap_or(last);
        t.push_str(&format!(
            "fragments (≥ 8 particles linked within 1.5 dx through intact material): {first} at rest, {last} at the end, {most} at most\n"
        ));
    }
    if let Some(last) = report.fragment_mass_fractions.last().filter(|f| f.len() > 1) {
        let shares: Vec<String> = last.iter().map(|f| format!("{:.1} %", 100.0 * f)).collect();
        t.push_str(&format!("  mass of the pieces ≥ 1 % at the end: {}\n", shares.join(", ")));
    }
    for (object, counts) in &report.fragments_by_object {
        let (last, most) = (counts.last().copied().unwrap_or(0), counts.iter().max().copied().unwrap_or(0));
        t.push_str(&format!("  {object}: {last} at the end, {most} at most\n"));
    }
    for d in &report.damage {
        let q = &d.alpha_quantiles;
        let (lo, med, hi) =
            (q.first().copied().unwrap_or(0.0), q.get(3).copied().unwrap_or(0.0), q.last().copied().unwrap_or(0.0));
        t.push_str(&format!(
            "damage `{}` at the end: alpha min {lo:.4} median {med:.4} max {hi:.4}, {:.1} % yielded (alpha above alpha0), {:.1} % softened (alpha >= 0)\n",
            d.material,
            100.0 * d.yielded_fraction,
            100.0 * d.softened_fraction
        ));
    }
    if let Some((f, worst)) = report.penetration_dx.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) {
        t.push_str(&format!("contact: deepest penetration into a collider {worst:.3} dx (frame {f}; limit 0.5)\n"));
    }
    for s in &report.shape {
        t.push_str(&format!(
            "shape `{}`: largest extent {:.3} m at rest, {:.3} m at the end; central 98 % {:.3} → {:.3} m ({:.2}×); \
             the body ({:.1} % of it, linked within 1.5 dx) {:.3} m at the end ({:.2}×)\n",
            s.object,
            s.rest_extent_m,
            s.end_extent_m,
            s.rest_central_extent_m,
            s.end_central_extent_m,
            s.central_ratio(),
            100.0 * s.end_body_share,
            s.end_body_extent_m,
            s.body_ratio()
        ));
    }
    t.push_str(&format!("\ncaches ({} files, SHA-256 in report.json):\n", report.caches.len()));
    // Per-frame sequences (`ply/`, `vdb/`, `images/`, `relit/`, ...) as one line a folder and extension.
    let mut sequences: std::collections::BTreeMap<String, usize> = Default::default();
    for c in &report.caches {
        match c.path.split_once('/') {
            Some((dir, name)) => {
                let ext = name.rsplit_once('.').map(|(_, e)| e).unwrap_or("");
                *sequences.entry(format!("{dir}/frame_NNNN.{ext}")).or_default() += 1;
            }
            None => t.push_str(&format!("  {}  {} bytes  {}\n", c.path, c.bytes, &c.sha256[..16])),
        }
    }
    for (pattern, frames) in sequences {
        t.push_str(&format!("  {pattern}  {frames} frames\n"));
    }
    for n in &report.notes {
        t.push_str(&format!("note: {n}\n"));
    }
    write_file(&out.join("report.txt"), t.as_bytes())?;
    Ok(())
}
