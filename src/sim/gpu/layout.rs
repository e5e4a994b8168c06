//! Host mirrors of the WGSL structs in `shaders/common.wgsl` (all vec4-sized fields, so the
//! uniform and storage layouts agree without padding rules), and their packing from `SimConfig`;
//! the buffer slots and sizes the buffers, the kernels and the solver share. A leaf: it imports
//! none of them, so they need not import each other.

use bytemuck::{Pod, Zeroable};

use crate::sim::error::SimError;
use crate::sim::mesh_sdf::SparseSdf;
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
/// 1 + the first substep of the batch whose total energy passed the guard's limit (0: none).
pub const STAT_ENERGY_SUBSTEP: usize = 11;
/// That substep's total energy (f32 bits), frozen particles left out.
pub const STAT_ENERGY_TOTAL: usize = 12;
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
    ElasticEnergy,
    EnergyPartials,
    MeshTable,
    MeshPhi,
    /// `shaders/pins.wgsl`' buffers, numbered apart from the shared ones above.
    PinOf = 32,
    PinMembers = 33,
    PinKeys = 34,
    PinTracks = 35,
}

impl Slot {
    pub const ALL: [Slot; 27] = [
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
        Slot::ElasticEnergy,
        Slot::EnergyPartials,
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
    /// The energy guard's limit less the frozen particles' energy (J), three unused.
    pub energy: [f32; 4],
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

/// Where a mesh collider's field lies in the mesh buffers: `[brick-table offset, first brick,
/// first surface-velocity value]` (the last 0 for a rigid field, which has none).
pub type MeshOffsets = [u32; 3];

/// A collider placed at time `t` (its pose and velocity evaluated on the host in f64, as the
/// CPU backend does, [`crate::sim::colliders::place`]). `mesh` is where a mesh collider's field
/// for `t` lies in the mesh buffers ([`MeshFields`]).
pub fn pack_collider(c: &ColliderParams, t: f64, mesh: MeshOffsets) -> GpuCollider {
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
                dims: [f.bricks[0], f.bricks[1], f.bricks[2], if f.vel.is_some() { mesh[2] } else { 0 }],
                ..base
            },
            // No field (never after `SimConfig::resolve`): acts on nothing.
            None => GpuCollider { kind: [5, mode, 0, 0], ..base },
        },
    }
}

/// Mesh fields for the `mesh_table` and `mesh_phi` buffers: brick tables, then per field its
/// brick values (64 per brick) followed, for a deforming mesh, by its nodes' surface
/// velocities (3 per node, so every field's bricks start at a multiple of 64).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MeshFields {
    pub table: Vec<u32>,
    pub phi: Vec<f32>,
}

impl MeshFields {
    /// Appends `f`, placed after `base` (the words already in the buffers before these);
    /// returns its offsets. Errors when the buffers would outgrow 32-bit offsets.
    pub fn push(&mut self, f: &SparseSdf, base: (usize, usize), collider: usize) -> Result<MeshOffsets, SimError> {
        let (t0, p0) = (base.0 + self.table.len(), base.1 + self.phi.len());
        let vel_words = f.vel.as_ref().map_or(0, |v| 3 * v.len());
        if p0 + f.phi.len() + vel_words > u32::MAX as usize / 2 || t0 + f.table.len() > u32::MAX as usize / 2 {
            return Err(SimError::BackendUnavailable(format!("gpu backend: collider {collider}'s field is too large")));
        }
        self.table.extend_from_slice(&f.table);
        self.phi.extend_from_slice(&f.phi);
        let vel_at = p0 + f.phi.len();
        if let Some(v) = &f.vel {
            self.phi.extend(v.iter().flatten());
        }
        Ok([t0 as u32, (p0 / 64) as u32, if vel_words > 0 { vel_at as u32 } else { 0 }])
    }
}

/// The rigid mesh colliders' fields (built once) and where each collider's starts (zeros for
/// the other colliders, and for deforming meshes, whose fields [`deforming_fields`] packs per
/// substep).
pub fn pack_mesh_fields(config: &SimConfig) -> Result<(MeshFields, Vec<MeshOffsets>), SimError> {
    let (mut out, mut offsets) = (MeshFields::default(), Vec::new());
    for (i, c) in config.colliders.iter().enumerate() {
        let field = match &c.shape {
            ColliderShape::Mesh(m) if !m.is_deforming() => m.field_at(0.0),
            _ => None,
        };
        offsets.push(match field {
            Some(f) => out.push(&f, (0, 0), i)?,
            None => [0; 3],
        });
    }
    Ok((out, offsets))
}

/// The deforming meshes' fields at each time of `times` (a batch's substep end times, where the
/// CPU backend builds them too: [`crate::sim::mesh_sdf::MeshCollider::field_at`]), after
/// `base` words, and every collider's offsets per time (`rigid` for the others).
pub fn deforming_fields(
    config: &SimConfig,
    times: &[f64],
    rigid: &[MeshOffsets],
    base: (usize, usize),
) -> Result<(MeshFields, Vec<Vec<MeshOffsets>>), SimError> {
    let mut out = MeshFields::default();
    let mut per_step = Vec::with_capacity(times.len());
    for &t in times {
        let mut offsets = rigid.to_vec();
        for (i, c) in config.colliders.iter().enumerate() {
            let ColliderShape::Mesh(m) = &c.shape else { continue };
            if let Some(f) = m.field_at(t).filter(|_| m.is_deforming()) {
                offsets[i] = out.push(&f, base, i)?;
            }
        }
        per_step.push(offsets);
    }
    Ok((out, per_step))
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

/// Workgroup counts for `items` threads (64 per group), split over y past 65535 groups.
pub fn groups_for_threads(items: u64) -> (u32, u32) {
    groups(items.div_ceil(64))
}

/// `count` workgroups as (x, y) with x ≤ 65535.
pub fn groups(count: u64) -> (u32, u32) {
    if count <= 65535 {
        (count as u32, 1)
    } else {
        (65535, count.div_ceil(65535) as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn struct_sizes_match_wgsl() {
        assert_eq!(std::mem::size_of::<GpuCollider>(), 144);
        assert_eq!(std::mem::size_of::<GpuMaterial>(), 64);
        assert_eq!(std::mem::size_of::<GpuParams>(), 8 * 16 + 8 * 144);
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

    /// Rigid mesh fields are packed once at their offsets; a deforming mesh's are packed per
    /// substep time after them, with its surface velocities after its values.
    #[test]
    fn mesh_fields_pack_rigid_once_and_deforming_per_substep() {
        use crate::sim::mesh_sdf::MeshCollider;
        let (v, t) = crate::sim::mesh_sdf::tests::box_mesh([0.0; 3], [0.1; 3]);
        let rigid = MeshCollider::new([0.0; 3], t.clone(), vec![v.clone()], vec![0.0], 0).unwrap().with_grid(0.05);
        let moved: Vec<[f64; 3]> = v.iter().map(|p| [p[0] + 0.1, p[1], p[2]]).collect();
        let deforming = MeshCollider::new([0.0; 3], t, vec![v, moved], vec![0.0, 1.0], 1).unwrap().with_grid(0.05);
        let mesh = |m: MeshCollider| ColliderParams {
            shape: ColliderShape::Mesh(std::sync::Arc::new(m)),
            mode: BoundaryMode::Slip,
            friction: 0.0,
            motion: crate::sim::Motion::Static,
        };
        let ground = ColliderParams { shape: ColliderShape::Ground { height: 0.0 }, ..mesh(rigid.with_grid(0.05)) };
        let mut config = SimConfig {
            dx: 0.05,
            domain_min: [-1.0; 3],
            domain_max: [1.0; 3],
            gravity: [0.0; 3],
            fps: 24.0,
            frames: 1,
            cfl: 0.4,
            fixed_substep: None,
            max_substep: None,
            materials: vec![],
            colliders: vec![ground, mesh(rigid.with_grid(0.05)), mesh(rigid)],
            deterministic: true,
            track_total_deformation: false,
        };
        let (fields, offsets) = pack_mesh_fields(&config).unwrap();
        let one = (fields.table.len() / 2, fields.phi.len() / 2);
        assert_eq!(offsets, [[0, 0, 0], [0, 0, 0], [one.0 as u32, (one.1 / 64) as u32, 0]]);
        assert_eq!(&fields.phi[..one.1], &fields.phi[one.1..]);
        config.colliders.push(mesh(deforming));
        let (rigid_fields, rigid_offsets) = pack_mesh_fields(&config).unwrap();
        assert_eq!(rigid_fields, fields, "the deforming mesh is not in the rigid pack");
        let base = (fields.table.len(), fields.phi.len());
        let (dynamic, per_step) = deforming_fields(&config, &[0.25, 0.5], &rigid_offsets, base).unwrap();
        let ColliderShape::Mesh(m) = &config.colliders[3].shape else { unreachable!() };
        let (a, b) = (m.field_at(0.25).unwrap(), m.field_at(0.5).unwrap());
        let bricks = a.phi.len() / 64;
        assert_eq!(per_step[0][3], [base.0 as u32, (base.1 / 64) as u32, (base.1 + a.phi.len()) as u32]);
        let second = base.1 + a.phi.len() + 3 * 64 * bricks;
        assert_eq!(
            per_step[1][3],
            [(base.0 + a.table.len()) as u32, (second / 64) as u32, (second + b.phi.len()) as u32]
        );
        assert_eq!(per_step[1][..3], rigid_offsets[..3]);
        // The surface velocity (0.1 m/s along x) sits after the values.
        let v0 = per_step[0][3][2] as usize - base.1;
        assert!(dynamic.phi[v0..v0 + 3 * 64 * bricks].chunks(3).any(|c| (c[0] - 0.1).abs() < 1e-6 && c[1] == 0.0));
        assert_eq!(dynamic.phi.len(), 4 * (a.phi.len() + b.phi.len()));
    }

    #[test]
    fn fixed_point_scale_is_a_power_of_two() {
        let s = fixed_point_scales(1e-6);
        assert_eq!(s[0].log2().fract(), 0.0);
        assert!(s[0] * 1e-6 >= 2f32.powi(31) && s[0] * 1e-6 <= 2f32.powi(32));
        assert_eq!(s[0] * s[2], 1.0);
    }
}
