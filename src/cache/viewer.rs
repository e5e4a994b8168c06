//! `viewer/`: a review page that plays the bake in a browser from disk, with no network
//! (`[output] formats = [..., "viewer"]`). The renderer is Spark (`@sparkjsdev/spark`, on
//! three.js), whose files are compiled into this binary from `vendor/viewer/` (byte-identical
//! copies of the npm packages `package.json` pins; `tests/viewer.rs` checks it), so a bake writes
//! the page on a machine without node. Chromium refuses `fetch()` and ES module imports from
//! `file://`, so every file is a classic script: `vendor.js` holds the modules as strings (the
//! page imports them from blob: URLs), `scene.js` the frame numbers and the scene camera, and
//! `frames/frame_NNNN.js` each frame as a base64 `.splat`. Every file is written temp + rename,
//! `index.html` last, so a page that opens has all it needs.

use std::path::{Path, PathBuf};

use base64::Engine;

use crate::gaussians::Cloud;
use crate::scene;
use crate::util::atomic::write_bytes_atomically;

/// A vendored file: its name in `vendor.js`, where it comes from in `node_modules`, and the
/// import specifiers the page rewrites to other vendored modules.
pub struct VendorFile {
    pub name: &'static str,
    pub npm_path: &'static str,
    pub imports: &'static [(&'static str, &'static str)],
    pub text: &'static str,
}

/// The modules in load order (each after what it imports).
pub const VENDOR: [VendorFile; 5] = [
    VendorFile {
        name: "three.core.js",
        npm_path: "three/build/three.core.js",
        imports: &[],
        text: include_str!("../../vendor/viewer/three.core.js"),
    },
    VendorFile {
        name: "three.module.js",
        npm_path: "three/build/three.module.js",
        imports: &[("./three.core.js", "three.core.js")],
        text: include_str!("../../vendor/viewer/three.module.js"),
    },
    VendorFile {
        name: "Pass.js",
        npm_path: "three/examples/jsm/postprocessing/Pass.js",
        imports: &[("three", "three.module.js")],
        text: include_str!("../../vendor/viewer/Pass.js"),
    },
    VendorFile {
        name: "OrbitControls.js",
        npm_path: "three/examples/jsm/controls/OrbitControls.js",
        imports: &[("three", "three.module.js")],
        text: include_str!("../../vendor/viewer/OrbitControls.js"),
    },
    VendorFile {
        name: "spark.module.min.js",
        npm_path: "@sparkjsdev/spark/dist/spark.module.min.js",
        imports: &[("three", "three.module.js"), ("three/addons/postprocessing/Pass.js", "Pass.js")],
        text: include_str!("../../vendor/viewer/spark.module.min.js"),
    },
];

/// The licences of the vendored packages (both MIT), copied next to the page.
pub const LICENSES: [(&str, &str); 2] = [
    ("three (three.js authors)", include_str!("../../vendor/viewer/LICENSE.three")),
    ("@sparkjsdev/spark (World Labs)", include_str!("../../vendor/viewer/LICENSE.spark")),
];

/// The page itself (static: everything it shows comes from `scene.js` and `frames/`).
pub const INDEX_HTML: &str = include_str!("viewer/index.html");

#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    #[error("writing {}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("review page: the splats of frame {frame} do not encode as .splat: {problem}")]
    Frame { frame: u32, problem: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ViewerError + '_ {
    move |source| ViewerError::Io { path: path.to_path_buf(), source }
}

/// The camera the page opens with, per frame (the scene camera may follow a path).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ViewCamera {
    pub position: [f32; 3],
    pub target: [f32; 3],
    pub up: [f32; 3],
    pub projection: &'static str,
    pub fov_y_deg: f32,
    pub ortho_height: Option<f32>,
    pub width: u32,
    pub height: u32,
}

impl ViewCamera {
    /// The scene camera at time `t` (seconds), as the renderer places it.
    pub fn from_scene_at(cam: &scene::Camera, t: f32) -> ViewCamera {
        let (position, target) = cam.path.as_ref().and_then(|p| p.at(t)).unwrap_or((cam.position, cam.look_at));
        let ortho = cam.projection == scene::Projection::Orthographic;
        ViewCamera {
            position,
            target,
            up: cam.up,
            projection: if ortho { "orthographic" } else { "perspective" },
            fov_y_deg: cam.fov_deg,
            ortho_height: cam.ortho_height,
            width: cam.width,
            height: cam.height,
        }
    }

    /// Without a scene camera: the first frame's bounding box seen from −y, slightly above, Z up.
    pub fn framing(cloud: &Cloud) -> ViewCamera {
        let (lo, hi) = cloud.bounds().unwrap_or(([-1.0; 3], [1.0; 3]));
        let c = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let r = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max).max(1e-3);
        ViewCamera {
            position: [c[0], c[1] - 2.2 * r, c[2] + 0.8 * r],
            target: c,
            up: [0.0, 0.0, 1.0],
            projection: "perspective",
            fov_y_deg: 40.0,
            ortho_height: None,
            width: 960,
            height: 540,
        }
    }
}

/// An open `viewer/` folder: frames go in as the bake writes them, the page at [`finish`].
///
/// [`finish`]: ViewerCache::finish
pub struct ViewerCache {
    dir: PathBuf,
    fps: f32,
    frames: Vec<u32>,
    cameras: Vec<ViewCamera>,
}

impl ViewerCache {
    /// Creates `out/viewer/frames/`.
    pub fn create(out: &Path, fps: f32) -> Result<ViewerCache, ViewerError> {
        let dir = out.join("viewer");
        let frames = dir.join("frames");
        std::fs::create_dir_all(&frames).map_err(io(&frames))?;
        Ok(ViewerCache { dir, fps, frames: Vec::new(), cameras: Vec::new() })
    }

    /// Writes bake frame `number` (`frames/frame_NNNN.js`) and remembers its camera.
    pub fn add(&mut self, number: u32, cloud: &Cloud, camera: ViewCamera) -> Result<(), ViewerError> {
        let mut splat = Vec::with_capacity(cloud.len() * crate::formats::splat::ROW_BYTES);
        crate::formats::splat::write_splat(&mut splat, cloud)
            .map_err(|e| ViewerError::Frame { frame: number, problem: e.to_string() })?;
        let b64 = base64::engine::general_purpose::STANDARD.encode(&splat);
        let script = format!("splatbakeFrame({number}, \"{b64}\");\n");
        let path = crate::cache::frame_path(&self.dir.join("frames"), number, "js");
        write_bytes_atomically(&path, script.as_bytes()).map_err(io(&path))?;
        self.frames.push(number);
        self.cameras.push(camera);
        Ok(())
    }

    /// Writes `vendor.js`, `scene.js`, `LICENSES.txt` and, last, `index.html`.
    pub fn finish(self) -> Result<(), ViewerError> {
        let modules: Vec<serde_json::Value> =
            VENDOR.iter().map(|v| serde_json::json!({ "name": v.name, "imports": imports(v) })).collect();
        let sources: serde_json::Map<String, serde_json::Value> =
            VENDOR.iter().map(|v| (v.name.to_string(), serde_json::Value::from(v.text))).collect();
        let vendor = serde_json::json!({ "modules": modules, "sources": sources });
        self.put("vendor.js", &format!("window.SPLATBAKE_VENDOR = {vendor};\n"))?;
        let scene = serde_json::json!({ "frames": self.frames, "fps": self.fps, "cameras": self.cameras });
        self.put("scene.js", &format!("window.SPLATBAKE_SCENE = {scene};\n"))?;
        let mut licenses = String::from("The review page runs these packages, copied unchanged from npm:\n");
        for (name, text) in LICENSES {
            licenses.push_str(&format!("\n==== {name} ====\n{text}"));
        }
        self.put("LICENSES.txt", &licenses)?;
        self.put("index.html", INDEX_HTML)
    }

    fn put(&self, name: &str, text: &str) -> Result<(), ViewerError> {
        let path = self.dir.join(name);
        write_bytes_atomically(&path, text.as_bytes()).map_err(io(&path))
    }
}

fn imports(v: &VendorFile) -> serde_json::Map<String, serde_json::Value> {
    v.imports.iter().map(|(spec, dep)| (spec.to_string(), serde_json::Value::from(*dep))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_import_a_vendored_module_makes_is_rewritten_to_an_earlier_one() {
        for (k, v) in VENDOR.iter().enumerate() {
            for (spec, dep) in v.imports {
                assert!(VENDOR[..k].iter().any(|e| e.name == *dep), "{} imports {dep} before it is loaded", v.name);
                let forms = [format!("from \"{spec}\""), format!("from '{spec}'"), format!("from\"{spec}\"")];
                assert!(forms.iter().any(|f| v.text.contains(f.as_str())), "{} never imports {spec}", v.name);
            }
        }
    }

    #[test]
    fn a_viewer_folder_has_its_frames_scene_and_page() {
        let dir = tempfile::tempdir().unwrap();
        let mut cloud = Cloud::with_capacity(2, 0);
        for i in 0..2 {
            cloud.positions.push([i as f32, 0.0, 0.0]);
            cloud.scales.push([0.1; 3]);
            cloud.rotations.push([1.0, 0.0, 0.0, 0.0]);
            cloud.opacities.push(0.5);
            cloud.sh_dc.push([0.0; 3]);
            cloud.material_ids.push(0);
            cloud.interior.push(false);
        }
        let mut v = ViewerCache::create(dir.path(), 24.0).unwrap();
        v.add(3, &cloud, ViewCamera::framing(&cloud)).unwrap();
        v.finish().unwrap();
        let frame = std::fs::read_to_string(dir.path().join("viewer/frames/frame_0003.js")).unwrap();
        let b64 = frame.strip_prefix("splatbakeFrame(3, \"").and_then(|s| s.strip_suffix("\");\n")).unwrap();
        let bytes = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
        let back = crate::formats::splat::read_splat_bytes(Path::new("f.splat"), &bytes).unwrap();
        assert_eq!(back.positions, cloud.positions);
        let scene = std::fs::read_to_string(dir.path().join("viewer/scene.js")).unwrap();
        assert!(scene.contains("\"frames\":[3]") && scene.contains("\"width\":960"), "{scene}");
        assert!(std::fs::read_to_string(dir.path().join("viewer/index.html")).unwrap().contains("ready "));
    }
}
