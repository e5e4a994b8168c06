//! What a bake will hold in memory at its peak, priced before anything large is allocated and
//! compared with what this machine has free: `/proc/meminfo`'s MemAvailable, or less where the
//! process's cgroup limits it. A bake past it is refused with both figures and the dx that would
//! fit, unless `--force` — a price, not a fixed particle cap, so a 60M-particle bake runs on a
//! machine with the memory for it and is refused on one without.
//!
//! The model is linear in what dominates: bytes per particle (the rest cloud, the solver's
//! particle arrays and sort buffers, the frame state, its encoded checkpoint and the deformed
//! cloud a cache writer holds), bytes per grid block (nodes and P2G scatter buffers), bytes per
//! rendered pixel, and a fixed base (the program, thread stacks, allocator slack). The constants
//! are fitted to the peak RSS (VmHWM) of the fixture bakes, from 2k to 1M particles, with and
//! without images (docs/sim.md has the table; all within 1.35×); `report.json` records the
//! estimate beside the measured peak so a drift shows. The USD bridge is a Python process of its
//! own (about 130 MiB with usd-core) and is not in the estimate.

use std::path::Path;

use crate::scene::Scene;

/// Bytes per particle every bake holds (cloud, solver, frame state, checkpoint, caches).
const PARTICLE_BYTES: f64 = 660.0;
/// Extra bytes per particle per float of SH rest coefficients (rest, deformed and written copies).
const SH_REST_BYTES_PER_FLOAT: f64 = 12.0;
/// Extra bytes per particle when frames are rendered or relit (projected splats, normals, bins).
const RENDER_PARTICLE_BYTES: f64 = 250.0;
/// Bytes per touched grid block of 4³ nodes (node arrays, scatter buffers, block tables).
const GRID_BLOCK_BYTES: f64 = 12_288.0;
/// Bytes per rendered pixel (colour, depth, AOVs, shadow maps, the encoded image).
const PIXEL_BYTES: f64 = 470.0;
/// The program itself, its thread pools and allocator slack: measured 14–20 MiB past the
/// particle and grid terms on 3-frame jelly bakes (8k and 150k particles, 2026-12-24); the
/// 50 MiB fitted earlier made a small bake's estimate 2.8× its peak.
const BASE_BYTES: f64 = 20.0 * 1024.0 * 1024.0;
/// Share of the available memory a bake may plan to use (the rest is headroom for the page
/// cache and estimate error).
const USABLE_SHARE: f64 = 0.9;

const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

pub use crate::report::run::MemoryEstimate;

/// What the estimate is made from.
#[derive(Debug, Clone, Copy, Default)]
pub struct Workload {
    pub particles: u64,
    /// SH rest floats per particle (0 for degree 0).
    pub sh_rest_floats: u32,
    pub grid_blocks: u64,
    /// Pixels of one rendered frame (0 when nothing is rendered).
    pub pixels: u64,
    /// Frames are rendered or relit.
    pub renders: bool,
}

impl MemoryEstimate {
    pub fn of(w: &Workload) -> MemoryEstimate {
        let per_particle = PARTICLE_BYTES
            + SH_REST_BYTES_PER_FLOAT * w.sh_rest_floats as f64
            + if w.renders { RENDER_PARTICLE_BYTES } else { 0.0 };
        let particle_bytes = (per_particle * w.particles as f64) as u64;
        let grid_bytes = (GRID_BLOCK_BYTES * w.grid_blocks as f64) as u64;
        let render_bytes = (PIXEL_BYTES * w.pixels as f64) as u64;
        let base_bytes = BASE_BYTES as u64;
        MemoryEstimate {
            particles: w.particles,
            grid_blocks: w.grid_blocks,
            pixels: w.pixels,
            particle_bytes,
            grid_bytes,
            render_bytes,
            base_bytes,
            total_bytes: particle_bytes.saturating_add(grid_bytes).saturating_add(render_bytes) + base_bytes,
            available_bytes: None,
            available_from: None,
            measured_peak_rss_bytes: None,
        }
    }

    /// "12.3 GiB (2000000000 particles 1.8 GiB, 300 grid blocks …)".
    pub fn summary(&self) -> String {
        format!(
            "{} ({} particles {}, {} grid blocks {}, rendering {}, base {})",
            gib(self.total_bytes),
            self.particles,
            gib(self.particle_bytes),
            self.grid_blocks,
            gib(self.grid_bytes),
            gib(self.render_bytes),
            gib(self.base_bytes)
        )
    }
}

fn gib(bytes: u64) -> String {
    let g = bytes as f64 / GIB;
    if g < 0.1 {
        format!("{:.0} MiB", bytes as f64 / (1024.0 * 1024.0))
    } else {
        format!("{g:.1} GiB")
    }
}

/// A bake refused before it starts for the memory it would need.
#[derive(Debug, thiserror::Error)]
#[error(
    "the bake needs about {need} of memory, more than the {available} available ({from}); {fix}, \
     or pass --force to run it anyway"
)]
pub struct MemoryRefused {
    pub need: String,
    pub available: String,
    pub from: String,
    pub fix: String,
}

/// Fills in what is available here and refuses `estimate` past it unless `force`; `dx` is the
/// run's grid spacing, for the dx that would fit (particles and grid blocks go as dx⁻³).
pub fn check(estimate: &mut MemoryEstimate, dx: f32, force: bool) -> Result<(), MemoryRefused> {
    let Some((available, from)) = available() else { return Ok(()) };
    estimate.available_bytes = Some(available);
    estimate.available_from = Some(from.clone());
    let usable = available as f64 * USABLE_SHARE;
    if force || estimate.total_bytes as f64 <= usable {
        return Ok(());
    }
    let scalable = (estimate.particle_bytes + estimate.grid_bytes) as f64;
    let fixed = (estimate.render_bytes + estimate.base_bytes) as f64;
    let fix = if usable > fixed && scalable > 0.0 {
        let fit = dx as f64 * (scalable / (usable - fixed)).cbrt();
        format!("raise dx to {fit:.3e} m or more (now {dx:.3e} m; particles go as dx⁻³)")
    } else {
        "render smaller images (camera width × height)".to_string()
    };
    Err(MemoryRefused { need: estimate.summary(), available: gib(available), from, fix })
}

/// The workload of `particles` particles of `scene` before they are seeded: grid blocks from the
/// particles a block of solid material holds, and the camera's pixels when it renders.
pub fn workload_before_seeding(scene: &Scene, particles: u64, renders: bool) -> Workload {
    let ppc = scene.simulation.particles_per_cell.max(1) as f64;
    // A solid body fills its blocks (64 cells each); the one-block halo P2G touches adds about
    // half as many again for the fixtures' sizes.
    let grid_blocks = (particles as f64 / (64.0 * ppc) * 1.5).ceil() as u64;
    Workload { particles, sh_rest_floats: 0, grid_blocks, pixels: pixels(scene, renders), renders }
}

/// Whether the scene's plan renders or relights frames (their buffers are priced).
pub fn renders(scene: &Scene) -> bool {
    let plan = crate::scene::Plan::for_scene(scene);
    plan.runs("render_images") || plan.runs("relight")
}

/// Prices `particles` particles of `scene` before seeding them (shapes are counted from their
/// lattice, [`crate::prepare::objects::shape_particle_estimate`]); refused past the memory here
/// unless `force`. Nothing to price (no shapes) gives `None`.
pub fn price_before_seeding(
    scene: &Scene,
    particles: u64,
    force: bool,
) -> Result<Option<MemoryEstimate>, MemoryRefused> {
    if particles == 0 {
        return Ok(None);
    }
    let mut estimate = MemoryEstimate::of(&workload_before_seeding(scene, particles, renders(scene)));
    check(&mut estimate, crate::prepare::objects::scene_dx(scene), force)?;
    Ok(Some(estimate))
}

/// Prices the seeded particles of a bake at `dx` (their grid blocks counted from their
/// positions); refused past the memory here unless `force`.
pub fn price_loaded(
    scene: &Scene,
    cloud: &crate::gaussians::Cloud,
    dx: f32,
    force: bool,
) -> Result<MemoryEstimate, MemoryRefused> {
    let n = cloud.len().max(1);
    let renders = renders(scene);
    let w = Workload {
        particles: cloud.len() as u64,
        sh_rest_floats: (cloud.sh_rest.len() / n) as u32,
        grid_blocks: grid_blocks(&cloud.positions, dx),
        pixels: pixels(scene, renders),
        renders,
    };
    let mut estimate = MemoryEstimate::of(&w);
    check(&mut estimate, dx, force)?;
    Ok(estimate)
}

/// Pixels of one frame the scene's camera renders (0 when `renders` is false).
pub fn pixels(scene: &Scene, renders: bool) -> u64 {
    match (&scene.camera, renders) {
        (Some(c), true) => c.width as u64 * c.height as u64,
        _ => 0,
    }
}

/// Grid blocks P2G touches: every particle's block and its +1 neighbours on each axis.
pub fn grid_blocks(positions: &[[f32; 3]], dx: f32) -> u64 {
    let size = 4.0 * dx.max(f32::MIN_POSITIVE);
    let mut own: Vec<[i32; 3]> =
        positions.iter().map(|p| p.map(|c| (c / size).floor().clamp(-1e9, 1e9) as i32)).collect();
    own.sort_unstable();
    own.dedup();
    let mut touched = std::collections::HashSet::with_capacity(own.len() * 2);
    for b in &own {
        for d in 0..8 {
            touched.insert([b[0] + (d & 1), b[1] + ((d >> 1) & 1), b[2] + ((d >> 2) & 1)]);
        }
    }
    touched.len() as u64
}

/// Memory this process may still use: the smaller of MemAvailable and the cgroup's room
/// (limit less usage), with where the figure came from.
pub fn available() -> Option<(u64, String)> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| kib_field(&t, "MemAvailable:"));
    let system = meminfo.map(|b| (b, "MemAvailable in /proc/meminfo".to_string()));
    match (system, cgroup_room()) {
        (Some(s), Some(c)) => Some(if c.0 < s.0 { c } else { s }),
        (s, c) => s.or(c),
    }
}

/// This process's peak resident set (`VmHWM` in `/proc/self/status`).
pub fn peak_rss() -> Option<u64> {
    std::fs::read_to_string("/proc/self/status").ok().and_then(|t| kib_field(&t, "VmHWM:"))
}

/// A `Name:   1234 kB` field of a /proc file, in bytes.
fn kib_field(text: &str, name: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(name))?;
    let kib: u64 = line[name.len()..].split_whitespace().next()?.parse().ok()?;
    Some(kib * 1024)
}

/// The cgroup's limit less its usage: cgroup v2 (`memory.max`, `memory.current` of this
/// process's group) or v1 (`memory.limit_in_bytes`, `memory.usage_in_bytes`).
fn cgroup_room() -> Option<(u64, String)> {
    let read = |p: &Path| std::fs::read_to_string(p).ok().and_then(|t| t.trim().parse::<u64>().ok());
    let own = std::fs::read_to_string("/proc/self/cgroup")
        .ok()
        .and_then(|t| t.lines().find_map(|l| l.strip_prefix("0::").map(|p| p.trim_start_matches('/').to_string())));
    let v2 = Path::new("/sys/fs/cgroup").join(own.unwrap_or_default());
    let pairs = [
        (v2.join("memory.max"), v2.join("memory.current")),
        ("/sys/fs/cgroup/memory/memory.limit_in_bytes".into(), "/sys/fs/cgroup/memory/memory.usage_in_bytes".into()),
    ];
    for (limit_path, usage_path) in pairs {
        // "max" (v2) does not parse, and v1 writes a huge number for no limit.
        let Some(limit) = read(&limit_path).filter(|&l| l < 1 << 60) else { continue };
        let usage = read(&usage_path).unwrap_or(0);
        return Some((limit.saturating_sub(usage), format!("the cgroup limit in {}", limit_path.display())));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_billion_particles_are_priced_in_gib_and_refused_with_the_dx_that_fits() {
        let w = Workload { particles: 2_000_000_000, grid_blocks: 6_000_000, ..Default::default() };
        let mut e = MemoryEstimate::of(&w);
        assert!(e.total_bytes as f64 / GIB > 1000.0, "{}", e.summary());
        let Err(refused) = check(&mut e, 0.001, false) else {
            // A machine with 2 TB free would bake it: nothing to refuse there.
            return;
        };
        let text = refused.to_string();
        assert!(text.contains("GiB") && text.contains("available") && text.contains("raise dx to"), "{text}");
        let fit: f64 = text.split("raise dx to ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
        assert!(fit > 0.001, "{text}");
        assert!(check(&mut e, 0.001, true).is_ok(), "--force passes");
    }

    #[test]
    fn grid_blocks_count_a_block_and_its_halo() {
        assert_eq!(grid_blocks(&[[0.01, 0.01, 0.01]], 0.1), 8);
        // Two particles in one block: still 8; one in the next block over adds 4.
        assert_eq!(grid_blocks(&[[0.01; 3], [0.02; 3]], 0.1), 8);
        assert_eq!(grid_blocks(&[[0.01; 3], [0.41, 0.01, 0.01]], 0.1), 12);
    }

    #[test]
    fn proc_fields_parse_in_bytes() {
        assert_eq!(kib_field("MemTotal: 10 kB\nMemAvailable:   2048 kB\n", "MemAvailable:"), Some(2 << 20));
        assert!(available().is_some_and(|(b, _)| b > 0));
        assert!(peak_rss().is_some_and(|b| b > 1 << 20));
    }
}
