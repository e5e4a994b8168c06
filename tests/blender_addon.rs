//! The Blender add-on in real Blender (the `bpy` 5.0.1 wheel in the client venv).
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
    let out = Command::new(py)
        .arg(repo().join("blender_addon/tests").join(script))
        .args(args)
        .env("BLENDER_USER_RESOURCES", user)
        .env("SPLATBAKE_BIN", env!("CARGO_BIN_EXE_splatbake"))
        .env("SPLATBAKE_REAL_SPLAT", common::real_fixtures().join("splats/donut_sh0.ply"))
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
    serde_json::from_str(line).expect("RESULT is JSON")
}

/// Runs `e2e.py` in `mode` and re-checks what it produced from Rust.
fn end_to_end(mode: &str) -> Option<Value> {
    let py = common::python_with(&["bpy", "numpy"])?;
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

    // Every attribute of the INRIA layout arrived, material_id included, on every checked frame.
    let attrs: Vec<&str> = result["attributes"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    for a in [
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
    ] {
        assert!(attrs.contains(&a), "attribute {a} missing: {attrs:?}");
    }
    let compared = result["compared"].as_array().unwrap();
    assert_eq!(compared.len(), 3);
    assert!(compared.iter().all(|c| c["attributes_compared"].as_u64().unwrap() >= 10));

    // The headless render is not blank, read back independently of Blender.
    let img = image::open(work.join("render.png")).expect("render.png").to_rgb8();
    let lit = img.pixels().filter(|p| p.0.iter().any(|&c| c > 12)).count();
    let total = (img.width() * img.height()) as usize;
    assert!(lit * 100 > total, "render is blank: {lit} of {total} pixels lit");
    assert!(lit * 2 < total, "render is all lit ({lit} of {total}): the background did not render black");
    Some(result)
}

#[test]
fn addon_exports_imports_and_renders_a_ply_sequence() {
    let Some(result) = end_to_end("handmade") else { return };
    assert_eq!(result["points"], 216);
    assert_eq!(result["splat_import"]["splats"], 45624, "the real capture imported through the add-on");
    let error = result["error_verbatim"].as_str().unwrap();
    assert!(error.contains("error"), "the baker's error was not shown: {error}");
}

/// The whole loop with the real baker: `bpy.ops.splatbake.bake()` (the operator's synchronous
/// path), JSON progress, a cancel mid-bake (SIGINT, as Esc does) and `--resume`, then the PLY, VDB
/// and USD caches imported.
#[test]
fn addon_bakes_cancels_resumes_and_imports_with_the_real_baker() {
    let help = common::splatbake().args(["bake", "--help"]).output().expect("spawn splatbake");
    assert!(help.status.success(), "this test needs the `splatbake bake` subcommand (the bake stage, issue 4)");
    let Some(result) = end_to_end("bake") else { return };
    assert!(result["progress_events"].as_u64().unwrap() > 0, "no JSON progress reached the operator");
    assert_eq!(result["last_progress"]["stage"], "simulate");
    let kept = result["kept_after_cancel"].as_u64().unwrap();
    assert!(kept >= 2, "cancel kept {kept} frames");
    assert!(result["resumed_from_frame"].as_u64().unwrap() >= 1, "resume restarted from scratch");
    let grids: Vec<&str> = result["vdb_grids"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    assert!(grids.contains(&"density"), "VDB grids {grids:?}");
    let usd_points: u64 = result["usd_points"].as_array().unwrap().iter().filter_map(Value::as_u64).sum();
    assert_eq!(usd_points, result["points"].as_u64().unwrap(), "USD points vs PLY points");
    assert!(!result["error_verbatim"].as_str().unwrap().is_empty());
}

#[test]
fn addon_installs_as_an_extension_and_its_parts_hold() {
    let Some(py) = common::python_with(&["bpy", "numpy"]) else { return };
    let tmp = tempfile::tempdir().expect("tempdir");
    let zip = build_zip(&py, tmp.path());
    let work = tmp.path().join("work");
    let user = tmp.path().join("blender-user");
    let result = run_driver(&py, "unit.py", &[&zip, &work], &user);
    assert_eq!(result["extension"], "bl_ext.user_default.splatbake");
}
