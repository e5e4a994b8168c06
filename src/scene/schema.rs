//! Scene schema. Every struct denies unknown keys so a typo is an error, not a silent default.
//! Keep `docs/scene.md` in step with this file.

use serde::{Deserialize, Serialize};

/// The material models are the solver's own (one definition); the scene file names them.
pub use crate::sim::params::{ModelKind, ReturnMap};

fn default_fps() -> f32 {
    24.0
}
fn default_frames() -> u32 {
    24
}
fn default_gravity() -> [f32; 3] {
    [0.0, 0.0, -9.81]
}
fn default_cfl() -> f32 {
    0.4
}
fn default_ppc() -> u32 {
    8
}
fn default_one() -> f32 {
    1.0
}
fn default_k() -> f32 {
    2.0
}
fn default_friction() -> f32 {
    0.5
}
fn default_white() -> [f32; 3] {
    [1.0, 1.0, 1.0]
}

#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    #[serde(default)]
    pub simulation: Simulation,
    #[serde(default)]
    pub materials: Vec<Material>,
    #[serde(default)]
    pub objects: Vec<Object>,
    #[serde(default)]
    pub colliders: Vec<Collider>,
    #[serde(default)]
    pub lights: Vec<Light>,
    #[serde(default)]
    pub ambient: Option<[f32; 3]>,
    pub camera: Option<Camera>,
    #[serde(default)]
    pub output: Output,
    #[serde(default)]
    pub render: RenderSettings,
}

/// How the simulated state is shown; none of these changes the simulation itself.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RenderSettings {
    /// Which deformation gradient deforms the Gaussians in the caches and images (eq. A10):
    /// `elastic` (F^E, the default, as PhysGaussian) or `total` (F = F^E F^P, which the solver
    /// then integrates beside F^E). See docs/render.md for both side by side.
    #[serde(default)]
    pub deform: crate::sim::frames::DeformBy,
    /// Render the splats' shadows onto the `ground` collider's plane as the EXR's `shadow`
    /// channel (needs a ground collider and a light).
    #[serde(default)]
    pub shadow_catcher: bool,
    /// Display-side cap on a Gaussian's largest axis over its middle one (default 4; `inf`
    /// turns it off). The simulation and the splat caches keep the true shape.
    pub max_anisotropy: Option<f32>,
    /// Display-side cap on a Gaussian's largest axis over its largest rest axis, the stretch of
    /// F shown (default 2; `inf` turns it off).
    pub max_stretch: Option<f32>,
}

#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    #[default]
    Cpu,
    Gpu,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    #[serde(default)]
    pub backend: BackendKind,
    /// Grid spacing in metres; particles are seeded at `dx / 2` unless a source says otherwise.
    pub dx: Option<f32>,
    /// Lower corner of the simulation domain; default: the objects' bounds plus a margin.
    pub domain_min: Option<[f32; 3]>,
    pub domain_max: Option<[f32; 3]>,
    #[serde(default = "default_gravity")]
    pub gravity: [f32; 3],
    #[serde(default = "default_fps")]
    pub fps: f32,
    #[serde(default = "default_frames")]
    pub frames: u32,
    /// CFL number for the automatic substep (fraction of a cell per substep, and of the
    /// elastic wave's crossing time).
    #[serde(default = "default_cfl")]
    pub cfl: f32,
    /// A fixed substep; refused (with the stable bound in the message) when too large.
    pub substep: Option<f32>,
    /// Upper bound on the automatic substep (Table A1's Δt_step): the CFL step, never longer.
    pub max_substep: Option<f32>,
    /// Bit-identical results run to run on the GPU (ordered/fixed-point reductions).
    #[serde(default)]
    pub deterministic: bool,
    /// Particles per grid cell when seeding built-in shapes and mesh interiors.
    #[serde(default = "default_ppc")]
    pub particles_per_cell: u32,
}

impl Default for Simulation {
    fn default() -> Self {
        Self {
            backend: BackendKind::Cpu,
            dx: None,
            domain_min: None,
            domain_max: None,
            gravity: default_gravity(),
            fps: default_fps(),
            frames: default_frames(),
            cfl: default_cfl(),
            substep: None,
            max_substep: None,
            deterministic: false,
            particles_per_cell: default_ppc(),
        }
    }
}

/// A material, with the parameters of the paper's Table A1.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Material {
    pub name: String,
    pub model: ModelKind,
    /// Young's modulus (Pa).
    #[serde(rename = "E")]
    pub youngs_modulus: f32,
    /// Poisson's ratio.
    pub nu: f32,
    /// Density (kg/m³).
    pub rho: f32,
    /// NACC: initial hardening α0 (log J_p form); default -0.5 as in Table A1.
    pub alpha0: Option<f32>,
    /// NACC: cohesion β.
    pub beta: Option<f32>,
    /// NACC: hardening factor ξ.
    pub xi: Option<f32>,
    /// NACC: slope of the critical state line M; give either `M` or `friction_angle_deg`.
    #[serde(rename = "M")]
    pub m: Option<f32>,
    /// Friction angle (degrees): NACC derives M from it, Drucker–Prager uses it directly.
    pub friction_angle_deg: Option<f32>,
    #[serde(default)]
    pub return_map: ReturnMap,
    /// Exponent of the pseudo-centre map; `inf` in TOML is written as `inf`.
    #[serde(default = "default_k")]
    pub k: f32,
    /// NACC: Weibull modulus of a random strength field (real brittle material breaks at its
    /// flaws; 5–20 for brittle solids, larger is more uniform). Unset: the paper's uniform
    /// strength. The table's α0 is then the median particle's (docs/sim.md "Fracture").
    pub weibull_modulus: Option<f32>,
    /// NACC: correlation length of the strength field (m), the spacing of its flaws; the
    /// outcome stops changing with dx once dx is well below it. Default 0.02.
    pub flaw_length: Option<f32>,
    /// NACC: seed of the strength field's realisation. Default 0.
    pub flaw_seed: Option<u64>,
    /// NACC: crack-band length ℓ (m), the cell size the softening law holds at. Softening
    /// (α-raising) increments scale by dx/ℓ, so a one-cell crack band dissipates the same energy
    /// at every dx. Unset: the paper's law at every dx (docs/sim.md "Fracture").
    pub crack_band: Option<f32>,
    /// Blinn-Phong shininess for relighting. Unset: the source's own where its material says one
    /// (spec-gloss glossiness, OBJ `Ns`), else 32.
    #[serde(default)]
    pub shininess: Option<f32>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// A box of the given full size, centred on the object's origin.
    Box {
        size: [f32; 3],
    },
    Sphere {
        radius: f32,
    },
    Cylinder {
        radius: f32,
        height: f32,
    },
    /// An ellipsoid with semi-axes `radii` along local X, Y, Z (a watermelon, a kiwi).
    Ellipsoid {
        radii: [f32; 3],
    },
}

/// Colours a built-in shape's Gaussians by the material the segments gave them (applied after
/// the segments, in order; later rules win): a rind green, seeds black.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Paint {
    /// Gaussians of this material get the colour.
    pub material: String,
    /// Linear RGB.
    pub color: [f32; 3],
    /// Optional stripes running along the local Z axis (a watermelon's rind).
    pub stripes: Option<Stripes>,
}

/// `count` stripes of `color` around the local Z axis, each `width` (0..1) of its period wide.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Stripes {
    pub color: [f32; 3],
    pub count: u32,
    #[serde(default = "default_half")]
    pub width: f32,
}

fn default_half() -> f32 {
    0.5
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Transform {
    #[serde(default)]
    pub translate: [f32; 3],
    /// Euler angles in degrees, applied X then Y then Z.
    #[serde(default)]
    pub rotate_deg: [f32; 3],
    #[serde(default = "default_one")]
    pub scale: f32,
}

impl Default for Transform {
    fn default() -> Self {
        Self { translate: [0.0; 3], rotate_deg: [0.0; 3], scale: 1.0 }
    }
}

/// How an object's interior gets colours (paper §3.1.2).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Texture {
    /// `propagate`, `exemplar` or `exemplar:<image>` (patches from the surface or an image, the
    /// image path relative to the scene file), `procedural:<recipe>` (watermelon, kiwi, cake, bread,
    /// pumpkin, dragonfruit, pineapple) or `external:<command>`.
    pub method: String,
    pub prompt: Option<String>,
    #[serde(default)]
    pub seed: u64,
}

/// A segmentation rule: Gaussians it selects get `material`. Later rules win.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "by", rename_all = "snake_case", deny_unknown_fields)]
pub enum SegmentRule {
    /// Everything within `max_depth` metres of the surface (a rind).
    Depth {
        material: String,
        max_depth: f32,
    },
    Box {
        material: String,
        min: [f32; 3],
        max: [f32; 3],
    },
    Sphere {
        material: String,
        center: [f32; 3],
        radius: f32,
    },
    /// Base colour within `tolerance` (linear RGB distance) of `color`.
    Color {
        material: String,
        color: [f32; 3],
        tolerance: f32,
    },
    /// k-means on colour; cluster `cluster` of `clusters` gets `material`.
    Kmeans {
        material: String,
        clusters: u32,
        cluster: u32,
    },
    /// glTF material name (exact).
    GltfMaterial {
        material: String,
        name: String,
    },
    /// glTF node name (exact).
    GltfNode {
        material: String,
        name: String,
    },
    /// A mesh source's per-vertex weight `attribute` (glTF `_NAME`, a PLY vertex property) at
    /// least `threshold`, interpolated at the nearest surface point.
    Weight {
        material: String,
        attribute: String,
        #[serde(default = "default_half")]
        threshold: f32,
    },
}

impl SegmentRule {
    pub fn material(&self) -> &str {
        match self {
            SegmentRule::Depth { material, .. }
            | SegmentRule::Box { material, .. }
            | SegmentRule::Sphere { material, .. }
            | SegmentRule::Color { material, .. }
            | SegmentRule::Kmeans { material, .. }
            | SegmentRule::GltfMaterial { material, .. }
            | SegmentRule::GltfNode { material, .. }
            | SegmentRule::Weight { material, .. } => material,
        }
    }

    /// The particles the rule selects, without the material it gives them.
    pub fn region(&self) -> Region {
        match self.clone() {
            SegmentRule::Depth { max_depth, .. } => Region::Depth { max_depth },
            SegmentRule::Box { min, max, .. } => Region::Box { min, max },
            SegmentRule::Sphere { center, radius, .. } => Region::Sphere { center, radius },
            SegmentRule::Color { color, tolerance, .. } => Region::Color { color, tolerance },
            SegmentRule::Kmeans { clusters, cluster, .. } => Region::Kmeans { clusters, cluster },
            SegmentRule::GltfMaterial { name, .. } => Region::GltfMaterial { name },
            SegmentRule::GltfNode { name, .. } => Region::GltfNode { name },
            SegmentRule::Weight { attribute, threshold, .. } => Region::Weight { attribute, threshold },
        }
    }
}

/// Which particles of an object a rule selects: a [`SegmentRule`] without its `material`
/// (`[[objects.pins]]`' `select`); the fields mean what they mean there.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "by", rename_all = "snake_case", deny_unknown_fields)]
pub enum Region {
    Depth {
        max_depth: f32,
    },
    Box {
        min: [f32; 3],
        max: [f32; 3],
    },
    Sphere {
        center: [f32; 3],
        radius: f32,
    },
    Color {
        color: [f32; 3],
        tolerance: f32,
    },
    Kmeans {
        clusters: u32,
        cluster: u32,
    },
    GltfMaterial {
        name: String,
    },
    GltfNode {
        name: String,
    },
    Weight {
        attribute: String,
        #[serde(default = "default_half")]
        threshold: f32,
    },
}

/// Particles that follow a keyframed pose kinematically (prescribed position and velocity every
/// substep), driving the rest of the object through the grid.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Pin {
    pub select: Region,
    /// The pose of the object's origin over time; none: held still.
    pub path: Option<PosePath>,
}

/// Keyframed rigid poses: rows `[t, x, y, z]` or `[t, x, y, z, qw, qx, qy, qz]` (seconds,
/// increasing; no quaternion: the identity), positions linear, rotations slerped, held outside.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PosePath {
    pub keyframes: Vec<Vec<f32>>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Object {
    pub name: String,
    /// A splat or mesh file (`.ply`, `.spz`, `.splat`, `.glb`, `.gltf`), relative to the scene file.
    pub source: Option<String>,
    /// A built-in shape, when there is no `source`.
    pub shape: Option<Shape>,
    /// Base colour of built-in shapes (linear RGB).
    pub color: Option<[f32; 3]>,
    #[serde(default)]
    pub transform: Transform,
    /// Material name (from `[[materials]]`) for everything the segments do not claim.
    pub material: String,
    #[serde(default)]
    pub velocity: [f32; 3],
    /// Initial angular velocity (rad/s) about the object's centre.
    #[serde(default)]
    pub angular_velocity: [f32; 3],
    /// Fill the interior with Gaussians (captures and meshes are surfaces only).
    #[serde(default)]
    pub fill: bool,
    pub texture: Option<Texture>,
    #[serde(default)]
    pub segments: Vec<SegmentRule>,
    /// Pinned parts: particles that follow a keyframed path kinematically.
    #[serde(default)]
    pub pins: Vec<Pin>,
    /// Built-in shapes only: colours by material, after the segments.
    #[serde(default)]
    pub paint: Vec<Paint>,
    /// How a splat `source` stores colour: `srgb_display` (the 3DGS convention, the default) or
    /// `linear`; converted once on load. Meshes follow glTF's rules and shapes' `color` is
    /// linear, so neither takes it.
    pub color_space: Option<crate::gaussians::color::ColorSpace>,
}

#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum BoundaryMode {
    /// Velocity set to the collider's.
    #[default]
    Sticky,
    /// Normal component removed, tangential kept (with friction).
    Slip,
    /// Only the inward normal component removed (with Coulomb friction).
    Separate,
}

/// A keyframed path for a kinematic collider: positions interpolated linearly, orientations
/// by slerp, relative to the first keyframe ([`crate::sim::motion`]).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Path {
    /// `[[t, x, y, z], ...]` or `[[t, x, y, z, qw, qx, qy, qz], ...]` (one length for all
    /// rows), times in seconds, increasing.
    pub keyframes: Vec<Vec<f32>>,
}

fn identity_quat() -> [f32; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Collider {
    /// The plane z = `height` (normal +Z).
    Ground {
        #[serde(default)]
        height: f32,
        #[serde(default)]
        mode: BoundaryMode,
        #[serde(default = "default_friction")]
        friction: f32,
    },
    /// The six walls of the domain box.
    Walls {
        #[serde(default)]
        mode: BoundaryMode,
        #[serde(default = "default_friction")]
        friction: f32,
    },
    Sphere {
        center: [f32; 3],
        radius: f32,
        #[serde(default)]
        mode: BoundaryMode,
        #[serde(default = "default_friction")]
        friction: f32,
        /// Constant velocity (a bullet); ignored when `path` is given.
        #[serde(default)]
        velocity: [f32; 3],
        /// Constant spin (rad/s) about `center`; ignored when `path` is given.
        #[serde(default)]
        angular_velocity: [f32; 3],
        path: Option<Path>,
    },
    Box {
        center: [f32; 3],
        half_size: [f32; 3],
        /// Orientation `[w, x, y, z]` of the box's axes (`half_size` is along them).
        #[serde(default = "identity_quat")]
        rotation: [f32; 4],
        #[serde(default)]
        mode: BoundaryMode,
        #[serde(default = "default_friction")]
        friction: f32,
        #[serde(default)]
        velocity: [f32; 3],
        #[serde(default)]
        angular_velocity: [f32; 3],
        path: Option<Path>,
    },
    /// A thin blade: a box with a tiny thickness, swept along its path.
    Blade {
        center: [f32; 3],
        /// Edge direction and length.
        half_size: [f32; 3],
        #[serde(default = "identity_quat")]
        rotation: [f32; 4],
        #[serde(default)]
        velocity: [f32; 3],
        #[serde(default)]
        angular_velocity: [f32; 3],
        path: Option<Path>,
    },
    /// Any triangle mesh (or a per-frame sequence `name_####.obj`, or an animated glTF/GLB) as a
    /// collider.
    Mesh {
        /// A mesh file relative to the scene file, or a sequence pattern with `#`s.
        source: String,
        /// Placement, as for objects; `translate` is the pivot of rotations.
        #[serde(default)]
        transform: Transform,
        #[serde(default)]
        mode: BoundaryMode,
        #[serde(default = "default_friction")]
        friction: f32,
        #[serde(default)]
        velocity: [f32; 3],
        #[serde(default)]
        angular_velocity: [f32; 3],
        path: Option<Path>,
        /// Sequence frames per second (default `simulation.fps`).
        fps: Option<f32>,
        /// Which animation of an animated glTF/GLB `source` deforms the collider (by name;
        /// default the file's first). Its clock is the simulation's: key time t s acts at t s.
        animation: Option<String>,
    },
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Light {
    Point {
        position: [f32; 3],
        #[serde(default = "default_white")]
        color: [f32; 3],
        #[serde(default = "default_one")]
        intensity: f32,
        #[serde(default = "default_true")]
        shadows: bool,
    },
    Directional {
        direction: [f32; 3],
        #[serde(default = "default_white")]
        color: [f32; 3],
        #[serde(default = "default_one")]
        intensity: f32,
        #[serde(default = "default_true")]
        shadows: bool,
    },
    Spot {
        position: [f32; 3],
        direction: [f32; 3],
        cone_deg: f32,
        #[serde(default = "default_white")]
        color: [f32; 3],
        #[serde(default = "default_one")]
        intensity: f32,
        #[serde(default = "default_true")]
        shadows: bool,
    },
}

fn default_true() -> bool {
    true
}

#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Projection {
    #[default]
    Perspective,
    Orthographic,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub position: [f32; 3],
    pub look_at: [f32; 3],
    #[serde(default = "default_up")]
    pub up: [f32; 3],
    /// Vertical field of view (perspective).
    #[serde(default = "default_fov")]
    pub fov_deg: f32,
    /// Height of the view in metres (orthographic).
    pub ortho_height: Option<f32>,
    #[serde(default)]
    pub projection: Projection,
    #[serde(default = "default_width")]
    pub width: u32,
    #[serde(default = "default_height")]
    pub height: u32,
    /// Keyframes `[[t, px, py, pz, tx, ty, tz], ...]` (seconds, increasing): position and
    /// look-at interpolated linearly, held before the first and after the last; they replace
    /// `position` and `look_at` for every frame.
    pub path: Option<CameraPath>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraPath {
    pub keyframes: Vec<[f32; 7]>,
}

impl CameraPath {
    /// Position and look-at at time `t`; `None` without keyframes.
    pub fn at(&self, t: f32) -> Option<([f32; 3], [f32; 3])> {
        let k = &self.keyframes;
        let pose = |r: &[f32; 7]| ([r[1], r[2], r[3]], [r[4], r[5], r[6]]);
        let first = k.first()?;
        if t <= first[0] || k.len() == 1 {
            return Some(pose(first));
        }
        for w in k.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            if t <= b[0] {
                let s = if b[0] > a[0] { (t - a[0]) / (b[0] - a[0]) } else { 1.0 };
                let lerp = |i: usize| a[i] + s * (b[i] - a[i]);
                return Some(([lerp(1), lerp(2), lerp(3)], [lerp(4), lerp(5), lerp(6)]));
            }
        }
        k.last().map(pose)
    }
}

fn default_up() -> [f32; 3] {
    [0.0, 0.0, 1.0]
}
fn default_fov() -> f32 {
    40.0
}
fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum OutputFormat {
    Ply,
    /// SPZ frame sequence (`spz/`), see `cache::splat_seq`.
    Spz,
    /// PlayCanvas SOG frame sequence (`sog/`).
    Sog,
    Mcap,
    /// The whole bake in one compact file (`bake.splat4d`), see `formats::splat4d`.
    Splat4d,
    /// A review page that plays the bake in a browser from disk (`viewer/index.html`), see
    /// `cache::viewer`.
    Viewer,
    Vdb,
    Usd,
    Png,
    Exr,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Output {
    #[serde(default = "default_formats")]
    pub formats: Vec<OutputFormat>,
    /// Voxel size of VDB volumes; default: the simulation's dx.
    pub vdb_voxel: Option<f32>,
}

fn default_formats() -> Vec<OutputFormat> {
    vec![OutputFormat::Ply]
}

impl Default for Output {
    fn default() -> Self {
        Self { formats: default_formats(), vdb_voxel: None }
    }
}
