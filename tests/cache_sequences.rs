//! Compact 4D caches: a bake with `[output] formats = ["ply", "spz", "sog"]` writes SPZ and SOG
//! frame sequences beside the PLY one, and splat-transform opens every SPZ and SOG frame with
//! the PLY frame's count and centres (SPZ in its RUB axes with the scene's Z up as SPZ's Y up, within SPZ's 24-bit fixed point);
//! Blender 5.3.1's own SPZ importer makes a native splat point cloud of every SPZ frame.

mod common;

#[test]
fn a_bake_writes_spz_and_sog_sequences_that_splat_transform_opens_frame_by_frame() {
    let Some(tool) = common::splat_transform() else { return };
    let input = splatbake::formats::read_cloud(&common::real_fixtures().join("splats/donut_sh0.ply")).unwrap();
    let (lo, hi) = input.bounds().unwrap();
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let dir = tempfile::tempdir().unwrap();
    let out = common::bake_donut(dir.path(), "\"ply\", \"spz\", \"sog\"");
    for f in 0..=2u32 {
        let ply = splatbake::formats::read_cloud(&out.join(format!("ply/frame_{f:04}.ply"))).unwrap();
        let spz = out.join(format!("spz/frame_{f:04}.spz"));
        let theirs = common::splat_transform_positions(&tool, &spz, &dir.path().join(format!("spz{f}.csv")));
        assert_eq!(theirs.len(), ply.len(), "frame {f}: SPZ count");
        for (i, p) in theirs.iter().enumerate() {
            let q = ply.positions[i];
            // The scene's Z up is SPZ's Y up: (x, y, z) → (x, z, −y) in RUB.
            let want = [q[0] as f64, q[2] as f64, -q[1] as f64];
            for a in 0..3 {
                assert!((p[a] - want[a]).abs() <= 1.0 / 4096.0, "frame {f}: SPZ Gaussian {i} axis {a}");
            }
        }
        let sog = out.join(format!("sog/frame_{f:04}.sog"));
        let theirs = common::splat_transform_positions(&tool, &sog, &dir.path().join(format!("sog{f}.csv")));
        assert_eq!(theirs.len(), ply.len(), "frame {f}: SOG count");
        for (i, p) in theirs.iter().enumerate() {
            for a in 0..3 {
                assert!((p[a] - ply.positions[i][a] as f64).abs() <= 1e-3 * extent as f64, "frame {f}: SOG {i}");
            }
        }
    }
    // Blender 5.3.1 imports every SPZ frame natively (`wm.spz_import`) as a splat point cloud.
    if let Some(py313) = common::python313() {
        let frames: Vec<String> =
            (0..=2).map(|f| out.join(format!("spz/frame_{f:04}.spz")).display().to_string()).collect();
        let mut args = vec!["--"];
        args.extend(frames.iter().map(String::as_str));
        let script = std::fs::read_to_string(common::client_script("blender_spz_import.py")).unwrap();
        let stdout = common::run_python(&py313, &script, &args);
        let report: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        for (f, frame) in report.as_array().unwrap().iter().enumerate() {
            assert_eq!(frame["points"].as_u64().unwrap() as usize, input.len(), "Blender: frame {f}");
            let names: Vec<&str> =
                frame["attributes"].as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
            for needed in ["position", "radiance:base", "rotation", "scale"] {
                assert!(names.contains(&needed), "Blender: frame {f} has no `{needed}`: {names:?}");
            }
            // Blender turns SPZ's Y up into its Z up: the frame lands where the PLY frame does.
            let ply = splatbake::formats::read_cloud(&out.join(format!("ply/frame_{f:04}.ply"))).unwrap();
            let (lo, hi) = ply.bounds().unwrap();
            for a in 0..3 {
                let (bl, bh) = (frame["min"][a].as_f64().unwrap(), frame["max"][a].as_f64().unwrap());
                assert!(
                    (bl - lo[a] as f64).abs() < 1e-3 && (bh - hi[a] as f64).abs() < 1e-3,
                    "Blender: frame {f} axis {a}: [{bl}, {bh}] vs PLY [{}, {}]",
                    lo[a],
                    hi[a]
                );
            }
        }
    }
    // The run report lists the new sequences.
    let report = std::fs::read_to_string(out.join("report.json")).unwrap();
    assert!(report.contains("spz/frame_0002.spz") && report.contains("sog/frame_0002.sog"), "report lists the frames");
}
