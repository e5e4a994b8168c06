use std::path::Path;

use super::*;
use crate::formats::axes;
use crate::formats::normalize_quat;

fn cloud(n: usize, degree: u8) -> Cloud {
    let mut c = Cloud::with_capacity(n, degree);
    let per = c.sh_rest_per_channel() * 3;
    for i in 0..n {
        let t = i as f32;
        c.positions.push([(t * 0.37).sin(), (t * 0.11).cos() * 2.0, t * 0.01 - 1.0]);
        c.scales.push([0.01 + t * 1e-3, 0.02, 0.03]);
        c.rotations.push(normalize_quat([1.0, (t * 0.2).sin(), 0.3, -(t * 0.7).cos()]));
        c.opacities.push(0.05 + 0.9 * ((t * 0.13).sin() * 0.5 + 0.5));
        c.sh_dc.push([(t * 0.5).sin(), 0.2, -0.4]);
        c.sh_rest.extend((0..per).map(|k| ((t + k as f32) * 0.77).sin() * 0.3));
        c.material_ids.push(0);
        c.interior.push(false);
    }
    c
}

fn glb(c: &Cloud) -> Vec<u8> {
    let mut out = Vec::new();
    write_glb(&mut out, c).unwrap();
    out
}

fn json_of(bytes: &[u8]) -> serde_json::Value {
    let (json, _) = container::split_glb(Path::new("t.glb"), bytes).unwrap();
    serde_json::from_slice(json).unwrap()
}

fn rebuild(bytes: &[u8], edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let (json, bin) = container::split_glb(Path::new("t.glb"), bytes).unwrap();
    let mut v: serde_json::Value = serde_json::from_slice(json).unwrap();
    edit(&mut v);
    container::assemble_glb(&serde_json::to_vec(&v).unwrap(), bin.unwrap())
}

fn close(a: &[f32], b: &[f32], tol: f32) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn glb_and_gltf_round_trip_every_sh_degree_exactly() {
    for degree in 0..=3 {
        let c = cloud(17, degree);
        let (back, warnings) = read_gltf_splat_bytes(Path::new("t.glb"), &glb(&c)).unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        assert_eq!(back.sh_degree, degree);
        assert_eq!(back.positions, c.positions);
        assert_eq!(back.scales, c.scales);
        assert_eq!(back.opacities, c.opacities);
        assert_eq!(back.sh_dc, c.sh_dc);
        assert_eq!(back.sh_rest, c.sh_rest);
        for (a, b) in back.rotations.iter().zip(&c.rotations) {
            assert!(close(a, b, 1e-6), "{a:?} {b:?}");
        }
        let mut text = Vec::new();
        write_gltf(&mut text, &c).unwrap();
        let (back2, _) = read_gltf_splat_bytes(Path::new("t.gltf"), &text).unwrap();
        assert_eq!(back2.positions, back.positions);
        assert_eq!(back2.sh_rest, back.sh_rest);
    }
}

#[test]
fn file_layout_is_the_extension_s() {
    let c = cloud(5, 1);
    let bytes = glb(&c);
    assert!(declares_splats(Path::new("t.glb"), &bytes));
    let j = json_of(&bytes);
    let prim = &j["meshes"][0]["primitives"][0];
    assert_eq!(prim["mode"], 0);
    assert_eq!(prim["extensions"]["KHR_gaussian_splatting"]["kernel"], "ellipse");
    assert_eq!(prim["extensions"]["KHR_gaussian_splatting"]["colorSpace"], "srgb_rec709_display");
    let attrs = prim["attributes"].as_object().unwrap();
    for name in [
        "POSITION",
        "COLOR_0",
        "KHR_gaussian_splatting:ROTATION",
        "KHR_gaussian_splatting:SCALE",
        "KHR_gaussian_splatting:OPACITY",
        "KHR_gaussian_splatting:SH_DEGREE_0_COEF_0",
        "KHR_gaussian_splatting:SH_DEGREE_1_COEF_2",
    ] {
        assert!(attrs.contains_key(name), "{name}");
    }
    assert!(!attrs.contains_key("KHR_gaussian_splatting:SH_DEGREE_2_COEF_0"));
    // POSITION min/max are the glTF-frame bounds: (-x, -y, z).
    let acc = &j["accessors"][attrs["POSITION"].as_u64().unwrap() as usize];
    let max_x = c.positions.iter().map(|p| -p[0]).fold(f32::MIN, f32::max);
    assert_eq!(acc["max"][0].as_f64().unwrap(), max_x as f64);
}

#[test]
fn node_transforms_place_the_splats() {
    let c = cloud(9, 2);
    // Turn 90° about the glTF y axis, scale 2, move by (1, 2, 3).
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let bytes = rebuild(&glb(&c), |j| {
        j["nodes"][0]["rotation"] = serde_json::json!([0.0, h, 0.0, h]);
        j["nodes"][0]["scale"] = serde_json::json!([2.0, 2.0, 2.0]);
        j["nodes"][0]["translation"] = serde_json::json!([1.0, 2.0, 3.0]);
    });
    let (back, _) = read_gltf_splat_bytes(Path::new("t.glb"), &bytes).unwrap();
    for i in 0..c.len() {
        // In the glTF frame g = (-x, -y, z); R_y(90°) g = (g_z, g_y, -g_x).
        let g = axes::flip_xy(c.positions[i]);
        let want_g = [2.0 * g[2] + 1.0, 2.0 * g[1] + 2.0, -2.0 * g[0] + 3.0];
        assert!(close(&back.positions[i], &axes::flip_xy(want_g), 1e-5), "{i}");
        assert!(close(&back.scales[i], &c.scales[i].map(|s| 2.0 * s), 1e-7));
        // The colour seen from the turned direction is the colour seen before.
        let d = [0.48f32, -0.6, 0.64];
        let dg = axes::flip_xy(d);
        let turned = axes::flip_xy([dg[2], dg[1], -dg[0]]);
        let a = sh::evaluate(2, c.sh_dc[i], c.sh_rest_of(i), d);
        let b = sh::evaluate(2, back.sh_dc[i], back.sh_rest_of(i), turned);
        assert!(close(&a, &b, 2e-5), "{a:?} {b:?}");
    }
    let sheared = rebuild(&glb(&c), |j| j["nodes"][0]["scale"] = serde_json::json!([1.0, 2.0, 1.0]));
    let e = read_gltf_splat_bytes(Path::new("t.glb"), &sheared).unwrap_err().to_string();
    assert!(e.contains("nodes[0]") && e.contains("unequally"), "{e}");
}

#[test]
fn bad_files_fail_with_the_field_named() {
    let good = glb(&cloud(4, 1));
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (good[..30].to_vec(), "GLB length"),
        (rebuild(&good, |j| j["accessors"][0]["count"] = serde_json::json!(4_000_000_000u64)), "POSITION"),
        (rebuild(&good, |j| j["accessors"][3]["count"] = serde_json::json!(3)), "elements, POSITION has"),
        (
            rebuild(&good, |j| j["extensionsRequired"] = serde_json::json!(["KHR_draco_mesh_compression"])),
            "extensionsRequired",
        ),
        (
            rebuild(&good, |j| {
                j["meshes"][0]["primitives"][0]["extensions"]["KHR_gaussian_splatting"]["kernel"] = "box".into()
            }),
            "kernel",
        ),
        (rebuild(&good, |j| j["meshes"][0]["primitives"][0]["mode"] = 4.into()), "mode"),
        (
            rebuild(&good, |j| {
                j["meshes"][0]["primitives"][0]["attributes"]
                    .as_object_mut()
                    .unwrap()
                    .remove("KHR_gaussian_splatting:SH_DEGREE_1_COEF_1");
            }),
            "SH_DEGREE_1_COEF_1",
        ),
        (rebuild(&good, |j| j["bufferViews"][0]["byteLength"] = serde_json::json!(1u64 << 40)), "bufferView 0"),
        (rebuild(&good, |j| j["buffers"][0]["byteLength"] = serde_json::json!(1u64 << 40)), "buffers[0]"),
        (
            rebuild(&good, |j| {
                j["meshes"][0]["primitives"][0]["attributes"]["KHR_gaussian_splatting:SH_DEGREE_4_COEF_0"] = 0.into()
            }),
            "SH_DEGREE_4_COEF_0",
        ),
    ];
    for (bytes, expect) in cases {
        let e = read_gltf_splat_bytes(Path::new("bad.glb"), &bytes).unwrap_err().to_string();
        assert!(e.contains("bad.glb") && e.contains(expect), "expected `{expect}` in: {e}");
    }
}

#[test]
fn linear_colour_space_converts_the_diffuse_colour_exactly() {
    let c = cloud(6, 0);
    let bytes = rebuild(&glb(&c), |j| {
        j["meshes"][0]["primitives"][0]["extensions"]["KHR_gaussian_splatting"]["colorSpace"] =
            "lin_rec709_display".into()
    });
    let (back, warnings) = read_gltf_splat_bytes(Path::new("t.glb"), &bytes).unwrap();
    assert!(warnings.iter().any(|w| w.contains("lin_rec709_display")), "{warnings:?}");
    for i in 0..c.len() {
        for ch in 0..3 {
            let lin = (0.5 + sh::C0 * c.sh_dc[i][ch]).clamp(0.0, 1.0);
            let srgb = 0.5 + sh::C0 * back.sh_dc[i][ch];
            // Independent sRGB encode (IEC 61966-2-1).
            let want = if lin <= 0.0031308 { lin * 12.92 } else { 1.055 * lin.powf(1.0 / 2.4) - 0.055 };
            assert!((srgb - want).abs() < 1e-5, "{srgb} {want}");
        }
    }
}

/// The primitive's `KHR_gaussian_splatting` object in a document.
fn ext(j: &mut serde_json::Value) -> &mut serde_json::Value {
    &mut j["meshes"][0]["primitives"][0]["extensions"]["KHR_gaussian_splatting"]
}

fn spz_glb(c: &Cloud) -> Vec<u8> {
    let mut out = Vec::new();
    write_glb_with(&mut out, c, GltfWriteOptions { spz: true }).unwrap();
    out
}

#[test]
fn spz_compressed_glb_reads_back_as_the_spz_codec_decodes_it() {
    for degree in [0, 3] {
        let c = cloud(40, degree);
        let bytes = spz_glb(&c);
        let j = json_of(&bytes);
        assert_eq!(j["extensionsUsed"], serde_json::json!([schema::EXTENSION, SPZ_2]));
        assert_eq!(j["extensionsRequired"], serde_json::json!([schema::EXTENSION, SPZ_2]));
        let ext = &j["meshes"][0]["primitives"][0]["extensions"][schema::EXTENSION];
        assert_eq!(ext["extensions"][SPZ_2]["bufferView"], 0);
        assert!(j["accessors"].as_array().unwrap().iter().all(|a| a.get("bufferView").is_none()));
        // The blob is a standalone SPZ of the cloud: the reader gives what the SPZ codec gives.
        let mut spz_bytes = Vec::new();
        let opts = crate::formats::spz::SpzWriteOptions { version: 3, ..Default::default() };
        crate::formats::spz::write_spz(&mut spz_bytes, &c, &opts).unwrap();
        let want = crate::formats::spz::read_spz_bytes(Path::new("t.spz"), &spz_bytes).unwrap();
        let (back, warnings) = read_gltf_splat_bytes(Path::new("t.glb"), &bytes).unwrap();
        assert!(warnings.is_empty(), "{warnings:?}");
        assert_eq!(back.sh_degree, degree);
        assert!(close(back.positions.as_flattened(), want.positions.as_flattened(), 1e-6));
        assert!(close(back.scales.as_flattened(), want.scales.as_flattened(), 1e-6));
        assert!(close(&back.opacities, &want.opacities, 1e-6));
        assert!(close(back.sh_dc.as_flattened(), want.sh_dc.as_flattened(), 1e-6));
        assert!(close(&back.sh_rest, &want.sh_rest, 1e-6));
        for (a, b) in back.rotations.iter().zip(&want.rotations) {
            let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
            assert!(dot.abs() > 1.0 - 1e-5, "{a:?} {b:?}");
        }
        // And within SPZ's quantisation of the source (12 fractional bits: 1/4096).
        assert!(close(back.positions.as_flattened(), c.positions.as_flattened(), 1.0 / 4096.0));
        // The older draft's name reads the same blob.
        let old = rebuild(&bytes, |j| {
            let s = serde_json::to_string(j).unwrap().replace(SPZ_2, SPZ_1);
            *j = serde_json::from_str(&s).unwrap();
        });
        let (again, _) = read_gltf_splat_bytes(Path::new("old.glb"), &old).unwrap();
        assert_eq!(again.positions, back.positions);
    }
}

#[test]
fn what_the_ratified_text_makes_a_reader_refuse_is_refused() {
    let good = glb(&cloud(4, 1));
    let spz = spz_glb(&cloud(4, 1));
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (rebuild(&good, |j| j["asset"]["minVersion"] = "2.1".into()), "asset.minVersion"),
        (rebuild(&good, |j| j["asset"]["version"] = "2.00".into()), "asset.version"),
        (rebuild(&good, |j| j["asset"]["version"] = "3.0".into()), "asset.version"),
        (rebuild(&good, |j| ext(j)["colorSpace"] = "rec2020_display".into()), "colorSpace"),
        (rebuild(&good, |j| ext(j)["projection"] = "orthographic".into()), "projection"),
        (rebuild(&good, |j| _ = ext(j).as_object_mut().unwrap().remove("kernel")), ".kernel"),
        (rebuild(&good, |j| _ = ext(j).as_object_mut().unwrap().remove("colorSpace")), ".colorSpace"),
        (rebuild(&good, |j| j["extensionsUsed"] = serde_json::json!([])), "extensionsUsed"),
        (
            rebuild(&good, |j| ext(j)["extensions"] = serde_json::json!({"EXT_gaussian_splatting_kernel_x": {}})),
            "extensionsUsed",
        ),
        (rebuild(&spz, |j| j["accessors"][0]["count"] = 5.into()), "SPZ blob holds 4"),
        (rebuild(&spz, |j| ext(j)["extensions"][SPZ_2]["bufferView"] = 7.into()), "bufferView 7"),
        (rebuild(&spz, |j| j["bufferViews"][0]["byteLength"] = 20.into()), "SPZ"),
        (
            rebuild(&spz, |j| {
                ext(j)["extensions"][SPZ_1] = serde_json::json!({"bufferView": 0});
                j["extensionsUsed"].as_array_mut().unwrap().push(SPZ_1.into());
            }),
            "two SPZ",
        ),
    ];
    for (bytes, expect) in cases {
        let e = read_gltf_splat_bytes(Path::new("bad.glb"), &bytes).unwrap_err().to_string();
        assert!(e.contains("bad.glb") && e.contains(expect), "expected `{expect}` in: {e}");
    }
    // An unknown sorting method, and an optional extension of the extension, leave the data as
    // it is: read, with a warning naming them.
    let bytes = rebuild(&good, |j| {
        ext(j)["sortingMethod"] = "rayHit".into();
        ext(j)["extensions"] = serde_json::json!({"EXT_gaussian_splatting_hint": {}});
        j["extensionsUsed"].as_array_mut().unwrap().push("EXT_gaussian_splatting_hint".into());
        j["asset"]["minVersion"] = "2.0".into();
    });
    let (_, warnings) = read_gltf_splat_bytes(Path::new("w.glb"), &bytes).unwrap();
    assert!(warnings.iter().any(|w| w.contains("rayHit")), "{warnings:?}");
    assert!(warnings.iter().any(|w| w.contains("EXT_gaussian_splatting_hint")), "{warnings:?}");
}
