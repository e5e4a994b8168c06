//! The solver's subcommands end to end: yield-map, study, bench mpm.

mod common;

use std::io::Write;
use std::process::Stdio;

use common::splatbake;

fn yield_map(input: &str, extra: &[&str]) -> Vec<(f64, f64, String)> {
    let mut child = splatbake()
        .arg("yield-map")
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    child.stdin.take().map(|mut s| s.write_all(input.as_bytes()));
    let out = child.wait_with_output().unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("p,q,case"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap_or(f64::NAN), f[1].parse().unwrap_or(f64::NAN), f[2].to_string())
        })
        .collect()
}

fn y(p: f64, q: f64, p0: f64, beta: f64, m: f64) -> f64 {
    q * q * (1.0 + 2.0 * beta) + m * m * (p + beta * p0) * (p - p0)
}

#[test]
fn yield_map_cases_surface_and_continuity() {
    let (p0, beta, m) = (1000.0f64, 0.6f64, 2.36f64);
    let mut input = String::from("p_tr,q_tr,p0,beta,M,k\n");
    input += "100,10,1000,0.6,2.36,2\n"; // elastic
    input += "1500,100,1000,0.6,2.36,2\n"; // beyond p0
    input += "-900,100,1000,0.6,2.36,inf\n"; // beyond −βp0
    for k in ["2", "inf"] {
        for i in 0..20 {
            let p = -600.0 + 1600.0 * (i as f64 + 0.5) / 20.0;
            input += &format!("{p},5000,1000,0.6,2.36,{k}\n");
        }
    }
    // Just inside and outside the right tip, huge shear.
    input += "999.999,1e6,1000,0.6,2.36,2\n1000.001,1e6,1000,0.6,2.36,2\n";
    let rows = yield_map(&input, &[]);
    assert_eq!(rows.len(), 3 + 40 + 2);
    assert_eq!(rows[0], (100.0, 10.0, "elastic".into()));
    assert_eq!((rows[1].0, rows[1].1, rows[1].2.as_str()), (1000.0, 0.0, "tip_right"));
    assert_eq!((rows[2].0, rows[2].1, rows[2].2.as_str()), (-600.0, 0.0, "tip_left"));
    let scale = m * m * (0.5 * (1.0 + beta) * p0).powi(2);
    for r in &rows[3..43] {
        assert_eq!(r.2, "interior");
        assert!(y(r.0, r.1, p0, beta, m).abs() / scale < 1e-6, "{r:?} off the surface");
    }
    let (a, b) = (&rows[43], &rows[44]);
    let jump = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt() / p0;
    // Near the tip the ellipse's q grows like 2 p0 √ε (ε = 1e-6 here): the map is continuous.
    assert!(jump < 5e-3, "finite k must be continuous at the tip: jump {jump}");
    // The original map (k = ∞) jumps to the apex instead (eq. 8).
    let c = yield_map("999.999,1e6,1000,0.6,2.36,inf\n", &[]);
    assert!(((c[0].0 - b.0).powi(2) + (c[0].1 - b.1).powi(2)).sqrt() / p0 > 0.5);
    let cp = yield_map("500,5000,1000,0.6,2.36,2\n", &["--closest-point"]);
    assert!(y(cp[0].0, cp[0].1, p0, beta, m).abs() / scale < 1e-6);
}

#[test]
fn yield_map_rejects_bad_rows_with_the_line() {
    let out = splatbake().args(["yield-map", "/nonexistent/trials.csv"]).output().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(out.status.code(), Some(1));
    let mut child = splatbake()
        .arg("yield-map")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    child.stdin.take().map(|mut s| s.write_all(b"1,2,3,4,5,6\n1,2,x,4,5,6\n"));
    let out = child.wait_with_output().unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(err.contains("<stdin>:2") && err.contains("p0"), "{err}");
}

#[test]
fn study_json_has_rows_order_and_plot() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let plot = dir.path().join("ff.svg");
    let out = splatbake()
        .args(["study", "--builtin", "free_fall", "--json", "--plot"])
        .arg(&plot)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}"));
    let rows = v["rows"].as_array().cloned().unwrap_or_default();
    assert!(rows.len() >= 3);
    for r in &rows {
        for k in ["dx", "dt", "wall_s", "error"] {
            assert!(r[k].as_f64().is_some(), "row lacks {k}: {r}");
        }
    }
    let order = v["observed_order"].as_f64().unwrap_or(f64::NAN);
    assert!((order - 1.0).abs() < 0.3, "free fall order {order}");
    let svg = std::fs::read_to_string(&plot).unwrap_or_default();
    assert!(svg.starts_with("<svg") && svg.contains("<circle"), "plot is not an SVG with points");
    let list = splatbake().args(["study", "--list"]).output().unwrap_or_else(|e| panic!("{e}"));
    let list = String::from_utf8_lossy(&list.stdout);
    for name in ["free_fall", "bar_frequency", "p_wave", "nacc_hydrostatic", "angular_momentum"] {
        assert!(list.contains(name), "{name} missing from --list");
    }
}

#[test]
fn bench_mpm_json() {
    let out = splatbake()
        .args(["bench", "mpm", "--particles", "1000", "--substeps", "5", "--runs", "1", "--json"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}"));
    assert!(v["particle_substeps_per_s"].as_f64().is_some_and(|r| r > 0.0));
    assert!(v["threads"].as_u64().is_some_and(|t| t >= 1));
    let mean = v["mean_position"].as_array().cloned().unwrap_or_default();
    assert_eq!(mean.len(), 3);
    // The cube is centred in x, y and barely moved in 5 substeps (free fall 1.25e-6 m).
    assert!((mean[0].as_f64().unwrap_or(0.0) - 1.0).abs() < 1e-3);
}

fn bench_mpm_model(model: Option<&str>) -> serde_json::Value {
    let mut cmd = splatbake();
    cmd.args(["bench", "mpm", "--particles", "2000", "--substeps", "3", "--runs", "1", "--threads", "2", "--json"]);
    if let Some(m) = model {
        cmd.args(["--model", m]);
    }
    let out = cmd.output().unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{model:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{model:?}: {e}"))
}

#[test]
fn bench_mpm_every_model() {
    for model in ["fixed_corotated", "neo_hookean", "nacc", "drucker_prager", "fluid"] {
        let v = bench_mpm_model(Some(model));
        assert_eq!(v["model"].as_str(), Some(model), "{v}");
        assert!(v["material"]["E"].as_f64().is_some_and(|e| e > 0.0), "{v}");
        assert_eq!(v["material"]["rho"].as_f64(), Some(2000.0), "{v}");
        assert!(v["particle_substeps_per_s"].as_f64().is_some_and(|r| r > 0.0 && r.is_finite()), "{v}");
        let mean: Vec<f64> = v["mean_position"].as_array().into_iter().flatten().filter_map(|x| x.as_f64()).collect();
        assert!(mean.len() == 3 && mean.iter().all(|x| x.is_finite()), "{model}: {v}");
    }
    // NACC takes Table A1's jelly row.
    let nacc = bench_mpm_model(Some("nacc"));
    assert_eq!(nacc["material"]["M"].as_f64(), Some(2.36), "{nacc}");
    assert_eq!(nacc["material"]["return_map"].as_str(), Some("pseudo_center"), "{nacc}");
    // The default is the peers' jelly, to the bit.
    let default = bench_mpm_model(None);
    let fixed = bench_mpm_model(Some("fixed_corotated"));
    assert_eq!(default["model"].as_str(), Some("fixed_corotated"));
    assert_eq!(default["mean_position"], fixed["mean_position"]);
    assert_eq!(default["particles"], fixed["particles"]);
    // Rigid and unknown names are refused.
    for bad in ["rigid", "jelly"] {
        let out = splatbake()
            .args(["bench", "mpm", "--particles", "8", "--substeps", "1", "--runs", "1", "--model", bad])
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(!out.status.success(), "{bad} accepted");
    }
}

/// A jelly cube thrown spinning onto the ground: small enough for a four-level ladder in seconds.
const TINY_SCENE: &str = r#"
[simulation]
dx = 0.04
fps = 50.0
frames = 4

[[materials]]
name = "jelly"
model = "fixed_corotated"
E = 20000.0
nu = 0.3
rho = 1000.0

[[objects]]
name = "cube"
shape = { kind = "box", size = [0.24, 0.24, 0.24] }
material = "jelly"
transform = { translate = [0.0, 0.0, 0.2] }
velocity = [0.5, 0.0, -1.5]
angular_velocity = [0.0, 0.0, 3.0]

[[colliders]]
kind = "ground"
mode = "sticky"
"#;

#[test]
fn study_of_a_scene_uses_the_finest_run_as_reference() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let scene = dir.path().join("tiny.toml");
    std::fs::write(&scene, TINY_SCENE).unwrap_or_else(|e| panic!("{e}"));
    let plot = dir.path().join("tiny.svg");
    let out = splatbake()
        .args(["study", "--json", "--plot"])
        .arg(&plot)
        .arg(&scene)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(v["reference"], "finest run");
    let rows = v["rows"].as_array().cloned().unwrap_or_default();
    assert_eq!(rows.len(), 4, "{v}");
    let f = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    // dx falls by √2 per level and ends at the scene's own dx; dt follows the CFL rule.
    for w in rows.windows(2) {
        assert!((f(&w[0], "dx") / f(&w[1], "dx") - 2f64.sqrt()).abs() < 1e-4, "{v}");
        assert!(f(&w[1], "dt") <= f(&w[0], "dt") * 1.0001, "dt must not grow as dx falls: {v}");
        assert!(w[1]["particles"].as_u64() > w[0]["particles"].as_u64(), "{v}");
    }
    assert!((f(&rows[3], "dx") - 0.04).abs() < 1e-6, "{v}");
    // The coarser runs carry a real, falling error against the reference.
    let errors: Vec<f64> = rows[..3].iter().map(|r| f(r, "error")).collect();
    assert!(errors.iter().all(|e| *e > 1e-4 && *e < 1.0), "{v}");
    assert!(errors[2] < errors[0], "error should fall towards the reference: {v}");
    assert!(rows[..3].iter().all(|r| f(r, "com_error") > 0.0), "{v}");
    // The observed order is the least-squares slope of log error against log dx over the rows
    // that carry an error, recomputed here from the printed rows.
    let pts: Vec<(f64, f64)> = rows[..3].iter().map(|r| (f(r, "dx").ln(), f(r, "error").ln())).collect();
    let (mx, my) = (pts.iter().map(|p| p.0).sum::<f64>() / 3.0, pts.iter().map(|p| p.1).sum::<f64>() / 3.0);
    let slope =
        pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    let reported = v["observed_order"].as_f64().unwrap_or(f64::NAN);
    assert!((reported - slope).abs() < 1e-6 * slope.abs().max(1.0), "order {reported} vs the rows' slope {slope}: {v}");
    assert!(slope > 0.0, "the error must fall with dx: {v}");
    let svg = std::fs::read_to_string(&plot).unwrap_or_default();
    assert!(svg.starts_with("<svg"), "no plot written");
    // The text table names the reference too.
    let text = splatbake().args(["study", "--levels", "3", "--frames", "1", "--plot"]).arg(&plot).arg(&scene).output();
    let text = text.unwrap_or_else(|e| panic!("{e}"));
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    assert!(String::from_utf8_lossy(&text.stdout).contains("reference: finest run"));
    let bad = splatbake().args(["study", "--levels", "2"]).arg(&scene).output().unwrap_or_else(|e| panic!("{e}"));
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("at least 3 levels"));
}

/// A scene whose frames would take ~1e14 substeps (E = 1e30) is refused by `plan` and `bake`
/// with the cause, the estimate and the fix, before anything is simulated; `--force` accepts it
/// (the bake here writes only the rest frame, so it returns at once).
#[test]
fn an_extreme_substep_cost_is_refused_with_the_cause_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let jelly = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/jelly.toml");
    let text = std::fs::read_to_string(&jelly).unwrap();
    assert!(text.contains("E = 2000.0"));
    let scene = dir.path().join("stiff.toml");
    std::fs::write(&scene, text.replacen("E = 2000.0", "E = 1e30", 1)).unwrap();
    let run = |args: &[&str]| splatbake().args(["--progress", "none"]).args(args).arg(&scene).output().unwrap();
    let plan = run(&["plan"]);
    let stderr = String::from_utf8_lossy(&plan.stderr);
    assert_eq!(plan.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("substeps per frame") && stderr.contains("--force") && stderr.contains("E"), "{stderr}");
    // The cause names the material, and the price its estimated time (years, at this machine's
    // measured throughput).
    assert!(
        stderr.contains("material `jelly`") && stderr.contains("estimated") && stderr.contains("years"),
        "{stderr}"
    );
    let forced = run(&["plan", "--force", "--json"]);
    assert!(forced.status.success(), "{}", String::from_utf8_lossy(&forced.stderr));
    let v: serde_json::Value = serde_json::from_slice(&forced.stdout).unwrap();
    assert!(v["substeps_per_frame"].as_f64().is_some_and(|n| n > 1e12), "{v}");
    let est = &v["estimate"];
    assert!(est["estimated_simulate_s"].as_f64().is_some_and(|s| s > 86_400.0 * 365.0), "{v}");
    assert!(est["calibration"]["particle_substeps_per_s"].as_f64().is_some_and(|r| r > 1e3), "{v}");
    let out = dir.path().join("out");
    let bake = splatbake().args(["--progress", "none", "bake"]).arg(&scene).arg("-o").arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&bake.stderr);
    assert_eq!(bake.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("substeps per frame") && stderr.contains("--force"), "{stderr}");
    assert!(stderr.contains("estimated") && stderr.contains("material `jelly`"), "{stderr}");
    assert!(!out.join("ply").exists(), "a refused bake wrote frames");
    let bake = splatbake()
        .args(["--progress", "none", "bake", "--force", "--frames", "0..1"])
        .arg(&scene)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(bake.status.success(), "{}", String::from_utf8_lossy(&bake.stderr));
    // The ordinary jelly is priced too: its plan states the substeps per frame it will run.
    let plan = splatbake().args(["--progress", "none", "plan"]).arg(&jelly).output().unwrap();
    assert!(String::from_utf8_lossy(&plan.stdout).contains("substeps per frame:"));
}

/// The paper kiwi's blade (4 mm) is thinner than its dx (1 cm) resolves: `plan` says it runs
/// widened to half a cell, in text and JSON; a scene whose colliders fit the grid has no note.
#[test]
fn plan_notes_a_collider_the_grid_widens() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let plan = |scene: &str, json: bool| {
        let mut cmd = splatbake();
        cmd.args(["--progress", "none", "plan"]).arg(root.join(scene));
        if json {
            cmd.arg("--json");
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let text = plan("fixtures/paper/kiwi.toml", false);
    assert!(
        text.contains("note: collider 1: half_size [0.002, 0.1, 0.01] widened to half_size [0.005, 0.1, 0.01]"),
        "{text}"
    );
    let v: serde_json::Value = serde_json::from_str(&plan("fixtures/paper/kiwi.toml", true)).unwrap();
    assert_eq!(v["widened_colliders"].as_array().map(Vec::len), Some(1), "{v}");
    let v: serde_json::Value = serde_json::from_str(&plan("fixtures/jelly.toml", true)).unwrap();
    assert_eq!(v["widened_colliders"].as_array().map(Vec::len), Some(0), "{v}");
}

/// `bake --dx` and `--particles` set the resolution: --particles N seeds about N particles
/// (count ∝ dx⁻³ for built-in shapes), --dx D the spacing itself; bad values are refused.
#[test]
fn bake_dx_and_particles_set_the_resolution() {
    // The scene writes USD: the client Python with usd-core (required under SPLATBAKE_TEST_CLIENTS=1).
    let Some(py) = common::python() else { return };
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/paper/tosta.toml");
    let dir = tempfile::tempdir().unwrap();
    let report = |args: &[&str], name: &str| -> serde_json::Value {
        let out = dir.path().join(name);
        let o = splatbake()
            .args(["--progress", "none", "bake"])
            .arg(&scene)
            .args(["--frames", "0..1", "-o"])
            .arg(&out)
            .args(args)
            .arg("--python")
            .arg(&py)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
    };
    let given = report(&[], "given");
    let n0 = given["particles"].as_f64().unwrap();
    let target = (n0 * 8.0) as u64;
    let finer = report(&["--particles", &target.to_string()], "finer");
    let n = finer["particles"].as_f64().unwrap();
    assert!((n / target as f64 - 1.0).abs() < 0.25, "{n} particles for --particles {target}");
    assert!((finer["dx"].as_f64().unwrap() / given["dx"].as_f64().unwrap() - 0.5).abs() < 0.05);
    let dx = report(&["--dx", "0.02"], "dx");
    assert!((dx["dx"].as_f64().unwrap() - 0.02).abs() < 1e-6);
    let bad =
        splatbake().args(["bake"]).arg(&scene).args(["--dx=0", "-o"]).arg(dir.path().join("bad")).output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--dx"));
}

/// A normal bake is priced before it runs: `report.json` keeps the estimate (from a calibration
/// run on this machine at the start of the same bake) beside the measured simulation time, and
/// the two agree within 2×. `--profile` prints the stage table and `--progress json` reports
/// substeps within frames.
#[test]
fn a_bake_estimate_is_within_two_times_of_its_measured_time() {
    let dir = tempfile::tempdir().unwrap();
    let jelly = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/jelly.toml");
    let text = std::fs::read_to_string(&jelly).unwrap();
    let formats = r#"formats = ["ply", "mcap", "vdb", "usd"]"#;
    assert!(text.contains(formats) && text.contains("frames = 10"));
    let scene = dir.path().join("jelly.toml");
    std::fs::write(&scene, text.replace(formats, r#"formats = ["ply"]"#).replace("frames = 10", "frames = 16"))
        .unwrap();
    let out = dir.path().join("out");
    let run = splatbake().args(["--progress", "json", "bake", "--profile"]).arg(&scene).arg("-o").arg(&out).output();
    let run = run.unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let est = &report["estimate"];
    let (estimated, measured) = (est["estimated_simulate_s"].as_f64().unwrap(), est["measured_simulate_s"].as_f64());
    assert_eq!(measured, report["stage_wall_s"]["simulate"].as_f64(), "{est}");
    let measured = measured.unwrap();
    let ratio = measured / estimated;
    assert!((0.5..=2.0).contains(&ratio), "estimated {estimated} s, measured {measured} s ({ratio}×): {est}");
    assert_eq!(est["frames"].as_u64(), Some(16));
    assert!(est["set_by"].as_str().is_some_and(|s| s.contains("collider or particle")), "{est}");
    // The per-frame substeps the price assumed are the ones the bake ran (± what speeds changed).
    let ran = est["measured_substeps"].as_f64().unwrap() / 16.0;
    let priced = est["substeps_per_frame"].as_f64().unwrap();
    assert!(ran >= priced * 0.5 && ran <= priced * 2.0, "{ran} vs {priced}");
    // The profile: every stage of this bake with its share, largest first, and the total.
    for stage in ["stage", "load", "simulate", "cache.ply", "(other)", "total"] {
        assert!(stderr.lines().any(|l| l.starts_with(stage)), "no `{stage}` row in the profile:\n{stderr}");
    }
    // Progress within frames: substep lines whose `progress` lies inside the frame they report.
    let stdout = String::from_utf8_lossy(&run.stdout);
    let within: Vec<serde_json::Value> = stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["stage"] == "simulate" && v.get("substep").is_some())
        .collect();
    assert!(within.len() >= 16, "{stdout}");
    for v in &within {
        let (done, progress) = (v["done"].as_f64().unwrap(), v["progress"].as_f64().unwrap());
        assert!(progress >= done && progress <= done + 1.0, "{v}");
        assert!(v["eta_s"].is_number(), "{v}");
    }
}

/// `scripts/device_check.sh --small` (issue 30's prepared device script) runs here on lavapipe and
/// prints every figure the BENCHMARKS GPU rows need, for both accumulator modes.
#[test]
fn device_check_runs_small_on_lavapipe() {
    let out = tempfile::tempdir().unwrap();
    let run = std::process::Command::new("bash")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/device_check.sh"))
        .args(["--small", "--bin", env!("CARGO_BIN_EXE_splatbake"), "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{text}\n{}", String::from_utf8_lossy(&run.stderr));
    let figure = |line: &str, unit: &str| -> f64 {
        let before = line.split(unit).next().unwrap();
        before.split_whitespace().last().unwrap().parse().unwrap()
    };
    let cubes: Vec<&str> = text.lines().filter(|l| l.starts_with("cube: gpu")).collect();
    let melons: Vec<&str> = text.lines().filter(|l| l.starts_with("watermelon: gpu")).collect();
    assert_eq!((cubes.len(), melons.len()), (2, 2), "{text}");
    for (lines, mode) in [(&cubes, 0), (&melons, 1)] {
        assert!(lines[0].contains("float atomics") && lines[1].contains("fixed-point"), "{mode}: {lines:?}");
    }
    for c in &cubes {
        assert!(figure(c, " particle-substeps/s") > 1e4, "{c}");
        let bytes = figure(c, " B/particle");
        assert!((50.0..400.0).contains(&bytes), "{c}");
    }
    for m in &melons {
        assert!(m.contains("2259 particles") && m.contains("Table A1 3.56 s/frame"), "{m}");
        assert!(figure(m, " s/frame simulate") > 0.0, "{m}");
    }
    assert!(text.contains("device_check: done"));
}

/// A small NACC ball with a strength field, thrown at the ground: cheap enough for a
/// three-level fracture ladder (about 300 to 2,100 particles, 6 frames).
const CRACKING_BALL: &str = r#"
[simulation]
dx = 0.0125
fps = 50.0
frames = 6
max_substep = 0.0001

[[materials]]
name = "flesh"
model = "nacc"
E = 1000.0
nu = 0.38
rho = 2.0
alpha0 = -0.04
beta = 0.6
xi = 2.0
M = 2.36
weibull_modulus = 4.0
flaw_length = 0.03

[[objects]]
name = "ball"
shape = { kind = "sphere", radius = 0.05 }
material = "flesh"
velocity = [0.0, 0.0, -8.0]
transform = { translate = [0.0, 0.0, 0.06] }

[[colliders]]
kind = "ground"
mode = "separate"
friction = 0.1

[output]
formats = ["ply"]
"#;

/// A moving collider puts energy in that the study's dissipated energy cannot tell from the
/// material's: the study says so rather than report a bare (here negative) dissipation.
#[test]
fn fracture_study_says_when_a_moving_collider_does_work() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let scene = dir.path().join("hit.toml");
    let text = CRACKING_BALL.replace("velocity = [0.0, 0.0, -8.0]", "velocity = [0.0, 0.0, 0.0]").replace(
        "[output]",
        "[[colliders]]\nkind = \"sphere\"\ncenter = [0.0, -0.1, 0.06]\nradius = 0.02\nvelocity = [0.0, 20.0, 0.0]\nmode = \"sticky\"\n\n[output]",
    );
    std::fs::write(&scene, text).unwrap_or_else(|e| panic!("{e}"));
    let out = splatbake()
        .current_dir(dir.path())
        .args(["study", "--fracture", "--dx", "0.025,0.0177", "--frames", "1", "--json"])
        .arg(&scene)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}"));
    let notes: Vec<String> =
        v["notes"].as_array().unwrap_or(&vec![]).iter().filter_map(|n| n.as_str().map(String::from)).collect();
    assert!(notes.len() == 1 && notes[0].contains("1 moving collider"), "{v}");
}

/// `study --fracture` over a three-level ladder: rows in the ladder's order with fragments,
/// mass fractions, largest share and dissipated energy; Cauchy differences and the observed
/// order recomputed from the rows. Its numbers are those of a real bake: the bake of the
/// finest level's dx reports the same fragments, mass fractions and energies at its last frame.
#[test]
fn fracture_study_reports_the_bakes_fragments_energy_and_convergence() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let scene = dir.path().join("ball.toml");
    std::fs::write(&scene, CRACKING_BALL).unwrap_or_else(|e| panic!("{e}"));
    let plot = dir.path().join("ball.svg");
    let out = splatbake()
        .args(["study", "--fracture", "--dx", "0.025,0.0177,0.0125", "--json", "--plot"])
        .arg(&plot)
        .arg(&scene)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}"));
    let rows = v["rows"].as_array().cloned().unwrap_or_default();
    assert_eq!(rows.len(), 3, "{v}");
    let f = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    for (r, dx) in rows.iter().zip([0.025, 0.0177, 0.0125]) {
        assert!((f(r, "dx") - dx).abs() < 1e-6, "{v}");
        let fractions: Vec<f64> =
            r["mass_fractions"].as_array().unwrap_or(&vec![]).iter().filter_map(|x| x.as_f64()).collect();
        assert!(!fractions.is_empty() && fractions.windows(2).all(|w| w[0] >= w[1]), "largest first: {v}");
        assert!(fractions.iter().sum::<f64>() <= 1.0 + 1e-9 && fractions.iter().all(|&x| x >= 0.01), "{v}");
        assert_eq!(f(r, "largest_share"), fractions[0], "{v}");
        assert!(r["fragments"].as_u64().unwrap_or(0) >= 1, "{v}");
        // The ball hits the ground at 8 m/s and yields: energy is lost, none is created.
        let d = f(r, "dissipated_share");
        assert!(d > 0.0 && d < 1.0, "dissipated share {d}: {v}");
        assert!(r["substeps"].as_u64().unwrap_or(0) > 0 && f(r, "wall_s") > 0.0, "{v}");
    }
    assert!(rows.windows(2).all(|w| w[1]["particles"].as_u64() > w[0]["particles"].as_u64()), "{v}");
    // Cauchy differences of neighbouring levels, recomputed from the rows.
    let diffs = &v["differences"];
    for (i, w) in rows.windows(2).enumerate() {
        for (key, row_key) in [("largest_share", "largest_share"), ("dissipated_share", "dissipated_share")] {
            let want = (f(&w[0], row_key) - f(&w[1], row_key)).abs();
            let got = diffs[key][i].as_f64().unwrap_or(f64::NAN);
            assert!((got - want).abs() < 1e-12, "{key}[{i}] {got} vs {want}: {v}");
        }
    }
    let d = |i: usize| diffs["dissipated_share"][i].as_f64().unwrap_or(f64::NAN);
    let order = (d(0) / d(1)).ln() / (f(&rows[0], "dx") / f(&rows[1], "dx")).ln();
    let reported = f(&v, "observed_order_dissipated");
    assert!((reported - order).abs() < 1e-6 * order.abs().max(1.0), "order {reported} vs {order}: {v}");
    assert!(std::fs::read_to_string(&plot).unwrap_or_default().starts_with("<svg"), "no plot written");
    assert_eq!(v["notes"].as_array().map(Vec::len), Some(0), "a static ground does no work: {v}");
    // The same scene baked at the finest dx: report.json's last frame is the study's last row.
    let bake = dir.path().join("bake");
    let out = splatbake()
        .args(["bake", "--dx", "0.0125", "-o"])
        .arg(&bake)
        .arg(&scene)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(bake.join("report.json")).unwrap_or_default())
            .unwrap_or_default();
    let last = &rows[2];
    assert_eq!(report["fragments"].as_array().and_then(|a| a.last()), Some(&last["fragments"]), "{report}");
    assert_eq!(report["fragment_mass_fractions"].as_array().and_then(|a| a.last()), Some(&last["mass_fractions"]));
    // Energy: the study's rest-state total less what it dissipated is the bake's last frame.
    let diag = report["diagnostics"].as_array().cloned().unwrap_or_default();
    let total = |d: &serde_json::Value| f(d, "kinetic_energy") + f(d, "potential_energy") + f(d, "elastic_energy");
    let end = diag.last().map(total).unwrap_or(f64::NAN);
    let dissipated = f(last, "dissipated_j");
    let initial = dissipated / f(last, "dissipated_share");
    assert!((initial - dissipated - end).abs() < 1e-6 * initial, "study {initial} − {dissipated} vs bake {end}");
    // The rest state's total is the ball's ½ M v² (M from the particle count: dx³/8 each, ρ 2)
    // plus a potential energy of less than M g · 1 m (the domain is well under a metre tall).
    let mass = last["particles"].as_f64().unwrap_or(0.0) * 0.0125f64.powi(3) / 8.0 * 2.0;
    let kinetic = 0.5 * mass * 64.0;
    assert!(
        initial > kinetic * (1.0 - 1e-4) && initial < kinetic + mass * 9.81,
        "rest energy {initial} vs ½Mv² {kinetic}"
    );
}
