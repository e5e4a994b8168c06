//! Every fixture scene and the demo baked at a tiny size, each cache opened by its real client
//! (Blender for PLY/VDB/USD, OpenVDB's Python module, usd-core's validators, Python mcap with
//! protobuf decoding, pymcap-cli doctor); resume after SIGKILL is bit-identical; a scene asking
//! for USD without usd-core fails before simulating; the report lists what the plan left out.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use splatbake::bake::{bake, BakeOptions, UsdPolicy};
use splatbake::report::progress::ProgressMode;
use splatbake::scene::{load_scene, OutputFormat, Scene};

use common::fixture;

/// The client Python with everything the cache checks import (None: skip, unless CI).
fn client_python() -> Option<PathBuf> {
    common::python_with(&["bpy", "pxr", "mcap", "mcap_protobuf", "foxglove_schemas_protobuf"])
}

/// Opens every cache in `dir` with its client; returns the script's output.
const CHECK_CACHES: &str = r#"
import sys, os, glob, json, struct
# usd-core's pxr first: bpy bundles an older USD of its own.
from pxr import Usd, UsdValidation, UsdVol, UsdGeom
out = sys.argv[1]
report = json.load(open(os.path.join(out, "report.json")))
n = report["particles"]
objects = report["objects"]
import bpy, re
# bpy.__file__ is .../bpy/<major.minor>/scripts/modules/bpy/__init__.py, whichever Blender it is;
# its bundled Python's site-packages (with openvdb) is under that version folder.
d = os.path.dirname(bpy.__file__)
while not re.fullmatch(r"\d+\.\d+", os.path.basename(d)):
    if os.path.dirname(d) == d:
        raise SystemExit(f"no Blender version folder above {bpy.__file__}")
    d = os.path.dirname(d)
sys.path.insert(0, os.path.join(d, "python", "lib", f"python{sys.version_info[0]}.{sys.version_info[1]}", "site-packages"))
import openvdb

plys = sorted(glob.glob(os.path.join(out, "ply", "*.ply")))
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.wm.ply_import(filepath=plys[-1])
mesh = bpy.context.selected_objects[0].data
assert len(mesh.vertices) == n, (len(mesh.vertices), n)
for a in ("f_dc_0", "opacity", "scale_0", "rot_0", "material_id", "nacc_alpha"):
    assert a in mesh.attributes, (a, list(mesh.attributes.keys()))
print("CACHE_PLY", len(plys), len(mesh.vertices))

vdbs = sorted(glob.glob(os.path.join(out, "vdb", "*.vdb")))
grids, _ = openvdb.readAll(vdbs[-1])
by = {g.name: g for g in grids}
assert by["density"].activeVoxelCount() > 0 and by["velocity"].activeVoxelCount() > 0
bpy.ops.wm.read_factory_settings(use_empty=True)
folder = os.path.dirname(vdbs[0])
bpy.ops.object.volume_import(filepath=vdbs[0], files=[{"name": os.path.basename(v)} for v in vdbs], directory=folder + "/")
vol = bpy.context.selected_objects[0].data
vol.grids.load()
assert sorted(g.name for g in vol.grids) == ["density", "velocity"]
print("VDB", len(vdbs), by["density"].activeVoxelCount(), vol.frame_duration)

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
topics = {}
with open(os.path.join(out, "bake.mcap"), "rb") as f:
    for schema, channel, message, proto in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
        topics[channel.topic] = topics.get(channel.topic, 0) + 1
        if channel.topic == "/splats":
            assert proto.count == n and len(proto.positions) == 12 * n
frames = len(plys)
for o in objects:
    assert topics["/objects/" + o["name"]] == frames, topics
assert topics["/splats"] == frames and topics["/diagnostics"] == frames and topics["/splats/static"] == 1
print("MCAP", sorted(topics.items()))

usd = os.path.join(out, "bake.usdc")
if os.path.exists(usd):
    stage = Usd.Stage.Open(usd)
    fields = [p for p in stage.Traverse() if p.IsA(UsdVol.ParticleField3DGaussianSplat)]
    points = [p for p in stage.Traverse() if p.IsA(UsdGeom.Points)]
    assert len(fields) == len(objects) and len(points) == len(objects)
    assert len(UsdVol.ParticleField3DGaussianSplat(fields[0]).GetPositionsAttr().GetTimeSamples()) == frames
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    errors = [e.GetErrorAsString() for e in ctx.Validate(stage) if not e.HasNoError()]
    assert not errors, errors
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=usd)
    imported = [o for o in bpy.data.objects if o.type in ("POINTCLOUD", "MESH")]
    assert len(imported) >= len(objects), [o.name for o in bpy.data.objects]
    print("USD", len(fields), len(imported))
print("ALL OK")
"#;

fn check_caches(py: &Path, out: &Path) -> String {
    let text = common::run_python(py, CHECK_CACHES, &[out.to_str().unwrap()]);
    assert!(text.contains("ALL OK"), "{text}");
    let doctor = py.with_file_name("pymcap-cli");
    let o = Command::new(&doctor).arg("doctor").arg(out.join("bake.mcap")).output().expect("pymcap-cli");
    assert!(
        o.status.success(),
        "pymcap-cli doctor: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    text
}

/// With the clients required, every cache of the bake in `out` opens in its client.
fn caches_open(out: &Path, frames: u32, name: &str) {
    if let Some(py) = client_python() {
        let text = check_caches(&py, out);
        assert!(text.contains(&format!("CACHE_PLY {} ", frames + 1)), "{name}: {text}");
    }
}

/// The fixture at a tiny size: `frames` frames, dx × `coarsen`.
fn tiny(name: &str, frames: u32, coarsen: f32, usd: bool) -> Scene {
    let mut scene = load_scene(&fixture(name)).unwrap();
    scene.simulation.frames = frames;
    scene.simulation.dx = scene.simulation.dx.map(|dx| dx * coarsen);
    if !usd {
        scene.output.formats.retain(|f| *f != OutputFormat::Usd);
    }
    scene
}

/// A plain bake into `out`: every frame, no progress, USD required (through `python`).
fn quiet_bake_options(out: &std::path::Path, python: Option<std::path::PathBuf>) -> BakeOptions {
    BakeOptions {
        out_dir: out.to_path_buf(),
        backend: None,
        frames: None,
        resume: false,
        progress: ProgressMode::None,
        python,
        usd_policy: UsdPolicy::Require,
        interrupt: Arc::new(AtomicBool::new(false)),
        force: false,
        keep_states: false,
        from_frame: None,
    }
}

fn bake_fixture(name: &str) {
    let py = client_python();
    let scene = tiny(name, 3, 1.25, py.is_some());
    let dir = tempfile::tempdir().unwrap();
    let opts = quiet_bake_options(dir.path(), py.clone());
    let report = bake(&scene, &fixture(name), &opts).unwrap();
    assert_eq!(report.diagnostics.len(), 4);
    // Fragments per frame: at rest every object is whole (touching objects make one piece).
    assert_eq!(report.fragments.len(), report.diagnostics.len());
    assert!(
        (1..=report.objects.len()).contains(&report.fragments[0]),
        "{:?} for {} objects",
        report.fragments,
        report.objects.len()
    );
    assert!(report.particles > 500, "{} particles", report.particles);
    // No lights in the fixtures: relighting and its normals are left out, with the reason.
    for stage in ["relight", "normals"] {
        let s = report.plan.iter().find(|s| s.name == stage).unwrap();
        assert_eq!(s.decision, "left out", "{stage}");
        assert!(s.reason.contains("no lights"), "{stage}: {}", s.reason);
    }
    assert!(!report.stage_wall_s.contains_key("relight") && !dir.path().join("relit").exists());
    let text = std::fs::read_to_string(dir.path().join("report.txt")).unwrap();
    assert!(text.contains("no lights in the scene"), "{text}");
    assert!(dir.path().join("energy.png").is_file() && dir.path().join("report.txt").is_file());
    assert!(!dir.path().join(".splatbake").exists(), "state folder left behind");
    for c in &report.caches {
        assert_eq!(c.sha256.len(), 64);
    }
    if let Some(py) = py {
        let out = check_caches(&py, dir.path());
        assert!(out.contains("CACHE_PLY 4 "), "{out}");
    }
}

#[test]
fn jelly_fixture_bakes_and_its_caches_open() {
    bake_fixture("jelly.toml");
}

#[test]
fn watermelon_fixture_bakes_and_its_caches_open() {
    bake_fixture("watermelon.toml");
}

#[test]
fn sand_castle_fixture_bakes_and_its_caches_open() {
    bake_fixture("sand_castle.toml");
}

#[test]
fn kiwi_blade_fixture_bakes_and_its_caches_open() {
    bake_fixture("kiwi_blade.toml");
}

#[test]
fn demo_bakes_prints_where_things_went_and_its_caches_open() {
    let Some(py) = client_python() else { return };
    let dir = tempfile::tempdir().unwrap();
    // The demo's 105 000 particles take minutes (BENCHMARKS.md); its pipeline is the same at 8 000.
    let out = common::splatbake()
        .args(["--progress", "none", "demo", "--particles", "8000", "-o"])
        .arg(dir.path())
        .env("SPLATBAKE_PYTHON", &py)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("Blender") && stdout.contains("Foxglove") && stdout.contains("bake.usdc"), "{stdout}");
    let text = check_caches(&py, dir.path());
    let frames: usize =
        text.lines().find_map(|l| l.strip_prefix("CACHE_PLY ")).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(frames >= 11, "{text}");
    // The relit image sequence from the scene camera: every frame, hashed in the report.
    assert!(stdout.contains("images/frame_NNNN.png"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap()).unwrap();
    let frames_written = report["frames_written"][1].as_u64().unwrap() as usize;
    let hashed = |prefix: &str| {
        report["caches"].as_array().unwrap().iter().filter(|c| c["path"].as_str().unwrap().starts_with(prefix)).count()
    };
    assert_eq!(hashed("images/"), frames_written);
    // The contact and shape figures are in the report, every frame.
    assert_eq!(report["penetration_dx"].as_array().unwrap().len(), frames_written, "frames 0..{frames_written}");
    assert_eq!(report["shape"][0]["object"], "jelly");
    let text = std::fs::read_to_string(dir.path().join("report.txt")).unwrap();
    assert!(text.contains("contact: deepest penetration") && text.contains("shape `jelly`"), "{text}");
    assert_eq!(hashed("relit/"), frames_written);
    for f in 0..frames_written {
        assert!(dir.path().join(format!("images/frame_{f:04}.png")).is_file(), "frame {f}");
    }
    for stage in ["normals", "relight", "render_images"] {
        let s = report["plan"].as_array().unwrap().iter().find(|s| s["name"] == stage).unwrap();
        assert_eq!(s["decision"], "ran", "{stage}");
    }
    for stage in ["normals", "relight", "render"] {
        assert!(report["stage_wall_s"][stage].as_f64().unwrap() > 0.0, "{stage}");
    }
    // A frame is not blank: OpenCV opens it at the camera's size, objects cover part of it and
    // are lit (bright pixels beside shaded ones), over the black background.
    if let Some(cv) = common::python_with(&["cv2"]) {
        let png = dir.path().join(format!("images/frame_{:04}.png", frames_written / 2));
        let text = common::run_python(
            &cv,
            r#"
import sys, cv2, numpy as np
img = cv2.imread(sys.argv[1], cv2.IMREAD_COLOR)
assert img is not None, "OpenCV could not read the PNG"
lum = img.astype(np.float32).mean(axis=2)
covered = (lum > 8).mean()
print("PNG", img.shape[1], img.shape[0], f"{covered:.4f}", f"{np.percentile(lum[lum > 8], 95):.1f}", f"{lum[lum > 8].std():.1f}")
"#,
            &[png.to_str().unwrap()],
        );
        let line = text.lines().find_map(|l| l.strip_prefix("PNG ")).unwrap_or_else(|| panic!("{text}"));
        let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!((v[0], v[1]), (1280.0, 720.0), "{text}");
        assert!(v[2] > 0.03 && v[2] < 0.8, "objects cover {} of the frame", v[2]);
        assert!(v[3] > 80.0, "brightest object pixels too dark: {text}");
        assert!(v[4] > 5.0, "no shading variation: {text}");
    }
}

#[test]
fn demo_leaves_usd_out_without_usd_core_and_bake_refuses_before_simulating() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-python");
    // bake: fails before simulating, naming the fix, and writes no caches.
    let scene = dir.path().join("jelly.toml");
    std::fs::copy(fixture("jelly.toml"), &scene).unwrap();
    let out_dir = dir.path().join("bake");
    let out = common::splatbake()
        .args(["bake"])
        .arg(&scene)
        .arg("-o")
        .arg(&out_dir)
        .arg("--python")
        .arg(&missing)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("usd-core==26.11") && stderr.contains("no-such-python"), "{stderr}");
    assert!(!out_dir.join("ply").exists() && !out_dir.join("report.json").exists());
    // demo: leaves USD out and says how to turn it on.
    let demo_dir = dir.path().join("demo");
    let out = common::splatbake()
        .args(["--progress", "none", "demo", "--particles", "3000", "-o"])
        .arg(&demo_dir)
        .arg("--python")
        .arg(&missing)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("USD         left out") && stdout.contains("pip install usd-core==26.11"), "{stdout}");
    assert!(!demo_dir.join("bake.usdc").exists());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(demo_dir.join("report.json")).unwrap()).unwrap();
    let usd = report["plan"].as_array().unwrap().iter().find(|s| s["name"] == "cache.usd").unwrap();
    assert_eq!(usd["decision"], "left out");
}

/// The demo's outcome (issue 27) at three resolutions, PLY only (about 6 000, 11 000 and 22 000
/// particles; the demo itself bakes 105 000, measured in BENCHMARKS.md): the gelatine keeps its
/// shape (its body's extent at the end within 1.5× of rest), its top sways back from the shot and
/// returns, it yields along the bullet's path (y = 0, z = 0.165) and not elsewhere, and no
/// particle is more than half a cell inside the ground in any frame — from report.json, and the
/// path and the sway from the PLY frames.
#[test]
fn demo_jelly_holds_its_shape_sways_and_softens_along_the_bullet_path() {
    for dx in [0.022f32, 0.018, 0.0145] {
        let path = fixture("demo.toml");
        let mut scene = load_scene(&path).unwrap();
        scene.simulation.dx = Some(dx);
        scene.lights.clear();
        scene.camera = None;
        scene.output.formats = vec![OutputFormat::Ply];
        let dir = tempfile::tempdir().unwrap();
        let t = Instant::now();
        let report = bake(&scene, &path, &quiet_bake_options(dir.path(), None)).unwrap();
        let frames = report.frames_written.1 as usize - 1;
        let worst = report.penetration_dx.iter().copied().fold(0.0, f64::max);
        let shape = report.shape.iter().find(|s| s.object == "jelly").unwrap();
        let jelly = report.damage.iter().find(|d| d.material == "jelly").unwrap();
        eprintln!(
            "dx {dx}: {} particles, {:.1} s, penetration {worst:.3} dx, extent {:.3} → body {:.3} m ({:.1} %), yielded {:.2} %",
            report.particles,
            t.elapsed().as_secs_f64(),
            shape.rest_extent_m,
            shape.end_body_extent_m,
            100.0 * shape.end_body_share,
            100.0 * jelly.yielded_fraction
        );
        assert_eq!(report.penetration_dx.len(), frames + 1);
        assert!(worst <= 0.5, "dx {dx}: a particle sank {worst:.3} dx into a collider");
        // The body (the largest linked piece) keeps its size; the bullet may tear off a chunk.
        assert!(shape.body_ratio() <= 1.5 && shape.end_body_share > 0.9, "dx {dx}: the jelly spread: {shape:?}");
        assert!(jelly.yielded_fraction > 0.002 && jelly.yielded_fraction < 0.2, "dx {dx}: {jelly:?}");
        let read =
            |f: usize| splatbake::formats::read_cloud(&dir.path().join(format!("ply/frame_{f:04}.ply"))).unwrap();
        let rest = read(0);
        let alpha_of = |c: &splatbake::gaussians::Cloud| {
            c.extras.iter().find(|e| e.name == "nacc_alpha").expect("nacc_alpha").values.clone()
        };
        let is_jelly: Vec<bool> = rest.material_ids.iter().map(|&m| m == 0).collect();
        let alpha = alpha_of(&read(frames));
        // Yielded jelly sat, at rest, near the bullet's line (its radius 0.02).
        let yielded: Vec<usize> = (0..rest.len()).filter(|&i| is_jelly[i] && alpha[i] > -0.5 + 1e-3).collect();
        let near = |p: [f32; 3]| (p[1].powi(2) + (p[2] - 0.165).powi(2)).sqrt() < 0.06;
        let on_path = yielded.iter().filter(|&&i| near(rest.positions[i])).count() as f64 / yielded.len() as f64;
        assert!(on_path > 0.8, "dx {dx}: only {on_path:.2} of the yielded jelly lies along the bullet's path");
        // The top sways along the shot relative to the body (intact top layer against the
        // jelly's mean x), peaks and comes back by at least a tenth of the peak.
        let top: Vec<usize> = (0..rest.len()).filter(|&i| is_jelly[i] && rest.positions[i][2] > 0.17).collect();
        let body: Vec<usize> = (0..rest.len()).filter(|&i| is_jelly[i]).collect();
        let sway: Vec<f32> = (0..=frames)
            .map(|f| {
                let c = read(f);
                let a = alpha_of(&c);
                let kept: Vec<&usize> = top.iter().filter(|&&i| a[i] <= -0.5 + 1e-3).collect();
                let mean = |ids: &[&usize]| ids.iter().map(|&&i| c.positions[i][0]).sum::<f32>() / ids.len() as f32;
                mean(&kept) - mean(&body.iter().collect::<Vec<_>>())
            })
            .collect();
        let (peak_frame, peak) =
            sway.iter().enumerate().fold((0, 0.0f32), |b, (f, &x)| if x > b.1 { (f, x) } else { b });
        let after = sway[peak_frame..].iter().copied().fold(f32::MAX, f32::min);
        assert!(peak > 0.01 && after < 0.9 * peak, "dx {dx}: the top does not sway and return: {sway:?}");
    }
}

/// Messages of an MCAP as (topic, log time, bytes), without the diagnostics channel, whose wall
/// timings differ from run to run by nature.
fn mcap_messages(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic != "/diagnostics")
        .map(|m| (m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        .collect()
}

#[test]
fn resume_after_sigkill_is_bit_identical() {
    let py = client_python();
    let dir = tempfile::tempdir().unwrap();
    let mut scene = tiny("jelly.toml", 8, 1.25, py.is_some());
    // Relit, shadowed images and relit splats must come out bit-identical too.
    common::light_the_jelly(&mut scene, 160, 90);
    scene.output.formats.extend([OutputFormat::Png, OutputFormat::Exr]);
    let scene_path = dir.path().join("jelly_tiny.toml");
    std::fs::write(&scene_path, toml::to_string(&scene).unwrap()).unwrap();
    let run = |out: &Path, resume: bool| {
        let mut c = common::splatbake();
        c.args(["--progress", "none", "bake"]).arg(&scene_path).arg("-o").arg(out);
        if let Some(p) = &py {
            c.arg("--python").arg(p);
        }
        if resume {
            c.arg("--resume");
        }
        c
    };
    let whole = dir.path().join("whole");
    let o = run(&whole, false).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let killed = dir.path().join("killed");
    let mut child = run(&killed, false).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let started = Instant::now();
    while !killed.join(".splatbake/frame_0003.state").exists() {
        assert!(started.elapsed() < Duration::from_secs(120), "bake never reached frame 3");
        assert!(child.try_wait().unwrap().is_none(), "bake finished before it could be killed");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    assert!(!killed.join("report.json").exists(), "the bake was not interrupted");
    let o = run(&killed, true).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let a: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("report.json")).unwrap()).unwrap();
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(killed.join("report.json")).unwrap()).unwrap();
    // Killed after frame 3's state was stored: the checkpoint is frame 2 or 3.
    assert!(b["resumed_from_frame"].as_u64().unwrap() >= 2, "{}", b["resumed_from_frame"]);
    let files = |v: &serde_json::Value| {
        v["caches"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["path"] != "bake.mcap")
            .map(|c| (c["path"].as_str().unwrap().to_string(), c["sha256"].as_str().unwrap().to_string()))
            .collect::<Vec<_>>()
    };
    // Per frame (0..=8): PLY, VDB, relit PLY, PNG, EXR, and with `--features openvdb` the VDB
    // point grid; once per bake: USD (when usd-core is there). MCAP is compared message by message.
    let per_frame = 5 + usize::from(cfg!(feature = "openvdb"));
    assert_eq!(files(&a).len(), 9 * per_frame + usize::from(py.is_some()), "{:?}", files(&a));
    for prefix in ["images/frame_0008.png", "images/frame_0008.exr", "relit/frame_0008.ply"] {
        assert!(files(&a).iter().any(|(p, _)| p == prefix), "{prefix} not hashed");
    }
    assert_eq!(files(&a), files(&b), "PLY/VDB/USD/image hashes differ after resume");
    assert_eq!(mcap_messages(&whole.join("bake.mcap")), mcap_messages(&killed.join("bake.mcap")));
    // The resumed files are also not left half-written: no temporaries remain.
    for entry in walk(&killed) {
        assert!(!entry.to_string_lossy().ends_with(".tmp"), "temporary left: {}", entry.display());
    }
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn sigint_and_sigterm_cancel_with_exit_130_keeping_complete_frames_and_resume_completes() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        cancel_and_resume(signal);
    }
}

fn cancel_and_resume(signal: i32) {
    let dir = tempfile::tempdir().unwrap();
    let scene = tiny("jelly.toml", 8, 1.25, false);
    let scene_path = dir.path().join("jelly_tiny.toml");
    std::fs::write(&scene_path, toml::to_string(&scene).unwrap()).unwrap();
    let out = dir.path().join("out");
    let bake_cmd = |resume: bool| {
        let mut c = common::splatbake();
        c.args(["--progress", "none", "bake"]).arg(&scene_path).arg("-o").arg(&out);
        if resume {
            c.arg("--resume");
        }
        c
    };
    let child = bake_cmd(false).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let started = Instant::now();
    while !out.join(".splatbake/frame_0002.state").exists() {
        assert!(started.elapsed() < Duration::from_secs(120), "bake never reached frame 2");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: sending a signal to our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{stderr}");
    let k: u32 = stderr
        .split("cancelled after frame ")
        .nth(1)
        .and_then(|t| t.split(';').next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no `cancelled after frame K;` in {stderr}"));
    assert!(stderr.contains("resume with --resume"), "{stderr}");
    let partial = mcap_messages(&out.join("bake.mcap"));
    let frames = partial.iter().filter(|m| m.0 == "/splats").count();
    assert_eq!(frames as u32, k + 1, "the finalised MCAP holds frames 0..=K");
    assert!((3..9).contains(&frames), "{frames} frames in the finalised MCAP");
    // Exactly the finished frames have PLY files, each complete (it parses, all particles).
    let rest = splatbake::formats::read_cloud(&out.join("ply/frame_0000.ply")).unwrap().len();
    for f in 0..=8u32 {
        let ply = out.join(format!("ply/frame_{f:04}.ply"));
        assert_eq!(ply.exists(), f <= k, "frame {f} after cancelling after frame {k}");
        if f <= k {
            assert_eq!(splatbake::formats::read_cloud(&ply).unwrap().len(), rest);
        }
    }
    let o = bake_cmd(true).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(mcap_messages(&out.join("bake.mcap")).iter().filter(|m| m.0 == "/splats").count(), 9);
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_real_splat_capture_bakes_with_its_gaussians_kept() {
    let source = common::real_fixtures().join("splats/donut_sh0.ply");
    let input = splatbake::formats::read_cloud(&source).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = common::bake_donut(dir.path(), "\"ply\", \"mcap\"");
    let first = splatbake::formats::read_cloud(&out.join("ply/frame_0000.ply")).unwrap();
    assert_eq!(first.len(), input.len());
    // Frame 0 is the capture itself (same centres, scales and colours).
    for i in (0..input.len()).step_by(997) {
        for a in 0..3 {
            assert!((first.positions[i][a] - input.positions[i][a]).abs() < 1e-6);
            assert!((first.scales[i][a] - input.scales[i][a]).abs() <= 1e-5 * input.scales[i][a].max(1e-3));
            assert_eq!(first.sh_dc[i][a], input.sh_dc[i][a]);
        }
    }
    let last = splatbake::formats::read_cloud(&out.join("ply/frame_0002.ply")).unwrap();
    let mean_dz: f64 =
        (0..last.len()).map(|i| (last.positions[i][2] - input.positions[i][2]) as f64).sum::<f64>() / last.len() as f64;
    // Falling at 1 m/s plus gravity for 2/24 s: about -0.117 m.
    assert!((mean_dz + 0.117).abs() < 0.02, "mean dz {mean_dz}");
}

/// Bakes `fixtures/paper/NAME` with `dx` × `coarsen` and `frames` frames (lights, camera and
/// images left out unless `images`), every cache opened by its client; returns the report.
fn bake_paper(name: &str, coarsen: f32, frames: u32, images: bool) -> (splatbake::bake::Report, tempfile::TempDir) {
    let py = client_python();
    let path = fixture(&format!("paper/{name}"));
    let mut scene = tiny(&format!("paper/{name}"), frames, coarsen, py.is_some());
    if !images {
        scene.lights.clear();
        scene.camera = None;
        scene.output.formats.retain(|f| *f != OutputFormat::Png);
    }
    let dir = tempfile::tempdir().unwrap();
    let opts = quiet_bake_options(dir.path(), py.clone());
    let t = Instant::now();
    let report = bake(&scene, &path, &opts).unwrap();
    eprintln!(
        "{name}: {} particles, {} substeps, {:.1} s, fragments {:?}",
        report.particles,
        report.total_substeps,
        t.elapsed().as_secs_f64(),
        report.fragments
    );
    (report, dir)
}

/// Figure 5 as the fixtures give it (Table A1's watermelon dropped at 8 m/s, measured
/// 2026-12-24, docs/sim.md "Fracture under refinement"): in a room that holds the bounce, both
/// melons bounce whole (one piece at every frame, report.json) with the damage where each β puts
/// it: the mixed melon's flesh (β 0.6) softens more than the uniform one's (β 1), its seeds (β 5)
/// not at all. With the old default box the bouncing top left the domain and froze against the
/// ceiling, and that frozen slab read as a second fragment; the report now says so in its notes,
/// and the default box now leaves room for the bounce.
#[test]
fn paper_watermelons_bounce_whole_and_a_frozen_slab_is_reported_not_hidden() {
    let (mixed, dir) = bake_paper("fig5_watermelon_mixed.toml", 1.0, 30, false);
    let (uniform, _d) = bake_paper("fig5_watermelon_uniform.toml", 1.0, 30, false);
    caches_open(dir.path(), 30, "fig5_watermelon_mixed.toml");
    caches_open(_d.path(), 30, "fig5_watermelon_uniform.toml");
    let read = |d: &Path| -> (Vec<u64>, Vec<String>) {
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap();
        let notes = r["notes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap().to_owned()).collect();
        (r["fragments"].as_array().unwrap().iter().map(|f| f.as_u64().unwrap()).collect(), notes)
    };
    let left = |notes: &[String]| notes.iter().any(|n| n.contains("left the simulation domain"));
    for (name, d) in [("mixed", dir.path()), ("uniform", _d.path())] {
        let (pieces, notes) = read(d);
        assert_eq!(pieces.len(), 31, "{name}");
        assert!(pieces.iter().all(|&p| p == 1), "the {name} melon came apart: {pieces:?}");
        assert!(!left(&notes), "{name}: a particle left the domain: {notes:?}");
        // It bounced: airborne at frame 15, its lowest particle more than 10 cm up.
        let mid = splatbake::formats::read_cloud(&d.join("ply/frame_0015.ply")).unwrap();
        let low = mid.positions.iter().map(|p| p[2]).fold(f32::MAX, f32::min);
        assert!(low > 0.1, "the {name} melon did not bounce: lowest z {low} at frame 15");
    }
    let fractions = &mixed.fragment_mass_fractions;
    assert_eq!(fractions.len(), 31);
    assert!(fractions.iter().all(|f| f.len() == 1 && f[0] > 0.99), "{fractions:?}");
    let soft = |r: &splatbake::bake::Report, m: &str| {
        r.damage.iter().find(|d| d.material == m).unwrap_or_else(|| panic!("no {m}: {:?}", r.damage)).softened_fraction
    };
    assert!(soft(&mixed, "flesh") > 0.02, "{:?}", mixed.damage);
    assert!(soft(&mixed, "flesh") > 1.5 * soft(&uniform, "flesh"), "{:?} vs {:?}", mixed.damage, uniform.damage);
    assert_eq!(soft(&mixed, "seeds"), 0.0, "{:?}", mixed.damage);
    // With no box given, the default one now has room for the bounce (the fastest particle's
    // v² / 2g above the bounds): one piece, nothing frozen.
    let py = client_python();
    let bake_in = |domain: Option<([f32; 3], [f32; 3])>| {
        let mut scene = tiny("paper/fig5_watermelon_mixed.toml", 26, 1.0, py.is_some());
        (scene.simulation.domain_min, scene.simulation.domain_max) = (domain.map(|d| d.0), domain.map(|d| d.1));
        scene.lights.clear();
        scene.camera = None;
        scene.output.formats = vec![OutputFormat::Ply];
        let boxed = tempfile::tempdir().unwrap();
        let report =
            bake(&scene, &fixture("paper/fig5_watermelon_mixed.toml"), &quiet_bake_options(boxed.path(), py.clone()))
                .unwrap();
        (report, boxed)
    };
    let (_, roomy) = bake_in(None);
    let (pieces, notes) = read(roomy.path());
    assert!(!left(&notes) && pieces.iter().all(|&p| p == 1), "the default box: {pieces:?} {notes:?}");
    // The old default box at dx 0.03 (bounds plus max(extent, 16 dx), its top at z 0.71 m): the
    // top of the bounce froze there, and the report says so.
    let (report, boxed) = bake_in(Some(([-0.63, -0.59, -0.48], [0.63, 0.59, 0.71])));
    let (pieces, notes) = read(boxed.path());
    assert!(left(&notes), "no note of the frozen particles: {notes:?}");
    assert!(*pieces.last().unwrap() >= 2, "the frozen slab should count as a piece: {pieces:?}");
    assert!(report.notes.iter().any(|n| n.contains("domain_min")), "{:?}", report.notes);
}

/// Figure 7: struck by the fixture's pellet, the candy shatters (≥ 3 pieces of ≥ 8 particles at
/// some frame, still more than one at the end, its damage α past 0 in a share of it) while the
/// rigid stick stays one undeformed piece at every frame.
#[test]
fn paper_lollipop_candy_shatters_around_an_intact_rigid_stick() {
    let (report, dir) = bake_paper("fig7_lollipop.toml", 1.0, 12, false);
    caches_open(dir.path(), 12, "fig7_lollipop.toml");
    let span = |name: &str| report.objects.iter().find(|o| o.name == name).unwrap().range.clone();
    let stick = span("stick");
    let read = |f: u32| splatbake::formats::read_cloud(&dir.path().join(format!("ply/frame_{f:04}.ply"))).unwrap();
    let (rest, last) = (read(0), read(12));
    // Fragments per object, from report.json as a user reads them.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap()).unwrap();
    let counts = |name: &str| -> Vec<u64> {
        json["fragments_by_object"][name].as_array().unwrap().iter().map(|c| c.as_u64().unwrap()).collect()
    };
    let (candy_pieces, stick_pieces) = (counts("candy"), counts("stick"));
    assert_eq!(candy_pieces.len(), 13);
    assert_eq!(candy_pieces[0], 1, "{candy_pieces:?}");
    assert!(*candy_pieces.iter().max().unwrap() >= 3, "the candy did not shatter: {candy_pieces:?}");
    assert!(*candy_pieces.last().unwrap() >= 2, "the candy ends in one piece: {candy_pieces:?}");
    assert!(stick_pieces.iter().all(|&c| c == 1), "the stick broke: {stick_pieces:?}");
    let damage = report.damage.iter().find(|d| d.material == "candy").unwrap();
    assert!(damage.softened_fraction > 0.02, "{damage:?}");
    assert!(report.damage.iter().all(|d| d.material != "stick"), "a rigid material has no damage: {:?}", report.damage);
    // Rigid: every distance within the stick is kept (to 0.1 %), however it moved.
    let d = |c: &splatbake::gaussians::Cloud, a: usize, b: usize| {
        (0..3).map(|k| (c.positions[a][k] - c.positions[b][k]).powi(2)).sum::<f32>().sqrt()
    };
    let moved: f32 = (0..3).map(|k| (last.positions[stick.start][k] - rest.positions[stick.start][k]).abs()).sum();
    assert!(moved > 0.01, "the stick did not move");
    for a in stick.clone().step_by(7) {
        let b = stick.end - 1 - (a - stick.start) % 5;
        if a != b {
            let (d0, d1) = (d(&rest, a, b), d(&last, a, b));
            assert!((d1 - d0).abs() < 1e-3 * d0 + 1e-6, "stick distance {a}-{b}: {d0} → {d1}");
        }
    }
}

/// Figures 1 and 4, as given for 4 frames: the 100 m/s bullet softens the jelly along its path
/// (NACC α past α0 in a share of it, read from report.json) and carries the rigid sugar core out
/// of the jelly (Figure 1's "sugar expulsion"), the core itself undeformed.
#[test]
fn paper_jelly_bullet_damages_the_jelly_and_expels_the_core() {
    let (report, dir) = bake_paper("fig1_jelly_bullet.toml", 1.0, 4, false);
    caches_open(dir.path(), 4, "fig1_jelly_bullet.toml");
    let jelly = report.damage.iter().find(|d| d.material == "jelly").unwrap();
    let alpha0 = -0.5f32;
    assert!(*jelly.alpha_quantiles.last().unwrap() > alpha0 + 1.0, "no damage: {jelly:?}");
    let read = |f: u32| splatbake::formats::read_cloud(&dir.path().join(format!("ply/frame_{f:04}.ply"))).unwrap();
    let (rest, last) = (read(0), read(4));
    let alpha = &last.extras.iter().find(|e| e.name == "nacc_alpha").unwrap().values;
    let core: Vec<bool> =
        rest.positions.iter().map(|p| (p[0].powi(2) + p[1].powi(2) + (p[2] - 0.101).powi(2)).sqrt() < 0.045).collect();
    let jelly_x: Vec<f32> = (0..last.len()).filter(|&i| !core[i]).map(|i| last.positions[i][0]).collect();
    let softened = (0..last.len()).filter(|&i| !core[i] && alpha[i] > alpha0 + 0.01).count() as f64;
    assert!(softened / jelly_x.len() as f64 > 0.03, "{softened} of {} jelly particles damaged", jelly_x.len());
    let core_min_x = (0..last.len()).filter(|&i| core[i]).map(|i| last.positions[i][0]).fold(f32::MAX, f32::min);
    let mut sorted = jelly_x.clone();
    sorted.sort_by(f32::total_cmp);
    let jelly_median_x = sorted[sorted.len() / 2];
    assert!(
        core_min_x > 0.3 && jelly_median_x < 0.3,
        "the core was not expelled: its nearest particle at x {core_min_x}, the jelly's median at {jelly_median_x}"
    );
}

/// Every other fixtures/paper scene at 1.5 × its dx for 3 frames, each cache opened by its client.
#[test]
fn every_paper_scene_bakes_and_its_caches_open() {
    let mut all: Vec<String> = std::fs::read_dir(fixture("paper"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    all.sort();
    let baked_elsewhere =
        ["fig1_jelly_bullet.toml", "fig5_watermelon_mixed.toml", "fig5_watermelon_uniform.toml", "fig7_lollipop.toml"];
    let others: Vec<&str> = all.iter().map(String::as_str).filter(|n| !baked_elsewhere.contains(n)).collect();
    assert_eq!(all.len(), 11, "{all:?}");
    for name in [
        "kiwi.toml",
        "pumpkin.toml",
        "pineapple.toml",
        "dragonfruit.toml",
        "tosta.toml",
        "sandcastle.toml",
        "milk.toml",
    ] {
        assert!(others.contains(&name), "{name} missing from {others:?}");
        let (report, dir) = bake_paper(name, 1.5, 3, false);
        assert_eq!(report.diagnostics.len(), 4, "{name}");
        assert_eq!(report.fragments.len(), 4, "{name}");
        assert!(report.particles > 300, "{name}: {} particles", report.particles);
        caches_open(dir.path(), 3, name);
    }
    assert_eq!(others.len(), 7, "a fixtures/paper scene is not baked by any test: {others:?}");
}

/// `[render] deform = "total"`: the same simulation (positions bit-identical), but each
/// Gaussian deformed by F = F^E F^P, so its volume s₁s₂s₃ grows by det F / det F^E. NACC's
/// hardening records that ratio as α − α0 (eq. A16), and every PLY frame carries α as
/// `nacc_alpha`: the two bakes' PLY frames must agree with it Gaussian by Gaussian.
#[test]
fn render_deform_total_scales_gaussians_by_the_plastic_volume() {
    let name = "paper/kiwi.toml";
    let bake_with = |deform: splatbake::sim::frames::DeformBy| {
        let mut scene = tiny(name, 3, 1.5, false);
        scene.render.deform = deform;
        scene.lights.clear();
        scene.camera = None;
        scene.output.formats = vec![OutputFormat::Ply];
        let dir = tempfile::tempdir().unwrap();
        let report = bake(&scene, &fixture(name), &quiet_bake_options(dir.path(), None)).unwrap();
        let last = splatbake::formats::read_cloud(&dir.path().join("ply/frame_0003.ply")).unwrap();
        (report, last)
    };
    let (_, elastic) = bake_with(splatbake::sim::frames::DeformBy::Elastic);
    let (_, total) = bake_with(splatbake::sim::frames::DeformBy::Total);
    assert_eq!(elastic.positions, total.positions, "the choice must not change the simulation");
    let alpha = &total.extras.iter().find(|e| e.name == "nacc_alpha").unwrap().values;
    let alpha0 = -0.04f64;
    assert!(load_scene(&fixture(name)).unwrap().materials.iter().all(|m| m.alpha0 == Some(alpha0 as f32)));
    let volume = |s: &[f32; 3]| s.iter().map(|&v| v as f64).product::<f64>();
    let (mut worst, mut most) = (0.0f64, 0.0f64);
    for i in 0..total.len() {
        let ratio = (volume(&total.scales[i]) / volume(&elastic.scales[i])).ln();
        let expect = alpha[i] as f64 - alpha0;
        worst = worst.max((ratio - expect).abs());
        most = most.max(expect.abs());
    }
    assert!(most > 0.05, "the kiwi must have flowed plastically by frame 3 (max |α − α0| {most})");
    assert!(worst < 2e-3, "ln(volume total / volume elastic) − (α − α0) reaches {worst}");
}
