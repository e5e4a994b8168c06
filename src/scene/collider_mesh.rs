//! `kind = "mesh"` colliders: the scene layer opens the mesh (or each file of a `name_####.obj`
//! sequence) through [`crate::formats::open`], or an animated glTF/GLB through
//! [`crate::formats::mesh::gltf::load_gltf_animated`], places it with the collider's
//! `transform` in the scene's Z-up frame, and hands the solver triangles and vertices
//! ([`crate::sim::mesh_sdf::MeshCollider`]; an animation as a
//! [`crate::sim::mesh_sdf::VertexAnimation`] it poses at each substep's time). The solver
//! never reads a file.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Rotation3, Vector3};

use crate::formats::mesh::gltf::{load_gltf_animated, MeshAnimation};
use crate::formats::{self, Content, InputKind, MeshFormat};
use crate::sim::mesh_sdf::{MeshCollider, VertexAnimation};
use crate::sim::SimError;

use super::schema::Transform;

/// How a collider's source moves in time: a sequence's frames per second, and which animation
/// of a glTF/GLB (`None`: the first, if it has any).
#[derive(Debug, Clone, Copy)]
pub struct Timing<'a> {
    pub fps: f32,
    pub animation: Option<&'a str>,
}

/// Reads a mesh collider's `source` (relative to `scene_path`) as a solver collider; `timing`
/// maps sequence frames to time and picks a glTF animation; `index` names the collider in
/// errors.
pub fn load(
    scene_path: &Path,
    source: &str,
    transform: &Transform,
    timing: Timing,
    index: usize,
) -> Result<MeshCollider, SimError> {
    let bad = |message: String| SimError::InvalidConfig {
        field: "colliders.source",
        message: format!("colliders[{index}].source: {message}"),
    };
    let path = super::resolve_source(scene_path, source);
    let is_gltf = !source.contains('#') && formats::sniff(&path) == InputKind::Mesh(MeshFormat::Gltf);
    if is_gltf {
        let (mesh, animation) = load_gltf_animated(&path, timing.animation).map_err(|e| {
            let field = if timing.animation.is_some() { "animation" } else { "source" };
            SimError::InvalidConfig { field: "colliders.source", message: format!("colliders[{index}].{field}: {e}") }
        })?;
        if let Some(animation) = animation {
            let placed = Arc::new(PlacedAnimation { animation, transform: *transform });
            let pivot = transform.translate.map(|c| c as f64);
            return MeshCollider::animated(pivot, mesh.triangles, placed, index);
        }
    } else if timing.animation.is_some() {
        return Err(SimError::InvalidConfig {
            field: "colliders.animation",
            message: format!(
                "colliders[{index}].animation: {} is not a glTF/GLB file, so it has no animations",
                path.display()
            ),
        });
    }
    let fps = timing.fps;
    let files = frames(scene_path, source).map_err(bad)?;
    let first = files[0].0;
    let mut triangles: Option<Vec<[u32; 3]>> = None;
    let (mut verts, mut times) = (Vec::new(), Vec::new());
    for (n, file) in &files {
        let opened = formats::open(file).map_err(|e| bad(format!("{}: {e}", file.display())))?;
        let Content::Mesh(mesh) = opened.content else {
            return Err(bad(format!("{} holds no mesh (splats or points cannot collide)", file.display())));
        };
        match &triangles {
            None => triangles = Some(mesh.triangles.clone()),
            Some(t)
                if *t != mesh.triangles || verts.first().is_some_and(|v: &Vec<_>| v.len() != mesh.positions.len()) =>
            {
                return Err(bad(format!(
                    "{}: {} vertices and {} triangles, but frame {first} has {} and {}: a sequence must keep \
                     its topology (export it with the same modifiers on every frame)",
                    file.display(),
                    mesh.positions.len(),
                    mesh.triangles.len(),
                    verts.first().map_or(0, |v: &Vec<_>| v.len()),
                    t.len()
                )));
            }
            Some(_) => {}
        }
        verts.push(mesh.positions.iter().map(|p| place(transform, *p)).collect());
        times.push((*n - first) as f64 / fps as f64);
    }
    let pivot = transform.translate.map(|c| c as f64);
    MeshCollider::new(pivot, triangles.unwrap_or_default(), verts, times, index)
}

/// A glTF animation posed in the scene: its vertices placed as a still mesh's are.
#[derive(Debug)]
struct PlacedAnimation {
    animation: MeshAnimation,
    transform: Transform,
}

impl VertexAnimation for PlacedAnimation {
    fn vertices_at(&self, t: f64) -> Vec<[f64; 3]> {
        self.animation.positions_at(t).into_iter().map(|p| place(&self.transform, p)).collect()
    }

    fn key_times(&self) -> Vec<f64> {
        self.animation.key_times()
    }
}

/// A mesh-file vertex (glTF's Y-up) in the scene: turned +90° about X to Z-up as objects'
/// meshes are, scaled, rotated (Euler X then Y then Z, degrees), translated.
fn place(t: &Transform, p: [f32; 3]) -> [f64; 3] {
    let [rx, ry, rz] = t.rotate_deg.map(|d| (d as f64).to_radians());
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), rz)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), ry)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), rx)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    let v = rot * (Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) * t.scale as f64);
    [v.x + t.translate[0] as f64, v.y + t.translate[1] as f64, v.z + t.translate[2] as f64]
}

/// The files of `source`: itself, or for a pattern with a run of `#`s every file of its folder
/// whose name is the pattern with that many digits (or more) there, by frame number.
fn frames(scene_path: &Path, source: &str) -> Result<Vec<(i64, PathBuf)>, String> {
    let path = super::resolve_source(scene_path, source);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let Some(start) = name.find('#') else {
        return Ok(vec![(0, path)]);
    };
    let width = name[start..].chars().take_while(|&c| c == '#').count();
    let (prefix, suffix) = (&name[..start], &name[start + width..]);
    if suffix.contains('#') {
        return Err(format!("{source}: one run of '#' stands for the frame number, this name has two"));
    }
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
    let entries =
        std::fs::read_dir(&dir).map_err(|e| format!("{}: cannot list the sequence's folder: {e}", dir.display()))?;
    let mut found: Vec<(i64, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            let digits = n.strip_prefix(prefix)?.strip_suffix(suffix)?;
            let ok = digits.len() >= width && digits.chars().all(|c| c.is_ascii_digit());
            ok.then(|| digits.parse().ok().map(|k| (k, e.path())))?
        })
        .collect();
    found.sort();
    if found.is_empty() {
        return Err(format!("no file in {} matches the sequence {name}", dir.display()));
    }
    if let Some(w) = found.windows(2).find(|w| w[1].0 != w[0].0 + 1) {
        return Err(format!("the sequence {name} skips from frame {} to {}", w[0].0, w[1].0));
    }
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames are found by pattern and refused with a gap; a missing sequence names its folder.
    #[test]
    fn a_sequence_pattern_lists_its_frames_in_order() {
        let d = tempfile::tempdir().unwrap();
        for k in [3, 1, 2, 10] {
            std::fs::write(d.path().join(format!("m_{k:04}.obj")), "").unwrap();
        }
        std::fs::write(d.path().join("m_x001.obj"), "").unwrap();
        let scene = d.path().join("s.toml");
        let e = frames(&scene, "m_####.obj").unwrap_err();
        assert!(e.contains("skips from frame 3 to 10"), "{e}");
        std::fs::remove_file(d.path().join("m_0010.obj")).unwrap();
        let f = frames(&scene, "m_####.obj").unwrap();
        assert_eq!(f.iter().map(|x| x.0).collect::<Vec<_>>(), [1, 2, 3]);
        let e = frames(&scene, "n_##.obj").unwrap_err();
        assert!(e.contains("no file") && e.contains("n_##.obj"), "{e}");
        // Y-up to Z-up, then the transform.
        let t = Transform { translate: [1.0, 0.0, 0.0], rotate_deg: [0.0, 0.0, 90.0], scale: 2.0 };
        let p = place(&t, [0.0, 1.0, 0.0]);
        assert!((p[0] - 1.0).abs() < 1e-9 && p[1].abs() < 1e-9 && (p[2] - 2.0).abs() < 1e-9, "{p:?}");
    }
}
