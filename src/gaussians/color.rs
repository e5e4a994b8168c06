//! Colour conventions shared by every stage (see docs/render.md, "Colour").
//!
//! 3DGS colours (`0.5 + C0 · f_dc`, plus the view-dependent SH bands) are display-referred sRGB
//! (Rec.709 primaries, D65, the IEC 61966-2-1 transfer function): every 3DGS viewer writes them
//! to the screen as they are, and KHR_gaussian_splatting calls this `srgb_rec709_display`. A
//! [`Cloud`]'s SH always holds that convention; sources in another one are converted once on
//! load. Light is added in scene-linear Rec.709, so shading decodes, shades and re-encodes.

use serde::{Deserialize, Serialize};

use super::sh::C0;
use super::Cloud;

/// How a splat source's SH colours are to be read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColorSpace {
    /// Display-referred sRGB Rec.709: the 3DGS convention (KHR `srgb_rec709_display`).
    #[default]
    SrgbDisplay,
    /// Scene-linear Rec.709 (KHR `lin_rec709_display`).
    Linear,
}

/// sRGB-encoded value → linear light. Above 1 and below 0 the curve is continued (odd
/// extension), so relit highlights brighter than white survive a round trip.
pub fn srgb_to_linear(v: f32) -> f32 {
    let a = v.abs();
    let l = if a <= 0.040_45 { a / 12.92 } else { ((a + 0.055) / 1.055).powf(2.4) };
    l.copysign(v)
}

/// Linear light → sRGB-encoded value (the inverse of [`srgb_to_linear`], also unclamped).
pub fn linear_to_srgb(l: f32) -> f32 {
    let a = l.abs();
    let v = if a <= 0.003_130_8 { 12.92 * a } else { 1.055 * a.powf(1.0 / 2.4) - 0.055 };
    v.copysign(l)
}

/// SH DC coefficients that display the linear colour `c` (sRGB-encoded, as captures store it).
pub fn dc_from_linear(c: [f32; 3]) -> [f32; 3] {
    c.map(|x| (linear_to_srgb(x.max(0.0)) - 0.5) / C0)
}

/// Linear colour of an SH DC term (its display colour, clamped at 0, decoded).
pub fn linear_from_dc(dc: [f32; 3]) -> [f32; 3] {
    dc.map(|d| srgb_to_linear((0.5 + C0 * d).max(0.0)))
}

/// Converts a cloud whose SH colours are scene-linear into the display convention in place:
/// the DC colour exactly, the higher bands to first order (scaled by the slope of the sRGB
/// curve at the DC colour), which is exact wherever the view-dependent part is small.
pub fn linear_cloud_to_display(cloud: &mut Cloud) {
    let per = cloud.sh_rest_per_channel() * 3;
    let rest_ok = cloud.sh_rest.len() == cloud.sh_dc.len() * per;
    for (i, dc) in cloud.sh_dc.iter_mut().enumerate() {
        let lin = dc.map(|d| (0.5 + C0 * d).max(0.0));
        let slope = lin.map(srgb_slope);
        *dc = dc_from_linear(lin);
        if rest_ok {
            for (k, v) in cloud.sh_rest[i * per..(i + 1) * per].iter_mut().enumerate() {
                *v *= slope[k % 3];
            }
        }
    }
}

/// d(linear_to_srgb)/dl, bounded where the curve's slope is the linear segment's.
fn srgb_slope(l: f32) -> f32 {
    if l <= 0.003_130_8 {
        12.92
    } else {
        1.055 / 2.4 * l.powf(1.0 / 2.4 - 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transfer_functions_invert_and_hit_reference_points() {
        // IEC 61966-2-1: 0.5 encoded is 0.214 linear; 18 % grey encodes to 0.461.
        assert!((srgb_to_linear(0.5) - 0.214_041).abs() < 1e-5);
        assert!((linear_to_srgb(0.18) - 0.461_356).abs() < 1e-5);
        for k in -20..=60 {
            let x = k as f32 * 0.05;
            assert!((linear_to_srgb(srgb_to_linear(x)) - x).abs() < 1e-5, "{x}");
        }
    }

    #[test]
    fn dc_round_trips_through_linear() {
        for c in [[0.0, 0.2, 1.0], [0.5, 0.01, 0.9]] {
            let back = linear_from_dc(dc_from_linear(c));
            assert!((0..3).all(|k| (back[k] - c[k]).abs() < 1e-5), "{c:?} {back:?}");
        }
    }

    #[test]
    fn linear_cloud_displays_its_colour() {
        let mut cloud = Cloud { sh_dc: vec![[(0.214_041 - 0.5) / C0; 3]], ..Cloud::default() };
        linear_cloud_to_display(&mut cloud);
        assert!((0.5 + C0 * cloud.sh_dc[0][0] - 0.5).abs() < 1e-5);
    }
}
