//! The Blender add-on in real Blender: every test runs in both `bpy` 5.0.1 (the client venv,
//! Python 3.11: splats as a mesh + Geometry Nodes) and `bpy` 5.3.1 (`.venv313`, Python 3.13:
//! Blender's native Gaussian splats), see `common::blender_pythons`.
//!
//! Each test builds the add-on zip with `scripts/build_addon.py`, points `BLENDER_USER_RESOURCES`
//! at a temporary folder (so nothing touches the user's Blender), and runs a driver script from
//! `blender_addon/tests/` that installs the zip, asserts inside Blender and prints `RESULT {json}`.
//! The Rust side checks the outputs again with its own readers (the exported scene with the
//! scene parser, the render with the `image` crate).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn build_zip(py: &Path, dir: &Path) -> PathBuf {
    let zip = dir.join("splatbake-addon.zip");
    let out = Command::new(py).arg(repo().join("scripts/build_addon.py")).arg(&zip).output().expect("spawn python");
    assert!(out.status.success(), "build_addon.py failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(zip.is_file(), "no zip at {}", zip.display());
    zip
}

/// Runs a driver script under the client Python with a private Blender user folder.
fn run_driver(py: &Path, script: &str, args: &[&Path], user: &Path) -> Value {
    run_driver_with_output(py, script, args, user).0
}

/// [`run_driver`], also returning what the driver (and the add-on inside it) printed on stdout.
fn run_driver_with_output(py: &Path, script: &str, args: &[&Path], user: &Path) -> (Value, String) {
    let out = Command::new(py)
        .arg(repo().join("blender_addon/tests").join(script))
        .args(args)
        .env("BLENDER_USER_RESOURCES", user)
        .env("SPLATBAKE_BIN", env!("CARGO_BIN_EXE_splatbake"))
        .env("SPLATBAKE_REAL_SPLAT", common::real_fixtures().join("splats/donut_sh0.ply"))
        // The baker's USD writer needs usd-core, which only the 5.0.1 client venv carries.
        .env("SPLATBAKE_USD_PYTHON", common::python().unwrap_or_default())
        .output()
        .expect("spawn the client python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{script} failed:\nstdout:\n{stdout}\nstderr:\n{stderr}");
    let line = stdout
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("RESULT "))
        .unwrap_or_else(|| panic!("no RESULT from {script}:\n{stdout}"));
    (serde_json::from_str(line).expect("RESULT is JSON"), stdout.into_owned())
}

/// Runs `e2e.py` in `mode` in every Blender and re-checks what each produced from Rust.
fn end_to_end(mode: &str) -> Vec<Value> {
    common::blender_pythons().iter().map(|py| end_to_end_in(py, mode)).collect()
}

fn end_to_end_in(py: &Path, mode: &str) -> Value {
    let py = py.to_path_buf();
    let tmp = tempfile::tempdir().expect("tempdir");
    let zip = build_zip(&py, tmp.path());
    let work = tmp.path().join("work");
    let user = tmp.path().join("blender-user");
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_splatbake"));
    let result = run_driver(&py, "e2e.py", &[&zip, &work, &bin, Path::new(mode)], &user);

    // The add-on went into the private user folder, not anywhere else.
    assert!(
        user.join("scripts/addons/splatbake/__init__.py").is_file(),
        "add-on not installed under BLENDER_USER_RESOURCES"
    );

    // The exported scene parses and validates with the crate's own loader.
    let scene_path = work.join("bake/scene.toml");
    let scene = splatbake::scene::load_scene(&scene_path).unwrap_or_else(|e| panic!("exported scene: {e}"));
    assert_eq!(scene.simulation.frames, 3, "frames 1..=4: the initial state and 3 simulated frames");
    assert_eq!(scene.objects.len(), 2);
    assert_eq!(scene.colliders.len(), 2);
    assert_eq!(scene.materials.len(), 3, "jelly, watermelon flesh and seed");

    // Every attribute arrived, material_id included, on every checked frame: the INRIA layout
    // (5.0: a mesh's attributes) or Blender's native splat attributes (5.3).
    let attrs: Vec<&str> = result["attributes"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    let native = result["native"].as_bool().unwrap();
    let blender = &result["blender"];
    assert_eq!(native, blender[0].as_u64() == Some(5) && blender[1].as_u64().unwrap() >= 3, "path for {blender}");
    let expected: &[&str] = if native {
        &["radiance:base", "scale", "rotation", "radiance:sh_0", "material_id"]
    } else {
        &[
            "opacity",
            "scale_0",
            "scale_1",
            "scale_2",
            "rot_0",
            "rot_1",
            "rot_2",
            "rot_3",
            "f_dc_0",
            "f_dc_1",
            "f_dc_2",
            "material_id",
        ]
    };
    for a in expected {
        if *a == "radiance:sh_0" && mode == "bake" {
            continue; // the baked shapes carry no higher SH bands
        }
        assert!(attrs.contains(a), "Blender {blender}: attribute {a} missing: {attrs:?}");
    }
    let compared = result["compared"].as_array().unwrap();
    assert_eq!(compared.len(), 3);
    let least = if native { 4 } else { 10 };
    assert!(compared.iter().all(|c| c["attributes_compared"].as_u64().unwrap() >= least), "{compared:?}");

    // The headless render is not blank, read back independently of Blender.
    let img = image::open(work.join("render.png")).expect("render.png").to_rgb8();
    let lit = img.pixels().filter(|p| p.0.iter().any(|&c| c > 12)).count();
    let total = (img.width() * img.height()) as usize;
    assert!(lit * 100 > total, "render is blank: {lit} of {total} pixels lit");
    assert!(lit * 2 < total, "render is all lit ({lit} of {total}): the background did not render black");
    result
}

#[test]
fn addon_exports_imports_and_renders_a_ply_sequence() {
    for result in end_to_end("handmade") {
        assert_eq!(result["points"], 216);
        assert_eq!(result["splat_import"]["splats"], 45624, "the real capture imported through the add-on");
        let error = result["error_verbatim"].as_str().unwrap();
        assert!(error.contains("error"), "the baker's error was not shown: {error}");
    }
}

/// The whole loop with the real baker: `bpy.ops.splatbake.bake()` (the operator's synchronous
/// path), JSON progress, a cancel mid-bake (SIGINT, as Esc does) and `--resume`, then the PLY, VDB
/// and USD caches imported.
#[test]
fn addon_bakes_cancels_resumes_and_imports_with_the_real_baker() {
    let help = common::splatbake().args(["bake", "--help"]).output().expect("spawn splatbake");
    assert!(help.status.success(), "this test needs the `splatbake bake` subcommand (the bake stage, issue 4)");
    for result in end_to_end("bake") {
        check_bake(&result);
    }
}

fn check_bake(result: &Value) {
    assert!(result["progress_events"].as_u64().unwrap() > 0, "no JSON progress reached the operator");
    assert_eq!(result["last_progress"]["stage"], "simulate");
    let kept = result["kept_after_cancel"].as_u64().unwrap();
    assert!(kept >= 2, "cancel kept {kept} frames");
    assert!(result["resumed_from_frame"].as_u64().unwrap() >= 1, "resume restarted from scratch");
    let grids: Vec<&str> = result["vdb_grids"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    assert!(grids.contains(&"density"), "VDB grids {grids:?}");
    let usd_points: u64 = result["usd_points"].as_array().unwrap().iter().filter_map(Value::as_u64).sum();
    assert_eq!(usd_points, result["points"].as_u64().unwrap(), "USD points vs PLY points");
    if result["native"].as_bool().unwrap() {
        // Blender 5.3 reads the ParticleField itself; its last sample matched the last PLY frame.
        assert_eq!(result["usd_native_last_frame"], true);
    }
    assert!(!result["error_verbatim"].as_str().unwrap().is_empty());
}

#[test]
fn addon_installs_as_an_extension_and_its_parts_hold() {
    for py in common::blender_pythons() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let zip = build_zip(&py, tmp.path());
        let work = tmp.path().join("work");
        let user = tmp.path().join("blender-user");
        let result = run_driver(&py, "unit.py", &[&zip, &work], &user);
        assert_eq!(result["extension"], "bl_ext.user_default.splatbake");
        assert_eq!(result["size_label"], "Cache on disk: 2.6 MB (relit/ 1.1 MB)");
    }
}

fn matrix3(v: &Value) -> [[f32; 3]; 3] {
    let m = |r: usize, c: usize| v[r][c].as_f64().unwrap() as f32;
    [[m(0, 0), m(0, 1), m(0, 2)], [m(1, 0), m(1, 1), m(1, 2)], [m(2, 0), m(2, 1), m(2, 2)]]
}

fn mul(a: &[[f32; 3]; 3], d: [f32; 3]) -> [f32; 3] {
    [0, 1, 2].map(|r| a[r][0] * d[0] + a[r][1] * d[1] + a[r][2] * d[2])
}

/// Blender 5.3's native splats both ways (`native.py`): import equal to Blender's own, export of
/// edited, duplicated and transformed objects. Re-checked here with the crate's reader and its
/// own SH evaluator: the exported radiance seen from `A d` is the source's seen from `d`, for
/// every band up to degree 3 (a turned and mirrored object), and the positions moved by `A`.
#[test]
fn addon_native_splats_import_like_blender_and_export_edits_in_blender_5_3() {
    let Some(py) = common::python313() else { return };
    let tmp = tempfile::tempdir().expect("tempdir");
    let zip = build_zip(&py, tmp.path());
    let work = tmp.path().join("work");
    let user = tmp.path().join("blender-user");
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_splatbake"));
    let result = run_driver(&py, "native.py", &[&zip, &work, &bin], &user);
    let import = result["import"].as_array().unwrap();
    assert_eq!(import.len(), 3);
    assert!(import.iter().all(|c| c["attributes"].as_u64().unwrap() >= 19), "degree 3 + material_id: {import:?}");

    let edited = splatbake::formats::read_cloud(Path::new(result["edited"]["ply"].as_str().unwrap())).unwrap();
    assert_eq!(edited.len(), result["edited"]["points"].as_u64().unwrap() as usize, "exactly the edited points");

    let turned = &result["turned"];
    let src = splatbake::formats::read_cloud(Path::new(turned["source"].as_str().unwrap())).unwrap();
    let out = splatbake::formats::read_cloud(Path::new(turned["ply"].as_str().unwrap())).unwrap();
    assert_eq!((src.len(), src.sh_degree, out.sh_degree), (out.len(), 3, 3));
    let a = matrix3(&turned["matrix"]);
    let t = [0, 1, 2].map(|r| turned["matrix"][r][3].as_f64().unwrap() as f32);
    let per = src.sh_rest_per_channel() * 3;
    let dirs = [[0.0, 0.0, 1.0], [0.6, -0.8, 0.0], [-0.48, 0.6, 0.64], [0.36, 0.48, -0.8]];
    let mut worst = 0.0f32;
    for i in 0..src.len() {
        let p = mul(&a, src.positions[i]);
        for k in 0..3 {
            assert!((p[k] + t[k] - out.positions[i][k]).abs() < 1e-5, "position {i}");
        }
        for d in dirs {
            let before = splatbake::gaussians::sh::evaluate(3, src.sh_dc[i], &src.sh_rest[i * per..(i + 1) * per], d);
            let after =
                splatbake::gaussians::sh::evaluate(3, out.sh_dc[i], &out.sh_rest[i * per..(i + 1) * per], mul(&a, d));
            for c in 0..3 {
                worst = worst.max((before[c] - after[c]).abs());
            }
        }
    }
    assert!(worst < 1e-4, "exported SH seen from A d differs from the source's from d by {worst}");
    // And the bands really turned: the unrotated coefficients would not pass.
    let moved = (0..src.len()).any(|i| (src.sh_rest[i * per] - out.sh_rest[i * per]).abs() > 1e-3);
    assert!(moved, "SH coefficients unchanged by the rotation");
    assert!(Path::new(result["spz"].as_str().unwrap()).is_file());
}

/// A bake's SPZ frame sequence (issue 18) through the add-on in both Blenders: imported on
/// request beside PLY frames and by default when they are the only frames, stepped frame by
/// frame, each landing where the bake's PLY frame is; in 5.3 equal to Blender's own SPZ importer
/// attribute for attribute, a degree-3 file included (`blender_addon/tests/spz_sequence.py`).
#[test]
fn addon_imports_a_bakes_spz_sequence_frame_by_frame() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let bake = common::bake_donut(tmp.path(), "\"ply\", \"spz\"");
    let only = tmp.path().join("spz_only");
    std::fs::create_dir_all(only.join("spz")).unwrap();
    for entry in std::fs::read_dir(bake.join("spz")).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, only.join("spz").join(path.file_name().unwrap())).unwrap();
    }
    let sh3 = tmp.path().join("sh3.spz");
    let mut cloud = splatbake::gaussians::Cloud::with_capacity(64, 3);
    for i in 0..64u32 {
        let f = |k: u32| (((i * 7919 + k * 104_729) % 1000) as f32 / 1000.0) - 0.5;
        cloud.positions.push([f(1), f(2), f(3)]);
        cloud.scales.push([0.01 + 0.02 * f(4).abs(), 0.02, 0.03]);
        cloud.rotations.push([1.0, f(5), f(6), f(7)]);
        cloud.opacities.push(0.5 + f(8).abs());
        cloud.sh_dc.push([f(9), f(10), f(11)]);
        cloud.sh_rest.extend((0..45).map(|k| 1.6 * f(12 + k)));
        cloud.material_ids.push(0);
        cloud.interior.push(false);
    }
    splatbake::formats::write_cloud(&sh3, &cloud).unwrap();
    let pythons = common::blender_pythons();
    assert_eq!(pythons.len(), 2, "both Blenders");
    for py in pythons {
        let run = tmp.path().join(format!("run-{}", py.display().to_string().len()));
        let zip = build_zip(&py, &run);
        let result = run_driver(&py, "spz_sequence.py", &[&zip, &bake, &only, &sh3], &run.join("blender-user"));
        let frames = result["frames"].as_array().unwrap();
        assert_eq!(frames.len(), 3, "{result}");
        let least = if result["native"].as_bool().unwrap() { 4 } else { 12 };
        assert!(frames.iter().all(|f| f["attributes_compared"].as_u64().unwrap() >= least), "{result}");
        assert_eq!(result["spz_only_points"].as_u64().unwrap() as usize, cloud_len(&bake));
        if result["native"].as_bool().unwrap() {
            assert!(result["sh3_attributes_compared"].as_u64().unwrap() >= 4 + 15, "{result}");
        }
        assert!(result["damaged_error"].as_str().unwrap().contains("damaged.spz"));
    }
}

fn cloud_len(bake: &Path) -> usize {
    splatbake::formats::read_cloud(&bake.join("ply/frame_0000.ply")).unwrap().len()
}

/// The add-on names the setting to fix when a bake cannot start (a missing or non-executable
/// binary, a missing USD Python, an unwritable bake folder, a bake folder relative to an unsaved
/// .blend file), never a bare errno.
#[test]
fn addon_errors_name_the_setting_to_fix() {
    for py in common::blender_pythons() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let zip = build_zip(&py, tmp.path());
        let work = tmp.path().join("work");
        let user = tmp.path().join("blender-user");
        let bin = PathBuf::from(env!("CARGO_BIN_EXE_splatbake"));
        let result = run_driver(&py, "errors.py", &[&zip, &work, &bin], &user);
        for (case, message) in result.as_object().expect("messages") {
            let m = message.as_str().unwrap_or_default();
            assert!(!m.contains("Errno"), "{case}: {m}");
            assert!(m.contains("Preferences > Add-ons > splatbake") || m.contains("'Bake folder'"), "{case}: {m}");
        }
        assert_eq!(result.as_object().map(|o| o.len()), Some(6), "{result}");
    }
}

/// A bake's `bake.splat4d` plays frame by frame through the add-on in both Blenders, each shown
/// frame within 1e-3 of the extent of the PLY frame of that number
/// (`blender_addon/tests/splat4d_sequence.py`).
#[test]
fn addon_plays_a_bakes_splat4d_frame_by_frame() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let bake = common::bake_donut(tmp.path(), "\"ply\", \"splat4d\"");
    let only = tmp.path().join("splat4d_only");
    std::fs::create_dir_all(&only).unwrap();
    std::fs::copy(bake.join("bake.splat4d"), only.join("bake.splat4d")).unwrap();
    let sh = tmp.path().join("sh3");
    std::fs::create_dir_all(&sh).unwrap();
    write_sh_splat4d(&sh);
    let pythons = common::blender_pythons();
    if std::env::var_os("SPLATBAKE_TEST_CLIENTS").is_some() {
        assert_eq!(pythons.len(), 2, "both Blenders");
    }
    for py in pythons {
        let run = tmp.path().join(format!("run-{}", py.display().to_string().len()));
        let zip = build_zip(&py, &run);
        let result = run_driver(&py, "splat4d_sequence.py", &[&zip, &bake, &only, &sh], &run.join("blender-user"));
        assert!(result["sh3_error"].as_f64().unwrap() < 1e-4, "{result}");
        assert_eq!(result["frames"].as_array().unwrap().len(), 4, "{result}");
        assert_eq!(result["only_points"].as_u64().unwrap() as usize, cloud_len(&bake));
        assert!(result["damaged_error"].as_str().unwrap().contains("damaged.splat4d"));
        assert_eq!(result["v1_frames"], 4, "the version 1 fixture: {result}");
    }
}

/// A degree-3 `sh.splat4d` in `dir` with per-Gaussian SH rotations, and each frame as the crate
/// decodes it (`frame_K.ply`): the add-on's SH turn is compared with the crate's.
fn write_sh_splat4d(dir: &Path) {
    use splatbake::formats::splat4d::{FrameMotion, Splat4d, Splat4dEncoder, Splat4dOptions, Timeline};
    let c = common::synthetic_cloud(64, 3, common::distinct_sh);
    let path = dir.join("sh.splat4d");
    let file = std::fs::File::create(&path).unwrap();
    let tl = Timeline { first_frame: 0, fps: 24.0 };
    let opts = Splat4dOptions { keyframe_interval: 2, ..Default::default() };
    let mut enc = Splat4dEncoder::new(file, &path, &c, &c.positions, tl, false, opts).unwrap();
    for frame in 0..3 {
        let turns: Vec<[f32; 4]> = (0..64)
            .map(|i| {
                let a = 0.3 * (i as f32 + frame as f32);
                splatbake::formats::normalize_quat([a.cos(), a.sin(), 0.5 * a.sin(), -0.2])
            })
            .collect();
        let m = FrameMotion {
            positions: &c.positions,
            rotations: &c.rotations,
            scales: &c.scales,
            sh_rotations: Some(&turns),
            alpha: None,
        };
        enc.add_frame(&m).unwrap();
    }
    enc.finish().unwrap();
    let s4d = Splat4d::open(&path).unwrap();
    for k in 0..3 {
        splatbake::formats::write_cloud(&dir.join(format!("frame_{k}.ply")), &s4d.frame(k).unwrap()).unwrap();
    }
}

/// Issue 28, what the artist made reaches the scene file (`blender_addon/tests/production.py
/// export`), in both Blenders: a rotated, keyframed, subdivided Suzanne marked as a Mesh collider
/// goes out as `kind = "mesh"` with the evaluated mesh's triangle count (re-read by Blender's OBJ
/// importer) and a path whose last row turns it 90°; a shape-key deformation frame by frame; a
/// wall turned 45° as an oriented box; eased keys' derivative as the start velocity; a painted
/// vertex group and a pin; a plane and a slumping material warned about by name; `plan` takes it.
#[test]
fn addon_exports_what_the_artist_made() {
    for py in common::blender_pythons() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let zip = build_zip(&py, tmp.path());
        let work = tmp.path().join("work");
        let bin = PathBuf::from(env!("CARGO_BIN_EXE_splatbake"));
        let result = run_driver(&py, "production.py", &[&zip, &work, &bin, Path::new("export")], &tmp.path().join("u"));
        let mesh = &result["mesh_collider"];
        assert!(mesh["triangles"].as_u64().unwrap() > 900 * 4, "the subdivided Suzanne: {mesh}");
        assert!((mesh["turn_deg"].as_f64().unwrap() - 90.0).abs() < 1e-3, "{mesh}");
        assert_eq!(result["deforming_frames"], 25);
        assert!((result["wall"]["rotation_deg"].as_f64().unwrap() - 45.0).abs() < 1e-3);
        let v = &result["velocity"];
        assert!((v["mid_ease"][0].as_f64().unwrap() - 3.6).abs() < 0.01, "{v}");
        assert!((v["angular"][2].as_f64().unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-3, "{v}");
        assert_eq!(result["painted"]["pin_rows"], 25);
        assert!(result["flat_warning"].as_str().unwrap().starts_with("sheet is flat"));
        assert_eq!(result["plan_ok"], true);
    }
}

/// Issue 28's bake in both Blenders (`production.py bake`): a 0.5 m Suzanne with the Jelly
/// preset on a ground plane, 24 frames at dx 0.03. The scripted bake prints progress lines
/// (counted here, on the driver's stdout), is cancelled by Ctrl-C with its frames kept, resumes,
/// holds its shape (last-frame height ≥ 0.6× at rest), sinks no more than half a cell into the
/// ground, hides the source from render, and a rebake from frame 21 replaces the imported object.
#[test]
fn addon_bakes_a_jelly_suzanne_that_holds_and_talks() {
    for py in common::blender_pythons() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let zip = build_zip(&py, tmp.path());
        let work = tmp.path().join("work");
        let bin = PathBuf::from(env!("CARGO_BIN_EXE_splatbake"));
        let (result, stdout) = run_driver_with_output(
            &py,
            "production.py",
            &[&zip, &work, &bin, Path::new("bake")],
            &tmp.path().join("u"),
        );
        let lines = stdout.lines().filter(|l| l.starts_with("splatbake: frame ")).count();
        assert!(lines >= 3, "{lines} progress lines:\n{stdout}");
        assert!(stdout.lines().any(|l| l.contains("frame 24/24 (100%)")), "no final progress line:\n{stdout}");
        assert!(!stdout.lines().any(|l| l.trim_start().starts_with("{\"")), "raw JSON reached the terminal:\n{stdout}");
        let jelly = &result["jelly"];
        assert!(jelly["ratio"].as_f64().unwrap() >= 0.6, "{jelly}");
        assert!(jelly["lowest"].as_f64().unwrap() >= -0.015, "{jelly}");
        assert!(result["cancel"]["frames_kept"].as_u64().unwrap() >= 2, "{result}");
        assert_eq!(result["cancel"]["returncode"], 130, "{result}");
    }
}

/// Issue 28's artist scenes baked for real in both Blenders (`production.py sweep`), read back
/// from the cache's PLY frames: a Suzanne Mesh collider turning 90° in 0.5 s pushes a jelly cube
/// ≥ 5 cm with no splat deeper than one cell inside it in any frame (Blender's BVH of the
/// evaluated Suzanne at each frame is the reference); a bar painted with two materials by a vertex
/// group keeps the painted share on its top half; its pinned handle follows the keyframed lift.
#[test]
fn addon_bakes_a_sweep_a_painted_bar_and_a_pinned_handle() {
    for py in common::blender_pythons() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let zip = build_zip(&py, tmp.path());
        let work = tmp.path().join("work");
        let bin = PathBuf::from(env!("CARGO_BIN_EXE_splatbake"));
        let result = run_driver(&py, "production.py", &[&zip, &work, &bin, Path::new("sweep")], &tmp.path().join("u"));
        let sweep = &result["sweep"];
        eprintln!("{} {sweep}", py.display());
        assert!(sweep["pushed_m"].as_f64().unwrap() >= 0.05, "{sweep}");
        assert_eq!(sweep["core_violations"], 0, "{sweep}");
        assert!(sweep["pin_error_m"].as_f64().unwrap() < 0.0075, "{sweep}");
        let (painted, upper) = (sweep["painted_share"].as_f64().unwrap(), sweep["upper_share"].as_f64().unwrap());
        assert!((painted - upper).abs() < 0.1, "{sweep}");
    }
}

/// The add-on's watermelon presets (read from `presets.py` itself, at a 0.22 m melon's size) make a
/// fruit that bounces whole off the ground at 3 m/s, as docs/blender.md says, baked at dx 0.015 in
/// a box that holds the bounce. (A 12 m/s hard hit is not asserted: in that box it breaks the melon
/// into three pieces at dx 0.015 but not at 0.02 or 0.01, so "breaks on a hard hit" does not hold
/// under refinement; docs/blender.md gives the table.)
#[test]
fn fruit_presets_bounce_whole_on_a_drop() {
    let Some(py) = common::python() else { return };
    let presets = repo().join("blender_addon/splatbake/presets.py");
    let script = format!(
        "import importlib.util, json\nspec = importlib.util.spec_from_file_location('presets', {:?})\n\
         m = importlib.util.module_from_spec(spec)\nspec.loader.exec_module(m)\n\
         print(json.dumps({{k: m.at_size('watermelon_' + k, 0.22) for k in ('rind', 'flesh')}}))",
        presets.display().to_string()
    );
    let out = Command::new(&py).arg("-c").arg(&script).output().expect("python");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let p: Value = serde_json::from_slice(&out.stdout).expect("presets json");
    let material = |name: &str| {
        let m = &p[name];
        format!(
            "[[materials]]\nname = \"{name}\"\nmodel = \"nacc\"\nE = {}\nnu = {}\nrho = {}\nalpha0 = {}\nbeta = {}\nxi = {}\nM = {}\n",
            m["E"], m["nu"], m["rho"], m["alpha0"], m["beta"], m["xi"], m["M"]
        )
    };
    let dir = tempfile::tempdir().unwrap();
    let speed = 3.0;
    let scene = format!(
        "[simulation]\ndx = 0.015\nfps = 50.0\nframes = 20\n\
         domain_min = [-1.0, -1.0, -0.2]\ndomain_max = [1.0, 1.0, 2.5]\n{}{}\
         [[objects]]\nname = \"melon\"\nshape = {{ kind = \"ellipsoid\", radii = [0.11, 0.11, 0.15] }}\n\
         material = \"flesh\"\nvelocity = [0.0, 0.0, -{speed}]\n\
         transform = {{ translate = [0.0, 0.0, 0.12], rotate_deg = [0.0, 90.0, 0.0] }}\n\
         [[objects.segments]]\nby = \"depth\"\nmaterial = \"rind\"\nmax_depth = 0.015\n\
         [[colliders]]\nkind = \"ground\"\nmode = \"separate\"\nfriction = 0.3\n[output]\nformats = [\"ply\"]\n",
        material("flesh"),
        material("rind")
    );
    let path = dir.path().join(format!("melon_{speed}.toml"));
    std::fs::write(&path, scene).unwrap();
    let out_dir = dir.path().join(format!("out_{speed}"));
    let out = common::splatbake()
        .args(["bake", path.to_str().unwrap(), "-o", out_dir.to_str().unwrap(), "--progress", "none"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_str(&std::fs::read_to_string(out_dir.join("report.json")).unwrap()).unwrap();
    // A box too small for the bounce freezes pieces against it, which reads as fragments.
    let notes = report["notes"].as_array().map(|n| format!("{n:?}")).unwrap_or_default();
    assert!(!notes.contains("left the simulation domain"), "{speed} m/s: {notes}");
    let last = report["fragment_mass_fractions"].as_array().unwrap().last().unwrap().clone();
    let shares: Vec<f64> = last.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    eprintln!("{speed} m/s: fragments {shares:?}, shape {}", report["shape"][0]);
    let shape = &report["shape"][0];
    let grown = shape["end_body_extent_m"].as_f64().unwrap() / shape["rest_extent_m"].as_f64().unwrap();
    assert!(grown < 1.3, "{speed} m/s: the melon's body spread to {grown:.2}× its rest extent");
    assert!(shares.len() == 1 && shares[0] > 0.98, "the soft drop broke the melon: {shares:?}");
}
