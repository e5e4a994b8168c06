"""A small SPZ reader for a bake's `spz/` frame sequence (numpy, no import operator per frame,
which would create a new object each time and is unsafe inside a frame-change handler).

Reads Niantic SPZ v2 and v3 (a gzip stream, or the same bytes uncompressed) into 3DGS PLY
columns, as `ply.read_vertices` gives them, so a frame goes through the same attribute path as a
PLY frame. SPZ stores RUB (y up); the columns come out turned into Blender's Z-up frame by
R_x(+90°), (x, y, z) -> (x, -z, y), exactly as Blender 5.3's own `wm.spz_import` turns them
(checked attribute for attribute by the tests). The baker writes its SPZ frames so that this
lands them where its PLY frames are. v4 (zstd streams) needs a zstd decoder Python 3.11 lacks;
it is refused with the version named."""

import gzip
import zlib

import numpy as np

from . import native

_HEADER = 16
# Blender's SPZ import frame: RUB -> Z up.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class SpzError(Exception):
    """A damaged or unsupported SPZ file; the message names the file and the field."""


def _payload(path):
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:2] == b"\x1f\x8b":
        try:
            return gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as e:
            raise SpzError(f"{path}: damaged gzip stream ({e})") from e
    return raw


def _header(path, b):
    if len(b) < _HEADER or b[:4] != b"NGSP":
        raise SpzError(f"{path}: not an SPZ file (no NGSP magic)")
    version, count = (int(v) for v in np.frombuffer(b, "<u4", 2, 4))
    if version == 4:
        raise SpzError(f"{path}: SPZ version 4 (zstd) is not read by the add-on; bake SPZ frames as v3")
    if version not in (2, 3):
        raise SpzError(f"{path}: SPZ version {version}; the add-on reads 2 and 3")
    degree, bits = b[12], b[13]
    if degree > 3 or bits > 23:
        raise SpzError(f"{path}: sh_degree {degree} or fractional_bits {bits} out of range")
    return version, count, degree, bits


def _quaternions(rot, version):
    """(n, 4) w, x, y, z from v2's three bytes or v3's smallest-three u32 (xyzw in the file)."""
    if version == 2:
        xyz = rot.reshape(-1, 3).astype(np.float64) / 127.5 - 1.0
        w = np.sqrt(np.clip(1.0 - (xyz * xyz).sum(axis=1), 0.0, None))
        return np.column_stack([w, xyz])
    packed = rot.view("<u4").astype(np.uint64)
    largest = (packed >> 30).astype(np.int64)
    q = np.zeros((len(packed), 4))
    bits = packed.copy()
    filled = np.zeros((len(packed), 4), dtype=bool)
    for j in (3, 2, 1, 0):
        take = largest != j
        mag = (bits & 511).astype(np.float64) / 511.0 * np.sqrt(0.5)
        sign = np.where((bits >> 9) & 1 == 1, -1.0, 1.0)
        q[take, j] = (sign * mag)[take]
        filled[take, j] = True
        bits = np.where(take, bits >> 10, bits)
    rest = np.where(filled, q * q, 0.0).sum(axis=1)
    q[np.arange(len(q)), largest] = np.sqrt(np.clip(1.0 - rest, 0.0, None))
    return q[:, [3, 0, 1, 2]]


def _left_product(p):
    """4x4 L with p ⊗ q = L q for quaternions (w, x, y, z): one matmul turns every Gaussian."""
    w, x, y, z = p
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]], dtype=np.float32)


# The quaternion of Y_UP_TO_Z_UP, R_x(+90°).
_TURN_Q = (np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0)


def read_columns(path):
    """{PLY property: float32 array} of an SPZ file, in Blender's Z-up frame."""
    b = _payload(path)
    version, n, degree, bits = _header(path, b)
    rest = (degree + 1) ** 2 - 1
    sizes = [n * 9, n, n * 3, n * 3, n * (3 if version == 2 else 4), n * rest * 3]
    if len(b) - _HEADER < sum(sizes):
        raise SpzError(f"{path}: {len(b) - _HEADER} bytes after the header; {n} Gaussians need {sum(sizes)}")
    blocks, at = [], _HEADER
    for size in sizes:
        blocks.append(np.frombuffer(b, np.uint8, size, at))
        at += size
    pos_b, alpha_b, col_b, scale_b, rot_b, sh_b = blocks
    p24 = pos_b.reshape(-1, 3, 3).astype(np.int32)
    raw = p24[..., 0] | (p24[..., 1] << 8) | (p24[..., 2] << 16)
    raw = np.where(raw & 0x800000, raw - (1 << 24), raw)
    pos = raw.astype(np.float32) * np.float32(1.0 / (1 << bits))
    # (x, y, z) -> (x, -z, y), R_x(+90°) = Y_UP_TO_Z_UP.
    cols = {"x": pos[:, 0], "y": -pos[:, 2], "z": pos[:, 1]}
    colour = (col_b.reshape(-1, 3).astype(np.float32) / np.float32(255.0) - np.float32(0.5)) / np.float32(0.15)
    for c in range(3):
        cols[f"f_dc_{c}"] = colour[:, c]
    if rest:
        # Per channel: coefficients' = coefficients @ M. A quarter turn's M is sparse (a few
        # entries per column), so each output column is a short sum of decoded input columns.
        m = native.sh_rotation(Y_UP_TO_Z_UP, rest)
        coded = sh_b.reshape(n, rest, 3)
        for c in range(3):
            decoded = [(coded[:, k, c].astype(np.float32) - np.float32(128.0)) / np.float32(128.0) for k in range(rest)]
            for j in range(rest):
                out = np.zeros(n, dtype=np.float32)
                for k in np.flatnonzero(np.abs(m[:, j]) > 1e-9):
                    out += np.float32(m[k, j]) * decoded[k]
                cols[f"f_rest_{c * rest + j}"] = out
    alpha = np.clip(alpha_b.astype(np.float32) / np.float32(255.0), 1e-7, 1.0 - 1e-7)
    cols["opacity"] = np.log(alpha / (np.float32(1.0) - alpha))
    log_scale = scale_b.reshape(-1, 3).astype(np.float32) / np.float32(16.0) - np.float32(10.0)
    for i in range(3):
        cols[f"scale_{i}"] = log_scale[:, i]
    q = _quaternions(rot_b, version).astype(np.float32)
    q /= np.maximum(np.linalg.norm(q, axis=1, keepdims=True), np.float32(1e-30))
    q = q @ _left_product(_TURN_Q).T
    q *= np.where(q[:, :1] < 0, np.float32(-1.0), np.float32(1.0))
    for i in range(4):
        cols[f"rot_{i}"] = q[:, i]
    return {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in cols.items()}
