"""Blender 5.3's native Gaussian splats: a `POINTCLOUD` whose data `type` is `GAUSSIAN_SPLAT`.

What Blender 5.3.1's own `wm.ply_import` makes of a 3DGS PLY (checked in bpy 5.3.1, and held to
it by the tests, attribute for attribute):

- `position` (FLOAT_VECTOR): x, y, z.
- `radiance:base` (FLOAT4, read with the `vector` key): f_dc_0..2 as stored, then the activated
  opacity sigmoid(opacity), in float32.
- `scale` (FLOAT_VECTOR): exp(scale_0..2), float32 (so exp overflow reads as inf).
- `rotation` (QUATERNION, `value` key): rot_0..3 (w, x, y, z) normalised; a zero one is (1, 0, 0, 0).
- `radiance:sh_k` (FLOAT_VECTOR) for k below the last complete SH band: (f_rest[k],
  f_rest[K + k], f_rest[2K + k]) with K = f_rest count / 3 (INRIA's channel-major layout).
- nx, ny, nz, red, green, blue, alpha, s and t are dropped (Blender's mesh normals, colour and
  UV names; u, v and texture_* are kept); every other property becomes a FLOAT attribute, of
  any PLY type (ints included).
A PLY without the splat properties, or with both s and t (texture coordinates), is not a splat
to Blender (it makes a mesh of it).

This module converts both ways: a PLY frame into those attributes (the import and the per-frame
swap), and a native object's current attributes back into 3DGS PLY columns with a transform
applied: covariance A Σ Aᵀ and every SH band rotated (the export)."""

import os

import bpy
import numpy as np

SPLAT_PROPS = ("x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity") + tuple(f"scale_{i}" for i in range(3)) + tuple(
    f"rot_{i}" for i in range(4)
)
DROPPED = ("nx", "ny", "nz", "red", "green", "blue", "alpha", "s", "t")
# Attribute name -> (data type, foreach key, components).
CORE = {
    "position": ("FLOAT_VECTOR", "vector", 3),
    "radiance:base": ("FLOAT4", "vector", 4),
    "scale": ("FLOAT_VECTOR", "vector", 3),
    "rotation": ("QUATERNION", "value", 4),
}
_KEYS = {"FLOAT": ("value", 1), "INT": ("value", 1), "FLOAT_VECTOR": ("vector", 3), "FLOAT4": ("vector", 4), "QUATERNION": ("value", 4)}


class SplatError(Exception):
    """A file or object that is not a Gaussian splat; the message names it and the field."""


def available():
    """Native splats exist from Blender 5.3 on; 5.0-5.2 keep the mesh + Geometry Nodes path."""
    return bpy.app.version >= (5, 3, 0)


def is_native_splat(obj):
    return obj is not None and obj.type == "POINTCLOUD" and getattr(obj.data, "type", "") == "GAUSSIAN_SPLAT"


def coefficients_for(rest_per_channel):
    """SH coefficients per channel Blender keeps: the complete bands only (degree <= 3)."""
    kept = 0
    for degree in (1, 2, 3):
        need = (degree + 1) ** 2 - 1
        if rest_per_channel >= need:
            kept = need
    return kept


def sh_degree_of(count):
    return {0: 0, 3: 1, 8: 2, 15: 3}.get(count, 0)


def attributes_from_ply(data, path):
    """{attribute: (data type, key, float32 array (n, components))} in Blender's order, from a PLY's
    vertex columns (`ply.read_vertices`)."""
    missing = [p for p in SPLAT_PROPS if p not in data]
    if missing:
        raise SplatError(f"{path}: not a Gaussian-splat PLY, it lacks {', '.join(missing)}")
    if "s" in data and "t" in data:
        raise SplatError(f"{path}: has texture coordinates s and t, which make Blender read it as a mesh, not splats")
    f32 = lambda name: np.asarray(data[name], dtype=np.float32)  # noqa: E731
    out = {"position": ("FLOAT_VECTOR", "vector", np.stack([f32("x"), f32("y"), f32("z")], axis=1))}
    with np.errstate(over="ignore"):
        alpha = np.float32(1.0) / (np.float32(1.0) + np.exp(-f32("opacity")))
        scale = np.exp(np.stack([f32(f"scale_{i}") for i in range(3)], axis=1))
    base = np.stack([f32("f_dc_0"), f32("f_dc_1"), f32("f_dc_2"), alpha], axis=1)
    out["radiance:base"] = ("FLOAT4", "vector", base)
    out["scale"] = ("FLOAT_VECTOR", "vector", scale)
    q = np.stack([f32(f"rot_{i}") for i in range(4)], axis=1)
    norm = np.linalg.norm(q, axis=1)
    zero = norm == 0.0
    q = q / np.where(zero, 1.0, norm)[:, None]
    q[zero] = (1.0, 0.0, 0.0, 0.0)
    out["rotation"] = ("QUATERNION", "value", q.astype(np.float32))
    rest = sorted((int(n[7:]), n) for n in data if n.startswith("f_rest_") and n[7:].isdigit())
    per_channel = len(rest) // 3
    for k in range(coefficients_for(per_channel)):
        cols = [f32(rest[c * per_channel + k][1]) for c in range(3)]
        out[f"radiance:sh_{k}"] = ("FLOAT_VECTOR", "vector", np.stack(cols, axis=1))
    for name in data:
        if name in SPLAT_PROPS or name in DROPPED or name.startswith("f_rest_"):
            continue
        out[name] = ("FLOAT", "value", f32(name).reshape(-1, 1))
    return out


def set_attributes(pc, attrs):
    """Makes `pc` a native splat cloud holding exactly `attrs` (foreach_set, no per-point Python)."""
    n = len(attrs["position"][2])
    if pc.type != "GAUSSIAN_SPLAT":
        pc.type = "GAUSSIAN_SPLAT"
    if len(pc.points) != n:
        pc.resize(n)
    for a in [a for a in pc.attributes if a.name not in attrs and not a.name.startswith(".") and a.name != "position"]:
        pc.attributes.remove(a)
    for name, (kind, key, values) in attrs.items():
        attr = pc.attributes.get(name)
        if attr is not None and (attr.data_type != kind or attr.domain != "POINT"):
            pc.attributes.remove(attr)
            attr = None
        if attr is None:
            attr = pc.attributes.new(name, kind, "POINT")
        attr.data.foreach_set(key, np.ascontiguousarray(values, dtype=np.float32).ravel())
    pc.update_tag()


def read_attribute(data, name):
    """(n, components) float32 array of a point attribute, or None."""
    attr = data.attributes.get(name)
    if attr is None or attr.domain != "POINT" or attr.data_type not in _KEYS:
        return None
    key, width = _KEYS[attr.data_type]
    v = np.empty(len(attr.data) * width, dtype=np.float32 if attr.data_type != "INT" else np.int32)
    attr.data.foreach_get(key, v)
    return v.reshape(-1, width).astype(np.float32)


def sh_count(data):
    """Consecutive `radiance:sh_k` attributes from 0, cut to a complete band."""
    k = 0
    while data.attributes.get(f"radiance:sh_{k}") is not None:
        k += 1
    return coefficients_for(k)


# --- transforms -----------------------------------------------------------------------------------


def quat_to_matrix(q):
    """(n, 4) unit quaternions (w, x, y, z) -> (n, 3, 3) rotation matrices."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def matrix_to_quat(m):
    """(n, 3, 3) rotation matrices -> (n, 4) unit quaternions (w, x, y, z), w >= 0 (Shepperd)."""
    n = len(m)
    q = np.empty((n, 4))
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    diag = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    pick = np.argmax(diag, axis=1)
    for case in range(4):
        s = pick == case
        if not s.any():
            continue
        a = m[s]
        if case == 0:
            t = np.sqrt(1.0 + tr[s]) * 2
            q[s] = np.stack([0.25 * t, (a[:, 2, 1] - a[:, 1, 2]) / t, (a[:, 0, 2] - a[:, 2, 0]) / t, (a[:, 1, 0] - a[:, 0, 1]) / t], 1)
        elif case == 1:
            t = np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2]) * 2
            q[s] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / t, 0.25 * t, (a[:, 0, 1] + a[:, 1, 0]) / t, (a[:, 0, 2] + a[:, 2, 0]) / t], 1)
        elif case == 2:
            t = np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2]) * 2
            q[s] = np.stack([(a[:, 0, 2] - a[:, 2, 0]) / t, (a[:, 0, 1] + a[:, 1, 0]) / t, 0.25 * t, (a[:, 1, 2] + a[:, 2, 1]) / t], 1)
        else:
            t = np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1]) * 2
            q[s] = np.stack([(a[:, 1, 0] - a[:, 0, 1]) / t, (a[:, 0, 2] + a[:, 2, 0]) / t, (a[:, 1, 2] + a[:, 2, 1]) / t, 0.25 * t], 1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def sh_basis(d):
    """The 15 real SH basis functions of degrees 1..3 at unit directions d (n, 3), in the 3DGS
    (INRIA sh_utils) order and sign convention, which f_rest and radiance:sh_k follow."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    xx, yy, zz = x * x, y * y, z * z
    c1 = 0.4886025119029199
    c2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
    c3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154, -0.4570457994644658,
          1.445305721320277, -0.5900435899266435)
    return np.stack(
        [
            -c1 * y, c1 * z, -c1 * x,
            c2[0] * x * y, c2[1] * y * z, c2[2] * (2 * zz - xx - yy), c2[3] * x * z, c2[4] * (xx - yy),
            c3[0] * y * (3 * xx - yy), c3[1] * x * y * z, c3[2] * y * (4 * zz - xx - yy),
            c3[3] * z * (2 * zz - 3 * xx - 3 * yy), c3[4] * x * (4 * zz - xx - yy), c3[5] * z * (xx - yy),
            c3[6] * x * (xx - 3 * yy),
        ],
        axis=1,
    )


def sh_rotation(q, count):
    """(count, count) matrix M with coefficients' = coefficients @ M for the radiance field turned
    by the orthogonal 3x3 `q` (a reflection allowed): f'(d) = f(qᵀ d). Each band is fitted exactly
    by least squares on sampled directions (the bands are closed under rotation, so the fit is
    exact to rounding); bands never mix."""
    m = np.zeros((count, count))
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(64, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    y = sh_basis(dirs)
    y_turned = sh_basis(dirs @ np.asarray(q))  # rows: qᵀ d
    for lo, hi in ((0, 3), (3, 8), (8, 15)):
        if hi > count:
            break
        # y_turned = y @ X over each band; f'(d) = Σ c_k Y_k(qᵀ d) = Σ_j (c @ X)_j Y_j(d).
        x, *_ = np.linalg.lstsq(y[:, lo:hi], y_turned[:, lo:hi], rcond=None)
        m[lo:hi, lo:hi] = x.T
    return m


def _orthogonal_part(a):
    """The orthogonal factor of the 3x3 `a` (polar decomposition) and whether `a` is a
    similarity (a rotation or reflection times one scale)."""
    u, s, vt = np.linalg.svd(a)
    similarity = float(s.max() - s.min()) <= 1e-5 * max(float(s.max()), 1e-30)
    return u @ vt, similarity, float(s.mean())


def transformed_columns(data, matrix, warnings, name):
    """3DGS PLY columns {property: float32 array} of a native splat cloud with the 4x4 `matrix`
    applied: positions moved, covariances A Σ Aᵀ, SH bands turned by A's orthogonal part."""
    mat = np.array(matrix, dtype=np.float64)
    a, t = mat[:3, :3], mat[:3, 3]
    pos = read_attribute(data, "position")
    base = read_attribute(data, "radiance:base")
    scale = read_attribute(data, "scale")
    rot = read_attribute(data, "rotation")
    for attr, v in (("radiance:base", base), ("scale", scale), ("rotation", rot)):
        if v is None:
            raise SplatError(f"{name}: not a Gaussian splat, it has no '{attr}' attribute")
    n = len(pos)
    q = rot.astype(np.float64)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(norm > 0, q / np.where(norm > 0, norm, 1.0), [1.0, 0.0, 0.0, 0.0])
    ortho, similarity, mean_scale = _orthogonal_part(a)
    if similarity:
        r = ortho if np.linalg.det(ortho) > 0 else -ortho  # a mirrored Gaussian is the same ellipsoid
        new_rot = matrix_to_quat(np.einsum("ij,njk->nik", r, quat_to_matrix(q))) if n else np.zeros((0, 4))
        new_scale = scale.astype(np.float64) * mean_scale
    else:
        warnings.append(f"{name}: non-uniform scale; Gaussians are re-fitted (A Σ Aᵀ) and SH turned by its rotation part")
        m = np.einsum("ij,njk->nik", a, quat_to_matrix(q) * scale.astype(np.float64)[:, None, :])
        cov = m @ np.transpose(m, (0, 2, 1))
        evals, evecs = np.linalg.eigh(cov)
        flip = np.linalg.det(evecs) < 0
        evecs[flip, :, 2] *= -1
        new_rot = matrix_to_quat(evecs) if n else np.zeros((0, 4))
        new_scale = np.sqrt(np.clip(evals, 0.0, None))
    cols = {}
    p = pos.astype(np.float64) @ a.T + t
    cols["x"], cols["y"], cols["z"] = p[:, 0], p[:, 1], p[:, 2]
    for c in range(3):
        cols[f"f_dc_{c}"] = base[:, c]
    count = sh_count(data)
    if count:
        sh = np.stack([read_attribute(data, f"radiance:sh_{k}") for k in range(count)], axis=1).astype(np.float64)
        sh = np.einsum("nkc,kj->njc", sh, sh_rotation(ortho, count))
        for c in range(3):
            for k in range(count):
                cols[f"f_rest_{c * count + k}"] = sh[:, k, c]
    alpha = np.clip(base[:, 3].astype(np.float64), 1e-7, 1.0 - 1e-7)
    cols["opacity"] = np.log(alpha / (1.0 - alpha))
    log_scale = np.log(np.clip(new_scale, 1e-30, None))
    for i in range(3):
        cols[f"scale_{i}"] = log_scale[:, i]
    for i in range(4):
        cols[f"rot_{i}"] = new_rot[:, i]
    for attr in data.attributes:
        if attr.domain == "POINT" and attr.data_type in ("FLOAT", "INT") and not attr.name.startswith("."):
            if attr.name not in cols and " " not in attr.name and attr.name.isascii():
                cols[attr.name] = read_attribute(data, attr.name)[:, 0]
    return {k: np.asarray(v, dtype=np.float32) for k, v in cols.items()}


def merge_columns(parts):
    """One column set from several objects' (SH padded with zeros to the highest degree; extra
    properties only where every part has them)."""
    if len(parts) == 1:
        return parts[0]
    per = [sum(1 for k in p if k.startswith("f_rest_")) // 3 for p in parts]
    top = max(per)
    common = set.intersection(*(set(p) for p in parts))
    out = {}
    for key in parts[0]:
        if key.startswith("f_rest_"):
            continue
        if key in common:
            out[key] = np.concatenate([p[key] for p in parts])
        if key == "f_dc_2":
            for c in range(3):
                for k in range(top):
                    out[f"f_rest_{c * top + k}"] = np.concatenate(
                        [p[f"f_rest_{c * n + k}"] if k < n else np.zeros(len(p["x"]), np.float32) for p, n in zip(parts, per)]
                    )
    return out


def write_ply(path, cols):
    """A binary little-endian 3DGS PLY of float columns, written to a temporary and renamed."""
    n = len(cols["x"])
    rec = np.empty(n, dtype=[(k, "<f4") for k in cols])
    for k, v in cols.items():
        rec[k] = v
    header = "ply\nformat binary_little_endian 1.0\ncomment written by the splatbake Blender add-on\n"
    header += f"element vertex {n}\n" + "".join(f"property float {k}\n" for k in cols) + "end_header\n"
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())
    os.replace(tmp, path)
    return n


def evaluated_data(context, obj):
    """The object's splat data after its modifiers (what the viewport shows)."""
    depsgraph = context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    return ev.data if ev.type == "POINTCLOUD" else obj.data


def summary(obj):
    """(splat count, SH degree) of a native splat object, for the panel."""
    return len(obj.data.points), sh_degree_of(sh_count(obj.data))
