use std::path::PathBuf;

use anyhow::Result;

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
}

pub fn run(args: Args, _progress: ProgressMode) -> Result<()> {
    let scene = load_scene(&args.scene)?;
    let plan = Plan::for_scene(&scene);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&plan)?);
    } else {
        print!("{}", plan.to_text());
    }
    Ok(())
}
