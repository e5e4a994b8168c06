//! The mesh every reader returns: one world-space triangle soup with the base colour (factor ×
//! texture × vertex colour), material and node name of each triangle. A leaf: the readers and
//! `prepare` import it, it imports none of them.

use super::texture::Texture;

/// A glTF material reduced to what colours Gaussians.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshMaterial {
    pub name: String,
    /// Linear RGBA base-colour factor.
    pub base_color: [f32; 4],
    /// Index into [`Mesh::textures`].
    pub base_color_texture: Option<usize>,
    /// Blinn-Phong shininess for relighting, where the file says it (spec-gloss glossiness).
    pub shininess: Option<f32>,
}

/// All primitives of a mesh file (a glTF scene, OBJ objects, ...) flattened into one
/// world-space triangle soup.
///
/// Vertices are not shared between primitives, so each vertex's `uv` is already the texture
/// coordinate set its primitive's material samples, with `KHR_texture_transform` applied.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    /// `COLOR_0` (linear RGBA), white where the primitive has none.
    pub colors: Vec<[f32; 4]>,
    pub triangles: Vec<[u32; 3]>,
    /// Index into `materials` per triangle.
    pub triangle_material: Vec<u32>,
    /// Index into `node_names` per triangle.
    pub triangle_node: Vec<u32>,
    pub materials: Vec<MeshMaterial>,
    pub node_names: Vec<String>,
    pub textures: Vec<Texture>,
    /// Named per-vertex scalars (glTF `_`-prefixed custom attributes, a PLY mesh's extra vertex
    /// properties), for weight painting; each as long as `positions`, 0 where a primitive has none.
    pub vertex_attributes: Vec<VertexAttribute>,
    /// Primitives skipped because they are points or lines.
    pub skipped_primitives: usize,
    /// What the import could not reproduce exactly (lossy steps, unapplied optional extensions).
    pub warnings: Vec<String>,
}

/// One named per-vertex scalar of a [`Mesh`] (a painted weight).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VertexAttribute {
    /// As the file spells it (glTF: with its leading `_`).
    pub name: String,
    pub values: Vec<f32>,
}

impl MeshMaterial {
    /// The white material of a file that names none (STL, PLY, an OBJ face without `usemtl`).
    pub fn default_white() -> MeshMaterial {
        MeshMaterial { name: "default".into(), base_color: [1.0; 4], ..Default::default() }
    }
}

impl Mesh {
    /// Finishes a reader's mesh of one untextured object (STL, PLY): the white default material
    /// and the file's stem as its node name; see [`Mesh::require_triangles`].
    pub fn finish_single_object(mut self, path: &std::path::Path) -> Result<Mesh, crate::formats::FormatError> {
        self.materials.push(MeshMaterial::default_white());
        self.node_names.push(path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default());
        self.require_triangles(path)
    }

    /// A mesh with no triangle left (all degenerate, or none in the file) is an error naming
    /// the file.
    pub fn require_triangles(self, path: &std::path::Path) -> Result<Mesh, crate::formats::FormatError> {
        if self.triangles.is_empty() {
            return Err(crate::formats::FormatError::NoTriangles { path: path.to_path_buf() });
        }
        Ok(self)
    }
    /// Adds `values` for the vertices from `first` on under `name`, zero-filling the vertices
    /// before them (and the attribute for earlier primitives that lacked it).
    pub fn push_vertex_attribute(&mut self, name: &str, first: usize, values: &[f32]) {
        let index = match self.vertex_attributes.iter().position(|a| a.name == name) {
            Some(i) => i,
            None => {
                self.vertex_attributes.push(VertexAttribute { name: name.to_string(), values: Vec::new() });
                self.vertex_attributes.len() - 1
            }
        };
        let a = &mut self.vertex_attributes[index];
        a.values.resize(first, 0.0);
        a.values.extend_from_slice(values);
    }

    /// Pads every vertex attribute with zeros to the vertex count (after each primitive).
    pub fn pad_vertex_attributes(&mut self) {
        let n = self.positions.len();
        self.vertex_attributes.iter_mut().for_each(|a| a.values.resize(n, 0.0));
    }

    /// Attribute `a` at barycentric `bary` of triangle `t`.
    pub fn attribute_at(&self, a: usize, t: usize, bary: [f32; 3]) -> f32 {
        let values = &self.vertex_attributes[a].values;
        let [i, j, k] = self.triangles[t].map(|v| values.get(v as usize).copied().unwrap_or(0.0));
        bary[0] * i + bary[1] * j + bary[2] * k
    }

    pub fn triangle(&self, t: usize) -> [[f32; 3]; 3] {
        let [a, b, c] = self.triangles[t];
        [self.positions[a as usize], self.positions[b as usize], self.positions[c as usize]]
    }

    /// Axis-aligned bounds of the vertices used by triangles.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut it = self.triangles.iter().flatten();
        let first = self.positions[*it.next()? as usize];
        let (mut lo, mut hi) = (first, first);
        for &v in it {
            let p = self.positions[v as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        Some((lo, hi))
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.triangles.len()).map(|t| triangle_area(self.triangle(t)) as f64).sum()
    }

    /// Base colour (linear RGBA) at barycentric `(u, v)` of triangle `t`: factor × texture
    /// (bilinear) × vertex colour.
    pub fn color_at(&self, t: usize, bary: [f32; 3]) -> [f32; 4] {
        let [a, b, c] = self.triangles[t].map(|i| i as usize);
        let mix4 = |x: [f32; 4], y: [f32; 4], z: [f32; 4]| {
            std::array::from_fn::<f32, 4, _>(|k| bary[0] * x[k] + bary[1] * y[k] + bary[2] * z[k])
        };
        let vertex = mix4(self.colors[a], self.colors[b], self.colors[c]);
        let material = &self.materials[self.triangle_material[t] as usize];
        let mut color = std::array::from_fn::<f32, 4, _>(|k| vertex[k] * material.base_color[k]);
        if let Some(tex) = material.base_color_texture.and_then(|i| self.textures.get(i)) {
            let uv = [
                bary[0] * self.uvs[a][0] + bary[1] * self.uvs[b][0] + bary[2] * self.uvs[c][0],
                bary[0] * self.uvs[a][1] + bary[1] * self.uvs[b][1] + bary[2] * self.uvs[c][1],
            ];
            let texel = tex.sample(uv);
            for k in 0..4 {
                color[k] *= texel[k];
            }
        }
        color
    }
}

// Vector helpers the readers and `prepare`'s sampling and winding numbers share.

pub(crate) fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(crate) fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

pub(crate) fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}

pub(crate) fn triangle_area([a, b, c]: [[f32; 3]; 3]) -> f32 {
    0.5 * norm(cross(sub(b, a), sub(c, a)))
}
