//! Render and normal-estimation benchmark: `cargo run --release --example bench_render --
//! --splats 1000000 --width 1920 --height 1080 [--json]` (or `scripts/bench_render.sh`).
//! A synthetic capture-like cloud: several filled spheres with small anisotropic Gaussians and
//! degree-3 SH, seen by a perspective camera, plus one directional light with shadows.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use splatbake::gaussians::Cloud;
use splatbake::render::normals::{estimate_normals_with, NormalOptions};
use splatbake::render::relight::{relight_with, RelightOptions};
use splatbake::render::{rasterize, Camera, RenderOptions};
use splatbake::scene::Light;

fn arg(args: &[String], name: &str, default: u64) -> u64 {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn cloud(n: usize) -> Cloud {
    let mut rng = Pcg64::seed_from_u64(1);
    let mut c = Cloud::with_capacity(n, 3);
    let centres = [[0.0, 0.0, 0.5], [-0.9, 0.3, 0.35], [0.9, -0.2, 0.3], [0.2, 0.9, 0.25]];
    let radii = [0.5f32, 0.35, 0.3, 0.25];
    while c.len() < n {
        let k = c.len() % centres.len();
        let d: [f32; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if r2 > 1.0 {
            continue;
        }
        // Half the points on the surface, half inside (a filled capture).
        let s = if c.len().is_multiple_of(2) { radii[k] / r2.sqrt().max(1e-6) } else { radii[k] };
        c.positions.push([centres[k][0] + d[0] * s, centres[k][1] + d[1] * s, centres[k][2] + d[2] * s]);
        c.scales.push([rng.random_range(0.002..0.006), rng.random_range(0.002..0.006), 0.001]);
        c.rotations.push([rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), 0.3, 0.1]);
        c.opacities.push(rng.random_range(0.3..1.0));
        c.sh_dc.push([rng.random_range(-1.0..1.0), 0.2, -0.3]);
        for _ in 0..45 {
            c.sh_rest.push(rng.random_range(-0.05..0.05));
        }
        c.material_ids.push(0);
        c.interior.push(false);
    }
    c
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n = arg(&args, "--splats", 1_000_000) as usize;
    let (w, h) = (arg(&args, "--width", 1920) as u32, arg(&args, "--height", 1080) as u32);
    let repeats = arg(&args, "--repeats", 3).max(1);
    let json = args.iter().any(|a| a == "--json");
    let cloud = cloud(n);
    let cam = Camera::perspective([0.0, -3.2, 1.4], [0.0, 0.0, 0.4], [0.0, 0.0, 1.0], 40.0, w, h)?;
    let time = |f: &mut dyn FnMut()| {
        let mut best = f64::INFINITY;
        for _ in 0..repeats {
            let t = Instant::now();
            f();
            best = best.min(t.elapsed().as_secs_f64());
        }
        best
    };
    let mut image = None;
    let render_s = time(&mut || image = Some(rasterize(&cloud, &cam, &RenderOptions::default())));
    let mut normals = Vec::new();
    let normals_s = time(&mut || normals = estimate_normals_with(&cloud, &NormalOptions::default()).normals);
    let lights = [Light::Directional { direction: [0.4, 0.3, -1.0], color: [1.0; 3], intensity: 1.0, shadows: true }];
    let mut colors = Vec::new();
    let relight_s = time(&mut || {
        colors = relight_with(&cloud, &normals, &lights, [0.1; 3], cam.position, &[32.0], &RelightOptions::default())
            .unwrap_or_default()
    });
    let covered = image.map_or(0, |i| i.pixels.iter().filter(|p| p[3] > 0.5).count());
    let threads = rayon::current_num_threads();
    if json {
        println!(
            "{}",
            serde_json::json!({"splats": n, "width": w, "height": h, "threads": threads, "render_s": render_s,
                "normals_s": normals_s, "relight_with_shadows_s": relight_s, "covered_pixels": covered})
        );
    } else {
        println!("{n} splats, {w}x{h}, {threads} threads (best of {repeats}):");
        println!("  rasterise            {render_s:.3} s  ({covered} covered pixels)");
        println!("  PCA normals (k=16)   {normals_s:.3} s");
        println!("  relight + shadow map {relight_s:.3} s  (1 directional light, 512² × 32 layers)");
    }
    Ok(())
}
