//! `splatbake bake`: plan → load → simulate → caches, with a run report, per-frame checkpoints
//! for `--resume`, and atomic files throughout.
//!
//! Output folder layout: `ply/frame_NNNN.ply`, `vdb/frame_NNNN.vdb`, `images/frame_NNNN.png|exr`
//! (relit renders from the scene camera), `relit/frame_NNNN.ply` (relit colours in SH DC, for
//! tools that cannot shade), `bake.mcap`, `bake.splat4d`, `bake.usdc`, `report.json`, `report.txt`, `energy.png`, `momentum.png`, and while a bake is unfinished
//! `.splatbake/` (the solver checkpoint after the last complete frame and every frame's state).
//!
//! Resume and integrity: after frame k the bake writes frame k's state, then its PLY/VDB files,
//! (and its normals → relight → images) then the solver checkpoint — each atomically. A bake killed at any moment resumes from the
//! last checkpoint and recomputes at most one frame, whose files come out bit-identical (the
//! solver restores bit-identically). MCAP and USD are single files for the whole bake: they are
//! written at the end from the stored per-frame states, so a resumed bake rewrites them whole.
//! On SIGINT the bake stops after the current frame and finalises an MCAP of the frames so far.

pub mod estimate;
mod frame_files;
pub mod memory;
pub mod profile;
mod resume;
mod whole;

use std::cell::Cell;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use sha2::{Digest, Sha256};
use thiserror::Error;

use crate::cache;
use crate::gaussians::{Cloud, ObjectSpan};
use crate::prepare::objects::{scene_particles, PrepareError, SceneParticles};
use crate::render::{Camera, Lighting, RenderError};
use crate::report::progress::{Progress, ProgressMode};
pub use crate::report::run::{CacheFile, Report, ReportStage, Stability};
use crate::scene::{BackendKind, OutputFormat, Plan, Scene, Stage, StageDecision};
use crate::sim::{new_backend, Backend, SimError};
use crate::util::atomic::write_bytes_atomically;

use frame_files::{timed, FrameOutputs, FrameWriter, StageTimes};
use resume::StateStore;

#[derive(Debug, Error)]
pub enum BakeError {
    #[error(transparent)]
    Prepare(#[from] PrepareError),
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Usd(#[from] cache::usd::UsdError),
    #[error(transparent)]
    Mcap(#[from] cache::mcap::McapCacheError),
    #[error(transparent)]
    Vdb(#[from] cache::vdb::VdbError),
    #[error(transparent)]
    Ply(#[from] cache::ply_seq::PlySeqError),
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Writing `bake.splat4d`.
    #[error(transparent)]
    Splat4d(#[from] crate::formats::FormatError),
    /// Writing the review page (`viewer/`).
    #[error(transparent)]
    Viewer(#[from] cache::viewer::ViewerError),
    #[error(transparent)]
    Image(#[from] cache::images::ImageWriteError),
    #[error(transparent)]
    Report(#[from] crate::report::run::ReportError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("--frames {start}..{end}: {message}")]
    Frames { start: u32, end: u32, message: String },
    #[error("{path}: cannot resume: {message}")]
    Resume { path: PathBuf, message: String },
    /// SIGINT/SIGTERM: the finished frames' files are complete (MCAP, splat4d finalised).
    #[error("cancelled after frame {frame}; resume with --resume")]
    Interrupted { frame: u32 },
    #[error("--from-frame {frame}: {message}")]
    Rebake { frame: u32, message: String },
    #[error(transparent)]
    Cost(#[from] estimate::CostRefused),
    #[error(transparent)]
    Lock(#[from] crate::util::lock::LockError),
    #[error(transparent)]
    Memory(#[from] memory::MemoryRefused),
}

/// The bake's lock file under `OUT/.splatbake/` ([`crate::util::lock`]).
pub const BAKE_LOCK: &str = "lock";

/// What to do when the scene asks for USD and `pxr` is missing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UsdPolicy {
    /// Fail before simulating (the `bake` command).
    Require,
    /// Leave USD out and say how to turn it on (the `demo`).
    SkipIfMissing,
}

pub struct BakeOptions {
    pub out_dir: PathBuf,
    pub backend: Option<BackendKind>,
    /// Frames to write, `start..end` (end exclusive; frame 0 is the rest state).
    pub frames: Option<(u32, u32)>,
    pub resume: bool,
    pub progress: ProgressMode,
    pub python: Option<PathBuf>,
    pub usd_policy: UsdPolicy,
    /// Set by a SIGINT/SIGTERM handler: stop at the next substep and finalise the frames done.
    pub interrupt: Arc<AtomicBool>,
    /// Keep every frame's full solver checkpoint in `.splatbake/` after the bake, for `from_frame`.
    pub keep_states: bool,
    /// Re-simulate from this frame's kept checkpoint (a bake made with `keep_states`).
    pub from_frame: Option<u32>,
    /// Run even past [`crate::sim::MAX_SUBSTEPS_PER_FRAME`] substeps per frame, a day of
    /// estimated simulation, or the memory free here ([`memory`]).
    pub force: bool,
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> BakeError + '_ {
    move |source| BakeError::Io { path: path.to_path_buf(), source }
}

/// Runs the whole bake — plan, load, resume, simulate, whole-bake caches, report — and returns
/// the report (also written to `report.json` / `report.txt`).
pub fn bake(scene: &Scene, scene_path: &Path, opts: &BakeOptions) -> Result<Report, BakeError> {
    let started = Instant::now();
    // One writer per folder, taken before anything is read or written: a second bake (or a
    // --resume of this one) into the same folder is refused at once, naming the holder.
    let out = &opts.out_dir;
    std::fs::create_dir_all(out)
        .map_err(|source| crate::util::lock::LockError::NotWritable { folder: out.clone(), source })?;
    let lock = crate::util::lock::lock_folder(out, BAKE_LOCK)?;
    let mut scene = scene.clone();
    if let Some(kind) = opts.backend {
        scene.simulation.backend = kind;
    }
    let (first, end) = frame_range(&scene, opts.frames)?;
    let mut planned = plan_stage(&scene, opts)?;
    if let Some(who) = &lock.took_over {
        planned.notes.push(format!("took over the lock of a bake that was killed ({who})"));
    }
    let mut wall = StageTimes::new();

    let t = Instant::now();
    let (loaded, mut backend, mut price) = load_stage(&mut scene, scene_path, end - 1, opts.force)?;
    timed(&mut wall, "load", t);
    let moved = [("fill", loaded.times.fill_s), ("texture", loaded.times.texture_s), ("pricing", price.pricing_s)];
    for (stage, seconds) in moved {
        if seconds > 0.0 {
            *wall.entry(stage.into()).or_default() += seconds;
            *wall.entry("load".into()).or_default() -= seconds;
        }
    }
    planned.notes.extend(loaded.widened.iter().cloned());
    planned.notes.push(format!("price before the run: {}", price.summary()));
    planned.outputs.voxel = scene.output.vdb_voxel.unwrap_or(loaded.dx);
    if let Some(lighting) = planned.outputs.lighting.as_mut() {
        planned.notes.extend(lighting.take_source_shininess(&scene, &loaded.source_shininess));
    }
    let ranges: Vec<(String, std::ops::Range<usize>)> =
        loaded.objects.iter().map(|o| (o.name.clone(), o.range.clone())).collect();
    let mut images = crate::render::output::FrameImages::from_scene(&scene, &ranges)?;
    if let Some(lighting) = &planned.outputs.lighting {
        // Relighting uses the default shadow settings, as the catcher does: they share maps.
        images.shadow_cache = lighting.shadow_cache.clone();
    }
    planned.outputs.images = Some(images);

    // A run killed mid-write (SIGKILL) leaves its temporaries; no cache file is ever half-written
    // under its real name, but the litter goes before this run writes anything.
    let stale = crate::util::atomic::remove_stale_temporaries(out).map_err(io_err(out))?;
    if stale > 0 {
        planned.notes.push(format!("removed {stale} temporary file(s) left by an interrupted bake"));
    }
    let store = StateStore::create(out, resume::fingerprint(&scene, (first, end)), opts.keep_states)?;
    let rebake =
        resume::RebakeHeader { particles: loaded.cloud.len() as u64, dx: loaded.dx, fps: scene.simulation.fps };
    let resumed_from = match opts.from_frame {
        Some(frame) => Some(store.restore_frame(frame, first, &rebake, backend.as_mut())?),
        None if opts.resume => store.resume(backend.as_mut())?,
        None => {
            store.forget_frames()?;
            None
        }
    };
    if opts.keep_states {
        store.write_header(&rebake)?;
    }
    if opts.resume && resumed_from.is_none() {
        planned.notes.push("--resume: no checkpoint found, baking from the start".into());
    }

    let writer =
        FrameWriter { out, rest: &loaded.cloud, outputs: &planned.outputs, first, normal_warning: Cell::new(None) };
    if resumed_from.is_none() {
        let s0 = resume::rest_state(&loaded.cloud, &loaded.velocities, &loaded.plastic);
        let t = Instant::now();
        store.write_state(0, &s0)?;
        timed(&mut wall, "checkpoints", t);
        writer.write(0, &s0, &mut wall)?;
        store.write_frame_checkpoint(0, backend.as_ref())?;
    }
    if let Some(frame) = opts.from_frame {
        // Frame N's own files, from its stored state, with the (possibly edited) outputs.
        let state = store.read_state(frame, loaded.cloud.len())?;
        writer.write(frame, &state, &mut wall)?;
        planned.notes.push(format!("rebaked from frame {frame}'s checkpoint (--from-frame)"));
    }
    let interrupted_at =
        simulate_stage(backend.as_mut(), &store, &writer, end - 1, price.substeps_per_frame, opts, &mut wall)?;
    let whole = whole::WholeBake {
        out,
        scene: &scene,
        rest: &loaded.cloud,
        objects: &loaded.objects,
        first,
        dx: loaded.dx,
        masses: &loaded.masses,
        config: &loaded.config,
    };
    let history = whole.write(&store, backend.frame(), planned.usd, opts, interrupted_at, &mut wall)?;
    let diagnostics = history.diagnostics;
    planned.notes.extend(writer.normal_warning.take());
    planned.notes.extend(history.escaped.map(|e| e.note()));

    let t = Instant::now();
    price.measured_simulate_s = wall.get("simulate").copied();
    price.measured_substeps = Some(diagnostics.iter().map(|d| d.substeps as u64).sum());
    let mut files = writer.files(end);
    files.extend(whole.files(planned.usd));
    let mut report = Report {
        splatbake: env!("CARGO_PKG_VERSION").into(),
        scene: scene_path.display().to_string(),
        backend: backend.name(),
        particles: loaded.cloud.len(),
        objects: loaded.objects.clone(),
        dx: loaded.dx,
        fps: scene.simulation.fps,
        frames_written: (first, end),
        resumed_from_frame: resumed_from,
        plan: report_plan(&planned.plan),
        stage_wall_s: wall,
        total_substeps: diagnostics.iter().map(|d| d.substeps as u64).sum(),
        stability: Stability::of(&diagnostics),
        diagnostics,
        fragments: history.fragments,
        fragment_mass_fractions: history.fragment_mass_fractions,
        fragments_by_object: history.fragments_by_object,
        damage: history.damage,
        penetration_dx: history.penetration_dx,
        shape: history.shape,
        caches: cache_files(out, &files)?,
        notes: planned.notes,
        estimate: Some(price),
        memory: Some(memory::MemoryEstimate { measured_peak_rss_bytes: memory::peak_rss(), ..loaded.memory.clone() }),
    };
    let total_s = started.elapsed().as_secs_f64() + t.elapsed().as_secs_f64();
    timed(&mut report.stage_wall_s, "checksums", t);
    crate::report::run::write_report(out, &report, total_s)?;
    store.finish()?;
    Ok(report)
}

/// `start..end` of the frames to write (frame 0 is the rest state).
fn frame_range(scene: &Scene, frames: Option<(u32, u32)>) -> Result<(u32, u32), BakeError> {
    let total = scene.simulation.frames;
    let (first, end) = frames.unwrap_or((0, total + 1));
    if first >= end || end > total + 1 {
        return Err(BakeError::Frames {
            start: first,
            end,
            message: format!("must be a non-empty range within 0..{} (frame 0 is the rest state)", total + 1),
        });
    }
    Ok((first, end))
}

/// The plan with what this machine can do folded in, and the per-frame outputs it asks for.
struct Planned {
    plan: Plan,
    notes: Vec<String>,
    usd: bool,
    outputs: FrameOutputs,
}

/// Plans the stages and checks camera, lighting and USD before anything is simulated.
fn plan_stage(scene: &Scene, opts: &BakeOptions) -> Result<Planned, BakeError> {
    let mut plan = Plan::for_scene(scene);
    let mut notes = Vec::new();
    let wants = |f: OutputFormat| scene.output.formats.contains(&f);
    let mut usd = wants(OutputFormat::Usd);
    if usd {
        let python = cache::usd::python_interpreter(opts.python.as_deref());
        if let Err(e) = cache::usd::check_python(&python) {
            match opts.usd_policy {
                UsdPolicy::Require => return Err(e.into()),
                UsdPolicy::SkipIfMissing => {
                    usd = false;
                    let reason = format!("left out: {e}");
                    notes.push(reason.clone());
                    set_stage(&mut plan, "cache.usd", StageDecision::LeftOut, reason);
                }
            }
        }
    }
    let images = plan.runs("render_images");
    let camera = match (&scene.camera, plan.runs("relight") || images) {
        (Some(cam), true) => Some(Camera::from_scene(cam)?),
        _ => None,
    };
    let outputs = FrameOutputs {
        ply: wants(OutputFormat::Ply),
        formats: scene.output.formats.clone(),
        vdb: wants(OutputFormat::Vdb),
        png: images && wants(OutputFormat::Png),
        exr: images && wants(OutputFormat::Exr),
        camera,
        scene_camera: scene.camera.clone(),
        fps: scene.simulation.fps,
        lighting: if plan.runs("relight") { Lighting::from_scene(scene) } else { None },
        display: crate::render::display::DisplayLimits::from_settings(&scene.render),
        deform: scene.render.deform,
        images: None,
        voxel: 0.0,
    };
    Ok(Planned { plan, notes, usd, outputs })
}

/// The rest cloud and what the bake keeps of the particle setup the solver took.
struct Loaded {
    cloud: Cloud,
    source_shininess: Vec<Option<f32>>,
    objects: Vec<ObjectSpan>,
    dx: f32,
    velocities: Vec<[f32; 3]>,
    /// The plastic state at rest (α0 for NACC), frame 0's `alpha`.
    plastic: Vec<f32>,
    /// Mass per particle (kg): rest volume × the material's density.
    masses: Vec<f32>,
    times: crate::prepare::objects::PrepTimes,
    /// Notes on colliders the grid widened (thinner than it resolves) and on objects that
    /// cannot hold themselves up.
    widened: Vec<String>,
    /// The bake's memory estimate (the measured peak is added at the end).
    memory: memory::MemoryEstimate,
    /// The solver's configuration (the report's penetration and shape figures read it).
    config: crate::sim::SimConfig,
}

/// Loads the scene's particles (dx is fixed from here on), prices the run — substeps per frame,
/// what sets them, and the time `frames` frames take at the throughput a short calibration run
/// measures here — refusing it past the limits unless `force`, and builds the solver.
fn load_stage(
    scene: &mut Scene,
    scene_path: &Path,
    frames: u32,
    force: bool,
) -> Result<(Loaded, Box<dyn Backend>, crate::report::run::CostEstimate), BakeError> {
    // Shapes are priced from their lattice before a byte of them is allocated; everything once
    // seeded, with its grid, before the solver is built.
    let shapes = crate::prepare::objects::shape_particle_estimate(scene);
    memory::price_before_seeding(scene, shapes, force)?;
    let SceneParticles { cloud, setup, objects, dx, source_shininess, times, pins, warnings } =
        scene_particles(scene, scene_path)?;
    scene.simulation.dx = Some(dx);
    let memory = memory::price_loaded(scene, &cloud, dx, force)?;
    log::info!("memory: about {} at the peak", memory.summary());
    let config = crate::scene::solver::sim_config(scene, scene_path, &setup)?;
    let mut widened = crate::scene::solver::widened_colliders(scene, &config);
    widened.iter().for_each(|w| log::warn!("{w}"));
    let slumps: Vec<String> =
        crate::sim::slump::slumping(&config, &setup, &objects).iter().map(|s| format!("warning: {s}")).collect();
    slumps.iter().for_each(|s| log::warn!("{s}"));
    widened.extend(slumps);
    let price = price_run(scene, &config, &setup, frames, force)?;
    let velocities = setup.velocities.clone();
    let plastic = config.initial_plastic_of(&setup);
    let rho = |m: u32| config.materials.get(m as usize).map_or(0.0, |mat| mat.rho);
    let masses = setup.volumes.iter().zip(&setup.material_ids).map(|(&v, &m)| v * rho(m)).collect();
    let mut backend = new_backend(scene.simulation.backend.into(), config.clone(), setup)?;
    backend.set_pins(pins)?;
    widened.extend(warnings.into_iter().map(|w| format!("warning: {w}")));
    Ok((
        Loaded { cloud, source_shininess, objects, dx, velocities, plastic, masses, times, widened, memory, config },
        backend,
        price,
    ))
}

/// The run's price ([`estimate`]), printed, and refused past the limits unless `force`.
pub fn price_run(
    scene: &Scene,
    config: &crate::sim::SimConfig,
    setup: &crate::sim::frames::ParticleSetup,
    frames: u32,
    force: bool,
) -> Result<crate::report::run::CostEstimate, BakeError> {
    let mut used = vec![false; config.materials.len()];
    setup.material_ids.iter().for_each(|&m| used[m as usize] = true);
    let speed = setup.velocities.iter().map(|v| v.iter().map(|c| (*c as f64).powi(2)).sum::<f64>().sqrt());
    let cost = config.substep_cost(&used, speed.fold(0.0, f64::max));
    let t = Instant::now();
    let calibration = estimate::calibrate(scene.simulation.backend.into(), config, setup, &cost);
    let mut price = estimate::estimate(
        &cost,
        cost.describe(config.dx),
        setup.len(),
        frames,
        calibration.map_err(|e| e.to_string()),
    );
    price.pricing_s = t.elapsed().as_secs_f64();
    log::info!("{}", price.summary());
    estimate::check(&price, &estimate::fix_for(&cost), force)?;
    Ok(price)
}

/// Advances to frame `last`, writing each frame's state, files and the checkpoint; returns the
/// frame after which a SIGINT stopped it.
fn simulate_stage(
    backend: &mut dyn Backend,
    store: &StateStore,
    writer: &FrameWriter,
    last: u32,
    per_frame: f64,
    opts: &BakeOptions,
    wall: &mut StageTimes,
) -> Result<Option<u32>, BakeError> {
    let progress = Arc::new(
        Progress::with_unit(opts.progress, "simulate", "frame", last as u64).resumed_at(backend.frame() as u64),
    );
    progress.set(backend.frame() as u64, "");
    backend.observe_substeps(Some(substep_progress(progress.clone(), backend.frame(), per_frame)));
    backend.cancel_on(Some(opts.interrupt.clone()));
    let mut interrupted_at = None;
    while backend.frame() < last {
        if opts.interrupt.load(Ordering::SeqCst) {
            interrupted_at = Some(backend.frame());
            break;
        }
        let t = Instant::now();
        let state = match backend.advance_frame() {
            Ok(state) => state,
            // The frame in flight is dropped; the files and checkpoint of the one before stand.
            Err(SimError::Cancelled { frames }) => {
                interrupted_at = Some(frames);
                break;
            }
            Err(e) => return Err(e.into()),
        };
        timed(wall, "simulate", t);
        let f = backend.frame();
        let t = Instant::now();
        store.write_state(f, &state)?;
        timed(wall, "checkpoints", t);
        writer.write(f, &state, wall)?;
        let t = Instant::now();
        store.write_checkpoint(backend)?;
        store.write_frame_checkpoint(f, backend)?;
        timed(wall, "checkpoints", t);
        progress.set(f as u64, &format!("{} substeps", state.diagnostics.substeps));
    }
    backend.observe_substeps(None);
    backend.cancel_on(None);
    progress.finish(if interrupted_at.is_some() { "cancelled" } else { "done" });
    Ok(interrupted_at)
}

/// Progress within a frame: at a frame's first substep, then at most four times a second; the
/// frame is counted from the substeps the observer sees (they restart at 1 each frame).
fn substep_progress(progress: Arc<Progress>, first_frame: u32, per_frame: f64) -> crate::sim::SubstepObserver {
    let state = std::sync::Mutex::new((first_frame as u64, 0u32, Instant::now()));
    Arc::new(move |substep: u32, fraction: f64| {
        let Ok(mut s) = state.lock() else { return };
        if substep <= s.1 {
            s.0 += 1;
        }
        s.1 = substep;
        if substep == 1 || s.2.elapsed().as_secs_f64() >= 0.25 {
            s.2 = Instant::now();
            let message = format!("frame {}: substep {substep} of ~{per_frame:.0}", s.0 + 1);
            progress.set_within(s.0, fraction, substep, &message);
        }
    })
}

fn report_plan(plan: &Plan) -> Vec<ReportStage> {
    plan.stages
        .iter()
        .map(|s| ReportStage {
            name: s.name.to_string(),
            decision: match s.decision {
                StageDecision::Runs => "ran".into(),
                StageDecision::LeftOut => "left out".into(),
            },
            reason: s.reason.clone(),
        })
        .collect()
}

/// Size and SHA-256 of every file, with paths relative to `out`.
fn cache_files(out: &Path, files: &[PathBuf]) -> Result<Vec<CacheFile>, BakeError> {
    files
        .iter()
        .map(|path| {
            let bytes = std::fs::metadata(path).map_err(io_err(path))?.len();
            let rel = path.strip_prefix(out).unwrap_or(path).display().to_string();
            Ok(CacheFile { path: rel, bytes, sha256: sha256_file(path)? })
        })
        .collect()
}

fn sha256_file(path: &Path) -> Result<String, BakeError> {
    let mut f = std::fs::File::open(path).map_err(io_err(path))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(io_err(path))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

fn set_stage(plan: &mut Plan, name: &str, decision: StageDecision, reason: String) {
    if let Some(s) = plan.stages.iter_mut().find(|s| s.name == name) {
        *s = Stage { name: s.name, decision, reason };
    }
}

/// Writes `bytes` to `path` atomically, naming the file in the error.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), BakeError> {
    write_bytes_atomically(path, bytes).map_err(io_err(path))
}
