//! glTF `KHR_gaussian_splatting` against real clients: our `.glb` of the shared donut and of an
//! SH-degree-3 cloud round-trips; we read splat-transform's `.glb` of the same PLY with equal
//! attributes; Khronos' gltf-validator finds no error but the extension's attribute names (it
//! does not know the extension yet); Blender 5.3.1's own glTF importer makes the same native
//! splat cloud of our file as of splat-transform's. An independent Python check restates the
//! ratified extension's schema and rules (jsonschema + numpy) and passes our plain and
//! SPZ-compressed output; splat-transform decodes the SPZ blob of our
//! `KHR_gaussian_splatting_compression_spz_2` file (no installed client reads that draft
//! inside glTF: splat-transform 3.7.0 and Blender 5.3.1 do not).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use splatbake::formats::{self, normalize_quat};
use splatbake::gaussians::Cloud;

use common::donut;

/// A degree-3 cloud with every SH coefficient distinct, written as PLY (splat-transform's input).
fn sh3_ply(dir: &Path) -> PathBuf {
    let path = dir.join("sh3.ply");
    formats::write_cloud(&path, &common::synthetic_cloud(200, 3, common::distinct_sh)).unwrap();
    path
}

fn convert(input: &Path, output: &Path) {
    convert_with(input, output, &[]);
}

fn convert_with(input: &Path, output: &Path, flags: &[&str]) {
    let out = common::splatbake().arg("convert").arg(input).arg("-o").arg(output).args(flags).output().unwrap();
    assert!(out.status.success(), "convert failed: {}", String::from_utf8_lossy(&out.stderr));
}

fn splat_transform(tool: &Path, input: &Path, output: &Path) {
    let out = Command::new(tool).arg("-w").arg(input).arg(output).output().unwrap();
    assert!(
        out.status.success(),
        "splat-transform: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Same Gaussians within `tol` (rotations up to sign, after normalising both).
fn assert_same(a: &Cloud, b: &Cloud, tol: f32, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: count");
    assert_eq!(a.sh_degree, b.sh_degree, "{what}: SH degree");
    let close = |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(p, q)| (p - q).abs() <= tol * (1.0 + q.abs()));
    for i in 0..a.len() {
        assert!(
            close(&a.positions[i], &b.positions[i]),
            "{what}: position {i}: {:?} {:?}",
            a.positions[i],
            b.positions[i]
        );
        assert!(close(&a.scales[i], &b.scales[i]), "{what}: scale {i}");
        assert!(close(&[a.opacities[i]], &[b.opacities[i]]), "{what}: opacity {i}");
        assert!(close(&a.sh_dc[i], &b.sh_dc[i]), "{what}: sh_dc {i}");
        assert!(close(a.sh_rest_of(i), b.sh_rest_of(i)), "{what}: sh_rest {i}");
        let (qa, qb) = (normalize_quat(a.rotations[i]), normalize_quat(b.rotations[i]));
        let dot: f32 = qa.iter().zip(&qb).map(|(x, y)| x * y).sum();
        assert!(dot.abs() > 1.0 - 1e-5, "{what}: rotation {i}: {qa:?} {qb:?}");
    }
}

#[test]
fn convert_to_glb_and_gltf_round_trips_the_donut() {
    let dir = tempfile::tempdir().unwrap();
    let ply = formats::read_cloud(&donut()).unwrap();
    for name in ["donut.glb", "donut.gltf"] {
        let out = dir.path().join(name);
        convert(&donut(), &out);
        assert!(!formats::sniff(&out).is_mesh(), "{name} must be recognised as splats, not a mesh");
        let back = formats::read_cloud(&out).unwrap();
        assert_same(&back, &ply, 1e-6, name);
        assert_eq!(back.positions, ply.positions, "{name}: positions are stored as float32");
        // And back to PLY through the CLI.
        let again = dir.path().join(format!("{name}.ply"));
        convert(&out, &again);
        assert_same(&formats::read_cloud(&again).unwrap(), &ply, 1e-6, "glb -> ply");
    }
}

#[test]
fn we_read_splat_transforms_glb_with_equal_attributes() {
    let Some(tool) = common::splat_transform() else { return };
    let dir = tempfile::tempdir().unwrap();
    for ply in [donut(), sh3_ply(dir.path())] {
        let glb = dir.path().join(format!("{}.st.glb", ply.file_stem().unwrap().to_string_lossy()));
        splat_transform(&tool, &ply, &glb);
        let theirs = formats::read_cloud(&glb).unwrap();
        let source = formats::read_cloud(&ply).unwrap();
        // Their rotation is the PLY quaternion as stored; SH turned by their own RotateSH.
        assert_same(&theirs, &source, 2e-6, &glb.display().to_string());
    }
}

/// gltf-validator's issues for one file.
fn validate(node: &Path, file: &Path) -> serde_json::Value {
    let out = Command::new(node).arg(common::client_script("gltf_validate.mjs")).arg(file).output().unwrap();
    assert!(out.status.success(), "gltf-validator: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn gltf_validator_finds_no_error_but_the_extension_attribute_names() {
    let Some(node) = common::node_with("gltf-validator") else { return };
    let dir = tempfile::tempdir().unwrap();
    let sh3 = sh3_ply(dir.path());
    for (input, name) in [(donut(), "donut.glb"), (sh3.clone(), "sh3.glb"), (sh3, "sh3.gltf")] {
        let out = dir.path().join(name);
        convert(&input, &out);
        let report = validate(&node, &out);
        let messages = report["messages"].as_array().unwrap();
        let mut unknown_names = 0;
        for m in messages {
            let (code, severity, pointer) = (m[0].as_str().unwrap(), m[1].as_i64().unwrap(), m[2].as_str().unwrap());
            if severity > 1 {
                continue; // infos and hints (UNSUPPORTED_EXTENSION: the validator knows no KHR_gaussian_splatting)
            }
            assert!(
                code == "MESH_PRIMITIVE_INVALID_ATTRIBUTE" && pointer.contains("/attributes/KHR_gaussian_splatting:"),
                "{name}: unexpected issue {m}"
            );
            unknown_names += 1;
        }
        let sh_attrs = if name.starts_with("sh3") { 15 } else { 0 };
        assert_eq!(unknown_names, 4 + sh_attrs, "{name}: one issue per extension attribute: {report}");
    }
}

const COMPARE: &str = r#"
import json, sys
import numpy as np
a, b = np.load(sys.argv[1]), np.load(sys.argv[2])
out = {"keys_a": sorted(a.files), "keys_b": sorted(b.files), "count": [len(a["position"]), len(b["position"])], "diff": {}}
for k in a.files:
    if k in b.files and k != "COLOR_0":
        x, y = a[k].astype(np.float64), b[k].astype(np.float64)
        if k == "rotation":
            x = x / np.linalg.norm(x, axis=1, keepdims=True)
            y = y / np.linalg.norm(y, axis=1, keepdims=True)
            x = x * np.sign(np.sum(x * y, axis=1, keepdims=True))
        out["diff"][k] = float(np.max(np.abs(x - y) / (1.0 + np.abs(y))))
print(json.dumps(out))
"#;

#[test]
fn blender_5_3_imports_our_glb_as_it_imports_splat_transforms() {
    let (Some(tool), Some(py313), Some(py)) =
        (common::splat_transform(), common::python313(), common::python_with(&["numpy"]))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for ply in [donut(), sh3_ply(dir.path())] {
        let stem = ply.file_stem().unwrap().to_string_lossy().to_string();
        let (ours, theirs) = (dir.path().join(format!("{stem}.ours.glb")), dir.path().join(format!("{stem}.st.glb")));
        convert(&ply, &ours);
        splat_transform(&tool, &ply, &theirs);
        let mut dumps = Vec::new();
        for glb in [&ours, &theirs] {
            let npz = glb.with_extension("npz");
            let script = common::client_script("blender_splat_dump.py");
            common::run_python(
                &py313,
                &std::fs::read_to_string(&script).unwrap(),
                &[glb.to_str().unwrap(), npz.to_str().unwrap()],
            );
            dumps.push(npz);
        }
        let report: serde_json::Value = serde_json::from_str(&common::run_python(
            &py,
            COMPARE,
            &[dumps[0].to_str().unwrap(), dumps[1].to_str().unwrap()],
        ))
        .unwrap();
        assert_eq!(report["keys_a"], report["keys_b"], "{stem}: the same attributes");
        let count = report["count"][0].as_u64().unwrap();
        assert_eq!(report["count"][0], report["count"][1]);
        assert_eq!(count as usize, formats::read_cloud(&ply).unwrap().len(), "{stem}: every Gaussian");
        let keys: Vec<&str> = report["keys_a"].as_array().unwrap().iter().map(|k| k.as_str().unwrap()).collect();
        for needed in ["position", "scale", "rotation", "radiance:base"] {
            assert!(keys.contains(&needed), "{stem}: Blender made no `{needed}`: {keys:?}");
        }
        if stem == "sh3" {
            assert!(keys.contains(&"radiance:sh_14"), "{stem}: SH degree 3 as radiance:sh_0..14: {keys:?}");
        }
        for (k, d) in report["diff"].as_object().unwrap() {
            assert!(d.as_f64().unwrap() < 2e-6, "{stem}: Blender's `{k}` differs by {d}: {report}");
        }
    }
}

#[test]
fn broken_glb_fails_naming_the_file_and_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.glb");
    convert(&donut(), &good);
    let bytes = std::fs::read(&good).unwrap();
    let bad = dir.path().join("cut.glb");
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let out_path = dir.path().join("out.ply");
    let out = common::splatbake().arg("convert").arg(&bad).arg("-o").arg(&out_path).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("cut.glb") && err.contains("GLB length"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out_path.exists());
}

/// The independent check's report for one file: `{errors: [...], primitives: N}`.
fn ratified_check(py: &Path, file: &Path) -> serde_json::Value {
    let script = std::fs::read_to_string(common::client_script("khr_gaussian_splatting_check.py")).unwrap();
    serde_json::from_str(&common::run_python(py, &script, &[file.to_str().unwrap()])).unwrap()
}

#[test]
fn our_glb_gltf_and_spz_glb_pass_an_independent_check_of_the_ratified_rules() {
    let Some(py) = common::python_with(&["jsonschema", "numpy"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let sh3 = sh3_ply(dir.path());
    let files: [(&Path, &str, &[&str]); 5] = [
        (&donut(), "donut.glb", &[]),
        (&sh3, "sh3.glb", &[]),
        (&sh3, "sh3.gltf", &[]),
        (&sh3, "sh3.spz.glb", &["--gltf-spz"]),
        (&donut(), "donut.spz.gltf", &["--gltf-spz"]),
    ];
    for (input, name, flags) in files {
        let out = dir.path().join(name);
        convert_with(input, &out, flags);
        let report = ratified_check(&py, &out);
        assert_eq!(report["primitives"], 1, "{name}: {report}");
        assert_eq!(report["errors"], serde_json::json!([]), "{name}: {report}");
    }
    // The check can fail: a colour space the extension does not define, a partial SH degree.
    let bad = dir.path().join("bad.gltf");
    let mut j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("sh3.gltf")).unwrap()).unwrap();
    let prim = &mut j["meshes"][0]["primitives"][0];
    prim["extensions"]["KHR_gaussian_splatting"]["colorSpace"] = "acescg".into();
    prim["attributes"].as_object_mut().unwrap().remove("KHR_gaussian_splatting:SH_DEGREE_2_COEF_3");
    std::fs::write(&bad, serde_json::to_vec(&j).unwrap()).unwrap();
    let report = ratified_check(&py, &bad);
    let errors = report["errors"].to_string();
    assert!(errors.contains("colorSpace") || errors.contains("acescg"), "{report}");
    assert!(errors.contains("partially defined"), "{report}");
}

/// Python: the SPZ blob of a `_spz_2` `.glb` written to a `.spz` file (parsed from the GLB
/// and its JSON independently of splatbake).
const EXTRACT_SPZ: &str = r#"
import json, struct, sys
data = open(sys.argv[1], "rb").read()
(jlen,) = struct.unpack_from("<I", data, 12)
doc = json.loads(data[20:20 + jlen])
binary = data[20 + jlen + 8:]
ext = doc["meshes"][0]["primitives"][0]["extensions"]["KHR_gaussian_splatting"]["extensions"]
view = doc["bufferViews"][ext["KHR_gaussian_splatting_compression_spz_2"]["bufferView"]]
start = view.get("byteOffset", 0)
open(sys.argv[2], "wb").write(binary[start:start + view["byteLength"]])
print(view["byteLength"])
"#;

#[test]
fn spz_compressed_glb_validates_and_its_blob_decodes_in_splat_transform() {
    let (Some(tool), Some(node), Some(py)) =
        (common::splat_transform(), common::node_with("gltf-validator"), common::python())
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("donut.spz.glb");
    convert_with(&donut(), &glb, &["--gltf-spz"]);
    let plain = dir.path().join("donut.glb");
    convert(&donut(), &plain);
    let (spz_len, plain_len) = (std::fs::metadata(&glb).unwrap().len(), std::fs::metadata(&plain).unwrap().len());
    assert!(spz_len * 4 < plain_len, "SPZ glTF {spz_len} bytes vs plain {plain_len}");
    // gltf-validator: no issue but the extension's attribute names (it knows neither
    // extension), none for the placeholder accessors without a bufferView.
    let report = validate(&node, &glb);
    let mut names = 0;
    for m in report["messages"].as_array().unwrap() {
        let (code, severity, pointer) = (m[0].as_str().unwrap(), m[1].as_i64().unwrap(), m[2].as_str().unwrap());
        if severity > 1 {
            continue;
        }
        assert!(
            code == "MESH_PRIMITIVE_INVALID_ATTRIBUTE" && pointer.contains("/attributes/KHR_gaussian_splatting:"),
            "unexpected issue {m}"
        );
        names += 1;
    }
    assert_eq!(names, 4, "{report}");
    // The blob, taken out by Python, is an SPZ that splat-transform reads: the donut's
    // positions within SPZ's 12-bit fixed point, in SPZ's own RUB frame (splat-transform
    // reports SPZ as stored), which is what packing the glTF frame (LUF) as the draft asks gives:
    // PLY (x, y, z) → glTF (-x, -y, z) → RUB (x, -y, -z).
    let spz = dir.path().join("blob.spz");
    common::run_python(&py, EXTRACT_SPZ, &[glb.to_str().unwrap(), spz.to_str().unwrap()]);
    let theirs = common::splat_transform_positions(&tool, &spz, &dir.path().join("blob.csv"));
    let source = formats::read_cloud(&donut()).unwrap();
    assert_eq!(theirs.len(), source.len());
    for (i, p) in theirs.iter().enumerate() {
        for a in 0..3 {
            let want = [1.0, -1.0, -1.0][a] * source.positions[i][a] as f64;
            assert!((p[a] - want).abs() <= 1.0 / 4096.0, "Gaussian {i} axis {a}: {} vs {want}", p[a]);
        }
    }
    // And our reader agrees with splat-transform's decode of the same blob.
    let ours = formats::read_cloud(&glb).unwrap();
    for (i, p) in theirs.iter().enumerate() {
        for a in 0..3 {
            let want = [1.0, -1.0, -1.0][a] * ours.positions[i][a] as f64;
            assert!((p[a] - want).abs() <= 1e-5, "Gaussian {i} axis {a}");
        }
    }
}
