//! `bake.splat4d` end to end: a bake of a small scene with `"splat4d"` in its formats writes
//! one file whose every frame, extracted by `splatbake convert --frame K`, lands within 1e-3 of
//! the scene's extent of `ply/frame_K.ply`; `inspect` reports its frames and sizes; `--frame`
//! elsewhere is a usage error and a frame out of range an error naming the file.

mod common;

use std::path::Path;

use splatbake::formats::splat4d::log_covariance;

fn bake_box(dir: &Path) -> std::path::PathBuf {
    let text = "[simulation]\ndx = 0.02\nframes = 5\nfps = 24.0\n\
                [[materials]]\nname = \"jelly\"\nmodel = \"fixed_corotated\"\nE = 3000.0\nnu = 0.3\nrho = 1000.0\n\
                [[objects]]\nname = \"cube\"\nshape = { kind = \"box\", size = [0.12, 0.12, 0.12] }\n\
                material = \"jelly\"\nvelocity = [0.4, 0.0, -1.5]\ntransform = { translate = [0.0, 0.0, 0.2] }\n\
                [[colliders]]\nkind = \"ground\"\nheight = 0.0\n\
                [output]\nformats = [\"ply\", \"splat4d\"]\n";
    let scene = dir.join("cube.toml");
    std::fs::write(&scene, text).unwrap();
    let out = dir.join("out");
    let o = common::splatbake().args(["--progress", "none", "bake"]).arg(&scene).arg("-o").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// The demo scene (`fixtures/demo.toml`) with `splat4d` in its formats: at most 4 bytes per splat
/// per frame (issue 29's done-when), every frame within 1e-3 of the extent of the PLY frame. At
/// dx 0.022 (about 6k particles, the coarsest of the demo's own three-resolution test) so it stays
/// quick; the full 104k-particle demo's figure is not measured yet.
#[test]
fn the_demo_bakes_to_at_most_4_bytes_per_splat_per_frame() {
    let dir = tempfile::tempdir().unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let mut scene = splatbake::scene::load_scene(&fixtures.join("demo.toml")).unwrap();
    scene.simulation.dx = Some(0.022);
    scene.output.formats = vec![splatbake::scene::OutputFormat::Ply, splatbake::scene::OutputFormat::Splat4d];
    let path = dir.path().join("demo.toml");
    std::fs::write(&path, toml::to_string(&scene).unwrap()).unwrap();
    let out = dir.path().join("out");
    let o = common::splatbake().args(["--progress", "none", "bake"]).arg(&path).arg("-o").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let file = splatbake::formats::splat4d::Splat4d::open(&out.join("bake.splat4d")).unwrap();
    let bytes = file.sizes().file_bytes as f64 / (file.count() * file.frames() as usize) as f64;
    eprintln!(
        "demo at dx 0.022: {} splats, {} frames, {bytes:.3} bytes per splat per frame",
        file.count(),
        file.frames()
    );
    assert!(bytes <= 4.0, "{bytes} bytes per splat per frame");
    let rest = splatbake::formats::read_cloud(&out.join("ply/frame_0000.ply")).unwrap();
    let (lo, hi) = rest.bounds().unwrap();
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    for k in file.frame_numbers() {
        let got = file.frame_number(k).unwrap();
        let ply = splatbake::formats::read_cloud(&out.join(format!("ply/frame_{k:04}.ply"))).unwrap();
        let worst =
            got.positions.iter().zip(&ply.positions).flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs()));
        let worst = worst.fold(0.0f32, f32::max);
        assert!(worst <= 1e-3 * extent, "frame {k}: {worst} m (extent {extent} m)");
    }
}

#[test]
fn a_bake_writes_one_splat4d_whose_frames_match_the_ply_frames() {
    let dir = tempfile::tempdir().unwrap();
    let out = bake_box(dir.path());
    let file = out.join("bake.splat4d");
    assert!(file.is_file(), "no bake.splat4d");
    let rest = splatbake::formats::read_cloud(&out.join("ply/frame_0000.ply")).unwrap();
    let (lo, hi) = rest.bounds().unwrap();
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let mut worst = 0.0f32;
    for k in 0..=5u32 {
        let ply = splatbake::formats::read_cloud(&out.join(format!("ply/frame_{k:04}.ply"))).unwrap();
        let extracted = dir.path().join(format!("f{k}.ply"));
        let o = common::splatbake()
            .args(["--progress", "none", "convert"])
            .arg(&file)
            .args(["--frame", &k.to_string(), "-o"])
            .arg(&extracted)
            .output()
            .unwrap();
        assert!(o.status.success(), "convert --frame {k}: {}", String::from_utf8_lossy(&o.stderr));
        let got = splatbake::formats::read_cloud(&extracted).unwrap();
        assert_eq!(got.len(), ply.len(), "frame {k}");
        for i in 0..ply.len() {
            for a in 0..3 {
                worst = worst.max((got.positions[i][a] - ply.positions[i][a]).abs());
            }
            // The shape as stored (log Σ): every entry within half its step, 2⁻⁵.
            let a = log_covariance(got.scales[i], got.rotations[i]);
            let b = log_covariance(ply.scales[i], ply.rotations[i]);
            let e = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
            assert!(e <= 1.0 / 32.0 + 1e-4, "frame {k}: Gaussian {i} log-covariance off by {e}");
            assert!((0..3).all(|c| (got.sh_dc[i][c] - ply.sh_dc[i][c]).abs() <= 1.3e-4), "frame {k}: colour");
        }
    }
    assert!(worst <= 1e-3 * extent, "position error {worst} m vs extent {extent} m");

    // inspect reports frames, keyframes and sizes, and frame 0's stats.
    let o = common::splatbake().args(["--progress", "none", "inspect", "--json"]).arg(&file).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["count"].as_u64().unwrap() as usize, rest.len());
    let s = &j["splat4d"];
    assert_eq!(s["frames"], 6);
    assert!(s["keyframe_interval"].as_u64().unwrap() >= 1);
    assert_eq!(s["file_bytes"].as_u64().unwrap(), std::fs::metadata(&file).unwrap().len());
    assert!(s["bytes_per_splat_per_frame"].as_f64().unwrap() > 0.0);
    let text = common::splatbake().args(["--progress", "none", "inspect"]).arg(&file).output().unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("6 frames") && text.contains("per splat per frame"), "{text}");

    // A frame the file does not hold: an error naming the file and its frame count.
    let o = common::splatbake()
        .args(["convert"])
        .arg(&file)
        .args(["--frame", "9", "-o"])
        .arg(dir.path().join("x.ply"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("bake.splat4d") && err.contains("6 frames"), "{err}");
    assert!(!dir.path().join("x.ply").exists());
    // --frame on another input: a usage error.
    let o = common::splatbake()
        .args(["convert"])
        .arg(out.join("ply/frame_0001.ply"))
        .args(["--frame", "1", "-o"])
        .arg(dir.path().join("y.ply"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    // The run report lists it.
    let report = std::fs::read_to_string(out.join("report.json")).unwrap();
    assert!(report.contains("bake.splat4d"));
}
