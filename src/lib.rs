//! splatbake: meshes and Gaussian-splat captures to filled, textured, material-segmented
//! Gaussians; CD-MPM dynamics baked on the CPU or GPU into per-frame splat caches; relighting.
//!
//! Data flows one way, a folder per stage:
//! `formats` → `gaussians::Cloud` → `prepare` → `sim` → `render` → `cache`, steered by `scene`
//! (the scene file and its plan) and recorded by `report`. Every input file is read in `formats`
//! (`formats::open` is the front door: splats, a mesh or a point cloud); `prepare` reads none.

// Library code reports through return values, errors or the `log` facade: no unwrap, expect,
// panic or stderr printing outside tests (rerun's CODE_STYLE). Tests may.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::print_stderr, clippy::wildcard_imports)
)]

pub mod bake;
pub mod cache;
pub mod formats;
pub mod gaussians;
pub mod prepare;
pub mod render;
pub mod report;
pub mod scene;
pub mod sim;
pub mod util;
