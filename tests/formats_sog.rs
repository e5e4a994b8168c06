//! PlayCanvas SOG against splat-transform 3.7: it reads our `.sog` (zipped and unzipped, in
//! Morton order) with the same count and positions within 1e-3 of the extent, and we read its `.sog` of the real donut
//! capture (and of an SH-degree-3 cloud, for the palette) likewise.

mod common;

use std::path::Path;
use std::process::Command;

use splatbake::formats;
use splatbake::gaussians::Cloud;

use common::donut;

/// Degree 3 with five distinct sets of bands (the palette's case).
fn sh3_cloud(n: usize) -> Cloud {
    common::synthetic_cloud(n, 3, |i, k| (((i % 5) + k) as f32 * 0.77).sin() * 0.3)
}

fn run(tool: &Path, input: &Path, output: &Path) {
    // `-g cpu`: its SH k-means would otherwise look for a WebGPU adapter (none on CI).
    let out = Command::new(tool).args(["-w", "-g", "cpu"]).arg(input).arg(output).output().unwrap();
    assert!(
        out.status.success(),
        "splat-transform {} -> {}: {}{}",
        input.display(),
        output.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// (x, y, z) rows of splat-transform's CSV of `input`.
fn positions_by_splat_transform(tool: &Path, input: &Path) -> Vec<[f64; 3]> {
    common::splat_transform_positions(tool, input, &input.with_extension("csv"))
}

fn extent(c: &Cloud) -> f32 {
    let (lo, hi) = c.bounds().unwrap();
    (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f32::max)
}

#[test]
fn splat_transform_reads_our_sog() {
    let Some(tool) = common::splat_transform() else { return };
    let dir = tempfile::tempdir().unwrap();
    let sh3 = dir.path().join("sh3.ply");
    formats::write_cloud(&sh3, &sh3_cloud(300)).unwrap();
    std::fs::create_dir(dir.path().join("unzipped")).unwrap();
    let cases = [
        (donut(), dir.path().join("donut.sog")),
        (sh3.clone(), dir.path().join("sh3.sog")),
        (sh3, dir.path().join("unzipped/meta.json")),
    ];
    for (input, sog) in cases {
        let out = common::splatbake().arg("convert").arg(&input).arg("-o").arg(&sog).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let source = formats::read_cloud(&input).unwrap();
        let theirs = positions_by_splat_transform(&tool, &sog);
        assert_eq!(theirs.len(), source.len(), "{}: count", sog.display());
        let tol = 1e-3 * extent(&source) as f64;
        // `convert` writes SOG in Morton order of the centres, as splat-transform does.
        let order = formats::sog::morton_order(&source.positions);
        for (i, p) in theirs.iter().enumerate() {
            for a in 0..3 {
                assert!(
                    (p[a] - source.positions[order[i]][a] as f64).abs() <= tol,
                    "{}: Gaussian {i} axis {a}",
                    sog.display()
                );
            }
        }
        // And our own reader agrees with theirs on every texel.
        let ours = formats::read_cloud(&sog).unwrap();
        for (i, p) in theirs.iter().enumerate() {
            for a in 0..3 {
                assert!((p[a] - ours.positions[i][a] as f64).abs() <= 1e-5 * (1.0 + p[a].abs()), "{i}");
            }
        }
    }
}

#[test]
fn we_read_splat_transforms_sog_of_a_real_capture() {
    let Some(tool) = common::splat_transform() else { return };
    let dir = tempfile::tempdir().unwrap();
    let sh3 = dir.path().join("sh3.ply");
    formats::write_cloud(&sh3, &sh3_cloud(300)).unwrap();
    for input in [donut(), sh3] {
        let sog = dir.path().join(format!("{}.st.sog", input.file_stem().unwrap().to_string_lossy()));
        run(&tool, &input, &sog);
        let source = formats::read_cloud(&input).unwrap();
        let back = formats::read_cloud(&sog).unwrap();
        assert_eq!(back.len(), source.len(), "{}: count", sog.display());
        assert_eq!(back.sh_degree, source.sh_degree);
        // splat-transform reorders texels (Morton order): match each of ours to its nearest source splat.
        let tol = 1e-3 * extent(&source);
        let mut sorted: Vec<usize> = (0..source.len()).collect();
        sorted.sort_by(|&a, &b| source.positions[a][0].total_cmp(&source.positions[b][0]));
        let xs: Vec<f32> = sorted.iter().map(|&i| source.positions[i][0]).collect();
        for (i, p) in back.positions.iter().enumerate() {
            let from = xs.partition_point(|&x| x < p[0] - tol);
            let found = sorted[from..].iter().take_while(|&&j| source.positions[j][0] <= p[0] + tol).any(|&j| {
                let q = source.positions[j];
                (0..3).all(|a| (q[a] - p[a]).abs() <= tol)
                    && (source.opacities[j] - back.opacities[i]).abs() <= 1.5 / 255.0
            });
            assert!(found, "{}: Gaussian {i} at {p:?} has no source splat within {tol}", sog.display());
        }
    }
}

/// `.ksplat` (GaussianSplats3D): the shared conformance file reads as the same four splats as
/// `minimal.splat`, and as splat-transform reads it.
#[test]
fn ksplat_reads_the_shared_minimal_file_as_splat_transform_does() {
    let dir = common::real_fixtures().join("splats/format-minimal");
    let k = formats::read_cloud(&dir.join("minimal.ksplat")).unwrap();
    let s = formats::read_cloud(&dir.join("minimal.splat")).unwrap();
    assert_eq!(k.len(), 4);
    for i in 0..4 {
        for a in 0..3 {
            assert!((k.positions[i][a] - s.positions[i][a]).abs() < 1e-3, "{i}");
            assert!((k.scales[i][a] - s.scales[i][a]).abs() < 1e-3 * s.scales[i][a], "{i}");
            assert!((k.sh_dc[i][a] - s.sh_dc[i][a]).abs() < 1e-5, "{i}");
        }
        assert!((k.opacities[i] - s.opacities[i]).abs() < 1e-6);
        let dot: f32 = k.rotations[i].iter().zip(&s.rotations[i]).map(|(a, b)| a * b).sum();
        assert!(dot.abs() > 0.9999, "{i}: {:?} {:?}", k.rotations[i], s.rotations[i]);
    }
    let Some(tool) = common::splat_transform() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("minimal.ksplat");
    std::fs::copy(dir.join("minimal.ksplat"), &copy).unwrap();
    let theirs = positions_by_splat_transform(&tool, &copy);
    assert_eq!(theirs.len(), k.len());
    for (i, p) in theirs.iter().enumerate() {
        for a in 0..3 {
            assert!((p[a] - k.positions[i][a] as f64).abs() < 1e-6, "{i}");
        }
    }
    let out =
        common::splatbake().arg("convert").arg(&copy).arg("-o").arg(tmp.path().join("x.ksplat")).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("read only"));
}

/// (column names, rows) of splat-transform's CSV of `input`.
fn csv_by_splat_transform(tool: &Path, input: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let csv = input.with_extension("csv");
    run(tool, input, &csv);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let names = lines.next().unwrap().split(',').map(str::to_string).collect();
    (names, lines.map(|l| l.split(',').map(|s| s.parse().unwrap()).collect()).collect())
}

/// `.ksplat` files from GaussianSplats3D's own encoder (npm), levels 0, 1 and 2, of the donut
/// capture and of an SH-degree-2 cloud: we find the encoder's count, and the same positions and
/// SH coefficients as splat-transform's reader.
#[test]
fn ksplat_from_gaussian_splats_3d_reads_with_the_right_count() {
    let (Some(tool), Some(node)) = (common::splat_transform(), common::node_with("@mkkellogg/gaussian-splats-3d"))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let sh = dir.path().join("sh2.ply");
    let mut c = sh3_cloud(300);
    c.sh_degree = 2;
    c.sh_rest = (0..300).flat_map(|i| sh3_cloud(300).sh_rest_of(i)[..24].to_vec()).collect();
    formats::write_cloud(&sh, &c).unwrap();
    for (input, degree) in [(donut(), 0u8), (sh, 2)] {
        for level in 0..=2 {
            let out = dir.path().join(format!("{}_l{level}.ksplat", input.file_stem().unwrap().to_string_lossy()));
            let enc = Command::new(&node)
                .arg(common::client_script("ksplat_encode.mjs"))
                .arg(&input)
                .arg(level.to_string())
                .arg(&out)
                .arg(degree.to_string())
                .output()
                .unwrap();
            assert!(enc.status.success(), "encoder: {}", String::from_utf8_lossy(&enc.stderr));
            let report: serde_json::Value = serde_json::from_slice(&enc.stdout).unwrap();
            let want = report["splats"].as_u64().unwrap() as usize;
            let ours = formats::read_cloud(&out).unwrap();
            assert_eq!(ours.len(), want, "{}: the encoder's count", out.display());
            assert!(want > 0);
            assert_eq!(ours.sh_degree, degree, "{}", out.display());
            let (names, rows) = csv_by_splat_transform(&tool, &out);
            assert_eq!(rows.len(), want);
            let col = |n: &str| names.iter().position(|c| c == n).unwrap_or_else(|| panic!("{n} in {names:?}"));
            let (x, y, z) = (col("x"), col("y"), col("z"));
            for (i, r) in rows.iter().enumerate() {
                let p = ours.positions[i];
                for (a, k) in [x, y, z].into_iter().enumerate() {
                    assert!((r[k] - p[a] as f64).abs() <= 1e-6 * (1.0 + r[k].abs()), "{}: {i}", out.display());
                }
                if degree == 2 {
                    // PLY's channel-major f_rest_k: red coefficient k, then green, then blue.
                    for k in 0..8 {
                        for ch in 0..3 {
                            let theirs = r[col(&format!("f_rest_{}", ch * 8 + k))];
                            let v = ours.sh_rest_of(i)[k * 3 + ch] as f64;
                            assert!((theirs - v).abs() <= 1e-5, "{}: {i} sh {k} {ch}: {theirs} {v}", out.display());
                        }
                    }
                }
            }
        }
    }
}
