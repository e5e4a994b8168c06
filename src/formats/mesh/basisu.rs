//! KTX2 textures of `KHR_texture_basisu` (Basis Universal: ETC1S under BasisLZ, or UASTC, raw or
//! Zstandard-supercompressed), transcoded to RGBA8 by Binomial's reference transcoder.
//!
//! The `ktx2` crate parses the container (every section checked against the file). The
//! `basis-universal` crate wraps only the transcoder of `.basis` files, which holds the same
//! ETC1S and UASTC payloads under another header, so level 0 is re-framed as a one-image
//! `.basis` file (header, slice descriptions, the BasisLZ codebooks and tables, the slices) and
//! transcoded with `transcode_image_level`. Only what a base-colour texture can be is read: one
//! 2D image (no array layers, faces or depth); mip levels past 0 are not needed.

use basis_universal::{TranscodeParameters, Transcoder, TranscoderTextureFormat};
use ktx2::{ColorModel, SupercompressionScheme, TransferFunction};

use super::texture::{Texture, Wrap, MAX_TEXTURE_SIZE};

/// Largest side read (the RGBA8 image transcoded to is allocated from it, and BasisLZ can
/// code a flat image in a few bytes, so the header's size is capped, not only checked).
pub const MAX_KTX2_SIDE: u32 = 8192;

/// `basis_file_header` (77 bytes, packed) and `basis_slice_desc` (23 bytes, packed) of
/// basisu's `basisu_file_headers.h`, file version 0x13.
const BASIS_HEADER_LEN: usize = 77;
const BASIS_SLICE_LEN: usize = 23;
const BASIS_VERSION: u16 = 0x13;
const BASIS_FLAG_ETC1S: u16 = 1;
const BASIS_FLAG_ALPHA_SLICES: u16 = 4;
const BASIS_FLAG_SRGB: u16 = 16;
const SLICE_FLAG_ALPHA: u8 = 1;
/// UASTC DFD channel ids with alpha (KHR_DF_CHANNEL_UASTC_RGBA, _RRRG).
const UASTC_ALPHA_CHANNELS: [u8; 2] = [3, 5];

/// A transcoded KTX2 image: RGBA8, row 0 at the top, and whether its colour channels are
/// sRGB-encoded (the DFD's transfer function).
#[derive(Debug)]
pub struct Rgba8 {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
    pub srgb: bool,
}

/// basisu's CRC-16 (`basist::crc16`), over which the `.basis` header is checked.
fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = !0;
    for &b in bytes {
        let q = (b as u16) ^ (crc >> 8);
        let k = (q >> 4) ^ q;
        crc = (((crc << 8) ^ k) ^ (k << 5)) ^ (k << 12);
    }
    !crc
}

/// Appends the low `bytes` (at most 8) bytes of `value`, little endian (basisu's `packed_uint`).
fn put(out: &mut Vec<u8>, value: u64, bytes: usize) {
    out.extend_from_slice(&value.to_le_bytes()[..bytes.min(8)]);
}

/// One slice of the `.basis` file: its flags and bytes.
#[derive(Debug)]
struct Slice<'a> {
    flags: u8,
    data: &'a [u8],
}

/// BasisLZ codebooks and Huffman tables (empty for UASTC).
#[derive(Default, Debug)]
struct Codebooks<'a> {
    endpoints: (u16, &'a [u8]),
    selectors: (u16, &'a [u8]),
    tables: &'a [u8],
}

/// A one-image `.basis` file: header, slice descriptions, codebooks, tables, slices.
fn basis_file(etc1s: bool, srgb: bool, w: u32, h: u32, slices: &[Slice], books: &Codebooks) -> Vec<u8> {
    let descs = BASIS_HEADER_LEN + BASIS_SLICE_LEN * slices.len();
    let ep_ofs = descs;
    let sel_ofs = ep_ofs + books.endpoints.1.len();
    let tab_ofs = sel_ofs + books.selectors.1.len();
    let mut at = tab_ofs + books.tables.len();
    let mut body = Vec::new();
    for s in slices {
        put(&mut body, 0, 3); // image index
        put(&mut body, 0, 1); // level index
        put(&mut body, s.flags as u64, 1);
        put(&mut body, w as u64, 2);
        put(&mut body, h as u64, 2);
        put(&mut body, w.div_ceil(4) as u64, 2);
        put(&mut body, h.div_ceil(4) as u64, 2);
        put(&mut body, at as u64, 4);
        put(&mut body, s.data.len() as u64, 4);
        put(&mut body, crc16(s.data) as u64, 2);
        at += s.data.len();
    }
    body.extend_from_slice(books.endpoints.1);
    body.extend_from_slice(books.selectors.1);
    body.extend_from_slice(books.tables);
    for s in slices {
        body.extend_from_slice(s.data);
    }
    let alpha = slices.iter().any(|s| s.flags & SLICE_FLAG_ALPHA != 0);
    let flags = if etc1s { BASIS_FLAG_ETC1S } else { 0 }
        | if alpha { BASIS_FLAG_ALPHA_SLICES } else { 0 }
        | if srgb { BASIS_FLAG_SRGB } else { 0 };
    let mut tail = Vec::with_capacity(BASIS_HEADER_LEN);
    put(&mut tail, body.len() as u64, 4); // data size
    put(&mut tail, crc16(&body) as u64, 2); // data crc16
    put(&mut tail, slices.len() as u64, 3);
    put(&mut tail, 1, 3); // images
    put(&mut tail, if etc1s { 0 } else { 1 }, 1); // cETC1S / cUASTC4x4
    put(&mut tail, flags as u64, 2);
    put(&mut tail, 0, 1); // cBASISTexType2D
    put(&mut tail, 0, 3); // us per frame
    for _reserved_userdata0_userdata1 in 0..3 {
        put(&mut tail, 0, 4);
    }
    put(&mut tail, books.endpoints.0 as u64, 2);
    put(&mut tail, if books.endpoints.1.is_empty() { 0 } else { ep_ofs as u64 }, 4);
    put(&mut tail, books.endpoints.1.len() as u64, 3);
    put(&mut tail, books.selectors.0 as u64, 2);
    put(&mut tail, if books.selectors.1.is_empty() { 0 } else { sel_ofs as u64 }, 4);
    put(&mut tail, books.selectors.1.len() as u64, 3);
    put(&mut tail, if books.tables.is_empty() { 0 } else { tab_ofs as u64 }, 4);
    put(&mut tail, books.tables.len() as u64, 4);
    put(&mut tail, BASIS_HEADER_LEN as u64, 4); // slice descriptions follow the header
    put(&mut tail, 0, 8); // extended data
    let mut out = Vec::with_capacity(BASIS_HEADER_LEN + body.len());
    put(&mut out, u64::from(u16::from_le_bytes([b's', b'B'])), 2);
    put(&mut out, BASIS_VERSION as u64, 2);
    put(&mut out, BASIS_HEADER_LEN as u64, 2);
    put(&mut out, crc16(&tail) as u64, 2);
    out.extend_from_slice(&tail);
    out.extend_from_slice(&body);
    out
}

fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

/// Level 0's ETC1S slices and the codebooks from the BasisLZ global data (KTX 2.0 §10.1:
/// counts and lengths, one image description, then endpoints, selectors, tables, extended),
/// every range checked against what is there.
fn etc1s_parts<'a>(sgd: &'a [u8], level: &'a [u8]) -> Result<(Vec<Slice<'a>>, Codebooks<'a>), String> {
    const FIXED: usize = 20;
    const IMAGE_DESC: usize = 20;
    if sgd.len() < FIXED + IMAGE_DESC {
        return Err(format!(
            "BasisLZ global data is {} bytes, shorter than one image's {}",
            sgd.len(),
            FIXED + IMAGE_DESC
        ));
    }
    let endpoints = u16::from_le_bytes([sgd[0], sgd[1]]);
    let selectors = u16::from_le_bytes([sgd[2], sgd[3]]);
    let lens = [u32_at(sgd, 4), u32_at(sgd, 8), u32_at(sgd, 12), u32_at(sgd, 16)].map(|v| v as usize);
    // The image descriptions come first; level 0's image is the first one.
    let images_end = sgd.len() - lens.iter().sum::<usize>().min(sgd.len());
    if lens.iter().try_fold(0usize, |a, &l| a.checked_add(l)).is_none_or(|t| t + FIXED + IMAGE_DESC > sgd.len()) {
        return Err(format!(
            "BasisLZ global data claims {lens:?} bytes of codebooks, more than its {} bytes",
            sgd.len()
        ));
    }
    let mut at = images_end;
    let mut take = |len: usize| {
        let s = &sgd[at..at + len];
        at += len;
        s
    };
    let books = Codebooks {
        endpoints: (endpoints, take(lens[0])),
        selectors: (selectors, take(lens[1])),
        tables: take(lens[2]),
    };
    let d = FIXED;
    let slice = |ofs: u32, len: u32| -> Result<&'a [u8], String> {
        let (ofs, len) = (ofs as usize, len as usize);
        level
            .get(ofs..ofs.checked_add(len).ok_or("slice range overflows")?)
            .ok_or_else(|| format!("ETC1S slice {ofs}..+{len} lies outside level 0's {} bytes", level.len()))
    };
    let mut slices = vec![Slice { flags: 0, data: slice(u32_at(sgd, d + 4), u32_at(sgd, d + 8))? }];
    if u32_at(sgd, d + 16) > 0 {
        slices.push(Slice { flags: SLICE_FLAG_ALPHA, data: slice(u32_at(sgd, d + 12), u32_at(sgd, d + 16))? });
    }
    Ok((slices, books))
}

/// Decodes a KTX2 Basis Universal texture (ETC1S or UASTC) to RGBA8. Errors say what in the
/// container is wrong or unsupported.
pub fn decode_ktx2(bytes: &[u8]) -> Result<Rgba8, String> {
    let reader = ktx2::Reader::new(bytes).map_err(|e| format!("KTX2 container: {e}"))?;
    let h = reader.header();
    if h.format.is_some() {
        return Err(format!("KTX2 vkFormat {:?}: KHR_texture_basisu needs VK_FORMAT_UNDEFINED (Basis)", h.format));
    }
    if h.pixel_depth > 1 || h.layer_count > 1 || h.face_count != 1 {
        return Err(format!(
            "KTX2 {}×{}×{} with {} layers and {} faces: a glTF texture is one 2D image",
            h.pixel_width, h.pixel_height, h.pixel_depth, h.layer_count, h.face_count
        ));
    }
    let (w, ht) = (h.pixel_width, h.pixel_height);
    if w == 0 || ht == 0 || w > MAX_KTX2_SIDE || ht > MAX_KTX2_SIDE {
        return Err(format!("KTX2 size {w}×{ht}: sides of 1..={MAX_KTX2_SIDE} pixels are read"));
    }
    let dfd = reader.basic_dfd().ok_or("KTX2 has no basic data format descriptor")?;
    let srgb = dfd.transfer_function == Some(TransferFunction::SRGB);
    let level = reader.levels().next().ok_or("KTX2 has no mip level")?;
    let blocks = w.div_ceil(4) as usize * ht.div_ceil(4) as usize;
    let basis = match (dfd.color_model, h.supercompression_scheme) {
        (Some(ColorModel::ETC1S), Some(SupercompressionScheme::BasisLZ)) => {
            let (slices, books) = etc1s_parts(reader.supercompression_global_data(), level.data)?;
            basis_file(true, srgb, w, ht, &slices, &books)
        }
        (Some(ColorModel::UASTC), scheme) => {
            let need = blocks * 16;
            let raw = match scheme {
                None => std::borrow::Cow::Borrowed(level.data),
                Some(SupercompressionScheme::Zstandard) => {
                    // The declared length is checked against the block count before decoding.
                    if level.uncompressed_byte_length != need as u64 {
                        return Err(format!(
                            "KTX2 level 0 declares {} uncompressed bytes, {w}×{ht} UASTC needs {need}",
                            level.uncompressed_byte_length
                        ));
                    }
                    std::borrow::Cow::Owned(
                        zstd::bulk::decompress(level.data, need).map_err(|e| format!("KTX2 level 0 zstd: {e}"))?,
                    )
                }
                Some(other) => return Err(format!("KTX2 UASTC supercompression {other:?} is not supported")),
            };
            if raw.len() != need {
                return Err(format!("KTX2 level 0 is {} bytes, {w}×{ht} UASTC needs {need}", raw.len()));
            }
            let alpha = dfd.sample_information.first().is_some_and(|s| UASTC_ALPHA_CHANNELS.contains(&s.channel_type));
            let slice = Slice { flags: if alpha { SLICE_FLAG_ALPHA } else { 0 }, data: &raw };
            basis_file(false, srgb, w, ht, &[slice], &Codebooks::default())
        }
        (model, scheme) => {
            return Err(format!(
                "KTX2 colour model {model:?} with supercompression {scheme:?}: KHR_texture_basisu is ETC1S/BasisLZ or UASTC"
            ))
        }
    };
    if basis.len() > u32::MAX as usize {
        return Err(format!("KTX2 level 0 is {} bytes; the Basis transcoder takes at most 4 GiB", basis.len()));
    }
    let mut transcoder = Transcoder::new();
    transcoder.prepare_transcoding(&basis).map_err(|_| "Basis transcoder refused the KTX2 payload".to_string())?;
    let rgba = transcoder
        .transcode_image_level(&basis, TranscoderTextureFormat::RGBA32, TranscodeParameters::default())
        .map_err(|e| format!("Basis transcoder: {e:?} (corrupt KTX2 payload)"))?;
    transcoder.end_transcoding();
    if rgba.len() != w as usize * ht as usize * 4 {
        return Err(format!("Basis transcoder returned {} bytes for {w}×{ht} RGBA", rgba.len()));
    }
    Ok(Rgba8 { width: w, height: ht, rgba, srgb })
}

/// A KTX2 base-colour texture as a [`Texture`]: sRGB-encoded channels decoded to linear (linear
/// ones taken as they are), downsampled past [`MAX_TEXTURE_SIZE`] like PNG/JPEG; `true` when it was.
pub fn decode_texture(bytes: &[u8], wrap: [Wrap; 2]) -> Result<(Texture, bool), String> {
    let img = decode_ktx2(bytes)?;
    let mut buf = image::RgbaImage::from_raw(img.width, img.height, img.rgba)
        .ok_or_else(|| "transcoded image has the wrong size".to_string())?;
    let big = img.width > MAX_TEXTURE_SIZE || img.height > MAX_TEXTURE_SIZE;
    if big {
        let (w, h) = (img.width.min(MAX_TEXTURE_SIZE), img.height.min(MAX_TEXTURE_SIZE));
        buf = image::imageops::resize(&buf, w, h, image::imageops::FilterType::Triangle);
    }
    let (w, h) = buf.dimensions();
    let tex = if img.srgb {
        Texture::from_srgba8(w, h, buf.as_raw(), wrap)
    } else {
        let texels = buf.pixels().map(|p| p.0.map(|v| v as f32 / 255.0)).collect();
        Texture { width: w, height: h, texels, wrap }
    };
    Ok((tex, big))
}

/// True when `bytes` start with the KTX 2.0 identifier.
pub fn is_ktx2(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0xAB, b'K', b'T', b'X', b' ', b'2', b'0', 0xBB, b'\r', b'\n', 0x1A, b'\n'])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// BasisLZ global data for one image: the counts and lengths, the image description, then
    /// the codebooks and tables (`books` bytes of each).
    fn sgd(books: [u32; 4], rgb: (u32, u32), alpha: (u32, u32), actual: usize) -> Vec<u8> {
        let mut v = Vec::new();
        v.extend_from_slice(&3u16.to_le_bytes());
        v.extend_from_slice(&5u16.to_le_bytes());
        for b in books {
            v.extend_from_slice(&b.to_le_bytes());
        }
        for x in [0, rgb.0, rgb.1, alpha.0, alpha.1] {
            v.extend_from_slice(&x.to_le_bytes());
        }
        v.extend((0..actual).map(|i| i as u8));
        v
    }

    #[test]
    fn basislz_global_data_is_split_and_every_range_checked() {
        let level = vec![7u8; 100];
        let global = sgd([2, 3, 4, 0], (10, 20), (40, 30), 9);
        let (slices, books) = etc1s_parts(&global, &level).unwrap();
        assert_eq!((books.endpoints.0, books.endpoints.1), (3, &[0u8, 1][..]));
        assert_eq!((books.selectors.0, books.selectors.1), (5, &[2u8, 3, 4][..]));
        assert_eq!(books.tables, &[5u8, 6, 7, 8][..]);
        assert_eq!(slices.len(), 2);
        assert_eq!((slices[0].flags, slices[0].data.len()), (0, 20));
        assert_eq!((slices[1].flags, slices[1].data.len()), (SLICE_FLAG_ALPHA, 30));
        // Codebooks longer than the data, a slice past level 0, a truncated header.
        assert!(etc1s_parts(&sgd([2, 3, 4000, 0], (10, 20), (0, 0), 9), &level).unwrap_err().contains("codebooks"));
        assert!(etc1s_parts(&sgd([0; 4], (90, 20), (0, 0), 0), &level).unwrap_err().contains("outside level 0"));
        assert!(etc1s_parts(&sgd([0; 4], (u32::MAX, 20), (0, 0), 0), &level).is_err());
        assert!(etc1s_parts(&[0u8; 12], &level).unwrap_err().contains("shorter"));
    }

    #[test]
    fn bad_containers_are_refused_with_a_reason() {
        assert!(decode_ktx2(b"not a ktx2").unwrap_err().contains("KTX2 container"));
        assert!(!is_ktx2(b"\x89PNG\r\n\x1a\n"));
    }
}
