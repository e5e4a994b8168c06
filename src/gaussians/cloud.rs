use thiserror::Error;

/// The extra attribute a bake writes with each particle's plastic state (NACC's hardening α).
/// Not a bare `alpha`: PLY readers take that for colour alpha (Blender 5.0's importer drops it
/// when there is no red/green/blue).
pub const ALPHA_ATTRIBUTE: &str = "nacc_alpha";

/// A named per-Gaussian float attribute a reader found and no field of [`Cloud`] covers
/// (kept so that round trips are lossless).
#[derive(Debug, Clone, PartialEq)]
pub struct ExtraAttribute {
    pub name: String,
    pub values: Vec<f32>,
}

/// Gaussians as a struct of arrays. Every array has `len()` entries (SH has `len() * sh_coeffs_per_channel() * 3`).
///
/// Conventions:
/// - `positions` in metres, in the scene frame (right-handed, Z up for scenes; readers keep the
///   file's own axes and say which in [`Cloud::axes`]);
/// - `scales` are linear standard deviations along the local axes (not logs);
/// - `rotations` are unit quaternions `[w, x, y, z]` (PLY order);
/// - `opacities` are linear in [0, 1] (not logits);
/// - `sh_dc` holds the degree-0 coefficient per channel `[r, g, b]` (colour = 0.5 + C0 * dc);
/// - `sh_rest` holds degrees 1..=`sh_degree`, laid out per Gaussian as `[coeff][channel]`
///   (coefficient-major, i.e. `sh_rest[(i * n_rest + k) * 3 + c]`). PLY's channel-major
///   `f_rest_*` layout is converted at the format boundary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    pub positions: Vec<[f32; 3]>,
    pub scales: Vec<[f32; 3]>,
    pub rotations: Vec<[f32; 4]>,
    pub opacities: Vec<f32>,
    pub sh_degree: u8,
    pub sh_dc: Vec<[f32; 3]>,
    pub sh_rest: Vec<f32>,
    pub normals: Option<Vec<[f32; 3]>>,
    /// Material index into the scene's material table; 0 where nothing segmented the cloud.
    pub material_ids: Vec<u32>,
    /// True for Gaussians created by interior filling (never seen by a capture).
    pub interior: Vec<bool>,
    pub extras: Vec<ExtraAttribute>,
}

#[derive(Debug, Error)]
pub enum CloudError {
    #[error("attribute `{name}` has {got} entries, expected {expected}")]
    Length { name: &'static str, got: usize, expected: usize },
    #[error("sh_degree {0} is out of range (0..=3)")]
    ShDegree(u8),
}

/// Number of SH coefficients per colour channel *excluding* the DC term.
pub const fn sh_rest_per_channel(degree: u8) -> usize {
    let n = degree as usize + 1;
    n * n - 1
}

impl Cloud {
    /// An empty cloud of the given SH degree with capacity for `n` Gaussians.
    pub fn with_capacity(n: usize, sh_degree: u8) -> Self {
        Self {
            positions: Vec::with_capacity(n),
            scales: Vec::with_capacity(n),
            rotations: Vec::with_capacity(n),
            opacities: Vec::with_capacity(n),
            sh_degree,
            sh_dc: Vec::with_capacity(n),
            sh_rest: Vec::with_capacity(n * sh_rest_per_channel(sh_degree) * 3),
            normals: None,
            material_ids: Vec::with_capacity(n),
            interior: Vec::with_capacity(n),
            extras: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Room for `n` more Gaussians in every array (one growth instead of many for big appends).
    pub fn reserve(&mut self, n: usize) {
        self.positions.reserve(n);
        self.scales.reserve(n);
        self.rotations.reserve(n);
        self.opacities.reserve(n);
        self.sh_dc.reserve(n);
        self.sh_rest.reserve(n * self.sh_rest_per_channel() * 3);
        if let Some(normals) = self.normals.as_mut() {
            normals.reserve(n);
        }
        self.material_ids.reserve(n);
        self.interior.reserve(n);
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// SH coefficients per channel beyond DC (0, 3, 8 or 15).
    pub fn sh_rest_per_channel(&self) -> usize {
        sh_rest_per_channel(self.sh_degree)
    }

    /// The degree 1..=3 coefficients of Gaussian `i`, `[coeff][channel]`.
    pub fn sh_rest_of(&self, i: usize) -> &[f32] {
        let n = self.sh_rest_per_channel() * 3;
        &self.sh_rest[i * n..(i + 1) * n]
    }

    /// Checks that every array has the right length; every constructor outside this module
    /// should call it before handing a cloud on.
    pub fn validate(&self) -> Result<(), CloudError> {
        let n = self.len();
        if self.sh_degree > 3 {
            return Err(CloudError::ShDegree(self.sh_degree));
        }
        let check = |name: &'static str, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(CloudError::Length { name, got, expected })
            }
        };
        check("scales", self.scales.len(), n)?;
        check("rotations", self.rotations.len(), n)?;
        check("opacities", self.opacities.len(), n)?;
        check("sh_dc", self.sh_dc.len(), n)?;
        check("sh_rest", self.sh_rest.len(), n * self.sh_rest_per_channel() * 3)?;
        check("material_ids", self.material_ids.len(), n)?;
        check("interior", self.interior.len(), n)?;
        if let Some(normals) = &self.normals {
            check("normals", normals.len(), n)?;
        }
        for extra in &self.extras {
            if extra.values.len() != n {
                return Err(CloudError::Length { name: "extra attribute", got: extra.values.len(), expected: n });
            }
        }
        Ok(())
    }

    /// Axis-aligned bounds of the centres, `None` when empty.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.positions.first()?;
        let mut lo = first;
        let mut hi = first;
        for p in &self.positions {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        Some((lo, hi))
    }

    /// Appends Gaussian `i` of `other` (same SH degree) to `self`. Extras are not carried.
    pub fn push_from(&mut self, other: &Cloud, i: usize) {
        self.positions.push(other.positions[i]);
        self.scales.push(other.scales[i]);
        self.rotations.push(other.rotations[i]);
        self.opacities.push(other.opacities[i]);
        self.sh_dc.push(other.sh_dc[i]);
        self.sh_rest.extend_from_slice(other.sh_rest_of(i));
        self.material_ids.push(other.material_ids[i]);
        self.interior.push(other.interior[i]);
        if let (Some(dst), Some(src)) = (self.normals.as_mut(), other.normals.as_ref()) {
            dst.push(src[i]);
        }
    }
}
