//! The plan: which stages a scene needs and which it leaves out, each with the reason.
//! Every run report carries it, so "leave out what a scene does not need" is visible.

use serde::Serialize;

use super::schema::{OutputFormat, Scene};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StageDecision {
    Runs,
    LeftOut,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Stage {
    /// Stable machine name (`fill`, `relight`, `cache.vdb`, ...).
    pub name: &'static str,
    pub decision: StageDecision,
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Plan {
    pub stages: Vec<Stage>,
}

/// One stage per cache format, run when `[output].formats` asks for it.
fn cache_stages(scene: &Scene, stages: &mut Vec<Stage>) {
    for (name, format, what) in [
        ("cache.ply", OutputFormat::Ply, "PLY sequence"),
        ("cache.spz", OutputFormat::Spz, "SPZ sequence"),
        ("cache.sog", OutputFormat::Sog, "SOG sequence"),
        ("cache.mcap", OutputFormat::Mcap, "MCAP"),
        ("cache.splat4d", OutputFormat::Splat4d, "4D splat cache"),
        ("cache.viewer", OutputFormat::Viewer, "review page"),
        ("cache.vdb", OutputFormat::Vdb, "OpenVDB density/velocity (density splatting)"),
        ("cache.usd", OutputFormat::Usd, "USD"),
    ] {
        let on = scene.output.formats.contains(&format);
        stages.push(Stage {
            name,
            decision: if on { StageDecision::Runs } else { StageDecision::LeftOut },
            reason: if on { format!("{what} requested") } else { format!("{what} not requested in [output].formats") },
        });
    }
}

impl Plan {
    pub fn for_scene(scene: &Scene) -> Plan {
        let mut stages = Vec::new();
        let mut add = |name: &'static str, runs: bool, reason: String| {
            stages.push(Stage {
                name,
                decision: if runs { StageDecision::Runs } else { StageDecision::LeftOut },
                reason,
            });
        };
        let names = |pred: &dyn Fn(&super::Object) -> bool| {
            scene.objects.iter().filter(|o| pred(o)).map(|o| o.name.as_str()).collect::<Vec<_>>()
        };
        let is_mesh = |o: &super::Object| {
            o.source.as_deref().is_some_and(|s| crate::formats::sniff(std::path::Path::new(s)).is_mesh())
        };

        let meshes = names(&is_mesh);
        add(
            "mesh_to_gaussians",
            !meshes.is_empty(),
            if meshes.is_empty() { "no mesh sources".into() } else { format!("mesh sources: {}", meshes.join(", ")) },
        );
        let filled = names(&|o| o.fill);
        add(
            "fill",
            !filled.is_empty(),
            if filled.is_empty() {
                "no object asks for `fill` (built-in shapes are seeded solid)".into()
            } else {
                format!("filling {}", filled.join(", "))
            },
        );
        let textured = names(&|o| o.texture.is_some());
        add(
            "interior_texture",
            !textured.is_empty(),
            if textured.is_empty() {
                "no object has a `texture` recipe".into()
            } else {
                format!("texturing {}", textured.join(", "))
            },
        );
        let segmented = names(&|o| !o.segments.is_empty());
        add(
            "segment",
            !segmented.is_empty(),
            if segmented.is_empty() {
                "every object has a single material".into()
            } else {
                format!("segmenting {}", segmented.join(", "))
            },
        );

        let used: Vec<&super::Material> = scene
            .materials
            .iter()
            .filter(|m| {
                scene.objects.iter().any(|o| o.material == m.name || o.segments.iter().any(|r| r.material() == m.name))
            })
            .collect();
        let simulate = !scene.objects.is_empty() && scene.simulation.frames > 0;
        add(
            "simulate",
            simulate,
            if simulate {
                format!(
                    "{} frames at {} fps on the {:?} backend",
                    scene.simulation.frames, scene.simulation.fps, scene.simulation.backend
                )
                .to_lowercase()
            } else {
                "no objects or zero frames".into()
            },
        );
        let plastic: Vec<&str> = used.iter().filter(|m| m.model.has_plastic_state()).map(|m| m.name.as_str()).collect();
        add(
            "plastic_state",
            simulate && !plastic.is_empty(),
            if plastic.is_empty() {
                "elastic-only scene: no per-particle plastic state is stored".into()
            } else {
                format!("plastic materials: {}", plastic.join(", "))
            },
        );
        add(
            "colliders",
            simulate && !scene.colliders.is_empty(),
            if scene.colliders.is_empty() {
                "no colliders: only the domain boundary".into()
            } else {
                format!("{} colliders", scene.colliders.len())
            },
        );

        let wants = |f: OutputFormat| scene.output.formats.contains(&f);
        let images = wants(OutputFormat::Png) || wants(OutputFormat::Exr);
        let camera = scene.camera.is_some();
        // Eq. 12's specular term needs a view point, so relighting needs the scene camera too.
        let lights = !scene.lights.is_empty();
        let relight = lights && camera;
        let why_not = if lights { "the scene has lights but no camera (eq. 12 needs a view point)" } else { "" };
        add(
            "normals",
            relight,
            match (relight, lights) {
                (true, _) => "PCA normals every frame for relighting".into(),
                (false, false) => "no lights: normals are not needed".into(),
                (false, true) => format!("{why_not}: normals are not needed"),
            },
        );
        add(
            "relight",
            relight,
            match (relight, lights) {
                (true, _) => format!(
                    "{} lights, Blinn-Phong (eq. 12) with shadows; relit splats in relit/frame_NNNN.ply",
                    scene.lights.len()
                ),
                (false, false) => "no lights in the scene".into(),
                (false, true) => why_not.into(),
            },
        );
        add(
            "render_images",
            images && camera,
            match (images, camera) {
                (false, _) => "no png/exr output requested".into(),
                (true, false) => "png/exr requested but the scene has no camera".into(),
                (true, true) if relight => "relit image sequence from the scene camera in images/".into(),
                (true, true) => "image sequence from the scene camera in images/ (unlit: SH colours)".into(),
            },
        );
        cache_stages(scene, &mut stages);
        Plan { stages }
    }

    pub fn runs(&self, name: &str) -> bool {
        self.stages.iter().any(|s| s.name == name && s.decision == StageDecision::Runs)
    }

    /// A human-readable table: one line a stage.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        for s in &self.stages {
            let mark = match s.decision {
                StageDecision::Runs => "runs    ",
                StageDecision::LeftOut => "left out",
            };
            out.push_str(&format!("{mark}  {:<18} {}\n", s.name, s.reason));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::parse_scene;
    use std::path::Path;

    #[test]
    fn elastic_scene_without_lights_leaves_out_relighting_and_plastic_state() {
        let scene = parse_scene(
            r#"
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
"#,
            Path::new("s.toml"),
        )
        .unwrap();
        let plan = Plan::for_scene(&scene);
        assert!(plan.runs("simulate"));
        assert!(!plan.runs("relight"));
        assert!(!plan.runs("plastic_state"));
        assert!(!plan.runs("cache.vdb"));
        assert!(plan.runs("cache.ply"));
        assert!(plan.to_text().contains("no lights in the scene"));
    }

    #[test]
    fn relighting_needs_lights_and_a_camera() {
        let base = r#"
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
[[lights]]
kind = "point"
position = [1.0, -1.0, 2.0]
[output]
formats = ["ply", "png"]
"#;
        let no_camera = Plan::for_scene(&parse_scene(base, Path::new("s.toml")).unwrap());
        for stage in ["normals", "relight", "render_images"] {
            assert!(!no_camera.runs(stage), "{stage}");
        }
        assert!(no_camera.to_text().contains("lights but no camera"));
        let with_camera = format!("{base}[camera]\nposition = [0.0, -2.0, 0.5]\nlook_at = [0.0, 0.0, 0.1]\n");
        let plan = Plan::for_scene(&parse_scene(&with_camera, Path::new("s.toml")).unwrap());
        for stage in ["normals", "relight", "render_images"] {
            assert!(plan.runs(stage), "{stage}");
        }
    }
}
