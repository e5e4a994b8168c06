//! Parsing and semantic validation of scene files, every error located by line and column.

use std::path::{Path, PathBuf};

use thiserror::Error;
use toml::de::{DeTable, DeValue};

use super::schema::{Collider, Light, ModelKind, Scene, SegmentRule};

#[derive(Debug, Error)]
pub enum SceneError {
    #[error("{path}: cannot read scene file: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Syntax errors, unknown keys and wrong types; toml's message carries line, column and a snippet.
    #[error("{path}: {message}")]
    Syntax { path: PathBuf, message: String },
    #[error("{path}:{line}:{column}: `{key}`: {message}")]
    Invalid { path: PathBuf, line: usize, column: usize, key: String, message: String },
}

/// One step of a key path into the document, for locating semantic errors.
enum Seg<'a> {
    Key(&'a str),
    Index(usize),
}

/// 1-based line and column of the value at `path`, falling back to its nearest located parent.
fn locate(source: &str, path: &[Seg]) -> (usize, usize) {
    let Ok(table) = DeTable::parse(source) else {
        return (1, 1);
    };
    let mut span = table.span();
    let root = toml::Spanned::new(span.clone(), DeValue::Table(table.into_inner()));
    let mut node = &root;
    for seg in path {
        let next = match seg {
            Seg::Key(k) => node.get_ref().get(*k),
            Seg::Index(i) => node.get_ref().get(*i),
        };
        match next {
            Some(n) => {
                span = n.span();
                node = n;
            }
            None => break,
        }
    }
    line_column(source, span.start)
}

fn line_column(source: &str, offset: usize) -> (usize, usize) {
    let before = &source[..offset.min(source.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Reads and validates a scene file. Relative `source` paths stay relative; resolve them with
/// [`resolve_source`] against the scene file's folder.
pub fn load_scene(path: &Path) -> Result<Scene, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Read { path: path.to_path_buf(), source })?;
    let scene = parse_scene(&text, path)?;
    check_sources_exist(&scene, &text, path)?;
    Ok(scene)
}

/// A scene that names a missing file fails here, before any stage runs.
fn check_sources_exist(scene: &Scene, text: &str, path: &Path) -> Result<(), SceneError> {
    for (i, o) in scene.objects.iter().enumerate() {
        let Some(source) = &o.source else { continue };
        let resolved = resolve_source(path, source);
        if !resolved.is_file() {
            let (line, column) = locate(text, &[Seg::Key("objects"), Seg::Index(i), Seg::Key("source")]);
            return Err(SceneError::Invalid {
                path: path.to_path_buf(),
                line,
                column,
                key: format!("objects[{i}].source"),
                message: format!("source file {} does not exist", resolved.display()),
            });
        }
    }
    for (i, c) in scene.colliders.iter().enumerate() {
        let Collider::Mesh { source, .. } = c else { continue };
        let resolved = resolve_source(path, source);
        // A `name_####.obj` sequence is checked frame by frame when it is read.
        if !source.contains('#') && !resolved.is_file() {
            let (line, column) = locate(text, &[Seg::Key("colliders"), Seg::Index(i), Seg::Key("source")]);
            return Err(SceneError::Invalid {
                path: path.to_path_buf(),
                line,
                column,
                key: format!("colliders[{i}].source"),
                message: format!("collider mesh {} does not exist", resolved.display()),
            });
        }
    }
    Ok(())
}

/// A source path of the scene resolved against the scene file's folder.
pub fn resolve_source(scene_path: &Path, source: &str) -> PathBuf {
    let p = Path::new(source);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        scene_path.parent().unwrap_or(Path::new(".")).join(p)
    }
}

/// Parses scene text; `path` only names the file in errors.
pub fn parse_scene(text: &str, path: &Path) -> Result<Scene, SceneError> {
    let scene: Scene = toml::from_str(text)
        .map_err(|e| SceneError::Syntax { path: path.to_path_buf(), message: e.to_string().trim_end().to_string() })?;
    validate(&scene, text, path)?;
    Ok(scene)
}

/// Builds the error for a bad value, with the line and column of its key in the file.
struct Fail<'a> {
    text: &'a str,
    path: &'a Path,
}

impl Fail<'_> {
    fn at(&self, segs: &[Seg], key: String, message: String) -> Result<(), SceneError> {
        let (line, column) = locate(self.text, segs);
        Err(SceneError::Invalid { path: self.path.to_path_buf(), line, column, key, message })
    }
}

fn validate(scene: &Scene, text: &str, path: &Path) -> Result<(), SceneError> {
    let fail = Fail { text, path };
    validate_simulation(scene, &fail)?;
    validate_materials(scene, &fail)?;
    validate_objects(scene, &fail)?;
    validate_colliders_lights_camera(scene, &fail)
}

fn validate_simulation(scene: &Scene, fail: &Fail) -> Result<(), SceneError> {
    let fail = |segs: &[Seg], key: String, message: String| fail.at(segs, key, message);
    let sim = &scene.simulation;
    if let Some(dx) = sim.dx {
        if !(dx.is_finite() && dx > 0.0) {
            return fail(
                &[Seg::Key("simulation"), Seg::Key("dx")],
                "simulation.dx".into(),
                format!("must be a positive length in metres, got {dx}"),
            );
        }
    }
    if !(sim.fps.is_finite() && sim.fps > 0.0) {
        return fail(
            &[Seg::Key("simulation"), Seg::Key("fps")],
            "simulation.fps".into(),
            format!("must be positive, got {}", sim.fps),
        );
    }
    if !(sim.cfl > 0.0 && sim.cfl <= 1.0) {
        return fail(
            &[Seg::Key("simulation"), Seg::Key("cfl")],
            "simulation.cfl".into(),
            format!("must be in (0, 1], got {}", sim.cfl),
        );
    }
    if let Some(dt) = sim.substep {
        if !(dt.is_finite() && dt > 0.0) {
            return fail(
                &[Seg::Key("simulation"), Seg::Key("substep")],
                "simulation.substep".into(),
                format!("must be a positive time in seconds, got {dt}"),
            );
        }
    }
    if let Some(dt) = sim.max_substep {
        if !(dt.is_finite() && dt > 0.0) {
            return fail(
                &[Seg::Key("simulation"), Seg::Key("max_substep")],
                "simulation.max_substep".into(),
                format!("must be a positive time in seconds, got {dt}"),
            );
        }
    }
    if let (Some(lo), Some(hi)) = (sim.domain_min, sim.domain_max) {
        if (0..3).any(|a| lo[a] >= hi[a]) {
            return fail(
                &[Seg::Key("simulation"), Seg::Key("domain_max")],
                "simulation.domain_max".into(),
                format!("must exceed domain_min on every axis: {lo:?} vs {hi:?}"),
            );
        }
    }
    if sim.gravity.iter().any(|g| !g.is_finite()) {
        return fail(
            &[Seg::Key("simulation"), Seg::Key("gravity")],
            "simulation.gravity".into(),
            "must be finite".into(),
        );
    }
    Ok(())
}

fn validate_materials(scene: &Scene, fail: &Fail) -> Result<(), SceneError> {
    let fail = |segs: &[Seg], key: String, message: String| fail.at(segs, key, message);
    for (i, m) in scene.materials.iter().enumerate() {
        let at = |key: &'static str| [Seg::Key("materials"), Seg::Index(i), Seg::Key(key)];
        let name = |key: &str| format!("materials[{i}].{key}");
        if scene.materials[..i].iter().any(|o| o.name == m.name) {
            return fail(&at("name"), name("name"), format!("material `{}` is defined twice", m.name));
        }
        if !(m.youngs_modulus.is_finite() && m.youngs_modulus > 0.0) {
            return fail(&at("E"), name("E"), format!("Young's modulus must be positive, got {}", m.youngs_modulus));
        }
        if !(m.nu > -1.0 && m.nu < 0.5) {
            return fail(&at("nu"), name("nu"), format!("Poisson's ratio must be in (-1, 0.5), got {}", m.nu));
        }
        if !(m.rho.is_finite() && m.rho > 0.0) {
            return fail(&at("rho"), name("rho"), format!("density must be positive, got {}", m.rho));
        }
        if !(m.k > 0.0) {
            return fail(&at("k"), name("k"), format!("return-map exponent must be positive (or inf), got {}", m.k));
        }
        if m.model == ModelKind::Nacc {
            if let Some(beta) = m.beta {
                if beta < 0.0 {
                    return fail(&at("beta"), name("beta"), format!("cohesion beta must be >= 0, got {beta}"));
                }
            }
            if let Some(mm) = m.m {
                if mm <= 0.0 {
                    return fail(&at("M"), name("M"), format!("critical-state slope M must be positive, got {mm}"));
                }
            }
        }
        // NACC-only positive parameters: (key, value, what it is, what a valid value is).
        let nacc_only = [
            (
                "weibull_modulus",
                m.weibull_modulus,
                "a strength field is NACC's (its α0 varies)",
                "Weibull modulus must be positive",
            ),
            (
                "crack_band",
                m.crack_band,
                "a crack band scales NACC's softening",
                "crack-band length must be a positive length in m",
            ),
        ];
        for (key, value, whose, valid) in nacc_only {
            let Some(v) = value else { continue };
            if m.model != ModelKind::Nacc {
                return fail(&at(key), name(key), format!("{whose}; this material is not `nacc`"));
            }
            if !(v.is_finite() && v > 0.0) {
                return fail(&at(key), name(key), format!("{valid}, got {v}"));
            }
        }
        for (key, given) in [("flaw_length", m.flaw_length.is_some()), ("flaw_seed", m.flaw_seed.is_some())] {
            if given && m.weibull_modulus.is_none() {
                return fail(&at(key), name(key), "belongs to a strength field: give `weibull_modulus` too".into());
            }
        }
        if let Some(l) = m.flaw_length {
            if !(l.is_finite() && l > 0.0) {
                let msg = format!("flaw length must be a positive length in m, got {l}");
                return fail(&at("flaw_length"), name("flaw_length"), msg);
            }
        }
        if let Some(phi) = m.friction_angle_deg {
            if !(0.0..90.0).contains(&phi) {
                return fail(
                    &at("friction_angle_deg"),
                    name("friction_angle_deg"),
                    format!("must be in [0, 90) degrees, got {phi}"),
                );
            }
        }
    }
    Ok(())
}

fn validate_objects(scene: &Scene, fail: &Fail) -> Result<(), SceneError> {
    let fail = |segs: &[Seg], key: String, message: String| fail.at(segs, key, message);
    let material_known = |n: &str| scene.materials.iter().any(|m| m.name == n);
    let known_list = || scene.materials.iter().map(|m| m.name.as_str()).collect::<Vec<_>>().join(", ");
    for (i, o) in scene.objects.iter().enumerate() {
        let at = |key: &'static str| [Seg::Key("objects"), Seg::Index(i), Seg::Key(key)];
        let name = |key: &str| format!("objects[{i}].{key}");
        if scene.objects[..i].iter().any(|p| p.name == o.name) {
            return fail(&at("name"), name("name"), format!("object `{}` is defined twice", o.name));
        }
        match (&o.source, &o.shape) {
            (Some(_), Some(_)) => {
                return fail(&at("shape"), name("shape"), "give either `source` or `shape`, not both".into())
            }
            (None, None) => {
                return fail(
                    &[Seg::Key("objects"), Seg::Index(i)],
                    name("source"),
                    "needs a `source` file or a built-in `shape`".into(),
                )
            }
            _ => {}
        }
        if !material_known(&o.material) {
            return fail(
                &at("material"),
                name("material"),
                format!("unknown material `{}` (defined: {})", o.material, known_list()),
            );
        }
        if !(o.transform.scale.is_finite() && o.transform.scale > 0.0) {
            return fail(
                &at("transform"),
                name("transform.scale"),
                format!("must be positive, got {}", o.transform.scale),
            );
        }
        for (j, rule) in o.segments.iter().enumerate() {
            if !material_known(rule.material()) {
                return fail(
                    &[Seg::Key("objects"), Seg::Index(i), Seg::Key("segments"), Seg::Index(j), Seg::Key("material")],
                    format!("objects[{i}].segments[{j}].material"),
                    format!("unknown material `{}` (defined: {})", rule.material(), known_list()),
                );
            }
            if let SegmentRule::Kmeans { clusters, cluster, .. } = rule {
                if *clusters == 0 || cluster >= clusters {
                    return fail(
                        &[Seg::Key("objects"), Seg::Index(i), Seg::Key("segments"), Seg::Index(j), Seg::Key("cluster")],
                        format!("objects[{i}].segments[{j}].cluster"),
                        format!("cluster {cluster} is not among 0..{clusters}"),
                    );
                }
            }
        }
        for (j, pin) in o.pins.iter().enumerate() {
            if let Some(path) = &pin.path {
                let segs = [Seg::Key("objects"), Seg::Index(i), Seg::Key("pins"), Seg::Index(j), Seg::Key("path")];
                validate_path_rows(&path.keyframes, &format!("objects[{i}].pins[{j}].path.keyframes"), &segs, &fail)?;
            }
        }
    }
    Ok(())
}

/// Reports a bad value at a key path (the validators' `fail`).
type FailAt<'a> = dyn Fn(&[Seg], String, String) -> Result<(), SceneError> + 'a;

/// The one rule for keyframed paths (collider `path`s and `[[objects.pins]]` paths): every row
/// `[t, x, y, z]` or every row `[t, x, y, z, qw, qx, qy, qz]`, finite, times increasing
/// strictly, quaternions non-zero. `key` is the path's `keyframes` key (e.g.
/// `colliders[2].path.keyframes`); a bad row is named by its index after it.
fn validate_path_rows(rows: &[Vec<f32>], key: &str, segs: &[Seg], fail: &FailAt) -> Result<(), SceneError> {
    let row_key = |j: usize| format!("{key}[{j}]");
    if rows.is_empty() {
        return fail(segs, key.to_string(), "needs at least one keyframe".into());
    }
    let width = rows[0].len();
    for (j, r) in rows.iter().enumerate() {
        if !(r.len() == 4 || r.len() == 8) || r.len() != width {
            return fail(
                segs,
                row_key(j),
                format!(
                    "has {} values; every row must be [t, x, y, z], or every row [t, x, y, z, qw, qx, qy, qz] \
                     (mixed rows are refused: a 4-value row between rotated ones has no clear orientation; \
                     the first row has {width})",
                    r.len()
                ),
            );
        }
        if r.iter().any(|c| !c.is_finite()) {
            return fail(segs, row_key(j), format!("must be finite, got {r:?}"));
        }
        if width == 8 && r[4..].iter().map(|c| c * c).sum::<f32>() < 1e-12 {
            return fail(segs, row_key(j), "the quaternion [qw, qx, qy, qz] is zero".into());
        }
        if j > 0 && r[0] <= rows[j - 1][0] {
            return fail(
                segs,
                row_key(j),
                format!("times must increase strictly, {} follows {}", r[0], rows[j - 1][0]),
            );
        }
    }
    Ok(())
}

fn validate_colliders_lights_camera(scene: &Scene, fail: &Fail) -> Result<(), SceneError> {
    let fail = |segs: &[Seg], key: String, message: String| fail.at(segs, key, message);
    for (i, c) in scene.colliders.iter().enumerate() {
        let at = |key: &'static str| [Seg::Key("colliders"), Seg::Index(i), Seg::Key(key)];
        let path = match c {
            Collider::Sphere { radius, path, .. } => {
                if *radius <= 0.0 {
                    return fail(
                        &at("radius"),
                        format!("colliders[{i}].radius"),
                        format!("must be positive, got {radius}"),
                    );
                }
                path
            }
            Collider::Box { path, rotation, .. } | Collider::Blade { path, rotation, .. } => {
                let n2: f32 = rotation.iter().map(|c| c * c).sum();
                if !(n2.is_finite() && n2 > 1e-12) {
                    return fail(
                        &at("rotation"),
                        format!("colliders[{i}].rotation"),
                        format!("must be a non-zero quaternion [w, x, y, z], got {rotation:?}"),
                    );
                }
                path
            }
            Collider::Mesh { path, fps, transform, animation, source, .. } => {
                if animation.as_ref().is_some_and(|a| a.is_empty() || source.contains('#')) {
                    return fail(
                        &at("animation"),
                        format!("colliders[{i}].animation"),
                        "names an animation of a glTF/GLB source (not empty, not a `#` sequence)".to_string(),
                    );
                }
                if fps.is_some_and(|f| !(f.is_finite() && f > 0.0)) {
                    return fail(&at("fps"), format!("colliders[{i}].fps"), format!("must be positive, got {fps:?}"));
                }
                if !(transform.scale.is_finite() && transform.scale > 0.0) {
                    return fail(
                        &at("transform"),
                        format!("colliders[{i}].transform.scale"),
                        format!("must be positive, got {}", transform.scale),
                    );
                }
                path
            }
            _ => &None,
        };
        if let Some(p) = path {
            validate_path_rows(&p.keyframes, &format!("colliders[{i}].path.keyframes"), &at("path"), &fail)?;
        }
    }
    for (i, l) in scene.lights.iter().enumerate() {
        if let Light::Spot { cone_deg, .. } = l {
            if !(*cone_deg > 0.0 && *cone_deg < 180.0) {
                return fail(
                    &[Seg::Key("lights"), Seg::Index(i), Seg::Key("cone_deg")],
                    format!("lights[{i}].cone_deg"),
                    format!("must be in (0, 180), got {cone_deg}"),
                );
            }
        }
    }
    if scene.render.shadow_catcher {
        let ground = scene.colliders.iter().any(|c| matches!(c, Collider::Ground { .. }));
        if !ground || scene.lights.is_empty() {
            return fail(
                &[Seg::Key("render"), Seg::Key("shadow_catcher")],
                "render.shadow_catcher".into(),
                "needs a `ground` collider (the plane it catches shadows on) and at least one light".into(),
            );
        }
    }
    for (key, value) in [("max_anisotropy", scene.render.max_anisotropy), ("max_stretch", scene.render.max_stretch)] {
        if let Some(v) = value {
            if !(v >= 1.0) {
                return fail(
                    &[Seg::Key("render"), Seg::Key(key)],
                    format!("render.{key}"),
                    format!("must be at least 1 (`inf` turns it off), got {v}"),
                );
            }
        }
    }
    if let Some(cam) = &scene.camera {
        if cam.width == 0 || cam.height == 0 || cam.width > 16384 || cam.height > 16384 {
            return fail(
                &[Seg::Key("camera"), Seg::Key("width")],
                "camera.width".into(),
                format!("image size {}x{} must be within 1..=16384", cam.width, cam.height),
            );
        }
        if let Some(path) = &cam.path {
            let k = &path.keyframes;
            let bad = k.is_empty()
                || k.iter().flatten().any(|v| !v.is_finite())
                || k.windows(2).any(|w| !(w[1][0] > w[0][0]));
            if bad {
                return fail(
                    &[Seg::Key("camera"), Seg::Key("path")],
                    "camera.path.keyframes".into(),
                    "needs at least one [t, px, py, pz, tx, ty, tz] row, finite, times increasing".into(),
                );
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
[[materials]]
name = "jelly"
model = "fixed_corotated"
E = 2000.0
nu = 0.45
rho = 1000.0

[[objects]]
name = "cube"
shape = { kind = "box", size = [0.2, 0.2, 0.2] }
material = "jelly"
"#;

    /// Pins and colliders share one path rule, and each error names its own key.
    #[test]
    fn pin_and_collider_paths_are_checked_by_one_rule() {
        let pin = |rows: &str| {
            format!("{MINIMAL}[[objects.pins]]\nselect = {{ by = \"box\", min = [-1, -1, -1], max = [1, 1, 1] }}\npath = {{ keyframes = {rows} }}\n")
        };
        let collider = |rows: &str| {
            format!("{MINIMAL}[[colliders]]\nkind = \"sphere\"\ncenter = [0, 0, 1]\nradius = 0.1\npath = {{ keyframes = {rows} }}\n")
        };
        let mixed = "[[0.0, 0.0, 0.0, 0.5], [1.0, 0.2, 0.0, 0.5, 0.7071068, 0.0, 0.0, 0.7071068]]";
        let backwards = "[[1.0, 0.0, 0.0, 0.5], [0.5, 0.2, 0.0, 0.5]]";
        for (text, key) in [
            (pin(mixed), "objects[0].pins[0].path.keyframes[1]"),
            (collider(mixed), "colliders[0].path.keyframes[1]"),
            (pin(backwards), "objects[0].pins[0].path.keyframes[1]"),
            (collider(backwards), "colliders[0].path.keyframes[1]"),
        ] {
            let err = parse_scene(&text, Path::new("s.toml")).unwrap_err().to_string();
            assert!(err.contains(key) && err.contains("s.toml"), "{err}");
        }
        parse_scene(&pin("[[0.0, 0.0, 0.0, 0.5], [1.0, 0.2, 0.0, 0.5]]"), Path::new("s.toml")).unwrap();
    }

    #[test]
    fn minimal_scene_parses() {
        let s = parse_scene(MINIMAL, Path::new("s.toml")).unwrap();
        assert_eq!(s.objects.len(), 1);
        assert_eq!(s.simulation.fps, 24.0);
    }

    #[test]
    fn unknown_key_names_line_and_column() {
        let text = MINIMAL.replace("rho = 1000.0", "rho = 1000.0\ndensity = 3.0");
        let err = parse_scene(&text, Path::new("s.toml")).unwrap_err().to_string();
        assert!(err.contains("s.toml"), "{err}");
        assert!(err.contains("line 8"), "{err}");
        assert!(err.contains("density"), "{err}");
    }

    #[test]
    fn missing_source_file_is_located() {
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("s.toml");
        let text = MINIMAL.replace("shape = { kind = \"box\", size = [0.2, 0.2, 0.2] }", "source = \"nope.ply\"");
        std::fs::write(&scene, text).unwrap();
        let err = load_scene(&scene).unwrap_err().to_string();
        assert!(err.contains("s.toml:11:10:"), "{err}");
        assert!(err.contains("nope.ply does not exist"), "{err}");
    }

    /// A crack band is NACC's and a positive length; the error names the file and the field.
    #[test]
    fn a_crack_band_is_checked() {
        let err =
            parse_scene(&MINIMAL.replace("rho = 1000.0", "rho = 1000.0\ncrack_band = 0.003"), Path::new("s.toml"))
                .unwrap_err()
                .to_string();
        assert!(err.contains("s.toml") && err.contains("crack_band") && err.contains("not `nacc`"), "{err}");
        let nacc = MINIMAL.replace("fixed_corotated", "nacc");
        let err = parse_scene(&nacc.replace("rho = 1000.0", "rho = 1000.0\ncrack_band = -1.0"), Path::new("s.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("crack_band") && err.contains("positive length"), "{err}");
        let scene = parse_scene(&nacc.replace("rho = 1000.0", "rho = 1000.0\ncrack_band = 0.003"), Path::new("s.toml"))
            .unwrap();
        assert_eq!(scene.materials[0].crack_band, Some(0.003));
    }

    #[test]
    fn unknown_material_is_located() {
        let text = MINIMAL.replace("material = \"jelly\"", "material = \"jely\"");
        let err = parse_scene(&text, Path::new("s.toml")).unwrap_err().to_string();
        assert!(err.starts_with("s.toml:12:12:"), "{err}");
        assert!(err.contains("unknown material `jely`"), "{err}");
    }
}
