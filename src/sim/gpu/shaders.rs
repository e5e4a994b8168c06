//! WGSL sources and their tiny include mechanism.
//!
//! Each kernel family is one file in `shaders/`; a line `//#include "name.wgsl"` pastes another
//! file in (once per module, so diamonds are fine). `atomics.wgsl` is virtual: it resolves to the
//! grid accumulator variant the adapter and the scene call for ([`AtomicsMode`]). Sources are
//! compiled into the binary so a bake does not depend on the working directory.

use std::collections::HashSet;

/// How P2G sums particle contributions on the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AtomicsMode {
    /// Native `atomic<f32>` adds (`SHADER_FLOAT32_ATOMIC`).
    Float,
    /// A compare-exchange loop on u32 bits, for adapters without float atomics.
    CompareExchange,
    /// 64-bit fixed point in pairs of u32 atomics: bit-identical run to run.
    FixedPoint,
}

impl AtomicsMode {
    pub fn name(self) -> &'static str {
        match self {
            AtomicsMode::Float => "float atomics",
            AtomicsMode::CompareExchange => "compare-exchange float adds",
            AtomicsMode::FixedPoint => "fixed-point (deterministic)",
        }
    }

    /// u32/f32 words per grid node in the accumulator.
    pub fn words_per_node(self) -> u64 {
        match self {
            AtomicsMode::FixedPoint => 8,
            _ => 4,
        }
    }

    fn source_name(self) -> &'static str {
        match self {
            AtomicsMode::Float => "atomics_float.wgsl",
            AtomicsMode::CompareExchange => "atomics_cas.wgsl",
            AtomicsMode::FixedPoint => "atomics_fixed.wgsl",
        }
    }
}

/// Every file in `shaders/`.
pub const SOURCES: &[(&str, &str)] = &[
    ("common.wgsl", include_str!("../../../shaders/common.wgsl")),
    ("svd3.wgsl", include_str!("../../../shaders/svd3.wgsl")),
    ("nacc.wgsl", include_str!("../../../shaders/nacc.wgsl")),
    ("models.wgsl", include_str!("../../../shaders/models.wgsl")),
    ("atomics_float.wgsl", include_str!("../../../shaders/atomics_float.wgsl")),
    ("atomics_cas.wgsl", include_str!("../../../shaders/atomics_cas.wgsl")),
    ("atomics_fixed.wgsl", include_str!("../../../shaders/atomics_fixed.wgsl")),
    ("blocks.wgsl", include_str!("../../../shaders/blocks.wgsl")),
    ("p2g.wgsl", include_str!("../../../shaders/p2g.wgsl")),
    ("colliders.wgsl", include_str!("../../../shaders/colliders.wgsl")),
    ("grid_update.wgsl", include_str!("../../../shaders/grid_update.wgsl")),
    ("g2p.wgsl", include_str!("../../../shaders/g2p.wgsl")),
    ("frame.wgsl", include_str!("../../../shaders/frame.wgsl")),
    ("nacc_probe.wgsl", include_str!("../../../shaders/nacc_probe.wgsl")),
    ("total_deformation.wgsl", include_str!("../../../shaders/total_deformation.wgsl")),
    ("rigid.wgsl", include_str!("../../../shaders/rigid.wgsl")),
    ("pins.wgsl", include_str!("../../../shaders/pins.wgsl")),
];

/// The kernel modules (entry files) and their entry points.
pub const MODULES: &[(&str, &[&str])] = &[
    ("blocks.wgsl", &["clear_blocks", "mark_blocks", "compact_blocks", "clear_grid"]),
    ("p2g.wgsl", &["p2g"]),
    ("grid_update.wgsl", &["grid_update"]),
    ("g2p.wgsl", &["g2p", "contact"]),
    ("frame.wgsl", &["polar_quaternions"]),
    ("nacc_probe.wgsl", &["nacc_probe"]),
    ("total_deformation.wgsl", &["total_deformation"]),
    ("rigid.wgsl", &["rigid_sums", "rigid_apply"]),
    ("pins.wgsl", &["pin_apply"]),
];

/// Why a kernel module could not be built: the composed WGSL names the place.
#[derive(Debug, thiserror::Error)]
pub enum ShaderError {
    #[error("shader {0} not found")]
    NotFound(String),
    #[error("shader include nesting too deep at {0}")]
    TooDeep(String),
    #[error("WGSL parse error:\n{0}")]
    Parse(String),
    #[error("WGSL validation error:\n{0}")]
    Invalid(String),
}

fn source(name: &str) -> Option<&'static str> {
    SOURCES.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

/// The module `entry` with its includes resolved for `mode`.
pub fn compose(entry: &str, mode: AtomicsMode) -> Result<String, ShaderError> {
    let mut out = String::new();
    let mut seen = HashSet::new();
    append(entry, mode, &mut seen, &mut out, 0)?;
    Ok(out)
}

fn append(
    name: &str,
    mode: AtomicsMode,
    seen: &mut HashSet<String>,
    out: &mut String,
    depth: u32,
) -> Result<(), ShaderError> {
    let resolved = if name == "atomics.wgsl" { mode.source_name() } else { name };
    if !seen.insert(resolved.to_string()) {
        return Ok(());
    }
    if depth > 16 {
        return Err(ShaderError::TooDeep(resolved.to_string()));
    }
    let text = source(resolved).ok_or_else(|| ShaderError::NotFound(resolved.to_string()))?;
    for line in text.lines() {
        if let Some(rest) = line.trim().strip_prefix("//#include") {
            let inc = rest.trim().trim_matches('"');
            append(inc, mode, seen, out, depth + 1)?;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    Ok(())
}

/// Parses and validates a composed module with naga, with the capabilities `mode` needs.
pub fn validate(source: &str, mode: AtomicsMode) -> Result<naga::Module, ShaderError> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| ShaderError::Parse(e.emit_to_string(source)))?;
    let mut caps = naga::valid::Capabilities::default();
    if mode == AtomicsMode::Float {
        caps |= naga::valid::Capabilities::SHADER_FLOAT32_ATOMIC;
    }
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps)
        .validate(&module)
        .map_err(|e| ShaderError::Invalid(e.emit_to_string(source)))?;
    Ok(module)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODES: [AtomicsMode; 3] = [AtomicsMode::Float, AtomicsMode::CompareExchange, AtomicsMode::FixedPoint];

    #[test]
    fn every_kernel_module_validates_with_naga_in_every_atomics_mode() {
        for (entry, points) in MODULES {
            for mode in MODES {
                let src = compose(entry, mode).expect("compose");
                let module = validate(&src, mode).unwrap_or_else(|e| panic!("{entry} ({mode:?}):\n{e}"));
                for point in *points {
                    assert!(module.entry_points.iter().any(|e| e.name == *point), "{entry} lacks entry point {point}");
                }
            }
        }
    }

    #[test]
    fn every_source_file_is_used_by_some_module() {
        let mut used = HashSet::new();
        for (entry, _) in MODULES {
            for mode in MODES {
                let mut seen = HashSet::new();
                let mut out = String::new();
                append(entry, mode, &mut seen, &mut out, 0).expect("compose");
                used.extend(seen);
            }
        }
        for (name, _) in SOURCES {
            assert!(used.contains(*name), "{name} is never included");
        }
    }

    #[test]
    fn float_atomics_need_the_capability() {
        let src = compose("p2g.wgsl", AtomicsMode::Float).expect("compose");
        let module = naga::front::wgsl::parse_str(&src).expect("parse");
        let plain =
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::default())
                .validate(&module);
        assert!(plain.is_err(), "atomic<f32> must be refused without SHADER_FLOAT32_ATOMIC");
    }

    #[test]
    fn includes_are_pasted_once() {
        let src = compose("p2g.wgsl", AtomicsMode::Float).expect("compose");
        assert_eq!(src.matches("fn svd3(").count(), 1);
        assert!(!src.contains("//#include"));
    }
}
