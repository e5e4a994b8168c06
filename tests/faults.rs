//! Faults a real bake meets, on the real binary: a full disk at a random byte (a small tmpfs), a
//! SIGKILL at a random moment, a read-only folder, a second writer in a busy folder. After each,
//! what is left is complete or absent, never partial, and `--resume` gives the clean bake's
//! caches. The "random" points come from a seeded RNG whose seed is printed
//! (`SPLATBAKE_FAULT_SEED` replays one).
//!
//! tmpfs needs root (CI runs as root). Without it these tests skip with a message, unless
//! `SPLATBAKE_TEST_CLIENTS=1`, where they fail.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use splatbake::scene::{load_scene, OutputFormat};

type Rng64 = rand_pcg::Pcg64Mcg;

fn seeded(test: &str) -> Rng64 {
    let seed = std::env::var("SPLATBAKE_FAULT_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(1)
    });
    eprintln!("{test}: fault seed {seed} (replay with SPLATBAKE_FAULT_SEED={seed})");
    Rng64::seed_from_u64(seed)
}

/// How many random faults a test tries: `default`, or `SPLATBAKE_FAULT_TRIES` for a longer hunt.
fn tries(default: usize) -> usize {
    std::env::var("SPLATBAKE_FAULT_TRIES").ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// A tmpfs of a given size at a folder of its own, unmounted on drop.
struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    /// Mounts one of `bytes`; `None` (skip) when this user cannot mount and clients are not
    /// required.
    fn mount(bytes: u64) -> Option<Tmpfs> {
        let dir = tempfile::Builder::new().prefix("splatbake-fault-").tempdir().unwrap();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(dir.path())
            .output()
            .unwrap();
        if !o.status.success() {
            let why = String::from_utf8_lossy(&o.stderr).into_owned();
            if std::env::var("SPLATBAKE_TEST_CLIENTS").is_ok_and(|v| v == "1") {
                panic!("cannot mount a tmpfs (CI runs as root): {why}");
            }
            eprintln!("skipping: cannot mount a tmpfs (needs root): {why}");
            return None;
        }
        Some(Tmpfs { dir })
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    fn remount(&self, options: &str) {
        let o = Command::new("mount").args(["-o", &format!("remount,{options}")]).arg(self.path()).output().unwrap();
        assert!(o.status.success(), "remount {options}: {}", String::from_utf8_lossy(&o.stderr));
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        // Lazy: a child still holding a file open must not leave the mount behind.
        let _ = Command::new("umount").arg("-l").arg(self.dir.path()).status();
    }
}

/// The fault scene: the jelly fixture small and short, lit, with a small camera, writing every
/// cache (USD where usd-core is installed).
fn fault_scene(dir: &Path) -> PathBuf {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let mut scene = load_scene(&fixtures.join("jelly.toml")).unwrap();
    scene.simulation.frames = 4;
    scene.simulation.dx = Some(0.03);
    common::light_the_jelly(&mut scene, 64, 36);
    scene.output.formats = vec![
        OutputFormat::Ply,
        OutputFormat::Spz,
        OutputFormat::Sog,
        OutputFormat::Mcap,
        OutputFormat::Splat4d,
        OutputFormat::Vdb,
        OutputFormat::Png,
        OutputFormat::Exr,
    ];
    if python().is_some() {
        scene.output.formats.push(OutputFormat::Usd);
    }
    let path = dir.join("fault_scene.toml");
    std::fs::write(&path, toml::to_string(&scene).unwrap()).unwrap();
    path
}

fn python() -> Option<PathBuf> {
    static PY: OnceLock<Option<PathBuf>> = OnceLock::new();
    PY.get_or_init(|| common::python_with(&["pxr"])).clone()
}

fn bake_cmd(scene: &Path, out: &Path, resume: bool) -> Command {
    let mut c = common::splatbake();
    c.args(["--progress", "none", "bake"]).arg(scene).arg("-o").arg(out);
    if let Some(p) = python() {
        c.arg("--python").arg(p);
    }
    if resume {
        c.arg("--resume");
    }
    c.stdin(Stdio::null());
    c
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The clean bake every fault is compared with: its files by path, and its wall time.
struct Clean {
    _dir: tempfile::TempDir,
    scene: PathBuf,
    files: BTreeMap<String, Vec<u8>>,
    wall: Duration,
    bytes: u64,
    /// The most disk the bake used at once (its files, every frame's state, the USD staging),
    /// measured on a tmpfs; the caches' total where tmpfs cannot be mounted.
    peak_disk: u64,
}

/// Bytes in use on the file system at `dir` (`statvfs`).
fn used_bytes(dir: &Path) -> u64 {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).unwrap();
    // SAFETY: statvfs into a zeroed struct, with a NUL-terminated path.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return 0;
    }
    (st.f_blocks - st.f_bfree) as u64 * st.f_frsize as u64
}

fn clean() -> &'static Clean {
    static CLEAN: OnceLock<Clean> = OnceLock::new();
    CLEAN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let scene = fault_scene(dir.path());
        let disk = Tmpfs::mount(1 << 30);
        let out = disk.as_ref().map_or(dir.path(), |d| d.path()).join("clean");
        let t = Instant::now();
        let mut child = bake_cmd(&scene, &out, false).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
        let mut peak_disk = 0;
        while child.try_wait().unwrap().is_none() {
            peak_disk = peak_disk.max(disk.as_ref().map_or(0, |d| used_bytes(d.path())));
            std::thread::sleep(Duration::from_micros(200));
        }
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let wall = t.elapsed();
        let files = files_of(&out);
        let bytes = files.values().map(|b| b.len() as u64).sum();
        let peak_disk = peak_disk.max(bytes);
        eprintln!(
            "clean bake: {} files, {bytes} bytes (at most {peak_disk} on disk at once) in {:.1} s",
            files.len(),
            wall.as_secs_f64()
        );
        Clean { _dir: dir, scene, files, wall, bytes, peak_disk }
    })
}

/// Every file below `dir` by relative path (the state folder included).
fn files_of(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap_or_default());
            }
        }
    }
    out
}

/// Files whose bytes differ from run to run by nature: wall times (report, plots) and the MCAP's
/// diagnostics channel, which are compared otherwise.
fn timed_file(rel: &str) -> bool {
    matches!(rel, "report.json" | "report.txt" | "energy.png" | "momentum.png" | "bake.mcap")
}

/// What a fault left in `out` is complete or absent: every cache file equal to the clean bake's,
/// the state folder's files whole (they decode on `--resume`), and no temporaries — except after
/// a SIGKILL (`killed`), which runs no clean-up: its hidden temporaries never carry a cache's
/// name and the next run removes them.
fn assert_nothing_partial(out: &Path, clean: &Clean, what: &str, killed: bool) {
    for (rel, bytes) in files_of(out) {
        let name = rel.rsplit('/').next().unwrap_or(&rel);
        let temporary = name.starts_with('.') && (name.ends_with(".tmp") || name.ends_with(".tmp.usdc"));
        let staging = rel.contains(".usd-staging.");
        if killed && (temporary || staging) {
            continue;
        }
        assert!(!temporary, "{what}: temporary left: {rel}");
        assert!(!staging, "{what}: USD staging left: {rel}");
        if rel.starts_with(".splatbake/") {
            continue;
        }
        if timed_file(&rel) {
            if rel == "report.json" {
                serde_json::from_slice::<serde_json::Value>(&bytes)
                    .unwrap_or_else(|e| panic!("{what}: report.json is partial: {e}"));
            }
            if rel == "bake.mcap" {
                assert_eq!(mcap_messages(&bytes), mcap_messages(&clean.files["bake.mcap"]), "{what}: bake.mcap");
            }
            continue;
        }
        let Some(expected) = clean.files.get(&rel) else { panic!("{what}: {rel} is not a file of the clean bake") };
        assert!(
            bytes == *expected,
            "{what}: {rel} is partial or differs ({} of {} bytes)",
            bytes.len(),
            expected.len()
        );
    }
}

/// A finished bake's caches equal the clean bake's: report.json's SHA-256 list (the MCAP by its
/// messages) and every file.
fn assert_equals_clean(out: &Path, clean: &Clean, what: &str) {
    let sums = |files: &BTreeMap<String, Vec<u8>>| -> Vec<(String, String)> {
        let report: serde_json::Value = serde_json::from_slice(&files["report.json"]).unwrap();
        report["caches"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["path"] != "bake.mcap")
            .map(|c| (c["path"].as_str().unwrap().to_string(), c["sha256"].as_str().unwrap().to_string()))
            .collect()
    };
    let got = files_of(out);
    assert!(got.contains_key("report.json"), "{what}: no report.json");
    assert_eq!(sums(&got), sums(&clean.files), "{what}: cache hashes differ from the clean bake's");
    assert_nothing_partial(out, clean, what, false);
    let names = |f: &BTreeMap<String, Vec<u8>>| f.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&got), names(&clean.files), "{what}: other files than the clean bake's");
}

fn mcap_messages(bytes: &[u8]) -> Vec<(String, u64, Vec<u8>)> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic != "/diagnostics")
        .map(|m| (m.channel.topic.clone(), m.log_time, m.data.into_owned()))
        .collect()
}

/// A full disk at a random byte of the bake (every writer meets it somewhere across the tries):
/// the bake says so and fails, leaves nothing partial, and resumes once space is freed to the
/// clean bake's caches.
#[test]
fn a_full_disk_mid_bake_fails_clearly_and_resumes_to_the_clean_caches() {
    let clean = clean();
    let mut rng = seeded("full disk");
    let mut failed = 0;
    let n = tries(5);
    for attempt in 0..n {
        // One size in each of n equal slices of the bake's peak disk use, so every run meets a
        // full disk early (states, first frames), midway and late (MCAP, USD, report).
        let (lo, hi) = (32 * 1024, clean.peak_disk);
        let slice = (hi - lo) / n as u64;
        let size = lo + slice * attempt as u64 + rng.random_range(0..slice.max(1));
        let Some(fs) = Tmpfs::mount(size) else { return };
        let out = fs.path().join("out");
        let o = bake_cmd(&clean.scene, &out, false).output().unwrap();
        let what = format!("full disk at {size} bytes (try {attempt})");
        if o.status.success() {
            assert_equals_clean(&out, clean, &what);
            continue;
        }
        failed += 1;
        let err = stderr(&o);
        eprintln!("{what}: {}", err.lines().last().unwrap_or_default());
        assert!(err.contains("No space left on device"), "{what}: {err}");
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert_nothing_partial(&out, clean, &what, false);
        fs.remount(&format!("size={}", clean.bytes * 4 + (64 << 20)));
        let o = bake_cmd(&clean.scene, &out, true).output().unwrap();
        assert!(o.status.success(), "{what}: resume: {}", stderr(&o));
        assert_equals_clean(&out, clean, &what);
    }
    assert!(failed > 0, "no try filled the disk");
}

/// SIGKILL (of the bake and its USD bridge: the whole process group) at random moments; each
/// time what is left is whole, and `--resume` takes over the dead bake's lock and finishes with
/// the clean bake's caches.
#[test]
fn a_bake_killed_at_random_resumes_to_the_clean_caches() {
    use std::os::unix::process::CommandExt;
    let clean = clean();
    let mut rng = seeded("sigkill");
    let dir = tempfile::tempdir().unwrap();
    for attempt in 0..tries(3) {
        let out = dir.path().join(format!("killed{attempt}"));
        let at = Duration::from_secs_f64(rng.random_range(0.05..1.0) * clean.wall.as_secs_f64());
        let mut cmd = bake_cmd(&clean.scene, &out, false);
        let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::null()).process_group(0).spawn().unwrap();
        std::thread::sleep(at);
        // SAFETY: kill(2) on the child's own process group.
        unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
        child.wait().unwrap();
        let what = format!("SIGKILL after {:.2} s (try {attempt})", at.as_secs_f64());
        assert_nothing_partial(&out, clean, &what, true);
        let stale = out.join(".splatbake/lock").exists();
        let o = bake_cmd(&clean.scene, &out, true).output().unwrap();
        assert!(o.status.success(), "{what}: resume: {}", stderr(&o));
        assert_equals_clean(&out, clean, &what);
        if stale {
            let report: serde_json::Value =
                serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
            let notes = report["notes"].to_string();
            assert!(notes.contains("took over the lock"), "{what}: {notes}");
        }
    }
}

/// A read-only output folder (or one inside a read-only folder) is refused at once, naming it.
#[test]
fn a_read_only_folder_is_refused_at_once() {
    let clean = clean();
    let Some(fs) = Tmpfs::mount(1 << 20) else { return };
    std::fs::create_dir(fs.path().join("existing")).unwrap();
    fs.remount("ro");
    for out in [fs.path().join("existing"), fs.path().join("new/deeper")] {
        let t = Instant::now();
        let o = bake_cmd(&clean.scene, &out, false).output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(t.elapsed() < Duration::from_secs(20), "took {:?}", t.elapsed());
        assert!(err.contains(&out.display().to_string()) && err.contains("Read-only file system"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(files_of(fs.path()).is_empty(), "something was written");
}

/// A second bake (or a --resume) into a folder a bake is writing is refused naming the lock and
/// its holder; the first finishes with the clean bake's caches.
#[test]
fn a_second_bake_into_a_busy_folder_is_refused_and_the_first_finishes() {
    let clean = clean();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("busy");
    let first = bake_cmd(&clean.scene, &out, false).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let lock = out.join(".splatbake/lock");
    let t = Instant::now();
    while !std::fs::read_to_string(&lock).is_ok_and(|t| t.contains("host")) {
        assert!(t.elapsed() < Duration::from_secs(60), "the first bake never took its lock");
        std::thread::sleep(Duration::from_millis(2));
    }
    for resume in [false, true] {
        let o = bake_cmd(&clean.scene, &out, resume).output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "resume {resume}: {err}");
        assert!(err.contains(&lock.display().to_string()), "names the lock: {err}");
        assert!(err.contains(&format!("pid {}", first.id())), "names the holder: {err}");
    }
    let o = first.wait_with_output().unwrap();
    assert!(o.status.success(), "the first bake: {}", stderr(&o));
    assert_equals_clean(&out, clean, "the first of two bakes");
    assert!(!out.join(".splatbake").exists(), "the lock folder is left");
}

/// The memory estimate in report.json is within 1.5× of the measured peak RSS on a fixture bake
/// (its own process, so the peak is the bake's) of 150k particles, so the per-particle model is
/// what is checked more than the fixed base (refitted to 20 MiB on 2026-12-24, when it measured
/// 14–20 MiB; the same binary had measured about 55 MiB a day before).
#[test]
fn the_memory_estimate_is_within_one_and_a_half_times_the_peak_rss() {
    let dir = tempfile::tempdir().unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let mut scene = load_scene(&fixtures.join("jelly.toml")).unwrap();
    scene.simulation.frames = 3;
    scene.output.formats.retain(|f| *f != OutputFormat::Usd);
    let path = dir.path().join("jelly_short.toml");
    std::fs::write(&path, toml::to_string(&scene).unwrap()).unwrap();
    let out = dir.path().join("out");
    let o = common::splatbake()
        .args(["--progress", "none", "bake", "--particles", "150000"])
        .arg(&path)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let m = &report["memory"];
    assert!(m["particles"].as_u64().unwrap() > 100_000, "{m}");
    let (estimate, peak) = (m["total_bytes"].as_f64().unwrap(), m["measured_peak_rss_bytes"].as_f64().unwrap());
    let ratio = estimate / peak;
    eprintln!(
        "memory: estimate {:.0} MiB, peak RSS {:.0} MiB, ratio {ratio:.2}",
        estimate / 1048576.0,
        peak / 1048576.0
    );
    assert!((1.0 / 1.5..=1.5).contains(&ratio), "estimate {estimate} vs peak {peak}: {m}");
    assert!(m["available_bytes"].as_u64().unwrap() > 0, "{m}");
}

/// `--particles 2e9` is refused before seeding, with the memory it would need in GiB and what
/// is free; no fixed particle cap is named.
#[test]
fn two_billion_particles_are_refused_with_the_memory_they_need() {
    let dir = tempfile::tempdir().unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let t = Instant::now();
    let o = common::splatbake()
        .args(["--progress", "none", "bake"])
        .arg(fixtures.join("jelly.toml"))
        .arg("-o")
        .arg(dir.path().join("out"))
        .args(["--particles", "2e9"])
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(t.elapsed() < Duration::from_secs(30), "took {:?}", t.elapsed());
    let need: f64 = err.split("needs about ").nth(1).and_then(|s| s.split(" GiB").next()).unwrap().parse().unwrap();
    assert!(need > 1000.0, "2e9 particles need over a TiB: {err}");
    assert!(err.contains("available") && err.contains("raise dx to") && err.contains("--force"), "{err}");
    assert!(!err.contains("limit 50000000"), "{err}");
}

/// `n` tiny inputs in `dir`: unit-ish cubes as OBJ and every `broken_every`-th one broken (a
/// face past its vertices, or a PLY cut short). Returns the good and the broken file names.
fn batch_inputs(dir: &Path, n: usize, broken_every: usize) -> (Vec<String>, Vec<String>) {
    std::fs::create_dir_all(dir).unwrap();
    let (mut good, mut broken) = (Vec::new(), Vec::new());
    for i in 0..n {
        let s = 0.5 + (i % 7) as f32 * 0.1;
        if i % broken_every == broken_every - 1 {
            let name = if i % 2 == 0 { format!("obj_{i:03}.obj") } else { format!("obj_{i:03}.ply") };
            let text = if i % 2 == 0 {
                "v 0 0 0\nv 1 0 0\nf 1 2 9\n".to_string()
            } else {
                "ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nproperty float y\n\
                 property float z\nend_header\n\x01\x02"
                    .to_string()
            };
            std::fs::write(dir.join(&name), text).unwrap();
            broken.push(name);
            continue;
        }
        let mut obj = String::new();
        for v in 0..8 {
            let c = |b: usize| if v >> b & 1 == 1 { s } else { 0.0 };
            obj += &format!("v {} {} {}\n", c(0), c(1), c(2));
        }
        for f in ["1 3 4 2", "5 6 8 7", "1 2 6 5", "3 7 8 4", "1 5 7 3", "2 4 8 6"] {
            obj += &format!("f {f}\n");
        }
        let name = format!("obj_{i:03}.obj");
        std::fs::write(dir.join(&name), obj).unwrap();
        good.push(name);
    }
    (good, broken)
}

fn batch_cmd(input: &Path, out: &Path, resume: bool) -> Command {
    let mut c = common::splatbake();
    c.args(["--progress", "none", "batch"]).arg(input).arg("-o").arg(out);
    c.args(["--jobs", "2", "--spacing", "0.1", "--refine-steps", "0"]);
    if resume {
        c.arg("--resume");
    }
    c.stdin(Stdio::null());
    c
}

/// Manifest lines of objects worked on (not `skipped`), partial ones included.
fn worked_lines(out: &Path) -> usize {
    let text = std::fs::read_to_string(out.join("manifest.jsonl")).unwrap_or_default();
    text.lines().filter(|l| !l.contains(r#""status":"skipped""#)).count()
}

/// Every manifest line of `out` (each must parse: none is partial).
fn manifest_lines(out: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(out.join("manifest.jsonl")).unwrap_or_default();
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("partial manifest line {l:?}: {e}")))
        .collect()
}

/// After a batch finished: every good object `ok` exactly once with a whole output, every broken
/// one listed with its cause and no output, no temporaries.
fn assert_batch_done(out: &Path, good: &[String], broken: &[String], what: &str) {
    let lines = manifest_lines(out);
    let name = |l: &serde_json::Value| {
        Path::new(l["input"].as_str().unwrap()).file_name().unwrap().to_string_lossy().into_owned()
    };
    for g in good {
        let ok: Vec<_> = lines.iter().filter(|l| name(l) == *g && l["status"] == "ok").collect();
        assert_eq!(ok.len(), 1, "{what}: {g} recorded ok {} times", ok.len());
        let cloud = splatbake::formats::read_cloud(Path::new(ok[0]["output"].as_str().unwrap()))
            .unwrap_or_else(|e| panic!("{what}: {g}'s output: {e}"));
        assert!(cloud.len() > 10, "{what}: {g}: {} Gaussians", cloud.len());
    }
    for b in broken {
        let mine: Vec<_> = lines.iter().filter(|l| name(l) == *b).collect();
        assert!(!mine.is_empty() && mine.iter().all(|l| l["status"] == "error"), "{what}: {b}: {mine:?}");
        let last = mine[mine.len() - 1];
        assert_eq!(last["cause"], "broken_file", "{what}: {b}: {last}");
        assert!(last["error"].as_str().unwrap().contains(b.as_str()), "{what}: {b}: {last}");
        assert!(!out.join(Path::new(b).with_extension("ply")).exists(), "{what}: {b} has an output");
    }
    for rel in files_of(out).keys() {
        assert!(!rel.ends_with(".tmp") && !rel.starts_with(".splatbake"), "{what}: left {rel}");
    }
}

/// A batch of 200 tiny objects, 10 % broken, SIGKILLed at random moments and resumed until it
/// ends by itself; a second batch of the same shard meanwhile is refused naming the lock, one of
/// another shard is not.
#[test]
fn a_batch_killed_at_random_converts_every_good_object_exactly_once() {
    use std::os::unix::process::CommandExt;
    let mut rng = seeded("batch sigkill");
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let (good, broken) = batch_inputs(&input, 200, 10);
    let out = dir.path().join("out");
    let (mut kills, mut runs) = (0, 0);
    let t = Instant::now();
    loop {
        let mut cmd = batch_cmd(&input, &out, runs > 0);
        let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::null()).process_group(0).spawn().unwrap();
        runs += 1;
        // Killed after a random number of objects more are logged, and a random moment within
        // the next: by progress, not by the clock, so a busy machine still sees kills land.
        let before = worked_lines(&out);
        let (objects, extra) = (rng.random_range(1..30), Duration::from_micros(rng.random_range(0..3000)));
        while worked_lines(&out) < before + objects && child.try_wait().unwrap().is_none() {
            std::thread::sleep(Duration::from_micros(300));
        }
        std::thread::sleep(extra);
        if let Some(status) = child.try_wait().unwrap() {
            assert_eq!(status.code(), Some(1), "the broken objects make the batch fail");
            break;
        }
        // SAFETY: kill(2) on the child's own process group.
        unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
        child.wait().unwrap();
        kills += 1;
        assert!(runs < 200, "the batch never finished");
    }
    eprintln!("batch: {runs} runs, {kills} SIGKILLs, {:.1} s", t.elapsed().as_secs_f64());
    assert!(kills >= 3, "only {kills} kills landed");
    assert_batch_done(&out, &good, &broken, &format!("after {kills} kills"));
    // Shards of one array share a folder, each with a lock of its own: while 0/2's is held
    // (here, by this test, as a running shard would), a second 0/2 is refused naming it and 1/2
    // runs.
    let sharded = dir.path().join("sharded");
    let lock = sharded.join(".splatbake/batch.0-of-2.lock");
    let held = hold_lock(&lock);
    let again = batch_cmd(&input, &sharded, true).args(["--shard", "0/2"]).output().unwrap();
    let err = stderr(&again);
    assert_eq!(again.status.code(), Some(1), "{err}");
    assert!(err.contains(&lock.display().to_string()) && err.contains(&format!("pid {}", std::process::id())), "{err}");
    let other = batch_cmd(&input, &sharded, false).args(["--shard", "1/2"]).output().unwrap();
    assert_eq!(other.status.code(), Some(1), "the broken objects are all in shard 1: {}", stderr(&other));
    let half = std::fs::read_to_string(sharded.join("manifest.1-of-2.jsonl")).unwrap();
    assert_eq!(half.lines().count(), 100);
    drop(held);
    let o = batch_cmd(&input, &sharded, false).args(["--shard", "0/2"]).output().unwrap();
    assert!(o.status.success(), "shard 0/2 once the lock is free: {}", stderr(&o));
}

/// Takes `path`'s flock as a running splatbake would, with this process as the holder.
fn hold_lock(path: &Path) -> std::fs::File {
    use std::os::fd::AsRawFd;
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, format!("pid {}\nhost test\n", std::process::id())).unwrap();
    let f = std::fs::File::open(path).unwrap();
    // SAFETY: flock on a descriptor this function owns.
    assert_eq!(unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) }, 0);
    f
}

/// A batch on a full disk fails (or logs the objects it could not write) leaving no partial
/// output, and `--resume` after space is freed finishes every object exactly once; a read-only
/// folder is refused at once.
#[test]
fn a_batch_on_a_full_or_read_only_disk_leaves_nothing_partial() {
    let mut rng = seeded("batch full disk");
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let (good, broken) = batch_inputs(&input, 40, 10);
    let mut full = 0;
    for attempt in 0..tries(3) {
        let size = rng.random_range(16 * 1024..320 * 1024);
        let Some(fs) = Tmpfs::mount(size) else { return };
        let out = fs.path().join("out");
        let what = format!("batch on a {size}-byte disk (try {attempt})");
        let o = batch_cmd(&input, &out, false).output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{what}: {err}");
        let logged = std::fs::read_to_string(out.join("manifest.jsonl")).unwrap_or_default();
        full += usize::from(err.contains("No space left") || logged.contains("No space left"));
        assert!(!err.contains("panicked"), "{what}: {err}");
        for rel in files_of(&out).keys() {
            assert!(!rel.ends_with(".tmp"), "{what}: temporary left: {rel}");
            if rel.ends_with(".ply") {
                splatbake::formats::read_cloud(&out.join(rel)).unwrap_or_else(|e| panic!("{what}: {rel}: {e}"));
            }
        }
        fs.remount("size=64m");
        let o = batch_cmd(&input, &out, true).output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{what}: resume: {}", stderr(&o));
        assert_batch_done(&out, &good, &broken, &what);
    }
    assert!(full > 0, "no try filled the disk");
    let Some(fs) = Tmpfs::mount(1 << 20) else { return };
    fs.remount("ro");
    let t = Instant::now();
    let o = batch_cmd(&input, &fs.path().join("out"), false).output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("Read-only file system") && t.elapsed() < Duration::from_secs(20), "{err}");
}
