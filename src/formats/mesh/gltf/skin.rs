//! Node world matrices, skinning and morph weights: the pose a glTF viewer shows.
//!
//! A skinned vertex is `Σ wᵢ · (world(jointᵢ) · inverseBindᵢ) · v`; the skinned node's own
//! transform is ignored (glTF 2.0 §3.7.3.3). Files whose joints sit at their bind pose give the
//! stored vertices back; files re-encoded by quantizers fold the dequantization into the inverse
//! bind matrices, which only this formula undoes.

use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};

use super::accessor::{self, Role, ViewBytes};
use super::shared::{Influences, MAX_NODE_DEPTH};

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
    let r = node.rotation.map_or([0.0, 0.0, 0.0, 1.0], |r| r.0);
    let s = node.scale.unwrap_or([1.0; 3]);
    trs_matrix(t, r, s)
}

/// `T · R · S` of a translation, a quaternion `[x, y, z, w]` (glTF's order; identity when it
/// has no length) and a scale.
pub(super) fn trs_matrix(t: [f32; 3], [x, y, z, w]: [f32; 4], s: [f32; 3]) -> Matrix4<f32> {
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

/// Each node's parent. Errors: `(field, message)` for a node with two parents.
pub(super) fn parents(root: &gltf::json::Root) -> Result<Vec<Option<usize>>, (String, String)> {
    let mut parent = vec![None; root.nodes.len()];
    for (i, node) in root.nodes.iter().enumerate() {
        for c in node.children.iter().flatten() {
            let c = c.value();
            if c >= parent.len() {
                return Err((format!("nodes[{i}].children"), format!("node {c} does not exist")));
            }
            if parent[c].is_some() || c == i {
                return Err((format!("nodes[{i}].children"), format!("node {c} has more than one parent")));
            }
            parent[c] = Some(i);
        }
    }
    Ok(parent)
}

impl NodeWorlds {
    /// Errors: `(field, message)` for a node with two parents or a cycle.
    pub fn new(root: &gltf::json::Root) -> Result<Self, (String, String)> {
        let parent = parents(root)?;
        let locals: Vec<Matrix4<f32>> = root.nodes.iter().map(local_matrix).collect();
        NodeWorlds::from_locals(parent, &locals)
    }

    /// World matrices from each node's parent and local matrix (an animation's pose).
    pub fn from_locals(parent: Vec<Option<usize>>, locals: &[Matrix4<f32>]) -> Result<Self, (String, String)> {
        let n = parent.len();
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

/// A skin's joints and inverse bind matrices, read once and posed at any time.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SkinRig {
    pub joints: Vec<usize>,
    pub inverse_bind: Vec<Matrix4<f32>>,
}

impl SkinRig {
    pub fn read(root: &gltf::json::Root, views: &dyn ViewBytes, skin: usize) -> Result<Self, (String, String)> {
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
        Ok(SkinRig { joints, inverse_bind })
    }

    /// The joint matrices for the node pose `worlds`.
    pub fn pose(&self, worlds: &NodeWorlds) -> Skinning {
        let joint_matrices = self.joints.iter().zip(&self.inverse_bind).map(|(&j, ib)| worlds.world(j) * ib).collect();
        Skinning { joint_matrices }
    }
}

impl Skinning {
    pub fn new(
        root: &gltf::json::Root,
        views: &dyn ViewBytes,
        worlds: &NodeWorlds,
        skin: usize,
    ) -> Result<Self, (String, String)> {
        Ok(SkinRig::read(root, views, skin)?.pose(worlds))
    }

    /// Each vertex's blended matrix over all its influence sets (weights normalised to sum 1);
    /// vertices with no weight keep the mesh node's `world`.
    pub fn vertex_matrices(&self, inf: &Influences, world: &Matrix4<f32>) -> Result<Vec<Matrix4<f32>>, String> {
        let sets = inf.sets.max(1);
        (0..inf.weights.len() / sets)
            .map(|v| {
                let groups = &inf.weights[v * sets..(v + 1) * sets];
                let total: f32 = groups.iter().flatten().sum();
                if !(total > 0.0) || !total.is_finite() {
                    return Ok(*world);
                }
                let mut m = Matrix4::zeros();
                for (s, w) in groups.iter().enumerate() {
                    for k in 0..4 {
                        if w[k] == 0.0 {
                            continue;
                        }
                        let j = inf.joints.get(4 * (v * sets + s) + k).copied().unwrap_or(u32::MAX) as usize;
                        let jm = self
                            .joint_matrices
                            .get(j)
                            .ok_or_else(|| format!("vertex {v} names joint {j} of {}", self.joint_matrices.len()))?;
                        m += jm * (w[k] / total);
                    }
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
        let inf = |joints: Vec<u32>, weights: Vec<[f32; 4]>, sets| Influences { joints, weights, sets };
        let m =
            skin.vertex_matrices(&inf(vec![0, 1, 0, 0], vec![[0.5, 0.5, 0.0, 0.0]], 1), &Matrix4::identity()).unwrap();
        let p = m[0] * nalgebra::Vector4::new(0.0, 0.0, 0.0, 1.0);
        assert!((p.x - 1.0).abs() < 1e-6);
        let bad = inf(vec![5, 0, 0, 0], vec![[1.0, 0.0, 0.0, 0.0]], 1);
        assert!(skin.vertex_matrices(&bad, &Matrix4::identity()).is_err());
        // A second set (JOINTS_1/WEIGHTS_1) adds its joints: 0.25 + 0.25 at x = 2, 0.5 at 0.
        let two = inf(vec![0, 1, 0, 0, 0, 1, 0, 0], vec![[0.25, 0.25, 0.0, 0.0], [0.25, 0.25, 0.0, 0.0]], 2);
        let m = skin.vertex_matrices(&two, &Matrix4::identity()).unwrap();
        assert_eq!(m.len(), 1);
        assert!(((m[0] * nalgebra::Vector4::new(0.0, 0.0, 0.0, 1.0)).x - 1.0).abs() < 1e-6);
    }
}
