//! One stage of a lit 1080p frame, once, for instruction counts under callgrind (repeatable on a
//! shared machine, where wall time is not): `bench_lit_stages CAPTURE STAGE N` with STAGE one of
//! `load`, `unlit`, `normals`, `maps`, `eq12` (normals, maps, eq. 12 and the encode) or `lit`
//! (those and the relit raster), on CAPTURE tiled to N Gaussians as `bench_render --capture`
//! does. A stage's own count is its run's minus the `load` run's.
//! `scripts/bench_lit_instructions.sh` runs every stage.

use splatbake::gaussians::color;
use splatbake::render::normals::{estimate_normals_with, Facing, NormalOptions};
use splatbake::render::relight::{relight_cached, RelightOptions, ShadowCache};
use splatbake::render::{rasterize, Camera, RenderOptions};
use splatbake::scene::Light;

#[path = "common/tiled.rs"]
mod tiled;
use tiled::tiled;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let [_, capture, stage, n] = &args[..] else { anyhow::bail!("usage: bench_lit_stages CAPTURE STAGE N") };
    let (c, _) = tiled(capture, n.parse()?)?;
    let (lo, hi) = c.bounds().ok_or_else(|| anyhow::anyhow!("empty"))?;
    let ctr = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]];
    let r = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let cam =
        Camera::perspective([ctr[0], ctr[1] - 1.1 * r, ctr[2] + 0.9 * r], ctr, [0.0, 0.0, 1.0], 40.0, 1920, 1080)?;
    let lights = [Light::Directional { direction: [0.4, 0.3, -1.0], color: [1.0; 3], intensity: 1.0, shadows: true }];
    let opts = RelightOptions::default();
    let nopts = NormalOptions { facing: Some(Facing::Point(cam.position)), ..NormalOptions::default() };
    let stage = stage.as_str();
    let mut sink = 0.0f32;
    match stage {
        "load" => {}
        "unlit" => {
            sink += rasterize(&c, &cam, &RenderOptions::default()).pixels[5][0];
        }
        "normals" => {
            sink += estimate_normals_with(&c, &nopts).normals[3][0];
        }
        "maps" => {
            ShadowCache::default().prepare(&c, &lights, &opts)?;
        }
        "eq12" | "lit" => {
            let normals = estimate_normals_with(&c, &nopts).normals;
            let cache = ShadowCache::default();
            cache.prepare(&c, &lights, &opts)?;
            let lin = relight_cached(&c, &normals, &lights, [0.1; 3], cam.position, &[32.0], &opts, &cache)?;
            let enc: Vec<[f32; 3]> = lin.iter().map(|x| x.map(color::linear_to_srgb)).collect();
            if stage == "lit" {
                sink += rasterize(&c, &cam, &RenderOptions { colors: Some(&enc), ..Default::default() }).pixels[5][0];
            }
            sink += enc[7][1];
        }
        _ => anyhow::bail!("unknown stage `{stage}` (load, unlit, normals, maps, eq12, lit)"),
    }
    println!("{sink}");
    Ok(())
}
