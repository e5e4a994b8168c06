//! A small native OpenVDB (file format 224, library 10.0 layout) writer for sparse float and
//! vec3s grids with the standard 5-4-3 tree, zlib-compressed node buffers and grid offsets, so
//! that OpenVDB's reader can seek to each grid. No system library is needed.
//!
//! What it writes, in order (see OpenVDB's `io/Archive.cc`, `tree/RootNode.h`,
//! `tree/InternalNode.h`, `tree/LeafNode.h`, `io/Compression.h`):
//! header (magic, file version, library version, has-offsets flag, 36-char UUID), empty file
//! metadata, grid count, then per grid: descriptor (name, type, instance parent, three stream
//! offsets), compression flags (`COMPRESS_ZIP`), grid metadata, transform
//! (`UniformScaleTranslateMap`), topology (root background, tiles, children; internal nodes'
//! masks and values; leaves' value masks), then leaf buffers (mask + values).
//! Every value array is written as "all values" (`NO_MASK_AND_ALL_VALS`) and zlib-compressed
//! when that is smaller, which every OpenVDB reader accepts.

use std::collections::BTreeMap;
use std::io::Write;

use flate2::write::ZlibEncoder;

const MAGIC: i64 = 0x5644_4220;
const FILE_VERSION: u32 = 224;
const COMPRESS_ZIP: u32 = 0x1;
const NO_MASK_AND_ALL_VALS: u8 = 6;

/// A voxel value type the writer can store.
pub trait VoxelValue: Copy + Default + PartialEq + Send + Sync {
    /// OpenVDB's value type name in the grid type (`float`, `vec3s`).
    const TYPE_NAME: &'static str;
    fn write_le(&self, out: &mut Vec<u8>);
}

impl VoxelValue for f32 {
    const TYPE_NAME: &'static str = "float";
    fn write_le(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

impl VoxelValue for [f32; 3] {
    const TYPE_NAME: &'static str = "vec3s";
    fn write_le(&self, out: &mut Vec<u8>) {
        for v in self {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// An 8³ leaf: values plus the active mask (bit `x << 6 | y << 3 | z`).
#[derive(Clone)]
pub struct Leaf<T> {
    pub values: Vec<T>,
    pub mask: [u64; 8],
}

/// A sparse grid: leaves keyed by their origin (multiples of 8, in index space).
pub struct Grid<T: VoxelValue> {
    pub name: String,
    /// OpenVDB grid class metadata (`fog volume`, `unknown`).
    pub class: &'static str,
    /// `vector_type` metadata for vector grids (e.g. `contravariant relative` for velocity).
    pub vector_type: Option<&'static str>,
    pub voxel_size: f64,
    pub background: T,
    pub leaves: BTreeMap<[i32; 3], Leaf<T>>,
}

impl<T: VoxelValue> Grid<T> {
    pub fn new(name: &str, class: &'static str, voxel_size: f64) -> Self {
        Self {
            name: name.into(),
            class,
            vector_type: None,
            voxel_size,
            background: T::default(),
            leaves: BTreeMap::new(),
        }
    }

    fn leaf_slot(ijk: [i32; 3]) -> ([i32; 3], usize) {
        let origin = [ijk[0] & !7, ijk[1] & !7, ijk[2] & !7];
        let n = (((ijk[0] & 7) << 6) | ((ijk[1] & 7) << 3) | (ijk[2] & 7)) as usize;
        (origin, n)
    }

    /// Mutable access to voxel `ijk`, activating it (initialised to the background).
    pub fn voxel_mut(&mut self, ijk: [i32; 3]) -> &mut T {
        let (origin, n) = Self::leaf_slot(ijk);
        let background = self.background;
        let leaf = self.leaves.entry(origin).or_insert_with(|| Leaf { values: vec![background; 512], mask: [0; 8] });
        leaf.mask[n >> 6] |= 1 << (n & 63);
        &mut leaf.values[n]
    }

    pub fn get(&self, ijk: [i32; 3]) -> Option<T> {
        let (origin, n) = Self::leaf_slot(ijk);
        let leaf = self.leaves.get(&origin)?;
        (leaf.mask[n >> 6] >> (n & 63) & 1 == 1).then(|| leaf.values[n])
    }

    pub fn active_voxel_count(&self) -> u64 {
        self.leaves.values().map(|l| l.mask.iter().map(|w| w.count_ones() as u64).sum::<u64>()).sum()
    }
}

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_i32(out: &mut Vec<u8>, v: i32) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn put_string(out: &mut Vec<u8>, s: &str) {
    put_u32(out, s.len() as u32);
    out.extend_from_slice(s.as_bytes());
}
fn put_vec3d(out: &mut Vec<u8>, v: [f64; 3]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}
fn put_mask(out: &mut Vec<u8>, words: &[u64]) {
    for w in words {
        out.extend_from_slice(&w.to_le_bytes());
    }
}

/// `io::writeCompressedValues` with `NO_MASK_AND_ALL_VALS` and `COMPRESS_ZIP`.
fn put_values<T: VoxelValue>(out: &mut Vec<u8>, values: impl Iterator<Item = T>) -> std::io::Result<()> {
    out.push(NO_MASK_AND_ALL_VALS);
    let mut raw = Vec::new();
    for v in values {
        v.write_le(&mut raw);
    }
    let mut z = ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(&raw)?;
    let zipped = z.finish()?;
    if zipped.len() < raw.len() {
        out.extend_from_slice(&(zipped.len() as i64).to_le_bytes());
        out.extend_from_slice(&zipped);
    } else {
        out.extend_from_slice(&(-(raw.len() as i64)).to_le_bytes());
        out.extend_from_slice(&raw);
    }
    Ok(())
}

/// Bit index of a child inside an internal node of `log2` children per axis whose children
/// span `child_span` voxels.
fn child_index(origin: [i32; 3], node_origin: [i32; 3], log2: u32, child_span: i32) -> usize {
    let i = ((origin[0] - node_origin[0]) / child_span) as usize;
    let j = ((origin[1] - node_origin[1]) / child_span) as usize;
    let k = ((origin[2] - node_origin[2]) / child_span) as usize;
    (i << (2 * log2)) | (j << log2) | k
}

fn floor_to(v: [i32; 3], span: i32) -> [i32; 3] {
    [v[0].div_euclid(span) * span, v[1].div_euclid(span) * span, v[2].div_euclid(span) * span]
}

/// The tree above the leaves: root children (4096³ nodes of 32³) holding 128³ nodes of 16³.
type Level1 = BTreeMap<[i32; 3], Vec<[i32; 3]>>;
fn tree_layout<T>(leaves: &BTreeMap<[i32; 3], Leaf<T>>) -> BTreeMap<[i32; 3], Level1> {
    let mut roots: BTreeMap<[i32; 3], Level1> = BTreeMap::new();
    for origin in leaves.keys() {
        let n1 = floor_to(*origin, 128);
        let n2 = floor_to(*origin, 4096);
        roots.entry(n2).or_default().entry(n1).or_default().push(*origin);
    }
    roots
}

/// An internal node of `log2` children per axis: child mask, an empty tile mask and its
/// (background) values, `zeros` being those values already encoded by [`put_values`] (the same
/// for every node of a level, so compressed once per grid).
fn internal_topology(
    out: &mut Vec<u8>,
    node_origin: [i32; 3],
    log2: u32,
    child_span: i32,
    children: &[[i32; 3]],
    zeros: &[u8],
) {
    let count = 1usize << (3 * log2);
    let mut child_mask = vec![0u64; count / 64];
    for c in children {
        let n = child_index(*c, node_origin, log2, child_span);
        child_mask[n >> 6] |= 1 << (n & 63);
    }
    put_mask(out, &child_mask);
    put_mask(out, &vec![0u64; count / 64]); // no active tiles
    out.extend_from_slice(zeros);
}

/// [`put_values`] of `count` default values.
fn encoded_zeros<T: VoxelValue>(count: usize) -> std::io::Result<Vec<u8>> {
    let mut out = Vec::new();
    put_values(&mut out, std::iter::repeat_n(T::default(), count))?;
    Ok(out)
}

fn write_grid<T: VoxelValue>(out: &mut Vec<u8>, grid: &Grid<T>) -> std::io::Result<()> {
    put_string(out, &grid.name);
    put_string(out, &format!("Tree_{}_5_4_3", T::TYPE_NAME));
    put_string(out, ""); // instance parent
    let offsets_at = out.len();
    out.extend_from_slice(&[0u8; 24]);
    let grid_pos = out.len();
    put_u32(out, COMPRESS_ZIP);

    // Grid metadata.
    let mut meta: Vec<(&str, &str, Vec<u8>)> =
        vec![("class", "string", grid.class.as_bytes().to_vec()), ("is_saved_as_half_float", "bool", vec![0])];
    // Readers take the grid's name from this metadata item, not from the descriptor.
    meta.push(("name", "string", grid.name.as_bytes().to_vec()));
    if let Some(vt) = grid.vector_type {
        meta.push(("vector_type", "string", vt.as_bytes().to_vec()));
    }
    put_u32(out, meta.len() as u32);
    for (name, ty, value) in &meta {
        put_string(out, name);
        put_string(out, ty);
        put_u32(out, value.len() as u32);
        out.extend_from_slice(value);
    }

    // Transform: index (i, j, k) → world voxel_size * (i, j, k) (voxel centres at integer indices).
    put_string(out, "UniformScaleTranslateMap");
    let h = grid.voxel_size;
    put_vec3d(out, [0.0; 3]);
    put_vec3d(out, [h; 3]);
    put_vec3d(out, [h; 3]);
    put_vec3d(out, [1.0 / h; 3]);
    put_vec3d(out, [1.0 / (h * h); 3]);
    put_vec3d(out, [0.5 / h; 3]);

    // Topology.
    let layout = tree_layout(&grid.leaves);
    put_i32(out, 1); // buffer count
    let mut bg = Vec::new();
    grid.background.write_le(&mut bg);
    out.extend_from_slice(&bg);
    put_u32(out, 0); // tiles
    put_u32(out, layout.len() as u32);
    let (zeros5, zeros4) = (encoded_zeros::<T>(1 << 15)?, encoded_zeros::<T>(1 << 12)?);
    for (origin2, level1) in &layout {
        for c in origin2 {
            put_i32(out, *c);
        }
        let children: Vec<[i32; 3]> = level1.keys().copied().collect();
        internal_topology(out, *origin2, 5, 128, &children, &zeros5);
        for (origin1, leaves) in level1 {
            internal_topology(out, *origin1, 4, 8, leaves, &zeros4);
            for leaf in leaves {
                put_mask(out, &grid.leaves[leaf].mask);
            }
        }
    }

    // Buffers, in the same depth-first order: each leaf compressed on its own (in parallel),
    // then appended in that order, so the bytes do not depend on the thread count.
    let block_pos = out.len();
    let order: Vec<&Leaf<T>> =
        layout.values().flat_map(|level1| level1.values().flatten()).map(|origin| &grid.leaves[origin]).collect();
    let buffers: Vec<Vec<u8>> = {
        use rayon::prelude::*;
        order
            .par_iter()
            .map(|leaf| {
                let mut buf = Vec::with_capacity(64 + 512 * std::mem::size_of::<T>());
                put_mask(&mut buf, &leaf.mask);
                put_values(&mut buf, leaf.values.iter().copied()).map(|()| buf)
            })
            .collect::<std::io::Result<_>>()?
    };
    for buf in buffers {
        out.extend_from_slice(&buf);
    }
    let end_pos = out.len();
    for (k, pos) in [grid_pos, block_pos, end_pos].into_iter().enumerate() {
        out[offsets_at + 8 * k..offsets_at + 8 * (k + 1)].copy_from_slice(&(pos as i64).to_le_bytes());
    }
    Ok(())
}

/// A deterministic UUID-shaped string (OpenVDB only compares it; bit-identical re-bakes need it
/// fixed), derived from `seed`.
pub(crate) fn uuid(seed: u64) -> String {
    let a = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let b = a.rotate_left(29) ^ 0xD1B5_4A32_D192_ED03;
    format!(
        "{:08x}-{:04x}-4{:03x}-8{:03x}-{:012x}",
        (a >> 32) as u32,
        (a >> 16) as u16,
        (a & 0xfff) as u16,
        (b >> 52) as u16 & 0xfff,
        b & 0xffff_ffff_ffff
    )
}

/// Where the 36-character UUID sits in a `.vdb` header: after the magic (8 bytes), the file
/// version, the library major/minor (4 bytes each) and the has-offsets flag (1 byte).
pub(crate) const UUID_OFFSET: u64 = 21;

/// One float grid and one vec3s grid (either may be empty) as a complete `.vdb` file.
pub fn vdb_bytes(floats: &[&Grid<f32>], vectors: &[&Grid<[f32; 3]>], seed: u64) -> std::io::Result<Vec<u8>> {
    let mut out = Vec::new();
    out.extend_from_slice(&MAGIC.to_le_bytes());
    put_u32(&mut out, FILE_VERSION);
    put_u32(&mut out, 10);
    put_u32(&mut out, 0);
    out.push(1); // has grid offsets
    debug_assert_eq!(out.len() as u64, UUID_OFFSET);
    out.extend_from_slice(uuid(seed).as_bytes());
    put_u32(&mut out, 0); // file metadata: none
    put_u32(&mut out, (floats.len() + vectors.len()) as u32);
    for g in floats {
        write_grid(&mut out, g)?;
    }
    for g in vectors {
        write_grid(&mut out, g)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uuid_has_the_36_character_shape() {
        let u = uuid(7);
        assert_eq!(u.len(), 36);
        assert_eq!(u.matches('-').count(), 4);
    }

    #[test]
    fn voxels_land_in_leaves_by_floor() {
        let mut g: Grid<f32> = Grid::new("density", "fog volume", 0.1);
        *g.voxel_mut([-1, 0, 9]) = 2.0;
        assert_eq!(g.get([-1, 0, 9]), Some(2.0));
        assert_eq!(g.get([-2, 0, 9]), None);
        assert!(g.leaves.contains_key(&[-8, 0, 8]));
        assert_eq!(g.active_voxel_count(), 1);
        let layout = tree_layout(&g.leaves);
        assert!(layout.contains_key(&[-4096, 0, 0]));
    }
}
