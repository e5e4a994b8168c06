//! Render and normal-estimation benchmark: `cargo run --release --example bench_render --
//! --splats 1000000 --width 1920 --height 1080 [--json]` (or `scripts/bench_render.sh`).
//! A synthetic capture-like cloud: several filled spheres with small anisotropic Gaussians and
//! degree-3 SH, seen by a perspective camera, plus one directional light with shadows; or, with
//! `--capture PATH`, a real capture tiled on a grid until it has `--splats` Gaussians. Also
//! times the compositing passes (Z, normals, motion, Cryptomatte, shadow catcher) and the
//! multichannel EXR against the beauty alone (A B A). `--lit-ratio`: only a lit frame against
//! an unlit one as `render` draws them (A B A B); `--lit-parts`: each lit-only stage alone; `--write-ply PATH`: only write the cloud;
//! `--dump-normals PATH`: only write a lit frame's normals (raw f32), to compare two builds.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use splatbake::gaussians::Cloud;
use splatbake::render::aov::{render_passes, shadow_catcher, AovInputs, IdLayer};
use splatbake::render::normals::{estimate_normals_with, NormalOptions};
use splatbake::render::relight::ShadowOptions;
use splatbake::render::relight::{relight_with, RelightOptions};
use splatbake::render::{rasterize, Camera, RenderOptions};
use splatbake::scene::Light;

#[path = "common/tiled.rs"]
mod tiled;
use tiled::tiled;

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

/// Unlit against lit (normals + eq. 12 with one shadowed directional light + the raster) as the
/// `render` command runs a frame, A B A B, best of `repeats` each; the lit runs start from an
/// empty shadow cache, then once more with the maps cached (the cloud did not move).
fn lit_ratio(cloud: &Cloud, cam: &Camera, repeats: u64, json: bool) -> anyhow::Result<()> {
    use splatbake::render::{render_frame, Lighting};
    let light = Light::Directional { direction: [0.4, 0.3, -1.0], color: [1.0; 3], intensity: 1.0, shadows: true };
    // Wall seconds of the best run and the CPU seconds (user + system, this process) it used:
    // on a shared machine the CPU seconds are the steadier figure.
    let best = |f: &mut dyn FnMut() -> anyhow::Result<()>| -> anyhow::Result<(f64, f64)> {
        let mut best = (f64::INFINITY, f64::INFINITY);
        for _ in 0..repeats {
            let (t, c) = (Instant::now(), cpu_seconds());
            f()?;
            let run = (t.elapsed().as_secs_f64(), cpu_seconds() - c);
            if run.0 < best.0 {
                best = run;
            }
        }
        Ok(best)
    };
    let mut unlit = || render_frame(cloud, cam, None).map(|_| ()).map_err(anyhow::Error::from);
    let mut lit = || {
        let lighting = Lighting::new(vec![light.clone()], [0.1; 3]);
        render_frame(cloud, cam, Some(&lighting)).map(|_| ()).map_err(anyhow::Error::from)
    };
    let (a1, b1) = (best(&mut unlit)?, best(&mut lit)?);
    let (a2, b2) = (best(&mut unlit)?, best(&mut lit)?);
    let lighting = Lighting::new(vec![light.clone()], [0.1; 3]);
    render_frame(cloud, cam, Some(&lighting))?;
    let t = Instant::now();
    let relit = lighting.relight(cloud, cam)?;
    let relight_stage_s = t.elapsed().as_secs_f64();
    let cached = best(&mut || render_frame(cloud, cam, Some(&lighting)).map(|_| ()).map_err(anyhow::Error::from))?;
    let ratio = (b1.0 + b2.0) / (a1.0 + a2.0);
    let cpu_ratio = (b1.1 + b2.1) / (a1.1 + a2.1);
    if json {
        println!(
            "{}",
            serde_json::json!({"splats": cloud.len(), "width": cam.width, "height": cam.height,
                "unlit_wall_cpu_s": [a1, a2], "lit_wall_cpu_s": [b1, b2], "lit_over_unlit_wall": ratio,
                "lit_over_unlit_cpu": cpu_ratio, "lit_cached_maps_wall_cpu_s": cached,
                "normals_s": relit.normals_s, "relight_cached_maps_s": relit.relight_s,
                "relight_stage_s": relight_stage_s})
        );
    } else {
        println!("{} splats, {}x{} (best of {repeats}, A B A B; wall s / CPU s):", cloud.len(), cam.width, cam.height);
        println!("  unlit           {:.3}/{:.3}  {:.3}/{:.3}", a1.0, a1.1, a2.0, a2.1);
        println!("  lit (1 shadowed directional light, cold maps) {:.3}/{:.3}  {:.3}/{:.3}", b1.0, b1.1, b2.0, b2.1);
        println!("  lit / unlit: {ratio:.2} (wall), {cpu_ratio:.2} (CPU)");
        println!("  lit, shadow maps reused (cloud and light still) {:.3}/{:.3}", cached.0, cached.1);
        println!(
            "  of a lit frame: normals {:.3} s, eq. 12 with cached maps {:.3} s",
            relit.normals_s, relit.relight_s
        );
    }
    Ok(())
}

/// Each lit-only stage of a frame alone, best of `repeats` (wall s): the normals, the shadow
/// maps from an empty cache, eq. 12 with the maps held, and the display encoding; and the unlit
/// frame they are weighed against.
fn lit_parts(cloud: &Cloud, cam: &Camera, repeats: u64, json: bool) -> anyhow::Result<()> {
    use splatbake::gaussians::color;
    use splatbake::render::normals::Facing;
    use splatbake::render::relight::{relight_cached, ShadowCache};
    let light = Light::Directional { direction: [0.4, 0.3, -1.0], color: [1.0; 3], intensity: 1.0, shadows: true };
    let lights = [light];
    let best = |f: &mut dyn FnMut() -> anyhow::Result<()>| -> anyhow::Result<f64> {
        let mut best = f64::INFINITY;
        for _ in 0..repeats {
            let t = Instant::now();
            f()?;
            best = best.min(t.elapsed().as_secs_f64());
        }
        Ok(best)
    };
    let opts = RelightOptions::default();
    let normal_opts = NormalOptions { facing: Some(Facing::Point(cam.position)), ..NormalOptions::default() };
    let unlit = best(&mut || {
        rasterize(cloud, cam, &RenderOptions::default());
        Ok(())
    })?;
    let mut normals = Vec::new();
    let normals_s = best(&mut || {
        normals = estimate_normals_with(cloud, &normal_opts).normals;
        Ok(())
    })?;
    let maps_s = best(&mut || Ok(ShadowCache::default().prepare(cloud, &lights, &opts)?))?;
    let cache = ShadowCache::default();
    cache.prepare(cloud, &lights, &opts)?;
    let mut linear = Vec::new();
    let eq12_s = best(&mut || {
        linear = relight_cached(cloud, &normals, &lights, [0.1; 3], cam.position, &[32.0], &opts, &cache)?;
        Ok(())
    })?;
    let encode_s = best(&mut || {
        let encoded: Vec<[f32; 3]> = linear.iter().map(|c| c.map(color::linear_to_srgb)).collect();
        std::hint::black_box(encoded);
        Ok(())
    })?;
    if json {
        println!(
            "{}",
            serde_json::json!({"splats": cloud.len(), "unlit_s": unlit, "normals_s": normals_s, "shadow_maps_s": maps_s,
                "eq12_cached_maps_s": eq12_s, "encode_one_core_s": encode_s})
        );
    } else {
        println!("{} splats, {}x{}, best of {repeats}, wall s, each stage alone:", cloud.len(), cam.width, cam.height);
        println!("  unlit frame {unlit:.3}; normals {normals_s:.3}; shadow maps {maps_s:.3}");
        println!("  eq. 12 with the maps held {eq12_s:.3}; sRGB encode (one core) {encode_s:.3}");
    }
    Ok(())
}

fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes into the zeroed struct we pass.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let n = arg(&args, "--splats", 1_000_000) as usize;
    let (w, h) = (arg(&args, "--width", 1920) as u32, arg(&args, "--height", 1080) as u32);
    let repeats = arg(&args, "--repeats", 3).max(1);
    let json = args.iter().any(|a| a == "--json");
    let capture = args.iter().position(|a| a == "--capture").and_then(|i| args.get(i + 1)).cloned();
    let (cloud, objects) = match &capture {
        Some(path) => tiled(path, n)?,
        None => {
            let c = cloud(n);
            let ids = (0..c.len() as u32).map(|i| i % 4).collect();
            (c, ids)
        }
    };
    let cam = match &capture {
        Some(_) => {
            let (lo, hi) = cloud.bounds().ok_or_else(|| anyhow::anyhow!("empty"))?;
            let c = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]];
            let r = (hi[0] - lo[0]).max(hi[1] - lo[1]);
            Camera::perspective([c[0], c[1] - 1.1 * r, c[2] + 0.9 * r], c, [0.0, 0.0, 1.0], 40.0, w, h)?
        }
        None => Camera::perspective([0.0, -3.2, 1.4], [0.0, 0.0, 0.4], [0.0, 0.0, 1.0], 40.0, w, h)?,
    };
    if let Some(path) = args.iter().position(|a| a == "--write-ply").and_then(|i| args.get(i + 1)) {
        // Only write the cloud (for `scripts/bench_bake_capture.sh`) and say where it lies.
        splatbake::formats::write_cloud(std::path::Path::new(path), &cloud)?;
        let (lo, hi) = cloud.bounds().ok_or_else(|| anyhow::anyhow!("empty"))?;
        println!("{}", serde_json::json!({"splats": cloud.len(), "lo": lo, "hi": hi}));
        return Ok(());
    }
    if args.iter().any(|a| a == "--lit-parts") {
        return lit_parts(&cloud, &cam, repeats, json);
    }
    if args.iter().any(|a| a == "--lit-ratio") {
        return lit_ratio(&cloud, &cam, repeats, json);
    }
    if let Some(path) = args.iter().position(|a| a == "--dump-normals").and_then(|i| args.get(i + 1)) {
        // The normals a lit frame shades with, as raw little-endian f32 (old-against-new checks).
        let lighting = splatbake::render::Lighting::new(Vec::new(), [0.1; 3]);
        let t = Instant::now();
        let relit = lighting.relight(&cloud, &cam)?;
        let bytes: Vec<u8> = relit.normals.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        std::fs::write(path, bytes)?;
        println!(
            "{} normals in {:.3} s ({:.3} s estimating) to {path}",
            cloud.len(),
            t.elapsed().as_secs_f64(),
            relit.normals_s
        );
        return Ok(());
    }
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
    // Compositing passes (A B A: beauty alone, beauty + every pass, beauty alone).
    let names: Vec<String> = (0..=objects.iter().copied().max().unwrap_or(0)).map(|k| format!("object{k}")).collect();
    let material_names = vec!["capture".to_string()];
    let displacement = vec![[0.01f32, 0.0, 0.0]; cloud.len()];
    let inputs = AovInputs {
        colors: None,
        normals: Some(&normals),
        displacement: Some(&displacement),
        next_camera: None,
        objects: Some(IdLayer { type_name: "CryptoObject", ids: &objects, names: &names }),
        materials: Some(IdLayer { type_name: "CryptoMaterial", ids: &cloud.material_ids, names: &material_names }),
    };
    let beauty_a = time(&mut || image = Some(rasterize(&cloud, &cam, &RenderOptions::default())));
    let mut passes = None;
    let passes_s = time(&mut || passes = render_passes(&cloud, &cam, &inputs).ok());
    let beauty_b = time(&mut || image = Some(rasterize(&cloud, &cam, &RenderOptions::default())));
    let ground = cloud.bounds().map_or(0.0, |(lo, _)| lo[2]);
    let shadow_s = time(&mut || {
        let _ = shadow_catcher(&cloud, &cam, &lights, ground, &ShadowOptions::default());
    });
    let dir = tempfile::tempdir()?;
    let rgba_exr_s = time(&mut || {
        if let Some(i) = &image {
            let _ = splatbake::cache::images::write_exr(&dir.path().join("rgba.exr"), i);
        }
    });
    let passes_exr_s = time(&mut || {
        if let Some(p) = &passes {
            let _ = splatbake::cache::images::write_exr_with(
                &dir.path().join("passes.exr"),
                &p.image,
                &p.channels,
                &p.attributes,
            );
        }
    });
    let covered = image.map_or(0, |i| i.pixels.iter().filter(|p| p[3] > 0.5).count());
    let threads = rayon::current_num_threads();
    if json {
        println!(
            "{}",
            serde_json::json!({"splats": n, "width": w, "height": h, "threads": threads, "render_s": render_s,
                "normals_s": normals_s, "relight_with_shadows_s": relight_s, "covered_pixels": covered,
                "beauty_a_s": beauty_a, "beauty_and_passes_s": passes_s, "beauty_b_s": beauty_b,
                "shadow_catcher_s": shadow_s, "exr_rgba_s": rgba_exr_s, "exr_passes_s": passes_exr_s,
                "capture": capture})
        );
    } else {
        println!("{n} splats, {w}x{h}, {threads} threads (best of {repeats}):");
        println!("  rasterise            {render_s:.3} s  ({covered} covered pixels)");
        println!("  PCA normals (k=16)   {normals_s:.3} s");
        println!("  relight + shadow map {relight_s:.3} s  (1 directional light, 512² × 32 layers)");
        println!("  beauty / +passes / beauty  {beauty_a:.3} / {passes_s:.3} / {beauty_b:.3} s  (Z, N, motion, 2 Cryptomattes)");
        println!("  shadow catcher       {shadow_s:.3} s");
        println!("  EXR RGBA / all passes {rgba_exr_s:.3} / {passes_exr_s:.3} s");
    }
    Ok(())
}
