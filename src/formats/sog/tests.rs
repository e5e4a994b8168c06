use std::path::Path;

use super::*;
use crate::formats::normalize_quat;

fn cloud(n: usize, degree: u8) -> Cloud {
    let mut c = Cloud::with_capacity(n, degree);
    let per = c.sh_rest_per_channel() * 3;
    for i in 0..n {
        let t = i as f32;
        c.positions.push([(t * 0.37).sin() * 3.0, (t * 0.11).cos() * 2.0, t * 0.01 - 1.0]);
        c.scales.push([0.01 + (t * 0.3).sin().abs() * 0.1, 0.02, 0.03]);
        c.rotations.push(normalize_quat([1.0, (t * 0.2).sin(), 0.3, -(t * 0.7).cos()]));
        c.opacities.push(0.05 + 0.9 * ((t * 0.13).sin() * 0.5 + 0.5));
        c.sh_dc.push([(t * 0.5).sin(), 0.2, -0.4]);
        c.sh_rest.extend((0..per).map(|k| (((i % 7) + k) as f32 * 0.77).sin() * 0.3));
        c.material_ids.push(0);
        c.interior.push(false);
    }
    c
}

fn sog(c: &Cloud) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    write_sog(&mut out, c, &SogWriteOptions::default()).unwrap();
    out.into_inner()
}

#[test]
fn round_trip_is_within_the_quantisation_steps() {
    for degree in [0u8, 3] {
        let c = cloud(500, degree);
        let back = read_sog_bytes(Path::new("t.sog"), &sog(&c)).unwrap();
        assert_eq!(back.len(), c.len());
        assert_eq!(back.sh_degree, degree);
        let mut scale_err = 0f64;
        for i in 0..c.len() {
            for a in 0..3 {
                // 16 bits over the log-range of about ln(4) per axis: steps of ~4e-5 m.
                assert!((back.positions[i][a] - c.positions[i][a]).abs() < 2e-4, "{i} {a}");
                // 256 log-scale levels, placed by density: sparse tails get wider steps.
                let rel = (back.scales[i][a] / c.scales[i][a] - 1.0).abs();
                assert!(rel < 0.035, "scale {i}: {:?} {:?}", back.scales[i], c.scales[i]);
                scale_err += rel as f64;
                assert!((back.sh_dc[i][a] - c.sh_dc[i][a]).abs() < 0.01, "dc {i}");
            }
            assert!((back.opacities[i] - c.opacities[i]).abs() <= 0.5 / 255.0 + 1e-6);
            let dot: f32 = back.rotations[i].iter().zip(&c.rotations[i]).map(|(a, b)| a * b).sum();
            assert!(dot.abs() > 0.999, "rotation {i}: {dot}");
            // Seven distinct SH vectors: the palette holds each (up to the 8-bit codebook).
            for (a, b) in back.sh_rest_of(i).iter().zip(c.sh_rest_of(i)) {
                assert!((a - b).abs() < 0.01, "sh {i}: {a} {b}");
            }
        }
        let mean_err = scale_err / (3 * c.len()) as f64;
        assert!(mean_err < 0.004, "mean scale error {mean_err}");
    }
}

#[test]
fn the_unzipped_form_reads_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let c = cloud(100, 1);
    let meta = dir.path().join("meta.json");
    write_sog_dir(&meta, &c, &SogWriteOptions::default()).unwrap();
    for f in [
        "means_l.webp",
        "means_u.webp",
        "quats.webp",
        "scales.webp",
        "sh0.webp",
        "shN_centroids.webp",
        "shN_labels.webp",
    ] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
    let bytes = std::fs::read(&meta).unwrap();
    assert!(is_sog_meta(&bytes));
    let a = read_sog_bytes(&meta, &bytes).unwrap();
    let b = read_sog_bytes(Path::new("t.sog"), &sog(&c)).unwrap();
    assert_eq!(a, b);
}

#[test]
fn bad_archives_name_the_field() {
    let c = cloud(20, 0);
    let good = sog(&c);
    let mut cut = good.clone();
    cut.truncate(good.len() / 2);
    let e = read_sog_bytes(Path::new("bad.sog"), &cut).unwrap_err().to_string();
    assert!(e.contains("bad.sog"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let meta = dir.path().join("meta.json");
    write_sog_dir(&meta, &c, &SogWriteOptions::default()).unwrap();
    let text = std::fs::read_to_string(&meta).unwrap();
    for (edit, expect) in [
        (text.replace("\"version\":2", "\"version\":3"), "version"),
        (text.replace("\"count\":20", "\"count\":2000000"), "texels for 2000000"),
        (text.replace("\"version\":2,", ""), "version 1"),
    ] {
        let e = read_sog_bytes(&meta, edit.as_bytes()).unwrap_err().to_string();
        assert!(e.contains("meta.json") && e.contains(expect), "{expect}: {e}");
    }
    std::fs::remove_file(dir.path().join("quats.webp")).unwrap();
    let e = read_sog_bytes(&meta, text.as_bytes()).unwrap_err().to_string();
    assert!(e.contains("quats.webp"), "{e}");
}
