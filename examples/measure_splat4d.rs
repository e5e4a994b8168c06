//! Measures the splat4d cache on a bake's PLY frames: re-encodes them at several keyframe
//! intervals and zstd levels and prints size, encode and decode times and the worst errors
//! against the PLY frames (the figures behind the keyframe interval in docs/caches.md).
//!
//!     cargo run --release --example measure_splat4d -- BAKE_DIR

use std::path::Path;

fn main() {
    use splatbake::formats::splat4d::{log_covariance, FrameMotion, Splat4d, Splat4dEncoder, Splat4dOptions, Timeline};
    use std::time::Instant;
    let out = std::env::args().nth(1).expect("usage: measure_splat4d BAKE_DIR (a bake with ply/ frames)");
    let out = Path::new(&out);
    let mut frames = Vec::new();
    while let Ok(c) = splatbake::formats::read_cloud(&out.join(format!("ply/frame_{:04}.ply", frames.len()))) {
        frames.push(c);
    }
    let n = frames[0].len();
    let (lo, hi) = frames[0].bounds().unwrap();
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    println!("{} frames of {n} splats, extent {extent} m", frames.len());
    for (interval, level) in [(1, 15), (2, 15), (4, 15), (8, 15), (16, 15), (8, 3), (8, 9), (8, 19)] {
        let path = out.join(format!("measure_{interval}_{level}.splat4d"));
        let t = Instant::now();
        let opts = Splat4dOptions { keyframe_interval: interval, level, ..Default::default() };
        let w = std::io::Cursor::new(Vec::new());
        let tl = Timeline { first_frame: 0, fps: 24.0 };
        let mut enc = Splat4dEncoder::new(w, &path, &frames[0], &frames[0].positions, tl, true, opts).unwrap();
        for c in &frames {
            let alpha = c.extras.iter().find(|e| e.name == "nacc_alpha").map(|e| e.values.clone());
            let alpha = alpha.unwrap_or_else(|| vec![0.0; n]);
            let sh = vec![[1.0, 0.0, 0.0, 0.0]; n];
            let m = FrameMotion {
                positions: &c.positions,
                rotations: &c.rotations,
                scales: &c.scales,
                sh_rotations: (c.sh_degree > 0).then_some(&sh[..]),
                alpha: Some(&alpha),
            };
            enc.add_frame(&m).unwrap();
        }
        let bytes = enc.finish().unwrap().into_inner();
        let encode_s = t.elapsed().as_secs_f64();
        std::fs::write(&path, &bytes).unwrap();
        let file = Splat4d::open(&path).unwrap();
        let t = Instant::now();
        let decoded: Vec<_> = (0..file.frames()).map(|k| file.frame(k).unwrap()).collect();
        let decode_s = t.elapsed().as_secs_f64() / frames.len() as f64;
        let (mut pos, mut dc, mut shape, mut axes) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for (got, want) in decoded.iter().zip(&frames) {
            for i in 0..n {
                for a in 0..3 {
                    pos = pos.max((got.positions[i][a] - want.positions[i][a]).abs());
                    dc = dc.max((got.sh_dc[i][a] - want.sh_dc[i][a]).abs());
                }
                let (l, m) = (
                    log_covariance(got.scales[i], got.rotations[i]),
                    log_covariance(want.scales[i], want.rotations[i]),
                );
                shape = shape.max(l.iter().zip(&m).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max));
                let sorted = |s: [f32; 3]| {
                    let mut v = s.map(f32::ln);
                    v.sort_by(f32::total_cmp);
                    v
                };
                let (a, b) = (sorted(got.scales[i]), sorted(want.scales[i]));
                axes = axes.max((0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max));
            }
        }
        let s = file.sizes();
        println!(
            "N={interval:2} zstd {level:2}: {} bytes, {:.3} B/splat/frame (static {} B, key {} B, delta mean {:.0} B), encode {:.3} s, decode {:.4} s/frame, worst pos {:.2e} m ({:.2e} of extent), dc {:.2e}, log-covariance entry {:.2e}, sorted log axis {:.2e}",
            s.file_bytes,
            s.file_bytes as f64 / (n * frames.len()) as f64,
            s.static_bytes,
            s.frame_bytes[0],
            s.frame_bytes.iter().skip(1).sum::<u64>() as f64 / (s.frame_bytes.len() - 1).max(1) as f64,
            encode_s,
            decode_s,
            pos,
            pos / extent,
            dc,
            shape,
            axes
        );
    }
}
