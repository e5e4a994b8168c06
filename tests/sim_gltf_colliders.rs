//! Animated glTF colliders (`kind = "mesh"` whose `source` is a glTF/GLB with animations):
//!
//! - Blender 5.0.1 and 5.3.1 make four (an object-transform animation with LINEAR keys, one
//!   with Bezier keys, which Blender writes as CUBICSPLINE, a shape-key animation and a two-bone
//!   armature bending a column, whose constant channels it writes as STEP), export each with their glTF exporter and write
//!   their own evaluated vertices at whole and fractional frames
//!   (`tests/clients/blender_anim_colliders.py`). Read as a scene's collider, our vertices at
//!   each frame's time (Blender writes frame f at f / fps) must be Blender's, Z-up, within 1 µm
//!   at whole frames (the file holds f32; measured ≤ 1e-7 m) and 0.1 mm between them (measured
//!   ≤ 1e-7 m where the file holds Blender's own keys; 7.6e-5 m for the armature, which the
//!   exporter samples once per frame while Blender evaluates its quaternion keys in between).
//!   Khronos' gltf-validator must find no error in the files.
//! - A glTF piston (a box whose morph target pushes its +x face 20 cm out in 0.25 s, written
//!   here) pushes a gelatine cube (E = 2·10⁴ Pa, ρ = 1000) along the ground: no particle inside
//!   the piston's core (the box at that time shrunk by one cell) in any frame, and the cube
//!   pushed at least 5 cm. The piston's shape over time is worked out here from the file's
//!   meaning, not by the solver's code.

mod common;

use std::path::Path;

use splatbake::sim::cpu::CpuSolver;
use splatbake::sim::frames::ParticleSetup;
use splatbake::sim::Backend;

/// Largest distance from a vertex of either set to the nearest of the other.
fn hausdorff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let near = |p: &[f64; 3], set: &[[f64; 3]]| {
        set.iter().map(|q| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt()).fold(f64::INFINITY, f64::min)
    };
    let ab = a.iter().map(|p| near(p, b)).fold(0.0, f64::max);
    let ba = b.iter().map(|q| near(q, a)).fold(0.0, f64::max);
    ab.max(ba)
}

/// A GLB's JSON chunk (the file's own view of its animations).
fn glb_json(path: &Path) -> serde_json::Value {
    let b = std::fs::read(path).unwrap();
    let len = u32::from_le_bytes([b[12], b[13], b[14], b[15]]) as usize;
    serde_json::from_slice(&b[20..20 + len]).unwrap()
}

#[derive(serde::Deserialize)]
struct BlenderFrames {
    fps: f64,
    frames: Vec<BlenderFrame>,
}

#[derive(serde::Deserialize)]
struct BlenderFrame {
    frame: f64,
    verts: Vec<[f64; 3]>,
}

/// The collider `source` (with `extra` scene lines) as the scene layer reads it.
fn mesh_collider(dir: &Path, source: &str, extra: &str) -> Result<splatbake::sim::ColliderParams, String> {
    let path = dir.join(format!("{source}.toml"));
    std::fs::write(&path, format!("[[colliders]]\nkind = \"mesh\"\nsource = \"{source}\"\n{extra}")).unwrap();
    let scene = splatbake::scene::load_scene(&path).map_err(|e| e.to_string())?;
    splatbake::scene::solver::collider_params(&scene.colliders[0], 0, &path, 24.0).map_err(|e| e.to_string())
}

#[test]
fn blender_animated_gltf_colliders_match_blenders_evaluated_vertices() {
    let pythons = common::blender_pythons();
    let node = common::node_with("gltf-validator");
    for py in &pythons {
        let dir = tempfile::tempdir().unwrap();
        let script = common::client_script("blender_anim_colliders.py");
        let out = std::process::Command::new(py).arg(&script).arg(dir.path()).output().expect("spawn blender python");
        assert!(out.status.success(), "{}: {}", py.display(), String::from_utf8_lossy(&out.stderr));
        for case in ["rigid", "cubic", "morph", "skin"] {
            let glb = dir.path().join(format!("{case}.glb"));
            let want: BlenderFrames =
                serde_json::from_str(&std::fs::read_to_string(dir.path().join(format!("{case}.json"))).unwrap())
                    .unwrap();
            let c = mesh_collider(dir.path(), &format!("{case}.glb"), "").unwrap_or_else(|e| panic!("{case}: {e}"));
            let splatbake::sim::ColliderShape::Mesh(m) = &c.shape else { panic!("{case}: not a mesh collider") };
            assert!(m.is_deforming(), "{case}: the animation was not picked up");
            let (mut whole, mut between, mut moved) = (0.0f64, 0.0f64, 0.0f64);
            let first = &want.frames[0].verts;
            for f in &want.frames {
                let (ours, _) = m.vertices_at(f.frame / want.fps);
                let d = hausdorff(&ours, &f.verts);
                if f.frame.fract() == 0.0 {
                    whole = whole.max(d);
                } else {
                    between = between.max(d);
                }
                moved = moved.max(hausdorff(first, &f.verts));
            }
            eprintln!(
                "{} {case}: worst {whole:.2e} m at whole frames, {between:.2e} m between; Blender's mesh moves up to {moved:.3} m",
                py.display()
            );
            assert!(
                moved > 0.1,
                "{case}: Blender's animation hardly moves ({moved} m); the comparison would prove nothing"
            );
            assert!(whole < 1e-6, "{case}: our vertices are {whole} m from Blender's at a whole frame");
            assert!(between < 1e-4, "{case}: our vertices are {between} m from Blender's between frames");
            if let Some(node) = &node {
                let out = std::process::Command::new(node)
                    .arg(common::client_script("gltf_validate.mjs"))
                    .arg(&glb)
                    .output()
                    .unwrap();
                assert!(out.status.success(), "gltf-validator: {}", String::from_utf8_lossy(&out.stderr));
                let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
                let errors: Vec<_> =
                    report["messages"].as_array().unwrap().iter().filter(|m| m[1].as_i64() == Some(0)).collect();
                assert!(errors.is_empty(), "{case}: gltf-validator errors {errors:?}");
            }
        }
        // The animation by name, and an unknown name refused naming the file, the field and the
        // names the file has.
        let name = glb_json(&dir.path().join("rigid.glb"))["animations"][0]["name"].as_str().unwrap().to_string();
        let named = mesh_collider(dir.path(), "rigid.glb", &format!("animation = \"{name}\"\n"));
        assert!(named.is_ok(), "{named:?}");
        let e = mesh_collider(dir.path(), "rigid.glb", "animation = \"Nope\"\n").unwrap_err();
        assert!(e.contains("rigid.glb") && e.contains("animation") && e.contains("Nope") && e.contains(&name), "{e}");
    }
}

/// The piston in the scene (Z up): a box x 0.05..0.25, y 0.2..0.6, z 0.005..0.125 whose +x face
/// moves to x = 0.45 between t = 0 and 0.25 s (linear), held after.
const LO: [f64; 3] = [0.05, 0.2, 0.005];
const HI: [f64; 3] = [0.25, 0.6, 0.125];
const STROKE: f64 = 0.2;
const STROKE_S: f64 = 0.25;

/// A glTF 2.0 file (with its .bin) of the piston: 8 corners, 12 outward triangles, one morph
/// target moving the +x corners by `STROKE`, its weight animated 0 → 1 (LINEAR). glTF is Y up:
/// scene (x, y, z) is glTF (x, z, −y).
fn write_piston(dir: &Path) {
    let corner = |i: usize| {
        let s = [
            if i & 1 == 1 { HI[0] } else { LO[0] },
            if i & 2 == 2 { HI[1] } else { LO[1] },
            if i & 4 == 4 { HI[2] } else { LO[2] },
        ];
        [s[0] as f32, s[2] as f32, -s[1] as f32]
    };
    let mut bin: Vec<u8> = Vec::new();
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for i in 0..8 {
        let p = corner(i);
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
        bin.extend(p.iter().flat_map(|c| c.to_le_bytes()));
    }
    for i in 0..8 {
        let d = if i & 1 == 1 { [STROKE as f32, 0.0, 0.0] } else { [0.0; 3] };
        bin.extend(d.iter().flat_map(|c| c.to_le_bytes()));
    }
    // Outward in the scene frame; the Y-up turn is a rotation, so the winding stays outward.
    let quads = [[0u16, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    for q in quads {
        for i in [q[0], q[1], q[2], q[0], q[2], q[3]] {
            bin.extend(i.to_le_bytes());
        }
    }
    for v in [0.0f32, STROKE_S as f32, 0.0, 1.0] {
        bin.extend(v.to_le_bytes());
    }
    std::fs::write(dir.join("piston.bin"), &bin).unwrap();
    let gltf = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "Piston", "mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 2, "targets": [{"POSITION": 1}]}], "weights": [0.0]}],
        "buffers": [{"uri": "piston.bin", "byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 96},
            {"buffer": 0, "byteOffset": 96, "byteLength": 96},
            {"buffer": 0, "byteOffset": 192, "byteLength": 72},
            {"buffer": 0, "byteOffset": 264, "byteLength": 16}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 8, "type": "VEC3", "min": lo, "max": hi},
            {"bufferView": 1, "componentType": 5126, "count": 8, "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [STROKE, 0.0, 0.0]},
            {"bufferView": 2, "componentType": 5123, "count": 36, "type": "SCALAR"},
            {"bufferView": 3, "byteOffset": 0, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0.0], "max": [STROKE_S]},
            {"bufferView": 3, "byteOffset": 8, "componentType": 5126, "count": 2, "type": "SCALAR"}
        ],
        "animations": [{"name": "Push", "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                        "samplers": [{"input": 3, "output": 4, "interpolation": "LINEAR"}]}]
    });
    std::fs::write(dir.join("piston.gltf"), serde_json::to_string_pretty(&gltf).unwrap()).unwrap();
}

fn scene_text(dx: f64, frames: u32) -> String {
    common::gelatine_room_scene(dx, frames)
        + r#"
[[colliders]]
kind = "mesh"
source = "piston.gltf"
mode = "slip"
friction = 0.2
"#
}

/// A 10 cm cube of particles (2 per cell per axis) on the ground in the piston's stroke.
fn cube(dx: f64) -> ParticleSetup {
    common::particle_cube([0.40, 0.40, 0.05], 0.05, dx / 2.0)
}

/// Deepest a particle gets into the piston's core at time `t` (in cells; negative = outside).
fn core_depth(positions: &[[f32; 3]], t: f64, dx: f64) -> f64 {
    let face = HI[0] + STROKE * (t / STROKE_S).clamp(0.0, 1.0);
    let (lo, hi) = (LO.map(|c| c + dx), [face - dx, HI[1] - dx, HI[2] - dx]);
    positions
        .iter()
        .map(|p| (0..3).map(|a| (p[a] as f64 - lo[a]).min(hi[a] - p[a] as f64)).fold(f64::INFINITY, f64::min) / dx)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Runs the piston at `dx`: (deepest core penetration over all frames in cells, push in m,
/// particles, wall time).
fn push(dx: f64, frames: u32) -> (f64, f64, usize, std::time::Duration) {
    let dir = tempfile::tempdir().unwrap();
    write_piston(dir.path());
    let path = dir.path().join("piston.toml");
    std::fs::write(&path, scene_text(dx, frames)).unwrap();
    let scene = splatbake::scene::load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
    let setup = cube(dx);
    let x0 = setup.positions.iter().map(|p| p[0] as f64).sum::<f64>() / setup.len() as f64;
    let config = splatbake::scene::solver::sim_config(&scene, &path, &setup).unwrap_or_else(|e| panic!("{e}"));
    let started = std::time::Instant::now();
    let mut solver = CpuSolver::new(config, setup).unwrap_or_else(|e| panic!("{e}"));
    let mut worst = f64::NEG_INFINITY;
    let mut last = Vec::new();
    for _ in 0..frames {
        let f = solver.advance_frame().unwrap_or_else(|e| panic!("{e}"));
        worst = worst.max(core_depth(&f.positions, solver.time(), dx));
        last = f.positions;
    }
    let push = last.iter().map(|p| p[0] as f64).sum::<f64>() / last.len() as f64 - x0;
    (worst, push, last.len(), started.elapsed())
}

/// `SPLATBAKE_PISTON_DX=0.0125,0.01` runs the same push at other spacings too (by hand).
#[test]
fn a_gltf_morph_piston_pushes_a_jelly_cube_without_entering_it() {
    let mut spacings = vec![0.02];
    if let Ok(extra) = std::env::var("SPLATBAKE_PISTON_DX") {
        spacings.extend(extra.split(',').filter_map(|s| s.trim().parse::<f64>().ok()));
    }
    for dx in spacings {
        let (worst, push, n, took) = push(dx, 10);
        eprintln!(
            "glTF piston dx {dx}: {n} particles, deepest in the core {worst:.3} cells, push {push:.4} m, {took:?}"
        );
        assert!(worst < 0.0, "dx {dx}: a particle entered the piston's core ({worst:.3} cells deep)");
        assert!(push >= 0.05, "dx {dx}: the cube moved only {push:.4} m");
    }
}

/// Bad animation input names the file and the field: a sampler whose output has too few values,
/// and an `animation` on a file that is not glTF.
#[test]
fn bad_animations_are_refused_naming_the_file_and_the_field() {
    let dir = tempfile::tempdir().unwrap();
    write_piston(dir.path());
    let text = std::fs::read_to_string(dir.path().join("piston.gltf")).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["accessors"][4]["count"] = serde_json::json!(1);
    std::fs::write(dir.path().join("short.gltf"), json.to_string()).unwrap();
    let e = mesh_collider(dir.path(), "short.gltf", "").unwrap_err();
    assert!(e.contains("short.gltf") && e.contains("animations[0].samplers[0].output"), "{e}");
    // A claimed count far beyond the buffer is refused before anything is allocated.
    json["accessors"][4]["count"] = serde_json::json!(1u64 << 40);
    std::fs::write(dir.path().join("huge.gltf"), json.to_string()).unwrap();
    let e = mesh_collider(dir.path(), "huge.gltf", "").unwrap_err();
    assert!(e.contains("huge.gltf") && e.contains("animations[0].samplers[0].output"), "{e}");
    std::fs::write(dir.path().join("plate.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = mesh_collider(dir.path(), "plate.obj", "animation = \"Push\"\n").unwrap_err();
    assert!(e.contains("plate.obj") && e.contains("colliders[0].animation"), "{e}");
    // The piston's own animation by name; the file says what it has.
    assert!(mesh_collider(dir.path(), "piston.gltf", "animation = \"Push\"\n").is_ok());
}
