//! The colour pipeline against an independent 3DGS evaluator.
//!
//! `Reference` below is written from the 3DGS equations (Kerbl et al. 2023, eqs. 1–6 and the
//! reference rasteriser's constants: EWA with the +0.3 px² low-pass, alpha clamped at 0.99 and
//! skipped under 1/255, compositing stopped before T < 1e-4, SH degree 0–3 with +0.5), in f64,
//! with its own PLY parser and a global depth sort per pixel. It shares no code with the
//! rasteriser. Its output is what a 3DGS viewer puts on the screen: display-referred sRGB.

mod common;

use std::path::Path;

use nalgebra::{Matrix2, Matrix3, Quaternion, UnitQuaternion, Vector2, Vector3};

/// One Gaussian as a 3DGS PLY stores it, activated.
struct RefGaussian {
    p: Vector3<f64>,
    scale: Vector3<f64>,
    rot: UnitQuaternion<f64>,
    opacity: f64,
    /// `sh[k][c]`, k = 0 is the DC term.
    sh: Vec<[f64; 3]>,
}

/// A binary little-endian 3DGS PLY of float properties (what splat-transform and INRIA write).
fn parse_ply(path: &Path) -> Vec<RefGaussian> {
    let bytes = std::fs::read(path).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    let mut n = 0usize;
    let mut names = Vec::new();
    for line in header.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        match f.as_slice() {
            ["element", "vertex", count] => n = count.parse().unwrap(),
            ["element", _, _] => assert!(n == 0 || names.is_empty(), "only the vertex element is read"),
            ["property", "float", name] => names.push(name.to_string()),
            ["property", ..] => panic!("{line}: only float properties"),
            _ => {}
        }
    }
    let col = |name: &str| names.iter().position(|x| x == name);
    let rest: Vec<usize> = (0..45).map_while(|k| col(&format!("f_rest_{k}"))).collect();
    let per_channel = rest.len() / 3;
    let stride = names.len() * 4;
    (0..n)
        .map(|i| {
            let row = &bytes[end + i * stride..end + (i + 1) * stride];
            let v = |c: usize| f32::from_le_bytes(row[c * 4..c * 4 + 4].try_into().unwrap()) as f64;
            let by = |name: &str| v(col(name).unwrap());
            let mut sh = vec![[by("f_dc_0"), by("f_dc_1"), by("f_dc_2")]];
            for k in 0..per_channel {
                // PLY's f_rest is channel-major: all of red's coefficients, then green's, blue's.
                sh.push([0, 1, 2].map(|c| v(rest[c * per_channel + k])));
            }
            let q = Quaternion::new(by("rot_0"), by("rot_1"), by("rot_2"), by("rot_3"));
            RefGaussian {
                p: Vector3::new(by("x"), by("y"), by("z")),
                scale: Vector3::new(by("scale_0").exp(), by("scale_1").exp(), by("scale_2").exp()),
                rot: UnitQuaternion::from_quaternion(q),
                opacity: 1.0 / (1.0 + (-by("opacity")).exp()),
                sh,
            }
        })
        .collect()
}

/// Real SH basis in the 3DGS sign convention (from the reference CUDA rasteriser's constants).
fn sh_colour(sh: &[[f64; 3]], d: Vector3<f64>) -> [f64; 3] {
    let (x, y, z) = (d.x, d.y, d.z);
    let c0 = 0.28209479177387814;
    let c1 = 0.4886025119029199;
    let c2 = [1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396];
    let c3 = [
        -0.5900435899266435,
        2.890611442640554,
        -0.4570457994644658,
        0.3731763325901154,
        -0.4570457994644658,
        1.445305721320277,
        -0.5900435899266435,
    ];
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let basis = [
        c0,
        -c1 * y,
        c1 * z,
        -c1 * x,
        c2[0] * x * y,
        c2[1] * y * z,
        c2[2] * (2.0 * zz - xx - yy),
        c2[3] * x * z,
        c2[4] * (xx - yy),
        c3[0] * y * (3.0 * xx - yy),
        c3[1] * x * y * z,
        c3[2] * y * (4.0 * zz - xx - yy),
        c3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
        c3[4] * x * (4.0 * zz - xx - yy),
        c3[5] * z * (xx - yy),
        c3[6] * x * (xx - 3.0 * yy),
    ];
    let mut c = [0.5; 3];
    for (k, coeff) in sh.iter().enumerate() {
        for ch in 0..3 {
            c[ch] += basis[k] * coeff[ch];
        }
    }
    c.map(|v| v.max(0.0))
}

/// A pinhole camera in the OpenCV convention, fov vertical, principal point at the centre.
struct RefCamera {
    eye: Vector3<f64>,
    /// Rows: right, down, forward.
    w: Matrix3<f64>,
    f: f64,
    width: usize,
    height: usize,
}

impl RefCamera {
    fn new(eye: [f64; 3], target: [f64; 3], up: [f64; 3], fov_deg: f64, width: usize, height: usize) -> Self {
        let eye = Vector3::from(eye);
        let fwd = (Vector3::from(target) - eye).normalize();
        let right = fwd.cross(&Vector3::from(up)).normalize();
        let down = fwd.cross(&right);
        let w = Matrix3::from_rows(&[right.transpose(), down.transpose(), fwd.transpose()]);
        let f = 0.5 * height as f64 / (0.5 * fov_deg.to_radians()).tan();
        RefCamera { eye, w, f, width, height }
    }
}

/// Display-referred RGB per pixel over black: Σ c_i α_i Π_{j<i} (1 − α_j), i sorted by depth.
fn reference_render(gaussians: &[RefGaussian], cam: &RefCamera) -> Vec<[f64; 3]> {
    let (w, h) = (cam.width, cam.height);
    let (cx, cy) = (0.5 * w as f64, 0.5 * h as f64);
    let mut lists: Vec<Vec<(f64, usize)>> = vec![Vec::new(); w * h];
    let mut splats = Vec::with_capacity(gaussians.len());
    for (i, g) in gaussians.iter().enumerate() {
        let t = cam.w * (g.p - cam.eye);
        if !(t.z > 0.01) || g.opacity < 1.0 / 255.0 {
            splats.push(None);
            continue;
        }
        let r = g.rot.to_rotation_matrix().into_inner();
        let s = Matrix3::from_diagonal(&g.scale);
        let sigma = r * s * s.transpose() * r.transpose();
        let lim_x = 1.3 * cx / cam.f;
        let lim_y = 1.3 * cy / cam.f;
        let tx = (t.x / t.z).clamp(-lim_x, lim_x) * t.z;
        let ty = (t.y / t.z).clamp(-lim_y, lim_y) * t.z;
        let j = nalgebra::Matrix2x3::new(
            cam.f / t.z,
            0.0,
            -cam.f * tx / (t.z * t.z),
            0.0,
            cam.f / t.z,
            -cam.f * ty / (t.z * t.z),
        );
        let cov = j * cam.w * sigma * cam.w.transpose() * j.transpose() + Matrix2::identity() * 0.3;
        let Some(inv) = cov.try_inverse() else {
            splats.push(None);
            continue;
        };
        let mean = Vector2::new(cam.f * t.x / t.z + cx, cam.f * t.y / t.z + cy);
        let colour = sh_colour(&g.sh, (g.p - cam.eye).normalize());
        // alpha ≥ 1/255 needs q ≤ 2 ln(255 o); the box of that ellipse bounds the pixels.
        let q = 2.0 * (255.0 * g.opacity.min(0.99)).ln();
        let (hx, hy) = ((q * cov[(0, 0)]).sqrt(), (q * cov[(1, 1)]).sqrt());
        let x0 = (mean.x - hx - 0.5).ceil().max(0.0) as usize;
        let y0 = (mean.y - hy - 0.5).ceil().max(0.0) as usize;
        let x1 = ((mean.x + hx - 0.5).floor() + 1.0).clamp(0.0, w as f64) as usize;
        let y1 = ((mean.y + hy - 0.5).floor() + 1.0).clamp(0.0, h as f64) as usize;
        for y in y0..y1 {
            for x in x0..x1 {
                lists[y * w + x].push((t.z, i));
            }
        }
        splats.push(Some((mean, inv, colour, g.opacity)));
    }
    lists
        .iter_mut()
        .enumerate()
        .map(|(px, list)| {
            list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let pos = Vector2::new((px % w) as f64 + 0.5, (px / w) as f64 + 0.5);
            let mut t = 1.0;
            let mut c = [0.0; 3];
            for &(_, i) in list.iter() {
                let Some((mean, inv, colour, opacity)) = &splats[i] else { continue };
                let d = pos - mean;
                let power = -0.5 * (d.transpose() * inv * d)[(0, 0)];
                if power > 0.0 {
                    continue;
                }
                let alpha = (opacity * power.exp()).min(0.99);
                if alpha < 1.0 / 255.0 {
                    continue;
                }
                let next = t * (1.0 - alpha);
                if next < 1e-4 {
                    break;
                }
                for ch in 0..3 {
                    c[ch] += colour[ch] * alpha * t;
                }
                t = next;
            }
            c
        })
        .collect()
}

fn srgb_encode(l: f64) -> f64 {
    let l = l.clamp(0.0, 1.0);
    if l <= 0.0031308 {
        12.92 * l
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// Renders `input` with `splatbake render` over black and returns the PNG's RGB in 0..1.
fn splatbake_png(input: &Path, camera: &str, width: usize, height: usize, out: &Path) -> Vec<[f64; 3]> {
    let status = common::splatbake()
        .args(["--progress", "none", "render"])
        .arg(input)
        .args(["--camera", camera, "--width", &width.to_string(), "--height", &height.to_string()])
        .args(["--background", "0,0,0", "-o"])
        .arg(out)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let png = image::open(out.join("frame_0000.png")).unwrap().to_rgba8();
    assert_eq!(png.dimensions(), (width as u32, height as u32));
    png.pixels().map(|p| [0, 1, 2].map(|c| p[c] as f64 / 255.0)).collect()
}

/// Mean |a − b| over the pixels either image draws something on (black background pixels
/// would only dilute the figure), every channel, in 1/255 units; and how many values differ.
fn mean_abs_255(a: &[[f64; 3]], b: &[[f64; 3]]) -> (f64, usize) {
    let drawn = |p: &[f64; 3]| p.iter().any(|&v| v > 0.0);
    let pairs: Vec<_> = a.iter().zip(b).filter(|(x, y)| drawn(x) || drawn(y)).collect();
    let sum: f64 = pairs.iter().map(|(x, y)| (0..3).map(|c| (x[c] - y[c]).abs()).sum::<f64>()).sum();
    let differ = pairs.iter().map(|(x, y)| (0..3).filter(|&c| x[c] != y[c]).count()).sum();
    (255.0 * sum / (3 * pairs.len().max(1)) as f64, differ)
}

/// Checks splatbake's unlit PNG of `render_input` against the reference of `reference_ply`.
fn check_unlit(name: &str, render_input: &Path, reference_ply: &Path, eye: [f64; 3], target: [f64; 3], up: [f64; 3]) {
    let (w, h, fov) = (128, 96, 40.0);
    let cam = RefCamera::new(eye, target, up, fov, w, h);
    let reference = reference_render(&parse_ply(reference_ply), &cam);
    let covered = reference.iter().filter(|c| c.iter().any(|&v| v > 0.05)).count();
    assert!(covered > w * h / 10, "{name}: the camera must see the capture ({covered} pixels)");
    let reference: Vec<[f64; 3]> =
        reference.iter().map(|c| c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() / 255.0)).collect();
    let v = |a: [f64; 3]| a.map(|x| x.to_string()).join(",");
    let camera = format!("{}:{}:{fov}:{}", v(eye), v(target), v(up));
    let dir = tempfile::tempdir().unwrap();
    let got = splatbake_png(render_input, &camera, w, h, dir.path());
    let (err, differ) = mean_abs_255(&got, &reference);
    // What a pipeline that sRGB-encodes the display colours again would show: the test must
    // be able to tell the two apart.
    let double: Vec<[f64; 3]> = reference.iter().map(|c| c.map(srgb_encode)).collect();
    let (double_err, _) = mean_abs_255(&double, &reference);
    eprintln!(
        "{name}: mean |splatbake − reference| = {err:.3}/255 over {covered} drawn pixels, {differ} values differ \
         (double-encoded: {double_err:.1}/255)"
    );
    assert!(err < 1.5, "{name}: unlit render differs from the 3DGS reference by {err:.3}/255 on average");
    assert!(double_err > 10.0, "{name}: the check cannot tell a double sRGB encoding ({double_err}/255)");
}

#[test]
fn unlit_donut_capture_matches_a_3dgs_viewer() {
    let donut = common::real_fixtures().join("splats/donut_sh0.ply");
    check_unlit("donut_sh0", &donut, &donut, [0.0, -0.3, 0.25], [0.005, 0.017, 0.04], [0.0, 0.0, 1.0]);
}

/// The guitar capture is a SuperSplat compressed PLY: splatbake reads it as it is; the reference
/// reads splat-transform's decompression of it.
#[test]
fn unlit_compressed_guitar_capture_matches_a_3dgs_viewer() {
    let Some(st) = common::splat_transform() else { return };
    let guitar = common::real_fixtures().join("splats/guitar.compressed.ply");
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("guitar.ply");
    let out = std::process::Command::new(st).arg(&guitar).arg(&plain).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The capture is Y-down (OpenCV axes): the up vector is −Y.
    check_unlit("guitar", &guitar, &plain, [0.07, -1.5, -3.6], [0.07, -1.6, 0.2], [0.0, -1.0, 0.0]);
}

/// No real SH-degree-3 capture is in the shared fixtures; this takes the real donut's Gaussians
/// and gives them generated degree-3 bands, so the view-dependent path is checked too.
fn donut_with_generated_sh3(path: &Path) {
    let mut cloud = splatbake::formats::read_cloud(&common::donut()).unwrap();
    cloud.sh_degree = 3;
    let per = cloud.sh_rest_per_channel() * 3;
    cloud.sh_rest = (0..cloud.len() * per)
        .map(|k| {
            let x = ((k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as f32 / (1u64 << 24) as f32;
            0.25 * (x - 0.5)
        })
        .collect();
    splatbake::formats::write_cloud(path, &cloud).unwrap();
}

#[test]
fn unlit_sh3_render_matches_a_3dgs_viewer() {
    let dir = tempfile::tempdir().unwrap();
    let sh3 = dir.path().join("donut_sh3.ply");
    donut_with_generated_sh3(&sh3);
    check_unlit("donut_sh3 (generated bands)", &sh3, &sh3, [0.1, -0.28, 0.22], [0.005, 0.017, 0.04], [0.0, 0.0, 1.0]);
}

/// Ambient light 1 and nothing else: eq. 12 gives c0, which re-encodes to the unlit colour, so
/// the relit frame is the unlit frame (perspective and orthographic, SH degree 3).
#[test]
fn ambient_one_relights_to_the_unlit_render() {
    use splatbake::render::{render_frame, Camera, Lighting};
    let dir = tempfile::tempdir().unwrap();
    let sh3 = dir.path().join("donut_sh3.ply");
    donut_with_generated_sh3(&sh3);
    let cloud = splatbake::formats::read_cloud(&sh3).unwrap();
    let lighting = Lighting::new(Vec::new(), [1.0; 3]);
    let cameras = [
        Camera::perspective([0.1, -0.28, 0.22], [0.005, 0.017, 0.04], [0.0, 0.0, 1.0], 40.0, 96, 72).unwrap(),
        Camera::orthographic([0.0, -0.5, 0.3], [0.005, 0.017, 0.04], [0.0, 0.0, 1.0], 0.3, 96, 72).unwrap(),
    ];
    for camera in &cameras {
        let unlit = render_frame(&cloud, camera, None).unwrap().image;
        let relit = render_frame(&cloud, camera, Some(&lighting)).unwrap().image;
        let max = unlit
            .pixels
            .iter()
            .zip(&relit.pixels)
            .flat_map(|(a, b)| (0..4).map(move |c| (a[c] - b[c]).abs()))
            .fold(0.0f32, f32::max);
        assert!(max < 1e-5, "relit with ambient 1 differs from unlit by {max}");
        let bytes = |im| splatbake::render::images::to_srgba8(im, None);
        assert_eq!(bytes(&unlit), bytes(&relit), "8-bit frames differ");
        assert!(unlit.pixels.iter().any(|p| p[3] > 0.5), "the camera sees the donut");
    }
}

/// Eq. 12 is evaluated in linear light: ambient 1 plus a white light along the normal seen along
/// the normal (D = S = 1) triples the linear colour of a grey splat (0.214 → 0.642, encoded
/// 0.822), where adding display values would give 3 × 0.5 = 1.5.
#[test]
fn light_adds_in_linear_space() {
    use splatbake::gaussians::{color, Cloud};
    use splatbake::render::relight::{relight_with, RelightOptions};
    use splatbake::scene::Light;
    let cloud = Cloud {
        positions: vec![[0.0; 3]],
        scales: vec![[0.01; 3]],
        rotations: vec![[1.0, 0.0, 0.0, 0.0]],
        opacities: vec![1.0],
        sh_dc: vec![[0.0; 3]],
        material_ids: vec![0],
        interior: vec![false],
        ..Cloud::default()
    };
    let light = Light::Directional { direction: [0.0, 0.0, -1.0], color: [1.0; 3], intensity: 1.0, shadows: false };
    let opts = RelightOptions { disable_shadows: true, ..Default::default() };
    // Normal +Z, eye along the normal: D = 1, S = 1 (half vector = normal).
    let lit = relight_with(&cloud, &[[0.0, 0.0, 1.0]], &[light], [1.0; 3], [0.0, 0.0, 5.0], &[32.0], &opts).unwrap();
    let grey = color::srgb_to_linear(0.5);
    assert!((lit[0][0] - 3.0 * grey).abs() < 1e-5, "{:?} vs 3 × {grey}", lit[0]);
    assert!((color::linear_to_srgb(lit[0][0]) - 0.8222).abs() < 1e-3);
}

/// PNG frames are RGBA with straight alpha over a transparent background; EXR frames are
/// scene-linear, premultiplied, with Rec.709 chromaticities (read back by the exr crate).
#[test]
fn png_is_straight_alpha_and_exr_is_scene_linear() {
    use splatbake::cache::images as image_files;
    use splatbake::render::raster::Image;
    let image = Image { width: 2, height: 1, pixels: vec![[0.25, 0.1, 0.0, 0.5], [0.0; 4]] };
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("f.png");
    image_files::write_png(&png, &image).unwrap();
    let rgba = image::open(&png).unwrap().to_rgba8();
    assert_eq!(rgba.get_pixel(0, 0).0, [128, 51, 0, 128]);
    assert_eq!(rgba.get_pixel(1, 0).0, [0, 0, 0, 0]);
    image_files::write_png_over(&png, &image, Some([1.0, 1.0, 1.0])).unwrap();
    assert_eq!(image::open(&png).unwrap().to_rgba8().get_pixel(1, 0).0, [255, 255, 255, 255]);
    let exr = dir.path().join("f.exr");
    image_files::write_exr(&exr, &image).unwrap();
    let read = exr::prelude::read_all_flat_layers_from_file(&exr).unwrap();
    let ch = read.attributes.chromaticities.expect("chromaticities attribute");
    assert_eq!((ch.red.0, ch.green.1, ch.white.0), (0.64, 0.60, 0.3127));
    let layer = &read.layer_data[0];
    let channel = |n: &str| {
        let c = layer.channel_data.list.iter().find(|c| c.name.to_string() == n).unwrap();
        c.sample_data.value_by_flat_index(0).to_f32()
    };
    // 0.25 premultiplied by 0.5 is 0.5 straight, 0.214 linear, 0.107 premultiplied.
    assert!((channel("R") - 0.5 * 0.214_041).abs() < 1e-5, "{}", channel("R"));
    assert_eq!(channel("A"), 0.5);
}
