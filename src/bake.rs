//! `splatbake bake`: plan → load → simulate → caches, with a run report, per-frame checkpoints
//! for `--resume`, and atomic files throughout.
//!
//! Output folder layout: `ply/frame_NNNN.ply`, `vdb/frame_NNNN.vdb`, `images/frame_NNNN.png|exr`
//! (relit renders from the scene camera), `relit/frame_NNNN.ply` (relit colours in SH DC, for
//! tools that cannot shade), `bake.mcap`, `bake.usdc`, `report.json`, `report.txt`, `energy.png`, `momentum.png`, and while a bake is unfinished
//! `.splatbake/` (the solver checkpoint after the last complete frame and every frame's state).
//!
//! Resume and integrity: after frame k the bake writes frame k's state, then its PLY/VDB files,
//! (and its normals → relight → images) then the solver checkpoint — each atomically. A bake killed at any moment resumes from the
//! last checkpoint and recomputes at most one frame, whose files come out bit-identical (the
//! solver restores bit-identically). MCAP and USD are single files for the whole bake: they are
//! written at the end from the stored per-frame states, so a resumed bake rewrites them whole.
//! On SIGINT the bake stops after the current frame and finalises an MCAP of the frames so far.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

use crate::cache::{self, deform::deform_cloud, ObjectSpan};
use crate::gaussians::Cloud;
use crate::prepare::objects::{scene_particles, PrepareError};
use crate::render::{images, rasterize, Camera, Lighting, RenderError, RenderOptions};
use crate::report::progress::{Progress, ProgressMode};
use crate::scene::{BackendKind, OutputFormat, Plan, Scene, Stage, StageDecision};
use crate::sim::frames::{FrameDiagnostics, FrameState};
use crate::sim::{new_backend, SimConfig, SimError};
use crate::util::atomic::write_bytes_atomically;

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
    #[error(
        "interrupted after frame {frame}; the caches so far are complete (MCAP finalised); continue with --resume"
    )]
    Interrupted { frame: u32 },
}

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
    /// Set by a SIGINT handler: stop after the current frame and finalise.
    pub interrupt: Arc<AtomicBool>,
}

/// One cache file in the report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CacheFile {
    pub path: String,
    pub bytes: u64,
    pub sha256: String,
}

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
    pub caches: Vec<CacheFile>,
    pub notes: Vec<String>,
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

const STATE_DIR: &str = ".splatbake";
const STATE_MAGIC: &[u8; 8] = b"SBFRAME1";
const CHECKPOINT_MAGIC: &[u8; 8] = b"SBCHKPT1";

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> BakeError + '_ {
    move |source| BakeError::Io { path: path.to_path_buf(), source }
}

/// FrameState as bytes: magic, count, positions, velocities, F, rotation, diagnostics JSON.
fn encode_state(s: &FrameState) -> Vec<u8> {
    let mut out = Vec::with_capacity(16 + s.positions.len() * 76);
    out.extend_from_slice(STATE_MAGIC);
    out.extend_from_slice(&(s.positions.len() as u64).to_le_bytes());
    out.extend_from_slice(bytemuck::cast_slice(&s.positions));
    out.extend_from_slice(bytemuck::cast_slice(&s.velocities));
    out.extend_from_slice(bytemuck::cast_slice(&s.deformation));
    out.extend_from_slice(bytemuck::cast_slice(&s.rotation));
    out.extend_from_slice(&serde_json::to_vec(&s.diagnostics).unwrap_or_default());
    out
}

fn decode_state(bytes: &[u8], expected: usize, path: &Path) -> Result<FrameState, BakeError> {
    let bad = |m: &str| BakeError::Resume { path: path.to_path_buf(), message: m.to_string() };
    if bytes.len() < 16 || &bytes[..8] != STATE_MAGIC {
        return Err(bad("not a splatbake frame state"));
    }
    let n = u64::from_le_bytes(bytes[8..16].try_into().map_err(|_| bad("short header"))?) as usize;
    if n != expected || bytes.len() < 16 + n * 76 {
        return Err(bad(&format!("frame state has {n} particles, the scene has {expected}")));
    }
    let mut at = 16;
    let mut take = |len: usize| {
        let s = &bytes[at..at + len];
        at += len;
        s
    };
    let positions: Vec<[f32; 3]> = bytemuck::pod_collect_to_vec(take(n * 12));
    let velocities: Vec<[f32; 3]> = bytemuck::pod_collect_to_vec(take(n * 12));
    let deformation: Vec<[f32; 9]> = bytemuck::pod_collect_to_vec(take(n * 36));
    let rotation: Vec<[f32; 4]> = bytemuck::pod_collect_to_vec(take(n * 16));
    let diagnostics = serde_json::from_slice(&bytes[16 + n * 76..]).map_err(|e| bad(&e.to_string()))?;
    Ok(FrameState { positions, velocities, deformation, rotation, diagnostics })
}

/// The rest state as frame 0 (F = I).
fn rest_state(cloud: &Cloud, velocities: &[[f32; 3]]) -> FrameState {
    let n = cloud.len();
    FrameState {
        positions: cloud.positions.clone(),
        velocities: velocities.to_vec(),
        deformation: vec![[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]; n],
        rotation: vec![[1.0, 0.0, 0.0, 0.0]; n],
        diagnostics: FrameDiagnostics { min_j: 1.0, max_j: 1.0, ..Default::default() },
    }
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

/// A fingerprint of what determines the bake, so `--resume` refuses a changed scene.
fn fingerprint(scene: &Scene, frames: (u32, u32)) -> String {
    let text = format!("{:?}{:?}{}", scene, frames, env!("CARGO_PKG_VERSION"));
    Sha256::digest(text.as_bytes()).iter().take(12).map(|b| format!("{b:02x}")).collect()
}

/// Runs the whole bake; returns the report (also written to `report.json` / `report.txt`).
pub fn bake(scene: &Scene, scene_path: &Path, opts: &BakeOptions) -> Result<Report, BakeError> {
    let started = Instant::now();
    let mut scene = scene.clone();
    if let Some(kind) = opts.backend {
        scene.simulation.backend = kind;
    }
    let total_frames = scene.simulation.frames;
    let (first, end) = opts.frames.unwrap_or((0, total_frames + 1));
    if first >= end || end > total_frames + 1 {
        return Err(BakeError::Frames {
            start: first,
            end,
            message: format!("must be a non-empty range within 0..{} (frame 0 is the rest state)", total_frames + 1),
        });
    }
    let mut plan = Plan::for_scene(&scene);
    let mut notes = Vec::new();
    let wants = |f: OutputFormat| scene.output.formats.contains(&f);
    let python = cache::usd::python_interpreter(opts.python.as_deref());
    let mut usd = wants(OutputFormat::Usd);
    if usd {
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
    // Camera and lighting are checked before anything is simulated.
    let camera = match (&scene.camera, plan.runs("relight") || plan.runs("render_images")) {
        (Some(cam), true) => Some(Camera::from_scene(cam)?),
        _ => None,
    };
    let lighting = if plan.runs("relight") { Lighting::from_scene(&scene) } else { None };
    let png = plan.runs("render_images") && wants(OutputFormat::Png);
    let exr = plan.runs("render_images") && wants(OutputFormat::Exr);

    let out = &opts.out_dir;
    let state_dir = out.join(STATE_DIR);
    std::fs::create_dir_all(&state_dir).map_err(io_err(&state_dir))?;
    let mut stage_wall: BTreeMap<String, f64> = BTreeMap::new();

    // Load.
    let t = Instant::now();
    let particles = scene_particles(&scene, scene_path)?;
    scene.simulation.dx = Some(particles.dx);
    let rest = particles.cloud;
    let objects = particles.objects;
    let n = rest.len();
    let config = SimConfig::from_scene(&scene, &particles.setup)?;
    let initial_velocities = particles.setup.velocities.clone();
    let mut backend = new_backend(scene.simulation.backend, config, particles.setup)?;
    *stage_wall.entry("load".into()).or_default() += t.elapsed().as_secs_f64();

    // A run killed mid-write (SIGKILL) leaves its temporaries; no cache file is ever half-written
    // under its real name, but the litter goes before this run writes anything.
    let stale = crate::util::atomic::remove_stale_temporaries(out).map_err(io_err(out))?;
    if stale > 0 {
        notes.push(format!("removed {stale} temporary file(s) left by an interrupted bake"));
    }

    // Resume.
    let fp = fingerprint(&scene, (first, end));
    let checkpoint_path = state_dir.join("checkpoint.bin");
    let mut resumed_from = None;
    if opts.resume && checkpoint_path.is_file() {
        let bytes = std::fs::read(&checkpoint_path).map_err(io_err(&checkpoint_path))?;
        let bad = |m: String| BakeError::Resume { path: checkpoint_path.clone(), message: m };
        if bytes.len() < 8 + 4 + 24 || &bytes[..8] != CHECKPOINT_MAGIC {
            return Err(bad("not a splatbake checkpoint".into()));
        }
        let stored_fp = String::from_utf8_lossy(&bytes[12..36]).into_owned();
        if stored_fp != fp {
            return Err(bad(
                "the scene, the frame range or splatbake changed since this bake started; bake again without --resume"
                    .into(),
            ));
        }
        backend.restore(&bytes[36..])?;
        resumed_from = Some(backend.frame());
        let frame = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if frame != backend.frame() {
            return Err(bad(format!("checkpoint says frame {frame}, solver restored frame {}", backend.frame())));
        }
    } else if opts.resume {
        notes.push("--resume: no checkpoint found, baking from the start".into());
    }

    let state_path = |f: u32| state_dir.join(format!("frame_{f:04}.state"));
    let ply_dir = out.join("ply");
    let vdb_dir = out.join("vdb");
    let voxel = scene.output.vdb_voxel.unwrap_or(particles.dx);
    let images_dir = out.join("images");
    let relit_dir = out.join("relit");
    let normal_warning = std::cell::Cell::new(None);
    let write_frame_files = |f: u32, state: &FrameState, wall: &mut BTreeMap<String, f64>| -> Result<(), BakeError> {
        if f < first {
            return Ok(());
        }
        let deformed = deform_cloud(&rest, state);
        if wants(OutputFormat::Ply) {
            let t = Instant::now();
            cache::ply_seq::write_frame(&ply_dir, f, &deformed)?;
            *wall.entry("cache.ply".into()).or_default() += t.elapsed().as_secs_f64();
        }
        for (stage, s) in cache::splat_seq::write_frame(out, &scene.output.formats, f, &deformed)? {
            *wall.entry(stage).or_default() += s;
        }
        if wants(OutputFormat::Vdb) {
            let t = Instant::now();
            cache::vdb::write_frame(&vdb_dir, f, &deformed, &state.velocities, voxel)?;
            #[cfg(feature = "openvdb")]
            cache::vdb::points::write_frame(&out.join("vdb_points"), f, &deformed, &state.velocities, voxel)?;
            *wall.entry("cache.vdb".into()).or_default() += t.elapsed().as_secs_f64();
        }
        // Normals are recomputed from this frame's centres: fracture exposes new surfaces.
        let colors = match (&lighting, &camera) {
            (Some(lighting), Some(camera)) => {
                let relit = lighting.relight(&deformed, camera.position)?;
                *wall.entry("normals".into()).or_default() += relit.normals_s;
                *wall.entry("relight".into()).or_default() += relit.relight_s;
                if let (Some(w), None) = (relit.warning, normal_warning.take()) {
                    normal_warning.set(Some(format!("normals (frame {f}): {w}")));
                }
                let colors = relit.colors;
                let t = Instant::now();
                cache::ply_seq::write_frame(&relit_dir, f, &images::relit_cloud(&deformed, &colors)?)?;
                *wall.entry("cache.relit_ply".into()).or_default() += t.elapsed().as_secs_f64();
                Some(colors)
            }
            _ => None,
        };
        if let (true, Some(camera)) = (png || exr, &camera) {
            let t = Instant::now();
            let opts = RenderOptions { colors: colors.as_deref(), ..Default::default() };
            let image = rasterize(&deformed, camera, &opts);
            std::fs::create_dir_all(&images_dir).map_err(io_err(&images_dir))?;
            if png {
                images::write_png(&images::frame_path(&images_dir, f, "png"), &image)?;
            }
            if exr {
                images::write_exr(&images::frame_path(&images_dir, f, "exr"), &image)?;
            }
            *wall.entry("render".into()).or_default() += t.elapsed().as_secs_f64();
        }
        Ok(())
    };

    if resumed_from.is_none() {
        let s0 = rest_state(&rest, &initial_velocities);
        write_bytes_atomically(state_path(0), &encode_state(&s0)).map_err(io_err(&state_path(0)))?;
        write_frame_files(0, &s0, &mut stage_wall)?;
    }

    // Simulate.
    let last = end - 1;
    let progress = Progress::new(opts.progress, "simulate", last as u64);
    progress.set(backend.frame() as u64, "");
    let mut interrupted_at = None;
    while backend.frame() < last {
        let t = Instant::now();
        let state = backend.advance_frame()?;
        *stage_wall.entry("simulate".into()).or_default() += t.elapsed().as_secs_f64();
        let f = backend.frame();
        let sp = state_path(f);
        write_bytes_atomically(&sp, &encode_state(&state)).map_err(io_err(&sp))?;
        write_frame_files(f, &state, &mut stage_wall)?;
        let mut ck = Vec::new();
        ck.extend_from_slice(CHECKPOINT_MAGIC);
        ck.extend_from_slice(&f.to_le_bytes());
        ck.extend_from_slice(fp.as_bytes());
        ck.extend_from_slice(&backend.checkpoint());
        write_bytes_atomically(&checkpoint_path, &ck).map_err(io_err(&checkpoint_path))?;
        progress.set(f as u64, &format!("{} substeps", state.diagnostics.substeps));
        if opts.interrupt.load(Ordering::SeqCst) {
            interrupted_at = Some(f);
            break;
        }
    }
    progress.finish("done");
    let done = backend.frame();

    // Whole-bake caches from the stored states.
    let mut diagnostics = Vec::new();
    let mut mcap = if wants(OutputFormat::Mcap) {
        Some(cache::mcap::McapCache::create(&out.join("bake.mcap"), &objects)?)
    } else {
        None
    };
    let mut staging = if usd { Some(cache::usd::UsdStaging::new(out)?) } else { None };
    for f in 0..=done {
        let sp = state_path(f);
        let bytes = std::fs::read(&sp).map_err(io_err(&sp))?;
        let state = decode_state(&bytes, n, &sp)?;
        diagnostics.push(state.diagnostics.clone());
        if f < first {
            continue;
        }
        let deformed = deform_cloud(&rest, &state);
        let time = f as f64 / scene.simulation.fps as f64;
        if let Some(m) = mcap.as_mut() {
            let t = Instant::now();
            m.write_frame(f, time, &deformed, &state)?;
            *stage_wall.entry("cache.mcap".into()).or_default() += t.elapsed().as_secs_f64();
        }
        if let Some(s) = staging.as_mut() {
            let t = Instant::now();
            s.add_frame(f, &deformed, &state.velocities)?;
            *stage_wall.entry("cache.usd".into()).or_default() += t.elapsed().as_secs_f64();
        }
    }
    if let Some(m) = mcap {
        let t = Instant::now();
        m.finish()?;
        *stage_wall.entry("cache.mcap".into()).or_default() += t.elapsed().as_secs_f64();
    }
    if let Some(frame) = interrupted_at {
        return Err(BakeError::Interrupted { frame });
    }
    if let Some(s) = staging {
        let t = Instant::now();
        s.finish(&python, &out.join("bake.usdc"), scene.simulation.fps, n, rest.sh_degree, &objects)?;
        *stage_wall.entry("cache.usd".into()).or_default() += t.elapsed().as_secs_f64();
    }

    // Report.
    let t = Instant::now();
    notes.extend(normal_warning.take());
    let mut caches = Vec::new();
    let mut files = Vec::new();
    for f in first..end {
        if wants(OutputFormat::Ply) {
            files.push(cache::ply_seq::frame_path(&ply_dir, f));
        }
        files.extend(cache::splat_seq::frame_paths(out, &scene.output.formats, f));
        if wants(OutputFormat::Vdb) {
            files.push(cache::vdb::frame_path(&vdb_dir, f));
            #[cfg(feature = "openvdb")]
            files.push(cache::vdb::points::frame_path(&out.join("vdb_points"), f));
        }
        if lighting.is_some() {
            files.push(cache::ply_seq::frame_path(&relit_dir, f));
        }
        if png {
            files.push(images::frame_path(&images_dir, f, "png"));
        }
        if exr {
            files.push(images::frame_path(&images_dir, f, "exr"));
        }
    }
    if wants(OutputFormat::Mcap) {
        files.push(out.join("bake.mcap"));
    }
    if usd {
        files.push(out.join("bake.usdc"));
    }
    for path in files {
        let bytes = std::fs::metadata(&path).map_err(io_err(&path))?.len();
        let rel = path.strip_prefix(out).unwrap_or(&path).display().to_string();
        caches.push(CacheFile { path: rel, bytes, sha256: sha256_file(&path)? });
    }
    let energy = |d: &FrameDiagnostics| d.kinetic_energy + d.potential_energy + d.elastic_energy;
    let (e0, e1) = (diagnostics.get(1).map(energy).unwrap_or(0.0), diagnostics.last().map(energy).unwrap_or(0.0));
    let simulated = &diagnostics[1.min(diagnostics.len())..];
    let stability = Stability {
        min_j: simulated.iter().map(|d| d.min_j).fold(f32::INFINITY, f32::min),
        max_j: simulated.iter().map(|d| d.max_j).fold(f32::NEG_INFINITY, f32::max),
        max_speed: simulated.iter().map(|d| d.max_speed).fold(0.0, f32::max),
        energy_drift: if e0.abs() > 0.0 { (e1 - e0) / e0.abs() } else { 0.0 },
    };
    let report = Report {
        splatbake: env!("CARGO_PKG_VERSION").into(),
        scene: scene_path.display().to_string(),
        backend: backend.name(),
        particles: n,
        objects: objects.clone(),
        dx: particles.dx,
        fps: scene.simulation.fps,
        frames_written: (first, end),
        resumed_from_frame: resumed_from,
        plan: plan
            .stages
            .iter()
            .map(|s| ReportStage {
                name: s.name.to_string(),
                decision: match s.decision {
                    StageDecision::Runs => "ran".into(),
                    StageDecision::LeftOut => "left out".into(),
                },
                reason: s.reason.clone(),
            })
            .collect(),
        stage_wall_s: stage_wall,
        total_substeps: diagnostics.iter().map(|d| d.substeps as u64).sum(),
        stability,
        diagnostics,
        caches,
        notes,
    };
    crate::report::run::write_report(out, &report, started.elapsed().as_secs_f64() + t.elapsed().as_secs_f64())?;
    std::fs::remove_dir_all(&state_dir).map_err(io_err(&state_dir))?;
    Ok(report)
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
