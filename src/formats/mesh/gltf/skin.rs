//! Node world matrices, skinning and morph weights: the pose a glTF viewer shows.
//!
//! A skinned vertex is `Σ wᵢ · (world(jointᵢ) · inverseBindᵢ) · v`; the skinned node's own
//! transform is ignored (glTF 2.0 §3.7.3.3). Files whose joints sit at their bind pose give the
//! stored vertices back; files re-encoded by quantizers fold the dequantization into the inverse
//! bind matrices, which only this formula undoes.

use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};

use super::accessor::{self, Role, ViewBytes};
use super::shared::MAX_NODE_DEPTH;

/// World matrix of every node (nodes outside any hierarchy are their own roots).
pub(super) struct NodeWorlds {
    world: Vec<Matrix4<f32>>,
    parent: Vec<Option<usize>>,
}

fn local_matrix(node: &gltf::json::Node) -> Matrix4<f32> {
    if let Some(m) = node.matrix {
        return Matrix4::from_column_slice(&m);
    }
    let t = node.translation.unwrap_or([0.0; 3]);
    let [x, y, z, w] = node.rotation.map_or([0.0, 0.0, 0.0, 1.0], |r| r.0);
    let s = node.scale.unwrap_or([1.0; 3]);
    let q = Quaternion::new(w, x, y, z);
    let r = if q.norm() > 0.0 && q.norm().is_finite() {
        UnitQuaternion::from_quaternion(q)
    } else {
        UnitQuaternion::identity()
    };
    Matrix4::new_translation(&Vector3::from(t))
        * r.to_homogeneous()
        * Matrix4::new_nonuniform_scaling(&Vector3::from(s))
}

impl NodeWorlds {
    /// Errors: `(field, message)` for a node with two parents or a cycle.
    pub fn new(root: &gltf::json::Root) -> Result<Self, (String, String)> {
        let n = root.nodes.len();
        let mut parent = vec![None; n];
        for (i, node) in root.nodes.iter().enumerate() {
            for c in node.children.iter().flatten() {
                let c = c.value();
                if parent[c].is_some() || c == i {
                    return Err((format!("nodes[{i}].children"), format!("node {c} has more than one parent")));
                }
                parent[c] = Some(i);
            }
        }
        let locals: Vec<Matrix4<f32>> = root.nodes.iter().map(local_matrix).collect();
        let mut world = Vec::with_capacity(n);
        for i in 0..n {
            let mut m = locals[i];
            let mut at = parent[i];
            let mut depth = 0;
            while let Some(p) = at {
                depth += 1;
                if depth > MAX_NODE_DEPTH {
                    return Err((format!("nodes[{i}]"), "node hierarchy too deep or cyclic".into()));
                }
                m = locals[p] * m;
                at = parent[p];
            }
            world.push(m);
        }
        Ok(Self { world, parent })
    }

    pub fn world(&self, node: usize) -> Matrix4<f32> {
        self.world.get(node).copied().unwrap_or_else(Matrix4::identity)
    }

    /// Nodes that are nobody's child (the roots when a file has no scene).
    pub fn parentless(&self) -> Vec<usize> {
        (0..self.parent.len()).filter(|&i| self.parent[i].is_none()).collect()
    }
}

/// One skin's joint matrices `world(joint) · inverseBind`.
pub(super) struct Skinning {
    joint_matrices: Vec<Matrix4<f32>>,
}

impl Skinning {
    pub fn new(
        root: &gltf::json::Root,
        views: &dyn ViewBytes,
        worlds: &NodeWorlds,
        skin: usize,
    ) -> Result<Self, (String, String)> {
        let field = format!("skins[{skin}]");
        let json = &root.skins[skin];
        let joints: Vec<usize> = json.joints.iter().map(|j| j.value()).collect();
        let inverse_bind: Vec<Matrix4<f32>> = match json.inverse_bind_matrices {
            Some(a) => accessor::read_f32::<16>(root, views, a.value(), Role::InverseBindMatrices)
                .map_err(|m| (format!("{field}.inverseBindMatrices"), m))?
                .iter()
                .map(|m| Matrix4::from_column_slice(m))
                .collect(),
            None => vec![Matrix4::identity(); joints.len()],
        };
        if inverse_bind.len() < joints.len() {
            return Err((
                format!("{field}.inverseBindMatrices"),
                format!("{} matrices for {} joints", inverse_bind.len(), joints.len()),
            ));
        }
        let joint_matrices = joints.iter().zip(&inverse_bind).map(|(&j, ib)| worlds.world(j) * ib).collect();
        Ok(Self { joint_matrices })
    }

    /// Each vertex's blended matrix; vertices with no weight keep the mesh node's `world`.
    pub fn vertex_matrices(
        &self,
        joints: &[u32],
        weights: &[[f32; 4]],
        world: &Matrix4<f32>,
    ) -> Result<Vec<Matrix4<f32>>, String> {
        weights
            .iter()
            .enumerate()
            .map(|(v, w)| {
                let total: f32 = w.iter().sum();
                if !(total > 0.0) || !total.is_finite() {
                    return Ok(*world);
                }
                let mut m = Matrix4::zeros();
                for k in 0..4 {
                    if w[k] == 0.0 {
                        continue;
                    }
                    let j = joints[4 * v + k] as usize;
                    let jm = self
                        .joint_matrices
                        .get(j)
                        .ok_or_else(|| format!("vertex {v} names joint {j} of {}", self.joint_matrices.len()))?;
                    m += jm * (w[k] / total);
                }
                Ok(m)
            })
            .collect()
    }
}

/// Default morph weights: the node's `weights`, else the mesh's, else none.
pub(super) fn morph_weights(node: &gltf::json::Node, mesh: &gltf::json::Mesh) -> Vec<f32> {
    node.weights.clone().or_else(|| mesh.weights.clone()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blended_matrices_weight_the_joints() {
        let skin = Skinning {
            joint_matrices: vec![Matrix4::new_translation(&Vector3::new(2.0, 0.0, 0.0)), Matrix4::identity()],
        };
        let m = skin.vertex_matrices(&[0, 1, 0, 0], &[[0.5, 0.5, 0.0, 0.0]], &Matrix4::identity()).unwrap();
        let p = m[0] * nalgebra::Vector4::new(0.0, 0.0, 0.0, 1.0);
        assert!((p.x - 1.0).abs() < 1e-6);
        assert!(skin.vertex_matrices(&[5, 0, 0, 0], &[[1.0, 0.0, 0.0, 0.0]], &Matrix4::identity()).is_err());
    }
}
