//! Why a mesh marked `fill` may have no inside: open (edges that border one triangle, as a
//! plane's do) or flat. Generalized winding numbers fill meshes with small holes well, so the
//! warning is given only when the fill found nothing inside.

use std::collections::HashMap;

use crate::formats::mesh::Mesh;

/// Edges (between welded vertex positions) that border exactly one triangle, and all edges.
pub fn boundary_edges(mesh: &Mesh) -> (usize, usize) {
    // Primitives and UV seams duplicate vertices: weld by exact position.
    let mut ids: HashMap<[u32; 3], u32> = HashMap::new();
    let mut weld = |p: [f32; 3]| {
        let key = p.map(|x| if x == 0.0 { 0 } else { x.to_bits() });
        let next = ids.len() as u32;
        *ids.entry(key).or_insert(next)
    };
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in 0..mesh.triangles.len() {
        let v = mesh.triangle(t).map(&mut weld);
        for (a, b) in [(v[0], v[1]), (v[1], v[2]), (v[2], v[0])] {
            if a != b {
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
    }
    (edges.values().filter(|&&n| n == 1).count(), edges.len())
}

/// The warning for a mesh whose fill found no interior point: what is wrong with it, in words.
pub fn unfillable(mesh: &Mesh, spacing: f32) -> String {
    let (open, all) = boundary_edges(mesh);
    let thickness = mesh.bounds().map_or(0.0, |(lo, hi)| (0..3).map(|a| hi[a] - lo[a]).fold(f32::INFINITY, f32::min));
    let why = if thickness <= 1e-6 {
        "it is flat (no thickness)".to_string()
    } else if open > 0 {
        format!("it is open ({open} of {all} edges border a single face)")
    } else {
        format!("it is thinner than the fill spacing {spacing:.3e} m")
    };
    format!(
        "marked to be filled but cannot be: {why}, so fill found no inside and it bakes as a zero-thickness \
         sheet of surface particles (give it thickness, e.g. Blender's Solidify, or close it)"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(z: f32) -> Vec<[[f32; 3]; 3]> {
        let (a, b, c, d) = ([0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]);
        vec![[a, b, c], [a, c, d]]
    }

    fn mesh_of(tris: &[[[f32; 3]; 3]]) -> Mesh {
        let mut m = Mesh::default();
        for t in tris {
            let base = m.positions.len() as u32;
            m.positions.extend_from_slice(t);
            m.triangles.push([base, base + 1, base + 2]);
        }
        m
    }

    #[test]
    fn a_plane_has_four_boundary_edges_and_a_tetrahedron_none() {
        let plane = mesh_of(&quad(0.0));
        assert_eq!(boundary_edges(&plane), (4, 5));
        assert!(unfillable(&plane, 0.01).contains("flat"));
        let (a, b, c, d) = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let tet = mesh_of(&[[a, c, b], [a, b, d], [b, c, d], [c, a, d]]);
        assert_eq!(boundary_edges(&tet), (0, 6));
        let mut open = quad(0.0);
        open.extend(quad(1.0));
        assert!(unfillable(&mesh_of(&open), 0.01).contains("open (8 of 10 edges"));
    }
}
