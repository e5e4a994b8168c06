//! Plain-data particle state, struct of arrays, f32 throughout.
//!
//! The GPU backend mirrors this layout in WGSL one storage buffer per field:
//! - `x`, `v`: `array<vec3<f32>>` packed as 3 floats (m, m/s);
//! - `f`: elastic deformation gradient, row-major 3×3 (`f[r*3+c]`);
//! - `c`: APIC affine velocity matrix, row-major 3×3 (1/s);
//! - `plastic`: NACC hardening α (log J_p form, paper eq. 7 and A16); Drucker–Prager accumulated
//!   plastic volumetric log strain; unused (0) for the other models;
//! - `mass` (kg), `volume0` (m³), `material` (index into `SimConfig::materials`);
//! - `id`: index of the particle in the [`crate::sim::frames::ParticleSetup`], because the CPU
//!   solver reorders particles by grid block for locality and frames go out in setup order;
//! - `active`: 0 once a particle has left the domain (it is frozen and no longer transferred);
//! - `f_total`: the total deformation gradient, row-major, only for scenes that track it
//!   ([`crate::sim::total_deformation`]); empty otherwise.

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Particles {
    pub x: Vec<[f32; 3]>,
    pub v: Vec<[f32; 3]>,
    pub f: Vec<[f32; 9]>,
    pub c: Vec<[f32; 9]>,
    pub plastic: Vec<f32>,
    pub mass: Vec<f32>,
    pub volume0: Vec<f32>,
    pub material: Vec<u32>,
    pub id: Vec<u32>,
    pub active: Vec<u8>,
    pub f_total: Vec<[f32; 9]>,
}

pub const IDENTITY: [f32; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

impl Particles {
    pub fn len(&self) -> usize {
        self.x.len()
    }
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Reorders every array by `order` (new[i] = old[order[i]]).
    pub fn permute(&mut self, order: &[u32]) {
        fn apply<T: Copy + Send + Sync>(v: &mut Vec<T>, order: &[u32]) {
            use rayon::prelude::*;
            if v.is_empty() {
                return;
            }
            let out: Vec<T> = order.par_iter().with_min_len(4096).map(|&i| v[i as usize]).collect();
            *v = out;
        }
        apply(&mut self.x, order);
        apply(&mut self.v, order);
        apply(&mut self.f, order);
        apply(&mut self.c, order);
        apply(&mut self.plastic, order);
        apply(&mut self.mass, order);
        apply(&mut self.volume0, order);
        apply(&mut self.material, order);
        apply(&mut self.id, order);
        apply(&mut self.active, order);
        apply(&mut self.f_total, order);
    }
}
