//! The in-memory Gaussian cloud: a struct of arrays in *linear* units.
//!
//! Formats store log-scales and logit-opacities; those activations happen only at format
//! boundaries (`formats/`), so every stage after loading works with plain metres and [0, 1].

mod cloud;
pub mod color;
pub mod geometry;
pub mod sh;

pub use cloud::{Cloud, CloudError, ExtraAttribute, ALPHA_ATTRIBUTE};

/// The Gaussians of one scene object: a contiguous range of the cloud (and of the particles).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ObjectSpan {
    pub name: String,
    pub range: std::ops::Range<usize>,
}
