//! Decoded base-colour textures in linear RGBA and their bilinear, wrap-aware sampling.

/// glTF sampler wrap mode along one axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wrap {
    #[default]
    Repeat,
    MirroredRepeat,
    ClampToEdge,
}

impl From<gltf::texture::WrappingMode> for Wrap {
    fn from(mode: gltf::texture::WrappingMode) -> Self {
        match mode {
            gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
            gltf::texture::WrappingMode::MirroredRepeat => Wrap::MirroredRepeat,
            gltf::texture::WrappingMode::ClampToEdge => Wrap::ClampToEdge,
        }
    }
}

/// Largest texture side kept; bigger images are downsampled on import (with a warning).
pub const MAX_TEXTURE_SIZE: u32 = 4096;

/// A texture in linear RGBA (sRGB decoded), row 0 at v = 0 (glTF's top-left origin).
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[f32; 4]>,
    pub wrap: [Wrap; 2],
}

/// sRGB transfer function decoded to linear.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// 8-bit sRGB → linear.
pub fn srgb8_to_linear(v: u8) -> f32 {
    srgb_to_linear(v as f32 / 255.0)
}

/// Linear → 8-bit sRGB (clamped).
pub fn linear_to_srgb8(c: f32) -> u8 {
    let c = c.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5) as u8
}

impl Texture {
    /// Builds a texture from 8-bit sRGB RGBA (alpha is linear).
    pub fn from_srgba8(width: u32, height: u32, rgba: &[u8], wrap: [Wrap; 2]) -> Self {
        let lut: Vec<f32> = (0..256).map(|v| srgb_to_linear(v as f32 / 255.0)).collect();
        let texels = rgba
            .chunks_exact(4)
            .map(|p| [lut[p[0] as usize], lut[p[1] as usize], lut[p[2] as usize], p[3] as f32 / 255.0])
            .collect();
        Self { width, height, texels, wrap }
    }

    /// Decodes a PNG/JPEG/WebP image (the `image` crate's default allocation limit bounds what
    /// a header may claim), downsampling past [`MAX_TEXTURE_SIZE`]; `true` when it did.
    pub fn decode(bytes: &[u8], wrap: [Wrap; 2]) -> Result<(Texture, bool), String> {
        let mut decoded = image::load_from_memory(bytes).map_err(|e| e.to_string())?;
        let big = decoded.width() > MAX_TEXTURE_SIZE || decoded.height() > MAX_TEXTURE_SIZE;
        if big {
            decoded = decoded.resize(MAX_TEXTURE_SIZE, MAX_TEXTURE_SIZE, image::imageops::FilterType::Triangle);
        }
        let rgba = decoded.to_rgba8();
        Ok((Texture::from_srgba8(rgba.width(), rgba.height(), rgba.as_raw(), wrap), big))
    }

    fn wrap_index(i: i64, n: u32, mode: Wrap) -> usize {
        let n = n as i64;
        let j = match mode {
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::ClampToEdge => i.clamp(0, n - 1),
            Wrap::MirroredRepeat => {
                let period = 2 * n;
                let k = i.rem_euclid(period);
                if k < n {
                    k
                } else {
                    period - 1 - k
                }
            }
        };
        j as usize
    }

    /// Bilinear sample at glTF texture coordinate `uv`.
    pub fn sample(&self, uv: [f32; 2]) -> [f32; 4] {
        if self.width == 0 || self.height == 0 || !uv[0].is_finite() || !uv[1].is_finite() {
            return [1.0; 4];
        }
        // Clamp far-out coordinates so the integer conversion cannot overflow.
        let x = (uv[0].clamp(-1e6, 1e6) * self.width as f32 - 0.5) as f64;
        let y = (uv[1].clamp(-1e6, 1e6) * self.height as f32 - 0.5) as f64;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let fetch = |xi: i64, yi: i64| {
            let xs = Self::wrap_index(xi, self.width, self.wrap[0]);
            let ys = Self::wrap_index(yi, self.height, self.wrap[1]);
            self.texels[ys * self.width as usize + xs]
        };
        let (a, b, c, d) = (fetch(x0, y0), fetch(x0 + 1, y0), fetch(x0, y0 + 1), fetch(x0 + 1, y0 + 1));
        std::array::from_fn(|k| {
            let top = a[k] + (b[k] - a[k]) * fx;
            let bottom = c[k] + (d[k] - c[k]) * fx;
            top + (bottom - top) * fy
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_interpolates_between_texel_centres_and_wraps() {
        let tex = Texture {
            width: 2,
            height: 1,
            texels: vec![[0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]],
            wrap: [Wrap::ClampToEdge, Wrap::ClampToEdge],
        };
        assert_eq!(tex.sample([0.25, 0.5])[0], 0.0);
        assert_eq!(tex.sample([0.75, 0.5])[0], 1.0);
        assert!((tex.sample([0.5, 0.5])[0] - 0.5).abs() < 1e-6);
        let repeat = Texture { wrap: [Wrap::Repeat, Wrap::Repeat], ..tex.clone() };
        // Half-way between the last texel and the first (wrapped) one.
        assert!((repeat.sample([1.0, 0.5])[0] - 0.5).abs() < 1e-6);
        assert!((repeat.sample([1.75, 0.5])[0] - 1.0).abs() < 1e-6);
        let mirror = Texture { wrap: [Wrap::MirroredRepeat, Wrap::Repeat], ..tex };
        assert!((mirror.sample([1.25, 0.5])[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn srgb_decoding_matches_reference_points() {
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-6);
        assert!((srgb_to_linear(0.5) - 0.214).abs() < 1e-3);
    }
}
