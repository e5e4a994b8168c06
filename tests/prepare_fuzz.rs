//! Mutation fuzzing of the mesh importers on real files: byte flips, digit changes inside the
//! JSON (indices, counts, component types), truncations and inserted bytes. Every load must end
//! as a mesh or as an error naming the file: 0 panics, 0 time-outs. A sample also goes through
//! the binary, which must exit 1 with no output left behind.

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::time::{Duration, Instant};

use splatbake::formats::mesh::load_mesh;

/// Longest a single mutated load may take (the real files load in milliseconds).
const TIME_LIMIT: Duration = Duration::from_secs(3);

struct Rng(u64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % n.max(1) as u64) as usize
    }
}

/// One mutation of `clean`: four kinds, chosen by `trial`.
fn mutate(clean: &[u8], rng: &mut Rng, trial: usize) -> Vec<u8> {
    let mut bytes = clean.to_vec();
    match trial % 4 {
        0 => {
            for _ in 0..1 + rng.below(4) {
                let at = rng.below(bytes.len());
                bytes[at] ^= 1 << rng.below(8);
            }
        }
        1 => {
            // Digits are where the JSON's indices, counts, offsets and enums are.
            let digits: Vec<usize> = (0..bytes.len()).filter(|&i| bytes[i].is_ascii_digit()).collect();
            for _ in 0..1 + rng.below(3) {
                if let Some(&at) = digits.get(rng.below(digits.len())) {
                    bytes[at] = b'0' + rng.below(10) as u8;
                }
            }
        }
        2 => bytes.truncate(rng.below(clean.len())),
        _ => {
            let at = rng.below(bytes.len());
            let n = 1 + rng.below(8);
            let insert: Vec<u8> = (0..n).map(|_| rng.below(256) as u8).collect();
            bytes.splice(at..at, insert);
        }
    }
    bytes
}

/// Runs `trials` mutations of `original` (written as `target`, with its sibling files already in
/// place) through the library; returns how many loads succeeded.
fn fuzz_file(original: &Path, target: &Path, trials: usize, seed: u64) -> usize {
    let clean = std::fs::read(original).unwrap();
    // SPLATBAKE_FUZZ_SEED explores other mutations locally; CI runs the fixed ones.
    let extra: u64 = std::env::var("SPLATBAKE_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(0);
    let mut rng = Rng((seed ^ extra.wrapping_mul(0x9e37_79b9_7f4a_7c15)) | 1);
    let mut ok = 0;
    for trial in 0..trials {
        let bytes = mutate(&clean, &mut rng, trial);
        std::fs::write(target, &bytes).unwrap();
        let start = Instant::now();
        let result = catch_unwind(AssertUnwindSafe(|| load_mesh(target)));
        let took = start.elapsed();
        let keep = || {
            let kept = target.with_extension(format!("panic{trial}"));
            std::fs::write(&kept, &bytes).unwrap();
            kept
        };
        match result {
            Err(_) => panic!(
                "{} trial {trial}: the importer panicked (input kept as {})",
                original.display(),
                keep().display()
            ),
            Ok(Ok(_)) => ok += 1,
            Ok(Err(e)) => {
                let name = target.file_name().unwrap().to_string_lossy().into_owned();
                assert!(
                    e.to_string().contains(&name),
                    "{} trial {trial}: error does not name the file: {e}",
                    original.display()
                );
            }
        }
        assert!(
            took < TIME_LIMIT,
            "{} trial {trial}: took {took:?} (input kept as {})",
            original.display(),
            keep().display()
        );
    }
    ok
}

use common::real_fixture as fixture;

/// Copies a folder's files (a `.gltf` and its buffers/images) into `dir`.
fn copy_dir(from: &Path, dir: &Path) {
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
    }
}

#[test]
fn mutated_real_gltf_and_glb_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let mut cases = 0;
    for (k, (name, trials)) in
        [("BoxTextured.glb", 1400), ("BoxVertexColors.glb", 1000), ("Fox.glb", 150), ("low-poly-tree.glb", 100)]
            .into_iter()
            .enumerate()
    {
        fuzz_file(&fixture(&format!("gltf/{name}")), &dir.path().join(format!("m{k}.glb")), trials, 7 + k as u64);
        cases += trials;
    }
    // External buffers and images: mutate the JSON and the .bin beside it.
    for (folder, gltf, bin) in [
        ("BoxTextured-external", "BoxTextured.gltf", "BoxTextured0.bin"),
        ("TextureTransformTest", "TextureTransformTest.gltf", "TextureTransformTest.bin"),
    ] {
        let sub = dir.path().join(folder);
        std::fs::create_dir(&sub).unwrap();
        copy_dir(&fixture(&format!("gltf/{folder}")), &sub);
        let original = fixture(&format!("gltf/{folder}/{gltf}"));
        fuzz_file(&original, &sub.join(gltf), 1000, 11);
        std::fs::copy(&original, sub.join(gltf)).unwrap();
        fuzz_file(&fixture(&format!("gltf/{folder}/{bin}")), &sub.join(bin), 300, 13);
        cases += 1300;
    }
    assert!(cases >= 5000);
}

/// The re-encoded variants (meshopt streams, quantized accessors, sparse and morph data) are new
/// readers of untrusted bytes too.
#[test]
fn mutated_meshopt_and_quantized_files_never_panic() {
    let Some(tool) = common::gltf_transform() else { return };
    let dir = tempfile::tempdir().unwrap();
    for (k, (input, step)) in [("BoxTextured.glb", "meshopt"), ("Fox.glb", "meshopt"), ("BoxTextured.glb", "quantize")]
        .into_iter()
        .enumerate()
    {
        let encoded = dir.path().join(format!("e{k}.glb"));
        let out = std::process::Command::new(&tool)
            .arg(step)
            .arg(fixture(&format!("gltf/{input}")))
            .arg(&encoded)
            .output()
            .unwrap();
        assert!(out.status.success(), "gltf-transform {step}: {}", String::from_utf8_lossy(&out.stderr));
        let ok = fuzz_file(&encoded, &dir.path().join(format!("m{k}.glb")), 600, 17 + k as u64);
        assert!(ok > 0, "{input} {step}: no mutation loaded at all; the clean file should be close to many");
    }
}

/// Through the binary: a mutated file that fails exits 1, names the file and leaves no output.
#[test]
fn convert_on_mutated_files_fails_cleanly_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let clean = std::fs::read(fixture("gltf/BoxTextured.glb")).unwrap();
    let mut rng = Rng(99);
    let mut failures = 0;
    for trial in 0..40 {
        let input = dir.path().join("mutated.glb");
        std::fs::write(&input, mutate(&clean, &mut rng, trial)).unwrap();
        let out = dir.path().join("out.ply");
        let o = common::splatbake()
            .args(["--progress", "none", "convert"])
            .arg(&input)
            .arg("-o")
            .arg(&out)
            .args(["--spacing", "0.05"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "trial {trial}: {err}");
        if o.status.success() {
            assert!(out.is_file());
            std::fs::remove_file(&out).unwrap();
        } else {
            failures += 1;
            assert_eq!(o.status.code(), Some(1), "trial {trial}: {err}");
            assert!(err.contains("mutated.glb"), "trial {trial}: {err}");
            assert!(!out.exists(), "trial {trial}: partial output left");
        }
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert!(left.len() <= 1, "trial {trial}: files left behind: {left:?}");
    }
    assert!(failures > 10, "most mutations should fail: {failures}");
}
