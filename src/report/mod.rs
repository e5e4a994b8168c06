//! Run reports, progress, and (later) studies of error against run time.

pub mod damage;
pub mod fragments;
pub mod progress;
pub mod run;
pub mod scene_study;
pub mod study;
