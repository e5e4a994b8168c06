use std::path::PathBuf;

use anyhow::{bail, Result};

use splatbake::prepare::batch::{list_inputs, run_batch, BatchOptions, Shard};
use splatbake::report::progress::{Progress, ProgressMode};

use super::convert::PrepareArgs;

/// Prepare a whole dataset: every mesh (.glb .gltf .obj .stl .usd[azc] .ply) or splat (.ply .spz
/// .splat) in DIR (recursive) or every line of a JSONL manifest, one output PLY each, with a
/// manifest.jsonl of results (failure causes) and manifest.summary.json.
#[derive(clap::Args)]
#[command(after_help = "A bad object is logged (stderr and manifest) and the batch goes on; the exit code is 1 when \
                  any object failed.\n\nShards: --shard K/N takes items K, K+N, K+2N, … (0 ≤ K < N) and writes \
                  manifest.K-of-N.jsonl.\n\nExamples:\n  splatbake batch objaverse/ -o out/ --fill --jobs 4\n  \
                  splatbake batch list.jsonl -o out/ --shard $SLURM_ARRAY_TASK_ID/16 --resume")]
pub struct Args {
    /// A folder of inputs or a JSONL manifest (`{"input": "a.glb", "output": "a.ply"}` per line).
    pub source: PathBuf,
    /// Output folder.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Objects prepared at once.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// This process's shard `K/N`.
    #[arg(long, value_parser = Shard::parse)]
    pub shard: Option<Shard>,
    /// Skip objects whose output already exists and append to the manifest.
    #[arg(long)]
    pub resume: bool,
    /// Seconds one object may take before it is logged as a timeout and skipped (0: no limit).
    #[arg(long, default_value_t = 0.0)]
    pub timeout: f64,
    #[command(flatten)]
    pub prepare: PrepareArgs,
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    let items = list_inputs(&args.source)?;
    if items.is_empty() {
        bail!("{}: no inputs found", args.source.display());
    }
    let opts = BatchOptions {
        out_dir: args.output.clone(),
        jobs: args.jobs,
        shard: args.shard,
        resume: args.resume,
        prepare: args.prepare.options(false)?,
        timeout: (args.timeout > 0.0).then(|| std::time::Duration::from_secs_f64(args.timeout)),
    };
    let total = match args.shard {
        Some(s) => (0..items.len()).filter(|i| i % s.count == s.index).count(),
        None => items.len(),
    };
    let bar = Progress::new(progress, "batch", total as u64);
    let summary = run_batch(&items, &opts, &|done, _, last| bar.set(done, last))?;
    let causes: Vec<String> = summary.causes.iter().map(|(c, n)| format!("{n} {}", c.name())).collect();
    let causes = if causes.is_empty() { String::new() } else { format!(" ({})", causes.join(", ")) };
    bar.finish(&format!(
        "{} ok, {} failed{causes}, {} skipped in {:.1} s → {}",
        summary.ok,
        summary.failed,
        summary.skipped,
        summary.seconds,
        summary.manifest.display()
    ));
    if summary.failed > 0 {
        bail!("{} of {} objects failed; see {}", summary.failed, total, summary.manifest.display());
    }
    Ok(())
}
