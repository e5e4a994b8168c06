//! Meshes and captures to sim-ready Gaussians: import, surface sampling, interior fill,
//! interior texture, segmentation, and the batch driver (paper §3.1, §3.2 "Mixed material").

pub mod fill;
pub mod mesh;

mod error;

pub use error::PrepareError;
