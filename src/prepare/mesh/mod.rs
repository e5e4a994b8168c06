//! What `prepare` does with a mesh read by [`crate::formats::mesh`]: surface sampling
//! ([`sample`]), inside/outside by generalized winding numbers ([`winding`]) and why a mesh has
//! no inside ([`openness`]).

pub mod openness;
pub mod sample;
pub mod winding;
