//! Host mirrors of the WGSL structs in `shaders/common.wgsl` (all vec4-sized fields, so the
//! uniform and storage layouts agree without padding rules), and their packing from `SimConfig`;
//! the buffer slots and sizes the buffers, the kernels and the solver share. A leaf: it imports
//! none of them, so they need not import each other.

use bytemuck::{Pod, Zeroable};

use crate::sim::error::SimError;
use crate::sim::params::{BoundaryMode, ReturnMap};
use crate::sim::params::{ColliderParams, ColliderShape, MaterialParams, SimConfig};

/// As `MAX_COLLIDERS` in common.wgsl.
pub const MAX_COLLIDERS: usize = 8;
/// Words in the stats buffer, and their slots (as common.wgsl).
pub const STAT_WORDS: usize = 16;
pub const STAT_ACTIVE_BLOCKS: usize = 0;
pub const STAT_OVERFLOW: usize = 1;
pub const STAT_MAX_SPEED: usize = 2;
pub const STAT_NONFINITE: usize = 3;
pub const STAT_BAD: usize = 6;
pub const STAT_BAD_MATERIAL: usize = 7;
pub const STAT_FIRST_BAD_SUBSTEP: usize = 8;
pub const STAT_BATCH_MAX_SPEED: usize = 9;
pub const STAT_MAX_ACTIVE: usize = 10;
/// Set in a particle's material word once it left the domain.
pub const INACTIVE: u32 = 0x8000_0000;
/// Nodes per block edge.
pub const BLOCK: u32 = 4;
/// Most substeps in one submission (the per-substep parameters live in one uniform buffer).
pub const MAX_BATCH: usize = 256;
/// Floats of motion per body in the `rigid_state` buffer.
pub const BODY_STRIDE: u64 = 24;

/// The solver's buffers by name, with their binding numbers in `shaders/common.wgsl`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Slot {
    Params,
    Materials,
    Pos,
    Vel,
    MaterialId,
    Defgrad,
    Affine,
    Plastic,
    BlockTable,
    BlockList,
    Stats,
    GridAcc,
    GridV,
    Rotation,
    TotalDefgrad,
    RigidBody,
    RigidMembers,
    RigidOffsets,
    RigidState,
    MeshTable,
    MeshPhi,
    /// `shaders/pins.wgsl`' buffers, numbered apart from the shared ones above.
    PinOf = 32,
    PinMembers = 33,
    PinKeys = 34,
    PinTracks = 35,
}

impl Slot {
    pub const ALL: [Slot; 25] = [
        Slot::Params,
        Slot::Materials,
        Slot::Pos,
        Slot::Vel,
        Slot::MaterialId,
        Slot::Defgrad,
        Slot::Affine,
        Slot::Plastic,
        Slot::BlockTable,
        Slot::BlockList,
        Slot::Stats,
        Slot::GridAcc,
        Slot::GridV,
        Slot::Rotation,
        Slot::TotalDefgrad,
        Slot::RigidBody,
        Slot::RigidMembers,
        Slot::RigidOffsets,
        Slot::RigidState,
        Slot::MeshTable,
        Slot::MeshPhi,
        Slot::PinOf,
        Slot::PinMembers,
        Slot::PinKeys,
        Slot::PinTracks,
    ];

    /// `@binding(N)` of the slot's global in common.wgsl (and the atomics files for the grid).
    pub fn binding(self) -> u32 {
        self as u32
    }

    pub(crate) fn layout_entry(self, params_size: u64) -> wgpu::BindGroupLayoutEntry {
        let ty = match self {
            Slot::Params => wgpu::BufferBindingType::Uniform,
            Slot::Materials | Slot::MeshTable | Slot::MeshPhi => wgpu::BufferBindingType::Storage { read_only: true },
            _ => wgpu::BufferBindingType::Storage { read_only: false },
        };
        wgpu::BindGroupLayoutEntry {
            binding: self.binding(),
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty,
                has_dynamic_offset: self == Slot::Params,
                min_binding_size: if self == Slot::Params { wgpu::BufferSize::new(params_size) } else { None },
            },
            count: None,
        }
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct GpuCollider {
    pub a: [f32; 4],
    pub b: [f32; 4],
    pub vel: [f32; 4],
    pub kind: [u32; 4],
    pub rot: [f32; 4],
    pub omega: [f32; 4],
    pub field: [f32; 4],
    pub dims: [u32; 4],
    pub pivot: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct GpuParams {
    pub origin: [f32; 4],
    pub nodes: [u32; 4],
    pub blocks: [u32; 4],
    pub gravity_dt: [f32; 4],
    pub scales: [f32; 4],
    /// Colliders, total F tracked (0/1), substep in the frame, rigid bodies.
    pub counts: [u32; 4],
    pub domain_max: [f32; 4],
    pub colliders: [GpuCollider; MAX_COLLIDERS],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct GpuMaterial {
    pub elastic: [f32; 4],
    pub nacc: [f32; 4],
    pub extra: [f32; 4],
    pub kind: [u32; 4],
}

pub fn return_map_code(r: ReturnMap) -> u32 {
    match r {
        ReturnMap::PseudoCenter => 0,
        ReturnMap::Center => 1,
        ReturnMap::ClosestPoint => 2,
    }
}

pub use crate::sim::params::shader_k;

impl GpuMaterial {
    pub fn from_params(m: &MaterialParams) -> GpuMaterial {
        GpuMaterial {
            elastic: [m.mu, m.lambda, m.bulk, m.rho],
            nacc: [m.alpha0, m.beta, m.xi, m.m],
            extra: m.shader_extras(),
            kind: [m.model.code(), return_map_code(m.return_map), m.model.has_plastic_state() as u32, 0],
        }
    }
}

fn mode_code(m: BoundaryMode) -> u32 {
    match m {
        BoundaryMode::Sticky => 0,
        BoundaryMode::Slip => 1,
        BoundaryMode::Separate => 2,
    }
}

/// A collider placed at time `t` (its pose and velocity evaluated on the host in f64, as the
/// CPU backend does, [`crate::sim::colliders::place`]). `mesh` is where a mesh collider's field
/// starts in the mesh buffers ([`pack_mesh_fields`]).
pub fn pack_collider(c: &ColliderParams, t: f64, mesh: [u32; 2]) -> GpuCollider {
    let p = crate::sim::colliders::place(c, t);
    let f4 = |v: [f64; 3], w: f32| [v[0] as f32, v[1] as f32, v[2] as f32, w];
    let mode = mode_code(c.mode);
    let base = GpuCollider {
        a: f4(p.pivot_now, 0.0),
        b: [0.0, 0.0, 0.0, c.friction],
        vel: f4(p.velocity, 0.0),
        kind: [0, mode, 0, 0],
        rot: p.pose.rotation.map(|q| q as f32),
        omega: f4(p.angular_velocity, 0.0),
        field: [0.0; 4],
        dims: [0; 4],
        pivot: f4(p.pivot, 0.0),
    };
    match &c.shape {
        ColliderShape::Ground { height } => {
            GpuCollider { a: [0.0, 0.0, 0.0, (*height as f64 + p.pose.translation[2]) as f32], ..base }
        }
        ColliderShape::Walls { cells } => GpuCollider { vel: [0.0; 4], kind: [1, mode, *cells, 0], ..base },
        ColliderShape::Sphere { radius, .. } => {
            GpuCollider { a: f4(p.pivot_now, *radius), kind: [2, mode, 0, 0], ..base }
        }
        ColliderShape::Box { half_size, rotation, .. } => {
            let q = crate::sim::motion::quat_mul(p.pose.rotation, rotation.map(|c| c as f64));
            GpuCollider {
                b: [half_size[0], half_size[1], half_size[2], c.friction],
                kind: [3, mode, 0, 0],
                rot: q.map(|c| c as f32),
                ..base
            }
        }
        ColliderShape::Mesh(m) => match m.field_at(t) {
            Some(f) => GpuCollider {
                kind: [4, mode, mesh[0], mesh[1]],
                omega: f4(p.angular_velocity, f.h as f32),
                field: f4(f.origin, f.far),
                dims: [f.bricks[0], f.bricks[1], f.bricks[2], 0],
                ..base
            },
            // No field (never after `SimConfig::resolve`): acts on nothing.
            None => GpuCollider { kind: [5, mode, 0, 0], ..base },
        },
    }
}

/// The mesh colliders' fields concatenated for the `mesh_table` and `mesh_phi` buffers, and
/// where each collider's starts (zeros for the other colliders). A deforming mesh is refused:
/// its field changes every substep, and the GPU runs a batch of substeps in one submission.
pub fn pack_mesh_fields(config: &SimConfig) -> Result<(Vec<u32>, Vec<f32>, Vec<[u32; 2]>), SimError> {
    let (mut table, mut phi, mut offsets) = (Vec::new(), Vec::new(), Vec::new());
    for (i, c) in config.colliders.iter().enumerate() {
        let ColliderShape::Mesh(m) = &c.shape else {
            offsets.push([0, 0]);
            continue;
        };
        if m.is_deforming() {
            return Err(SimError::InvalidConfig {
                field: "colliders.source",
                message: format!(
                    "gpu backend: collider {i} is a deforming mesh sequence, which the CPU backend runs \
                     (`backend = \"cpu\"`); rigid mesh colliders, moving or not, run on both"
                ),
            });
        }
        let Some(f) = m.field_at(0.0) else {
            offsets.push([0, 0]);
            continue;
        };
        let (t0, p0) = (table.len(), phi.len());
        if p0 + f.phi.len() > u32::MAX as usize / 2 {
            return Err(SimError::BackendUnavailable(format!("gpu backend: collider {i}'s field is too large")));
        }
        offsets.push([t0 as u32, (p0 / 64) as u32]);
        table.extend_from_slice(&f.table);
        phi.extend_from_slice(&f.phi);
    }
    Ok((table, phi, offsets))
}

/// The grid the kernels address: nodes per axis (enough for any particle the CPU backend keeps
/// active, i.e. one cell inside the domain) and 4³-node blocks per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridDims {
    pub nodes: [u32; 3],
    pub blocks: [u32; 3],
}

impl GridDims {
    pub fn new(config: &SimConfig) -> Result<GridDims, SimError> {
        let mut nodes = [0u32; 3];
        for a in 0..3 {
            let cells = ((config.domain_max[a] - config.domain_min[a]) / config.dx).ceil() as f64;
            if !(cells.is_finite() && cells >= 4.0 && cells < (1u64 << 20) as f64) {
                return Err(SimError::InvalidConfig {
                    field: "simulation.dx",
                    message: format!("gpu backend: the domain spans {cells} cells on axis {a}; it needs 4 to 2^20"),
                });
            }
            nodes[a] = cells as u32 + 3;
        }
        let blocks = nodes.map(|n| n.div_ceil(BLOCK));
        let total = blocks.iter().map(|&b| b as u64).product::<u64>();
        if total >= u32::MAX as u64 / 2 {
            return Err(SimError::InvalidConfig {
                field: "simulation.dx",
                message: format!("gpu backend: the domain holds {total} grid blocks; at most 2^31 are addressable"),
            });
        }
        Ok(GridDims { nodes, blocks })
    }

    pub fn total_blocks(&self) -> u64 {
        self.blocks.iter().map(|&b| b as u64).product()
    }
}

/// Fixed-point scales for the deterministic accumulator: a unit of 2⁻³² of the lightest
/// particle's mass (and of its momentum at 1 m/s) keeps f32-level resolution per contribution
/// while 64-bit sums hold 2³¹ such particles.
pub fn fixed_point_scales(min_mass: f32) -> [f32; 4] {
    let m = (min_mass as f64).max(1e-30);
    let s = 2f64.powi(32) / m;
    // round the scale to a power of two so scaling is exact
    let s = 2f64.powi(s.log2().floor() as i32);
    [s as f32, s as f32, (1.0 / s) as f32, (1.0 / s) as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn struct_sizes_match_wgsl() {
        assert_eq!(std::mem::size_of::<GpuCollider>(), 144);
        assert_eq!(std::mem::size_of::<GpuMaterial>(), 64);
        assert_eq!(std::mem::size_of::<GpuParams>(), 7 * 16 + 8 * 144);
    }

    #[test]
    fn the_wgsl_struct_sizes_agree() {
        let src = super::super::shaders::compose("p2g.wgsl", super::super::shaders::AtomicsMode::FixedPoint)
            .expect("compose");
        let module = naga::front::wgsl::parse_str(&src).expect("parse");
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        let mut checked = 0;
        for (handle, ty) in module.types.iter() {
            let size = layouter[handle].size as usize;
            let want = match ty.name.as_deref() {
                Some("Params") => std::mem::size_of::<GpuParams>(),
                Some("Material") => std::mem::size_of::<GpuMaterial>(),
                Some("Collider") => std::mem::size_of::<GpuCollider>(),
                _ => continue,
            };
            assert_eq!(size, want, "{:?}", ty.name);
            checked += 1;
        }
        assert_eq!(checked, 3, "Params, Material and Collider must all be found");
    }

    #[test]
    fn fixed_point_scale_is_a_power_of_two() {
        let s = fixed_point_scales(1e-6);
        assert_eq!(s[0].log2().fract(), 0.0);
        assert!(s[0] * 1e-6 >= 2f32.powi(31) && s[0] * 1e-6 <= 2f32.powi(32));
        assert_eq!(s[0] * s[2], 1.0);
    }
}
