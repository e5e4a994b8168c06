//! Run reports, progress, and studies of error against run time ([`study`]).

pub mod damage;
pub mod fracture_study;
pub mod fragments;
pub mod outcome;
pub mod progress;
pub mod run;
pub mod scene_study;
pub mod study;
