//! Scene → particles: seeds built-in shapes, loads splat files, applies each object's transform,
//! initial motion and segment rules, and returns one Gaussian per particle (Gaussian `i` is
//! particle `i`, objects are contiguous in scene order).
//!
//! [`object_cloud`] returns an object's Gaussians in its local frame (shapes are seeded; mesh and
//! splat sources go through the prepare pipeline: sampling, `fill`, `texture`) and
//! [`apply_segments`] assigns materials by every rule `convert --segment` knows.
//!
//! Segment rules `box` and `sphere` are in the object's local frame (before its transform), so a
//! rule stays right when the object is moved; `depth` is in metres below the object's surface.

use std::path::{Path, PathBuf};

use nalgebra::{Rotation3, Vector3};
use rand::Rng;
use rand::SeedableRng;
use thiserror::Error;

use crate::gaussians::{Cloud, ObjectSpan};
use crate::prepare::segment::GltfLabels;
use crate::scene::{Object, Region, Scene, Shape};
use crate::sim::frames::ParticleSetup;

#[derive(Debug, Error)]
pub enum PrepareError {
    #[error("objects[{index}] `{object}`: unknown material `{material}`")]
    UnknownMaterial { index: usize, object: String, material: String },
    #[error("objects[{index}] `{object}`: needs `shape` or `source`")]
    NoGeometry { index: usize, object: String },
    #[error("objects[{index}] `{object}`: color_space applies to splat sources only ({why})")]
    ColorSpace { index: usize, object: String, why: &'static str },
    #[error("objects[{index}] `{object}`: {path}: {message}")]
    Source { index: usize, object: String, path: PathBuf, message: String },
    #[error("objects[{index}] `{object}`: segments: {message}")]
    Segment { index: usize, object: String, message: String },
    #[error(
        "objects[{index}] `{object}`: seeding gives no particles (shape smaller than the particle spacing {spacing} m)"
    )]
    Empty { index: usize, object: String, spacing: f32 },
    #[error(
        "objects[{index}] `{object}`: seeding would create {count} particles, past the {limit} the solver can \
         number (32-bit ids); raise simulation.dx"
    )]
    TooMany { index: usize, object: String, count: u64, limit: u64 },
    #[error("scene has no objects")]
    NoObjects,
    #[error("objects[{index}] `{object}`: pins[{pin}] selects no particle")]
    EmptyPin { index: usize, object: String, pin: usize },
    #[error("pins: {0}")]
    Pins(#[source] crate::sim::SimError),
}

/// Upper bound on seeded particles per object, checked before allocating: the solver numbers
/// particles with 32-bit ids. Memory is priced, not capped, by `bake::memory` before seeding.
pub const MAX_PARTICLES_PER_OBJECT: u64 = u32::MAX as u64;

/// The scene's particles and Gaussians, and which range belongs to which object.
pub struct SceneParticles {
    pub cloud: Cloud,
    pub setup: ParticleSetup,
    pub objects: Vec<ObjectSpan>,
    /// The grid spacing the particles were seeded for.
    pub dx: f32,
    /// Per scene material: the mean relighting shininess its Gaussians' source materials give
    /// (spec-gloss glossiness, OBJ `Ns`), where any do.
    pub source_shininess: Vec<Option<f32>>,
    /// Where the preparing time went, summed over objects (`bake --profile` shows it).
    pub times: PrepTimes,
    /// The pinned particles and their tracks (`[[objects.pins]]`, in scene order).
    pub pins: crate::sim::pins::PinSet,
    /// What each object's preparing warned about (an open mesh marked `fill`), naming the object.
    pub warnings: Vec<String>,
}

/// Seconds spent filling and texturing source objects (the rest of loading is reading and
/// seeding).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PrepTimes {
    pub fill_s: f64,
    pub texture_s: f64,
}

/// The grid spacing: `simulation.dx`, else 1/32 of the largest object extent (shapes) or 0.02 m.
pub fn scene_dx(scene: &Scene) -> f32 {
    if let Some(dx) = scene.simulation.dx {
        return dx;
    }
    let extent = scene
        .objects
        .iter()
        .filter_map(|o| {
            o.shape.map(|s| shape_half_extent(&s).iter().fold(0.0f32, |a, &b| a.max(b)) * 2.0 * o.transform.scale)
        })
        .fold(0.0f32, f32::max);
    if extent > 0.0 {
        extent / 32.0
    } else {
        0.02
    }
}

/// The contract function: Gaussians and particles of every object, in scene order.
pub fn particles_for_scene(scene: &Scene, scene_path: &Path) -> Result<(Cloud, ParticleSetup), PrepareError> {
    let p = scene_particles(scene, scene_path)?;
    Ok((p.cloud, p.setup))
}

/// As [`particles_for_scene`], with the object spans and dx.
pub fn scene_particles(scene: &Scene, scene_path: &Path) -> Result<SceneParticles, PrepareError> {
    if scene.objects.is_empty() {
        return Err(PrepareError::NoObjects);
    }
    let dx = scene_dx(scene);
    let ppc = scene.simulation.particles_per_cell.max(1);
    let volume = dx * dx * dx / ppc as f32;
    let spacing = dx / (ppc as f32).cbrt();
    let mut cloud = Cloud::with_capacity(0, 0);
    let mut setup = ParticleSetup::default();
    let mut objects = Vec::new();
    let mut shininess = ShininessSums::new(scene.materials.len());
    let mut times = PrepTimes::default();
    let mut pins = PinPlan::default();
    let mut warnings = Vec::new();
    for (index, object) in scene.objects.iter().enumerate() {
        let material = material_index(scene, index, object, &object.material)?;
        let (mut local, labels, t, notes) = object_cloud_timed(scene_path, index, object, spacing)?;
        warnings.extend(notes.into_iter().map(|w| format!("objects[{index}] `{}`: {w}", object.name)));
        times.fill_s += t.fill_s;
        times.texture_s += t.texture_s;
        if local.is_empty() {
            return Err(PrepareError::Empty { index, object: object.name.clone(), spacing });
        }
        local.material_ids.iter_mut().for_each(|m| *m = material);
        apply_segments(scene, index, object, &mut local, labels.as_ref())?;
        apply_paint(scene, index, object, &mut local)?;
        pins.add(index, object, &local, labels.as_ref())?;
        if let Some(labels) = &labels {
            shininess.add(&local.material_ids, labels);
        }
        let volumes = particle_volumes(object, &local, spacing, volume);
        let world = transform_cloud(&local, object, source_frame(scene_path, object));
        if world.sh_degree != cloud.sh_degree {
            cloud = raise_sh_degree(&cloud, world.sh_degree.max(cloud.sh_degree));
        }
        let world = raise_sh_degree(&world, cloud.sh_degree);
        let start = cloud.len();
        let centre = centroid(&world.positions);
        let omega = Vector3::from(object.angular_velocity);
        for i in 0..world.len() {
            cloud.push_from(&world, i);
            let r = Vector3::from(world.positions[i]) - centre;
            let v = Vector3::from(object.velocity) + omega.cross(&r);
            setup.positions.push(world.positions[i]);
            setup.velocities.push([v.x, v.y, v.z]);
            setup.volumes.push(volumes[i]);
            setup.material_ids.push(world.material_ids[i]);
        }
        objects.push(ObjectSpan { name: object.name.clone(), range: start..cloud.len() });
    }
    let pins =
        crate::sim::pins::PinSet::new(pins.tracks, &pins.track_of, &setup.positions).map_err(PrepareError::Pins)?;
    Ok(SceneParticles { cloud, setup, objects, dx, source_shininess: shininess.means(), times, pins, warnings })
}

/// Each particle's volume. A shape is seeded one particle per lattice cell, so each holds the
/// cell's `volume`. A source (a mesh's surface samples over its interior fill, or a capture's
/// Gaussians) has as many particles as its file or sampler made, often many per cell near the
/// surface: there each occupied cell of the particle spacing shares its volume among the
/// particles in it, so the object's mass is ρ times the space it fills, not ρ times its
/// sample count (a 50k-sample skin weighed several times the body it wraps). A filled source
/// weighs its fill's volume.
fn particle_volumes(object: &Object, local: &Cloud, world_spacing: f32, volume: f32) -> Vec<f32> {
    if object.source.is_none() {
        return vec![volume; local.len()];
    }
    // Bin in the object's own frame at its local spacing, so the interior fill's lattice (one
    // point per cell) lands one point per bin whatever the object's rotation; the bins are
    // centred on a fill point when there is one.
    let spacing = world_spacing / object.transform.scale.max(1e-12);
    let origin = match local.interior.iter().position(|&inside| inside) {
        Some(i) => local.positions[i].map(|c| c - 0.5 * spacing),
        None => local.bounds().map_or([0.0; 3], |(lo, _)| lo),
    };
    let cell_of = |p: &[f32; 3]| std::array::from_fn::<i64, 3, _>(|k| ((p[k] - origin[k]) / spacing).floor() as i64);
    let mut counts: std::collections::HashMap<[i64; 3], u32> = std::collections::HashMap::new();
    for p in &local.positions {
        *counts.entry(cell_of(p)).or_insert(0) += 1;
    }
    let mut volumes: Vec<f32> =
        local.positions.iter().map(|p| volume / counts.get(&cell_of(p)).copied().unwrap_or(1) as f32).collect();
    // The occupied cells overhang the surface by half a spacing on average; the fill's lattice
    // (a point per cell whose centre is inside) is the unbiased volume, so a filled source
    // weighs exactly that.
    let filled = local.interior.iter().filter(|&&inside| inside).count();
    let total: f64 = volumes.iter().map(|&v| v as f64).sum();
    if filled > 0 && total > 0.0 {
        let scale = (filled as f64 * volume as f64 / total) as f32;
        volumes.iter_mut().for_each(|v| *v *= scale);
    }
    volumes
}

/// The pins of the objects seen so far: one track per `[[objects.pins]]` entry, and each
/// particle's track (later pins of an object win).
#[derive(Default)]
struct PinPlan {
    tracks: Vec<crate::sim::pins::PoseTrack>,
    track_of: Vec<u32>,
}

impl PinPlan {
    /// Adds `object`'s particles (its local cloud, appended next) and the tracks its pins select.
    fn add(
        &mut self,
        index: usize,
        object: &Object,
        local: &Cloud,
        labels: Option<&GltfLabels>,
    ) -> Result<(), PrepareError> {
        let start = self.track_of.len();
        self.track_of.resize(start + local.len(), crate::sim::pins::NO_PIN);
        for (pin, rule) in object.pins.iter().enumerate() {
            let selected = select_region(index, object, local, &rule.select, labels)?;
            if !selected.iter().any(|&s| s) {
                return Err(PrepareError::EmptyPin { index, object: object.name.clone(), pin });
            }
            let track = self.tracks.len() as u32;
            self.tracks.push(crate::scene::solver::pose_track(rule.path.as_ref()));
            for (slot, sel) in self.track_of[start..].iter_mut().zip(selected) {
                if sel {
                    *slot = track;
                }
            }
        }
        Ok(())
    }
}

/// Per scene material, the sum and count of the source shininess its Gaussians carry.
struct ShininessSums(Vec<(f64, usize)>);

impl ShininessSums {
    fn new(materials: usize) -> Self {
        Self(vec![(0.0, 0); materials])
    }

    fn add(&mut self, material_ids: &[u32], labels: &GltfLabels) {
        for (i, &m) in material_ids.iter().enumerate() {
            let source = labels.material.get(i).and_then(|&s| labels.material_shininess.get(s as usize));
            if let (Some(Some(s)), Some(sum)) = (source, self.0.get_mut(m as usize)) {
                sum.0 += *s as f64;
                sum.1 += 1;
            }
        }
    }

    fn means(&self) -> Vec<Option<f32>> {
        self.0.iter().map(|&(sum, n)| (n > 0).then(|| (sum / n as f64) as f32)).collect()
    }
}

fn material_index(scene: &Scene, index: usize, object: &Object, name: &str) -> Result<u32, PrepareError> {
    scene.materials.iter().position(|m| m.name == name).map(|i| i as u32).ok_or_else(|| PrepareError::UnknownMaterial {
        index,
        object: object.name.clone(),
        material: name.to_string(),
    })
}

fn shape_half_extent(shape: &Shape) -> [f32; 3] {
    match *shape {
        Shape::Box { size } => [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
        Shape::Sphere { radius } => [radius; 3],
        Shape::Cylinder { radius, height } => [radius, radius, height / 2.0],
        Shape::Ellipsoid { radii } => radii,
    }
}

/// Signed distance (negative inside) to the shape's surface, in its local frame; the cylinder's
/// axis is Z.
pub fn shape_sdf(shape: &Shape, p: [f32; 3]) -> f32 {
    match *shape {
        Shape::Box { size } => {
            let q = [p[0].abs() - size[0] / 2.0, p[1].abs() - size[1] / 2.0, p[2].abs() - size[2] / 2.0];
            let outside = Vector3::new(q[0].max(0.0), q[1].max(0.0), q[2].max(0.0)).norm();
            outside + q[0].max(q[1]).max(q[2]).min(0.0)
        }
        Shape::Sphere { radius } => Vector3::from(p).norm() - radius,
        Shape::Cylinder { radius, height } => {
            let dr = (p[0] * p[0] + p[1] * p[1]).sqrt() - radius;
            let dz = p[2].abs() - height / 2.0;
            Vector3::new(dr.max(0.0), dz.max(0.0), 0.0).norm() + dr.max(dz).min(0.0)
        }
        Shape::Ellipsoid { radii } => {
            // Quilez's first-order distance k0 (k0 - 1) / k1: exact on the axes and at the
            // surface, within a few per cent between (enough for a rind's depth rule).
            let r = Vector3::from(radii).map(|x| x.max(1e-12));
            let q = Vector3::from(p);
            let k0 = q.component_div(&r).norm();
            let k1 = q.component_div(&r.component_mul(&r)).norm();
            if k1 <= 0.0 {
                -r.min()
            } else {
                k0 * (k0 - 1.0) / k1
            }
        }
    }
}

/// An object's Gaussians in its local frame (before the transform), material ids unset, and
/// the glTF material and node of each when the source is a glTF/GLB file.
pub fn object_cloud(
    scene_path: &Path,
    index: usize,
    object: &Object,
    world_spacing: f32,
) -> Result<(Cloud, Option<GltfLabels>), PrepareError> {
    object_cloud_timed(scene_path, index, object, world_spacing).map(|(c, l, _, _)| (c, l))
}

/// What [`object_cloud_timed`] returns: the local cloud, its labels, the fill and texture times
/// and the preparing warnings.
type TimedCloud = (Cloud, Option<GltfLabels>, PrepTimes, Vec<String>);

/// As [`object_cloud`], with the fill and texture time of a source object and its warnings.
fn object_cloud_timed(
    scene_path: &Path,
    index: usize,
    object: &Object,
    world_spacing: f32,
) -> Result<TimedCloud, PrepareError> {
    let declared = object.color_space.is_some();
    if declared && object.shape.is_some() {
        let why = "a shape's `color` is linear";
        return Err(PrepareError::ColorSpace { index, object: object.name.clone(), why });
    }
    if declared && source_is_mesh(scene_path, object) {
        let why = "glTF textures are sRGB, factors and COLOR_0 linear";
        return Err(PrepareError::ColorSpace { index, object: object.name.clone(), why });
    }
    if let Some(shape) = &object.shape {
        // Seed at the world spacing: divide by the object's scale in local units.
        let spacing = world_spacing / object.transform.scale.max(1e-12);
        return seed_shape(index, object, shape, spacing).map(|c| (c, None, PrepTimes::default(), Vec::new()));
    }
    if let Some(source) = &object.source {
        let path = crate::scene::resolve_source(scene_path, source);
        let spacing = world_spacing / object.transform.scale.max(1e-12);
        let (mut cloud, labels, times, warnings) = load_source(scene_path, index, object, &path, spacing)?;
        if object.color_space == Some(crate::gaussians::color::ColorSpace::Linear) {
            crate::gaussians::color::linear_cloud_to_display(&mut cloud);
        }
        return Ok((cloud, labels, times, warnings));
    }
    Err(PrepareError::NoGeometry { index, object: object.name.clone() })
}

/// A mesh or splat file through the prepare pipeline: surface sampling (meshes), `fill` at the
/// particle spacing, and the object's interior `texture` (an `exemplar:IMAGE` path is relative
/// to the scene file, like `source`).
fn load_source(
    scene_path: &Path,
    index: usize,
    object: &Object,
    path: &Path,
    spacing: f32,
) -> Result<TimedCloud, PrepareError> {
    let opts = crate::prepare::pipeline::PrepareOptions {
        fill: object.fill,
        dx: Some(spacing),
        texture: object.texture.as_ref().map(|t| match t.method.strip_prefix("exemplar:") {
            Some(image) => format!("exemplar:{}", crate::scene::resolve_source(scene_path, image.trim()).display()),
            None => t.method.clone(),
        }),
        prompt: object.texture.as_ref().and_then(|t| t.prompt.clone()),
        seed: object.texture.as_ref().map(|t| t.seed).unwrap_or(0),
        ..Default::default()
    };
    let prepared = crate::prepare::pipeline::prepare_labelled(path, &opts).map_err(|e| PrepareError::Source {
        index,
        object: object.name.clone(),
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    // What the source was (points, a USD splat stage) and what its reading lost are said once.
    for warning in &prepared.report.warnings {
        log::warn!("object `{}`: {warning}", object.name);
    }
    let times = PrepTimes { fill_s: prepared.report.fill_s, texture_s: prepared.report.texture_s };
    Ok((prepared.cloud, prepared.labels, times, prepared.report.warnings))
}

/// About how many particles the scene's shape objects seed at its dx (the lattice count times
/// the share of its box the shape fills), computed without seeding them; source objects (mesh,
/// splat files) are not counted. For pricing memory before anything is allocated.
pub fn shape_particle_estimate(scene: &Scene) -> u64 {
    let dx = scene_dx(scene);
    let ppc = scene.simulation.particles_per_cell.max(1);
    let world_spacing = dx / (ppc as f32).cbrt();
    let mut total = 0.0f64;
    for object in &scene.objects {
        let Some(shape) = &object.shape else { continue };
        let spacing = (world_spacing / object.transform.scale.max(1e-12)) as f64;
        let lattice: f64 =
            shape_half_extent(shape).iter().map(|&h| (2.0 * h as f64 / spacing).floor().max(0.0) + 1.0).product();
        let share = match shape {
            Shape::Box { .. } => 1.0,
            Shape::Sphere { .. } | Shape::Ellipsoid { .. } => std::f64::consts::PI / 6.0,
            Shape::Cylinder { .. } => std::f64::consts::PI / 4.0,
        };
        total += lattice * share;
    }
    total.min(u64::MAX as f64) as u64
}

/// A jittered lattice filling `shape` at `spacing`, one isotropic Gaussian per point. The jitter
/// (±¼ spacing) is seeded by the object's index, so seeding is reproducible.
fn seed_shape(index: usize, object: &Object, shape: &Shape, spacing: f32) -> Result<Cloud, PrepareError> {
    let half = shape_half_extent(shape);
    let counts = half.map(|h| (2.0 * h / spacing).floor().max(0.0) as u64 + 1);
    let total = counts[0] * counts[1] * counts[2];
    if total > MAX_PARTICLES_PER_OBJECT {
        return Err(PrepareError::TooMany {
            index,
            object: object.name.clone(),
            count: total,
            limit: MAX_PARTICLES_PER_OBJECT,
        });
    }
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0x5eed_0000 + index as u64);
    let color = object.color.unwrap_or([0.8, 0.8, 0.8]);
    let dc = crate::gaussians::color::dc_from_linear(color);
    let mut cloud = Cloud::with_capacity(total as usize, 0);
    let offset = half.map(|h| -h);
    for i in 0..counts[0] {
        for j in 0..counts[1] {
            for k in 0..counts[2] {
                let base = [i as f32, j as f32, k as f32];
                let mut p = [0.0f32; 3];
                for a in 0..3 {
                    let centred = (2.0 * half[a] - (counts[a] - 1) as f32 * spacing) / 2.0;
                    let jitter: f32 = rng.random_range(-0.25..0.25);
                    p[a] = offset[a] + centred + (base[a] + jitter) * spacing;
                }
                if shape_sdf(shape, p) > 0.0 {
                    continue;
                }
                cloud.positions.push(p);
                cloud.scales.push([spacing * 0.5; 3]);
                cloud.rotations.push([1.0, 0.0, 0.0, 0.0]);
                cloud.opacities.push(0.9);
                cloud.sh_dc.push(dc);
                cloud.material_ids.push(0);
                cloud.interior.push(shape_sdf(shape, p) < -spacing);
            }
        }
    }
    Ok(cloud)
}

/// Applies the object's segment rules in order (later rules win): `box` and `sphere` in the
/// local frame; `depth` in metres below the surface (shapes: their exact signed distance;
/// sources: the nearest surface Gaussian); `color`, `kmeans` on the base colour; `gltf_material`
/// and `gltf_node` on the labels a glTF source carries.
pub fn apply_segments(
    scene: &Scene,
    index: usize,
    object: &Object,
    cloud: &mut Cloud,
    labels: Option<&GltfLabels>,
) -> Result<(), PrepareError> {
    for rule in &object.segments {
        let material = material_index(scene, index, object, rule.material())?;
        let selected = select_region(index, object, cloud, &rule.region(), labels)?;
        for (id, sel) in cloud.material_ids.iter_mut().zip(selected) {
            if sel {
                *id = material;
            }
        }
    }
    Ok(())
}

/// The Gaussians (local frame) a segment's or pin's region selects: `depth` in metres below the
/// surface (shapes: their exact signed distance; sources: the nearest surface Gaussian), the
/// rest as [`crate::prepare::segment::select`].
pub fn select_region(
    index: usize,
    object: &Object,
    cloud: &Cloud,
    region: &Region,
    labels: Option<&GltfLabels>,
) -> Result<Vec<bool>, PrepareError> {
    let to_local = 1.0 / object.transform.scale.max(1e-12);
    match (region, &object.shape) {
        (Region::Depth { max_depth }, Some(shape)) => {
            let depth = max_depth * to_local;
            Ok(cloud.positions.iter().map(|&p| -shape_sdf(shape, p) <= depth).collect())
        }
        (Region::Depth { max_depth }, None) => {
            select_rule(index, object, cloud, &Region::Depth { max_depth: max_depth * to_local }, labels)
        }
        _ => select_rule(index, object, cloud, region, labels),
    }
}

/// Colours a shape's Gaussians by material (`[[objects.paint]]`, later rules win); stripes run
/// along the local Z axis, `count` of them around it. Paint on a `source` is an error: a capture
/// has its own colours.
fn apply_paint(scene: &Scene, index: usize, object: &Object, cloud: &mut Cloud) -> Result<(), PrepareError> {
    if object.paint.is_empty() {
        return Ok(());
    }
    if object.shape.is_none() {
        let message = "`paint` colours built-in shapes only (a source has its own colours)".to_string();
        return Err(PrepareError::Segment { index, object: object.name.clone(), message });
    }
    for rule in &object.paint {
        let material = material_index(scene, index, object, &rule.material)?;
        let base = crate::gaussians::color::dc_from_linear(rule.color);
        for i in 0..cloud.len() {
            if cloud.material_ids[i] != material {
                continue;
            }
            let p = cloud.positions[i];
            let striped = rule.stripes.is_some_and(|s| {
                let turns = (p[1].atan2(p[0]) / std::f32::consts::TAU + 0.5) * s.count as f32;
                turns - turns.floor() < s.width
            });
            cloud.sh_dc[i] = match (striped, rule.stripes) {
                (true, Some(s)) => crate::gaussians::color::dc_from_linear(s.color),
                _ => base,
            };
        }
    }
    Ok(())
}

fn select_rule(
    index: usize,
    object: &Object,
    cloud: &Cloud,
    rule: &Region,
    labels: Option<&GltfLabels>,
) -> Result<Vec<bool>, PrepareError> {
    crate::prepare::segment::select(cloud, rule, labels).map_err(|e| PrepareError::Segment {
        index,
        object: object.name.clone(),
        message: e.to_string(),
    })
}

/// True when the object's source is a mesh file, as [`crate::formats::sniff`] judges it (a USD
/// stage counts as one whatever it holds).
fn source_is_mesh(scene_path: &Path, object: &Object) -> bool {
    let is_mesh = |s: &str| crate::formats::sniff(&crate::scene::resolve_source(scene_path, s)).is_mesh();
    object.source.as_deref().is_some_and(is_mesh)
}

/// The rotation from a source file's axes into the scene's Z-up frame: glTF is +Y up by its
/// specification, so meshes turn +90° about X; splat files keep their axes (captures have no
/// agreed up; `transform.rotate_deg` orients them).
fn source_frame(scene_path: &Path, object: &Object) -> Rotation3<f32> {
    if source_is_mesh(scene_path, object) {
        Rotation3::from_axis_angle(&Vector3::x_axis(), std::f32::consts::FRAC_PI_2)
    } else {
        Rotation3::identity()
    }
}

/// The object's transform: scale, rotate (Euler X then Y then Z, degrees), translate. Scales
/// the Gaussians and rotates their orientations with the object.
fn transform_cloud(local: &Cloud, object: &Object, source_frame: Rotation3<f32>) -> Cloud {
    let t = &object.transform;
    let [rx, ry, rz] = t.rotate_deg.map(f32::to_radians);
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), rz)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), ry)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), rx)
        * source_frame;
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&rot);
    let mut out = local.clone();
    for i in 0..out.len() {
        let p = rot * (Vector3::from(local.positions[i]) * t.scale) + Vector3::from(t.translate);
        out.positions[i] = [p.x, p.y, p.z];
        out.scales[i] = local.scales[i].map(|s| s * t.scale);
        let r = local.rotations[i];
        let local_q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r[0], r[1], r[2], r[3]));
        let world_q = q * local_q;
        out.rotations[i] = [world_q.w, world_q.i, world_q.j, world_q.k];
    }
    if let Some(normals) = out.normals.as_mut() {
        for n in normals.iter_mut() {
            let v = rot * Vector3::from(*n);
            *n = [v.x, v.y, v.z];
        }
    }
    crate::gaussians::geometry::rotate_sh_all(&mut out, [q.w, q.i, q.j, q.k]);
    out
}

fn centroid(points: &[[f32; 3]]) -> Vector3<f32> {
    let mut sum = Vector3::<f64>::zeros();
    for p in points {
        sum += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    }
    let c = sum / points.len().max(1) as f64;
    Vector3::new(c.x as f32, c.y as f32, c.z as f32)
}

/// The cloud with zero-padded SH up to `degree` (objects of different degrees share one cloud).
fn raise_sh_degree(cloud: &Cloud, degree: u8) -> Cloud {
    if cloud.sh_degree >= degree {
        return cloud.clone();
    }
    let old = cloud.sh_rest_per_channel() * 3;
    let new = {
        let n = degree as usize + 1;
        n * n - 1
    } * 3;
    let mut out = cloud.clone();
    out.sh_degree = degree;
    out.sh_rest = Vec::with_capacity(cloud.len() * new);
    for i in 0..cloud.len() {
        out.sh_rest.extend_from_slice(&cloud.sh_rest[i * old..(i + 1) * old]);
        out.sh_rest.extend(std::iter::repeat_n(0.0, new - old));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{parse_scene, SegmentRule};

    fn scene(text: &str) -> Scene {
        parse_scene(text, Path::new("t.toml")).unwrap()
    }

    const BASE: &str = r#"
[simulation]
dx = 0.02
[[materials]]
name = "flesh"
model = "fixed_corotated"
E = 2000.0
nu = 0.4
rho = 1000.0
[[materials]]
name = "rind"
model = "fixed_corotated"
E = 10000.0
nu = 0.4
rho = 1000.0
"#;

    #[test]
    fn gltf_sources_turn_from_y_up_into_the_scene_z_up_frame() {
        let tree = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/real/gltf/low-poly-tree.glb");
        // The shared real fixtures are part of every checkout's surroundings (CI copies them):
        // a missing one is a failure, never a skip.
        assert!(tree.is_file(), "real fixture {} not found", tree.display());
        let text =
            format!("{BASE}[[objects]]\nname = \"tree\"\nsource = \"{}\"\nmaterial = \"flesh\"\n", tree.display());
        let s = scene(&text);
        let object = &s.objects[0];
        let (local, _) = object_cloud(Path::new("t.toml"), 0, object, 0.05).unwrap();
        let (lo, hi) = local.bounds().unwrap();
        let world = transform_cloud(&local, object, source_frame(Path::new("t.toml"), object));
        let (wlo, whi) = world.bounds().unwrap();
        // The file's up axis (+Y) becomes the scene's +Z, and the file's +Z becomes -Y.
        assert!((whi[2] - hi[1]).abs() < 1e-4 && (wlo[2] - lo[1]).abs() < 1e-4, "{wlo:?} {whi:?} vs {lo:?} {hi:?}");
        assert!((wlo[1] + hi[2]).abs() < 1e-4 && (whi[1] + lo[2]).abs() < 1e-4, "{wlo:?} {whi:?} vs {lo:?} {hi:?}");
        // A tree is taller than it is wide.
        assert!(whi[2] - wlo[2] > whi[0] - wlo[0], "{wlo:?} {whi:?}");
    }

    /// A UV sphere of radius `r` as OBJ text, fine enough that its volume is the ball's to 0.3 %.
    fn sphere_obj(r: f64) -> String {
        let (rings, segs) = (48, 96);
        let mut text = String::new();
        for i in 0..=rings {
            let th = std::f64::consts::PI * i as f64 / rings as f64;
            for j in 0..segs {
                let ph = 2.0 * std::f64::consts::PI * j as f64 / segs as f64;
                text += &format!("v {} {} {}\n", r * th.sin() * ph.cos(), r * th.sin() * ph.sin(), r * th.cos());
            }
        }
        let id = |i: usize, j: usize| i * segs + j % segs + 1;
        for i in 0..rings {
            for j in 0..segs {
                text += &format!(
                    "f {} {} {}\nf {} {} {}\n",
                    id(i, j),
                    id(i + 1, j),
                    id(i + 1, j + 1),
                    id(i, j),
                    id(i + 1, j + 1),
                    id(i, j + 1)
                );
            }
        }
        text
    }

    /// A filled mesh source weighs its volume, not its sample count: the ~50k surface samples
    /// share their cells' volume with the fill, at any rotation and scale.
    #[test]
    fn a_filled_mesh_source_weighs_its_volume_whatever_its_sampling() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("ball.obj"), sphere_obj(1.0)).unwrap();
        let scene_path = dir.path().join("s.toml");
        for (scale, rotate) in [(0.1f64, [0.0, 0.0, 0.0]), (0.1, [31.0, 47.0, 12.0]), (0.05, [0.0, 45.0, 0.0])] {
            let s = scene(&format!(
                "{BASE}[[objects]]\nname = \"ball\"\nsource = \"ball.obj\"\nfill = true\nmaterial = \"flesh\"\n\
                 transform = {{ scale = {scale}, rotate_deg = {rotate:?} }}\n"
            ));
            let p = scene_particles(&s, &scene_path).unwrap();
            let total: f64 = p.setup.volumes.iter().map(|&v| v as f64).sum();
            let ball = 4.0 / 3.0 * std::f64::consts::PI * scale.powi(3);
            let sampled = p.cloud.len() as f64 * 0.02f64.powi(3) / 8.0;
            // The fill's lattice (spacing 0.01 m) gives the ball's volume to 6 % at 5 spacings.
            assert!((total / ball - 1.0).abs() < 0.08, "scale {scale} rotate {rotate:?}: {total} vs {ball}");
            // The sample count alone would weigh several balls.
            assert!(sampled > 1.5 * ball, "scale {scale}: {sampled} vs {ball}");
        }
    }

    #[test]
    fn a_sphere_is_seeded_with_the_cell_volume_and_spins_about_its_centre() {
        let s = scene(&format!(
            "{BASE}[[objects]]\nname = \"ball\"\nshape = {{ kind = \"sphere\", radius = 0.1 }}\nmaterial = \"flesh\"\n\
             transform = {{ translate = [1.0, 0.0, 0.5] }}\nangular_velocity = [0.0, 0.0, 2.0]\n\
             [[objects.segments]]\nby = \"depth\"\nmaterial = \"rind\"\nmax_depth = 0.02\n"
        ));
        let p = scene_particles(&s, Path::new("t.toml")).unwrap();
        let n = p.cloud.len();
        // 8 particles per cell at dx = 0.02: about (4/3 π r³) / (dx³ / 8) particles.
        let expected = 4.0 / 3.0 * std::f32::consts::PI * 0.1f32.powi(3) / (0.02f32.powi(3) / 8.0);
        assert!((n as f32 - expected).abs() / expected < 0.1, "{n} vs {expected}");
        assert!(p.setup.volumes.iter().all(|&v| (v - 1e-6).abs() < 1e-12));
        let total: f32 = p.setup.volumes.iter().sum();
        let sphere = 4.0 / 3.0 * std::f32::consts::PI * 0.001;
        assert!((total - sphere).abs() / sphere < 0.1);
        let rind = p.cloud.material_ids.iter().filter(|&&m| m == 1).count();
        assert!(rind > 0 && rind < n);
        // ω × r: speed 2 r_xy, tangential.
        for i in 0..n {
            let r = Vector3::from(p.setup.positions[i]) - Vector3::new(1.0, 0.0, 0.5);
            let v = Vector3::from(p.setup.velocities[i]);
            assert!(v.dot(&r).abs() < 1e-2 * 0.02, "radial velocity at {i}");
        }
        assert_eq!(p.objects[0].range, 0..n);
        // Deterministic.
        let again = scene_particles(&s, Path::new("t.toml")).unwrap();
        assert_eq!(again.cloud.positions, p.cloud.positions);
    }

    #[test]
    fn unknown_segment_material_names_the_object() {
        let s = parse_scene(
            &format!(
                "{BASE}[[objects]]\nname = \"ball\"\nshape = {{ kind = \"box\", size = [0.1, 0.1, 0.1] }}\nmaterial = \"flesh\"\n"
            ),
            Path::new("t.toml"),
        )
        .unwrap();
        let mut s2 = s.clone();
        s2.objects[0].segments.push(SegmentRule::Sphere { material: "seed".into(), center: [0.0; 3], radius: 0.01 });
        let e = scene_particles(&s2, Path::new("t.toml")).err().unwrap().to_string();
        assert!(e.contains("ball") && e.contains("seed"), "{e}");
    }
}
