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
/// extension), so relit highlights brighter than white survive a round trip. Interpolated from a
/// table ([`OctaveTable`]; within 3e-7 relative of the exact curve, ≈ 2 ulp) where it has one:
/// every relit frame decodes three channels per Gaussian, and `powf` was most of eq. 12's cost.
pub fn srgb_to_linear(v: f32) -> f32 {
    let a = v.abs();
    let l = if a <= 0.040_45 { a / 12.92 } else { TABLES.decode.get(a).unwrap_or_else(|| decode_curve(a)) };
    l.copysign(v)
}

/// Linear light → sRGB-encoded value (the inverse of [`srgb_to_linear`], also unclamped; from a
/// table as it, within 2e-7 relative).
pub fn linear_to_srgb(l: f32) -> f32 {
    let a = l.abs();
    let v = if a <= 0.003_130_8 { 12.92 * a } else { TABLES.encode.get(a).unwrap_or_else(|| encode_curve(a)) };
    v.copysign(l)
}

/// The sRGB decode's power segment (above 0.04045), in f64: what the table samples, and what
/// is read where no table reaches (above 16, NaN, ∞; an f32 `powf` there is off by up to 7e-7,
/// twice the tables' error).
fn decode_power(a: f64) -> f64 {
    ((a + 0.055) / 1.055).powf(2.4)
}

/// The sRGB encode's power segment (above 0.0031308), in f64, as [`decode_power`].
fn encode_power(a: f64) -> f64 {
    1.055 * a.powf(1.0 / 2.4) - 0.055
}

fn decode_curve(a: f32) -> f32 {
    decode_power(a as f64) as f32
}

fn encode_curve(a: f32) -> f32 {
    encode_power(a as f64) as f32
}

/// A smooth function sampled at `2^bits` points per octave of its argument and interpolated
/// linearly. The spacing is then 2^-bits of the argument in every octave, so the error,
/// (2^-bits·a)²·|f''|/8, is the same fraction of f for power curves wherever they are read.
/// Indexing by the float's own exponent and top mantissa bits costs no log; no crate here
/// offers float-to-float transfer tables (`fast-srgb8` rounds to 8 bits).
struct OctaveTable {
    first_exp: i32,
    octaves: i32,
    bits: u32,
    values: Vec<f32>,
}

impl OctaveTable {
    /// `f` sampled in f64 (so each entry is the correctly rounded value) over
    /// `[2^first_exp, 2^(first_exp + octaves)]`.
    fn new(first_exp: i32, octaves: i32, bits: u32, f: impl Fn(f64) -> f64) -> OctaveTable {
        let per = 1usize << bits;
        let values = (0..=octaves as usize * per)
            .map(|j| f(2f64.powi(first_exp + (j / per) as i32) * (1.0 + (j % per) as f64 / per as f64)) as f32)
            .collect();
        OctaveTable { first_exp, octaves, bits, values }
    }

    /// f(a) for a finite non-negative `a` the table covers; `None` otherwise (NaN, ∞ and
    /// negative values included: their exponent or sign bits fall outside).
    #[inline]
    fn get(&self, a: f32) -> Option<f32> {
        let bits = a.to_bits();
        let octave = (bits >> 23) as i32 - 127 - self.first_exp;
        if !(0..self.octaves).contains(&octave) {
            return None;
        }
        let shift = 23 - self.bits;
        let j = ((octave as usize) << self.bits) | ((bits & 0x7f_ffff) >> shift) as usize;
        let frac = (bits & ((1 << shift) - 1)) as f32 * (1.0 / (1u32 << shift) as f32);
        let (y0, y1) = (*self.values.get(j)?, *self.values.get(j + 1)?);
        Some(y0 + (y1 - y0) * frac)
    }
}

struct TransferTables {
    decode: OctaveTable,
    encode: OctaveTable,
}

/// Both curves up to 16 (bright relit highlights), from just below where each power segment
/// starts; 72 KB and 53 KB, built once (about a millisecond).
static TABLES: std::sync::LazyLock<TransferTables> = std::sync::LazyLock::new(|| TransferTables {
    decode: OctaveTable::new(-5, 9, 11, decode_power),
    encode: OctaveTable::new(-9, 13, 10, encode_power),
});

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

    /// The tables against the curves in f64, on a dense sweep of every octave they cover and
    /// past both ends (where the exact `powf` takes over).
    #[test]
    fn tabled_transfer_functions_match_the_exact_curves() {
        let exact_decode = |a: f64| if a <= 0.040_45 { a / 12.92 } else { ((a + 0.055) / 1.055).powf(2.4) };
        let exact_encode = |a: f64| if a <= 0.003_130_8 { 12.92 * a } else { 1.055 * a.powf(1.0 / 2.4) - 0.055 };
        let (mut worst_decode, mut worst_encode) = (0.0f64, 0.0f64);
        let mut x = 1e-5f32;
        while x < 40.0 {
            let rel = |got: f32, want: f64| ((got as f64 - want) / want).abs();
            worst_decode = worst_decode.max(rel(srgb_to_linear(x), exact_decode(x as f64)));
            worst_encode = worst_encode.max(rel(linear_to_srgb(x), exact_encode(x as f64)));
            assert_eq!(srgb_to_linear(-x), -srgb_to_linear(x));
            x = f32::from_bits(x.to_bits() + 97);
        }
        assert!(worst_decode < 3e-7, "decode off by {worst_decode:e} relative");
        assert!(worst_encode < 2e-7, "encode off by {worst_encode:e} relative");
        assert!(srgb_to_linear(f32::NAN).is_nan() && linear_to_srgb(f32::NAN).is_nan());
        assert_eq!(linear_to_srgb(f32::INFINITY), f32::INFINITY);
        assert_eq!((srgb_to_linear(0.0), linear_to_srgb(0.0)), (0.0, 0.0));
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
