//! INRIA 3DGS PLY: [`read_ply_bytes`] and [`write_ply`]. Channel-major `f_rest_*` in the file
//! become the cloud's `[coeff][channel]` layout; unknown scalar vertex properties are kept as
//! extras; `material_id` and `interior` map to their cloud fields.

pub(crate) mod header;
mod read;
mod write;

pub use read::{ply_number, read_ply_bytes};
pub use write::{write_ply, PlyEncoding, PlyWriteOptions};

#[cfg(test)]
mod tests;
