use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};

use splatbake::bake::{bake, BakeOptions, Report, UsdPolicy};
use splatbake::report::progress::ProgressMode;
use splatbake::scene::{load_scene, BackendKind};

/// Bake a scene's dynamics into per-frame splat caches (PLY sequence, MCAP, OpenVDB, USD) and a run report.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  splatbake bake fixtures/jelly.toml -o out/jelly\n  \
                  splatbake bake fixtures/sand_castle.toml --frames 0..6\n  \
                  splatbake bake fixtures/jelly.toml -o out/jelly --resume\n  \
                  splatbake bake fixtures/jelly.toml -o out/jelly --keep-states\n  \
                  splatbake bake fixtures/jelly.toml -o out/jelly --from-frame 12\n\n\
                  Progress: `--progress auto` draws bars on a terminal and prints `progress: frame N/M P% eta …`\n\
                  lines on stderr otherwise; `--progress json` prints JSON lines on stdout.\n\
                  SIGINT/SIGTERM stop at the next substep: finished frames stay, exit code 130.")]
pub struct Args {
    /// The scene file (TOML; schema in docs/scene.md).
    pub scene: PathBuf,
    /// Output folder (default: `bake_<scene name>` in the current folder).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Solver backend; overrides the scene's `simulation.backend`.
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Frames to write, `A..B` (B exclusive; frame 0 is the rest state).
    #[arg(long, value_parser = parse_range)]
    pub frames: Option<(u32, u32)>,
    /// Continue an interrupted or cancelled bake in the same output folder from its last complete frame.
    #[arg(long, conflicts_with = "from_frame")]
    pub resume: bool,
    /// Keep every frame's full solver checkpoint in OUT/.splatbake/ after the bake, so
    /// `--from-frame` can rebake from any frame (about 120 B per particle and frame, zstd).
    #[arg(long)]
    pub keep_states: bool,
    /// Re-simulate from frame N's kept checkpoint (a bake made with --keep-states), overwriting
    /// frames ≥ N; the scene may change only in ways that keep its particle set (docs/scene.md).
    #[arg(long, value_name = "N")]
    pub from_frame: Option<u32>,
    /// Python with usd-core for USD output (default: $SPLATBAKE_PYTHON, else python3).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Bake even when a frame needs more than 1e6 substeps, the simulation is estimated at
    /// more than a day, or the bake needs more memory than this machine has free (refused
    /// otherwise, with the cause).
    #[arg(long)]
    pub force: bool,
    /// Grid spacing in metres; overrides `simulation.dx` (e.g. the paper's Δx of Table A1).
    #[arg(long, conflicts_with = "particles")]
    pub dx: Option<f32>,
    /// About this many particles: sets dx from the count the scene's own dx seeds (count ∝ dx⁻³
    /// for built-in shapes and filled interiors), e.g. the paper's N of Table A1.
    #[arg(long, value_parser = parse_count)]
    pub particles: Option<u64>,
    /// Print a table of where the time went (load, fill, simulate, normals, relight, render,
    /// each cache writer) at the end.
    #[arg(long)]
    pub profile: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Backend {
    Cpu,
    Gpu,
}

impl From<Backend> for BackendKind {
    fn from(b: Backend) -> Self {
        match b {
            Backend::Cpu => BackendKind::Cpu,
            Backend::Gpu => BackendKind::Gpu,
        }
    }
}

/// A count as an integer or in scientific notation (`2e9`).
fn parse_count(s: &str) -> Result<u64, String> {
    if let Ok(n) = s.trim().parse::<u64>() {
        return Ok(n);
    }
    let x: f64 = s.trim().parse().map_err(|_| format!("`{s}`: expected a count, e.g. 60000000 or 6e7"))?;
    if !(x.is_finite() && x >= 0.0 && x.fract() == 0.0 && x < u64::MAX as f64) {
        return Err(format!("`{s}`: expected a whole, non-negative count"));
    }
    Ok(x as u64)
}

fn parse_range(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s.split_once("..").ok_or_else(|| format!("`{s}`: expected A..B, e.g. 0..12"))?;
    let a = a.trim().parse::<u32>().map_err(|e| format!("`{a}`: {e}"))?;
    let b = b.trim().parse::<u32>().map_err(|e| format!("`{b}`: {e}"))?;
    Ok((a, b))
}

/// A SIGINT/SIGTERM flag: the bake stops at the next substep, keeps the finished frames and
/// finalises the MCAP. A handler that cannot be installed is an error: Ctrl-C would then kill the
/// bake mid-frame without the finalised MCAP its docs promise.
pub fn interrupt_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    ctrlc::set_handler(move || f.store(true, Ordering::SeqCst))
        .map_err(|e| anyhow::anyhow!("cannot install the Ctrl-C handler that stops a bake cleanly: {e}"))?;
    Ok(flag)
}

/// A bake stopped by SIGINT/SIGTERM: said on stdout as JSON too when progress is JSON (the
/// add-on offers Resume), and left for `cli::run` to exit with [`super::EXIT_CANCELLED`].
fn report_cancel(e: &splatbake::bake::BakeError, progress: ProgressMode) {
    if let (splatbake::bake::BakeError::Interrupted { frame }, ProgressMode::Json) = (e, progress) {
        println!("{}", serde_json::json!({ "stage": "cancelled", "frame": frame, "message": e.to_string() }));
    }
}

pub fn print_summary(report: &Report, out: &std::path::Path) {
    eprintln!(
        "baked {} particles, frames {}..{} on {} in {}",
        report.particles,
        report.frames_written.0,
        report.frames_written.1,
        report.backend,
        out.display()
    );
}

/// Applies `--dx` / `--particles` to the scene.
fn resolution(scene: &mut splatbake::scene::Scene, args: &Args) -> Result<()> {
    if let Some(dx) = args.dx {
        anyhow::ensure!(dx.is_finite() && dx > 0.0, "--dx {dx}: must be a positive length in metres");
        scene.simulation.dx = Some(dx);
    }
    if let Some(target) = args.particles {
        anyhow::ensure!(target > 0, "--particles 0: must be a positive count");
        let seeded = splatbake::prepare::objects::scene_particles(scene, &args.scene)?;
        let n = seeded.cloud.len().max(1) as f64;
        let dx = seeded.dx as f64 * (n / target as f64).cbrt();
        log::info!("--particles {target}: dx {dx:.3e} m (the scene's dx {:.3e} m seeds {n})", seeded.dx);
        scene.simulation.dx = Some(dx as f32);
        // Priced at the count asked for, sources included, before any of it is seeded.
        splatbake::bake::memory::price_before_seeding(scene, target, args.force)
            .with_context(|| format!("--particles {target}"))?;
    }
    Ok(())
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    use std::io::IsTerminal;
    // Headless bakes (Blender, scripts, farms) talk in plain lines where a bar cannot draw.
    let progress =
        if progress == ProgressMode::Auto && !std::io::stderr().is_terminal() { ProgressMode::Lines } else { progress };
    let mut scene = load_scene(&args.scene)?;
    resolution(&mut scene, &args)?;
    let out = args.output.clone().unwrap_or_else(|| {
        let stem = args.scene.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
        PathBuf::from(format!("bake_{stem}"))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create the output folder", out.display()))?;
    let opts = BakeOptions {
        out_dir: out.clone(),
        backend: args.backend.map(Into::into),
        frames: args.frames,
        resume: args.resume,
        progress,
        python: args.python,
        usd_policy: UsdPolicy::Require,
        interrupt: interrupt_flag()?,
        force: args.force,
        keep_states: args.keep_states,
        from_frame: args.from_frame,
    };
    let started = std::time::Instant::now();
    let report = bake(&scene, &args.scene, &opts).inspect_err(|e| report_cancel(e, progress))?;
    if args.profile {
        eprint!("{}", splatbake::bake::profile::table(&report.stage_wall_s, started.elapsed().as_secs_f64()));
    }
    print_summary(&report, &out);
    if progress != ProgressMode::Json {
        println!("{}", out.join("report.txt").display());
    }
    Ok(())
}
