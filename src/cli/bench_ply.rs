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

/// User + system CPU seconds of this process so far (on a shared machine wall time mostly
/// measures the neighbours; CPU time says what the work itself costs).
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes into the zeroed struct we pass.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// Best wall time of `repeat` runs, the CPU seconds of that run, and its result.
fn best<T>(repeat: u32, mut f: impl FnMut() -> Result<T>) -> Result<(f64, f64, T)> {
    let mut best = (f64::INFINITY, f64::NAN);
    let mut last = None;
    for _ in 0..repeat.max(1) {
        let (t, c) = (Instant::now(), cpu_seconds());
        let v = f()?;
        let wall = t.elapsed().as_secs_f64();
        if wall < best.0 {
            best = (wall, cpu_seconds() - c);
        }
        last = Some(v);
    }
    Ok((best.0, best.1, last.context("no repetition ran")?))
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    let p = Progress::new(progress, "bench ply", 5);
    let cloud = generate(args.splats, args.sh);
    p.set(1, "generated");
    let opts = ply::PlyWriteOptions::default();
    let (encode_s, encode_cpu, bytes) = best(args.repeat, || {
        let mut out = Vec::with_capacity(64 + cloud.len() * (14 + cloud.sh_rest_per_channel() * 3) * 4 + 1024);
        ply::write_ply(&mut out, &cloud, &opts)?;
        Ok(out)
    })?;
    p.set(2, "encoded");
    let path_label = std::path::Path::new("bench.ply");
    let (decode_s, decode_cpu, decoded) = best(args.repeat, || Ok(ply::read_ply_bytes(path_label, &bytes)?))?;
    anyhow::ensure!(decoded.len() == cloud.len(), "decoded {} of {} Gaussians", decoded.len(), cloud.len());
    p.set(3, "decoded");
    let dir = match &args.dir {
        Some(d) => tempfile::tempdir_in(d)?,
        None => tempfile::tempdir()?,
    };
    let file = dir.path().join("bench.ply");
    let (write_s, write_cpu, ()) = best(args.repeat, || Ok(formats::write_cloud(&file, &cloud)?))?;
    p.set(4, "written");
    let (read_s, read_cpu, read_back) = best(args.repeat, || Ok(formats::read_cloud(&file)?))?;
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
        "encode_cpu_s": encode_cpu,
        "decode_cpu_s": decode_cpu,
        "file_write_cpu_s": write_cpu,
        "file_read_cpu_s": read_cpu,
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
        for (name, wall, cpu) in [
            ("encode (memory)", encode_s, encode_cpu),
            ("decode (memory)", decode_s, decode_cpu),
            ("write (file)   ", write_s, write_cpu),
            ("read (file)    ", read_s, read_cpu),
        ] {
            println!("  {name}  {wall:.3} s wall  {:.2} GB/s   ({cpu:.3} CPU-s)", gb / wall);
        }
    }
    Ok(())
}
