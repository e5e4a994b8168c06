//! VDB cache benchmark: `cargo run --release --example bench_vdb -- --capture PATH
//! [--splats 1000000] [--runs 3] [--cells 160]`. The capture tiled to `--splats` Gaussians (as
//! `scripts/bench_bake_capture.sh` bakes it), voxel = the longest extent / `--cells` (the bake's
//! dx there), each Gaussian moving at a velocity of its own. Times the splatting
//! ([`splatbake::cache::vdb::splat_grids`]) and the encoding ([`splatbake::cache::vdb::writer::vdb_bytes`])
//! apart, and prints one JSON line per run with the active voxels, the bytes, the density sum and
//! an FNV-1a hash of the file, so two builds can be compared for speed and for identical output.

use std::time::Instant;

use splatbake::cache::vdb::{splat_grids, writer::vdb_bytes};

#[path = "common/tiled.rs"]
mod tiled;
use tiled::tiled;

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let capture: String = arg(&args, "--capture", String::new());
    anyhow::ensure!(!capture.is_empty(), "--capture PATH is required");
    let (cloud, _) = tiled(&capture, arg(&args, "--splats", 1_000_000usize))?;
    let (lo, hi) = cloud.bounds().ok_or_else(|| anyhow::anyhow!("empty capture"))?;
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let voxel = extent / arg(&args, "--cells", 160.0f32);
    let velocities: Vec<[f32; 3]> =
        cloud.positions.iter().map(|p| [0.1 * (p[1] - lo[1]), -0.2 * (p[0] - lo[0]), -1.0]).collect();
    for run in 0..arg(&args, "--runs", 3usize) {
        let t = Instant::now();
        let (density, velocity) = splat_grids(&cloud, &velocities, voxel)?;
        let splat_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let bytes = vdb_bytes(&[&density], &[&velocity], 1)?;
        let encode_s = t.elapsed().as_secs_f64();
        let sum: f64 = density.leaves.values().flat_map(|l| l.values.iter()).map(|&v| v as f64).sum();
        println!(
            "{}",
            serde_json::json!({
                "run": run, "splats": cloud.len(), "voxel": voxel, "splat_s": splat_s, "encode_s": encode_s,
                "total_s": splat_s + encode_s, "active_voxels": density.active_voxel_count(), "bytes": bytes.len(),
                "density_sum": sum, "fnv1a": format!("{:016x}", fnv1a(&bytes)),
                "threads": rayon::current_num_threads(),
            })
        );
    }
    Ok(())
}
