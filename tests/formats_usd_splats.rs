//! USD `ParticleField3DGaussianSplat` as an input: a stage authored here with usd-core (as
//! Omniverse and Houdini write it: a transformed Xform, Y-up) converts to the Gaussians an
//! independent evaluation of the stage's transform predicts, SH included; a damaged field fails
//! naming the prim and the attribute, with nothing written.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

const AUTHOR: &str = r#"
import sys
from pxr import Gf, Usd, UsdGeom, UsdVol, Vt
stage = Usd.Stage.CreateNew(sys.argv[1])
UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
UsdGeom.SetStageMetersPerUnit(stage, 1.0)
xf = UsdGeom.Xform.Define(stage, "/World")
xf.AddTranslateOp().Set(Gf.Vec3d(1.0, 2.0, 3.0))
xf.AddRotateYOp().Set(90.0)
xf.AddScaleOp().Set(Gf.Vec3f(2.0, 2.0, 2.0))
f = UsdVol.ParticleField3DGaussianSplat.Define(stage, "/World/Splats")
f.CreatePositionsAttr().Set(Vt.Vec3fArray([(0.1, 0.0, 0.0), (0.0, 0.2, 0.0), (0.0, 0.0, 0.3)]))
f.CreateOrientationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0), Gf.Quatf(0.8, 0.6, 0, 0), Gf.Quatf(0.6, 0, 0, 0.8)]))
f.CreateScalesAttr().Set(Vt.Vec3fArray([(0.01, 0.02, 0.03)] * 3))
f.CreateOpacitiesAttr().Set(Vt.FloatArray([0.5, 0.25, 0.9]))
f.CreateRadianceSphericalHarmonicsDegreeAttr().Set(1)
coeffs = []
for i in range(3):
    coeffs += [(0.1 * i, 0.2, -0.1), (0.3, -0.2, 0.1), (0.0, 0.25, -0.3), (-0.2, 0.1, 0.4)]
if len(sys.argv) > 2:
    coeffs = coeffs[:-1]
f.CreateRadianceSphericalHarmonicsCoefficientsAttr().Set(Vt.Vec3fArray(coeffs))
stage.GetRootLayer().Save()
"#;

/// The stage's transform, worked out here: p ↦ t + R_y(90°) · 2p in Y-up, then Y-up → PLY axes
/// (x, −y, −z), the map every splat reader's output uses.
fn expected_position(p: [f32; 3]) -> [f32; 3] {
    let r = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0);
    let w = Vector3::new(1.0, 2.0, 3.0) + r * (Vector3::from(p) * 2.0);
    [w.x, -w.y, -w.z]
}

/// Authors the stage (`extra` args to the script: "short" drops a coefficient) as `NAME.usda`
/// in `dir` and converts it to `NAME.ply`; returns the output path and the run.
fn author_and_convert(py: &Path, dir: &Path, name: &str, extra: &str) -> (PathBuf, Output) {
    let stage = dir.join(format!("{name}.usda"));
    let mut args = vec![stage.to_str().unwrap()];
    args.extend((!extra.is_empty()).then_some(extra));
    common::run_python(py, AUTHOR, &args);
    let out = dir.join(format!("{name}.ply"));
    let run = common::splatbake()
        .args(["--progress", "none", "convert"])
        .arg(&stage)
        .arg("-o")
        .arg(&out)
        .env("SPLATBAKE_PYTHON", py)
        .output()
        .unwrap();
    (out, run)
}

#[test]
fn a_particle_field_stage_converts_to_the_gaussians_its_transform_predicts() {
    let Some(py) = common::python_with(&["pxr"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let (out, run) = author_and_convert(&py, dir.path(), "field", "");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let c = splatbake::formats::read_cloud(&out).unwrap();
    assert_eq!((c.len(), c.sh_degree), (3, 1));
    let local = [[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3]];
    // World rotation in PLY axes: the 180° turn about x after R_y(90°).
    let to_ply = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f32::consts::PI);
    let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f32::consts::FRAC_PI_2);
    let quats = [[1.0, 0.0, 0.0, 0.0], [0.8, 0.6, 0.0, 0.0], [0.6, 0.0, 0.0, 0.8]];
    for i in 0..3 {
        let want = expected_position(local[i]);
        assert!((0..3).all(|a| (c.positions[i][a] - want[a]).abs() < 1e-5), "{i}: {:?} vs {want:?}", c.positions[i]);
        assert!(
            (0..3).all(|a| (c.scales[i][a] / ([0.01, 0.02, 0.03][a] * 2.0) - 1.0).abs() < 1e-4),
            "{:?}",
            c.scales[i]
        );
        assert!((c.opacities[i] - [0.5, 0.25, 0.9][i]).abs() < 1e-5);
        // Orientation: the covariance (Y-up → PLY) · R_y · R_q · S² · (…)ᵀ, which does not
        // depend on which of the equivalent quaternions a reader picks.
        let q = quats[i];
        let src = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
        let s2 = Matrix3::from_diagonal(&Vector3::from(c.scales[i]).map(|v| v * v));
        let want = (to_ply * ry * src).to_rotation_matrix().into_inner();
        let g = c.rotations[i];
        let got = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(g[0], g[1], g[2], g[3]));
        let got = got.to_rotation_matrix().into_inner();
        let (a, b) = (want * s2 * want.transpose(), got * s2 * got.transpose());
        assert!((a - b).abs().max() < 1e-8, "{i}: covariance {b} vs {a}");
        // Radiance: the output seen from d equals the stage's splat seen from the direction d
        // maps back to in its own frame.
        let dc = [0.1 * i as f32, 0.2, -0.1];
        let rest = [0.3, -0.2, 0.1, 0.0, 0.25, -0.3, -0.2, 0.1, 0.4];
        assert!((0..3).all(|a| (c.sh_dc[i][a] - dc[a]).abs() < 1e-6));
        let d = Vector3::new(0.48f32, -0.6, 0.64);
        let back = (to_ply * ry).inverse() * d;
        let ours = splatbake::gaussians::sh::evaluate(1, dc, c.sh_rest_of(i), [d.x, d.y, d.z]);
        let theirs = splatbake::gaussians::sh::evaluate(1, dc, &rest, [back.x, back.y, back.z]);
        assert!((0..3).all(|a| (ours[a] - theirs[a]).abs() < 1e-4), "{i}: {ours:?} vs {theirs:?}");
    }
}

#[test]
fn a_damaged_particle_field_fails_naming_the_prim_and_attribute() {
    let Some(py) = common::python_with(&["pxr"]) else { return };
    let dir = tempfile::tempdir().unwrap();
    let (out, run) = author_and_convert(&py, dir.path(), "short", "short");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("short.usda")
            && stderr.contains("/World/Splats")
            && stderr.contains("sphericalHarmonicsCoefficients"),
        "{stderr}"
    );
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "something was left behind");
}
