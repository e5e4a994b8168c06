//! Caches that are one file for the whole bake (MCAP, splat4d, the review page, USD), written at the end from the stored
//! per-frame states, so a resumed bake rewrites them whole.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cache::{self, deform::deform_cloud};
use crate::gaussians::{Cloud, ObjectSpan};
use crate::report::fragments::{fragments as find_fragments, FrameParticles};
use crate::report::outcome::{deepest_penetration, extents, largest_piece, ShapeHeld};
use crate::scene::{OutputFormat, Scene};
use crate::sim::frames::FrameDiagnostics;

use super::frame_files::{timed, StageTimes};
use super::resume::StateStore;
use super::{BakeError, BakeOptions};

pub struct WholeBake<'a> {
    pub out: &'a Path,
    pub scene: &'a Scene,
    pub rest: &'a Cloud,
    pub objects: &'a [ObjectSpan],
    pub first: u32,
    /// Grid spacing: intact particles closer than 1.5 dx belong to one fragment.
    pub dx: f32,
    /// Mass per particle (rest volume × density): the fragments' mass fractions.
    pub masses: &'a [f32],
    /// The solver's configuration: colliders for the penetration figure, the domain, the
    /// materials that should hold their shape.
    pub config: &'a crate::sim::SimConfig,
}

/// Per-frame numbers read back from the stored states.
pub struct FrameHistory {
    pub diagnostics: Vec<FrameDiagnostics>,
    /// Connected pieces of ≥ 8 particles, linked within 1.5 dx through intact material, per frame.
    pub fragments: Vec<usize>,
    /// Per frame, the mass fraction of every piece holding ≥ 1 % of the mass, largest first.
    pub fragment_mass_fractions: Vec<Vec<f64>>,
    /// The same count within each object alone (a lollipop's candy apart from its stick).
    pub fragments_by_object: std::collections::BTreeMap<String, Vec<usize>>,
    /// α quantiles per material at the last frame.
    pub damage: Vec<crate::report::damage::MaterialDamage>,
    /// Per frame, the deepest any particle sits inside a ground, box or sphere collider (dx).
    pub penetration_dx: Vec<f64>,
    /// Each object's elastic size at rest and at the last frame.
    pub shape: Vec<ShapeHeld>,
    /// Particles the solver froze for leaving the domain, if any did.
    pub escaped: Option<Escaped>,
}

/// Particles frozen where they left the domain: they hang there, and a frozen cluster counts as
/// a fragment, so a box too small for the motion can pass for a fracture (a bouncing melon's top
/// stuck to the ceiling did, 2026-12-24). The bake says so instead of hiding it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Escaped {
    /// The first frame with a frozen particle.
    pub first_frame: u32,
    /// Frozen particles at the last frame.
    pub particles: usize,
    /// Their share of the total mass.
    pub mass_fraction: f64,
}

impl Escaped {
    /// The report's note.
    pub fn note(&self) -> String {
        format!(
            "{} particles ({:.1} % of the mass) left the simulation domain and were frozen where they left, the \
             first at frame {}; they still count in `fragments`. Enlarge `simulation.domain_min`/`domain_max` to \
             hold the motion",
            self.particles,
            100.0 * self.mass_fraction,
            self.first_frame
        )
    }
}

impl WholeBake<'_> {
    fn mcap(&self) -> bool {
        self.scene.output.formats.contains(&OutputFormat::Mcap)
    }

    fn splat4d(&self) -> bool {
        self.scene.output.formats.contains(&OutputFormat::Splat4d)
    }

    fn viewer(&self) -> bool {
        self.scene.output.formats.contains(&OutputFormat::Viewer)
    }

    /// Adds frame `f` to `bake.splat4d`, created at the first frame (its positions fix the
    /// position step).
    fn add_splat4d(
        &self,
        slot: &mut Option<cache::splat4d::Splat4dCache>,
        f: u32,
        deformed: &Cloud,
        state: &crate::sim::frames::FrameState,
    ) -> Result<(), BakeError> {
        let s = match slot.as_mut() {
            Some(s) => s,
            None => {
                let timeline = crate::formats::splat4d::Timeline { first_frame: f, fps: self.scene.simulation.fps };
                slot.insert(cache::splat4d::Splat4dCache::create(&self.splat4d_path(), self.rest, deformed, timeline)?)
            }
        };
        Ok(s.add(deformed, state, self.scene.render.deform)?)
    }

    /// Adds frame `f` (at `time` seconds) to the review page, seen by the scene camera (else a
    /// camera framing the first frame).
    fn add_viewer(
        &self,
        slot: &mut Option<cache::viewer::ViewerCache>,
        f: u32,
        time: f32,
        deformed: &Cloud,
    ) -> Result<(), BakeError> {
        use cache::viewer::{ViewCamera, ViewerCache};
        let v = match slot.as_mut() {
            Some(v) => v,
            None => slot.insert(ViewerCache::create(self.out, self.scene.simulation.fps)?),
        };
        let camera = match &self.scene.camera {
            Some(c) => ViewCamera::from_scene_at(c, time),
            None => ViewCamera::framing(deformed),
        };
        Ok(v.add(f, deformed, camera)?)
    }

    /// Reads frames `0..=done` back and writes MCAP and USD; returns every frame's diagnostics
    /// and fragment count.
    /// After a SIGINT (`interrupted_at`) the MCAP of the frames so far is finalised and the bake
    /// stops with [`BakeError::Interrupted`].
    pub fn write(
        &self,
        store: &StateStore,
        done: u32,
        usd: bool,
        opts: &BakeOptions,
        interrupted_at: Option<u32>,
        wall: &mut StageTimes,
    ) -> Result<FrameHistory, BakeError> {
        let n = self.rest.len();
        let mut diagnostics = Vec::new();
        let mut fragments = Vec::new();
        let mut mass_fractions = Vec::new();
        let mut by_object: std::collections::BTreeMap<String, Vec<usize>> = std::collections::BTreeMap::new();
        let mut damage = Vec::new();
        let mut penetration = Vec::new();
        let mut escaped: Option<Escaped> = None;
        let mut shape = Vec::new();
        let names: Vec<String> = self.scene.materials.iter().map(|m| m.name.clone()).collect();
        let nacc: Vec<bool> = self.scene.materials.iter().map(|m| m.model.plastic_state_is_damage()).collect();
        let mut mcap = if self.mcap() {
            Some(cache::mcap::McapCache::create(&self.out.join("bake.mcap"), self.objects)?)
        } else {
            None
        };
        let mut splat4d: Option<cache::splat4d::Splat4dCache> = None;
        let mut viewer: Option<cache::viewer::ViewerCache> = None;
        let mut staging = if usd { Some(cache::usd::UsdStaging::new(self.out)?) } else { None };
        for f in 0..=done {
            let t = Instant::now();
            let state = store.read_state(f, n)?;
            timed(wall, "checkpoints", t);
            diagnostics.push(state.diagnostics.clone());
            let t = Instant::now();
            // A NACC particle at α ≥ 0 has no cohesion left: it links no piece to another.
            let damaged: Vec<bool> = state
                .plastic
                .iter()
                .zip(&self.rest.material_ids)
                .map(|(&a, &m)| a >= 0.0 && nacc.get(m as usize).copied().unwrap_or(false))
                .collect();
            let frame = FrameParticles { positions: &state.positions, masses: self.masses, damaged: &damaged };
            let pieces = find_fragments(&frame, 1.5 * self.dx, 8);
            fragments.push(pieces.count);
            mass_fractions.push(pieces.mass_fractions);
            for o in self.objects.iter().filter(|_| self.objects.len() > 1) {
                let object = FrameParticles {
                    positions: state.positions.get(o.range.clone()).unwrap_or_default(),
                    masses: self.masses.get(o.range.clone()).unwrap_or_default(),
                    damaged: damaged.get(o.range.clone()).unwrap_or_default(),
                };
                by_object.entry(o.name.clone()).or_default().push(find_fragments(&object, 1.5 * self.dx, 8).count);
            }
            timed(wall, "fragments", t);
            let t = Instant::now();
            let time = f as f64 / self.scene.simulation.fps as f64;
            penetration.push(deepest_penetration(
                &state.positions,
                &self.config.colliders,
                self.inner(),
                time,
                self.dx,
            ));
            if f == 0 || f == done {
                self.measure_shape(&state.positions, f == 0, &mut shape);
            }
            self.note_escaped(f, &state.positions, &mut escaped);
            timed(wall, "outcome", t);
            if f == done {
                let alpha0: Vec<f32> = (0..names.len() as u32).map(|m| self.config.initial_plastic(m)).collect();
                damage =
                    crate::report::damage::alpha_quantiles(&state.plastic, &self.rest.material_ids, &names, &alpha0);
                // α is NACC's: the other models' plastic state is no damage.
                damage.retain(|d| names.iter().position(|n| *n == d.material).is_some_and(|m| nacc[m]));
            }
            if f < self.first {
                continue;
            }
            let deformed = deform_cloud(self.rest, &state, self.scene.render.deform);
            if let Some(m) = mcap.as_mut() {
                let t = Instant::now();
                m.write_frame(f, time, &deformed, &state)?;
                timed(wall, "cache.mcap", t);
            }
            if self.splat4d() {
                let t = Instant::now();
                self.add_splat4d(&mut splat4d, f, &deformed, &state)?;
                timed(wall, "cache.splat4d", t);
            }
            if self.viewer() {
                let t = Instant::now();
                self.add_viewer(&mut viewer, f, time as f32, &deformed)?;
                timed(wall, "cache.viewer", t);
            }
            if let Some(s) = staging.as_mut() {
                let t = Instant::now();
                s.add_frame(f, &deformed, &state.velocities)?;
                if let Some(c) = &self.scene.camera {
                    s.add_camera(crate::render::Camera::from_scene_at(c, time as f32)?.export(f, time));
                }
                timed(wall, "cache.usd", t);
            }
        }
        if let Some(m) = mcap {
            let t = Instant::now();
            m.finish()?;
            timed(wall, "cache.mcap", t);
        }
        if let Some(s) = splat4d {
            let t = Instant::now();
            s.finish()?;
            timed(wall, "cache.splat4d", t);
        }
        if let Some(v) = viewer {
            let t = Instant::now();
            v.finish()?;
            timed(wall, "cache.viewer", t);
        }
        if let Some(frame) = interrupted_at {
            return Err(BakeError::Interrupted { frame });
        }
        if let Some(s) = staging {
            let t = Instant::now();
            let python = cache::usd::python_interpreter(opts.python.as_deref());
            let fps = self.scene.simulation.fps;
            s.finish(&python, &self.out.join("bake.usdc"), fps, n, self.rest.sh_degree, self.objects)?;
            timed(wall, "cache.usd", t);
        }
        Ok(FrameHistory {
            diagnostics,
            fragments,
            fragment_mass_fractions: mass_fractions,
            fragments_by_object: by_object,
            damage,
            penetration_dx: penetration,
            shape,
            escaped,
        })
    }

    /// Updates `escaped` with frame `f`'s particles outside the inner domain (the frozen ones).
    fn note_escaped(&self, f: u32, positions: &[[f32; 3]], escaped: &mut Option<Escaped>) {
        let (lo, hi) = self.inner();
        let outside = |p: &[f32; 3]| !(0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]);
        let (mut count, mut mass) = (0usize, 0.0f64);
        for (_, m) in positions.iter().zip(self.masses).filter(|(p, _)| outside(p)) {
            count += 1;
            mass += *m as f64;
        }
        if count == 0 {
            return;
        }
        let total: f64 = self.masses.iter().map(|&m| m as f64).sum();
        let first_frame = escaped.map_or(f, |e| e.first_frame);
        let mass_fraction = if total > 0.0 { mass / total } else { 0.0 };
        *escaped = Some(Escaped { first_frame, particles: count, mass_fraction });
    }

    /// The domain shrunk by a cell: particles outside it are the ones the solver froze.
    fn inner(&self) -> ([f32; 3], [f32; 3]) {
        let (lo, hi, dx) = (self.config.domain_min, self.config.domain_max, self.config.dx);
        (lo.map(|x| x + dx), hi.map(|x| x - dx))
    }

    /// Rest (`rest`) or end extents of every object's elastic particles into `shape`.
    fn measure_shape(&self, positions: &[[f32; 3]], rest: bool, shape: &mut Vec<ShapeHeld>) {
        let elastic = |m: u32| self.config.materials.get(m as usize).is_some_and(|m| m.model.holds_its_shape());
        for (k, o) in self.objects.iter().enumerate() {
            let range = o.range.start.min(positions.len())..o.range.end.min(positions.len());
            let ids = &self.rest.material_ids[range.clone()];
            let points: Vec<[f32; 3]> =
                positions[range].iter().zip(ids).filter(|(_, &m)| elastic(m)).map(|(p, _)| *p).collect();
            if points.is_empty() {
                continue;
            }
            let (whole, central) = extents(&points);
            if rest {
                shape.push(ShapeHeld {
                    object: o.name.clone(),
                    particles: points.len(),
                    rest_extent_m: whole,
                    end_extent_m: whole,
                    rest_central_extent_m: central,
                    end_central_extent_m: central,
                    end_body_extent_m: whole,
                    end_body_share: 1.0,
                });
            } else if let Some(s) = shape.iter_mut().find(|s| s.object == self.objects[k].name) {
                let body = largest_piece(&points, 1.5 * self.dx);
                s.end_extent_m = whole;
                s.end_central_extent_m = central;
                s.end_body_extent_m = extents(&body).0;
                s.end_body_share = body.len() as f64 / points.len() as f64;
            }
        }
    }

    fn splat4d_path(&self) -> PathBuf {
        self.out.join("bake.splat4d")
    }

    /// The whole-bake files this bake wrote.
    pub fn files(&self, usd: bool) -> Vec<PathBuf> {
        let mut files = Vec::new();
        if self.mcap() {
            files.push(self.out.join("bake.mcap"));
        }
        if self.splat4d() {
            files.push(self.splat4d_path());
        }
        if self.viewer() {
            files.push(self.out.join("viewer/index.html"));
        }
        if usd {
            files.push(self.out.join("bake.usdc"));
        }
        files
    }
}
