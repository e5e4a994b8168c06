use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use splatbake::report::progress::ProgressMode;
use splatbake::report::{fracture_study, scene_study, study};
use splatbake::scene::{load_scene, BackendKind};

/// Error against run time over a ladder of resolutions: built-in problems with analytic answers,
/// or a user scene with its finest run (the scene's own dx) as the reference.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  splatbake study --list\n  splatbake study --builtin bar_frequency\n  \
                  splatbake study --builtin free_fall --json --plot free_fall.svg\n  \
                  splatbake study fixtures/jelly.toml --frames 5 --levels 4\n  \
                  splatbake study fixtures/jelly.toml --frames 3 --backend gpu\n  \
                  splatbake study fixtures/paper/fig5_watermelon_mixed.toml --fracture --dx 0.03,0.02,0.015")]
pub struct Args {
    /// A scene to study: runs it at coarser dx (factor √2 per level) up to its own dx, the reference.
    pub scene: Option<PathBuf>,
    /// Resolutions in the scene ladder (at least 3).
    #[arg(long, default_value_t = 4)]
    pub levels: usize,
    /// Frames per scene run (default: the scene's `simulation.frames`).
    #[arg(long)]
    pub frames: Option<u32>,
    /// Fracture study of the scene: fragments, largest-fragment share and dissipated energy at
    /// the last frame over the dx ladder, with Cauchy differences and the observed order.
    #[arg(long, requires = "scene")]
    pub fracture: bool,
    /// The dx ladder of a fracture study, coarsest first (default: `--levels` levels, factor √2
    /// apart, ending at the scene's dx).
    #[arg(long, value_delimiter = ',', requires = "fracture")]
    pub dx: Vec<f32>,
    /// List the built-in problems.
    #[arg(long)]
    pub list: bool,
    /// Run one built-in problem.
    #[arg(long)]
    pub builtin: Option<String>,
    /// Print JSON (`rows` with dx, dt, wall_s, error; `observed_order`).
    #[arg(long)]
    pub json: bool,
    /// Backend for a scene study (default: the scene's `simulation.backend`); built-in problems
    /// always run on the CPU reference backend.
    #[arg(long, value_enum)]
    pub backend: Option<StudyBackend>,
    /// Where to write the error-vs-run-time plot (SVG); default `study_<name>.svg`
    /// (`study_<scene stem>.svg` for a scene).
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum StudyBackend {
    Cpu,
    Gpu,
}

pub fn run(args: Args, _progress: ProgressMode) -> Result<()> {
    if args.list {
        for b in study::builtins() {
            println!("{:<18} {}", b.name, b.description);
        }
        return Ok(());
    }
    if args.fracture {
        return run_fracture(&args);
    }
    let (s, name) = match (&args.scene, &args.builtin) {
        (Some(_), Some(_)) => bail!("give either a scene or --builtin NAME, not both"),
        (Some(path), None) => {
            let mut scene = load_scene(path)?;
            match args.backend {
                Some(StudyBackend::Cpu) => scene.simulation.backend = BackendKind::Cpu,
                Some(StudyBackend::Gpu) => scene.simulation.backend = BackendKind::Gpu,
                None => {}
            }
            let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
            (scene_study::run_scene(&scene, path, args.levels, args.frames)?, stem)
        }
        (None, Some(name)) => {
            if let Some(StudyBackend::Gpu) = args.backend {
                bail!("built-in problems run on the CPU reference backend; study a scene file with --backend gpu");
            }
            (study::run_builtin(name)?, name.clone())
        }
        (None, None) => bail!("give --list, --builtin NAME or a SCENE.toml"),
    };
    let plot = args.plot.unwrap_or_else(|| PathBuf::from(format!("study_{name}.svg")));
    s.write_plot(&plot)?;
    print_study(&s, &s.to_text(), &plot, args.json)
}

/// Prints a study as JSON (with the plot's path) or as its text table.
fn print_study(study: &impl serde::Serialize, text: &str, plot: &Path, json: bool) -> Result<()> {
    if json {
        let mut v = serde_json::to_value(study)?;
        v["plot"] = serde_json::Value::String(plot.display().to_string());
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{text}");
        println!("plot: {}", plot.display());
    }
    Ok(())
}

fn run_fracture(args: &Args) -> Result<()> {
    let Some(path) = &args.scene else { bail!("--fracture studies a SCENE.toml") };
    let mut scene = load_scene(path)?;
    match args.backend {
        Some(StudyBackend::Cpu) => scene.simulation.backend = BackendKind::Cpu,
        Some(StudyBackend::Gpu) => scene.simulation.backend = BackendKind::Gpu,
        None => {}
    }
    let dxs = if args.dx.is_empty() {
        let finest = splatbake::prepare::objects::scene_dx(&scene);
        (0..args.levels).map(|l| finest * 2f32.powf((args.levels - 1 - l) as f32 / 2.0)).collect()
    } else {
        args.dx.clone()
    };
    if let Some(bad) = dxs.iter().find(|dx| !(**dx > 0.0) || !dx.is_finite()) {
        bail!("--dx: every grid spacing must be a positive number of metres, got {bad}");
    }
    let s = fracture_study::run_fracture(&scene, path, &dxs, args.frames)?;
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
    let plot = args.plot.clone().unwrap_or_else(|| PathBuf::from(format!("study_{stem}_fracture.svg")));
    s.error_study().write_plot(&plot)?;
    print_study(&s, &s.to_text(), &plot, args.json)
}
