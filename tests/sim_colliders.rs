//! Mesh colliders end to end: a scene file names an OBJ paddle (written here) as a
//! `kind = "mesh"` collider whose path turns it 90° about z in 0.5 s; the paddle sweeps a
//! gelatine cube (E = 2·10⁴ Pa, ρ = 1000) across the ground. No particle may be inside the
//! paddle's core (the paddle shrunk by one cell) in any frame, and the cube must be pushed at
//! least 5 cm. The paddle's pose is computed here from the path's meaning (a quarter turn about
//! z, linear in angle), not by the solver's code.
//!
//! `SPLATBAKE_PADDLE_DX=0.0125,0.01` runs the same sweep at other spacings too (by hand: the
//! report's resolution figures).

mod common;

use std::f64::consts::FRAC_PI_2;
use std::path::Path;

use splatbake::sim::cpu::CpuSolver;
use splatbake::sim::frames::ParticleSetup;
use splatbake::sim::Backend;

const PIVOT: [f64; 3] = [0.3, 0.3, 0.0];
/// The paddle in its own frame (pivot at the origin): 0.30 m long along x, 6 cm thick, 12 cm tall.
const LO: [f64; 3] = [0.02, -0.03, 0.005];
const HI: [f64; 3] = [0.32, 0.03, 0.125];

/// An OBJ of the box `lo..hi` (scene coordinates, Z up), wound outwards, written Y-up as OBJ is.
fn write_box_obj(path: &Path, lo: [f64; 3], hi: [f64; 3]) {
    let corner = |i: usize| {
        [
            if i & 1 == 1 { hi[0] } else { lo[0] },
            if i & 2 == 2 { hi[1] } else { lo[1] },
            if i & 4 == 4 { hi[2] } else { lo[2] },
        ]
    };
    let mut text = String::from("# paddle\n");
    for i in 0..8 {
        let p = corner(i);
        // Scene (x, y, z) is OBJ (x, z, -y): the reader turns Y-up to Z-up by +90° about x.
        text += &format!("v {} {} {}\n", p[0], p[2], -p[1]);
    }
    for q in [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]] {
        text += &format!("f {} {} {}\nf {} {} {}\n", q[0] + 1, q[1] + 1, q[2] + 1, q[0] + 1, q[2] + 1, q[3] + 1);
    }
    std::fs::write(path, text).unwrap();
}

fn scene_text(dx: f64) -> String {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    common::gelatine_room_scene(dx, 15)
        + &format!(
            r#"
[[colliders]]
kind = "mesh"
source = "paddle.obj"
transform = {{ translate = [{}, {}, {}] }}
mode = "slip"
friction = 0.2
path = {{ keyframes = [[0.0, 0.3, 0.3, 0.0, 1, 0, 0, 0], [0.5, 0.3, 0.3, 0.0, {h}, 0, 0, {h}]] }}
"#,
            PIVOT[0], PIVOT[1], PIVOT[2]
        )
}

/// A 10 cm cube of particles (2 per cell per axis) at 45° in the paddle's sweep, on the ground.
fn cube(dx: f64) -> ParticleSetup {
    let r = 0.25 * std::f64::consts::FRAC_1_SQRT_2;
    common::particle_cube([PIVOT[0] + r, PIVOT[1] + r, 0.05], 0.05, dx / 2.0)
}

/// Deepest a particle gets into the paddle's core (in cells; negative = outside it) at time `t`.
fn core_depth(positions: &[[f32; 3]], t: f64, dx: f64) -> f64 {
    let angle = FRAC_PI_2 * (t / 0.5).clamp(0.0, 1.0);
    let (s, c) = angle.sin_cos();
    positions
        .iter()
        .map(|p| {
            let d = [p[0] as f64 - PIVOT[0], p[1] as f64 - PIVOT[1], p[2] as f64 - PIVOT[2]];
            let local = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
            // Depth inside the core box, the paddle shrunk by dx on every side.
            (0..3).map(|a| (local[a] - (LO[a] + dx)).min((HI[a] - dx) - local[a])).fold(f64::INFINITY, f64::min) / dx
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

fn centroid(p: &[[f32; 3]]) -> [f64; 3] {
    let mut s = [0.0; 3];
    for q in p {
        for a in 0..3 {
            s[a] += q[a] as f64 / p.len() as f64;
        }
    }
    s
}

/// Runs the sweep at `dx`: (deepest core penetration over all frames in cells, push in m,
/// particles, wall time).
fn sweep(dx: f64) -> (f64, f64, usize, std::time::Duration) {
    let dir = tempfile::tempdir().unwrap();
    write_box_obj(&dir.path().join("paddle.obj"), LO, HI);
    let path = dir.path().join("paddle.toml");
    std::fs::write(&path, scene_text(dx)).unwrap();
    let scene = splatbake::scene::load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
    let setup = cube(dx);
    let n = setup.len();
    let start_c = centroid(&setup.positions);
    let config = splatbake::scene::solver::sim_config(&scene, &path, &setup).unwrap_or_else(|e| panic!("{e}"));
    let started = std::time::Instant::now();
    let mut solver = CpuSolver::new(config, setup).unwrap_or_else(|e| panic!("{e}"));
    let mut worst = f64::NEG_INFINITY;
    let mut last = Vec::new();
    for _ in 0..15 {
        let f = solver.advance_frame().unwrap_or_else(|e| panic!("{e}"));
        worst = worst.max(core_depth(&f.positions, solver.time(), dx));
        last = f.positions;
    }
    let end_c = centroid(&last);
    let push = ((end_c[0] - start_c[0]).powi(2) + (end_c[1] - start_c[1]).powi(2)).sqrt();
    (worst, push, n, started.elapsed())
}

#[test]
fn a_rotating_mesh_paddle_sweeps_a_jelly_cube_without_entering_it() {
    let mut spacings = vec![0.02];
    if let Ok(extra) = std::env::var("SPLATBAKE_PADDLE_DX") {
        spacings.extend(extra.split(',').filter_map(|s| s.trim().parse::<f64>().ok()));
    }
    for dx in spacings {
        let (depth, push, n, took) = sweep(dx);
        eprintln!(
            "paddle sweep dx {dx}: {n} particles, deepest in the core {depth:.3} cells, push {push:.4} m, {took:?}"
        );
        assert!(depth < 0.0, "dx {dx}: a particle entered the paddle's core ({depth:.3} cells deep)");
        assert!(push >= 0.05, "dx {dx}: the cube moved only {push:.4} m");
    }
}

/// A bad path row is refused at load, naming the collider, the row and the file.
#[test]
fn mixed_path_rows_are_refused_with_the_row_named() {
    let dir = tempfile::tempdir().unwrap();
    write_box_obj(&dir.path().join("paddle.obj"), LO, HI);
    let path = dir.path().join("bad.toml");
    let text = scene_text(0.02).replace("[0.5, 0.3, 0.3, 0.0, 0.7", "[0.5, 0.3, 0.3, 0.0], [0.6, 0.3, 0.3, 0.0, 0.7");
    std::fs::write(&path, text).unwrap();
    let e = splatbake::scene::load_scene(&path).unwrap_err().to_string();
    assert!(e.contains("colliders[1].path.keyframes[1]") && e.contains("bad.toml"), "{e}");
    let missing = scene_text(0.02).replace("paddle.obj", "nothing.obj");
    std::fs::write(&path, missing).unwrap();
    let e = splatbake::scene::load_scene(&path).unwrap_err().to_string();
    assert!(e.contains("colliders[1].source") && e.contains("nothing.obj"), "{e}");
}

/// An ASCII STL of the box `lo..hi` (STL is Z-up like the scene: no axis change).
fn write_box_stl(path: &Path, lo: [f64; 3], hi: [f64; 3]) {
    let corner = |i: usize| {
        [
            if i & 1 == 1 { hi[0] } else { lo[0] },
            if i & 2 == 2 { hi[1] } else { lo[1] },
            if i & 4 == 4 { hi[2] } else { lo[2] },
        ]
    };
    let mut text = String::from("solid paddle\n");
    for q in [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]] {
        for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
            text += "facet normal 0 0 0\nouter loop\n";
            for i in t {
                let p = corner(i);
                text += &format!("vertex {} {} {}\n", p[0], p[1], p[2]);
            }
            text += "endloop\nendfacet\n";
        }
    }
    std::fs::write(path, text + "endsolid paddle\n").unwrap();
}

/// The same paddle as OBJ (Y-up) and STL (Z-up) lands in the same place: both readers' axes
/// and the collider's transform agree, so the two fields are the same numbers.
#[test]
fn obj_and_stl_paddles_give_the_same_field() {
    let dir = tempfile::tempdir().unwrap();
    write_box_obj(&dir.path().join("paddle.obj"), LO, HI);
    write_box_stl(&dir.path().join("paddle.stl"), LO, HI);
    let fields: Vec<_> = ["paddle.obj", "paddle.stl"]
        .iter()
        .map(|name| {
            let path = dir.path().join("s.toml");
            std::fs::write(&path, scene_text(0.02).replace("paddle.obj", name)).unwrap();
            let scene = splatbake::scene::load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
            let config =
                splatbake::scene::solver::sim_config(&scene, &path, &cube(0.02)).unwrap_or_else(|e| panic!("{e}"));
            config.colliders[1].clone()
        })
        .collect();
    let mut inside = 0;
    for i in 0..400 {
        let f = i as f64 / 400.0;
        // Points along a diagonal through the paddle, at t = 0.3 s (rotated 54°).
        let x = [0.25 + 0.3 * f, 0.2 + 0.35 * f, 0.06];
        let [a, b] = [0, 1].map(|k| splatbake::sim::colliders::place(&fields[k], 0.3).sdf(x).map(|r| r.0));
        assert_eq!(a.is_some(), b.is_some(), "{x:?}");
        if let (Some(a), Some(b)) = (a, b) {
            assert!((a - b).abs() < 1e-6, "{x:?}: obj {a} stl {b}");
            inside += (a < 0.0) as usize;
        }
    }
    assert!(inside > 10, "{inside} points inside");
}

/// A deforming collider from a per-frame OBJ sequence: a plate that rises 2 cm a frame under a
/// gelatine cube (frames at the scene's 24 fps). The cube rides it, moving at the plate's speed
/// (the field carries the surface velocity; push-out alone would leave it near rest) and no
/// particle enters the plate's core in any frame.
#[test]
fn a_rising_plate_sequence_lifts_a_cube() {
    let dir = tempfile::tempdir().unwrap();
    let (rise, frames) = (0.02, 6);
    for k in 1..=frames {
        let dz = rise * (k - 1) as f64;
        write_box_obj(&dir.path().join(format!("plate_{k:04}.obj")), [0.2, 0.2, 0.01 + dz], [0.8, 0.8, 0.05 + dz]);
    }
    let path = dir.path().join("lift.toml");
    let text = scene_text(0.02)
        .replace("frames = 15", "frames = 8")
        .replace("source = \"paddle.obj\"", "source = \"plate_####.obj\"")
        .replace(&format!("transform = {{ translate = [{}, {}, {}] }}", PIVOT[0], PIVOT[1], PIVOT[2]), "")
        .replace("mode = \"slip\"\nfriction = 0.2", "mode = \"separate\"\nfriction = 0.5");
    let text = text[..text.find("path = ").unwrap()].to_string();
    std::fs::write(&path, text).unwrap();
    let scene = splatbake::scene::load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut setup = cube(0.02);
    // The cube centred over the plate, its bottom 1 mm above the plate's top (z = 0.05).
    let c = centroid(&setup.positions);
    let lift = [0.5 - c[0], 0.5 - c[1], 0.051];
    for p in setup.positions.iter_mut() {
        *p = std::array::from_fn(|a| (p[a] as f64 + lift[a]) as f32);
    }
    let z0 = centroid(&setup.positions)[2];
    let config = splatbake::scene::solver::sim_config(&scene, &path, &setup).unwrap_or_else(|e| panic!("{e}"));
    let mut solver = CpuSolver::new(config, setup).unwrap_or_else(|e| panic!("{e}"));
    let speed = rise * 24.0;
    let mut vz_mid = 0.0;
    for f in 0..8 {
        let state = solver.advance_frame().unwrap_or_else(|e| panic!("{e}"));
        let t = solver.time();
        let top = 0.05 + speed * t.min((frames - 1) as f64 / 24.0);
        let core_hit = state
            .positions
            .iter()
            .filter(|p| (0.22..0.78).contains(&(p[0] as f64)) && (0.22..0.78).contains(&(p[1] as f64)))
            .map(|p| (top - 0.02) - p[2] as f64)
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(core_hit < 0.0, "frame {f}: a particle {core_hit:.4} m inside the plate's core (top {top:.3})");
        if f == 2 {
            vz_mid = state.velocities.iter().map(|v| v[2] as f64).sum::<f64>() / state.velocities.len() as f64;
        }
    }
    let rose = centroid(&solver.particles().x)[2] - z0;
    eprintln!("rising plate: mean vz at frame 3 {vz_mid:.3} m/s (plate {speed}), cube rose {rose:.4} m");
    assert!((vz_mid - speed).abs() < 0.25 * speed, "the cube moves at {vz_mid} m/s, the plate at {speed}");
    assert!(rose > 0.07, "the cube rose only {rose} m of the plate's 0.10");
}

const BLENDER_SQUASH: &str = r#"
import bpy, sys, json
out = sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_cube_add(size=0.2, location=(0.5, 0.5, 0.2))
ob = bpy.context.active_object
ob.rotation_euler = (0.0, 0.0, 0.4)
ob.shape_key_add(name="Basis")
k = ob.shape_key_add(name="Squash")
for v in k.data:
    v.co.z *= 0.5
    v.co.x *= 1.5
k.value = 0.0; k.keyframe_insert("value", frame=1)
k.value = 1.0; k.keyframe_insert("value", frame=4)
ob.location = (0.5, 0.5, 0.2); ob.keyframe_insert("location", frame=1)
ob.location = (0.6, 0.5, 0.2); ob.keyframe_insert("location", frame=4)
sc = bpy.context.scene
sc.frame_start, sc.frame_end = 1, 4
bpy.ops.wm.obj_export(filepath=out + "/squash.obj", export_animation=True, start_frame=1, end_frame=4,
                      export_materials=False, export_uv=False, export_normals=False)
res = {}
for f in (1, 2, 3, 4):
    sc.frame_set(f)
    dg = bpy.context.evaluated_depsgraph_get()
    e = ob.evaluated_get(dg)
    m = e.to_mesh()
    res[f] = [list(e.matrix_world @ v.co) for v in m.vertices]
    e.to_mesh_clear()
json.dump(res, open(out + "/blender.json", "w"))
"#;

/// A deforming collider as Blender writes it: a cube with an animated shape key and location,
/// exported by Blender 5.3.1's OBJ exporter with "Animation" on (`squash0001.obj` …). The
/// sequence `squash####.obj` read as a collider must put every vertex, at each frame's time,
/// where Blender's evaluated mesh has it (world space, Z-up).
#[test]
fn a_blender_obj_sequence_matches_blenders_evaluated_mesh() {
    let Some(py) = common::python313() else { return };
    let dir = tempfile::tempdir().unwrap();
    common::run_python(&py, BLENDER_SQUASH, &[dir.path().to_str().unwrap()]);
    let want: std::collections::BTreeMap<String, Vec<[f64; 3]>> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("blender.json")).unwrap()).unwrap();
    let path = dir.path().join("squash.toml");
    std::fs::write(&path, "[[colliders]]\nkind = \"mesh\"\nsource = \"squash####.obj\"\nfps = 24\n").unwrap();
    let scene = splatbake::scene::load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
    let c = splatbake::scene::solver::collider_params(&scene.colliders[0], 0, &path, 24.0)
        .unwrap_or_else(|e| panic!("{e}"));
    let splatbake::sim::ColliderShape::Mesh(m) = &c.shape else { panic!("not a mesh collider") };
    assert_eq!(m.frames.len(), 4);
    let mut worst = 0.0f64;
    for (frame, blender) in &want {
        let f: f64 = frame.parse().unwrap();
        let (ours, _) = m.vertices_at((f - 1.0) / 24.0);
        let near = |p: &[f64; 3], set: &[[f64; 3]]| {
            set.iter().map(|q| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>().sqrt()).fold(f64::INFINITY, f64::min)
        };
        for p in &ours {
            worst = worst.max(near(p, blender));
        }
        for q in blender {
            worst = worst.max(near(q, &ours));
        }
    }
    eprintln!("Blender OBJ sequence: worst vertex distance {worst:.2e} m over 4 frames");
    // The OBJ holds six decimals.
    assert!(worst < 2e-6, "vertices differ from Blender's by {worst} m");
}
