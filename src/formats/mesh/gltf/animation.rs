//! glTF 2.0 animations (§3.11) posed at any time: node translation, rotation and scale and
//! morph-target weights, with `LINEAR` (rotations slerped), `STEP` and `CUBICSPLINE`
//! interpolation, then skins (joint world × inverse bind, up to two sets of four influences)
//! and morph targets applied to the primitives' unposed vertices, as the importer poses the
//! file's own pose. Every sampler accessor is read through the checked accessor reader, and
//! counts are compared before anything is indexed.

use std::path::Path;

use nalgebra::{Matrix4, Vector4};

use super::accessor::{self, Role};
use super::import::{gltf_field, import_mesh, load_document, morph};
use super::shared::Recipe;
use super::skin::{parents, trs_matrix, NodeWorlds, SkinRig};
use crate::formats::mesh::types::Mesh;
use crate::formats::FormatError;

/// What a channel animates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    Translation,
    Rotation,
    Scale,
    Weights,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Interpolation {
    Linear,
    Step,
    CubicSpline,
}

/// One channel with its sampler's keys: `width` values per key (three groups of them, in-tangent,
/// value, out-tangent, for `CUBICSPLINE`).
#[derive(Debug, Clone, PartialEq)]
struct Channel {
    node: usize,
    target: Target,
    interpolation: Interpolation,
    times: Vec<f32>,
    values: Vec<f32>,
    width: usize,
}

/// A node's local transform at rest: TRS (animatable) or a fixed matrix.
#[derive(Debug, Clone, PartialEq)]
enum Local {
    Trs { t: [f32; 3], r: [f32; 4], s: [f32; 3] },
    Matrix(Matrix4<f32>),
}

/// A mesh's animation, ready to pose its vertices at any time (seconds, the file's clock).
#[derive(Debug, Clone, PartialEq)]
pub struct MeshAnimation {
    name: String,
    parent: Vec<Option<usize>>,
    rest: Vec<Local>,
    /// Default morph weights of each node (its own, else its mesh's).
    weights: Vec<Vec<f32>>,
    skins: Vec<Option<SkinRig>>,
    recipes: Vec<Recipe>,
    channels: Vec<Channel>,
    vertices: usize,
}

/// Reads a glTF/GLB mesh and, when the file has animations, the one named `name` (the first
/// when `None`). A `name` the file lacks is an error listing the names it has.
pub fn load_gltf_animated(path: &Path, name: Option<&str>) -> Result<(Mesh, Option<MeshAnimation>), FormatError> {
    let loaded = load_document(path)?;
    let root = loaded.gltf.document.as_json();
    let (mesh, recipes) = import_mesh(path, &loaded, true)?;
    let names: Vec<String> =
        root.animations.iter().enumerate().map(|(i, a)| a.name.clone().unwrap_or_else(|| format!("#{i}"))).collect();
    let chosen = match name {
        None if root.animations.is_empty() => return Ok((mesh, None)),
        None => 0,
        Some(n) => names.iter().position(|x| x == n).ok_or_else(|| {
            let have = if names.is_empty() { "none".to_string() } else { names.join(", ") };
            gltf_field(path, "animations".into(), format!("no animation named \"{n}\" (the file has: {have})"))
        })?,
    };
    let err = |(field, m): (String, String)| gltf_field(path, field, m);
    let parent = parents(root).map_err(err)?;
    let rest = root
        .nodes
        .iter()
        .map(|n| match n.matrix {
            Some(m) => Local::Matrix(Matrix4::from_column_slice(&m)),
            None => Local::Trs {
                t: n.translation.unwrap_or([0.0; 3]),
                r: n.rotation.map_or([0.0, 0.0, 0.0, 1.0], |r| r.0),
                s: n.scale.unwrap_or([1.0; 3]),
            },
        })
        .collect();
    let weights = root
        .nodes
        .iter()
        .map(|n| {
            let mesh = n.mesh.and_then(|m| root.meshes.get(m.value()));
            mesh.map(|m| super::skin::morph_weights(n, m)).unwrap_or_default()
        })
        .collect();
    let recipes = recipes.unwrap_or_default();
    let mut skins: Vec<Option<SkinRig>> = vec![None; root.skins.len()];
    for r in &recipes {
        if let Some(s) = r.skin.filter(|&s| s < skins.len() && skins[s].is_none()) {
            skins[s] = Some(SkinRig::read(root, &loaded, s).map_err(err)?);
        }
    }
    let channels = read_channels(root, &loaded, chosen).map_err(err)?;
    let anim = MeshAnimation {
        name: names[chosen].clone(),
        parent,
        rest,
        weights,
        skins,
        recipes,
        channels,
        vertices: mesh.positions.len(),
    };
    anim.check(root).map_err(err)?;
    Ok((mesh, Some(anim)))
}

/// The channels of animation `a`, each with its sampler's keys read and counted.
fn read_channels(
    root: &gltf::json::Root,
    views: &dyn accessor::ViewBytes,
    a: usize,
) -> Result<Vec<Channel>, (String, String)> {
    use gltf::json::animation::{Interpolation as I, Property};
    use gltf::json::validation::Checked;
    let anim = &root.animations[a];
    let mut out = Vec::with_capacity(anim.channels.len());
    for (c, ch) in anim.channels.iter().enumerate() {
        let field = format!("animations[{a}].channels[{c}]");
        let node = ch.target.node.value();
        if node >= root.nodes.len() {
            return Err((format!("{field}.target.node"), format!("node {node} does not exist")));
        }
        let target = match ch.target.path {
            Checked::Valid(Property::Translation) => Target::Translation,
            Checked::Valid(Property::Rotation) => Target::Rotation,
            Checked::Valid(Property::Scale) => Target::Scale,
            Checked::Valid(Property::MorphTargetWeights) => Target::Weights,
            Checked::Invalid => return Err((format!("{field}.target.path"), "not a glTF 2.0 path".into())),
        };
        let s = ch.sampler.value();
        let sf = format!("animations[{a}].samplers[{s}]");
        let sampler =
            anim.samplers.get(s).ok_or_else(|| (format!("{field}.sampler"), format!("sampler {s} is missing")))?;
        let interpolation = match sampler.interpolation {
            Checked::Valid(I::Linear) => Interpolation::Linear,
            Checked::Valid(I::Step) => Interpolation::Step,
            Checked::Valid(I::CubicSpline) => Interpolation::CubicSpline,
            Checked::Invalid => return Err((format!("{sf}.interpolation"), "not LINEAR, STEP or CUBICSPLINE".into())),
        };
        let times: Vec<f32> = accessor::read_f32::<1>(root, views, sampler.input.value(), Role::AnimationInput)
            .map_err(|m| (format!("{sf}.input"), m))?
            .into_iter()
            .map(|t| t[0])
            .collect();
        if times.is_empty() || times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| w[1] <= w[0]) {
            return Err((
                format!("{sf}.input"),
                "key times must be finite and strictly increasing (and at least one)".into(),
            ));
        }
        let role = if target == Target::Rotation { Role::AnimationRotation } else { Role::AnimationOutput };
        let (values, dims) =
            accessor::read(root, views, sampler.output.value(), role).map_err(|m| (format!("{sf}.output"), m))?;
        let groups = if interpolation == Interpolation::CubicSpline { 3 } else { 1 };
        let keys = times.len() * groups;
        let width = match target {
            Target::Translation | Target::Scale if dims == 3 => 3,
            Target::Rotation if dims == 4 => 4,
            Target::Weights if dims == 1 && values.len().is_multiple_of(keys) => values.len() / keys,
            _ => return Err((format!("{sf}.output"), format!("{dims} components per element do not fit {target:?}"))),
        };
        if values.len() != keys * width || values.iter().any(|v| !v.is_finite()) {
            return Err((
                format!("{sf}.output"),
                format!(
                    "{} values for {} keys × {groups} × {width} (they must match, finite)",
                    values.len(),
                    times.len()
                ),
            ));
        }
        out.push(Channel {
            node,
            target,
            interpolation,
            times,
            values: values.iter().map(|&v| v as f32).collect(),
            width,
        });
    }
    Ok(out)
}

impl MeshAnimation {
    /// Checks what posing relies on: animated nodes are TRS (spec §3.11), weight channels have
    /// one value per morph target, skinned vertices name joints their skin has.
    fn check(&self, root: &gltf::json::Root) -> Result<(), (String, String)> {
        for (c, ch) in self.channels.iter().enumerate() {
            let field = || format!("animations.channels[{c}].target.node");
            if matches!(self.rest[ch.node], Local::Matrix(_)) && ch.target != Target::Weights {
                return Err((field(), format!("node {} has a matrix, which an animation cannot move", ch.node)));
            }
            if ch.target == Target::Weights {
                let targets = root.nodes[ch.node].mesh.and_then(|m| root.meshes.get(m.value())).map_or(0, |m| {
                    m.primitives.iter().map(|p| p.targets.as_ref().map_or(0, Vec::len)).max().unwrap_or(0)
                });
                if ch.width != targets {
                    return Err((field(), format!("{} weights per key for {targets} morph targets", ch.width)));
                }
            }
        }
        for (i, r) in self.recipes.iter().enumerate() {
            let rig = r.skin.and_then(|s| self.skins.get(s)).and_then(Option::as_ref);
            let (Some(inf), Some(rig)) = (&r.influences, rig) else { continue };
            if let Some(&j) = inf.joints.iter().find(|&&j| j as usize >= rig.joints.len()) {
                return Err((
                    format!("nodes[{}].skin", r.node),
                    format!("primitive {i} names joint {j} of {}", rig.joints.len()),
                ));
            }
        }
        Ok(())
    }

    /// The animation's name (`#i` for an unnamed one).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// First and last key time of all channels (s); `(0, 0)` with no channel.
    pub fn time_range(&self) -> (f64, f64) {
        let lo = self.channels.iter().map(|c| c.times[0]).fold(f32::INFINITY, f32::min);
        let hi = self.channels.iter().map(|c| c.times[c.times.len() - 1]).fold(f32::NEG_INFINITY, f32::max);
        if lo.is_finite() {
            (lo as f64, hi as f64)
        } else {
            (0.0, 0.0)
        }
    }

    /// Every key time of every channel, sorted, without repeats.
    pub fn key_times(&self) -> Vec<f64> {
        let mut t: Vec<f64> = self.channels.iter().flat_map(|c| c.times.iter().map(|&x| x as f64)).collect();
        t.sort_by(f64::total_cmp);
        t.dedup();
        t
    }

    /// The mesh's vertices at time `t` (s), in the importer's order and the file's frame.
    pub fn positions_at(&self, t: f64) -> Vec<[f32; 3]> {
        let mut locals: Vec<(Local, Option<Vec<f32>>)> = self.rest.iter().map(|l| (l.clone(), None)).collect();
        for ch in &self.channels {
            let v = ch.sample(t as f32);
            let (local, weights) = &mut locals[ch.node];
            match (ch.target, local) {
                (Target::Translation, Local::Trs { t, .. }) => *t = [v[0], v[1], v[2]],
                (Target::Rotation, Local::Trs { r, .. }) => *r = [v[0], v[1], v[2], v[3]],
                (Target::Scale, Local::Trs { s, .. }) => *s = [v[0], v[1], v[2]],
                (Target::Weights, _) => *weights = Some(v),
                _ => {}
            }
        }
        let matrices: Vec<Matrix4<f32>> = locals
            .iter()
            .map(|(l, _)| match l {
                Local::Trs { t, r, s } => trs_matrix(*t, *r, *s),
                Local::Matrix(m) => *m,
            })
            .collect();
        // The hierarchy was checked when the file was read; a failure here leaves nodes at rest.
        let worlds = NodeWorlds::from_locals(self.parent.clone(), &matrices).ok();
        let world = |n: usize| worlds.as_ref().map_or_else(Matrix4::identity, |w| w.world(n));
        let posed: Vec<Option<super::skin::Skinning>> =
            self.skins.iter().map(|s| s.as_ref().zip(worlds.as_ref()).map(|(rig, w)| rig.pose(w))).collect();
        let mut out = vec![[0.0f32; 3]; self.vertices];
        for r in &self.recipes {
            let mut p = r.base.clone();
            let w = locals[r.node].1.as_deref().unwrap_or(&self.weights[r.node]);
            morph(&mut p, &r.targets, w);
            let node_world = world(r.node);
            let skinned = match (&r.influences, r.skin.and_then(|s| posed.get(s)).and_then(Option::as_ref)) {
                (Some(inf), Some(skin)) => skin.vertex_matrices(inf, &node_world).ok(),
                _ => None,
            };
            for (i, q) in p.iter().enumerate() {
                let m = skinned.as_ref().and_then(|m| m.get(i)).unwrap_or(&node_world);
                let w = m * Vector4::new(q[0], q[1], q[2], 1.0);
                if let Some(o) = out.get_mut(r.first + i) {
                    *o = [w.x, w.y, w.z];
                }
            }
        }
        out
    }
}

impl Channel {
    /// Key `k`'s value (the middle group of a cubic spline's triple).
    fn value(&self, k: usize) -> &[f32] {
        let g = if self.interpolation == Interpolation::CubicSpline { 3 * k + 1 } else { k };
        &self.values[g * self.width..(g + 1) * self.width]
    }

    /// The channel's value at `t`, held at the first and last keys outside them (§3.11).
    fn sample(&self, t: f32) -> Vec<f32> {
        let last = self.times.len() - 1;
        if t <= self.times[0] || last == 0 {
            return self.finish(self.value(0).to_vec());
        }
        if t >= self.times[last] {
            return self.finish(self.value(last).to_vec());
        }
        let k = self.times.partition_point(|&x| x <= t).saturating_sub(1).min(last - 1);
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let dt = t1 - t0;
        let s = (t - t0) / dt;
        let (a, b) = (self.value(k), self.value(k + 1));
        let v = match self.interpolation {
            Interpolation::Step => a.to_vec(),
            Interpolation::Linear if self.target == Target::Rotation => slerp(a, b, s).to_vec(),
            Interpolation::Linear => a.iter().zip(b).map(|(x, y)| x + s * (y - x)).collect(),
            Interpolation::CubicSpline => {
                let w = self.width;
                let out_tangent = &self.values[(3 * k + 2) * w..(3 * k + 3) * w];
                let in_tangent = &self.values[(3 * (k + 1)) * w..(3 * (k + 1) + 1) * w];
                let (s2, s3) = (s * s, s * s * s);
                let (h00, h10, h01, h11) =
                    (2.0 * s3 - 3.0 * s2 + 1.0, s3 - 2.0 * s2 + s, -2.0 * s3 + 3.0 * s2, s3 - s2);
                (0..w).map(|i| h00 * a[i] + h10 * dt * out_tangent[i] + h01 * b[i] + h11 * dt * in_tangent[i]).collect()
            }
        };
        self.finish(v)
    }

    /// Rotations normalised (a spline's or a quantized key's need not be unit).
    fn finish(&self, mut v: Vec<f32>) -> Vec<f32> {
        if self.target == Target::Rotation {
            let n = v.iter().map(|c| c * c).sum::<f32>().sqrt();
            if n > 0.0 && n.is_finite() {
                v.iter_mut().for_each(|c| *c /= n);
            }
        }
        v
    }
}

/// Spherical interpolation of quaternions `[x, y, z, w]` along the shorter arc (the glTF
/// spec's reference, falling back to a normalised lerp when they nearly coincide).
fn slerp(a: &[f32], b: &[f32], s: f32) -> [f32; 4] {
    let mut d: f32 = (0..4).map(|i| a[i] * b[i]).sum();
    let sign = if d < 0.0 { -1.0 } else { 1.0 };
    d *= sign;
    let (wa, wb) = if d > 0.9995 {
        (1.0 - s, s)
    } else {
        let theta = d.clamp(-1.0, 1.0).acos();
        let sin = theta.sin();
        (((1.0 - s) * theta).sin() / sin, (s * theta).sin() / sin)
    };
    std::array::from_fn(|i| wa * a[i] + sign * wb * b[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(target: Target, interpolation: Interpolation, times: &[f32], values: &[f32], width: usize) -> Channel {
        Channel { node: 0, target, interpolation, times: times.to_vec(), values: values.to_vec(), width }
    }

    /// LINEAR, STEP and CUBICSPLINE against hand-worked values of the spec's formulas, held
    /// before the first and after the last key.
    #[test]
    fn samplers_follow_the_spec() {
        let lin = channel(Target::Translation, Interpolation::Linear, &[1.0, 3.0], &[0.0, 0.0, 0.0, 2.0, 4.0, 6.0], 3);
        assert_eq!(lin.sample(2.0), vec![1.0, 2.0, 3.0]);
        assert_eq!(lin.sample(0.0), vec![0.0, 0.0, 0.0]);
        assert_eq!(lin.sample(9.0), vec![2.0, 4.0, 6.0]);
        let step = channel(Target::Scale, Interpolation::Step, &[0.0, 1.0], &[1.0, 1.0, 1.0, 2.0, 2.0, 2.0], 3);
        assert_eq!(step.sample(0.99), vec![1.0; 3]);
        assert_eq!(step.sample(1.0), vec![2.0; 3]);
        // Cubic: p0 = 0, p1 = 1 over dt = 2, out-tangent of key 0 = 1, in-tangent of key 1 = 0:
        // at s = 0.5: h00·0 + h10·dt·1 + h01·1 + h11·dt·0 = 0.125·2 + 0.5 = 0.75.
        let cubic =
            channel(Target::Weights, Interpolation::CubicSpline, &[0.0, 2.0], &[9.0, 0.0, 1.0, 0.0, 1.0, 9.0], 1);
        assert!((cubic.sample(1.0)[0] - 0.75).abs() < 1e-6, "{:?}", cubic.sample(1.0));
        assert_eq!(cubic.sample(5.0), vec![1.0]);
        // Slerp: halfway from identity to 90° about z is 45° about z, on the short arc even when
        // the second key is stored negated.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let rot =
            channel(Target::Rotation, Interpolation::Linear, &[0.0, 1.0], &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -h, -h], 4);
        let q = rot.sample(0.5);
        let half = (std::f32::consts::PI / 8.0).sin();
        assert!((q[2].abs() - half).abs() < 1e-6 && (q[3].abs() - (std::f32::consts::PI / 8.0).cos()).abs() < 1e-6);
        assert!(q[2] * q[3] > 0.0, "{q:?}");
    }
}
