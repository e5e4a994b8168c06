//! The review page (`[output] formats = [..., "viewer"]`): its vendored renderer is the npm
//! packages' files byte for byte, and `viewer/index.html?frame=K`, opened from disk in headless
//! Chromium (Debian's, SwiftShader WebGL2, driven by puppeteer-core), reports `ready K` and
//! draws frame K with the silhouette of splatbake's own `images/frame_K.png` (IoU ≥ 0.7); play
//! moves on to the next frame, pause holds it, and the scrub bar shows the frame it is moved to.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use splatbake::cache::viewer::VENDOR;

#[test]
fn the_vendored_renderer_is_the_pinned_npm_packages_files() {
    let Some(_) = common::node_with("@sparkjsdev/spark") else { return };
    let modules = Path::new(env!("CARGO_MANIFEST_DIR")).join("node_modules");
    let pinned: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("package.json")).unwrap(),
    )
    .unwrap();
    for (package, version) in [("@sparkjsdev/spark", "2.2.0"), ("three", "0.187.0")] {
        assert_eq!(pinned["devDependencies"][package], version, "package.json pins {package}");
        let installed: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(modules.join(package).join("package.json")).unwrap())
                .unwrap();
        assert_eq!(installed["version"], version, "node_modules holds {package} {}", installed["version"]);
    }
    for v in &VENDOR {
        let npm = std::fs::read_to_string(modules.join(v.npm_path)).unwrap();
        assert!(npm == v.text, "vendor/viewer/{} differs from node_modules/{}", v.name, v.npm_path);
    }
}

fn chromium() -> Option<PathBuf> {
    let found = ["/usr/bin/chromium", "/usr/bin/chromium-browser"].iter().map(PathBuf::from).find(|p| p.is_file());
    common::require_client("Debian's chromium", found)
}

/// Screenshot of `page?frame=K&background=RRGGBB` as RGBA8, after the page says `ready K`, and
/// the driver's JSON (with `interact`: the titles after play, pause and a scrub to the start).
fn shoot(
    chrome: &Path,
    page: &Path,
    frame: u32,
    background: &str,
    out: &Path,
    size: (u32, u32),
    interact: bool,
) -> (image::RgbaImage, serde_json::Value) {
    let url = format!("file://{}?frame={frame}&background={background}", page.display());
    let o = Command::new("node")
        .arg(common::client_script("viewer_shoot.mjs"))
        .arg(chrome)
        .arg(&url)
        .arg(out)
        .args([size.0.to_string(), size.1.to_string(), format!("ready {frame}")])
        .args(interact.then_some("interact"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{url}: {}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    eprintln!("{url}: {}", String::from_utf8_lossy(&o.stdout).trim());
    (image::open(out).unwrap().to_rgba8(), serde_json::from_slice(&o.stdout).unwrap())
}

#[test]
fn the_review_page_draws_frame_k_with_splatbakes_silhouette() {
    let (Some(chrome), Some(_)) = (chromium(), common::node_with("puppeteer-core")) else { return };
    let dir = tempfile::tempdir().unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let mut scene = splatbake::scene::load_scene(&fixtures.join("jelly.toml")).unwrap();
    scene.simulation.frames = 3;
    scene.simulation.dx = Some(0.03);
    let size = (160, 90);
    common::light_the_jelly(&mut scene, size.0, size.1);
    use splatbake::scene::OutputFormat;
    scene.output.formats = vec![OutputFormat::Viewer, OutputFormat::Png];
    let path = dir.path().join("jelly.toml");
    std::fs::write(&path, toml::to_string(&scene).unwrap()).unwrap();
    let out = dir.path().join("out");
    let o = common::splatbake().args(["--progress", "none", "bake"]).arg(&path).arg("-o").arg(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = out.join("viewer/index.html");
    assert!(page.is_file() && out.join("viewer/frames/frame_0003.js").is_file());
    let k = 2;
    // Over black the page shows a·c, over white a·c + (1 − a): their difference is 1 − a.
    let (black, _) = shoot(&chrome, &page, k, "000000", &dir.path().join("black.png"), size, false);
    let (white, moved) = shoot(&chrome, &page, k, "ffffff", &dir.path().join("white.png"), size, true);
    // Play draws the next frame (3 after 2); pause holds the frame shown; the scrub bar shows
    // the frame it is moved to.
    assert_eq!(moved["played_to"], "ready 3", "{moved}");
    assert_eq!(moved["still_at"], moved["paused_at"], "{moved}");
    assert_ne!(moved["scrub_target"], moved["still_at"], "{moved}");
    assert_eq!(moved["scrubbed_to"], moved["scrub_target"], "{moved}");
    let ours = image::open(out.join(format!("images/frame_{k:04}.png"))).unwrap().to_rgba8();
    assert_eq!((ours.width(), ours.height()), (black.width(), black.height()), "same resolution");
    let (mut both, mut either, mut page_px, mut ours_px) = (0u32, 0u32, 0u32, 0u32);
    for ((b, w), r) in black.pixels().zip(white.pixels()).zip(ours.pixels()) {
        let alpha = 1.0 - (0..3).map(|c| w[c] as f32 - b[c] as f32).sum::<f32>() / (3.0 * 255.0);
        let (a, s) = (alpha >= 0.5, r[3] >= 128);
        both += u32::from(a && s);
        either += u32::from(a || s);
        page_px += u32::from(a);
        ours_px += u32::from(s);
    }
    let iou = both as f32 / either.max(1) as f32;
    eprintln!("silhouettes: page {page_px} px, splatbake {ours_px} px, IoU {iou:.3}");
    assert!(ours_px > 200, "splatbake's frame shows {ours_px} px of jelly");
    assert!(iou >= 0.7, "IoU {iou} (page {page_px} px, splatbake {ours_px} px)");
}
