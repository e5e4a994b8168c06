//! Interior texture end to end on the real BoxTextured fixture: fill, then the three inpainters.

mod common;

use splatbake::formats::mesh::load_gltf;
use splatbake::gaussians::sh::C0;
use splatbake::gaussians::Cloud;
use splatbake::prepare::fill::{append_interior, mesh_interior_points};
use splatbake::prepare::mesh::sample::{sample_surface, SurfaceOptions};
use splatbake::prepare::texture::{inpainter_from_method, procedural, texture_interior, Recipe, TextureOptions};
use splatbake::render::{rasterize, rasterize_only, Axis, Camera, Image, RenderOptions};

fn filled_box(surface_color: Option<[f32; 3]>) -> Cloud {
    let mut cloud = filled_box_at(0.1, 0.04);
    if let Some(c) = surface_color {
        for i in 0..cloud.len() {
            if !cloud.interior[i] {
                cloud.sh_dc[i] = c.map(|v| (v - 0.5) / C0);
            }
        }
    }
    cloud
}

/// The real BoxTextured model sampled at `spacing` and filled at `h`, the interior grey.
fn filled_box_at(h: f32, spacing: f32) -> Cloud {
    let mesh = load_gltf(&common::real_fixtures().join("gltf/BoxTextured.glb")).unwrap();
    let (mut cloud, _) = sample_surface(&mesh, &SurfaceOptions::with_spacing(spacing)).unwrap();
    let points = mesh_interior_points(&mesh, h).unwrap();
    append_interior(&mut cloud, &points, h);
    // Start the interior grey so that texturing has to change it.
    for i in 0..cloud.len() {
        if cloud.interior[i] {
            cloud.sh_dc[i] = [0.0; 3];
        }
    }
    cloud
}

fn quick() -> TextureOptions {
    TextureOptions { resolution: 32, max_iterations: 3, verbose: true, ..TextureOptions::default() }
}

fn interior_colors(cloud: &Cloud) -> Vec<([f32; 3], [f32; 3])> {
    (0..cloud.len())
        .filter(|&i| cloud.interior[i])
        .map(|i| (cloud.positions[i], cloud.sh_dc[i].map(|v| 0.5 + C0 * v)))
        .collect()
}

#[test]
fn procedural_watermelon_paints_the_recipe_and_refinement_converges() {
    let mut cloud = filled_box(None);
    let bounds = cloud.bounds().unwrap();
    let mut painter = inpainter_from_method("procedural:watermelon", 3, &cloud).unwrap();
    let report = texture_interior(&mut cloud, painter.as_mut(), &quick()).unwrap();
    // Refinement runs past its first iteration (it once stopped there: ∞ − loss ≤ tol·∞) and
    // ends below where it started. Each iteration re-paints its targets (the slice rims come
    // from the surface colours), so the loss is of a moving target and need not fall at every
    // iteration: since the mesh's texture colours are stored as captures store them (sRGB, issue
    // 13) the second iteration of this run rises by 2.7 % (0.01886 → 0.01937 → 0.01778).
    assert!(report.losses.len() >= 2 && report.coloured > 0, "losses {:?}", report.losses);
    let (first, last) = (report.losses[0], *report.losses.last().unwrap());
    assert!(last < first, "losses {:?}", report.losses);
    assert!(report.losses.windows(2).all(|w| w[1] < 1.05 * w[0]), "losses {:?}", report.losses);
    let colors = interior_colors(&cloud);
    let err: f32 = colors
        .iter()
        .map(|(p, c)| {
            let want = procedural::color(Recipe::Watermelon, 3, *p, bounds.0, bounds.1);
            (0..3).map(|k| (c[k] - want[k]).abs()).sum::<f32>() / 3.0
        })
        .sum::<f32>()
        / colors.len() as f32;
    // Refinement fits the slice renders (which blend a few layers behind each cut), not each
    // Gaussian's own colour, so the per-Gaussian error is judged against what knowing nothing
    // of the recipe's pattern gives: one flat colour, the recipe's own mean. The interior must
    // carry the pattern: at least a fifth of the way from that baseline to the recipe (measured
    // 0.151 against a baseline of 0.205 at this 10-cell resolution, after three iterations).
    let want: Vec<[f32; 3]> =
        colors.iter().map(|(p, _)| procedural::color(Recipe::Watermelon, 3, *p, bounds.0, bounds.1)).collect();
    let mean: [f32; 3] = std::array::from_fn(|k| want.iter().map(|c| c[k]).sum::<f32>() / want.len() as f32);
    let flat: f32 =
        want.iter().map(|w| (0..3).map(|k| (mean[k] - w[k]).abs()).sum::<f32>() / 3.0).sum::<f32>() / want.len() as f32;
    eprintln!("watermelon: mean colour error vs the recipe {err:.4}, a flat colour {flat:.4}");
    assert!(err < 0.8 * flat, "mean colour error vs the recipe {err}, a flat colour gives {flat}");
    // Red flesh appears (the box's corners lie in the recipe's pale rind band).
    assert!(colors.iter().filter(|(_, c)| c[0] > 0.5 && c[1] < 0.3).count() > colors.len() / 10);
}

#[test]
fn propagate_diffuses_the_surface_colour_inward() {
    let mut cloud = filled_box(Some([0.1, 0.6, 0.2]));
    let mut painter = inpainter_from_method("propagate", 0, &cloud).unwrap();
    texture_interior(&mut cloud, painter.as_mut(), &quick()).unwrap();
    for (p, c) in interior_colors(&cloud) {
        assert!((c[1] - 0.6).abs() < 0.15 && c[0] < 0.3, "interior at {p:?} is {c:?}, not the surface green");
    }
}

#[test]
fn external_telea_inpainter_follows_the_protocol() {
    let Some(py) = common::python_with(&["cv2"]) else { return };
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/inpaint_telea.py");
    let mut cloud = filled_box(Some([0.7, 0.3, 0.1]));
    let method = format!("external:{} {}", py.display(), script.display());
    let mut painter = inpainter_from_method(&method, 0, &cloud).unwrap();
    let opts = TextureOptions { max_iterations: 1, ..quick() };
    texture_interior(&mut cloud, painter.as_mut(), &opts).unwrap();
    let colors = interior_colors(&cloud);
    let mean: [f32; 3] = std::array::from_fn(|k| colors.iter().map(|(_, c)| c[k]).sum::<f32>() / colors.len() as f32);
    assert!((mean[0] - 0.7).abs() < 0.15 && (mean[1] - 0.3).abs() < 0.15, "mean interior colour {mean:?}");

    // A failing command is an error naming the inpainter, not a panic.
    let mut broken = inpainter_from_method("external:false", 0, &cloud).unwrap();
    let err = texture_interior(&mut cloud, broken.as_mut(), &opts).unwrap_err().to_string();
    assert!(err.contains("external:false"), "{err}");
    assert!(inpainter_from_method("procedural:pizza", 0, &cloud).is_err());
}

/// Variance of the 4-neighbour Laplacian of the luminance over the pixels `keep` marks (and
/// whose neighbours it marks too): a standard focus / texture measure, near 0 for a smooth blend.
fn laplacian_variance(image: &Image, keep: &dyn Fn(u32, u32) -> bool) -> f64 {
    let lum = |x: u32, y: u32| {
        let p = image.get(x, y);
        (0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]) as f64
    };
    let mut values = Vec::new();
    for y in 1..image.height - 1 {
        for x in 1..image.width - 1 {
            if [(x, y), (x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)].iter().all(|&(a, b)| keep(a, b)) {
                values.push(lum(x - 1, y) + lum(x + 1, y) + lum(x, y - 1) + lum(x, y + 1) - 4.0 * lum(x, y));
            }
        }
    }
    assert!(values.len() > 100, "only {} pixels measured", values.len());
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64
}

/// The texture measure of a cut through the middle of the textured box (X = centre, the pixels
/// at least two cells inside every face) against the same measure of its +X face seen from
/// outside, both at 2 pixels per interior cell (the finest detail an interior of that spacing
/// can carry).
fn cut_texture_ratio(cloud: &Cloud, h: f32) -> f64 {
    let (lo, hi) = cloud.bounds().unwrap();
    let ppm = 2.0 / h;
    let cut = 0.5 * (lo[0] + hi[0]) + 0.013 * h;
    let slab: Vec<u32> = (0..cloud.len() as u32)
        .filter(|&i| (cut - h..=cut + 8.0 * h).contains(&cloud.positions[i as usize][0]))
        .collect();
    let inner = |camera: &Camera, margin: f32| {
        let a = camera.project(camera.to_camera([cut, lo[1] + margin, lo[2] + margin]));
        let b = camera.project(camera.to_camera([cut, hi[1] - margin, hi[2] - margin]));
        let (x0, x1) = (a[0].min(b[0]), a[0].max(b[0]));
        let (y0, y1) = (a[1].min(b[1]), a[1].max(b[1]));
        move |x: u32, y: u32| (x0..x1).contains(&(x as f32 + 0.5)) && (y0..y1).contains(&(y as f32 + 0.5))
    };
    let slice = Camera::ortho_slice(Axis::X, cut, true, lo, hi, ppm).unwrap();
    let cut_image = rasterize_only(cloud, &slice, &RenderOptions::default(), Some(&slab));
    let interior = laplacian_variance(&cut_image, &inner(&slice, 2.0 * h));
    let face = Camera::ortho_slice(Axis::X, hi[0] + h, false, lo, hi, ppm).unwrap();
    let face_image = rasterize(cloud, &face, &RenderOptions::default());
    let surface = laplacian_variance(&face_image, &inner(&face, 2.0 * h));
    eprintln!("texture measure: cut {interior:.3e}, surface {surface:.3e}, ratio {:.3}", interior / surface);
    interior / surface
}

/// Each built-in inpainter on a cut slice, by the variance of the Laplacian against the
/// surface's: `exemplar` (from the surface colours and from a texture image) and the procedural
/// recipe give a textured cut, `propagate` the smooth blend it is meant to be.
#[test]
fn cut_slices_are_textured_by_the_exemplar_and_procedural_inpainters_and_smooth_by_propagate() {
    let h = 0.05;
    let image = common::real_fixtures().join("gltf/BoxTextured-external/CesiumLogoFlat.png");
    let mut ratios = Vec::new();
    for method in [
        "exemplar".to_string(),
        format!("exemplar:{}", image.display()),
        "procedural:watermelon".into(),
        "propagate".into(),
    ] {
        let mut cloud = filled_box_at(h, 0.4 * h);
        let mut painter = inpainter_from_method(&method, 5, &cloud).unwrap();
        let opts = TextureOptions { resolution: 64, max_iterations: 2, ..quick() };
        texture_interior(&mut cloud, painter.as_mut(), &opts).unwrap();
        let ratio = cut_texture_ratio(&cloud, h);
        eprintln!("{method}: cut/surface Laplacian variance {ratio:.3}");
        ratios.push((method, ratio));
    }
    // Measured (2026-12-15): exemplar 0.093, exemplar:image 0.190, procedural:watermelon 0.074,
    // propagate 0.004. The surface is sampled 2.5× finer than the interior, so even a perfect
    // interior texture measures below it; the textured cuts carry 17–43× propagate's.
    let propagate = ratios[3].1;
    for (method, ratio) in &ratios[..3] {
        assert!(*ratio > 0.05 && *ratio > 10.0 * propagate, "{method}: ratio {ratio}, propagate {propagate}");
    }
    assert!(propagate < 0.01, "propagate's cut is not smooth: {propagate}");
}
