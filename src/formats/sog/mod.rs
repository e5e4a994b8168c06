//! PlayCanvas SOG (version 2, as splat-transform 3.7 writes it): `meta.json` plus lossless WebP
//! textures, one texel per Gaussian, stored as files beside `meta.json` or zipped as `.sog`.
//!
//! - `means_l.webp` / `means_u.webp`: low and high bytes of 16-bit positions, quantised per
//!   axis between `means.mins`/`maxs` of `sign(v)·ln(|v| + 1)`;
//! - `quats.webp`: smallest-three quaternions, RGB the three kept components of `√2·q` as
//!   `255·(v/2 + 1/2)`, alpha `252 +` the index of the dropped (largest) one in w x y z;
//! - `scales.webp`: RGB index a 256-entry codebook of log-scales (`scales.codebook`);
//! - `sh0.webp`: RGB index a 256-entry codebook of SH DC coefficients, alpha the opacity;
//! - `shN_centroids.webp` / `shN_labels.webp` (SH degree 1–3): a palette of SH rest vectors
//!   (texel `(label % 64)·coeffs + j` of row `label / 64` holds coefficient j's RGB codebook
//!   indices into `shN.codebook`) and a 16-bit palette label per Gaussian.
//!
//! SOG is in the PLY frame, like the cloud. The quantisers are in [`quantize`].

mod quantize;

use std::io::{Read, Seek, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::FormatError;
use crate::gaussians::Cloud;

/// The codebook length the format allows (one byte indexes it).
const CODEBOOK: usize = 256;
/// WebP's largest side.
const MAX_SIDE: usize = 16383;
/// A lossless WebP of splat attributes decodes to at most this many times its size (refusing
/// larger claims before decoding; real textures stay under 20×).
const WEBP_MAX_RATIO: usize = 4096;

#[derive(Debug, Serialize, Deserialize)]
struct Meta {
    version: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    asset: Option<serde_json::Value>,
    count: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    model: Option<String>,
    means: Means,
    scales: Codebooked,
    quats: Files,
    sh0: Codebooked,
    #[serde(rename = "shN", default, skip_serializing_if = "Option::is_none")]
    sh_n: Option<ShN>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Means {
    mins: Vec<f64>,
    maxs: Vec<f64>,
    files: Vec<String>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Codebooked {
    codebook: Vec<f32>,
    files: Vec<String>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Files {
    files: Vec<String>,
}

#[derive(Debug, Serialize, Deserialize)]
struct ShN {
    count: usize,
    bands: u8,
    codebook: Vec<f32>,
    files: Vec<String>,
}

/// Writer settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SogWriteOptions {
    /// Most SH palette entries (splat-transform uses up to 65536; the palette k-means costs
    /// `count × palette × coefficients` per iteration).
    pub max_palette: usize,
    /// Lloyd iterations for the codebooks and the palette.
    pub iterations: usize,
    /// Writes the Gaussians in Morton order of their centres, as splat-transform does:
    /// neighbouring texels then hold neighbouring Gaussians, which lossless WebP predicts well
    /// (about 20 % smaller). Off where Gaussian `i` must stay particle `i` (bake frames).
    pub morton_order: bool,
}

impl Default for SogWriteOptions {
    fn default() -> Self {
        Self { max_palette: 4096, iterations: 10, morton_order: true }
    }
}

/// Spreads the low 21 bits of `v` to every third bit of a u64.
fn spread_bits(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// The order in which a SOG writes `positions`: by 63-bit Morton code over their bounding box
/// (21 bits an axis), ties in input order. Non-finite coordinates sort as the box's low corner.
pub fn morton_order(positions: &[[f32; 3]]) -> Vec<usize> {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in positions {
        for a in 0..3 {
            if p[a].is_finite() {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
    }
    let cells = ((1u64 << 21) - 1) as f64;
    let code = |p: &[f32; 3]| {
        (0..3).fold(0u64, |acc, a| {
            let range = (hi[a] - lo[a]) as f64;
            let t = if range > 0.0 && p[a].is_finite() { (p[a] - lo[a]) as f64 / range } else { 0.0 };
            acc | spread_bits((t * cells).round().clamp(0.0, cells) as u64) << (2 - a)
        })
    };
    let codes: Vec<u64> = positions.iter().map(code).collect();
    let mut order: Vec<usize> = (0..positions.len()).collect();
    order.sort_by_key(|&i| codes[i]);
    order
}

/// `cloud` in Morton order when `opts` asks for it (borrowed as it is otherwise).
fn in_write_order<'a>(cloud: &'a Cloud, opts: &SogWriteOptions) -> std::borrow::Cow<'a, Cloud> {
    if !opts.morton_order {
        return std::borrow::Cow::Borrowed(cloud);
    }
    let mut sorted = Cloud::with_capacity(cloud.len(), cloud.sh_degree);
    sorted.normals = cloud.normals.as_ref().map(|_| Vec::with_capacity(cloud.len()));
    for i in morton_order(&cloud.positions) {
        sorted.push_from(cloud, i);
    }
    std::borrow::Cow::Owned(sorted)
}

fn log_transform(v: f32) -> f64 {
    let v = v as f64;
    v.signum() * (v.abs() + 1.0).ln()
}

fn inv_log_transform(v: f64) -> f32 {
    (v.signum() * (v.abs().exp() - 1.0)) as f32
}

/// Texture size for `n` Gaussians (multiples of 4, as splat-transform lays them out).
fn texture_size(n: usize) -> (usize, usize) {
    let width = ((n as f64).sqrt() / 4.0).ceil() as usize * 4;
    let height = (n as f64 / width as f64 / 4.0).ceil() as usize * 4;
    (width.max(4), height.max(4))
}

/// A store of named files: a zip archive or a directory.
pub(crate) trait Sink {
    fn put(&mut self, name: &str, bytes: &[u8]) -> Result<(), FormatError>;
}

struct ZipSink<W: Write + Seek> {
    zip: zip::ZipWriter<W>,
}

impl<W: Write + Seek> Sink for ZipSink<W> {
    fn put(&mut self, name: &str, bytes: &[u8]) -> Result<(), FormatError> {
        // WebP is already compressed: store, as splat-transform does.
        let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
        self.zip.start_file(name, opts).map_err(zip_io)?;
        self.zip.write_all(bytes)?;
        Ok(())
    }
}

fn zip_io(e: zip::result::ZipError) -> FormatError {
    FormatError::from(std::io::Error::other(e))
}

struct DirSink<'a> {
    dir: &'a Path,
}

impl Sink for DirSink<'_> {
    fn put(&mut self, name: &str, bytes: &[u8]) -> Result<(), FormatError> {
        let path = self.dir.join(name);
        crate::util::atomic::write_bytes_atomically(&path, bytes).map_err(|e| FormatError::io(&path, e))
    }
}

/// Lossless WebP of an RGBA texture through libwebp, with `exact` set: by default libwebp may
/// rewrite the colour of fully transparent texels, and SOG's colour bytes under a zero opacity
/// are still data.
fn webp(rgba: &[u8], width: usize, height: usize) -> Result<Vec<u8>, FormatError> {
    let failed = |why: String| FormatError::WriteUnsupported { path: "<stream>".into(), problem: why };
    if rgba.len() != width * height * 4 || width == 0 || height == 0 {
        return Err(failed(format!("a {width}×{height} texture from {} bytes", rgba.len())));
    }
    let mut config = webp::WebPConfig::new().map_err(|()| failed("libwebp refused its default config".into()))?;
    config.lossless = 1;
    config.exact = 1;
    config.quality = 75.0;
    config.method = 4;
    let encoded = webp::Encoder::from_rgba(rgba, width as u32, height as u32)
        .encode_advanced(&config)
        .map_err(|e| failed(format!("libwebp: {e:?}")))?;
    Ok(encoded.to_vec())
}

/// Encodes `cloud` and hands every file (textures first, `meta.json` last) to `sink`.
fn encode(cloud: &Cloud, opts: &SogWriteOptions, sink: &mut dyn Sink) -> Result<(), FormatError> {
    let n = cloud.len();
    let unsupported = |problem: String| FormatError::WriteUnsupported { path: "<stream>".into(), problem };
    if n == 0 {
        return Err(unsupported("an empty cloud".into()));
    }
    let (w, h) = texture_size(n);
    if w > MAX_SIDE || h > MAX_SIDE {
        return Err(unsupported(format!("{n} Gaussians need {w}×{h} texels; WebP holds at most {MAX_SIDE} a side")));
    }
    let texels = w * h;
    let tex = || vec![0u8; texels * 4];

    // means
    let mut mins = [f64::INFINITY; 3];
    let mut maxs = [f64::NEG_INFINITY; 3];
    for p in &cloud.positions {
        for a in 0..3 {
            let v = log_transform(p[a]);
            mins[a] = mins[a].min(v);
            maxs[a] = maxs[a].max(v);
        }
    }
    let (mut lo, mut hi) = (tex(), tex());
    for (i, p) in cloud.positions.iter().enumerate() {
        for a in 0..3 {
            let range = maxs[a] - mins[a];
            let q = if range > 0.0 {
                (65535.0 * (log_transform(p[a]) - mins[a]) / range).round().clamp(0.0, 65535.0) as u16
            } else {
                0
            };
            lo[i * 4 + a] = (q & 0xff) as u8;
            hi[i * 4 + a] = (q >> 8) as u8;
        }
        lo[i * 4 + 3] = 255;
        hi[i * 4 + 3] = 255;
    }
    sink.put("means_l.webp", &webp(&lo, w, h)?)?;
    sink.put("means_u.webp", &webp(&hi, w, h)?)?;

    // quats
    let mut quats = tex();
    for (i, q) in cloud.rotations.iter().enumerate() {
        let q = crate::formats::normalize_quat(*q);
        let largest = (0..4).fold(0, |m, j| if q[j].abs() > q[m].abs() { j } else { m });
        let s = if q[largest] < 0.0 { -std::f32::consts::SQRT_2 } else { std::f32::consts::SQRT_2 };
        let kept = (0..4).filter(|&j| j != largest);
        for (k, j) in kept.enumerate() {
            quats[i * 4 + k] = (255.0 * (q[j] * s * 0.5 + 0.5)).round().clamp(0.0, 255.0) as u8;
        }
        quats[i * 4 + 3] = 252 + largest as u8;
    }
    sink.put("quats.webp", &webp(&quats, w, h)?)?;

    // scales (log) and sh0 (+ opacity)
    let log_scales: Vec<f32> = cloud.scales.iter().flatten().map(|&s| crate::formats::deactivate_scale(s)).collect();
    let scale_book = quantize::codebook_1d(&log_scales, CODEBOOK, opts.iterations);
    let mut scales = tex();
    for i in 0..n {
        for a in 0..3 {
            scales[i * 4 + a] = quantize::nearest_1d(&scale_book, log_scales[i * 3 + a]);
        }
        scales[i * 4 + 3] = 255;
    }
    sink.put("scales.webp", &webp(&scales, w, h)?)?;
    let dc: Vec<f32> = cloud.sh_dc.iter().flatten().copied().collect();
    let dc_book = quantize::codebook_1d(&dc, CODEBOOK, opts.iterations);
    let mut sh0 = tex();
    for i in 0..n {
        for a in 0..3 {
            sh0[i * 4 + a] = quantize::nearest_1d(&dc_book, dc[i * 3 + a]);
        }
        sh0[i * 4 + 3] = (cloud.opacities[i].clamp(0.0, 1.0) * 255.0).round() as u8;
    }
    sink.put("sh0.webp", &webp(&sh0, w, h)?)?;

    let sh_n = if cloud.sh_degree > 0 { Some(encode_sh_n(cloud, opts, w, h, sink)?) } else { None };
    let meta = Meta {
        version: 2,
        asset: Some(serde_json::json!({ "generator": format!("splatbake {}", env!("CARGO_PKG_VERSION")) })),
        count: n,
        model: None,
        means: Means {
            mins: mins.to_vec(),
            maxs: maxs.to_vec(),
            files: vec!["means_l.webp".into(), "means_u.webp".into()],
        },
        scales: Codebooked { codebook: pad_codebook(scale_book), files: vec!["scales.webp".into()] },
        quats: Files { files: vec!["quats.webp".into()] },
        sh0: Codebooked { codebook: pad_codebook(dc_book), files: vec!["sh0.webp".into()] },
        sh_n,
    };
    sink.put("meta.json", &serde_json::to_vec(&meta).map_err(std::io::Error::other)?)
}

/// Pads a codebook to 256 entries (readers index it with any byte).
fn pad_codebook(mut book: Vec<f32>) -> Vec<f32> {
    let last = book.last().copied().unwrap_or(0.0);
    book.resize(CODEBOOK, last);
    book
}

/// The SH palette (k-means over the rest coefficients) and its two textures.
fn encode_sh_n(
    cloud: &Cloud,
    opts: &SogWriteOptions,
    w: usize,
    h: usize,
    sink: &mut dyn Sink,
) -> Result<ShN, FormatError> {
    let n = cloud.len();
    let coeffs = cloud.sh_rest_per_channel();
    let dim = coeffs * 3;
    // splat-transform's palette size (1024 per 1024 Gaussians, in powers of two), capped.
    let target = (2f64.powf((n as f64 / 1024.0).log2().floor()).min(64.0) * 1024.0) as usize;
    let k = target.clamp(1, opts.max_palette.clamp(1, 65536)).min(n);
    let (centroids, labels) = quantize::kmeans(&cloud.sh_rest, dim, k, opts.iterations);
    let book = quantize::codebook_1d(&centroids, CODEBOOK, opts.iterations);
    let rows = k.div_ceil(64);
    let cw = 64 * coeffs;
    let mut cen = vec![0u8; cw * rows * 4];
    for c in 0..k {
        for j in 0..coeffs {
            let at = ((c / 64) * cw + (c % 64) * coeffs + j) * 4;
            for ch in 0..3 {
                cen[at + ch] = quantize::nearest_1d(&book, centroids[c * dim + j * 3 + ch]);
            }
            cen[at + 3] = 255;
        }
    }
    let mut lab = vec![0u8; w * h * 4];
    for (i, &l) in labels.iter().enumerate() {
        lab[i * 4] = (l & 0xff) as u8;
        lab[i * 4 + 1] = (l >> 8) as u8;
        lab[i * 4 + 3] = 255;
    }
    sink.put("shN_centroids.webp", &webp(&cen, cw, rows)?)?;
    sink.put("shN_labels.webp", &webp(&lab, w, h)?)?;
    Ok(ShN {
        count: k,
        bands: cloud.sh_degree,
        codebook: pad_codebook(book),
        files: vec!["shN_centroids.webp".into(), "shN_labels.webp".into()],
    })
}

/// Writes `cloud` as a zipped `.sog`.
pub fn write_sog<W: Write + Seek>(w: W, cloud: &Cloud, opts: &SogWriteOptions) -> Result<(), FormatError> {
    let mut sink = ZipSink { zip: zip::ZipWriter::new(w) };
    encode(&in_write_order(cloud, opts), opts, &mut sink)?;
    sink.zip.finish().map_err(zip_io)?;
    Ok(())
}

/// Writes `cloud` as `meta.json` at `meta_path` with its WebP textures beside it (each file
/// atomically, `meta.json` last, so a reader never sees a meta without its textures).
pub fn write_sog_dir(meta_path: &Path, cloud: &Cloud, opts: &SogWriteOptions) -> Result<(), FormatError> {
    let dir = meta_path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut sink = DirSink { dir };
    let name = meta_path.file_name().and_then(|n| n.to_str()).unwrap_or("meta.json").to_string();
    struct Renamed<'a, 'b> {
        inner: &'a mut DirSink<'b>,
        meta: String,
    }
    impl Sink for Renamed<'_, '_> {
        fn put(&mut self, name: &str, bytes: &[u8]) -> Result<(), FormatError> {
            self.inner.put(if name == "meta.json" { &self.meta } else { name }, bytes)
        }
    }
    encode(&in_write_order(cloud, opts), opts, &mut Renamed { inner: &mut sink, meta: name })
}

/// True when `bytes` look like a SOG `meta.json` (a JSON object with `means` and `quats`).
pub fn is_sog_meta(bytes: &[u8]) -> bool {
    #[derive(Deserialize)]
    struct Probe {
        means: serde_json::Value,
        quats: serde_json::Value,
    }
    bytes.first() == Some(&b'{')
        && serde_json::from_slice::<Probe>(bytes).is_ok_and(|p| !p.means.is_null() && !p.quats.is_null())
}

/// True when `bytes` start like a zip archive.
pub fn is_zip(bytes: &[u8]) -> bool {
    bytes.starts_with(b"PK\x03\x04")
}

/// A source of named files: a zip archive or the directory of a `meta.json`.
trait Source {
    fn get(&mut self, name: &str) -> Result<Vec<u8>, FormatError>;
}

struct ZipSource<'a> {
    path: &'a Path,
    zip: zip::ZipArchive<std::io::Cursor<&'a [u8]>>,
    len: usize,
}

impl Source for ZipSource<'_> {
    fn get(&mut self, name: &str) -> Result<Vec<u8>, FormatError> {
        let path = self.path;
        let file = self
            .zip
            .by_name(name)
            .map_err(|e| FormatError::invalid(path, format!("zip entry `{name}`"), e.to_string()))?;
        let claimed = file.size() as usize;
        // Deflate expands at most ~1032:1; a stored entry cannot be larger than the archive.
        let bound = if file.compression() == zip::CompressionMethod::Stored {
            self.len
        } else {
            (file.compressed_size() as usize).saturating_mul(1100)
        };
        if claimed > bound {
            return Err(FormatError::invalid(
                path,
                format!("zip entry `{name}`"),
                format!("claims {claimed} bytes, more than its data can hold"),
            ));
        }
        let mut out = Vec::with_capacity(claimed);
        file.take(claimed as u64 + 1)
            .read_to_end(&mut out)
            .map_err(|e| FormatError::invalid(path, format!("zip entry `{name}`"), e.to_string()))?;
        if out.len() != claimed {
            return Err(FormatError::invalid(
                path,
                format!("zip entry `{name}`"),
                format!("holds {} bytes, its header says {claimed}", out.len()),
            ));
        }
        Ok(out)
    }
}

struct DirSource<'a> {
    path: &'a Path,
}

impl Source for DirSource<'_> {
    fn get(&mut self, name: &str) -> Result<Vec<u8>, FormatError> {
        if name.contains('/') || name.contains('\\') || name == ".." {
            return Err(FormatError::invalid(
                self.path,
                "files",
                format!("`{name}`: only files beside meta.json are read"),
            ));
        }
        let file = self.path.parent().unwrap_or(Path::new(".")).join(name);
        std::fs::read(&file)
            .map_err(|e| FormatError::invalid(self.path, "files", format!("cannot read `{}`: {e}", file.display())))
    }
}

/// An RGBA texture and its size.
struct Texture {
    rgba: Vec<u8>,
    width: usize,
    height: usize,
}

fn decode_webp(path: &Path, name: &str, bytes: &[u8]) -> Result<Texture, FormatError> {
    let field = format!("texture `{name}`");
    let bad = |p: String| FormatError::invalid(path, &field, p);
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(bytes), image::ImageFormat::WebP);
    let mut limits = image::Limits::default();
    limits.max_alloc = Some((bytes.len().saturating_mul(WEBP_MAX_RATIO).max(1 << 24)) as u64);
    reader.limits(limits);
    let img = reader.decode().map_err(|e| bad(format!("WebP: {e}")))?;
    let rgba = img.to_rgba8();
    let (width, height) = (rgba.width() as usize, rgba.height() as usize);
    Ok(Texture { rgba: rgba.into_raw(), width, height })
}

fn texture(
    path: &Path,
    src: &mut dyn Source,
    files: &[String],
    k: usize,
    what: &str,
    count: usize,
) -> Result<Texture, FormatError> {
    let name = files
        .get(k)
        .ok_or_else(|| FormatError::invalid(path, format!("{what}.files"), format!("needs {} file(s)", k + 1)))?;
    let t = decode_webp(path, name, &src.get(name)?)?;
    if t.width * t.height < count {
        return Err(FormatError::invalid(
            path,
            format!("texture `{name}`"),
            format!("{}×{} texels for {count} Gaussians", t.width, t.height),
        ));
    }
    Ok(t)
}

fn decode(path: &Path, src: &mut dyn Source) -> Result<Cloud, FormatError> {
    let meta_bytes = src.get("meta.json")?;
    decode_meta(path, &meta_bytes, src)
}

fn decode_meta(path: &Path, meta_bytes: &[u8], src: &mut dyn Source) -> Result<Cloud, FormatError> {
    let bad = |field: &str, p: String| FormatError::invalid(path, field, p);
    let version: serde_json::Value = serde_json::from_slice(meta_bytes).map_err(|e| bad("meta.json", e.to_string()))?;
    match version.get("version").and_then(|v| v.as_u64()) {
        Some(2) => {}
        None => {
            return Err(bad(
                "meta.json version",
                "missing: SOG version 1 (per-channel mins/maxs) is not supported".into(),
            ))
        }
        Some(v) => return Err(bad("meta.json version", format!("{v}; only version 2 is supported"))),
    }
    let meta: Meta = serde_json::from_value(version).map_err(|e| bad("meta.json", e.to_string()))?;
    if let Some(m) = meta.model.as_deref().filter(|m| *m != "default") {
        return Err(bad("meta.json model", format!("`{m}`: only the default 3DGS model is read")));
    }
    if meta.means.mins.len() != 3 || meta.means.maxs.len() != 3 {
        return Err(bad("means", "mins and maxs need three values each".into()));
    }
    let n = meta.count;
    for (what, book) in [("scales.codebook", &meta.scales.codebook), ("sh0.codebook", &meta.sh0.codebook)] {
        if book.is_empty() || book.len() > CODEBOOK {
            return Err(bad(what, format!("{} entries; a codebook has 1..=256", book.len())));
        }
    }
    let degree = meta.sh_n.as_ref().map_or(0, |s| s.bands);
    if degree > 3 {
        return Err(bad("shN.bands", format!("{degree}; SH degrees go to 3")));
    }
    let lo = texture(path, src, &meta.means.files, 0, "means", n)?;
    let hi = texture(path, src, &meta.means.files, 1, "means", n)?;
    let quats = texture(path, src, &meta.quats.files, 0, "quats", n)?;
    let scales = texture(path, src, &meta.scales.files, 0, "scales", n)?;
    let sh0 = texture(path, src, &meta.sh0.files, 0, "sh0", n)?;
    let mut c = Cloud::with_capacity(n, degree);
    let lookup = |book: &[f32], what: &str, i: usize, b: u8| {
        book.get(b as usize)
            .copied()
            .ok_or_else(|| bad(what, format!("Gaussian {i} indexes entry {b} of {}", book.len())))
    };
    for i in 0..n {
        let t = i * 4;
        let mut p = [0f32; 3];
        for a in 0..3 {
            let q = u16::from(lo.rgba[t + a]) | (u16::from(hi.rgba[t + a]) << 8);
            let (mn, mx) = (meta.means.mins[a], meta.means.maxs[a]);
            let range = if mx - mn == 0.0 { 1.0 } else { mx - mn };
            p[a] = inv_log_transform(mn + range * (q as f64 / 65535.0));
        }
        c.positions.push(p);
        let tag = quats.rgba[t + 3];
        if !(252..=255).contains(&tag) {
            return Err(bad("quats.webp", format!("Gaussian {i}: alpha {tag} is no smallest-three tag (252..=255)")));
        }
        let largest = (tag - 252) as usize;
        let mut q = [0f32; 4];
        let mut sum = 0.0;
        for (k, j) in (0..4).filter(|&j| j != largest).enumerate() {
            let v = (quats.rgba[t + k] as f32 / 255.0 * 2.0 - 1.0) / std::f32::consts::SQRT_2;
            q[j] = v;
            sum += v * v;
        }
        q[largest] = (1.0 - sum).max(0.0).sqrt();
        c.rotations.push(crate::formats::normalize_quat(q));
        let mut s = [0f32; 3];
        for a in 0..3 {
            s[a] = crate::formats::activate_scale(lookup(
                &meta.scales.codebook,
                "scales.codebook",
                i,
                scales.rgba[t + a],
            )?);
        }
        c.scales.push(s);
        let mut dc = [0f32; 3];
        for a in 0..3 {
            dc[a] = lookup(&meta.sh0.codebook, "sh0.codebook", i, sh0.rgba[t + a])?;
        }
        c.sh_dc.push(dc);
        c.opacities.push(sh0.rgba[t + 3] as f32 / 255.0);
        c.material_ids.push(0);
        c.interior.push(false);
    }
    if let Some(sh_n) = meta.sh_n.as_ref().filter(|s| s.bands > 0) {
        decode_sh_n(path, src, sh_n, &mut c)?;
    }
    Ok(c)
}

fn decode_sh_n(path: &Path, src: &mut dyn Source, sh_n: &ShN, c: &mut Cloud) -> Result<(), FormatError> {
    let bad = |field: &str, p: String| FormatError::invalid(path, field, p);
    let n = c.len();
    let coeffs = c.sh_rest_per_channel();
    if sh_n.codebook.is_empty() || sh_n.codebook.len() > CODEBOOK {
        return Err(bad("shN.codebook", format!("{} entries; a codebook has 1..=256", sh_n.codebook.len())));
    }
    let cen = texture(path, src, &sh_n.files, 0, "shN", 0)?;
    let lab = texture(path, src, &sh_n.files, 1, "shN", n)?;
    if cen.width != 64 * coeffs {
        return Err(bad(
            "shN centroids",
            format!("{} texels wide; {} bands need {}", cen.width, sh_n.bands, 64 * coeffs),
        ));
    }
    if sh_n.count > cen.height * 64 {
        return Err(bad(
            "shN.count",
            format!("{} palette entries, the centroid texture holds {}", sh_n.count, cen.height * 64),
        ));
    }
    c.sh_rest.reserve(n * coeffs * 3);
    for i in 0..n {
        let label = usize::from(lab.rgba[i * 4]) | (usize::from(lab.rgba[i * 4 + 1]) << 8);
        if label >= sh_n.count {
            return Err(bad(
                "shN_labels",
                format!("Gaussian {i}: label {label} is past the {}-entry palette", sh_n.count),
            ));
        }
        for j in 0..coeffs {
            let at = ((label / 64) * cen.width + (label % 64) * coeffs + j) * 4;
            for ch in 0..3 {
                let b = cen.rgba[at + ch] as usize;
                let v = sh_n
                    .codebook
                    .get(b)
                    .copied()
                    .ok_or_else(|| bad("shN.codebook", format!("index {b} of {}", sh_n.codebook.len())))?;
                c.sh_rest.push(v);
            }
        }
    }
    Ok(())
}

/// Reads a `.sog` archive (zip bytes) or a `meta.json` (its bytes; textures beside `path`).
pub fn read_sog_bytes(path: &Path, bytes: &[u8]) -> Result<Cloud, FormatError> {
    if is_zip(bytes) {
        let zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
            .map_err(|e| FormatError::invalid(path, "zip archive", e.to_string()))?;
        let mut src = ZipSource { path, zip, len: bytes.len() };
        return decode(path, &mut src);
    }
    decode_meta(path, bytes, &mut DirSource { path })
}

#[cfg(test)]
mod tests;
