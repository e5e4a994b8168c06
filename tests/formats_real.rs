//! The real splat files in ../shared/fixtures/real/splats read correctly, and round trips are
//! lossless (PLY bit-exact) or within each format's quantisation.

mod common;

use std::path::PathBuf;

use splatbake::formats::{self, ply, spz};
use splatbake::gaussians::Cloud;

fn splats(name: &str) -> PathBuf {
    common::real_fixtures().join("splats").join(name)
}

fn minimal(name: &str) -> PathBuf {
    splats("format-minimal").join(name)
}

fn finite(c: &Cloud) -> bool {
    c.positions.iter().flatten().chain(c.scales.iter().flatten()).all(|v| v.is_finite())
        && c.opacities.iter().all(|o| (0.0..=1.0).contains(o))
        && c.rotations.iter().all(|q| (q.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-4)
}

#[test]
fn donut_reads_and_round_trips_byte_for_byte() {
    let path = splats("donut_sh0.ply");
    let cloud = formats::read_cloud(&path).unwrap();
    assert_eq!(cloud.len(), 45_624);
    assert_eq!(cloud.sh_degree, 0);
    assert!(cloud.normals.is_none());
    assert!(finite(&cloud));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("donut.ply");
    formats::write_cloud(&out, &cloud).unwrap();
    // Same header layout (x y z f_dc opacity scale rot), so the whole file must be identical.
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&path).unwrap());
    // Big-endian and ASCII keep every value too.
    for encoding in [ply::PlyEncoding::BinaryBigEndian, ply::PlyEncoding::Ascii] {
        let mut bytes = Vec::new();
        ply::write_ply(&mut bytes, &cloud, &ply::PlyWriteOptions { encoding, ..Default::default() }).unwrap();
        let back = ply::read_ply_bytes(&out, &bytes).unwrap();
        let mut again = Vec::new();
        ply::write_ply(&mut again, &back, &ply::PlyWriteOptions::default()).unwrap();
        assert_eq!(again, std::fs::read(&path).unwrap(), "{encoding:?}");
    }
}

#[test]
fn guitar_compressed_ply_decodes() {
    let cloud = formats::read_cloud(&splats("guitar.compressed.ply")).unwrap();
    assert_eq!(cloud.len(), 90_854);
    assert!(finite(&cloud));
    let (lo, hi) = cloud.bounds().unwrap();
    let extent: f32 = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f32::max);
    assert!(extent > 0.1 && extent < 100.0, "extent {extent}");
    // Colours of a real capture are mostly in the displayable range.
    let in_range =
        cloud.sh_dc.iter().filter(|d| d.iter().all(|v| (0.5 + 0.2821 * v) > -0.1 && (0.5 + 0.2821 * v) < 1.1));
    assert!(in_range.count() as f64 > 0.95 * cloud.len() as f64);
}

#[test]
fn minimal_files_agree_on_the_same_four_splats() {
    let reference = formats::read_cloud(&minimal("minimal.splat")).unwrap();
    assert_eq!(reference.len(), 4);
    assert_eq!(reference.positions, vec![[-1.0, 0.0, -1.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]);
    // v3 and v4 were written from the same RDF data converted to SPZ's RUB: reading converts
    // back, so positions, scales, opacities and colours match the .splat within quantisation.
    for name in ["minimal-v3.spz", "minimal-v4.spz"] {
        let c = formats::read_cloud(&minimal(name)).unwrap();
        assert_eq!(c.len(), 4, "{name}");
        for i in 0..4 {
            for a in 0..3 {
                assert!((c.positions[i][a] - reference.positions[i][a]).abs() < 1e-3, "{name} pos {i}");
                assert!((c.scales[i][a] / reference.scales[i][a] - 1.0).abs() < 0.05, "{name} scale {i}");
                assert!((c.sh_dc[i][a] - reference.sh_dc[i][a]).abs() < 0.05, "{name} dc {i}");
            }
            assert!((c.opacities[i] - reference.opacities[i]).abs() < 0.01, "{name} opacity {i}");
        }
    }
    // The v2 fixtures (gzip and raw NGSP) store the positions without the RDF→RUB flip, so
    // after our RUB→RDF conversion z comes out mirrored against the .splat: the files differ,
    // not the readers. splat-transform decides it: it reads every version in SPZ's own RUB
    // axes, and ours equals its reading under the one fixed RUB→RDF map (x, −y, −z).
    for name in ["minimal-v2.spz", "minimal-raw.spz"] {
        let c = formats::read_cloud(&minimal(name)).unwrap();
        assert_eq!(c.len(), 4, "{name}");
        assert_eq!(c.positions, vec![[-1.0, 0.0, 1.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]], "{name}");
        assert!(finite(&c));
    }
    let Some(tool) = common::splat_transform() else { return };
    let dir = tempfile::tempdir().unwrap();
    for name in ["minimal-v2.spz", "minimal-raw.spz", "minimal-v3.spz", "minimal-v4.spz"] {
        let csv = dir.path().join(format!("{name}.csv"));
        let run = std::process::Command::new(&tool).arg("-w").arg(minimal(name)).arg(&csv).output().unwrap();
        assert!(run.status.success(), "splat-transform {name}: {}", String::from_utf8_lossy(&run.stderr));
        let text = std::fs::read_to_string(&csv).unwrap();
        let theirs: Vec<[f32; 3]> = text
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<f32> = l.split(',').take(3).map(|x| x.parse().unwrap()).collect();
                [v[0], -v[1], -v[2]]
            })
            .collect();
        let ours = formats::read_cloud(&minimal(name)).unwrap().positions;
        assert_eq!(theirs.len(), ours.len(), "{name}");
        for (a, b) in theirs.iter().zip(&ours) {
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-3), "{name}: splat-transform {a:?} vs ours {b:?}");
        }
    }
}

#[test]
fn ksplat_reads_and_is_refused_as_an_output() {
    // Reading is checked against splat-transform and GaussianSplats3D in formats_sog.rs.
    let c = formats::read_cloud(&minimal("minimal.ksplat")).unwrap();
    assert_eq!(c.len(), 4);
    assert!(finite(&c));
    let dir = tempfile::tempdir().unwrap();
    let e = formats::write_cloud(&dir.path().join("x.ksplat"), &c).unwrap_err().to_string();
    assert!(e.contains("x.ksplat") && e.contains("read only"), "{e}");
    assert!(!dir.path().join("x.ksplat").exists());
}

#[test]
fn spz_and_splat_round_trip_within_quantisation() {
    let cloud = formats::read_cloud(&splats("donut_sh0.ply")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for version in [2u32, 3, 4] {
        let mut bytes = Vec::new();
        spz::write_spz(&mut bytes, &cloud, &spz::SpzWriteOptions { version, ..Default::default() }).unwrap();
        let back = spz::read_spz_bytes(&dir.path().join("x.spz"), &bytes).unwrap();
        assert_eq!(back.len(), cloud.len());
        for i in (0..cloud.len()).step_by(97) {
            for a in 0..3 {
                assert!((back.positions[i][a] - cloud.positions[i][a]).abs() <= 0.5 / 4096.0 + 1e-6);
                let ls = |s: f32| s.max(f32::MIN_POSITIVE).ln().clamp(-10.0, 5.9);
                assert!((ls(back.scales[i][a]) - ls(cloud.scales[i][a])).abs() <= 1.0 / 32.0 + 1e-4);
            }
            assert!((back.opacities[i] - cloud.opacities[i]).abs() <= 0.5 / 255.0 + 1e-6);
            let dot: f32 = back.rotations[i].iter().zip(&cloud.rotations[i]).map(|(a, b)| a * b).sum();
            assert!(dot.abs() > 0.99, "rotation {i} v{version}: {dot}");
        }
    }
    let out = dir.path().join("donut.splat");
    formats::write_cloud(&out, &cloud).unwrap();
    assert_eq!(std::fs::metadata(&out).unwrap().len(), 32 * cloud.len() as u64);
    let back = formats::read_cloud(&out).unwrap();
    assert_eq!(back.positions, cloud.positions);
    for i in 0..cloud.len() {
        assert!((back.opacities[i] - cloud.opacities[i]).abs() <= 0.5 / 255.0 + 1e-6);
    }
}

#[test]
fn cli_inspects_and_converts_between_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::splatbake().args(["inspect", "--json"]).arg(splats("donut_sh0.ply")).output().unwrap();
    assert!(run.status.success());
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!((v["count"].as_u64(), v["sh_degree"].as_u64()), (Some(45_624), Some(0)));
    assert_eq!(v["nan"].as_u64(), Some(0));
    let mut input = splats("guitar.compressed.ply");
    for (k, name) in ["g.ply", "g.spz", "g.splat", "g_ascii.ply"].iter().enumerate() {
        let out = dir.path().join(name);
        let mut cmd = common::splatbake();
        cmd.args(["--progress", "json", "convert"]).arg(&input).arg("-o").arg(&out);
        if k == 3 {
            cmd.args(["--ply-encoding", "ascii"]);
        }
        let run = cmd.output().unwrap();
        assert!(run.status.success(), "{name}: {}", String::from_utf8_lossy(&run.stderr));
        // --progress json: one JSON object per line with the agreed keys.
        for line in String::from_utf8_lossy(&run.stdout).lines() {
            let p: serde_json::Value = serde_json::from_str(line).unwrap();
            assert!(p.get("stage").is_some() && p.get("done").is_some() && p.get("eta_s").is_some());
        }
        assert_eq!(formats::read_cloud(&out).unwrap().len(), 90_854, "{name}");
        input = out;
    }
    for sub in [&["inspect"][..], &["convert"], &["bench", "ply"]] {
        let help = common::splatbake().args(sub).arg("--help").output().unwrap();
        assert!(String::from_utf8_lossy(&help.stdout).contains("Examples:"), "{sub:?} --help");
    }
}
