use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;

use splatbake::formats::{self, stats};
use splatbake::report::progress::{Progress, ProgressMode};

/// Count, SH degree, bounds, attribute ranges and problems (NaN/Inf, degenerate scales, zero
/// quaternions) of a splat file, read exactly as stored.
#[derive(clap::Args)]
#[command(after_help = "Formats: .ply (INRIA 3DGS, binary or ASCII; PlayCanvas compressed), .spz (v2-v4), .splat.\n\n\
                  Examples:\n  splatbake inspect capture.ply\n  splatbake inspect scene.spz --json")]
pub struct Args {
    /// The splat file.
    pub file: PathBuf,
    /// Print JSON (at least `count` and `sh_degree`) instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    let p = Progress::new(progress, "read", 1);
    let cloud = formats::read_cloud_unrepaired(&args.file)?;
    p.finish(&format!("{} Gaussians", cloud.len()));
    let s = stats::stats(&cloud);
    let text = if args.json { serde_json::to_string_pretty(&s)? + "\n" } else { s.to_text() };
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        // A closed pipe (`| head`) is the reader's choice, not a failure.
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}
