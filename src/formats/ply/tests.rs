use std::path::Path;

use super::*;
use crate::gaussians::{Cloud, ExtraAttribute};

/// A deterministic cloud with every field populated, SH degree `degree`.
pub(crate) fn sample_cloud(n: usize, degree: u8) -> Cloud {
    let mut c = Cloud::with_capacity(n, degree);
    let per = c.sh_rest_per_channel() * 3;
    for i in 0..n {
        let t = i as f32;
        c.positions.push([(t * 0.37).sin(), (t * 0.11).cos() * 2.0, t * 0.01]);
        c.scales.push([0.01 + (t * 0.3).sin().abs() * 0.1, 0.02, 0.03 + t * 1e-4]);
        c.rotations.push(crate::formats::normalize_quat([1.0, (t * 0.2).sin(), 0.3, -(t * 0.7).cos()]));
        c.opacities.push(0.05 + 0.9 * ((t * 0.13).sin() * 0.5 + 0.5));
        c.sh_dc.push([(t * 0.5).sin(), 0.2, -0.4]);
        c.sh_rest.extend((0..per).map(|k| ((t + k as f32) * 0.77).sin() * 0.3));
        c.material_ids.push((i % 3) as u32);
        c.interior.push(i % 5 == 0);
    }
    c.extras.push(ExtraAttribute { name: "temperature".into(), values: (0..n).map(|i| i as f32 * 0.5).collect() });
    c
}

fn write_to_vec(c: &Cloud, opts: &PlyWriteOptions) -> Vec<u8> {
    let mut out = Vec::new();
    write_ply(&mut out, c, opts).unwrap();
    out
}

fn assert_close(a: &Cloud, b: &Cloud, tol: f32) {
    assert_eq!(a.len(), b.len());
    assert_eq!(a.sh_degree, b.sh_degree);
    let close = |x: f32, y: f32| (x - y).abs() <= tol * (1.0 + x.abs());
    for i in 0..a.len() {
        for k in 0..3 {
            assert!(close(a.positions[i][k], b.positions[i][k]));
            assert!(close(a.scales[i][k], b.scales[i][k]), "scale {i} {k}");
            assert!(close(a.sh_dc[i][k], b.sh_dc[i][k]));
        }
        for k in 0..4 {
            assert!(close(a.rotations[i][k], b.rotations[i][k]));
        }
        assert!(close(a.opacities[i], b.opacities[i]), "opacity {i}");
    }
    for (x, y) in a.sh_rest.iter().zip(&b.sh_rest) {
        assert!(close(*x, *y));
    }
    assert_eq!(a.material_ids, b.material_ids);
    assert_eq!(a.interior, b.interior);
}

#[test]
fn every_encoding_and_degree_round_trips() {
    for degree in 0..=3 {
        let cloud = sample_cloud(300, degree);
        for encoding in [PlyEncoding::BinaryLittleEndian, PlyEncoding::BinaryBigEndian, PlyEncoding::Ascii] {
            let opts = PlyWriteOptions { encoding, ..Default::default() };
            let bytes = write_to_vec(&cloud, &opts);
            let back = read_ply_bytes(Path::new("mem.ply"), &bytes).unwrap();
            assert_close(&cloud, &back, 1e-5);
            let temp = back.extras.iter().find(|e| e.name == "temperature").unwrap();
            assert_eq!(temp.values, cloud.extras[0].values);
            // What we write, read back and write again is bit-identical.
            assert_eq!(write_to_vec(&back, &opts), bytes, "degree {degree} {encoding:?}");
        }
    }
}

#[test]
fn channel_major_file_layout_becomes_coefficient_major() {
    let mut c = sample_cloud(1, 1);
    c.sh_rest = (0..9).map(|k| k as f32).collect(); // [coeff][channel]: R0 G0 B0 R1 ...
    let bytes = write_to_vec(&c, &PlyWriteOptions { encoding: PlyEncoding::Ascii, ..Default::default() });
    let text = String::from_utf8_lossy(&bytes);
    let body = text.split("end_header\n").nth(1).unwrap();
    let vals: Vec<f32> = body.split_whitespace().map(|v| v.parse().unwrap()).collect();
    // x y z f_dc_0..2 then f_rest_0..8 = R0 R1 R2 G0 G1 G2 B0 B1 B2.
    assert_eq!(&vals[6..15], &[0.0, 3.0, 6.0, 1.0, 4.0, 7.0, 2.0, 5.0, 8.0]);
}

#[test]
fn material_id_is_written_when_asked_or_needed() {
    let mut c = sample_cloud(4, 0);
    c.material_ids = vec![0; 4];
    let plain = String::from_utf8_lossy(&write_to_vec(&c, &PlyWriteOptions::default())).into_owned();
    assert!(!plain.contains("material_id"));
    let forced = write_to_vec(&c, &PlyWriteOptions { material_id: true, ..Default::default() });
    assert!(String::from_utf8_lossy(&forced).contains("property float material_id"));
    c.material_ids[2] = 7;
    let back = read_ply_bytes(Path::new("m.ply"), &write_to_vec(&c, &PlyWriteOptions::default())).unwrap();
    assert_eq!(back.material_ids, vec![0, 0, 7, 0]);
}

#[test]
fn raw_values_are_replaced_when_a_stage_changes_the_gaussian() {
    let c = sample_cloud(10, 0);
    let mut back = read_ply_bytes(Path::new("a.ply"), &write_to_vec(&c, &PlyWriteOptions::default())).unwrap();
    back.opacities[3] = 0.25;
    back.scales[4][1] = 2.0;
    let again = read_ply_bytes(Path::new("b.ply"), &write_to_vec(&back, &PlyWriteOptions::default())).unwrap();
    assert!((again.opacities[3] - 0.25).abs() < 1e-6);
    assert!((again.scales[4][1] - 2.0).abs() < 1e-6);
}

#[test]
fn truncated_and_lying_headers_are_errors() {
    let c = sample_cloud(50, 1);
    let bytes = write_to_vec(&c, &PlyWriteOptions::default());
    let cut = &bytes[..bytes.len() - 7];
    let e = read_ply_bytes(Path::new("cut.ply"), cut).unwrap_err().to_string();
    assert!(e.contains("cut.ply") && e.contains("vertex"), "{e}");
    let text = String::from_utf8_lossy(&bytes).replacen("element vertex 50", "element vertex 1000000000000", 1);
    let e = read_ply_bytes(Path::new("big.ply"), text.as_bytes()).unwrap_err().to_string();
    assert!(e.contains("1000000000000"), "{e}");
}

/// A hand-built binary PLY: optional list element first, vertex with doubles and a uchar extra.
fn mixed_types_ply(list_first: bool, big_endian: bool) -> Vec<u8> {
    let names = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2"];
    let mut head = format!("ply\nformat binary_{}_endian 1.0\n", if big_endian { "big" } else { "little" });
    if list_first {
        head += "element face 2\nproperty list uchar int vertex_indices\n";
    }
    head += "element vertex 2\n";
    for n in names {
        head += &format!("property double {n}\n");
    }
    head += "property float rot_0\nproperty float rot_1\nproperty float rot_2\nproperty float rot_3\n";
    head += "property uchar red\nend_header\n";
    let mut b = head.into_bytes();
    if list_first {
        for f in 0..2i32 {
            b.push(3);
            for v in [f, f + 1, f + 2] {
                b.extend_from_slice(&if big_endian { v.to_be_bytes() } else { v.to_le_bytes() });
            }
        }
    }
    for i in 0..2 {
        for k in 0..names.len() {
            let v = (i * 10 + k) as f64 * 0.5 - 3.0;
            b.extend_from_slice(&if big_endian { v.to_be_bytes() } else { v.to_le_bytes() });
        }
        for q in [2.0f32, 0.0, 0.0, 0.0] {
            b.extend_from_slice(&if big_endian { q.to_be_bytes() } else { q.to_le_bytes() });
        }
        b.push(200 + i as u8);
    }
    b
}

#[test]
fn other_scalar_types_and_leading_list_elements_read() {
    for (list_first, big) in [(false, false), (false, true), (true, false), (true, true)] {
        let c = read_ply_bytes(Path::new("mixed.ply"), &mixed_types_ply(list_first, big)).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c.positions[1], [2.0, 2.5, 3.0]);
        assert!((c.opacities[0] - crate::formats::activate_opacity(0.0)).abs() < 1e-7);
        assert!((c.scales[0][0] - 0.5f32.exp()).abs() < 1e-6);
        assert_eq!(c.rotations[0], [1.0, 0.0, 0.0, 0.0]);
        let red = c.extras.iter().find(|e| e.name == "red").unwrap();
        assert_eq!(red.values, vec![200.0, 201.0], "list_first {list_first} big {big}");
    }
}
