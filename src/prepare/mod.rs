//! From scene objects to Gaussians and particles: built-in shapes, splat files, and (from the
//! prepare stage) meshes, filling, interior texture and segmentation.

pub mod objects;

pub use objects::{particles_for_scene, PrepareError, SceneParticles};
