//! Display-side limits on deformed Gaussians ("no needles"): large plastic deformation stretches
//! F far enough that F A Fᵀ turns a Gaussian into a long needle, which reads as spikes in the
//! relit frames. Images, normals, relighting and relit caches use a copy whose largest axis is
//! capped; the simulated state and the splat caches keep the true covariances.

use crate::gaussians::Cloud;
use crate::scene::RenderSettings;

/// Default `[render] max_stretch`: the largest axis may grow to this many times the Gaussian's
/// largest rest axis.
pub const DEFAULT_MAX_STRETCH: f32 = 2.0;
/// Default `[render] max_anisotropy`: the largest axis may be this many times the middle one.
pub const DEFAULT_MAX_ANISOTROPY: f32 = 4.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisplayLimits {
    pub max_stretch: f32,
    pub max_anisotropy: f32,
}

impl Default for DisplayLimits {
    fn default() -> Self {
        Self { max_stretch: DEFAULT_MAX_STRETCH, max_anisotropy: DEFAULT_MAX_ANISOTROPY }
    }
}

impl DisplayLimits {
    pub fn from_settings(settings: &RenderSettings) -> DisplayLimits {
        DisplayLimits {
            max_stretch: settings.max_stretch.unwrap_or(DEFAULT_MAX_STRETCH),
            max_anisotropy: settings.max_anisotropy.unwrap_or(DEFAULT_MAX_ANISOTROPY),
        }
    }

    /// The largest scale Gaussian `deformed` may show, given its rest scales: at most
    /// `max_stretch` × the rest's largest axis and `max_anisotropy` × its own middle axis, but
    /// never below the rest's largest axis, so an undeformed cloud is shown exactly as it is.
    pub fn cap(&self, deformed: [f32; 3], rest: [f32; 3]) -> f32 {
        let rest_max = rest[0].max(rest[1]).max(rest[2]);
        let mut s = deformed;
        s.sort_by(|a, b| b.total_cmp(a));
        let cap = (self.max_stretch * rest_max).min(self.max_anisotropy * s[1]);
        cap.max(rest_max)
    }

    /// `deformed` with every axis above its [`Self::cap`] shrunk to it (rotations kept).
    pub fn apply(&self, mut deformed: Cloud, rest: &Cloud) -> Cloud {
        if !(self.max_stretch.is_finite() || self.max_anisotropy.is_finite()) {
            return deformed;
        }
        for (s, r) in deformed.scales.iter_mut().zip(&rest.scales) {
            let cap = self.cap(*s, *r);
            *s = s.map(|v| v.min(cap));
        }
        deformed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_shapes_are_untouched_and_needles_are_capped() {
        let limits = DisplayLimits::default();
        let rest = [0.01, 0.01, 0.002];
        let at_rest = Cloud { scales: vec![rest], ..Cloud::default() };
        assert_eq!(limits.apply(at_rest.clone(), &at_rest).scales, at_rest.scales);
        // A needle: stretched 10× along one axis, squeezed across.
        let needle = [0.1, 0.004, 0.002];
        assert!((limits.cap(needle, rest) - 0.016).abs() < 1e-7);
        let cloud = Cloud { scales: vec![needle], ..Cloud::default() };
        let rest_cloud = Cloud { scales: vec![rest], ..Cloud::default() };
        let shown = limits.apply(cloud, &rest_cloud);
        assert!((shown.scales[0][0] - 0.016).abs() < 1e-7, "{:?}", shown.scales[0]);
        assert_eq!(&shown.scales[0][1..], &[0.004, 0.002]);
        // `inf` turns both limits off.
        let off = DisplayLimits { max_stretch: f32::INFINITY, max_anisotropy: f32::INFINITY };
        assert_eq!(off.apply(Cloud { scales: vec![needle], ..Cloud::default() }, &rest_cloud).scales[0], needle);
    }
}
