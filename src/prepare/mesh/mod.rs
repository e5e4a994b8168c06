//! What `prepare` does with a mesh read by [`crate::formats::mesh`]: surface sampling
//! ([`sample`]) and inside/outside by generalized winding numbers ([`winding`]).

pub mod sample;
pub mod winding;
