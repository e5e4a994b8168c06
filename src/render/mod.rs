//! Rendering and relighting: a CPU 3DGS rasteriser (images, slice views, gradients for fitting),
//! PCA normals per frame, Blinn-Phong relighting with splatted shadow maps (paper §3.3, eq. 12),
//! and the images and passes of a bake's frames. It computes and returns; `crate::cache::images`
//! writes the files.

// `!(x > 0.0)` is deliberate: it rejects NaN as well; per-channel index loops read as the maths.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool, clippy::needless_range_loop)]

pub mod aov;
pub mod camera;
pub mod cryptomatte;
pub mod damage_map;
pub mod display;
pub mod eigen3;
pub mod frame;
pub mod images;
pub mod neighbours;
pub mod normals;
pub mod output;
pub mod raster;
pub mod relight;

pub use camera::{Axis, Camera, Projection};
pub use frame::{render_frame, Lighting, Relit, RenderedFrame};
pub use raster::{
    rasterize, rasterize_and_backward, rasterize_backward, rasterize_backward_only, rasterize_only, Image,
    RenderOptions,
};

use thiserror::Error;

#[derive(Debug, Error)]
pub enum RenderError {
    #[error("camera: {0}")]
    Camera(String),
    #[error("gradient image has {got} pixels, the camera has {expected}")]
    Gradient { got: usize, expected: usize },
    #[error("relight: {0}")]
    Relight(String),
}
