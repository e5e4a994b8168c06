// Shared declarations for every MPM kernel: the per-substep parameters, the material table,
// the particle state (struct of arrays), the sparse block table and the grid.
// One bind group layout serves all kernels, so every kernel includes this file.

const WG: u32 = 64u;
const BLOCK_EMPTY: u32 = 0xffffffffu;
const BLOCK_MARKED: u32 = 0xfffffffeu;
const MAX_COLLIDERS: u32 = 8u;

// stats[] slots (atomic u32)
const STAT_ACTIVE_BLOCKS: u32 = 0u;
const STAT_OVERFLOW: u32 = 1u;
const STAT_MAX_SPEED: u32 = 2u; // bit pattern of a non-negative f32: orders like u32
const STAT_NONFINITE: u32 = 3u;
const STAT_BAD: u32 = 6u; // particles with non-finite F/stress or det F outside [J_MIN, J_MAX]
const STAT_BAD_MATERIAL: u32 = 7u; // complement of the smallest material index among them (atomicMax)
const STAT_FIRST_BAD_SUBSTEP: u32 = 8u; // complement of the first substep (in the batch) where that happened
const STAT_BATCH_MAX_SPEED: u32 = 9u; // largest speed of the batch's substeps but the last
const STAT_MAX_ACTIVE: u32 = 10u; // most blocks any substep of the batch asked for
const STAT_ENERGY_SUBSTEP: u32 = 11u; // 1 + the first substep (in the batch) whose energy passed the guard's limit
const STAT_ENERGY_TOTAL: u32 = 12u; // bit pattern of that substep's total energy (f32), frozen particles left out
const STAT_WORDS: u32 = 16u;

// det F bounds beyond which a particle counts as exploded or collapsed (as the CPU backend)
const J_MIN: f32 = 1.0e-6;
const J_MAX: f32 = 1.0e4;
// smallest singular value kept, so log strains and J stay finite (as the CPU backend)
const SIGMA_MIN: f32 = 1.0e-4;
// material_id bit set once a particle left the domain: frozen, no longer transferred
const INACTIVE: u32 = 0x80000000u;
// a grid node this many cells outside a collider still counts as on it (sim::colliders)
const CONTACT_TOLERANCE: f32 = 1.0e-3;



// Collider kinds and modes
const COLLIDER_GROUND: u32 = 0u;
const COLLIDER_WALLS: u32 = 1u;
const COLLIDER_SPHERE: u32 = 2u;
const COLLIDER_BOX: u32 = 3u;
const COLLIDER_MESH: u32 = 4u;
// a mesh field's brick-table entry with no brick
const NO_BRICK: u32 = 0xffffffffu;
const MODE_STICKY: u32 = 0u;
const MODE_SLIP: u32 = 1u;
const MODE_SEPARATE: u32 = 2u;

struct Collider {
    // centre (pivot) now.xyz, radius (sphere) or height (ground)
    a: vec4<f32>,
    // half_size.xyz (box), friction
    b: vec4<f32>,
    // velocity.xyz of the centre, unused
    vel: vec4<f32>,
    // kind, mode, wall cells or mesh brick-table offset, mesh brick offset
    kind: vec4<u32>,
    // world-from-local rotation (w, x, y, z) of a box's axes or a mesh's rest placement
    rot: vec4<f32>,
    // angular velocity.xyz about the centre, mesh lattice spacing
    omega: vec4<f32>,
    // mesh lattice origin (rest placement).xyz, the field's "far" value
    field: vec4<f32>,
    // mesh bricks per axis.xyz, where a deforming mesh's surface velocities start in mesh_phi
    // (0: none)
    dims: vec4<u32>,
    // centre at rest.xyz, unused
    pivot: vec4<f32>,
}

struct Params {
    // domain_min.xyz, dx
    origin: vec4<f32>,
    // nodes per axis xyz, particle count
    nodes: vec4<u32>,
    // blocks per axis xyz, block capacity
    blocks: vec4<u32>,
    // gravity.xyz, dt
    gravity_dt: vec4<f32>,
    // fixed-point scale for momentum, for mass, and their inverses
    scales: vec4<f32>,
    // collider count, total F tracked (1) or not (0), substep index in the frame, rigid bodies
    counts: vec4<u32>,
    // domain_max.xyz, unused
    domain_max: vec4<f32>,
    // the energy guard's limit less the frozen particles' energy (J), unused ×3
    energy: vec4<f32>,
    colliders: array<Collider, 8>,
}

struct Material {
    // μ, λ, κ (bulk modulus), ρ
    elastic: vec4<f32>,
    // unused (α0 is applied at setup), β, ξ, M
    nacc: vec4<f32>,
    // pseudo-centre exponent k (negative = infinity), Drucker-Prager friction coefficient α, unused, unused
    extra: vec4<f32>,
    // model (`MODEL_*` in models.wgsl), return map, has plastic state (0/1), unused
    kind: vec4<u32>,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> materials: array<Material>;
// position.xyz, initial volume
@group(0) @binding(2) var<storage, read_write> pos: array<vec4<f32>>;
// velocity.xyz, mass
@group(0) @binding(3) var<storage, read_write> vel: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> material_id: array<u32>;
// deformation gradient F, row-major, 9 per particle
@group(0) @binding(5) var<storage, read_write> defgrad: array<f32>;
// APIC affine velocity C, row-major, 9 per particle
@group(0) @binding(6) var<storage, read_write> affine: array<f32>;
// plastic state: NACC alpha (log J_p), Drucker-Prager volume correction; one word when no model needs it
@group(0) @binding(7) var<storage, read_write> plastic: array<f32>;
@group(0) @binding(8) var<storage, read_write> block_table: array<atomic<u32>>;
@group(0) @binding(9) var<storage, read_write> block_list: array<u32>;
@group(0) @binding(10) var<storage, read_write> stats: array<atomic<u32>>;
// binding 11: the grid accumulator, declared by the atomics variant (atomics_*.wgsl)
// grid velocity after the grid update: velocity.xyz, mass
@group(0) @binding(12) var<storage, read_write> grid_v: array<vec4<f32>>;
// polar rotation of F as a quaternion (w, x, y, z), written once per frame
@group(0) @binding(13) var<storage, read_write> rotation: array<vec4<f32>>;
// total deformation gradient F = F^E F^P, row-major 3x3 per particle; only scenes that deform
// their Gaussians by it bind a full buffer (sim::total_deformation)
@group(0) @binding(14) var<storage, read_write> total_defgrad: array<f32>;
// rigid bodies (shaders/rigid.wgsl): each particle's body or NO_BODY, the particles of each body
// in order, where each body's list starts (bodies + 1 entries), and each body's motion per substep
@group(0) @binding(15) var<storage, read_write> rigid_body: array<u32>;
@group(0) @binding(16) var<storage, read_write> rigid_members: array<u32>;
@group(0) @binding(17) var<storage, read_write> rigid_offsets: array<u32>;
@group(0) @binding(18) var<storage, read_write> rigid_state: array<f32>;
// per-particle elastic energy V0 ψ(F) from the latest P2G, and one energy sum per particle
// workgroup (shaders/energy.wgsl): the per-substep energy guard
@group(0) @binding(19) var<storage, read_write> elastic_energy: array<f32>;
@group(0) @binding(20) var<storage, read_write> energy_partials: array<f32>;
// mesh colliders' narrow-band fields (sim::mesh_sdf): brick tables, then per field 64 values
// per brick and, for a deforming mesh, 3 surface-velocity components per node after them
@group(0) @binding(21) var<storage, read> mesh_table: array<u32>;
@group(0) @binding(22) var<storage, read> mesh_phi: array<f32>;

/// Linear thread index over a 2-D dispatch (more than 65535 workgroups need the y dimension).
fn thread_index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wid.y * nwg.x + wid.x) * WG + lid;
}

fn load_mat3(buf_index: u32, which: u32) -> mat3x3<f32> {
    // Row-major storage; WGSL matrices are column-major, so build from columns.
    var m: array<f32, 9>;
    let b = buf_index * 9u;
    if which == 0u {
        for (var i = 0u; i < 9u; i++) { m[i] = defgrad[b + i]; }
    } else {
        for (var i = 0u; i < 9u; i++) { m[i] = affine[b + i]; }
    }
    return mat3x3<f32>(
        vec3<f32>(m[0], m[3], m[6]),
        vec3<f32>(m[1], m[4], m[7]),
        vec3<f32>(m[2], m[5], m[8]),
    );
}

fn store_defgrad(p: u32, f: mat3x3<f32>) {
    let b = p * 9u;
    for (var r = 0u; r < 3u; r++) {
        for (var c = 0u; c < 3u; c++) { defgrad[b + r * 3u + c] = f[c][r]; }
    }
}

fn store_affine(p: u32, m: mat3x3<f32>) {
    let b = p * 9u;
    for (var r = 0u; r < 3u; r++) {
        for (var c = 0u; c < 3u; c++) { affine[b + r * 3u + c] = m[c][r]; }
    }
}

/// Quadratic B-spline weights for the three nodes of one axis (fx in [0.5, 1.5)).
fn bspline(fx: vec3<f32>) -> array<vec3<f32>, 3> {
    let a = vec3<f32>(1.5) - fx;
    let b = fx - vec3<f32>(1.0);
    let c = fx - vec3<f32>(0.5);
    return array<vec3<f32>, 3>(0.5 * a * a, vec3<f32>(0.75) - b * b, 0.5 * c * c);
}

/// Lower node of a particle's 3×3×3 stencil, in node coordinates relative to the domain origin.
fn stencil_base(x: vec3<f32>) -> vec3<i32> {
    let xg = (x - params.origin.xyz) / params.origin.w;
    return vec3<i32>(floor(xg - vec3<f32>(0.5)));
}

/// Whether the whole 3×3×3 stencil at `base` lies inside the node grid.
fn stencil_inside(base: vec3<i32>) -> bool {
    let hi = vec3<i32>(params.nodes.xyz) - vec3<i32>(3);
    return all(base >= vec3<i32>(0)) && all(base <= hi);
}

fn block_key(b: vec3<u32>) -> u32 {
    return (b.z * params.blocks.y + b.y) * params.blocks.x + b.x;
}

/// Grid slot of a node: its block's slot × 64 + the node's place in the 4×4×4 block.
/// Returns BLOCK_EMPTY when the block was not allocated.
fn node_slot(n: vec3<u32>) -> u32 {
    let slot = atomicLoad(&block_table[block_key(n >> vec3<u32>(2u))]);
    if slot >= BLOCK_MARKED {
        return BLOCK_EMPTY;
    }
    let l = n & vec3<u32>(3u);
    return slot * 64u + (l.z * 16u + l.y * 4u + l.x);
}

fn is_finite3(v: vec3<f32>) -> bool {
    // NaN fails every comparison; infinities exceed the largest finite f32.
    let big = vec3<f32>(3.0e38);
    return all(abs(v) <= big);
}
