//! GPU backend against the CPU backend (the reference), on whatever adapter wgpu finds —
//! Mesa's lavapipe on machines without a GPU. Without an adapter the tests skip, except under
//! SPLATBAKE_TEST_CLIENTS=1 (CI), where they fail.
//!
//! Tolerances: both backends run f32 MLS-MPM with the same formulas, but sum grid contributions
//! in different orders, use different SVDs (nalgebra vs one-sided Jacobi) and the CPU evaluates
//! the return map in f64. After 20 substeps (measured on lavapipe: ~1e-6) positions must agree to
//! 2e-5 dx, velocities to 2e-5 m/s, F to 5e-5; NACC's F and α, whose plastic flow amplifies the
//! f32-vs-f64 return map, to 2e-3 (measured ~4e-4).

use splatbake::scene;
use splatbake::sim::cpu::CpuSolver;
use splatbake::sim::frames::ParticleSetup;
use splatbake::sim::gpu::probe::{project_on_gpu, ProbeInput};
use splatbake::sim::gpu::{AtomicsMode, GpuContext, GpuSolver};
use splatbake::sim::models::nacc;
use splatbake::sim::params::{ColliderParams, ColliderShape, MaterialParams, Motion, SimConfig};
use splatbake::sim::Backend;
use splatbake::sim::{BoundaryMode, ReturnMap};

mod common;

#[test]
fn no_adapter_is_a_clear_error_not_a_panic() {
    // Metal does not exist on Linux: no adapter at all.
    if !cfg!(target_os = "linux") {
        return;
    }
    let out = common::splatbake()
        .args(["bench", "mpm", "--backend", "gpu", "--particles", "1000", "--substeps", "1", "--runs", "1"])
        .env("WGPU_BACKEND", "metal")
        .output()
        .expect("run splatbake");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "must fail without an adapter");
    assert!(err.contains("no GPU adapter found"), "unclear error: {err}");
    assert!(!err.contains("panicked"), "panicked: {err}");
}

fn context() -> Option<GpuContext> {
    match GpuContext::new() {
        Ok(c) => Some(c),
        Err(e) => {
            if std::env::var("SPLATBAKE_TEST_CLIENTS").as_deref() == Ok("1") {
                panic!("SPLATBAKE_TEST_CLIENTS=1 but no GPU adapter (install mesa-vulkan-drivers): {e}");
            }
            eprintln!("skipping: no GPU adapter: {e}");
            None
        }
    }
}

fn material(toml_text: &str) -> MaterialParams {
    let m: scene::Material = toml::from_str(toml_text).expect("material toml");
    splatbake::scene::solver::material_params(&m).expect("material")
}

/// One material per model and return map, E low enough that 20 substeps of 2e-4 s are stable.
fn materials() -> Vec<MaterialParams> {
    vec![
        material("name='jelly'\nmodel='fixed_corotated'\nE=2000\nnu=0.3\nrho=1000"),
        material("name='rubber'\nmodel='neo_hookean'\nE=2000\nnu=0.3\nrho=1000"),
        material("name='nacc_pseudo'\nmodel='nacc'\nE=2000\nnu=0.3\nrho=1000\nalpha0=-0.01\nbeta=0.5\nreturn_map='pseudo_center'\nk=2"),
        material("name='nacc_center'\nmodel='nacc'\nE=2000\nnu=0.3\nrho=1000\nalpha0=-0.01\nbeta=0.5\nreturn_map='center'"),
        material("name='nacc_closest'\nmodel='nacc'\nE=2000\nnu=0.3\nrho=1000\nalpha0=-0.01\nbeta=0.5\nreturn_map='closest_point'"),
        material("name='sand'\nmodel='drucker_prager'\nE=2000\nnu=0.3\nrho=1000\nfriction_angle_deg=30"),
        material("name='water'\nmodel='fluid'\nE=2000\nnu=0.3\nrho=1000"),
        // `rigid` projects bodies on the CPU only (the GPU runs it as this stiff elastic solid).
        material("name='core'\nmodel='fixed_corotated'\nE=20000\nnu=0.3\nrho=1000"),
    ]
}

const DX: f32 = 1.0 / 32.0;

/// A 5³-particle cube per material, in a row, each spinning, shearing and squeezed, falling
/// onto a ground with friction inside walls; a sphere moves through the first cube.
fn scene(deterministic: bool, substeps: u32, dt: f32) -> (SimConfig, ParticleSetup) {
    let mats = materials();
    let mut setup = ParticleSetup::default();
    let sp = DX / 2.0;
    for (mi, _) in mats.iter().enumerate() {
        let c = [0.125 + 0.25 * (mi % 4) as f32, 0.25 + 0.5 * (mi / 4) as f32, 0.15];
        for i in 0..5 {
            for j in 0..5 {
                for k in 0..5 {
                    let o = [(i as f32 - 2.0) * sp, (j as f32 - 2.0) * sp, (k as f32 - 2.0) * sp];
                    // deterministic jitter so particles do not sit on node planes
                    let jit =
                        |s: u32| ((s.wrapping_mul(2654435761) >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 0.3 * sp;
                    let seed = (mi * 125 + i * 25 + j * 5 + k) as u32;
                    let x = [c[0] + o[0] + jit(seed), c[1] + o[1] + jit(seed + 7919), c[2] + o[2] + jit(seed + 104729)];
                    setup.positions.push(x);
                    let w = 6.0;
                    setup.velocities.push([
                        -w * o[1] - 8.0 * o[0] + 3.0 * o[2],
                        w * o[0] - 8.0 * o[1],
                        -0.5 - 8.0 * o[2],
                    ]);
                    setup.volumes.push(sp * sp * sp);
                    setup.material_ids.push(mi as u32);
                }
            }
        }
    }
    let config = SimConfig {
        dx: DX,
        domain_min: [0.0, 0.0, 0.0],
        domain_max: [1.0, 1.0, 0.5],
        gravity: [0.0, 0.0, -9.81],
        fps: 1.0 / (substeps as f32 * dt),
        frames: 1,
        cfl: 0.5,
        fixed_substep: Some(dt),
        max_substep: None,
        materials: mats,
        colliders: vec![
            ColliderParams {
                shape: ColliderShape::Ground { height: 0.0625 },
                mode: BoundaryMode::Separate,
                friction: 0.3,
                motion: Motion::Static,
            },
            ColliderParams {
                // Three cells deep (the peers' rule), so the first cube's stencil reaches them.
                shape: ColliderShape::Walls { cells: 3 },
                mode: BoundaryMode::Slip,
                friction: 0.0,
                motion: Motion::Static,
            },
            ColliderParams {
                shape: ColliderShape::Sphere { center: [0.05, 0.25, 0.15], radius: 0.03 },
                mode: BoundaryMode::Sticky,
                friction: 0.0,
                motion: Motion::translating([2.0, 0.0, 0.0]),
            },
        ],
        deterministic,
        track_total_deformation: false,
    };
    (config, setup)
}

fn rel(a: f32, b: f32, scale: f32) -> f32 {
    (a - b).abs() / scale
}

#[test]
fn gpu_matches_cpu_for_every_model_and_return_map() {
    let Some(ctx) = context() else { return };
    let mode = if ctx.float_atomics { AtomicsMode::Float } else { AtomicsMode::CompareExchange };
    parity_for_every_model(ctx, mode);
}

#[test]
fn compare_exchange_atomics_match_cpu_too() {
    let Some(ctx) = context() else { return };
    parity_for_every_model(ctx, AtomicsMode::CompareExchange);
}

#[test]
fn fixed_point_atomics_match_cpu_too() {
    let Some(ctx) = context() else { return };
    parity_for_every_model(ctx, AtomicsMode::FixedPoint);
}

/// Also tracks the total deformation gradient (shaders/total_deformation.wgsl against its CPU
/// twin), so every model's F = F^E F^P is compared too.
fn parity_for_every_model(ctx: GpuContext, mode: AtomicsMode) {
    let (mut config, setup) = scene(false, 20, 2e-4);
    config.track_total_deformation = true;
    let n = setup.len();
    let mut cpu = CpuSolver::new(config.clone(), setup.clone()).expect("cpu");
    let mut gpu = GpuSolver::with_atomics(ctx, config.clone(), setup, Some(mode)).expect("gpu");
    assert_eq!(gpu.atomics_mode(), mode);
    eprintln!("{}", gpu.name());
    let fc = cpu.advance_frame().expect("cpu frame");
    let fg = gpu.advance_frame().expect("gpu frame");
    assert_eq!(fc.diagnostics.substeps, fg.diagnostics.substeps, "same substep plan");
    assert_eq!(fc.diagnostics.substeps, 20);
    // plastic state from the CPU's (reordered) particles
    let cp = cpu.particles();
    let mut cpu_plastic = vec![0.0f32; n];
    for i in 0..n {
        cpu_plastic[cp.id[i] as usize] = cp.plastic[i];
    }
    let gs = gpu.state();
    let mut worst = vec![(0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32); config.materials.len()];
    assert_eq!((fc.total_deformation.len(), fg.total_deformation.len()), (n, n), "total F tracked on both");
    let vscale = 1.0f32;
    for i in 0..n {
        let m = i / 125;
        let w = &mut worst[m];
        for a in 0..3 {
            w.0 = w.0.max(rel(fc.positions[i][a], fg.positions[i][a], DX));
            w.1 = w.1.max(rel(fc.velocities[i][a], fg.velocities[i][a], vscale));
        }
        for k in 0..9 {
            w.2 = w.2.max((fc.deformation[i][k] - fg.deformation[i][k]).abs());
            w.4 = w.4.max((fc.total_deformation[i][k] - fg.total_deformation[i][k]).abs());
        }
        if !gs.plastic.is_empty() {
            w.3 = w.3.max((cpu_plastic[i] - gs.plastic[i]).abs());
        }
    }
    let mut failures = Vec::new();
    for (m, w) in worst.iter().enumerate() {
        let name = &config.materials[m].name;
        eprintln!(
            "{name:>13}: |dx|/dx {:.2e}  |dv| {:.2e} m/s  |dF| {:.2e}  |dplastic| {:.2e}  |dF total| {:.2e}",
            w.0, w.1, w.2, w.3, w.4
        );
        let f_tol = if name.starts_with("nacc") { 2e-3 } else { 5e-5 };
        if !(w.0 < 2e-5 && w.1 < 2e-5 && w.2 < f_tol && w.3 < f_tol && w.4 < 1e-5) {
            failures.push(name.clone());
        }
    }
    // the scene must exercise plasticity, or the NACC rows prove nothing
    let moved: f32 = (0..n).filter(|&i| (250..625).contains(&i)).map(|i| (cpu_plastic[i] - (-0.01)).abs()).sum();
    assert!(moved > 1e-3, "NACC particles never yielded (Σ|Δα| = {moved})");
    let de = (fc.diagnostics.kinetic_energy - fg.diagnostics.kinetic_energy).abs() / fc.diagnostics.kinetic_energy;
    assert!(de < 1e-3, "kinetic energy differs by {de:.2e} relative");
    assert!(failures.is_empty(), "GPU ({mode:?}) differs from CPU beyond tolerance for {failures:?}");
}

#[test]
fn gpu_return_map_matches_cpu_nacc_project() {
    let Some(ctx) = context() else { return };
    let (p0, beta, m) = (1000.0f64, 0.6f64, 2.36f64);
    let mut inputs = Vec::new();
    for map in [ReturnMap::PseudoCenter, ReturnMap::Center, ReturnMap::ClosestPoint] {
        for k in [1.0f32, 2.0, 8.0, f32::INFINITY] {
            if map != ReturnMap::PseudoCenter && k != 2.0 {
                continue;
            }
            for i in 0..41 {
                for q in [0.0f32, 10.0, 300.0, 2000.0, 1e5] {
                    let p_tr = (-1.5 * beta * p0 + 2.7 * p0 * i as f64 / 40.0) as f32;
                    inputs.push(ProbeInput { p_tr, q_tr: q, p0: p0 as f32, beta: beta as f32, m: m as f32, k, map });
                }
            }
        }
    }
    let out = project_on_gpu(&ctx, &inputs).expect("probe");
    let mut worst = 0.0f64;
    for (inp, o) in inputs.iter().zip(&out) {
        let (p, q, case) = nacc::project_with(
            inp.map,
            inp.p_tr as f64,
            inp.q_tr as f64,
            inp.p0 as f64,
            inp.beta as f64,
            inp.m as f64,
            inp.k as f64,
        );
        let code = match case {
            nacc::Case::Elastic => 0,
            nacc::Case::TipRight => 1,
            nacc::Case::TipLeft => 2,
            nacc::Case::Interior => 3,
        };
        assert_eq!(o.case, code, "case for {inp:?}: gpu {o:?}, cpu ({p}, {q}, {case:?})");
        let err = ((o.p as f64 - p).abs()).max((o.q as f64 - q).abs()) / p0;
        worst = worst.max(err);
        assert!(err < 1e-4, "{inp:?}: gpu ({}, {}) vs cpu ({p}, {q}), error {err:.2e} p0", o.p, o.q);
        if code == 3 {
            let y = nacc::yield_fn(o.p as f64, o.q as f64, p0, beta, m) / nacc::yield_scale(p0, beta, m);
            assert!(y.abs() < 1e-4, "gpu interior point off the surface: y = {y:.2e} for {inp:?}");
        }
    }
    eprintln!("return map: {} states, worst |Δ| = {worst:.2e} p0", inputs.len());
}

fn run_frames(ctx: GpuContext, deterministic: bool, frames: u32) -> (Vec<[f32; 3]>, Vec<[f32; 9]>, String) {
    let (config, setup) = scene(deterministic, 10, 2e-4);
    let mut gpu = GpuSolver::with_context(ctx, config, setup).expect("gpu");
    let mut last = None;
    for _ in 0..frames {
        last = Some(gpu.advance_frame().expect("frame"));
    }
    let f = last.expect("a frame");
    (f.positions, f.deformation, gpu.name())
}

#[test]
fn deterministic_mode_is_bit_identical_run_to_run() {
    let Some(ctx) = context() else { return };
    let a = run_frames(ctx, true, 2);
    let Some(ctx) = context() else { return };
    let b = run_frames(ctx, true, 2);
    assert!(a.2.contains(AtomicsMode::FixedPoint.name()), "{}", a.2);
    let bits = |v: &[[f32; 3]]| v.iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
    assert_eq!(bits(&a.0), bits(&b.0), "positions differ between two deterministic runs");
    let fbits = |v: &[[f32; 9]]| v.iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
    assert_eq!(fbits(&a.1), fbits(&b.1), "F differs between two deterministic runs");
    // and it is still the same physics as the float-atomics run
    let Some(ctx) = context() else { return };
    let c = run_frames(ctx, false, 2);
    let worst = a.0.iter().zip(&c.0).flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs())).fold(0.0, f32::max);
    assert!(worst < 1e-4 * DX, "fixed-point and float runs differ by {worst} m");
}

#[test]
fn checkpoint_restore_continues_bit_identically() {
    let Some(ctx) = context() else { return };
    let (config, setup) = scene(true, 10, 2e-4);
    let mut a = GpuSolver::with_context(ctx, config.clone(), setup.clone()).expect("gpu");
    a.advance_frame().expect("frame 1");
    let ck = a.checkpoint();
    let fa = a.advance_frame().expect("frame 2");
    let Some(ctx) = context() else { return };
    let mut b = GpuSolver::with_context(ctx, config, setup).expect("gpu");
    b.restore(&ck).expect("restore");
    assert_eq!(b.frame(), 1);
    let fb = b.advance_frame().expect("frame 2 after restore");
    assert_eq!(fa.positions, fb.positions);
    assert_eq!(fa.deformation, fb.deformation);
    assert!(b.restore(&ck[..ck.len() - 3]).is_err(), "a truncated checkpoint must be refused");
}

#[test]
fn grid_grows_when_particles_spread_out() {
    let Some(ctx) = context() else { return };
    // a fast-expanding cloud: the blocks touched grow beyond the first allocation
    let (mut config, mut setup) = scene(false, 10, 2e-4);
    config.colliders.clear();
    config.gravity = [0.0; 3];
    // room to spread without reaching the faces (where deactivation is a coin flip in f32)
    config.domain_min = [-1.0, -1.0, 0.0];
    config.domain_max = [2.0, 2.0, 0.5];
    for (i, v) in setup.velocities.iter_mut().enumerate() {
        let x = setup.positions[i];
        *v = [(x[0] - 0.5) * 100.0, (x[1] - 0.5) * 100.0, 0.0];
    }
    let mut gpu = GpuSolver::with_context(ctx, config.clone(), setup.clone()).expect("gpu");
    let before = gpu.capacity_blocks();
    let mut cpu = CpuSolver::new(config, setup).expect("cpu");
    for _ in 0..5 {
        let g = gpu.advance_frame().expect("gpu frame");
        let c = cpu.advance_frame().expect("cpu frame");
        let worst = g
            .positions
            .iter()
            .zip(&c.positions)
            .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
            .fold(0.0, f32::max);
        assert!(worst < 1e-3 * DX, "gpu and cpu differ by {worst} m");
    }
    assert!(gpu.capacity_blocks() > before, "capacity stayed at {before} blocks");
}

/// `bake --backend gpu` through the whole pipeline (demo scene: NACC jelly with a rigid core hit
/// by a bullet, automatic substeps; at 6 000 particles, not the demo's 105 000) agrees with
/// `--backend cpu`.
#[test]
fn bake_with_gpu_backend_matches_cpu_bake() {
    if context().is_none() {
        return;
    }
    // the demo scene writes USD, which needs usd-core's Python
    let Some(py) = common::python_with(&["pxr"]) else { return };
    // The demo's sugar core is `rigid`, which the CPU projects to one body and the GPU runs as
    // a stiff elastic solid: compare the backends on the same physics, a stiff elastic core.
    let dir = tempfile::tempdir().expect("tempdir");
    let demo = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/demo.toml")).expect("demo");
    assert!(demo.contains("model = \"rigid\""));
    let scene_path = dir.path().join("demo.toml");
    std::fs::write(&scene_path, demo.replace("model = \"rigid\"", "model = \"fixed_corotated\"")).expect("write");
    let scene = scene_path.to_str().expect("utf-8 path");
    let mut diags = Vec::new();
    for backend in ["gpu", "cpu"] {
        let out_dir = dir.path().join(backend);
        let out = common::splatbake()
            .args(["bake", scene, "--backend", backend, "--frames", "0..2", "--particles", "6000", "-o"])
            .arg(&out_dir)
            .env("SPLATBAKE_PYTHON", &py)
            .output()
            .expect("run splatbake bake");
        assert!(out.status.success(), "{backend} bake failed: {}", String::from_utf8_lossy(&out.stderr));
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out_dir.join("report.json")).expect("report.json")).expect("json");
        assert!(report["backend"].as_str().unwrap_or_default().starts_with(backend), "{}", report["backend"]);
        diags.push(report["diagnostics"].as_array().cloned().expect("diagnostics"));
    }
    let (g, c) = (&diags[0], &diags[1]);
    assert_eq!(g.len(), c.len());
    let last = g.len() - 1;
    assert_eq!(g[last]["substeps"], c[last]["substeps"], "same automatic substep plan");
    for key in ["kinetic_energy", "elastic_energy", "potential_energy"] {
        let (a, b) = (g[last][key].as_f64().unwrap_or(f64::NAN), c[last][key].as_f64().unwrap_or(f64::NAN));
        assert!((a - b).abs() <= 1e-4 * b.abs().max(1e-9), "{key}: gpu {a} vs cpu {b}");
    }
    assert!(g[last]["kinetic_energy"].as_f64().unwrap_or(0.0) > 0.0, "nothing moved");
}

/// `study SCENE --backend gpu` runs the ladder on the GPU and lands on the CPU study's numbers.
#[test]
fn scene_study_on_the_gpu_matches_the_cpu_study() {
    if context().is_none() {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("tiny.toml");
    std::fs::write(
        &scene,
        "[simulation]\ndx = 0.04\nfps = 50.0\nframes = 2\n\n[[materials]]\nname = \"jelly\"\n\
         model = \"fixed_corotated\"\nE = 20000.0\nnu = 0.3\nrho = 1000.0\n\n[[objects]]\nname = \"cube\"\n\
         shape = { kind = \"box\", size = [0.24, 0.24, 0.24] }\nmaterial = \"jelly\"\n\
         transform = { translate = [0.0, 0.0, 0.2] }\nvelocity = [0.5, 0.0, -1.5]\n\n\
         [[colliders]]\nkind = \"ground\"\nmode = \"sticky\"\n",
    )
    .expect("write scene");
    let mut studies = Vec::new();
    for backend in ["gpu", "cpu"] {
        let out = common::splatbake()
            .args(["study", "--json", "--levels", "3", "--backend", backend, "--plot"])
            .arg(dir.path().join(format!("{backend}.svg")))
            .arg(&scene)
            .output()
            .expect("run splatbake study");
        assert!(out.status.success(), "{backend} study failed: {}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("study json");
        assert!(v["description"].as_str().unwrap_or_default().contains(&format!("on the {backend} backend")), "{v}");
        studies.push(v);
    }
    let (g, c) = (&studies[0]["rows"], &studies[1]["rows"]);
    for level in 0..3 {
        assert_eq!(g[level]["substeps"], c[level]["substeps"], "level {level}: same substep plan");
        let (a, b) = (g[level]["error"].as_f64().unwrap_or(f64::NAN), c[level]["error"].as_f64().unwrap_or(f64::NAN));
        // Relative displacement errors of order 0.1–1; the backends agree to ~1e-6 per substep.
        assert!((a - b).abs() <= 1e-3, "level {level}: gpu error {a} vs cpu {b}");
    }
    let builtin = common::splatbake()
        .args(["study", "--builtin", "free_fall", "--backend", "gpu"])
        .output()
        .expect("run splatbake study");
    assert!(!builtin.status.success(), "built-ins are CPU-only and must say so");
    assert!(String::from_utf8_lossy(&builtin.stderr).contains("CPU reference backend"));
}

/// A jelly cube with a rigid core, spinning as it falls onto the ground, with the total F
/// tracked: the GPU's rigid projection (`shaders/rigid.wgsl`, f32 about each body's first
/// particle) against the CPU's (`sim::cpu::rigid`, f64). The core's F must be a rotation and its
/// pairwise distances kept on the GPU as on the CPU.
#[test]
fn rigid_bodies_on_the_gpu_match_the_cpu_projection() {
    let Some(ctx) = context() else { return };
    let mats = vec![
        material("name='jelly'\nmodel='fixed_corotated'\nE=2000\nnu=0.3\nrho=1000"),
        material("name='core'\nmodel='rigid'\nE=2000\nnu=0.3\nrho=1000"),
    ];
    let sp = DX / 2.0;
    let mut setup = ParticleSetup::default();
    let centre = [0.5f32, 0.25, 0.12];
    for i in 0..9 {
        for j in 0..9 {
            for k in 0..9 {
                let o = [(i as f32 - 4.0) * sp, (j as f32 - 4.0) * sp, (k as f32 - 4.0) * sp];
                setup.positions.push([centre[0] + o[0], centre[1] + o[1], centre[2] + o[2]]);
                setup.velocities.push([-6.0 * o[1] + 0.3, 6.0 * o[0], -0.8]);
                setup.volumes.push(sp * sp * sp);
                let core = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt() < 2.1 * sp;
                setup.material_ids.push(core as u32);
            }
        }
    }
    let (mut config, _) = scene(false, 20, 2e-4);
    config.materials = mats;
    config.colliders.truncate(2);
    config.track_total_deformation = true;
    let mut cpu = CpuSolver::new(config.clone(), setup.clone()).expect("cpu");
    let mut gpu = GpuSolver::with_context(ctx, config, setup.clone()).expect("gpu");
    let (fc, fg) = (cpu.advance_frame().expect("cpu frame"), gpu.advance_frame().expect("gpu frame"));
    let core: Vec<usize> = (0..setup.len()).filter(|&i| setup.material_ids[i] == 1).collect();
    assert!(core.len() > 20, "{} core particles", core.len());
    let (mut dx, mut dv) = (0.0f32, 0.0f32);
    for i in 0..setup.len() {
        for a in 0..3 {
            dx = dx.max((fc.positions[i][a] - fg.positions[i][a]).abs() / DX);
            dv = dv.max((fc.velocities[i][a] - fg.velocities[i][a]).abs());
        }
    }
    let rotation_error = |f: &[f32; 9]| {
        let m = nalgebra::Matrix3::from_row_slice(f);
        (m.transpose() * m - nalgebra::Matrix3::identity()).abs().max()
    };
    let not_rigid = core.iter().map(|&i| rotation_error(&fg.deformation[i])).fold(0.0f32, f32::max);
    let total_not_rigid = core.iter().map(|&i| rotation_error(&fg.total_deformation[i])).fold(0.0f32, f32::max);
    let d = |s: &[[f32; 3]], a: usize, b: usize| (0..3).map(|k| (s[a][k] - s[b][k]).powi(2)).sum::<f32>().sqrt();
    let stretch = core
        .iter()
        .zip(core.iter().rev())
        .map(|(&a, &b)| (d(&fg.positions, a, b) - d(&setup.positions, a, b)).abs())
        .fold(0.0f32, f32::max);
    let spin = fg.velocities[core[0]][1] - fg.velocities[*core.last().unwrap()][1];
    eprintln!("rigid: |dx|/dx {dx:.2e}  |dv| {dv:.2e}  core FᵀF−I {not_rigid:.2e} (total {total_not_rigid:.2e})  stretch {stretch:.2e} m  spin Δv {spin:.3}");
    assert!(dx < 2e-4 && dv < 2e-4, "GPU rigid projection differs from the CPU's: |dx|/dx {dx:e}, |dv| {dv:e}");
    assert!(not_rigid < 1e-5 && total_not_rigid < 1e-5, "core F not a rotation: {not_rigid:e} / {total_not_rigid:e}");
    assert!(stretch < 1e-6, "core distances changed by {stretch} m");
    assert!(spin.abs() > 1e-3, "the core should spin (Δv {spin})");
}

/// Particle contact (`shaders/g2p.wgsl` `contact` against `sim::cpu::contact`): one cube starts
/// 0.3 dx inside the ground and one 0.3 dx inside a static box's top face, both moving down at
/// 1 m/s. After 20 substeps the GPU must agree with the CPU as the other parity checks (positions
/// to 2e-4 dx, velocities to 2e-4 m/s; the push itself is exact arithmetic on either side) and
/// leave no particle more than half a cell inside either collider.
#[test]
fn particle_contact_on_the_gpu_matches_the_cpu() {
    let Some(ctx) = context() else { return };
    let (mut config, _) = scene(true, 20, 2e-4);
    config.materials.truncate(1);
    let table = ColliderParams {
        shape: ColliderShape::aligned_box([0.7, 0.5, 0.1], [0.1, 0.1, 0.05]),
        mode: BoundaryMode::Separate,
        friction: 0.5,
        motion: Motion::Static,
    };
    config.colliders = vec![config.colliders[0].clone(), config.colliders[1].clone(), table];
    let sp = DX / 2.0;
    let mut setup = ParticleSetup::default();
    for (cx, floor) in [(0.3f32, 0.0625f32), (0.7, 0.15)] {
        for i in 0..6 {
            for j in 0..6 {
                for k in 0..6 {
                    let z = floor - 0.3 * DX + k as f32 * sp;
                    setup.positions.push([cx + (i as f32 - 2.5) * sp, 0.5 + (j as f32 - 2.5) * sp, z]);
                    setup.velocities.push([0.2, 0.0, -1.0]);
                    setup.volumes.push(sp * sp * sp);
                    setup.material_ids.push(0);
                }
            }
        }
    }
    let colliders = config.colliders.clone();
    let (fc, fg, dx, dv) = one_frame_on_both(ctx, config, &setup);
    let t = fg.diagnostics.time;
    let depth = |s: &[[f32; 3]]| {
        let mut worst = f64::NEG_INFINITY;
        for c in [&colliders[0], &colliders[2]] {
            for p in s {
                let x = p.map(|a| a as f64);
                if let Some((phi, _, _)) = splatbake::sim::colliders::place(c, t).sdf(x) {
                    worst = worst.max(-phi / DX as f64);
                }
            }
        }
        worst
    };
    let (dc, dg) = (depth(&fc.positions), depth(&fg.positions));
    eprintln!("contact: |dx|/dx {dx:.2e}  |dv| {dv:.2e}  deepest cpu {dc:.3} dx, gpu {dg:.3} dx");
    assert!(dx < 2e-4 && dv < 2e-4, "GPU contact differs from the CPU's: |dx|/dx {dx:e}, |dv| {dv:e}");
    assert!(dc <= 0.5 && dg <= 0.5, "a particle ended inside a collider: cpu {dc} dx, gpu {dg} dx");
}

/// The Weibull strength field (sim::strength) starts every NACC particle from its own α0; the
/// GPU takes the same per-particle α as the CPU and its plastic flow from there matches the
/// CPU's within the NACC tolerance. The field must vary (else this proves nothing) and the
/// block must yield.
#[test]
fn strength_field_starts_and_evolves_the_same_on_the_gpu() {
    let Some(ctx) = context() else { return };
    let (mut config, mut setup) = scene(false, 20, 2e-4);
    let weak = material(
        "name='melon'\nmodel='nacc'\nE=2000\nnu=0.3\nrho=1000\nalpha0=-0.01\nbeta=0.5\nweibull_modulus=4\nflaw_length=0.02\nflaw_seed=3",
    );
    // Every NACC cube (materials 2, 3, 4) takes the field.
    for m in 2..5 {
        config.materials[m] = MaterialParams { name: format!("field{m}"), ..weak.clone() };
    }
    config.materials[3].return_map = ReturnMap::Center;
    config.materials[3].k = f32::INFINITY;
    setup.velocities.iter_mut().for_each(|v| v[2] -= 1.0);
    let n = setup.len();
    let start = config.initial_plastic_of(&setup);
    let field: Vec<f32> = (250..375).map(|i| start[i]).collect();
    let spread = field.iter().cloned().fold(f32::MIN, f32::max) - field.iter().cloned().fold(f32::MAX, f32::min);
    assert!(spread > 2e-3, "the field must vary α0 across a cube (spread {spread})");
    let mut cpu = CpuSolver::new(config.clone(), setup.clone()).expect("cpu");
    let mut gpu = GpuSolver::with_atomics(ctx, config.clone(), setup, None).expect("gpu");
    assert_eq!(gpu.state().plastic, start, "the GPU starts from the CPU's per-particle α");
    cpu.advance_frame().expect("cpu frame");
    gpu.advance_frame().expect("gpu frame");
    let cp = cpu.particles();
    let mut cpu_plastic = vec![0.0f32; n];
    for i in 0..n {
        cpu_plastic[cp.id[i] as usize] = cp.plastic[i];
    }
    let gs = gpu.state();
    let worst = (250..625).map(|i| (cpu_plastic[i] - gs.plastic[i]).abs()).fold(0.0f32, f32::max);
    let moved = (250..625).map(|i| (cpu_plastic[i] - start[i]).abs()).sum::<f32>();
    eprintln!("strength field: α spread {spread:.3e}, Σ|Δα| {moved:.3e}, worst |Δα| GPU vs CPU {worst:.2e}");
    assert!(moved > 1e-3, "the NACC cubes never yielded (Σ|Δα| = {moved})");
    assert!(worst < 2e-3, "GPU α differs from the CPU's by {worst:.2e}");
}

/// A crack band (`crack_band`, softening increments × dx/ℓ) reaches the GPU through the
/// material's `extra.z`: the NACC cubes, pulled apart so they soften, soften well beyond the
/// paper's law on the CPU, and the GPU's α follows the CPU's within the NACC tolerance.
#[test]
fn a_crack_band_softens_the_same_on_the_gpu() {
    let Some(ctx) = context() else { return };
    let (mut config, mut setup) = scene(false, 20, 2e-4);
    for i in 0..setup.len() {
        if (2..5).contains(&setup.material_ids[i]) {
            let c = 0.125 + 0.25 * (setup.material_ids[i] % 4) as f32;
            let o = [setup.positions[i][0] - c, setup.positions[i][1] - 0.25, setup.positions[i][2] - 0.15];
            setup.velocities[i] = o.map(|d| 12.0 * d);
        }
    }
    let plain = config.clone();
    for m in 2..5 {
        config.materials[m].crack_band = Some(DX / 5.0);
        config.materials[m].softening_scale = 5.0;
    }
    let alphas = |config: SimConfig| {
        let mut cpu = CpuSolver::new(config, setup.clone()).expect("cpu");
        cpu.advance_frame().expect("cpu frame");
        let cp = cpu.particles();
        let mut out = vec![0.0f32; setup.len()];
        for i in 0..setup.len() {
            out[cp.id[i] as usize] = cp.plastic[i];
        }
        out
    };
    let (paper, banded) = (alphas(plain), alphas(config.clone()));
    let mut gpu = GpuSolver::with_atomics(ctx, config, setup, None).expect("gpu");
    gpu.advance_frame().expect("gpu frame");
    let gs = gpu.state();
    let soft = |a: &[f32]| (250..625).map(|i| (a[i] + 0.01).max(0.0)).sum::<f32>();
    let worst = (250..625).map(|i| (banded[i] - gs.plastic[i]).abs()).fold(0.0f32, f32::max);
    let largest = (250..625).map(|i| banded[i] + 0.01).fold(0.0f32, f32::max);
    eprintln!(
        "crack band: Σ softening paper {:.3e}, banded {:.3e} (CPU), largest Δα {largest:.3e}, worst |Δα| GPU vs CPU {worst:.2e}",
        soft(&paper),
        soft(&banded)
    );
    assert!(soft(&paper) > 1e-3, "the pulled cubes never softened");
    assert!(soft(&banded) > 2.0 * soft(&paper), "the band did not scale the softening on the CPU");
    assert!(worst < 2e-3 + 0.01 * largest, "GPU α differs from the CPU's by {worst:.2e}");
}

/// One frame of `setup` on the CPU and the GPU: both frames, and the largest position (in cells)
/// and velocity (m/s) difference between them.
fn one_frame_on_both(
    ctx: GpuContext,
    config: SimConfig,
    setup: &ParticleSetup,
) -> (splatbake::sim::frames::FrameState, splatbake::sim::frames::FrameState, f32, f32) {
    let mut cpu = CpuSolver::new(config.clone(), setup.clone()).expect("cpu");
    let mut gpu = GpuSolver::with_context(ctx, config, setup.clone()).expect("gpu");
    let (fc, fg) = (cpu.advance_frame().expect("cpu frame"), gpu.advance_frame().expect("gpu frame"));
    let (mut dx, mut dv) = (0.0f32, 0.0f32);
    for i in 0..setup.len() {
        for a in 0..3 {
            dx = dx.max((fc.positions[i][a] - fg.positions[i][a]).abs() / DX);
            dv = dv.max((fc.velocities[i][a] - fg.velocities[i][a]).abs());
        }
    }
    (fc, fg, dx, dv)
}

/// Rotation and mesh colliders (`shaders/colliders.wgsl` against `sim::colliders`): a closed box
/// mesh turning about z on a slerped path, an oriented thin wall spinning at constant ω and a
/// spinning sphere, each with a cube of particles moving into it. After 20 substeps the GPU
/// must agree with the CPU to the contact test's tolerances (positions 2e-4 dx, velocities
/// 2e-4 m/s: the fields are the same numbers, sampled in f32 on one side and f64 on the other)
/// and leave no particle more than half a cell inside any of them.
#[test]
fn rotating_colliders_on_the_gpu_match_the_cpu() {
    let Some(ctx) = context() else { return };
    let (mut config, _) = scene(true, 20, 2e-4);
    config.materials.truncate(1);
    // A 0.2 × 0.06 × 0.1 m box mesh about (0.25, 0.5, 0.15), a quarter turn about z in 0.5 s.
    let (lo, hi) = ([0.15f64, 0.47, 0.1], [0.35f64, 0.53, 0.2]);
    let v: Vec<[f64; 3]> = (0..8)
        .map(|i| {
            [
                if i & 1 == 1 { hi[0] } else { lo[0] },
                if i & 2 == 2 { hi[1] } else { lo[1] },
                if i & 4 == 4 { hi[2] } else { lo[2] },
            ]
        })
        .collect();
    let quads = [[0u32, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let t: Vec<[u32; 3]> = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    let mesh = splatbake::sim::mesh_sdf::MeshCollider::new([0.25, 0.5, 0.15], t, vec![v], vec![0.0], 0)
        .expect("mesh")
        .with_grid(DX as f64);
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let rows = vec![vec![0.0, 0.25, 0.5, 0.15, 1.0, 0.0, 0.0, 0.0], vec![0.5, 0.25, 0.5, 0.15, h, 0.0, 0.0, h]];
    let q30 = [15f32.to_radians().cos(), 0.0, 0.0, 15f32.to_radians().sin()];
    config.colliders = vec![
        config.colliders[0].clone(),
        config.colliders[1].clone(),
        ColliderParams {
            shape: ColliderShape::Mesh(std::sync::Arc::new(mesh)),
            mode: BoundaryMode::Separate,
            friction: 0.4,
            motion: Motion::resolve(&[0.0; 3], &[0.0; 3], Some(&rows), 2).expect("path"),
        },
        ColliderParams {
            shape: ColliderShape::Box { center: [0.6, 0.5, 0.15], half_size: [0.01, 0.12, 0.08], rotation: q30 },
            mode: BoundaryMode::Slip,
            friction: 0.3,
            motion: Motion::Constant { velocity: [0.0; 3], angular_velocity: [0.0, 0.0, 3.0] },
        },
        ColliderParams {
            shape: ColliderShape::Sphere { center: [0.85, 0.5, 0.15], radius: 0.05 },
            mode: BoundaryMode::Sticky,
            friction: 0.0,
            motion: Motion::Constant { velocity: [0.0; 3], angular_velocity: [0.0, 4.0, 0.0] },
        },
    ];
    let sp = DX / 2.0;
    let mut setup = ParticleSetup::default();
    // Cubes just in front of each collider (−y side), moving into it at 1 m/s.
    for (cx, face) in [(0.3f32, 0.47f32), (0.6, 0.49), (0.85, 0.45)] {
        for i in 0..6 {
            for j in 0..6 {
                for k in 0..6 {
                    let y = face + 0.3 * DX - j as f32 * sp;
                    setup.positions.push([cx + (i as f32 - 2.5) * sp, y, 0.12 + k as f32 * sp]);
                    setup.velocities.push([0.0, 1.0, 0.0]);
                    setup.volumes.push(sp * sp * sp);
                    setup.material_ids.push(0);
                }
            }
        }
    }
    let colliders = config.colliders.clone();
    let (_, fg, dx, dv) = one_frame_on_both(ctx, config, &setup);
    let t = fg.diagnostics.time;
    let (mut touched, mut depth) = (0usize, f64::NEG_INFINITY);
    for c in &colliders[2..] {
        let placed = splatbake::sim::colliders::place(c, t);
        for (p0, p) in setup.positions.iter().zip(&fg.positions) {
            if let Some((phi, _, _)) = placed.sdf(p.map(|a| a as f64)) {
                depth = depth.max(-phi / DX as f64);
                touched += (phi < 0.5 * DX as f64 && (p[1] - p0[1]).abs() > 0.0) as usize;
            }
        }
    }
    eprintln!(
        "rotating colliders: |dx|/dx {dx:.2e}  |dv| {dv:.2e}  deepest {depth:.3} dx, {touched} particles at a surface"
    );
    assert!(touched > 50, "the cubes must reach the colliders ({touched} at a surface)");
    assert!(dx < 2e-4 && dv < 2e-4, "GPU rotating colliders differ from the CPU's: |dx|/dx {dx:e}, |dv| {dv:e}");
    assert!(depth <= 0.5, "a particle ended inside a collider: {depth} dx");
}

/// A deforming mesh collider on the GPU (its field and surface velocity rebuilt on the host for
/// every substep's end time, as the CPU backend builds them, and uploaded per batch): a closed
/// box whose −y face advances at 1 m/s between the two frames of a sequence while the rest of
/// the box stays, and a cube of particles moving into that face at 1 m/s. After 20 substeps (three
/// batches, the mesh buffers grown on the first) the GPU must agree with the CPU to 2e-5 dx in
/// position and 2e-5 m/s in velocity (measured on lavapipe: 1e-6 each; the fields are the same
/// numbers, sampled in f32 on one side and f64 on the other), and the cube's
/// front layers must have been turned back by the moving face (their mean y velocity below
/// zero: a still face would only stop them; the face's velocity, which the GPU reads from the
/// uploaded field, turns them).
#[test]
fn a_deforming_mesh_collider_on_the_gpu_matches_the_cpu() {
    let Some(ctx) = context() else { return };
    let (mut config, _) = scene(true, 20, 2e-4);
    config.materials.truncate(1);
    config.gravity = [0.0; 3];
    let (lo, hi) = ([0.4f64, 0.47, 0.1], [0.6f64, 0.6, 0.2]);
    let corners = |front: f64| -> Vec<[f64; 3]> {
        (0..8)
            .map(|i| {
                [
                    if i & 1 == 1 { hi[0] } else { lo[0] },
                    if i & 2 == 2 { hi[1] } else { front },
                    if i & 4 == 4 { hi[2] } else { lo[2] },
                ]
            })
            .collect()
    };
    let quads = [[0u32, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let t: Vec<[u32; 3]> = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    // The front face from y = 0.47 to 0.42 in 0.05 s: −1 m/s.
    let frames = vec![corners(lo[1]), corners(lo[1] - 0.05)];
    let mesh = splatbake::sim::mesh_sdf::MeshCollider::new([0.5, 0.5, 0.15], t, frames, vec![0.0, 0.05], 0)
        .expect("mesh")
        .with_grid(DX as f64);
    assert!(mesh.is_deforming());
    config.colliders = vec![
        config.colliders[0].clone(),
        config.colliders[1].clone(),
        ColliderParams {
            shape: ColliderShape::Mesh(std::sync::Arc::new(mesh)),
            mode: BoundaryMode::Slip,
            friction: 0.3,
            motion: Motion::Static,
        },
    ];
    let sp = DX / 2.0;
    let mut setup = ParticleSetup::default();
    for i in 0..8 {
        for j in 0..6 {
            for k in 0..6 {
                setup.positions.push([
                    0.5 + (i as f32 - 3.5) * sp,
                    0.47 + 0.3 * DX - j as f32 * sp,
                    0.12 + k as f32 * sp,
                ]);
                setup.velocities.push([0.0, 1.0, 0.0]);
                setup.volumes.push(sp * sp * sp);
                setup.material_ids.push(0);
            }
        }
    }
    let colliders = config.colliders.clone();
    let (_, fg, dx, dv) = one_frame_on_both(ctx, config, &setup);
    let t = fg.diagnostics.time;
    let placed = splatbake::sim::colliders::place(&colliders[2], t);
    let depth = fg
        .positions
        .iter()
        .filter_map(|p| placed.sdf(p.map(|a| a as f64)))
        .map(|(phi, _, _)| -phi / DX as f64)
        .fold(f64::NEG_INFINITY, f64::max);
    let front: Vec<f64> = setup
        .positions
        .iter()
        .zip(&fg.velocities)
        .filter(|(p, _)| p[1] > 0.47 - sp)
        .map(|(_, v)| v[1] as f64)
        .collect();
    let vy = front.iter().sum::<f64>() / front.len() as f64;
    eprintln!(
        "deforming mesh: |dx|/dx {dx:.2e}  |dv| {dv:.2e}  deepest {depth:.3} dx, mean vy {vy:.3} m/s at t {t:.4} s"
    );
    assert!(dx < 2e-5 && dv < 2e-5, "GPU deforming mesh differs from the CPU's: |dx|/dx {dx:e}, |dv| {dv:e}");
    assert!(vy < 0.0, "the advancing face did not turn the cube's front back (mean vy {vy} m/s)");
    assert!(depth <= 0.5, "a particle ended inside the deforming mesh: {depth} dx");
}
