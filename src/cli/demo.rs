use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use splatbake::bake::{bake, BakeOptions, UsdPolicy};
use splatbake::report::progress::ProgressMode;
use splatbake::scene::parse_scene;

use super::bake::{interrupt_flag, print_summary, Backend};

/// The embedded demo scene (paper Figure 1's jelly cube with a rigid core hit by a bullet, and a
/// three-material watermelon dropped on the ground).
pub const DEMO_TOML: &str = include_str!("../../fixtures/demo.toml");

/// Bake the built-in demo: no input files needed; prints where everything went and how to open it.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  splatbake demo\n  splatbake demo -o /tmp/demo --backend gpu")]
pub struct Args {
    /// Output folder.
    #[arg(short, long, default_value = "splatbake_demo")]
    pub output: PathBuf,
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// Python with usd-core for USD output (default: $SPLATBAKE_PYTHON, else python3).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    let scene = parse_scene(DEMO_TOML, Path::new("demo.toml"))?;
    let out = args.output;
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create the output folder", out.display()))?;
    splatbake::bake::write_file(&out.join("demo.toml"), DEMO_TOML.as_bytes())?;
    let opts = BakeOptions {
        out_dir: out.clone(),
        backend: args.backend.map(Into::into),
        frames: None,
        resume: false,
        progress,
        python: args.python,
        usd_policy: UsdPolicy::SkipIfMissing,
        interrupt: interrupt_flag()?,
        force: false,
        keep_states: false,
        from_frame: None,
    };
    let report = bake(&scene, &out.join("demo.toml"), &opts)?;
    print_summary(&report, &out);
    let has = |p: &str| report.caches.iter().any(|c| c.path.starts_with(p));
    let o = out.display();
    println!("splatbake demo: {} particles, {} frames, output in {o}/", report.particles, report.frames_written.1);
    println!("  report      {o}/report.txt  (plan, timings, stability; report.json has everything)");
    if has("ply/") {
        println!("  PLY frames  {o}/ply/frame_NNNN.ply — Blender: File > Import > Stanford PLY (or the splatbake add-on's cache import)");
    }
    if has("images/") {
        println!("  images      {o}/images/frame_NNNN.png — relit sRGB frames from the scene camera; any viewer or compositor");
    }
    if has("relit/") {
        println!("  relit PLY   {o}/relit/frame_NNNN.ply — relit colours baked into SH DC, for splat viewers that cannot shade");
    }
    if has("vdb/") {
        println!("  VDB volume  {o}/vdb/frame_NNNN.vdb — Blender: Add > Volume > Import OpenVDB, select all frames (a sequence)");
    }
    if has("bake.mcap") {
        println!("  MCAP        {o}/bake.mcap — Foxglove: open the file, add a 3D panel, enable /objects/* (colour mode: RGBA fields)");
    }
    if has("bake.usdc") {
        println!("  USD         {o}/bake.usdc — Blender: File > Import > USD (the Points prims), or any OpenUSD 26 viewer (ParticleField)");
    } else {
        println!("  USD         left out: usd-core is missing; `python3 -m pip install usd-core==26.11` (or --python PATH) turns it on");
    }
    Ok(())
}
