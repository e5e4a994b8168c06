//! One module per subcommand; each returns `anyhow::Result<()>` and errors are printed once, here.

use clap::{Parser, Subcommand};

use splatbake::report::progress::ProgressMode;

mod bake;
mod batch;
mod bench;
mod bench_ply;
mod convert;
mod demo;
mod inspect;
mod log;
mod plan;
mod render;
mod study;
mod yield_map;

/// Exit code for a failed run (bad input, unstable simulation, missing tool).
pub const EXIT_FAILURE: i32 = 1;
/// Exit code for a usage error (unknown flag, missing argument); clap uses it too.
pub const EXIT_USAGE: i32 = 2;
/// Exit code for a bake stopped by SIGINT/SIGTERM (128 + SIGINT, the shell's convention); its
/// finished frames are complete and `--resume` continues it.
pub const EXIT_CANCELLED: i32 = 130;

#[derive(Parser)]
#[command(
    name = "splatbake",
    version,
    about = "Meshes and Gaussian-splat captures to filled, segmented splats; CD-MPM dynamics baked to per-frame splat caches",
    after_help = "Exit codes: 0 ok, 1 failure (bad input, unstable simulation), 2 usage error, 130 bake cancelled (SIGINT/SIGTERM; --resume continues).\n\nExamples:\n  splatbake demo\n  splatbake plan fixtures/jelly.toml"
)]
pub struct Cli {
    /// How to report progress: bars, one JSON object per line (for the Blender add-on), or nothing.
    #[arg(long, global = true, value_enum, default_value_t = ProgressMode::Auto)]
    pub progress: ProgressMode,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Summarise a splat file: count, SH degree, bounds, ranges, NaN/Inf and degenerate Gaussians.
    Inspect(inspect::Args),
    /// Convert between splat formats (.ply, .spz, .splat) by extension.
    Convert(convert::Args),
    /// Error against run time on built-in problems with analytic answers.
    Study(study::Args),
    /// Prepare a folder or JSONL manifest of meshes/captures (fill, texture, segments), resumable and shardable.
    Batch(batch::Args),
    /// Benchmarks (results recorded in BENCHMARKS.md).
    Bench(bench::Args),
    Plan(plan::Args),
    /// Project NACC trial states with the solver's return map (CSV in, CSV out).
    YieldMap(yield_map::Args),
    /// Render splats (a PLY or a cache folder) to relit PNG/EXR sequences.
    Render(render::Args),
    Bake(bake::Args),
    Demo(demo::Args),
}

pub fn run() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_USAGE } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    log::install(cli.progress);
    let result = match cli.command {
        Command::Inspect(args) => inspect::run(args, cli.progress),
        Command::Convert(args) => convert::run(args, cli.progress),
        Command::Study(args) => study::run(args, cli.progress),
        Command::Batch(args) => batch::run(args, cli.progress),
        Command::Bench(args) => bench::run(args, cli.progress),
        Command::Plan(args) => plan::run(args, cli.progress),
        Command::Render(args) => render::run(args, cli.progress),
        Command::YieldMap(args) => yield_map::run(args, cli.progress),
        Command::Bake(args) => bake::run(args, cli.progress),
        Command::Demo(args) => demo::run(args, cli.progress),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            let cancelled = matches!(
                e.downcast_ref::<splatbake::bake::BakeError>(),
                Some(splatbake::bake::BakeError::Interrupted { .. })
            );
            if cancelled {
                EXIT_CANCELLED
            } else {
                EXIT_FAILURE
            }
        }
    }
}

/// The error and its causes, each said once: library errors put their cause in their own
/// message (so `to_string` alone is complete, e.g. in a batch manifest) and also expose it as
/// `source`, which `{:#}` would print a second time.
fn error_chain(e: &anyhow::Error) -> String {
    let mut message = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !message.contains(&text) {
            message.push_str(": ");
            message.push_str(&text);
        }
    }
    message
}
