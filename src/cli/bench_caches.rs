use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};

use splatbake::formats;
use splatbake::gaussians::{sh::C0, Cloud};

/// Sizes, encode and decode times and worst errors of every cache a bake wrote, against its PLY
/// frames (the figures in BENCHMARKS.md; `scripts/bench_caches.sh` makes the bakes).
#[derive(clap::Args)]
#[command(after_help = "Encode times are the bake's own (report.json `stage_wall_s`); decode times are \
                  splatbake's readers here, all frames. Errors: the largest |Δ| of any centre \
                  coordinate (m and × the first frame's extent) and of any colour channel \
                  (0.5 + C0 · DC). Caches splatbake does not read back (MCAP, VDB, USD) get their \
                  size and encode time only.\n\nExamples:\n  splatbake bench caches out/\n  \
                  splatbake bench caches out/ --json")]
pub struct Args {
    /// A bake's output folder with `ply/` frames (and whatever else it wrote).
    pub dir: PathBuf,
    #[arg(long)]
    pub json: bool,
}

/// One cache's row.
#[derive(serde::Serialize)]
struct Row {
    cache: &'static str,
    bytes: u64,
    bytes_per_splat_per_frame: f64,
    encode_s: Option<f64>,
    decode_s: Option<f64>,
    worst_position_m: Option<f32>,
    worst_position_of_extent: Option<f32>,
    worst_colour: Option<f32>,
}

fn bytes_under(path: &Path) -> u64 {
    if path.is_file() {
        return path.metadata().map(|m| m.len()).unwrap_or(0);
    }
    std::fs::read_dir(path).map_or(0, |d| d.flatten().map(|e| bytes_under(&e.path())).sum())
}

/// Worst centre and colour differences of `got` against `want` (same Gaussian order).
fn worst(got: &Cloud, want: &Cloud) -> Result<(f32, f32)> {
    if got.len() != want.len() {
        bail!("{} Gaussians where the PLY frame has {}", got.len(), want.len());
    }
    let (mut pos, mut col) = (0.0f32, 0.0f32);
    for i in 0..want.len() {
        for a in 0..3 {
            pos = pos.max((got.positions[i][a] - want.positions[i][a]).abs());
            col = col.max((C0 * (got.sh_dc[i][a] - want.sh_dc[i][a])).abs());
        }
    }
    Ok((pos, col))
}

pub fn run(args: Args) -> Result<()> {
    let dir = &args.dir;
    let mut numbers = Vec::new();
    while dir.join(format!("ply/frame_{:04}.ply", numbers.len())).is_file() {
        numbers.push(numbers.len() as u32);
    }
    if numbers.is_empty() {
        bail!("{}: no ply/frame_0000.ply (bake with \"ply\" in [output] formats)", dir.display());
    }
    let t = Instant::now();
    let reference: Vec<Cloud> = numbers
        .iter()
        .map(|k| formats::read_cloud(&dir.join(format!("ply/frame_{k:04}.ply"))))
        .collect::<Result<_, _>>()?;
    let ply_decode = t.elapsed().as_secs_f64();
    let n = reference[0].len();
    let (lo, hi) = reference[0].bounds().context("an empty first frame")?;
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let report: serde_json::Value = std::fs::read_to_string(dir.join("report.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let encode = |stage: &str| report["stage_wall_s"][stage].as_f64();
    let per = |bytes: u64| bytes as f64 / (n * numbers.len()) as f64;
    let mut rows = vec![Row {
        cache: "PLY",
        bytes: bytes_under(&dir.join("ply")),
        bytes_per_splat_per_frame: per(bytes_under(&dir.join("ply"))),
        encode_s: encode("cache.ply"),
        decode_s: Some(ply_decode),
        worst_position_m: Some(0.0),
        worst_position_of_extent: Some(0.0),
        worst_colour: Some(0.0),
    }];
    // SPZ frames are the PLY frame turned by R_x(+90°) (docs/caches.md, "Axes").
    let half = std::f32::consts::FRAC_PI_4;
    let spz_frame = |c: &Cloud| {
        let mut t = c.clone();
        splatbake::gaussians::geometry::rotate_cloud(&mut t, [half.cos(), half.sin(), 0.0, 0.0]);
        t
    };
    let read_frames = |sub: &str, ext: &str, turn: bool| -> Result<Option<(f64, f32, f32)>> {
        if !dir.join(sub).is_dir() {
            return Ok(None);
        }
        let (mut secs, mut pos, mut col) = (0.0, 0.0f32, 0.0f32);
        for (k, want) in numbers.iter().zip(&reference) {
            let path = dir.join(format!("{sub}/frame_{k:04}.{ext}"));
            let t = Instant::now();
            let got = formats::read_cloud(&path)?;
            secs += t.elapsed().as_secs_f64();
            let (p, c) = if turn { worst(&got, &spz_frame(want)) } else { worst(&got, want) }
                .with_context(|| path.display().to_string())?;
            (pos, col) = (pos.max(p), col.max(c));
        }
        Ok(Some((secs, pos, col)))
    };
    for (cache, sub, ext, turn, stage) in
        [("SPZ", "spz", "spz", true, "cache.spz"), ("SOG", "sog", "sog", false, "cache.sog")]
    {
        if let Some((secs, pos, col)) = read_frames(sub, ext, turn)? {
            let bytes = bytes_under(&dir.join(sub));
            rows.push(Row {
                cache,
                bytes,
                bytes_per_splat_per_frame: per(bytes),
                encode_s: encode(stage),
                decode_s: Some(secs),
                worst_position_m: Some(pos),
                worst_position_of_extent: Some(pos / extent),
                worst_colour: Some(col),
            });
        }
    }
    if let Some(row) = splat4d_row(dir, &numbers, &reference, extent, encode("cache.splat4d"))? {
        rows.push(row);
    }
    for (cache, path, stage) in [
        ("MCAP", "bake.mcap", "cache.mcap"),
        ("VDB (density + velocity volumes)", "vdb", "cache.vdb"),
        ("USD", "bake.usdc", "cache.usd"),
        ("review page (viewer/)", "viewer", "cache.viewer"),
    ] {
        let bytes = bytes_under(&dir.join(path));
        if bytes > 0 {
            let row = Row { cache, bytes, bytes_per_splat_per_frame: per(bytes), encode_s: encode(stage), ..none() };
            rows.push(row);
        }
    }
    print(&args, n, numbers.len(), extent, &rows);
    Ok(())
}

fn none() -> Row {
    Row {
        cache: "",
        bytes: 0,
        bytes_per_splat_per_frame: 0.0,
        encode_s: None,
        decode_s: None,
        worst_position_m: None,
        worst_position_of_extent: None,
        worst_colour: None,
    }
}

fn splat4d_row(
    dir: &Path,
    numbers: &[u32],
    reference: &[Cloud],
    extent: f32,
    encode_s: Option<f64>,
) -> Result<Option<Row>> {
    let path = dir.join("bake.splat4d");
    if !path.is_file() {
        return Ok(None);
    }
    let t = Instant::now();
    let file = formats::splat4d::Splat4d::open(&path)?;
    let (mut pos, mut col) = (0.0f32, 0.0f32);
    let mut decode = t.elapsed().as_secs_f64();
    for (k, want) in numbers.iter().zip(reference) {
        let t = Instant::now();
        let got = file.frame_number(*k)?;
        decode += t.elapsed().as_secs_f64();
        let (p, c) = worst(&got, want).with_context(|| format!("{} frame {k}", path.display()))?;
        (pos, col) = (pos.max(p), col.max(c));
    }
    let bytes = file.sizes().file_bytes;
    Ok(Some(Row {
        cache: "splat4d",
        bytes,
        bytes_per_splat_per_frame: bytes as f64 / (reference[0].len() * numbers.len()) as f64,
        encode_s,
        decode_s: Some(decode),
        worst_position_m: Some(pos),
        worst_position_of_extent: Some(pos / extent),
        worst_colour: Some(col),
    }))
}

fn print(args: &Args, n: usize, frames: usize, extent: f32, rows: &[Row]) {
    if args.json {
        let j = serde_json::json!({ "splats": n, "frames": frames, "extent_m": extent, "caches": rows });
        println!("{j}");
        return;
    }
    println!("{} : {n} splats × {frames} frames, extent {extent:.3} m", args.dir.display());
    println!("| cache | bytes | B/splat/frame | encode s | decode s | worst position (m, × extent) | worst colour |");
    println!("|---|---|---|---|---|---|---|");
    let opt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3}"));
    for r in rows {
        let pos = match (r.worst_position_m, r.worst_position_of_extent) {
            (Some(m), Some(e)) => format!("{m:.2e}, {e:.2e}"),
            _ => "—".into(),
        };
        let col = r.worst_colour.map_or("—".to_string(), |c| format!("{c:.2e}"));
        println!(
            "| {} | {} | {:.2} | {} | {} | {pos} | {col} |",
            r.cache,
            r.bytes,
            r.bytes_per_splat_per_frame,
            opt(r.encode_s),
            opt(r.decode_s)
        );
    }
}
