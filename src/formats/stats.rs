//! What `splatbake inspect` reports about a cloud: counts, bounds, attribute ranges and the
//! problems a bake would trip over (NaN/Inf, degenerate scales, zero quaternions).

use serde::Serialize;

use crate::gaussians::Cloud;

/// Scales at or below this (metres) are degenerate: the Gaussian has no extent on that axis.
pub const DEGENERATE_SCALE: f32 = 1e-9;

/// Smallest and largest finite value seen (`None` when there was none).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Range {
    pub min: Option<f32>,
    pub max: Option<f32>,
}

impl Range {
    fn add(&mut self, v: f32) {
        if v.is_finite() {
            self.min = Some(self.min.map_or(v, |m| m.min(v)));
            self.max = Some(self.max.map_or(v, |m| m.max(v)));
        }
    }
}

#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct CloudStats {
    pub count: usize,
    pub sh_degree: u8,
    pub has_normals: bool,
    /// `[min xyz, max xyz]` of finite centres.
    pub bbox: Option<[[f32; 3]; 2]>,
    pub position: [Range; 3],
    /// Linear scales (standard deviations), per local axis.
    pub scale: [Range; 3],
    pub opacity: Range,
    /// Degree-0 SH coefficient per channel.
    pub sh_dc: [Range; 3],
    /// All higher-degree coefficients together.
    pub sh_rest: Range,
    /// Gaussians with at least one NaN in any attribute.
    pub nan: usize,
    /// Gaussians with at least one ±Inf in any attribute.
    pub inf: usize,
    /// Gaussians with a scale ≤ [`DEGENERATE_SCALE`] (or negative) on some axis.
    pub degenerate_scales: usize,
    pub zero_quaternions: usize,
    /// Gaussians per material id (index = id), when any id is non-zero.
    pub materials: Vec<usize>,
    pub interior: usize,
    pub extras: Vec<String>,
}

pub fn stats(cloud: &Cloud) -> CloudStats {
    let mut s = CloudStats {
        count: cloud.len(),
        sh_degree: cloud.sh_degree,
        has_normals: cloud.normals.is_some(),
        ..Default::default()
    };
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for i in 0..cloud.len() {
        let p = cloud.positions[i];
        let rest = cloud.sh_rest_of(i);
        let values = || {
            p.iter()
                .chain(&cloud.scales[i])
                .chain(&cloud.rotations[i])
                .chain(std::iter::once(&cloud.opacities[i]))
                .chain(&cloud.sh_dc[i])
                .chain(rest)
        };
        if values().any(|v| v.is_nan()) {
            s.nan += 1;
        }
        if values().any(|v| v.is_infinite()) {
            s.inf += 1;
        }
        if p.iter().all(|v| v.is_finite()) {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        for a in 0..3 {
            s.position[a].add(p[a]);
            s.scale[a].add(cloud.scales[i][a]);
            s.sh_dc[a].add(cloud.sh_dc[i][a]);
        }
        if cloud.scales[i].iter().any(|&v| v <= DEGENERATE_SCALE) {
            s.degenerate_scales += 1;
        }
        if cloud.rotations[i].iter().all(|&v| v == 0.0) {
            s.zero_quaternions += 1;
        }
        s.opacity.add(cloud.opacities[i]);
        for &v in rest {
            s.sh_rest.add(v);
        }
    }
    if lo[0].is_finite() {
        s.bbox = Some([lo, hi]);
    }
    if cloud.material_ids.iter().any(|&m| m != 0) {
        let max = cloud.material_ids.iter().copied().max().unwrap_or(0) as usize;
        // Ids come from files; cap the histogram so a stray huge id cannot allocate gigabytes.
        if max < 1 << 16 {
            s.materials = vec![0; max + 1];
            for &m in &cloud.material_ids {
                s.materials[m as usize] += 1;
            }
        }
    }
    s.interior = cloud.interior.iter().filter(|b| **b).count();
    s.extras = cloud.extras.iter().filter(|e| !super::is_boundary_cache(&e.name)).map(|e| e.name.clone()).collect();
    s
}

impl CloudStats {
    /// A human-readable report.
    pub fn to_text(&self) -> String {
        let r = |r: &Range| match (r.min, r.max) {
            (Some(a), Some(b)) => format!("{a:.6} .. {b:.6}"),
            _ => "-".into(),
        };
        let mut t = String::new();
        t += &format!("count            {}\n", self.count);
        t += &format!("sh_degree        {}\n", self.sh_degree);
        t += &format!("normals          {}\n", if self.has_normals { "yes" } else { "no" });
        if let Some([lo, hi]) = self.bbox {
            t += &format!(
                "bbox             [{:.4}, {:.4}, {:.4}] .. [{:.4}, {:.4}, {:.4}]\n",
                lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
            );
        }
        for (a, name) in ["x", "y", "z"].iter().enumerate() {
            t += &format!("position.{name}       {}\n", r(&self.position[a]));
        }
        for a in 0..3 {
            t += &format!("scale_{a}          {}\n", r(&self.scale[a]));
        }
        t += &format!("opacity          {}\n", r(&self.opacity));
        for (a, name) in ["r", "g", "b"].iter().enumerate() {
            t += &format!("sh_dc.{name}         {}\n", r(&self.sh_dc[a]));
        }
        if self.sh_degree > 0 {
            t += &format!("sh_rest          {}\n", r(&self.sh_rest));
        }
        t += &format!("nan              {}\n", self.nan);
        t += &format!("inf              {}\n", self.inf);
        t += &format!("degenerate_scale {}\n", self.degenerate_scales);
        t += &format!("zero_quaternion  {}\n", self.zero_quaternions);
        if !self.materials.is_empty() {
            t += &format!("materials        {:?}\n", self.materials);
        }
        if self.interior > 0 {
            t += &format!("interior         {}\n", self.interior);
        }
        if !self.extras.is_empty() {
            t += &format!("extras           {}\n", self.extras.join(", "));
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_problems() {
        let mut c = Cloud::with_capacity(3, 0);
        for i in 0..3 {
            c.positions.push([i as f32, 0.0, if i == 2 { f32::INFINITY } else { 0.0 }]);
            c.scales.push(if i == 1 { [0.0, 1.0, 1.0] } else { [0.1; 3] });
            c.rotations.push(if i == 0 { [0.0; 4] } else { [1.0, 0.0, 0.0, 0.0] });
            c.opacities.push(if i == 1 { f32::NAN } else { 0.5 });
            c.sh_dc.push([0.0; 3]);
            c.material_ids.push(i as u32);
            c.interior.push(false);
        }
        let s = stats(&c);
        assert_eq!((s.count, s.nan, s.inf, s.degenerate_scales, s.zero_quaternions), (3, 1, 1, 1, 1));
        assert_eq!(s.bbox, Some([[0.0; 3], [1.0, 0.0, 0.0]]));
        assert_eq!(s.materials, vec![1, 1, 1]);
        assert!(s.to_text().contains("nan              1"));
    }
}
