//! From scene objects and input files to sim-ready Gaussians: built-in shapes and sources
//! (`objects`), mesh surface sampling, point sizing, interior fill, interior texture,
//! segmentation, and the batch driver (paper §3.1, §3.2 "Mixed material"). Files are read by
//! [`crate::formats`] (`formats::open` for inputs, `formats::side_files` for the rest); nothing
//! here reads a file itself.

pub mod batch;
mod error;
pub mod fill;
pub mod mesh;
pub mod nearest;
pub mod objects;
pub mod pipeline;
pub mod points;
pub mod refine;
pub mod segment;
pub mod texture;

pub use error::AssetError;
pub use objects::{particles_for_scene, PrepareError, SceneParticles};
