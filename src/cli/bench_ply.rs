use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};

use splatbake::formats::{self, ply};
use splatbake::gaussians::Cloud;
use splatbake::report::progress::{Progress, ProgressMode};

/// Time PLY encode/decode in memory and write/read through a file, best of `--repeat`.
#[derive(clap::Args)]
#[command(after_help = "Throughput is file bytes per second. The file path goes through the OS page cache \
                  (write includes fsync).\n\nExamples:\n  splatbake bench ply --splats 1000000 --sh 3\n  \
                  splatbake bench ply --splats 200000 --sh 0 --json")]
pub struct Args {
    /// Number of Gaussians.
    #[arg(long, default_value_t = 1_000_000)]
    pub splats: usize,
    /// SH degree (0..=3).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(0..=3))]
    pub sh: u8,
    /// Repetitions; the best time is reported.
    #[arg(long, default_value_t = 3)]
    pub repeat: u32,
    /// Folder for the temporary file (default: the system temp folder).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Deterministic, plausible splats (no RNG dependency needed for a benchmark).
fn generate(n: usize, degree: u8) -> Cloud {
    let mut c = Cloud::with_capacity(n, degree);
    let per = c.sh_rest_per_channel() * 3;
    for i in 0..n {
        let t = i as f32;
        c.positions.push([(t * 0.001).sin() * 3.0, (t * 0.0007).cos() * 2.0, (t * 1e-6) - 0.5]);
        c.scales.push([0.01 + (t * 0.3).sin().abs() * 0.02, 0.015, 0.005 + (t * 0.1).cos().abs() * 0.01]);
        c.rotations.push(formats::normalize_quat([1.0, (t * 0.2).sin(), 0.3, -(t * 0.7).cos()]));
        c.opacities.push(0.05 + 0.9 * ((t * 0.13).sin() * 0.5 + 0.5));
        c.sh_dc.push([(t * 0.5).sin(), 0.2, -0.4]);
        c.sh_rest.extend((0..per).map(|k| ((t + k as f32) * 0.77).sin() * 0.1));
        c.material_ids.push(0);
        c.interior.push(false);
    }
    c
}

fn best<T>(repeat: u32, mut f: impl FnMut() -> Result<T>) -> Result<(f64, T)> {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        let v = f()?;
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(v);
    }
    Ok((best, last.context("no repetition ran")?))
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    let p = Progress::new(progress, "bench ply", 5);
    let cloud = generate(args.splats, args.sh);
    p.set(1, "generated");
    let opts = ply::PlyWriteOptions::default();
    let (encode_s, bytes) = best(args.repeat, || {
        let mut out = Vec::new();
        ply::write_ply(&mut out, &cloud, &opts)?;
        Ok(out)
    })?;
    p.set(2, "encoded");
    let path_label = std::path::Path::new("bench.ply");
    let (decode_s, decoded) = best(args.repeat, || Ok(ply::read_ply_bytes(path_label, &bytes)?))?;
    anyhow::ensure!(decoded.len() == cloud.len(), "decoded {} of {} Gaussians", decoded.len(), cloud.len());
    p.set(3, "decoded");
    let dir = match &args.dir {
        Some(d) => tempfile::tempdir_in(d)?,
        None => tempfile::tempdir()?,
    };
    let file = dir.path().join("bench.ply");
    let (write_s, ()) = best(args.repeat, || Ok(formats::write_cloud(&file, &cloud)?))?;
    p.set(4, "written");
    let (read_s, read_back) = best(args.repeat, || Ok(formats::read_cloud(&file)?))?;
    anyhow::ensure!(read_back.len() == cloud.len(), "read {} of {} Gaussians", read_back.len(), cloud.len());
    p.finish("done");
    let gb = bytes.len() as f64 / 1e9;
    let threads = rayon::current_num_threads();
    let result = serde_json::json!({
        "splats": args.splats,
        "sh_degree": args.sh,
        "bytes": bytes.len(),
        "threads": threads,
        "encode_gb_s": gb / encode_s,
        "decode_gb_s": gb / decode_s,
        "file_write_gb_s": gb / write_s,
        "file_read_gb_s": gb / read_s,
        "encode_s": encode_s,
        "decode_s": decode_s,
        "file_write_s": write_s,
        "file_read_s": read_s,
    });
    if args.json {
        println!("{result}");
    } else {
        println!(
            "PLY, {} splats, SH degree {}, {:.1} MB, {threads} threads (best of {})",
            args.splats,
            args.sh,
            gb * 1e3,
            args.repeat
        );
        println!("  encode (memory)  {:.3} s  {:.2} GB/s", encode_s, gb / encode_s);
        println!("  decode (memory)  {:.3} s  {:.2} GB/s", decode_s, gb / decode_s);
        println!("  write (file)     {:.3} s  {:.2} GB/s", write_s, gb / write_s);
        println!("  read (file)      {:.3} s  {:.2} GB/s", read_s, gb / read_s);
    }
    Ok(())
}
