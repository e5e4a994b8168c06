use std::path::PathBuf;

use anyhow::{Context, Result};

use splatbake::report::progress::ProgressMode;
use splatbake::scene::{load_scene, Plan};

/// Print the stages a scene needs and the ones it leaves out, each with the reason.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  splatbake plan fixtures/jelly.toml\n  splatbake plan fixtures/watermelon.toml --json"
)]
pub struct Args {
    /// The scene file (TOML; schema in docs/scene.md).
    pub scene: PathBuf,
    /// Print the plan as JSON.
    #[arg(long)]
    pub json: bool,
    /// Accept a scene whose frames need more than 1e6 substeps, whose simulation is estimated
    /// at more than a day, or that needs more memory than this machine has free (refused
    /// otherwise, with the cause).
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args, _progress: ProgressMode) -> Result<()> {
    let scene = load_scene(&args.scene)?;
    let plan = Plan::for_scene(&scene);
    // Priced on the scene's own particles: their count, materials and speeds, and a short
    // calibration run of a block of them on this machine.
    let context = || format!("{}: simulation cost", args.scene.display());
    let mut seeded = scene.clone();
    let shapes = splatbake::prepare::objects::shape_particle_estimate(&scene);
    splatbake::bake::memory::price_before_seeding(&scene, shapes, args.force).with_context(context)?;
    let particles = splatbake::prepare::objects::scene_particles(&seeded, &args.scene).with_context(context)?;
    seeded.simulation.dx = Some(particles.dx);
    let memory = splatbake::bake::memory::price_loaded(&seeded, &particles.cloud, particles.dx, args.force)
        .with_context(context)?;
    let config = splatbake::scene::solver::sim_config(&seeded, &args.scene, &particles.setup).with_context(context)?;
    let price = splatbake::bake::price_run(&seeded, &config, &particles.setup, scene.simulation.frames, args.force)
        .with_context(context)?;
    let widened = splatbake::scene::solver::widened_colliders(&seeded, &config);
    let slumps = splatbake::sim::slump::slumping(&config, &particles.setup, &particles.objects);
    if args.json {
        let mut json = serde_json::to_value(&plan)?;
        json["substeps_per_frame"] = serde_json::json!(price.substeps_per_frame);
        json["substep_s"] = serde_json::json!(price.substep_s);
        json["substep_set_by"] = serde_json::json!(price.set_by);
        json["estimate"] = serde_json::to_value(&price)?;
        json["widened_colliders"] = serde_json::json!(widened);
        json["slumping"] = serde_json::to_value(&slumps)?;
        json["memory"] = serde_json::to_value(&memory)?;
        json["source_warnings"] = serde_json::json!(particles.warnings);
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        print!("{}", plan.to_text());
        println!("substeps per frame: {:.0} ({})", price.substeps_per_frame, price.set_by);
        println!("price: {}", price.summary());
        let free =
            memory.available_bytes.map_or("unknown".into(), |b| format!("{:.1} GiB", b as f64 / (1u64 << 30) as f64));
        println!("memory: about {} at the peak; {free} available", memory.summary());
        widened.iter().for_each(|w| println!("note: {w}"));
        slumps.iter().for_each(|s| println!("warning: {s}"));
        particles.warnings.iter().for_each(|w| println!("warning: {w}"));
    }
    Ok(())
}
