//! Interior texture end to end on the real BoxTextured fixture: fill, then the three inpainters.

mod common;

use splatbake::gaussians::sh::C0;
use splatbake::gaussians::Cloud;
use splatbake::prepare::fill::{append_interior, mesh_interior_points};
use splatbake::prepare::mesh::{load_gltf, sample::sample_surface, sample::SurfaceOptions};
use splatbake::prepare::texture::{inpainter_from_method, procedural, texture_interior, Recipe, TextureOptions};

fn filled_box(surface_color: Option<[f32; 3]>) -> Cloud {
    let mesh = load_gltf(&common::real_fixtures().join("gltf/BoxTextured.glb")).unwrap();
    let (mut cloud, _) = sample_surface(&mesh, &SurfaceOptions::with_spacing(0.04)).unwrap();
    if let Some(c) = surface_color {
        cloud.sh_dc.iter_mut().for_each(|dc| *dc = c.map(|v| (v - 0.5) / C0));
    }
    let h = 0.1;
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
    TextureOptions { resolution: 32, max_iterations: 3, steps: 3, verbose: true, ..TextureOptions::default() }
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
    let mut painter = inpainter_from_method("procedural:watermelon", 3, bounds).unwrap();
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
    assert!(err < 0.8 * flat, "mean colour error vs the recipe {err}, a flat colour gives {flat}");
    // Red flesh appears (the box's corners lie in the recipe's pale rind band).
    assert!(colors.iter().filter(|(_, c)| c[0] > 0.5 && c[1] < 0.3).count() > colors.len() / 10);
}

#[test]
fn propagate_diffuses_the_surface_colour_inward() {
    let mut cloud = filled_box(Some([0.1, 0.6, 0.2]));
    let bounds = cloud.bounds().unwrap();
    let mut painter = inpainter_from_method("propagate", 0, bounds).unwrap();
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
    let bounds = cloud.bounds().unwrap();
    let method = format!("external:{} {}", py.display(), script.display());
    let mut painter = inpainter_from_method(&method, 0, bounds).unwrap();
    let opts = TextureOptions { max_iterations: 1, ..quick() };
    texture_interior(&mut cloud, painter.as_mut(), &opts).unwrap();
    let colors = interior_colors(&cloud);
    let mean: [f32; 3] = std::array::from_fn(|k| colors.iter().map(|(_, c)| c[k]).sum::<f32>() / colors.len() as f32);
    assert!((mean[0] - 0.7).abs() < 0.15 && (mean[1] - 0.3).abs() < 0.15, "mean interior colour {mean:?}");

    // A failing command is an error naming the inpainter, not a panic.
    let mut broken = inpainter_from_method("external:false", 0, bounds).unwrap();
    let err = texture_interior(&mut cloud, broken.as_mut(), &opts).unwrap_err().to_string();
    assert!(err.contains("external:false"), "{err}");
    assert!(inpainter_from_method("procedural:pizza", 0, bounds).is_err());
}
