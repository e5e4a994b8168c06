//! Reading KHR_gaussian_splatting primitives: every splat primitive of the default scene,
//! placed by its node's world transform, converted to the cloud's PLY frame.

use std::collections::BTreeMap;
use std::path::Path;

use super::accessor::{expect_layout, read_f32};
use super::schema::{self, Primitive, Root, SplatExtension, ATTR_PREFIX, EXTENSION, FLOAT};
use super::spz_ext::{read_spz_primitive, SpzExtension, SPZ_1, SPZ_2};
use super::{ColorSpace, Transform};
use crate::formats::axes::{apply_sh_signs, flip_xy, gltf_to_rdf_quat, RDF_GLTF_SH_SIGNS};
use crate::formats::{normalize_quat, FormatError};
use crate::gaussians::{sh, Cloud};

/// Extensions whose presence in `extensionsRequired` we honour: the splat extension itself,
/// KHR_mesh_quantization (integer component types, which the accessor reader handles) and the
/// SPZ compression drafts.
const SUPPORTED_REQUIRED: [&str; 4] = [EXTENSION, "KHR_mesh_quantization", SPZ_2, SPZ_1];
/// The glTF version this reader implements (`asset.minVersion` above it is refused).
const GLTF_VERSION: (u32, u32) = (2, 0);
/// Node nesting deeper than this is taken for a cycle.
const MAX_DEPTH: usize = 64;

/// One primitive's Gaussians in the glTF frame, before its node transform.
struct Part {
    cloud: Cloud,
    color_space: ColorSpace,
}

/// Reads every splat primitive of `root` into one cloud (PLY frame), with warnings for what
/// was left out or converted.
pub fn read_root(path: &Path, root: &Root, buffers: &[Vec<u8>]) -> Result<(Cloud, Vec<String>), FormatError> {
    for name in &root.extensions_required {
        if !SUPPORTED_REQUIRED.contains(&name.as_str()) {
            return Err(FormatError::invalid(path, "extensionsRequired", format!("`{name}` is not supported")));
        }
    }
    check_asset_version(path, root)?;
    let mut warnings = Vec::new();
    let mut parts: Vec<Cloud> = Vec::new();
    let mut seen_linear = 0usize;
    for (node, transform) in mesh_nodes(path, root)? {
        let mesh_index = root.nodes[node].mesh.unwrap_or(0);
        let mesh = root.meshes.get(mesh_index).ok_or_else(|| {
            FormatError::invalid(path, format!("nodes[{node}].mesh"), format!("mesh {mesh_index} does not exist"))
        })?;
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let field = format!("meshes[{mesh_index}].primitives[{p}]");
            if !prim.extensions.contains_key(EXTENSION) {
                warnings.push(format!("{field} is not a Gaussian splat primitive; left out"));
                continue;
            }
            if !root.extensions_used.iter().any(|u| u == EXTENSION) {
                return Err(FormatError::invalid(
                    path,
                    "extensionsUsed",
                    format!("does not list {EXTENSION}, which {field} uses (glTF requires every used extension there)"),
                ));
            }
            let mut part = read_primitive(path, root, buffers, prim, &field, &mut warnings)?;
            if part.color_space == ColorSpace::LinRec709Display {
                linear_to_srgb_display(&mut part.cloud);
                seen_linear += part.cloud.len();
            }
            transform.apply(&mut part.cloud);
            parts.push(part.cloud);
        }
    }
    if parts.is_empty() {
        return Err(FormatError::invalid(
            path,
            "meshes",
            format!("no primitive with {EXTENSION} in the scene (a mesh glTF goes through `prepare`)"),
        ));
    }
    if seen_linear > 0 {
        warnings.push(format!(
            "{seen_linear} Gaussians are lin_rec709_display: converted to sRGB display colours (exact for the \
             diffuse colour, first order for SH degrees 1-3)"
        ));
    }
    let mut cloud = concat(parts);
    to_ply_frame(&mut cloud);
    Ok((cloud, warnings))
}

/// Parses a glTF version string, "MAJOR.MINOR" with no leading zeros and at most nine digits
/// each (the asset version syntax the glTF 2.0 specification spelled out in 2026).
fn parse_version(s: &str) -> Option<(u32, u32)> {
    let (a, b) = s.split_once('.')?;
    let part = |p: &str| {
        let ok =
            !p.is_empty() && p.len() <= 9 && p.bytes().all(|c| c.is_ascii_digit()) && (p == "0" || !p.starts_with('0'));
        ok.then(|| p.parse::<u32>().ok()).flatten()
    };
    Some((part(a)?, part(b)?))
}

/// `asset.version` must be a 2.x version string; `asset.minVersion`, when given, must not be
/// above it nor above the 2.0 this reader implements.
fn check_asset_version(path: &Path, root: &Root) -> Result<(), FormatError> {
    let version = parse_version(&root.asset.version).ok_or_else(|| {
        FormatError::invalid(path, "asset.version", format!("`{}` is not a MAJOR.MINOR version", root.asset.version))
    })?;
    if version.0 != GLTF_VERSION.0 {
        return Err(FormatError::invalid(
            path,
            "asset.version",
            format!("`{}`; only glTF 2.x is read", root.asset.version),
        ));
    }
    if let Some(min) = root.asset.min_version.as_deref() {
        let m = parse_version(min).ok_or_else(|| {
            FormatError::invalid(path, "asset.minVersion", format!("`{min}` is not a MAJOR.MINOR version"))
        })?;
        if m > version {
            return Err(FormatError::invalid(
                path,
                "asset.minVersion",
                format!("`{min}` is above asset.version `{}`", root.asset.version),
            ));
        }
        if m > GLTF_VERSION {
            return Err(FormatError::invalid(path, "asset.minVersion", format!("`{min}`; this reader implements 2.0")));
        }
    }
    Ok(())
}

/// The nodes of the default scene (or of every root node when there is no scene) that hold a
/// mesh, each with its world transform.
fn mesh_nodes(path: &Path, root: &Root) -> Result<Vec<(usize, Transform)>, FormatError> {
    let roots: Vec<usize> = if root.scenes.is_empty() {
        let mut child = vec![false; root.nodes.len()];
        for n in &root.nodes {
            for &c in &n.children {
                if let Some(flag) = child.get_mut(c) {
                    *flag = true;
                }
            }
        }
        (0..root.nodes.len()).filter(|&i| !child[i]).collect()
    } else {
        let s = root.scene.unwrap_or(0);
        let scene = root
            .scenes
            .get(s)
            .ok_or_else(|| FormatError::invalid(path, "scene", format!("scene {s} does not exist")))?;
        scene.nodes.clone()
    };
    let mut out = Vec::new();
    let mut stack: Vec<(usize, [[f64; 4]; 4], usize)> = roots.into_iter().map(|n| (n, IDENTITY, 0)).collect();
    while let Some((n, parent, depth)) = stack.pop() {
        let node =
            root.nodes.get(n).ok_or_else(|| FormatError::invalid(path, "nodes", format!("node {n} does not exist")))?;
        if depth > MAX_DEPTH {
            return Err(FormatError::invalid(
                path,
                format!("nodes[{n}]"),
                "node hierarchy is cyclic or deeper than 64",
            ));
        }
        let world = mul(&parent, &local_matrix(node));
        if node.mesh.is_some() {
            out.push((n, Transform::from_matrix(path, n, &world)?));
        }
        for &c in node.children.iter().rev() {
            stack.push((c, world, depth + 1));
        }
    }
    Ok(out)
}

const IDENTITY: [[f64; 4]; 4] =
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];

/// Row-major local matrix of a node (`matrix` is column-major in glTF; else T·R·S).
fn local_matrix(node: &schema::Node) -> [[f64; 4]; 4] {
    if let Some(m) = node.matrix {
        let mut out = [[0.0; 4]; 4];
        for c in 0..4 {
            for r in 0..4 {
                out[r][c] = m[c * 4 + r];
            }
        }
        return out;
    }
    let t = node.translation.unwrap_or([0.0; 3]);
    let [x, y, z, w] = node.rotation.unwrap_or([0.0, 0.0, 0.0, 1.0]);
    let s = node.scale.unwrap_or([1.0; 3]);
    let r = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ];
    let mut out = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = r[i][j] * s[j];
        }
        out[i][3] = t[i];
    }
    out
}

fn mul(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            out[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// The allowed (component type, normalized) pairs of each attribute, from the extension's table
/// (POSITION also takes KHR_mesh_quantization's integer types).
const POSITION_TYPES: [(u32, bool); 9] = [
    (FLOAT, false),
    (schema::BYTE, false),
    (schema::BYTE, true),
    (schema::UNSIGNED_BYTE, false),
    (schema::UNSIGNED_BYTE, true),
    (schema::SHORT, false),
    (schema::SHORT, true),
    (schema::UNSIGNED_SHORT, false),
    (schema::UNSIGNED_SHORT, true),
];
const ROTATION_TYPES: [(u32, bool); 3] = [(FLOAT, false), (schema::BYTE, true), (schema::SHORT, true)];
const SCALE_TYPES: [(u32, bool); 5] = [
    (FLOAT, false),
    (schema::UNSIGNED_BYTE, false),
    (schema::UNSIGNED_BYTE, true),
    (schema::UNSIGNED_SHORT, false),
    (schema::UNSIGNED_SHORT, true),
];
const OPACITY_TYPES: [(u32, bool); 3] = [(FLOAT, false), (schema::UNSIGNED_BYTE, true), (schema::UNSIGNED_SHORT, true)];
const SH_TYPES: [(u32, bool); 1] = [(FLOAT, false)];

/// The SH attributes of a primitive by (degree, coefficient), every other
/// `KHR_gaussian_splatting:` name refused.
fn sh_attributes(path: &Path, field: &str, prim: &Primitive) -> Result<BTreeMap<(usize, usize), usize>, FormatError> {
    let mut sh = BTreeMap::new();
    for (name, &acc) in &prim.attributes {
        let Some(rest) = name.strip_prefix(ATTR_PREFIX) else { continue };
        if matches!(rest, "ROTATION" | "SCALE" | "OPACITY") {
            continue;
        }
        let parsed = rest.strip_prefix("SH_DEGREE_").and_then(|r| r.split_once("_COEF_")).and_then(|(l, n)| {
            let (l, n) = (l.parse::<usize>().ok()?, n.parse::<usize>().ok()?);
            (l <= 3 && n < 2 * l + 1).then_some((l, n))
        });
        let key = parsed.ok_or_else(|| {
            FormatError::invalid(
                path,
                format!("{field}.attributes"),
                format!("`{name}` is not an attribute of {EXTENSION} (SH degrees 0..=3)"),
            )
        })?;
        sh.insert(key, acc);
    }
    Ok(sh)
}

/// The SH degree the attributes define completely, or an error naming the first gap.
fn sh_degree(path: &Path, field: &str, sh: &BTreeMap<(usize, usize), usize>) -> Result<u8, FormatError> {
    let top = sh.keys().map(|k| k.0).max().unwrap_or(0);
    for l in 0..=top {
        for n in 0..2 * l + 1 {
            if !sh.contains_key(&(l, n)) {
                return Err(FormatError::invalid(
                    path,
                    format!("{field}.attributes"),
                    format!("`{ATTR_PREFIX}SH_DEGREE_{l}_COEF_{n}` is missing (degree {top} needs every coefficient of degrees 0..={top})"),
                ));
            }
        }
    }
    Ok(top as u8)
}

/// What a primitive's extension object says: its colour space, and the SPZ blob that holds
/// its data when a compression extension is nested in it.
struct ExtensionInfo {
    color_space: ColorSpace,
    spz: Option<(&'static str, usize)>,
}

/// Checks the `KHR_gaussian_splatting` object against the ratified text: `kernel` and
/// `colorSpace` are required, and values the extension does not define (allowed by its schema,
/// for later extensions to add) change the rendering, so an unknown one is refused. Nested
/// extensions must be in `extensionsUsed`; the SPZ drafts are read, others left to their
/// fallback (the base attributes) with a warning.
fn extension_object(
    path: &Path,
    root: &Root,
    field: &str,
    prim: &Primitive,
    warnings: &mut Vec<String>,
) -> Result<ExtensionInfo, FormatError> {
    let ext_field = format!("{field}.extensions.{EXTENSION}");
    let value = prim.extensions.get(EXTENSION).cloned().unwrap_or_default();
    if !value.is_object() {
        return Err(FormatError::invalid(path, &ext_field, "is not a JSON object"));
    }
    for key in ["kernel", "colorSpace"] {
        if value.get(key).is_none() {
            return Err(FormatError::invalid(path, format!("{ext_field}.{key}"), "is required and missing"));
        }
    }
    let ext: SplatExtension =
        serde_json::from_value(value).map_err(|e| FormatError::invalid(path, &ext_field, e.to_string()))?;
    if ext.kernel != "ellipse" {
        return Err(FormatError::invalid(
            path,
            format!("{ext_field}.kernel"),
            format!("`{}`; only `ellipse` is defined (another kernel needs its extension)", ext.kernel),
        ));
    }
    if let Some(p) = ext.projection.as_deref().filter(|p| *p != "perspective") {
        return Err(FormatError::invalid(
            path,
            format!("{ext_field}.projection"),
            format!("`{p}`; only `perspective` is defined"),
        ));
    }
    if let Some(s) = ext.sorting_method.as_deref().filter(|s| *s != "cameraDistance") {
        warnings.push(format!(
            "{ext_field}.sortingMethod `{s}` is not defined by {EXTENSION}; splats do not keep a sorting method"
        ));
    }
    let color_space = ColorSpace::parse(&ext.color_space).ok_or_else(|| {
        FormatError::invalid(
            path,
            format!("{ext_field}.colorSpace"),
            format!(
                "`{}` is not a colour space of {EXTENSION} (srgb_rec709_display, lin_rec709_display)",
                ext.color_space
            ),
        )
    })?;
    let mut spz = None;
    for (name, value) in &ext.extensions {
        if !root.extensions_used.iter().any(|u| u == name) {
            return Err(FormatError::invalid(
                path,
                "extensionsUsed",
                format!("does not list `{name}`, which {ext_field}.extensions uses (the extension requires it)"),
            ));
        }
        let known = [SPZ_2, SPZ_1].into_iter().find(|k| k == name);
        match known {
            Some(known) => {
                let obj: SpzExtension = serde_json::from_value(value.clone())
                    .map_err(|e| FormatError::invalid(path, format!("{ext_field}.extensions.{name}"), e.to_string()))?;
                if spz.replace((known, obj.buffer_view)).is_some() {
                    return Err(FormatError::invalid(
                        path,
                        format!("{ext_field}.extensions"),
                        "names two SPZ compression extensions",
                    ));
                }
            }
            None => {
                warnings.push(format!("{ext_field}.extensions.{name} is not supported; its base attributes are read"))
            }
        }
    }
    Ok(ExtensionInfo { color_space, spz })
}

fn read_primitive(
    path: &Path,
    root: &Root,
    buffers: &[Vec<u8>],
    prim: &Primitive,
    field: &str,
    warnings: &mut Vec<String>,
) -> Result<Part, FormatError> {
    if prim.mode != schema::MODE_POINTS {
        return Err(FormatError::invalid(
            path,
            format!("{field}.mode"),
            format!("{}; splat primitives must be POINTS (0)", prim.mode),
        ));
    }
    if prim.indices.is_some() {
        return Err(FormatError::invalid(
            path,
            format!("{field}.indices"),
            "indexed splat primitives are not supported",
        ));
    }
    let info = extension_object(path, root, field, prim, warnings)?;
    let color_space = info.color_space;
    if let Some((name, view)) = info.spz {
        let cloud = read_spz_primitive(path, root, buffers, prim, field, name, view)?;
        return Ok(Part { cloud, color_space });
    }
    let required = |name: &str| {
        prim.attributes.get(name).copied().ok_or_else(|| {
            FormatError::invalid(path, format!("{field}.attributes"), format!("required attribute `{name}` is missing"))
        })
    };
    let names = [
        "POSITION".to_string(),
        format!("{ATTR_PREFIX}ROTATION"),
        format!("{ATTR_PREFIX}SCALE"),
        format!("{ATTR_PREFIX}OPACITY"),
    ];
    let layouts: [(&str, &[(u32, bool)]); 4] =
        [("VEC3", &POSITION_TYPES), ("VEC4", &ROTATION_TYPES), ("VEC3", &SCALE_TYPES), ("SCALAR", &OPACITY_TYPES)];
    let mut indices = [0usize; 4];
    let mut count = None;
    for (k, name) in names.iter().enumerate() {
        indices[k] = required(name)?;
        let n = expect_layout(path, root, indices[k], name, layouts[k].0, layouts[k].1)?;
        match count {
            None => count = Some(n),
            Some(c) if c != n => {
                return Err(FormatError::invalid(
                    path,
                    format!("{field}.attributes"),
                    format!("`{name}` has {n} elements, POSITION has {c}"),
                ))
            }
            _ => {}
        }
    }
    let count = count.unwrap_or(0);
    let sh_acc = sh_attributes(path, field, prim)?;
    if !sh_acc.contains_key(&(0, 0)) {
        required(&format!("{ATTR_PREFIX}SH_DEGREE_0_COEF_0"))?;
    }
    let degree = sh_degree(path, field, &sh_acc)?;
    let mut sh_values = BTreeMap::new();
    for (&(l, n), &acc) in &sh_acc {
        let name = format!("{ATTR_PREFIX}SH_DEGREE_{l}_COEF_{n}");
        let got = expect_layout(path, root, acc, &name, "VEC3", &SH_TYPES)?;
        if got != count {
            return Err(FormatError::invalid(
                path,
                format!("{field}.attributes"),
                format!("`{name}` has {got} elements, POSITION has {count}"),
            ));
        }
        sh_values.insert((l, n), read_f32(path, root, buffers, acc, &name)?);
    }
    let pos = read_f32(path, root, buffers, indices[0], &names[0])?;
    let rot = read_f32(path, root, buffers, indices[1], &names[1])?;
    let scale = read_f32(path, root, buffers, indices[2], &names[2])?;
    let opacity = read_f32(path, root, buffers, indices[3], &names[3])?;
    check_ranges(path, field, &scale, &opacity)?;
    let mut c = Cloud::with_capacity(count, degree);
    let per = c.sh_rest_per_channel();
    let dc = &sh_values[&(0, 0)];
    let rest: Vec<&Vec<f32>> = sh_values.iter().filter(|(k, _)| k.0 > 0).map(|(_, v)| v).collect();
    for i in 0..count {
        c.positions.push([pos[i * 3], pos[i * 3 + 1], pos[i * 3 + 2]]);
        let q = &rot[i * 4..i * 4 + 4];
        c.rotations.push(normalize_quat([q[3], q[0], q[1], q[2]]));
        c.scales.push([scale[i * 3], scale[i * 3 + 1], scale[i * 3 + 2]]);
        c.opacities.push(opacity[i]);
        c.sh_dc.push([dc[i * 3], dc[i * 3 + 1], dc[i * 3 + 2]]);
        for coeff in rest.iter().take(per) {
            c.sh_rest.extend_from_slice(&coeff[i * 3..i * 3 + 3]);
        }
        c.material_ids.push(0);
        c.interior.push(false);
    }
    Ok(Part { cloud: c, color_space })
}

/// Scales must not be negative and opacities must lie in [0, 1] (the extension's words).
fn check_ranges(path: &Path, field: &str, scale: &[f32], opacity: &[f32]) -> Result<(), FormatError> {
    let negative = scale.iter().filter(|&&s| s < 0.0).count();
    if negative > 0 {
        return Err(FormatError::invalid(
            path,
            format!("{field} {ATTR_PREFIX}SCALE"),
            format!("{negative} negative scale values"),
        ));
    }
    let outside = opacity.iter().filter(|&&o| !(-1e-6..=1.0 + 1e-6).contains(&o)).count();
    if outside > 0 {
        return Err(FormatError::invalid(
            path,
            format!("{field} {ATTR_PREFIX}OPACITY"),
            format!("{outside} values outside [0, 1]"),
        ));
    }
    Ok(())
}

/// Appends clouds, padding lower SH degrees with zero coefficients (exact).
fn concat(parts: Vec<Cloud>) -> Cloud {
    let degree = parts.iter().map(|p| p.sh_degree).max().unwrap_or(0);
    let total = parts.iter().map(|p| p.len()).sum();
    let mut out = Cloud::with_capacity(total, degree);
    let per = out.sh_rest_per_channel() * 3;
    for p in parts {
        out.positions.extend_from_slice(&p.positions);
        out.rotations.extend_from_slice(&p.rotations);
        out.scales.extend_from_slice(&p.scales);
        out.opacities.extend_from_slice(&p.opacities);
        out.sh_dc.extend_from_slice(&p.sh_dc);
        out.material_ids.extend_from_slice(&p.material_ids);
        out.interior.extend_from_slice(&p.interior);
        let have = p.sh_rest_per_channel() * 3;
        for i in 0..p.len() {
            out.sh_rest.extend_from_slice(&p.sh_rest[i * have..(i + 1) * have]);
            out.sh_rest.extend(std::iter::repeat_n(0.0, per - have));
        }
    }
    out
}

/// glTF frame → the cloud's PLY frame (see [`crate::formats::axes`]).
fn to_ply_frame(c: &mut Cloud) {
    for p in c.positions.iter_mut() {
        *p = flip_xy(*p);
    }
    for q in c.rotations.iter_mut() {
        *q = gltf_to_rdf_quat(*q);
    }
    let per = c.sh_rest_per_channel();
    apply_sh_signs(&mut c.sh_rest, per, &RDF_GLTF_SH_SIGNS);
}

fn srgb_encode(l: f32) -> f32 {
    if l <= 0.003_130_8 {
        12.92 * l
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// Linear display colours → the cloud's sRGB display convention: the diffuse colour exactly,
/// the view-dependent bands scaled by the transfer curve's slope at the diffuse colour.
fn linear_to_srgb_display(c: &mut Cloud) {
    let per = c.sh_rest_per_channel() * 3;
    for i in 0..c.len() {
        let mut slope = [1.0f32; 3];
        for ch in 0..3 {
            let lin = (0.5 + sh::C0 * c.sh_dc[i][ch]).clamp(0.0, 1.0);
            let enc = srgb_encode(lin);
            let h = 1e-3;
            slope[ch] = (srgb_encode((lin + h).min(1.0)) - srgb_encode((lin - h).max(0.0)))
                / ((lin + h).min(1.0) - (lin - h).max(0.0));
            c.sh_dc[i][ch] = (enc - 0.5) / sh::C0;
        }
        for (k, v) in c.sh_rest[i * per..(i + 1) * per].iter_mut().enumerate() {
            *v *= slope[k % 3];
        }
    }
}
