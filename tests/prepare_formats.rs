//! Mesh formats beyond glTF, made from real models by Blender 5.0's own exporters (the same
//! importers Objaverse-XL's render scripts use): OBJ+MTL+PNG, binary and ASCII STL, PLY with
//! faces, USDZ (read back through usd-core). Each converts to the bounds (and, where the format
//! carries it, the colour) of the GLB; damaged files fail cleanly; point-cloud PLYs become
//! Gaussians.

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::process::Command;

use splatbake::formats::mesh::{load_mesh, Mesh};
use splatbake::formats::{Content, InputKind};
use splatbake::prepare::mesh::sample::{sample_surface, SurfaceOptions};

const EXPORT_PY: &str = r#"
import os, sys, bpy
src, out = sys.argv[-2], sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=src)
folder = os.path.dirname(out)
for i, img in enumerate(bpy.data.images):
    if img.packed_file is not None or img.source == "FILE":
        img.filepath_raw = os.path.join(folder, f"{os.path.basename(out)}_tex{i}.png")
        img.file_format = "PNG"
        img.save()
        if img.packed_file is not None:
            img.unpack(method="REMOVE")
        img.filepath = img.filepath_raw
        img.reload()
bpy.ops.wm.obj_export(filepath=out + ".obj", path_mode="COPY", export_materials=True)
bpy.ops.wm.stl_export(filepath=out + ".stl")
bpy.ops.wm.stl_export(filepath=out + ".ascii.stl", ascii_format=True)
bpy.ops.wm.ply_export(filepath=out + ".ply", export_colors="SRGB")
bpy.ops.wm.usd_export(filepath=out + ".usdz")
"#;

use common::real_gltf as fixture;

/// Exports `glb` with Blender into `dir` as `<stem>.{obj,stl,ascii.stl,ply,usdz}`.
fn blender_export(py: &Path, glb: &Path, dir: &Path, stem: &str) -> PathBuf {
    let script = dir.join("export.py");
    std::fs::write(&script, EXPORT_PY).unwrap();
    let out = dir.join(stem);
    let o = Command::new(py).arg(&script).arg(glb).arg(&out).output().unwrap();
    assert!(o.status.success(), "Blender export: {}", String::from_utf8_lossy(&o.stderr));
    out
}

fn with_ext(base: &Path, ext: &str) -> PathBuf {
    PathBuf::from(format!("{}.{ext}", base.display()))
}

fn mean_dc(mesh: &Mesh, spacing: f32) -> [f32; 3] {
    let (cloud, _) = sample_surface(mesh, &SurfaceOptions::with_spacing(spacing)).unwrap();
    let n = cloud.len() as f32;
    cloud.sh_dc.iter().fold([0.0f32; 3], |acc, dc| std::array::from_fn(|c| acc[c] + dc[c] / n))
}

fn assert_same(label: &str, reference: &Mesh, mesh: &Mesh, colour: bool) {
    let (lo, hi) = reference.bounds().unwrap();
    let (lo2, hi2) = mesh.bounds().unwrap();
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max);
    for k in 0..3 {
        assert!(
            (lo[k] - lo2[k]).abs() <= 0.01 * extent && (hi[k] - hi2[k]).abs() <= 0.01 * extent,
            "{label}: bounds {lo:?}..{hi:?} vs {lo2:?}..{hi2:?}"
        );
    }
    assert!(
        (mesh.area() / reference.area() - 1.0).abs() < 0.01,
        "{label}: area {} vs {}",
        mesh.area(),
        reference.area()
    );
    if colour {
        let spacing = (reference.area() as f32 / 20_000.0).sqrt();
        let (a, b) = (mean_dc(reference, spacing), mean_dc(mesh, spacing));
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 0.05, "{label}: mean SH DC {a:?} vs {b:?}");
        }
    }
}

#[test]
fn blender_exports_convert_like_the_glb() {
    let Some(py) = common::python_with(&["bpy", "pxr"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    // An asymmetric textured model (any axis mix-up moves its bounds), and a vertex-coloured one
    // for PLY colours.
    let tree = fixture("low-poly-tree.glb");
    let base = blender_export(&py, &tree, dir.path(), "tree");
    let reference = load_mesh(&tree).unwrap();
    for (ext, colour) in [("obj", true), ("stl", false), ("ascii.stl", false), ("ply", false), ("usdz", true)] {
        let path = with_ext(&base, ext);
        let mesh = load_mesh(&path).unwrap_or_else(|e| panic!("{ext}: {e}"));
        assert_same(ext, &reference, &mesh, colour);
    }
    let boxes = fixture("BoxVertexColors.glb");
    let base = blender_export(&py, &boxes, dir.path(), "box");
    let mut reference = load_mesh(&boxes).unwrap();
    // PLY keeps COLOR_0 only, not the material's 0.8 base-colour factor: compare vertex colours.
    reference.materials.iter_mut().for_each(|m| m.base_color = [1.0; 4]);
    let ply = with_ext(&base, "ply");
    assert!(splatbake::formats::sniff(&ply).is_mesh(), "a PLY with faces is a mesh");
    assert_same("vertex-coloured ply", &reference, &load_mesh(&ply).unwrap(), true);
}

/// Damaged OBJ, STL, PLY and USDZ files: an error naming the file from the library, and exit 1
/// with no output from `convert`; mutations of the OBJ/STL/PLY never panic.
#[test]
fn damaged_files_of_each_kind_fail_cleanly() {
    let Some(py) = common::python_with(&["bpy", "pxr"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let base = blender_export(&py, &fixture("BoxVertexColors.glb"), dir.path(), "m");
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n.max(1) as u64) as usize
    };
    for ext in ["obj", "stl", "ascii.stl", "ply", "usdz"] {
        let clean = std::fs::read(with_ext(&base, ext)).unwrap();
        let target = dir.path().join(format!("damaged.{}", ext.rsplit('.').next().unwrap()));
        // Cut in half: always an error.
        std::fs::write(&target, &clean[..clean.len() / 2]).unwrap();
        let err = load_mesh(&target).expect_err(ext).to_string();
        assert!(err.contains("damaged"), "{ext}: {err}");
        let out = dir.path().join("out.ply");
        let o = common::splatbake()
            .args(["--progress", "none", "convert"])
            .arg(&target)
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{ext}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains("damaged"));
        assert!(!out.exists(), "{ext}: partial output");
        if ext == "usdz" {
            continue; // the bridge is a separate process: a crash there is an error here.
        }
        for trial in 0..400 {
            let mut bytes = clean.clone();
            match trial % 3 {
                0 => {
                    for _ in 0..1 + next(4) {
                        let at = next(bytes.len());
                        bytes[at] = next(256) as u8;
                    }
                }
                1 => bytes.truncate(next(clean.len())),
                _ => {
                    let at = next(bytes.len());
                    bytes.splice(at..at, (0..1 + next(6)).map(|_| next(256) as u8));
                }
            }
            std::fs::write(&target, &bytes).unwrap();
            let result = catch_unwind(AssertUnwindSafe(|| load_mesh(&target)));
            match result {
                Err(_) => panic!("{ext} trial {trial}: panic"),
                Ok(Err(e)) => assert!(e.to_string().contains("damaged"), "{ext} trial {trial}: {e}"),
                Ok(Ok(_)) => {}
            }
        }
    }
    // FBX: a clear refusal with the conversion to use.
    let fbx = dir.path().join("model.fbx");
    std::fs::write(&fbx, b"Kaydara FBX Binary  \0").unwrap();
    let err = load_mesh(&fbx).unwrap_err().to_string();
    assert!(err.contains("model.fbx") && err.contains("glTF"), "{err}");
}

/// A coloured point cloud with normals (the PLY COLMAP and Open3D write) becomes one opaque
/// Gaussian per point, sized by the spacing, flat along the normal, with its colour.
#[test]
fn point_cloud_plys_become_gaussians() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("points.ply");
    let mut text = String::from(
        "ply\nformat ascii 1.0\nelement vertex 100\nproperty float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\n\
         property uchar blue\nend_header\n",
    );
    for i in 0..10 {
        for j in 0..10 {
            text += &format!("{} {} 0 0 0 1 255 0 0\n", i as f32 * 0.1, j as f32 * 0.1);
        }
    }
    std::fs::write(&path, text).unwrap();
    assert_eq!(splatbake::formats::sniff(&path), InputKind::Points);
    let Content::Points(points) = splatbake::formats::open(&path).unwrap().content else { panic!("not points") };
    let (cloud, note) = splatbake::prepare::points::point_cloud_gaussians(&path, &points).unwrap();
    assert_eq!(cloud.len(), 100);
    assert!(note.contains("points"), "{note}");
    // Lattice spacing 0.1: the mean of the 3 nearest is between 0.1 and 0.1·(2+√2)/3.
    let s = cloud.scales[55];
    assert!(s[0] >= 0.099 && s[0] < 0.115 && s[2] < 0.2 * s[0], "{s:?}");
    // Flat along z: the rotation maps local z to the normal (0, 0, 1).
    let [w, x, y, _] = cloud.rotations[55];
    let zz = 1.0 - 2.0 * (x * x + y * y);
    assert!(zz > 0.999, "normal axis z·z = {zz} (q = {w} …)");
    // Red in display sRGB: SH DC (1 − 0.5)/C0 and (0 − 0.5)/C0.
    assert!(
        (cloud.sh_dc[0][0] - 0.5 / 0.282_094_8).abs() < 1e-4 && (cloud.sh_dc[0][1] + 0.5 / 0.282_094_8).abs() < 1e-4
    );
    // Through convert: a splat PLY comes out, and the note says they were points.
    let out = dir.path().join("out.ply");
    let o =
        common::splatbake().args(["--progress", "none", "convert"]).arg(&path).arg("-o").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("points"));
    assert_eq!(splatbake::formats::read_cloud(&out).unwrap().len(), 100);
    // Mutations of the point file (and of a binary one) end as Gaussians or an error, never a panic.
    let clean = std::fs::read(&path).unwrap();
    let damaged = dir.path().join("damaged.ply");
    let mut state = 0x1234_5678_9abc_def1u64;
    let mut next = move |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n.max(1) as u64) as usize
    };
    for trial in 0..600 {
        let mut bytes = clean.clone();
        match trial % 3 {
            0 => {
                let at = next(bytes.len());
                bytes[at] = next(256) as u8;
            }
            1 => bytes.truncate(next(clean.len())),
            _ => {
                let at = next(bytes.len());
                bytes.splice(at..at, (0..1 + next(6)).map(|_| next(256) as u8));
            }
        }
        std::fs::write(&damaged, &bytes).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| {
            (splatbake::formats::sniff(&damaged) == InputKind::Points).then(|| {
                match splatbake::formats::open(&damaged).map_err(|e| e.to_string())?.content {
                    Content::Points(points) => {
                        splatbake::prepare::points::point_cloud_gaussians(&damaged, &points).map_err(|e| e.to_string())
                    }
                    _ => Err("damaged.ply: not points".to_string()),
                }
            })
        }));
        match r {
            Err(_) => panic!("point PLY trial {trial}: panic"),
            Ok(Some(Err(e))) => assert!(e.to_string().contains("damaged.ply"), "trial {trial}: {e}"),
            Ok(_) => {}
        }
    }
}

/// Zero-area triangles (three distinct indices on one line) get no samples and change nothing.
#[test]
fn zero_area_triangles_are_harmless() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tri.obj");
    std::fs::write(&path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 2 2 3\n").unwrap();
    let mesh = load_mesh(&path).unwrap();
    assert_eq!(mesh.triangles.len(), 2, "the repeated-index face is dropped");
    assert!((mesh.area() - 0.5).abs() < 1e-6);
    let (cloud, _) = sample_surface(&mesh, &SurfaceOptions::with_spacing(0.01)).unwrap();
    cloud.validate().unwrap();
    assert!(cloud.positions.iter().all(|p| p[1] >= 0.0 && p[0] + p[1] <= 1.0 + 1e-5), "samples off the real triangle");
}

/// A plain point cloud is a scene `source` too: one particle per point (before fill), coloured
/// by its points, and the bake says that they were points.
#[test]
fn a_point_cloud_is_a_scene_source() {
    let dir = tempfile::tempdir().unwrap();
    let points = dir.path().join("points.ply");
    let mut text = String::from(
        "ply\nformat ascii 1.0\nelement vertex 216\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
    );
    for i in 0..6 {
        for j in 0..6 {
            for k in 0..6 {
                text += &format!("{} {} {} 0 0 255\n", i as f32 * 0.02, j as f32 * 0.02, k as f32 * 0.02);
            }
        }
    }
    std::fs::write(&points, text).unwrap();
    let scene_path = dir.path().join("scene.toml");
    std::fs::write(
        &scene_path,
        "[simulation]\ndx = 0.04\nframes = 1\n[[materials]]\nname = \"m\"\nmodel = \"fixed_corotated\"\nE = 1e4\nnu = 0.3\nrho = 1000\n\
         [[objects]]\nname = \"scan\"\nsource = \"points.ply\"\nmaterial = \"m\"\n[output]\nformats = [\"ply\"]\n",
    )
    .unwrap();
    let scene = splatbake::scene::load_scene(&scene_path).unwrap();
    let p = splatbake::prepare::objects::scene_particles(&scene, &scene_path).unwrap();
    assert_eq!(p.cloud.len(), 216);
    let blue = (1.0 - 0.5) / 0.282_094_8;
    assert!(p.cloud.sh_dc.iter().all(|dc| (dc[2] - blue).abs() < 1e-4 && dc[0] < 0.0), "point colours kept");
    let out = dir.path().join("out");
    let o =
        common::splatbake().args(["--progress", "none", "bake"]).arg(&scene_path).arg("-o").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("scan") && stderr.contains("points"), "the bake does not say they were points: {stderr}");
    assert_eq!(splatbake::formats::read_cloud(&out.join("ply/frame_0001.ply")).unwrap().len(), 216);
}
