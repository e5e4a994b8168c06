//! Small helpers every stage shares.

pub mod atomic;
pub mod components;
