use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;

use splatbake::formats::{self, stats};
use splatbake::report::progress::{Progress, ProgressMode};

/// Count, SH degree, bounds, attribute ranges and problems (NaN/Inf, degenerate scales, zero
/// quaternions) of a splat file, read exactly as stored.
#[derive(clap::Args)]
#[command(after_help = "Formats: .ply (INRIA 3DGS, binary or ASCII; PlayCanvas compressed), .spz (v2-v4), .splat, \
                  .splat4d (a bake: frames, keyframe interval and sizes, then frame 0's stats).\n\n\
                  Examples:\n  splatbake inspect capture.ply\n  splatbake inspect scene.spz --json\n  \
                  splatbake inspect out/bake.splat4d")]
pub struct Args {
    /// The splat file.
    pub file: PathBuf,
    /// Print JSON (at least `count` and `sh_degree`) instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    let p = Progress::new(progress, "read", 1);
    let bake = splat4d_summary(&args.file)?;
    let cloud = match &bake {
        Some((file, _)) => file.frame(0)?,
        None => formats::read_cloud_unrepaired(&args.file)?,
    };
    p.finish(&format!("{} Gaussians", cloud.len()));
    let s = stats::stats(&cloud);
    let text = match (&bake, args.json) {
        (None, true) => serde_json::to_string_pretty(&s)? + "\n",
        (None, false) => s.to_text(),
        (Some((_, summary)), true) => {
            let mut value = serde_json::to_value(&s)?;
            if let Some(object) = value.as_object_mut() {
                object.insert("splat4d".into(), serde_json::to_value(summary)?);
            }
            serde_json::to_string_pretty(&value)? + "\n"
        }
        (Some((_, summary)), false) => summary.to_text() + "frame 0:\n" + &s.to_text(),
    };
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        // A closed pipe (`| head`) is the reader's choice, not a failure.
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

/// What `inspect` says of a `.splat4d` beyond frame 0's stats.
#[derive(serde::Serialize)]
struct Splat4dSummary {
    frames: u32,
    first_frame: u32,
    keyframe_interval: u32,
    fps: f32,
    #[serde(flatten)]
    sizes: formats::splat4d::Splat4dSizes,
    bytes_per_frame: f64,
    bytes_per_splat_per_frame: f64,
}

impl Splat4dSummary {
    fn to_text(&self) -> String {
        format!(
            "splat4d: {} frames (bake frames {}..={}) at {} fps, a keyframe every {}\n\
             bytes: {} total, {} static, {} header, {:.0} per frame, {:.3} per splat per frame\n",
            self.frames,
            self.first_frame,
            (self.first_frame + self.frames).saturating_sub(1),
            self.fps,
            self.keyframe_interval,
            self.sizes.file_bytes,
            self.sizes.static_bytes,
            self.sizes.header_bytes,
            self.bytes_per_frame,
            self.bytes_per_splat_per_frame,
        )
    }
}

/// The open file and its summary when `path` is a `.splat4d` (by its magic).
fn splat4d_summary(path: &std::path::Path) -> Result<Option<(formats::splat4d::Splat4d, Splat4dSummary)>> {
    let mut head = [0u8; 8];
    let read = std::fs::File::open(path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head));
    if read.is_err() || !formats::splat4d::is_splat4d(&head) {
        return Ok(None);
    }
    let file = formats::splat4d::Splat4d::open(path)?;
    let sizes = file.sizes();
    let frames = file.frames().max(1) as f64;
    let total = sizes.file_bytes as f64;
    let summary = Splat4dSummary {
        frames: file.frames(),
        first_frame: file.header.first_frame,
        keyframe_interval: file.header.keyframe_interval,
        fps: file.header.fps,
        bytes_per_frame: total / frames,
        bytes_per_splat_per_frame: total / frames / file.count().max(1) as f64,
        sizes,
    };
    Ok(Some((file, summary)))
}
