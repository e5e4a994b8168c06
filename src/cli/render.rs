//! `splatbake render`: relit PNG/EXR image sequences (and relit splat caches) from a PLY or a
//! folder of per-frame PLYs.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use splatbake::cache::{frame_path, images as image_files};
use splatbake::render::frame::DEFAULT_AMBIENT;
use splatbake::render::{damage_map, images, render_frame, Camera, Lighting};
use splatbake::report::progress::{Progress, ProgressMode};
use splatbake::scene::{load_scene, Light};

/// Render a splat file or a cache folder (`frame_*.ply`) to images, relit with Blinn-Phong
/// (eq. 12) and splatted shadows when lights are given.
#[derive(clap::Args)]
#[command(after_help = "Examples:\n  splatbake render capture.ply --camera 0,-3,1:0,0,0.4:40 -o out\n  \
    splatbake render bake/ply --scene fixtures/jelly.toml --exr -o frames\n  \
    splatbake render --scene fixtures/render_shadow.toml -o shadow\n  \
    splatbake render capture.ply --camera 2,2,2:0,0,0 --lights point:2,-2,3:1,1,1:8 --lights dir:0,0,-1 -o out\n\n\
    Lights: point:X,Y,Z[:R,G,B[:INTENSITY]]  dir:DX,DY,DZ[:R,G,B[:INTENSITY]]\n        \
    spot:X,Y,Z:DX,DY,DZ:CONE_DEG[:R,G,B[:INTENSITY]]   (shadows on; --no-shadows turns them off)")]
pub struct Args {
    /// A splat file (.ply, .spz, .splat) or a folder of per-frame `frame_*.ply`; without it, the
    /// `--scene`'s objects are seeded and rendered as they start.
    pub input: Option<PathBuf>,
    /// `px,py,pz:tx,ty,tz[:fov_deg[:ux,uy,uz]]` (up default +Z; captures are often Y-down:
    /// `:0,-1,0`); default: the scene's camera. A leading minus is part of the value
    /// (`--camera -1.2,0,0.5:0,0,0`).
    #[arg(long, allow_hyphen_values = true)]
    pub camera: Option<String>,
    /// Scene file for the camera, lights, ambient and material shininess.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Extra lights (repeatable), added to the scene's.
    #[arg(long = "lights", value_name = "LIGHT")]
    pub lights: Vec<String>,
    /// Ambient light I_a as `r,g,b` (default: the scene's, else 0.1).
    #[arg(long)]
    pub ambient: Option<String>,
    #[arg(long)]
    pub width: Option<u32>,
    #[arg(long)]
    pub height: Option<u32>,
    /// Composite the PNGs over this colour `r,g,b` (scene-linear); default: transparent
    /// (RGBA, straight alpha). EXRs stay premultiplied over nothing.
    #[arg(long)]
    pub background: Option<String>,
    /// Also write scene-linear EXR frames.
    #[arg(long)]
    pub exr: bool,
    /// Also write relit splat caches (colours baked into SH DC) under `DIR/relit/`.
    #[arg(long)]
    pub relit_ply: bool,
    /// Ignore every light's shadows.
    #[arg(long)]
    pub no_shadows: bool,
    /// Colour the splats by a per-Gaussian quantity instead of their own colours: `alpha`, the `nacc_alpha` column,
    /// plastic state a bake writes into every PLY frame (Figure 4's damage map: dark blue at
    /// `--alpha-range`'s low end through cyan and yellow to red at its high end). With `--scene`,
    /// the Gaussians of materials that are not NACC (a rigid core) are drawn grey.
    #[arg(long, value_enum)]
    pub color_by: Option<ColorBy>,
    /// `lo,hi` of the `--color-by alpha` scale; default: the first frame's smallest α to 0
    /// (where NACC has no cohesion left), the same for every frame.
    #[arg(long)]
    pub alpha_range: Option<String>,
    /// Output folder.
    #[arg(short, long)]
    pub output: PathBuf,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ColorBy {
    Alpha,
}

fn floats(text: &str, n: usize, what: &str) -> Result<Vec<f32>> {
    let v: Vec<f32> = text
        .split(',')
        .map(|s| s.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what}: `{text}` is not a comma-separated list of numbers"))?;
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        bail!("{what}: `{text}` needs {n} finite numbers");
    }
    Ok(v)
}

fn vec3(text: &str, what: &str) -> Result<[f32; 3]> {
    let v = floats(text, 3, what)?;
    Ok([v[0], v[1], v[2]])
}

/// `point:…`, `dir:…` or `spot:…` (see the command's help).
pub fn parse_light(text: &str, shadows: bool) -> Result<Light> {
    let parts: Vec<&str> = text.split(':').collect();
    let what = format!("--lights {text}");
    let colour_and_intensity = |rest: &[&str]| -> Result<([f32; 3], f32)> {
        let color = rest.first().map(|c| vec3(c, &what)).transpose()?.unwrap_or([1.0; 3]);
        let intensity = rest.get(1).map(|i| floats(i, 1, &what).map(|v| v[0])).transpose()?.unwrap_or(1.0);
        if rest.len() > 2 {
            bail!("{what}: too many `:` fields");
        }
        Ok((color, intensity))
    };
    match parts.first().copied() {
        Some("point") if parts.len() >= 2 => {
            let (color, intensity) = colour_and_intensity(&parts[2..])?;
            Ok(Light::Point { position: vec3(parts[1], &what)?, color, intensity, shadows })
        }
        Some("dir" | "directional") if parts.len() >= 2 => {
            let (color, intensity) = colour_and_intensity(&parts[2..])?;
            Ok(Light::Directional { direction: vec3(parts[1], &what)?, color, intensity, shadows })
        }
        Some("spot") if parts.len() >= 4 => {
            let (color, intensity) = colour_and_intensity(&parts[4..])?;
            Ok(Light::Spot {
                position: vec3(parts[1], &what)?,
                direction: vec3(parts[2], &what)?,
                cone_deg: floats(parts[3], 1, &what)?[0],
                color,
                intensity,
                shadows,
            })
        }
        _ => bail!("{what}: expected point:X,Y,Z[:R,G,B[:I]], dir:DX,DY,DZ[:R,G,B[:I]] or spot:X,Y,Z:DX,DY,DZ:CONE[:R,G,B[:I]]"),
    }
}

fn without_shadows(light: Light) -> Light {
    match light {
        Light::Point { position, color, intensity, .. } => Light::Point { position, color, intensity, shadows: false },
        Light::Directional { direction, color, intensity, .. } => {
            Light::Directional { direction, color, intensity, shadows: false }
        }
        Light::Spot { position, direction, cone_deg, color, intensity, .. } => {
            Light::Spot { position, direction, cone_deg, color, intensity, shadows: false }
        }
    }
}

/// The frames to render: `(frame number, file)`, from a file or a cache folder.
fn frames(input: &Path) -> Result<Vec<(u32, Option<PathBuf>)>> {
    if !input.is_dir() {
        if !input.is_file() {
            bail!("{}: no such file or folder", input.display());
        }
        return Ok(vec![(0, Some(input.to_path_buf()))]);
    }
    let mut frames = Vec::new();
    for entry in std::fs::read_dir(input).with_context(|| format!("reading {}", input.display()))? {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if let Some(number) = name.strip_prefix("frame_").and_then(|n| n.strip_suffix(".ply")) {
            if let Ok(f) = number.parse::<u32>() {
                frames.push((f, Some(path.clone())));
            }
        }
    }
    if frames.is_empty() {
        bail!("{}: no frame_*.ply files in this folder", input.display());
    }
    frames.sort();
    Ok(frames)
}

pub fn run(args: Args, progress: ProgressMode) -> Result<()> {
    let scene = args.scene.as_deref().map(load_scene).transpose()?;
    let mut camera = match (&args.camera, scene.as_ref().and_then(|s| s.camera.as_ref())) {
        (Some(text), _) => {
            let parts: Vec<&str> = text.split(':').collect();
            if !(2..=4).contains(&parts.len()) {
                bail!("--camera `{text}`: expected px,py,pz:tx,ty,tz[:fov_deg[:ux,uy,uz]]");
            }
            let fov = parts.get(2).map(|f| floats(f, 1, "--camera fov").map(|v| v[0])).transpose()?.unwrap_or(40.0);
            let up = parts.get(3).map(|u| vec3(u, "--camera up")).transpose()?.unwrap_or([0.0, 0.0, 1.0]);
            let (w, h) = (args.width.unwrap_or(1280), args.height.unwrap_or(720));
            Camera::perspective(vec3(parts[0], "--camera")?, vec3(parts[1], "--camera")?, up, fov, w, h)
                .with_context(|| format!("--camera `{text}`"))?
        }
        (None, Some(cam)) => {
            let mut cam = cam.clone();
            cam.width = args.width.unwrap_or(cam.width);
            cam.height = args.height.unwrap_or(cam.height);
            Camera::from_scene(&cam)?
        }
        (None, None) => bail!("no camera: give --camera px,py,pz:tx,ty,tz[:fov] or a --scene with a [camera]"),
    };
    if let (Some(w), Some(h)) = (args.width, args.height) {
        camera.width = w;
        camera.height = h;
    }
    let mut lighting = scene.as_ref().and_then(Lighting::from_scene);
    let extra: Vec<Light> = args.lights.iter().map(|l| parse_light(l, true)).collect::<Result<_>>()?;
    if !extra.is_empty() {
        lighting.get_or_insert_with(|| Lighting::new(Vec::new(), DEFAULT_AMBIENT)).lights.extend(extra);
    }
    if let Some(lighting) = lighting.as_mut() {
        if let Some(a) = &args.ambient {
            lighting.ambient = vec3(a, "--ambient")?;
        }
        if args.no_shadows {
            lighting.lights = lighting.lights.drain(..).map(without_shadows).collect();
        }
    }
    let background = args.background.as_deref().map(|b| vec3(b, "--background")).transpose()?;
    let frames = match (&args.input, &args.scene) {
        (Some(input), _) => frames(input)?,
        (None, Some(_)) => vec![(0, None)],
        (None, None) => bail!("nothing to render: give a splat file, a cache folder or a --scene"),
    };
    std::fs::create_dir_all(&args.output).with_context(|| format!("creating {}", args.output.display()))?;
    let relit_dir = args.output.join("relit");
    if args.relit_ply {
        if lighting.is_none() {
            bail!("--relit-ply needs lights (--lights or a --scene with [[lights]])");
        }
        std::fs::create_dir_all(&relit_dir).with_context(|| format!("creating {}", relit_dir.display()))?;
    }
    let bar = Progress::new(progress, "render", frames.len() as u64);
    let mut warned = false;
    let mut alpha_range = args.alpha_range.as_deref().map(|r| floats(r, 2, "--alpha-range")).transpose()?;
    for (done, (frame, path)) in frames.iter().enumerate() {
        let (mut cloud, source) = match (path, &scene, &args.scene) {
            (Some(path), _, _) => (
                splatbake::formats::read_cloud(path).with_context(|| format!("reading {}", path.display()))?,
                path.clone(),
            ),
            (None, Some(scene), Some(scene_path)) => {
                (splatbake::prepare::objects::particles_for_scene(scene, scene_path)?.0, scene_path.clone())
            }
            _ => bail!("nothing to render"),
        };
        if args.color_by == Some(ColorBy::Alpha) {
            let range = match &alpha_range {
                Some(r) => r.clone(),
                None => {
                    let alpha = damage_map::alpha_of(&cloud).with_context(|| source.display().to_string())?;
                    let lo = alpha.iter().copied().filter(|a| a.is_finite()).fold(f32::INFINITY, f32::min);
                    let lo = if lo.is_finite() { lo.min(-1e-3) } else { -1.0 };
                    alpha_range.insert(vec![lo, 0.0]).clone()
                }
            };
            let nacc: Option<Vec<bool>> =
                scene.as_ref().map(|s| s.materials.iter().map(|m| m.model.plastic_state_is_damage()).collect());
            damage_map::color_by_alpha(&mut cloud, range[0], range[1], nacc.as_deref())
                .with_context(|| source.display().to_string())?;
        }
        let rendered = render_frame(&cloud, &camera, lighting.as_ref())?;
        if let (Some(w), false) = (&rendered.warning, warned) {
            eprintln!("warning: {}: {w}", source.display());
            warned = true;
        }
        image_files::write_png_over(&frame_path(&args.output, *frame, "png"), &rendered.image, background)?;
        if args.exr {
            image_files::write_exr(&frame_path(&args.output, *frame, "exr"), &rendered.image)?;
        }
        if let (true, Some(colors)) = (args.relit_ply, &rendered.colors) {
            let relit = images::relit_cloud(&cloud, colors)?;
            splatbake::formats::write_cloud(&frame_path(&relit_dir, *frame, "ply"), &relit)?;
        }
        bar.set(done as u64 + 1, &format!("frame {frame}"));
    }
    bar.finish(&format!("{} frames → {}", frames.len(), args.output.display()));
    Ok(())
}
