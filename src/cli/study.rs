use std::path::PathBuf;

use anyhow::{bail, Result};

use splatbake::report::progress::ProgressMode;
use splatbake::report::study;

/// Error against run time: built-in problems with analytic answers over a ladder of resolutions.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  splatbake study --list\n  splatbake study --builtin bar_frequency\n  \
                  splatbake study --builtin free_fall --json --plot free_fall.svg")]
pub struct Args {
    /// List the built-in problems.
    #[arg(long)]
    pub list: bool,
    /// Run one built-in problem.
    #[arg(long)]
    pub builtin: Option<String>,
    /// Print JSON (`rows` with dx, dt, wall_s, error; `observed_order`).
    #[arg(long)]
    pub json: bool,
    /// Where to write the error-vs-run-time plot (SVG); default `study_<name>.svg`.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

pub fn run(args: Args, _progress: ProgressMode) -> Result<()> {
    if args.list {
        for b in study::builtins() {
            println!("{:<18} {}", b.name, b.description);
        }
        return Ok(());
    }
    let Some(name) = args.builtin else {
        bail!("give --list or --builtin NAME (user scenes need the bake stage's particle seeding)");
    };
    let s = study::run_builtin(&name)?;
    let plot = args.plot.unwrap_or_else(|| PathBuf::from(format!("study_{name}.svg")));
    s.write_plot(&plot)?;
    if args.json {
        let mut v = serde_json::to_value(&s)?;
        v["plot"] = serde_json::Value::String(plot.display().to_string());
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", s.to_text());
        println!("plot: {}", plot.display());
    }
    Ok(())
}
