//! Shared test helpers: where the real fixtures and the real clients are.
//!
//! Client tests (Blender, usd-core, mcap, splat-transform, OpenVDB) skip with a message when a
//! client is missing — unless `SPLATBAKE_TEST_CLIENTS=1` (set by `scripts/test.sh` and CI), where a
//! missing client is a failure, so CI can never pass by skipping.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// `../shared/fixtures/real` beside the checkout (never copied into the repository).
pub fn real_fixtures() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let candidates = [here.join("../shared/fixtures/real"), here.join("shared/fixtures/real")];
    for c in &candidates {
        if c.is_dir() {
            return c.clone();
        }
    }
    panic!("real fixtures not found at {}", candidates[0].display());
}

/// A file of the real fixtures (`splats/donut_sh0.ply`, `gltf/...`).
pub fn real_fixture(rel: &str) -> PathBuf {
    real_fixtures().join(rel)
}

/// A glTF of the real fixtures by name.
pub fn real_gltf(name: &str) -> PathBuf {
    real_fixtures().join("gltf").join(name)
}

/// The real donut capture (SH degree 0).
pub fn donut() -> PathBuf {
    real_fixtures().join("splats/donut_sh0.ply")
}

/// A scene of the repository's `fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures").join(name)
}

/// A synthetic cloud of `n` Gaussians of SH `degree` on a smooth curve, with varied scales,
/// rotations and opacities; `rest(i, k)` is coefficient `k` of Gaussian `i`'s higher SH bands.
pub fn synthetic_cloud(n: usize, degree: u8, rest: impl Fn(usize, usize) -> f32) -> splatbake::gaussians::Cloud {
    let mut c = splatbake::gaussians::Cloud::with_capacity(n, degree);
    let per = c.sh_rest_per_channel() * 3;
    for i in 0..n {
        let t = i as f32;
        c.positions.push([(t * 0.37).sin(), (t * 0.11).cos() * 2.0 + 0.25, t * 0.01 - 1.0]);
        c.scales.push([0.01 + (t * 0.3).sin().abs() * 0.1, 0.02, 0.03]);
        c.rotations.push(splatbake::formats::normalize_quat([1.0, (t * 0.2).sin(), 0.3, -(t * 0.7).cos()]));
        c.opacities.push(0.05 + 0.9 * ((t * 0.13).sin() * 0.5 + 0.5));
        c.sh_dc.push([(t * 0.5).sin(), 0.2, -0.4]);
        c.sh_rest.extend((0..per).map(|k| rest(i, k)));
        c.material_ids.push(0);
        c.interior.push(false);
    }
    c
}

/// Every higher SH coefficient distinct (`synthetic_cloud`'s usual bands).
pub fn distinct_sh(i: usize, k: usize) -> f32 {
    ((i as f32 + k as f32) * 0.77).sin() * 0.3
}

/// The built `splatbake` binary.
pub fn splatbake() -> Command {
    Command::new(env!("CARGO_BIN_EXE_splatbake"))
}

fn clients_required() -> bool {
    std::env::var("SPLATBAKE_TEST_CLIENTS").is_ok_and(|v| v == "1")
}

/// Skips (returns None) or fails, per `SPLATBAKE_TEST_CLIENTS`, when a client is missing.
pub fn require_client(what: &str, found: Option<PathBuf>) -> Option<PathBuf> {
    match found {
        Some(p) => Some(p),
        None if clients_required() => {
            panic!("{what} is required (SPLATBAKE_TEST_CLIENTS=1) but was not found; run scripts/test.sh")
        }
        None => {
            eprintln!("skipping: {what} not found (scripts/test.sh installs it)");
            None
        }
    }
}

/// The Python with the client packages (`SPLATBAKE_PYTHON`, else `.venv/bin/python`).
pub fn python() -> Option<PathBuf> {
    let p = std::env::var_os("SPLATBAKE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python"));
    require_client("the client Python venv", p.is_file().then_some(p))
}

/// The Blender 5.3.1 Python (`SPLATBAKE_PYTHON313`, else `.venv313/bin/python`): bpy 5.3 needs
/// Python 3.13, so it has a venv of its own (scripts/test.sh makes it from pyenv's 3.13).
pub fn python313() -> Option<PathBuf> {
    let p = std::env::var_os("SPLATBAKE_PYTHON313")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv313/bin/python"));
    let ok = p.is_file()
        && Command::new(&p)
            .args(["-c", "import bpy, numpy; assert bpy.app.version >= (5, 3, 0)"])
            .status()
            .is_ok_and(|s| s.success());
    require_client("Blender 5.3 (bpy 5.3.1 in the Python 3.13 venv)", ok.then_some(p))
}

/// Every Blender the add-on is tested in: 5.0.1 (the client venv) and 5.3.1 (`python313`).
/// Each is required under `SPLATBAKE_TEST_CLIENTS=1`; otherwise the missing ones are skipped.
pub fn blender_pythons() -> Vec<PathBuf> {
    [python_with(&["bpy", "numpy"]), python313()].into_iter().flatten().collect()
}

/// Python, if it can import every module in `modules`.
pub fn python_with(modules: &[&str]) -> Option<PathBuf> {
    let py = python()?;
    let ok =
        Command::new(&py).arg("-c").arg(format!("import {}", modules.join(", "))).status().is_ok_and(|s| s.success());
    require_client(&format!("Python modules {modules:?}"), ok.then_some(py))
}

/// `splat-transform` from npm (`SPLATBAKE_SPLAT_TRANSFORM`, else `node_modules/.bin`).
pub fn splat_transform() -> Option<PathBuf> {
    let p = std::env::var_os("SPLATBAKE_SPLAT_TRANSFORM")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("node_modules/.bin/splat-transform"));
    require_client("@playcanvas/splat-transform", p.is_file().then_some(p))
}

/// `gltf-transform` from npm (`@gltf-transform/cli`, which carries Google's Draco encoder).
pub fn gltf_transform() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("node_modules/.bin/gltf-transform");
    require_client("@gltf-transform/cli", p.is_file().then_some(p))
}

/// Runs a Python snippet with the client venv; panics with its output on failure.
pub fn run_python(py: &Path, script: &str, args: &[&str]) -> String {
    let out = Command::new(py).arg("-c").arg(script).args(args).output().expect("spawn python");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "python failed:\nstdout:\n{stdout}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// `node` with the repository's node_modules (for npm clients' JS APIs, e.g. gltf-validator).
pub fn node_with(package: &str) -> Option<PathBuf> {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let ok = here.join("node_modules").join(package).join("package.json").is_file()
        && Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    require_client(&format!("node with npm package `{package}`"), ok.then(|| PathBuf::from("node")))
}

/// A script under tests/clients/.
pub fn client_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/clients").join(name)
}

/// (x, y, z) of every row of splat-transform's CSV of `input` (written to `csv`; `-g cpu`, since
/// its SH k-means looks for a GPU otherwise).
pub fn splat_transform_positions(tool: &Path, input: &Path, csv: &Path) -> Vec<[f64; 3]> {
    let out = Command::new(tool).args(["-w", "-g", "cpu"]).arg(input).arg(csv).output().expect("spawn splat-transform");
    assert!(out.status.success(), "splat-transform {}: {}", input.display(), String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(csv).expect("read splat-transform's csv");
    let mut lines = text.lines();
    let names: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |n: &str| names.iter().position(|c| *c == n).unwrap_or_else(|| panic!("no column {n}"));
    let (x, y, z) = (col("x"), col("y"), col("z"));
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|s| s.parse().expect("a number")).collect();
            [v[x], v[y], v[z]]
        })
        .collect()
}

/// Bakes the real donut capture falling for 2 frames at 1/24 of its extent, writing `formats`
/// (TOML list items, e.g. `"ply", "mcap"`); returns the output folder inside `dir`.
pub fn bake_donut(dir: &Path, formats: &str) -> PathBuf {
    let source = real_fixtures().join("splats/donut_sh0.ply");
    let input = splatbake::formats::read_cloud(&source).expect("donut");
    let (lo, hi) = input.bounds().expect("bounds");
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let text = format!(
        "[simulation]\ndx = {dx}\nframes = 2\n[[materials]]\nname = \"dough\"\nmodel = \"fixed_corotated\"\nE = 5000.0\nnu = 0.3\nrho = 800.0\n\
         [[objects]]\nname = \"donut\"\nsource = \"{src}\"\nmaterial = \"dough\"\nvelocity = [0.0, 0.0, -1.0]\n\
         [output]\nformats = [{formats}]\n",
        dx = extent / 24.0,
        src = source.display()
    );
    let scene_path = dir.join("donut.toml");
    std::fs::write(&scene_path, text).expect("write scene");
    let out = dir.join("out");
    let o =
        splatbake().args(["--progress", "none", "bake"]).arg(&scene_path).arg("-o").arg(&out).output().expect("bake");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// Gives `scene` the lit, shadowed set-up the bit-identity and fault tests bake with: ambient
/// light, one directional light with its shadow, and a `width` × `height` camera.
pub fn light_the_jelly(scene: &mut splatbake::scene::Scene, width: u32, height: u32) {
    let lit: splatbake::scene::Scene = toml::from_str(&format!(
        r#"
ambient = [0.1, 0.1, 0.1]
[[lights]]
kind = "directional"
direction = [1.0, 0.35, -0.7]
[camera]
position = [0.0, -1.0, 0.4]
look_at = [0.0, 0.0, 0.1]
width = {width}
height = {height}
"#
    ))
    .expect("the lit set-up parses");
    (scene.lights, scene.ambient, scene.camera) = (lit.lights, lit.ambient, lit.camera);
}

/// A cube of particles `2 half` wide centred at `c`, on a lattice of spacing `sp` (cell-centred),
/// at rest, each holding its lattice cell's volume, all material 0.
pub fn particle_cube(c: [f64; 3], half: f64, sp: f64) -> splatbake::sim::frames::ParticleSetup {
    let n = (2.0 * half / sp).round() as usize;
    let mut s = splatbake::sim::frames::ParticleSetup::default();
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let p = [i, j, k].map(|q| q as f64);
                s.positions.push(std::array::from_fn(|a| (c[a] - half + (p[a] + 0.5) * sp) as f32));
                s.velocities.push([0.0; 3]);
                s.volumes.push((sp * sp * sp) as f32);
                s.material_ids.push(0);
            }
        }
    }
    s
}

/// The collider sweeps' shared scene head: a 1 × 1 × 0.6 m room at `dx`, 24 fps, `frames`
/// frames, gelatine (fixed-corotated, E 20 kPa, ρ 1000) and a slip ground (friction 0.3); the
/// test appends its mesh collider.
pub fn gelatine_room_scene(dx: f64, frames: u32) -> String {
    format!(
        r#"
[simulation]
dx = {dx}
fps = 24
frames = {frames}
domain_min = [-0.1, -0.1, -0.1]
domain_max = [0.9, 0.9, 0.5]

[[materials]]
name = "gelatine"
model = "fixed_corotated"
E = 2.0e4
nu = 0.3
rho = 1000.0

[[colliders]]
kind = "ground"
mode = "slip"
friction = 0.3
"#
    )
}
