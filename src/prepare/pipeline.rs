//! One object from file to sim-ready cloud: import (the file read by [`crate::formats::open`]:
//! a mesh → surface Gaussians, a point cloud → one Gaussian per point, or a splat capture),
//! interior fill, interior texture, segmentation. Used by `convert`, `batch` and scene sources.

use std::path::Path;
use std::time::Instant;

use super::fill::{append_interior, mesh_interior_points, splat_interior, SplatFillOptions};
use super::mesh::sample::{sample_surface, SurfaceOptions};
use super::points::point_cloud_gaussians;
use super::refine::{refine_interior_opacity, RefineOptions};
use super::segment::{segment, GltfLabels, SegmentFile};
use super::texture::{inpainter_from_method, texture_interior, TextureOptions};
use super::AssetError;
use crate::formats::mesh::Mesh;
use crate::formats::{Content, InputKind, Opened};
use crate::gaussians::Cloud;

/// What to do to one input.
#[derive(Debug, Clone, Default)]
pub struct PrepareOptions {
    pub fill: bool,
    /// Interior spacing (m); default: the longest extent / 48.
    pub dx: Option<f32>,
    /// Mesh surface sample spacing (m); default: about 50k surface Gaussians.
    pub spacing: Option<f32>,
    /// `propagate`, `procedural:<recipe>` or `external:<command>`; needs `fill`.
    pub texture: Option<String>,
    pub prompt: Option<String>,
    pub seed: u64,
    pub segment: Option<SegmentFile>,
    /// Density threshold τ_d for capture fills.
    pub tau_d: Option<f32>,
    /// Opacity-refinement steps for capture fills (`None`: [`RefineOptions::default`], 30).
    pub refine_steps: Option<usize>,
    /// ε_α: new capture-fill Gaussians below this opacity are pruned (`None`: 0.01).
    pub prune_alpha: Option<f32>,
    /// Texture slices per axis (0: the default 40).
    pub slices: usize,
    /// Texture refinement iterations at most (`None`: [`TextureOptions::default`], 5).
    pub texture_iterations: Option<usize>,
    /// Longest side of a texture slice in pixels (`None`: [`TextureOptions::default`], 96).
    pub texture_resolution: Option<u32>,
    /// Print texture losses.
    pub verbose: bool,
}

/// Counts and timings of one prepared object.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PrepareReport {
    pub gaussians: usize,
    pub surface: usize,
    pub interior: usize,
    pub load_s: f64,
    pub fill_s: f64,
    pub texture_s: f64,
    pub texture_losses: Vec<f32>,
    /// Capture fills: render loss before and after each opacity-refinement step.
    pub refine_losses: Vec<f32>,
    /// Capture fills: every new Gaussian was hidden in every refinement view, so the refinement
    /// stopped before rendering its targets (`refine_losses` is `[0.0]`, the exact loss).
    pub refine_fill_hidden: bool,
    /// Capture fills: new Gaussians pruned below ε_α.
    pub pruned: usize,
    /// Lossy or unapplied steps of the import, each naming what (shown once per object).
    pub warnings: Vec<String>,
}

fn longest_extent(lo: [f32; 3], hi: [f32; 3]) -> f32 {
    (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max)
}

/// One prepared object and, for glTF inputs, the material and node each Gaussian came from.
pub struct Prepared {
    pub cloud: Cloud,
    pub report: PrepareReport,
    pub labels: Option<GltfLabels>,
}

/// Prepares one file.
pub fn prepare_file(path: &Path, opts: &PrepareOptions) -> Result<(Cloud, PrepareReport), AssetError> {
    prepare_labelled(path, opts).map(|p| (p.cloud, p.report))
}

/// As [`prepare_file`], keeping the glTF labels (scene objects apply their own segment rules).
pub fn prepare_labelled(path: &Path, opts: &PrepareOptions) -> Result<Prepared, AssetError> {
    if opts.texture.is_some() && !opts.fill {
        return Err(AssetError::invalid("--texture", "colours interior Gaussians, so it needs --fill"));
    }
    let start = Instant::now();
    let opened = crate::formats::open(path)?;
    prepare_from(path, opened, opts, start)
}

/// Gaussians from what was read: a mesh is sampled (keeping its labels), points are sized, and
/// splats are taken as they are. A splat file's reading notes are logged at once, as
/// [`crate::formats::read_cloud`] does; the others become the report's warnings.
fn import(
    path: &Path,
    opened: Opened,
    opts: &PrepareOptions,
    report: &mut PrepareReport,
) -> Result<(Cloud, Option<Mesh>, Option<GltfLabels>), AssetError> {
    let Opened { kind, content, warnings } = opened;
    match content {
        Content::Mesh(mesh) => {
            report.warnings.extend(warnings);
            let spacing = opts.spacing.unwrap_or_else(|| (mesh.area() as f32 / 50_000.0).sqrt());
            let surface = SurfaceOptions { seed: opts.seed, ..SurfaceOptions::with_spacing(spacing) };
            let (cloud, surface_labels) = sample_surface(&mesh, &surface)?;
            let labels = GltfLabels {
                material_names: mesh.materials.iter().map(|m| m.name.clone()).collect(),
                material_shininess: mesh.materials.iter().map(|m| m.shininess).collect(),
                node_names: mesh.node_names.clone(),
                material: surface_labels.material,
                node: surface_labels.node,
                weight_names: mesh.vertex_attributes.iter().map(|a| a.name.clone()).collect(),
                weights: surface_labels.weights,
            };

            Ok((cloud, Some(mesh), Some(labels)))
        }
        Content::Points(points) => {
            let (cloud, note) = point_cloud_gaussians(path, &points)?;
            report.warnings.push(note);
            Ok((cloud, None, None))
        }
        Content::Splats(cloud) if kind == InputKind::Splats => {
            for w in &warnings {
                log::warn!("{}: {w}", path.display());
            }
            Ok((cloud, None, None))
        }
        Content::Splats(cloud) => {
            report.warnings.extend(warnings);
            Ok((cloud, None, None))
        }
    }
}

/// Everything after reading: import, fill, interior texture, segmentation (`start`: when the
/// reading began, for `load_s`).
fn prepare_from(path: &Path, opened: Opened, opts: &PrepareOptions, start: Instant) -> Result<Prepared, AssetError> {
    let mut report = PrepareReport::default();
    let (mut cloud, mesh, mut labels) = import(path, opened, opts, &mut report)?;
    report.surface = cloud.len();
    report.load_s = start.elapsed().as_secs_f64();
    if opts.fill {
        let t = Instant::now();
        let (lo, hi) = cloud.bounds().ok_or_else(|| AssetError::invalid(path.display().to_string(), "no Gaussians"))?;
        let h = opts.dx.unwrap_or(longest_extent(lo, hi) / 48.0);
        let mut original = None;
        let points = match &mesh {
            Some(mesh) => mesh_interior_points(mesh, h)?,
            None => {
                original = Some(cloud.clone());
                let mut fo = SplatFillOptions::with_cell(h);
                if let Some(tau) = opts.tau_d {
                    fo.tau_d = tau;
                }
                splat_interior(&cloud, &fo)?.interior
            }
        };
        let first = cloud.len();
        let nearest = append_interior(&mut cloud, &points, h);
        // Interior Gaussians inherit the glTF labels of their nearest surface Gaussian.
        if let Some(l) = labels.as_mut() {
            for near in nearest {
                let i = near.unwrap_or(0);
                l.material.push(l.material.get(i).copied().unwrap_or(0));
                l.node.push(l.node.get(i).copied().unwrap_or(0));
                for w in l.weights.iter_mut() {
                    let v = w.get(i).copied().unwrap_or(0.0);
                    w.push(v);
                }
            }
        }
        // Captures: the new Gaussians must not change how the capture looks (§3.1.1).
        if let Some(original) = &original {
            let defaults = RefineOptions::default();
            let refine = RefineOptions {
                steps: opts.refine_steps.unwrap_or(defaults.steps),
                prune_alpha: opts.prune_alpha.unwrap_or(defaults.prune_alpha),
                verbose: opts.verbose,
                ..defaults
            };
            let rr = refine_interior_opacity(original, &mut cloud, first, &refine)?;
            report.refine_losses = rr.losses;
            report.refine_fill_hidden = rr.fill_hidden;
            report.pruned = rr.pruned;
        }
        report.interior = cloud.len() - first;
        if let (Some(mesh), 0) = (&mesh, report.interior) {
            report.warnings.push(super::mesh::openness::unfillable(mesh, h));
        }
        report.fill_s = t.elapsed().as_secs_f64();
    }
    if let Some(method) = &opts.texture {
        let t = Instant::now();
        let mut painter = inpainter_from_method(method, opts.seed, &cloud)?;
        let defaults = TextureOptions::default();
        let texture_opts = TextureOptions {
            prompt: opts.prompt.clone().unwrap_or_default(),
            verbose: opts.verbose,
            slices_per_axis: if opts.slices == 0 { defaults.slices_per_axis } else { opts.slices },
            max_iterations: opts.texture_iterations.unwrap_or(defaults.max_iterations),
            resolution: opts.texture_resolution.unwrap_or(defaults.resolution),
            ..defaults
        };
        let tr = texture_interior(&mut cloud, painter.as_mut(), &texture_opts)?;
        report.texture_losses = tr.losses;
        report.texture_s = t.elapsed().as_secs_f64();
    }
    if let Some(file) = &opts.segment {
        segment(&mut cloud, &file.material_names(), &file.default, &file.segments, labels.as_ref())?;
    }
    report.gaussians = cloud.len();
    cloud.validate().map_err(|e| AssetError::invalid(path.display().to_string(), e.to_string()))?;
    Ok(Prepared { cloud, report, labels })
}
