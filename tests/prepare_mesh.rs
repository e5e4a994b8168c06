//! glTF import on every real fixture, and clear errors for what we cannot read.

mod common;

use std::path::PathBuf;

use splatbake::formats::mesh::load_gltf;
use splatbake::formats::FormatError;
use splatbake::prepare::mesh::sample::{sample_surface, SurfaceOptions};

fn gltf_fixtures() -> Vec<PathBuf> {
    let dir = common::real_fixtures().join("gltf");
    let mut files = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            for e in std::fs::read_dir(&p).unwrap() {
                let q = e.unwrap().path();
                if q.extension().is_some_and(|x| x == "gltf") {
                    files.push(q);
                }
            }
        } else if p.extension().is_some_and(|x| x == "glb") {
            files.push(p);
        }
    }
    files.sort();
    files
}

#[test]
fn every_real_gltf_fixture_imports_and_samples() {
    let files = gltf_fixtures();
    assert!(files.len() >= 8, "expected the 8 real glTF fixtures, found {files:?}");
    for path in files {
        let mesh = load_gltf(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(!mesh.triangles.is_empty());
        let (lo, hi) = mesh.bounds().unwrap();
        let diag = ((0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f32>()).sqrt();
        let spacing = (mesh.area() as f32 / 20_000.0).sqrt();
        let (cloud, _) = sample_surface(&mesh, &SurfaceOptions::with_spacing(spacing)).unwrap();
        cloud.validate().unwrap();
        assert!(cloud.len() > 10_000, "{}: {} samples", path.display(), cloud.len());
        assert!(diag > 0.0 && diag.is_finite());
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        // Textured fixtures must have decoded textures (cat.glb's are WebP via EXT_texture_webp).
        if ["BoxTextured.glb", "BoxTextured.gltf", "Fox.glb", "cat.glb", "low-poly-tree.glb"].contains(&name.as_str()) {
            assert!(!mesh.textures.is_empty(), "{name}: no texture decoded");
            let textured = mesh.materials.iter().filter(|m| m.base_color_texture.is_some()).count();
            assert!(textured > 0, "{name}: no material uses its texture");
        }
        if name == "TextureTransformTest.gltf" {
            assert!(mesh.materials.len() >= 9);
        }
        if name == "BoxVertexColors.glb" {
            let distinct: std::collections::BTreeSet<[u32; 3]> =
                mesh.colors.iter().map(|c| [c[0].to_bits(), c[1].to_bits(), c[2].to_bits()]).collect();
            assert!(distinct.len() > 2, "COLOR_0 not read");
        }
        // Colours vary over a textured surface (a constant colour means the texture was ignored).
        if name == "cat.glb" {
            let mean = cloud.sh_dc.iter().map(|c| c[0]).sum::<f32>() / cloud.len() as f32;
            let var = cloud.sh_dc.iter().map(|c| (c[0] - mean).powi(2)).sum::<f32>() / cloud.len() as f32;
            assert!(var > 1e-3, "cat colours are flat: variance {var}");
        }
    }
}

#[test]
fn skinned_fox_is_imported_in_bind_pose_at_its_authored_size() {
    let mesh = load_gltf(&common::real_fixtures().join("gltf/Fox.glb")).unwrap();
    let (lo, hi) = mesh.bounds().unwrap();
    // The Fox's bind-pose vertices span about 155 units nose to tail; a node transform
    // applied on top of the skin would shrink or move it.
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max);
    assert!(extent > 100.0 && extent < 200.0, "extent {extent}");
}

#[test]
fn unsupported_required_extensions_and_garbage_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let instanced = dir.path().join("instanced.gltf");
    std::fs::write(
        &instanced,
        r#"{"asset":{"version":"2.0"},"extensionsUsed":["EXT_mesh_gpu_instancing"],"extensionsRequired":["EXT_mesh_gpu_instancing"]}"#,
    )
    .unwrap();
    let err = load_gltf(&instanced).unwrap_err();
    assert!(matches!(err, FormatError::UnsupportedExtension { .. }));
    let msg = err.to_string();
    assert!(msg.contains("EXT_mesh_gpu_instancing") && msg.contains("instanced.gltf"), "{msg}");

    let garbage = dir.path().join("bad.glb");
    std::fs::write(&garbage, b"glTF\x02\x00\x00\x00garbage-garbage").unwrap();
    let msg = load_gltf(&garbage).unwrap_err().to_string();
    assert!(msg.contains("bad.glb"), "{msg}");

    let bad_index = dir.path().join("index.gltf");
    std::fs::write(&bad_index, r#"{"asset":{"version":"2.0"},"scenes":[{"nodes":[5]}]}"#).unwrap();
    let msg = load_gltf(&bad_index).unwrap_err().to_string();
    assert!(msg.contains("scenes[0].nodes[0]"), "{msg}");
}

/// `KHR_draco_mesh_compression`: every real GLB fixture compressed by Google's Draco encoder (the
/// `draco3dgltf` build inside `@gltf-transform/cli`, edgebreaker and sequential) imports like its
/// original: the same triangles per material, the same area and bounds up to the 14-bit position
/// quantization, and the same sampled colours up to the 12-bit UV and 8-bit colour quantization.
#[test]
fn draco_compressed_fixtures_import_like_their_originals() {
    let Some(tool) = common::gltf_transform() else { return };
    let dir = tempfile::tempdir().unwrap();
    let fixtures: Vec<PathBuf> =
        gltf_fixtures().into_iter().filter(|p| p.extension().is_some_and(|x| x == "glb")).collect();
    assert!(fixtures.len() >= 6);
    for (k, original) in fixtures.iter().enumerate() {
        let method = if k % 2 == 0 { "edgebreaker" } else { "sequential" };
        let compressed = dir.path().join(format!("{k}.draco.glb"));
        let out = std::process::Command::new(&tool)
            .arg("draco")
            .arg(original)
            .arg(&compressed)
            .args(["--method", method])
            .output()
            .unwrap();
        assert!(out.status.success(), "gltf-transform draco: {}", String::from_utf8_lossy(&out.stderr));
        let bytes = std::fs::read(&compressed).unwrap();
        assert!(
            bytes.windows(26).any(|w| w == b"KHR_draco_mesh_compression"),
            "{} was not Draco-compressed",
            original.display()
        );
        let a = load_gltf(original).unwrap();
        let b = load_gltf(&compressed).unwrap_or_else(|e| panic!("{} ({method}): {e}", original.display()));
        let name = original.file_name().unwrap().to_string_lossy().to_string();
        assert_eq!(a.triangles.len(), b.triangles.len(), "{name}: triangles");
        let per_material = |m: &splatbake::formats::mesh::Mesh| {
            let mut counts = vec![0usize; m.materials.len()];
            m.triangle_material.iter().for_each(|&t| counts[t as usize] += 1);
            counts
        };
        assert_eq!(per_material(&a), per_material(&b), "{name}: triangles per material");
        let (lo, hi) = a.bounds().unwrap();
        let (lo2, hi2) = b.bounds().unwrap();
        let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max);
        for k in 0..3 {
            let tol = 2.0 * extent / 16384.0;
            assert!((lo[k] - lo2[k]).abs() <= tol && (hi[k] - hi2[k]).abs() <= tol, "{name}: bounds");
        }
        assert!((b.area() / a.area() - 1.0).abs() < 5e-3, "{name}: area {} vs {}", b.area(), a.area());
        let spacing = (a.area() as f32 / 20_000.0).sqrt();
        let mean = |m: &splatbake::formats::mesh::Mesh| {
            let (cloud, _) = sample_surface(m, &SurfaceOptions::with_spacing(spacing)).unwrap();
            let n = cloud.len() as f32;
            cloud.sh_dc.iter().fold([0.0f32; 3], |acc, dc| std::array::from_fn(|c| acc[c] + dc[c] / n))
        };
        let (ca, cb) = (mean(&a), mean(&b));
        for c in 0..3 {
            assert!((ca[c] - cb[c]).abs() < 0.05, "{name}: mean SH DC {ca:?} vs {cb:?}");
        }
    }
    // A damaged Draco stream is an error naming the file and the primitive, not a panic.
    let compressed = dir.path().join("0.draco.glb");
    let mut bytes = std::fs::read(&compressed).unwrap();
    let at = bytes.windows(5).position(|w| w == b"DRACO").expect("a Draco stream in the GLB");
    let end = (at + 64).min(bytes.len());
    for b in &mut bytes[at + 5..end] {
        *b ^= 0x5a;
    }
    let damaged = dir.path().join("damaged.glb");
    std::fs::write(&damaged, &bytes).unwrap();
    let msg = load_gltf(&damaged).unwrap_err().to_string();
    assert!(msg.contains("damaged.glb") && msg.contains("KHR_draco_mesh_compression"), "{msg}");
    // Seeded random damage to the streams of two fixtures (bytes flipped, streams truncated):
    // every load ends, as a mesh or as an error, never as a panic.
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    for k in [0usize, 1] {
        let clean = std::fs::read(dir.path().join(format!("{k}.draco.glb"))).unwrap();
        let start = clean.windows(5).position(|w| w == b"DRACO").unwrap();
        for trial in 0..60 {
            let mut bytes = clean.clone();
            if trial % 2 == 0 {
                for _ in 0..1 + next(8) {
                    let at = start + next(bytes.len() - start);
                    bytes[at] = next(256) as u8;
                }
            } else {
                bytes.truncate(start + next(clean.len() - start));
            }
            std::fs::write(&damaged, &bytes).unwrap();
            if let Err(e) = load_gltf(&damaged) {
                assert!(e.to_string().contains("damaged.glb"), "{e}");
            }
        }
    }
}
