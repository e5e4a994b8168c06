//! Render and relight checks: the tiled rasteriser against a brute-force evaluator, gradients
//! against finite differences, PCA normals against analytic ones, eq. 12 against its analytic
//! value, and a shadow of the expected depth.

use nalgebra::{Matrix2, Matrix3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use splatbake::cache::images as image_files;
use splatbake::gaussians::{color, sh, Cloud};
use splatbake::render::normals::{estimate_normals_with, Facing, NormalOptions};
use splatbake::render::relight::{light_visibility, relight_with, RelightOptions, ShadowOptions};
use splatbake::render::{
    images, rasterize, rasterize_and_backward, rasterize_backward, rasterize_backward_only, rasterize_only, Camera,
    Image, Projection, RenderOptions,
};
use splatbake::scene::Light;

fn push(cloud: &mut Cloud, p: [f32; 3], s: [f32; 3], q: [f32; 4], o: f32, dc: [f32; 3]) {
    cloud.positions.push(p);
    cloud.scales.push(s);
    cloud.rotations.push(q);
    cloud.opacities.push(o);
    cloud.sh_dc.push(dc);
    cloud.material_ids.push(0);
    cloud.interior.push(false);
}

fn random_cloud(n: usize, degree: u8, seed: u64) -> Cloud {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut cloud = Cloud::with_capacity(n, degree);
    for _ in 0..n {
        let p = [rng.random_range(-0.8..0.8), rng.random_range(-0.6..0.6), rng.random_range(-0.5..0.5)];
        let s = [rng.random_range(0.01..0.12), rng.random_range(0.01..0.12), rng.random_range(0.005..0.08)];
        let q = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ];
        let dc = [rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5)];
        push(&mut cloud, p, s, q, rng.random_range(0.05..1.0), dc);
        for _ in 0..cloud.sh_rest_per_channel() * 3 {
            cloud.sh_rest.push(rng.random_range(-0.3..0.3));
        }
    }
    cloud.validate().unwrap();
    cloud
}

/// Every Gaussian at every pixel, global depth order, f64, written from the 3DGS equations
/// with nalgebra (independent of the tiled code): Σ' = J W Σ Wᵀ Jᵀ + 0.3 I.
fn brute_force(cloud: &Cloud, cam: &Camera, bg: [f32; 3]) -> Vec<[f64; 4]> {
    brute_force_masked(cloud, cloud, cam, bg)
}

/// The brute-force image of `values`, with the discrete choices (which contributions pass the
/// 1/255 cut-off, where compositing stops, which colours clamp at 0) taken from `decide`; with
/// `decide` fixed the image is smooth in `values`, the derivative the backward pass computes.
fn brute_force_masked(values: &Cloud, decide: &Cloud, cam: &Camera, bg: [f32; 3]) -> Vec<[f64; 4]> {
    let a = project_brute(values, cam);
    let b = project_brute(decide, cam);
    composite_brute(&a, &b, cam, bg)
}

struct G {
    depth: f64,
    mean: Vector2<f64>,
    inv: Matrix2<f64>,
    opacity: f64,
    color: [f64; 3],
}

fn project_brute(cloud: &Cloud, cam: &Camera) -> Vec<G> {
    let w = Matrix3::from_fn(|i, j| cam.rotation[i][j] as f64);
    let c = Vector3::from(cam.position.map(|x| x as f64));
    let (cx, cy) = (cam.width as f64 / 2.0, cam.height as f64 / 2.0);
    let mut gs = Vec::new();
    for i in 0..cloud.len() {
        let p = Vector3::from(cloud.positions[i].map(|x| x as f64));
        let t = w * (p - c);
        if t.z <= cam.near as f64 {
            continue;
        }
        let q = cloud.rotations[i].map(|x| x as f64);
        let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])).to_rotation_matrix();
        let s = Matrix3::from_diagonal(&Vector3::from(cloud.scales[i].map(|x| x as f64)));
        let sigma = r.matrix() * s * s * r.matrix().transpose();
        let (j, mean) = match cam.projection {
            Projection::Perspective { fx, fy } => {
                let (fx, fy) = (fx as f64, fy as f64);
                let j = nalgebra::Matrix2x3::new(
                    fx / t.z,
                    0.0,
                    -fx * t.x / (t.z * t.z),
                    0.0,
                    fy / t.z,
                    -fy * t.y / (t.z * t.z),
                );
                (j, Vector2::new(fx * t.x / t.z + cx, fy * t.y / t.z + cy))
            }
            Projection::Orthographic { pixels_per_metre } => {
                let k = pixels_per_metre as f64;
                (nalgebra::Matrix2x3::new(k, 0.0, 0.0, 0.0, k, 0.0), Vector2::new(k * t.x + cx, k * t.y + cy))
            }
        };
        let cov = j * w * sigma * w.transpose() * j.transpose() + Matrix2::identity() * 0.3;
        let dir = if matches!(cam.projection, Projection::Perspective { .. }) {
            (p - c).normalize()
        } else {
            w.row(2).transpose()
        };
        let col = sh::evaluate(
            cloud.sh_degree,
            cloud.sh_dc[i],
            cloud.sh_rest_of(i),
            [dir.x as f32, dir.y as f32, dir.z as f32],
        );
        gs.push(G {
            depth: t.z,
            mean,
            inv: cov.try_inverse().unwrap(),
            opacity: cloud.opacities[i] as f64,
            color: col.map(|x| x as f64),
        });
    }
    gs
}

fn composite_brute(values: &[G], decide: &[G], cam: &Camera, bg: [f32; 3]) -> Vec<[f64; 4]> {
    let mut order: Vec<usize> = (0..decide.len()).collect();
    order.sort_by(|&a, &b| decide[a].depth.total_cmp(&decide[b].depth));
    let alpha_of = |g: &G, px: Vector2<f64>| {
        let d = px - g.mean;
        (g.opacity * (-0.5 * (d.transpose() * g.inv * d)[0]).exp()).min(0.99)
    };
    let mut out = Vec::new();
    for y in 0..cam.height {
        for x in 0..cam.width {
            let px = Vector2::new(x as f64 + 0.5, y as f64 + 0.5);
            let mut t = 1.0;
            let mut col = [0.0f64; 3];
            let mut t_decide = 1.0;
            for &i in &order {
                let alpha_d = alpha_of(&decide[i], px);
                if alpha_d < 1.0 / 255.0 {
                    continue;
                }
                if t_decide * (1.0 - alpha_d) < 1e-4 {
                    break;
                }
                t_decide *= 1.0 - alpha_d;
                let g = &values[i];
                let alpha = alpha_of(g, px);
                for k in 0..3 {
                    if decide[i].color[k] > 0.0 {
                        col[k] += g.color[k] * alpha * t;
                    }
                }
                t *= 1.0 - alpha;
            }
            out.push([col[0] + t * bg[0] as f64, col[1] + t * bg[1] as f64, col[2] + t * bg[2] as f64, 1.0 - t]);
        }
    }
    out
}

fn compare(image: &Image, reference: &[[f64; 4]]) -> (f64, f64) {
    let mut max = 0.0f64;
    let mut sum = 0.0;
    for (a, b) in image.pixels.iter().zip(reference) {
        for k in 0..4 {
            let e = (a[k] as f64 - b[k]).abs();
            max = max.max(e);
            sum += e;
        }
    }
    (max, sum / (4.0 * reference.len() as f64))
}

#[test]
fn tiled_rasteriser_matches_brute_force() {
    let cloud = random_cloud(400, 3, 7);
    let bg = [0.1, 0.2, 0.3];
    let persp = Camera::perspective([0.3, -3.0, 0.8], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 45.0, 203, 157).unwrap();
    let ortho = Camera::orthographic([2.0, 2.0, 2.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 2.2, 160, 120).unwrap();
    for cam in [persp, ortho] {
        let image = rasterize(&cloud, &cam, &RenderOptions { background: bg, ..Default::default() });
        let (max, mean) = compare(&image, &brute_force(&cloud, &cam, bg));
        // Differences are f32 round-off only; the tile bounds are exact for MIN_ALPHA.
        assert!(max < 2e-3 && mean < 1e-4, "{:?}: max {max:e}, mean {mean:e}", cam.projection);
        let covered = image.pixels.iter().filter(|p| p[3] > 0.5).count();
        assert!(covered > image.pixels.len() / 10, "the scene should cover the image ({covered} px)");
    }
}

#[test]
fn slice_view_shows_only_what_lies_behind_the_cut() {
    // Two sheets of Gaussians: red at x = −0.5, green at x = +0.5; a cut at x = 0 looking +X sees green only.
    let mut cloud = Cloud::with_capacity(0, 0);
    for (x, dc) in [(-0.5, [2.0, -2.0, -2.0]), (0.5, [-2.0, 2.0, -2.0])] {
        for iy in 0..20 {
            for iz in 0..20 {
                let (y, z) = (-0.5 + iy as f32 * 0.05, -0.5 + iz as f32 * 0.05);
                push(&mut cloud, [x, y, z], [0.005, 0.04, 0.04], [1.0, 0.0, 0.0, 0.0], 0.9, dc);
            }
        }
    }
    let cam = splatbake::render::Camera::ortho_slice(splatbake::render::Axis::X, 0.0, true, [-1.0; 3], [1.0; 3], 40.0)
        .unwrap();
    let image = rasterize(&cloud, &cam, &RenderOptions::default());
    let centre = image.get(cam.width / 2, cam.height / 2);
    assert!(centre[1] > 0.8 && centre[0] < 0.05, "centre pixel {centre:?}");
}

#[test]
fn backward_matches_finite_differences() {
    let mut cloud = random_cloud(40, 2, 11);
    for o in &mut cloud.opacities {
        *o = o.clamp(0.15, 0.7);
    }
    let cam = Camera::perspective([0.0, -3.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 40.0, 72, 56).unwrap();
    let opts = RenderOptions { background: [0.2, 0.1, 0.4], ..Default::default() };
    let mut rng = Pcg64::seed_from_u64(3);
    let weights: Vec<[f32; 4]> = (0..72 * 56).map(|_| [0; 4].map(|_: i32| rng.random_range(-1.0..1.0f32))).collect();
    let loss = |c: &Cloud| -> f64 {
        let img = brute_force_masked(c, &cloud, &cam, opts.background);
        img.iter().zip(&weights).map(|(p, w)| (0..4).map(|k| p[k] * w[k] as f64).sum::<f64>()).sum()
    };
    let (d_op, d_dc) = rasterize_backward(&cloud, &cam, &opts, &weights).unwrap();
    let scale = d_op.iter().chain(d_dc.iter().flatten()).fold(0.0f32, |m, g| m.max(g.abs()));
    assert!(scale > 1.0, "gradients should not vanish ({scale})");
    let h = 1e-3;
    let mut checked = 0;
    for i in 0..cloud.len() {
        let mut plus = cloud.clone();
        let mut minus = cloud.clone();
        plus.opacities[i] += h;
        minus.opacities[i] -= h;
        let fd = (loss(&plus) - loss(&minus)) / (2.0 * h as f64);
        let tol = 0.01 * (d_op[i].abs() as f64) + 2e-3 * scale as f64;
        assert!((fd - d_op[i] as f64).abs() < tol, "d_opacity[{i}]: analytic {} vs fd {fd}", d_op[i]);
        for ch in 0..3 {
            let mut plus = cloud.clone();
            let mut minus = cloud.clone();
            plus.sh_dc[i][ch] += h;
            minus.sh_dc[i][ch] -= h;
            let fd = (loss(&plus) - loss(&minus)) / (2.0 * h as f64);
            let g = d_dc[i][ch] as f64;
            assert!((fd - g).abs() < 0.01 * g.abs() + 2e-3 * scale as f64, "d_dc[{i}][{ch}]: analytic {g} vs fd {fd}");
        }
        checked += 1;
    }
    assert_eq!(checked, 40);
    assert!(rasterize_backward(&cloud, &cam, &opts, &weights[1..]).is_err());
}

/// The one-projection forward+backward equals the separate passes bit for bit; with a pixel mask
/// it composites only the masked pixels (the rest stay zero) and their gradients are unchanged;
/// a subset renders like a cloud of just those Gaussians.
#[test]
fn combined_masked_and_subset_passes_match_the_separate_ones() {
    let cloud = random_cloud(60, 1, 5);
    let cam = Camera::perspective([0.0, -3.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 40.0, 64, 48).unwrap();
    let opts = RenderOptions { background: [0.1, 0.2, 0.3], ..Default::default() };
    let mut rng = Pcg64::seed_from_u64(9);
    let weights: Vec<[f32; 4]> = (0..64 * 48).map(|_| [0; 4].map(|_: i32| rng.random_range(-1.0..1.0f32))).collect();
    let image = rasterize(&cloud, &cam, &opts);
    let (d_op, d_dc) = rasterize_backward(&cloud, &cam, &opts, &weights).unwrap();
    let both = rasterize_and_backward(&cloud, &cam, &opts, None, None, |_| weights.clone()).unwrap();
    assert_eq!(both.image.pixels, image.pixels);
    assert_eq!((both.d_opacity, both.d_dc), (d_op, d_dc));
    // Masked: a checkerboard of 8×8 blocks (whole tiles and parts of tiles left out).
    let mask: Vec<bool> = (0..64 * 48).map(|i| ((i % 64) / 8 + (i / 64) / 8) % 2 == 0).collect();
    let masked_weights: Vec<[f32; 4]> =
        weights.iter().zip(&mask).map(|(w, &m)| if m { *w } else { [0.0; 4] }).collect();
    let masked = rasterize_and_backward(&cloud, &cam, &opts, None, Some(&mask), |_| masked_weights.clone()).unwrap();
    for (i, (&m, p)) in mask.iter().zip(&masked.image.pixels).enumerate() {
        assert_eq!(*p, if m { image.pixels[i] } else { [0.0; 4] });
    }
    let (d_op, d_dc) = rasterize_backward(&cloud, &cam, &opts, &masked_weights).unwrap();
    assert_eq!((masked.d_opacity, masked.d_dc), (d_op, d_dc));
    // A subset renders as the cloud of only those Gaussians; the others get no gradient.
    let only: Vec<u32> = (0..60).filter(|i| i % 3 != 0).collect();
    let mut sub = Cloud::with_capacity(only.len(), cloud.sh_degree);
    only.iter().for_each(|&i| sub.push_from(&cloud, i as usize));
    assert_eq!(rasterize_only(&cloud, &cam, &opts, Some(&only)).pixels, rasterize(&sub, &cam, &opts).pixels);
    let (d_op, _) = rasterize_backward_only(&cloud, &cam, &opts, &weights, Some(&only)).unwrap();
    let (d_sub, _) = rasterize_backward(&sub, &cam, &opts, &weights).unwrap();
    for (k, &i) in only.iter().enumerate() {
        assert_eq!(d_op[i as usize], d_sub[k]);
    }
    assert!((0..60).filter(|i| i % 3 == 0).all(|i| d_op[i] == 0.0));
}

fn angle_deg(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0);
    d.acos().to_degrees()
}

fn sphere_shell(n: usize, radius: f32, scale: f32) -> Cloud {
    let mut cloud = Cloud::with_capacity(n, 0);
    for i in 0..n {
        let z = 1.0 - (2.0 * i as f32 + 1.0) / n as f32;
        let r = (1.0 - z * z).sqrt();
        let phi = i as f32 * std::f32::consts::PI * (3.0 - 5f32.sqrt());
        let p = [radius * r * phi.cos(), radius * r * phi.sin(), radius * z];
        push(&mut cloud, p, [scale; 3], [1.0, 0.0, 0.0, 0.0], 0.95, [0.5, 0.1, -0.5]);
    }
    cloud
}

#[test]
fn sphere_normals_within_five_degrees() {
    let cloud = sphere_shell(6000, 0.5, 0.01);
    let est = estimate_normals_with(&cloud, &NormalOptions::default());
    let worst =
        cloud.positions.iter().zip(&est.normals).map(|(p, n)| angle_deg(*n, p.map(|x| x / 0.5))).fold(0.0f32, f32::max);
    assert!(worst < 5.0, "worst sphere normal error {worst}°");
    assert!(est.warning.is_none());
}

#[test]
fn filled_cube_normals_within_five_degrees_away_from_edges() {
    // A filled cube (interior too): orientation must come from the density gradient.
    let mut cloud = Cloud::with_capacity(0, 0);
    let m = 24;
    let h = 1.0 / m as f32;
    for i in 0..=m {
        for j in 0..=m {
            for k in 0..=m {
                let p = [i as f32 * h - 0.5, j as f32 * h - 0.5, k as f32 * h - 0.5];
                push(&mut cloud, p, [0.3 * h; 3], [1.0, 0.0, 0.0, 0.0], 0.9, [0.0; 3]);
            }
        }
    }
    let est = estimate_normals_with(&cloud, &NormalOptions::default());
    let mut checked = 0;
    for (p, n) in cloud.positions.iter().zip(&est.normals) {
        let a = p.map(f32::abs);
        let face = (0..3).filter(|&d| a[d] > 0.5 - 1e-4).collect::<Vec<_>>();
        // Faces only, at least 3 spacings from any edge (PCA blends across an edge).
        if face.len() != 1 || (0..3).any(|d| d != face[0] && a[d] > 0.5 - 3.0 * h) {
            continue;
        }
        let mut truth = [0.0; 3];
        truth[face[0]] = p[face[0]].signum();
        let err = angle_deg(*n, truth);
        assert!(err < 5.0, "cube normal at {p:?} is {n:?} ({err}°)");
        checked += 1;
    }
    assert!(checked > 1000, "{checked}");
}

/// Flat discs tangent to a sphere (twisted at random about their axis) among round Gaussians:
/// with a viewer, a disc's normal is its shortest axis, ±radial, facing the eye (the analytic
/// answer); the round ones keep PCA normals within 5° of outward. Without a viewer all are PCA.
#[test]
fn flat_gaussians_take_their_shortest_axis_facing_the_viewer() {
    let mut rng = Pcg64::seed_from_u64(5);
    let shell = sphere_shell(6000, 0.5, 0.01);
    let mut cloud = Cloud::with_capacity(0, 0);
    for (i, p) in shell.positions.iter().enumerate() {
        let radial = Vector3::from(*p).normalize();
        let (scale, q) = if i % 3 == 0 {
            ([0.01; 3], [1.0, 0.0, 0.0, 0.0])
        } else {
            let twist =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(0.0..std::f32::consts::TAU));
            let tilt =
                UnitQuaternion::rotation_between(&Vector3::z(), &radial).unwrap_or_else(UnitQuaternion::identity);
            let r = tilt * twist;
            // The shortest scale on local z; the axes of the other two in either order.
            let s = if i % 2 == 0 { [0.012, 0.008, 0.001] } else { [0.006, 0.011, 0.0012] };
            (s, [r.w, r.i, r.j, r.k])
        };
        push(&mut cloud, *p, scale, q, 0.9, [0.0; 3]);
    }
    let eye = [0.3, -3.0, 0.8];
    let opts = NormalOptions { facing: Some(Facing::Point(eye)), ..NormalOptions::default() };
    let est = estimate_normals_with(&cloud, &opts);
    assert_eq!(est.flat, 4000);
    for (i, (p, n)) in cloud.positions.iter().zip(&est.normals).enumerate() {
        let radial = p.map(|x| x / 0.5);
        if i % 3 == 0 {
            assert!(angle_deg(*n, radial) < 5.0, "round Gaussian {i}: {n:?} vs {radial:?}");
            continue;
        }
        let to_eye = Vector3::from(eye) - Vector3::from(*p);
        let want = if Vector3::from(radial).dot(&to_eye) >= 0.0 { radial } else { radial.map(|x| -x) };
        assert!(angle_deg(*n, want) < 0.05, "flat Gaussian {i}: {n:?} vs {want:?}");
    }
    // An orthographic viewer looking along +y: the discs face -y.
    let along = NormalOptions { facing: Some(Facing::Along([0.0, 1.0, 0.0])), ..NormalOptions::default() };
    let est = estimate_normals_with(&cloud, &along);
    assert!(est.normals.iter().enumerate().filter(|(i, _)| i % 3 != 0).all(|(_, n)| n[1] <= 0.0));
    // No viewer (or no flat ratio): every normal is a PCA one, outward.
    for opts in [NormalOptions::default(), NormalOptions { flat_ratio: 0.0, ..opts }] {
        let est = estimate_normals_with(&cloud, &opts);
        assert_eq!(est.flat, 0);
        let worst = cloud.positions.iter().zip(&est.normals).map(|(p, n)| angle_deg(*n, p.map(|x| x / 0.5)));
        assert!(worst.fold(0.0f32, f32::max) < 5.0);
    }
}

#[test]
fn large_gaussians_warn_and_isolated_ones_fall_back() {
    let mut cloud = sphere_shell(2000, 0.5, 0.2);
    // One far-away Gaussian, flat along Y: its normal is its shortest axis.
    push(&mut cloud, [5.0, 0.0, 0.0], [0.1, 0.001, 0.1], [1.0, 0.0, 0.0, 0.0], 0.9, [0.0; 3]);
    let est = estimate_normals_with(&cloud, &NormalOptions::default());
    assert!(est.warning.is_some(), "scale 0.2 on ~0.02 spacing must warn");
    assert!(est.fallbacks >= 1);
    let last = est.normals[cloud.len() - 1];
    assert!(last[1].abs() > 0.999, "{last:?}");
}

/// Eq. 12 written out for one Gaussian and one point light without shadows.
#[allow(clippy::too_many_arguments)] // eq. 12 has this many inputs
fn eq12(
    c0: [f32; 3],
    ia: [f32; 3],
    il: [f32; 3],
    n: [f32; 3],
    p: [f32; 3],
    light: [f32; 3],
    eye: [f32; 3],
    shin: f32,
) -> [f32; 3] {
    let n = Vector3::from(n).normalize();
    let p = Vector3::from(p);
    let to_l = Vector3::from(light) - p;
    let r2 = to_l.norm_squared();
    let l = to_l.normalize();
    let v = (Vector3::from(eye) - p).normalize();
    let h = (l + v).normalize();
    let d = n.dot(&l).max(0.0);
    let s = n.dot(&h).max(0.0).powf(shin);
    [0, 1, 2].map(|k| c0[k] * ia[k] + c0[k] * il[k] * (d + s) / r2)
}

#[test]
fn lit_sphere_matches_eq12() {
    let cloud = sphere_shell(3000, 0.5, 0.01);
    let exact: Vec<[f32; 3]> = cloud.positions.iter().map(|p| p.map(|x| x / 0.5)).collect();
    let light_pos = [1.5, -1.0, 2.0];
    let lights = [Light::Point { position: light_pos, color: [1.0, 0.9, 0.8], intensity: 4.0, shadows: false }];
    let eye = [0.0, -3.0, 0.5];
    let ia = [0.1, 0.1, 0.12];
    let shin = [20.0];
    let no_shadow = RelightOptions { disable_shadows: true, ..Default::default() };
    let c0 = 0.5 + sh::C0 * 0.5;
    // Eq. 12 in linear light: c0 is the display-referred SH colour decoded from sRGB.
    let base = [c0, 0.5 + sh::C0 * 0.1, 0.5 - sh::C0 * 0.5].map(color::srgb_to_linear);
    let il = [4.0, 3.6, 3.2];
    let lit = relight_with(&cloud, &exact, &lights, ia, eye, &shin, &no_shadow).unwrap();
    for (i, c) in lit.iter().enumerate() {
        let want = eq12(base, ia, il, exact[i], cloud.positions[i], light_pos, eye, 20.0);
        for k in 0..3 {
            assert!((c[k] - want[k]).abs() < 1e-4 * want[k].max(1.0), "{i}: {c:?} vs {want:?}");
        }
    }
    // With estimated normals the shading stays close to the analytic sphere's.
    let est = estimate_normals_with(&cloud, &NormalOptions::default()).normals;
    let lit_est = relight_with(&cloud, &est, &lights, ia, eye, &shin, &no_shadow).unwrap();
    let mean_err: f32 = lit_est.iter().zip(&lit).map(|(a, b)| (a[0] - b[0]).abs()).sum::<f32>() / lit.len() as f32;
    assert!(mean_err < 0.02, "mean shading error with PCA normals {mean_err}");
    // With shadows on, the lit hemisphere does not shadow itself.
    let vis = light_visibility(&cloud, &lights[0], &ShadowOptions::default()).unwrap();
    let facing: Vec<f32> = (0..cloud.len())
        .filter(|&i| {
            let l = Vector3::from(light_pos) - Vector3::from(cloud.positions[i]);
            Vector3::from(exact[i]).dot(&l.normalize()) > 0.3
        })
        .map(|i| vis[i])
        .collect();
    let mean_vis = facing.iter().sum::<f32>() / facing.len() as f32;
    assert!(mean_vis > 0.95, "self-shadowing on the lit side: mean T {mean_vis}");
}

#[test]
fn occluder_casts_a_shadow_of_the_expected_depth() {
    // A ground sheet at z = 0 and an opaque block hovering at z ∈ [0.3, 0.5] over x,y ∈ [-0.1, 0.1];
    // light along (1, 0, -1): the shadow falls around x = +0.4.
    let mut cloud = Cloud::with_capacity(0, 0);
    let g = 0.02;
    for i in 0..=80 {
        for j in 0..=80 {
            let p = [-0.8 + i as f32 * g, -0.8 + j as f32 * g, 0.0];
            push(&mut cloud, p, [0.6 * g, 0.6 * g, 0.002], [1.0, 0.0, 0.0, 0.0], 0.95, [0.4, 0.4, 0.4]);
        }
    }
    for i in 0..=10 {
        for j in 0..=10 {
            for k in 0..=10 {
                let p = [-0.1 + i as f32 * g, -0.1 + j as f32 * g, 0.3 + k as f32 * g];
                push(&mut cloud, p, [0.6 * g; 3], [1.0, 0.0, 0.0, 0.0], 0.95, [0.4, 0.4, 0.4]);
            }
        }
    }
    let lights = [Light::Directional { direction: [1.0, 0.0, -1.0], color: [1.0; 3], intensity: 1.0, shadows: true }];
    let normals: Vec<[f32; 3]> = vec![[0.0, 0.0, 1.0]; cloud.len()];
    let ia = [0.2; 3];
    let eye = [0.0, 0.0, 5.0];
    let colors = relight_with(&cloud, &normals, &lights, ia, eye, &[32.0], &RelightOptions::default()).unwrap();
    let cam = Camera::orthographic(eye, [0.0; 3], [0.0, 1.0, 0.0], 1.6, 160, 160).unwrap();
    let image = rasterize(&cloud, &cam, &RenderOptions { colors: Some(&colors), ..Default::default() });
    let to_px = |x: f32, y: f32| cam.project(cam.to_camera([x, y, 0.0]));
    let at = |x: f32, y: f32| {
        let p = to_px(x, y);
        image.get(p[0] as u32, p[1] as u32)[0]
    };
    // Eq. 12 on the ground (n = +Z): lit = c0 (Ia + D + S), shadowed = c0 Ia.
    let l = Vector3::new(-1.0f32, 0.0, 1.0).normalize();
    let lit_factor = |x: f32, y: f32| {
        let v = (Vector3::from(eye) - Vector3::new(x, y, 0.0)).normalize();
        let h = (l + v).normalize();
        0.2 + l.z + h.z.max(0.0).powf(32.0)
    };
    let c0 = at(-0.5, 0.5) / lit_factor(-0.5, 0.5);
    let shadowed = at(0.4, 0.0);
    let ratio = shadowed / at(-0.5, 0.5);
    let expected = 0.2 / lit_factor(-0.5, 0.5);
    assert!((ratio - expected).abs() < 0.05 * expected + 0.01, "shadow ratio {ratio}, eq. 12 expects {expected}");
    // Beside the shadow (the block is 0.2 m wide along y) the ground is lit as eq. 12 says.
    for (x, y) in [(0.4, 0.3), (0.4, -0.3), (-0.4, 0.0), (0.7, 0.0)] {
        let want = c0 * lit_factor(x, y);
        let got = at(x, y);
        assert!((got - want).abs() < 0.03 * want, "ground at ({x}, {y}): {got}, eq. 12 gives {want}");
    }
    let out = std::env::var_os("SPLATBAKE_RENDER_PNG_DIR");
    if let Some(dir) = out {
        image_files::write_png(&std::path::Path::new(&dir).join("shadow.png"), &image).unwrap();
    }
}

#[test]
fn png_and_exr_round_trip() {
    let cloud = sphere_shell(1500, 0.5, 0.03);
    let cam = Camera::perspective([0.0, -2.5, 0.0], [0.0; 3], [0.0, 0.0, 1.0], 40.0, 96, 64).unwrap();
    let image = rasterize(&cloud, &cam, &RenderOptions { background: [0.05; 3], ..Default::default() });
    let dir = tempfile::tempdir().unwrap();
    let png = splatbake::cache::frame_path(dir.path(), 3, "png");
    let exr = splatbake::cache::frame_path(dir.path(), 3, "exr");
    image_files::write_png(&png, &image).unwrap();
    image_files::write_exr(&exr, &image).unwrap();
    assert!(png.ends_with("frame_0003.png"));
    let decoded = image::open(&png).unwrap().to_rgb8();
    assert_eq!(decoded.dimensions(), (96, 64));
    let centre = image.get(48, 32);
    let px = decoded.get_pixel(48, 32);
    // Frames are display-referred: the PNG stores them as they are (straight alpha), no second encode.
    assert!((px[0] as f32 / 255.0 - centre[0] / centre[3]).abs() < 1.0 / 255.0);
    let read = exr::prelude::read_first_rgba_layer_from_file(
        &exr,
        |res, _| vec![[0.0f32; 4]; res.width() * res.height()],
        |buf, pos, (r, g, b, a): (f32, f32, f32, f32)| buf[pos.y() * 96 + pos.x()] = [r, g, b, a],
    )
    .unwrap();
    // EXRs are scene-linear: un-premultiplied, decoded from sRGB, premultiplied again.
    assert_eq!(read.layer_data.channel_data.pixels, images::to_scene_linear(&image).pixels);
    let lin = read.layer_data.channel_data.pixels[32 * 96 + 48];
    assert!((lin[0] / lin[3] - color::srgb_to_linear(centre[0] / centre[3])).abs() < 1e-5);
    // A missing folder is an error naming the file, and nothing is left behind.
    let bad = dir.path().join("missing/frame.png");
    let err = image_files::write_png(&bad, &image).unwrap_err().to_string();
    assert!(err.contains("missing"), "{err}");
}

#[test]
fn relit_cloud_reproduces_colours() {
    let cloud = random_cloud(50, 3, 5);
    let colors: Vec<[f32; 3]> = (0..50).map(|i| [i as f32 / 50.0, 0.5, 1.0 - i as f32 / 100.0]).collect();
    let relit = images::relit_cloud(&cloud, &colors).unwrap();
    relit.validate().unwrap();
    assert_eq!(relit.sh_degree, 0);
    for (i, c) in colors.iter().enumerate() {
        let got = sh::evaluate(0, relit.sh_dc[i], &[], [0.0, 0.0, 1.0]);
        assert!((0..3).all(|k| (got[k] - c[k]).abs() < 1e-5));
    }
}

mod common;

#[test]
fn render_subcommand_writes_relit_sequences_that_clients_open() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    std::fs::create_dir_all(&cache).unwrap();
    for f in 0..2u32 {
        let mut cloud = sphere_shell(3000, 0.5, 0.02);
        for p in &mut cloud.positions {
            p[0] += 0.3 * f as f32;
        }
        splatbake::formats::write_cloud(&cache.join(format!("frame_{f:04}.ply")), &cloud).unwrap();
    }
    let scene = dir.path().join("scene.toml");
    std::fs::write(
        &scene,
        "ambient = [0.15, 0.15, 0.15]\n\
         [[materials]]\nname = \"jelly\"\nmodel = \"fixed_corotated\"\nE = 1e4\nnu = 0.3\nrho = 1000\nshininess = 16\n\
         [[lights]]\nkind = \"point\"\nposition = [2.0, -2.0, 2.0]\nintensity = 10.0\n\
         [camera]\nposition = [0.2, -3.0, 0.6]\nlook_at = [0.2, 0.0, 0.0]\nwidth = 160\nheight = 120\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let status = common::splatbake()
        .args(["--progress", "none", "render"])
        .arg(&cache)
        .arg("--scene")
        .arg(&scene)
        .args(["--lights", "dir:-1,0,-0.3:0.3,0.3,1:0.5", "--exr", "--relit-ply", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    for f in 0..2 {
        for name in [format!("frame_{f:04}.png"), format!("frame_{f:04}.exr"), format!("relit/frame_{f:04}.ply")] {
            assert!(out.join(&name).is_file(), "{name} missing");
        }
    }
    let relit = splatbake::formats::read_cloud(&out.join("relit/frame_0001.ply")).unwrap();
    assert_eq!((relit.len(), relit.sh_degree), (3000, 0));
    let f0 = image::open(out.join("frame_0000.png")).unwrap().to_rgb8();
    let f1 = image::open(out.join("frame_0001.png")).unwrap().to_rgb8();
    assert_eq!(f0.dimensions(), (160, 120));
    assert_ne!(f0, f1, "the sphere moves between frames");
    // The real clients: OpenCV reads the PNG and the EXR (linear float RGBA).
    if let Some(py) = common::python_with(&["cv2", "numpy"]) {
        let script = "import os, sys\nos.environ['OPENCV_IO_ENABLE_OPENEXR'] = '1'\nimport cv2\n\
            png = cv2.imread(sys.argv[1], cv2.IMREAD_UNCHANGED)\n\
            exr = cv2.imread(sys.argv[2], cv2.IMREAD_UNCHANGED)\n\
            print(png.shape[1], png.shape[0], exr.shape[2], exr.dtype, float(exr[:, :, 3].max()), float(exr[:, :, 2].max()))";
        let png = out.join("frame_0000.png");
        let exr = out.join("frame_0000.exr");
        let printed = common::run_python(&py, script, &[png.to_str().unwrap(), exr.to_str().unwrap()]);
        let fields: Vec<&str> = printed.split_whitespace().collect();
        assert_eq!(&fields[..4], ["160", "120", "4", "float32"], "{printed}");
        let coverage: f32 = fields[4].parse().unwrap();
        let red: f32 = fields[5].parse().unwrap();
        assert!(coverage > 0.99 && red > 0.1, "{printed}");
    }
    // A bad light is an error naming the flag, with no output written.
    let bad_out = dir.path().join("bad");
    let bad = common::splatbake()
        .args(["render"])
        .arg(&cache)
        .args(["--camera", "0,-3,0:0,0,0", "--lights", "lamp:1,2", "-o"])
        .arg(&bad_out)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--lights lamp:1,2"));
    assert!(!bad_out.exists());
    // A camera whose first coordinate is negative is a value, not a flag (scripts that the add-on
    // and farms write pass them).
    let behind = dir.path().join("behind");
    let minus = common::splatbake()
        .args(["--progress", "none", "render"])
        .arg(&cache)
        .args(["--camera", "-3,0,0:0,0,0", "--width", "32", "--height", "24", "-o"])
        .arg(&behind)
        .output()
        .unwrap();
    assert!(minus.status.success(), "{}", String::from_utf8_lossy(&minus.stderr));
    let seen = image::open(behind.join("frame_0000.png")).unwrap().to_rgba8();
    assert_eq!(seen.dimensions(), (32, 24));
    assert!(seen.pixels().any(|p| p[3] > 0), "the camera at x = -3 looking at the origin sees the sphere");
}

#[test]
fn shadow_fixture_scene_shows_the_blocks_shadow() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/render_shadow.toml");
    let scene = splatbake::scene::load_scene(&path).unwrap();
    let (cloud, _) = splatbake::prepare::objects::particles_for_scene(&scene, &path).unwrap();
    let camera = Camera::from_scene(scene.camera.as_ref().unwrap()).unwrap();
    let lighting = splatbake::render::Lighting::from_scene(&scene).unwrap();
    let frame = splatbake::render::render_frame(&cloud, &camera, Some(&lighting)).unwrap();
    let mean_red = |x0: f32, x1: f32, y0: f32, y1: f32| {
        let (a, b) = (camera.project(camera.to_camera([x0, y1, 0.0])), camera.project(camera.to_camera([x1, y0, 0.0])));
        let mut sum = 0.0;
        let mut n = 0;
        for y in a[1] as u32..b[1] as u32 {
            for x in a[0] as u32..b[0] as u32 {
                // Frames are display-referred; eq. 12's values are linear.
                let p = frame.image.get(x, y);
                sum += color::srgb_to_linear(p[0] / p[3]);
                n += 1;
            }
        }
        sum / n as f32
    };
    // The block spans x, y ∈ [−0.1, 0.1] at z ∈ [0.3, 0.5]; light along (1, 0, −1) puts its
    // shadow on the ground at x ∈ [0.3, 0.5]. Eq. 12 in full shadow: c0 · I_a = 0.8 · 0.2.
    let shadow = mean_red(0.33, 0.47, -0.07, 0.07);
    let lit = mean_red(-0.6, -0.3, -0.5, -0.3);
    assert!((shadow - 0.16).abs() < 0.1 * 0.16, "shadowed ground {shadow}, eq. 12 gives 0.16");
    // Lit ground: c0 (I_a + D + S) with D = cos 45°, so at least 0.8 · 0.907.
    assert!(lit > 0.8 * 0.9 - 0.03, "lit ground {lit}");
}

/// How a cloud's normals agree with the surface its render shows: per pixel, the composited
/// `N` pass against the normal of the `Z` pass's surface (central differences two pixels apart,
/// turned to face the camera), on covered pixels where the depth is smooth. Returns the median
/// and 90th-percentile angle and the share of pixels whose normal faces away from that surface.
/// An independent reference: it reads only the rendered depth, not how the normals were made.
fn depth_normal_agreement(cloud: &Cloud, cam: &Camera, normals: &[[f32; 3]]) -> (f32, f32, f32) {
    use splatbake::render::aov::{render_passes, AovInputs};
    let inputs = AovInputs {
        colors: None,
        normals: Some(normals),
        displacement: None,
        next_camera: None,
        objects: None,
        materials: None,
    };
    let passes = render_passes(cloud, cam, &inputs).unwrap();
    let channel = |name: &str| &passes.channels.iter().find(|c| c.0 == name).unwrap().1;
    let (z, nx, ny, nz) = (channel("Z"), channel("N.X"), channel("N.Y"), channel("N.Z"));
    let Projection::Perspective { fx, fy } = cam.projection else { panic!("perspective only") };
    let (w, h) = (cam.width as usize, cam.height as usize);
    let world = |x: usize, y: usize| {
        let d = z[y * w + x];
        let t = Vector3::new((x as f32 + 0.5 - 0.5 * w as f32) * d / fx, (y as f32 + 0.5 - 0.5 * h as f32) * d / fy, d);
        let r = Matrix3::from_row_slice(&cam.rotation.concat());
        Vector3::from(cam.position) + r.transpose() * t
    };
    let covered = |x: usize, y: usize| passes.image.pixels[y * w + x][3] > 0.98;
    let (mut angles, mut away) = (Vec::new(), 0usize);
    for y in 2..h - 2 {
        for x in 2..w - 2 {
            if ![(0, 0), (-2, 0), (2, 0), (0, -2), (0, 2)]
                .iter()
                .all(|&(dx, dy)| covered((x as i64 + dx) as usize, (y as i64 + dy) as usize))
            {
                continue;
            }
            let zc = z[y * w + x];
            let bent = |a: f32, b: f32| (a + b - 2.0 * zc).abs() > 0.002 * zc;
            if bent(z[y * w + x - 2], z[y * w + x + 2]) || bent(z[(y - 2) * w + x], z[(y + 2) * w + x]) {
                continue;
            }
            let g = (world(x + 2, y) - world(x - 2, y)).cross(&(world(x, y + 2) - world(x, y - 2)));
            let Some(mut g) = g.try_normalize(1e-20) else { continue };
            if g.dot(&(Vector3::from(cam.position) - world(x, y))) < 0.0 {
                g = -g;
            }
            let n = Vector3::new(nx[y * w + x], ny[y * w + x], nz[y * w + x]);
            let Some(n) = n.try_normalize(0.5) else { continue };
            away += usize::from(n.dot(&g) < 0.0);
            angles.push(n.dot(&g).clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    assert!(angles.len() > 5000, "{} pixels compared", angles.len());
    angles.sort_by(f32::total_cmp);
    let at = |q: f64| angles[((angles.len() - 1) as f64 * q) as usize];
    (at(0.5), at(0.9), away as f32 / angles.len() as f32)
}

/// The default normals of a lit frame (a flat captured Gaussian's shortest axis facing the camera,
/// else PCA) against the surface the real captures' renders show: closer than PCA alone, which
/// is what `FLAT_RATIO` was chosen by (docs/render.md has the sweep).
#[test]
fn depth_normals_agree_with_the_default_normals() {
    for (name, max_p50, max_p90) in [("donut_sh0.ply", 20.0, 45.0), ("guitar.compressed.ply", 40.0, 80.0)] {
        let cloud = splatbake::formats::read_cloud(&common::real_fixtures().join("splats").join(name)).unwrap();
        let (lo, hi) = cloud.bounds().unwrap();
        let centre = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let size = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
        for azimuth in [0.3f32, 3.44] {
            let eye = [
                centre[0] + 1.6 * size * azimuth.cos(),
                centre[1] + 1.6 * size * azimuth.sin(),
                centre[2] + 0.8 * size,
            ];
            let cam = Camera::perspective(eye, centre, [0.0, 0.0, 1.0], 40.0, 640, 640).unwrap();
            let lit = NormalOptions { facing: Some(Facing::Point(eye)), ..NormalOptions::default() };
            let pca = NormalOptions { flat_ratio: 0.0, ..lit };
            let (p50, p90, away) = depth_normal_agreement(&cloud, &cam, &estimate_normals_with(&cloud, &lit).normals);
            let (pca50, _, pca_away) =
                depth_normal_agreement(&cloud, &cam, &estimate_normals_with(&cloud, &pca).normals);
            eprintln!("{name} azimuth {azimuth}: default p50 {p50:.1}° p90 {p90:.1}° away {away:.3}; PCA p50 {pca50:.1}° away {pca_away:.3}");
            assert!(p50 < max_p50 && p90 < max_p90, "{name}: p50 {p50}°, p90 {p90}°");
            assert!(p50 + 3.0 < pca50 && away < 0.05 && away <= pca_away, "{name}: {p50}° against PCA {pca50}°");
        }
    }
}
