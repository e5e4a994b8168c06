//! `splatbake bench <what>`: throughput benchmarks kept in the repository (results go to
//! BENCHMARKS.md). Each stage adds its own variant.

use anyhow::Result;
use clap::Subcommand;

use splatbake::report::progress::ProgressMode;

use super::bench_ply;

/// Time a stage on generated data.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  splatbake bench ply --splats 1000000 --sh 3\n  splatbake bench ply --json")]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(Subcommand)]
pub enum What {
    /// PLY read and write throughput (GB/s) for generated splats.
    Ply(bench_ply::Args),
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    match args.what {
        What::Ply(a) => bench_ply::run(a, progress),
    }
}
