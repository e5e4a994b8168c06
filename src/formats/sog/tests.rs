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
        let input = cloud(500, degree);
        let back = read_sog_bytes(Path::new("t.sog"), &sog(&input)).unwrap();
        // The file holds the Gaussians in Morton order.
        let c = in_write_order(&input, &SogWriteOptions::default()).into_owned();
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

#[test]
fn morton_order_interleaves_the_axes_bit_by_bit() {
    let naive = |v: u64| (0..21).fold(0u64, |acc, b| acc | ((v >> b) & 1) << (3 * b));
    for v in [0u64, 1, 2, 3, 0x15_5555, 0x1f_ffff, 123_456] {
        assert_eq!(spread_bits(v), naive(v), "{v:#x}");
    }
    // The eight corners of a cube come out in Z order: x is the most significant axis.
    let corners: Vec<[f32; 3]> =
        (0..8).rev().map(|k| [(k >> 2 & 1) as f32, (k >> 1 & 1) as f32, (k & 1) as f32]).collect();
    let order = morton_order(&corners);
    let sorted: Vec<[f32; 3]> = order.iter().map(|&i| corners[i]).collect();
    let want: Vec<[f32; 3]> = (0..8).map(|k| [(k >> 2 & 1) as f32, (k >> 1 & 1) as f32, (k & 1) as f32]).collect();
    assert_eq!(sorted, want);
    // A flat cloud and non-finite centres still give a permutation.
    let flat = vec![[0.0, 1.0, f32::NAN], [0.0, 0.5, 2.0], [0.0, 0.0, 1.0]];
    let mut order = morton_order(&flat);
    order.sort_unstable();
    assert_eq!(order, vec![0, 1, 2]);
}

#[test]
fn morton_order_makes_the_file_smaller_and_can_be_turned_off() {
    // A capture-like cloud: a slab of Gaussians whose colour and size vary smoothly in space,
    // stored in a random order (as training leaves them).
    let mut order: Vec<usize> = (0..40 * 40 * 4).collect();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for i in (1..order.len()).rev() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        order.swap(i, (state % (i as u64 + 1)) as usize);
    }
    let mut c = Cloud::with_capacity(order.len(), 0);
    for &k in &order {
        let p = [(k % 40) as f32 * 0.05, (k / 40 % 40) as f32 * 0.05, (k / 1600) as f32 * 0.05];
        c.positions.push(p);
        c.scales.push([0.02 + 0.01 * p[0], 0.02 + 0.01 * p[1], 0.01]);
        c.rotations.push(normalize_quat([1.0, 0.1 * p[0], 0.1 * p[1], 0.0]));
        c.opacities.push(0.5 + 0.2 * p[2]);
        c.sh_dc.push([p[0] - 1.0, p[1] - 1.0, 0.3]);
        c.material_ids.push(0);
        c.interior.push(false);
    }
    let sorted = sog(&c);
    let mut kept = std::io::Cursor::new(Vec::new());
    write_sog(&mut kept, &c, &SogWriteOptions { morton_order: false, ..Default::default() }).unwrap();
    let kept = kept.into_inner();
    assert!(sorted.len() * 10 < kept.len() * 9, "Morton {} vs input order {}", sorted.len(), kept.len());
    let back = read_sog_bytes(Path::new("t.sog"), &kept).unwrap();
    for i in 0..c.len() {
        for a in 0..3 {
            assert!((back.positions[i][a] - c.positions[i][a]).abs() < 2e-4, "input order kept: {i}");
        }
    }
}

#[test]
fn colours_under_zero_opacity_survive_the_webp_encoder() {
    // libwebp may rewrite transparent texels unless told `exact`; SOG's sh0 alpha is opacity.
    let mut c = cloud(300, 0);
    c.opacities.iter_mut().step_by(2).for_each(|o| *o = 0.0);
    let back = read_sog_bytes(Path::new("t.sog"), &sog(&c)).unwrap();
    let c = in_write_order(&c, &SogWriteOptions::default()).into_owned();
    for i in 0..c.len() {
        assert_eq!(back.opacities[i], c.opacities[i].clamp(0.0, 1.0).mul_add(255.0, 0.0).round() / 255.0);
        for a in 0..3 {
            assert!((back.sh_dc[i][a] - c.sh_dc[i][a]).abs() < 0.01, "dc {i} {a} under opacity {}", c.opacities[i]);
        }
    }
}
