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
    /// Accept a scene whose frames need more than 1e6 substeps (refused otherwise, with the cause).
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args, _progress: ProgressMode) -> Result<()> {
    let scene = load_scene(&args.scene)?;
    let plan = Plan::for_scene(&scene);
    let dx = splatbake::prepare::objects::scene_dx(&scene);
    let cost = splatbake::scene::solver::substep_cost(&scene, dx, !args.force)
        .with_context(|| format!("{}: simulation cost", args.scene.display()))?;
    if args.json {
        let mut json = serde_json::to_value(&plan)?;
        json["substeps_per_frame"] = serde_json::json!(cost.per_frame);
        json["substep_s"] = serde_json::json!(cost.dt);
        json["substep_set_by"] = serde_json::json!(cost.describe(dx));
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        print!("{}", plan.to_text());
        println!("substeps per frame: {:.0} ({})", cost.per_frame, cost.describe(dx));
    }
    Ok(())
}
