//! The scene file (TOML): what users and the Blender add-on write, validated with line and
//! column on every error, and the *plan* of stages it needs. Schema: `docs/scene.md`.

mod collider_mesh;
mod load;
pub mod plan;
mod schema;
pub mod solver;

pub use load::{load_scene, parse_scene, resolve_source, SceneError};
pub use plan::{Plan, Stage, StageDecision};
pub use schema::*;
