//! Cryptomatte IDs and header metadata (Cryptomatte specification 1.1.0, Psyop): IDs are
//! MurmurHash3_x86_32 (seed 0) of a name, stored as float bits with the exponent clamped to
//! [1, 254]; each type (`CryptoObject`, `CryptoMaterial`) has ranked `{type}NN.R/G/B/A` pairs
//! (ID, coverage, ID, coverage) and `cryptomatte/<key>/{name,hash,conversion,manifest}` header
//! attributes, the key being the first 7 hex digits of the type name's hash.
//!
//! MurmurHash3 is small and no maintained crate was already in the dependency tree, so it is
//! written here and checked against the reference implementation's published values.

/// MurmurHash3_x86_32 (Austin Appleby's reference algorithm).
pub fn murmur3_32(data: &[u8], seed: u32) -> u32 {
    const C1: u32 = 0xcc9e_2d51;
    const C2: u32 = 0x1b87_3593;
    let mut h = seed;
    let mut blocks = data.chunks_exact(4);
    for b in &mut blocks {
        let mut k = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        k = k.wrapping_mul(C1).rotate_left(15).wrapping_mul(C2);
        h ^= k;
        h = h.rotate_left(13).wrapping_mul(5).wrapping_add(0xe654_6b64);
    }
    let tail = blocks.remainder();
    if !tail.is_empty() {
        let mut k = 0u32;
        for (i, &byte) in tail.iter().enumerate() {
            k |= (byte as u32) << (8 * i);
        }
        h ^= k.wrapping_mul(C1).rotate_left(15).wrapping_mul(C2);
    }
    h ^= data.len() as u32;
    h ^= h >> 16;
    h = h.wrapping_mul(0x85eb_ca6b);
    h ^= h >> 13;
    h = h.wrapping_mul(0xc2b2_ae35);
    h ^ (h >> 16)
}

/// The spec's `uint32_to_float32` conversion: the hash's bits with the exponent clamped to
/// [1, 254], so no ID is a denormal, an infinity or a NaN.
pub fn hash_to_float(hash: u32) -> f32 {
    let exponent = ((hash >> 23) & 0xff).clamp(1, 254);
    f32::from_bits((hash & 0x807f_ffff) | (exponent << 23))
}

/// The float ID of a name.
pub fn id_of(name: &str) -> f32 {
    hash_to_float(murmur3_32(name.as_bytes(), 0))
}

/// Header attributes of one Cryptomatte type: `(key, value)` pairs with the manifest (name →
/// 8 hex digits of the float ID's bits) as JSON.
pub fn metadata(type_name: &str, names: &[String]) -> Vec<(String, String)> {
    let key = &format!("{:08x}", murmur3_32(type_name.as_bytes(), 0))[..7];
    let manifest: serde_json::Map<String, serde_json::Value> =
        names.iter().map(|n| (n.clone(), format!("{:08x}", id_of(n).to_bits()).into())).collect();
    let prefix = format!("cryptomatte/{key}");
    vec![
        (format!("{prefix}/name"), type_name.to_string()),
        (format!("{prefix}/hash"), "MurmurHash3_32".to_string()),
        (format!("{prefix}/conversion"), "uint32_to_float32".to_string()),
        (format!("{prefix}/manifest"), serde_json::Value::Object(manifest).to_string()),
    ]
}

/// Ranks kept per pixel (the spec's suggested default: three numbered layers).
pub const RANKS: usize = 6;

/// Channel names of one type's ranked layers: `{type}00.R`, `.G`, `.B`, `.A`, `{type}01.R`, …
pub fn channel_names(type_name: &str) -> Vec<String> {
    (0..RANKS / 2).flat_map(|layer| ["R", "G", "B", "A"].map(|c| format!("{type_name}{layer:02}.{c}"))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn murmur3_matches_reference_values() {
        assert_eq!(murmur3_32(b"", 0), 0);
        assert_eq!(murmur3_32(b"", 1), 0x514e_28b7);
        assert_eq!(murmur3_32(b"hello", 0), 0x248b_fa47);
        assert_eq!(murmur3_32(b"Hello, world!", 0), 0xc036_3e43);
        assert_eq!(murmur3_32(b"The quick brown fox jumps over the lazy dog", 0), 0x2e4f_f723);
    }

    #[test]
    fn ids_match_the_specification_example_manifest() {
        // The spec's example manifest: {"bunny":"13851a76", "default":"42c9679f"}.
        assert_eq!(format!("{:08x}", id_of("bunny").to_bits()), "13851a76");
        assert_eq!(format!("{:08x}", id_of("default").to_bits()), "42c9679f");
        for name in ["a", "bunny", "x", "watermelon"] {
            assert!(id_of(name).is_finite() && id_of(name).is_normal());
        }
    }

    #[test]
    fn metadata_keys_and_channels() {
        let m = metadata("CryptoObject", &["bunny".into()]);
        assert!(m[0].0.starts_with("cryptomatte/") && m[0].0.ends_with("/name") && m[0].0.len() == 12 + 7 + 5);
        assert!(m[3].1.contains("\"bunny\":\"13851a76\""));
        assert_eq!(channel_names("CryptoObject")[5], "CryptoObject01.G");
    }
}
