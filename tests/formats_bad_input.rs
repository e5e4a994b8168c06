//! The bad-input corpus: malformed splat and scene files generated here, each run through the
//! real binary (`convert` for splat files, `plan` for scenes). Every one must fail with a
//! message naming the file and the problem, a non-zero exit, no panic and no output file (nor
//! a leftover temporary). Repairable values (NaN/Inf splats, zero quaternions) must convert
//! with a warning that says how many.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};

use splatbake::formats::{ply, spz};
use splatbake::gaussians::Cloud;

fn cloud(n: usize, degree: u8) -> Cloud {
    let mut c = Cloud::with_capacity(n, degree);
    let per = c.sh_rest_per_channel() * 3;
    for i in 0..n {
        let t = i as f32;
        c.positions.push([t * 0.1, -t * 0.05, 0.3]);
        c.scales.push([0.01, 0.02, 0.03]);
        c.rotations.push([1.0, 0.0, 0.0, 0.0]);
        c.opacities.push(0.7);
        c.sh_dc.push([0.1, 0.2, 0.3]);
        c.sh_rest.extend((0..per).map(|k| k as f32 * 0.01));
        c.material_ids.push(0);
        c.interior.push(false);
    }
    c
}

fn ply_bytes(c: &Cloud, encoding: ply::PlyEncoding) -> Vec<u8> {
    let mut out = Vec::new();
    ply::write_ply(&mut out, c, &ply::PlyWriteOptions { encoding, ..Default::default() }).unwrap();
    out
}

/// Splits a PLY into (header text up to and including `end_header\n`, body).
fn split_ply(bytes: &[u8]) -> (String, Vec<u8>) {
    let marker = b"end_header\n";
    let at = bytes.windows(marker.len()).position(|w| w == marker).unwrap() + marker.len();
    (String::from_utf8(bytes[..at].to_vec()).unwrap(), bytes[at..].to_vec())
}

fn with_header(bytes: &[u8], edit: impl Fn(&str) -> String) -> Vec<u8> {
    let (head, body) = split_ply(bytes);
    let mut out = edit(&head).into_bytes();
    out.extend_from_slice(&body);
    out
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn spz_bytes(c: &Cloud, version: u32) -> Vec<u8> {
    let mut out = Vec::new();
    spz::write_spz(&mut out, c, &spz::SpzWriteOptions { version, ..Default::default() }).unwrap();
    out
}

fn gunzip(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(bytes), &mut out).unwrap();
    out
}

/// One malformed file and a word its error message must contain.
struct Case {
    name: &'static str,
    bytes: Vec<u8>,
    expect: &'static str,
}

fn splat_cases() -> Vec<Case> {
    let base = cloud(4, 1);
    let le = ply_bytes(&base, ply::PlyEncoding::BinaryLittleEndian);
    let be = ply_bytes(&base, ply::PlyEncoding::BinaryBigEndian);
    let ascii = ply_bytes(&cloud(3, 0), ply::PlyEncoding::Ascii);
    let (ascii_head, ascii_body) = split_ply(&ascii);
    let ascii_rows: Vec<&str> = std::str::from_utf8(&ascii_body).unwrap().lines().collect();
    let v3 = gunzip(&spz_bytes(&base, 3));
    let v4 = spz_bytes(&base, 4);
    let cases = vec![
        Case { name: "truncated.ply", bytes: le[..le.len() - 10].to_vec(), expect: "truncated" },
        Case { name: "truncated_be.ply", bytes: be[..be.len() - 3].to_vec(), expect: "truncated" },
        Case {
            name: "count_1e12.ply",
            bytes: with_header(&le, |h| h.replace("element vertex 4", "element vertex 1000000000000")),
            expect: "1000000000000",
        },
        Case {
            name: "count_negative.ply",
            bytes: with_header(&le, |h| h.replace("element vertex 4", "element vertex -5")),
            expect: "header",
        },
        Case { name: "no_end_header.ply", bytes: split_ply(&le).0.replace("end_header\n", "").into_bytes(), expect: "end_header" },
        Case { name: "empty.ply", bytes: Vec::new(), expect: "end_header" },
        Case { name: "not_a_ply.ply", bytes: b"hello world\nend_header\n".to_vec(), expect: "header" },
        Case {
            name: "unknown_encoding.ply",
            bytes: with_header(&le, |h| h.replace("binary_little_endian", "binary_middle_endian")),
            expect: "header",
        },
        Case {
            name: "list_property.ply",
            bytes: with_header(&le, |h| h.replace("property float x\n", "property list uchar int x\n")),
            expect: "list",
        },
        Case {
            name: "missing_opacity.ply",
            bytes: with_header(&le, |h| h.replace("property float opacity\n", "property float opacity_typo\n")),
            expect: "opacity",
        },
        Case {
            name: "bad_f_rest_count.ply",
            bytes: with_header(&le, |h| h.replace("property float f_rest_8\n", "property float f_extra\n")),
            expect: "f_rest",
        },
        Case {
            name: "duplicate_property.ply",
            bytes: with_header(&le, |h| h.replace("property float y\n", "property float x\n")),
            expect: "property `y`",
        },
        Case {
            name: "unknown_type.ply",
            bytes: with_header(&le, |h| h.replace("property float z\n", "property float128 z\n")),
            expect: "header",
        },
        Case {
            name: "no_vertex_element.ply",
            bytes: with_header(&le, |h| h.replace("element vertex", "element face")),
            expect: "vertex",
        },
        Case {
            name: "ascii_short_row.ply",
            bytes: format!("{ascii_head}{}\n1 2 3\n{}\n", ascii_rows[0], ascii_rows[2]).into_bytes(),
            expect: "vertex",
        },
        Case {
            name: "ascii_not_a_number.ply",
            bytes: format!("{ascii_head}{}\n{}\n{}\n", ascii_rows[0], ascii_rows[1].replacen('0', "zero", 1), ascii_rows[2])
                .into_bytes(),
            expect: "vertex",
        },
        Case {
            name: "ascii_missing_rows.ply",
            bytes: format!("{ascii_head}{}\n", ascii_rows[0]).into_bytes(),
            expect: "vertex",
        },
        Case {
            name: "negative_material.ply",
            bytes: {
                let (h, _) = split_ply(&ascii);
                let h = h.replace("property float rot_3\n", "property float rot_3\nproperty float material_id\n");
                let rows: Vec<String> = ascii_rows.iter().map(|r| format!("{r} -1")).collect();
                format!("{h}{}\n", rows.join("\n")).into_bytes()
            },
            expect: "material_id",
        },
        Case {
            name: "compressed_too_few_chunks.ply",
            bytes: b"ply\nformat binary_little_endian 1.0\nelement chunk 1\nproperty float min_x\nelement vertex 300\n\
                     property uint packed_position\nproperty uint packed_rotation\nproperty uint packed_scale\n\
                     property uint packed_color\nend_header\n"
                .iter()
                .copied()
                .chain(std::iter::repeat_n(0u8, 4 + 300 * 16))
                .collect(),
            expect: "chunk",
        },
        Case {
            name: "compressed_no_chunk.ply",
            bytes: b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty uint packed_position\n\
                     property uint packed_rotation\nproperty uint packed_scale\nproperty uint packed_color\nend_header\n"
                .iter()
                .copied()
                .chain(std::iter::repeat_n(0u8, 16))
                .collect(),
            expect: "chunk",
        },
        Case { name: "bad_gzip.spz", bytes: vec![0x1f, 0x8b, 8, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9], expect: "gzip" },
        Case {
            name: "truncated_gzip.spz",
            bytes: {
                let g = spz_bytes(&cloud(200, 2), 3);
                g[..g.len() / 2].to_vec()
            },
            expect: "gzip",
        },
        Case {
            name: "bad_magic.spz",
            bytes: gzip(&[b"XXXX".as_slice(), &v3[4..]].concat()),
            expect: "magic",
        },
        Case {
            name: "bad_magic_raw.spz",
            bytes: [b"NGSQ".as_slice(), &v3[4..]].concat(),
            expect: "magic",
        },
        Case {
            name: "version_9.spz",
            bytes: [&v3[..4], &9u32.to_le_bytes(), &v3[8..]].concat(),
            expect: "version",
        },
        Case { name: "sh_degree_7.spz", bytes: gzip(&[&v3[..12], &[7u8], &v3[13..]].concat()), expect: "sh_degree" },
        Case {
            name: "raw_count_too_big.spz",
            bytes: [&v3[..8], &4_000_000_000u32.to_le_bytes(), &v3[12..]].concat(),
            expect: "payload",
        },
        Case {
            name: "gzip_bomb_count.spz",
            bytes: gzip(&[&v3[..8], &4_000_000_000u32.to_le_bytes(), &v3[12..]].concat()),
            expect: "count",
        },
        Case { name: "v4_stream_count.spz", bytes: [&v4[..15], &[3u8], &v4[16..]].concat(), expect: "stream count" },
        Case {
            name: "v4_toc_past_end.spz",
            bytes: [&v4[..16], &1_000_000u32.to_le_bytes(), &v4[20..]].concat(),
            expect: "toc",
        },
        Case {
            name: "v4_size_mismatch.spz",
            bytes: {
                let mut b = v4.clone();
                b[32 + 8..32 + 16].copy_from_slice(&999u64.to_le_bytes());
                b
            },
            expect: "stream 0",
        },
        Case {
            name: "v4_corrupt_zstd.spz",
            bytes: {
                let mut b = v4.clone();
                let start = 32 + 6 * 16;
                for x in &mut b[start..start + 8] {
                    *x = 0xAB;
                }
                b
            },
            expect: "zstd",
        },
        Case { name: "v4_truncated.spz", bytes: v4[..v4.len() - 5].to_vec(), expect: "stream" },
        Case { name: "tiny.spz", bytes: b"NGSP".to_vec(), expect: "header" },
        Case { name: "size_33.splat", bytes: vec![0u8; 33], expect: "multiple of 32" },
        Case { name: "size_31.splat", bytes: vec![7u8; 31], expect: "multiple of 32" },
        Case { name: "points.xyz", bytes: b"0 0 0\n1 1 1\n".to_vec(), expect: "unknown splat format" },
        Case { name: "noextension", bytes: vec![1, 2, 3], expect: "unknown splat format" },
    ];
    cases
}

fn scene_cases() -> Vec<Case> {
    let good = "[[materials]]\nname = \"jelly\"\nmodel = \"fixed_corotated\"\nE = 1e5\nnu = 0.3\nrho = 1000\n\n\
                [[objects]]\nname = \"a\"\nshape = { kind = \"sphere\", radius = 0.1 }\nmaterial = \"jelly\"\n";
    vec![
        Case {
            name: "bad_syntax.toml",
            bytes: good.replace("name = \"a\"", "name = \"a").into_bytes(),
            expect: "bad_syntax",
        },
        Case {
            name: "unknown_key.toml",
            bytes: good.replace("rho = 1000", "rho = 1000\nstiffness = 3").into_bytes(),
            expect: "stiffness",
        },
        Case { name: "wrong_type.toml", bytes: good.replace("E = 1e5", "E = \"soft\"").into_bytes(), expect: "E" },
        Case {
            name: "unknown_material.toml",
            bytes: good.replace("material = \"jelly\"", "material = \"steel\"").into_bytes(),
            expect: "steel",
        },
        Case { name: "bad_poisson.toml", bytes: good.replace("nu = 0.3", "nu = 0.7").into_bytes(), expect: "nu" },
    ]
}

fn leftovers(dir: &Path, keep: &[PathBuf]) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| !keep.contains(p))
        .map(|p| p.display().to_string())
        .collect()
}

#[test]
fn every_malformed_splat_file_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = tempfile::tempdir().unwrap();
    let cases = splat_cases();
    assert!(cases.len() >= 30, "corpus has {} splat cases", cases.len());
    let mut failures = Vec::new();
    for case in &cases {
        let input = dir.path().join(case.name);
        std::fs::write(&input, &case.bytes).unwrap();
        for out_name in ["out.ply", "out.spz"] {
            let output = out_dir.path().join(out_name);
            let run =
                common::splatbake().args(["--progress", "none", "convert"]).arg(&input).arg("-o").arg(&output).output();
            let run = run.unwrap();
            let stderr = String::from_utf8_lossy(&run.stderr);
            let ok = !run.status.success()
                && run.status.code() == Some(1)
                && stderr.contains(case.name)
                && stderr.to_lowercase().contains(&case.expect.to_lowercase())
                && !stderr.contains("panicked")
                && leftovers(out_dir.path(), &[]).is_empty();
            if !ok {
                failures.push(format!("{} -> {out_name}: status {:?}, stderr: {stderr}", case.name, run.status.code()));
            }
        }
        // `inspect` reads through the same code; it must fail the same way.
        let run = common::splatbake().arg("inspect").arg(&input).output().unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        if run.status.success() || stderr.contains("panicked") || !stderr.contains(case.name) {
            failures.push(format!("inspect {}: status {:?}, stderr: {stderr}", case.name, run.status.code()));
        }
    }
    assert!(failures.is_empty(), "{} failures:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn missing_input_and_unknown_output_fail_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nowhere.ply");
    let out = dir.path().join("out.ply");
    let run = common::splatbake().arg("convert").arg(&missing).arg("-o").arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("nowhere.ply") && !stderr.contains("panicked"), "{stderr}");
    assert!(!out.exists());
    // A good input to an unknown output format.
    let good = dir.path().join("good.ply");
    std::fs::write(&good, ply_bytes(&cloud(5, 0), ply::PlyEncoding::BinaryLittleEndian)).unwrap();
    let bad_out = dir.path().join("out.xyz");
    let run = common::splatbake().arg("convert").arg(&good).arg("-o").arg(&bad_out).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("out.xyz") && stderr.contains("unknown splat format"), "{stderr}");
    assert_eq!(leftovers(dir.path(), std::slice::from_ref(&good)), Vec::<String>::new());
    // Into a folder that does not exist.
    let run =
        common::splatbake().arg("convert").arg(&good).arg("-o").arg(dir.path().join("no/such/dir/o.ply")).output();
    let run = run.unwrap();
    assert_eq!(run.status.code(), Some(1));
    assert!(!String::from_utf8_lossy(&run.stderr).contains("panicked"));
}

#[test]
fn repairable_values_convert_with_a_counted_warning() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = cloud(6, 1);
    c.opacities[1] = f32::NAN;
    c.positions[2][0] = f32::INFINITY;
    c.rotations[3] = [0.0; 4];
    c.rotations[4] = [0.0; 4];
    let input = dir.path().join("repairable.ply");
    std::fs::write(&input, ply_bytes(&c, ply::PlyEncoding::BinaryLittleEndian)).unwrap();
    let out = dir.path().join("fixed.ply");
    let run = common::splatbake().arg("convert").arg(&input).arg("-o").arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(
        stderr.contains("repairable.ply") && stderr.contains("dropped 2") && stderr.contains("2 zero quaternions"),
        "{stderr}"
    );
    let back = splatbake::formats::read_cloud(&out).unwrap();
    assert_eq!(back.len(), 4);
    assert!(back.rotations.iter().all(|q| q[0] == 1.0));
    // inspect reports them instead of repairing.
    let run = common::splatbake().args(["inspect", "--json"]).arg(&input).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!((v["count"].as_u64(), v["nan"].as_u64(), v["inf"].as_u64()), (Some(6), Some(1), Some(1)));
    assert_eq!(v["zero_quaternions"].as_u64(), Some(2));
}

#[test]
fn malformed_scene_files_fail_with_located_errors() {
    let dir = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for case in scene_cases() {
        let input = dir.path().join(case.name);
        std::fs::write(&input, &case.bytes).unwrap();
        let run = common::splatbake().arg("plan").arg(&input).output().unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        let ok = run.status.code() == Some(1)
            && stderr.contains(case.name)
            && stderr.contains(case.expect)
            && !stderr.contains("panicked");
        if !ok {
            failures.push(format!("{}: status {:?}, stderr: {stderr}", case.name, run.status.code()));
        }
    }
    let missing = dir.path().join("absent.toml");
    let run = common::splatbake().arg("plan").arg(&missing).output().unwrap();
    if run.status.code() != Some(1) || !String::from_utf8_lossy(&run.stderr).contains("absent.toml") {
        failures.push("missing scene file".into());
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Random corruption (flipped bytes, truncation, spliced headers) of valid files of every
/// format must give `Ok` or `Err`, never a panic or a huge allocation.
#[test]
fn random_corruption_never_panics() {
    let real = common::real_fixtures().join("splats");
    let compressed = std::fs::read(real.join("guitar.compressed.ply")).unwrap();
    let base = cloud(40, 2);
    let seeds: Vec<(&str, Vec<u8>)> = vec![
        ("a.ply", ply_bytes(&base, ply::PlyEncoding::BinaryLittleEndian)),
        ("b.ply", ply_bytes(&base, ply::PlyEncoding::BinaryBigEndian)),
        ("c.ply", ply_bytes(&cloud(5, 1), ply::PlyEncoding::Ascii)),
        ("d.ply", compressed[..20_000.min(compressed.len())].to_vec()),
        ("e.spz", spz_bytes(&base, 3)),
        ("f.spz", gunzip(&spz_bytes(&base, 2))),
        ("g.spz", spz_bytes(&base, 4)),
    ];
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let dir = tempfile::tempdir().unwrap();
    let mut outcomes = [0usize; 2];
    for (name, bytes) in &seeds {
        let path = dir.path().join(name);
        for _ in 0..100 {
            let mut b = bytes.clone();
            match next() % 3 {
                0 => {
                    for _ in 0..1 + next() % 8 {
                        let i = (next() as usize) % b.len();
                        b[i] = next() as u8;
                    }
                }
                1 => b.truncate((next() as usize) % b.len()),
                _ => {
                    // Corrupt within the first 64 bytes, where headers and counts live.
                    let i = (next() as usize) % b.len().min(64);
                    b[i] = b[i].wrapping_add(1 + (next() % 9) as u8);
                }
            }
            std::fs::write(&path, &b).unwrap();
            outcomes[splatbake::formats::read_cloud_unrepaired(&path).is_ok() as usize] += 1;
        }
    }
    // Both outcomes occur: corruption in value bytes still reads, in structure it errors.
    assert!(outcomes[0] > 0 && outcomes[1] > 0, "{outcomes:?}");
}

/// Data after the declared elements (a second header glued on, as concatenating tools leave
/// it) is not silence: the read warns with the byte count, and the declared Gaussians convert.
#[test]
fn trailing_data_after_the_elements_is_a_counted_warning() {
    let dir = tempfile::tempdir().unwrap();
    let first = ply_bytes(&cloud(3, 0), ply::PlyEncoding::BinaryLittleEndian);
    let second = ply_bytes(&cloud(2, 0), ply::PlyEncoding::BinaryLittleEndian);
    let input = dir.path().join("glued.ply");
    std::fs::write(&input, [first.as_slice(), second.as_slice()].concat()).unwrap();
    let out = dir.path().join("out.ply");
    let run = common::splatbake().args(["--progress", "none", "convert"]).arg(&input).arg("-o").arg(&out).output();
    let run = run.unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let expected = format!("{} bytes of trailing data", second.len());
    assert!(stderr.contains("glued.ply") && stderr.contains(&expected), "{stderr}");
    assert_eq!(splatbake::formats::read_cloud(&out).unwrap().len(), 3);
    // A file that ends where its header says warns about nothing.
    std::fs::write(&input, &first).unwrap();
    let run = common::splatbake().args(["--progress", "none", "convert"]).arg(&input).arg("-o").arg(&out).output();
    assert!(!String::from_utf8_lossy(&run.unwrap().stderr).contains("trailing"));
}
