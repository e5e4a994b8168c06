//! `convert` with fill/texture/segments and `batch` (corrupt file, resume, shards, Ray) end to end.

mod common;

use std::path::Path;

use splatbake::formats::read_cloud;

use common::real_fixture as fixture;

#[test]
fn convert_a_glb_to_a_filled_textured_segmented_ply() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("box.ply");
    let rules = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/watermelon_segments.toml");
    let status = common::splatbake()
        .args(["--progress", "none", "convert"])
        .arg(fixture("gltf/BoxTextured.glb"))
        .arg("-o")
        .arg(&out)
        .args(["--fill", "--dx", "0.1", "--spacing", "0.05", "--texture", "procedural:watermelon"])
        .args(["--slices", "10", "--texture-iterations", "1", "--segment"])
        .arg(&rules)
        .status()
        .unwrap();
    assert!(status.success());
    let cloud = read_cloud(&out).unwrap();
    // 10³ interior points of the unit box at dx 0.1, plus ~6/0.05² surface samples.
    assert!(cloud.len() > 3000, "{}", cloud.len());
    let mut ids: Vec<u32> = cloud.material_ids.clone();
    ids.sort();
    ids.dedup();
    assert!(ids.contains(&0) && ids.contains(&1), "material ids {ids:?}");
}

#[test]
fn convert_reports_a_missing_extension_and_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("instanced.gltf");
    std::fs::write(&input, r#"{"asset":{"version":"2.0"},"extensionsRequired":["EXT_mesh_gpu_instancing"]}"#).unwrap();
    let out = dir.path().join("o.ply");
    let o =
        common::splatbake().args(["--progress", "none", "convert"]).arg(&input).arg("-o").arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("EXT_mesh_gpu_instancing") && err.contains("instanced.gltf"), "{err}");
    assert!(!out.exists());
}

fn dataset(dir: &Path) {
    for name in ["BoxTextured.glb", "BoxVertexColors.glb", "icosahedron.glb"] {
        std::fs::copy(fixture(&format!("gltf/{name}")), dir.join(name)).unwrap();
    }
    // A corrupt object in the middle of the sorted listing.
    std::fs::write(dir.join("Broken.glb"), b"glTF\x02\x00\x00\x00not really").unwrap();
}

fn manifest(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn batch_survives_a_corrupt_file_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    std::fs::create_dir(&input).unwrap();
    dataset(&input);
    let out = dir.path().join("out");
    let run = |extra: &[&str]| {
        common::splatbake()
            .args(["--progress", "none", "batch"])
            .arg(&input)
            .arg("-o")
            .arg(&out)
            .args(["--jobs", "2", "--fill"])
            .args(extra)
            .output()
            .unwrap()
    };
    let first = run(&[]);
    assert_eq!(first.status.code(), Some(1), "one object failed, so the batch reports failure");
    let lines = manifest(&out.join("manifest.jsonl"));
    assert_eq!(lines.len(), 4);
    let broken = lines.iter().find(|l| l["input"].as_str().unwrap().ends_with("Broken.glb")).unwrap();
    assert_eq!(broken["status"], "error");
    assert!(broken["error"].as_str().unwrap().contains("Broken.glb"));
    let ok: Vec<_> = lines.iter().filter(|l| l["status"] == "ok").collect();
    assert_eq!(ok.len(), 3);
    for l in &ok {
        assert!(l["interior"].as_u64().unwrap() > 0 && l["seconds"].as_f64().unwrap() > 0.0);
        assert!(Path::new(l["output"].as_str().unwrap()).is_file());
    }
    // Resume after fixing the broken file: finished objects are skipped, the fixed one runs.
    std::fs::copy(fixture("gltf/BoxTextured.glb"), input.join("Broken.glb")).unwrap();
    let second = run(&["--resume"]);
    assert!(second.status.success(), "{}", String::from_utf8_lossy(&second.stderr));
    let lines = manifest(&out.join("manifest.jsonl"));
    assert_eq!(lines.len(), 8);
    let tail = &lines[4..];
    assert_eq!(tail.iter().filter(|l| l["status"] == "skipped").count(), 3);
    assert_eq!(tail.iter().filter(|l| l["status"] == "ok").count(), 1);
}

#[test]
fn shards_cover_the_dataset_once_and_ray_drives_them() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    std::fs::create_dir(&input).unwrap();
    dataset(&input);
    std::fs::remove_file(input.join("Broken.glb")).unwrap();
    let out = dir.path().join("out");
    for k in 0..2 {
        let s = common::splatbake()
            .args(["--progress", "none", "batch"])
            .arg(&input)
            .arg("-o")
            .arg(&out)
            .args(["--shard", &format!("{k}/2")])
            .status()
            .unwrap();
        assert!(s.success());
    }
    let a = manifest(&out.join("manifest.0-of-2.jsonl"));
    let b = manifest(&out.join("manifest.1-of-2.jsonl"));
    assert_eq!(a.len() + b.len(), 3);
    let mut inputs: Vec<String> = a.iter().chain(&b).map(|l| l["input"].as_str().unwrap().to_string()).collect();
    inputs.sort();
    inputs.dedup();
    assert_eq!(inputs.len(), 3);

    let Some(py) = common::python_with(&["ray"]) else { return };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/ray_batch.py");
    let ray_out = dir.path().join("ray");
    let o = std::process::Command::new(py)
        .arg(&script)
        .arg(&input)
        .arg(&ray_out)
        .args(["--shards", "2", "--num-cpus", "2", "--splatbake", env!("CARGO_BIN_EXE_splatbake")])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "ray driver failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let merged = manifest(&ray_out.join("manifest.jsonl"));
    assert_eq!(merged.len(), 3);
    assert!(merged.iter().all(|l| l["status"] == "ok"));
}

#[test]
fn a_scene_object_with_a_glb_source_is_sampled_and_filled() {
    let glb = fixture("gltf/BoxTextured.glb");
    let text = format!(
        "[simulation]\ndx = 0.1\nparticles_per_cell = 1\n[[materials]]\nname = \"m\"\nmodel = \"fixed_corotated\"\nE = 1000.0\n\
         nu = 0.3\nrho = 1000.0\n[[objects]]\nname = \"box\"\nsource = {:?}\nmaterial = \"m\"\nfill = true\n",
        glb.display().to_string()
    );
    let scene = splatbake::scene::parse_scene(&text, Path::new("scene.toml")).unwrap();
    let p = splatbake::prepare::objects::scene_particles(&scene, Path::new("scene.toml")).unwrap();
    let interior = p.cloud.interior.iter().filter(|&&b| b).count();
    assert_eq!(interior, 1000, "10³ interior particles of the unit box at dx 0.1");
    assert!(p.cloud.len() > interior);
}

#[test]
fn convert_refines_and_prunes_a_capture_fill() {
    let dir = tempfile::tempdir().unwrap();
    let input = fixture("splats/guitar.compressed.ply");
    let original = read_cloud(&input).unwrap();
    let out = dir.path().join("filled.ply");
    let run = |prune: &str| {
        common::splatbake()
            .args(["--progress", "json", "convert"])
            .arg(&input)
            .arg("-o")
            .arg(&out)
            .args(["--fill", "--dx", "0.02", "--refine-steps", "3", "--prune-alpha", prune])
            .output()
            .unwrap()
    };
    let ok = run("0.999");
    let stderr = String::from_utf8_lossy(&ok.stderr);
    assert!(ok.status.success(), "{stderr}");
    assert!(stderr.contains("opacity refinement step 0: loss"), "{stderr}");
    // The progress summary (JSON lines on stdout) reports the refinement.
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(stdout.contains("opacity refinement") && stdout.contains("pruned"), "{stdout}");
    let filled = read_cloud(&out).unwrap();
    let n = original.len();
    assert!(filled.len() >= n);
    // The captured Gaussians come through unchanged; what is left of the fill is opaque enough.
    for i in 0..n {
        assert!((filled.opacities[i] - original.opacities[i]).abs() < 1e-4, "Gaussian {i}");
    }
    assert!(filled.opacities[n..].iter().all(|&a| a >= 0.999 - 1e-4));
    // A threshold outside [0, 1) is refused by name, with no output.
    std::fs::remove_file(&out).unwrap();
    let bad = run("1.5");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--prune-alpha"));
    assert!(!out.exists());
}

/// A missing input, mesh or capture, is reported once: the file named once, the OS error once.
#[test]
fn a_missing_input_is_reported_once() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["nowhere.glb", "nowhere.ply"] {
        let missing = dir.path().join(name);
        let o = common::splatbake()
            .args(["--progress", "none", "convert"])
            .arg(&missing)
            .args(["--fill", "-o"])
            .arg(dir.path().join("o.ply"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.matches(name).count(), 1, "{err}");
        assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
    }
}

/// Scene objects take every segment rule `convert --segment` knows: glTF material and node names
/// (labels carried from the source through the fill to the particles), colour and k-means; the
/// result equals an independent expectation from the labels and a 2-means of the test's own.
#[test]
fn scene_objects_segment_by_gltf_names_and_colour() {
    use splatbake::prepare::pipeline::{prepare_labelled, PrepareOptions};
    let glb = fixture("gltf/icosahedron.glb");
    let material = |name: &str| {
        format!("[[materials]]\nname = \"{name}\"\nmodel = \"fixed_corotated\"\nE = 1000.0\nnu = 0.3\nrho = 1000.0\n")
    };
    let text = format!(
        "[simulation]\ndx = 0.5\nparticles_per_cell = 1\n{}{}{}{}[[objects]]\nname = \"ico\"\nsource = {:?}\n\
         material = \"a\"\nfill = true\n\
         [[objects.segments]]\nby = \"kmeans\"\nclusters = 2\ncluster = 0\nmaterial = \"d\"\n\
         [[objects.segments]]\nby = \"gltf_material\"\nname = \"material2\"\nmaterial = \"b\"\n\
         [[objects.segments]]\nby = \"gltf_node\"\nname = \"Object_2\"\nmaterial = \"c\"\n",
        material("a"),
        material("b"),
        material("c"),
        material("d"),
        glb.display().to_string()
    );
    let scene = splatbake::scene::parse_scene(&text, Path::new("scene.toml")).unwrap();
    let p = splatbake::prepare::objects::scene_particles(&scene, Path::new("scene.toml")).unwrap();
    // The same object through the library: the scene's particle spacing is its dx here.
    let opts = PrepareOptions { fill: true, dx: Some(0.5), ..Default::default() };
    let prepared = prepare_labelled(&glb, &opts).unwrap();
    assert_eq!(prepared.cloud.len(), p.cloud.len());
    let labels = prepared.labels.as_ref().unwrap();
    // The expectation is built without the library's `select`: an independent Lloyd 2-means on
    // the base colours (dark cluster first), then the glTF labels by name; later rules win.
    let dark = two_means_dark_cluster(&prepared.cloud.sh_dc);
    let index = |names: &[String], n: &str| names.iter().position(|x| x == n).unwrap() as u32;
    let (material2, object2) = (index(&labels.material_names, "material2"), index(&labels.node_names, "Object_2"));
    let want: Vec<u32> = (0..prepared.cloud.len())
        .map(|i| {
            if labels.node[i] == object2 {
                2
            } else if labels.material[i] == material2 {
                1
            } else if dark[i] {
                3
            } else {
                0
            }
        })
        .collect();
    assert_eq!(p.setup.material_ids, want);
    let count = |id: u32| want.iter().filter(|&&m| m == id).count();
    // The icosahedron's two nodes are two shells: Object_2 (outer, material3) and Object_3
    // (inner, material2); the inside is nearer the inner shell.
    assert!(count(1) > 0 && count(2) > 0, "b {} c {}", count(1), count(2));
    // Interior particles carry labels too (inherited from their nearest surface Gaussian).
    let interior_labelled = (0..want.len()).filter(|&i| p.cloud.interior[i] && want[i] != 0).count();
    assert!(interior_labelled > 0);

    // A glTF rule on an object without glTF labels names the object and the rule's problem.
    let text = format!(
        "[simulation]\ndx = 0.1\n{}[[objects]]\nname = \"cube\"\nshape = {{ kind = \"box\", size = [0.5, 0.5, 0.5] }}\n\
         material = \"a\"\n[[objects.segments]]\nby = \"gltf_node\"\nname = \"x\"\nmaterial = \"a\"\n",
        material("a")
    );
    let scene = splatbake::scene::parse_scene(&text, Path::new("scene.toml")).unwrap();
    let msg = splatbake::prepare::objects::scene_particles(&scene, Path::new("scene.toml")).err().unwrap().to_string();
    assert!(msg.contains("cube") && msg.contains("glTF"), "{msg}");
}

/// Lloyd's 2-means on the display colours 0.5 + C0·f_dc (clamped), seeded with the darkest and
/// brightest Gaussians; true for the darker cluster's members.
fn two_means_dark_cluster(dc: &[[f32; 3]]) -> Vec<bool> {
    let color: Vec<[f64; 3]> =
        dc.iter().map(|d| d.map(|v| (0.5 + 0.28209479177387814 * v as f64).clamp(0.0, 1.0))).collect();
    let lum = |c: &[f64; 3]| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
    let by_lum = |a: &&[f64; 3], b: &&[f64; 3]| lum(a).total_cmp(&lum(b));
    let mut centres = [*color.iter().min_by(by_lum).unwrap(), *color.iter().max_by(by_lum).unwrap()];
    let d2 = |a: &[f64; 3], b: &[f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    let mut dark = vec![false; color.len()];
    for _ in 0..200 {
        let next: Vec<bool> = color.iter().map(|c| d2(c, &centres[0]) <= d2(c, &centres[1])).collect();
        for (k, centre) in centres.iter_mut().enumerate() {
            let members: Vec<&[f64; 3]> =
                color.iter().zip(&next).filter(|(_, &d)| d == (k == 0)).map(|(c, _)| c).collect();
            if !members.is_empty() {
                *centre = std::array::from_fn(|a| members.iter().map(|c| c[a]).sum::<f64>() / members.len() as f64);
            }
        }
        if next == dark {
            break;
        }
        dark = next;
    }
    if lum(&centres[0]) > lum(&centres[1]) {
        dark.iter_mut().for_each(|d| *d = !*d);
    }
    dark
}

/// A prepared cloud (a GLB filled, textured and segmented) is read by PlayCanvas'
/// splat-transform with every Gaussian and the same positions as our own reader.
#[test]
fn splat_transform_reads_a_prepared_cloud() {
    let Some(tool) = common::splat_transform() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("box.ply");
    let segments = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/watermelon_segments.toml");
    let o = common::splatbake()
        .args(["--progress", "none", "convert"])
        .arg(fixture("gltf/BoxTextured.glb"))
        .arg("-o")
        .arg(&out)
        .args(["--fill", "--dx", "0.1", "--texture", "procedural:watermelon", "--slices", "8", "--segment"])
        .arg(&segments)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ours = read_cloud(&out).unwrap();
    assert!(ours.interior.iter().any(|&b| b) && ours.material_ids.iter().any(|&m| m != 0));
    let csv = dir.path().join("box.csv");
    let run = std::process::Command::new(&tool).arg("-w").arg(&out).arg(&csv).output().unwrap();
    assert!(run.status.success(), "splat-transform: {}", String::from_utf8_lossy(&run.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let names: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name: &str| names.iter().position(|n| *n == name).unwrap_or_else(|| panic!("no column {name}"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), ours.len());
    let near = |a: f64, b: f32, what: &str, i: usize| {
        assert!((a - b as f64).abs() <= 1e-5 * (1.0 + a.abs()), "Gaussian {i} {what}: splat-transform {a} vs ours {b}")
    };
    let sigmoid = |x: f64| 1.0 / (1.0 + (-x).exp());
    for (i, row) in rows.iter().enumerate() {
        for a in 0..3 {
            near(row[column(["x", "y", "z"][a])], ours.positions[i][a], "position", i);
            near(row[column(&format!("f_dc_{a}"))], ours.sh_dc[i][a], "f_dc", i);
            near(row[column(&format!("scale_{a}"))].exp(), ours.scales[i][a], "scale", i);
        }
        near(sigmoid(row[column("opacity")]), ours.opacities[i], "opacity", i);
        let q: Vec<f64> = (0..4).map(|k| row[column(&format!("rot_{k}"))]).collect();
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let dot: f64 = (0..4).map(|k| q[k] / norm * ours.rotations[i][k] as f64).sum();
        assert!(dot.abs() > 1.0 - 1e-5, "Gaussian {i} rotation: {q:?} vs {:?}", ours.rotations[i]);
    }
}

/// Failures carry their cause in the manifest and the summary counts them; a per-object time
/// limit turns a slow object into a `timeout` line instead of a stalled shard.
#[test]
fn batch_reports_failure_causes_and_times_out_slow_objects() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    std::fs::create_dir(&input).unwrap();
    std::fs::copy(fixture("gltf/BoxTextured.glb"), input.join("Box.glb")).unwrap();
    std::fs::write(input.join("Broken.glb"), b"glTF\x02\x00\x00\x00not really").unwrap();
    std::fs::write(
        input.join("Instanced.gltf"),
        r#"{"asset":{"version":"2.0"},"extensionsRequired":["EXT_mesh_gpu_instancing"]}"#,
    )
    .unwrap();
    std::fs::write(input.join("Model.fbx"), b"Kaydara FBX Binary  \0").unwrap();
    let out = dir.path().join("out");
    let o = common::splatbake()
        .args(["--progress", "none", "batch"])
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .args(["--jobs", "2"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let lines = manifest(&out.join("manifest.jsonl"));
    let cause = |name: &str| {
        let l = lines.iter().find(|l| l["input"].as_str().unwrap().ends_with(name)).unwrap();
        l["cause"].as_str().map(str::to_string)
    };
    assert_eq!(cause("Box.glb"), None);
    assert_eq!(cause("Broken.glb").as_deref(), Some("broken_file"));
    assert_eq!(cause("Instanced.gltf").as_deref(), Some("unsupported_extension"));
    assert_eq!(cause("Model.fbx").as_deref(), Some("unsupported_extension"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.summary.json")).unwrap()).unwrap();
    assert_eq!(summary["ok"], 1);
    assert_eq!(summary["failed"], 3);
    assert_eq!(summary["failed_by_cause"]["unsupported_extension"], 2);
    assert_eq!(summary["failed_by_cause"]["broken_file"], 1);

    // Fox with a fill takes well over 50 ms: it times out, and the batch still ends.
    let slow = dir.path().join("slow");
    std::fs::create_dir(&slow).unwrap();
    std::fs::copy(fixture("gltf/Fox.glb"), slow.join("Fox.glb")).unwrap();
    let out = dir.path().join("out2");
    let start = std::time::Instant::now();
    let o = common::splatbake()
        .args(["--progress", "none", "batch"])
        .arg(&slow)
        .arg("-o")
        .arg(&out)
        .args(["--fill", "--timeout", "0.05"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(start.elapsed().as_secs_f64() < 30.0);
    let lines = manifest(&out.join("manifest.jsonl"));
    assert_eq!(lines[0]["cause"], "timeout", "{:?}", lines[0]);
    assert!(!out.join("Fox.ply").exists(), "a timed-out object leaves no output");
}

/// Scene `source` takes the other mesh formats too: a unit cube as ASCII STL fills like the GLB.
#[test]
fn a_scene_object_with_an_stl_source_is_sampled_and_filled() {
    let dir = tempfile::tempdir().unwrap();
    let stl = dir.path().join("cube.stl");
    let c = |i: usize| if i == 1 { 0.5f32 } else { -0.5 };
    let corner = |b: usize| [c(b & 1), c((b >> 1) & 1), c((b >> 2) & 1)];
    // 12 outward triangles of the cube (corner bit 0 = x, 1 = y, 2 = z).
    let faces = [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    let mut text = String::from("solid cube\n");
    for f in faces {
        text += "facet normal 0 0 0\nouter loop\n";
        for v in f {
            let p = corner(v);
            text += &format!("vertex {} {} {}\n", p[0], p[1], p[2]);
        }
        text += "endloop\nendfacet\n";
    }
    text += "endsolid cube\n";
    std::fs::write(&stl, text).unwrap();
    let scene_text = format!(
        "[simulation]\ndx = 0.1\nparticles_per_cell = 1\n[[materials]]\nname = \"m\"\nmodel = \"fixed_corotated\"\nE = 1000.0\n\
         nu = 0.3\nrho = 1000.0\n[[objects]]\nname = \"cube\"\nsource = {:?}\nmaterial = \"m\"\nfill = true\n",
        stl.display().to_string()
    );
    let scene = splatbake::scene::parse_scene(&scene_text, Path::new("scene.toml")).unwrap();
    let p = splatbake::prepare::objects::scene_particles(&scene, Path::new("scene.toml")).unwrap();
    let interior = p.cloud.interior.iter().filter(|&&b| b).count();
    assert_eq!(interior, 1000, "10³ interior particles of the unit cube at dx 0.1");
}
