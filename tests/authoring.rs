//! Authoring features an artist sets up in Blender: material painting by vertex weights (a real
//! glTF that Blender 5.3.1 exports with a painted attribute), pinned parts that follow a path
//! (CPU, and the GPU against it on lavapipe), a bake that prints progress, cancel with exit 130,
//! rebake from frame N, and the plan warning for a flat source marked to be filled.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use splatbake::prepare::objects::scene_particles;
use splatbake::scene::{parse_scene, Scene};
use splatbake::sim::{new_backend, BackendKind};

mod common;

/// Blender 5.3.1 makes a 1 m cube (7 cuts, vertices every 12.5 cm), paints the vertex group
/// `jelly` with weight 1 where x > 0, copies it into the point attribute `_SPLATBAKE_JELLY` and
/// exports a GLB with `export_attributes`, the add-on's route.
const PAINT_CUBE: &str = r#"
import bpy, sys
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_cube_add(size=1.0)
ob = bpy.context.active_object
ob.name = "Painted"
bpy.ops.object.mode_set(mode='EDIT')
bpy.ops.mesh.subdivide(number_cuts=7)
bpy.ops.object.mode_set(mode='OBJECT')
group = ob.vertex_groups.new(name="jelly")
for v in ob.data.vertices:
    if v.co.x > 1e-4:
        group.add([v.index], 1.0, 'REPLACE')
attr = ob.data.attributes.new("_SPLATBAKE_JELLY", 'FLOAT', 'POINT')
for v in ob.data.vertices:
    attr.data[v.index].value = sum(g.weight for g in v.groups if g.group == group.index)
bpy.ops.export_scene.gltf(filepath=sys.argv[1], export_format='GLB', export_attributes=True)
"#;

const MATERIALS: &str = r#"
[[materials]]
name = "flesh"
model = "fixed_corotated"
E = 20000.0
nu = 0.3
rho = 1000.0
[[materials]]
name = "jelly"
model = "fixed_corotated"
E = 5000.0
nu = 0.3
rho = 1000.0
"#;

#[test]
fn weights_painted_in_blender_pick_the_material_inside_and_out() {
    let Some(py) = common::python313() else { return };
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("painted.glb");
    common::run_python(&py, PAINT_CUBE, &[glb.to_str().unwrap()]);
    let text = format!(
        "[simulation]\ndx = 0.05\nframes = 1\n{MATERIALS}\n[[objects]]\nname = \"painted\"\nsource = \"painted.glb\"\n\
         material = \"flesh\"\nfill = true\ntransform = {{ translate = [0.0, 0.0, 1.0] }}\n\
         [[objects.segments]]\nby = \"weight\"\nmaterial = \"jelly\"\nattribute = \"_SPLATBAKE_JELLY\"\nthreshold = 0.5\n\
         [[colliders]]\nkind = \"ground\"\n"
    );
    let scene_path = dir.path().join("painted.toml");
    std::fs::write(&scene_path, &text).unwrap();
    // Bake its rest frame and read the PLY's material ids back.
    let out = dir.path().join("out");
    let o = common::splatbake()
        .args(["--progress", "none", "bake"])
        .arg(&scene_path)
        .args(["--frames", "0..1", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cloud = splatbake::formats::read_cloud(&out.join("ply/frame_0000.ply")).unwrap();
    let scene = parse_scene(&text, &scene_path).unwrap();
    let seeded = scene_particles(&scene, &scene_path).unwrap();
    assert_eq!(cloud.material_ids, seeded.cloud.material_ids);
    // Weights 0 at x = 0 and 1 at x = 0.125 interpolate to 0.5 at x = 0.0625 on the surface;
    // interior particles take their nearest surface point's, which lies at the same x (or on the
    // ±x face). Away from that plane (two fill spacings) every particle must be on its side.
    let (mut right, mut wrong, mut interior_jelly) = (0, 0, 0);
    for (i, p) in cloud.positions.iter().enumerate() {
        let jelly = cloud.material_ids[i] == 1;
        if (p[0] - 0.0625).abs() < 0.05 {
            continue;
        }
        if jelly == (p[0] > 0.0625) {
            right += 1;
        } else {
            wrong += 1;
        }
        interior_jelly += (jelly && seeded.cloud.interior[i]) as usize;
    }
    assert!(wrong * 1000 <= right, "{wrong} particles on the wrong side of the painted border, {right} right");
    assert!(interior_jelly > 100, "only {interior_jelly} interior particles got the painted material");
    let jelly = cloud.material_ids.iter().filter(|&&m| m == 1).count() as f64 / cloud.len() as f64;
    // The painted half starts at x = 0.0625: (0.5 − 0.0625) of the 1 m cube.
    assert!((jelly - 0.4375).abs() < 0.05, "painted share {jelly}");
    // A name the file lacks is an error listing the attributes it has.
    let bad = text.replace("attribute = \"_SPLATBAKE_JELLY\"", "attribute = \"_SPLATBAKE_RIND\"");
    let e = scene_particles(&parse_scene(&bad, &scene_path).unwrap(), &scene_path).err().unwrap().to_string();
    assert!(e.contains("painted") && e.contains("_SPLATBAKE_RIND") && e.contains("_SPLATBAKE_JELLY"), "{e}");
}

/// A 0.4 m jelly bar along x, its first `pin_len` metres pinned (a `box` region in the local
/// frame), at height 0.5 m; `path` rows as TOML or empty for a held pin.
fn bar_scene(dx: f32, path: &str, frames: u32) -> String {
    let path = if path.is_empty() { String::new() } else { format!("path = {{ keyframes = {path} }}\n") };
    format!(
        "[simulation]\ndx = {dx}\nframes = {frames}\nfps = 24\ndomain_min = [-0.6, -0.6, -0.2]\n\
         domain_max = [0.6, 0.6, 1.0]\n\
         [[materials]]\nname = \"jelly\"\nmodel = \"fixed_corotated\"\nE = 2.0e6\nnu = 0.3\nrho = 1000.0\n\
         [[objects]]\nname = \"bar\"\nshape = {{ kind = \"box\", size = [0.4, 0.08, 0.08] }}\nmaterial = \"jelly\"\n\
         transform = {{ translate = [0.0, 0.0, 0.5] }}\n\
         [[objects.pins]]\nselect = {{ by = \"box\", min = [-0.3, -0.1, -0.1], max = [-0.16, 0.1, 0.1] }}\n{path}"
    )
}

struct Run {
    rest: Vec<[f32; 3]>,
    pinned: Vec<bool>,
    frames: Vec<Vec<[f32; 3]>>,
}

fn run_bar(text: &str, kind: BackendKind) -> Run {
    let scene: Scene = parse_scene(text, Path::new("bar.toml")).unwrap();
    let p = scene_particles(&scene, Path::new("bar.toml")).unwrap();
    let pinned: Vec<bool> = p.pins.member_of.iter().map(|&m| m != splatbake::sim::pins::NO_PIN).collect();
    let config = splatbake::scene::solver::sim_config(&scene, Path::new("bar.toml"), &p.setup).unwrap();
    let rest = p.setup.positions.clone();
    let mut backend = new_backend(kind, config, p.setup).unwrap();
    backend.set_pins(p.pins).unwrap();
    let frames = (0..scene.simulation.frames).map(|_| backend.advance_frame().unwrap().positions).collect();
    Run { rest, pinned, frames }
}

fn mean_z(frame: &[[f32; 3]], rest: &[[f32; 3]], pick: impl Fn([f32; 3]) -> bool) -> f64 {
    let chosen: Vec<f64> = frame.iter().zip(rest).filter(|(_, r)| pick(**r)).map(|(p, _)| p[2] as f64).collect();
    chosen.iter().sum::<f64>() / chosen.len() as f64
}

#[test]
fn a_held_end_stays_put_while_the_free_end_sags_like_a_cantilever() {
    // Euler–Bernoulli: a clamped bar of length L = 0.36 m beyond the pin under its own weight
    // sags δ = ρ g A L⁴ / (8 E I) at the tip. Suddenly loaded it swings to ≤ 2δ and back.
    let (l, a) = (0.36f64, 0.08f64);
    let delta = 1000.0 * 9.81 * a * a * l.powi(4) / (8.0 * 2.0e6 * a.powi(4) / 12.0);
    for dx in [0.02f32, 0.016] {
        let run = run_bar(&bar_scene(dx, "", 8), BackendKind::Cpu);
        let tip = |r: [f32; 3]| r[0] > 0.16;
        let rest_tip = mean_z(&run.rest, &run.rest, tip);
        let sags: Vec<f64> = run.frames.iter().map(|f| rest_tip - mean_z(f, &run.rest, tip)).collect();
        for f in &run.frames {
            for (i, p) in f.iter().enumerate() {
                if run.pinned[i] {
                    assert_eq!(*p, run.rest[i], "a held particle moved");
                }
            }
        }
        let most = sags.iter().cloned().fold(0.0, f64::max);
        eprintln!("dx {dx}: tip sag per frame {sags:?}, Euler–Bernoulli δ = {delta:.4}");
        assert!(most > 0.5 * delta && most < 2.5 * delta, "dx {dx}: tip sagged at most {most:.4} m, δ = {delta:.4}");
        // It swings (first bending mode about 3.6 Hz, 6.7 frames): after the first peak the
        // sag comes back below half of it.
        let peak = sags.iter().position(|&s| s > 0.9 * most).unwrap();
        assert!(sags[peak..].iter().any(|&s| s < 0.5 * most), "no swing: {sags:?}");
    }
}

#[test]
fn a_pinned_end_follows_a_turning_path_exactly_and_drags_the_rest() {
    // A quarter turn about z and 0.1 m along x in 0.25 s, then held.
    let path = "[[0.0, 0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0], [0.25, 0.1, 0.0, 0.5, 0.70710678, 0.0, 0.0, 0.70710678]]";
    let run = run_bar(&bar_scene(0.02, path, 8), BackendKind::Cpu);
    for (f, frame) in run.frames.iter().enumerate() {
        let t = ((f + 1) as f32 / 24.0).min(0.25);
        let s = t / 0.25;
        let (sin, cos) = (s * std::f32::consts::FRAC_PI_2).sin_cos();
        for (i, p) in frame.iter().enumerate() {
            if !run.pinned[i] {
                continue;
            }
            let r = [run.rest[i][0], run.rest[i][1], run.rest[i][2] - 0.5];
            let want = [0.1 * s + cos * r[0] - sin * r[1], sin * r[0] + cos * r[1], 0.5 + r[2]];
            for k in 0..3 {
                assert!((p[k] - want[k]).abs() < 2e-5, "frame {f}: pinned particle {i} at {p:?}, path says {want:?}");
            }
        }
    }
    // The free end came round with it: turned rigidly, the tip (rest x ≈ 0.18 m) would sit at
    // x = 0.1, y ≈ 0.18; a hinge would leave it behind near y = 0.
    let last = run.frames.last().unwrap();
    let tip: Vec<&[f32; 3]> = last.iter().zip(&run.rest).filter(|(_, r)| r[0] > 0.16).map(|(p, _)| p).collect();
    let y = tip.iter().map(|p| p[1] as f64).sum::<f64>() / tip.len() as f64;
    let x = tip.iter().map(|p| p[0] as f64).sum::<f64>() / tip.len() as f64;
    eprintln!("tip after the quarter turn: x {x:.3} m, y {y:.3} m");
    assert!(y > 0.12 && (x - 0.1).abs() < 0.08, "the tip is at x {x:.3}, y {y:.3} m after the pin turned a quarter");
}

#[test]
fn gpu_pins_match_the_cpu_on_lavapipe() {
    if splatbake::sim::gpu::GpuContext::new().is_err() {
        assert!(std::env::var("SPLATBAKE_TEST_CLIENTS").as_deref() != Ok("1"), "no GPU adapter (lavapipe)");
        return;
    }
    let path = "[[0.0, 0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0], [0.25, 0.1, 0.0, 0.5, 0.70710678, 0.0, 0.0, 0.70710678]]";
    let text = bar_scene(0.02, path, 2);
    let cpu = run_bar(&text, BackendKind::Cpu);
    let gpu = run_bar(&text, BackendKind::Gpu);
    let mut worst = (0.0f32, 0.0f32);
    for (c, g) in cpu.frames.iter().zip(&gpu.frames) {
        for (i, (a, b)) in c.iter().zip(g).enumerate() {
            let d = (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max);
            if cpu.pinned[i] {
                worst.0 = worst.0.max(d);
            } else {
                worst.1 = worst.1.max(d);
            }
        }
    }
    eprintln!("gpu − cpu after 2 frames: pinned {:.2e} m, free {:.2e} m", worst.0, worst.1);
    assert!(worst.0 < 1e-5, "pinned particles differ by {} m", worst.0);
    assert!(worst.1 < 1e-3 * 0.02, "free particles differ by {} m (dx 0.02)", worst.1);
}

fn jelly_scene(dir: &Path, frames: u32) -> PathBuf {
    let text = format!(
        "[simulation]\ndx = 0.05\nframes = {frames}\nfps = 24\n{MATERIALS}\n[[objects]]\nname = \"cube\"\n\
         shape = {{ kind = \"box\", size = [0.3, 0.3, 0.3] }}\nmaterial = \"jelly\"\n\
         transform = {{ translate = [0.0, 0.0, 0.4] }}\nvelocity = [0.5, 0.0, 0.0]\n\
         [[colliders]]\nkind = \"ground\"\n"
    );
    let path = dir.join("jelly.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn ply_bytes(out: &Path, frames: std::ops::RangeInclusive<u32>) -> Vec<Vec<u8>> {
    frames.map(|f| std::fs::read(out.join(format!("ply/frame_{f:04}.ply"))).unwrap()).collect()
}

#[test]
fn headless_bakes_print_progress_and_rebake_from_frame_n_is_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let scene = jelly_scene(dir.path(), 6);
    let out = dir.path().join("out");
    // stderr is a pipe here, as in Blender: `auto` prints plain lines.
    let o = common::splatbake().arg("bake").arg(&scene).arg("-o").arg(&out).arg("--keep-states").output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("progress: frame ")).collect();
    let mut done_before = 0;
    for l in &lines {
        // `progress: frame N/6 P% eta T (…)`, N never going back.
        let n: u32 = l["progress: frame ".len()..].split('/').next().unwrap().parse().unwrap();
        assert!(n >= done_before && l.contains("/6 ") && l.contains("% eta "), "{l}");
        done_before = n;
    }
    for k in 1..=6 {
        assert!(lines.iter().any(|l| l.starts_with(&format!("progress: frame {k}/6 "))), "no frame {k}: {stderr}");
    }
    assert!(lines.last().unwrap().contains("6/6 100.0%"), "{stderr}");
    let first = ply_bytes(&out, 0..=6);
    // Kept: every frame's checkpoint (the cost per frame is reported in the PR notes).
    for f in 0..=6 {
        assert!(out.join(format!(".splatbake/checkpoint_{f:04}.bin.zst")).is_file(), "frame {f} not kept");
    }
    let o = common::splatbake()
        .args(["--progress", "json", "bake"])
        .arg(&scene)
        .arg("-o")
        .arg(&out)
        .args(["--keep-states", "--from-frame", "3"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: Vec<serde_json::Value> =
        String::from_utf8_lossy(&o.stdout).lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    assert!(json.iter().any(|j| j["stage"] == "simulate" && j["done"] == 4 && j["percent"].is_number()));
    assert_eq!(ply_bytes(&out, 3..=6), first[3..].to_vec(), "frames 3..6 rebaked from frame 3 differ");
    // An edit that changes the particle set is refused, naming why.
    std::fs::write(&scene, std::fs::read_to_string(&scene).unwrap().replace("[0.3, 0.3, 0.3]", "[0.3, 0.3, 0.4]"))
        .unwrap();
    let o = common::splatbake()
        .args(["--progress", "none", "bake"])
        .arg(&scene)
        .arg("-o")
        .arg(&out)
        .args(["--from-frame", "3"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("--from-frame 3") && stderr.contains("particles"), "{stderr}");
    assert_eq!(ply_bytes(&out, 3..=6), first[3..].to_vec(), "a refused rebake touched the frames");
}

#[test]
fn cancelling_a_bake_says_so_in_json_and_exits_130() {
    let dir = tempfile::tempdir().unwrap();
    let scene = jelly_scene(dir.path(), 48);
    let out = dir.path().join("out");
    let child = common::splatbake()
        .args(["--progress", "json", "bake"])
        .arg(&scene)
        .arg("-o")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while !out.join(".splatbake/frame_0002.state").exists() {
        assert!(started.elapsed() < Duration::from_secs(120), "bake never reached frame 2");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: sending a signal to our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", String::from_utf8_lossy(&o.stderr));
    let last: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(last["stage"], "cancelled");
    let k = last["frame"].as_u64().unwrap();
    assert_eq!(last["message"], format!("cancelled after frame {k}; resume with --resume"));
    assert!(out.join(format!("ply/frame_{k:04}.ply")).is_file());
    assert!(!out.join(format!("ply/frame_{:04}.ply", k + 1)).exists());
}

#[test]
fn plan_warns_by_name_about_a_flat_source_marked_to_be_filled() {
    let dir = tempfile::tempdir().unwrap();
    // A 1 m plane as Blender's OBJ exporter writes one (v, vn, f with //).
    std::fs::write(
        dir.path().join("plane.obj"),
        "o Plane\nv -0.5 0 0.5\nv 0.5 0 0.5\nv -0.5 0 -0.5\nv 0.5 0 -0.5\nvn 0 1 0\nf 1//1 2//1 4//1 3//1\n",
    )
    .unwrap();
    let text = format!(
        "[simulation]\ndx = 0.05\nframes = 1\n{MATERIALS}\n[[objects]]\nname = \"Plane\"\nsource = \"plane.obj\"\n\
         material = \"jelly\"\nfill = true\n"
    );
    let scene = dir.path().join("plane.toml");
    std::fs::write(&scene, text).unwrap();
    let o = common::splatbake().args(["--progress", "none", "plan"]).arg(&scene).arg("--json").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let warnings = json["source_warnings"].as_array().unwrap();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    let w = warnings[0].as_str().unwrap();
    assert!(w.contains("`Plane`") && w.contains("flat") && w.contains("cannot be"), "{w}");
    let o = common::splatbake().args(["--progress", "none", "plan"]).arg(&scene).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("warning: objects[0] `Plane`"));
}
