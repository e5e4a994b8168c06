use std::io::Cursor;
use std::path::Path;

use super::*;
use crate::formats::FormatError;
use crate::gaussians::Cloud;

/// A small cloud with SH bands: a 10 × 10 × 5 block of Gaussians.
fn rest_cloud() -> Cloud {
    let mut c = Cloud::with_capacity(500, 1);
    for i in 0..500u32 {
        let f = |k: u32| (((i * 7919 + k * 104_729) % 1000) as f32 / 1000.0) - 0.5;
        c.positions.push([(i % 10) as f32 * 0.02, (i / 10 % 10) as f32 * 0.02, (i / 100) as f32 * 0.02]);
        c.scales.push([0.005 + 0.01 * f(1).abs(), 0.01, 0.004]);
        c.rotations.push(crate::formats::normalize_quat([1.0, f(2), f(3), f(4)]));
        c.opacities.push(0.3 + f(5).abs());
        c.sh_dc.push([f(6), f(7), f(8)]);
        c.sh_rest.extend((0..9).map(|k| 0.4 * f(9 + k)));
        c.material_ids.push(i % 3);
        c.interior.push(i % 4 == 0);
    }
    c
}

/// Frame `f` of a falling, spinning, squashed cloud: (positions, rotations, scales, turn, α).
type Motion = (Vec<[f32; 3]>, Vec<[f32; 4]>, Vec<[f32; 3]>, Vec<[f32; 4]>, Vec<f32>);

fn quat_mul(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn motion(rest: &Cloud, f: u32) -> Motion {
    let t = f as f32 / 24.0;
    let half = 0.7 * t;
    let turn = [half.cos(), 0.0, 0.0, half.sin()];
    let squash = 1.0 - 0.2 * (3.0 * t).sin().abs();
    let mut out: Motion = Default::default();
    for (i, p) in rest.positions.iter().enumerate() {
        let wobble = 0.002 * ((i as f32) * 0.1 + 5.0 * t).sin();
        out.0.push([p[0] + 0.3 * t + wobble, p[1] - 0.1 * t, p[2] * squash - 4.9 * t * t]);
        let q = quat_mul(turn, rest.rotations[i]);
        // Every other frame the opposite sign: the encoder must not care.
        out.1.push(if f % 2 == 1 { q.map(|c| -c) } else { q });
        let s = rest.scales[i];
        out.2.push([s[0] / squash.sqrt(), s[1] / squash.sqrt(), s[2] * squash]);
        out.3.push(turn);
        out.4.push(-0.5 + 0.01 * f as f32 * (i % 7) as f32);
    }
    out
}

fn encode(rest: &Cloud, frames: u32, interval: u32) -> Vec<u8> {
    let opts = Splat4dOptions { keyframe_interval: interval, ..Default::default() };
    let timeline = Timeline { first_frame: 3, fps: 24.0 };
    let w = Cursor::new(Vec::new());
    let m0 = motion(rest, 0);
    let mut enc = Splat4dEncoder::new(w, Path::new("t.splat4d"), rest, &m0.0, timeline, true, opts).unwrap();
    for f in 0..frames {
        let m = motion(rest, f);
        let frame =
            FrameMotion { positions: &m.0, rotations: &m.1, scales: &m.2, sh_rotations: Some(&m.3), alpha: Some(&m.4) };
        enc.add_frame(&frame).unwrap();
    }
    enc.finish().unwrap().into_inner()
}

/// The largest entry difference of the two Gaussians' `log Σ` and of their sorted log axis
/// lengths (the bounds docs/caches.md states: 2⁻⁵ and 3 · 2⁻⁶).
pub(crate) fn shape_errors(got: ([f32; 3], [f32; 4]), want: ([f32; 3], [f32; 4])) -> (f32, f32) {
    let (a, b) = (log_covariance(got.0, got.1), log_covariance(want.0, want.1));
    let entry = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
    let sorted = |s: [f32; 3]| {
        let mut l = s.map(f32::ln);
        l.sort_by(f32::total_cmp);
        l
    };
    let (sa, sb) = (sorted(got.0), sorted(want.0));
    (entry, (0..3).map(|k| (sa[k] - sb[k]).abs()).fold(0.0, f32::max))
}

#[test]
fn log_covariance_round_trips_a_gaussian() {
    let q = crate::formats::normalize_quat([0.9, 0.2, -0.3, 0.1]);
    let (s, r) = from_log_covariance(log_covariance([0.01, 0.002, 0.05], q));
    let (entry, axes) = shape_errors((s, r), ([0.01, 0.002, 0.05], q));
    assert!(entry < 1e-5 && axes < 1e-5, "{entry} {axes}");
    // A sphere has no orientation to keep; its size is kept.
    let (s, _) = from_log_covariance(log_covariance([0.3; 3], q));
    assert!(s.iter().all(|v| (v - 0.3).abs() < 1e-6), "{s:?}");
    assert_eq!(from_log_covariance([f32::NAN; 6]).0, [1.0; 3]);
}

#[test]
fn every_frame_decodes_within_the_stated_bounds_and_in_any_order() {
    let rest = rest_cloud();
    let bytes = encode(&rest, 20, 4);
    let file = Splat4d::from_bytes(Path::new("t.splat4d"), bytes.clone()).unwrap();
    assert_eq!((file.frames(), file.count(), file.header.keyframe_interval), (20, 500, 4));
    assert_eq!(file.frame_numbers(), 3..23);
    // The position step is 1/1024 of the first frame's extent (0.18 m and the wobble).
    let step = file.channels[0].step;
    assert!((step * 1024.0 - 0.184).abs() < 0.005, "{step}");
    let sequential: Vec<Cloud> = (0..20).map(|f| file.frame(f).unwrap()).collect();
    for (f, got) in sequential.iter().enumerate() {
        let want = motion(&rest, f as u32);
        got.validate().unwrap();
        for i in 0..rest.len() {
            for a in 0..3 {
                assert!((got.positions[i][a] - want.0[i][a]).abs() <= 0.5 * step + 1e-6, "frame {f}");
            }
            let (entry, axes) = shape_errors((got.scales[i], got.rotations[i]), (want.2[i], want.1[i]));
            assert!(entry <= 0.5 * LOG_COVARIANCE_STEP + 1e-4, "frame {f}: log Σ off by {entry}");
            assert!(axes <= 0.75 * LOG_COVARIANCE_STEP + 1e-4, "frame {f}: axes off by e^{axes}");
            assert!((got.opacities[i] - rest.opacities[i]).abs() <= 0.5 * OPACITY_STEP + 1e-6);
            assert!((0..3).all(|c| (got.sh_dc[i][c] - rest.sh_dc[i][c]).abs() <= 0.5 * DC_STEP + 1e-6));
            assert_eq!((got.material_ids[i], got.interior[i]), (rest.material_ids[i], rest.interior[i]));
            let alpha = &got.extras[0];
            assert_eq!(alpha.name, crate::gaussians::ALPHA_ATTRIBUTE);
            assert!((alpha.values[i] - want.4[i]).abs() <= 0.5 * ALPHA_STEP + 1e-6);
        }
        // The SH bands are the rest bands turned by the frame's rotation, as the bake's are.
        let mut turned = rest.clone();
        crate::gaussians::geometry::rotate_sh(&mut turned, &want.3);
        let sh_err = turned.sh_rest.iter().zip(&got.sh_rest).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(sh_err <= 0.01, "frame {f}: SH off by {sh_err}");
    }
    // Random access: a fresh reader, frames out of order, gives the same clouds.
    let fresh = Splat4d::from_bytes(Path::new("t.splat4d"), bytes).unwrap();
    for f in [17u32, 0, 9, 19, 4, 5] {
        assert_eq!(fresh.frame(f).unwrap(), sequential[f as usize], "frame {f}");
    }
    assert_eq!(fresh.frame_number(12).unwrap(), sequential[9]);
    let e = fresh.frame_number(23).unwrap_err().to_string();
    assert!(e.contains("t.splat4d") && e.contains("20 frames") && e.contains("3..=22"), "{e}");
    let sizes = fresh.sizes();
    let sum = sizes.header_bytes + sizes.static_bytes + sizes.frame_bytes.iter().sum::<u64>() + sizes.index_bytes;
    assert_eq!(sum, sizes.file_bytes);
}

fn refused(bytes: Vec<u8>) -> String {
    match Splat4d::from_bytes(Path::new("bad.splat4d"), bytes) {
        Ok(f) => match (0..f.frames()).try_for_each(|k| f.frame(k).map(drop)) {
            Ok(()) => String::new(),
            Err(e) => e.to_string(),
        },
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_files_are_refused_naming_the_file_and_field() {
    let good = encode(&rest_cloud(), 6, 4);
    let mut wrong_magic = good.clone();
    wrong_magic[0] = b'X';
    assert!(refused(wrong_magic).contains("magic"));
    let mut version = good.clone();
    version[8] = 3;
    let e = refused(version);
    assert!(e.contains("bad.splat4d") && e.contains("version 3"), "{e}");
    // A version 2 file claiming version 1: its log-covariance channel is not a version 1 channel.
    let mut older = good.clone();
    older[8] = 1;
    let e = refused(older);
    assert!(e.contains("channel 1") && e.contains("unknown channel id 6 in version 1"), "{e}");
    let mut flags = good.clone();
    flags[12] = 0x04;
    assert!(refused(flags).contains("required_flags"));
    // A header claiming more frames (or Gaussians) than the file holds.
    let mut frames = good.clone();
    frames[24..28].copy_from_slice(&1_000_000u32.to_le_bytes());
    assert!(refused(frames).contains("index_offset"));
    let mut count = good.clone();
    count[20..24].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = refused(count);
    assert!(e.contains("static block"), "{e}");
    // Truncated anywhere: an error, never a panic.
    for cut in [0, 5, 40, 64, 100, good.len() / 2, good.len() - 1] {
        let e = refused(good[..cut].to_vec());
        assert!(e.contains("bad.splat4d"), "cut at {cut}: {e}");
    }
    // Damaged bytes anywhere: an error or a (wrong) cloud, never a panic.
    for k in (0..good.len()).step_by(7) {
        let mut b = good.clone();
        b[k] ^= 0x5a;
        let _ = refused(b);
    }
    let e = crate::formats::read_cloud(Path::new("/nonexistent/x.splat4d")).unwrap_err();
    assert!(matches!(e, FormatError::Io { .. }));
}

#[test]
fn a_splat4d_is_sniffed_by_its_magic_and_read_as_its_first_frame() {
    let dir = tempfile::tempdir().unwrap();
    let rest = rest_cloud();
    let path = dir.path().join("bake.bin");
    std::fs::write(&path, encode(&rest, 3, 2)).unwrap();
    assert_eq!(crate::formats::sniff(&path), crate::formats::InputKind::Splats);
    let opened = crate::formats::open(&path).unwrap();
    let crate::formats::Content::Splats(cloud) = opened.content else { panic!("not splats") };
    assert_eq!(cloud.len(), 500);
    assert!(opened.warnings.iter().any(|w| w.contains("frame 3 of 3")), "{:?}", opened.warnings);
    let e = crate::formats::write_cloud(&dir.path().join("x.splat4d"), &cloud).unwrap_err();
    assert!(e.to_string().contains("[output] formats"), "{e}");
}

/// Version 1 files (rotation and log-scale channels) are still read: `fixtures/splat4d_v1` holds
/// one written by the version 1 writer from `cube.toml` and that bake's PLY frame 3.
#[test]
fn a_version_1_file_still_reads_within_its_bounds() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/splat4d_v1");
    let file = Splat4d::open(&dir.join("cube_v1.splat4d")).unwrap();
    assert_eq!((file.header.version, file.frames()), (1, 4));
    let got = file.frame_number(3).unwrap();
    let want = crate::formats::read_cloud(&dir.join("frame_0003.ply")).unwrap();
    assert_eq!(got.len(), want.len());
    let step = file.channels[0].step;
    for i in 0..want.len() {
        for a in 0..3 {
            assert!((got.positions[i][a] - want.positions[i][a]).abs() <= 0.5 * step + 1e-6);
            assert!((got.scales[i][a] / want.scales[i][a]).ln().abs() <= 1.0 / 128.0 + 1e-5);
        }
        let dot: f32 = (0..4).map(|k| got.rotations[i][k] * want.rotations[i][k]).sum();
        assert!(2.0 * dot.abs().min(1.0).acos() <= 4.0e-3, "Gaussian {i}");
    }
}
